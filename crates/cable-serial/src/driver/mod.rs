//! Driving the robot: one [`Board`] per section, a [`Robot`] over all of them.
//!
//! The driver reads every board's stream, decodes it ([`crate::protocol`]), tracks signed
//! positions ([`crate::tracker`]) and, with a calibration, the pose of every section and
//! of the tip through cable-core. It sends commands with at most one in flight per board
//! (a move ends by itself after 200 ms, and the board's receive buffer holds only 64
//! bytes): a move is over when the first line printed after it arrives.
//!
//! Everything received is delivered, in order, as [`Update`]s: by
//! [`Robot::next_update`], or to an [`Observer`] during the blocking calls
//! ([`Robot::pulse`], [`Robot::send`], [`Robot::reset`], [`Robot::goto`]). When a device
//! vanishes or falls silent, the updates received before are delivered first, then the
//! typed [`Error`].
//!
//! Aborting (an error, a timeout, the cancel flag of [`Options::cancel`] set by a Ctrl-C
//! handler) sends nothing more and waits for the move in flight to end.

mod board;
mod rest;
mod robot;

use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use serde::Serialize;

pub(crate) use board::FwGotoState;
pub use board::{Board, BoardStats};
pub use rest::{NotAtRest, SettleTimeout};
pub use robot::{Robot, Updates};

use crate::clock::{self, Clock};
use crate::protocol::cable_fw::{LineError, MoveResult, Refusal, ResetCause};
use crate::protocol::{Command, Fault, Firmware, Tendon, UnknownCommand};
use crate::session::{SessionError, SessionStore};
use crate::tracker::{TrackEvent, TrackerConfig};
use crate::transport::{OpenError, DEFAULT_READ_TIMEOUT};

/// Settings of a [`Robot`]. Times are seconds of [`Options::clock`] unless they say real.
#[derive(Debug, Clone)]
pub struct Options {
    /// The clock (share a simulator's [`ScaledClock`](crate::clock::ScaledClock) in tests).
    pub clock: Arc<dyn Clock>,
    /// Set it (from a Ctrl-C handler, say) to abort blocking calls.
    pub cancel: Arc<AtomicBool>,
    /// Position tracking and its timing.
    pub tracker: TrackerConfig,
    /// Serial read timeout: how long one poll of a silent board blocks (real time).
    pub read_timeout: Duration,
    /// How long to wait for every board's first line after opening (s): an Uno is silent
    /// for about half a second after the port opens.
    pub open_timeout_s: f64,
    /// A board with no valid line for this long (s) is [`Error::BoardSilent`]. A move is
    /// silent for up to about 0.22 s.
    pub silence_timeout_s: f64,
    /// A tendon is not reversed until this long (s) after its previous move ended, so
    /// that coasting pulses are not counted the wrong way.
    pub reversal_settle_s: f64,
    /// A board this robot moved is at rest when no counter changed for this long (s)
    /// after its last move ended; [`Robot::settle`] (and so [`Robot::close`]) waits for
    /// it, so that the session saved holds the counters of a board at rest and the next
    /// program does not take the coasting of this one for a reset or for a hand.
    pub settle_s: f64,
    /// ...and over at least this many lines with no counter change.
    pub settle_lines: u64,
    /// [`Robot::settle`] gives up after this long (s), and says so with a
    /// [`SettleTimeout`] naming the boards still moving: an encoder that chatters forever
    /// must not hang the program. A reset waits as long for its board to rest, and is
    /// refused with [`Error::NotAtRest`] if it does not. Default 15 s: a board (or an
    /// emulator) running well behind real time still comes to rest within it, where 5 s
    /// let a process exit while a tendon coasted, and the next one found pulses with no
    /// move in flight.
    pub settle_timeout_s: f64,
    /// Where positions persist between runs (None: nowhere).
    pub session: Option<SessionStore>,
    /// Count limits per board and tendon, `[min, max]`, overriding the calibration's
    /// count ranges. None: the calibration's (27-term models carry their data's range;
    /// planar models and no calibration give none).
    pub limits: Option<Vec<[[f64; 2]; 3]>>,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            clock: clock::real(),
            cancel: Arc::new(AtomicBool::new(false)),
            tracker: TrackerConfig::default(),
            read_timeout: DEFAULT_READ_TIMEOUT,
            open_timeout_s: 3.0,
            silence_timeout_s: 1.0,
            reversal_settle_s: 0.15,
            settle_s: 0.25,
            settle_lines: 40,
            settle_timeout_s: 15.0,
            session: None,
            limits: None,
        }
    }
}

