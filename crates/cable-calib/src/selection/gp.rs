//! The kernel family: a Gaussian process with an ARD squared-exponential kernel, a flat
//! linear trend and one kernel shared by the three outputs (their covariance Sigma is
//! profiled out, so the fit does not depend on how the outputs are parameterised),
//! hyperparameters by maximum marginal likelihood with a broad log-normal hyperprior;
//! then stored in the fixed-capacity "subset of regressors" form of
//! [`crate::family::KernelBasis`].
//!
//! Model: Y = H B + F, vec F ~ N(0, Sigma (x) (K + I)), K_ij = s2 exp(-|(z_i - z_j)/ell|²/2),
//! flat prior on the trend B, H = (1, z1, z2, z3). With Sigma profiled out the restricted
//! negative log likelihood is
//! (n - q)/2 log det(Y^T P Y / (n - q)) + m/2 (log det(K + I) + log det(H^T (K + I)^-1 H)),
//! P = (K + I)^-1 - (K + I)^-1 H (H^T (K + I)^-1 H)^-1 H^T (K + I)^-1.

use std::f64::consts::LN_2;

use nalgebra::{Cholesky, DMatrix, Dyn};

/// Centre of the log-normal hyperprior: log length scales (z units, z in \[0, 1\]) and log
/// signal standard deviation (relative to the noise).
pub const PRIOR_MEAN: [f64; 4] = [-LN_2, -LN_2, -LN_2, LN_2];
/// Standard deviation of the hyperprior on each log-hyperparameter.
pub const PRIOR_SD: f64 = 2.5;

/// Fitted kernel hyperparameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KernelHyper {
    /// Length scales in z units.
    pub length_scales: [f64; 3],
    /// Signal variance relative to the noise variance.
    pub signal_variance: f64,
    /// The objective at the optimum (negative log restricted likelihood plus hyperprior).
    pub objective: f64,
    /// Optimiser iterations.
    pub iterations: usize,
    /// Log-parameters (log ell1..3, log signal sd), for warm starts.
    pub theta: [f64; 4],
}

/// The kernel matrix without noise.
fn kernel(z: &[[f64; 3]], theta: &[f64; 4]) -> DMatrix<f64> {
    let n = z.len();
    let inv: [f64; 3] = std::array::from_fn(|d| (-theta[d]).exp());
    let s2 = (2.0 * theta[3]).exp();
    let mut k = DMatrix::zeros(n, n);
    for i in 0..n {
        for j in 0..=i {
            let mut acc = 0.0;
            for d in 0..3 {
                let t = (z[i][d] - z[j][d]) * inv[d];
                acc += t * t;
            }
            let v = s2 * (-0.5 * acc).exp();
            k[(i, j)] = v;
            k[(j, i)] = v;
        }
    }
    k
}

/// The trend design: 1 and the channels listed in `trend`.
pub fn trend_design(z: &[[f64; 3]], trend: &[bool; 3]) -> DMatrix<f64> {
    let cols: Vec<usize> = (0..3).filter(|&d| trend[d]).collect();
    DMatrix::from_fn(z.len(), 1 + cols.len(), |i, c| {
        if c == 0 {
            1.0
        } else {
            z[i][cols[c - 1]]
        }
    })
}

