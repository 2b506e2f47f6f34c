//! Inverse kinematics: from a target tip position (and optionally a tip tangent) to
//! encoder counts inside the region where the calibration supports the model. No
//! allocation; at most [`MAX_COUNTS`] unknowns. Builds on the analytic Jacobians of
//! [`crate::jacobian`].
//!
//! # The supported region (limits and coverage)
//!
//! A count model is only trustworthy where it was fitted. For each section the solver
//! keeps the counts inside the intersection of three sets:
//!
//! 1. **The count box** ([`SectionLimits::lower`], [`SectionLimits::upper`]): counts
//!    of at least 0 and inside the per-channel training range of a
//!    [`Poly27`](crate::Poly27) (`domain.range`); `[0, +inf)` for the planar model.
//!    Enforced exactly, by projection and an active set.
//! 2. **The seen activity patterns** ([`SectionLimits::faces`]): a configuration with
//!    non-zero channels P is supported when P is a subset of a pattern that occurred in
//!    training (the closure of the seen faces of the count box: a face's edges are
//!    reached continuously from inside it). The region is then a union of boxes, one per
//!    *maximal* supported pattern ("face"), with the channels outside the face fixed at
//!    0. The solver optimises on one face per section at a time (the face of the
//!    current configuration that keeps its largest counts) and tries the others as
//!    deterministic restarts. For the thesis' middle section (no row with three non-zero
//!    counts) the faces are the three pairs of tendons: one tendon always stays slack,
//!    which costs nothing physically (two tendons 120 degrees apart reach every bending
//!    direction; pulling all three only adds common-mode compression).
//! 3. **The coverage envelope** ([`CoverageEnvelope`], optional per section): the box
//!    and the patterns are not enough for the 27-term model, which bends past 360 degrees
//!    on a quarter of a uniform sample of the distal count box. The envelope bounds the
//!    *leverage* h(sigma) = x(sigma)^T (X^T X)^+ x(sigma) of the counts with respect to
//!    the training design X (x = the 27 monomials), i.e. the model's prediction variance
//!    in units of the noise variance. Every training row has h <= 1; the default bound is
//!    h <= 1 ("the fit knows the model there at least as well as one measurement
//!    would"). Directions the data never excited count as (nearly) infinitely uncertain.
//!    On the thesis' distal data this keeps about 10% of the count box and none of the
//!    artefacts (no bend above 60 degrees; the data reach 53); on the middle data's faces
//!    about 73%. Enforced during the iterations by a one-sided penalty
//!    w (h - h_max)_+, by linearising it into the step when a step would leave, and by
//!    projecting trial points back onto it (Newton steps along the gradient of h, the
//!    face's most central training row as the last resort), so returned counts always
//!    satisfy h <= h_max.
//!
//! # Algorithm
//!
//! Levenberg-Marquardt on the residual (tip - target, w_t (tangent - target tangent))
//! with the analytic Jacobian of [`Robot::tip_jacobian`], in counts scaled by their
//! ranges; bounds by projection of each trial point with the variables at a bound whose
//! gradient points outwards removed from the step (active set); envelopes as above.
//! Redundancy (more counts than constraints, e.g. the base's common mode) is resolved by
//! the regularisation mu² |D (sigma - sigma_current)|² (D = 1 / count range,
//! mu = 1e-4 m); once the target error is below 100 tolerances mu is cut 100-fold, so
//! its bias on the residual (which scales with mu²) is negligible while directions the
//! target hardly sees stay anchored to the current configuration. Starts, in a fixed
//! order (the same inputs give the same answer): the current configuration on its own
//! faces; the two configurations of a precomputed seed table (envelope training rows
//! combined across sections, their tips cached) whose tips are nearest the target; the
//! current configuration with each multi-face section on each other face; further seeds
//! by distance. The nearest seed goes first when its tip is less than a quarter as far
//! from the target as the current tip. The first start that reaches the tolerance wins;
//! otherwise the result with the smallest target error is returned as
//! [`IkStatus::Unreachable`] (or [`IkStatus::IterationLimit`]), always inside the
//! supported region and finite. Cartesian paths ([`IkSolver::path`]) solve each step
//! locally from the previous one instead, for continuity.

// Dense fixed-size numerical kernels: index loops read like the formulas, and the
// negated comparisons are deliberate (NaN fails them, i.e. counts as "not inside").
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::Vector3;

use crate::error::{Error, Quantity};
use crate::fit::FitError;
use crate::jacobian::{TipJacobian, MAX_COUNTS};
use crate::model::{poly27_monomials, CountDomain, CountModel, POLY27_TERMS};
use crate::real::math;
use crate::robot::{Robot, MAX_SECTIONS};
use crate::svd::jacobi_svd;
use crate::Real;

const N27: usize = POLY27_TERMS;
/// Training rows an envelope keeps as restart seeds (farthest-point sample).
pub const ENVELOPE_SEEDS: usize = 64;
/// Robot configurations a solver keeps, with their tips, as restart seeds.
pub const SEED_TABLE: usize = 256;
/// The nearest seed is tried before the current configuration when its tip is nearer
/// the target than this fraction of the current tip's distance.
const SEED_FIRST_RATIO: f64 = 0.25;
/// Upper bound on [`IkOptions::max_starts`].
pub const MAX_STARTS: usize = 16;

/// The count limits of one section: a box and the supported activity patterns
/// (module docs, items 1 and 2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SectionLimits<T: Real> {
    /// Lowest count per channel (>= 0).
    pub lower: [T; 3],
    /// Highest count per channel (may be +inf).
    pub upper: [T; 3],
    /// Bit p set when pattern p is a maximal supported face: channel i may be non-zero
    /// on that face when bit i of p is set. Counts are supported when their pattern is a
    /// subset of one of these faces.
    pub faces: u8,
}

impl<T: Real> SectionLimits<T> {
    /// The limits a count model supports: for a 27-term model, the training range (cut
    /// at 0) and the maximal faces of the seen patterns; for the planar model, counts
    /// >= 0 and every pattern.
    pub fn from_model(model: &CountModel<T>) -> Self {
        match model {
            CountModel::Poly27(m) => Self::from_domain(&m.domain),
            #[cfg(feature = "families")]
            CountModel::Basis(m) => Self::from_domain(&m.domain),
            CountModel::Planar(_) => {
                let inf = T::one() / T::zero();
                Self {
                    lower: [T::zero(); 3],
                    upper: [inf; 3],
                    faces: 1 << 7,
                }
            }
        }
    }

    /// The limits of a training domain: range cut at 0 and the maximal faces of the
    /// closure of its patterns.
    pub fn from_domain(domain: &CountDomain<T>) -> Self {
        let mut lower = [T::zero(); 3];
        let mut upper = [T::zero(); 3];
        for i in 0..3 {
            lower[i] = domain.range[i][0].max(T::zero());
            upper[i] = domain.range[i][1].max(lower[i]);
        }
        Self {
            lower,
            upper,
            faces: maximal_faces(domain.patterns),
        }
    }

    /// Whether `counts` are inside the box and on a supported face.
    pub fn contains(&self, counts: [T; 3]) -> bool {
        for i in 0..3 {
            if !(counts[i] >= self.lower[i] && counts[i] <= self.upper[i]) {
                return false;
            }
        }
        let p = CountDomain::pattern(counts);
        (0..8u8).any(|f| self.faces & (1 << f) != 0 && p & !f == 0)
    }

    /// Counts clamped into the box, with the channels outside `face` set to 0.
    #[inline]
    fn project(&self, counts: [T; 3], face: u8) -> [T; 3] {
        core::array::from_fn(|i| {
            if face & (1 << i) == 0 {
                T::zero()
            } else {
                counts[i].max(self.lower[i]).min(self.upper[i])
            }
        })
    }

    /// The scale of each channel used to normalise steps: the count range, or 100
    /// counts when unbounded or empty.
    #[inline]
    fn scale(&self, i: usize) -> T {
        let r = self.upper[i] - self.lower[i];
        if r.is_finite() && r > T::zero() {
            r
        } else {
            T::lit(100.0)
        }
    }

    /// The face `counts` belong to: the allowed face keeping the largest sum of counts
    /// (ties: lowest pattern index), so a configuration of an unseen pattern loses its
    /// smallest counts.
    fn face_of(&self, counts: [T; 3]) -> u8 {
        let mut best = 0u8;
        let mut best_sum = -T::one();
        for f in 0..8u8 {
            if self.faces & (1 << f) == 0 {
                continue;
            }
            let sum = (0..3)
                .filter(|&i| f & (1 << i) != 0)
                .fold(T::zero(), |a, i| a + counts[i].abs());
            if sum > best_sum {
                best = f;
                best_sum = sum;
            }
        }
        best
    }
}

/// The maximal elements of the subset-closure of the patterns whose bits are set in
/// `patterns`, as a bit set over patterns.
fn maximal_faces(patterns: u8) -> u8 {
    let allowed = |f: u8| (0..8u8).any(|p| patterns & (1 << p) != 0 && f & !p == 0);
    let mut out = 0u8;
    for f in 0..8u8 {
        if allowed(f) && !(0..8u8).any(|g| g != f && g & f == f && allowed(g)) {
            out |= 1 << f;
        }
    }
    out
}

