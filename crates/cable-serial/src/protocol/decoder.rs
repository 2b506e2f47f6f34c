//! The push parser of the board's stream of count lines.

use std::fmt;

use super::line::{parse_line, Sample};
use super::{DEFAULT_MAX_STEP, MAX_LINE_LEN};

/// The bytes of an offending line: the first [`MAX_LINE_LEN`] of them, and how many
/// there were. Fixed size, so faults never allocate.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct LineBytes {
    buf: [u8; MAX_LINE_LEN],
    len: u8,
    total: usize,
}

impl LineBytes {
    fn new(bytes: &[u8], total: usize) -> Self {
        let n = bytes.len().min(MAX_LINE_LEN);
        let mut buf = [0; MAX_LINE_LEN];
        buf[..n].copy_from_slice(&bytes[..n]);
        Self {
            buf,
            len: n as u8,
            total: total.max(n),
        }
    }

    /// The kept bytes (line terminators excluded).
    pub fn as_bytes(&self) -> &[u8] {
        &self.buf[..self.len as usize]
    }

    /// How many bytes the line had (at least `as_bytes().len()`).
    pub fn total_len(&self) -> usize {
        self.total
    }

    /// Whether bytes beyond the kept ones were dropped.
    pub fn is_truncated(&self) -> bool {
        self.total > self.len as usize
    }
}

impl fmt::Debug for LineBytes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "LineBytes({self})")
    }
}

impl fmt::Display for LineBytes {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "\"{}\"", self.as_bytes().escape_ascii())?;
        if self.is_truncated() {
            write!(f, "... ({} bytes)", self.total)?;
        }
        Ok(())
    }
}

/// What is wrong with a line.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum FaultKind {
    /// Bytes before the first line end after the decoder started: possibly the tail of a
    /// line whose head was sent before the port was opened, so not trusted.
    PartialLine,
    /// Not three space-terminated signed decimal numbers; `position` is the 0-based
    /// offset of the first unexpected byte.
    Garbage {
        /// Offset of the first unexpected byte in the line.
        position: usize,
    },
    /// Longer than [`MAX_LINE_LEN`] bytes: reported at once, then skipped to its end.
    Overlong,
    /// A well-formed number outside the 16-bit range the firmware can print.
    OutOfRange {
        /// 0-based field (tendon) index.
        field: u8,
    },
    /// A counter jumped by more than the configured step and came back on the next
    /// line: a torn read of the 16-bit counter. The line is dropped.
    TornValue {
        /// 0-based channel that jumped (the first one, when several did).
        channel: u8,
        /// The channel's value on the last accepted line.
        previous: i16,
        /// The torn value.
        value: i16,
        /// The value on the next line, back near `previous`.
        next: i16,
    },
}

/// A line the decoder could not take as a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Fault {
    /// What is wrong.
    pub kind: FaultKind,
    /// The offending bytes (terminators excluded).
    pub bytes: LineBytes,
}

impl fmt::Display for Fault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.kind {
            FaultKind::PartialLine => write!(f, "skipped partial first line {}", self.bytes),
            FaultKind::Garbage { position } => write!(f, "garbage at byte {position} of line {}", self.bytes),
            FaultKind::Overlong => {
                write!(f, "line longer than {MAX_LINE_LEN} bytes skipped: {}", self.bytes)
            }
            FaultKind::OutOfRange { field } => {
                write!(
                    f,
                    "count {} out of the 16-bit range in line {}",
                    field + 1,
                    self.bytes
                )
            }
            FaultKind::TornValue {
                channel,
                previous,
                value,
                next,
            } => write!(
                f,
                "torn read of counter {}: {previous} -> {value} -> {next}, line {} dropped",
                channel + 1,
                self.bytes
            ),
        }
    }
}

/// What the decoder yields.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Event {
    /// A valid count line.
    Sample(Sample),
    /// A line that was not taken.
    Fault(Fault),
}

/// Settings of a [`Decoder`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecoderConfig {
    /// A counter change between consecutive lines larger than this (in either direction,
    /// modulo 2^16) holds the line back as a possible torn read; 0 disables the check.
    pub max_step: u16,
    /// Treat the bytes before the first line end as a partial line (true for a port just
    /// opened). Set false when the stream is known to start at a line boundary.
    pub skip_first_line: bool,
}

