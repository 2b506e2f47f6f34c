//! Compiles the `family` module (not yet declared in `lib.rs`) against the public
//! cable-core API and runs its unit tests. Once `lib.rs` has `pub mod family;`, this file
//! can be deleted: the same tests then run as unit tests.

pub use cable_core::*;

#[path = "../src/family/mod.rs"]
pub mod family;
