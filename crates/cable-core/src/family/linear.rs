//! The model: weights on a basis, with its posterior precision factor and noise.

use core::fmt;

use crate::dense::semidefinite_cholesky;

use super::{
    Actuation, ActuationJacobian, Basis, CountDomain, Coverage, InputMap, Real, MAX_TERMS, PACKED_LEN,
};

/// Index of element (i, j), i >= j, of a packed lower triangle (row by row).
#[inline]
pub const fn packed_index(i: usize, j: usize) -> usize {
    i * (i + 1) / 2 + j
}

/// Why a [`BasisModel`] is not usable (from a calibration file, say).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ModelError {
    /// The basis has no features or more than [`MAX_TERMS`].
    TermCount,
    /// A scale, length scale, signal variance or centre is not finite and positive
    /// (centres: finite).
    InvalidBasis,
    /// A weight is not finite.
    NonFiniteWeight,
    /// The precision factor has a non-finite entry or a diagonal entry <= 0.
    InvalidPrecision,
    /// The noise covariance is not finite, symmetric and positive semi-definite.
    InvalidNoise,
    /// The domain or the training thresholds are invalid.
    InvalidDomain,
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ModelError::TermCount => "the basis must have between 1 and 52 features",
            ModelError::InvalidBasis => {
                "the input scales, length scales and signal variance must be finite and positive"
            }
            ModelError::NonFiniteWeight => "a weight is not finite",
            ModelError::InvalidPrecision => "the precision factor must be finite with a positive diagonal",
            ModelError::InvalidNoise => {
                "the noise covariance must be finite, symmetric and positive semi-definite"
            }
            ModelError::InvalidDomain => "the count domain or the training thresholds are invalid",
        })
    }
}

impl core::error::Error for ModelError {}

/// Whether a prediction's covariance is meaningful.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum UncertaintyStatus {
    /// A finite covariance.
    Bounded,
    /// The data leave a direction that this input excites undetermined: the variance is
    /// unbounded (the covariance is reported as +inf).
    Unbounded,
    /// The model carries no uncertainty (the thesis' printed coefficients, the planar
    /// model); the covariance is reported as NaN.
    Unavailable,
}

/// A prediction of the observed tendon length changes with its covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObservedPrediction<T: Real> {
    /// Predicted observed length changes l1, l2, l3 (m).
    pub observed: [T; 3],
    /// Leverage q = f^T A^-1 f of the input (over the determined features).
    pub leverage: T,
    /// Covariance of a new measurement, (1 + q) Sigma (m²); +inf when unbounded.
    pub covariance: [[T; 3]; 3],
    /// Covariance of the predicted mean, q Sigma (m²); +inf when unbounded.
    pub mean_covariance: [[T; 3]; 3],
    /// Whether the covariances are finite.
    pub status: UncertaintyStatus,
}

/// Where an input lies relative to the data a model was fitted on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Assessment<T: Real> {
    /// Per-channel range and activity pattern ([`CountDomain::classify`]).
    pub coverage: Coverage,
    /// Leverage q of the input.
    pub leverage: T,
    /// The largest leverage of a training row: a larger q is beyond the data.
    pub max_training_leverage: T,
    /// Kernel models: the distance to the nearest centre in length-scale units, and the
    /// largest such distance of a training row.
    pub centre_distance: Option<(T, T)>,
    /// Whether the variance is bounded (no undetermined feature is excited).
    pub bounded: bool,
}

impl<T: Real> Assessment<T> {
    /// True when any test says the input lies outside the data: a channel outside its
    /// range, an unseen activity pattern, a leverage above every training row's, a
    /// kernel input farther from the centres than any training row, or an undetermined
    /// direction.
    pub fn extrapolates(&self) -> bool {
        self.coverage != Coverage::Covered
            || !(self.leverage <= self.max_training_leverage)
            || matches!(self.centre_distance, Some((d, max)) if !(d <= max))
            || !self.bounded
    }
}

/// Number of output slots of a [`BasisModel`]: 3 for [`Output::Observed`], 4 for
/// [`Output::Polar`].
pub const OUTPUTS: usize = 4;

