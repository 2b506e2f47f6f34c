//! One board: its link, decoder, tracker and the command in flight; which firmware it
//! runs is detected from its first lines (D.9's bare count lines, or cable-fw's framed
//! ones, handled in [`cable_fw`]).

mod cable_fw;

pub(crate) use cable_fw::FwGotoState;

use crate::clock::Clock;
use crate::protocol::cable_fw::{LineReader, Received};
use crate::protocol::{Command, Decoder, DecoderConfig, Event, Firmware};
use crate::tracker::{ResetMode, Resumed, Start, TrackEvent, Tracker, TrackerConfig};
use crate::transport::{is_no_data, Link};

use super::{Error, FirmwareEvent, NotAtRest, Reading, Update};
use cable_fw::FwHost;

/// After this long (s) with no line either firmware would send, the host asks with `?`
/// (once): a cable-fw board that did not reset answers with an `I` line.
const ASK_AFTER_S: f64 = 1.0;

/// The first frame id of a connection: from the wall clock, so that two programs in a
/// row do not start with the same id (the board takes a repeated id for a
/// retransmission).
fn seed_of(t: f64) -> u64 {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    u64::from(nanos) ^ u64::from(std::process::id()) ^ t.to_bits()
}

/// Bytes kept while the firmware is unknown, to replay into the D.9 decoder.
const DETECT_BUFFER: usize = 4096;

/// Which firmware the board runs, as far as the host knows.
#[derive(Debug)]
enum Wire {
    /// Not known yet: the bytes go to a D.9 probe and to a cable-fw line reader.
    Detecting {
        probe: Decoder,
        fw_lines: LineReader,
        held: Vec<u8>,
        asked: bool,
    },
    D9,
    CableFw {
        lines: LineReader,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum InFlight {
    Move {
        command: Command,
        channel: usize,
        sign: i64,
        t0: f64,
        start: i64,
    },
    Reset {
        command: Command,
    },
}

/// A move's silence: the gap between two lines (s) that shows the board was in its
/// `delay` (the move's 200 ms less the ~70 ms in which queued lines drain).
const MOVE_SILENCE_S: f64 = 0.08;

/// A line this long (s) after a move's 200 ms ends it even without a silence seen.
const LATE_END_S: f64 = 0.5;

/// Lines with no counter change after a tendon's last move before it may be reversed
/// (with [`Options::reversal_settle_s`](super::Options::reversal_settle_s)): a board that
/// runs slow is still coasting when the host's clock says it should not be. The lines are
/// the board's own clock: coasting lasts about 0.15 s, 18 of the shortest lines at 9600
/// baud (`0 0 0 \r\n`, 120 a second), and its last edge can come 11 lines after the
/// move's first line. With 10, a board running at a fifth of real time (an emulator on a
/// loaded machine) was reversed before that edge, which then arrived more than
/// `pre_move_s` of host time after the reversal was sent and counted the wrong way: 2
/// counts of drift.
const REVERSAL_SETTLE_LINES: u64 = 18;

#[derive(Debug, Clone, Copy, PartialEq)]
struct LastMove {
    sign: i64,
    ended: f64,
}

/// Traffic counters of one board.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BoardStats {
    /// Bytes received.
    pub bytes: u64,
    /// Samples delivered.
    pub samples: u64,
    /// Faulty lines (partial first line included).
    pub faults: u64,
    /// Pulses not attributed to any command, per tendon (D.9).
    pub unattributed: [u64; 3],
    /// Lines refused as line noise (cable-fw: a bad CRC or field; never used).
    pub noise_lines: u64,
    /// Board lines lost, from the gaps in their sequence numbers (cable-fw).
    pub sequence_gaps: u64,
    /// Resets of the board seen mid-session (cable-fw's boot line).
    pub board_resets: u64,
    /// Frames sent again for want of an answer (cable-fw).
    pub retransmits: u64,
}

/// One section's board: the link to it, its decoder and position tracker, and the
/// command in flight. Owned by a [`Robot`](super::Robot).
#[derive(Debug)]
pub struct Board<L: Link> {
    index: usize,
    port: String,
    link: L,
    decoder: Decoder,
    tracker: Tracker,
    counts: Option<[i16; 3]>,
    in_flight: Option<InFlight>,
    last_move: [Option<LastMove>; 3],
    zero_moves: [u32; 3],
    /// Position when the last move of each tendon was sent.
    last_start: [Option<i64>; 3],
    /// The largest change one move of each tendon made (coasting included).
    step_seen: [i64; 3],
    origin: f64,
    last_line_t: f64,
    bytes_since_line: u64,
    stats: BoardStats,
    resumed: Option<Resumed>,
    failure: Option<Error>,
    /// Whether this program sent the board a move.
    moved: bool,
    /// When a counter last changed (clock time).
    last_change_t: f64,
    /// Lines received since a counter last changed (or a move was sent).
    lines_since_change: u64,
    /// How much each counter has changed since opening (counts: the sum of the changes
    /// from line to line), to tell what moved during a wait for rest.
    counter_travel: [u64; 3],
    wire: Wire,
    fw: Option<Box<FwHost>>,
    start: Start,
    limits: [[f64; 2]; 3],
}

impl<L: Link> Board<L> {
    pub(crate) fn new(
        index: usize,
        port: String,
        link: L,
        config: TrackerConfig,
        start: Start,
        origin: f64,
        limits: [[f64; 2]; 3],
    ) -> Self {
        let mut tracker = Tracker::new(config, start);
        tracker.expect_open_reset(origin);
        Self {
            index,
            port,
            link,
            decoder: Decoder::new(DecoderConfig {
                max_step: config.max_step,
                skip_first_line: true,
            }),
            tracker,
            counts: None,
            in_flight: None,
            last_move: [None; 3],
            zero_moves: [0; 3],
            last_start: [None; 3],
            step_seen: [0; 3],
            origin,
            last_line_t: origin,
            bytes_since_line: 0,
            stats: BoardStats::default(),
            resumed: None,
            failure: None,
            moved: false,
            last_change_t: origin,
            lines_since_change: 0,
            counter_travel: [0; 3],
            wire: Wire::Detecting {
                probe: Decoder::new(DecoderConfig {
                    max_step: config.max_step,
                    skip_first_line: true,
                }),
                fw_lines: LineReader::new(),
                held: Vec::new(),
                asked: false,
            },
            fw: None,
            start,
            limits,
        }
    }

