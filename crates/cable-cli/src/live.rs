//! The robot of the live commands: the boards named by `--port` (or built-in simulated
//! ones), the session that carries positions between invocations, and Ctrl-C.

use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Instant;

use cable_io::CalibrationFile;
use cable_serial::driver::{FirmwareEvent, Options, Robot, SettleTimeout, Update};
use cable_serial::protocol::cable_fw::MoveResult;
use cable_serial::protocol::{FaultKind, Firmware};
use cable_serial::session::SessionStore;
use cable_serial::sim::{self, SimConfig, SimRobot};
use cable_serial::tracker::{Resumed, TrackEvent};

use crate::cli::{BoardArgs, BuiltinFirmware, LiveCalibrationArgs, PortArgs};
use crate::error::{CliError, CliResult};

pub use crate::interrupt::{cancel_flag, cancelled};

/// The calibration of `--calib`, if given.
pub fn calibration(args: &LiveCalibrationArgs) -> CliResult<Option<cable_core::Robot<f64>>> {
    let Some(path) = &args.calib else {
        return Ok(None);
    };
    let file = CalibrationFile::load(path)?;
    Ok(Some(file.to_robot(&path.display().to_string())?))
}

/// A robot and, without `--port`, the simulated boards it talks to (they stop when
/// dropped, after the robot: fields drop in order).
#[derive(Debug)]
pub struct Live {
    /// The driver.
    pub robot: Robot,
    /// The built-in simulated boards, when no port was given: held to keep them running
    /// (and for their true tip, [`Live::true_tip`]).
    sims: Option<Arc<SimRobot>>,
}

impl Live {
    /// The built-in simulated boards' true tip (m, base frame), from their plant (the
    /// --plant file, else the calibration they follow); `None` with --port.
    pub fn true_tip(&self) -> Option<cable_track::sim_tracker::TruthFn> {
        let sims = Arc::clone(self.sims.as_ref()?);
        Some(Arc::new(move || {
            let v = sims.true_tip()?.ok()?;
            Some([v.x, v.y, v.z])
        }))
    }
}

/// Opens the boards of `--port` (positions continue through the session store,
/// `CABLE_STATE_DIR`), or starts built-in simulated boards when there is none (saying so
/// on stderr; their positions start at zero and are not saved).
pub fn open(ports: &PortArgs, calib: &LiveCalibrationArgs, cancel: Arc<AtomicBool>) -> CliResult<Live> {
    open_with_plant(ports, calib, None, cancel)
}

/// [`open`], with the built-in simulated boards' truth from `plant` (`--plant`) instead of
/// the calibration: an error with --port.
pub fn open_with_plant(
    ports: &PortArgs,
    calib: &LiveCalibrationArgs,
    plant: Option<Box<cable_core::Robot<f64>>>,
    cancel: Arc<AtomicBool>,
) -> CliResult<Live> {
    let calibration = calibration(calib)?;
    if plant.is_some() && !ports.ports.is_empty() {
        return Err(CliError::Input(
            "--plant is the truth of the built-in simulated boards: with --port the boards are real (or \
             start them with `cable-cli sim --plant FILE`)"
                .into(),
        ));
    }
    if ports.ports.is_empty() {
        let n = match (ports.sim_boards.map(usize::from), &calibration) {
            (Some(n), Some(c)) if n != c.len() => {
                return Err(CliError::Input(format!(
                    "--sim-boards {n}: the calibration has {} section(s), one per board",
                    c.len()
                )))
            }
            (Some(n), _) => n,
            (None, Some(c)) => c.len(),
            (None, None) => 1,
        };
        let (calibration, which) = match calibration {
            Some(c) => (c, "following the calibration given"),
            None => (
                sim::demo_robot(n).map_err(|e| CliError::Input(format!("--sim-boards {n}: {e}")))?,
                "with a synthetic calibration: counts 0..100, not a fit",
            ),
        };
        let truth = match plant {
            Some(p) if p.len() != n => {
                return Err(CliError::Input(format!(
                    "--plant has {} section(s) but the robot has {n} board(s): one per section",
                    p.len()
                )))
            }
            Some(p) => *p,
            None => calibration,
        };
        let firmware = match ports.sim_firmware {
            BuiltinFirmware::Builtin => Firmware::D9,
            BuiltinFirmware::CableFw => Firmware::CableFw,
        };
        let config = SimConfig {
            firmware,
            ..SimConfig::default()
        };
        let sims = sim::spawn_boards(n, Some(truth), &config)?;
        eprintln!(
            "note: no --port: running on {n} built-in simulated board{} ({firmware} firmware, {which}); \
             positions start at zero",
            if n == 1 { "" } else { "s" }
        );
        let options = Options {
            cancel,
            session: None,
            open_timeout_s: ports.open.open_timeout_s,
            settle_timeout_s: ports.settle_timeout_s,
            ..Options::default()
        };
        let robot = Robot::open(&sims.paths(), Some(calibration), options).map_err(open_error)?;
        return Ok(Live {
            robot,
            sims: Some(Arc::new(sims)),
        });
    }
    if ports.sim_boards.is_some() {
        return Err(CliError::Input(
            "--sim-boards is for the built-in simulated boards: with --port (or CABLE_PORT) the boards \
             are the ports"
                .into(),
        ));
    }
    let store = SessionStore::from_env();
    note_saved_while_moving(&store, &ports.ports);
    let options = Options {
        cancel,
        session: Some(store),
        open_timeout_s: ports.open.open_timeout_s,
        silence_timeout_s: ports.silence_timeout_s,
        settle_timeout_s: ports.settle_timeout_s,
        ..Options::default()
    };
    let robot = Robot::open(&ports.ports, calibration, options).map_err(open_error)?;
    Ok(Live { robot, sims: None })
}

