//! The soak of issue 15 for our firmware in the emulator (scripts/soak-cable-fw.sh runs
//! it beside D.9): random targets within the limits, the exactness of every tendon against
//! the target and against the plant's true travel, the time of 100-count moves, and
//! faults injected (stall, host silent mid-move, line noise, reset mid-session).
//!
//!   cargo run --release --example cable_fw_soak -- [--targets N] [--seed S]
//!       [--limit C] [--no-faults] [--targets-file FILE]
//!
//! `--targets-file` writes the targets (one `p1,p2,p3` a line) for the D.9 run;
//! `--print-targets` only prints them (no emulator). Needs
//! `bash scripts/build-firmware.sh`. Prints one summary line per measurement.
#[path = "../tests/cable_fw_board/mod.rs"]
mod cable_fw_board;

use std::time::{Duration, Instant};

use cable_fw_board::{Board, Line, Rng};

const LONG: Duration = Duration::from_secs(60);

fn percentile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn scratch(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("cable-fw-soak-{}-{name}", std::process::id()))
}

fn boot(name: &str, extra: &[&str]) -> Board {
    let mut b = Board::start(&scratch(name), extra);
    b.wait_for(LONG, |l| l.kind == 'B').expect("a boot line");
    b.fresh_status();
    b
}

/// Waits until the move with id `id` has ended on the tendons in `tendons`: their `D`
/// lines, or (when line noise ate one) a status line after the answer showing them idle.
/// Feeds the host watchdog unless `silent`. Returns the D lines seen.
fn wait_move(b: &mut Board, id: u8, tendons: &[u8], silent: bool) -> Vec<Line> {
    let idstr = id.to_string();
    let mut seen: Vec<Line> = Vec::new();
    let end = Instant::now() + LONG;
    let mut next_ping = Instant::now() + Duration::from_millis(300);
    let mut statuses = 0;
    let mut idle_since: Option<Instant> = None;
    loop {
        assert!(Instant::now() < end, "move #{id}: no end within {LONG:?}");
        // Idle by the status lines but a D missing: give it 1.5 s (a D follows once the
        // tendon rests), then take the status lines' word for it (noise ate the D).
        if idle_since.is_some_and(|t| t.elapsed() > Duration::from_millis(1500)) {
            return seen;
        }
        if !silent && Instant::now() >= next_ping {
            let p = b.id();
            b.send_frame(p, "P");
            next_ping = Instant::now() + Duration::from_millis(300);
        }
        let Some(l) = b.next(Duration::from_millis(100)) else {
            continue;
        };
        if l.kind == 'D' && l.field(3) == idstr {
            seen.push(l.clone());
        }
        if tendons
            .iter()
            .all(|t| seen.iter().any(|d| d.int(0) == i64::from(*t)))
        {
            return seen;
        }
        if l.kind == 'S' {
            statuses += 1;
            // The second status after the answer: the first may predate the move's start.
            let st = l.field(4).as_bytes();
            if statuses >= 2 && tendons.iter().all(|&t| st[usize::from(t) - 1] != b'm') {
                idle_since.get_or_insert_with(Instant::now);
            }
        }
    }
}

/// The board's positions once everything rests, checked against the plant.
fn at_rest(b: &mut Board) -> ([i64; 3], [i64; 3], String) {
    let truth = b.truth_at_rest();
    b.fresh_status();
    let s = b.fresh_status();
    (b.positions(), truth.pulses, s.field(4).to_owned())
}

