//! The cable-fw half of a [`Board`]: positions from the board's status lines (plus the
//! host's offsets, which carry positions across resets and program runs), frames with
//! ids, answers and retransmission, the host watchdog kept fed during moves, the `D`
//! results of a goto, resets and line noise reported.

use std::collections::VecDeque;

use crate::protocol::cable_fw::{
    BoardLine, Frame, Message, MoveResult, Received, Refusal, Request, ResetCause, TendonState,
};
use crate::protocol::{Command, Tendon};
use crate::tracker::{ResetMode, Resumed, Start, TrackEvent};
use crate::transport::Link;

use super::super::{Error, FirmwareEvent, Reading, Update};
use super::{Board, InFlight};

/// The host resends a frame not answered within this long (s).
pub(crate) const ANSWER_TIMEOUT_S: f64 = 0.25;
/// ...and gives up after this many attempts that the board had the time to answer: 250
/// ms on the host's clock and on the board's (the clock of its status lines: an
/// emulated board on a loaded machine runs slower than real time). Attempts into a
/// board that sends no status lines (in its bootloader after a reset, or hung) are sent
/// again without counting: a silent board is the silence watchdog's to report.
pub(crate) const ATTEMPTS: u32 = 3;
/// During a move, the host writes at least this often (s), to keep the board's watchdog
/// (default 1 s) fed.
const FEED_S: f64 = 0.3;
/// The board's soft limits are the calibration's count range widened by this many
/// counts: a move to the edge of the range (0, relaxed, is one) that coasts a count past
/// it is corrected by the board instead of stopped at the limit. The host itself refuses
/// targets outside the range.
pub(crate) const LIMIT_MARGIN: f64 = 3.0;
/// The host watchdog the host sets at connect (ms).
pub(crate) const WATCHDOG_MS: u16 = 1000;
/// A jog (single-byte move) with no `D` is over once a status line this long (s) after
/// it was sent shows its tendon not moving (its `D` may have been lost to noise).
const JOG_STATUS_S: f64 = 0.3;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Outgoing {
    frame: Frame,
    sent_t: Option<f64>,
    attempts: u32,
    /// The board's clock (its last status line's `T_MS`) when the last attempt was sent.
    board_ms_at_send: Option<u32>,
}

/// A goto by `G` in progress.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FwGoto {
    pub(crate) id: u8,
    /// Targets in host positions.
    pub(crate) target: [i64; 3],
    pub(crate) acked: bool,
    /// Each tendon's `D`: result and resting host position.
    pub(crate) done: [Option<(MoveResult, i64)>; 3],
    /// The board refused the frame.
    pub(crate) refused: Option<Refusal>,
    /// The board reset meanwhile (with this cause).
    pub(crate) reset: Option<ResetCause>,
}

/// What a goto by `G` has come to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum FwGotoState {
    Running,
    Reached,
    Ended {
        tendon: Tendon,
        result: MoveResult,
        position: i64,
    },
    Refused(Refusal),
    Reset(ResetCause),
}

/// The host side of a cable-fw board.
#[derive(Debug)]
pub(crate) struct FwHost {
    start: Start,
    limits: [[f64; 2]; 3],
    pub(crate) version: Option<(u8, u8)>,
    last_seq: Option<u8>,
    offset: [i64; 3],
    board_pos: Option<[i64; 3]>,
    states: [TendonState; 3],
    saw_boot: bool,
    /// The board's clock in the last status line: a status line whose clock went back
    /// shows a reset whose boot line was lost (a reset mid-line garbles it).
    last_t_ms: Option<u32>,
    queue: VecDeque<Outgoing>,
    next_id: u8,
    last_write_t: f64,
    pub(crate) goto: Option<FwGoto>,
    zero_mode: Option<(u8, ResetMode)>,
    pub(crate) noise: u64,
    pub(crate) gaps: u64,
    pub(crate) resets: u64,
    retransmits: u64,
}