/// Objective and gradient with respect to theta.
pub fn objective(
    z: &[[f64; 3]],
    y: &[[f64; 3]],
    trend: &[bool; 3],
    theta: &[f64; 4],
) -> Option<(f64, [f64; 4])> {
    let n = z.len();
    let m = 3.0;
    let kse = kernel(z, theta);
    let mut k = kse.clone();
    for i in 0..n {
        k[(i, i)] += 1.0;
    }
    let l = Cholesky::new(k)?;
    let ki = l.inverse();
    let h = trend_design(z, trend);
    let q = h.ncols();
    if n <= q + 1 {
        return None;
    }
    let kih = &ki * &h;
    let ah = h.tr_mul(&kih);
    let lah = Cholesky::new(ah)?;
    // P = Ki - KiH Ah^-1 KiH^T
    let t = lah.solve(&kih.transpose()); // q x n
    let p = ki - &kih * t;
    let ym = DMatrix::from_fn(n, 3, |i, j| y[i][j]);
    let py = &p * &ym;
    let g = ym.tr_mul(&py);
    let neff = (n - q) as f64;
    let s = DMatrix::from_fn(3, 3, |i, j| 0.5 * (g[(i, j)] + g[(j, i)]) / neff);
    let ls = Cholesky::new(s)?;
    let si = ls.inverse();
    let mut f = 0.5 * neff * log_det(&ls) + 0.5 * m * (log_det(&l) + log_det(&lah));
    // W = m/2 P - 1/2 PY S^-1 PY^T ; grad_k = sum(W .* dK_k)
    let pys = &py * &si;
    let mut w = p;
    for i in 0..n {
        for j in 0..n {
            let mut acc = 0.0;
            for c in 0..3 {
                acc += pys[(i, c)] * py[(j, c)];
            }
            w[(i, j)] = 0.5 * m * w[(i, j)] - 0.5 * acc;
        }
    }
    let inv: [f64; 3] = std::array::from_fn(|d| (-theta[d]).exp());
    let mut grad = [0.0; 4];
    for i in 0..n {
        for j in 0..=i {
            // symmetric: off-diagonal pairs count twice
            let wk = w[(i, j)] * kse[(i, j)] * if i == j { 1.0 } else { 2.0 };
            if wk == 0.0 {
                continue;
            }
            for d in 0..3 {
                let t = (z[i][d] - z[j][d]) * inv[d];
                grad[d] += wk * t * t;
            }
            grad[3] += 2.0 * wk;
        }
    }
    for d in 0..4 {
        let u = theta[d] - PRIOR_MEAN[d];
        f += 0.5 * u * u / (PRIOR_SD * PRIOR_SD);
        grad[d] += u / (PRIOR_SD * PRIOR_SD);
    }
    if !f.is_finite() || grad.iter().any(|g| !g.is_finite()) {
        return None;
    }
    Some((f, grad))
}

/// log det A from the Cholesky factorisation of A: 2 sum log L_ii.
fn log_det(c: &Cholesky<f64, Dyn>) -> f64 {
    2.0 * c.l_dirty().diagonal().iter().map(|d| d.ln()).sum::<f64>()
}

/// Minimises `f` by BFGS with a backtracking line search. Returns (x, f(x), iterations);
/// `None` when `f` fails at `x0` or the [`super::progress`] scope asks to stop. The
/// four log-hyperparameters of the kernel family; [`bfgs_n`] for any dimension.
pub fn bfgs(
    mut f: impl FnMut(&[f64; 4]) -> Option<(f64, [f64; 4])>,
    x0: [f64; 4],
    max_iter: usize,
) -> Option<([f64; 4], f64, usize)> {
    let (x, fx, it) = bfgs_n(
        |x: &[f64]| {
            let (v, g) = f(&std::array::from_fn(|i| x[i]))?;
            Some((v, g.to_vec()))
        },
        &x0,
        max_iter,
    )?;
    Some((std::array::from_fn(|i| x[i]), fx, it))
}