/// The region of count space where a 27-term model is supported by its training data:
/// leverage h(sigma) <= `max_leverage` (module docs, item 3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoverageEnvelope<T: Real> {
    /// (X^T X)^+ for the monomials of the scaled counts, with unexcited directions
    /// weighted as if their singular value were 1e-6 of the largest.
    gram_pinv: [[T; N27]; N27],
    scale: [T; 3],
    max_leverage: T,
    /// The training row of smallest leverage on each face (index = face pattern).
    anchors: [[T; 3]; 8],
    has_anchor: u8,
    /// Up to [`ENVELOPE_SEEDS`] training rows inside the envelope, spread out.
    seeds: [[T; 3]; ENVELOPE_SEEDS],
    seed_count: usize,
}

impl<T: Real> CoverageEnvelope<T> {
    /// The envelope of the training counts `counts` (the rows a [`crate::Poly27Fit`]
    /// was fitted on) with leverage bound `max_leverage` (1 is the natural choice: every
    /// training row has h <= 1).
    pub fn from_training_counts(counts: &[[T; 3]], max_leverage: T) -> Result<Self, FitError> {
        if counts.is_empty() {
            return Err(FitError::NoRows);
        }
        let mut scale = [T::zero(); 3];
        for (row, c) in counts.iter().enumerate() {
            for ch in 0..3 {
                if !c[ch].is_finite() {
                    return Err(FitError::NonFiniteCount { row, channel: ch });
                }
                scale[ch] = scale[ch].max(c[ch].abs());
            }
        }
        for s in scale.iter_mut() {
            if *s == T::zero() {
                *s = T::one();
            }
        }
        // Givens QR of the scaled design, as in the fit, then the SVD of R.
        let mut r = [[T::zero(); N27]; N27];
        for c in counts {
            let mut x = poly27_monomials([c[0] / scale[0], c[1] / scale[1], c[2] / scale[2]]);
            for j in 0..N27 {
                if x[j] == T::zero() {
                    continue;
                }
                let (a, b) = (r[j][j], x[j]);
                let h = math::hypot(a, b);
                let (cs, sn) = (a / h, b / h);
                for k in j..N27 {
                    let (rk, xk) = (r[j][k], x[k]);
                    r[j][k] = cs * rk + sn * xk;
                    x[k] = cs * xk - sn * rk;
                }
            }
        }
        let mut norm = [T::zero(); N27];
        let mut cols = [[T::zero(); N27]; N27];
        for j in 0..N27 {
            norm[j] = math::sqrt((0..N27).fold(T::zero(), |acc, i| acc + r[i][j] * r[i][j]));
            if norm[j] > T::zero() {
                for i in 0..N27 {
                    cols[j][i] = r[i][j] / norm[j];
                }
            }
        }
        let svd = jacobi_svd(cols);
        let smax = svd.sigma.iter().fold(T::zero(), |m, &s| m.max(s));
        let floor = smax * T::lit(1e-6);
        let big = T::one() / (floor * floor).max(T::EPSILON);
        let mut g = [[T::zero(); N27]; N27];
        for j in 0..N27 {
            let v = &svd.v[j];
            let s = svd.sigma[j].max(floor);
            let w = T::one() / (s * s);
            for k in 0..N27 {
                for l in 0..N27 {
                    g[k][l] += w * v[k] * v[l];
                }
            }
        }
        // back to unnormalised monomials; never-excited monomials get the floor weight
        for k in 0..N27 {
            for l in 0..N27 {
                g[k][l] = if norm[k] > T::zero() && norm[l] > T::zero() {
                    g[k][l] / (norm[k] * norm[l])
                } else if k == l {
                    big
                } else {
                    T::zero()
                };
            }
        }
        let mut env = Self {
            gram_pinv: g,
            scale,
            max_leverage,
            anchors: [[T::zero(); 3]; 8],
            has_anchor: 0,
            seeds: [[T::zero(); 3]; ENVELOPE_SEEDS],
            seed_count: 0,
        };
        let mut best = [T::one() / T::zero(); 8];
        for c in counts {
            let h = env.leverage(*c);
            if !(h <= max_leverage) {
                continue;
            }
            let p = CountDomain::pattern(*c);
            for f in 0..8u8 {
                if p & !f == 0 && h < best[f as usize] {
                    best[f as usize] = h;
                    env.anchors[f as usize] = *c;
                    env.has_anchor |= 1 << f;
                }
            }
        }
        // farthest-point sample of the rows inside, from the most central one
        if let Some(first) = env
            .anchor(7)
            .or_else(|| (0..8u8).rev().find_map(|f| env.anchor(f)))
        {
            env.seeds[0] = first;
            env.seed_count = 1;
            let dist = |a: &[T; 3], b: &[T; 3]| {
                (0..3).fold(T::zero(), |acc, i| {
                    let d = (a[i] - b[i]) / scale[i];
                    acc + d * d
                })
            };
            while env.seed_count < ENVELOPE_SEEDS {
                let mut best: Option<([T; 3], T)> = None;
                for c in counts {
                    let d = env.seeds[..env.seed_count]
                        .iter()
                        .map(|s| dist(s, c))
                        .fold(T::one() / T::zero(), |m, d| m.min(d));
                    if d > T::zero() && best.is_none_or(|(_, bd)| d > bd) && env.leverage(*c) <= max_leverage
                    {
                        best = Some((*c, d));
                    }
                }
                let Some((c, _)) = best else { break };
                env.seeds[env.seed_count] = c;
                env.seed_count += 1;
            }
        }
        Ok(env)
    }

    /// Spread-out training rows inside the envelope, used as restart seeds.
    pub fn seeds(&self) -> &[[T; 3]] {
        &self.seeds[..self.seed_count]
    }

    /// The bound on the leverage.
    pub fn max_leverage(&self) -> T {
        self.max_leverage
    }

    /// The leverage h of `counts` with respect to the training design.
    pub fn leverage(&self, counts: [T; 3]) -> T {
        let m = poly27_monomials([
            counts[0] / self.scale[0],
            counts[1] / self.scale[1],
            counts[2] / self.scale[2],
        ]);
        let v = self.times(&m);
        (0..N27).fold(T::zero(), |a, k| a + m[k] * v[k])
    }

    /// G m as a sum of scaled rows (G is symmetric): independent lanes, so it
    /// vectorises, unlike 27 dot products.
    #[inline]
    fn times(&self, m: &[T; N27]) -> [T; N27] {
        let mut v = [T::zero(); N27];
        for (row, &ml) in self.gram_pinv.iter().zip(m.iter()) {
            if ml == T::zero() {
                continue;
            }
            for (vk, &g) in v.iter_mut().zip(row.iter()) {
                *vk += g * ml;
            }
        }
        v
    }

    /// The leverage and its gradient with respect to the counts.
    pub fn leverage_with_gradient(&self, counts: [T; 3]) -> (T, [T; 3]) {
        self.leverage_with_gradient_masked(counts, 0b111)
    }

    /// The leverage and its gradient with respect to the channels in `movable` (bit i:
    /// channel i); the other entries of the gradient are 0. A channel at 0 that does not
    /// move contributes no monomial, which makes a section on a face about 9 times
    /// cheaper to evaluate.
    pub(crate) fn leverage_with_gradient_masked(&self, counts: [T; 3], movable: u8) -> (T, [T; 3]) {
        let s: [T; 3] = core::array::from_fn(|i| counts[i] / self.scale[i]);
        let m = poly27_monomials(s);
        // monomials whose value or needed derivative can be non-zero
        let fixed_zero: u8 = (0..3)
            .filter(|&i| s[i] == T::zero() && movable & (1 << i) == 0)
            .fold(0, |a, i| a | 1 << i);
        if fixed_zero != 0 {
            let mut idx = [0usize; N27];
            let mut len = 0;
            let top = |i: usize| if fixed_zero & (1 << i) != 0 { 1 } else { 3 };
            for p1 in 0..top(0) {
                for p2 in 0..top(1) {
                    for p3 in 0..top(2) {
                        idx[len] = 9 * p1 + 3 * p2 + p3;
                        len += 1;
                    }
                }
            }
            let mut v = [T::zero(); N27];
            for &l in &idx[..len] {
                let ml = m[l];
                if ml == T::zero() {
                    continue;
                }
                let row = &self.gram_pinv[l];
                for &k in &idx[..len] {
                    v[k] += row[k] * ml;
                }
            }
            let h = idx[..len].iter().fold(T::zero(), |a, &k| a + m[k] * v[k]);
            return (h, self.gradient(&s, &v, movable));
        }
        let v = self.times(&m);
        let h = (0..N27).fold(T::zero(), |a, k| a + m[k] * v[k]);
        (h, self.gradient(&s, &v, movable))
    }

