//! Every kind of simulated board, chosen by name: the one place a front end (`cable-cli
//! sim --firmware`, `cable.connect(firmware=...)`) turns a name into running boards, so
//! that a new kind added here is offered by all of them.
//!
//! | name | what runs |
//! |---|---|
//! | `builtin` | the Rust model of the D.9 loop ([`super::spawn_boards`]) |
//! | `thesis` | our D.9-compatible sketch in simavr ([`super::thesis`]) |
//! | `cable-fw` | the Rust model of our firmware, cable-fw ([`super::spawn_boards`] with [`Firmware::CableFw`]) |
//! | `cable-fw-avr` | our cable-fw sketch in simavr ([`super::thesis`]) |

use std::path::Path;
use std::sync::Arc;

use super::thesis::{Sketch, ThesisBoards};
use super::{spawn_boards, SimConfig, SimError, SimRobot};
use crate::protocol::Firmware;

/// The names of the kinds of simulated board, the default first.
pub const KINDS: &[&str] = &["builtin", "thesis", "cable-fw", "cable-fw-avr"];

/// Running simulated boards of any kind; dropping them stops them.
#[derive(Debug)]
pub struct SimBoards {
    kind: &'static str,
    running: Running,
}

#[derive(Debug)]
enum Running {
    /// The built-in simulator (shared: a simulated tracker reads its truth).
    Builtin(Arc<SimRobot>),
    /// A sketch in simavr.
    Emulated(ThesisBoards),
}

impl SimBoards {
    /// The kind's name (one of [`KINDS`]).
    pub fn kind(&self) -> &'static str {
        self.kind
    }

    /// The ports to open, base to tip.
    pub fn paths(&self) -> Vec<String> {
        match &self.running {
            Running::Builtin(s) => s.paths(),
            Running::Emulated(t) => t.paths().to_vec(),
        }
    }

    /// Whether every board still runs (an emulator process may exit).
    pub fn all_running(&mut self) -> bool {
        match &mut self.running {
            Running::Builtin(s) => s.boards().iter().all(super::SimHandle::is_running),
            Running::Emulated(t) => t.all_running(),
        }
    }

    /// The built-in boards (their truth, fault injection), if they are built-in.
    pub fn builtin(&self) -> Option<&Arc<SimRobot>> {
        match &self.running {
            Running::Builtin(s) => Some(s),
            Running::Emulated(_) => None,
        }
    }
}

/// Starts `n` simulated boards of the kind named `kind` (one of [`KINDS`]). The
/// calibration (one section per board) gives the built-in boards their true pose;
/// `config.auto_reset` says whether a board resets when a host opens its port, for every
/// kind; the other settings of `config` are the built-in simulators' (its `firmware` is
/// set by the kind). `truth` makes an emulated firmware write each board's net pulses to
/// `DIR/board<i>.txt`; `harness_args` are extra flags of an emulated board's harness
/// (its fault injection: `--noise-rate`, `--reset-at`, `--stall`).
pub fn spawn_kind(
    kind: &str,
    n: usize,
    calibration: Option<cable_core::Robot<f64>>,
    config: &SimConfig,
    truth: Option<&Path>,
    harness_args: &[String],
) -> Result<SimBoards, SimError> {
    if let Some(c) = &calibration {
        if c.len() != n {
            return Err(SimError::SectionCount {
                boards: n,
                sections: c.len(),
            });
        }
    }
    let builtin = |firmware| -> Result<Running, SimError> {
        let config = SimConfig {
            firmware,
            ..config.clone()
        };
        Ok(Running::Builtin(Arc::new(spawn_boards(n, calibration, &config)?)))
    };
    let emulated = |sketch, args: &[String]| -> Result<Running, SimError> {
        Ok(Running::Emulated(ThesisBoards::spawn_sketch(
            sketch,
            n,
            config.auto_reset,
            truth,
            args,
        )?))
    };
    let (kind, running) = match kind {
        "builtin" => ("builtin", builtin(Firmware::D9)?),
        "thesis" => ("thesis", emulated(Sketch::D9, &[])?),
        "cable-fw" => ("cable-fw", builtin(Firmware::CableFw)?),
        "cable-fw-avr" => ("cable-fw-avr", emulated(Sketch::CableFw, harness_args)?),
        other => {
            return Err(SimError::UnknownKind {
                kind: other.to_string(),
                known: KINDS.join(", "),
            })
        }
    };
    Ok(SimBoards { kind, running })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_kind_names_the_known_ones() {
        let e = spawn_kind("nope", 1, None, &SimConfig::default(), None, &[]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "--firmware nope: no such simulated board; the kinds are builtin, thesis, cable-fw, cable-fw-avr"
        );
    }

    #[test]
    fn builtin_boards_by_name() {
        let mut b = spawn_kind("builtin", 2, None, &SimConfig::default(), None, &[]).unwrap();
        assert_eq!(b.kind(), "builtin");
        assert_eq!(b.paths().len(), 2);
        assert!(b.all_running());
        let c = super::super::demo_robot(1).unwrap();
        let e = spawn_kind("builtin", 2, Some(c), &SimConfig::default(), None, &[]).unwrap_err();
        assert!(
            matches!(
                e,
                SimError::SectionCount {
                    boards: 2,
                    sections: 1
                }
            ),
            "{e}"
        );
    }
}
