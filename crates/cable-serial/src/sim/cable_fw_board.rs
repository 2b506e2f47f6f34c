//! The cable-fw firmware (docs/cable-fw-protocol.md) on an Arduino Uno, as a state
//! machine in simulated time (no I/O), driving the same tendon plant as the D.9
//! simulation ([`super::plant`]) and speaking through the shared codec
//! ([`crate::protocol::cable_fw`]).
//!
//! What is modelled, and how:
//! * A control loop every millisecond: host bytes received since the last pass are
//!   parsed (frames, single-byte keys, `!`), every moving tendon is driven towards its
//!   target, status lines go out every 100 ms.
//! * Direction is known on the board: every encoder edge counts in the direction its
//!   servo was last driven, and a servo is never reversed until its encoder has been
//!   quiet for 150 ms, so the signed position is exact (the plant's coasting included).
//! * A move: cruise speed (`V`) until 10 counts before the target, then a linear
//!   slow-down to 25 % of full speed; the servo stops on the count; after 100 ms without
//!   an edge the move ends `ok` on target, or corrects at 25 % speed (again and again)
//!   until on target or out of its time budget (2 s + 50 ms per count: `timeout`).
//! * Safety: soft limits (`L`) refused at the start of a move and enforced while it
//!   runs; a stall (driven with no edge for `T` ms) stops the tendon; the host watchdog
//!   (`W`) stops every tendon when the host falls silent during a move; `!` stops all.
//! * The UART at the baud rate, and line noise on it ([`SimConfig::line_noise`]: each
//!   byte the board sends is hit with that probability, by a bit flip or a random byte).
//! * Resets (the host opening the port with auto-reset on, or [`CableFwBoard::reset`]):
//!   the bootloader's silence, then a `B` line with `SEQ` 0, positions zero, settings
//!   back to their defaults. The tendons stay where they are.

use std::collections::VecDeque;

use super::firmware::SimStats;
use super::plant::{Rng, TendonPlant};
use super::SimConfig;
use crate::protocol::cable_fw::{
    BoardLine, Frame, FrameReader, Incoming, Message, MoveResult, Refusal, Request, ResetCause, TendonState,
    VERSION,
};
use crate::protocol::{Command, Direction, Tendon};

