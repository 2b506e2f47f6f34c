//! Soak test: stream simulated boards at full line rate for a long time and check that
//! not one line is lost or misparsed, optionally while moving the tendons.
//!
//! ```text
//! cargo run --release -p cable-serial --example soak -- [SECONDS] [--boards N] [--speed K] [--moves]
//! ```
//!
//! SECONDS defaults to 120 (of the simulation clock); `--speed K` runs the simulation K
//! times faster than real time (default 1: real time, 9600 baud); `--moves` keeps the
//! robot moving between random targets, and checks the tracked positions against the
//! simulator's truth at the end. Exit status 0 when everything matched.

use std::process::ExitCode;
use std::sync::Arc;

use cable_serial::clock::{self, Clock};
use cable_serial::driver::{GotoOptions, Options, Robot, Update};
use cable_serial::protocol::FaultKind;
use cable_serial::sim::{self, SimConfig};

struct Args {
    seconds: f64,
    boards: usize,
    speed: f64,
    moves: bool,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        seconds: 120.0,
        boards: 2,
        speed: 1.0,
        moves: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = |name: &str| it.next().ok_or(format!("{name} needs a value"));
        match arg.as_str() {
            "--boards" => a.boards = value("--boards")?.parse().map_err(|e| format!("--boards: {e}"))?,
            "--speed" => a.speed = value("--speed")?.parse().map_err(|e| format!("--speed: {e}"))?,
            "--moves" => a.moves = true,
            s => a.seconds = s.parse().map_err(|e| format!("duration {s:?}: {e}"))?,
        }
    }
    if !(1..=3).contains(&a.boards) {
        return Err("--boards must be 1 to 3".into());
    }
    Ok(a)
}

/// A tiny generator for the random targets.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self, n: i64) -> i64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 33) % n as u64) as i64
    }
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("soak: {e}");
            return ExitCode::from(2);
        }
    };
    match run(&args) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::FAILURE,
        Err(e) => {
            eprintln!("soak: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: &Args) -> Result<bool, Box<dyn std::error::Error>> {
    let clock: Arc<dyn Clock> = if args.speed == 1.0 {
        clock::real()
    } else {
        clock::scaled(args.speed)
    };
    let calib = sim::demo_robot(args.boards)?;
    // Torn reads off: every transmitted line must come out as a sample.
    let config = SimConfig {
        clock: Arc::clone(&clock),
        log_lines: true,
        tear_probability: 0.0,
        ..SimConfig::default()
    };
    let sims = sim::spawn_boards(args.boards, Some(calib), &config)?;
    let options = Options {
        clock: Arc::clone(&clock),
        ..Options::default()
    };
    let mut robot = Robot::open(&sims.paths(), Some(calib), options)?;

    let mut received: Vec<Vec<[i16; 3]>> = vec![Vec::new(); args.boards];
    let mut misparsed = 0u64;
    let mut partial = 0u64;
    let mut moves = 0u32;
    let mut rng = Lcg(7);
    let started_real = std::time::Instant::now();
    let t_end = robot.elapsed() + args.seconds;
    let mut take = |u: &Update, received: &mut Vec<Vec<[i16; 3]>>| match *u {
        Update::Sample(r) => received[r.board].push(r.counts),
        Update::Fault { fault, board, t } => {
            if fault.kind == FaultKind::PartialLine {
                partial += 1;
            } else {
                misparsed += 1;
                eprintln!("t = {t:.3} s board {board}: {fault}");
            }
        }
        _ => {}
    };
    while robot.elapsed() < t_end {
        if args.moves {
            let targets: Vec<Option<[i64; 3]>> = (0..args.boards)
                .map(|_| Some([rng.next(90), rng.next(90), rng.next(90)]))
                .collect();
            let opts = GotoOptions {
                timeout_s: (t_end - robot.elapsed()).max(0.0),
                ..GotoOptions::default()
            };
            let report = robot.goto_all(&targets, &opts, &mut |u: &Update| take(u, &mut received))?;
            moves += report.moves;
        } else if let Some(u) = robot.next_update(0.5)? {
            take(&u, &mut received);
        }
    }
    // Let the last moves finish coasting and their lines arrive, so that the positions
    // can be compared; then stop the boards' output and drain what is in flight.
    loop {
        let seen = sims
            .boards()
            .iter()
            .enumerate()
            .all(|(i, b)| robot.counts(i) == Some(b.counters()));
        if sims.is_idle() && seen {
            break;
        }
        if let Some(u) = robot.next_update(0.01)? {
            take(&u, &mut received);
        }
    }
    let tracked = robot.positions();
    let truth = sims.true_positions();
    for b in sims.boards() {
        b.stall(10.0);
    }
    let drain_until = robot.elapsed() + 0.3;
    while robot.elapsed() < drain_until {
        if let Some(u) = robot.next_update(0.05)? {
            take(&u, &mut received);
        }
    }
    let real_s = started_real.elapsed().as_secs_f64();

    let mut ok = misparsed == 0;
    let mut total = 0usize;
    for (i, b) in sims.boards().iter().enumerate() {
        let sent = b.transmitted_lines();
        let got = &received[i];
        total += got.len();
        // The host skips the first line after opening (it cannot know it is whole).
        let skipped = sent.len().saturating_sub(got.len());
        let matches = skipped <= 1 && sent[skipped..] == got[..];
        let stats = b.stats();
        println!(
            "board {i}: {} lines sent, {} received, {} skipped at open, {} bytes, {} moves, match: {}",
            sent.len(),
            got.len(),
            skipped,
            stats.bytes_sent,
            stats.moves,
            if matches { "yes" } else { "NO" }
        );
        ok &= matches;
    }
    if args.moves {
        println!("positions: tracked {tracked:?}, true {truth:?}");
        ok &= truth == tracked;
    }
    println!(
        "{:.1} s simulated ({:.1} s real), {total} lines, {:.1} lines/s per board, {moves} moves, \
         {misparsed} misparsed, {partial} partial first lines: {}",
        args.seconds,
        real_s,
        total as f64 / args.seconds / args.boards as f64,
        if ok { "PASS" } else { "FAIL" }
    );
    Ok(ok)
}
