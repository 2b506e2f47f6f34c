//! `cable_core` with its not-yet-declared `family` module (see `../selection.rs`).

pub use cable_core::*;

#[path = "../../../cable-core/src/family/mod.rs"]
pub mod family;
