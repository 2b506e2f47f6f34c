//! The serial protocol of the thesis firmware (listing D.9), with no I/O.
//!
//! * Host to board: one byte per [`Command`]. `z`, `x`, `c` wind (shorten) tendon 1, 2,
//!   3 for one 200 ms move, `a`, `s`, `d` unwind them, `7` stops the servos and zeroes
//!   the three counters. The firmware ignores every other byte.
//! * Board to host: after every pass of its main loop the firmware prints
//!   `c1 c2 c3 ` and a CRLF (`Serial.print(count); Serial.print(" ")` three times, then
//!   `Serial.println()`), as fast as 9600 baud allows and nothing during a move. The
//!   counters are AVR `int`s (16-bit, signed, printed in signed decimal) that wrap from
//!   32767 to -32768.
//!
//! [`Decoder`] is a push parser: give it bytes as they arrive, split anywhere, and it
//! yields [`Event`]s: a [`Sample`] per valid line, or a [`Fault`] carrying the offending
//! bytes. It never panics, keeps at most [`MAX_LINE_LEN`] bytes of a line (a longer line
//! is reported and skipped up to its end), and resynchronises at the next line end (CR,
//! LF or CRLF). The bytes before the first line end are reported as
//! [`FaultKind::PartialLine`]: a host that opens a port mid-stream cannot know whether
//! they are a whole line.
//!
//! A torn read (the firmware reads a counter without disabling interrupts, so an encoder
//! edge that carries into the high byte between the two byte reads yields a value off by
//! about 256) is caught by comparing each line with the last accepted one: a line in which
//! a counter jumps by more than [`DecoderConfig::max_step`] is held back for one line. If
//! the next line returns near the previous value, the held line was torn and is reported
//! as [`FaultKind::TornValue`]; otherwise the jump was real (a reset, say) and the held
//! line is released as a sample, one line late.

//!
//! The module is split along that seam: [`command`] (host to board: tendons, directions,
//! the command bytes), [`line`](mod@line) (one count line: its format and its parser) and
//! [`decoder`] (the stream of lines: resynchronisation, faults, torn reads).

pub mod cable_fw;
pub mod command;
pub mod decoder;
pub mod line;

pub use command::{Command, Direction, Tendon, UnknownCommand};
pub use decoder::{Decoder, DecoderConfig, Event, Fault, FaultKind, LineBytes};
pub use line::{parse_line, Sample};

/// Which firmware a board runs: the thesis' listing D.9 (bare count lines, one-byte
/// commands) or our cable-fw (docs/cable-fw-protocol.md: framed lines with a CRC,
/// count-exact moves, signed positions on the board).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Firmware {
    /// Listing D.9 of the thesis (or our compatible sketch).
    #[default]
    D9,
    /// cable-fw, protocol 1.x.
    CableFw,
}

impl Firmware {
    /// The name users see: `D.9` or `cable-fw`.
    pub const fn name(self) -> &'static str {
        match self {
            Firmware::D9 => "D.9",
            Firmware::CableFw => "cable-fw",
        }
    }
}

impl serde::Serialize for Firmware {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl std::fmt::Display for Firmware {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The firmware's baud rate (`Serial.begin(9600)`), 8N1: 10 bits per byte on the wire,
/// so at most 960 bytes per second.
pub const BAUD_RATE: u32 = 9600;

/// Bytes of one line kept by the decoder (line terminators excluded). The longest valid
/// line, `-32768 -32768 -32768 `, has 21; a longer one is reported as
/// [`FaultKind::Overlong`] and skipped to its end.
pub const MAX_LINE_LEN: usize = 32;

/// The longest valid line including its CRLF, in bytes.
pub const MAX_VALID_LINE_LEN: usize = 23;

/// Default [`DecoderConfig::max_step`]: the largest change of one counter between two
/// consecutive lines that is taken at face value (counts).
///
/// A line follows the previous one by a few milliseconds, or by one 200 ms move (the
/// firmware prints nothing during a move), during which a servo makes about 5 counts
/// (the simulator's default, from Appendix A; the thesis' data sets move by at most
/// about 40 counts per step). A torn read is off by 255 or 256. 128 sits between the two.
pub const DEFAULT_MAX_STEP: u16 = 128;
