//! The D.9 firmware on an Arduino Uno, as a state machine in simulated time (no I/O).
//!
//! What is modelled, and how:
//! * The main loop: stop the servos; if a byte is waiting, read one and act on it (a move
//!   runs its servo for `servotime` in a blocking `delay`, '7' zeroes the counters, other
//!   bytes are ignored); print `c1 c2 c3 ` and CRLF. The counters are read when a line
//!   starts printing.
//! * The UART: one byte every 10 bits at the baud rate. `Serial.print` puts bytes into a
//!   64-byte transmit ring (63 usable, as in the Arduino core) and blocks while it is
//!   full, so lines go out exactly as fast as 9600 baud allows, and what was queued
//!   before a move drains during the first ~66 ms of the move; then the line is silent
//!   until the move ends.
//! * The receive ring: 64 bytes (63 usable); bytes arriving while it is full are lost.
//! * Counters: 16-bit, incremented on every encoder edge (both edges, either direction),
//!   wrapping from 32767 to -32768. A line read while edges are arriving just after the
//!   low byte rolled over is torn (low byte read before the carry, high byte after) with
//!   the configured probability.
//! * The auto-reset when a host opens the port: silence for `reset_silence` (the
//!   bootloader), bytes received meanwhile lost, then the counters start from zero. The
//!   tendons stay where they are.

use std::collections::VecDeque;

use super::plant::{Rng, TendonPlant};
use super::SimConfig;
use crate::protocol::{Command, Direction, Sample};

#[derive(Debug, Clone, Copy, PartialEq)]
enum Cpu {
    /// At the top of `loop()`.
    Loop,
    /// Inside `Serial.print`, pushing the current line into the transmit ring.
    Printing,
    /// In the `delay(servotime)` of a move.
    Moving { until: f64, tendon: usize, sign: f64 },
    /// In the bootloader after a reset.
    Resetting { until: f64 },
    /// Hung (fault injection).
    Stalled { until: f64 },
}

impl Cpu {
    fn deadline(&self) -> f64 {
        match *self {
            Cpu::Moving { until, .. } | Cpu::Resetting { until } | Cpu::Stalled { until } => until,
            Cpu::Loop | Cpu::Printing => f64::INFINITY,
        }
    }
}

/// Counters of what the simulated board did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SimStats {
    /// Count lines whose CR left the UART while a host had the port open (a decoder has
    /// them from then on).
    pub lines_sent: u64,
    /// Bytes that left the UART while a host had the port open (count lines and injected
    /// garbage).
    pub bytes_sent: u64,
    /// Bytes lost because the receive ring was full.
    pub rx_dropped: u64,
    /// Bytes lost because they arrived during a reset.
    pub rx_lost_in_reset: u64,
    /// Moves executed.
    pub moves: u64,
    /// Resets by '7'.
    pub counter_resets: u64,
    /// Auto-resets on host open.
    pub auto_resets: u64,
    /// Lines printed with a torn value.
    pub torn_lines: u64,
}

/// The simulated board. See the [module documentation](self).
#[derive(Debug)]
pub(crate) struct Firmware {
    byte_s: f64,
    move_s: f64,
    rates: [[f64; 2]; 3],
    speed_noise: f64,
    coast_counts: f64,
    coast_tau_s: f64,
    tear_probability: f64,
    auto_reset: bool,
    reset_silence_s: f64,
    rx_cap: usize,
    tx_cap: usize,
    origin: [i16; 3],

    now: f64,
    counters: [i16; 3],
    rolled: [bool; 3],
    plants: [TendonPlant; 3],
    rx: VecDeque<u8>,
    /// Bytes queued for the UART; the CR of a count line carries its counts.
    tx: VecDeque<(u8, Option<[i16; 3]>)>,
    tx_done: f64,
    cpu: Cpu,
    line: Vec<u8>,
    line_pos: usize,
    line_tag: Option<[i16; 3]>,
    inject: VecDeque<Vec<u8>>,
    tear_next: [bool; 3],
    rng: Rng,
    log: Option<Vec<[i16; 3]>>,
    connected: bool,
    stats: SimStats,
    /// The true positions when '7' last zeroed the counters.
    position_at_zero: [i64; 3],
}

