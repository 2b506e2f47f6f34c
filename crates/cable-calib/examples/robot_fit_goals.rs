//! The goals of issue 16 for calibrating a robot from tracked tips, measured on simulated
//! plants with the default tracker noise (0.5 mm per axis): the held-out tip RMS (on 500
//! other configurations, against the plant's true tips) of the starting model and of the
//! robot `fit_robot` refines, from 200 and 1,000 samples.
//!
//! (1) plant = the model (`thesis_robot.json`) with its geometry perturbed (gains +-10%,
//!     rotations and offset +-5 deg, lengths +-5 mm, radius +-5%), five random plants;
//! (2) plant = `thesis_robot_selected.json`, model = `thesis_robot.json`: the geometry
//!     alone, with the poly27 coefficients (one run per prior weight given as an
//!     argument), and with the kernel shape correction (`--model-correction kernel`).
//!
//! The kernel runs also give the held-out RMS of the correction in memory (before it is
//! distilled into the file's families), so that the two losses can be told apart.
//!
//! `cargo run --profile test -p cable-calib --example robot_fit_goals [W ...] [--skip-1]
//! [--kernel-only] [--seed S]`: `--kernel-only` draws every run's samples (so the draws
//! stay those of the full run) but fits only the kernel runs; `--samples N` (with
//! `--kernel-only`) fits only the kernel run of N samples, the draws unchanged; `--seed`
//! changes the draws (default 2026).

use cable_calib::robot_fit::shape_correction::{refine, CorrectedRobot, ShapeCorrectionOptions};
use cable_calib::robot_fit::{fit_robot, tip_errors, Corrections, ModelCorrection, RobotFitOptions};
use cable_calib::selection::cv::SplitMix;
use cable_io::thesis;
use cable_io::tip_samples::TipSamples;
use cable_io::CalibrationFile;

/// Counts near the training rows of each section (inside the models' coverage).
fn configurations(file: &CalibrationFile, n: usize, rng: &mut SplitMix) -> Vec<Vec<f64>> {
    (0..n)
        .map(|_| {
            let mut row = Vec::new();
            for s in &file.sections {
                let rows = s
                    .training_counts()
                    .expect("shipped files keep their training counts");
                let r = rows[(rng.next_u64() % rows.len() as u64) as usize];
                row.extend(r.map(|v| {
                    if v == 0.0 {
                        0.0
                    } else {
                        (v + (rng.uniform() * 6.0 - 3.0).round()).max(1.0)
                    }
                }));
            }
            row
        })
        .collect()
}

fn samples(plant: &CalibrationFile, counts: Vec<Vec<f64>>, noise_m: f64, rng: &mut SplitMix) -> TipSamples {
    let robot = plant.to_robot("plant").expect("plant");
    let tips_m = counts
        .iter()
        .map(|c| {
            let t = robot.tip(c).expect("tip");
            [t.x, t.y, t.z].map(|v| v + noise_m * rng.normal())
        })
        .collect();
    TipSamples {
        source: "simulated".into(),
        lines: (2..counts.len() + 2).collect(),
        counts,
        tips_m,
        covariances_m2: None,
    }
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt()
}

