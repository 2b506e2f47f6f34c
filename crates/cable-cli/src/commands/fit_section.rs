//! The parts of `cable-cli fit`'s reports shared by the 27-term and planar fits
//! ([`super::fit`]) and the model-family fits ([`super::fit_family`]): how the fitted
//! section is described.

use cable_core::Section;
use serde_json::{json, Value};

/// The `section` object of the JSON reports.
pub fn section_json(name: &str, section: &Section<f64>) -> Value {
    json!({
        "name": name,
        "length_m": section.length(),
        "tendon_radius_m": section.tendon_radius(),
        "springs": section.has_springs(),
    })
}

/// The geometry line of the text reports.
pub fn geometry_line(name: &str, section: &Section<f64>) -> String {
    format!(
        "section `{name}`: L0 = {} m, r = {} m, {}\n",
        section.length(),
        section.tendon_radius(),
        if section.has_springs() {
            "springs"
        } else {
            "no springs"
        }
    )
}