/// What the model's outputs y = W^T f are.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Output<T: Real> {
    /// y = (l1, l2, l3): the observed length changes (m); the fourth slot is unused.
    Observed,
    /// y = (s - L0, phi, sqrt(phi) cos theta, sqrt(phi) sin theta): extension, bending
    /// angle and a direction weighted by sqrt(phi), so that magnitude and direction of the
    /// bend are learned apart (a mean of bending vectors whose directions scatter is too
    /// short; a mean of magnitudes is not). The shape is phi (cos, sin) theta with
    /// theta = atan2(y4, y3) and phi = max(y2, 0); `layout` maps (s - L0, u_x, u_y) to the
    /// observed changes (the section's eqs. 5.20-5.22, row i = (1, -r cos b_i, -r sin b_i)).
    Polar {
        /// The section's forward layout map.
        layout: [[T; 3]; 3],
    },
}

impl<T: Real> Output<T> {
    /// Number of outputs used.
    #[inline]
    pub fn len(&self) -> usize {
        match self {
            Output::Observed => 3,
            Output::Polar { .. } => 4,
        }
    }

    /// Always false.
    #[inline]
    pub fn is_empty(&self) -> bool {
        false
    }

    /// The forward layout map of a section: observed = layout (s - L0, u_x, u_y).
    pub fn layout_of(section: &super::Section<T>) -> [[T; 3]; 3] {
        let a = section.tendon_angles();
        let r = section.tendon_radius();
        core::array::from_fn(|i| [T::one(), -r * a[i].cos(), -r * a[i].sin()])
    }

    /// The observed length changes of outputs y and d(observed)/dy (3 x 4).
    #[inline]
    pub fn apply(&self, y: &[T; OUTPUTS]) -> ([T; 3], [[T; OUTPUTS]; 3]) {
        match self {
            Output::Observed => {
                let mut j = [[T::zero(); OUTPUTS]; 3];
                for (i, row) in j.iter_mut().enumerate() {
                    row[i] = T::one();
                }
                ([y[0], y[1], y[2]], j)
            }
            Output::Polar { layout } => {
                let (phi, dphi) = if y[1] > T::zero() {
                    (y[1], T::one())
                } else {
                    (T::zero(), T::zero())
                };
                let rho = (y[2] * y[2] + y[3] * y[3]).sqrt();
                // direction (c, s) and d(c, s)/d(y3, y4); straight ahead when undefined
                let (c, s, dc, ds) = if rho > T::zero() {
                    let r3 = rho * rho * rho;
                    (
                        y[2] / rho,
                        y[3] / rho,
                        [y[3] * y[3] / r3, -y[2] * y[3] / r3],
                        [-y[2] * y[3] / r3, y[2] * y[2] / r3],
                    )
                } else {
                    (T::one(), T::zero(), [T::zero(); 2], [T::zero(); 2])
                };
                let shape = [y[0], phi * c, phi * s];
                // d shape / d y: rows (e, ux, uy), columns y1..y4
                let z = T::zero();
                let ds_dy = [
                    [T::one(), z, z, z],
                    [z, dphi * c, phi * dc[0], phi * dc[1]],
                    [z, dphi * s, phi * ds[0], phi * ds[1]],
                ];
                let mut obs = [T::zero(); 3];
                let mut jac = [[T::zero(); OUTPUTS]; 3];
                for i in 0..3 {
                    for k in 0..3 {
                        obs[i] += layout[i][k] * shape[k];
                        for m in 0..OUTPUTS {
                            jac[i][m] += layout[i][k] * ds_dy[k][m];
                        }
                    }
                }
                (obs, jac)
            }
        }
    }
}

