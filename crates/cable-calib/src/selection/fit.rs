//! Fitting one family to training rows: least squares and ridge on monomial bases (with
//! rank detection), and the kernel model.

use cable_core::nalgebra::Vector3;
use cable_core::{CountDomain, Section};

use super::gp::{fit_hyper_with, select_centres, KernelHyper, Search};
use crate::family::{
    packed_index, Basis, BasisModel, InputMap, KernelBasis, MonomialBasis, Output, Warp, MAX_CENTRES,
    MAX_TERMS, OUTPUTS, PACKED_LEN,
};
use nalgebra::{Cholesky, DMatrix};

/// Why a family could not be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FamilyFitError {
    /// Fewer rows than the family needs to estimate its noise.
    #[error("{family}: {rows} rows are too few (the fit needs more than {needed})")]
    TooFewRows {
        /// Family name.
        family: String,
        /// Rows given.
        rows: usize,
        /// Effective parameters the fit uses.
        needed: usize,
    },
    /// A count or target is not finite.
    #[error("row {row}: a count or length change is not finite")]
    NonFinite {
        /// Row index (0-based, in the training rows).
        row: usize,
    },
    /// The rows cannot be fitted at all (counts that do not vary, all zero included).
    #[error(transparent)]
    Data(#[from] cable_core::FitError),
    /// The numerics failed (a matrix that should be positive definite was not).
    #[error("{family}: numerical failure ({what})")]
    Numerical {
        /// Family name.
        family: String,
        /// What failed.
        what: &'static str,
    },
}

/// What a fit reports besides the model.
#[derive(Debug, Clone, PartialEq)]
pub struct FitInfo {
    /// The family that was fitted.
    pub family: String,
    /// Rows fitted.
    pub rows: usize,
    /// Features of the basis.
    pub terms: usize,
    /// Numerical rank of the design (determined features).
    pub rank: usize,
    /// 2-norm condition number of the column-scaled design over the determined
    /// features (for ridge and kernel models: of the penalised system).
    pub condition_number: f64,
    /// Indices of the undetermined features.
    pub undetermined: Vec<usize>,
    /// Effective number of parameters: the sum of the training leverages.
    pub effective_parameters: f64,
    /// Ridge penalty (relative to unit-norm columns), when the family has one.
    pub penalty: Option<f64>,
    /// Kernel hyperparameters, when the family has them.
    pub kernel: Option<KernelHyper>,
    /// Leverage of each training row, in input order.
    pub leverage: Vec<f64>,
    /// Residual of each training row in output space (the first `output.len()` entries).
    pub residuals: Vec<[f64; OUTPUTS]>,
}

/// A fitted model with its report.
#[derive(Debug, Clone)]
pub struct Fitted {
    /// The model, ready for `cable-core`.
    pub model: BasisModel<f64>,
    /// The fit report.
    pub info: FitInfo,
}

/// The tip of the arc with these observed length changes, `None` when not physical.
pub fn tip_of(section: &Section<f64>, observed: [f64; 3]) -> Option<Vector3<f64>> {
    section.arc_from_observed(observed).ok().map(|a| a.tip())
}

fn check_finite(counts: &[[f64; 3]], observed: &[[f64; 3]]) -> Result<(), FamilyFitError> {
    for (row, (c, y)) in counts.iter().zip(observed).enumerate() {
        if c.iter().chain(y).any(|v| !v.is_finite()) {
            return Err(FamilyFitError::NonFinite { row });
        }
    }
    if !cable_core::fit::counts_vary(counts) {
        return Err(cable_core::FitError::NothingDetermined { rows: counts.len() }.into());
    }
    Ok(())
}

/// Range and activity patterns of the counts.
pub fn domain_of(counts: &[[f64; 3]]) -> CountDomain<f64> {
    let mut range = [[f64::INFINITY, f64::NEG_INFINITY]; 3];
    let mut patterns = 0u8;
    for c in counts {
        for ch in 0..3 {
            range[ch][0] = range[ch][0].min(c[ch]);
            range[ch][1] = range[ch][1].max(c[ch]);
        }
        patterns |= 1 << CountDomain::pattern(*c);
    }
    CountDomain { range, patterns }
}

