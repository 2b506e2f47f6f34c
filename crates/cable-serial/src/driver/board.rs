//! One board: its link, decoder, tracker and the command in flight.

use crate::clock::Clock;
use crate::protocol::{Command, Decoder, DecoderConfig, Event};
use crate::tracker::{ResetMode, Resumed, Start, TrackEvent, Tracker, TrackerConfig};
use crate::transport::{is_no_data, Link};

use super::{Error, Reading, Update};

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
/// runs slow is still coasting when the host's clock says it should not be.
const REVERSAL_SETTLE_LINES: u64 = 10;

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
    /// Pulses not attributed to any command, per tendon.
    pub unattributed: [u64; 3],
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
}

impl<L: Link> Board<L> {
    pub(crate) fn new(
        index: usize,
        port: String,
        link: L,
        config: TrackerConfig,
        start: Start,
        origin: f64,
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

    /// Whether the board has sent a line and any reset after opening its port is over.
    pub fn is_settled(&self) -> bool {
        self.counts.is_some() && !self.tracker.open_reset_pending()
    }

    /// Signed positions (counts, wind positive).
    pub fn position(&self) -> [i64; 3] {
        self.tracker.position()
    }

    /// How the first sample was taken (None before it).
    pub fn resumed(&self) -> Option<Resumed> {
        self.resumed
    }

    /// Traffic counters.
    pub fn stats(&self) -> BoardStats {
        BoardStats {
            unattributed: self.tracker.unattributed(),
            ..self.stats
        }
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
        self.tracker.set_position(position);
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
            // Decode line by line, so that the bytes after the last valid line (line ends
            // aside) can be counted for the silence message.
            let mut events = Vec::new();
            for chunk in buf[..got].split_inclusive(|&b| b == b'\r' || b == b'\n') {
                self.bytes_since_line += chunk.iter().filter(|&&b| b != b'\r' && b != b'\n').count() as u64;
                self.decoder.feed(chunk, |e| events.push(e));
                for e in events.drain(..) {
                    self.take(e, t, out);
                }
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
                if self.counts.is_some_and(|c| c != s.counts) {
                    self.last_change_t = t;
                    self.lines_since_change = 0;
                } else {
                    self.lines_since_change += 1;
                }
                self.counts = Some(s.counts);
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