/// One count line received, with what it means.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Reading {
    /// Seconds since the robot was opened (of [`Options::clock`]).
    pub t: f64,
    /// Board index (0 = base section).
    pub board: usize,
    /// The three counters as received.
    pub counts: [i16; 3],
    /// The three signed positions (counts, wind positive).
    pub position: [i64; 3],
    /// The robot's tip [x, y, z] (m), when a calibration is given and the model places
    /// it for the current positions of all boards.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tip: Option<[f64; 3]>,
}

/// Something a board's firmware told, or its stream showed (see [`Update::Firmware`]).
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum FirmwareEvent {
    /// The board's first lines showed which firmware it runs.
    Detected {
        /// Which.
        firmware: Firmware,
    },
    /// cable-fw: the board reset mid-session (its boot line). Its positions restarted
    /// at zero; the host carries them across as offsets, and no move is left running.
    BoardReset {
        /// The reset cause the board gave.
        cause: ResetCause,
        /// The positions carried across (counts).
        carried: [i64; 3],
        /// Whether a tendon was moving: then the positions carried are those of the
        /// last status line before the reset, and miss the counts the tendon made
        /// after it (at most a status period of motion and its coasting).
        was_moving: bool,
    },
    /// cable-fw: a line refused as line noise (never used).
    Noise {
        /// Its length (bytes).
        bytes: usize,
        /// What was wrong.
        error: LineError,
    },
    /// cable-fw: board lines lost (a gap in their sequence numbers).
    SequenceGap {
        /// How many.
        missing: u8,
    },
    /// cable-fw: a move ended (its `D` line).
    MoveEnded {
        /// Which tendon.
        tendon: Tendon,
        /// How.
        result: MoveResult,
        /// Where it rests (host positions, counts).
        position: i64,
        /// The frame that started it (None: a single-byte jog).
        id: Option<u8>,
    },
    /// cable-fw: the board refused a frame.
    Refused {
        /// The frame's id.
        id: Option<u8>,
        /// Why.
        refusal: Refusal,
    },
}

/// Something received or done, in order.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum Update {
    /// A valid count line.
    Sample(Reading),
    /// A line the decoder did not take.
    Fault {
        /// Seconds since open.
        t: f64,
        /// Board index.
        board: usize,
        /// What was wrong, with the bytes.
        fault: Fault,
    },
    /// Something the position tracker noticed.
    Tracking {
        /// Seconds since open.
        t: f64,
        /// Board index.
        board: usize,
        /// What.
        event: TrackEvent,
    },
    /// A command byte was written.
    CommandSent {
        /// Seconds since open.
        t: f64,
        /// Board index.
        board: usize,
        /// Which.
        command: Command,
    },
    /// The command in flight ended (the first line after a move arrived, or the reset
    /// showed).
    CommandDone {
        /// Seconds since open.
        t: f64,
        /// Board index.
        board: usize,
        /// Which.
        command: Command,
    },
    /// What the firmware said about itself or its moves, or what its stream showed.
    Firmware {
        /// Seconds since open.
        t: f64,
        /// Board index.
        board: usize,
        /// What.
        event: FirmwareEvent,
    },
}

impl Update {
    /// The board it concerns.
    pub fn board(&self) -> usize {
        match *self {
            Update::Sample(r) => r.board,
            Update::Fault { board, .. }
            | Update::Tracking { board, .. }
            | Update::CommandSent { board, .. }
            | Update::CommandDone { board, .. }
            | Update::Firmware { board, .. } => board,
        }
    }
}

/// Receives the updates produced during blocking calls (progress, recording). The
/// closure `|u: &Update| ...` is an observer; [`Quiet`] ignores everything.
pub trait Observer {
    /// Called for every update, in order.
    fn update(&mut self, update: &Update);
}

impl<F: FnMut(&Update)> Observer for F {
    fn update(&mut self, update: &Update) {
        self(update)
    }
}

/// An observer that ignores everything.
#[derive(Debug, Clone, Copy, Default)]
pub struct Quiet;

impl Observer for Quiet {
    fn update(&mut self, _update: &Update) {}
}

/// Settings of [`Robot::goto`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GotoOptions {
    /// Reached when every tendon is within this many counts of its target (D.9; a
    /// cable-fw board moves by count, so it is reached only exactly on target). None:
    /// what one 200 ms move can achieve, half the largest change one move of that tendon has
    /// made so far ([`DEFAULT_TOLERANCE`] until a move was seen).
    pub tolerance: Option<i64>,
    /// Give up after this long (s).
    pub timeout_s: f64,
    /// Go outside the calibration's count range.
    pub force: bool,
    /// Once within tolerance, wait this long (s) for coasting and check again.
    pub settle_s: f64,
    /// A tendon whose moves change its position by nothing this many times in a row is
    /// stalled (servo or encoder not working), and goto stops.
    pub stall_moves: u32,
}

