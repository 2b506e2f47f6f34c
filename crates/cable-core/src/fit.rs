//! Fitting the count models to calibration data, without allocation.
//!
//! * [`PlanarFit`]: the slopes through the origin of listings D.1-D.3 (MATLAB's
//!   `fit(x, y, 'a*x')`), streamed one row at a time.
//! * [`Poly27Fit`]: ordinary least squares for the 27-term model of eq. 5.38. The thesis
//!   fitted it iteratively from random starting values (listing D.6); the model is linear
//!   in its coefficients, so least squares gives the global optimum directly.
//!
//! The least-squares fit streams the rows through Givens rotations into a 27x27
//! triangular factor (never forming the normal equations, which would square the
//! condition number), with counts scaled to \[-1, 1\] per channel and design columns
//! scaled to unit norm. A singular value decomposition of the scaled factor gives the
//! rank, the condition number and the null space: a monomial whose unit vector has a
//! component in the null space cannot be determined from the data (for the thesis'
//! middle-section data, every monomial containing s1 s2 s3, since no row moves all three
//! tendons). Such monomials are reported and their coefficients set to 0; the rest are
//! fitted by least squares restricted to the determined monomials, which is then of full
//! rank.

use crate::real::math;
use core::fmt;

use crate::dense::{givens_add_row, jacobi_svd};
use crate::model::{poly27_exponents, poly27_monomials, CountDomain, PlanarModel, Poly27, POLY27_TERMS};
use crate::section::Section;
use crate::Real;

const N: usize = POLY27_TERMS;
const AUG: usize = POLY27_TERMS + 4;

/// Why a fit failed. Row and column indices are 0-based.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum FitError {
    /// There were no rows.
    NoRows,
    /// `counts` and `targets` have different lengths.
    LengthMismatch,
    /// A count was NaN or infinite.
    NonFiniteCount {
        /// Row index.
        row: usize,
        /// Channel 0..3.
        channel: usize,
    },
    /// A target (c, l1, l2, l3) was NaN or infinite.
    NonFiniteTarget {
        /// Row index.
        row: usize,
        /// Output 0..4 (c, l1, l2, l3).
        output: usize,
    },
    /// A planar row had a non-finite or negative value, or the counts were all zero.
    DegeneratePlanarData {
        /// Row index, or `usize::MAX` when the data as a whole is degenerate.
        row: usize,
    },
    /// The rows determine none of the model's monomials (too few rows, or counts that do
    /// not vary): there is no model to report.
    NothingDetermined {
        /// Rows given.
        rows: usize,
    },
}

impl fmt::Display for FitError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            FitError::NoRows => f.write_str("no data rows to fit"),
            FitError::LengthMismatch => f.write_str("counts and targets have different numbers of rows"),
            FitError::NonFiniteCount { row, channel } => {
                write!(f, "row {row}: count sigma{} is not finite", channel + 1)
            }
            FitError::NonFiniteTarget { row, output } => {
                write!(
                    f,
                    "row {row}: target {} is not finite",
                    ["c", "l1", "l2", "l3"][*output]
                )
            }
            FitError::DegeneratePlanarData { row } if *row == usize::MAX => {
                f.write_str("planar data has no non-zero counts")
            }
            FitError::DegeneratePlanarData { row } => write!(f, "row {row}: invalid planar data"),
            FitError::NothingDetermined { rows } => write!(
                f,
                "the {rows} row(s) determine none of the 27 monomials of eq. 5.38 (too few rows, or \
                 counts that do not vary)"
            ),
        }
    }
}

/// Whether any count channel takes more than one value over the rows. Rows that all
/// share one configuration (all-zero counts included) determine no dependence of the
/// outputs on the counts, so every fit of the workspace refuses them
/// ([`FitError::NothingDetermined`]).
pub fn counts_vary<T: Real>(counts: &[[T; 3]]) -> bool {
    match counts.first() {
        None => false,
        Some(first) => counts.iter().any(|c| (0..3).any(|ch| c[ch] != first[ch])),
    }
}