/// [`bfgs`] in any dimension: minimises `f` (value and gradient) from `x0`, each step
/// capped at 2 units of every coordinate (log-parameters), stopping when the largest
/// gradient component is below 1e-6 (1 + |f|), when a step no longer lowers `f`, or after
/// `max_iter` iterations. Returns (x, f(x), iterations); `None` when `f` fails at `x0` or
/// the [`super::progress`] scope asks to stop.
pub fn bfgs_n(
    mut f: impl FnMut(&[f64]) -> Option<(f64, Vec<f64>)>,
    x0: &[f64],
    max_iter: usize,
) -> Option<(Vec<f64>, f64, usize)> {
    let n = x0.len();
    let identity = |scale: f64| -> Vec<Vec<f64>> {
        (0..n)
            .map(|i| (0..n).map(|j| if i == j { scale } else { 0.0 }).collect())
            .collect()
    };
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let (mut fx, mut g) = f(x0)?;
    let mut x = x0.to_vec();
    let mut hinv = identity(1.0);
    let mut first = true;
    for it in 0..max_iter {
        if super::progress::cancelled() {
            return None;
        }
        let gmax = g.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        if gmax < 1e-6 * (1.0 + fx.abs()) {
            return Some((x, fx, it));
        }
        let mut dir: Vec<f64> = hinv.iter().map(|r| -dot(r, &g)).collect();
        let mut slope = dot(&dir, &g);
        if slope >= 0.0 {
            // not a descent direction: restart from steepest descent
            hinv = identity(1.0);
            dir = g.iter().map(|v| -v).collect();
            slope = -dot(&g, &g);
        }
        // cap the step at 2 units of log-parameter
        let dnorm = dir.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        let mut step = if dnorm > 2.0 { 2.0 / dnorm } else { 1.0 };
        let mut accepted = None;
        for _ in 0..40 {
            let xn: Vec<f64> = x.iter().zip(&dir).map(|(a, d)| a + step * d).collect();
            if let Some((fnew, gnew)) = f(&xn) {
                if fnew <= fx + 1e-4 * step * slope {
                    accepted = Some((xn, fnew, gnew));
                    break;
                }
            }
            step *= 0.5;
        }
        let Some((xn, fnew, gnew)) = accepted else {
            return Some((x, fx, it));
        };
        let s: Vec<f64> = xn.iter().zip(&x).map(|(a, b)| a - b).collect();
        let yv: Vec<f64> = gnew.iter().zip(&g).map(|(a, b)| a - b).collect();
        let sy = dot(&s, &yv);
        let converged = (fx - fnew).abs() < 1e-12 * (1.0 + fx.abs());
        x = xn;
        let fold = fx;
        fx = fnew;
        g = gnew;
        if sy > 1e-12 {
            if first {
                hinv = identity(sy / dot(&yv, &yv));
                first = false;
            }
            let rho = 1.0 / sy;
            let hy: Vec<f64> = hinv.iter().map(|r| dot(r, &yv)).collect();
            let yhy = dot(&yv, &hy);
            for i in 0..n {
                for j in 0..n {
                    hinv[i][j] +=
                        -rho * (hy[i] * s[j] + s[i] * hy[j]) + (rho * rho * yhy + rho) * s[i] * s[j];
                }
            }
        }
        if converged && (fold - fx).abs() < 1e-12 * (1.0 + fx.abs()) && it > 0 {
            return Some((x, fx, it + 1));
        }
    }
    Some((x, fx, max_iter))
}

/// Fits the hyperparameters by the search [`Search::for_rows`] picks. Without a warm
/// start, two data-independent starting points are tried and the better optimum kept.
pub fn fit_hyper(
    z: &[[f64; 3]],
    y: &[[f64; 3]],
    trend: &[bool; 3],
    warm: Option<[f64; 4]>,
) -> Option<KernelHyper> {
    fit_hyper_with(z, y, trend, warm, Search::for_rows(z.len()))
}

/// [`fit_hyper`] with the search given.
pub fn fit_hyper_with(
    z: &[[f64; 3]],
    y: &[[f64; 3]],
    trend: &[bool; 3],
    warm: Option<[f64; 4]>,
    search: Search,
) -> Option<KernelHyper> {
    let starts: Vec<[f64; 4]> = match warm {
        Some(w) => vec![w],
        None => vec![PRIOR_MEAN, [-1.6, -1.6, -1.6, 0.0]],
    };
    let centres: Vec<[f64; 3]> = match search {
        Search::Exact => Vec::new(),
        Search::Inducing(m) => farthest_points(z, m).iter().map(|&i| z[i]).collect(),
    };
    let f = |t: &[f64; 4]| match search {
        Search::Exact => objective(z, y, trend, t),
        Search::Inducing(_) => objective_inducing_gradient(z, y, trend, t, &centres),
    };
    let mut best: Option<([f64; 4], f64, usize)> = None;
    for s in starts {
        if let Some(r) = bfgs(f, s, 200) {
            if best.as_ref().is_none_or(|b| r.1 < b.1) {
                best = Some(r);
            }
        }
    }
    let (theta, fx, it) = best?;
    Some(KernelHyper {
        length_scales: std::array::from_fn(|d| theta[d].exp()),
        signal_variance: (2.0 * theta[3]).exp(),
        objective: fx,
        iterations: it,
        theta,
    })
}

