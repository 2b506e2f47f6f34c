//! The live commands end to end against boards behind ports started by `cable-cli sim`:
//! send, monitor, goto, record, and the session between them, with the positions checked
//! against the simulator's truth at the end.
//!
//! Which boards: `CABLE_TEST_SIM_FIRMWARE` (`builtin`, the default, `thesis`: our
//! D.9-compatible sketch in simavr, built by `bash scripts/build-firmware.sh`, or
//! `cable-fw`: the built-in simulator of our firmware) and `CABLE_TEST_SIM_NO_RESET=1`
//! for boards that do not reset when their port opens. `.ci/run` runs this file for
//! the combinations.
// The boards run on pseudo-terminals: Unix only.
#![cfg(unix)]

mod common;

use std::path::Path;
use std::process::Command;

use cable_serial::session::SessionStore;
use common::sim_board::{live, SimBoard};
use common::{json, p, scratch, BIN};

fn ok(dir: &Path, args: &[&str]) -> String {
    let o = live(dir, args);
    let err = String::from_utf8_lossy(&o.stderr);
    eprintln!("{args:?}: {err}");
    assert!(o.status.success(), "{args:?}: {err}");
    assert!(!err.contains("no move in flight"), "{args:?}: {err}");
    String::from_utf8(o.stdout).unwrap()
}

/// The saved positions equal the plant's net pulses since the last '7', exactly.
fn check(d: &Path, sim: &SimBoard, step: &str) {
    let truth = sim.truth_at_rest();
    let saved = SessionStore::new(d.join("state"))
        .load(&sim.port)
        .unwrap()
        .unwrap();
    assert_eq!(
        saved.position,
        truth.since_zero(),
        "after {step}: truth {truth:?}, saved {saved:?}"
    );
}

#[test]
fn live_commands_against_simulated_boards_behind_ports() {
    let firmware = std::env::var("CABLE_TEST_SIM_FIRMWARE").unwrap_or_else(|_| "builtin".into());
    let reset = std::env::var("CABLE_TEST_SIM_NO_RESET").as_deref() != Ok("1");
    let d = scratch(&format!("{firmware}-{reset}"));
    // D.9 prints a line per pass of its loop (~120/s); cable-fw a status line per 100 ms:
    // the fewest lines expected in a second.
    let min_lines = if firmware.starts_with("cable-fw") { 8 } else { 20 };
    let extra: &[&str] = if reset { &[] } else { &["--no-reset-on-open"] };
    let sim = SimBoard::start(&d, &firmware, extra);
    let port = sim.port.as_str();

    // send: raw commands, then the position they made.
    let out = ok(&d, &["send", "--port", port, "zzx"]);
    assert!(out.contains("sent zzx (3 commands)"), "{out}");
    check(&d, &sim, "send");

    // monitor: the JSON-lines contract, and the positions carried over from send.
    let o = live(
        &d,
        &[
            "monitor",
            "--port",
            port,
            "--format",
            "jsonl",
            "--duration",
            "1.5",
        ],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    if reset {
        assert!(err.contains("carried across as offsets"), "{err}");
    } else {
        assert!(err.contains("positions continue from the saved session"), "{err}");
    }
    let text = String::from_utf8(o.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(lines.len() > min_lines, "{} lines", lines.len());
    for l in &lines {
        let v = json(l);
        for k in v.as_object().unwrap().keys() {
            assert!(["t", "board", "counts", "position"].contains(&k.as_str()), "{l}");
        }
    }
    let last = json(lines.last().unwrap());
    check(&d, &sim, "monitor");
    let p1 = last["position"][0].as_i64().unwrap();
    assert!((6..=15).contains(&p1), "two winds of about 5 counts: {last}");

    // goto: back to a target, reached within its tolerance.
    let v = json(
        ok(
            &d,
            &["goto", "--port", port, "--target", "3,0,0", "--format", "json"],
        )
        .trim(),
    );
    assert_eq!(v["reached"], true, "{v}");
    eprintln!("goto: {v}");
    check(&d, &sim, "goto");

    // record: the CSV contract.
    let f = d.join("rec.csv");
    ok(&d, &["record", "--port", port, "--out", p(&f), "--duration", "1"]);
    let csv = std::fs::read_to_string(&f).unwrap();
    let mut rows = csv.lines();
    // No calibration: no tip columns.
    assert_eq!(rows.next(), Some("t_s,board,c1,c2,c3,p1,p2,p3"));
    assert!(rows.count() > min_lines);

    check(&d, &sim, "record");
}

#[test]
fn thesis_firmware_without_its_build_exits_2_naming_the_debian_packages() {
    let d = scratch("thesis-missing");
    let o = Command::new(BIN)
        .args(["sim", "--firmware", "thesis", "--duration", "1"])
        .env("CABLE_STATE_DIR", d.join("state"))
        .env("CABLE_D9_HARNESS", d.join("no-such-harness"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.starts_with("error: --firmware thesis"), "{err}");
    assert!(
        err.contains("gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev")
            && err.contains("scripts/build-firmware.sh")
            && err.contains("CABLE_D9_HARNESS"),
        "{err}"
    );
    assert!(o.stdout.is_empty(), "no board lines");
}
