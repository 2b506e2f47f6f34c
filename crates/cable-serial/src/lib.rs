//! # cable-serial
//!
//! Talks to the robotic cable of the 2014 thesis "Space-Capable Long and Thin Continuum
//! Robotic Cable" through its Arduino firmware (listing D.9), one board per section, and
//! simulates those boards faithfully so that everything runs without hardware.
//!
//! * [`protocol`]: the firmware's one-byte [`Command`]s and the push-parser
//!   [`Decoder`] of its count lines (pure, no I/O); and [`protocol::cable_fw`], the codec
//!   of our own firmware, cable-fw (docs/cable-fw-protocol.md: CRC-16 framed lines,
//!   frames with ids), shared by the driver and the simulated cable-fw board.
//! * [`tracker`]: signed tendon positions from counters that count pulses in both
//!   directions.
//! * [`transport`]: serial ports at 9600 8N1, port listing, and the [`Link`] trait.
//! * [`driver`]: a [`Robot`] over several boards: samples, positions, poses through
//!   cable-core, single moves, goto with limits and timeout, raw commands, reset.
//! * [`sim`]: simulated boards on pseudo-terminals (Unix; elsewhere starting one is
//!   [`sim::SimError::Unsupported`]), with fault injection, and the in-process
//!   [`sim::VirtualBoard`] (everywhere).
//! * [`goto_summary`]: what a goto reports (the keys `cable-cli goto --format json`
//!   prints).
//! * [`session`]: positions that persist between program runs.
//! * [`recorder`]: CSV recordings flushed line by line.
//! * [`clock`]: real or faster-than-real time for the driver and the simulator.
//!
//! ## Two firmwares
//!
//! A board runs the thesis firmware (listing D.9, below) or ours, cable-fw; the driver
//! tells them apart by their first lines (cable-fw's `B`/`I` lines, D.9's bare count
//! lines; it sends `?` once after a second of silence) and reports it
//! ([`Robot::firmware`], [`protocol::Firmware`]). Its API is the same for both. On
//! cable-fw the positions come from the board's status lines (plus the session's
//! offsets, which carry them across resets), a goto is one `G` frame that the board
//! executes to the count, and stalls, limits, the host watchdog, resets, line noise and
//! lost lines are reported ([`driver::FirmwareEvent`]). The rest of this page is D.9.
//!
//! ## The protocol
//!
//! The host sends single bytes: `z`, `x`, `c` wind (shorten) tendon 1, 2, 3 for one move
//! of 200 ms, `a`, `s`, `d` unwind them, `7` stops the servos and zeroes the counters;
//! the firmware ignores other bytes. The board prints `c1 c2 c3 ` and CRLF after every
//! pass of its loop, as fast as 9600 baud allows (960 bytes/s: about 120 lines/s with
//! small counts), and nothing during a move. Counters are 16-bit signed `int`s that wrap
//! past 32767, incremented on every edge of the encoder whichever way the tendon moves.
//! The board's receive buffer holds 63 bytes; opening the port of an Uno resets it
//! (half a second of silence, then counters at zero).
//!
//! The [`Decoder`] takes bytes split anywhere, tolerates CRLF, LF or CR, never panics,
//! never holds more than [`protocol::MAX_LINE_LEN`] bytes of a line, resynchronises at
//! the next line end, and reports bad lines as typed faults with their bytes (partial
//! first line, garbage, overlong, out of range, torn read).
//!
//! ## Positions
//!
//! Signed positions (counts, wind positive: counts are positive while a tendon shortens,
//! as the calibrations expect) exist only on the host. Each counter increase is
//! attributed by the time it is received to the move sent on that channel whose window
//! covers it: from 0.15 s after sending it (the firmware prints nothing during the 200
//! ms move, and lines queued before it drain within ~70 ms) until 0.4 s after its end,
//! or 40 lines after, whichever is later (coasting). Anything else is *unattributed*:
//! reported, and not added. A move is over when the first line after its 200 ms and its
//! silence arrives; the driver keeps at most one command in flight per board, reverses a
//! tendon only once lines show it stopped coasting, sends '7' only to a board at rest,
//! and [`Robot::close`] waits until every board it moved is at rest before saving the
//! session, so that short-lived programs leave no coasting for the next one. Increases modulo 2^16 unwrap the int16 wrap; torn reads (a
//! value off by ~256 for one line) are dropped by the decoder; any other decrease or
//! implausible jump is reported as a typed event and never mixed into the positions. A
//! reset the host sends re-zeroes the positions or carries them across, as the host
//! decides; the board's reset on port open carries saved positions across as offsets
//! ([`session`]); a first sample at or slightly above the saved counters is the same
//! board, never a reset. The full rule is in [`tracker`].
//!
//! ## The simulator
//!
//! [`sim::spawn_boards`] starts virtual boards, each on a pseudo-terminal whose path a
//! host opens like a real port. Each emulates the D.9 loop on an Uno: byte commands, 200
//! ms blocking moves, both-edge counting, the UART's pace and 64-byte transmit ring, the
//! 64-byte receive ring that drops overflow, int16 wrap, '7', the auto-reset on open,
//! and torn reads. Its plant moves about 5 counts per move (the median step of
//! Appendix A; servo 2 winds a third faster, after its trim in D.9), with 5 % speed
//! noise and 1 count of coasting; its
//! true pose comes from a calibration. All defaults are in [`sim`] and configurable.
//!
//! ## Example
//!
//! A simulated board in-process on virtual time (deterministic and instant; the
//! crate README shows the same over pseudo-terminals):
//!
//! ```
//! use std::sync::Arc;
//! use cable_serial::clock::VirtualClock;
//! use cable_serial::driver::{GotoOptions, Options, Quiet, Robot, Update};
//! use cable_serial::sim::{self, SimConfig, VirtualBoard};
//!
//! let clock = Arc::new(VirtualClock::new());
//! let board = VirtualBoard::new(&SimConfig::default(), 1, clock.clone());
//! let calib = sim::demo_robot(1)?;
//! let options = Options { clock, ..Options::default() };
//! let mut robot = Robot::from_links(vec![("virtual".into(), board)], Some(calib), options)?;
//! let report = robot.goto(0, [40, 0, 20], &GotoOptions::default(), &mut Quiet)?;
//! assert!(report.reached);
//! if let Some(Update::Sample(r)) = robot.next_update(0.1)? {
//!     println!("{:.3} s: counts {:?}, position {:?}, tip {:?}", r.t, r.counts, r.position, r.tip);
//! }
//! let tip = robot.tip().unwrap()?;
//! assert!(tip.x.hypot(tip.y) > 0.01, "the section bent");
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![forbid(unsafe_code)]
#![warn(missing_docs)]

pub mod clock;
pub mod driver;
pub mod goto_summary;
pub mod protocol;
pub mod recorder;
pub mod session;
pub mod sim;
pub mod tracker;
pub mod transport;

pub use clock::{Clock, RealClock, ScaledClock};
pub use driver::{Error, GotoOptions, GotoReport, Options, Reading, Robot, Update};
pub use protocol::{Command, Decoder, Direction, Event, Fault, FaultKind, Sample, Tendon};
pub use recorder::Recorder;
pub use session::SessionStore;
pub use sim::{spawn_boards, SimConfig, SimHandle, SimRobot};
pub use tracker::{ResetMode, Tracker};
pub use transport::{list_ports, Link, SerialLink};

/// The README's examples, compiled as doctests.
#[cfg(doctest)]
#[doc = include_str!("../README.md")]
pub struct ReadmeDoctests;