/// The control loop's period (s).
const TICK_S: f64 = 0.001;
/// Status lines every (s).
const STATUS_S: f64 = 0.1;
/// An encoder quiet for this long (s) shows the tendon at rest.
const QUIET_S: f64 = 0.15;
/// The slow-down starts this many counts before the target.
const SLOW_ZONE: f64 = 10.0;
/// The approach and correction speed (fraction of full speed): slow enough to coast a
/// quarter count at most, fast enough to give an edge well within the stall time.
const CREEP: f64 = 0.25;
/// An unfinished frame is discarded after (s).
const FRAME_TIMEOUT_S: f64 = 0.1;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// The servo runs at `frac` of full speed in direction `dir` (+1 wind, -1 unwind).
    Driving { dir: f64, frac: f64 },
    /// The servo is stopped; waiting for the encoder to be quiet.
    Settling,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Move {
    target: i64,
    id: Option<u8>,
    deadline: f64,
    phase: Phase,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Cpu {
    Running,
    /// In the bootloader after a reset, until then; the cause goes into the `B` line.
    Resetting {
        until: f64,
        cause: ResetCause,
    },
    /// Hung (fault injection).
    Hung {
        until: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Settings {
    speed_pct: u8,
    jog: u16,
    watchdog_ms: u16,
    stall_ms: u16,
    limits: [Option<(i32, i32)>; 3],
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            speed_pct: 100,
            jog: 5,
            watchdog_ms: 1000,
            stall_ms: 300,
            limits: [None; 3],
        }
    }
}

/// The simulated cable-fw board. See the [module documentation](self).
#[derive(Debug)]
pub(crate) struct CableFwBoard {
    byte_s: f64,
    /// Full speed per tendon, `[wind, unwind]` (counts/s).
    full_speed: [[f64; 2]; 3],
    speed_noise: f64,
    coast_counts: f64,
    coast_tau_s: f64,
    auto_reset: bool,
    reset_silence_s: f64,
    line_noise: f64,

    now: f64,
    boot_t: f64,
    cause: ResetCause,
    cpu: Cpu,
    plants: [TendonPlant; 3],
    jammed: [bool; 3],
    last_dir: [f64; 3],
    position: [i64; 3],
    last_edge_t: [f64; 3],
    drive_t: [f64; 3],
    moves: [Option<Move>; 3],
    /// A stopped move's `D`, sent once the tendon rests (its POSITION is where it rests).
    pending_done: [Option<(MoveResult, Option<u8>)>; 3],
    latched: [TendonState; 3],
    settings: Settings,
    last_id: Option<u8>,
    last_host_t: f64,
    reader: FrameReader,
    frame_t: f64,
    rx: VecDeque<u8>,
    tx: VecDeque<u8>,
    tx_done: f64,
    seq: u8,
    next_status_t: f64,
    inject: VecDeque<Vec<u8>>,
    rng: Rng,
    connected: bool,
    stats: SimStats,
    position_at_zero: [i64; 3],
    line_buf: Vec<u8>,
}

impl CableFwBoard {
    pub(crate) fn new(config: &SimConfig, seed: u64, now: f64) -> Self {
        let mut rng = Rng::new(seed);
        let plants =
            [0, 1, 2].map(|_| TendonPlant::new(now, config.chatter_hz.max(0.0), Rng::new(rng.next_u64())));
        let move_s = config.move_s.max(1e-3);
        let full_speed = config.counts_per_move.map(|r| r.map(|c| c.max(0.0) / move_s));
        let mut b = Self {
            byte_s: 10.0 / f64::from(config.baud.max(1)),
            full_speed,
            speed_noise: config.speed_noise.max(0.0),
            coast_counts: config.coast_counts.max(0.0),
            coast_tau_s: config.coast_tau_s.max(0.0),
            auto_reset: config.auto_reset,
            reset_silence_s: config.reset_silence_s.max(0.0),
            line_noise: config.line_noise.clamp(0.0, 1.0),
            now,
            boot_t: now,
            cause: ResetCause::Power,
            cpu: Cpu::Running,
            plants,
            jammed: [false; 3],
            last_dir: [1.0; 3],
            position: [0; 3],
            last_edge_t: [now; 3],
            drive_t: [now; 3],
            moves: [None; 3],
            pending_done: [None; 3],
            latched: [TendonState::Idle; 3],
            settings: Settings::default(),
            last_id: None,
            last_host_t: now,
            reader: FrameReader::new(),
            frame_t: now,
            rx: VecDeque::new(),
            tx: VecDeque::new(),
            tx_done: now,
            seq: 0,
            next_status_t: now + STATUS_S,
            inject: VecDeque::new(),
            rng,
            connected: true,
            stats: SimStats::default(),
            position_at_zero: [0; 3],
            line_buf: Vec::new(),
        };
        b.boot(ResetCause::Power);
        b
    }

    /// Runs the board up to `t`, appending the bytes that left the UART to `out`.
    pub(crate) fn advance(&mut self, t: f64, out: &mut Vec<u8>) {
        while self.now + TICK_S <= t {
            self.now += TICK_S;
            self.drain_uart(self.now, out);
            self.tick();
        }
        self.drain_uart(t, out);
    }

    fn drain_uart(&mut self, t: f64, out: &mut Vec<u8>) {
        while !self.tx.is_empty() && self.tx_done <= t {
            if let Some(mut b) = self.tx.pop_front() {
                if self.connected {
                    if self.line_noise > 0.0 && self.rng.uniform() < self.line_noise {
                        b = if self.rng.uniform() < 0.5 {
                            b ^ (1 << (self.rng.next_u64() % 8))
                        } else {
                            (self.rng.next_u64() & 0xFF) as u8
                        };
                    }
                    out.push(b);
                    self.stats.bytes_sent += 1;
                    if b == b'\n' {
                        self.stats.lines_sent += 1;
                    }
                }
            }
            self.tx_done += self.byte_s;
        }
        if self.tx.is_empty() {
            self.tx_done = self.tx_done.max(t);
        }
    }

    /// Bytes from the host, arrived now.
    pub(crate) fn receive(&mut self, bytes: &[u8]) {
        if matches!(self.cpu, Cpu::Resetting { .. }) {
            self.stats.rx_lost_in_reset += bytes.len() as u64;
            return;
        }
        if !bytes.is_empty() {
            self.last_host_t = self.now;
        }
        self.rx.extend(bytes);
    }

    pub(crate) fn set_connected(&mut self, connected: bool) {
        self.connected = connected;
    }

    /// A host opened the port: DTR pulses and the Uno resets (if auto-reset is on).
    pub(crate) fn host_opened(&mut self) {
        if self.auto_reset {
            self.reset(ResetCause::External);
            self.stats.auto_resets += 1;
        }
    }

    /// The board resets now (fault injection, or the reset pin).
    pub(crate) fn reset(&mut self, cause: ResetCause) {
        self.sync();
        for i in 0..3 {
            self.stop_servo(i);
            self.moves[i] = None;
        }
        self.pending_done = [None; 3];
        self.tx.clear();
        self.rx.clear();
        self.reader = FrameReader::new();
        self.cpu = Cpu::Resetting {
            until: self.now + self.reset_silence_s,
            cause,
        };
    }

    fn boot(&mut self, cause: ResetCause) {
        self.cpu = Cpu::Running;
        self.cause = cause;
        self.boot_t = self.now;
        self.position = [0; 3];
        self.latched = [TendonState::Idle; 3];
        self.settings = Settings::default();
        self.last_id = None;
        self.last_host_t = self.now;
        self.seq = 0;
        self.next_status_t = self.now + STATUS_S;
        // as the firmware: an empty line first ends any line a reset cut short
        self.send_bytes(b"\r\n");
        self.send(Message::Boot {
            version: VERSION,
            cause,
        });
    }

    pub(crate) fn inject(&mut self, bytes: &[u8]) {
        if !bytes.is_empty() {
            self.inject.push_back(bytes.to_vec());
        }
    }

    /// The board's loop hangs for `seconds`: no output, no control (the servos keep
    /// their last command).
    pub(crate) fn stall(&mut self, seconds: f64) {
        let until = self.now + seconds.max(0.0);
        self.cpu = match self.cpu {
            Cpu::Hung { until: u } => Cpu::Hung { until: u.max(until) },
            Cpu::Running => Cpu::Hung { until },
            r @ Cpu::Resetting { .. } => r,
        };
    }

    /// Jams a tendon (a caught or snapped tendon): its servo turns, the encoder sees no
    /// edge. `false` frees it.
    pub(crate) fn jam(&mut self, channel: usize, jammed: bool) {
        if channel < 3 {
            self.sync();
            self.jammed[channel] = jammed;
            if let Some(Move {
                phase: Phase::Driving { dir, frac },
                ..
            }) = self.moves[channel]
            {
                self.drive(channel, dir, frac);
            }
        }
    }

    /// The board's positions, as int16 (what `counters` means for D.9).
    pub(crate) fn counters(&self) -> [i16; 3] {
        self.position.map(|p| p as i16)
    }

    #[cfg(test)]
    pub(crate) fn board_position(&self) -> [i64; 3] {
        self.position
    }

    pub(crate) fn true_position_at_zero(&self) -> [i64; 3] {
        self.position_at_zero
    }

    pub(crate) fn true_position(&self) -> [i64; 3] {
        [0, 1, 2].map(|i| self.plants[i].position())
    }

    pub(crate) fn is_idle(&self) -> bool {
        !matches!(self.cpu, Cpu::Resetting { .. })
            && self.rx.is_empty()
            && self.moves.iter().all(Option::is_none)
            && self.pending_done.iter().all(Option::is_none)
            && self.plants.iter().all(|p| !p.is_moving())
    }

    pub(crate) fn stats(&self) -> SimStats {
        self.stats
    }

    fn send(&mut self, message: Message) {
        self.line_buf.clear();
        BoardLine {
            seq: self.seq,
            message,
        }
        .encode(&mut self.line_buf);
        self.seq = self.seq.wrapping_add(1);
        let line = std::mem::take(&mut self.line_buf);
        self.send_bytes(&line);
        self.line_buf = line;
    }

    fn send_bytes(&mut self, bytes: &[u8]) {
        if self.tx.is_empty() {
            self.tx_done = self.now + self.byte_s;
        }
        self.tx.extend(bytes.iter().copied());
    }

    /// Brings the plants to now and counts their edges in the direction last driven.
    fn sync(&mut self) {
        for i in 0..3 {
            let e = self.plants[i].advance(self.now);
            if e > 0 {
                self.position[i] += self.last_dir[i] as i64 * i64::from(e);
                self.last_edge_t[i] = self.now;
            }
        }
    }

    fn drive(&mut self, i: usize, dir: f64, frac: f64) {
        let col = if dir > 0.0 { 0 } else { 1 };
        let noise = (1.0 + self.speed_noise * self.rng.normal()).max(0.2);
        let v = if self.jammed[i] {
            0.0
        } else {
            dir * self.full_speed[i][col] * frac * noise
        };
        self.last_dir[i] = dir;
        self.plants[i].drive(self.now, v);
    }

    fn stop_servo(&mut self, i: usize) {
        if let Some(Move {
            phase: Phase::Driving { dir, frac },
            ..
        }) = self.moves[i]
        {
            let noise = (1.0 + self.speed_noise * self.rng.normal()).max(0.0);
            let coast = if self.jammed[i] {
                0.0
            } else {
                dir * self.coast_counts * frac * noise
            };
            self.plants[i].stop(self.now, coast, self.coast_tau_s);
            if let Some(m) = &mut self.moves[i] {
                m.phase = Phase::Settling;
            }
        }
    }

    /// Ends tendon `i`'s move with `result`.
    fn end_move(&mut self, i: usize, result: MoveResult) {
        self.stop_servo(i);
        if let Some(m) = self.moves[i].take() {
            self.latched[i] = match result {
                MoveResult::Ok | MoveResult::Timeout => TendonState::Idle,
                MoveResult::Stall => TendonState::Stalled,
                MoveResult::Limit => TendonState::Limit,
                MoveResult::Watchdog => TendonState::Watchdog,
                MoveResult::Stop => TendonState::EmergencyStop,
            };
            if result == MoveResult::Ok {
                self.send_done(i, result, m.id);
            } else {
                self.pending_done[i] = Some((result, m.id));
            }
        }
    }

    fn send_done(&mut self, i: usize, result: MoveResult, id: Option<u8>) {
        let tendon = Tendon::from_index(i).unwrap_or(Tendon::T1);
        self.send(Message::Done {
            tendon,
            result,
            position: self.position[i] as i32,
            id,
        });
    }

    fn tick(&mut self) {
        match self.cpu {
            Cpu::Resetting { until, cause } => {
                self.sync();
                if self.now >= until {
                    self.boot(cause);
                }
                return;
            }
            Cpu::Hung { until } => {
                self.sync();
                if self.now < until {
                    return;
                }
                self.cpu = Cpu::Running;
            }
            Cpu::Running => {}
        }
        self.sync();
        while let Some(b) = self.rx.pop_front() {
            if !self.reader.in_frame() {
                self.frame_t = self.now;
            }
            if let Some(inc) = self.reader.push(b) {
                self.incoming(inc);
            }
            if matches!(self.cpu, Cpu::Resetting { .. }) {
                return;
            }
        }
        if self.reader.in_frame() && self.now - self.frame_t > FRAME_TIMEOUT_S {
            if let Some(inc) = self.reader.expire() {
                self.incoming(inc);
            }
        }
        let any_moving = self.moves.iter().any(Option::is_some);
        let wd = f64::from(self.settings.watchdog_ms) / 1000.0;
        if any_moving && self.settings.watchdog_ms > 0 && self.now - self.last_host_t > wd {
            for i in 0..3 {
                self.end_move(i, MoveResult::Watchdog);
            }
        }
        for i in 0..3 {
            self.control(i);
            if let Some((result, id)) = self.pending_done[i] {
                if !self.plants[i].is_moving() && self.now - self.last_edge_t[i] >= QUIET_S {
                    self.pending_done[i] = None;
                    self.send_done(i, result, id);
                }
            }
        }
        if self.now >= self.next_status_t {
            self.next_status_t += STATUS_S;
            if let Some(g) = self.inject.pop_front() {
                if self.tx.is_empty() {
                    self.tx_done = self.now + self.byte_s;
                }
                self.tx.extend(g);
            }
            let states = [0, 1, 2].map(|i| {
                if self.moves[i].is_some() {
                    TendonState::Moving
                } else {
                    self.latched[i]
                }
            });
            self.send(Message::Status {
                t_ms: ((self.now - self.boot_t) * 1000.0).round() as u64 as u32,
                positions: self.position.map(|p| p as i32),
                states,
            });
        }
    }

    fn control(&mut self, i: usize) {
        let Some(m) = self.moves[i] else { return };
        let pos = self.position[i];
        if let Some((min, max)) = self.settings.limits[i] {
            if pos < i64::from(min) || pos > i64::from(max) {
                self.end_move(i, MoveResult::Limit);
                return;
            }
        }
        match m.phase {
            Phase::Driving { dir, frac } => {
                let remaining = (m.target - pos) as f64 * dir;
                if remaining <= 0.0 {
                    self.stop_servo(i);
                    return;
                }
                let stall = f64::from(self.settings.stall_ms) / 1000.0;
                if self.now - self.last_edge_t[i].max(self.drive_t[i]) > stall {
                    self.end_move(i, MoveResult::Stall);
                    return;
                }
                if self.now > m.deadline {
                    self.end_move(i, MoveResult::Timeout);
                    return;
                }
                let cruise = f64::from(self.settings.speed_pct) / 100.0;
                let want = if remaining <= SLOW_ZONE {
                    (CREEP + (cruise - CREEP) * (remaining - 1.0) / SLOW_ZONE)
                        .clamp(CREEP.min(cruise), cruise)
                } else {
                    cruise
                };
                if (want - frac).abs() > 0.05 {
                    self.drive(i, dir, want);
                    if let Some(mv) = &mut self.moves[i] {
                        mv.phase = Phase::Driving { dir, frac: want };
                    }
                }
            }
            Phase::Settling => {
                if self.plants[i].is_moving() || self.now - self.last_edge_t[i] < QUIET_S {
                    return;
                }
                if pos == m.target {
                    self.end_move(i, MoveResult::Ok);
                } else if self.now > m.deadline {
                    self.end_move(i, MoveResult::Timeout);
                } else {
                    let dir = if m.target > pos { 1.0 } else { -1.0 };
                    self.start_driving(i, dir, CREEP.min(f64::from(self.settings.speed_pct) / 100.0));
                }
            }
        }
    }

    fn start_driving(&mut self, i: usize, dir: f64, frac: f64) {
        self.drive_t[i] = self.now;
        self.drive(i, dir, frac);
        if let Some(m) = &mut self.moves[i] {
            m.phase = Phase::Driving { dir, frac };
        }
    }

    /// Starts (or replaces) tendon `i`'s move to `target`.
    fn start_move(&mut self, i: usize, target: i64, id: Option<u8>) {
        let old = self.moves[i];
        self.pending_done[i] = None;
        let distance = (target - self.position[i]).unsigned_abs() as f64;
        self.latched[i] = TendonState::Idle;
        self.stats.moves += 1;
        let deadline = self.now + 2.0 + 0.05 * distance;
        let phase = match old {
            Some(Move { phase, .. }) => phase,
            None => Phase::Settling,
        };
        if old.is_none() && target == self.position[i] && !self.plants[i].is_moving() {
            let tendon = Tendon::from_index(i).unwrap_or(Tendon::T1);
            self.send(Message::Done {
                tendon,
                result: MoveResult::Ok,
                position: self.position[i] as i32,
                id,
            });
            return;
        }
        self.moves[i] = Some(Move {
            target,
            id,
            deadline,
            phase,
        });
        // A servo driving the wrong way for the new target stops first; never reverse
        // while the tendon moves (the settling phase waits for the encoder to be quiet).
        if let Phase::Driving { dir, .. } = phase {
            if (target - self.position[i]) as f64 * dir <= 0.0 {
                self.stop_servo(i);
            }
        } else if !self.plants[i].is_moving() && self.now - self.last_edge_t[i] >= QUIET_S {
            let dir = if target > self.position[i] { 1.0 } else { -1.0 };
            self.start_driving(i, dir, f64::from(self.settings.speed_pct) / 100.0);
        }
    }

    fn within_limits(&self, i: usize, target: i64) -> bool {
        self.settings.limits[i].is_none_or(|(lo, hi)| (i64::from(lo)..=i64::from(hi)).contains(&target))
    }

    fn answer(&mut self, id: Option<u8>, result: Result<(), Refusal>) {
        self.send(Message::Answer { id, result });
    }

    fn incoming(&mut self, inc: Incoming) {
        match inc {
            Incoming::EmergencyStop => {
                for i in 0..3 {
                    self.end_move(i, MoveResult::Stop);
                    self.latched[i] = TendonState::EmergencyStop;
                }
            }
            Incoming::Refused(e) => self.answer(e.id, Err(e.refusal)),
            Incoming::Single(b) => self.key(b),
            Incoming::Frame(f) => self.frame(f),
        }
    }

    fn key(&mut self, b: u8) {
        if b == b'?' {
            self.send(Message::Info {
                version: VERSION,
                cause: self.cause,
                uptime_ms: ((self.now - self.boot_t) * 1000.0) as u64 as u32,
            });
            return;
        }
        match Command::from_byte(b) {
            Some(Command::Move { tendon, direction }) => {
                let i = tendon.index();
                let from = self.moves[i].map_or(self.position[i], |m| m.target);
                let sign = if direction == Direction::Wind { 1 } else { -1 };
                let target = from + sign * i64::from(self.settings.jog);
                if self.within_limits(i, target) {
                    self.start_move(i, target, None);
                }
            }
            Some(Command::Reset) => {
                for i in 0..3 {
                    self.end_move(i, MoveResult::Stop);
                }
                self.zero();
                self.stats.counter_resets += 1;
            }
            None => {}
        }
    }

    fn zero(&mut self) {
        self.position = [0; 3];
        self.position_at_zero = self.true_position();
    }

    fn frame(&mut self, f: Frame) {
        if self.last_id == Some(f.id) {
            // A retransmission: answered again, not executed twice.
            self.answer(Some(f.id), Ok(()));
            return;
        }
        let id = Some(f.id);
        let refuse = |s: &mut Self, r| s.answer(id, Err(r));
        match f.request {
            Request::Goto(p) => {
                let targets = p.map(i64::from);
                if !(0..3).all(|i| self.within_limits(i, targets[i])) {
                    return refuse(self, Refusal::Limit);
                }
                self.accept(f.id);
                for (i, &t) in targets.iter().enumerate() {
                    self.start_move(i, t, id);
                }
            }
            Request::MoveTo { tendon, position } => {
                let i = tendon.index();
                if !self.within_limits(i, i64::from(position)) {
                    return refuse(self, Refusal::Limit);
                }
                self.accept(f.id);
                self.start_move(i, i64::from(position), id);
            }
            Request::MoveBy { tendon, delta } => {
                let i = tendon.index();
                let from = self.moves[i].map_or(self.position[i], |m| m.target);
                let target = from + i64::from(delta);
                if i32::try_from(target).is_err() {
                    return refuse(self, Refusal::Range);
                }
                if !self.within_limits(i, target) {
                    return refuse(self, Refusal::Limit);
                }
                self.accept(f.id);
                self.start_move(i, target, id);
            }
            Request::Speed(v) => {
                self.settings.speed_pct = v;
                self.accept(f.id);
            }
            Request::Limits { tendon, min, max } => {
                self.settings.limits[tendon.index()] = Some((min, max));
                self.accept(f.id);
            }
            Request::Jog(j) => {
                self.settings.jog = j;
                self.accept(f.id);
            }
            Request::Watchdog(w) => {
                self.settings.watchdog_ms = w;
                self.accept(f.id);
            }
            Request::StallTime(t) => {
                self.settings.stall_ms = t;
                self.accept(f.id);
            }
            Request::Ping => self.accept(f.id),
            Request::Zero => {
                if self.moves.iter().any(Option::is_some) {
                    return refuse(self, Refusal::Busy);
                }
                self.zero();
                self.accept(f.id);
            }
            Request::Clear => {
                for (i, l) in self.latched.iter_mut().enumerate() {
                    if self.moves[i].is_none() {
                        *l = TendonState::Idle;
                    }
                }
                self.accept(f.id);
            }
        }
    }

    fn accept(&mut self, id: u8) {
        self.last_id = Some(id);
        self.answer(Some(id), Ok(()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::cable_fw::{LineReader, Received};

    fn quiet() -> SimConfig {
        SimConfig {
            speed_noise: 0.0,
            auto_reset: false,
            ..SimConfig::default()
        }
    }

    struct Run {
        board: CableFwBoard,
        reader: LineReader,
        t: f64,
        lines: Vec<BoardLine>,
        noise: usize,
    }

    impl Run {
        fn new(config: &SimConfig) -> Self {
            Self {
                board: CableFwBoard::new(config, 5, 0.0),
                reader: LineReader::new(),
                t: 0.0,
                lines: Vec::new(),
                noise: 0,
            }
        }

        fn run(&mut self, seconds: f64) {
            let end = self.t + seconds;
            let mut out = Vec::new();
            while self.t < end {
                self.t += 0.01;
                self.board.advance(self.t, &mut out);
                let (lines, noise) = (&mut self.lines, &mut self.noise);
                self.reader.feed(&out, |r| match r {
                    Received::Line(l) => lines.push(l),
                    Received::Noise { .. } => *noise += 1,
                });
                out.clear();
            }
        }

        fn send(&mut self, id: u8, request: Request) {
            self.board.receive(&Frame { id, request }.to_bytes());
        }

        fn done(&self) -> Vec<(Tendon, MoveResult, i32, Option<u8>)> {
            self.lines
                .iter()
                .filter_map(|l| match l.message {
                    Message::Done {
                        tendon,
                        result,
                        position,
                        id,
                    } => Some((tendon, result, position, id)),
                    _ => None,
                })
                .collect()
        }
    }

    #[test]
    fn boots_with_a_boot_line_then_status_at_10_hz_in_sequence() {
        let mut r = Run::new(&quiet());
        r.run(1.05);
        assert_eq!(
            r.lines[0],
            BoardLine {
                seq: 0,
                message: Message::Boot {
                    version: VERSION,
                    cause: ResetCause::Power
                }
            }
        );
        assert_eq!(r.lines.len(), 11, "{:?}", r.lines);
        for (k, l) in r.lines.iter().enumerate() {
            assert_eq!(usize::from(l.seq), k);
        }
    }

    #[test]
    fn goto_is_exact_with_coasting_and_answers_before_done() {
        let mut r = Run::new(&SimConfig {
            coast_counts: 2.0,
            ..SimConfig::default()
        });
        r.run(0.3);
        r.send(7, Request::Goto([120, -35, 3]));
        r.run(0.5);
        // Keep the watchdog fed.
        for k in 0..20 {
            r.send(8 + k, Request::Ping);
            r.run(0.5);
        }
        let a = r
            .lines
            .iter()
            .position(|l| {
                l.message
                    == Message::Answer {
                        id: Some(7),
                        result: Ok(()),
                    }
            })
            .unwrap();
        let done = r.done();
        assert_eq!(done.len(), 3, "{done:?}");
        for (t, res, p, id) in &done {
            assert_eq!(*res, MoveResult::Ok);
            assert_eq!(*id, Some(7));
            assert_eq!(i64::from(*p), [120, -35, 3][t.index()]);
        }
        let first_d = r
            .lines
            .iter()
            .position(|l| matches!(l.message, Message::Done { .. }))
            .unwrap();
        assert!(a < first_d);
        assert_eq!(r.board.true_position(), [120, -35, 3]);
        assert_eq!(r.board.board_position(), [120, -35, 3]);
        assert!(r.board.is_idle());
    }

    #[test]
    fn a_repeated_id_is_answered_but_not_executed_twice() {
        let mut r = Run::new(&quiet());
        r.run(0.2);
        r.send(
            3,
            Request::MoveBy {
                tendon: Tendon::T2,
                delta: -4,
            },
        );
        r.run(0.05);
        r.send(
            3,
            Request::MoveBy {
                tendon: Tendon::T2,
                delta: -4,
            },
        );
        r.run(2.0);
        let answers = r
            .lines
            .iter()
            .filter(|l| {
                l.message
                    == Message::Answer {
                        id: Some(3),
                        result: Ok(()),
                    }
            })
            .count();
        assert_eq!(answers, 2);
        assert_eq!(r.board.board_position()[1], -4);
    }

    #[test]
    fn limits_refuse_and_stop() {
        let mut r = Run::new(&quiet());
        r.run(0.2);
        r.send(
            1,
            Request::Limits {
                tendon: Tendon::T1,
                min: 0,
                max: 10,
            },
        );
        r.send(
            2,
            Request::MoveTo {
                tendon: Tendon::T1,
                position: 11,
            },
        );
        r.run(0.2);
        assert!(r.lines.iter().any(|l| l.message
            == Message::Answer {
                id: Some(2),
                result: Err(Refusal::Limit)
            }));
        assert_eq!(r.board.board_position(), [0; 3]);
    }

    #[test]
    fn a_jammed_tendon_stalls_and_host_silence_trips_the_watchdog() {
        let mut r = Run::new(&quiet());
        r.run(0.2);
        r.board.jam(0, true);
        r.send(
            1,
            Request::MoveTo {
                tendon: Tendon::T1,
                position: 50,
            },
        );
        r.run(0.6);
        assert_eq!(r.done(), vec![(Tendon::T1, MoveResult::Stall, 0, Some(1))]);
        r.board.jam(0, false);
        r.send(
            2,
            Request::MoveTo {
                tendon: Tendon::T2,
                position: 500,
            },
        );
        r.run(1.5);
        let d = r.done();
        assert_eq!(d.len(), 2, "{d:?}");
        assert_eq!(d[1].1, MoveResult::Watchdog);
        assert_eq!(i64::from(d[1].2), r.board.board_position()[1]);
        r.run(0.5);
        assert!(r.board.is_idle());
        assert_eq!(r.board.true_position(), r.board.board_position());
    }

    #[test]
    fn keys_of_d9_jog_count_exact_and_seven_stops_and_zeroes() {
        let mut r = Run::new(&quiet());
        r.run(0.2);
        r.board.receive(b"zzs");
        r.run(2.0);
        assert_eq!(r.board.board_position(), [10, -5, 0]);
        r.board.receive(b"7");
        r.run(0.2);
        assert_eq!(r.board.board_position(), [0; 3]);
        assert_eq!(r.board.true_position_at_zero(), [10, -5, 0]);
    }

    #[test]
    fn line_noise_is_detected_never_taken() {
        let mut r = Run::new(&SimConfig {
            line_noise: 0.01,
            ..quiet()
        });
        r.run(0.2);
        r.board.receive(b"zzz");
        r.run(20.0);
        assert!(r.noise > 5, "{}", r.noise);
        for l in &r.lines {
            if let Message::Status { positions, .. } = l.message {
                assert!(
                    (0..=15).contains(&positions[0]) && positions[1] == 0 && positions[2] == 0,
                    "{l:?}"
                );
            }
        }
    }
}