/// The input map: the warp and per-channel scale max |warp(sigma)| (1 for a channel that
/// never moves).
pub fn input_map(counts: &[[f64; 3]], warp: Warp) -> InputMap<f64> {
    let mut scale = [0.0f64; 3];
    for c in counts {
        for ch in 0..3 {
            scale[ch] = scale[ch].max(warp.apply(c[ch]).0.abs());
        }
    }
    InputMap {
        warp,
        scale: scale.map(|s| if s > 0.0 { s } else { 1.0 }),
    }
}

fn feature_matrix(basis: &Basis<f64>, z: &[[f64; 3]]) -> DMatrix<f64> {
    let p = basis.len();
    let mut x = DMatrix::zeros(z.len(), p);
    let mut f = [0.0; MAX_TERMS];
    for (i, zi) in z.iter().enumerate() {
        basis.features(*zi, &mut f);
        for k in 0..p {
            x[(i, k)] = f[k];
        }
    }
    x
}

/// The fitting targets: the observed changes (n x 3), or their polar form (n x 4,
/// [`crate::family::Output::Polar`]).
pub fn targets(section: &Section<f64>, observed: &[[f64; 3]], polar: bool) -> DMatrix<f64> {
    if !polar {
        return DMatrix::from_fn(observed.len(), 3, |i, j| observed[i][j]);
    }
    let mut y = DMatrix::zeros(observed.len(), 4);
    for (i, o) in observed.iter().enumerate() {
        let [ux, uy, s] = section.bending_parameters(*o);
        let phi = ux.hypot(uy);
        let r = phi.sqrt();
        y[(i, 0)] = s - section.length();
        y[(i, 1)] = phi;
        if r > 0.0 {
            y[(i, 2)] = ux / r;
            y[(i, 3)] = uy / r;
        }
    }
    y
}

/// The output map of a fit.
pub fn output_of(section: &Section<f64>, polar: bool) -> Output<f64> {
    if polar {
        Output::Polar {
            layout: Output::layout_of(section),
        }
    } else {
        Output::Observed
    }
}

/// A row of outputs padded to [`OUTPUTS`].
fn padded(y: &DMatrix<f64>, f: impl Fn(usize) -> f64) -> [f64; OUTPUTS] {
    std::array::from_fn(|j| if j < y.ncols() { f(j) } else { 0.0 })
}

/// The triangular factor R (p x p, upper, non-negative diagonal) of a Householder QR of
/// the n x p matrix `x`, so R^T R = X^T X (rows missing when n < p are zero).
fn qr_r(x: &DMatrix<f64>) -> DMatrix<f64> {
    let p = x.ncols();
    let mut r = x.clone().qr().r().resize_vertically(p, 0.0);
    for i in 0..p {
        if r[(i, i)] < 0.0 {
            r.row_mut(i).neg_mut();
        }
    }
    r
}

/// The determined columns of a column-normalised design by the workspace's one rank rule,
/// [`cable_core::fit::determined_columns`] (that of `cable_core::Poly27Fit`), on the
/// singular value decomposition of its triangular factor.
fn determined_columns(xs: &DMatrix<f64>, norms: &[f64]) -> Vec<bool> {
    let p = xs.ncols();
    let svd = qr_r(xs).svd(false, true);
    let v_t = svd
        .v_t
        .as_ref()
        .unwrap_or_else(|| unreachable!("V was requested"));
    let mut determined = vec![false; p];
    cable_core::fit::determined_columns(
        svd.singular_values.as_slice(),
        |j, k| v_t[(j, k)],
        norms,
        xs.nrows(),
        &mut determined,
    );
    determined
}

fn condition(r: &DMatrix<f64>) -> f64 {
    let s = r.singular_values();
    let max = s.iter().cloned().fold(0.0, f64::max);
    let min = s.iter().cloned().fold(f64::INFINITY, f64::min);
    if min > 0.0 {
        max / min
    } else {
        f64::INFINITY
    }
}