impl FwHost {
    pub(crate) fn new(start: Start, limits: [[f64; 2]; 3], now: f64, seed: u64) -> Self {
        let mut h = Self {
            start,
            limits,
            version: None,
            last_seq: None,
            offset: [0; 3],
            board_pos: None,
            states: [TendonState::Idle; 3],
            saw_boot: false,
            last_t_ms: None,
            queue: VecDeque::new(),
            next_id: (seed % 256) as u8,
            last_write_t: now,
            goto: None,
            zero_mode: None,
            noise: 0,
            gaps: 0,
            resets: 0,
            retransmits: 0,
        };
        h.configure();
        h
    }

    /// Queues the connect-time settings: a ping first (the board remembers the last id
    /// it accepted, perhaps from another program: only this frame can collide with it,
    /// and a swallowed ping is harmless), the limits from the calibration's count range
    /// (widened by [`LIMIT_MARGIN`]), and the host watchdog.
    fn configure(&mut self) {
        self.push(Request::Ping);
        for tendon in Tendon::ALL {
            let [lo, hi] = self.limits[tendon.index()];
            if lo == f64::NEG_INFINITY && hi == f64::INFINITY {
                continue;
            }
            // Host positions = offset + board positions: the board's limits are in
            // its own frame.
            let off = self.offset[tendon.index()] as f64;
            let clamp = |v: f64| (v - off).clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32;
            let (min, max) = (clamp(lo.ceil() - LIMIT_MARGIN), clamp(hi.floor() + LIMIT_MARGIN));
            if min <= max {
                self.push(Request::Limits { tendon, min, max });
            }
        }
        self.push(Request::Watchdog(WATCHDOG_MS));
    }

    fn push(&mut self, request: Request) -> u8 {
        let id = self.next_id;
        self.next_id = self.next_id.wrapping_add(1);
        self.queue.push_back(Outgoing {
            frame: Frame { id, request },
            sent_t: None,
            attempts: 0,
            board_ms_at_send: None,
        });
        id
    }

    pub(crate) fn position(&self) -> [i64; 3] {
        let b = self.board_pos.unwrap_or([0; 3]);
        [0, 1, 2].map(|i| self.offset[i] + b[i])
    }

    pub(crate) fn board_position(&self) -> Option<[i64; 3]> {
        self.board_pos
    }

    pub(crate) fn set_position(&mut self, position: [i64; 3]) {
        let b = self.board_pos.unwrap_or([0; 3]);
        self.offset = [0, 1, 2].map(|i| position[i] - b[i]);
    }

    pub(crate) fn is_moving(&self) -> bool {
        self.states.contains(&TendonState::Moving)
    }

    pub(crate) fn has_pending_frames(&self) -> bool {
        !self.queue.is_empty()
    }

    pub(crate) fn retransmits(&self) -> u64 {
        self.retransmits
    }

    /// Starts a goto to host positions `target`: a `G` frame.
    pub(crate) fn start_goto(&mut self, target: [i64; 3]) -> Result<(), [i64; 3]> {
        let b = [0, 1, 2].map(|i| target[i] - self.offset[i]);
        let mut p = [0i32; 3];
        for i in 0..3 {
            p[i] = i32::try_from(b[i]).map_err(|_| target)?;
        }
        // A goto replaces any goto frame not yet sent.
        self.queue
            .retain(|o| o.sent_t.is_some() || !matches!(o.frame.request, Request::Goto(_)));
        let id = self.push(Request::Goto(p));
        self.goto = Some(FwGoto {
            id,
            target,
            acked: false,
            done: [None; 3],
            refused: None,
            reset: None,
        });
        Ok(())
    }

    pub(crate) fn goto_state(&self) -> FwGotoState {
        let Some(g) = self.goto else {
            return FwGotoState::Running;
        };
        if let Some(cause) = g.reset {
            return FwGotoState::Reset(cause);
        }
        if let Some(r) = g.refused {
            return FwGotoState::Refused(r);
        }
        // The other tendons finish their moves (the board goes on with them) before
        // the goto ends on one that did not reach its target.
        if g.done.iter().any(Option::is_none) {
            return FwGotoState::Running;
        }
        for t in Tendon::ALL {
            if let Some((result, position)) = g.done[t.index()] {
                if result != MoveResult::Ok {
                    return FwGotoState::Ended {
                        tendon: t,
                        result,
                        position,
                    };
                }
            }
        }
        FwGotoState::Reached
    }
}

