//! The position invariant across many short-lived invocations (issue 13): a scripted
//! session of separate `cable-cli` processes (send with random command strings, `7`
//! included, goto, monitor, record, in random order, some interrupted by SIGINT) against
//! one `cable-cli sim` board, after which every tendon's signed position, as the session
//! saved it, equals the net signed pulses the plant made since the last `7` (the
//! simulator's truth, which the host never sees), and the saved counters equal the
//! edges since the counters were last zeroed.
//!
//! Four configurations: the built-in board and the thesis firmware in simavr, each with
//! and without the reset when a host opens the port. The thesis-firmware tests need the
//! harness and firmware built (`bash scripts/build-firmware.sh`); without them they say
//! so and pass, unless `CABLE_TEST_THESIS=1` (as `.ci/run` sets), which makes a missing
//! build a failure. Each test runs a built-in session beside a thesis-firmware one (the
//! boards run in real time, so a session mostly waits on its board); the two emulated
//! sessions run one at a time (each emulator wants half a core or more, and two at once on
//! a loaded 2-core machine fell behind real time far enough to drift 2 counts: the host's,
//! a reversal sent before the slow board's coasting was over, fixed since in the driver's
//! REVERSAL_SETTLE_LINES; `scripts/slow-emulator-drift.py` reproduces a slow emulator).
// The boards run on pseudo-terminals and are interrupted with kill -INT: Unix only.
#![cfg(unix)]

mod common;

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::Mutex;
use std::time::Duration;

use cable_serial::session::SessionStore;
use common::sim_board::{interrupt, live_command, SimBoard};
use common::{p, scratch};

/// Invocations per session (the issue asks for at least 50).
const INVOCATIONS: usize = 52;

/// Held by a thesis-firmware session: one emulator at a time.
static EMULATOR: Mutex<()> = Mutex::new(());

/// A small reproducible generator (xorshift64*).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

/// One invocation: its arguments, and after how long (s) it gets SIGINT, if at all.
fn script(rng: &mut Rng, port: &str, dir: &Path, n: usize) -> (Vec<String>, Option<f64>) {
    let own = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let bytes = b"zxcasd7";
    match rng.below(10) {
        // send: 1 to 4 random commands, '7' among them at random.
        0..=3 => {
            let len = 1 + rng.below(4) as usize;
            let s: String = (0..len).map(|_| bytes[rng.below(7) as usize] as char).collect();
            (own(&["send", "--port", port, &s]), None)
        }
        // send, interrupted: a long string cut short by Ctrl-C.
        4 => {
            let s: String = (0..8).map(|_| bytes[rng.below(6) as usize] as char).collect();
            let after = 0.6 + rng.below(60) as f64 / 100.0;
            (own(&["send", "--port", port, &s]), Some(after))
        }
        // goto a random target near the origin, sometimes interrupted.
        5 | 6 => {
            let t: Vec<String> = (0..3).map(|_| (rng.below(21) as i64 - 10).to_string()).collect();
            let target = t.join(",");
            let cut = (rng.below(3) == 0).then(|| 0.7 + rng.below(80) as f64 / 100.0);
            (
                own(&["goto", "--port", port, "--target", &target, "--timeout", "20"]),
                cut,
            )
        }
        7 | 8 => (
            own(&[
                "monitor",
                "--port",
                port,
                "--format",
                "jsonl",
                "--duration",
                "0.5",
            ]),
            None,
        ),
        _ => {
            let out = dir.join(format!("rec{n}.csv"));
            (
                own(&["record", "--port", port, "--out", p(&out), "--duration", "0.5"]),
                None,
            )
        }
    }
}