/// Says on stderr which boards' saved sessions were written while they still moved (the
/// previous program's wait for rest timed out): pulses that then show "with no move in
/// flight" are likely the rest of that coast. A state file that cannot be read is left to
/// the open to report.
fn note_saved_while_moving(store: &SessionStore, ports: &[String]) {
    for (i, port) in ports.iter().enumerate() {
        let Ok(Some(state)) = store.load(port) else {
            continue;
        };
        if let Some(m) = state.still_moving {
            eprintln!(
                "note: board {i} ({port}): its saved session was written while it still moved (counters \
                 changed by {:?} count(s) during {:.1} s of waiting for rest): pulses it shows now may be the rest \
                 of that coast",
                m.counts_changed,
                m.waited_ms as f64 / 1e3
            );
        }
    }
}

/// The warning for boards a wait for rest gave up on, naming each (one line per board)
/// and what follows from it: `then` is what the wait was for.
pub fn warn_not_at_rest(timeout: &SettleTimeout, then: &str) {
    for b in &timeout.boards {
        eprintln!("warning: {b}: {then}");
    }
}

/// The error of an open, with the flag that helps when a board was too slow for the check
/// at open (its valid lines came, too few within `--open-timeout`) or sent nothing valid
/// within it (a wrong port or baud rate, or a board that starts slowly).
fn open_error(e: cable_serial::Error) -> CliError {
    match e {
        source @ cable_serial::Error::OpenCheckUnfinished { .. } => CliError::Open {
            source,
            hint: "raise --open-timeout",
        },
        source @ cable_serial::Error::BoardSilent { had_lines: false, .. } => CliError::Open {
            source,
            hint: "or it starts slower than --open-timeout allows: an Uno is silent for about 0.5 s after \
                   its port opens",
        },
        e => CliError::Robot(e),
    }
}

/// Closes the robot: waits for every board it moved to come to rest, saves the session.
/// A board still moving after `--settle-timeout` is a warning on stderr, not a failure:
/// the command's moves were done, and the next program's open says what it finds (the
/// session file records it, see `still_moving` in docs/simulated-boards.md).
pub fn close(robot: Robot) -> CliResult {
    if let Some(t) = robot.close()? {
        warn_not_at_rest(
            &t,
            "the session was saved while it still moved, so the next command may see the rest of this \
             coast as pulses with no move in flight (a board or emulator running slow: raise \
             --settle-timeout)",
        );
    }
    Ok(())
}

/// The board of `--board`: required when the robot has several.
pub fn board(args: &BoardArgs, robot: &Robot) -> CliResult<usize> {
    let n = robot.len();
    match args.board {
        Some(b) if b < n => Ok(b),
        Some(b) => Err(CliError::Input(format!(
            "--board {b}: the robot has {n} board{} (numbered from 0)",
            if n == 1 { "" } else { "s" }
        ))),
        None if n == 1 => Ok(0),
        None => Err(CliError::Input(format!(
            "--board is required: the robot has {n} boards (0 at the base to {} at the tip)",
            n - 1
        ))),
    }
}

