//! # cable-batch
//!
//! The batch layer of the cable toolkit: the model of `cable-core` applied to many rows
//! at once, as plain Rust over row-major `f64` slices (the data path of the Python
//! package, and the API for Rust users with arrays of their own).
//!
//! * [`section`]: shapes from tendon length changes and back, frames of measured
//!   shapes, the compression split (eqs. 5.1-5.6, 5.20-5.25, 5.45-5.46);
//! * [`model`]: the 27-term count model (eq. 5.38) and the planar fit on arrays;
//! * [`robot`]: tip positions, frames, backbones, shapes, coverage and Jacobians of a
//!   calibrated robot; tip positions and frames of large batches go through the
//!   branch-free SIMD kernel of [`kernel`], with the widest instruction set the CPU has
//!   ([`Isa`], chosen at run time so one portable binary uses AVX2/FMA where present),
//!   split across threads;
//! * [`ik`]: inverse kinematics of many targets, split across threads.
//!
//! Every function writes into caller-provided slices and reports the first failing row
//! (and section) in one error type, [`BatchError`]. Every batch that uses threads
//! follows one policy ([`threads`]): the caller's count, else `CABLE_NUM_THREADS`
//! (capped at the available cores; an invalid value is an error), else every core for
//! batches large enough; a panic in a worker thread is resumed on the caller. Every
//! batch can be cancelled from another thread between chunks of rows ([`cancel`]).
//!
//! Layouts (N rows, S sections, k points per section):
//! * lengths, counts of one section: `3 N`, row i at `[3 i .. 3 i + 3]`;
//! * robot counts: `3 S N`, row i at `[3 S i ..]`, sections base to tip;
//! * shape columns: `N` (or `N S`, index `i S + j`) each;
//! * poses: `16 N` (or `16 S N`), each a row-major 4x4 homogeneous matrix;
//! * backbone: `3 (1 + S k) N`;
//! * tip Jacobians: `9 S N`, row i a row-major (3, 3 S) matrix at `[9 S i ..]`;
//! * IK targets: `3 N`.
//!
//! ```
//! use cable_batch::{robot::robot_tip, BatchError};
//! use cable_core::{CalibratedSection, CountModel, PlanarModel, Robot, Section};
//!
//! let distal = CalibratedSection {
//!     section: Section::thesis_distal(),
//!     model: CountModel::Planar(PlanarModel::thesis_distal()),
//! };
//! let robot = Robot::new(&[distal], 0.0).unwrap();
//! // two configurations of one section: straight, then tendon 1 pulled 500 counts
//! let counts = [0.0, 0.0, 0.0, 500.0, 0.0, 0.0];
//! let mut tips = [0.0; 6];
//! robot_tip(&robot, &counts, false, &mut tips).unwrap();
//! assert_eq!(tips[..2], [0.0, 0.0]);
//! assert!(tips[3] > 0.0 && tips[5] < tips[2]);
//!
//! let bad = [0.0, f64::NAN, 0.0];
//! let e = robot_tip(&robot, &bad, false, &mut tips[..3]).unwrap_err();
//! assert!(matches!(e, BatchError::Row { row: 0, section: Some(0), .. }), "{e}");
//! ```

#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod cancel;
mod error;
pub mod ik;
mod isa;
pub mod kernel;
pub mod model;
pub mod robot;
pub mod section;
pub mod simd;
pub mod status;
pub mod threads;

pub use error::{BatchError, Result};
pub use isa::Isa;
pub use kernel::{BatchRobot, Frames, LANES, PHI_MAX};
pub use robot::{poses, tip_positions};
pub use threads::{workers, PARALLEL_THRESHOLD, THREADS_VAR};

#[cfg(test)]
mod tests;
