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
//! beside three floors: whole counts (the best of the 2^6 roundings of the target's own
//! counts), the best whole counts of the plant that a search knowing it finds (its own
//! inverse kinematics from the seeds nearest the target, each solution's best rounding
//! then a descent over +-1 and +-2 counts on one or two channels, inside the region both
//! calibrations support: what a controller could reach at best), and the quantised moves
//! (the plant's tip after one quantised move from zero straight to the target's own
//! counts rounded).
//!
//! `cargo run --release -p cable-track --example closed_loop [TARGETS] [SEED]`

use std::collections::BTreeMap;
use std::path::Path;

use cable_core::IkSolver;
use cable_track::bench_rig::{
    as_f64, at_zero, reachable_targets, run_targets, true_tip, ExactActuator, QuantisedActuator, RigResult,
};
use cable_track::closed_loop::{distance, Actuator, LoopOptions};
use cable_track::{FilterOptions, SimTrackerSettings};

fn load(path: &str) -> Box<IkSolver<f64>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let file = cable_io::CalibrationFile::load(&root.join(path)).expect("calibration");
    cable_calib::ik::solver(&file, path).expect("solver")
}

/// Plant inverse-kinematics starts of [`plant_best_counts`]: the seeds whose plant tip is
/// nearest the target.
const PLANT_STARTS: usize = 48;

/// The smallest TRUE error (m) of whole counts that a search knowing the plant finds for
/// `target` (module docs), from the target's own counts `own` and the plant's inverse
/// kinematics from its [`PLANT_STARTS`] seeds nearest the target.
fn plant_best_counts(plant: &IkSolver<f64>, model: &IkSolver<f64>, own: &[f64], target: [f64; 3]) -> f64 {
    let n = own.len();
    let error = |q: &[f64]| {
        if plant.is_supported(q) && model.is_supported(q) {
            distance(true_tip(plant, q), target)
        } else {
            f64::INFINITY
        }
    };
    let seeds = plant.seeds();
    let mut nearest: Vec<(f64, usize)> = (0..seeds.len())
        .filter_map(|i| {
            seeds
                .get(i)
                .map(|(_, tip)| ((tip - nalgebra::Vector3::from(target)).norm(), i))
        })
        .collect();
    nearest.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut starts = vec![own.to_vec()];
    for &(_, i) in nearest.iter().take(PLANT_STARTS) {
        let (seed, _) = seeds.get(i).expect("a seed");
        let solution = plant
            .solve_from(&cable_core::IkTarget::position(target.into()), &seed[..n])
            .expect("plant ik");
        starts.push(solution.counts().to_vec());
    }
    let mut best = f64::INFINITY;
    for q in starts {
        let (mut at, mut e) = (Vec::new(), f64::INFINITY);
        for bits in 0..1u32 << n {
            let r: Vec<f64> = q
                .iter()
                .enumerate()
                .map(|(i, &c)| if bits & (1 << i) != 0 { c.ceil() } else { c.floor() })
                .collect();
            let er = error(&r);
            if er < e {
                (at, e) = (r, er);
            }
        }
        if !e.is_finite() {
            continue;
        }
        // descent over +-1 and +-2 counts of one channel or two
        loop {
            let mut step: Option<(Vec<f64>, f64)> = None;
            for i in 0..n {
                for k in i..n {
                    for di in [-2.0, -1.0, 1.0, 2.0] {
                        for dk in [-2.0, -1.0, 0.0, 1.0, 2.0] {
                            if (k == i) != (dk == 0.0) {
                                continue;
                            }
                            let mut r = at.clone();
                            r[i] += di;
                            r[k] += dk;
                            let er = error(&r);
                            if er < step.as_ref().map_or(e, |s| s.1) {
                                step = Some((r, er));
                            }
                        }
                    }
                }
            }
            match step {
                Some((r, er)) => (at, e) = (r, er),
                None => break,
            }
        }
        best = best.min(e);
    }
    best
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
    actuator: impl Fn(cable_track::bench_rig::Where, u64) -> A,
) -> Run {
    let mut options = LoopOptions {
        max_moves,
        ..LoopOptions::default()
    };
    options.control.min_move_counts = min_move_counts;
    let results: Vec<RigResult> =
        run_targets(plant, model, targets, &options, actuator).expect("closed loop");
    let mut outcomes = BTreeMap::new();
    for (i, r) in results.iter().enumerate() {
        *outcomes.entry(r.outcome).or_default() += 1;
        if std::env::var_os("CLOSED_LOOP_TRACE").is_some() && r.outcome != "reached" {
            let errs: Vec<String> = r.measured_m.iter().map(|e| format!("{:.1}", e * 1e3)).collect();
            eprintln!("target {i} {}: {} | {:?}", r.outcome, errs.join(" "), r.counts);
        }
    }
    Run {
        errors_m: results.iter().map(|r| r.true_error_m).collect(),
        moves: results.iter().map(|r| r.moves as f64).collect(),
        outcomes,
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let count: usize = args.get(1).map_or(500, |a| a.parse().expect("TARGETS"));
    let seed: u64 = args.get(2).map_or(16, |a| a.parse().expect("SEED"));
    let plant = load("data/calibration/thesis_robot_selected.json");
    let model = load("data/calibration/thesis_robot.json");
    let n = plant.robot().count_len();
    let (counts, targets, tries) = reachable_targets(&plant, &model, count, seed);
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
            let at = at_zero(n);
            let mut a = QuantisedActuator::new(at.clone(), 9000 + i as u64);
            let r: Vec<i64> = q.iter().map(|c| c.round() as i64).collect();
            a.move_to(&r).expect("move");
            let landed = as_f64(&at.borrow());
            distance(true_tip(&plant, &landed), *t)
        })
        .collect();
    let plant_floor: Vec<f64> = counts
        .iter()
        .zip(&targets)
        .map(|(q, t)| plant_best_counts(&plant, &model, q, *t))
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
    row(
        "floor: whole counts of the target's own counts",
        &integer_floor,
        None,
    );
    row(
        "floor: best whole counts of the plant (a search that knows it)",
        &plant_floor,
        None,
    );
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
