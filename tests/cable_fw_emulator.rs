//! Our firmware (`firmware/cable-fw`) itself, in the simavr harness with its tendon plant
//! (first-order lag, coast), spoken to over the pty by a small client of the tests' own
//! (tests/cable_fw_board: CRC, lines, frames; independent of cable-serial's decoder).
//! The plant's true travel (`--pulses`) is the reference for every position.
//!
//! Skipped when the firmware is not built (`bash scripts/build-firmware.sh`), unless
//! `CABLE_TEST_THESIS=1` (scripts/test.sh and .ci/run set it once the emulator is built),
//! which makes a missing build a failure. One emulated Uno at a time: each needs a core.
#![cfg(unix)]

mod cable_fw_board;

use std::sync::Mutex;
use std::time::Duration;

use cable_fw_board::{crc16, frame, parse_line, Board, Rng};

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

const LONG: Duration = Duration::from_secs(30);

fn built() -> bool {
    if cable_fw_board::built() {
        return true;
    }
    assert!(
        std::env::var("CABLE_TEST_THESIS").as_deref() != Ok("1"),
        "CABLE_TEST_THESIS=1 but cable-fw is not built: bash scripts/build-firmware.sh"
    );
    eprintln!("cable-fw not built (bash scripts/build-firmware.sh): skipped");
    false
}

