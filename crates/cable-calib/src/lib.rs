//! # cable-calib
//!
//! Calibration of the `cable` toolkit: fitting each section's count model to measured
//! shapes and judging the fit. It reads and writes files through `cable-io` (which does
//! not depend on this crate) and evaluates every model with `cable-core`.
//!
//! * [`calibrate`]: fitting a section with a report: the planar slopes (listings
//!   D.1-D.3) and the 27-term model of eq. 5.38 by least squares (`cable_core::Poly27Fit`),
//!   with RMS, rank, conditioning, leave-one-out and tip errors.
//! * [`selection`]: model families with a predictive covariance (`thesis27`, `poly1-4`,
//!   `ridge27`, `ridge1-4`, `polar1-4`, `kernel`, `kernel_sqrt`), cross-validation of the
//!   tip error, the choice among them and its report (`cable-cli fit --model auto`,
//!   `cable.fit_section`).
//! * [`ik`]: inverse kinematics set up from a calibration file (limits and coverage
//!   envelopes).
//! * [`robot_fit`]: a whole robot calibrated from tracked tips (each section's length,
//!   tendon radius, pattern rotation and encoder gains, the inter-section offset), with
//!   uncertainties and the held-out tip error beside the starting robot's
//!   (`cable-cli fit-robot`); optionally each section's shape corrected by a Gaussian
//!   process in its own count space, distilled into the format's families
//!   ([`robot_fit::shape_correction`], `--model-correction kernel`).
//! * [`reproduce`]: the thesis' results recomputed from its data.
//! * [`thesis_fits`]: the shipped thesis calibrations (`data/calibration/`) recomputed.
//!
//! ## The 27-term model under two names
//!
//! The thesis' model of eq. 5.38 (27 monomials sigma1^p1 sigma2^p2 sigma3^p3, each p in
//! 0..=2, fitted by least squares with one rank rule,
//! [`cable_core::fit::determined_columns`]) is one model in two forms. In Rust both are
//! `Poly27` (`cable_core::Poly27`, `cable_io::calibration::ModelEntry::Poly27`,
//! [`selection::Family::Poly27`]); the names users meet stay as they are:
//!
//! * `poly27` (`cable-cli fit --model poly27`, the file family `poly27`, Python
//!   `PolyModel`): the coefficient matrix of Appendix C for raw counts
//!   (`cable_core::Poly27`), fitted by [`calibrate::fit_poly27`]: no predictive covariance,
//!   no allocation, the form firmware evaluates.
//! * `thesis27` (the selection family [`selection::Family::Poly27`], stored as a
//!   `polynomial` entry named `thesis27`): the same monomials and least squares on counts
//!   scaled per channel, stored with the posterior precision and noise covariance, so every
//!   prediction carries a covariance.
//!
//! Their coefficients agree to rounding (a test of [`selection`] compares them).
//!
//! Errors: [`Error`], which names the data being fitted; a problem with a file is the
//! file's own [`cable_io::Error`] inside it.

pub mod calibrate;
mod error;
pub mod ik;
pub mod reproduce;
pub mod robot_fit;
pub mod selection;
pub mod thesis_fits;

pub use cable_core::family;
pub use error::{Error, Result};