    /// 2 (d m / d counts)^T v for the channels in `movable`.
    #[inline]
    fn gradient(&self, s: &[T; 3], v: &[T; N27], movable: u8) -> [T; 3] {
        let q = |x: T| [T::one(), x, x * x];
        let dq = |x: T| [T::zero(), T::one(), x + x];
        let (q1, q2, q3) = (q(s[0]), q(s[1]), q(s[2]));
        let (d1, d2, d3) = (dq(s[0]), dq(s[1]), dq(s[2]));
        // 2 (d m / d s)^T v, with m = q1 (x) q2 (x) q3 and k = 9 p1 + 3 p2 + p3
        let mut grad = [T::zero(); 3];
        for p1 in 0..3 {
            for p2 in 0..3 {
                let base = 9 * p1 + 3 * p2;
                let (a, b, c) = (&v[base], &v[base + 1], &v[base + 2]);
                let w3 = q3[0] * *a + q3[1] * *b + q3[2] * *c;
                let dw3 = d3[1] * *b + d3[2] * *c;
                grad[0] += d1[p1] * q2[p2] * w3;
                grad[1] += q1[p1] * d2[p2] * w3;
                grad[2] += q1[p1] * q2[p2] * dw3;
            }
        }
        let two = T::lit(2.0);
        core::array::from_fn(|i| {
            if movable & (1 << i) != 0 {
                two * grad[i] / self.scale[i]
            } else {
                T::zero()
            }
        })
    }

    /// Whether `counts` are inside the envelope (h <= max_leverage).
    pub fn contains(&self, counts: [T; 3]) -> bool {
        self.leverage(counts) <= self.max_leverage
    }

    /// The training row of smallest leverage whose pattern lies on `face`, if any.
    pub fn anchor(&self, face: u8) -> Option<[T; 3]> {
        if face < 8 && self.has_anchor & (1 << face) != 0 {
            Some(self.anchors[face as usize])
        } else {
            None
        }
    }
}

/// What to reach: a tip position (m, base frame), optionally a tip tangent direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkTarget<T: Real> {
    /// Target tip position (m).
    pub position: Vector3<T>,
    /// Target tip tangent (the tip frame's z axis), any non-zero length; `None` for a
    /// position-only target.
    pub tangent: Option<Vector3<T>>,
}

impl<T: Real> IkTarget<T> {
    /// A position-only target.
    pub fn position(position: Vector3<T>) -> Self {
        Self {
            position,
            tangent: None,
        }
    }
    /// A position and tangent target.
    pub fn with_tangent(position: Vector3<T>, tangent: Vector3<T>) -> Self {
        Self {
            position,
            tangent: Some(tangent),
        }
    }
}

/// Solver settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkOptions<T: Real> {
    /// Position error (m) at which a solve has converged. Default 1e-6 m (`f64`),
    /// 200 epsilon m (`f32`).
    pub tolerance: T,
    /// Tangent error (rad) at which a solve with a tangent target has converged.
    /// Default 1e-5 rad (`f64`).
    pub tangent_tolerance: T,
    /// Weight of the tangent residual, metres per unit of tangent-vector error
    /// (default 0.1 m: 1 mrad costs like 0.1 mm).
    pub tangent_weight: T,
    /// Regularisation towards the current configuration, mu (m) per unit of
    /// range-scaled count change (default 1e-4 m).
    pub regularization: T,
    /// Weight of the envelope penalty, metres per unit of leverage excess (default
    /// 0.1 m).
    pub envelope_weight: T,
    /// Levenberg-Marquardt iterations per start (default 30).
    pub max_iterations: usize,
    /// Number of starts, the warm start included (default 8).
    pub max_starts: usize,
    /// For [`IkSolver::path`]: how far one step may move each count from the previous
    /// step, as a fraction of the channel's count range (default 0.1).
    pub path_window: T,
}

impl<T: Real> Default for IkOptions<T> {
    fn default() -> Self {
        let eps = T::EPSILON;
        Self {
            tolerance: T::lit(1e-6).max(T::lit(200.0) * eps),
            tangent_tolerance: T::lit(1e-5).max(T::lit(2000.0) * eps),
            tangent_weight: T::lit(0.1),
            regularization: T::lit(1e-4),
            envelope_weight: T::lit(0.1),
            max_iterations: 30,
            max_starts: 8,
            path_window: T::lit(0.1),
        }
    }
}

/// How a solve ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum IkStatus {
    /// The target is reached to the tolerance, inside the supported region.
    Converged,
    /// No start reached the target: the best start stalled at a minimum of the target
    /// error in the supported region (the target is out of the supported workspace, or,
    /// rarely, only local minima were found). The counts are the closest configuration
    /// found.
    Unreachable,
    /// No start reached the target and the best one ran out of iterations while still
    /// improving; the counts are the closest configuration found.
    IterationLimit,
}

/// The result of a solve. The counts always lie in the supported region and are finite.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution<T: Real> {
    counts: [T; MAX_COUNTS],
    len: usize,
    /// Distance from the achieved tip to the target (m).
    pub residual: T,
    /// Angle between the achieved and the target tangent (rad); 0 without a tangent
    /// target.
    pub tangent_error: T,
    /// Levenberg-Marquardt iterations over all starts.
    pub iterations: usize,
    /// Starts tried.
    pub starts: usize,
    /// How the solve ended.
    pub status: IkStatus,
    /// `status == IkStatus::Converged`.
    pub converged: bool,
}

impl<T: Real> IkSolution<T> {
    /// The counts, 3 per section, base to tip.
    pub fn counts(&self) -> &[T] {
        &self.counts[..self.len]
    }
}

/// A prepared target.
#[derive(Clone, Copy)]
struct Goal<T: Real> {
    position: Vector3<T>,
    tangent: Option<Vector3<T>>,
}

/// One evaluation of the residual and its Jacobian.
struct Eval<T: Real> {
    /// Target residual rows (position, then tangent) and their Jacobian.
    r: [T; 6],
    j: [[T; MAX_COUNTS]; 6],
    rows: usize,
    /// Envelope rows: section, h - h_max, and the gradient of h.
    env: [(usize, T, [T; 3]); MAX_SECTIONS],
    env_len: usize,
    /// sum of squares of the target rows
    target_ss: T,
    position_error: T,
    tangent_error: T,
    /// some envelope is violated
    outside: bool,
    /// merit: target sum of squares plus w² (h - h_max)_+² (no regularisation)
    ss: T,
}

impl<T: Real> Eval<T> {
    fn blank() -> Self {
        Eval {
            r: [T::zero(); 6],
            j: [[T::zero(); MAX_COUNTS]; 6],
            rows: 3,
            env: [(0, T::zero(), [T::zero(); 3]); MAX_SECTIONS],
            env_len: 0,
            target_ss: T::zero(),
            position_error: T::zero(),
            tangent_error: T::zero(),
            outside: false,
            ss: T::zero(),
        }
    }
}

fn blank_tip_jacobian<T: Real>() -> TipJacobian<T> {
    TipJacobian {
        pose: crate::transform::Pose::identity(),
        position: nalgebra::SMatrix::zeros(),
        angular_body: nalgebra::SMatrix::zeros(),
        columns: 0,
    }
}

/// Per-count bounds of one run.
#[derive(Clone, Copy)]
struct Bounds<T: Real> {
    lo: [T; MAX_COUNTS],
    hi: [T; MAX_COUNTS],
}

impl<T: Real> Bounds<T> {
    #[inline]
    fn clamp(&self, x: &[T; MAX_COUNTS]) -> [T; MAX_COUNTS] {
        core::array::from_fn(|k| x[k].max(self.lo[k]).min(self.hi[k]))
    }
}

/// The end of one start.
#[derive(Clone, Copy)]
struct Run<T: Real> {
    x: [T; MAX_COUNTS],
    target_ss: T,
    position_error: T,
    tangent_error: T,
    converged: bool,
    stalled: bool,
    iterations: usize,
}

/// Inverse kinematics for a [`Robot`] (module docs). Build it once per robot; `solve`
/// takes `&self`, so one solver serves many threads.
#[derive(Debug, Clone, PartialEq)]
pub struct IkSolver<T: Real> {
    robot: Robot<T>,
    limits: [SectionLimits<T>; MAX_SECTIONS],
    envelopes: [Option<CoverageEnvelope<T>>; MAX_SECTIONS],
    /// Restart seeds: supported configurations and their tips.
    seed_counts: [[T; MAX_COUNTS]; SEED_TABLE],
    seed_tips: [Vector3<T>; SEED_TABLE],
    seed_len: usize,
    /// Solver settings.
    pub options: IkOptions<T>,
}

impl<T: Real> IkSolver<T> {
    /// A solver for `robot`, with each section's limits from its count model
    /// ([`SectionLimits::from_model`]), no envelopes and default options.
    pub fn new(robot: &Robot<T>) -> Self {
        let inf = T::one() / T::zero();
        let mut limits = [SectionLimits {
            lower: [T::zero(); 3],
            upper: [inf; 3],
            faces: 1 << 7,
        }; MAX_SECTIONS];
        for (j, s) in robot.sections().enumerate() {
            limits[j] = SectionLimits::from_model(&s.model);
        }
        let mut s = Self {
            robot: *robot,
            limits,
            envelopes: [None; MAX_SECTIONS],
            seed_counts: [[T::zero(); MAX_COUNTS]; SEED_TABLE],
            seed_tips: [Vector3::zeros(); SEED_TABLE],
            seed_len: 0,
            options: IkOptions::default(),
        };
        s.rebuild_seeds();
        s
    }

