//! A simulated robot: one virtual D.9 board per section, each on a pseudo-terminal.
//!
//! [`spawn_boards`] starts the boards in threads and returns a [`SimRobot`]; each board's
//! [`SimHandle::path`] is the slave side of a pseudo-terminal, which a host opens through
//! exactly the code it uses for real hardware ([`crate::transport::SerialLink`]). The
//! board behaves like the firmware on an Uno (see [`firmware`]), drives a plant model of
//! its tendons (see [`plant`]), and its true pose follows from a calibration
//! ([`SimRobot::true_tip`]).
//!
//! # Defaults ([`SimConfig::default`])
//!
//! The thesis gives no encoder resolution or counts per move; its data do (see
//! [`COUNTS_PER_MOVE_DISTAL`] for the derivation from Appendices A and B):
//!
//! | setting | default | why |
//! |---|---|---|
//! | `baud` | 9600 | `Serial.begin(9600)`: 960 bytes/s, one line per its length in bytes |
//! | `move_s` | 0.2 s | `servotime = 200` |
//! | `counts_per_move` | wind 5, 6.7, 5; unwind 5, 5, 5 | the median step of Appendix A ([`COUNTS_PER_MOVE_DISTAL`]; the one-board robot is the distal section), scaled by each servo's trim offset in D.9 (servo 2 winds at 87 against a stop of 91: 4 steps, the others 3) |
//! | `speed_noise` | 0.05 | relative standard deviation of a move's speed |
//! | `coast_counts`, `coast_tau_s` | 1 count, 0.03 s | the servo runs on briefly after it is stopped (a fifth of a move's counts: the speed times the time constant of a small servo's run-down) |
//! | `chatter_hz` | 0 | an encoder resting on an edge can chatter (pairs of edges) |
//! | `tear_probability` | 0.05 | chance that a line read while edges arrive just after a low-byte rollover is torn |
//! | `auto_reset`, `reset_silence_s` | on, 0.5 s | an Uno resets when the port is opened |
//! | `rx_buffer`, `tx_buffer` | 64 bytes | the Arduino core's rings (63 usable) |
//! | `clock` | real time | a [`ScaledClock`](crate::clock::ScaledClock) runs tests faster |
//!
//! [`VirtualBoard`] is the same board as an in-process link on a
//! [`VirtualClock`](crate::clock::VirtualClock): deterministic, and as fast as the
//! processor allows.
//!
//! # Fault injection
//! [`SimHandle::vanish`] (the device is unplugged), [`SimHandle::inject`] (garbage on the
//! line), [`SimHandle::stall`] (the board hangs), [`SimHandle::tear_next`] (a torn read).

mod board;
mod cable_fw_board;
pub mod firmware;
pub mod kinds;
pub mod plant;
mod pty;
pub mod thesis;
mod virtual_board;

use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

use cable_core::nalgebra::Vector3;
use cable_core::{CalibratedSection, CountDomain, CountModel, Poly27, Pose, Section, POLY27_TERMS};

use crate::clock::{self, Clock};
use crate::protocol::{Firmware, Tendon, BAUD_RATE};
use crate::transport::is_no_data;
use board::SimBoard;
pub use firmware::SimStats;
pub use kinds::{spawn_kind, SimBoards, KINDS};
pub use virtual_board::VirtualBoard;

/// Encoder counts of one 200 ms move of the distal section: 5, the median over
/// Appendix A (`data/appendix_a_distal.csv`) of the increase of each tendon that moved
/// between consecutive rows of one theta series (178 row pairs, 36 % of the increases
/// 1-3 counts, mean 5.4). The thesis does not say how many key presses lie between two
/// rows; taking one row per move gives the smallest steps the data allow, so a
/// simulated move is no larger than the rig's. Computed again by the test
/// `counts_per_move_defaults_follow_the_appendices`.
pub const COUNTS_PER_MOVE_DISTAL: f64 = 5.0;

/// The same for the middle section (Appendix B, `data/appendix_b_middle.csv`, 107 row
/// pairs): a median of 8.5, taken as 8 (the middle servos are the ones D.9's active
/// trims belong to; the `--counts-per-move` of the thesis-firmware harness uses it).
pub const COUNTS_PER_MOVE_MIDDLE: f64 = 8.0;