/// The pieces shared by the monomial fits: basis, input, scaled retained design.
struct MonomialSetup {
    input: InputMap<f64>,
    basis: Basis<f64>,
    /// Raw features (n x p).
    x: DMatrix<f64>,
    /// Column norms of the raw features.
    norms: Vec<f64>,
    retained: Vec<usize>,
    /// Retained columns, normalised (n x r).
    xd: DMatrix<f64>,
    /// Whether retained column j is the constant (unpenalised).
    constant: Vec<bool>,
}

fn monomial_setup(counts: &[[f64; 3]], basis: MonomialBasis, warp: Warp) -> MonomialSetup {
    let input = input_map(counts, warp);
    let z: Vec<[f64; 3]> = counts.iter().map(|c| input.map(*c).0).collect();
    let basis = Basis::Monomials(basis);
    let x = feature_matrix(&basis, &z);
    let p = x.ncols();
    let norms: Vec<f64> = (0..p)
        .map(|k| (0..x.nrows()).map(|i| x[(i, k)] * x[(i, k)]).sum::<f64>().sqrt())
        .collect();
    let xs = DMatrix::from_fn(x.nrows(), p, |i, k| {
        if norms[k] > 0.0 {
            x[(i, k)] / norms[k]
        } else {
            0.0
        }
    });
    let det = determined_columns(&xs, &norms);
    let retained: Vec<usize> = (0..p).filter(|&k| det[k]).collect();
    let xd = DMatrix::from_fn(x.nrows(), retained.len(), |i, j| xs[(i, retained[j])]);
    let Basis::Monomials(mb) = basis else {
        unreachable!()
    };
    let constant = retained.iter().map(|&k| mb.exponents[k] == [0, 0, 0]).collect();
    MonomialSetup {
        input,
        basis,
        x,
        norms,
        retained,
        xd,
        constant,
    }
}

/// R of the penalised system [Xd; sqrt(lambda) P], so R^T R = Xd^T Xd + lambda P.
fn penalised_r(xd: &DMatrix<f64>, constant: &[bool], lambda: f64) -> DMatrix<f64> {
    if lambda == 0.0 {
        return qr_r(xd);
    }
    let r = xd.ncols();
    let n = xd.nrows();
    let mut st = DMatrix::zeros(n + r, r);
    st.view_mut((0, 0), (n, r)).copy_from(xd);
    for j in 0..r {
        if !constant[j] {
            st[(n + j, j)] = lambda.sqrt();
        }
    }
    qr_r(&st)
}

/// Coefficients, leverages and residuals of the (penalised) least squares with factor R.
struct Solved {
    /// Lower factor L = R^T of the scaled precision.
    l: DMatrix<f64>,
    /// Scaled coefficients (r x 3).
    beta: DMatrix<f64>,
    leverage: Vec<f64>,
    fitted: DMatrix<f64>,
}

fn solve(xd: &DMatrix<f64>, y: &DMatrix<f64>, r: &DMatrix<f64>) -> Option<Solved> {
    let l = r.transpose();
    if (0..l.nrows()).any(|i| !(l[(i, i)] > 0.0)) {
        return None;
    }
    // (L L^T) beta = X^T Y
    let beta = l.tr_solve_lower_triangular(&l.solve_lower_triangular(&xd.tr_mul(y))?)?;
    let fitted = xd * &beta;
    // leverage h_i = |L^-1 x_i|²
    let v = l.solve_lower_triangular(&xd.transpose())?;
    let leverage = v.column_iter().map(|c| c.norm_squared()).collect();
    Some(Solved {
        l,
        beta,
        leverage,
        fitted,
    })
}

/// Root-mean-square tip error of leave-one-out predictions from a linear smoother's
/// fitted values and leverages (exact for least squares and ridge), with tips of the
/// measured shapes; rows whose prediction has no shape count as 1 m.
fn loo_tip_rms(
    section: &Section<f64>,
    output: &Output<f64>,
    y: &DMatrix<f64>,
    s: &Solved,
    tips: &[Option<Vector3<f64>>],
) -> f64 {
    let mut ss = 0.0;
    for i in 0..y.nrows() {
        let h = s.leverage[i];
        let e = if 1.0 - h > 1e-9 {
            let pred = padded(y, |j| y[(i, j)] - (y[(i, j)] - s.fitted[(i, j)]) / (1.0 - h));
            match (tip_of(section, output.apply(&pred).0), tips[i]) {
                (Some(a), Some(b)) => (a - b).norm(),
                _ => 1.0,
            }
        } else {
            1.0
        };
        ss += e * e;
    }
    (ss / y.nrows() as f64).sqrt()
}