    /// Rebuilds the seed table: configurations whose sections sit on their envelopes'
    /// seed rows (sections without an envelope: a low-discrepancy sequence in the count
    /// box), all combinations when they fit in [`SEED_TABLE`], else a deterministic
    /// hash-mixed selection; each projected onto a supported face, kept if its tip can
    /// be evaluated and it is supported.
    fn rebuild_seeds(&mut self) {
        let sections = self.robot.len();
        let n = self.robot.count_len();
        let box_points = 16usize;
        let mut radix = [0usize; MAX_SECTIONS];
        let mut product = 1usize;
        for j in 0..sections {
            radix[j] = match &self.envelopes[j] {
                Some(e) if e.seed_count > 0 => e.seed_count,
                _ => box_points,
            };
            product = product.saturating_mul(radix[j]);
        }
        let total = product.min(SEED_TABLE);
        self.seed_len = 0;
        for t in 0..total {
            let mut x = [T::zero(); MAX_COUNTS];
            let mut rest = t;
            for j in 0..sections {
                let idx = if product <= SEED_TABLE {
                    let i = rest % radix[j];
                    rest /= radix[j];
                    i
                } else {
                    (splitmix(t as u64 * 8 + j as u64) % radix[j] as u64) as usize
                };
                let lim = &self.limits[j];
                let c = match &self.envelopes[j] {
                    Some(e) if e.seed_count > 0 => e.seeds[idx],
                    _ => core::array::from_fn(|i| {
                        let hi = if lim.upper[i].is_finite() {
                            lim.upper[i]
                        } else {
                            lim.lower[i] + T::lit(100.0)
                        };
                        // additive recurrence with irrational steps per channel
                        let a = [
                            0.618_033_988_749_894_9,
                            0.754_877_666_246_692_7,
                            0.569_840_290_998_053_3,
                        ][i];
                        let v = (idx as f64 + 0.5) * a + 0.13 * j as f64;
                        let f = v - libm::floor(v);
                        lim.lower[i] + (hi - lim.lower[i]) * T::lit(f)
                    }),
                };
                let c = lim.project(c, lim.face_of(c));
                x[3 * j..3 * j + 3].copy_from_slice(&c);
            }
            if !self.is_supported(&x[..n]) {
                continue;
            }
            if let Ok(p) = self.robot.tip(&x[..n]) {
                self.seed_counts[self.seed_len] = x;
                self.seed_tips[self.seed_len] = p;
                self.seed_len += 1;
            }
        }
    }

    /// Replaces the limits of section `section` (0 = base). Fails on a bad index, a
    /// non-finite or negative lower bound, an inverted box or no face.
    pub fn set_limits(&mut self, section: usize, limits: SectionLimits<T>) -> Result<(), Error> {
        if section >= self.robot.len() {
            return Err(Error::SectionCount);
        }
        for i in 0..3 {
            if !(limits.lower[i].is_finite()
                && limits.lower[i] >= T::zero()
                && limits.upper[i] >= limits.lower[i])
            {
                return Err(Error::OutOfDomain(Quantity::Count));
            }
        }
        if limits.faces == 0 {
            return Err(Error::OutOfDomain(Quantity::Count));
        }
        self.limits[section] = limits;
        self.rebuild_seeds();
        Ok(())
    }

    /// Sets the coverage envelope of section `section` (0 = base).
    pub fn set_envelope(&mut self, section: usize, envelope: CoverageEnvelope<T>) -> Result<(), Error> {
        if section >= self.robot.len() {
            return Err(Error::SectionCount);
        }
        self.envelopes[section] = Some(envelope);
        self.rebuild_seeds();
        Ok(())
    }

    /// The robot.
    pub fn robot(&self) -> &Robot<T> {
        &self.robot
    }

    /// The limits of section `section`.
    pub fn limits(&self, section: usize) -> Option<&SectionLimits<T>> {
        (section < self.robot.len()).then(|| &self.limits[section])
    }

    /// Whether a configuration is in the supported region: every section inside its box,
    /// on a supported face and inside its envelope.
    pub fn is_supported(&self, counts: &[T]) -> bool {
        if counts.len() != self.robot.count_len() {
            return false;
        }
        (0..self.robot.len())
            .all(|j| self.is_section_supported(j, [counts[3 * j], counts[3 * j + 1], counts[3 * j + 2]]))
    }

    /// Whether the counts of section `section` are in its supported region (box, face,
    /// envelope); false for a bad index.
    pub fn is_section_supported(&self, section: usize, counts: [T; 3]) -> bool {
        section < self.robot.len()
            && self.limits[section].contains(counts)
            && self.envelopes[section]
                .as_ref()
                .is_none_or(|e| e.contains(counts))
    }

    /// The coverage envelope of section `section`, if one is set.
    pub fn envelope(&self, section: usize) -> Option<&CoverageEnvelope<T>> {
        self.envelopes.get(section).and_then(|e| e.as_ref())
    }

    /// Solves for `target`, warm-started from (and regularised towards) the `current`
    /// configuration (3 counts per section, any finite values: they are projected into
    /// the region first). Fails only on invalid input (wrong length, non-finite values,
    /// a zero tangent); an unreachable target is an `Ok` with
    /// [`IkStatus::Unreachable`].
    pub fn solve(&self, target: &IkTarget<T>, current: &[T]) -> Result<IkSolution<T>, Error> {
        let n = self.robot.count_len();
        if current.len() != n {
            return Err(Error::CountsLength);
        }
        let mut reference = [T::zero(); MAX_COUNTS];
        for (d, &c) in reference.iter_mut().zip(current) {
            *d = crate::error::finite(c, Quantity::Count)?;
        }
        for k in 0..3 {
            crate::error::finite(target.position[k], Quantity::Target)?;
        }
        let tangent = match target.tangent {
            None => None,
            Some(t) => {
                let norm = t.norm();
                if !(norm.is_finite() && norm > T::zero()) {
                    return Err(Error::NonFinite(Quantity::Target));
                }
                Some(t / norm)
            }
        };
        let goal = Goal {
            position: target.position,
            tangent,
        };
        Ok(self.solve_goal(&goal, &reference, false))
    }

    /// The number of steps [`IkSolver::path`] produces for these arguments.
    pub fn path_steps(&self, current: &[T], waypoints: &[Vector3<T>], max_step: T) -> Result<usize, Error> {
        if !(max_step > T::zero() && max_step.is_finite()) {
            return Err(Error::OutOfDomain(Quantity::Length));
        }
        let mut prev = self.robot.tip(current)?;
        let mut total = 0usize;
        for w in waypoints {
            for k in 0..3 {
                crate::error::finite(w[k], Quantity::Target)?;
            }
            total += steps(&prev, w, max_step);
            prev = *w;
        }
        Ok(total)
    }

    /// A Cartesian path: from the tip of `current` through `waypoints` (a straight line
    /// for one waypoint), cut into steps of at most `max_step` metres. Continuity comes
    /// first: each step is a *local* solve, warm-started from and regularised towards the
    /// previous step's counts, confined to a window of +-[`IkOptions::path_window`] of
    /// each count range around them, with no restarts except face switches that release
    /// a count already at 0; so consecutive count targets never jump to another branch.
    /// Where the line leaves the supported workspace (or crosses a fold of the count
    /// model, where the tip path turns back) a step stops at the closest configuration
    /// it can reach continuously (status not `Converged`) and the next step continues
    /// from there. Writes the solutions to `out` and returns how many
    /// ([`IkSolver::path_steps`]); fails with [`Error::OutputLength`] when `out` is too
    /// short.
    pub fn path(
        &self,
        current: &[T],
        waypoints: &[Vector3<T>],
        max_step: T,
        out: &mut [IkSolution<T>],
    ) -> Result<usize, Error> {
        let total = self.path_steps(current, waypoints, max_step)?;
        if out.len() < total {
            return Err(Error::OutputLength);
        }
        let mut prev = self.robot.tip(current)?;
        let mut counts = [T::zero(); MAX_COUNTS];
        counts[..current.len()].copy_from_slice(current);
        let n = current.len();
        let mut i = 0;
        for w in waypoints {
            let k = steps(&prev, w, max_step);
            for s in 1..=k {
                let f = T::lit(s as f64) / T::lit(k as f64);
                let p = prev + (*w - prev) * f;
                let sol = self.solve_goal(
                    &Goal {
                        position: p,
                        tangent: None,
                    },
                    &counts,
                    true,
                );
                counts[..n].copy_from_slice(sol.counts());
                out[i] = sol;
                i += 1;
            }
            prev = *w;
        }
        Ok(i)
    }

    fn scale(&self, k: usize) -> T {
        self.limits[k / 3].scale(k % 3)
    }

    /// The box a run works in: the section limits, the channels off the chosen faces
    /// fixed at 0 and, for a path step, a window of +-`path_window` of each range
    /// around the previous counts.
    fn bounds(&self, faces: &[u8; MAX_SECTIONS], window: Option<&[T; MAX_COUNTS]>) -> Bounds<T> {
        let mut b = Bounds {
            lo: [T::zero(); MAX_COUNTS],
            hi: [T::zero(); MAX_COUNTS],
        };
        for k in 0..self.robot.count_len() {
            let (j, i) = (k / 3, k % 3);
            if faces[j] & (1 << i) == 0 {
                continue;
            }
            let lim = &self.limits[j];
            let (mut lo, mut hi) = (lim.lower[i], lim.upper[i]);
            if let Some(center) = window {
                let w = self.options.path_window * self.scale(k);
                let (wl, wh) = (lo.max(center[k] - w), hi.min(center[k] + w));
                if wl <= wh {
                    (lo, hi) = (wl, wh);
                }
            }
            b.lo[k] = lo;
            b.hi[k] = hi;
        }
        b
    }