/// The largest weight a determined column's unit vector may have in the numerical null
/// space of the design ([`determined_columns`]).
pub const NULL_SPACE_WEIGHT_TOLERANCE: f64 = 1e-6;

/// The rank rule of every least-squares fit of the workspace ([`Poly27Fit`] here, the
/// model families of `cable-calib`), so that two fits of the same 27-term model (eq. 5.38)
/// agree about which monomials the data determine.
///
/// The input is a singular value decomposition of the column-normalised design (n rows,
/// p columns, any factor with the same right singular vectors and singular values, e.g.
/// the triangular factor of a QR): `singular_values[j]` and `right_vector(j, k)`, component
/// k of right singular vector j, for j, k in 0..p, and the design's column norms
/// (`column_norms.len()` = p, zero for a column that is zero). A singular value is zero
/// when it is at most sigma_max eps max(n, p); column k is undetermined when it is zero or
/// when its unit vector has a weight sum_j v_jk² over the zero singular values above
/// [`NULL_SPACE_WEIGHT_TOLERANCE`]. For the thesis' middle-section data these are the
/// eight monomials containing s1 s2 s3.
///
/// Writes `determined[k]` for k in 0..p (`determined` must have at least p entries) and
/// returns how many columns are determined.
pub fn determined_columns<T: Real>(
    singular_values: &[T],
    right_vector: impl Fn(usize, usize) -> T,
    column_norms: &[T],
    rows: usize,
    determined: &mut [bool],
) -> usize {
    let p = column_norms.len();
    let smax = singular_values.iter().fold(T::zero(), |m, &s| m.max(s));
    let tol = smax * T::EPSILON * T::lit(rows.max(p) as f64);
    let mut count = 0;
    for k in 0..p {
        let mut weight = T::zero();
        for (j, &s) in singular_values.iter().enumerate() {
            if s <= tol {
                let v = right_vector(j, k);
                weight += v * v;
            }
        }
        determined[k] = column_norms[k] != T::zero() && !(weight > T::lit(NULL_SPACE_WEIGHT_TOLERANCE));
        count += usize::from(determined[k]);
    }
    count
}

/// Streaming fit of the planar slopes of listings D.1-D.3.
///
/// For each row (count sigma, bending angle phi >= 0, arc length s) of a single-tendon
/// bend, the modeled length change is dl = -3 phi r / 2 (from eq. 5.7) and the
/// compression c = s - L0 - dl/3 (eq. 5.12). The slopes through the origin are
/// m = sum(sigma dl) / sum(sigma²) and n = sum(sigma c) / sum(sigma²).
#[derive(Debug, Clone, Copy)]
pub struct PlanarFit<T: Real> {
    length: T,
    tendon_radius: T,
    sxx: T,
    sxl: T,
    sxc: T,
    rows: usize,
}

impl<T: Real> PlanarFit<T> {
    /// A fit for a section with relaxed length L0 and tendon radius r.
    pub fn new(section: &Section<T>) -> Self {
        Self {
            length: section.length(),
            tendon_radius: section.tendon_radius(),
            sxx: T::zero(),
            sxl: T::zero(),
            sxc: T::zero(),
            rows: 0,
        }
    }

    /// The modeled length change and compression of one planar measurement.
    pub fn targets(&self, bending_angle: T, arc_length: T) -> (T, T) {
        let dl = -T::lit(1.5) * bending_angle * self.tendon_radius;
        (dl, arc_length - self.length - dl / T::lit(3.0))
    }

    /// Adds one measurement: count, bending angle (rad), arc length (m).
    pub fn push(&mut self, count: T, bending_angle: T, arc_length: T) -> Result<(), FitError> {
        let row = self.rows;
        if !(count.is_finite() && bending_angle.is_finite() && arc_length.is_finite()) || count < T::zero() {
            return Err(FitError::DegeneratePlanarData { row });
        }
        let (dl, c) = self.targets(bending_angle, arc_length);
        self.sxx += count * count;
        self.sxl += count * dl;
        self.sxc += count * c;
        self.rows += 1;
        Ok(())
    }

