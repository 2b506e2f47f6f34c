//! Goto exactness and speed, cable-fw beside D.9 (issue 15).
//!
//! ```sh
//! cargo run --release -p cable-serial --example goto_exactness -- --targets 1000
//! cargo run --release -p cable-serial --example goto_exactness -- --port /dev/pts/N --targets 100
//! ```
//!
//! Without `--port`: the built-in simulated boards, cable-fw and D.9, each in-process on
//! virtual time (deterministic; times are simulated seconds), on the same random targets
//! within the synthetic calibration's count range [0, 100]. With `--port`: the board
//! behind that port (`cable-cli sim --firmware cable-fw-avr` prints one), in real time.
//!
//! For each board: how many gotos reached, the counts off target per tendon at the end
//! (target minus position, from the host's positions and, for the simulated boards, the
//! plant's truth), the time per goto, and the time of a 100-count move of each tendon
//! (out and back, 5 times). The simulated cable-fw board runs once more with line noise
//! at 1e-3 per byte on what it sends.

use std::sync::Arc;

use cable_serial::clock::{Clock, VirtualClock};
use cable_serial::driver::{GotoOptions, Options, Quiet, Robot};
use cable_serial::protocol::Firmware;
use cable_serial::sim::{self, SimConfig, VirtualBoard};
use cable_serial::transport::Link;

struct Args {
    targets: usize,
    seed: u64,
    port: Option<String>,
}

fn args() -> Result<Args, String> {
    let mut a = Args {
        targets: 1000,
        seed: 1,
        port: None,
    };
    let mut it = std::env::args().skip(1);
    while let Some(k) = it.next() {
        let v = it.next().ok_or(format!("{k} needs a value"))?;
        match k.as_str() {
            "--targets" => a.targets = v.parse().map_err(|_| format!("--targets {v}: not a number"))?,
            "--seed" => a.seed = v.parse().map_err(|_| format!("--seed {v}: not a number"))?,
            "--port" => a.port = Some(v),
            _ => return Err(format!("unknown option {k} (--targets N, --seed S, --port PATH)")),
        }
    }
    Ok(a)
}

/// Targets uniform in [0, 100] per tendon (xorshift64).
fn targets(seed: u64, n: usize) -> Vec<[i64; 3]> {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x % 101) as i64
    };
    (0..n).map(|_| [next(), next(), next()]).collect()
}

#[derive(Default)]
struct Tally {
    reached: usize,
    gotos: usize,
    /// |target - position| per tendon: counts of 0, 1, 2, 3 and more.
    hist: [[usize; 4]; 3],
    max_err: [i64; 3],
    sum_err: [i64; 3],
    truth_mismatch: usize,
    time_s: f64,
}

impl Tally {
    fn add(&mut self, target: [i64; 3], position: [i64; 3], truth: Option<[i64; 3]>, reached: bool, t: f64) {
        self.gotos += 1;
        self.reached += usize::from(reached);
        self.time_s += t;
        for i in 0..3 {
            let e = (target[i] - position[i]).abs();
            self.hist[i][e.min(3) as usize] += 1;
            self.max_err[i] = self.max_err[i].max(e);
            self.sum_err[i] += e;
        }
        if truth.is_some_and(|t| t != position) {
            self.truth_mismatch += 1;
        }
    }

    fn print(&self, name: &str, time_unit: &str) {
        let n = self.gotos.max(1) as f64;
        println!("{name}: {} gotos, {} reached", self.gotos, self.reached);
        for i in 0..3 {
            println!(
                "  tendon {}: |target - position| mean {:.2}, max {} counts; 0: {}, 1: {}, 2: {}, >=3: {}",
                i + 1,
                self.sum_err[i] as f64 / n,
                self.max_err[i],
                self.hist[i][0],
                self.hist[i][1],
                self.hist[i][2],
                self.hist[i][3]
            );
        }
        println!(
            "  host positions differing from the plant's truth after a goto: {}",
            self.truth_mismatch
        );
        println!("  mean time per goto: {:.2} s {time_unit}", self.time_s / n);
    }
}