impl Default for DecoderConfig {
    fn default() -> Self {
        Self {
            max_step: DEFAULT_MAX_STEP,
            skip_first_line: true,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    /// Before the first line end.
    Skipping,
    /// Inside a line (possibly empty).
    Line,
    /// Inside an overlong line, already reported.
    Discarding,
}

#[derive(Debug, Clone, Copy)]
struct Held {
    counts: [i16; 3],
    suspect: [bool; 3],
    bytes: LineBytes,
}

/// The push parser of count lines. See the [module documentation](self).
#[derive(Debug, Clone)]
pub struct Decoder {
    config: DecoderConfig,
    state: State,
    buf: [u8; MAX_LINE_LEN],
    len: usize,
    total: usize,
    last: Option<[i16; 3]>,
    held: Option<Held>,
}

impl Default for Decoder {
    fn default() -> Self {
        Self::new(DecoderConfig::default())
    }
}

impl Decoder {
    /// A decoder with the given settings.
    pub fn new(config: DecoderConfig) -> Self {
        let state = if config.skip_first_line {
            State::Skipping
        } else {
            State::Line
        };
        Self {
            config,
            state,
            buf: [0; MAX_LINE_LEN],
            len: 0,
            total: 0,
            last: None,
            held: None,
        }
    }

    /// The settings.
    pub fn config(&self) -> DecoderConfig {
        self.config
    }

    /// Back to the state of a new decoder (for a port that was reopened). A line held as
    /// a possible torn read is dropped: call [`Decoder::flush`] first to keep it.
    pub fn reset(&mut self) {
        *self = Self::new(self.config);
    }

    /// The last sample released (the reference for the torn-read check).
    pub fn last_sample(&self) -> Option<Sample> {
        self.last.map(|counts| Sample { counts })
    }

    /// Whether a line is held back as a possible torn read.
    pub fn is_holding(&self) -> bool {
        self.held.is_some()
    }

    /// Feeds bytes as they arrived; `on_event` is called for every event, in order.
    pub fn feed(&mut self, bytes: &[u8], mut on_event: impl FnMut(Event)) {
        for &b in bytes {
            if b == b'\r' || b == b'\n' {
                self.end_line(&mut on_event);
                continue;
            }
            match self.state {
                State::Skipping => {
                    if self.len < MAX_LINE_LEN {
                        self.buf[self.len] = b;
                        self.len += 1;
                    }
                    self.total += 1;
                }
                State::Line => {
                    if self.len < MAX_LINE_LEN {
                        self.buf[self.len] = b;
                        self.len += 1;
                        self.total += 1;
                    } else {
                        self.total += 1;
                        let bytes = LineBytes::new(&self.buf[..self.len], self.total);
                        on_event(Event::Fault(Fault {
                            kind: FaultKind::Overlong,
                            bytes,
                        }));
                        self.state = State::Discarding;
                    }
                }
                State::Discarding => self.total = self.total.saturating_add(1),
            }
        }
    }

    /// [`Decoder::feed`], collecting the events.
    pub fn feed_collect(&mut self, bytes: &[u8]) -> Vec<Event> {
        let mut v = Vec::new();
        self.feed(bytes, |e| v.push(e));
        v
    }

    /// Releases a line held as a possible torn read, as a sample: call it when the stream
    /// ends (the device vanished), so that no received line is lost. An unterminated
    /// partial line is not a line and is dropped.
    pub fn flush(&mut self, mut on_event: impl FnMut(Event)) {
        if let Some(h) = self.held.take() {
            self.last = Some(h.counts);
            on_event(Event::Sample(Sample { counts: h.counts }));
        }
    }

    fn end_line(&mut self, on_event: &mut impl FnMut(Event)) {
        let (state, len, total) = (self.state, self.len, self.total);
        self.state = State::Line;
        self.len = 0;
        self.total = 0;
        match state {
            State::Skipping => {
                if total > 0 {
                    let bytes = LineBytes::new(&self.buf[..len], total);
                    on_event(Event::Fault(Fault {
                        kind: FaultKind::PartialLine,
                        bytes,
                    }));
                }
            }
            State::Discarding => {}
            State::Line if len == 0 => {}
            State::Line => {
                let bytes = LineBytes::new(&self.buf[..len], total);
                match parse_line(&self.buf[..len]) {
                    Ok(counts) => self.accept(counts, bytes, on_event),
                    Err(kind) => on_event(Event::Fault(Fault { kind, bytes })),
                }
            }
        }
    }

    fn near(&self, a: i16, b: i16) -> bool {
        b.wrapping_sub(a).unsigned_abs() <= self.config.max_step
    }

    fn accept(&mut self, counts: [i16; 3], bytes: LineBytes, on_event: &mut impl FnMut(Event)) {
        if self.config.max_step == 0 {
            self.last = Some(counts);
            on_event(Event::Sample(Sample { counts }));
            return;
        }
        if let (Some(h), Some(base)) = (self.held.take(), self.last) {
            let back = (0..3).all(|c| !h.suspect[c] || self.near(base[c], counts[c]));
            if back {
                let channel = (0..3).find(|&c| h.suspect[c]).unwrap_or(0);
                on_event(Event::Fault(Fault {
                    kind: FaultKind::TornValue {
                        channel: channel as u8,
                        previous: base[channel],
                        value: h.counts[channel],
                        next: counts[channel],
                    },
                    bytes: h.bytes,
                }));
            } else {
                self.last = Some(h.counts);
                on_event(Event::Sample(Sample { counts: h.counts }));
            }
        }
        match self.last {
            Some(base) => {
                let suspect = [0, 1, 2].map(|c| !self.near(base[c], counts[c]));
                if suspect.iter().any(|&s| s) {
                    self.held = Some(Held {
                        counts,
                        suspect,
                        bytes,
                    });
                } else {
                    self.last = Some(counts);
                    on_event(Event::Sample(Sample { counts }));
                }
            }
            None => {
                self.last = Some(counts);
                on_event(Event::Sample(Sample { counts }));
            }
        }
    }
}

#[cfg(test)]
mod tests {

    use super::*;

    fn samples(events: &[Event]) -> Vec<[i16; 3]> {
        events
            .iter()
            .filter_map(|e| match e {
                Event::Sample(s) => Some(s.counts),
                Event::Fault(_) => None,
            })
            .collect()
    }

    fn faults(events: &[Event]) -> Vec<FaultKind> {
        events
            .iter()
            .filter_map(|e| match e {
                Event::Fault(f) => Some(f.kind),
                Event::Sample(_) => None,
            })
            .collect()
    }

    fn at_line_start() -> Decoder {
        Decoder::new(DecoderConfig {
            skip_first_line: false,
            ..DecoderConfig::default()
        })
    }

    #[test]
    fn skips_the_partial_first_line() {
        let mut d = Decoder::default();
        let ev = d.feed_collect(b"4 56 \r\n1 2 3 \r\n");
        assert_eq!(samples(&ev), vec![[1, 2, 3]]);
        match ev[0] {
            Event::Fault(f) => {
                assert_eq!(f.kind, FaultKind::PartialLine);
                assert_eq!(f.bytes.as_bytes(), b"4 56 ");
            }
            Event::Sample(_) => panic!("expected the partial line first"),
        }
        // A stream that starts at a line end skips nothing.
        let mut d = Decoder::default();
        assert_eq!(
            d.feed_collect(b"\n1 2 3 \r\n"),
            vec![Event::Sample(Sample { counts: [1, 2, 3] })]
        );
    }

    #[test]
    fn tolerates_crlf_lf_cr_and_empty_lines() {
        let mut d = at_line_start();
        let ev = d.feed_collect(b"1 2 3 \r\n4 5 6 \n7 8 9 \r\r\n\n10 11 12 \r");
        assert_eq!(samples(&ev), vec![[1, 2, 3], [4, 5, 6], [7, 8, 9], [10, 11, 12]]);
        assert!(faults(&ev).is_empty());
    }

    #[test]
    fn every_split_point_gives_the_same_events() {
        let mut stream = Vec::new();
        stream.extend_from_slice(b"9 9 ");
        for counts in [[0, 0, 0], [1, -2, 300], [-32768, 32767, 5]] {
            Sample { counts }.encode(&mut stream);
        }
        stream.extend_from_slice(b"1 2 x \r\n");
        stream.extend_from_slice(&[b'7'; 40]);
        stream.extend_from_slice(b"\r\n40000 1 1 \n-32768 32767 6 \r\n");
        let whole = Decoder::default().feed_collect(&stream);
        // "9 9 " joins the first line into the skipped partial line.
        assert_eq!(whole.len(), 7, "{whole:?}");
        for cut in 0..=stream.len() {
            let mut d = Decoder::default();
            let mut ev = d.feed_collect(&stream[..cut]);
            ev.extend(d.feed_collect(&stream[cut..]));
            assert_eq!(ev, whole, "cut at {cut}");
        }
        // And byte by byte, and in every pair of cuts.
        let mut d = Decoder::default();
        let ev: Vec<Event> = stream
            .iter()
            .flat_map(|b| d.feed_collect(std::slice::from_ref(b)))
            .collect();
        assert_eq!(ev, whole);
        for a in 0..=stream.len() {
            for b in a..=stream.len() {
                let mut d = Decoder::default();
                let mut ev = d.feed_collect(&stream[..a]);
                ev.extend(d.feed_collect(&stream[a..b]));
                ev.extend(d.feed_collect(&stream[b..]));
                assert_eq!(ev, whole, "cuts at {a}, {b}");
            }
        }
    }

    #[test]
    fn overlong_lines_are_reported_once_and_skipped() {
        let mut d = at_line_start();
        let mut s = vec![b'1'; 1000];
        s.extend_from_slice(b"\r\n1 2 3 \r\n");
        let ev = d.feed_collect(&s);
        assert_eq!(faults(&ev), vec![FaultKind::Overlong]);
        assert_eq!(samples(&ev), vec![[1, 2, 3]]);
        if let Event::Fault(f) = ev[0] {
            assert_eq!(f.bytes.as_bytes().len(), MAX_LINE_LEN);
            assert!(f.bytes.is_truncated());
        }
        // A line of exactly MAX_LINE_LEN bytes is parsed (as garbage), not overlong.
        let mut d = at_line_start();
        let mut s = vec![b'1'; MAX_LINE_LEN];
        s.push(b'\n');
        assert_eq!(
            faults(&d.feed_collect(&s)),
            vec![FaultKind::Garbage {
                position: MAX_LINE_LEN
            }]
        );
    }

    #[test]
    fn garbage_resyncs_at_the_next_line_end() {
        let mut d = at_line_start();
        let ev = d.feed_collect(b"1 2 3 \r\n\x00\xff\xfe 2 \r\n4 5 6 \r\n");
        assert_eq!(samples(&ev), vec![[1, 2, 3], [4, 5, 6]]);
        assert_eq!(faults(&ev), vec![FaultKind::Garbage { position: 0 }]);
    }

    #[test]
    fn torn_read_is_dropped() {
        let mut d = at_line_start();
        // 255 -> 256 read low byte first: 0x01FF = 511.
        let ev = d.feed_collect(b"250 0 0 \r\n511 0 0 \r\n257 0 0 \r\n");
        assert_eq!(samples(&ev), vec![[250, 0, 0], [257, 0, 0]]);
        assert_eq!(
            faults(&ev),
            vec![FaultKind::TornValue {
                channel: 0,
                previous: 250,
                value: 511,
                next: 257
            }]
        );
    }

    #[test]
    fn torn_read_across_the_wrap_is_dropped() {
        let mut d = at_line_start();
        // 32767 -> -32768 (0x7FFF -> 0x8000), torn: 0x80FF = -32513.
        let ev = d.feed_collect(b"32766 0 0 \r\n-32513 0 0 \r\n-32767 0 0 \r\n");
        assert_eq!(samples(&ev), vec![[32766, 0, 0], [-32767, 0, 0]]);
        assert_eq!(faults(&ev).len(), 1);
    }

    #[test]
    fn a_real_jump_is_released_one_line_late() {
        let mut d = at_line_start();
        let ev = d.feed_collect(b"500 300 2 \r\n");
        assert_eq!(samples(&ev), vec![[500, 300, 2]]);
        // The reset to zero: held, then confirmed by the next line.
        assert!(d.feed_collect(b"0 0 0 \r\n").is_empty());
        assert!(d.is_holding());
        assert_eq!(
            samples(&d.feed_collect(b"0 0 1 \r\n")),
            vec![[0, 0, 0], [0, 0, 1]]
        );
        // Flush releases a held line when the stream ends.
        assert!(d.feed_collect(b"900 0 1 \r\n").is_empty());
        let mut out = Vec::new();
        d.flush(|e| out.push(e));
        assert_eq!(samples(&out), vec![[900, 0, 1]]);
    }

    #[test]
    fn wrap_is_a_small_step() {
        let mut d = at_line_start();
        let ev = d.feed_collect(b"32760 0 0 \r\n-32766 0 0 \r\n");
        assert_eq!(samples(&ev), vec![[32760, 0, 0], [-32766, 0, 0]]);
    }

    #[test]
    fn fault_display_names_the_bytes() {
        let mut d = at_line_start();
        let ev = d.feed_collect(b"1 2 q \r\n");
        let Event::Fault(f) = ev[0] else {
            panic!("expected a fault")
        };
        assert_eq!(f.to_string(), "garbage at byte 4 of line \"1 2 q \"");
    }
}