fn scratch(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("cable-fw-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn boot(extra: &[&str], name: &str) -> Board {
    let mut b = Board::start(&scratch(name), extra);
    let first = b.wait_for(LONG, |l| l.kind == 'B').expect("a boot line");
    assert_eq!(first.seq, 0, "{first:?}");
    b.fresh_status();
    b
}

/// The board's positions (from a status line after everything rests) equal the plant's
/// net travel, and nothing moves.
fn assert_positions_true(b: &mut Board, expected: [i64; 3], what: &str) {
    let truth = b.truth_at_rest();
    b.fresh_status();
    let s = b.fresh_status();
    assert_eq!(b.positions(), expected, "{what}: board {s:?}");
    assert_eq!(truth.pulses, expected, "{what}: the plant's true travel");
    assert!(!s.fields[4].contains('m'), "{what}: still moving {s:?}");
}

#[test]
fn the_tests_crc_is_ccitt_false_and_parses_the_specs_examples() {
    assert_eq!(crc16(b"123456789"), 0x29B1);
    for l in [
        "B 0 cable-fw 1.0 power*2E82",
        "S 17 123456 120 -35 0 m..*0246",
        "D 18 1 ok 120 7*EA86",
        "A 19 7 ok*640D",
    ] {
        assert!(parse_line(l.as_bytes()).is_some(), "{l}");
    }
    assert!(parse_line(b"S 17 123456 121 -35 0 m..*0246").is_none());
    assert_eq!(frame(7, "G 120 -35 0"), b"#7 G 120 -35 0*D9D8\n");
    assert_eq!(frame(3, "R 2 -40"), b"#3 R 2 -40*4196\n");
}

#[test]
fn boot_line_names_the_reset_cause_and_info_answers() {
    if !built() {
        return;
    }
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    // The port opened: the Uno's DTR reset, an external reset.
    let mut b = Board::start(&scratch("boot"), &[]);
    let first = b.wait_for(LONG, |_| true).expect("a first line");
    assert_eq!((first.kind, first.seq), ('B', 0), "{first:?}");
    assert_eq!(first.fields, ["cable-fw", "1.0", "external"]);
    b.send(b"?");
    let info = b.wait_for(LONG, |l| l.kind == 'I').expect("an I line");
    assert_eq!(&info.fields[..3], ["cable-fw", "1.0", "external"]);
    assert!(info.int(3) > 0 && info.int(3) < 60_000, "{info:?}");
    // Status lines follow at 10 Hz, board time advancing by 100 ms.
    let s1 = b.fresh_status();
    let s2 = b.fresh_status();
    assert_eq!(s2.int(0) - s1.int(0), 100, "{s1:?} {s2:?}");
    // A reset mid-session (the reset pin): a new boot line, sequence 0 again.
    b.control("reset");
    let again = b
        .wait_for(LONG, |l| l.kind == 'B')
        .expect("a boot line after the reset");
    assert_eq!((again.seq, again.field(2)), (0, "external"));
    assert_eq!(b.gaps, 0);
    drop(b);

    // No reset on open: the board booted from power-on before the host came.
    let mut b = Board::start(&scratch("boot-power"), &["--no-reset-on-open"]);
    std::thread::sleep(Duration::from_millis(300));
    b.send(b"?");
    let info = b.wait_for(LONG, |l| l.kind == 'I').expect("an I line");
    assert_eq!(&info.fields[..3], ["cable-fw", "1.0", "power"]);
}

#[test]
fn a_reset_that_cuts_a_line_short_still_gives_a_whole_boot_line() {
    if !built() {
        return;
    }
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    // Powered up before the host came (no reset on open), so its status lines keep one
    // phase in emulated time: resets 20 ms apart over one 100 ms status period, and a
    // status line takes about 27 ms at 9600 baud, so at least one reset cuts a line.
    let mut cut = 0;
    for k in 0..5 {
        let at = format!("{:.2}", 1.0 + 0.02 * k as f64);
        let mut b = Board::start(
            &scratch(&format!("reset-cut-{k}")),
            &["--no-reset-on-open", "--reset-at", &at],
        );
        // the lines up to the boot line of the reset (the power-up one may come first)
        let mut noise_before = b.noise;
        let end = std::time::Instant::now() + LONG;
        let boot = loop {
            let left = end.saturating_duration_since(std::time::Instant::now());
            let l = b
                .next(left)
                .unwrap_or_else(|| panic!("reset at {at} s: no boot line (noise {})", b.noise));
            if l.kind == 'B' && l.field(2) == "external" {
                break l;
            }
            noise_before = b.noise;
        };
        assert_eq!(boot.seq, 0, "reset at {at} s");
        // a line cut short by the reset is noise between the last whole line and the boot line
        cut += usize::from(b.noise > noise_before);
    }
    assert!(cut >= 1, "no reset cut a line: the test no longer tests that");
}

#[test]
fn moves_end_exactly_on_random_targets_and_the_plant_agrees() {
    if !built() {
        return;
    }
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut b = boot(&[], "moves");
    for t in 1..=3 {
        assert_eq!(b.cmd(&format!("L {t} -400 400")).1, "ok");
    }
    let mut rng = Rng(0x5eed_cab1e);
    for k in 0..6 {
        let target = [0, 1, 2].map(|_| rng.range(-300, 300));
        let (done, took) = b.move_and_wait(
            &format!("G {} {} {}", target[0], target[1], target[2]),
            &[1, 2, 3],
            LONG,
        );
        for (i, d) in done.iter().enumerate() {
            assert_eq!(d.field(1), "ok", "target {k} {target:?}: {d:?}");
            assert_eq!(d.int(2), target[i], "target {k} {target:?}: {d:?}");
        }
        eprintln!("G {target:?}: {took:?}");
        assert_positions_true(&mut b, target, &format!("target {k}"));
    }
    // A 100-count move of one tendon (the time is printed; speed is for the soak).
    let p = b.positions();
    let (done, took) = b.move_and_wait(&format!("M 1 {}", p[0] + 100), &[1], LONG);
    assert_eq!((done[0].field(1), done[0].int(2)), ("ok", p[0] + 100));
    eprintln!("a 100-count move: {took:?} wall time");
    // R is relative; a repeated id is answered again and not executed twice.
    let id = b.id();
    let body = "R 2 25";
    assert_eq!(b.command(id, body), "ok");
    b.send_frame(id, body);
    assert_eq!(b.answer(id, LONG).as_deref(), Some("ok"));
    let d = b
        .wait_for(LONG, |l| l.kind == 'D' && l.field(0) == "2")
        .expect("the D of R");
    assert_eq!((d.field(1), d.int(2)), ("ok", p[1] + 25), "{d:?}");
    assert_positions_true(&mut b, [p[0] + 100, p[1] + 25, p[2]], "after M and R");
    assert_eq!((b.noise, b.gaps), (0, 0));
}

#[test]
fn refusals_limits_ranges_and_corrupted_frames_do_not_move() {
    if !built() {
        return;
    }
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut b = boot(&[], "refusals");
    assert_eq!(b.cmd("L 1 -50 50").1, "ok");
    assert_eq!(b.cmd("M 1 51").1, "limit");
    assert_eq!(b.cmd("G 0 0 0").1, "ok");
    assert_eq!(b.cmd("G -51 10 10").1, "limit");
    assert_eq!(b.cmd("R 1 -60").1, "limit");
    assert_eq!(b.cmd("L 2 10 5").1, "range");
    assert_eq!(b.cmd("M 4 0").1, "range");
    assert_eq!(b.cmd("V 0").1, "range");
    assert_eq!(b.cmd("W 50").1, "range");
    assert_eq!(b.cmd("T 10").1, "range");
    assert_eq!(b.cmd("J 1001").1, "range");
    assert_eq!(b.cmd("M 1 2147483648").1, "range");
    assert_eq!(b.cmd("M 1 007").1, "syntax");
    assert_eq!(b.cmd("Q").1, "syntax");
    // A corrupted frame: one byte of the body changed, the CRC left as it was.
    let mut f = frame(77, "M 2 300");
    f[6] = b'9';
    b.send(&f);
    assert_eq!(b.answer(77, LONG).as_deref(), Some("checksum"));
    // Its id garbled too: `A - checksum`.
    let mut f = frame(78, "M 3 300");
    f[1] = b'x';
    b.send(&f);
    let a = b
        .wait_for(LONG, |l| l.kind == 'A' && l.field(0) == "-")
        .expect("an A - line");
    assert_eq!(a.field(1), "checksum");
    // An unfinished frame is dropped after 100 ms.
    b.send(b"#79 M 3 3");
    let a = b
        .wait_for(LONG, |l| l.kind == 'A' && l.field(0) == "-")
        .expect("an A - line");
    assert_eq!(a.field(1), "syntax");
    std::thread::sleep(Duration::from_millis(500));
    assert_positions_true(&mut b, [0, 0, 0], "after the refusals");
    assert!(
        !b.log.iter().any(|l| l.kind == 'D' && l.field(1) != "ok"),
        "{:?}",
        b.log
    );
}

#[test]
fn stall_watchdog_emergency_stop_and_the_d9_keys() {
    if !built() {
        return;
    }
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut b = boot(&[], "faults");
    // D.9's keys jog by J counts, count-exact, with id '-'.
    assert_eq!(b.cmd("J 7").1, "ok");
    b.send(b"z");
    let d = b.wait_for(LONG, |l| l.kind == 'D').expect("the D of 'z'");
    assert_eq!(d.fields, ["1", "ok", "7", "-"]);
    b.send(b"s");
    let d = b.wait_for(LONG, |l| l.kind == 'D').expect("the D of 's'");
    assert_eq!(d.fields, ["2", "ok", "-7", "-"]);
    assert_positions_true(&mut b, [7, -7, 0], "after the keys");

    // Stall: tendon 2 jammed while driven.
    assert_eq!(b.cmd("T 200").1, "ok");
    b.control("stall 2");
    let (done, _) = b.move_and_wait("M 2 200", &[2], LONG);
    assert_eq!(done[0].field(1), "stall", "{done:?}");
    assert_eq!(b.fresh_status().field(4), ".s.");
    assert_positions_true(&mut b, [7, -7, 0], "after the stall");
    b.control("free 2");

    // Host watchdog: the host falls silent mid-move.
    assert_eq!(b.cmd("W 300").1, "ok");
    assert_eq!(b.cmd("M 1 1000").1, "ok");
    let d = b
        .wait_for(LONG, |l| l.kind == 'D')
        .expect("a D after the silence");
    assert_eq!((d.field(0), d.field(1)), ("1", "watchdog"), "{d:?}");
    let p1 = d.int(2);
    assert!(p1 > 7 && p1 < 1000, "{d:?}");
    assert!(b.fresh_status().field(4).starts_with('w'));
    assert_positions_true(&mut b, [p1, -7, 0], "after the watchdog");

    // `!` mid-move, and C clears the latched states.
    assert_eq!(b.cmd("W 0").1, "ok");
    assert_eq!(b.cmd("M 3 1000").1, "ok");
    std::thread::sleep(Duration::from_millis(400));
    b.send(b"!");
    let d = b.wait_for(LONG, |l| l.kind == 'D').expect("a D after !");
    assert_eq!((d.field(0), d.field(1)), ("3", "stop"), "{d:?}");
    let p3 = d.int(2);
    assert!(p3 > 0 && p3 < 1000, "{d:?}");
    assert_eq!(b.fresh_status().field(4), "eee");
    assert_positions_true(&mut b, [p1, -7, p3], "after !");
    assert_eq!(b.cmd("C").1, "ok");
    assert_eq!(b.fresh_status().field(4), "...");
    // '7': stop and zero.
    b.send(b"7");
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(b.fresh_status().fields[1..4], ["0", "0", "0"]);
    assert_eq!((b.noise, b.gaps), (0, 0));
}