/// Settings of a simulated board. See the [module documentation](self) for the defaults.
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// The clock of the simulation (share it with the driver when it is not real time).
    pub clock: Arc<dyn Clock>,
    /// Baud rate: 10 bits per byte.
    pub baud: u32,
    /// Length of one move (s).
    pub move_s: f64,
    /// Mean encoder counts of one move, per servo, `[wind, unwind]`.
    pub counts_per_move: [[f64; 2]; 3],
    /// Relative standard deviation of each move's speed and coasting (0 = exact).
    pub speed_noise: f64,
    /// Mean counts the tendon coasts on after its servo stops.
    pub coast_counts: f64,
    /// Time constant of the coasting (s); it ends after five of them.
    pub coast_tau_s: f64,
    /// Rate of encoder chatter at rest (pairs of edges per second).
    pub chatter_hz: f64,
    /// Probability that a line printed while a counter is receiving edges just after its
    /// low byte rolled over shows a torn value.
    pub tear_probability: f64,
    /// Reset when a host opens the port (an Uno does).
    pub auto_reset: bool,
    /// Silence after a reset (s): the bootloader.
    pub reset_silence_s: f64,
    /// Receive ring size (bytes; one slot stays free, as in the Arduino core).
    pub rx_buffer: usize,
    /// Transmit ring size (bytes; one slot stays free).
    pub tx_buffer: usize,
    /// The value the counters take at a reset and at start: 0 on the real firmware. Tests
    /// set it near 32767 to reach the int16 wrap without a thousand moves.
    pub counter_origin: [i16; 3],
    /// Keep every transmitted count line (for tests that check nothing is lost).
    pub log_lines: bool,
    /// Seed of the random generators (board `i` uses `seed + i`).
    pub seed: u64,
    /// Which firmware the board runs: D.9 (the default) or cable-fw.
    pub firmware: Firmware,
    /// cable-fw only: the probability that a byte the board sends is hit by line noise
    /// (a flipped bit or a random byte, half each).
    pub line_noise: f64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            clock: clock::real(),
            baud: BAUD_RATE,
            move_s: 0.2,
            counts_per_move: [
                [COUNTS_PER_MOVE_DISTAL, COUNTS_PER_MOVE_DISTAL],
                [COUNTS_PER_MOVE_DISTAL * 4.0 / 3.0, COUNTS_PER_MOVE_DISTAL],
                [COUNTS_PER_MOVE_DISTAL, COUNTS_PER_MOVE_DISTAL],
            ],
            speed_noise: 0.05,
            coast_counts: 1.0,
            coast_tau_s: 0.03,
            chatter_hz: 0.0,
            tear_probability: 0.05,
            auto_reset: true,
            reset_silence_s: 0.5,
            rx_buffer: 64,
            tx_buffer: 64,
            counter_origin: [0; 3],
            log_lines: false,
            seed: 1,
            firmware: Firmware::D9,
            line_noise: 0.0,
        }
    }
}

/// Why the simulator could not start.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// No pseudo-terminal could be made.
    #[error("cannot create a pseudo-terminal for a simulated board: {message}")]
    Pty {
        /// What the system said.
        message: String,
    },
    /// This system has no pseudo-terminals (Windows): simulated boards behind a port
    /// need a Unix system. The in-process [`VirtualBoard`] works everywhere.
    #[error(
        "simulated boards run on pseudo-terminals, which this system does not have: \
         run them on Linux or macOS, or give --port for a real board"
    )]
    Unsupported,
    /// The calibration does not have one section per board.
    #[error("{boards} simulated boards need a calibration with {boards} sections, not {sections}")]
    SectionCount {
        /// Boards asked for.
        boards: usize,
        /// Sections of the calibration.
        sections: usize,
    },
    /// A firmware in an emulator is not built or does not start; the message names what
    /// is missing and how to build it.
    #[error("{0}")]
    Firmware(String),
    /// No kind of simulated board has this name.
    #[error("--firmware {kind}: no such simulated board; the kinds are {known}")]
    UnknownKind {
        /// The name given.
        kind: String,
        /// The kinds there are, comma separated.
        known: String,
    },
}

#[derive(Debug)]
struct Shared {
    fw: Mutex<SimBoard>,
    stop: AtomicBool,
    vanish: AtomicBool,
    connected: AtomicBool,
    running: AtomicBool,
}

