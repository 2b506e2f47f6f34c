//! The cable-fw protocol 1.0 (docs/cable-fw-protocol.md): its CRC, the board's framed
//! lines, the host's framed commands, and push parsers for both directions. Pure, no
//! I/O: the host driver and the simulated board share this one implementation.
//!
//! Board to host: `<TYPE> <SEQ> <FIELDS...>*<CRC>\r\n`, at most [`MAX_LINE_BYTES`]
//! bytes. Host to board: `#<ID> <CMD> <ARGS...>*<CRC>\n`, at most [`MAX_FRAME_BYTES`]
//! bytes, and outside frames the single-byte commands of D.9 (plus `!` and `?`).
//! A line or frame is accepted only when it is exact: CRC right, every field in its
//! format and range, single spaces, no leading zeros or `+`, nothing else.

use std::fmt;
use std::io::Write;

use super::command::Tendon;

/// The longest board line, `\r\n` included (bytes).
pub const MAX_LINE_BYTES: usize = 64;

/// The longest host frame, `#` to `\n` included (bytes).
pub const MAX_FRAME_BYTES: usize = 48;

/// The protocol version this crate speaks (major, minor).
pub const VERSION: (u8, u8) = (1, 0);

/// The firmware name in `B` and `I` lines.
pub const FIRMWARE_NAME: &str = "cable-fw";

/// CRC-16/CCITT-FALSE: polynomial 0x1021, initial value 0xFFFF, no reflection, no final
/// XOR (the check value of `123456789` is 0x29B1).
pub fn crc16(bytes: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in bytes {
        crc ^= u16::from(b) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// The cause of the board's last reset (the MCU status register).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ResetCause {
    /// Power-on.
    Power,
    /// The reset pin (a host opening the port pulses DTR).
    External,
    /// Brown-out.
    Brownout,
    /// The AVR's own watchdog.
    Watchdog,
    /// None of the above.
    Unknown,
}

impl ResetCause {
    /// The word on the wire.
    pub const fn word(self) -> &'static str {
        match self {
            ResetCause::Power => "power",
            ResetCause::External => "external",
            ResetCause::Brownout => "brownout",
            ResetCause::Watchdog => "watchdog",
            ResetCause::Unknown => "unknown",
        }
    }

    fn parse(w: &[u8]) -> Option<Self> {
        [
            ResetCause::Power,
            ResetCause::External,
            ResetCause::Brownout,
            ResetCause::Watchdog,
            ResetCause::Unknown,
        ]
        .into_iter()
        .find(|c| c.word().as_bytes() == w)
    }
}

impl fmt::Display for ResetCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.word())
    }
}

/// The state of one tendon in a status line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum TendonState {
    /// `.`: idle.
    Idle,
    /// `m`: moving.
    Moving,
    /// `s`: stalled (latched).
    Stalled,
    /// `l`: stopped at a limit (latched).
    Limit,
    /// `w`: stopped by the host watchdog (latched).
    Watchdog,
    /// `e`: emergency-stopped (latched).
    EmergencyStop,
}

impl TendonState {
    /// The character on the wire.
    pub const fn byte(self) -> u8 {
        match self {
            TendonState::Idle => b'.',
            TendonState::Moving => b'm',
            TendonState::Stalled => b's',
            TendonState::Limit => b'l',
            TendonState::Watchdog => b'w',
            TendonState::EmergencyStop => b'e',
        }
    }

    fn from_byte(b: u8) -> Option<Self> {
        Some(match b {
            b'.' => TendonState::Idle,
            b'm' => TendonState::Moving,
            b's' => TendonState::Stalled,
            b'l' => TendonState::Limit,
            b'w' => TendonState::Watchdog,
            b'e' => TendonState::EmergencyStop,
            _ => return None,
        })
    }
}

/// How a move ended (`D` lines).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum MoveResult {
    /// At rest exactly on the target.
    Ok,
    /// Driven with no encoder edge for the stall time (jammed or snapped tendon).
    Stall,
    /// Passed a soft limit.
    Limit,
    /// The host fell silent during the move.
    Watchdog,
    /// Emergency stop (`!`) or `7`.
    Stop,
    /// Not on target within the move's time budget.
    Timeout,
}

impl MoveResult {
    /// The word on the wire.
    pub const fn word(self) -> &'static str {
        match self {
            MoveResult::Ok => "ok",
            MoveResult::Stall => "stall",
            MoveResult::Limit => "limit",
            MoveResult::Watchdog => "watchdog",
            MoveResult::Stop => "stop",
            MoveResult::Timeout => "timeout",
        }
    }

    fn parse(w: &[u8]) -> Option<Self> {
        [
            MoveResult::Ok,
            MoveResult::Stall,
            MoveResult::Limit,
            MoveResult::Watchdog,
            MoveResult::Stop,
            MoveResult::Timeout,
        ]
        .into_iter()
        .find(|c| c.word().as_bytes() == w)
    }
}

impl fmt::Display for MoveResult {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.word())
    }
}

/// Why the board refused a frame (`A <ID> <ERROR>`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Refusal {
    /// The frame's CRC did not match.
    Checksum,
    /// Not a frame of the protocol (unknown command, bad field, too long, unfinished).
    Syntax,
    /// A number outside its range.
    Range,
    /// A target outside the soft limits.
    Limit,
    /// `Z` while a tendon moves.
    Busy,
}