/// The grid of ridge penalties (relative to unit-norm columns).
pub fn ridge_grid() -> Vec<f64> {
    (0..41).map(|i| 10f64.powf(-8.0 + 0.25 * i as f64)).collect()
}

/// How to fit a monomial basis ([`fit_monomials`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MonomialSpec {
    /// The monomials.
    pub basis: MonomialBasis,
    /// The warp of the counts.
    pub warp: Warp,
    /// `None`: least squares; `Some(Some(lambda))`: ridge with that penalty (relative to
    /// unit-norm columns); `Some(None)`: ridge with the penalty chosen from
    /// [`ridge_grid`] by the exact leave-one-out tip error on the rows fitted (so a
    /// cross-validation around the fit is nested).
    pub ridge: Option<Option<f64>>,
    /// Sets [`crate::family::BasisModel::clamp`].
    pub clamp: bool,
    /// Predict the polar outputs ([`crate::family::Output::Polar`]) instead of the
    /// observed length changes.
    pub polar: bool,
}

/// Fits a monomial basis by least squares or ridge regression ([`MonomialSpec`]).
pub fn fit_monomials(
    name: &str,
    section: &Section<f64>,
    counts: &[[f64; 3]],
    observed: &[[f64; 3]],
    spec: &MonomialSpec,
) -> Result<Fitted, FamilyFitError> {
    let MonomialSpec {
        basis,
        warp,
        ridge,
        clamp,
        polar,
    } = *spec;
    check_finite(counts, observed)?;
    let n = counts.len();
    let setup = monomial_setup(counts, basis, warp);
    let rank = setup.retained.len();
    let y = targets(section, observed, polar);
    let k = y.ncols();
    let output = output_of(section, polar);
    let numerical = |what| FamilyFitError::Numerical {
        family: name.to_string(),
        what,
    };
    if rank == 0 {
        return Err(numerical("no determined feature"));
    }
    let lambda = match ridge {
        None => 0.0,
        Some(Some(l)) => l,
        Some(None) => {
            let tips: Vec<Option<Vector3<f64>>> = observed.iter().map(|o| tip_of(section, *o)).collect();
            let mut best = (f64::INFINITY, 0.0);
            for lam in ridge_grid() {
                let r = penalised_r(&setup.xd, &setup.constant, lam);
                if let Some(s) = solve(&setup.xd, &y, &r) {
                    let score = loo_tip_rms(section, &output, &y, &s, &tips);
                    if score < best.0 {
                        best = (score, lam);
                    }
                }
            }
            best.1
        }
    };
    let r = penalised_r(&setup.xd, &setup.constant, lambda);
    let s = solve(&setup.xd, &y, &r).ok_or_else(|| numerical("singular design"))?;
    let edf: f64 = s.leverage.iter().sum();
    let dof = if lambda == 0.0 {
        n as f64 - rank as f64
    } else {
        n as f64 - edf
    };
    if !(dof >= 1.0) {
        return Err(FamilyFitError::TooFewRows {
            family: name.to_string(),
            rows: n,
            needed: edf.ceil() as usize,
        });
    }
    let residuals: Vec<[f64; OUTPUTS]> = (0..n)
        .map(|i| padded(&y, |j| y[(i, j)] - s.fitted[(i, j)]))
        .collect();
    let mut noise = [[0.0; OUTPUTS]; OUTPUTS];
    for e in &residuals {
        for a in 0..k {
            for b in 0..k {
                noise[a][b] += e[a] * e[b] / dof;
            }
        }
    }
    // raw-feature weights and precision factor (module docs of cable_core::family)
    let p = setup.x.ncols();
    let mut weights = [[0.0; OUTPUTS]; MAX_TERMS];
    let mut factor = identity_packed(p);
    for (a, &ka) in setup.retained.iter().enumerate() {
        let c = setup.norms[ka];
        for j in 0..k {
            weights[ka][j] = s.beta[(a, j)] / c;
        }
        for (b, &kb) in setup.retained.iter().enumerate().take(a + 1) {
            factor[packed_index(ka, kb)] = s.l[(a, b)] * c;
        }
    }
    let undetermined: Vec<usize> = (0..p).filter(|k| !setup.retained.contains(k)).collect();
    let mask = undetermined.iter().fold(0u64, |m, &k| m | (1 << k));
    let model = BasisModel {
        input: setup.input,
        basis: setup.basis,
        output,
        weights,
        precision_factor: factor,
        noise,
        undetermined: mask,
        compresses: section.has_springs(),
        domain: domain_of(counts),
        max_training_leverage: s.leverage.iter().cloned().fold(0.0, f64::max),
        clamp,
    };
    let info = FitInfo {
        family: name.to_string(),
        rows: n,
        terms: p,
        rank,
        condition_number: condition(&penalised_r(&setup.xd, &setup.constant, lambda)),
        undetermined,
        effective_parameters: edf,
        penalty: (lambda > 0.0 || ridge.is_some()).then_some(lambda),
        kernel: None,
        leverage: s.leverage,
        residuals,
    };
    Ok(Fitted { model, info })
}