impl Firmware {
    pub(crate) fn new(config: &SimConfig, seed: u64, now: f64) -> Self {
        let mut rng = Rng::new(seed);
        let plants =
            [0, 1, 2].map(|_| TendonPlant::new(now, config.chatter_hz.max(0.0), Rng::new(rng.next_u64())));
        Self {
            byte_s: 10.0 / f64::from(config.baud.max(1)),
            move_s: config.move_s.max(0.0),
            rates: config.counts_per_move,
            speed_noise: config.speed_noise.max(0.0),
            coast_counts: config.coast_counts.max(0.0),
            coast_tau_s: config.coast_tau_s.max(0.0),
            tear_probability: config.tear_probability.clamp(0.0, 1.0),
            auto_reset: config.auto_reset,
            reset_silence_s: config.reset_silence_s.max(0.0),
            rx_cap: config.rx_buffer.saturating_sub(1),
            tx_cap: config.tx_buffer.saturating_sub(1).max(1),
            origin: config.counter_origin,
            now,
            counters: config.counter_origin,
            rolled: [false; 3],
            plants,
            rx: VecDeque::new(),
            tx: VecDeque::new(),
            tx_done: now,
            cpu: Cpu::Loop,
            line: Vec::new(),
            line_pos: 0,
            line_tag: None,
            inject: VecDeque::new(),
            tear_next: [false; 3],
            rng,
            log: config.log_lines.then(Vec::new),
            connected: true,
            stats: SimStats::default(),
            position_at_zero: [0; 3],
        }
    }

    /// Runs the board up to `t`, appending the bytes that left the UART to `out`.
    pub(crate) fn advance(&mut self, t: f64, out: &mut Vec<u8>) {
        loop {
            self.run_cpu();
            let t_uart = if self.tx.is_empty() {
                f64::INFINITY
            } else {
                self.tx_done
            };
            let t_cpu = self.cpu.deadline();
            let next = t_uart.min(t_cpu);
            if next > t {
                break;
            }
            self.now = self.now.max(next);
            if t_uart <= t_cpu {
                if let Some((b, tag)) = self.tx.pop_front() {
                    if self.connected {
                        out.push(b);
                        self.stats.bytes_sent += 1;
                        if let Some(c) = tag {
                            self.stats.lines_sent += 1;
                            if let Some(log) = &mut self.log {
                                log.push(c);
                            }
                        }
                    }
                }
                if !self.tx.is_empty() {
                    self.tx_done += self.byte_s;
                }
            } else {
                self.cpu_event();
            }
        }
        self.now = self.now.max(t);
        self.sync();
    }

    /// Bytes from the host, arrived now.
    pub(crate) fn receive(&mut self, bytes: &[u8]) {
        for &b in bytes {
            if matches!(self.cpu, Cpu::Resetting { .. }) {
                self.stats.rx_lost_in_reset += 1;
            } else if self.rx.len() < self.rx_cap {
                self.rx.push_back(b);
            } else {
                self.stats.rx_dropped += 1;
            }
        }
    }

    /// Whether a host has the port open: while none has, what the UART sends is lost
    /// and not counted in the statistics or the line log.
    pub(crate) fn set_connected(&mut self, connected: bool) {
        self.connected = connected;
    }

    /// A host opened the port: DTR pulses and the Uno resets (if auto-reset is on).
    pub(crate) fn host_opened(&mut self) {
        if !self.auto_reset {
            return;
        }
        self.reset();
        self.stats.auto_resets += 1;
    }

    /// The board resets now (the reset pin, or a brown-out): the bootloader's silence,
    /// then the counters restart from zero. The tendons stay where they are.
    pub(crate) fn reset(&mut self) {
        self.sync();
        if let Cpu::Moving { tendon, .. } = self.cpu {
            self.plants[tendon].stop(self.now, 0.0, self.coast_tau_s);
        }
        self.tx.clear();
        self.line.clear();
        self.line_pos = 0;
        self.rx.clear();
        self.cpu = Cpu::Resetting {
            until: self.now + self.reset_silence_s,
        };
    }