    /// Which firmware the board runs (None until its first lines showed it).
    pub fn firmware(&self) -> Option<Firmware> {
        match self.wire {
            Wire::Detecting { .. } => None,
            Wire::D9 => Some(Firmware::D9),
            Wire::CableFw { .. } => Some(Firmware::CableFw),
        }
    }

    /// cable-fw's version (major, minor), once its boot or information line came.
    pub fn firmware_version(&self) -> Option<(u8, u8)> {
        self.fw.as_ref().and_then(|f| f.version)
    }

    pub(crate) fn fw_start_goto(&mut self, target: [i64; 3]) -> Result<(), [i64; 3]> {
        self.moved = true;
        match self.fw.as_deref_mut() {
            Some(fw) => fw.start_goto(target),
            None => Err(target),
        }
    }

    pub(crate) fn fw_goto_state(&self) -> Option<FwGotoState> {
        self.fw.as_ref().map(|f| f.goto_state())
    }

    pub(crate) fn fw_end_goto(&mut self) {
        if let Some(fw) = self.fw.as_deref_mut() {
            fw.goto = None;
        }
    }

    /// Writes bytes; a failed write ends the board.
    fn write_bytes(&mut self, bytes: &[u8], now: f64, out: &mut Vec<Update>) {
        let written = self.link.write_all(bytes).and_then(|()| self.link.flush());
        if let Err(e) = written {
            let err = self.vanished(&e.to_string());
            self.fail(err, now, out);
        }
    }