/// A count model that is linear in its parameters (module docs of [`super`]):
/// outputs y = W^T f(z), z = input map of the counts, and the observed length changes
/// from y by [`Output`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BasisModel<T: Real> {
    /// Counts to basis input.
    pub input: InputMap<T>,
    /// Features.
    pub basis: Basis<T>,
    /// What the outputs are.
    pub output: Output<T>,
    /// `weights[k][j]`: weight of feature k for output j (for [`Output::Observed`]: the
    /// observed length change of tendon j, m); rows from `basis.len()` on and columns
    /// from `output.len()` on are zero.
    pub weights: [[T; OUTPUTS]; MAX_TERMS],
    /// Packed lower-triangular L (row by row, [`packed_index`]) with L L^T = A, the
    /// posterior precision of the weights in units of `noise`: Cov(W) = A^-1 (x) Sigma.
    /// Rows and columns of undetermined features are the identity.
    pub precision_factor: [T; PACKED_LEN],
    /// Residual covariance Sigma of the outputs (for [`Output::Observed`], of the observed
    /// length changes, m²); rows and columns from `output.len()` on are zero.
    pub noise: [[T; OUTPUTS]; OUTPUTS],
    /// Bit k set when feature k is undetermined by the data (its weights are 0).
    pub undetermined: u64,
    /// Whether the section compresses: compression c = max(l) and modeled = l - c
    /// (eqs. 5.23-5.25); otherwise c = 0 and modeled = observed.
    pub compresses: bool,
    /// Per-channel range and activity patterns of the training counts.
    pub domain: CountDomain<T>,
    /// The largest leverage of a training row.
    pub max_training_leverage: T,
    /// Whether counts outside the training range are clamped to it before the features
    /// are evaluated (constant extrapolation per channel, derivative 0 there), instead of
    /// extending the fitted function. Either way [`Self::assess`] flags them.
    pub clamp: bool,
}

/// Whether the leading k x k block of `s` is finite, symmetric and positive
/// semi-definite (Cholesky with a relative tolerance; the rest must be zero).
fn psd<T: Real>(s: &[[T; OUTPUTS]; OUTPUTS], k: usize) -> bool {
    let finite_sym = (0..OUTPUTS).all(|i| {
        (0..OUTPUTS)
            .all(|j| s[i][j].is_finite() && s[i][j] == s[j][i] && (i < k && j < k || s[i][j] == T::zero()))
    });
    if !finite_sym {
        return false;
    }
    let trace = (0..k).fold(T::zero(), |a, i| a + s[i][i].abs());
    let tol = T::lit(1e-9) * trace;
    semidefinite_cholesky(s, k, tol, tol).is_some()
}

impl<T: Real> BasisModel<T> {
    /// The counts the features are evaluated at: clamped to the training range when
    /// `clamp` is set. Also returns which channels were clamped.
    #[inline]
    pub fn effective_counts(&self, counts: [T; 3]) -> ([T; 3], [bool; 3]) {
        if !self.clamp {
            return (counts, [false; 3]);
        }
        let mut c = counts;
        let mut hit = [false; 3];
        for i in 0..3 {
            let [lo, hi] = self.domain.range[i];
            if c[i] < lo {
                c[i] = lo;
                hit[i] = true;
            } else if c[i] > hi {
                c[i] = hi;
                hit[i] = true;
            }
        }
        (c, hit)
    }

    /// Number of features.
    #[inline]
    pub fn terms(&self) -> usize {
        self.basis.len()
    }

    /// Whether feature k is undetermined.
    #[inline]
    pub fn is_undetermined(&self, k: usize) -> bool {
        k < 64 && self.undetermined & (1u64 << k) != 0
    }

    /// Checks everything a calibration file could get wrong.
    pub fn validate(&self) -> Result<(), ModelError> {
        let p = self.terms();
        if p == 0 || p > MAX_TERMS {
            return Err(ModelError::TermCount);
        }
        let pos = |x: T| x.is_finite() && x > T::zero();
        if !self.input.scale.iter().all(|&s| pos(s)) {
            return Err(ModelError::InvalidBasis);
        }
        if let Basis::Kernel(k) = &self.basis {
            let ok = k.length_scales.iter().all(|&l| pos(l))
                && pos(k.signal_variance)
                && k.centres[..k.len].iter().flatten().all(|c| c.is_finite())
                && k.max_training_distance >= T::zero();
            if !ok {
                return Err(ModelError::InvalidBasis);
            }
        }
        if !self.weights[..p].iter().flatten().all(|w| w.is_finite()) {
            return Err(ModelError::NonFiniteWeight);
        }
        for i in 0..p {
            for j in 0..=i {
                let v = self.precision_factor[packed_index(i, j)];
                if !v.is_finite() || (i == j && !(v > T::zero())) {
                    return Err(ModelError::InvalidPrecision);
                }
            }
        }
        let k = self.output.len();
        if let Output::Polar { layout } = &self.output {
            if !layout.iter().flatten().all(|v| v.is_finite()) {
                return Err(ModelError::InvalidBasis);
            }
        }
        if !psd(&self.noise, k) {
            return Err(ModelError::InvalidNoise);
        }
        let d = &self.domain;
        if d.range.iter().any(|r| !(r[0] <= r[1])) || !(self.max_training_leverage >= T::zero()) {
            return Err(ModelError::InvalidDomain);
        }
        Ok(())
    }

