//! # cable-io
//!
//! The files of the `cable` toolkit, shared by `cable-calib`, `cable-cli`, the Python
//! package and the serial crate. No fitting happens here: `cable-calib` fits models and
//! writes them through these types.
//!
//! * [`table`]: CSV data files with units in the column names (`phi_deg`, `lambda_cm`,
//!   `s_cm`, `theta_rad`, ...), as spreadsheets write them.
//! * [`dataset`]: spatial (Appendix A/B-like) and planar (listing D.1-D.3-like) data sets in
//!   SI units.
//! * [`calibration`]: the versioned calibration JSON (`docs/calibration-format.md`), with
//!   every model entry: `planar`, `poly27`, and the `polynomial` and `kernel` entries of
//!   [`basis_entry`].
//! * [`output_file`]: outputs that appear whole or not at all (written beside, then
//!   renamed), and the refusal of an output that names an input.
//! * [`tip_samples`]: counts of a whole robot with the tip a tracker measured
//!   (`cable-cli fit-robot`).
//! * [`thesis`]: the thesis' data and the shipped calibrations, embedded from `data/`.

pub mod basis_entry;
pub mod calibration;
pub mod dataset;
mod error;
pub mod output_file;
pub mod table;
pub mod thesis;
pub mod tip_samples;

pub use cable_core::family;
pub use calibration::CalibrationFile;
pub use error::{Error, Result};
