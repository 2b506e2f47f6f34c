//! # cable-io
//!
//! The files of the `cable` toolkit, shared by `cable-cli`, the Python package and the
//! serial crate:
//!
//! * [`table`]: CSV data files with units in the column names (`phi_deg`, `lambda_cm`,
//!   `s_cm`, `theta_rad`, ...), as spreadsheets write them.
//! * [`dataset`]: spatial (Appendix A/B-like) and planar (listing D.1-D.3-like) data sets in
//!   SI units.
//! * [`calibration`]: the versioned calibration JSON (`docs/calibration-format.md`).
//! * [`calibrate`]: fitting a section with a report (RMS, rank, conditioning,
//!   leave-one-out, tip errors).
//! * [`ik`]: inverse kinematics set up from a calibration file (limits and coverage
//!   envelopes).
//! * [`output_file`]: outputs that appear whole or not at all (written beside, then
//!   renamed), and the refusal of an output that names an input.
//! * [`thesis`]: the thesis' data and calibrations, embedded from `data/`.
//! * [`reproduce`]: the thesis' results recomputed.

pub mod calibrate;
pub mod calibration;
pub mod dataset;
mod error;
pub mod ik;
pub mod output_file;
pub mod reproduce;
pub mod selection;
pub mod table;
pub mod thesis;

pub use cable_core::family;
pub use calibration::CalibrationFile;
pub use error::{Error, Result};