    #[inline]
    fn features(&self, counts: [T; 3]) -> [T; MAX_TERMS] {
        let (z, _) = self.input.map(self.effective_counts(counts).0);
        let mut f = [T::zero(); MAX_TERMS];
        self.basis.features(z, &mut f);
        f
    }

    #[inline]
    fn combine(&self, f: &[T; MAX_TERMS]) -> [T; OUTPUTS] {
        let mut y = [T::zero(); OUTPUTS];
        for (fk, w) in f[..self.terms()].iter().zip(&self.weights) {
            for j in 0..OUTPUTS {
                y[j] += *fk * w[j];
            }
        }
        y
    }

    /// The raw outputs y = W^T f at `counts` ([`Output`]).
    #[inline]
    pub fn outputs(&self, counts: [T; 3]) -> [T; OUTPUTS] {
        self.combine(&self.features(counts))
    }

    #[inline]
    fn split(&self, observed: [T; 3]) -> Actuation<T> {
        if self.compresses {
            let c = observed[0].max(observed[1]).max(observed[2]);
            Actuation {
                compression: c,
                modeled: [observed[0] - c, observed[1] - c, observed[2] - c],
            }
        } else {
            Actuation {
                compression: T::zero(),
                modeled: observed,
            }
        }
    }

    /// The predicted observed length changes l1, l2, l3 (m).
    #[inline]
    pub fn observed(&self, counts: [T; 3]) -> [T; 3] {
        self.output.apply(&self.combine(&self.features(counts))).0
    }

    /// Compression and modeled length changes (eqs. 5.23-5.25 applied to the predicted
    /// observed changes). Counts should be finite.
    #[inline]
    pub fn evaluate(&self, counts: [T; 3]) -> Actuation<T> {
        self.split(self.observed(counts))
    }

    /// [`Self::evaluate`] with the derivatives with respect to the counts. The
    /// compression is the largest observed change, so its derivative is that tendon's
    /// (one-sided where two tie); the observed changes are smooth.
    pub fn evaluate_with_jacobian(&self, counts: [T; 3]) -> (Actuation<T>, ActuationJacobian<T>) {
        let (c, clamped) = self.effective_counts(counts);
        let (z, mut dz) = self.input.map(c);
        for i in 0..3 {
            if clamped[i] {
                dz[i] = T::zero();
            }
        }
        let mut f = [T::zero(); MAX_TERMS];
        let mut g = [[T::zero(); 3]; MAX_TERMS];
        self.basis.features_with_gradient(z, &mut f, &mut g);
        let p = self.terms();
        let mut out = [T::zero(); OUTPUTS];
        let mut dout = [[T::zero(); 3]; OUTPUTS]; // dout[m][i] = d y_m / d sigma_i
        for k in 0..p {
            let w = self.weights[k];
            for m in 0..OUTPUTS {
                out[m] += f[k] * w[m];
                for i in 0..3 {
                    dout[m][i] += g[k][i] * dz[i] * w[m];
                }
            }
        }
        let (y, jo) = self.output.apply(&out);
        let mut dy = [[T::zero(); 3]; 3]; // dy[j][i] = d l_j / d sigma_i
        for j in 0..3 {
            for i in 0..3 {
                for m in 0..OUTPUTS {
                    dy[j][i] += jo[j][m] * dout[m][i];
                }
            }
        }
        let a = self.split(y);
        let jac = if self.compresses {
            let top = if y[0] >= y[1] && y[0] >= y[2] {
                0
            } else if y[1] >= y[2] {
                1
            } else {
                2
            };
            let dc = dy[top];
            ActuationJacobian {
                compression: dc,
                modeled: core::array::from_fn(|j| core::array::from_fn(|i| dy[j][i] - dc[i])),
            }
        } else {
            ActuationJacobian {
                compression: [T::zero(); 3],
                modeled: dy,
            }
        };
        (a, jac)
    }