/// Greedy pivoted Cholesky of the kernel matrix: indices of up to `max` training inputs
/// that span it best; stops early once the largest residual variance is below
/// 1e-8 of the signal variance. The kernel columns are computed as the pivots need
/// them: O(n max²) time and O(n max) memory, never the n x n matrix.
pub fn select_centres(z: &[[f64; 3]], hyper: &KernelHyper, max: usize) -> Vec<usize> {
    let n = z.len();
    let inv: [f64; 3] = std::array::from_fn(|d| (-hyper.theta[d]).exp());
    let s2 = (2.0 * hyper.theta[3]).exp();
    let k = |r: usize, i: usize| {
        let mut acc = 0.0;
        for d in 0..3 {
            let t = (z[r][d] - z[i][d]) * inv[d];
            acc += t * t;
        }
        s2 * (-0.5 * acc).exp()
    };
    let mut d: Vec<f64> = (0..n).map(|i| k(i, i)).collect();
    let mut l: Vec<Vec<f64>> = Vec::new();
    let mut piv = Vec::new();
    let tol = 1e-8 * hyper.signal_variance;
    while piv.len() < max.min(n) {
        let (i, &di) = d
            .iter()
            .enumerate()
            .filter(|(i, _)| !piv.contains(i))
            .max_by(|a, b| a.1.total_cmp(b.1))
            .expect("candidates remain");
        if di <= tol {
            break;
        }
        let col: Vec<f64> = (0..n)
            .map(|r| {
                let mut v = k(r, i);
                for c in &l {
                    v -= c[r] * c[i];
                }
                v / di.sqrt()
            })
            .collect();
        for r in 0..n {
            d[r] = (d[r] - col[r] * col[r]).max(0.0);
        }
        piv.push(i);
        l.push(col);
    }
    piv
}

/// Training sets up to this many rows get the exact hyperparameter search
/// ([`objective`], O(n³) per evaluation); larger ones the inducing-point search
/// ([`objective_inducing`], O(n m²)). The thesis' data sets (124 and 196 rows) and
/// their folds are well below it, so their fits (and the shipped calibrations) are
/// those of the exact search.
pub const EXACT_SEARCH_MAX_ROWS: usize = 500;

/// Inducing inputs of the approximate search: more than the stored model's
/// [`crate::family::MAX_CENTRES`], so the likelihood sees the data at a finer scale
/// than the model keeps.
pub const SEARCH_CENTRES: usize = 96;

/// How the hyperparameters are searched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Search {
    /// The restricted likelihood of the full Gaussian process ([`objective`]).
    Exact,
    /// The restricted likelihood of the subset-of-regressors (deterministic training
    /// conditional) approximation with this many inducing inputs chosen from the data
    /// by [`farthest_points`] ([`objective_inducing`]).
    Inducing(usize),
}

impl Search {
    /// [`Search::Exact`] up to [`EXACT_SEARCH_MAX_ROWS`] rows, else
    /// [`Search::Inducing`] with [`SEARCH_CENTRES`].
    pub fn for_rows(n: usize) -> Search {
        if n <= EXACT_SEARCH_MAX_ROWS {
            Search::Exact
        } else {
            Search::Inducing(SEARCH_CENTRES)
        }
    }
}

/// Greedy farthest-point selection of up to `m` rows of `z`: first the row nearest the
/// mean, then repeatedly the row farthest (Euclidean, z units) from all chosen; stops
/// early when every row coincides with a chosen one. O(n m).
pub fn farthest_points(z: &[[f64; 3]], m: usize) -> Vec<usize> {
    let n = z.len();
    if n == 0 || m == 0 {
        return Vec::new();
    }
    let dist2 = |a: &[f64; 3], b: &[f64; 3]| (0..3).map(|d| (a[d] - b[d]).powi(2)).sum::<f64>();
    let mean: [f64; 3] = std::array::from_fn(|d| z.iter().map(|r| r[d]).sum::<f64>() / n as f64);
    let first = (0..n)
        .min_by(|&a, &b| dist2(&z[a], &mean).total_cmp(&dist2(&z[b], &mean)))
        .unwrap_or(0);
    let mut chosen = vec![first];
    let mut d: Vec<f64> = z.iter().map(|r| dist2(r, &z[first])).collect();
    while chosen.len() < m.min(n) {
        let (i, &di) = d
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .unwrap_or((0, &0.0));
        if di <= 0.0 {
            break;
        }
        chosen.push(i);
        for (dr, r) in d.iter_mut().zip(z) {
            *dr = dr.min(dist2(r, &z[i]));
        }
    }
    chosen
}