    fn evaluate(&self, x: &[T; MAX_COUNTS], goal: &Goal<T>, faces: &[u8; MAX_SECTIONS]) -> Option<Eval<T>> {
        let mut e = Eval::blank();
        let mut tj = blank_tip_jacobian();
        self.evaluate_into(x, goal, faces, &mut e, &mut tj).then_some(e)
    }

    /// Evaluates into `e` (using `tj` as scratch); false when the configuration cannot
    /// be evaluated. Only the first `n` columns of `e.j` are written.
    fn evaluate_into(
        &self,
        x: &[T; MAX_COUNTS],
        goal: &Goal<T>,
        faces: &[u8; MAX_SECTIONS],
        e: &mut Eval<T>,
        tj: &mut TipJacobian<T>,
    ) -> bool {
        let n = self.robot.count_len();
        if self.robot.tip_jacobian_into(&x[..n], tj).is_err() {
            return false;
        }
        e.rows = 3;
        e.env_len = 0;
        e.target_ss = T::zero();
        e.tangent_error = T::zero();
        e.outside = false;
        let d = tj.pose.translation - goal.position;
        for i in 0..3 {
            e.r[i] = d[i];
            for k in 0..n {
                e.j[i][k] = tj.position[(i, k)];
            }
        }
        e.position_error = d.norm();
        if let Some(t_goal) = goal.tangent {
            let w = self.options.tangent_weight;
            let t = tj.tangent();
            for i in 0..3 {
                e.r[3 + i] = w * (t[i] - t_goal[i]);
            }
            for k in 0..n {
                let dt = tj.tangent_derivative(k);
                for i in 0..3 {
                    e.j[3 + i][k] = w * dt[i];
                }
            }
            e.tangent_error = math::atan2(t.cross(&t_goal).norm(), t.dot(&t_goal));
            e.rows = 6;
        }
        for i in 0..e.rows {
            e.target_ss += e.r[i] * e.r[i];
        }
        e.ss = e.target_ss;
        let wh = self.options.envelope_weight;
        for (jsec, env) in self.envelopes[..self.robot.len()].iter().enumerate() {
            if let Some(env) = env {
                let c = [x[3 * jsec], x[3 * jsec + 1], x[3 * jsec + 2]];
                let (h, g) = env.leverage_with_gradient_masked(c, faces[jsec]);
                if !h.is_finite() {
                    return false;
                }
                let dh = h - env.max_leverage;
                if dh > T::zero() {
                    e.outside = true;
                    e.ss += wh * wh * dh * dh;
                }
                e.env[e.env_len] = (jsec, dh, g);
                e.env_len += 1;
            }
        }
        e.ss.is_finite() && e.position_error.is_finite()
    }

    fn reached(&self, e: &Eval<T>, goal: &Goal<T>) -> bool {
        !e.outside
            && e.position_error <= self.options.tolerance
            && (goal.tangent.is_none() || e.tangent_error <= self.options.tangent_tolerance)
    }

    fn reg_cost(&self, x: &[T; MAX_COUNTS], reference: &[T; MAX_COUNTS], mu: T) -> T {
        let mut acc = T::zero();
        for k in 0..self.robot.count_len() {
            let d = (x[k] - reference[k]) / self.scale(k);
            acc += d * d;
        }
        mu * mu * acc
    }

    /// One Levenberg-Marquardt run on fixed faces.
    fn run(
        &self,
        start: &[T; MAX_COUNTS],
        bounds: &Bounds<T>,
        faces: &[u8; MAX_SECTIONS],
        reference: &[T; MAX_COUNTS],
        goal: &Goal<T>,
    ) -> Option<Run<T>> {
        let n = self.robot.count_len();
        let opt = &self.options;
        let two = T::lit(2.0);
        let wh2 = opt.envelope_weight * opt.envelope_weight;
        let mut x = bounds.clamp(start);
        if !self.inside_envelopes(&x) {
            if let Some(r) = self.repair(&x, bounds, faces, 30) {
                x = r;
            }
        }
        // two evaluation buffers: the current point and the trial, swapped by index
        let mut bufs = [Eval::blank(), Eval::blank()];
        let mut cur = 0usize;
        let mut tj = blank_tip_jacobian();
        if !self.evaluate_into(&x, goal, faces, &mut bufs[0], &mut tj) {
            return None;
        }
        let mut mu = opt.regularization;
        let polish = T::lit(100.0) * opt.tolerance;
        let mut cost = bufs[0].ss + self.reg_cost(&x, reference, mu);
        let mut lambda = T::lit(1e-3);
        let mut nu = two;
        let mut iterations = 0;
        let mut stalled = false;
        let mut slow = 0;
        // which variables may move at all (on the face, with a non-empty range)
        let mut movable = [false; MAX_COUNTS];
        let mut inv_scale = [T::zero(); MAX_COUNTS];
        for k in 0..n {
            movable[k] = bounds.hi[k] > bounds.lo[k];
            inv_scale[k] = T::one() / self.scale(k);
        }
        let tiny = T::lit(1e-24);
        // work arrays, allocated once per run; only their leading n x n blocks are used
        let mut h = [[T::zero(); MAX_COUNTS]; MAX_COUNTS];
        let mut m = [[T::zero(); MAX_COUNTS]; MAX_COUNTS];
        while !self.reached(&bufs[cur], goal) {
            if iterations >= opt.max_iterations {
                break;
            }
            iterations += 1;
            let [b0, b1] = &mut bufs;
            let (e, et) = if cur == 0 { (&*b0, b1) } else { (&*b1, b0) };
            if mu == opt.regularization && mu > T::zero() && math::sqrt(e.target_ss) < polish {
                // close to the target: weaken the regularisation 100-fold so it cannot
                // bias the residual (its bias scales with mu²), while directions the
                // target hardly sees stay anchored to the current configuration
                mu *= T::lit(0.01);
                cost = e.ss + self.reg_cost(&x, reference, mu);
            }
            // Gradient and Gauss-Newton matrix of cost/2 from the target rows, the
            // violated envelopes and the regularisation: the true local model.
            let mut g = [T::zero(); MAX_COUNTS];
            for k in 0..n {
                let mut acc = T::zero();
                for i in 0..e.rows {
                    acc += e.j[i][k] * e.r[i];
                }
                let d2 = inv_scale[k] * inv_scale[k];
                g[k] = acc + mu * mu * d2 * (x[k] - reference[k]);
                for l in 0..=k {
                    let mut acc = T::zero();
                    for i in 0..e.rows {
                        acc += e.j[i][k] * e.j[i][l];
                    }
                    h[k][l] = acc;
                }
                h[k][k] += mu * mu * d2;
            }
            for r in 0..e.env_len {
                let (j, dh, grad) = e.env[r];
                if dh > T::zero() {
                    for a in 0..3 {
                        g[3 * j + a] += wh2 * dh * grad[a];
                        for b in 0..=a {
                            h[3 * j + a][3 * j + b] += wh2 * grad[a] * grad[b];
                        }
                    }
                }
            }
            for k in 0..n {
                for l in 0..k {
                    h[l][k] = h[k][l];
                }
            }
            // The damped step, retried with more damping until accepted. A step whose
            // linearisation leaves an envelope is re-solved with that envelope's
            // linearised constraint h + grad h . step = h_max as a heavy row ("virtual"
            // row), so it slides along the envelope instead of bouncing off it.
            let mut accepted = false;
            let mut attempts = 0;
            while lambda < T::lit(1e12) && attempts < 40 {
                attempts += 1;
                let mut gs = g;
                // per section: the envelope row used as a virtual row, if any
                let mut virt = [usize::MAX; MAX_SECTIONS];
                let mut step = [T::zero(); MAX_COUNTS];
                let mut solved = false;
                for pass in 0..2 {
                    let mut free = [0usize; MAX_COUNTS];
                    let mut nf = 0;
                    for k in 0..n {
                        if !movable[k] {
                            continue;
                        }
                        let (lo, hi) = (bounds.lo[k], bounds.hi[k]);
                        if (x[k] <= lo && gs[k] > T::zero()) || (x[k] >= hi && gs[k] < T::zero()) {
                            continue;
                        }
                        free[nf] = k;
                        nf += 1;
                    }
                    if nf == 0 {
                        break;
                    }
                    let mut rhs = [T::zero(); MAX_COUNTS];
                    for a in 0..nf {
                        let ka = free[a];
                        let va = virt[ka / 3];
                        for b in 0..=a {
                            let kb = free[b];
                            let mut v = h[ka][kb];
                            if va != usize::MAX && kb / 3 == ka / 3 {
                                let grad = e.env[va].2;
                                v += wh2 * grad[ka % 3] * grad[kb % 3];
                            }
                            m[a][b] = v;
                        }
                        let d2 = inv_scale[ka] * inv_scale[ka];
                        m[a][a] += lambda * (h[ka][ka] + tiny * d2) + tiny * d2;
                        rhs[a] = -gs[ka];
                    }
                    if !cholesky_solve(&mut m, &mut rhs, nf) {
                        break;
                    }
                    step = [T::zero(); MAX_COUNTS];
                    for a in 0..nf {
                        step[free[a]] = rhs[a];
                    }
                    solved = true;
                    if pass == 1 {
                        break;
                    }
                    let mut more = false;
                    for r in 0..e.env_len {
                        let (j, dh, grad) = e.env[r];
                        if dh > T::zero() {
                            continue;
                        }
                        let lin = dh + (0..3).fold(T::zero(), |a, i| a + grad[i] * step[3 * j + i]);
                        if lin > T::zero() {
                            virt[j] = r;
                            for i in 0..3 {
                                gs[3 * j + i] += wh2 * dh * grad[i];
                            }
                            more = true;
                        }
                    }
                    if !more {
                        break;
                    }
                }
                if !solved {
                    lambda *= nu;
                    nu = nu + nu;
                    continue;
                }
                let mut trial = x;
                for k in 0..n {
                    trial[k] += step[k];
                }
                let mut trial = bounds.clamp(&trial);
                let mut valid = self.evaluate_into(&trial, goal, faces, et, &mut tj);
                if valid && et.outside {
                    // second-order correction: back onto the (curved) envelope
                    if let Some(r) = self.repair(&trial, bounds, faces, 6) {
                        trial = r;
                        valid = self.evaluate_into(&trial, goal, faces, et, &mut tj);
                    }
                }
                let mut step_norm = T::zero();
                for k in 0..n {
                    step[k] = trial[k] - x[k];
                    let s = step[k] * inv_scale[k];
                    step_norm += s * s;
                }
                if step_norm <= T::lit(1e-28) {
                    stalled = true;
                    break;
                }
                // predicted decrease of the cost (true local model) for the taken step
                let mut pred = T::zero();
                for k in 0..n {
                    let hk = (0..n).fold(T::zero(), |a, l| a + h[k][l] * step[l]);
                    pred -= two * g[k] * step[k] + step[k] * hk;
                }
                if valid {
                    let ct = et.ss + self.reg_cost(&trial, reference, mu);
                    let actual = cost - ct;
                    if actual > T::zero() {
                        let rho = if pred > T::zero() { actual / pred } else { T::one() };
                        let t = two * rho - T::one();
                        lambda *= T::lit(1.0 / 3.0).max(T::one() - t * t * t);
                        nu = two;
                        slow = if actual <= T::lit(1e-10) * cost {
                            slow + 1
                        } else {
                            0
                        };
                        x = trial;
                        cost = ct;
                        accepted = true;
                        break;
                    }
                }
                lambda *= nu;
                nu = nu + nu;
            }
            if accepted {
                cur = 1 - cur;
            }
            if !accepted || slow >= 3 {
                stalled = true;
            }
            if stalled {
                let e = &bufs[cur];
                if mu > T::zero() && !e.outside && e.position_error > opt.tolerance {
                    // the regularisation may be what holds the solution: drop it
                    mu = T::zero();
                    cost = e.ss;
                    lambda = T::lit(1e-3);
                    nu = two;
                    slow = 0;
                    stalled = false;
                    continue;
                }
                break;
            }
        }
        let mut e = &bufs[cur];
        let mut repaired = Eval::blank();
        if e.outside {
            x = self.repair(&x, bounds, faces, 30)?;
            if !self.evaluate_into(&x, goal, faces, &mut repaired, &mut tj) || repaired.outside {
                return None;
            }
            e = &repaired;
        }
        Some(Run {
            x,
            target_ss: e.target_ss,
            position_error: e.position_error,
            tangent_error: e.tangent_error,
            converged: self.reached(e, goal),
            stalled,
            iterations,
        })
    }

