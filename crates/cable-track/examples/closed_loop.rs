//! The closed-loop benchmark of issue 16, on the simulated two-section robot: the plant
//! (the truth) is `data/calibration/thesis_robot_selected.json`, the model the host uses
//! `data/calibration/thesis_robot.json`, the tracker the default simulated one (0.5 mm
//! per axis, dropouts; the loop averages 8 samples per measurement, as `goto --feedback`
//! does).
//!
//! Targets: the plant's tip at random continuous counts, uniform in the plant's count box
//! and kept where both calibrations support them (box, faces, coverage envelope). For
//! each target it reports the TRUE final tip error (the plant's tip at the final counts)
//! of
//!
//! * open loop: the model's inverse kinematics, rounded to whole counts (`goto --xyz`);
//! * closed loop with count-exact actuation (an ideal actuator: every move lands on the
//!   commanded whole counts), at most 30 moves, and at most 12;
//! * closed loop with the quantised moves of the built-in D.9 board (its counts per move,
//!   speed noise and coasting from `SimConfig::default()`; a tendon moves until it is
//!   within the driver's default count tolerance of the commanded counts);
//!
//! beside two floors: whole counts (the best of the 2^6 roundings of the target's own
//! counts) and the quantised moves (the plant's tip after one quantised move from zero
//! straight to the target's own counts rounded).
//!
//! `cargo run --release -p cable-track --example closed_loop [TARGETS] [SEED]`

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::path::Path;
use std::rc::Rc;

use cable_core::IkSolver;
use cable_serial::sim::SimConfig;
use cable_track::closed_loop::{close_loop, distance, Actuator, LoopOptions, TipMeter};
use cable_track::sim_tracker::TrackerNoise;
use cable_track::{FilterOptions, Measurement, SimTrackerSettings};
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};

fn load(path: &str) -> Box<IkSolver<f64>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let file = cable_io::CalibrationFile::load(&root.join(path)).expect("calibration");
    cable_calib::ik::solver(&file, path).expect("solver")
}

/// The plant's tip at counts.
fn true_tip(plant: &IkSolver<f64>, counts: &[f64]) -> [f64; 3] {
    let v = plant.robot().tip(counts).expect("plant tip");
    [v.x, v.y, v.z]
}

fn as_f64(c: &[i64]) -> Vec<f64> {
    c.iter().map(|&c| c as f64).collect()
}

/// The counts where the robot is, shared by the actuator and the meter.
type Where = Rc<RefCell<Vec<i64>>>;

/// Moves land exactly on the commanded counts.
struct ExactActuator {
    at: Where,
}

impl Actuator for ExactActuator {
    fn counts(&mut self) -> cable_track::Result<Vec<i64>> {
        Ok(self.at.borrow().clone())
    }
    fn move_to(&mut self, counts: &[i64]) -> cable_track::Result<()> {
        *self.at.borrow_mut() = counts.to_vec();
        Ok(())
    }
}

/// The built-in D.9 board's moves: each tendon moves by whole moves (counts per move
/// with the speed noise, then the coasting) until it is within `tolerance` counts of its
/// target; the position is the encoder's floor of the continuous travel.
struct QuantisedActuator {
    at: Where,
    travel: Vec<f64>,
    config: SimConfig,
    tolerance: f64,
    rng: SmallRng,
}

impl QuantisedActuator {
    fn new(at: Where, seed: u64) -> Self {
        let config = SimConfig::default();
        // the driver's default goto tolerance before a move was seen: half a move, rounded up
        let tolerance = (config.counts_per_move[0][0] / 2.0).ceil();
        let n = at.borrow().len();
        Self {
            at,
            travel: vec![0.5; n],
            config,
            tolerance,
            rng: SmallRng::seed_from_u64(seed),
        }
    }

    fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.rng.random::<f64>();
        let u2 = self.rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

impl Actuator for QuantisedActuator {
    fn counts(&mut self) -> cable_track::Result<Vec<i64>> {
        Ok(self.at.borrow().clone())
    }
    fn move_to(&mut self, counts: &[i64]) -> cable_track::Result<()> {
        for (i, &t) in counts.iter().enumerate() {
            let ch = i % 3;
            for _ in 0..1000 {
                let d = t as f64 - self.travel[i].floor();
                if d.abs() <= self.tolerance {
                    break;
                }
                let per_move = self.config.counts_per_move[ch][usize::from(d < 0.0)];
                let speed = 1.0 + self.config.speed_noise * self.normal();
                let coast = self.config.coast_counts * (1.0 + self.config.speed_noise * self.normal());
                self.travel[i] += d.signum() * (per_move * speed + coast);
            }
        }
        *self.at.borrow_mut() = self.travel.iter().map(|x| x.floor() as i64).collect();
        Ok(())
    }
}

/// The simulated tracker's noise on the plant's tip, averaged as `goto --feedback` does.
struct NoisyMeter<'a> {
    plant: &'a IkSolver<f64>,
    noise: TrackerNoise,
    samples: usize,
    at: Where,
}

