//! The one error type of the crate.

use std::io;

/// Everything that can go wrong while tracking the tip or closing the loop.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrackError {
    /// A line of a tip stream breaks the schema (docs/tip-tracking.md).
    #[error("{origin}: line {line}: `{field}`: {message}")]
    Line {
        /// The source (its spec, e.g. `tcp://127.0.0.1:5000`, or a file name).
        origin: String,
        /// Line number from 1 (for UDP: the datagram number).
        line: usize,
        /// The field at fault (`line` for the line as a whole).
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A source spec that names no source, or one that cannot be opened.
    #[error("tip source `{spec}`: {message}")]
    Source {
        /// The spec as given.
        spec: String,
        /// What is wrong.
        message: String,
    },
    /// The source delivered no sample in time.
    #[error(
        "the tracker is silent: no tip sample from {origin} within {seconds} s (is it running, and is \
         the marker in view?)"
    )]
    Silent {
        /// The source.
        origin: String,
        /// How long was waited (s).
        seconds: f64,
    },
    /// The stream ended (a TCP tracker closed its connection, a replayed file or standard
    /// input ran out) before the measurement had its samples.
    #[error("{origin}: the stream ended ({how} after line {line}) before a measurement had its samples")]
    Ended {
        /// The source.
        origin: String,
        /// The last line read.
        line: usize,
        /// How it ended: `the tracker closed the connection`, `the file ran out`, ...
        how: &'static str,
    },
    /// Reading or writing failed.
    #[error("{what}: {source}")]
    Io {
        /// What was being read or written.
        what: String,
        /// The system's error.
        #[source]
        source: io::Error,
    },
    /// A registration file or its paired points are unusable.
    #[error("{origin}: {message}")]
    Registration {
        /// The file (or `points`).
        origin: String,
        /// What is wrong.
        message: String,
    },
    /// A CSV file (a path of waypoints, the point pairs of a registration) is unreadable
    /// or malformed: cable-io's table reader names the file, the line and the column.
    #[error(transparent)]
    File(#[from] cable_io::Error),
    /// A value of the closed loop is invalid (a target, an option).
    #[error("{0}")]
    Input(String),
    /// The model rejected a configuration.
    #[error("model: {0}")]
    Model(#[from] cable_core::Error),
    /// The actuator (the boards) failed.
    #[error("actuator: {0}")]
    Actuator(String),
}

impl TrackError {
    /// For a tracker that stopped (silent, or its stream ended): what it did, naming the
    /// source (`no tip sample from SOURCE for T s`, `SOURCE: the tracker closed the
    /// connection after line N`); `None` for every other error.
    pub fn tracker_stop(&self) -> Option<String> {
        match self {
            TrackError::Silent { origin, seconds } => {
                Some(format!("no tip sample from {origin} for {seconds} s"))
            }
            TrackError::Ended { origin, line, how } => Some(format!("{origin}: {how} after line {line}")),
            _ => None,
        }
    }

    pub(crate) fn io(what: impl Into<String>) -> impl FnOnce(io::Error) -> TrackError {
        let what = what.into();
        move |source| TrackError::Io { what, source }
    }
}

/// Results of this crate.
pub type Result<T, E = TrackError> = std::result::Result<T, E>;