    /// Queues bytes to be sent at the next line boundary (line noise, a foreign sender).
    pub(crate) fn inject(&mut self, bytes: &[u8]) {
        if !bytes.is_empty() {
            self.inject.push_back(bytes.to_vec());
        }
    }

    /// Hangs the board for `seconds` from now (after the line it is printing).
    pub(crate) fn stall(&mut self, seconds: f64) {
        let until = self.now + seconds.max(0.0);
        match self.cpu {
            Cpu::Loop | Cpu::Printing => {
                // Finish the line being printed first, so the stall is clean.
                while self.line_pos < self.line.len() {
                    if self.tx.is_empty() {
                        self.tx_done = self.now + self.byte_s;
                    }
                    self.push_line_byte();
                }
                self.cpu = Cpu::Stalled { until };
            }
            Cpu::Stalled { until: u } => self.cpu = Cpu::Stalled { until: u.max(until) },
            Cpu::Moving { .. } | Cpu::Resetting { .. } => {}
        }
    }

    /// The next printed line shows a torn value on `channel`.
    pub(crate) fn tear_next(&mut self, channel: usize) {
        if let Some(t) = self.tear_next.get_mut(channel) {
            *t = true;
        }
    }

    /// Sets the counters (test hook: a long session's counters without the moves).
    pub(crate) fn preset_counters(&mut self, counts: [i16; 3]) {
        self.sync();
        self.counters = counts;
    }

    pub(crate) fn counters(&self) -> [i16; 3] {
        self.counters
    }

    /// The true positions when '7' last zeroed the counters (zero before any).
    pub(crate) fn true_position_at_zero(&self) -> [i64; 3] {
        self.position_at_zero
    }

    pub(crate) fn true_position(&self) -> [i64; 3] {
        [0, 1, 2].map(|i| self.plants[i].position())
    }

    /// No move running, no tendon coasting, nothing queued.
    pub(crate) fn is_idle(&self) -> bool {
        !matches!(self.cpu, Cpu::Moving { .. } | Cpu::Resetting { .. })
            && self.rx.is_empty()
            && self.plants.iter().all(|p| !p.is_moving())
    }

    pub(crate) fn stats(&self) -> SimStats {
        self.stats
    }

    pub(crate) fn transmitted_lines(&self) -> Vec<[i16; 3]> {
        self.log.clone().unwrap_or_default()
    }

    /// Brings the plants to `now` and counts their edges.
    fn sync(&mut self) {
        for i in 0..3 {
            let e = self.plants[i].advance(self.now);
            if e > 0 {
                let low = (self.counters[i] as u16 & 0xFF) as u32;
                if low + e > 0xFF {
                    self.rolled[i] = true;
                }
                self.counters[i] = self.counters[i].wrapping_add((e & 0xFFFF) as u16 as i16);
            }
        }
    }

    fn run_cpu(&mut self) {
        loop {
            match self.cpu {
                Cpu::Loop => {
                    if let Some(b) = self.rx.pop_front() {
                        match Command::from_byte(b) {
                            Some(Command::Move { tendon, direction }) => {
                                self.start_move(tendon.index(), direction);
                                return;
                            }
                            Some(Command::Reset) => {
                                self.sync();
                                self.counters = self.origin;
                                self.position_at_zero = self.true_position();
                                self.stats.counter_resets += 1;
                            }
                            None => {}
                        }
                    }
                    if let Some(g) = self.inject.pop_front() {
                        self.line = g;
                        self.line_tag = None;
                    } else {
                        self.format_line();
                    }
                    self.line_pos = 0;
                    self.cpu = Cpu::Printing;
                }
                Cpu::Printing => {
                    while self.line_pos < self.line.len() && self.tx.len() < self.tx_cap {
                        if self.tx.is_empty() {
                            self.tx_done = self.now + self.byte_s;
                        }
                        self.push_line_byte();
                    }
                    if self.line_pos < self.line.len() {
                        return;
                    }
                    self.cpu = Cpu::Loop;
                }
                Cpu::Moving { .. } | Cpu::Resetting { .. } | Cpu::Stalled { .. } => return,
            }
        }
    }

