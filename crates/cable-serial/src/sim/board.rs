//! The firmware a simulated board runs: the D.9 simulation or the cable-fw one, behind
//! one interface for the pseudo-terminal and in-process links.

use super::cable_fw_board::CableFwBoard;
use super::firmware::{Firmware as D9Board, SimStats};
use super::SimConfig;
use crate::protocol::cable_fw::ResetCause;
use crate::protocol::Firmware;

/// One simulated board of either firmware.
#[derive(Debug)]
pub(crate) enum SimBoard {
    D9(Box<D9Board>),
    CableFw(Box<CableFwBoard>),
}

impl SimBoard {
    pub(crate) fn new(config: &SimConfig, seed: u64, now: f64) -> Self {
        match config.firmware {
            Firmware::D9 => SimBoard::D9(Box::new(D9Board::new(config, seed, now))),
            Firmware::CableFw => SimBoard::CableFw(Box::new(CableFwBoard::new(config, seed, now))),
        }
    }

    pub(crate) fn firmware(&self) -> Firmware {
        match self {
            SimBoard::D9(_) => Firmware::D9,
            SimBoard::CableFw(_) => Firmware::CableFw,
        }
    }

    pub(crate) fn advance(&mut self, t: f64, out: &mut Vec<u8>) {
        match self {
            SimBoard::D9(b) => b.advance(t, out),
            SimBoard::CableFw(b) => b.advance(t, out),
        }
    }

    pub(crate) fn receive(&mut self, bytes: &[u8]) {
        match self {
            SimBoard::D9(b) => b.receive(bytes),
            SimBoard::CableFw(b) => b.receive(bytes),
        }
    }

    pub(crate) fn set_connected(&mut self, connected: bool) {
        match self {
            SimBoard::D9(b) => b.set_connected(connected),
            SimBoard::CableFw(b) => b.set_connected(connected),
        }
    }

    pub(crate) fn host_opened(&mut self) {
        match self {
            SimBoard::D9(b) => b.host_opened(),
            SimBoard::CableFw(b) => b.host_opened(),
        }
    }

    pub(crate) fn reset(&mut self) {
        match self {
            SimBoard::D9(b) => b.reset(),
            SimBoard::CableFw(b) => b.reset(ResetCause::External),
        }
    }

    pub(crate) fn jam(&mut self, channel: usize, jammed: bool) {
        if let SimBoard::CableFw(b) = self {
            b.jam(channel, jammed);
        }
    }

    pub(crate) fn inject(&mut self, bytes: &[u8]) {
        match self {
            SimBoard::D9(b) => b.inject(bytes),
            SimBoard::CableFw(b) => b.inject(bytes),
        }
    }

    pub(crate) fn stall(&mut self, seconds: f64) {
        match self {
            SimBoard::D9(b) => b.stall(seconds),
            SimBoard::CableFw(b) => b.stall(seconds),
        }
    }

    /// D.9 only (cable-fw reads its positions atomically: no torn reads).
    pub(crate) fn tear_next(&mut self, channel: usize) {
        if let SimBoard::D9(b) = self {
            b.tear_next(channel);
        }
    }

    /// D.9 only (a test hook for the int16 wrap).
    pub(crate) fn preset_counters(&mut self, counts: [i16; 3]) {
        if let SimBoard::D9(b) = self {
            b.preset_counters(counts);
        }
    }

    pub(crate) fn counters(&self) -> [i16; 3] {
        match self {
            SimBoard::D9(b) => b.counters(),
            SimBoard::CableFw(b) => b.counters(),
        }
    }

    pub(crate) fn true_position_at_zero(&self) -> [i64; 3] {
        match self {
            SimBoard::D9(b) => b.true_position_at_zero(),
            SimBoard::CableFw(b) => b.true_position_at_zero(),
        }
    }

    pub(crate) fn true_position(&self) -> [i64; 3] {
        match self {
            SimBoard::D9(b) => b.true_position(),
            SimBoard::CableFw(b) => b.true_position(),
        }
    }

    pub(crate) fn is_idle(&self) -> bool {
        match self {
            SimBoard::D9(b) => b.is_idle(),
            SimBoard::CableFw(b) => b.is_idle(),
        }
    }

    pub(crate) fn stats(&self) -> SimStats {
        match self {
            SimBoard::D9(b) => b.stats(),
            SimBoard::CableFw(b) => b.stats(),
        }
    }

    /// D.9 only (needs [`SimConfig::log_lines`]).
    pub(crate) fn transmitted_lines(&self) -> Vec<[i16; 3]> {
        match self {
            SimBoard::D9(b) => b.transmitted_lines(),
            SimBoard::CableFw(_) => Vec::new(),
        }
    }
}