/// The tolerance of a tendon before any of its moves was seen: half of the ~5 counts
/// one move of the distal section makes (the median step of Appendix A, the
/// simulator's default), rounded up: a train of equal steps cannot in general stop
/// closer than half a step to a target.
pub const DEFAULT_TOLERANCE: i64 = 3;

impl Default for GotoOptions {
    fn default() -> Self {
        Self {
            tolerance: None,
            timeout_s: 30.0,
            force: false,
            settle_s: 0.3,
            stall_moves: 3,
        }
    }
}

/// How a goto ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
#[non_exhaustive]
pub enum GotoOutcome {
    /// Every tendon within tolerance, after settling.
    Reached,
    /// The timeout passed first.
    TimedOut,
    /// The cancel flag was set.
    Cancelled,
    /// A tendon did not move for several moves in a row (D.9), or its board reported a
    /// stall (cable-fw).
    Stalled {
        /// Board index.
        board: usize,
        /// 0-based tendon.
        tendon: usize,
    },
    /// cable-fw: the board reported every move done on target, but a tendon rests off
    /// it, also after the goto was sent again.
    OffTarget {
        /// Board index.
        board: usize,
        /// 0-based tendon.
        tendon: usize,
    },
}

/// The result of a goto.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GotoReport {
    /// Whether every target was reached.
    pub reached: bool,
    /// How it ended.
    pub outcome: GotoOutcome,
    /// The targets, per board (None: board not moved).
    pub targets: Vec<Option<[i64; 3]>>,
    /// The positions at the end, per board.
    pub positions: Vec<[i64; 3]>,
    /// The tolerance each tendon had at the end (counts), per board (0 on cable-fw).
    pub tolerance: Vec<[i64; 3]>,
    /// Target minus position at the end, per tendon (counts; None: board not moved):
    /// how far the move size left a D.9 board, 0 on cable-fw once reached.
    pub position_error_counts: Vec<Option<[i64; 3]>>,
    /// Which firmware each board runs.
    pub firmware: Vec<Option<Firmware>>,
    /// Moves sent.
    pub moves: u32,
    /// Time taken (s).
    pub elapsed_s: f64,
}

