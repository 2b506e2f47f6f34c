//! A board started by `cable-cli sim` behind a pseudo-terminal, with its truth file
//! (what the plant really did, which the host never sees), and the live commands run
//! against it as separate processes that share a session directory.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant, SystemTime};

use super::{p, BIN};

/// `--silence-timeout` of the live commands under test (s): an emulated Uno runs slower
/// than real time on a loaded machine, and what these tests check is the positions, not
/// the silence watchdog (cable-serial's tests cover that).
pub const SILENCE_TIMEOUT_S: &str = "5";

/// How long a truth file may take to be written again, or a plant to come to rest.
const TRUTH_WAIT: Duration = Duration::from_secs(5);

/// `cable-cli ARGS` with its session kept in `dir/state`, ready to run or spawn.
pub fn live_command(dir: &Path, args: &[&str]) -> Command {
    let mut command = Command::new(BIN);
    command
        .args(args)
        .env("CABLE_STATE_DIR", dir.join("state"))
        .env("CABLE_SILENCE_TIMEOUT_S", SILENCE_TIMEOUT_S);
    command
}

/// Runs [`live_command`] to its end.
pub fn live(dir: &Path, args: &[&str]) -> Output {
    live_command(dir, args).output().expect("run cable-cli")
}

/// One line of `sim --truth`: `p1 p2 p3 moving z1 z2 z3 c1 c2 c3`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Truth {
    /// The plant's net pulses per tendon since the board started.
    pub position: [i64; 3],
    /// Whether anything moves.
    pub moving: bool,
    /// `position` when '7' last zeroed the counters.
    pub at_zero: [i64; 3],
    /// The board's counters: the edges since they were last zeroed (int16).
    pub counters: [i16; 3],
}

impl Truth {
    fn parse(text: &str) -> Option<Truth> {
        let v: Vec<i64> = text
            .split_whitespace()
            .map(|f| f.parse().ok())
            .collect::<Option<_>>()?;
        (v.len() == 10).then(|| Truth {
            position: [v[0], v[1], v[2]],
            moving: v[3] != 0,
            at_zero: [v[4], v[5], v[6]],
            counters: [v[7] as i16, v[8] as i16, v[9] as i16],
        })
    }

    /// The signed position the host should hold: the net pulses since the last '7'.
    pub fn since_zero(&self) -> [i64; 3] {
        [0, 1, 2].map(|i| self.position[i] - self.at_zero[i])
    }
}

/// A `cable-cli sim` board (board 0), stopped with Ctrl-C when dropped.
#[derive(Debug)]
pub struct SimBoard {
    child: Child,
    /// The board's port.
    pub port: String,
    truth: PathBuf,
}

impl SimBoard {
    /// `cable-cli sim --firmware FIRMWARE --truth DIR/truth EXTRA...`, its session in
    /// `dir/state`; returns once the board's port is printed.
    pub fn start(dir: &Path, firmware: &str, extra: &[&str]) -> SimBoard {
        let truth = dir.join("truth");
        let mut args = vec!["sim", "--firmware", firmware, "--truth", p(&truth)];
        args.extend_from_slice(extra);
        let mut child = Command::new(BIN)
            .args(&args)
            .env("CABLE_STATE_DIR", dir.join("state"))
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start cable-cli sim");
        let mut line = String::new();
        BufReader::new(child.stdout.take().unwrap())
            .read_line(&mut line)
            .unwrap();
        let port = line
            .strip_prefix("board 0 ")
            .unwrap_or_else(|| panic!("sim printed {line:?}"))
            .trim()
            .to_string();
        SimBoard {
            child,
            port,
            truth: truth.join("board0.txt"),
        }
    }

    /// The truth as the simulator writes it next: the first file written after this call
    /// (every 20 ms of board time, each a new file renamed into place), so that it shows
    /// what happened before the call.
    pub fn truth(&self) -> Truth {
        let asked = SystemTime::now();
        let deadline = Instant::now() + TRUTH_WAIT;
        loop {
            let fresh = std::fs::metadata(&self.truth)
                .and_then(|m| m.modified())
                .is_ok_and(|written| written > asked);
            if fresh {
                if let Some(t) = std::fs::read_to_string(&self.truth)
                    .ok()
                    .and_then(|text| Truth::parse(&text))
                {
                    return t;
                }
            }
            assert!(
                Instant::now() < deadline,
                "{} not written in {TRUTH_WAIT:?}",
                self.truth.display()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// The truth once the plant is at rest: two files in a row that say nothing moves,
    /// with the same positions.
    pub fn truth_at_rest(&self) -> Truth {
        let deadline = Instant::now() + TRUTH_WAIT;
        let mut last = self.truth();
        loop {
            let t = self.truth();
            if !last.moving && !t.moving && t.position == last.position {
                return t;
            }
            assert!(Instant::now() < deadline, "the plant never came to rest: {t:?}");
            last = t;
        }
    }
}

impl Drop for SimBoard {
    fn drop(&mut self) {
        // Ctrl-C, so that an emulator's harness is stopped with its board.
        interrupt(&self.child);
        let deadline = Instant::now() + Duration::from_secs(5);
        while matches!(self.child.try_wait(), Ok(None)) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Ctrl-C (SIGINT) to a child process.
pub fn interrupt(child: &Child) {
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
}