    /// Queues the next byte of the current line. A count line is tagged on its CR: from
    /// that byte on, a decoder has the whole line.
    fn push_line_byte(&mut self) {
        let tagged = self.line_tag.is_some() && self.line_pos + 2 == self.line.len();
        let tag = if tagged { self.line_tag } else { None };
        self.tx.push_back((self.line[self.line_pos], tag));
        self.line_pos += 1;
    }

    fn start_move(&mut self, tendon: usize, direction: Direction) {
        self.sync();
        let sign = direction.sign() as f64;
        let col = if direction == Direction::Wind { 0 } else { 1 };
        let per_move = self.rates[tendon][col].max(0.0);
        let factor = (1.0 + self.speed_noise * self.rng.normal()).max(0.0);
        let v = if self.move_s > 0.0 {
            sign * per_move * factor / self.move_s
        } else {
            0.0
        };
        self.plants[tendon].drive(self.now, v);
        self.cpu = Cpu::Moving {
            until: self.now + self.move_s,
            tendon,
            sign,
        };
        self.stats.moves += 1;
    }

    fn cpu_event(&mut self) {
        match self.cpu {
            Cpu::Moving { until, tendon, sign } => {
                self.now = self.now.max(until);
                self.sync();
                let factor = (1.0 + self.speed_noise * self.rng.normal()).max(0.0);
                let coast = sign * self.coast_counts * factor;
                self.plants[tendon].stop(self.now, coast, self.coast_tau_s);
                self.cpu = Cpu::Loop;
            }
            Cpu::Resetting { until } => {
                self.now = self.now.max(until);
                self.sync();
                self.counters = self.origin;
                self.rolled = [false; 3];
                self.rx.clear();
                self.cpu = Cpu::Loop;
            }
            Cpu::Stalled { .. } => self.cpu = Cpu::Loop,
            Cpu::Loop | Cpu::Printing => {}
        }
    }

