//! The live commands against boards running our firmware, cable-fw, started by
//! `cable-cli sim`: the built-in simulated board (`--firmware cable-fw`) always, and our
//! sketch in simavr (`--firmware cable-fw-avr`) when it is built (`target/firmware/
//! cable-fw.elf` and the harness; required when `CABLE_TEST_THESIS=1`, as `.ci/run`
//! sets, once the sketch is in the tree). Every goto is its own process, so positions
//! pass between processes through the session; each is checked against the board's
//! truth (the plant's net edges, which the host never sees).
// The boards run on pseudo-terminals: Unix only.
#![cfg(unix)]

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Mutex;

use common::sim_board::{live, SimBoard};
use common::{json, scratch, BIN};
use serde_json::Value;

/// One emulator at a time: they are slow, and the machine is shared.
static EMULATOR: Mutex<()> = Mutex::new(());

fn goto(dir: &Path, port: &str, target: [i64; 3]) -> (Value, String) {
    let t = format!("{},{},{}", target[0], target[1], target[2]);
    let o = live(dir, &["goto", "--port", port, "--target", &t, "--format", "json"]);
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(!out.trim().is_empty(), "goto {t}: no report: {err}");
    (json(out.trim()), err)
}

/// Targets in the synthetic calibration's range [0, 100] (xorshift).
fn targets(seed: u64, n: usize) -> Vec<[i64; 3]> {
    let mut x = seed | 1;
    let mut next = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x % 101) as i64
    };
    (0..n).map(|_| [next(), next(), next()]).collect()
}

fn as_counts(v: &Value) -> [i64; 3] {
    let a: Vec<i64> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_i64().unwrap())
        .collect();
    [a[0], a[1], a[2]]
}