impl<L: Link> Board<L> {
    /// Sends what is due: the next queued frame, a retransmission, a ping that feeds the
    /// board's watchdog during a move.
    pub(super) fn fw_housekeeping(&mut self, now: f64, out: &mut Vec<Update>) {
        let busy = self.in_flight.is_some();
        let Some(fw) = self.fw.as_deref_mut() else { return };
        // Only a move this host asked for and still waits for is fed: once the host has
        // given up on one (timeout, Ctrl-C), the board's watchdog stops it.
        let moving = busy || fw.goto.is_some_and(|g| fw_goto_open(&g));
        if moving && fw.queue.is_empty() && now - fw.last_write_t > FEED_S {
            fw.push(Request::Ping);
        }
        let board_ms = fw.last_t_ms;
        let Some(front) = fw.queue.front_mut() else { return };
        let board_elapsed_s = match (front.board_ms_at_send, board_ms) {
            (Some(a), Some(b)) => Some(f64::from(b.wrapping_sub(a)) / 1000.0),
            _ => None,
        };
        let due = match front.sent_t {
            None => true,
            Some(t) => now - t > ANSWER_TIMEOUT_S && board_elapsed_s.is_none_or(|e| e >= ANSWER_TIMEOUT_S),
        };
        if !due {
            return;
        }
        if front.sent_t.is_some() && board_elapsed_s.is_none() {
            // The board sent no status line since: this attempt does not count.
            front.attempts = front.attempts.saturating_sub(1);
        }
        if front.attempts >= ATTEMPTS {
            let e = Error::NotAnswering {
                board: self.index,
                port: self.port.clone(),
                attempts: ATTEMPTS,
            };
            self.fail(e, now, out);
            return;
        }
        if front.attempts > 0 {
            fw.retransmits += 1;
        }
        front.attempts += 1;
        front.board_ms_at_send = board_ms;
        front.sent_t = Some(now);
        let bytes = front.frame.to_bytes();
        fw.last_write_t = now;
        self.write_bytes(&bytes, now, out);
    }

    /// Resends the frame in flight now (the board could not read it).
    fn fw_resend_now(&mut self) {
        if let Some(fw) = self.fw.as_deref_mut() {
            let board_ms = fw.last_t_ms;
            if let Some(front) = fw.queue.front_mut() {
                if front.sent_t.is_some() {
                    // Due now on both clocks, and counted.
                    front.sent_t = Some(f64::NEG_INFINITY);
                    front.board_ms_at_send = board_ms.map(|b| b.wrapping_sub(1000));
                }
            }
        }
    }