    /// Number of rows pushed.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The fitted slopes.
    pub fn finish(&self) -> Result<PlanarModel<T>, FitError> {
        if self.rows == 0 {
            return Err(FitError::NoRows);
        }
        if !(self.sxx > T::zero()) {
            return Err(FitError::DegeneratePlanarData { row: usize::MAX });
        }
        Ok(PlanarModel {
            m: self.sxl / self.sxx,
            n: self.sxc / self.sxx,
        })
    }
}

/// The result of a least-squares fit of the 27-term model, with what is needed for
/// diagnostics (leverage, leave-one-out predictions) afterwards.
#[derive(Debug, Clone)]
pub struct Poly27Fit<T: Real> {
    /// The fitted model (coefficients for raw counts; undetermined ones are 0).
    pub model: Poly27<T>,
    /// Number of rows fitted.
    pub rows: usize,
    /// Numerical rank of the design (27 when every monomial is determined).
    pub rank: usize,
    /// 2-norm condition number of the column-scaled design restricted to the determined
    /// monomials.
    pub condition_number: T,
    /// Bit k set when monomial k (0-based, Appendix C order) is undetermined by the data.
    pub undetermined: u32,
    /// Root-mean-square residual per output (c, l1, l2, l3), metres.
    pub rms: [T; 4],
    scale: [T; 3],
    column_norm: [T; N],
    v: [[T; N]; N],
    sigma: [T; N],
    retained: [bool; N],
}