/// What can go wrong driving the robot.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A port could not be opened (missing, busy, not permitted).
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The device went away (unplugged, the port closed under us).
    #[error("board {board} ({port}) vanished: {reason}")]
    DeviceVanished {
        /// Board index.
        board: usize,
        /// Its port.
        port: String,
        /// What the system said.
        reason: String,
    },
    /// The board sends nothing valid.
    #[error("board {board} ({port}) has sent no valid line for {silent_s:.1} s{hint}",
        hint = silence_hint(*bytes_since_last_line, *had_lines))]
    BoardSilent {
        /// Board index.
        board: usize,
        /// Its port.
        port: String,
        /// How long (s).
        silent_s: f64,
        /// Bytes received since the last valid line (or since opening).
        bytes_since_last_line: u64,
        /// Whether it had sent valid lines before.
        had_lines: bool,
    },
    /// A board sent valid lines at open, but too slowly to finish the check at open
    /// within [`Options::open_timeout_s`] (a board that sends slowly, or an emulator far
    /// behind real time).
    #[error(
        "board {board} ({port}) sent {lines} valid line(s) in {waited_s:.1} s, too few to finish the check at open, \
         which waits for {waiting_for}: the board sends slowly or runs behind real time"
    )]
    OpenCheckUnfinished {
        /// Board index.
        board: usize,
        /// Its port.
        port: String,
        /// How long the open waited (s).
        waited_s: f64,
        /// Valid lines received.
        lines: u64,
        /// What the check still waited for.
        waiting_for: String,
    },
    /// No ports were given.
    #[error("no boards: give one port per section")]
    NoBoards,
    /// More boards than a robot has sections.
    #[error("{boards} boards given: a robot has at most {max} sections")]
    TooManyBoards {
        /// Given.
        boards: usize,
        /// [`cable_core::MAX_SECTIONS`].
        max: usize,
    },
    /// Limits given for a different number of boards.
    #[error("limits given for {given} board(s), but there are {boards}")]
    LimitCount {
        /// Given.
        given: usize,
        /// Boards.
        boards: usize,
    },
    /// A board index past the last board.
    #[error("no board {board}: the robot has {boards} (numbered from 0)")]
    NoSuchBoard {
        /// Asked for.
        board: usize,
        /// How many there are.
        boards: usize,
    },
    /// Calibration and boards disagree.
    #[error(
        "the calibration has {sections} section(s) but {boards} board(s) were given: one board per section, base to tip"
    )]
    CalibrationMismatch {
        /// Sections of the calibration.
        sections: usize,
        /// Boards given.
        boards: usize,
    },
    /// Targets for a different number of boards.
    #[error("{given} target(s) given for {boards} board(s)")]
    TargetCount {
        /// Given.
        given: usize,
        /// Boards.
        boards: usize,
    },
    /// Not a firmware command.
    #[error(transparent)]
    UnknownCommand(#[from] UnknownCommand),
    /// Refused: outside the count range the calibration was fitted on.
    #[error(
        "board {board} {tendon}: {value} counts is outside the calibrated range [{min}, {max}] \
         (the model would extrapolate); force it to go anyway"
    )]
    BeyondLimits {
        /// Board index.
        board: usize,
        /// Which tendon.
        tendon: Tendon,
        /// The target, or the position a move would go further from.
        value: i64,
        /// Lower limit (counts).
        min: f64,
        /// Upper limit (counts).
        max: f64,
    },
    /// A command is in flight, or the tendon is still settling before a reversal.
    #[error("board {board} is busy: a command is in flight or a tendon is settling")]
    Busy {
        /// Board index.
        board: usize,
    },
    /// Session state could not be read or written.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// The cancel flag was set.
    #[error("cancelled")]
    Cancelled,
    /// cable-fw: a frame went unanswered, also when sent again.
    #[error(
        "board {board} ({port}) did not answer a frame in {attempts} attempts: is it still running cable-fw?"
    )]
    NotAnswering {
        /// Board index.
        board: usize,
        /// Its port.
        port: String,
        /// How many times the frame was sent.
        attempts: u32,
    },
    /// cable-fw: the board refused a command.
    #[error("board {board} refused the command: {refusal}{hint}", hint = refusal_hint(*refusal))]
    Refused {
        /// Board index.
        board: usize,
        /// Why.
        refusal: Refusal,
    },
    /// cable-fw: a move was stopped on the board before its target (a limit passed, the
    /// host watchdog, an emergency stop).
    #[error("board {board} {tendon}: the move stopped at {position} counts: {}", move_end_reason(*result))]
    MoveStopped {
        /// Board index.
        board: usize,
        /// Which tendon.
        tendon: Tendon,
        /// The board's `D` result.
        result: MoveResult,
        /// Where the tendon rests (counts).
        position: i64,
    },
    /// A reset ('7', `Z`) refused because its board did not come to rest within
    /// [`Options::settle_timeout_s`]: zeroing the counters while a tendon still moves
    /// would put its last pulses on either side of the new origin. Nothing was sent.
    #[error("{0}; the reset was not sent (zeroing a tendon that still moves would misplace the origin): stop the tendon or wait, then reset again")]
    NotAtRest(NotAtRest),
    /// cable-fw: the board reset during a move; positions were carried across, no move
    /// is left running.
    #[error("board {board} reset during the move ({cause}); positions carried across, nothing moves")]
    BoardReset {
        /// Board index.
        board: usize,
        /// The cause it gave.
        cause: ResetCause,
    },
}

fn refusal_hint(r: Refusal) -> &'static str {
    match r {
        Refusal::Limit => " (a target outside the soft limits the host set from the calibration)",
        Refusal::Busy => " (a tendon is moving)",
        Refusal::Range => " (a number out of its range)",
        Refusal::Checksum | Refusal::Syntax => " (the frame was damaged on the way)",
    }
}

fn move_end_reason(r: MoveResult) -> &'static str {
    match r {
        MoveResult::Limit => "it passed a soft limit",
        MoveResult::Watchdog => "the host watchdog stopped it (the host fell silent)",
        MoveResult::Stop => "emergency stop",
        MoveResult::Stall => "stalled (no encoder edge while driven: a jammed or snapped tendon)",
        MoveResult::Timeout => "not on target within its time budget",
        MoveResult::Ok => "on target",
    }
}

fn silence_hint(bytes: u64, had_lines: bool) -> String {
    match (bytes, had_lines) {
        (0, false) => " and nothing at all: is it running the D.9 firmware, is it the right port?".into(),
        (n, false) => format!(" but {n} bytes: wrong baud rate, or not the D.9 firmware?"),
        (0, true) => ": it stopped talking (hung, or lost power without the port closing?)".into(),
        (n, true) => format!(" but {n} bytes of garbage: a noisy line?"),
    }
}