    /// Feeds one chunk (ending at a line end, or the end of a read) while the firmware
    /// is unknown; switches once a line of either kind is valid.
    fn detect(&mut self, chunk: &[u8], t: f64, out: &mut Vec<Update>) {
        let Wire::Detecting {
            probe,
            fw_lines,
            held,
            ..
        } = &mut self.wire
        else {
            return;
        };
        if held.len() < DETECT_BUFFER {
            held.extend_from_slice(chunk);
        }
        let mut fw_line = None;
        let mut noise = Vec::new();
        fw_lines.feed(chunk, |r| match r {
            Received::Line(l) => {
                if fw_line.is_none() {
                    fw_line = Some(l);
                }
            }
            n @ Received::Noise { .. } => noise.push(n),
        });
        let mut d9 = false;
        probe.feed(chunk, |e| d9 |= matches!(e, Event::Sample(_)));
        if let Some(line) = fw_line {
            let lines = std::mem::take(fw_lines);
            self.wire = Wire::CableFw { lines };
            self.fw = Some(Box::new(FwHost::new(self.start, self.limits, t, seed_of(t))));
            out.push(Update::Firmware {
                t: t - self.origin,
                board: self.index,
                event: FirmwareEvent::Detected {
                    firmware: Firmware::CableFw,
                },
            });
            self.fw_take(Received::Line(line), t, out);
        } else if d9 {
            let Wire::Detecting { held, .. } = std::mem::replace(&mut self.wire, Wire::D9) else {
                return;
            };
            out.push(Update::Firmware {
                t: t - self.origin,
                board: self.index,
                event: FirmwareEvent::Detected {
                    firmware: Firmware::D9,
                },
            });
            self.feed_d9(&held, t, out);
        }
    }

    fn feed_d9(&mut self, bytes: &[u8], t: f64, out: &mut Vec<Update>) {
        // Decode line by line, so that the bytes after the last valid line (line ends
        // aside) can be counted for the silence message.
        let mut events = Vec::new();
        for chunk in bytes.split_inclusive(|&b| b == b'\r' || b == b'\n') {
            self.bytes_since_line += chunk.iter().filter(|&&b| b != b'\r' && b != b'\n').count() as u64;
            self.decoder.feed(chunk, |e| events.push(e));
            for e in events.drain(..) {
                self.take(e, t, out);
            }
        }
    }

    /// Board index (0 = base).
    pub fn index(&self) -> usize {
        self.index
    }

    /// Its port.
    pub fn port(&self) -> &str {
        &self.port
    }

    /// The link.
    pub fn link(&self) -> &L {
        &self.link
    }

    /// The link, mutably (writing to it bypasses the driver's bookkeeping).
    pub fn link_mut(&mut self) -> &mut L {
        &mut self.link
    }

    /// The counters of the last sample.
    pub fn counts(&self) -> Option<[i16; 3]> {
        self.counts
    }

    /// Whether the board has sent a line and any reset after opening its port is over
    /// (cable-fw: a status line came).
    pub fn is_settled(&self) -> bool {
        match (&self.wire, &self.fw) {
            (Wire::CableFw { .. }, Some(fw)) => fw.board_position().is_some(),
            (Wire::Detecting { .. }, _) => false,
            _ => self.counts.is_some() && !self.tracker.open_reset_pending(),
        }
    }

    /// What the check at open still waits for on a board that is not
    /// [settled](Self::is_settled) yet, for an error message; `tracker` is the
    /// configuration the board's tracker was built with.
    pub fn open_check(&self, tracker: &TrackerConfig) -> String {
        match (&self.wire, &self.fw) {
            (Wire::Detecting { .. }, _) => "lines that tell which firmware it runs".into(),
            (Wire::CableFw { .. }, _) => "its first position report".into(),
            _ => format!(
                "{:.1} s and {} lines of counters after the port opened (the window for the reset that \
                 opening the port may cause)",
                tracker.reset_window_s, tracker.reset_window_lines
            ),
        }
    }

    /// Signed positions (counts, wind positive).
    pub fn position(&self) -> [i64; 3] {
        match &self.fw {
            Some(fw) => fw.position(),
            None => self.tracker.position(),
        }
    }

    /// How the first sample was taken (None before it).
    pub fn resumed(&self) -> Option<Resumed> {
        self.resumed
    }