#[allow(clippy::too_many_arguments)] // one call per row of the table, all arguments named
fn run(
    name: &str,
    model: &CalibrationFile,
    plant: &CalibrationFile,
    n: usize,
    model_prior: Option<f64>,
    model_correction: ModelCorrection,
    rng: &mut SplitMix,
    fitted: bool,
) -> f64 {
    let train = samples(plant, configurations(model, n, rng), 0.5e-3, rng);
    let test = samples(plant, configurations(model, 500, rng), 0.0, rng);
    if !fitted {
        return 0.0;
    }
    // the geometry first, then (kernel runs) the shape correction on its file: the same
    // fit as `fit_robot` with the correction, with the correction kept for the in-memory
    // figure (the covariance rescaling does not move the tips)
    let options = RobotFitOptions {
        folds: 0,
        model_prior,
        ..RobotFitOptions::default()
    };
    let started = std::time::Instant::now();
    let fit = fit_robot(model, &train, &options).expect("fit");
    let (file, shape) = match model_correction {
        ModelCorrection::None => (fit.file, String::new()),
        ModelCorrection::Kernel => {
            let r = refine(&fit.file, &train, &ShapeCorrectionOptions::default()).expect("shape");
            let memory = CorrectedRobot::new(&fit.file, Some(&r.correction)).expect("corrected");
            let e: Vec<f64> = test
                .counts
                .iter()
                .zip(&test.tips_m)
                .map(|(c, m)| (memory.tip(c).expect("tip") - cable_core::nalgebra::Vector3::from(*m)).norm())
                .collect();
            let ells: Vec<String> = r
                .correction
                .sections
                .iter()
                .map(|s| format!("{:.3?}", s.length_scales))
                .collect();
            // the distillation's cost section by section: section j from the file, the
            // others corrected in memory
            let per_section: Vec<String> = (0..r.file.sections.len())
                .map(|j| {
                    let mut hybrid = fit.file.clone();
                    hybrid.sections[j].model = r.file.sections[j].model.clone();
                    let mut c = r.correction.clone();
                    c.sections[j].weights.iter_mut().for_each(|w| *w = [0.0; 3]);
                    let robot = CorrectedRobot::new(&hybrid, Some(&c)).expect("hybrid");
                    let e: Vec<f64> = test
                        .counts
                        .iter()
                        .zip(&test.tips_m)
                        .map(|(q, m)| {
                            (robot.tip(q).expect("tip") - cable_core::nalgebra::Vector3::from(*m)).norm()
                        })
                        .collect();
                    format!("{:.2}", rms(&e) * 1e3)
                })
                .collect();
            let sds: Vec<String> = r
                .correction
                .sections
                .iter()
                .map(|s| format!("{:.2}", s.weight_sd_m * 1e3))
                .collect();
            let text = format!(
                ", distilled into {}; in memory {:.2} mm (one section from the file: {} mm), noise sd {:.2} mm, length scales {}, weight sds {} mm",
                r.families.join(", "),
                rms(&e) * 1e3,
                per_section.join(", "),
                r.correction.noise_sd * 1e3,
                ells.join(" "),
                sds.join(", ")
            );
            (r.file, text)
        }
    };
    let seconds = started.elapsed().as_secs_f64();
    let before = rms(&tip_errors(model, &test).expect("start"));
    let after = rms(&tip_errors(&file, &test).expect("refined"));
    let training = rms(&tip_errors(&file, &train).expect("training"));
    println!(
        "{name}, {n} samples: held-out tip RMS start {:.2} mm, refined {:.2} mm (training {:.2} mm, {} iterations, {seconds:.0} s){shape}",
        before * 1e3,
        after * 1e3,
        training * 1e3,
        fit.iterations,
    );
    after
}

fn main() {
    let model = thesis::robot().expect("thesis robot");
    let deg = std::f64::consts::PI / 180.0;
    let args: Vec<String> = std::env::args().skip(1).collect();
    let seed = args
        .iter()
        .position(|a| a == "--seed")
        .and_then(|i| args.get(i + 1))
        .map(|s| s.parse().expect("--seed takes an integer"))
        .unwrap_or(2026);
    let mut rng = SplitMix(seed);
    let mut worst: f64 = 0.0;
    let quick = args.iter().any(|a| a == "--skip-1");
    let kernel_only = args.iter().any(|a| a == "--kernel-only");
    let only_samples: Option<usize> = args
        .iter()
        .position(|a| a == "--samples")
        .and_then(|i| args.get(i + 1))
        .map(|s| s.parse().expect("--samples takes an integer"));
    for k in 0..if quick { 0 } else { 5 } {
        let fitted = !kernel_only;
        let mut c = Corrections::zero(2);
        for j in 0..2 {
            let u = |rng: &mut SplitMix| 2.0 * rng.uniform() - 1.0;
            c.values[6 * j] = 5e-3 * u(&mut rng);
            c.values[6 * j + 1] = 0.05 * u(&mut rng);
            c.values[6 * j + 2] = 5.0 * deg * u(&mut rng);
            for g in 0..3 {
                c.values[6 * j + 3 + g] = 0.1 * u(&mut rng);
            }
        }
        c.values[12] = 5.0 * deg * (2.0 * rng.uniform() - 1.0);
        let plant = c.apply(&model);
        worst = worst.max(run(
            &format!("(1) perturbed plant {k}"),
            &model,
            &plant,
            200,
            None,
            ModelCorrection::None,
            &mut rng,
            fitted,
        ));
    }
    println!("(1) worst of five plants: {:.2} mm (goal <= 2 mm)", worst * 1e3);
    let selected = thesis::selected_robot().expect("selected robot");
    let priors: Vec<f64> = args
        .iter()
        .enumerate()
        .filter(|(i, _)| *i == 0 || (args[i - 1] != "--seed" && args[i - 1] != "--samples"))
        .filter_map(|(_, a)| a.parse().ok())
        .collect();
    for n in [200, 1000] {
        run(
            "(2) plant thesis_robot_selected, geometry",
            &model,
            &selected,
            n,
            None,
            ModelCorrection::None,
            &mut rng,
            !kernel_only,
        );
        for &w in &priors {
            run(
                &format!(
                    "(2) plant thesis_robot_selected, geometry and poly27 coefficients (prior weight {w})"
                ),
                &model,
                &selected,
                n,
                Some(w),
                ModelCorrection::None,
                &mut rng,
                !kernel_only,
            );
        }
        run(
            "(2) plant thesis_robot_selected, geometry and kernel shape correction",
            &model,
            &selected,
            n,
            None,
            ModelCorrection::Kernel,
            &mut rng,
            only_samples.is_none_or(|m| m == n),
        );
    }
    println!("(2) goals: <= 12 mm from 200 samples, <= 6 mm from 1,000");
}