impl TipMeter for NoisyMeter<'_> {
    fn measure(&mut self) -> cable_track::Result<Measurement> {
        let truth = true_tip(self.plant, &as_f64(&self.at.borrow()));
        let mut sum = [0.0; 3];
        let mut n = 0;
        while n < self.samples {
            if let Some(m) = self.noise.measure(truth) {
                for k in 0..3 {
                    sum[k] += m[k];
                }
                n += 1;
            }
        }
        Ok(Measurement {
            tip_m: sum.map(|s| s / n as f64),
            samples: n,
            standard_error_m: 0.0,
        })
    }
}

fn percentile(v: &[f64], p: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * p).round() as usize]
}

fn row(name: &str, errors_m: &[f64], moves: Option<&[f64]>) {
    let fraction =
        |mm: f64| errors_m.iter().filter(|&&e| e <= mm * 1e-3).count() as f64 / errors_m.len() as f64;
    println!(
        "| {name} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} % | {:.1} % | {} |",
        percentile(errors_m, 0.5) * 1e3,
        percentile(errors_m, 0.95) * 1e3,
        percentile(errors_m, 0.99) * 1e3,
        percentile(errors_m, 1.0) * 1e3,
        100.0 * fraction(2.5),
        100.0 * fraction(4.0),
        moves.map_or("".into(), |m| format!(
            "{:.0} ({:.0})",
            percentile(m, 0.5),
            percentile(m, 0.95)
        )),
    );
}

struct Run {
    errors_m: Vec<f64>,
    moves: Vec<f64>,
    outcomes: BTreeMap<&'static str, usize>,
}