    fn format_line(&mut self) {
        self.sync();
        let mut printed = self.counters;
        let mut torn = false;
        for (i, p) in printed.iter_mut().enumerate() {
            if self.tear_next[i] {
                // The signature of a torn read: the high byte off by one.
                *p = p.wrapping_add(256);
                self.tear_next[i] = false;
                torn = true;
            } else if self.rolled[i]
                && self.plants[i].is_moving()
                && self.tear_probability > 0.0
                && self.plants[i].rng().uniform() < self.tear_probability
            {
                // Low byte read before the carrying edge (0xFF), high byte after.
                *p = (*p as u16 | 0x00FF) as i16;
                torn = true;
            }
            self.rolled[i] = false;
        }
        if torn {
            self.stats.torn_lines += 1;
        }
        self.line.clear();
        Sample { counts: printed }.encode(&mut self.line);
        self.line_tag = Some(printed);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{Decoder, DecoderConfig, Event};

    /// Exact moves of 20 counts (servo 2 winds 26.7), larger than the default so that
    /// the wrap and reset tests need few of them.
    fn quiet() -> SimConfig {
        SimConfig {
            counts_per_move: [[20.0, 20.0], [20.0 * 4.0 / 3.0, 20.0], [20.0, 20.0]],
            speed_noise: 0.0,
            coast_counts: 0.0,
            tear_probability: 0.0,
            log_lines: true,
            ..SimConfig::default()
        }
    }

    fn decode(bytes: &[u8]) -> Vec<[i16; 3]> {
        let mut d = Decoder::new(DecoderConfig {
            skip_first_line: false,
            max_step: 0,
        });
        d.feed_collect(bytes)
            .into_iter()
            .map(|e| match e {
                Event::Sample(s) => s.counts,
                Event::Fault(f) => panic!("{f}"),
            })
            .collect()
    }

    #[test]
    fn streams_at_the_baud_rate() {
        let mut fw = Firmware::new(&quiet(), 1, 0.0);
        let mut out = Vec::new();
        fw.advance(10.0, &mut out);
        // 960 bytes per second, lines of "0 0 0 \r\n" (8 bytes): 1200 lines in 10 s.
        assert!((9599..=9600).contains(&out.len()), "{}", out.len());
        let lines = decode(&out);
        assert_eq!(lines.len() as u64, fw.stats().lines_sent);
        assert_eq!(lines, fw.transmitted_lines());
        assert!(lines.iter().all(|c| *c == [0, 0, 0]));
    }

    #[test]
    fn a_move_is_silent_and_counts_both_edges() {
        let mut fw = Firmware::new(&quiet(), 1, 0.0);
        let mut out = Vec::new();
        fw.advance(1.0, &mut out);
        let before = out.len();
        fw.receive(b"c");
        // Within 200 ms the queued bytes (< 64) drain, then silence until the move ends.
        let mut during = Vec::new();
        fw.advance(1.15, &mut during);
        assert!(during.len() <= 63 + 8, "{}", during.len());
        let mut silent = Vec::new();
        fw.advance(1.19, &mut silent);
        assert!(silent.is_empty(), "{silent:?}");
        let mut after = Vec::new();
        fw.advance(1.5, &mut after);
        let mut all = out.clone();
        all.extend(&during);
        all.extend(&after);
        let lines = decode(&all);
        assert_eq!(lines.last(), Some(&[0, 0, 20]));
        assert_eq!(fw.true_position(), [0, 0, 20]);
        assert!(before > 0);
        // Unwinding also counts up; the true position goes back.
        fw.receive(b"d");
        let mut more = Vec::new();
        fw.advance(2.0, &mut more);
        assert_eq!(fw.counters(), [0, 0, 40]);
        assert_eq!(fw.true_position(), [0, 0, 0]);
    }

    #[test]
    fn reset_command_and_wrap() {
        let cfg = SimConfig {
            counter_origin: [32760, 0, 0],
            ..quiet()
        };
        let mut fw = Firmware::new(&cfg, 1, 0.0);
        let mut out = Vec::new();
        fw.receive(b"z");
        fw.advance(1.0, &mut out);
        assert_eq!(fw.counters(), [32760i16.wrapping_add(20), 0, 0]);
        assert!(fw.counters()[0] < 0, "wrapped");
        fw.receive(b"7");
        fw.advance(1.1, &mut out);
        assert_eq!(fw.counters(), [32760, 0, 0]);
        assert_eq!(fw.stats().counter_resets, 1);
    }

    #[test]
    fn receive_ring_drops_overflow() {
        let mut fw = Firmware::new(&quiet(), 1, 0.0);
        let mut out = Vec::new();
        fw.receive(b"z");
        fw.advance(0.01, &mut out);
        // During the move, 100 more bytes arrive: 63 fit.
        fw.receive(&[b'q'; 100]);
        assert_eq!(fw.stats().rx_dropped, 37);
    }

    #[test]
    fn auto_reset_loses_bytes_and_zeroes() {
        let mut fw = Firmware::new(&quiet(), 1, 0.0);
        let mut out = Vec::new();
        fw.receive(b"z");
        fw.advance(1.0, &mut out);
        assert_eq!(fw.counters(), [20, 0, 0]);
        fw.host_opened();
        fw.receive(b"zz");
        let mut silent = Vec::new();
        fw.advance(1.49, &mut silent);
        assert!(silent.is_empty());
        fw.advance(2.0, &mut silent);
        assert_eq!(fw.counters(), [0, 0, 0]);
        assert_eq!(fw.true_position(), [20, 0, 0]);
        assert_eq!(fw.stats().rx_lost_in_reset, 2);
        assert_eq!(decode(&silent)[0], [0, 0, 0]);
    }

    #[test]
    fn forced_tear_shifts_the_high_byte() {
        let mut fw = Firmware::new(&quiet(), 1, 0.0);
        let mut out = Vec::new();
        fw.advance(0.1, &mut out);
        fw.tear_next(1);
        let mut more = Vec::new();
        fw.advance(0.2, &mut more);
        assert!(decode(&[out, more].concat()).contains(&[0, 256, 0]));
        assert_eq!(fw.stats().torn_lines, 1);
    }
}