impl<T: Real> Poly27Fit<T> {
    /// Fits the model to `counts` (sigma1..3 per row) and `targets` (c, l1, l2, l3 per
    /// row, metres).
    pub fn fit(counts: &[[T; 3]], targets: &[[T; 4]]) -> Result<Self, FitError> {
        if counts.len() != targets.len() {
            return Err(FitError::LengthMismatch);
        }
        if counts.is_empty() {
            return Err(FitError::NoRows);
        }
        // Pass 1: validation, ranges, activity patterns.
        let inf = T::one() / T::zero();
        let mut range = [[inf, -inf]; 3];
        let mut patterns = 0u8;
        for (row, (c, y)) in counts.iter().zip(targets).enumerate() {
            for ch in 0..3 {
                if !c[ch].is_finite() {
                    return Err(FitError::NonFiniteCount { row, channel: ch });
                }
                range[ch][0] = range[ch][0].min(c[ch]);
                range[ch][1] = range[ch][1].max(c[ch]);
            }
            for (o, v) in y.iter().enumerate() {
                if !v.is_finite() {
                    return Err(FitError::NonFiniteTarget { row, output: o });
                }
            }
            patterns |= 1 << CountDomain::pattern(*c);
        }
        if !counts_vary(counts) {
            // all rows at one configuration (all zero included): the constant alone would
            // be "determined", which is no model of the counts
            return Err(FitError::NothingDetermined { rows: counts.len() });
        }
        let mut scale = [T::one(); 3];
        for ch in 0..3 {
            let m = range[ch][0].abs().max(range[ch][1].abs());
            if m > T::zero() {
                scale[ch] = m;
            }
        }

        // Pass 2: Givens QR of the augmented scaled design [X | Y].
        let mut r = [[T::zero(); AUG]; N];
        let mut tail_ss = [T::zero(); 4];
        for (c, y) in counts.iter().zip(targets) {
            let mono = poly27_monomials([c[0] / scale[0], c[1] / scale[1], c[2] / scale[2]]);
            let mut x = [T::zero(); AUG];
            x[..N].copy_from_slice(&mono);
            x[N..].copy_from_slice(y);
            givens_add_row(&mut r, &mut x);
            for o in 0..4 {
                tail_ss[o] += x[N + o] * x[N + o];
            }
        }

        // Column norms of the design (Q is orthogonal) and the unit-column factor.
        let mut column_norm = [T::zero(); N];
        let mut cols = [[T::zero(); N]; N];
        for j in 0..N {
            let norm = math::sqrt((0..N).fold(T::zero(), |acc, i| acc + r[i][j] * r[i][j]));
            column_norm[j] = norm;
            if norm > T::zero() {
                for i in 0..N {
                    cols[j][i] = r[i][j] / norm;
                }
            }
        }
        let rows = counts.len();
        let tol_factor = T::EPSILON * T::lit(rows.max(N) as f64);

        // Null space of the scaled design: which monomials are undetermined.
        let full = jacobi_svd(cols);
        let mut retained = [true; N];
        determined_columns(
            &full.sigma,
            |j, k| full.v[j][k],
            &column_norm,
            rows,
            &mut retained,
        );
        let undetermined = (0..N).filter(|&k| !retained[k]).fold(0u32, |m, k| m | (1 << k));
        if !retained.contains(&true) {
            return Err(FitError::NothingDetermined { rows: counts.len() });
        }

        // Least squares restricted to the determined monomials.
        let mut cols_d = cols;
        for k in 0..N {
            if !retained[k] {
                cols_d[k] = [T::zero(); N];
            }
        }
        let svd = jacobi_svd(cols_d);
        let smax_d = svd.sigma.iter().fold(T::zero(), |m, &s| m.max(s));
        let tol_d = smax_d * tol_factor;
        let mut rank = 0;
        let mut smin_d = inf;
        let mut sigma = svd.sigma;
        for s in sigma.iter_mut() {
            if *s > tol_d {
                rank += 1;
                smin_d = smin_d.min(*s);
            } else {
                *s = T::zero();
            }
        }
        let condition_number = if rank > 0 { smax_d / smin_d } else { inf };

        let mut coefficients = [[T::zero(); 4]; N];
        let mut rms = [T::zero(); 4];
        for o in 0..4 {
            let b: [T; N] = core::array::from_fn(|i| r[i][N + o]);
            // beta_s = sum_j v_j (us_j . b) / sigma_j²
            let mut beta = [T::zero(); N];
            for j in 0..N {
                if sigma[j] == T::zero() {
                    continue;
                }
                let proj = (0..N).fold(T::zero(), |acc, i| acc + svd.us[j][i] * b[i]) / (sigma[j] * sigma[j]);
                for k in 0..N {
                    beta[k] += svd.v[j][k] * proj;
                }
            }
            // residual inside the factor's rows: |b - A_D beta|²
            let mut inner = T::zero();
            for i in 0..N {
                let fitted = (0..N).fold(T::zero(), |acc, k| acc + cols_d[k][i] * beta[k]);
                let d = b[i] - fitted;
                inner += d * d;
            }
            rms[o] = math::sqrt((tail_ss[o] + inner) / T::lit(rows as f64));
            for k in 0..N {
                if retained[k] {
                    let [p1, p2, p3] = poly27_exponents(k);
                    let mono_scale = powi(scale[0], p1) * powi(scale[1], p2) * powi(scale[2], p3);
                    coefficients[k][o] = beta[k] / column_norm[k] / mono_scale;
                }
            }
        }
        Ok(Self {
            model: Poly27 {
                coefficients,
                domain: CountDomain { range, patterns },
            },
            rows,
            rank,
            condition_number,
            undetermined,
            rms,
            scale,
            column_norm,
            v: svd.v,
            sigma,
            retained,
        })
    }

    /// Whether monomial k (0-based) is undetermined by the data.
    pub fn is_undetermined(&self, k: usize) -> bool {
        k < N && self.undetermined & (1 << k) != 0
    }

