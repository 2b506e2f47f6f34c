//! A simulated board as an in-process [`Link`](crate::transport::Link) on virtual time:
//! no pseudo-terminal, no thread, fully deterministic.
//!
//! Every `read` moves the shared [`VirtualClock`] forward by one step (2 ms by default)
//! and returns what the board sent meanwhile; `write` hands the bytes to the board at
//! the current time. The board behaves exactly like the one behind a pseudo-terminal
//! (same [`Firmware`](super::firmware)); creating it counts as the host opening the
//! port (so it auto-resets, if configured).

use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::sync::Arc;

use super::board::SimBoard;
use super::firmware::SimStats;
use super::SimConfig;
use crate::clock::{Clock, VirtualClock};
use crate::protocol::Tendon;

/// One simulated board in the same process, on a [`VirtualClock`].
#[derive(Debug)]
pub struct VirtualBoard {
    fw: SimBoard,
    clock: Arc<VirtualClock>,
    step_s: f64,
    pending: VecDeque<u8>,
    scratch: Vec<u8>,
}

impl VirtualBoard {
    /// A board with `config` (its clock is ignored: `clock` is used) and `seed`, just
    /// opened by the host.
    pub fn new(config: &SimConfig, seed: u64, clock: Arc<VirtualClock>) -> Self {
        let mut fw = SimBoard::new(config, seed, clock.now());
        fw.host_opened();
        Self {
            fw,
            clock,
            step_s: 0.002,
            pending: VecDeque::new(),
            scratch: Vec::new(),
        }
    }

    /// How far each read moves the clock (s; 2 ms by default).
    pub fn set_step(&mut self, seconds: f64) {
        if seconds > 0.0 && seconds.is_finite() {
            self.step_s = seconds;
        }
    }

    fn run(&mut self) {
        self.fw.advance(self.clock.now(), &mut self.scratch);
        self.pending.extend(self.scratch.drain(..));
    }

    /// The true signed positions (edges, wind positive).
    pub fn true_position(&self) -> [i64; 3] {
        self.fw.true_position()
    }

    /// The firmware's counters.
    pub fn counters(&self) -> [i16; 3] {
        self.fw.counters()
    }

    /// What the board did so far.
    pub fn stats(&self) -> SimStats {
        self.fw.stats()
    }

    /// Whether nothing moves and no command waits.
    pub fn is_idle(&self) -> bool {
        self.fw.is_idle()
    }

    /// The next line shows a torn read of `tendon`'s counter.
    pub fn tear_next(&mut self, tendon: Tendon) {
        self.fw.tear_next(tendon.index());
    }

    /// The board resets now (see [`super::SimHandle::reset_board`]).
    pub fn reset_board(&mut self) {
        self.run();
        self.fw.reset();
    }

    /// cable-fw only: jams or frees a tendon (see [`super::SimHandle::jam`]).
    pub fn jam(&mut self, tendon: Tendon, jammed: bool) {
        self.run();
        self.fw.jam(tendon.index(), jammed);
    }

    /// The board hangs for `seconds`.
    pub fn stall(&mut self, seconds: f64) {
        self.run();
        self.fw.stall(seconds);
    }

    /// Sends `bytes` at the next line boundary.
    pub fn inject(&mut self, bytes: &[u8]) {
        self.fw.inject(bytes);
    }
}

impl Read for VirtualBoard {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        self.clock.advance(self.step_s);
        self.run();
        if self.pending.is_empty() {
            return Err(io::Error::new(io::ErrorKind::TimedOut, "no data"));
        }
        let n = buf.len().min(self.pending.len());
        for (dst, src) in buf.iter_mut().zip(self.pending.drain(..n)) {
            *dst = src;
        }
        Ok(n)
    }
}

impl Write for VirtualBoard {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.run();
        self.fw.receive(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}