impl Refusal {
    /// The word on the wire.
    pub const fn word(self) -> &'static str {
        match self {
            Refusal::Checksum => "checksum",
            Refusal::Syntax => "syntax",
            Refusal::Range => "range",
            Refusal::Limit => "limit",
            Refusal::Busy => "busy",
        }
    }

    fn parse(w: &[u8]) -> Option<Self> {
        [
            Refusal::Checksum,
            Refusal::Syntax,
            Refusal::Range,
            Refusal::Limit,
            Refusal::Busy,
        ]
        .into_iter()
        .find(|c| c.word().as_bytes() == w)
    }
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.word())
    }
}

/// What a board line says.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Message {
    /// `B`: the board (re)started.
    Boot {
        /// Firmware version (major, minor).
        version: (u8, u8),
        /// Why it reset.
        cause: ResetCause,
    },
    /// `I`: the answer to `?`.
    Info {
        /// Firmware version (major, minor).
        version: (u8, u8),
        /// Why it last reset.
        cause: ResetCause,
        /// Milliseconds since that reset.
        uptime_ms: u32,
    },
    /// `S`: status, 10 per second.
    Status {
        /// Board milliseconds since reset (wrapping).
        t_ms: u32,
        /// Signed positions (counts, wind positive).
        positions: [i32; 3],
        /// Per tendon.
        states: [TendonState; 3],
    },
    /// `D`: a move ended.
    Done {
        /// Which tendon.
        tendon: Tendon,
        /// How.
        result: MoveResult,
        /// Where the tendon rests (counts).
        position: i32,
        /// The id of the frame that started it (None: a single-byte jog).
        id: Option<u8>,
    },
    /// `A`: the answer to a frame.
    Answer {
        /// The frame's id (None: unreadable).
        id: Option<u8>,
        /// Accepted, or why not.
        result: Result<(), Refusal>,
    },
}

/// One board line: its sequence number and message.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BoardLine {
    /// 0 to 255, one more for every line (the boot line has 0).
    pub seq: u8,
    /// What it says.
    pub message: Message,
}

/// Why a board line was refused (line noise).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, thiserror::Error)]
pub enum LineError {
    /// Longer than [`MAX_LINE_BYTES`].
    #[error("longer than {MAX_LINE_BYTES} bytes")]
    Overlong,
    /// Not ended by `\r\n`, or no `*CRC`.
    #[error("not framed as `...*CRC\\r\\n`")]
    Framing,
    /// The CRC does not match.
    #[error("CRC mismatch")]
    Checksum,
    /// A field is missing, extra or malformed.
    #[error("malformed field")]
    Field,
}

fn write_hex_crc(out: &mut Vec<u8>, body_start: usize) {
    let crc = crc16(&out[body_start..]);
    let _ = write!(out, "*{crc:04X}");
}

impl BoardLine {
    /// Appends the line as the board sends it, `\r\n` included.
    pub fn encode(&self, out: &mut Vec<u8>) {
        let start = out.len();
        let s = self.seq;
        let _ = match self.message {
            Message::Boot { version, cause } => {
                write!(out, "B {s} {FIRMWARE_NAME} {}.{} {cause}", version.0, version.1)
            }
            Message::Info {
                version,
                cause,
                uptime_ms,
            } => write!(
                out,
                "I {s} {FIRMWARE_NAME} {}.{} {cause} {uptime_ms}",
                version.0, version.1
            ),
            Message::Status {
                t_ms,
                positions: p,
                states,
            } => write!(
                out,
                "S {s} {t_ms} {} {} {} {}{}{}",
                p[0],
                p[1],
                p[2],
                states[0].byte() as char,
                states[1].byte() as char,
                states[2].byte() as char
            ),
            Message::Done {
                tendon,
                result,
                position,
                id,
            } => write!(
                out,
                "D {s} {} {result} {position} {}",
                tendon.index() + 1,
                IdField(id)
            ),
            Message::Answer { id, result } => write!(
                out,
                "A {s} {} {}",
                IdField(id),
                match result {
                    Ok(()) => "ok",
                    Err(r) => r.word(),
                }
            ),
        };
        write_hex_crc(out, start);
        out.extend_from_slice(b"\r\n");
    }

    /// Parses one whole line, `\r\n` included; anything but an exact line is an error.
    pub fn parse(line: &[u8]) -> Result<BoardLine, LineError> {
        if line.len() > MAX_LINE_BYTES {
            return Err(LineError::Overlong);
        }
        let body = line.strip_suffix(b"\r\n").ok_or(LineError::Framing)?;
        let (content, crc) = split_crc(body).ok_or(LineError::Framing)?;
        if crc16(content) != crc {
            return Err(LineError::Checksum);
        }
        let mut f = Fields::new(content);
        let kind = f.word()?;
        let seq = f.uint(255)? as u8;
        let message = match kind {
            b"B" | b"I" => {
                if f.word()? != FIRMWARE_NAME.as_bytes() {
                    return Err(LineError::Field);
                }
                let version = parse_version(f.word()?)?;
                let cause = ResetCause::parse(f.word()?).ok_or(LineError::Field)?;
                if kind == b"B" {
                    Message::Boot { version, cause }
                } else {
                    let uptime_ms = f.uint(u64::from(u32::MAX))? as u32;
                    Message::Info {
                        version,
                        cause,
                        uptime_ms,
                    }
                }
            }
            b"S" => {
                let t_ms = f.uint(u64::from(u32::MAX))? as u32;
                let positions = [f.int32()?, f.int32()?, f.int32()?];
                let w = f.word()?;
                if w.len() != 3 {
                    return Err(LineError::Field);
                }
                let st = |b| TendonState::from_byte(b).ok_or(LineError::Field);
                Message::Status {
                    t_ms,
                    positions,
                    states: [st(w[0])?, st(w[1])?, st(w[2])?],
                }
            }
            b"D" => {
                let tendon = (f.uint(3)? as usize)
                    .checked_sub(1)
                    .and_then(Tendon::from_index)
                    .ok_or(LineError::Field)?;
                let result = MoveResult::parse(f.word()?).ok_or(LineError::Field)?;
                let position = f.int32()?;
                let id = f.id()?;
                Message::Done {
                    tendon,
                    result,
                    position,
                    id,
                }
            }
            b"A" => {
                let id = f.id()?;
                let w = f.word()?;
                let result = if w == b"ok" {
                    Ok(())
                } else {
                    Err(Refusal::parse(w).ok_or(LineError::Field)?)
                };
                Message::Answer { id, result }
            }
            _ => return Err(LineError::Field),
        };
        f.end()?;
        Ok(BoardLine { seq, message })
    }
}

