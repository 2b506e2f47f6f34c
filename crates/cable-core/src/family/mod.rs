//! Count-model families beyond the thesis' 27-term quadratic, with predictive
//! uncertainty, evaluated without allocation.
//!
//! Every family here is *linear in its parameters*: a fixed feature map f(counts) with
//! p <= [`MAX_TERMS`] features and outputs y = W^T f, which are either the observed
//! tendon length changes l (m) or a polar form of the shape from which they follow
//! ([`Output`]). What differs between families is the feature map ([`Basis`]), the
//! outputs, and how the weights were fitted (which is the std side's business,
//! `cable-calib`):
//!
//! * the thesis' 27-term tensor quadratic (eq. 5.38) and reduced polynomial bases (total
//!   degree 1..4) by least squares, or by ridge regression with a cross-validated
//!   penalty: [`Basis::Monomials`];
//! * a kernel model (a Gaussian process with an ARD squared-exponential kernel, length
//!   scales fitted by marginal likelihood, and a flat linear trend), in a
//!   fixed-capacity form: the trend (1, z1, z2, z3) plus at most [`MAX_CENTRES`]
//!   kernel functions centred on training inputs (the "subset of regressors"
//!   representation of the process): [`Basis::Kernel`].
//!
//! Predicting the observed length changes is no loss of generality: the shape
//! (s - L0, u_x, u_y) is a fixed linear function of them (eqs. 5.1-5.6), every fitter
//! used is equivariant under linear maps of the outputs, and compression and modeled
//! changes (eqs. 5.23-5.25) follow by c = max(l). The polar outputs
//! (s - L0, phi, sqrt(phi) (cos, sin) theta) are a non-linear alternative that helps the
//! polynomial bases, whose averages of scattered bending directions otherwise come out
//! too short.
//!
//! # Uncertainty
//!
//! A [`BasisModel`] carries the Cholesky factor L of its posterior precision
//! A = F^T F + prior (in feature space) and the residual covariance Sigma of the
//! observed length changes. For a new input with features f the leverage is
//! q = f^T A^-1 f, the covariance of the predicted mean is q Sigma and that of a new
//! measurement (1 + q) Sigma, carried to the observed changes by the Jacobian of the
//! output map ([`BasisModel::predict`]). Features the data never excited
//! (for the thesis' middle section: every monomial containing s1 s2 s3) are marked
//! undetermined: where such a feature is non-zero the variance is unbounded and
//! [`UncertaintyStatus::Unbounded`] says so. [`predict`] carries these covariances
//! through the shape-to-tip map by the delta method, for one section or a chain.
//!
//! # Size
//!
//! A `BasisModel<f64>` is 14.2 KB ([`core::mem::size_of`]), mostly the packed p x p
//! factor; `f32` halves it (7.1 KB). It is `Copy` and holds no references, so it fits a
//! `CountModel` variant without a lifetime; the price is that every `CountModel` (an
//! enum is as large as its largest variant) and a [`MAX_SECTIONS`]-section `Robot` grow
//! accordingly (about 118 KB in `f64`, 59 KB in `f32`). The variant
//! `CountModel::Basis` is behind the `families` feature (default): a firmware build
//! with `default-features = false` keeps a `CountModel` at the size of the 27-term model
//! and an 8-section `Robot<f32>` at 7.0 KB (`tools/nostd-check` asserts both sizes).
//! [`MAX_CENTRES`] is the other knob: 64 centres would gain 0.5 mm of held-out distal
//! tip error at 21 KB per model.

mod basis;
mod linear;
pub mod predict;

use super::jacobian::ActuationJacobian;
use super::nalgebra;
use super::{Actuation, CountDomain, Coverage, Error, Pose, Real, Section, MAX_SECTIONS};

pub use basis::{Basis, InputMap, KernelBasis, MonomialBasis, Warp};
pub use linear::{
    packed_index, Assessment, BasisModel, ModelError, ObservedPrediction, Output, UncertaintyStatus, OUTPUTS,
};
pub use predict::{
    chain_observed_jacobian, chain_tip_prediction, section_tip_prediction, SectionPrediction, TipPrediction,
};

/// Largest number of kernel centres of a [`KernelBasis`].
pub const MAX_CENTRES: usize = 48;
/// Number of trend features (1, z1, z2, z3) of a kernel basis.
pub const KERNEL_TREND_TERMS: usize = 4;
/// Largest number of features of any basis.
pub const MAX_TERMS: usize = MAX_CENTRES + KERNEL_TREND_TERMS;
/// Length of the packed lower triangle of a `MAX_TERMS` x `MAX_TERMS` matrix.
pub const PACKED_LEN: usize = MAX_TERMS * (MAX_TERMS + 1) / 2;

#[cfg(test)]
mod tests;