    fn inside_envelopes(&self, x: &[T; MAX_COUNTS]) -> bool {
        (0..self.robot.len()).all(|j| {
            self.envelopes[j].as_ref().is_none_or(|e| {
                // mask 0: the value only, skipping the monomials of channels at 0
                e.leverage_with_gradient_masked([x[3 * j], x[3 * j + 1], x[3 * j + 2]], 0)
                    .0
                    <= e.max_leverage
            })
        })
    }

    /// Moves every section that violates its envelope back inside: Newton steps on
    /// h(sigma) = h_max along its gradient, within the run's bounds; the face's most
    /// central training row if that fails, except for a trial point (`max_iter` < 30),
    /// which is then left as it is (`None`).
    fn repair(
        &self,
        x: &[T; MAX_COUNTS],
        bounds: &Bounds<T>,
        faces: &[u8; MAX_SECTIONS],
        max_iter: usize,
    ) -> Option<[T; MAX_COUNTS]> {
        let mut out = *x;
        for j in 0..self.robot.len() {
            let Some(env) = self.envelopes[j].as_ref() else {
                continue;
            };
            let (lo, hi) = (&bounds.lo[3 * j..3 * j + 3], &bounds.hi[3 * j..3 * j + 3]);
            let clamp = |c: [T; 3]| -> [T; 3] { core::array::from_fn(|i| c[i].max(lo[i]).min(hi[i])) };
            let mut c = [out[3 * j], out[3 * j + 1], out[3 * j + 2]];
            let goal = env.max_leverage * (T::one() - T::lit(1e-6));
            let mut ok = env.leverage_with_gradient_masked(c, 0).0 <= env.max_leverage;
            let mut iter = 0;
            while !ok && iter < max_iter {
                iter += 1;
                let (h, g) = env.leverage_with_gradient_masked(c, faces[j]);
                let mut gg = T::zero();
                let mut dir = [T::zero(); 3];
                for i in 0..3 {
                    let blocked = !(hi[i] > lo[i])
                        || (c[i] <= lo[i] && g[i] > T::zero())
                        || (c[i] >= hi[i] && g[i] < T::zero());
                    if !blocked {
                        dir[i] = g[i];
                        gg += g[i] * g[i];
                    }
                }
                if !(gg > T::zero()) {
                    break;
                }
                let t = (h - goal) / gg;
                c = clamp(core::array::from_fn(|i| c[i] - t * dir[i]));
                ok = env.leverage_with_gradient_masked(c, 0).0 <= env.max_leverage;
            }
            if !ok {
                if max_iter < 30 {
                    // a trial point: leave it to the penalty rather than jump away
                    return None;
                }
                c = clamp(env.anchor(faces[j])?);
                if !env.contains(c) {
                    return None;
                }
            }
            out[3 * j..3 * j + 3].copy_from_slice(&c);
        }
        Some(out)
    }

    fn solve_goal(&self, goal: &Goal<T>, reference: &[T; MAX_COUNTS], local: bool) -> IkSolution<T> {
        let sections = self.robot.len();
        let n = self.robot.count_len();
        let faces_of = |x: &[T; MAX_COUNTS]| {
            let mut f = [0u8; MAX_SECTIONS];
            for j in 0..sections {
                f[j] = self.limits[j].face_of([x[3 * j], x[3 * j + 1], x[3 * j + 2]]);
            }
            f
        };
        let faces0 = faces_of(reference);
        let mut best: Option<Run<T>> = None;
        let mut iterations = 0;
        let mut starts = 0;
        let max_starts = self.options.max_starts.clamp(1, MAX_STARTS);
        // a seed much nearer the target than the current tip goes first; the sorted
        // list of the nearest seeds is only built when a second start is needed
        let mut nearest = [usize::MAX; MAX_STARTS];
        let mut sorted = false;
        let mut best_d = T::one() / T::zero();
        for i in 0..self.seed_len {
            let d = (self.seed_tips[i] - goal.position).norm_squared();
            if d < best_d {
                best_d = d;
                nearest[0] = i;
            }
        }
        let seed_first = !local
            && nearest[0] < self.seed_len
            && self.robot.tip(&reference[..n]).map_or(true, |p| {
                let r = T::lit(SEED_FIRST_RATIO);
                best_d < r * r * (p - goal.position).norm_squared()
            });
        let alternatives: usize = (0..sections)
            .map(|j| (self.limits[j].faces.count_ones() as usize).saturating_sub(1))
            .sum();
        let sequence = 3 + alternatives + MAX_STARTS;
        for k in 0..sequence {
            if starts >= max_starts {
                break;
            }
            let order = if seed_first && k < 2 { 1 - k } else { k };
            if starts >= 1 && !sorted {
                nearest = self.nearest_seeds(&goal.position);
                sorted = true;
            }
            if local && (order == 1 || order == 2 || order >= 3 + alternatives) {
                continue;
            }
            let Some((start, faces)) = self.start(order, reference, &faces0, &nearest, local) else {
                continue;
            };
            let faces = faces.unwrap_or_else(|| faces_of(&start));
            starts += 1;
            let bounds = self.bounds(&faces, local.then_some(reference));
            let Some(run) = self.run(&start, &bounds, &faces, reference, goal) else {
                continue;
            };
            iterations += run.iterations;
            let better = match &best {
                None => true,
                Some(b) => {
                    (run.converged && !b.converged)
                        || (run.converged == b.converged && run.target_ss < b.target_ss)
                }
            };
            if better {
                best = Some(run);
            }
            if run.converged {
                break;
            }
        }
        let best =
            best.unwrap_or_else(|| self.fallback(reference, &self.bounds(&faces0, None), &faces0, goal));
        let status = if best.converged {
            IkStatus::Converged
        } else if best.stalled {
            IkStatus::Unreachable
        } else {
            IkStatus::IterationLimit
        };
        let mut counts = [T::zero(); MAX_COUNTS];
        counts[..n].copy_from_slice(&best.x[..n]);
        IkSolution {
            counts,
            len: n,
            residual: best.position_error,
            tangent_error: best.tangent_error,
            iterations,
            starts,
            status,
            converged: best.converged,
        }
    }