/// Runs the gotos and the 100-count moves on one robot.
fn measure<L: Link>(
    name: &str,
    robot: &mut Robot<L>,
    clock: &dyn Clock,
    targets: &[[i64; 3]],
    truth: &dyn Fn(&Robot<L>) -> Option<[i64; 3]>,
    time_unit: &str,
) {
    // An emulated board on a loaded machine runs slower than real time.
    let opts = GotoOptions {
        timeout_s: 300.0,
        ..GotoOptions::default()
    };
    let mut tally = Tally::default();
    for &t in targets {
        let t0 = clock.now();
        match robot.goto(0, t, &opts, &mut Quiet) {
            Ok(r) => {
                let p = r.positions[0];
                tally.add(t, p, truth(robot), r.reached, clock.now() - t0);
            }
            Err(e) => {
                println!("  goto {t:?}: {e}");
                let p = robot.position(0).unwrap_or_default();
                tally.add(t, p, truth(robot), false, clock.now() - t0);
            }
        }
    }
    tally.print(name, time_unit);
    // 100-count moves of each tendon, from 0 to 100 and back, 5 times.
    let mut times = [0.0f64; 3];
    let mut n = [0u32; 3];
    let _ = robot.goto(0, [0, 0, 0], &opts, &mut Quiet);
    for i in 0..3 {
        for k in 0..10 {
            let mut t = [0i64; 3];
            t[i] = if k % 2 == 0 { 100 } else { 0 };
            let t0 = clock.now();
            if robot.goto(0, t, &opts, &mut Quiet).is_ok() {
                times[i] += clock.now() - t0;
                n[i] += 1;
            }
        }
    }
    let per: Vec<String> = (0..3)
        .map(|i| format!("tendon {}: {:.2} s", i + 1, times[i] / f64::from(n[i].max(1))))
        .collect();
    println!("  time per 100-count move ({time_unit}): {}", per.join(", "));
    if let Some(s) = robot.stats(0) {
        println!(
            "  noise lines {}, sequence gaps {}, retransmits {}, board resets {}",
            s.noise_lines, s.sequence_gaps, s.retransmits, s.board_resets
        );
    }
}

fn simulated(firmware: Firmware, line_noise: f64, targets: &[[i64; 3]]) {
    let clock = Arc::new(VirtualClock::new());
    let config = SimConfig {
        firmware,
        line_noise,
        ..SimConfig::default()
    };
    let board = VirtualBoard::new(&config, 7, clock.clone());
    let options = Options {
        clock: clock.clone(),
        ..Options::default()
    };
    let calib = sim::demo_robot(1).expect("the demo calibration");
    let mut robot = match Robot::from_links(vec![("virtual".into(), board)], Some(calib), options) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    };
    let name = if line_noise > 0.0 {
        format!("simulated {firmware} board, line noise {line_noise} per byte")
    } else {
        format!("simulated {firmware} board")
    };
    let truth = |r: &Robot<VirtualBoard>| r.link(0).map(VirtualBoard::true_position);
    measure(
        &name,
        &mut robot,
        clock.as_ref(),
        targets,
        &truth,
        "simulated time",
    );
}

fn main() {
    let a = match args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    let targets = targets(a.seed, a.targets);
    match &a.port {
        None => {
            simulated(Firmware::CableFw, 0.0, &targets);
            simulated(Firmware::CableFw, 1e-3, &targets);
            simulated(Firmware::D9, 0.0, &targets);
        }
        Some(port) => {
            let options = Options {
                silence_timeout_s: 5.0,
                ..Options::default()
            };
            let clock = Arc::clone(&options.clock);
            let calib = sim::demo_robot(1).expect("the demo calibration");
            let mut robot = match Robot::open(&[port.as_str()], Some(calib), options) {
                Ok(r) => r,
                Err(e) => {
                    eprintln!("error: {e}");
                    std::process::exit(1);
                }
            };
            let fw = robot
                .firmware(0)
                .map_or("unknown firmware".to_string(), |f| f.to_string());
            measure(
                &format!("{port} ({fw})"),
                &mut robot,
                clock.as_ref(),
                &targets,
                &|_| None,
                "real time",
            );
        }
    }
}