impl Shared {
    fn fw(&self) -> MutexGuard<'_, SimBoard> {
        // A panic in the board thread must not take the handle down with it.
        self.fw.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// One simulated board, running in its own thread until dropped.
#[derive(Debug)]
pub struct SimHandle {
    path: String,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl SimHandle {
    /// Starts one board on a new pseudo-terminal.
    pub fn spawn(config: &SimConfig, seed: u64) -> Result<SimHandle, SimError> {
        let (master, path) = pty::open()?;
        let clock = Arc::clone(&config.clock);
        let mut fw = SimBoard::new(config, seed, clock.now());
        fw.set_connected(false);
        let shared = Arc::new(Shared {
            fw: Mutex::new(fw),
            stop: AtomicBool::new(false),
            vanish: AtomicBool::new(false),
            connected: AtomicBool::new(false),
            running: AtomicBool::new(true),
        });
        let s = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name(format!("sim-board {path}"))
            .spawn(move || run(master, &s, clock.as_ref()))
            .map_err(|e| SimError::Pty {
                message: e.to_string(),
            })?;
        Ok(SimHandle {
            path,
            shared,
            thread: Some(thread),
        })
    }

    /// The port a host should open.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// The true signed tendon positions (encoder edges, wind positive).
    pub fn true_position(&self) -> [i64; 3] {
        self.shared.fw().true_position()
    }

    /// The true signed positions when '7' last zeroed the counters (zero before any):
    /// what a host that re-zeroes its positions at '7' should read is
    /// `true_position() - true_position_at_zero()`.
    pub fn true_position_at_zero(&self) -> [i64; 3] {
        self.shared.fw().true_position_at_zero()
    }

    /// The firmware's counters now.
    pub fn counters(&self) -> [i16; 3] {
        self.shared.fw().counters()
    }

    /// What the board did so far.
    pub fn stats(&self) -> SimStats {
        self.shared.fw().stats()
    }

    /// Every count line transmitted so far, as printed (needs [`SimConfig::log_lines`]).
    pub fn transmitted_lines(&self) -> Vec<[i16; 3]> {
        self.shared.fw().transmitted_lines()
    }

    /// Whether a host has the port open.
    pub fn is_host_connected(&self) -> bool {
        self.shared.connected.load(Ordering::Acquire)
    }

    /// Whether the board's thread still runs (false after [`SimHandle::vanish`]).
    pub fn is_running(&self) -> bool {
        self.shared.running.load(Ordering::Acquire)
    }

    /// No move running, no tendon coasting, no command waiting.
    pub fn is_idle(&self) -> bool {
        self.shared.fw().is_idle()
    }

    /// The device vanishes (unplugged): the pseudo-terminal is closed and the board
    /// stops. Returns once it is gone.
    pub fn vanish(&mut self) {
        self.shared.vanish.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }

    /// Sends `bytes` at the next line boundary, as if the line had picked up noise.
    pub fn inject(&self, bytes: &[u8]) {
        self.shared.fw().inject(bytes);
    }

    /// The board hangs for `seconds` (simulated), after finishing the line it prints.
    pub fn stall(&self, seconds: f64) {
        self.shared.fw().stall(seconds);
    }

    /// The next line shows a torn read of `tendon`'s counter (high byte off by one).
    pub fn tear_next(&self, tendon: Tendon) {
        self.shared.fw().tear_next(tendon.index());
    }

    /// The board resets now, as by its reset pin (positions on the board and D.9's
    /// counters restart at zero; the tendons stay where they are).
    pub fn reset_board(&self) {
        self.shared.fw().reset();
    }

    /// cable-fw only: jams `tendon` (its servo turns, its encoder sees nothing: a
    /// caught or snapped tendon), or frees it. No effect on a D.9 board.
    pub fn jam(&self, tendon: Tendon, jammed: bool) {
        self.shared.fw().jam(tendon.index(), jammed);
    }

    /// Which firmware the board runs.
    pub fn firmware(&self) -> Firmware {
        self.shared.fw().firmware()
    }

    /// Sets the counters (a test hook, not firmware behaviour).
    pub fn preset_counters(&self, counts: [i16; 3]) {
        self.shared.fw().preset_counters(counts);
    }
}

impl Drop for SimHandle {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn run(mut master: pty::Master, shared: &Shared, clock: &dyn Clock) {
    let mut buf = [0u8; 512];
    let mut out = Vec::with_capacity(4096);
    let mut connected = false;
    while !shared.stop.load(Ordering::Acquire) && !shared.vanish.load(Ordering::Acquire) {
        let r = master.read(&mut buf);
        let now = clock.now();
        let host = match &r {
            Ok(_) => true,
            Err(e) => is_no_data(e),
        };
        let mut fw = shared.fw();
        // Up to now the host had the port as it had it before this read.
        fw.advance(now, &mut out);
        if host && !connected {
            // Whatever the board printed before the host opened the port is gone.
            out.clear();
            fw.host_opened();
        }
        connected = host;
        fw.set_connected(connected);
        if let Ok(n) = r {
            fw.receive(&buf[..n]);
        }
        drop(fw);
        shared.connected.store(connected, Ordering::Release);
        if !connected {
            out.clear();
            std::thread::sleep(Duration::from_millis(1));
            continue;
        }
        let mut off = 0;
        while off < out.len() {
            // Small writes: the terminal is blocking, and a write larger than its free
            // room would block this thread until the host reads.
            let end = out.len().min(off + 64);
            match master.write(&out[off..end]) {
                Ok(0) => break,
                Ok(n) => off += n,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                // The host is not reading and the terminal's buffer is full: the bytes
                // are lost, as they would be on a USB serial link.
                Err(_) => break,
            }
        }
        out.clear();
    }
    shared.connected.store(false, Ordering::Release);
    shared.running.store(false, Ordering::Release);
}

/// Simulated boards for a whole robot, base to tip.
#[derive(Debug)]
pub struct SimRobot {
    boards: Vec<SimHandle>,
    robot: Option<cable_core::Robot<f64>>,
}

/// Starts `n` boards (one per section). With a calibration, it must have `n` sections;
/// it gives the true pose.
pub fn spawn_boards(
    n: usize,
    robot: Option<cable_core::Robot<f64>>,
    config: &SimConfig,
) -> Result<SimRobot, SimError> {
    if let Some(r) = &robot {
        if r.len() != n {
            return Err(SimError::SectionCount {
                boards: n,
                sections: r.len(),
            });
        }
    }
    let boards = (0..n)
        .map(|i| SimHandle::spawn(config, config.seed.wrapping_add(i as u64)))
        .collect::<Result<_, _>>()?;
    Ok(SimRobot { boards, robot })
}

impl SimRobot {
    /// The ports to open, base to tip.
    pub fn paths(&self) -> Vec<String> {
        self.boards.iter().map(|b| b.path.clone()).collect()
    }