/// Returns the number of failed checks.
fn exactness(n: usize, seed: u64, limit: i64, targets_file: Option<&str>) -> usize {
    let mut b = boot("exact", &[]);
    for t in 1..=3 {
        // The limits a little beyond the targets' range: a coast past a target on the
        // limit itself would end that move `limit`, by the protocol.
        assert_eq!(b.cmd(&format!("L {t} {} {}", -limit - 10, limit + 10)).1, "ok");
    }
    let mut rng = Rng(seed);
    let mut targets = Vec::new();
    let (mut worst_target, mut worst_truth, mut not_ok) = (0i64, 0i64, 0usize);
    let mut per_count_s = Vec::new();
    let t0 = Instant::now();
    for k in 0..n {
        let target = [0, 1, 2].map(|_| rng.range(-limit, limit));
        targets.push(target);
        let before = b.positions();
        let (id, a) = b.cmd(&format!("G {} {} {}", target[0], target[1], target[2]));
        assert_eq!(a, "ok");
        let start = Instant::now();
        let done = wait_move(&mut b, id, &[1, 2, 3], false);
        let took = start.elapsed().as_secs_f64();
        not_ok += done.iter().filter(|d| d.field(1) != "ok").count();
        let (pos, truth, _) = at_rest(&mut b);
        if pos != target || truth != pos {
            let tail: Vec<String> = b
                .log
                .iter()
                .rev()
                .take(30)
                .rev()
                .map(|l| format!("{} {:?}", l.kind, l.fields))
                .collect();
            eprintln!(
                "target {k} {target:?} from {before:?}: board {pos:?}, plant {truth:?}, D {done:?}\n{}",
                tail.join("\n")
            );
        }
        for i in 0..3 {
            worst_target = worst_target.max((pos[i] - target[i]).abs());
            worst_truth = worst_truth.max((truth[i] - pos[i]).abs());
        }
        let dist = (0..3).map(|i| (target[i] - before[i]).abs()).max().unwrap_or(0);
        if dist >= 20 {
            per_count_s.push(took / dist as f64);
        }
        if (k + 1) % 50 == 0 {
            eprintln!(
                "{} targets, {:.0} s: worst off target {worst_target}, worst board-vs-plant {worst_truth}, \
                 not ok {not_ok}",
                k + 1,
                t0.elapsed().as_secs_f64()
            );
        }
    }
    if let Some(f) = targets_file {
        let text: String = targets
            .iter()
            .map(|t| format!("{},{},{}\n", t[0], t[1], t[2]))
            .collect();
        std::fs::write(f, text).unwrap();
    }
    println!(
        "exactness: {n} random G targets in [-{limit}, {limit}]^3 (seed {seed:#x}): counts off target, \
         worst over every tendon {worst_target}; board vs the plant's true travel, worst {worst_truth}; \
         D lines other than ok {not_ok}; {:.0} s",
        t0.elapsed().as_secs_f64()
    );
    // 100-count moves of one tendon at a time, there and back.
    let mut wall = Vec::new();
    let mut board_ms = Vec::new();
    for k in 0..12 {
        let t = (k % 3) as u8 + 1;
        let p = b.positions()[usize::from(t) - 1];
        let to = if p > 0 { p - 100 } else { p + 100 };
        let s0 = b.fresh_status().int(0);
        let (id, a) = b.cmd(&format!("M {t} {to}"));
        assert_eq!(a, "ok");
        let start = Instant::now();
        let d = wait_move(&mut b, id, &[t], false);
        wall.push(start.elapsed().as_secs_f64());
        // Board time: from the status before the command to the one after the D.
        let s1 = b.fresh_status().int(0);
        board_ms.push((s1 - s0) as f64 - 100.0);
        assert_eq!((d[0].field(1), d[0].int(2)), ("ok", to), "{d:?}");
    }
    println!(
        "100-count moves: median {:.2} s wall, {:.2} s board time (max {:.2} s wall); G moves: median {:.1} \
         ms per count of the longest tendon's distance",
        percentile(&mut wall.clone(), 0.5),
        percentile(&mut board_ms, 0.5) / 1000.0,
        percentile(&mut wall, 1.0),
        percentile(&mut per_count_s, 0.5) * 1000.0
    );
    usize::from(worst_target != 0) + usize::from(worst_truth != 0) + not_ok
}