    /// Traffic counters.
    pub fn stats(&self) -> BoardStats {
        let mut s = BoardStats {
            unattributed: self.tracker.unattributed(),
            ..self.stats
        };
        if let Some(fw) = &self.fw {
            s.noise_lines = fw.noise;
            s.sequence_gaps = fw.gaps;
            s.board_resets = fw.resets;
            s.retransmits = fw.retransmits();
        }
        s
    }

    /// The error that ended this board, if any.
    pub fn failure(&self) -> Option<&Error> {
        self.failure.as_ref()
    }

    /// Whether a command is in flight.
    pub fn is_busy(&self) -> bool {
        self.in_flight.is_some()
    }

    /// Whether `command` can be sent at `now`: nothing in flight, and a reversal waits
    /// `settle` (s) after the tendon's previous move ended.
    pub(crate) fn is_ready(&self, command: Command, now: f64, settle: f64) -> bool {
        if self.in_flight.is_some() || self.failure.is_some() {
            return false;
        }
        if let Some(fw) = &self.fw {
            // The board never reverses a tendon that still moves; the host only keeps
            // one command in flight, and a reset (`Z`) waits for rest.
            return command != Command::Reset || !fw.is_moving();
        }
        match command {
            Command::Move { tendon, direction } => match self.last_move[tendon.index()] {
                Some(m) if m.sign != direction.sign() => {
                    now >= m.ended + settle && self.lines_since_change >= REVERSAL_SETTLE_LINES
                }
                _ => true,
            },
            Command::Reset => true,
        }
    }

    /// Whether the board is at rest at `now`: nothing in flight and, if this program
    /// moved it, no counter change for `settle` (s) after its last move ended, over at
    /// least `settle_lines` lines (a board that fell behind, or a host that did not read,
    /// proves nothing by its silence). A board that failed counts as at rest (nothing
    /// more can be learnt from it).
    pub(crate) fn is_at_rest(&self, now: f64, settle: f64, settle_lines: u64) -> bool {
        if self.failure.is_some() {
            return true;
        }
        if self.in_flight.is_some() {
            return false;
        }
        if let Some(fw) = &self.fw {
            // A tendon stopped by the board may coast on a little: at rest once its
            // positions kept still for `settle`, too.
            return !fw.is_moving() && !fw.has_pending_frames() && now >= self.last_change_t + settle;
        }
        if !self.moved {
            return true;
        }
        let ended = self
            .last_move
            .iter()
            .flatten()
            .map(|m| m.ended)
            .fold(f64::NEG_INFINITY, f64::max);
        now >= ended.max(self.last_change_t) + settle && self.lines_since_change >= settle_lines
    }

    /// Takes the counters of a line: when they last changed, the lines since, and how
    /// far each moved (an int16 difference, so a wrap is a small change).
    fn note_counters(&mut self, counts: [i16; 3], t: f64) {
        match self.counts {
            Some(c) if c != counts => {
                for i in 0..3 {
                    self.counter_travel[i] += u64::from(counts[i].wrapping_sub(c[i]).unsigned_abs());
                }
                self.last_change_t = t;
                self.lines_since_change = 0;
            }
            _ => self.lines_since_change += 1,
        }
        self.counts = Some(counts);
    }

    /// How much each counter has changed since opening (counts); see [`NotAtRest`].
    pub(crate) fn counter_travel(&self) -> [u64; 3] {
        self.counter_travel
    }

    /// What kept the board from being at rest at `now`, for a wait that began when its
    /// counters had travelled `travel_at_start` and lasted `waited_s`.
    pub(crate) fn not_at_rest(
        &self,
        now: f64,
        travel_at_start: [u64; 3],
        waited_s: f64,
        settle_lines: u64,
    ) -> NotAtRest {
        let fw_moving = self
            .fw
            .as_ref()
            .is_some_and(|fw| fw.is_moving() || fw.has_pending_frames());
        NotAtRest {
            board: self.index,
            port: self.port.clone(),
            counts_changed: [0, 1, 2].map(|i| self.counter_travel[i].saturating_sub(travel_at_start[i])),
            waited_s,
            still_s: (now - self.last_change_t).max(0.0),
            still_lines: self.lines_since_change,
            lines_needed: if self.fw.is_some() { 0 } else { settle_lines },
            moving: self.in_flight.is_some() || fw_moving,
        }
    }