/// What a board runs, for people: `D.9` or `cable-fw 1.0`.
pub fn firmware_name(robot: &Robot, board: usize) -> String {
    match (robot.firmware(board), robot.firmware_version(board)) {
        (Some(Firmware::CableFw), Some((major, minor))) => format!("cable-fw {major}.{minor}"),
        (Some(f), _) => f.name().to_string(),
        (None, _) => "unknown firmware".into(),
    }
}

/// What a person should hear about an update that is not a sample, if anything. The
/// partial first line that every open yields (the tail of a line sent before the port
/// opened) is expected and hidden.
pub fn describe(update: &Update) -> Option<String> {
    match *update {
        Update::Fault { board, fault, .. } => match fault.kind {
            FaultKind::PartialLine => None,
            _ => Some(format!("warning: board {board}: {fault}")),
        },
        Update::Firmware { board, event, .. } => match event {
            FirmwareEvent::Detected { .. } => None,
            FirmwareEvent::BoardReset {
                cause,
                carried,
                was_moving,
            } => Some(format!(
                "warning: board {board} reset ({cause}): positions {carried:?} carried across as offsets{}; \
                 nothing moves",
                if was_moving {
                    " (it was moving: they miss the counts made since its last status line)"
                } else {
                    ""
                }
            )),
            FirmwareEvent::Noise { bytes, error } => Some(format!(
                "warning: board {board}: a line of {bytes} bytes refused as line noise ({error}): not used"
            )),
            FirmwareEvent::SequenceGap { missing } => Some(format!(
                "warning: board {board}: {missing} line(s) lost (sequence gap)"
            )),
            FirmwareEvent::MoveEnded {
                tendon,
                result,
                position,
                ..
            } if result != MoveResult::Ok => Some(format!(
                "warning: board {board} {tendon}: the move ended `{result}` at {position} counts"
            )),
            FirmwareEvent::Refused { refusal, .. } => {
                Some(format!("warning: board {board} refused a command: {refusal}"))
            }
            _ => None,
        },
        Update::Tracking { board, event, .. } => {
            let what = match event {
                TrackEvent::Started(Resumed::CarriedAsOffsets {
                    saved_counts,
                    first_counts,
                }) => format!(
                    "note: board {board} reset when its port was opened (counters {first_counts:?}, saved \
                     {saved_counts:?}): the saved positions are carried across as offsets"
                ),
                TrackEvent::Started(Resumed::Continued) => {
                    format!("note: board {board}: positions continue from the saved session")
                }
                TrackEvent::Started(_) | TrackEvent::ResetObserved(_) => return None,
                TrackEvent::Unattributed { channel, pulses } => format!(
                    "warning: board {board}: {pulses} pulse(s) on tendon {} with no move in flight \
                     (moved by hand?): not added to the position",
                    channel + 1
                ),
                TrackEvent::ResetNotObserved => format!(
                    "warning: board {board}: the reset did not show in the stream (were the counters \
                     already near zero?)"
                ),
                TrackEvent::UnexpectedDecrease { channel, from, to } => format!(
                    "warning: board {board}: tendon {} counter went down from {from} to {to}, neither an \
                     int16 wrap nor an expected reset (did the board reset?): not mixed into the position",
                    channel + 1
                ),
                TrackEvent::UnexpectedJump { channel, from, to } => format!(
                    "warning: board {board}: tendon {} counter jumped from {from} to {to}, more than a \
                     servo moves in one line: not added to the position",
                    channel + 1
                ),
                TrackEvent::PositionOutOfRange {
                    channel,
                    position,
                    pulses,
                } => format!(
                    "warning: board {board}: tendon {} at {position} counts: {pulses:+} more would pass the \
                     +-{} counts a tendon can travel: not added to the position (reset it with `send 7`)",
                    channel + 1,
                    cable_core::model::MAX_ABS_COUNT
                ),
                other => format!("note: board {board}: {other:?}"),
            };
            Some(what)
        }
        _ => None,
    }
}

/// `--duration`: whether it has passed since `start` (never without one).
pub fn expired(start: Instant, duration: Option<f64>) -> bool {
    duration.is_some_and(|d| start.elapsed().as_secs_f64() >= d)
}