    /// The exponent triples of the undetermined monomials, in Appendix C order.
    pub fn undetermined_exponents(&self) -> impl Iterator<Item = [u8; 3]> + '_ {
        (0..N).filter(|&k| self.is_undetermined(k)).map(poly27_exponents)
    }

    /// The leverage (hat value) of a row with these counts: h = x^T (X^T X)^+ x over the
    /// determined monomials. For a training row, 0 <= h <= 1; near 1 the row alone fixes
    /// part of the fit.
    pub fn leverage(&self, counts: [T; 3]) -> T {
        let mono = poly27_monomials([
            counts[0] / self.scale[0],
            counts[1] / self.scale[1],
            counts[2] / self.scale[2],
        ]);
        let x: [T; N] = core::array::from_fn(|k| {
            if self.retained[k] {
                mono[k] / self.column_norm[k]
            } else {
                T::zero()
            }
        });
        let mut h = T::zero();
        for j in 0..N {
            if self.sigma[j] == T::zero() {
                continue;
            }
            let p = (0..N).fold(T::zero(), |acc, k| acc + self.v[j][k] * x[k]) / self.sigma[j];
            h += p * p;
        }
        h
    }

    /// The leave-one-out prediction for a *training* row: what the model fitted without
    /// that row predicts for it, from the closed form y - e / (1 - h) with residual e and
    /// leverage h. `None` when h is 1 to rounding (no other row constrains the fit there).
    pub fn loo_prediction(&self, counts: [T; 3], target: [T; 4]) -> Option<[T; 4]> {
        let h = self.leverage(counts);
        let denom = T::one() - h;
        if !(denom > T::lit(1e-9)) {
            return None;
        }
        let p = self.model.evaluate(counts);
        let fitted = [p.compression, p.modeled[0], p.modeled[1], p.modeled[2]];
        Some(core::array::from_fn(|o| {
            target[o] - (target[o] - fitted[o]) / denom
        }))
    }
}

impl core::error::Error for FitError {}

