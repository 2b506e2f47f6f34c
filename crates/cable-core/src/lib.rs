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
//! * [`Robot`]: a calibrated cable from counts to poses; [`tip`]: its tip-only path
//!   (count models folded into arc polynomials, eq. 5.45 without libm).
//!
//! Units are SI throughout: metres, radians; counts are encoder pulses.
#![no_std]
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod actuation;
pub mod chain;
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
mod svd;
pub mod tip;
pub mod transform;

pub use actuation::Actuation;
pub use chain::{chain_backbone, chain_pose, chain_section_poses, chain_tip, planar_chain_pose};
pub use error::{Error, Quantity};
pub use family::{
    chain_tip_prediction, section_tip_prediction, Assessment, Basis, BasisModel, ObservedPrediction,
    SectionPrediction, TipPrediction, UncertaintyStatus,
};
pub use fit::{FitError, PlanarFit, Poly27Fit};
pub use ik::{CoverageEnvelope, IkOptions, IkSolution, IkSolver, IkStatus, IkTarget, SectionLimits};
pub use jacobian::{arc_jacobian, ActuationJacobian, ArcJacobian, SectionJacobian, TipJacobian, MAX_COUNTS};
pub use model::{
    poly27_exponents, poly27_monomials, CountDomain, CountModel, Coverage, PlanarModel, Poly27, POLY27_TERMS,
};
pub use real::{math, sinc, Real};
pub use robot::{CalibratedSection, Robot, MAX_SECTIONS};
pub use section::{
    Section, DEFAULT_TENDON_ANGLES_RAD, THESIS_BASE_LENGTH_M, THESIS_DISTAL_LENGTH_M, THESIS_MIDDLE_LENGTH_M,
    THESIS_SECTION_OFFSET_RAD, THESIS_TENDON_RADIUS_M,
};
pub use shape::{arc_from_image, Arc};
pub use tip::{arc_factors, FoldedArc, ARC_FACTORS_PHI_MAX};
pub use transform::{PlanarArc, Pose};

pub use nalgebra;