/// The objective of [`objective`] with K replaced by its subset-of-regressors
/// approximation Q = K_nm K_mm^-1 K_mn on the inducing inputs `centres` (the
/// deterministic training conditional): with K_mm = L L^T, V = L^-1 K_mn and
/// B = I + V V^T, (Q + I)^-1 = I - V^T B^-1 V and log det(Q + I) = log det B, so one
/// evaluation costs O(n m²) and O(n m) memory. Without its hyperprior term it is the
/// negative log restricted likelihood of the model the fit stores (a subset of
/// regressors on its centres), here on `centres`.
pub fn objective_inducing(
    z: &[[f64; 3]],
    y: &[[f64; 3]],
    trend: &[bool; 3],
    theta: &[f64; 4],
    centres: &[[f64; 3]],
) -> Option<f64> {
    let n = z.len();
    let m = centres.len();
    let h = trend_design(z, trend);
    let q = h.ncols();
    if n <= q + 1 || m == 0 {
        return None;
    }
    let inv: [f64; 3] = std::array::from_fn(|d| (-theta[d]).exp());
    let s2 = (2.0 * theta[3]).exp();
    let mut kmm = kernel(centres, theta);
    for a in 0..m {
        kmm[(a, a)] += 1e-8 * s2;
    }
    let lm = Cholesky::new(kmm)?;
    let kmn = DMatrix::from_fn(m, n, |a, i| {
        let mut acc = 0.0;
        for d in 0..3 {
            let t = (centres[a][d] - z[i][d]) * inv[d];
            acc += t * t;
        }
        s2 * (-0.5 * acc).exp()
    });
    let v = lm.l_dirty().solve_lower_triangular(&kmn)?;
    let mut b = &v * v.transpose();
    for a in 0..m {
        b[(a, a)] += 1.0;
    }
    let lb = Cholesky::new(b)?;
    // W = [H Y]; W^T (Q + I)^-1 W = W^T W - (V W)^T B^-1 (V W)
    let w = DMatrix::from_fn(n, q + 3, |i, c| if c < q { h[(i, c)] } else { y[i][c - q] });
    let vw = &v * &w;
    let waw = w.tr_mul(&w) - vw.tr_mul(&lb.solve(&vw));
    let ah = waw.view((0, 0), (q, q)).into_owned();
    let hy = waw.view((0, q), (q, 3)).into_owned();
    let yy = waw.view((q, q), (3, 3)).into_owned();
    let lah = Cholesky::new(ah)?;
    let g = yy - hy.tr_mul(&lah.solve(&hy));
    let neff = (n - q) as f64;
    let sm = DMatrix::from_fn(3, 3, |i, j| 0.5 * (g[(i, j)] + g[(j, i)]) / neff);
    let ls = Cholesky::new(sm)?;
    let mut f = 0.5 * neff * log_det(&ls) + 0.5 * 3.0 * (log_det(&lb) + log_det(&lah));
    for d in 0..4 {
        let u = theta[d] - PRIOR_MEAN[d];
        f += 0.5 * u * u / (PRIOR_SD * PRIOR_SD);
    }
    f.is_finite().then_some(f)
}

/// Step of the central differences of [`objective_inducing`]'s gradient (log units).
const GRADIENT_STEP: f64 = 1e-5;

/// [`objective_inducing`] and its gradient by central differences (nine evaluations).
pub fn objective_inducing_gradient(
    z: &[[f64; 3]],
    y: &[[f64; 3]],
    trend: &[bool; 3],
    theta: &[f64; 4],
    centres: &[[f64; 3]],
) -> Option<(f64, [f64; 4])> {
    let f = objective_inducing(z, y, trend, theta, centres)?;
    let mut grad = [0.0; 4];
    for d in 0..4 {
        let at = |step: f64| {
            let mut t = *theta;
            t[d] += step;
            objective_inducing(z, y, trend, &t, centres)
        };
        grad[d] = (at(GRADIENT_STEP)? - at(-GRADIENT_STEP)?) / (2.0 * GRADIENT_STEP);
    }
    Some((f, grad))
}