fn powi<T: Real>(x: T, p: u8) -> T {
    match p {
        0 => T::one(),
        1 => x,
        _ => x * x,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 11) as f64) / ((1u64 << 53) as f64)
    }

    /// The rank rule on the SVD of a design with a zero fourth column: first with a
    /// third column that is a combination of the first two (null vector
    /// (1, 1, -sqrt 2, 0) / 2, a singular value at rounding level), so all four are
    /// undetermined; then with three independent columns.
    #[test]
    fn rank_rule_flags_null_space_and_zero_columns() {
        let h = core::f64::consts::FRAC_1_SQRT_2;
        let norms = [1.0, 1.0, 1.0, 0.0];
        let mut det = [true; 4];
        let dependent = [
            [h, -h, 0.0, 0.0],
            [0.5, 0.5, h, 0.0],
            [0.5, 0.5, -h, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let sigma = [1.7, 1.0, 1e-17, 0.0];
        assert_eq!(
            determined_columns(&sigma, |j, k| dependent[j][k], &norms, 10, &mut det),
            0
        );
        assert_eq!(det, [false; 4]);
        let independent = [
            [h, h, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [h, -h, 0.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let sigma = [1.7, 1.0, 0.6, 0.0];
        assert_eq!(
            determined_columns(&sigma, |j, k| independent[j][k], &norms, 10, &mut det),
            3
        );
        assert_eq!(det, [true, true, true, false]);
    }

    #[test]
    fn recovers_known_coefficients_exactly() {
        let mut st = 7u64;
        let mut truth = [[0.0f64; 4]; N];
        // each term contributes about 1e-3 m at counts of 60
        let term_scale = |k: usize| 1e-3 / 60f64.powi(poly27_exponents(k).iter().map(|&p| p as i32).sum());
        for (k, row) in truth.iter_mut().enumerate() {
            for v in row.iter_mut() {
                *v = (lcg(&mut st) - 0.5) * term_scale(k);
            }
        }
        let model = Poly27 {
            coefficients: truth,
            domain: CountDomain::unbounded(),
        };
        let mut counts = [[0.0; 3]; 80];
        let mut targets = [[0.0; 4]; 80];
        for i in 0..80 {
            counts[i] = [
                (lcg(&mut st) * 60.0).round(),
                (lcg(&mut st) * 60.0).round(),
                (lcg(&mut st) * 60.0).round(),
            ];
            let a = model.evaluate(counts[i]);
            targets[i] = [a.compression, a.modeled[0], a.modeled[1], a.modeled[2]];
        }
        let fit = Poly27Fit::fit(&counts, &targets).unwrap();
        assert_eq!(fit.rank, 27);
        assert_eq!(fit.undetermined, 0);
        for k in 0..N {
            for o in 0..4 {
                let err = (fit.model.coefficients[k][o] - truth[k][o]).abs() / term_scale(k);
                assert!(err < 1e-9, "{k} {o}: {err}");
            }
        }
        assert!(fit.rms.iter().all(|&r| r < 1e-15));
    }

    #[test]
    fn zero_columns_are_undetermined() {
        // no row has all three counts non-zero: the 8 monomials with s1 s2 s3 vanish
        let mut counts = [[0.0f64; 3]; 60];
        let mut targets = [[0.0f64; 4]; 60];
        let mut st = 3u64;
        for i in 0..60 {
            let off = i % 3;
            let mut c = [0.0; 3];
            c[off] = (lcg(&mut st) * 50.0).round() + 1.0;
            c[(off + 1) % 3] = (lcg(&mut st) * 50.0).round();
            counts[i] = c;
            targets[i] = [-1e-4 * c[0], 1e-5 * c[1], -2e-5 * c[2] * c[0], 3e-7 * c[1] * c[1]];
        }
        let fit = Poly27Fit::fit(&counts, &targets).unwrap();
        assert_eq!(fit.rank, 19);
        let und: [[u8; 3]; 8] = core::array::from_fn(|i| fit.undetermined_exponents().nth(i).unwrap());
        assert!(und.iter().all(|e| e.iter().all(|&p| p >= 1)));
        for k in 0..N {
            if fit.is_undetermined(k) {
                assert_eq!(fit.model.coefficients[k], [0.0; 4]);
            }
        }
        assert!(fit.rms.iter().all(|&r| r < 1e-14), "{:?}", fit.rms);
    }

    #[test]
    fn bad_input_is_named() {
        let c = [[0.0f64, 1.0, f64::NAN]];
        let t = [[0.0f64; 4]];
        assert_eq!(
            Poly27Fit::fit(&c, &t).unwrap_err(),
            FitError::NonFiniteCount { row: 0, channel: 2 }
        );
        assert_eq!(Poly27Fit::<f64>::fit(&[], &[]).unwrap_err(), FitError::NoRows);
        let t2 = [[0.0, f64::INFINITY, 0.0, 0.0]];
        assert_eq!(
            Poly27Fit::fit(&[[1.0, 1.0, 1.0]], &t2).unwrap_err(),
            FitError::NonFiniteTarget { row: 0, output: 1 }
        );
        // one row, or many rows of the same counts, determine no single monomial
        let one = [[10.0, 0.0, 0.0]];
        let t1 = [[0.0, -1e-3, 0.0, 0.0]];
        assert_eq!(
            Poly27Fit::fit(&one, &t1).unwrap_err(),
            FitError::NothingDetermined { rows: 1 }
        );
        // all-zero counts: the constant column alone is non-zero, but that is no model
        assert!(!counts_vary(&[[0.0; 3]; 10]));
        assert!(counts_vary(&[[0.0; 3], [0.0, 0.0, 1.0]]));
        assert_eq!(
            Poly27Fit::fit(&[[0.0; 3]; 10], &[[0.0, -1e-3, 0.0, 0.0]; 10]).unwrap_err(),
            FitError::NothingDetermined { rows: 10 }
        );
        let same = [[10.0, 5.0, 0.0]; 30];
        assert_eq!(
            Poly27Fit::fit(&same, &[[0.0; 4]; 30]).unwrap_err(),
            FitError::NothingDetermined { rows: 30 }
        );
    }
}