    /// The largest change (counts) one move of `channel` made, measured from its send to
    /// the next send of that tendon (so coasting included); 0 before two moves.
    pub fn step_seen(&self, channel: usize) -> i64 {
        self.step_seen.get(channel).copied().unwrap_or(0)
    }

    /// Moves in a row that changed `channel`'s position by nothing.
    pub(crate) fn zero_moves(&self, channel: usize) -> u32 {
        self.zero_moves[channel]
    }

    pub(crate) fn set_position(&mut self, position: [i64; 3]) {
        match self.fw.as_deref_mut() {
            Some(fw) => fw.set_position(position),
            None => self.tracker.set_position(position),
        }
    }

    /// Writes `command` at `now`. The caller checked readiness.
    pub(crate) fn send(
        &mut self,
        command: Command,
        reset_mode: ResetMode,
        clock: &dyn Clock,
        out: &mut Vec<Update>,
    ) -> Result<(), Error> {
        if let Some(e) = &self.failure {
            return Err(e.clone());
        }
        if self.in_flight.is_some() {
            return Err(Error::Busy { board: self.index });
        }
        // The time is taken before writing: if this thread is delayed, the move's
        // window opens early, which only moves lines printed before the move into it
        // (they carry no pulses of this tendon, see the tracker's rule).
        let t0 = clock.now();
        if self.fw.is_some() {
            self.fw_send(command, reset_mode, t0, out)?;
            out.push(Update::CommandSent {
                t: t0 - self.origin,
                board: self.index,
                command,
            });
            return Ok(());
        }
        let written = self
            .link
            .write_all(&[command.byte()])
            .and_then(|()| self.link.flush());
        if let Err(e) = written {
            let err = self.vanished(&e.to_string());
            self.fail(err.clone(), clock.now(), out);
            return Err(err);
        }
        match command {
            Command::Move { tendon, direction } => {
                self.tracker.command_sent(t0, command);
                let channel = tendon.index();
                let (sign, start) = (direction.sign(), self.position()[channel]);
                if let Some(prev) = self.last_start[channel] {
                    self.step_seen[channel] = self.step_seen[channel].max((start - prev).abs());
                }
                self.last_start[channel] = Some(start);
                self.moved = true;
                self.lines_since_change = 0;
                self.in_flight = Some(InFlight::Move {
                    command,
                    channel,
                    sign,
                    t0,
                    start,
                });
            }
            Command::Reset => {
                self.tracker.expect_reset(t0, reset_mode);
                self.in_flight = Some(InFlight::Reset { command });
            }
        }
        out.push(Update::CommandSent {
            t: t0 - self.origin,
            board: self.index,
            command,
        });
        Ok(())
    }

    fn vanished(&self, reason: &str) -> Error {
        Error::DeviceVanished {
            board: self.index,
            port: self.port.clone(),
            reason: reason.to_string(),
        }
    }