    /// The boards.
    pub fn boards(&self) -> &[SimHandle] {
        &self.boards
    }

    /// Board `i`.
    pub fn board(&self, i: usize) -> Option<&SimHandle> {
        self.boards.get(i)
    }

    /// Board `i`, mutably (for [`SimHandle::vanish`]).
    pub fn board_mut(&mut self, i: usize) -> Option<&mut SimHandle> {
        self.boards.get_mut(i)
    }

    /// The calibration giving the true pose.
    pub fn calibration(&self) -> Option<&cable_core::Robot<f64>> {
        self.robot.as_ref()
    }

    /// The boards, for separate ownership.
    pub fn into_boards(self) -> Vec<SimHandle> {
        self.boards
    }

    /// True signed positions of every board.
    pub fn true_positions(&self) -> Vec<[i64; 3]> {
        self.boards.iter().map(SimHandle::true_position).collect()
    }

    /// Whether every board is idle (nothing moving or queued).
    pub fn is_idle(&self) -> bool {
        self.boards.iter().all(SimHandle::is_idle)
    }

    fn true_counts(&self) -> Vec<f64> {
        self.true_positions()
            .iter()
            .flatten()
            .map(|&p| p as f64)
            .collect()
    }

    /// The true tip (m), from the true positions through the calibration.
    pub fn true_tip(&self) -> Option<Result<Vector3<f64>, cable_core::Error>> {
        self.robot.as_ref().map(|r| r.tip(&self.true_counts()))
    }