    /// One line (or noise) from a cable-fw board.
    pub(super) fn fw_take(&mut self, r: Received, t: f64, out: &mut Vec<Update>) {
        let (board, rel) = (self.index, t - self.origin);
        let line = match r {
            Received::Noise { bytes, error } => {
                self.stats.faults += 1;
                if let Some(fw) = self.fw.as_deref_mut() {
                    fw.noise += 1;
                }
                out.push(Update::Firmware {
                    t: rel,
                    board,
                    event: FirmwareEvent::Noise {
                        bytes: bytes.len(),
                        error,
                    },
                });
                return;
            }
            Received::Line(l) => l,
        };
        self.last_line_t = t;
        self.bytes_since_line = 0;
        let Some(fw) = self.fw.as_deref_mut() else { return };

        let BoardLine { seq, message } = line;
        let is_boot = matches!(message, Message::Boot { .. });
        if let Some(last) = fw.last_seq {
            let expected = last.wrapping_add(1);
            if seq != expected && !(is_boot && seq == 0) {
                let missing = seq.wrapping_sub(expected);
                fw.gaps += u64::from(missing);
                out.push(Update::Firmware {
                    t: rel,
                    board,
                    event: FirmwareEvent::SequenceGap { missing },
                });
            }
        }
        fw.last_seq = Some(seq);
        let restarted = match message {
            Message::Boot { .. } => true,
            Message::Status { t_ms, .. } => fw
                .last_t_ms
                .is_some_and(|last| t_ms < last && last - t_ms < 1 << 31),
            _ => false,
        };
        if let Message::Boot { version, .. } = message {
            fw.version = Some(version);
            fw.saw_boot = true;
        }
        if restarted {
            fw.last_t_ms = None;
            let cause = match message {
                Message::Boot { cause, .. } => cause,
                _ => ResetCause::Unknown,
            };
            if let Some(b) = fw.board_pos {
                // A reset mid-session: the board's positions restart at zero, the
                // tendons are where they were: carried across as offsets.
                for i in 0..3 {
                    fw.offset[i] += b[i];
                }
                fw.board_pos = Some([0; 3]);
                fw.resets += 1;
                let was_moving = fw.is_moving() || fw.goto.is_some_and(|g| fw_goto_open(&g));
                fw.states = [TendonState::Idle; 3];
                if let Some(g) = &mut fw.goto {
                    if fw_goto_open(g) {
                        g.reset = Some(cause);
                    }
                }
                fw.zero_mode = None;
                fw.queue.clear();
                fw.configure();
                let carried = fw.position();
                self.in_flight = None;
                out.push(Update::Firmware {
                    t: rel,
                    board,
                    event: FirmwareEvent::BoardReset {
                        cause,
                        carried,
                        was_moving,
                    },
                });
            }
        }
        match message {
            Message::Boot { .. } => {}
            Message::Info { version, .. } => fw.version = Some(version),
            Message::Status {
                positions,
                states,
                t_ms,
            } => {
                fw.last_t_ms = Some(t_ms);
                let p = positions.map(i64::from);
                if fw.board_pos.is_none() {
                    let resumed = match fw.start {
                        Start::Fresh => {
                            fw.offset = [0; 3];
                            Resumed::Fresh
                        }
                        Start::Resume { counts, position } => {
                            if fw.saw_boot {
                                fw.offset = position;
                                Resumed::CarriedAsOffsets {
                                    saved_counts: counts,
                                    first_counts: p.map(|v| v as i16),
                                }
                            } else {
                                let same = (0..3).all(|i| p[i] as i16 == counts[i]);
                                fw.offset = [0, 1, 2].map(|i| {
                                    if same {
                                        position[i] - p[i]
                                    } else {
                                        position[i] - i64::from(counts[i])
                                    }
                                });
                                Resumed::Continued
                            }
                        }
                    };
                    // The limits were queued in the board's frame before the offsets
                    // were known: queue them again.
                    if fw.offset != [0; 3] {
                        fw.queue.retain(|o| {
                            o.sent_t.is_some() || !matches!(o.frame.request, Request::Limits { .. })
                        });
                        fw.configure();
                    }
                    self.resumed = Some(resumed);
                    out.push(Update::Tracking {
                        t: rel,
                        board,
                        event: TrackEvent::Started(resumed),
                    });
                }
                fw.board_pos = Some(p);
                fw.states = states;
                let position = fw.position();
                // A `D` lost to line noise: once the board accepted the goto, a status
                // line that shows a tendon no longer moving tells how its move ended
                // (the board sends `A` before anything the move causes).
                if let Some(g) = &mut fw.goto {
                    if g.acked && g.reset.is_none() {
                        for i in 0..3 {
                            if g.done[i].is_some() {
                                continue;
                            }
                            let result = match states[i] {
                                TendonState::Moving => continue,
                                TendonState::Idle if position[i] == g.target[i] => MoveResult::Ok,
                                TendonState::Idle => MoveResult::Timeout,
                                TendonState::Stalled => MoveResult::Stall,
                                TendonState::Limit => MoveResult::Limit,
                                TendonState::Watchdog => MoveResult::Watchdog,
                                TendonState::EmergencyStop => MoveResult::Stop,
                            };
                            g.done[i] = Some((result, position[i]));
                        }
                    }
                }
                let counts = p.map(|v| v as i16);
                self.note_counters(counts, t);
                self.stats.samples += 1;
                out.push(Update::Sample(Reading {
                    t: rel,
                    board,
                    counts,
                    position,
                    tip: None,
                }));
                if let Some(InFlight::Move {
                    command, channel, t0, ..
                }) = self.in_flight
                {
                    if t >= t0 + JOG_STATUS_S && states[channel] != TendonState::Moving {
                        self.in_flight = None;
                        out.push(Update::CommandDone {
                            t: rel,
                            board,
                            command,
                        });
                    }
                }
            }
            Message::Done {
                tendon,
                result,
                position,
                id,
            } => {
                let host = fw.offset[tendon.index()] + i64::from(position);
                if let Some(g) = &mut fw.goto {
                    if id == Some(g.id) && g.reset.is_none() {
                        g.done[tendon.index()] = Some((result, host));
                    }
                }
                out.push(Update::Firmware {
                    t: rel,
                    board,
                    event: FirmwareEvent::MoveEnded {
                        tendon,
                        result,
                        position: host,
                        id,
                    },
                });
                if let Some(InFlight::Move { command, channel, .. }) = self.in_flight {
                    if id.is_none() && channel == tendon.index() {
                        self.in_flight = None;
                        out.push(Update::CommandDone {
                            t: rel,
                            board,
                            command,
                        });
                    }
                }
            }
            Message::Answer { id, result } => {
                let front = fw.queue.front().copied();
                match (id, front) {
                    (Some(id), Some(f)) if f.sent_t.is_some() && f.frame.id == id => {
                        fw.queue.pop_front();
                        if let Some(g) = &mut fw.goto {
                            if g.id == id {
                                g.acked = result.is_ok();
                                g.refused = result.err();
                            }
                        }
                        if let Err(refusal) = result {
                            out.push(Update::Firmware {
                                t: rel,
                                board,
                                event: FirmwareEvent::Refused {
                                    id: Some(id),
                                    refusal,
                                },
                            });
                        }
                        if let Some((zid, mode)) = fw.zero_mode {
                            if zid == id {
                                fw.zero_mode = None;
                                if result.is_ok() {
                                    // The board's positions are zero from here on.
                                    let before = fw.position();
                                    fw.board_pos = Some([0; 3]);
                                    fw.offset = match mode {
                                        ResetMode::Carry => before,
                                        ResetMode::Rezero => [0; 3],
                                    };
                                }
                                if let Some(InFlight::Reset { command }) = self.in_flight {
                                    self.in_flight = None;
                                    out.push(Update::CommandDone {
                                        t: rel,
                                        board,
                                        command,
                                    });
                                }
                            }
                        }
                    }
                    (None, Some(f)) if f.sent_t.is_some() => {
                        // The board could not read the frame (noise on the way there).
                        self.fw_resend_now();
                    }
                    _ => {}
                }
            }
        }
    }