fn identity_packed(p: usize) -> [f64; PACKED_LEN] {
    let mut f = [0.0; PACKED_LEN];
    for i in 0..p {
        f[packed_index(i, i)] = 1.0;
    }
    f
}

/// Fits the kernel family (module docs of [`super::gp`]); `warm` starts the
/// hyperparameter search (log ell1..3, log signal sd); `clamp` sets
/// [`crate::family::BasisModel::clamp`]. The hyperparameter search is exact up to
/// [`super::gp::EXACT_SEARCH_MAX_ROWS`] rows and on inducing points beyond
/// ([`Search::for_rows`]).
pub fn fit_kernel(
    name: &str,
    section: &Section<f64>,
    counts: &[[f64; 3]],
    observed: &[[f64; 3]],
    warp: Warp,
    warm: Option<[f64; 4]>,
    clamp: bool,
) -> Result<Fitted, FamilyFitError> {
    let search = Search::for_rows(counts.len());
    fit_kernel_with(name, section, counts, observed, warp, warm, clamp, search)
}

/// [`fit_kernel`] with the hyperparameter search given (the exact one, or inducing
/// points: [`Search`]); the stored model is the same subset-of-regressors form either
/// way, its weights solved on all rows in O(n m²).
#[allow(clippy::too_many_arguments)]
pub fn fit_kernel_with(
    name: &str,
    section: &Section<f64>,
    counts: &[[f64; 3]],
    observed: &[[f64; 3]],
    warp: Warp,
    warm: Option<[f64; 4]>,
    clamp: bool,
    search: Search,
) -> Result<Fitted, FamilyFitError> {
    check_finite(counts, observed)?;
    let n = counts.len();
    let numerical = |what| FamilyFitError::Numerical {
        family: name.to_string(),
        what,
    };
    let input = input_map(counts, warp);
    let z: Vec<[f64; 3]> = counts.iter().map(|c| input.map(*c).0).collect();
    let trend: [bool; 3] = std::array::from_fn(|d| {
        let (lo, hi) = z.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), r| {
            (a.min(r[d]), b.max(r[d]))
        });
        hi > lo
    });
    let q = 1 + trend.iter().filter(|&&t| t).count();
    if n < q + 3 {
        return Err(FamilyFitError::TooFewRows {
            family: name.to_string(),
            rows: n,
            needed: q + 2,
        });
    }
    let hyper = fit_hyper_with(&z, observed, &trend, warm, search)
        .ok_or_else(|| numerical("hyperparameter search"))?;
    let piv = select_centres(&z, &hyper, MAX_CENTRES);
    let mut centres = [[0.0; 3]; MAX_CENTRES];
    for (c, &i) in centres.iter_mut().zip(&piv) {
        *c = z[i];
    }
    let mut kb = KernelBasis {
        centres,
        len: piv.len(),
        length_scales: hyper.length_scales,
        signal_variance: hyper.signal_variance,
        max_training_distance: 0.0,
    };
    let basis = Basis::Kernel(kb);
    let x = feature_matrix(&basis, &z);
    let p = x.ncols();
    let m = piv.len();
    // retained: constant, moving trend channels, all centres
    let retained: Vec<usize> = (0..p).filter(|&k| k == 0 || k >= 4 || trend[k - 1]).collect();
    let r_ = retained.len();
    let xd = DMatrix::from_fn(n, r_, |i, j| x[(i, retained[j])]);
    // prior precision Kzz on the centre weights: stack [Xd; 0 | Lzz^T]
    let mut kzz = DMatrix::from_fn(m, m, |a, b| x[(piv[a], 4 + b)]);
    for a in 0..m {
        kzz[(a, a)] += 1e-10 * hyper.signal_variance;
    }
    let lzz = Cholesky::new(kzz.clone())
        .ok_or_else(|| numerical("centre kernel matrix"))?
        .unpack();
    let mut st = DMatrix::zeros(n + m, r_);
    st.view_mut((0, 0), (n, r_)).copy_from(&xd);
    let off = r_ - m;
    for a in 0..m {
        for b in 0..m {
            st[(n + a, off + b)] = lzz[(b, a)];
        }
    }
    let rr = qr_r(&st);
    let y = targets(section, observed, false);
    let s = solve(&xd, &y, &rr).ok_or_else(|| numerical("singular system"))?;
    let residuals: Vec<[f64; OUTPUTS]> = (0..n)
        .map(|i| padded(&y, |j| y[(i, j)] - s.fitted[(i, j)]))
        .collect();
    // Sigma = (R^T R + W^T Kzz W) / (n - q): the profiled maximum-likelihood estimate
    let wz = DMatrix::from_fn(m, 3, |a, j| s.beta[(off + a, j)]);
    let kw = &kzz * &wz;
    let mut noise = [[0.0; OUTPUTS]; OUTPUTS];
    let dof = (n - q) as f64;
    for a in 0..3 {
        for b in 0..3 {
            let mut v: f64 = residuals.iter().map(|e| e[a] * e[b]).sum();
            v += (0..m).map(|k| wz[(k, a)] * kw[(k, b)]).sum::<f64>();
            noise[a][b] = v / dof;
        }
    }
    for a in 0..3 {
        for b in 0..a {
            let v = 0.5 * (noise[a][b] + noise[b][a]);
            noise[a][b] = v;
            noise[b][a] = v;
        }
    }
    kb.max_training_distance = z.iter().map(|zi| kb.centre_distance(*zi)).fold(0.0, f64::max);
    let mut weights = [[0.0; OUTPUTS]; MAX_TERMS];
    let mut factor = identity_packed(p);
    for (a, &ka) in retained.iter().enumerate() {
        for j in 0..3 {
            weights[ka][j] = s.beta[(a, j)];
        }
        for (b, &kb_) in retained.iter().enumerate().take(a + 1) {
            factor[packed_index(ka, kb_)] = s.l[(a, b)];
        }
    }
    let undetermined: Vec<usize> = (0..p).filter(|k| !retained.contains(k)).collect();
    let model = BasisModel {
        input,
        basis: Basis::Kernel(kb),
        output: Output::Observed,
        weights,
        precision_factor: factor,
        noise,
        undetermined: undetermined.iter().fold(0u64, |mm, &k| mm | (1 << k)),
        compresses: section.has_springs(),
        domain: domain_of(counts),
        max_training_leverage: s.leverage.iter().cloned().fold(0.0, f64::max),
        clamp,
    };
    let info = FitInfo {
        family: name.to_string(),
        rows: n,
        terms: p,
        rank: r_,
        condition_number: condition(&rr),
        undetermined,
        effective_parameters: s.leverage.iter().sum(),
        penalty: None,
        kernel: Some(hyper),
        leverage: s.leverage,
        residuals,
    };
    Ok(Fitted { model, info })
}
