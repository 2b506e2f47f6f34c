//! Shared helpers for the workspace-level tests and benchmarks: proptest strategies and
//! small independent reference computations.

#![allow(missing_docs)]

use cable_core::{Arc, Section};

/// Three tendon length changes (m) in the range a section meets in practice.
pub fn length_change_range() -> core::ops::Range<f64> {
    -0.02..0.005
}

/// The thesis sections, by index 0 = base, 1 = middle, 2 = distal.
pub fn thesis_section(i: usize) -> Section<f64> {
    match i % 3 {
        0 => Section::thesis_base(),
        1 => Section::thesis_middle(),
        _ => Section::thesis_distal(),
    }
}

/// An arc from bending vector and arc length, for strategies.
pub fn arc(ux: f64, uy: f64, s: f64) -> Arc<f64> {
    Arc::from_bending_vector(ux, uy, s).expect("strategy produces valid arcs")
}
