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
//! with the analytic Jacobian of [`crate::Robot::tip_jacobian`], in counts scaled by their
//! ranges; bounds by projection of each trial point with the variables at a bound whose
//! gradient points outwards removed from the step (active set); envelopes as above.
//! Redundancy (more counts than constraints, e.g. the base's common mode) is resolved by
//! the regularisation mu² |D (sigma - sigma_current)|² (D = 1 / count range,
//! mu = 1e-4 m); once the target error is below 100 tolerances mu is cut 100-fold, so
//! its bias on the residual (which scales with mu²) is negligible while directions the
//! target hardly sees stay anchored to the current configuration.
//!
//! # Starts
//!
//! A solver keeps a [`SeedTable`], built once (and again when limits or envelopes
//! change), of fixed capacity: per section the training rows its envelope keeps and a
//! grid over each supported face of its count box inside the envelope; robot
//! configurations combining them (all combinations when they fit in [`SEED_TABLE`],
//! else a fixed hash-mixed selection), each with its tip. In a fixed order, so the same
//! inputs give the same answer, a solve tries: the current configuration, first, only
//! when its tip is at least as near the target as the nearest seed's; the seeds by tip
//! distance to the target, skipping those within 2% of every count range of a start
//! already tried; then the current configuration and its face switches. The first
//! start that reaches the tolerance wins; otherwise, after [`IkOptions::max_starts`]
//! starts, the result with the smallest target error is returned as
//! [`IkStatus::Unreachable`] (or [`IkStatus::IterationLimit`]) with the closest point
//! found ([`IkSolution::tip`]) and its distance ([`IkSolution::residual`]), always
//! inside the supported region and finite. Cartesian paths ([`IkSolver::path`]) solve
//! each step locally from the previous one instead, for continuity.

// Dense fixed-size numerical kernels: index loops read like the formulas, and the
// negated comparisons are deliberate (NaN fails them, i.e. counts as "not inside").
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

use nalgebra::Vector3;

use crate::jacobian::MAX_COUNTS;
use crate::Real;

mod envelope;
mod limits;
mod solver;
mod starts;
#[cfg(test)]
mod tests;

pub use envelope::{CoverageEnvelope, ENVELOPE_SEEDS};
pub use limits::SectionLimits;
pub use solver::IkSolver;
pub use starts::{SeedTable, MAX_STARTS, SEED_POOL, SEED_POOL_TOTAL, SEED_TABLE};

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
    /// Iterations after which a start that no longer converges fast (its last accepted
    /// step cut the cost by less than a tenth) gives way to the next start (default 15).
    /// Near a reachable target the steps converge superlinearly, so this only cuts short
    /// starts that crawl along an envelope or into a local minimum.
    pub patience: usize,
    /// Number of starts, the warm start included (default 12, at most [`MAX_STARTS`]).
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
            patience: 15,
            max_starts: 12,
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
    pub(super) counts: [T; MAX_COUNTS],
    pub(super) len: usize,
    /// The tip the counts reach (m, base frame): the target when converged, else the
    /// closest point of the supported workspace found.
    pub tip: Vector3<T>,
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