    /// Solves L v = f in place over the first `p` entries (forward substitution on the
    /// packed factor) and returns |v|², the leverage f^T A^-1 f. Undetermined features
    /// are skipped (their rows of L are the identity and their f is handled by the
    /// caller).
    fn leverage_of(&self, f: &[T; MAX_TERMS]) -> T {
        let p = self.terms();
        let mut v = [T::zero(); MAX_TERMS];
        let mut q = T::zero();
        for i in 0..p {
            let row = packed_index(i, 0);
            let mut acc = if self.is_undetermined(i) { T::zero() } else { f[i] };
            for j in 0..i {
                acc -= self.precision_factor[row + j] * v[j];
            }
            v[i] = acc / self.precision_factor[row + i];
            q += v[i] * v[i];
        }
        q
    }

    /// The leverage q = f^T A^-1 f of `counts` (determined features only).
    pub fn leverage(&self, counts: [T; 3]) -> T {
        self.leverage_of(&self.features(counts))
    }

    /// Whether `counts` excite an undetermined feature (`f` are the features at the
    /// effective counts). With clamping, the unclamped counts are checked too: clamping
    /// hides a direction the data never determined, it does not determine it.
    fn excites_undetermined(&self, counts: [T; 3], f: &[T; MAX_TERMS]) -> bool {
        if self.undetermined == 0 {
            return false;
        }
        let hit =
            |f: &[T; MAX_TERMS]| (0..self.terms()).any(|k| self.is_undetermined(k) && f[k] != T::zero());
        if hit(f) {
            return true;
        }
        let (_, clamped) = self.effective_counts(counts);
        if clamped.iter().any(|&c| c) {
            let (z, _) = self.input.map(counts);
            let mut raw = [T::zero(); MAX_TERMS];
            self.basis.features(z, &mut raw);
            return hit(&raw);
        }
        false
    }

    /// The predicted observed length changes with their covariances (module docs).
    pub fn predict(&self, counts: [T; 3]) -> ObservedPrediction<T> {
        let f = self.features(counts);
        let (observed, jo) = self.output.apply(&self.combine(&f));
        let q = self.leverage_of(&f);
        if self.excites_undetermined(counts, &f) {
            let inf = T::one() / T::zero();
            return ObservedPrediction {
                observed,
                leverage: inf,
                covariance: [[inf; 3]; 3],
                mean_covariance: [[inf; 3]; 3],
                status: UncertaintyStatus::Unbounded,
            };
        }
        // the output covariance a Sigma carried to the observed changes, J (a Sigma) J^T
        let mut base = [[T::zero(); 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                for m in 0..OUTPUTS {
                    for n in 0..OUTPUTS {
                        base[i][j] += jo[i][m] * self.noise[m][n] * jo[j][n];
                    }
                }
            }
        }
        let scale = |a: T| base.map(|r| r.map(|s| s * a));
        ObservedPrediction {
            observed,
            leverage: q,
            covariance: scale(T::one() + q),
            mean_covariance: scale(q),
            status: UncertaintyStatus::Bounded,
        }
    }

    /// Where `counts` lie relative to the training data ([`Assessment::extrapolates`]).
    pub fn assess(&self, counts: [T; 3]) -> Assessment<T> {
        let (z, _) = self.input.map(self.effective_counts(counts).0);
        let mut f = [T::zero(); MAX_TERMS];
        self.basis.features(z, &mut f);
        let bounded = !self.excites_undetermined(counts, &f);
        Assessment {
            coverage: self.domain.classify(counts),
            leverage: self.leverage_of(&f),
            max_training_leverage: self.max_training_leverage,
            centre_distance: match &self.basis {
                Basis::Kernel(k) => Some((k.centre_distance(z), k.max_training_distance)),
                Basis::Monomials(_) => None,
            },
            bounded,
        }
    }

    /// Per-channel range and activity pattern of `counts` relative to the training data.
    pub fn coverage(&self, counts: [T; 3]) -> Coverage {
        self.domain.classify(counts)
    }
}