struct IdField(Option<u8>);

impl fmt::Display for IdField {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(id) => write!(f, "{id}"),
            None => f.write_str("-"),
        }
    }
}

/// Splits `content*XXXX` into the content and the CRC (four upper-case hex digits).
fn split_crc(body: &[u8]) -> Option<(&[u8], u16)> {
    if body.len() < 5 || body[body.len() - 5] != b'*' {
        return None;
    }
    let (content, tail) = body.split_at(body.len() - 5);
    let mut crc = 0u16;
    for &h in &tail[1..] {
        let d = match h {
            b'0'..=b'9' => h - b'0',
            b'A'..=b'F' => h - b'A' + 10,
            _ => return None,
        };
        crc = (crc << 4) | u16::from(d);
    }
    Some((content, crc))
}

fn parse_version(w: &[u8]) -> Result<(u8, u8), LineError> {
    let dot = w.iter().position(|&b| b == b'.').ok_or(LineError::Field)?;
    let major = parse_uint(&w[..dot], 255).ok_or(LineError::Field)?;
    let minor = parse_uint(&w[dot + 1..], 255).ok_or(LineError::Field)?;
    Ok((major as u8, minor as u8))
}

/// An unsigned decimal: `0`, or digits without a leading zero; at most `max`.
fn parse_uint(w: &[u8], max: u64) -> Option<u64> {
    if w.is_empty() || w.len() > 10 || (w.len() > 1 && w[0] == b'0') {
        return None;
    }
    let mut v: u64 = 0;
    for &d in w {
        if !d.is_ascii_digit() {
            return None;
        }
        v = v * 10 + u64::from(d - b'0');
    }
    (v <= max).then_some(v)
}

/// A signed decimal: an optional `-` (not before `0`), then [`parse_uint`]'s form.
fn parse_int(w: &[u8]) -> Option<i64> {
    match w.strip_prefix(b"-") {
        Some(rest) => {
            let v = parse_uint(rest, 1 << 40)?;
            (v != 0).then(|| -(v as i64))
        }
        None => parse_uint(w, 1 << 40).map(|v| v as i64),
    }
}

/// Space-separated fields: exactly one space between them, none at the ends.
struct Fields<'a> {
    rest: Option<&'a [u8]>,
}

impl<'a> Fields<'a> {
    fn new(content: &'a [u8]) -> Self {
        Self { rest: Some(content) }
    }

    fn word(&mut self) -> Result<&'a [u8], LineError> {
        let rest = self.rest.ok_or(LineError::Field)?;
        let (w, next) = match rest.iter().position(|&b| b == b' ') {
            Some(i) => (&rest[..i], Some(&rest[i + 1..])),
            None => (rest, None),
        };
        if w.is_empty() {
            return Err(LineError::Field);
        }
        self.rest = next;
        Ok(w)
    }

    fn uint(&mut self, max: u64) -> Result<u64, LineError> {
        parse_uint(self.word()?, max).ok_or(LineError::Field)
    }

    fn int32(&mut self) -> Result<i32, LineError> {
        parse_int(self.word()?)
            .and_then(|v| i32::try_from(v).ok())
            .ok_or(LineError::Field)
    }

    fn id(&mut self) -> Result<Option<u8>, LineError> {
        let w = self.word()?;
        if w == b"-" {
            return Ok(None);
        }
        parse_uint(w, 255).map(|v| Some(v as u8)).ok_or(LineError::Field)
    }

    fn end(&self) -> Result<(), LineError> {
        match self.rest {
            None => Ok(()),
            Some(_) => Err(LineError::Field),
        }
    }
}

