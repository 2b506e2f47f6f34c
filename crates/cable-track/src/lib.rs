//! Tip tracking in the loop (issue 16): where tip measurements come from
//! ([`tip_source`]: a simulated tracker, a localhost TCP or UDP stream, a file or
//! standard input, in the line schema of [`sample`]), the registration of a tracker's
//! frame to the robot's base frame ([`registration`]), the simulated tracker that
//! `cable-cli sim --plant` serves ([`sim_tracker`]), and the closed-loop move to a tip
//! target ([`closed_loop`]) around the no_std controller step of `cable_core::control`,
//! whose measurements [`sample_log`] keeps as tip samples for `fit-robot`, with the
//! simulated rig its benchmark and goal test run on ([`bench_rig`]), and the loop on the
//! driver's boards that the front ends share ([`board_loop`]).
//! The schema and the registration are documented in `docs/tip-tracking.md`.

pub mod bench_rig;
pub mod board_loop;
pub mod closed_loop;
mod error;
pub mod registration;
pub mod sample;
pub mod sample_log;
pub mod sim_tracker;
pub mod tip_source;
pub mod waypoints;

pub use closed_loop::{close_loop, Actuator, LoopOptions, LoopOutcome, LoopReport, TipMeter};
pub use error::{Result, TrackError};
pub use registration::Registration;
pub use sample::TipSample;
pub use sim_tracker::{SimTrackerSettings, TrackerServer};
pub use tip_source::{FilterOptions, MeasuredTip, Measurement, SourceSpec, TipStream};