    /// The true frame at the end of every section (base frame).
    pub fn true_section_poses(&self) -> Option<Result<Vec<Pose<f64>>, cable_core::Error>> {
        self.robot.as_ref().map(|r| {
            let mut out = vec![Pose::identity(); r.len()];
            r.section_poses(&self.true_counts(), &mut out).map(|()| out)
        })
    }
}

/// Count range of [`demo_robot`]'s synthetic models (counts, per tendon): from relaxed
/// (0) to about the largest pull in the thesis' data sets.
pub const DEMO_COUNT_RANGE: [f64; 2] = [0.0, 100.0];

/// A synthetic calibration for simulation and demos when no calibration file is given:
/// 1 to 3 sections, base to tip ending with the distal one (1: distal; 2: middle,
/// distal; 3: base, middle, distal), each with the thesis geometry and the linear count
/// model of eqs. 5.11/5.13 with the thesis' printed constants (m3, n3 distal; m2, n2
/// middle; for the base, for which the thesis has no data, m = -1.0e-5 m per count and no
/// compression), written as a 27-term model whose count range is [`DEMO_COUNT_RANGE`] so
/// that it carries limits. It is **not** a fit to data.
pub fn demo_robot(sections: usize) -> Result<cable_core::Robot<f64>, cable_core::Error> {
    let all: [(Section<f64>, f64, f64); 3] = [
        (Section::thesis_base(), -1.0e-5, 0.0),
        (Section::thesis_middle(), -1.329e-5, -2.36e-4),
        (Section::thesis_distal(), -3.648e-5, -4.12e-4),
    ];
    if sections == 0 || sections > all.len() {
        return Err(cable_core::Error::SectionCount);
    }
    let secs: Vec<CalibratedSection<f64>> = all[all.len() - sections..]
        .iter()
        .map(|&(section, m, n)| {
            let mut coefficients = [[0.0; 4]; POLY27_TERMS];
            // Monomial k = 9 p1 + 3 p2 + p3: sigma1 is k = 9, sigma2 k = 3, sigma3 k = 1.
            for (tendon, k) in [(0, 9), (1, 3), (2, 1)] {
                coefficients[k][0] = n;
                coefficients[k][1 + tendon] = m;
            }
            let domain = CountDomain {
                range: [DEMO_COUNT_RANGE; 3],
                patterns: 0xff,
            };
            CalibratedSection {
                section,
                model: CountModel::Poly27(Poly27 { coefficients, domain }),
            }
        })
        .collect();
    cable_core::Robot::new(&secs, cable_core::THESIS_SECTION_OFFSET_RAD)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn demo_robot_is_straight_at_zero_and_bends_when_pulled() {
        for n in 1..=3 {
            let r = demo_robot(n).unwrap();
            assert_eq!(r.len(), n);
            let tip = r.tip(&vec![0.0; 3 * n]).unwrap();
            assert!(tip.x.abs() < 1e-12 && tip.y.abs() < 1e-12 && tip.z > 0.3, "{tip}");
            let mut c = vec![0.0; 3 * n];
            c[3 * (n - 1)] = 50.0;
            let bent = r.tip(&c).unwrap();
            assert!(bent.x.hypot(bent.y) > 0.01, "{bent}");
        }
        assert!(demo_robot(0).is_err());
        assert!(demo_robot(4).is_err());
    }

    /// The median increase of a tendon that moved between consecutive rows of one theta
    /// series (rows where a counter went down start a new series of pulls).
    fn median_step(csv: &str) -> f64 {
        let mut steps = Vec::new();
        let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
        for w in rows.windows(2) {
            if w[0][6] != w[1][6] {
                continue;
            }
            let d: Vec<i64> = (1..=3)
                .map(|k| w[1][k].parse::<i64>().unwrap() - w[0][k].parse::<i64>().unwrap())
                .collect();
            if d.iter().any(|&x| x < 0) {
                continue;
            }
            steps.extend(d.into_iter().filter(|&x| x > 0));
        }
        steps.sort_unstable();
        let n = steps.len();
        (steps[(n - 1) / 2] + steps[n / 2]) as f64 / 2.0
    }

    #[test]
    fn counts_per_move_defaults_follow_the_appendices() {
        let distal = median_step(include_str!("../../../../data/appendix_a_distal.csv"));
        let middle = median_step(include_str!("../../../../data/appendix_b_middle.csv"));
        assert_eq!(distal, 5.0);
        assert_eq!(middle, 8.5);
        assert_eq!(COUNTS_PER_MOVE_DISTAL, distal);
        assert_eq!(COUNTS_PER_MOVE_MIDDLE, middle.floor());
        let c = SimConfig::default();
        assert_eq!(c.counts_per_move[0], [distal, distal]);
    }

    #[test]
    fn spawn_checks_sections() {
        let e = spawn_boards(2, Some(demo_robot(1).unwrap()), &SimConfig::default()).unwrap_err();
        assert_eq!(
            e,
            SimError::SectionCount {
                boards: 2,
                sections: 1
            }
        );
    }
}