/// Runs the session and returns the largest and the final drift (counts, summed over
/// the three tendons) of the saved positions against the truth.
fn session(name: &str, firmware: &str, reset: bool, seed: u64) -> (i64, i64) {
    let _one = (firmware == "thesis").then(|| EMULATOR.lock().unwrap_or_else(|e| e.into_inner()));
    let dir = scratch(name);
    let sim = SimBoard::start(&dir, firmware, if reset { &[] } else { &["--no-reset-on-open"] });
    let store = SessionStore::new(dir.join("state"));
    let mut rng = Rng(seed | 1);
    let (mut worst, mut last) = (0i64, 0i64);
    let mut interrupted = 0;
    let mut sevens = 0;
    for n in 0..INVOCATIONS {
        let (args, cut) = script(&mut rng, &sim.port, &dir, n);
        sevens += usize::from(args[0] == "send" && args[3].contains('7'));
        let args_str: Vec<&str> = args.iter().map(String::as_str).collect();
        let child = live_command(&dir, &args_str)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        if let Some(after) = cut {
            std::thread::sleep(Duration::from_secs_f64(after));
            interrupt(&child);
            interrupted += 1;
        }
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        // An interrupted goto reports "cancelled" (status 1); everything else succeeds.
        if cut.is_none() {
            assert!(out.status.success(), "{name} #{n} {args:?}: {err}");
        }
        assert!(
            !err.contains("with no move in flight"),
            "{name} #{n} {args:?}: {err}"
        );
        let truth = sim.truth_at_rest();
        let saved = store
            .load(&sim.port)
            .unwrap()
            .unwrap_or_else(|| panic!("{name} #{n} {args:?}: no session saved: {err}"));
        let expected = truth.since_zero();
        let drift: i64 = (0..3).map(|i| (saved.position[i] - expected[i]).abs()).sum();
        worst = worst.max(drift);
        last = drift;
        assert_eq!(
            saved.counts, truth.counters,
            "{name} #{n} {args:?}: the saved counters are the edges since the last zeroing: {err}"
        );
        if drift != 0 {
            eprintln!(
                "{name} #{n} {args:?}: position {:?}, truth {expected:?} (drift {drift}): {err}",
                saved.position
            );
        }
    }
    eprintln!(
        "{name}: {INVOCATIONS} invocations ({interrupted} interrupted, {sevens} with '7'): largest drift \
         {worst} counts, final drift {last} counts"
    );
    assert!(
        interrupted >= 3 && sevens >= 3,
        "{interrupted} interrupted, {sevens} with 7"
    );
    (worst, last)
}

fn thesis_built() -> bool {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/firmware");
    let harness = std::env::var_os("CABLE_D9_HARNESS").map_or(dir.join("cable-d9-harness"), PathBuf::from);
    let firmware = std::env::var_os("CABLE_D9_FIRMWARE").map_or(dir.join("d9.elf"), PathBuf::from);
    let built = harness.is_file() && firmware.is_file();
    if !built {
        assert!(
            std::env::var("CABLE_TEST_THESIS").as_deref() != Ok("1"),
            "CABLE_TEST_THESIS=1 but the thesis firmware is not built: bash scripts/build-firmware.sh"
        );
        eprintln!("thesis firmware not built (bash scripts/build-firmware.sh): skipped");
    }
    built
}

/// One session of [`session`]: its name, board kind, reset on open, and seed.
type Config = (&'static str, &'static str, bool, u64);

/// Runs the sessions at the same time (emulated ones still one at a time), each against
/// its own board, and expects no drift in any of them. A failing session's panic names
/// it and its invocation.
fn exact_at_once(configs: &[Config]) {
    std::thread::scope(|scope| {
        let runs: Vec<_> = configs
            .iter()
            .map(|&(name, firmware, reset, seed)| {
                let run = scope.spawn(move || session(name, firmware, reset, seed));
                (name, run)
            })
            .collect();
        for (name, run) in runs {
            match run.join() {
                Ok(drift) => assert_eq!(drift, (0, 0), "{name}: (largest, final) drift"),
                Err(panic) => std::panic::resume_unwind(panic),
            }
        }
    });
}

/// The thesis-firmware session beside the built-in one, when the firmware is built.
fn with_thesis(builtin: Config, thesis: Config) -> Vec<Config> {
    if thesis_built() {
        vec![builtin, thesis]
    } else {
        vec![builtin]
    }
}

#[test]
fn boards_that_reset_on_open_keep_exact_positions() {
    exact_at_once(&with_thesis(
        ("builtin-reset", "builtin", true, 11),
        ("thesis-reset", "thesis", true, 13),
    ));
}

#[test]
fn boards_without_reset_keep_exact_positions() {
    exact_at_once(&with_thesis(
        ("builtin-noreset", "builtin", false, 12),
        ("thesis-noreset", "thesis", false, 14),
    ));
}