fn run<A: Actuator>(
    plant: &IkSolver<f64>,
    model: &IkSolver<f64>,
    targets: &[[f64; 3]],
    max_moves: usize,
    min_move_counts: f64,
    actuator: impl Fn(Where, u64) -> A,
) -> Run {
    let mut out = Run {
        errors_m: Vec::new(),
        moves: Vec::new(),
        outcomes: BTreeMap::new(),
    };
    let n = model.robot().count_len();
    for (i, &target) in targets.iter().enumerate() {
        let at: Where = Rc::new(RefCell::new(vec![0; n]));
        let settings = SimTrackerSettings {
            seed: 1000 + i as u64,
            ..SimTrackerSettings::default()
        };
        let mut act = actuator(Rc::clone(&at), 5000 + i as u64);
        let mut meter = NoisyMeter {
            plant,
            noise: TrackerNoise::new(&settings),
            samples: FilterOptions::default().samples,
            at: Rc::clone(&at),
        };
        let mut options = LoopOptions {
            max_moves,
            ..LoopOptions::default()
        };
        options.control.min_move_counts = min_move_counts;
        let report =
            close_loop(model, target, &mut act, &mut meter, &options, &mut |_| {}).expect("closed loop");
        out.errors_m
            .push(distance(true_tip(plant, &as_f64(&report.counts)), target));
        if std::env::var_os("CLOSED_LOOP_TRACE").is_some() && !report.reached {
            let errs: Vec<String> = report
                .history
                .iter()
                .map(|h| format!("{:.1}", h.error_m * 1e3))
                .collect();
            eprintln!(
                "target {i} {}: {} | {:?}",
                report.outcome.name(),
                errs.join(" "),
                report.counts
            );
        }
        out.moves.push(report.iterations as f64);
        *out.outcomes.entry(report.outcome.name()).or_default() += 1;
    }
    out
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let count: usize = args.get(1).map_or(500, |a| a.parse().expect("TARGETS"));
    let seed: u64 = args.get(2).map_or(16, |a| a.parse().expect("SEED"));
    let plant = load("data/calibration/thesis_robot_selected.json");
    let model = load("data/calibration/thesis_robot.json");
    let n = plant.robot().count_len();
    let mut rng = SmallRng::seed_from_u64(seed);
    // random reachable targets: the plant's tip at random in-range counts
    let mut counts: Vec<Vec<f64>> = Vec::new();
    let mut tries = 0;
    while counts.len() < count {
        tries += 1;
        let q: Vec<f64> = (0..n)
            .map(|i| {
                let l = plant.limits(i / 3).expect("limits");
                let (lo, hi) = (l.lower[i % 3], l.upper[i % 3]);
                lo + (hi - lo) * rng.random::<f64>()
            })
            .collect();
        // on a supported face: the channels outside the pattern are exactly 0
        let mut q = q;
        for j in 0..n / 3 {
            let faces = plant.limits(j).expect("limits").faces;
            let choices: Vec<u8> = (0..8u8).filter(|f| faces & (1 << f) != 0).collect();
            let f = choices[(rng.random::<f64>() * choices.len() as f64) as usize % choices.len()];
            for ch in 0..3 {
                if f & (1 << ch) == 0 {
                    q[3 * j + ch] = 0.0;
                }
            }
        }
        if plant.is_supported(&q) && model.is_supported(&q) {
            counts.push(q);
        }
    }
    let targets: Vec<[f64; 3]> = counts.iter().map(|q| true_tip(&plant, q)).collect();
    println!(
        "{count} targets (seed {seed}; {tries} draws for them), plant thesis_robot_selected.json, model thesis_robot.json, \
         tracker {:.1} mm per axis with {} % dropouts, {} samples per measurement\n",
        SimTrackerSettings::default().noise_mm,
        SimTrackerSettings::default().dropout * 100.0,
        FilterOptions::default().samples
    );
    // floors
    let integer_floor: Vec<f64> = counts
        .iter()
        .zip(&targets)
        .map(|(q, t)| {
            (0..1u32 << n)
                .map(|bits| {
                    let r: Vec<f64> = q
                        .iter()
                        .enumerate()
                        .map(|(i, &c)| if bits & (1 << i) != 0 { c.ceil() } else { c.floor() })
                        .collect();
                    distance(true_tip(&plant, &r), *t)
                })
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    let quantised_floor: Vec<f64> = counts
        .iter()
        .zip(&targets)
        .enumerate()
        .map(|(i, (q, t))| {
            let at: Where = Rc::new(RefCell::new(vec![0; n]));
            let mut a = QuantisedActuator::new(Rc::clone(&at), 9000 + i as u64);
            let r: Vec<i64> = q.iter().map(|c| c.round() as i64).collect();
            a.move_to(&r).expect("move");
            let landed = as_f64(&at.borrow());
            distance(true_tip(&plant, &landed), *t)
        })
        .collect();
    // open loop: the model's IK, rounded into the limits (what goto --xyz commands)
    let open: Vec<f64> = targets
        .iter()
        .map(|t| {
            let sol = model
                .solve(&cable_core::IkTarget::position((*t).into()), &vec![0.0; n])
                .expect("ik");
            let r: Vec<f64> = sol.counts().iter().map(|c| c.round()).collect();
            distance(true_tip(&plant, &r), *t)
        })
        .collect();
    let exact30 = run(&plant, &model, &targets, 30, 1.0, |at, _| ExactActuator { at });
    let exact12 = run(&plant, &model, &targets, 12, 1.0, |at, _| ExactActuator { at });
    let quant30 = run(&plant, &model, &targets, 30, 4.0, QuantisedActuator::new);
    println!(
        "TRUE final tip error (mm) | median | 95th | 99th | max | <= 2.5 mm | <= 4 mm | moves median (95th)"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    row("floor: whole counts", &integer_floor, None);
    row("open loop (model IK, rounded)", &open, None);
    row(
        "closed loop, count-exact, <= 30 moves",
        &exact30.errors_m,
        Some(&exact30.moves),
    );
    row(
        "closed loop, count-exact, <= 12 moves",
        &exact12.errors_m,
        Some(&exact12.moves),
    );
    row(
        "floor: one D.9 quantised move to the target's counts",
        &quantised_floor,
        None,
    );
    row(
        "closed loop, D.9 quantised moves, <= 30 moves",
        &quant30.errors_m,
        Some(&quant30.moves),
    );
    println!();
    for (name, r) in [
        ("count-exact 30", &exact30),
        ("count-exact 12", &exact12),
        ("quantised 30", &quant30),
    ] {
        println!("outcomes {name}: {:?}", r.outcomes);
    }
}