    /// A configuration in the region when no start produced a valid run (only for
    /// degenerate models): the projected current configuration, repaired into the
    /// envelopes; its errors are reported as infinite if it cannot be evaluated.
    fn fallback(
        &self,
        reference: &[T; MAX_COUNTS],
        bounds: &Bounds<T>,
        faces: &[u8; MAX_SECTIONS],
        goal: &Goal<T>,
    ) -> Run<T> {
        let x = bounds.clamp(reference);
        let x = self.repair(&x, bounds, faces, 30).unwrap_or(x);
        let inf = T::one() / T::zero();
        let (pe, te, ss) = match self.evaluate(&x, goal, faces) {
            Some(e) => (e.position_error, e.tangent_error, e.target_ss),
            None => (inf, inf, inf),
        };
        Run {
            x,
            target_ss: ss,
            position_error: pe,
            tangent_error: te,
            converged: false,
            stalled: true,
            iterations: 0,
        }
    }

    /// Indices of the seeds whose tips are nearest `p`, nearest first (ties: lower
    /// index); `usize::MAX` past the table's end.
    fn nearest_seeds(&self, p: &Vector3<T>) -> [usize; MAX_STARTS] {
        let mut idx = [usize::MAX; MAX_STARTS];
        let mut dist = [T::one() / T::zero(); MAX_STARTS];
        for i in 0..self.seed_len {
            let d = (self.seed_tips[i] - p).norm_squared();
            if !(d < dist[MAX_STARTS - 1]) {
                continue;
            }
            let mut k = MAX_STARTS - 1;
            while k > 0 && d < dist[k - 1] {
                dist[k] = dist[k - 1];
                idx[k] = idx[k - 1];
                k -= 1;
            }
            dist[k] = d;
            idx[k] = i;
        }
        idx
    }

    /// Start `k` of the fixed sequence: the current configuration on its own faces; the
    /// two seeds nearest the target; the current configuration with one multi-face
    /// section moved to each of its other faces; the further seeds by distance. Faces
    /// `None` mean "the start's own faces".
    fn start(
        &self,
        k: usize,
        reference: &[T; MAX_COUNTS],
        faces0: &[u8; MAX_SECTIONS],
        nearest: &[usize; MAX_STARTS],
        local: bool,
    ) -> Option<([T; MAX_COUNTS], Option<[u8; MAX_SECTIONS]>)> {
        let seed = |i: usize| {
            nearest
                .get(i)
                .filter(|&&s| s < self.seed_len)
                .map(|&s| (self.seed_counts[s], None))
        };
        if k == 0 {
            return Some((*reference, Some(*faces0)));
        }
        if k <= 2 {
            return seed(k - 1);
        }
        let mut idx = k - 3;
        for j in 0..self.robot.len() {
            for f in 0..8u8 {
                if self.limits[j].faces & (1 << f) == 0 || f == faces0[j] {
                    continue;
                }
                if idx == 0 {
                    let c = [reference[3 * j], reference[3 * j + 1], reference[3 * j + 2]];
                    if local && CountDomain::pattern(c) & !f != 0 {
                        // switching to this face would release a non-zero count: a jump
                        return None;
                    }
                    let mut faces = *faces0;
                    faces[j] = f;
                    return Some((*reference, Some(faces)));
                }
                idx -= 1;
            }
        }
        seed(2 + idx)
    }
}

/// SplitMix64: a fixed integer hash, for deterministic mixing.
fn splitmix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Number of steps of at most `max_step` from `a` to `b` (at least 1).
fn steps<T: Real>(a: &Vector3<T>, b: &Vector3<T>, max_step: T) -> usize {
    let d = (*b - *a).norm() / max_step;
    let n = d.ceil().to_f64();
    if n.is_finite() && n >= 1.0 {
        n.min(1e6) as usize
    } else {
        1
    }
}