/// What a host frame asks for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Request {
    /// `G P1 P2 P3`: all three tendons to these positions.
    Goto([i32; 3]),
    /// `M T P`: one tendon to a position.
    MoveTo {
        /// Which tendon.
        tendon: Tendon,
        /// Target (counts).
        position: i32,
    },
    /// `R T D`: one tendon by a number of counts.
    MoveBy {
        /// Which tendon.
        tendon: Tendon,
        /// Counts, signed.
        delta: i32,
    },
    /// `V PERCENT`: cruise speed, 1 to 100.
    Speed(u8),
    /// `L T MIN MAX`: soft limits (MIN <= MAX).
    Limits {
        /// Which tendon.
        tendon: Tendon,
        /// Lowest allowed position.
        min: i32,
        /// Highest allowed position.
        max: i32,
    },
    /// `J COUNTS`: single-byte jog size, 1 to 1000.
    Jog(u16),
    /// `W MS`: host watchdog, 0 (off) or 100 to 60000 ms.
    Watchdog(u16),
    /// `T MS`: stall time, 50 to 5000 ms.
    StallTime(u16),
    /// `P`: ping.
    Ping,
    /// `Z`: zero the three positions (idle only).
    Zero,
    /// `C`: clear latched states.
    Clear,
}

/// One host frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Frame {
    /// 0 to 255, echoed in `A` and `D`.
    pub id: u8,
    /// What it asks for.
    pub request: Request,
}

/// Why a frame was refused: the id if it could be read, and the answer's error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FrameError {
    /// The frame's id, if readable.
    pub id: Option<u8>,
    /// `checksum`, `syntax` or `range`.
    pub refusal: Refusal,
}

impl Frame {
    /// Appends the frame as the host sends it, `#` to `\n`.
    pub fn encode(&self, out: &mut Vec<u8>) {
        out.push(b'#');
        let start = out.len();
        let id = self.id;
        let t = |t: Tendon| t.index() + 1;
        let _ = match self.request {
            Request::Goto(p) => write!(out, "{id} G {} {} {}", p[0], p[1], p[2]),
            Request::MoveTo { tendon, position } => write!(out, "{id} M {} {position}", t(tendon)),
            Request::MoveBy { tendon, delta } => write!(out, "{id} R {} {delta}", t(tendon)),
            Request::Speed(v) => write!(out, "{id} V {v}"),
            Request::Limits { tendon, min, max } => write!(out, "{id} L {} {min} {max}", t(tendon)),
            Request::Jog(v) => write!(out, "{id} J {v}"),
            Request::Watchdog(v) => write!(out, "{id} W {v}"),
            Request::StallTime(v) => write!(out, "{id} T {v}"),
            Request::Ping => write!(out, "{id} P"),
            Request::Zero => write!(out, "{id} Z"),
            Request::Clear => write!(out, "{id} C"),
        };
        write_hex_crc(out, start);
        out.push(b'\n');
    }

    /// The encoded frame.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut v = Vec::new();
        self.encode(&mut v);
        v
    }

    /// Parses the bytes between `#` and `\n` (a trailing `\r` removed by the caller).
    pub fn parse(body: &[u8]) -> Result<Frame, FrameError> {
        let syntax = |id| FrameError {
            id,
            refusal: Refusal::Syntax,
        };
        let Some((content, crc)) = split_crc(body) else {
            return Err(syntax(None));
        };
        let mut f = Fields::new(content);
        // The id is read before the CRC is checked, so that a refusal can name it; it
        // is trusted only when the CRC matches.
        let id = f.word().ok().and_then(|w| parse_uint(w, 255)).map(|v| v as u8);
        if crc16(content) != crc {
            return Err(FrameError {
                id: None,
                refusal: Refusal::Checksum,
            });
        }
        let Some(id) = id else {
            return Err(syntax(None));
        };
        let range = FrameError {
            id: Some(id),
            refusal: Refusal::Range,
        };
        let cmd = f.word().map_err(|_| syntax(Some(id)))?;
        let int = |f: &mut Fields| -> Result<i64, FrameError> {
            f.word().ok().and_then(parse_int).ok_or(syntax(Some(id)))
        };
        let i32_of = |v: i64| i32::try_from(v).map_err(|_| range);
        let tendon_of = |v: i64| {
            usize::try_from(v - 1)
                .ok()
                .and_then(Tendon::from_index)
                .ok_or(range)
        };
        let in_range = |v: i64, lo: i64, hi: i64| {
            if (lo..=hi).contains(&v) {
                Ok(v)
            } else {
                Err(range)
            }
        };
        let request = match cmd {
            b"G" => Request::Goto([
                i32_of(int(&mut f)?)?,
                i32_of(int(&mut f)?)?,
                i32_of(int(&mut f)?)?,
            ]),
            b"M" => Request::MoveTo {
                tendon: tendon_of(int(&mut f)?)?,
                position: i32_of(int(&mut f)?)?,
            },
            b"R" => Request::MoveBy {
                tendon: tendon_of(int(&mut f)?)?,
                delta: i32_of(int(&mut f)?)?,
            },
            b"V" => Request::Speed(in_range(int(&mut f)?, 1, 100)? as u8),
            b"L" => {
                let tendon = tendon_of(int(&mut f)?)?;
                let min = i32_of(int(&mut f)?)?;
                let max = i32_of(int(&mut f)?)?;
                if min > max {
                    return Err(range);
                }
                Request::Limits { tendon, min, max }
            }
            b"J" => Request::Jog(in_range(int(&mut f)?, 1, 1000)? as u16),
            b"W" => {
                let v = int(&mut f)?;
                if v != 0 {
                    in_range(v, 100, 60_000)?;
                }
                Request::Watchdog(v as u16)
            }
            b"T" => Request::StallTime(in_range(int(&mut f)?, 50, 5000)? as u16),
            b"P" => Request::Ping,
            b"Z" => Request::Zero,
            b"C" => Request::Clear,
            _ => return Err(syntax(Some(id))),
        };
        f.end().map_err(|_| syntax(Some(id)))?;
        Ok(Frame { id, request })
    }
}

