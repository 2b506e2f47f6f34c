//! Compiles `cable_core`'s `family` module and `cable_io`'s `selection` module (not yet
//! declared in the crates' `lib.rs`) against the public APIs and runs their tests.
//! Once `cable-core/src/lib.rs` has `pub mod family;` and `cable-io/src/lib.rs` has
//! `pub mod selection;` and `pub use cable_core::family;`, delete this file and
//! `support/core_shim.rs`: the same tests then run as cable-io's unit tests.

pub use cable_io::{
    calibrate, calibration, dataset, reproduce, table, thesis, CalibrationFile, Error, Result,
};

#[path = "support/core_shim.rs"]
pub mod core_shim;
pub use core_shim::family;

#[path = "../src/selection/mod.rs"]
pub mod selection;