/// Solves m x = b in place for the leading n x n block of a symmetric positive definite
/// m (Cholesky); false when m is not numerically positive definite.
fn cholesky_solve<T: Real>(m: &mut [[T; MAX_COUNTS]; MAX_COUNTS], b: &mut [T; MAX_COUNTS], n: usize) -> bool {
    for j in 0..n {
        let mut d = m[j][j];
        for k in 0..j {
            d -= m[j][k] * m[j][k];
        }
        if !(d > T::zero()) || !d.is_finite() {
            return false;
        }
        let d = math::sqrt(d);
        m[j][j] = d;
        for i in (j + 1)..n {
            let mut s = m[i][j];
            for k in 0..j {
                s -= m[i][k] * m[j][k];
            }
            m[i][j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= m[i][k] * b[k];
        }
        b[i] = s / m[i][i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in (i + 1)..n {
            s -= m[k][i] * b[k];
        }
        b[i] = s / m[i][i];
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{PlanarModel, Poly27};
    use crate::robot::CalibratedSection;
    use crate::section::Section;

    fn planar_robot() -> Robot<f64> {
        let m = CalibratedSection {
            section: Section::thesis_middle(),
            model: CountModel::Planar(PlanarModel::thesis_middle()),
        };
        let d = CalibratedSection {
            section: Section::thesis_distal(),
            model: CountModel::Planar(PlanarModel::thesis_distal()),
        };
        Robot::new(&[m, d], crate::THESIS_SECTION_OFFSET_RAD).unwrap()
    }

    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*state >> 11) as f64) / ((1u64 << 53) as f64)
    }

    #[test]
    fn maximal_faces_of_patterns() {
        // the thesis' middle data: every pattern but "all three" (and "none")
        assert_eq!(maximal_faces(0b0111_1110), (1 << 3) | (1 << 5) | (1 << 6));
        assert_eq!(maximal_faces(0xff), 1 << 7);
        assert_eq!(maximal_faces(0b1000_0000), 1 << 7);
        assert_eq!(maximal_faces(0b0001_0110), (1 << 1) | (1 << 2) | (1 << 4));
        assert_eq!(maximal_faces(0b0000_0001), 1);
    }

    #[test]
    fn limits_from_a_middle_like_domain() {
        let domain = CountDomain {
            range: [[0.0f64, 66.0], [0.0, 108.0], [0.0, 46.0]],
            patterns: 0b0111_1110,
        };
        let lim = SectionLimits::from_domain(&domain);
        assert_eq!(lim.upper, [66.0, 108.0, 46.0]);
        assert!(lim.contains([10.0, 20.0, 0.0]));
        assert!(lim.contains([0.0, 0.0, 0.0]));
        assert!(!lim.contains([10.0, 20.0, 1.0]), "unseen pattern");
        assert!(!lim.contains([70.0, 0.0, 0.0]), "outside the range");
        assert!(!lim.contains([-1.0, 0.0, 0.0]));
        // the unseen pattern loses its smallest count
        assert_eq!(
            lim.project([10.0, 20.0, 1.0], lim.face_of([10.0, 20.0, 1.0])),
            [10.0, 20.0, 0.0]
        );
        let planar = SectionLimits::from_model(&CountModel::Planar(PlanarModel::<f64>::thesis_distal()));
        assert!(planar.contains([1e4, 3.0, 7.0]));
        assert!(!planar.contains([-0.5, 3.0, 7.0]));
    }

    #[test]
    fn envelope_leverage_is_the_hat_value() {
        let mut st = 5u64;
        let mut counts = [[0.0f64; 3]; 60];
        for c in counts.iter_mut() {
            *c = [
                (lcg(&mut st) * 50.0).round(),
                (lcg(&mut st) * 60.0).round(),
                (lcg(&mut st) * 40.0).round(),
            ];
        }
        let env = CoverageEnvelope::from_training_counts(&counts, 1.0).unwrap();
        // hat values of the training rows: in [0, 1] and summing to the rank (27)
        let sum: f64 = counts.iter().map(|c| env.leverage(*c)).sum();
        assert!((sum - 27.0).abs() < 1e-6, "{sum}");
        assert!(counts.iter().all(|c| env.leverage(*c) <= 1.0 + 1e-9));
        assert!(!env.contains([500.0, 500.0, 500.0]));
        assert!(!env.seeds().is_empty() && env.seeds().iter().all(|s| env.contains(*s)));
        // gradient against central differences, full and masked
        for c in [[10.0, 20.0, 5.0], [30.0, 0.0, 12.0], [0.0, 0.0, 0.0]] {
            let (h, g) = env.leverage_with_gradient(c);
            assert!((h - env.leverage(c)).abs() < 1e-12);
            for i in 0..3 {
                let (mut p, mut q) = (c, c);
                p[i] += 1e-4;
                q[i] -= 1e-4;
                let fd = (env.leverage(p) - env.leverage(q)) / 2e-4;
                assert!(
                    (fd - g[i]).abs() < 1e-6 * (1.0 + g[i].abs()),
                    "{c:?} {i}: {fd} {}",
                    g[i]
                );
            }
            let (hm, gm) = env.leverage_with_gradient_masked(c, 0b101);
            assert!((hm - h).abs() < 1e-12 * (1.0 + h));
            assert!((gm[0] - g[0]).abs() < 1e-9 * (1.0 + g[0].abs()) && gm[1] == 0.0);
        }
        // never-excited directions are (nearly) infinitely uncertain
        let mut pairs = [[0.0f64; 3]; 40];
        for (i, c) in pairs.iter_mut().enumerate() {
            c[i % 3] = 1.0 + (i / 3) as f64;
            c[(i + 1) % 3] = (i % 7) as f64;
        }
        let env2 = CoverageEnvelope::from_training_counts(&pairs, 1.0).unwrap();
        assert!(env2.leverage([5.0, 5.0, 5.0]) > 1e6);
        assert!(env2.leverage([5.0, 3.0, 0.0]) < 1.0);
        assert_eq!(
            CoverageEnvelope::<f64>::from_training_counts(&[], 1.0).unwrap_err(),
            FitError::NoRows
        );
    }

    #[test]
    fn round_trip_planar_robot() {
        let robot = planar_robot();
        let solver = IkSolver::new(&robot);
        let mut st = 9u64;
        for _ in 0..200 {
            let truth: [f64; 6] = core::array::from_fn(|_| lcg(&mut st) * 60.0);
            let start: [f64; 6] = core::array::from_fn(|_| lcg(&mut st) * 60.0);
            let p = robot.tip(&truth).unwrap();
            let sol = solver.solve(&IkTarget::position(p), &start).unwrap();
            assert!(sol.converged, "{sol:?}");
            assert_eq!(sol.status, IkStatus::Converged);
            assert!(sol.residual <= solver.options.tolerance);
            assert!((robot.tip(sol.counts()).unwrap() - p).norm() <= solver.options.tolerance);
            assert!(solver.is_supported(sol.counts()));
        }
    }

    #[test]
    fn tangent_targets() {
        let robot = planar_robot();
        let solver = IkSolver::new(&robot);
        let mut st = 21u64;
        for _ in 0..50 {
            let truth: [f64; 6] = core::array::from_fn(|_| lcg(&mut st) * 50.0);
            let pose = robot.pose(&truth).unwrap();
            let t = pose.rotation.column(2).into_owned() * 3.0; // any length
            let sol = solver
                .solve(&IkTarget::with_tangent(pose.translation, t), &[0.0; 6])
                .unwrap();
            assert!(sol.converged, "{sol:?}");
            assert!(sol.tangent_error <= solver.options.tangent_tolerance);
            let got = robot.pose(sol.counts()).unwrap().rotation.column(2).into_owned();
            assert!(got.dot(&t.normalize()) > 1.0 - 1e-8);
        }
    }

    #[test]
    fn current_configuration_that_already_reaches_is_returned() {
        let robot = planar_robot();
        let solver = IkSolver::new(&robot);
        let c = [10.0, 0.0, 5.0, 0.0, 20.0, 3.0];
        let sol = solver
            .solve(&IkTarget::position(robot.tip(&c).unwrap()), &c)
            .unwrap();
        assert_eq!(sol.counts(), &c);
        assert_eq!(sol.iterations, 0);
    }

    #[test]
    fn deterministic_and_unreachable() {
        let robot = planar_robot();
        let solver = IkSolver::new(&robot);
        let far = IkTarget::position(Vector3::new(0.0, 0.0, 5.0));
        let a = solver.solve(&far, &[1.0; 6]).unwrap();
        let b = solver.solve(&far, &[1.0; 6]).unwrap();
        assert_eq!(a, b);
        assert!(!a.converged);
        assert_eq!(a.status, IkStatus::Unreachable);
        assert!(a.counts().iter().all(|c| c.is_finite() && *c >= 0.0));
        // the closest reachable point to a target far above is (nearly) straight up
        let tip = robot.tip(a.counts()).unwrap();
        assert!((a.residual - (5.0 - tip.z)).abs() < 1e-3 * 5.0);
        assert!(tip.z > 0.75, "{tip:?}");
    }

    #[test]
    fn invalid_input_is_an_error() {
        let solver = IkSolver::new(&planar_robot());
        let ok = IkTarget::position(Vector3::new(0.0, 0.0, 0.7));
        assert_eq!(solver.solve(&ok, &[0.0; 3]).unwrap_err(), Error::CountsLength);
        assert_eq!(
            solver.solve(&ok, &[f64::NAN; 6]).unwrap_err(),
            Error::NonFinite(Quantity::Count)
        );
        let nan = IkTarget::position(Vector3::new(f64::NAN, 0.0, 0.7));
        assert_eq!(
            solver.solve(&nan, &[0.0; 6]).unwrap_err(),
            Error::NonFinite(Quantity::Target)
        );
        let zero_t = IkTarget::with_tangent(Vector3::new(0.0, 0.0, 0.7), Vector3::zeros());
        assert_eq!(
            solver.solve(&zero_t, &[0.0; 6]).unwrap_err(),
            Error::NonFinite(Quantity::Target)
        );
        let mut s2 = solver.clone();
        assert!(s2
            .set_limits(
                5,
                SectionLimits {
                    lower: [0.0; 3],
                    upper: [1.0; 3],
                    faces: 1 << 7
                }
            )
            .is_err());
        assert!(s2
            .set_limits(
                0,
                SectionLimits {
                    lower: [2.0; 3],
                    upper: [1.0; 3],
                    faces: 1 << 7
                }
            )
            .is_err());
    }

    #[test]
    fn straight_line_path_is_continuous() {
        let robot = planar_robot();
        let solver = IkSolver::new(&robot);
        let start = [20.0, 0.0, 5.0, 0.0, 10.0, 0.0];
        let goal = robot.tip(&[0.0, 30.0, 0.0, 25.0, 0.0, 4.0]).unwrap();
        let p0 = robot.tip(&start).unwrap();
        let step = 0.005;
        let n = solver.path_steps(&start, &[goal], step).unwrap();
        assert_eq!(n, ((goal - p0).norm() / step).ceil() as usize);
        let mut out = [solver.solve(&IkTarget::position(p0), &start).unwrap(); 256];
        assert_eq!(
            solver.path(&start, &[goal], step, &mut out[..n - 1]).unwrap_err(),
            Error::OutputLength
        );
        assert_eq!(solver.path(&start, &[goal], step, &mut out).unwrap(), n);
        let mut prev = start;
        for (i, s) in out[..n].iter().enumerate() {
            assert!(s.converged, "step {i}");
            let target = p0 + (goal - p0) * ((i + 1) as f64 / n as f64);
            assert!((robot.tip(s.counts()).unwrap() - target).norm() < 1e-5);
            let jump = s
                .counts()
                .iter()
                .zip(prev.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(jump < 10.0, "step {i}: jump of {jump} counts");
            prev.copy_from_slice(s.counts());
        }
    }

    #[test]
    fn poly27_faces_are_respected() {
        // a middle-like section: linear model, data never pulls all three tendons
        let mut c = [[0.0; 4]; 27];
        for (ch, k) in [(0usize, 9usize), (1, 3), (2, 1)] {
            c[k][0] = -2e-4;
            c[k][1 + ch] = -1.3e-5;
        }
        let domain = CountDomain {
            range: [[0.0, 100.0]; 3],
            patterns: 0b0111_1110,
        };
        let sec = CalibratedSection {
            section: Section::thesis_middle(),
            model: CountModel::Poly27(Poly27 {
                coefficients: c,
                domain,
            }),
        };
        let robot = Robot::new(&[sec, sec], -0.7).unwrap();
        let solver = IkSolver::new(&robot);
        let mut st = 3u64;
        for _ in 0..100 {
            let mut truth: [f64; 6] = core::array::from_fn(|_| lcg(&mut st) * 80.0);
            truth[(lcg(&mut st) * 3.0) as usize] = 0.0;
            truth[3 + (lcg(&mut st) * 3.0) as usize] = 0.0;
            // a start with all three counts pulled (unsupported) is projected first
            let start: [f64; 6] = core::array::from_fn(|_| 5.0 + lcg(&mut st) * 50.0);
            let sol = solver
                .solve(&IkTarget::position(robot.tip(&truth).unwrap()), &start)
                .unwrap();
            assert!(solver.is_supported(sol.counts()));
            for j in 0..2 {
                assert!(sol.counts()[3 * j..3 * j + 3].contains(&0.0));
            }
            assert!(sol.converged, "{sol:?}");
        }
    }

    #[test]
    fn f32_solver_works() {
        let m = CalibratedSection {
            section: Section::<f32>::thesis_distal(),
            model: CountModel::Planar(PlanarModel::thesis_distal()),
        };
        let robot = Robot::new(&[m], 0.0f32).unwrap();
        let solver = IkSolver::new(&robot);
        let truth = [20.0f32, 0.0, 7.0];
        let p = robot.tip(&truth).unwrap();
        let sol = solver.solve(&IkTarget::position(p), &[1.0, 1.0, 1.0]).unwrap();
        assert!(sol.converged, "{sol:?}");
        assert!(sol.residual <= solver.options.tolerance);
    }
}
