//! # cable-py
//!
//! The compiled, private half of the `cable` Python package: `cable._cable`. The public
//! package (`python/cable/`) is a thin Python layer over it that converts dtypes and
//! wraps results; see `crates/cable-py/README.md`.
//!
//! Every batch function here is a thin wrapper: it checks the shapes of its
//! `float64` arrays, releases the GIL (`Python::detach`), runs a slice function of
//! `cable-batch` and returns new arrays. Errors become the Python exceptions of
//! `cable.errors` (one hierarchy rooted at `cable.CableError`), all in `errors`.
//!
//! Modules by domain: `shape` (one section's shapes and actuation), `poly` (count
//! models), `calibration` (a file's sections, typed), `robot` (calibrated robots), `robot_fit` (a robot calibrated from tracked tips), `rig` (the boards, over cable-serial), `selection` (model selection), `thesis`
//! (shipped data), with `arrays` and `errors` at the boundary.

use cable_core::{
    DEFAULT_TENDON_ANGLES_RAD, THESIS_BASE_LENGTH_M, THESIS_DISTAL_LENGTH_M, THESIS_MIDDLE_LENGTH_M,
    THESIS_SECTION_OFFSET_RAD, THESIS_TENDON_RADIUS_M,
};
use pyo3::prelude::*;

mod arrays;
mod calibration;
mod errors;
mod interrupt;
mod poly;
mod rig;
mod robot;
mod robot_fit;
mod selection;
mod shape;
mod thesis;

use poly::*;
use robot::*;
use shape::*;
use thesis::*;

#[pymodule]
fn _cable(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("THESIS_BASE_LENGTH_M", THESIS_BASE_LENGTH_M)?;
    m.add("THESIS_MIDDLE_LENGTH_M", THESIS_MIDDLE_LENGTH_M)?;
    m.add("THESIS_DISTAL_LENGTH_M", THESIS_DISTAL_LENGTH_M)?;
    m.add("THESIS_TENDON_RADIUS_M", THESIS_TENDON_RADIUS_M)?;
    m.add("THESIS_SECTION_OFFSET_RAD", THESIS_SECTION_OFFSET_RAD)?;
    m.add("DEFAULT_TENDON_ANGLES_RAD", DEFAULT_TENDON_ANGLES_RAD)?;
    m.add("MAX_SECTIONS", cable_core::MAX_SECTIONS)?;
    m.add_function(wrap_pyfunction!(shape_from_lengths, m)?)?;
    m.add_function(wrap_pyfunction!(lengths_from_shape, m)?)?;
    m.add_function(wrap_pyfunction!(split_compression, m)?)?;
    m.add_function(wrap_pyfunction!(shape_poses, m)?)?;
    m.add_function(wrap_pyfunction!(fit_planar, m)?)?;
    m.add_function(wrap_pyfunction!(time_robot_tip, m)?)?;
    m.add_function(wrap_pyfunction!(dataset_csv, m)?)?;
    m.add_function(wrap_pyfunction!(dataset, m)?)?;
    m.add_function(wrap_pyfunction!(planar_sets, m)?)?;
    m.add_function(wrap_pyfunction!(appendix_c, m)?)?;
    m.add_function(wrap_pyfunction!(thesis_robot, m)?)?;
    m.add_function(wrap_pyfunction!(reproduction_json, m)?)?;
    m.add_class::<PolyCore>()?;
    m.add_class::<RobotCore>()?;
    m.add_class::<rig::RigCore>()?;
    m.add_class::<calibration::SectionCore>()?;
    m.add_class::<calibration::BasisCore>()?;
    m.add_class::<selection::SelectionCore>()?;
    m.add_function(wrap_pyfunction!(selection::default_families, m)?)?;
    m.add_function(wrap_pyfunction!(robot_fit::fit_robot_json, m)?)?;
    Ok(())
}