    /// Reads what is there (waiting at most the link's timeout), and checks the silence
    /// watchdog. Updates go to `out`; a failure is kept and returned by
    /// [`Board::failure`] (after the updates before it).
    pub(crate) fn poll(&mut self, clock: &dyn Clock, silence_timeout: f64, out: &mut Vec<Update>) -> bool {
        if self.failure.is_some() {
            return false;
        }
        let mut buf = [0u8; 1024];
        let got = match self.link.read(&mut buf) {
            Ok(0) => {
                let e = self.vanished("the port reached end of file");
                self.fail(e, clock.now(), out);
                return false;
            }
            Ok(n) => n,
            Err(e) if is_no_data(&e) => 0,
            Err(e) => {
                let e = self.vanished(&e.to_string());
                self.fail(e, clock.now(), out);
                return false;
            }
        };
        let t = clock.now();
        if got > 0 {
            self.stats.bytes += got as u64;
            for chunk in buf[..got].split_inclusive(|&b| b == b'\n') {
                match &mut self.wire {
                    Wire::D9 => self.feed_d9(chunk, t, out),
                    Wire::Detecting { .. } => {
                        self.bytes_since_line +=
                            chunk.iter().filter(|&&b| b != b'\r' && b != b'\n').count() as u64;
                        self.detect(chunk, t, out);
                    }
                    Wire::CableFw { lines } => {
                        let mut got = Vec::new();
                        lines.feed(chunk, |r| got.push(r));
                        if got.is_empty() {
                            self.bytes_since_line += chunk.len() as u64;
                        }
                        for r in got {
                            self.fw_take(r, t, out);
                        }
                    }
                }
                if self.failure.is_some() {
                    return true;
                }
            }
        }
        if let Wire::Detecting { asked, .. } = &mut self.wire {
            if !*asked && t - self.origin > ASK_AFTER_S {
                *asked = true;
                self.write_bytes(b"?", t, out);
            }
        }
        if self.fw.is_some() {
            self.fw_housekeeping(t, out);
            if self.failure.is_some() {
                return got > 0;
            }
        }
        self.check_reset_window(t, out);
        if t - self.last_line_t > silence_timeout {
            let e = Error::BoardSilent {
                board: self.index,
                port: self.port.clone(),
                silent_s: t - self.last_line_t,
                bytes_since_last_line: self.bytes_since_line,
                had_lines: self.stats.samples > 0,
            };
            self.fail(e, t, out);
        }
        got > 0
    }

    fn fail(&mut self, e: Error, t: f64, out: &mut Vec<Update>) {
        let mut events = Vec::new();
        self.decoder.flush(|e| events.push(e));
        for ev in events {
            self.take(ev, t, out);
        }
        self.in_flight = None;
        self.failure = Some(e);
    }

    fn check_reset_window(&mut self, t: f64, out: &mut Vec<Update>) {
        if let Some(InFlight::Reset { command, .. }) = self.in_flight {
            // The tracker ends the expectation: observed, or its window passed.
            if !self.tracker.reset_pending() {
                self.in_flight = None;
                out.push(Update::CommandDone {
                    t: t - self.origin,
                    board: self.index,
                    command,
                });
            }
        }
    }

    fn take(&mut self, event: Event, t: f64, out: &mut Vec<Update>) {
        let (board, rel) = (self.index, t - self.origin);
        match event {
            Event::Fault(fault) => {
                self.stats.faults += 1;
                out.push(Update::Fault { t: rel, board, fault });
            }
            Event::Sample(s) => {
                let mut tracked = Vec::new();
                let position = self.tracker.observe(t, s.counts, |e| tracked.push(e));
                for event in tracked {
                    if let TrackEvent::Started(r) = event {
                        self.resumed = Some(r);
                    }
                    out.push(Update::Tracking { t: rel, board, event });
                }
                let gap = t - self.last_line_t;
                self.note_counters(s.counts, t);
                self.last_line_t = t;
                self.bytes_since_line = 0;
                self.stats.samples += 1;
                out.push(Update::Sample(Reading {
                    t: rel,
                    board,
                    counts: s.counts,
                    position,
                    tip: None,
                }));
                if let Some(InFlight::Move {
                    command,
                    channel,
                    sign,
                    t0,
                    start,
                }) = self.in_flight
                {
                    // The move is over at the first line after it: received after
                    // its 200 ms, and after the silence of the move (lines queued
                    // before the move drain within ~70 ms, then the board prints
                    // nothing until the move ends). Judging by the silence as well as
                    // by the clock keeps a board that runs slower than the host's
                    // clock (an emulator on a busy machine) or a host that reads late
                    // from taking a line queued before the move for its end; a line
                    // long after the move ends it in any case.
                    let move_s = self.tracker.config().move_s;
                    let after_silence = gap >= MOVE_SILENCE_S || t >= t0 + move_s + LATE_END_S;
                    if t >= t0 + move_s && after_silence {
                        self.in_flight = None;
                        self.last_move[channel] = Some(LastMove { sign, ended: t });
                        self.zero_moves[channel] = if position[channel] == start {
                            self.zero_moves[channel] + 1
                        } else {
                            0
                        };
                        out.push(Update::CommandDone {
                            t: rel,
                            board,
                            command,
                        });
                    }
                }
                self.check_reset_window(t, out);
            }
        }
    }
}