/// What the host's line reader yields.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Received {
    /// An exact line.
    Line(BoardLine),
    /// Line noise: the bytes (at most [`MAX_LINE_BYTES`] of them) and why.
    Noise {
        /// The bytes refused (truncated to [`MAX_LINE_BYTES`]).
        bytes: Vec<u8>,
        /// Why.
        error: LineError,
    },
}

/// The host's push parser of board lines: feed bytes split anywhere; each `\n` ends a
/// line, which is either exact ([`Received::Line`]) or noise; an empty line (`\r\n`
/// alone, sent before the boot line) is skipped. Holds at most
/// [`MAX_LINE_BYTES`] bytes; a longer line is noise up to its `\n`.
#[derive(Debug, Clone, Default)]
pub struct LineReader {
    buf: Vec<u8>,
    overlong: bool,
}

impl LineReader {
    /// A reader at a line start.
    pub fn new() -> Self {
        Self::default()
    }

    /// Feeds bytes; calls `on` for every line ended.
    pub fn feed(&mut self, bytes: &[u8], mut on: impl FnMut(Received)) {
        for &b in bytes {
            if self.buf.len() < MAX_LINE_BYTES {
                self.buf.push(b);
            } else if b != b'\n' {
                self.overlong = true;
            }
            if b == b'\n' {
                let line = std::mem::take(&mut self.buf);
                if line == b"\r\n" {
                    // the empty line the board sends before its boot line (protocol docs)
                    continue;
                }
                if std::mem::take(&mut self.overlong) {
                    on(Received::Noise {
                        bytes: line,
                        error: LineError::Overlong,
                    });
                } else {
                    on(match BoardLine::parse(&line) {
                        Ok(l) => Received::Line(l),
                        Err(error) => Received::Noise { bytes: line, error },
                    });
                }
            }
        }
    }

    /// Bytes held of an unfinished line.
    pub fn pending(&self) -> usize {
        self.buf.len()
    }
}

/// What the board's byte reader yields.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Incoming {
    /// A byte outside a frame (a D.9 key, `?`, or one to ignore).
    Single(u8),
    /// `!`: emergency stop, anywhere (a partial frame is discarded).
    EmergencyStop,
    /// A complete, exact frame.
    Frame(Frame),
    /// A refused frame (to be answered `A <ID> <ERROR>`).
    Refused(FrameError),
}

/// The board's push parser of host bytes: frames from `#` to `\n`, single bytes outside
/// them, `!` everywhere. A frame over [`MAX_FRAME_BYTES`] is refused (`syntax`) and its
/// remaining bytes up to `\n` are skipped, so that no digit of it is taken for the key
/// `7`. The 100 ms timeout of an unfinished frame is the caller's ([`FrameReader::expire`]).
#[derive(Debug, Clone, Default)]
pub struct FrameReader {
    buf: Vec<u8>,
    state: ReaderState,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
enum ReaderState {
    #[default]
    Outside,
    InFrame,
    Skipping,
}

impl FrameReader {
    /// A reader outside any frame.
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether a frame is partly received.
    pub fn in_frame(&self) -> bool {
        self.state == ReaderState::InFrame
    }

    /// Discards an unfinished frame (its 100 ms ran out): `Refused` with syntax, if one
    /// was open. Its remaining bytes up to `\n` are skipped.
    pub fn expire(&mut self) -> Option<Incoming> {
        if self.state != ReaderState::InFrame {
            return None;
        }
        self.buf.clear();
        self.state = ReaderState::Skipping;
        Some(Incoming::Refused(FrameError {
            id: None,
            refusal: Refusal::Syntax,
        }))
    }