/// Random targets, one goto process each: exact on every tendon, as the plant says.
fn exact_gotos(firmware: &str, n: usize, seed: u64) {
    let d = scratch(&format!("exact-{firmware}"));
    let sim = SimBoard::start(&d, firmware, &[]);
    for t in targets(seed, n) {
        let (v, err) = goto(&d, &sim.port, t);
        assert_eq!(v["reached"], true, "{t:?}: {v} {err}");
        assert_eq!(v["firmware"], "cable-fw", "{v}");
        assert_eq!(as_counts(&v["position"]), t, "{v}");
        assert_eq!(as_counts(&v["position_error_counts"]), [0; 3], "{v}");
        assert_eq!(as_counts(&v["tolerance"]), [0; 3], "{v}");
        let truth = sim.truth();
        assert_eq!(truth.position, t, "the plant: {v}");
        assert!(!truth.moving, "nothing moves after goto returned");
    }
    // monitor names the firmware and reads the positions the last goto left.
    let o = live(
        &d,
        &[
            "monitor",
            "--port",
            &sim.port,
            "--format",
            "jsonl",
            "--duration",
            "1.5",
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(err.contains("board 0 (") && err.contains("cable-fw 1.0"), "{err}");
    let text = String::from_utf8(o.stdout).unwrap();
    let last = text.lines().last().expect("monitor printed lines");
    assert_eq!(as_counts(&json(last)["position"]), sim.truth().position, "{last}");
    // ports --port probes it.
    let o = live(&d, &["ports", "--port", &sim.port]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains(&format!("{}\tgiven\tfirmware cable-fw 1.0", sim.port)),
        "{out}"
    );
}

fn avr_built() -> bool {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/firmware");
    let harness = std::env::var_os("CABLE_D9_HARNESS").map_or(dir.join("cable-d9-harness"), PathBuf::from);
    let elf = std::env::var_os("CABLE_FW_FIRMWARE").map_or(dir.join("cable-fw.elf"), PathBuf::from);
    let sketch_in_tree = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../firmware/cable-fw")
        .is_dir();
    let built = harness.is_file() && elf.is_file();
    if !built {
        assert!(
            std::env::var("CABLE_TEST_THESIS").as_deref() != Ok("1") || !sketch_in_tree,
            "CABLE_TEST_THESIS=1 but the cable-fw sketch is not built: bash scripts/build-firmware.sh"
        );
        eprintln!("cable-fw sketch not built (bash scripts/build-firmware.sh): skipped");
    }
    built
}

#[test]
fn builtin_cable_fw_goto_is_exact_on_random_targets_across_processes() {
    exact_gotos("cable-fw", 8, 21);
}

#[test]
fn cable_fw_avr_goto_is_exact_on_random_targets_across_processes() {
    if avr_built() {
        let _one = EMULATOR.lock().unwrap_or_else(|e| e.into_inner());
        exact_gotos("cable-fw-avr", 5, 22);
    }
}

/// Line noise at 1e-3 per byte: every goto still exact, noise reported, never used.
fn noisy_gotos(firmware: &str, n: usize) {
    let d = scratch(&format!("noise-{firmware}"));
    let sim = SimBoard::start(&d, firmware, &["--line-noise", "0.001"]);
    for t in targets(31, n) {
        let (v, err) = goto(&d, &sim.port, t);
        assert_eq!(v["reached"], true, "{t:?}: {v} {err}");
        assert_eq!(sim.truth().position, t, "{v} {err}");
    }
}

#[test]
fn builtin_cable_fw_line_noise_never_yields_a_wrong_position() {
    noisy_gotos("cable-fw", 6);
}

#[test]
fn cable_fw_avr_line_noise_never_yields_a_wrong_position() {
    if avr_built() {
        let _one = EMULATOR.lock().unwrap_or_else(|e| e.into_inner());
        noisy_gotos("cable-fw-avr", 4);
    }
}

/// A reset mid-session (at 3 s, the board at rest between gotos): reported by the next
/// program as a reset, positions carried across exactly.
fn reset_mid_session(firmware: &str) {
    let d = scratch(&format!("reset-{firmware}"));
    let sim = SimBoard::start(&d, firmware, &["--reset-at", "3", "--no-reset-on-open"]);
    let (v, err) = goto(&d, &sim.port, [30, 20, 10]);
    assert_eq!(v["reached"], true, "{v} {err}");
    // monitor across the reset: it reports it, and the positions continue.
    let o = live(
        &d,
        &[
            "monitor",
            "--port",
            &sim.port,
            "--format",
            "jsonl",
            "--duration",
            "4",
        ],
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    assert!(
        err.contains("board 0 reset") && err.contains("carried across"),
        "{err}"
    );
    let text = String::from_utf8(o.stdout).unwrap();
    let last = text.lines().last().unwrap();
    assert_eq!(as_counts(&json(last)["position"]), [30, 20, 10], "{last}");
    let (v, err) = goto(&d, &sim.port, [60, 0, 40]);
    assert_eq!(v["reached"], true, "{v} {err}");
    assert_eq!(sim.truth().position, [60, 0, 40]);
}

#[test]
fn builtin_cable_fw_reset_mid_session_is_detected_and_carried_across() {
    reset_mid_session("cable-fw");
}

#[test]
fn cable_fw_avr_reset_mid_session_is_detected_and_carried_across() {
    if avr_built() {
        let _one = EMULATOR.lock().unwrap_or_else(|e| e.into_inner());
        reset_mid_session("cable-fw-avr");
    }
}

/// A jammed tendon: goto reports the stall (exit 1) and the position is still right.
fn stall_reported(firmware: &str) {
    let d = scratch(&format!("stall-{firmware}"));
    let sim = SimBoard::start(&d, firmware, &["--jam", "2:0"]);
    let t = [20, 40, 0];
    let tt = "20,40,0";
    let o = live(
        &d,
        &["goto", "--port", &sim.port, "--target", tt, "--format", "json"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", String::from_utf8_lossy(&o.stderr));
    let v = json(String::from_utf8_lossy(&o.stdout).trim());
    assert_eq!(v["reached"], false, "{v}");
    assert_eq!(v["outcome"]["kind"], "stalled", "{v}");
    assert_eq!(v["outcome"]["tendon"], 1, "{v}");
    let pos = as_counts(&v["position"]);
    assert_eq!(pos[1], 0, "{v}");
    assert_eq!(pos, sim.truth().position);
    let _ = t;
}

#[test]
fn builtin_cable_fw_stall_is_reported() {
    stall_reported("cable-fw");
}

#[test]
fn cable_fw_avr_stall_is_reported() {
    if avr_built() {
        let _one = EMULATOR.lock().unwrap_or_else(|e| e.into_inner());
        stall_reported("cable-fw-avr");
    }
}

#[test]
fn d9_goto_says_how_far_the_move_size_left_it() {
    let d = scratch("d9-error");
    let sim = SimBoard::start(&d, "builtin", &[]);
    let (v, err) = goto(&d, &sim.port, [17, 0, 26]);
    assert_eq!(v["firmware"], "D.9", "{v}");
    let pos = as_counts(&v["position"]);
    let e = as_counts(&v["position_error_counts"]);
    assert_eq!(e, [17 - pos[0], -pos[1], 26 - pos[2]], "{v} {err}");
}

#[test]
fn faults_on_d9_boards_and_a_missing_sketch_are_clear_errors() {
    let d = scratch("fw-missing");
    let o = Command::new(BIN)
        .args(["sim", "--firmware", "cable-fw-avr", "--duration", "1"])
        .env("CABLE_STATE_DIR", d.join("state"))
        .env("CABLE_FW_FIRMWARE", d.join("no-such.elf"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.starts_with("error: --firmware cable-fw-avr"), "{err}");
    assert!(
        err.contains("CABLE_FW_FIRMWARE") || err.contains("CABLE_D9_HARNESS"),
        "{err}"
    );
    let o = Command::new(BIN)
        .args([
            "sim",
            "--firmware",
            "builtin",
            "--line-noise",
            "0.001",
            "--duration",
            "1",
        ])
        .env("CABLE_STATE_DIR", d.join("state"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("cable-fw"));
}
