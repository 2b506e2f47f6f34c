//! # cable-core
//!
//! The kinematic model of a multi-section, tendon-driven robotic cable whose sections
//! bend *and* compress, after Chapter 5 of the 2014 thesis "Space-Capable Long and Thin
//! Continuum Robotic Cable" (Clemson University).
//!
//! `#![no_std]`, no allocation, generic over `f32` and `f64` ([`Real`]): the same code
//! serves a microcontroller and a server.
//!
//! * [`Section`]: geometry of one section (relaxed length, tendon radius and angles,
//!   springs).
//! * [`Arc`]: a shape as curvature, plane angle and arc length; from tendon length
//!   changes (eqs. 5.1-5.6) and back ([`Section::observed_lengths`], eqs. 5.20-5.25).
//! * [`model`]: encoder-count models, planar linear (eqs. 5.11, 5.13) and the 27-term
//!   quadratic (eq. 5.38).
//! * [`transform`] and [`chain`]: section transforms (eqs. 5.17-5.18, 5.44-5.45) and
//!   multi-section chains (eqs. 5.19, 5.46).
//! * [`fit`]: fitting the models to data.
//! * [`Robot`]: a calibrated cable from counts to poses; [`Robot::tip`] takes the
//!   tip-only path (count models folded into arc polynomials, eq. 5.45 without libm).
//! * [`IkSolver`]: inverse kinematics inside the calibrated region.
//!
//! The root holds the types a user meets; the modules hold the rest. `dense` (the SVD,
//! Cholesky and small inverses every part of the crate uses) and `tip` (the folded arcs
//! `cable-batch` shares) are public for the sibling crates but hidden from these docs.
//!
//! Units are SI throughout: metres, radians; counts are encoder pulses.
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod actuation;
pub mod chain;
pub mod control;
#[doc(hidden)]
pub mod dense;
pub mod error;
pub mod family;
pub mod fit;
pub mod ik;
pub mod jacobian;
pub mod model;
mod real;
pub mod robot;
pub mod section;
pub mod shape;
pub mod status;
#[doc(hidden)]
pub mod tip;
pub mod transform;

// The root holds the nouns a user meets; the rest is reached through its module.
pub use actuation::Actuation;
pub use chain::{chain_backbone, chain_pose, chain_section_poses, chain_tip, planar_chain_pose};
pub use control::{ControlOptions, ControlStep, CountVector, StopReason, TipController};
pub use error::{Error, Quantity};
pub use family::{Assessment, BasisModel, TipPrediction, UncertaintyStatus};
pub use fit::{FitError, PlanarFit, Poly27Fit};
pub use ik::{CoverageEnvelope, IkOptions, IkSolution, IkSolver, IkStatus, IkTarget, SectionLimits};
pub use jacobian::{TipJacobian, MAX_COUNTS};
pub use model::{CountDomain, CountModel, Coverage, PlanarModel, Poly27, POLY27_TERMS};
pub use real::Real;
pub use robot::{CalibratedSection, Robot, MAX_SECTIONS};
pub use section::{
    Section, DEFAULT_TENDON_ANGLES_RAD, THESIS_BASE_LENGTH_M, THESIS_DISTAL_LENGTH_M, THESIS_MIDDLE_LENGTH_M,
    THESIS_SECTION_OFFSET_RAD, THESIS_TENDON_RADIUS_M,
};
pub use shape::Arc;
pub use status::RowStatus;
pub use transform::{PlanarArc, Pose};

pub use nalgebra;