    /// Takes one byte.
    pub fn push(&mut self, b: u8) -> Option<Incoming> {
        if b == b'!' {
            self.buf.clear();
            self.state = ReaderState::Outside;
            return Some(Incoming::EmergencyStop);
        }
        match self.state {
            ReaderState::Outside => {
                if b == b'#' {
                    self.state = ReaderState::InFrame;
                    self.buf.clear();
                    self.buf.push(b);
                    None
                } else {
                    Some(Incoming::Single(b))
                }
            }
            ReaderState::Skipping => {
                if b == b'\n' {
                    self.state = ReaderState::Outside;
                } else if b == b'#' {
                    self.state = ReaderState::InFrame;
                    self.buf.clear();
                    self.buf.push(b);
                }
                None
            }
            ReaderState::InFrame => {
                self.buf.push(b);
                if b == b'\n' {
                    self.state = ReaderState::Outside;
                    let mut body = &self.buf[1..self.buf.len() - 1];
                    if let Some(s) = body.strip_suffix(b"\r") {
                        body = s;
                    }
                    let r = Frame::parse(body);
                    self.buf.clear();
                    return Some(match r {
                        Ok(f) => Incoming::Frame(f),
                        Err(e) => Incoming::Refused(e),
                    });
                }
                if self.buf.len() >= MAX_FRAME_BYTES {
                    self.buf.clear();
                    self.state = ReaderState::Skipping;
                    return Some(Incoming::Refused(FrameError {
                        id: None,
                        refusal: Refusal::Syntax,
                    }));
                }
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn line(s: &str) -> Result<BoardLine, LineError> {
        BoardLine::parse(format!("{s}\r\n").as_bytes())
    }

    fn with_crc(content: &str) -> String {
        format!("{content}*{:04X}", crc16(content.as_bytes()))
    }

    #[test]
    fn crc_check_value() {
        assert_eq!(crc16(b"123456789"), 0x29B1);
        assert_eq!(crc16(b""), 0xFFFF);
    }

    #[test]
    fn the_specs_example_lines_parse() {
        assert_eq!(
            line("B 0 cable-fw 1.0 power*2E82"),
            Ok(BoardLine {
                seq: 0,
                message: Message::Boot {
                    version: (1, 0),
                    cause: ResetCause::Power
                }
            })
        );
        assert_eq!(
            line("S 17 123456 120 -35 0 m..*0246"),
            Ok(BoardLine {
                seq: 17,
                message: Message::Status {
                    t_ms: 123_456,
                    positions: [120, -35, 0],
                    states: [TendonState::Moving, TendonState::Idle, TendonState::Idle]
                }
            })
        );
        assert_eq!(
            line("D 18 1 ok 120 7*EA86"),
            Ok(BoardLine {
                seq: 18,
                message: Message::Done {
                    tendon: Tendon::T1,
                    result: MoveResult::Ok,
                    position: 120,
                    id: Some(7)
                }
            })
        );
        assert_eq!(
            line("A 19 7 ok*640D"),
            Ok(BoardLine {
                seq: 19,
                message: Message::Answer {
                    id: Some(7),
                    result: Ok(())
                }
            })
        );
    }

    #[test]
    fn the_specs_example_frames_encode_and_parse() {
        let g = Frame {
            id: 7,
            request: Request::Goto([120, -35, 0]),
        };
        assert_eq!(g.to_bytes(), b"#7 G 120 -35 0*D9D8\n");
        let r = Frame {
            id: 3,
            request: Request::MoveBy {
                tendon: Tendon::T2,
                delta: -40,
            },
        };
        assert_eq!(r.to_bytes(), b"#3 R 2 -40*4196\n");
        assert_eq!(Frame::parse(b"7 G 120 -35 0*D9D8"), Ok(g));
        assert_eq!(Frame::parse(b"3 R 2 -40*4196"), Ok(r));
    }

    #[test]
    fn every_message_round_trips() {
        let t = [TendonState::Stalled, TendonState::Limit, TendonState::Watchdog];
        let messages = [
            Message::Boot {
                version: (1, 0),
                cause: ResetCause::External,
            },
            Message::Info {
                version: (1, 0),
                cause: ResetCause::Brownout,
                uptime_ms: u32::MAX,
            },
            Message::Status {
                t_ms: 0,
                positions: [i32::MIN, i32::MAX, 0],
                states: t,
            },
            Message::Status {
                t_ms: 5,
                positions: [-1, 1, 0],
                states: [TendonState::EmergencyStop; 3],
            },
            Message::Done {
                tendon: Tendon::T3,
                result: MoveResult::Timeout,
                position: -77,
                id: None,
            },
            Message::Answer {
                id: None,
                result: Err(Refusal::Syntax),
            },
            Message::Answer {
                id: Some(255),
                result: Err(Refusal::Busy),
            },
        ];
        for (i, message) in messages.into_iter().enumerate() {
            let l = BoardLine {
                seq: (i * 40) as u8,
                message,
            };
            let mut v = Vec::new();
            l.encode(&mut v);
            assert!(v.len() <= MAX_LINE_BYTES, "{}", String::from_utf8_lossy(&v));
            assert_eq!(BoardLine::parse(&v), Ok(l));
        }
        let requests = [
            Request::Goto([i32::MIN, 0, i32::MAX]),
            Request::MoveTo {
                tendon: Tendon::T3,
                position: -5,
            },
            Request::Speed(100),
            Request::Limits {
                tendon: Tendon::T1,
                min: -2_000_000_000,
                max: 2_000_000_000,
            },
            Request::Jog(1000),
            Request::Watchdog(0),
            Request::Watchdog(60_000),
            Request::StallTime(50),
            Request::Ping,
            Request::Zero,
            Request::Clear,
        ];
        for request in requests {
            let f = Frame { id: 200, request };
            let v = f.to_bytes();
            assert!(v.len() <= MAX_FRAME_BYTES, "{}", String::from_utf8_lossy(&v));
            assert_eq!(Frame::parse(&v[1..v.len() - 1]), Ok(f));
        }
    }

    #[test]
    fn malformed_lines_are_refused() {
        let field = Err(LineError::Field);
        for bad in [
            "S 17 123456 120 -35 m..",       // a position missing
            "S 17 123456 120 -35 0 0 m..",   // one too many
            "S 17 123456 +120 -35 0 m..",    // plus sign
            "S 17 123456 0120 -35 0 m..",    // leading zero
            "S 17 123456 -0 -35 0 m..",      // negative zero
            "S 17 123456 120  -35 0 m..",    // double space
            "S 17 123456 120 -35 0 m.",      // two states
            "S 17 123456 120 -35 0 mx.",     // unknown state
            "S 256 123456 120 -35 0 m..",    // seq out of range
            "S 17 4294967296 120 -35 0 m..", // t_ms beyond u32
            "S 17 1 2147483648 -35 0 m..",   // position beyond i32
            "s 17 1 2 3 4 m..",              // lower-case type
            "X 17",                          // unknown type
            "B 0 cable-fw 1.0 reboot",       // unknown cause
            "B 0 cable-fw 1 power",          // version without minor
            "B 0 cable-fw 1.0 power 5",      // B with an uptime
            "B 0 d9 1.0 power",              // another firmware
            "I 0 cable-fw 1.0 power",        // I without uptime
            "D 1 4 ok 0 7",                  // tendon 4
            "D 1 0 ok 0 7",                  // tendon 0
            "D 1 1 fine 0 7",                // unknown result
            "D 1 1 ok 0 256",                // id out of range
            "A 1 7 nope",                    // unknown error
            "A 1 7",                         // no result
            " A 1 7 ok",                     // leading space
        ] {
            assert_eq!(line(&with_crc(bad)), field, "{bad}");
        }
        assert_eq!(
            line(&with_crc("S 17 123456 120 -35 0 m.. ")),
            field,
            "trailing space"
        );
        // Framing: CRC missing, lower-case hex, LF only, CR only, no terminator.
        assert_eq!(line("A 19 7 ok"), Err(LineError::Framing));
        assert_eq!(line("A 19 7 ok*640d"), Err(LineError::Framing));
        assert_eq!(BoardLine::parse(b"A 19 7 ok*640D\n"), Err(LineError::Framing));
        assert_eq!(BoardLine::parse(b"A 19 7 ok*640D\r"), Err(LineError::Framing));
        assert_eq!(BoardLine::parse(b"A 19 7 ok*640D"), Err(LineError::Framing));
        assert_eq!(line("A 19 7 ok*640E"), Err(LineError::Checksum));
        // D.9's count line is not a cable-fw line.
        assert_eq!(BoardLine::parse(b"1 2 3 \r\n"), Err(LineError::Framing));
        // Overlong, even with a valid CRC.
        let long = with_crc(&format!("A 1 7 ok{}", " ".repeat(60)));
        assert_eq!(line(&long), Err(LineError::Overlong));
    }

    #[test]
    fn malformed_frames_are_refused_with_their_id_when_readable() {
        let e = |id, refusal| Err(FrameError { id, refusal });
        let f = |s: &str| Frame::parse(with_crc(s).as_bytes());
        assert_eq!(f("7 Q"), e(Some(7), Refusal::Syntax));
        assert_eq!(f("7 G 1 2"), e(Some(7), Refusal::Syntax));
        assert_eq!(f("7 G 1 2 3 4"), e(Some(7), Refusal::Syntax));
        assert_eq!(f("7 G 1 2 +3"), e(Some(7), Refusal::Syntax));
        assert_eq!(f("7 G 1 2 03"), e(Some(7), Refusal::Syntax));
        assert_eq!(f("7 G 1 2 2147483648"), e(Some(7), Refusal::Range));
        assert_eq!(f("7 M 4 10"), e(Some(7), Refusal::Range));
        assert_eq!(f("7 V 0"), e(Some(7), Refusal::Range));
        assert_eq!(f("7 V 101"), e(Some(7), Refusal::Range));
        assert_eq!(f("7 J 0"), e(Some(7), Refusal::Range));
        assert_eq!(f("7 J 1001"), e(Some(7), Refusal::Range));
        assert_eq!(f("7 W 99"), e(Some(7), Refusal::Range));
        assert_eq!(f("7 W 60001"), e(Some(7), Refusal::Range));
        assert_eq!(f("7 T 49"), e(Some(7), Refusal::Range));
        assert_eq!(f("7 L 1 5 4"), e(Some(7), Refusal::Range));
        assert_eq!(f("7 P 1"), e(Some(7), Refusal::Syntax));
        assert_eq!(f("256 P"), e(None, Refusal::Syntax));
        assert_eq!(f("x P"), e(None, Refusal::Syntax));
        assert_eq!(Frame::parse(b"7 P*0000"), e(None, Refusal::Checksum));
        assert_eq!(Frame::parse(b"7 P"), e(None, Refusal::Syntax));
    }

    #[test]
    fn the_frame_reader_separates_frames_keys_and_the_emergency_stop() {
        let mut r = FrameReader::new();
        let mut got = Vec::new();
        let mut stream = b"z?".to_vec();
        stream.extend(
            Frame {
                id: 9,
                request: Request::Ping,
            }
            .to_bytes(),
        );
        stream.extend_from_slice(b"#1 G 7 7!7");
        for b in stream {
            got.extend(r.push(b));
        }
        assert_eq!(
            got,
            vec![
                Incoming::Single(b'z'),
                Incoming::Single(b'?'),
                Incoming::Frame(Frame {
                    id: 9,
                    request: Request::Ping
                }),
                Incoming::EmergencyStop,
                Incoming::Single(b'7'),
            ]
        );
        // An overlong frame is refused once and its 7s are not keys.
        let mut got = Vec::new();
        for &b in b"#1 G 7777777777777777777777777777777777777777777777777777\nz" {
            got.extend(r.push(b));
        }
        assert_eq!(
            got,
            vec![
                Incoming::Refused(FrameError {
                    id: None,
                    refusal: Refusal::Syntax
                }),
                Incoming::Single(b'z')
            ]
        );
        // A CR before the LF is ignored.
        let mut got = Vec::new();
        for &b in format!("#{}\r\n", with_crc("4 Z")).as_bytes() {
            got.extend(r.push(b));
        }
        assert_eq!(
            got,
            vec![Incoming::Frame(Frame {
                id: 4,
                request: Request::Zero
            })]
        );
        // An expired frame is refused; its rest is skipped.
        assert_eq!(r.push(b'#'), None);
        assert!(r.expire().is_some());
        assert_eq!(r.push(b'7'), None);
        assert_eq!(r.push(b'\n'), None);
        assert_eq!(r.push(b'7'), Some(Incoming::Single(b'7')));
    }

    #[test]
    fn the_line_reader_takes_lines_split_anywhere_and_counts_noise() {
        let mut stream = Vec::new();
        for (seq, m) in [
            (
                0,
                Message::Boot {
                    version: VERSION,
                    cause: ResetCause::External,
                },
            ),
            (
                1,
                Message::Status {
                    t_ms: 100,
                    positions: [1, -2, 3],
                    states: [TendonState::Idle; 3],
                },
            ),
        ] {
            BoardLine { seq, message: m }.encode(&mut stream);
        }
        stream.extend_from_slice(b"1 2 3 \r\n");
        stream.extend(std::iter::repeat_n(b'x', 200));
        stream.push(b'\n');
        let whole = {
            let mut v = Vec::new();
            LineReader::new().feed(&stream, |r| v.push(r));
            v
        };
        assert_eq!(whole.len(), 4);
        assert!(matches!(whole[0], Received::Line(_)));
        assert!(matches!(whole[1], Received::Line(_)));
        assert!(matches!(
            whole[2],
            Received::Noise {
                error: LineError::Framing,
                ..
            }
        ));
        assert!(matches!(
            whole[3],
            Received::Noise {
                error: LineError::Overlong,
                ..
            }
        ));
        for cut in 0..=stream.len() {
            let mut r = LineReader::new();
            let mut v = Vec::new();
            r.feed(&stream[..cut], |x| v.push(x));
            r.feed(&stream[cut..], |x| v.push(x));
            assert_eq!(v, whole, "cut at {cut}");
        }
    }

    #[test]
    fn the_empty_line_before_a_boot_line_ends_a_line_a_reset_cut_short() {
        // a status line cut by a reset after 9 bytes, then what the board sends on boot
        let mut status = Vec::new();
        BoardLine {
            seq: 41,
            message: Message::Status {
                t_ms: 4100,
                positions: [65, 65, 65],
                states: [TendonState::Moving; 3],
            },
        }
        .encode(&mut status);
        let mut stream = status[..9].to_vec();
        stream.extend_from_slice(b"\r\n");
        let boot = b"B 0 cable-fw 1.0 power*2E82\r\n";
        stream.extend_from_slice(boot);
        let mut v = Vec::new();
        LineReader::new().feed(&stream, |r| v.push(r));
        assert_eq!(v.len(), 2, "{v:?}");
        assert!(matches!(v[0], Received::Noise { .. }), "{v:?}");
        assert_eq!(v[1], Received::Line(BoardLine::parse(boot).unwrap()));
        // at a line start the empty line is skipped, not noise
        let mut v = Vec::new();
        LineReader::new().feed(b"\r\nB 0 cable-fw 1.0 power*2E82\r\n", |r| v.push(r));
        assert_eq!(v.len(), 1, "{v:?}");
        assert!(matches!(v[0], Received::Line(_)), "{v:?}");
        // without it the boot line is lost in the cut line
        let mut v = Vec::new();
        let mut cut = status[..9].to_vec();
        cut.extend_from_slice(boot);
        LineReader::new().feed(&cut, |r| v.push(r));
        assert!(matches!(v[..], [Received::Noise { .. }]), "{v:?}");
    }

    fn valid_lines() -> Vec<Vec<u8>> {
        let mut out = Vec::new();
        for m in [
            "B 0 cable-fw 1.0 power*2E82",
            "S 17 123456 120 -35 0 m..*0246",
            "D 18 1 ok 120 7*EA86",
            "A 19 7 ok*640D",
        ] {
            out.push(format!("{m}\r\n").into_bytes());
        }
        out
    }

    proptest! {
        /// CRC-16 detects every single-bit error and every burst up to 16 bits, so any
        /// one flipped bit or substituted byte of a valid line is refused (or, for a
        /// change inside the CRC digits or terminator, fails the framing).
        #[test]
        fn any_single_bit_flip_is_rejected(which in 0usize..4, pos in 0usize..64, bit in 0u8..8) {
            let mut l = valid_lines()[which].clone();
            let pos = pos % l.len();
            l[pos] ^= 1 << bit;
            prop_assert!(BoardLine::parse(&l).is_err(), "{}", String::from_utf8_lossy(&l));
        }

        #[test]
        fn any_byte_substitution_is_rejected(which in 0usize..4, pos in 0usize..64, byte in any::<u8>()) {
            let mut l = valid_lines()[which].clone();
            let pos = pos % l.len();
            prop_assume!(l[pos] != byte);
            l[pos] = byte;
            prop_assert!(BoardLine::parse(&l).is_err(), "{}", String::from_utf8_lossy(&l));
        }

        #[test]
        fn random_status_lines_round_trip(seq in any::<u8>(), t in any::<u32>(), p in any::<[i32; 3]>()) {
            let l = BoardLine { seq, message: Message::Status { t_ms: t, positions: p, states: [TendonState::Moving; 3] } };
            let mut v = Vec::new();
            l.encode(&mut v);
            prop_assert!(v.len() <= MAX_LINE_BYTES);
            prop_assert_eq!(BoardLine::parse(&v), Ok(l));
        }
    }
}