/// Returns the number of faults not detected, or detected with a wrong position.
fn faults() -> usize {
    let mut failed = 0;
    // Stall: a tendon jammed mid-move.
    let mut b = boot("stall", &[]);
    let (id, _) = b.cmd("G 150 150 150");
    std::thread::sleep(Duration::from_millis(400));
    b.control("stall 2");
    let done = wait_move(&mut b, id, &[1, 2, 3], false);
    let (pos, truth, state) = at_rest(&mut b);
    let r: Vec<String> = done
        .iter()
        .map(|d| format!("{} {}", d.field(0), d.field(1)))
        .collect();
    println!(
        "fault stall (tendon 2 jammed mid-move): D lines {r:?}, state {state}, positions {pos:?}, plant \
         {truth:?}: {}",
        if pos == truth && r.contains(&"2 stall".to_owned()) {
            "detected, exact"
        } else {
            failed += 1;
            "WRONG"
        }
    );
    drop(b);

    // The host falls silent mid-move.
    let mut b = boot("silent", &[]);
    assert_eq!(b.cmd("W 500").1, "ok");
    let (id, _) = b.cmd("G 400 -400 300");
    let done = wait_move(&mut b, id, &[1, 2, 3], true);
    let (pos, truth, state) = at_rest(&mut b);
    if done.len() != 3 {
        let tail: Vec<String> = b
            .log
            .iter()
            .rev()
            .take(20)
            .rev()
            .map(|l| format!("{} {:?}", l.kind, l.fields))
            .collect();
        eprintln!("host silent, #{id}:\n{}", tail.join("\n"));
    }
    let all_wd = done.len() == 3 && done.iter().all(|d| d.field(1) == "watchdog");
    println!(
        "fault host silent mid-move (W 500): D lines {:?}, state {state}, positions {pos:?}, plant {truth:?}: {}",
        done.iter().map(|d| d.field(1).to_owned()).collect::<Vec<_>>(),
        if pos == truth && all_wd && state == "www" {
            "detected, exact, nothing moving"
        } else {
            failed += 1;
            "WRONG"
        }
    );
    drop(b);

    // Line noise at 1e-3 per byte on the board->host wire.
    let mut b = boot("noise", &["--noise-rate", "0.001", "--noise-seed", "15"]);
    // The host watchdog off: an answer lost to the noise makes the host resend only after
    // 1.5 s, longer than the default 1 s watchdog, which then stops the move (rightly: the
    // host was silent; the watchdog has its own check above).
    assert_eq!(b.cmd("W 0").1, "ok");
    let mut rng = Rng(0xbad_11e);
    let mut wrong = 0;
    let start = Instant::now();
    let mut moves = 0;
    while start.elapsed() < Duration::from_secs(60) {
        let target = [0, 1, 2].map(|_| rng.range(-200, 200));
        let (id, _) = b.cmd(&format!("G {} {} {}", target[0], target[1], target[2]));
        let done = wait_move(&mut b, id, &[1, 2, 3], false);
        let (pos, truth, state) = at_rest(&mut b);
        moves += 1;
        if pos != target || truth != target {
            wrong += 1;
            let d: Vec<&[String]> = done.iter().map(|l| &l.fields[..]).collect();
            println!(
                "fault line noise: move {moves} #{id} to {target:?} ended at {pos:?} (plant {truth:?}), state \
                 {state}, D lines {d:?}"
            );
        }
    }
    // No accepted status line carries a position the tendon could not have reached: from
    // one status line to the next a tendon moves at most 0.25 counts per ms (full speed is
    // about 0.16), plus 2. A corrupted line that passed the CRC would show as a jump.
    let statuses: Vec<&Line> = b.log.iter().filter(|l| l.kind == 'S').collect();
    let bad = statuses
        .windows(2)
        .filter(|w| {
            let dt = (w[1].int(0) - w[0].int(0)).max(0);
            (1..4).any(|i| (w[1].int(i) - w[0].int(i)).abs() > dt / 4 + 2)
        })
        .count();
    failed += wrong + bad;
    println!(
        "fault line noise 1e-3/byte: {moves} G moves in 60 s, {} lines rejected (CRC or form), {} lines missing \
         by sequence, {} accepted; moves not exact {wrong}; accepted status lines with impossible jumps {bad}",
        b.noise,
        b.gaps,
        b.log.len()
    );
    drop(b);

    // A reset mid-session (the reset pin, mid-move).
    let mut b = boot("reset", &[]);
    let (id, _) = b.cmd("G 300 300 300");
    let _ = b.wait_for(Duration::from_millis(600), |_| false);
    let before = b.positions();
    b.control("reset");
    let boot_line = b
        .wait_for(LONG, |l| l.kind == 'B')
        .expect("a boot line after the reset");
    let lost_d = b
        .log
        .iter()
        .any(|l| l.kind == 'D' && l.field(3) == id.to_string());
    let (pos, truth, state) = at_rest(&mut b);
    println!(
        "fault reset mid-move: boot line {:?} seq {} (positions restart at zero: the host is told), last \
         positions before {before:?}, after {pos:?}, state {state}, plant at rest {truth:?}; D of the move \
         {}",
        boot_line.fields,
        boot_line.seq,
        if lost_d { "sent" } else { "none (the board reset)" }
    );
    let detected = boot_line.seq == 0 && pos == [0, 0, 0] && state == "...";
    if !detected {
        println!("fault reset mid-move: WRONG");
    }
    failed + usize::from(!detected)
}

fn main() {
    let mut n = 1000;
    let mut seed = 0x15_cab1e;
    let mut limit = 200;
    let mut run_faults = true;
    let mut targets_file = None;
    let mut print_only = false;
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < args.len() {
        let v = args.get(i + 1);
        match (args[i].as_str(), v) {
            ("--targets", Some(v)) => n = v.parse().expect("--targets N"),
            ("--seed", Some(v)) => seed = v.parse().expect("--seed S"),
            ("--limit", Some(v)) => limit = v.parse().expect("--limit C"),
            ("--targets-file", Some(v)) => targets_file = Some(v.clone()),
            ("--print-targets", _) => {
                print_only = true;
                i += 1;
                continue;
            }
            ("--no-faults", _) => {
                run_faults = false;
                i += 1;
                continue;
            }
            (a, _) => {
                eprintln!("cable_fw_soak: unknown or incomplete argument {a}");
                std::process::exit(2);
            }
        }
        i += 2;
    }
    if print_only {
        let mut rng = Rng(seed);
        for _ in 0..n {
            let t = [0, 1, 2].map(|_| rng.range(-limit, limit));
            println!("{},{},{}", t[0], t[1], t[2]);
        }
        return;
    }
    if !cable_fw_board::built() {
        eprintln!("cable-fw is not built: bash scripts/build-firmware.sh");
        std::process::exit(2);
    }
    let mut failed = exactness(n, seed, limit, targets_file.as_deref());
    if run_faults {
        failed += faults();
    }
    if failed > 0 {
        eprintln!("cable_fw_soak: {failed} checks failed");
        std::process::exit(1);
    }
}