    /// Sends a D.9 command to a cable-fw board: a jog key as it is (count-exact on the
    /// board), a reset as a `Z` frame (answered, so the host knows which status lines
    /// follow it).
    pub(super) fn fw_send(
        &mut self,
        command: Command,
        mode: ResetMode,
        t0: f64,
        out: &mut Vec<Update>,
    ) -> Result<(), Error> {
        match command {
            Command::Move { tendon, direction } => {
                self.write_bytes(&[command.byte()], t0, out);
                if let Some(e) = &self.failure {
                    return Err(e.clone());
                }
                if let Some(fw) = self.fw.as_deref_mut() {
                    fw.last_write_t = t0;
                }
                self.moved = true;
                self.lines_since_change = 0;
                self.in_flight = Some(InFlight::Move {
                    command,
                    channel: tendon.index(),
                    sign: direction.sign(),
                    t0,
                    start: self.position()[tendon.index()],
                });
            }
            Command::Reset => {
                if let Some(fw) = self.fw.as_deref_mut() {
                    let id = fw.push(Request::Zero);
                    fw.zero_mode = Some((id, mode));
                }
                self.in_flight = Some(InFlight::Reset { command });
            }
        }
        Ok(())
    }
}

fn fw_goto_open(g: &FwGoto) -> bool {
    g.refused.is_none() && g.reset.is_none() && g.done.iter().any(|d| d.is_none())
}
