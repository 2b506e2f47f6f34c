use super::*;
use crate::selection::cv::SplitMix;
use cable_io::thesis;

/// Counts near the rows each section was calibrated on (a training row, each non-zero
/// channel moved by up to 3 counts): configurations inside the models' coverage.
fn configurations(file: &CalibrationFile, n: usize, rng: &mut SplitMix) -> Vec<Vec<f64>> {
    (0..n)
        .map(|_| {
            let mut row = Vec::new();
            for s in &file.sections {
                let rows = s
                    .training_counts()
                    .expect("the shipped files keep their training counts");
                let r = rows[(rng.next_u64() % rows.len() as u64) as usize];
                for v in r {
                    row.push(if v == 0.0 {
                        0.0
                    } else {
                        (v + (rng.uniform() * 6.0 - 3.0).round()).max(1.0)
                    });
                }
            }
            row
        })
        .collect()
}

fn samples_of(
    plant: &CalibrationFile,
    counts: Vec<Vec<f64>>,
    noise_m: f64,
    rng: &mut SplitMix,
) -> TipSamples {
    let robot = plant.to_robot("plant").unwrap();
    let tips_m = counts
        .iter()
        .map(|c| {
            let t = robot.tip(c).unwrap();
            [
                t.x + noise_m * rng.normal(),
                t.y + noise_m * rng.normal(),
                t.z + noise_m * rng.normal(),
            ]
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

/// Issue 16, goal (1): a plant that differs from the model by the geometric parameters
/// (gains +-10%, rotations and offset +-5 deg, lengths +-5 mm, radius +-5%), 200 samples
/// with 0.5 mm tracker noise per axis: the refined robot misses other configurations by
/// <= 2 mm RMS, and every fitted parameter is within 3 of its reported standard
/// deviations of the truth.
#[test]
fn recovers_a_perturbed_plant_from_200_tracked_tips() {
    let model = thesis::robot().unwrap();
    let deg = std::f64::consts::PI / 180.0;
    let mut truth = Corrections::zero(2);
    // middle: dL, k_r - 1, rotation, gains - 1; distal likewise; offset
    truth.values[..13].copy_from_slice(&[
        0.004,
        -0.04,
        4.0 * deg,
        0.08,
        -0.09,
        0.06, //
        -0.005,
        0.05,
        -3.0 * deg,
        -0.07,
        0.1,
        -0.06, //
        5.0 * deg,
    ]);
    let plant = truth.apply(&model);
    let mut rng = SplitMix(16);
    let train = samples_of(&plant, configurations(&model, 200, &mut rng), 0.5e-3, &mut rng);
    let test = samples_of(&plant, configurations(&model, 200, &mut rng), 0.0, &mut rng);
    let options = RobotFitOptions {
        folds: 0,
        ..RobotFitOptions::default()
    };
    let fit = fit_robot(&model, &train, &options).unwrap();
    let before = rms(&tip_errors(&model, &test).unwrap());
    let after = rms(&tip_errors(&fit.file, &test).unwrap());
    assert!(before > 0.01, "the plant differs from the model: {before}");
    assert!(after <= 2e-3, "held-out RMS {after} m (model {before} m)");
    // the tip section's rotation is in the offset
    let layout = Corrections::layout(2);
    for e in &fit.estimates {
        let i = layout.iter().position(|p| *p == e.parameter).unwrap();
        let mut want = Corrections::reported(e.parameter.kind, truth.values[i]);
        if e.parameter.kind == ParameterKind::OffsetRad {
            want += truth.values[8];
        }
        let z = (e.value - want) / e.sd;
        assert!(
            e.sd.is_finite() && z.abs() <= 3.0,
            "{:?}: {} +- {} vs {want}",
            e.parameter,
            e.value,
            e.sd
        );
    }
    assert_eq!(fit.estimates.len(), 12);
    assert_eq!(fit.fixed.len(), 1);
}

/// The held-out comparison is computed on folds the fit never saw; on a plant equal to
/// the model the refined robot is no worse than the tracker noise allows, and the start
/// errors are the noise itself.
#[test]
fn kfold_reports_start_and_refined_side_by_side() {
    let model = thesis::robot().unwrap();
    let mut rng = SplitMix(3);
    let samples = samples_of(&model, configurations(&model, 60, &mut rng), 0.5e-3, &mut rng);
    let fit = fit_robot(&model, &samples, &RobotFitOptions::default()).unwrap();
    let h = fit.held_out.unwrap();
    assert_eq!(h.folds, 5);
    // noise of 0.5 mm per axis: Euclidean RMS sqrt(3) * 0.5 mm
    assert!((h.start_rms_m - 0.866e-3).abs() < 0.2e-3, "{h:?}");
    assert!(
        h.refined_rms_m < 1.5e-3 && h.refined_rms_m > fit.training_rms_m,
        "{h:?}"
    );
}

#[test]
fn refuses_samples_that_do_not_fit_the_robot() {
    let model = thesis::robot().unwrap();
    let mut rng = SplitMix(5);
    let mut samples = samples_of(&model, configurations(&model, 10, &mut rng), 0.0, &mut rng);
    let e = fit_robot(&model, &samples.select(&[0, 1]), &RobotFitOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("too few"), "{e}");
    for row in &mut samples.counts {
        row.truncate(3);
    }
    let e = fit_robot(&model, &samples, &RobotFitOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("2 sections"), "{e}");
}

/// With `model_prior`, the `poly27` coefficients are refined too: a plant whose distal
/// count model differs from the model's (a few mm of tendon length at the corner of the
/// count range, on the linear and quadratic terms of each channel) is matched better on
/// other configurations than by the geometry alone, and much better than by the start.
#[test]
fn model_prior_refines_the_count_models() {
    let model = thesis::robot().unwrap();
    let mut truth = Corrections::zero(2);
    let first = 2 * params::PER_SECTION + 1 + params::MODEL_TERMS; // the distal section
    for (term, output, delta) in [
        (9, 1, 4e-3),
        (1, 2, -3e-3),
        (3, 3, 3e-3),
        (18, 0, -2e-3),
        (2, 1, 3e-3),
    ] {
        truth.values[first + 4 * term + output] = delta;
    }
    let plant = truth.apply(&model);
    let mut rng = SplitMix(27);
    let train = samples_of(&plant, configurations(&model, 300, &mut rng), 0.5e-3, &mut rng);
    let test = samples_of(&plant, configurations(&model, 200, &mut rng), 0.0, &mut rng);
    let geometry = RobotFitOptions {
        folds: 0,
        ..RobotFitOptions::default()
    };
    let both = RobotFitOptions {
        model_prior: Some(1.0),
        ..geometry.clone()
    };
    let start = rms(&tip_errors(&model, &test).unwrap());
    let g = rms(&tip_errors(&fit_robot(&model, &train, &geometry).unwrap().file, &test).unwrap());
    let fit = fit_robot(&model, &train, &both).unwrap();
    let m = rms(&tip_errors(&fit.file, &test).unwrap());
    assert!(
        m < 0.7 * g && m < 0.3 * start,
        "start {start}, geometry {g}, with the models {m}"
    );
    // the geometric estimates are still reported, the coefficients are not listed
    assert_eq!(fit.estimates.len(), 12);
    let bad = RobotFitOptions {
        model_prior: Some(-1.0),
        ..geometry
    };
    assert!(fit_robot(&model, &train, &bad)
        .unwrap_err()
        .to_string()
        .contains("prior weight"));
}

/// A smooth change of a section's shape: `bumps` Gaussian bumps (width 0.35 of the
/// scaled counts) on its observed length changes, of a quarter of the given weights (m).
fn smooth_change(
    file: &CalibrationFile,
    j: usize,
    bumps: &[([f64; 3], [f64; 3])],
) -> shape_correction::SectionCorrection {
    let rows = file.sections[j].training_counts().unwrap();
    let mut scale = [1.0f64; 3];
    for r in rows {
        for d in 0..3 {
            scale[d] = scale[d].max(r[d].abs());
        }
    }
    shape_correction::SectionCorrection {
        scale,
        sqrt_warp: false,
        centres: bumps.iter().map(|b| b.0).collect(),
        length_scales: [0.35; 3],
        weight_sd_m: 1e-3,
        weights: bumps.iter().map(|b| b.1.map(|w| 0.25 * w)).collect(),
    }
}

/// The plant of the shape-correction tests: the thesis robot with both sections' shapes
/// changed smoothly (up to about 0.4 mm of tendon length), sampled in memory.
fn shape_plant(model: &CalibrationFile) -> shape_correction::ShapeCorrection {
    shape_correction::ShapeCorrection {
        sections: vec![
            smooth_change(
                model,
                0,
                &[
                    ([0.6, 0.1, 0.2], [1.2e-3, -0.8e-3, 0.3e-3]),
                    ([0.1, 0.7, 0.3], [-0.6e-3, 1.0e-3, -0.5e-3]),
                ],
            ),
            smooth_change(
                model,
                1,
                &[
                    ([0.5, 0.5, 0.0], [-1.0e-3, 0.6e-3, 0.9e-3]),
                    ([0.2, 0.1, 0.7], [0.7e-3, -0.9e-3, 1.1e-3]),
                ],
            ),
        ],
        noise_sd: 0.0,
        objective: 0.0,
    }
}

fn shape_samples(
    model: &CalibrationFile,
    plant: &shape_correction::ShapeCorrection,
    n: usize,
    noise_m: f64,
    rng: &mut SplitMix,
) -> TipSamples {
    let robot = shape_correction::CorrectedRobot::new(model, Some(plant)).unwrap();
    let counts = configurations(model, n, rng);
    let tips_m = counts
        .iter()
        .map(|c| {
            let t = robot.tip(c).unwrap();
            [t.x, t.y, t.z].map(|v| v + noise_m * rng.normal())
        })
        .collect();
    TipSamples {
        source: "simulated".into(),
        lines: (2..n + 2).collect(),
        counts,
        tips_m,
        covariances_m2: None,
    }
}

/// Issue 16, `--model-correction kernel`: a plant whose sections differ from the model by
/// a smooth shape change (which no geometric correction expresses), 150 samples with
/// 0.5 mm tracker noise: the corrected robot, written as an ordinary file, misses other
/// configurations by far less than the start and than the geometry alone. The file is
/// what cable-core evaluates: it survives JSON unchanged.
#[test]
fn kernel_model_correction_learns_a_smooth_shape_change() {
    let model = thesis::robot().unwrap();
    let plant = shape_plant(&model);
    let mut rng = SplitMix(61);
    let train = shape_samples(&model, &plant, 150, 0.5e-3, &mut rng);
    let test = shape_samples(&model, &plant, 200, 0.0, &mut rng);
    let geometry = RobotFitOptions {
        folds: 0,
        ..RobotFitOptions::default()
    };
    let kernel = RobotFitOptions {
        model_correction: ModelCorrection::Kernel,
        ..geometry.clone()
    };
    let start = rms(&tip_errors(&model, &test).unwrap());
    let geometric = fit_robot(&model, &train, &geometry).unwrap();
    let g = rms(&tip_errors(&geometric.file, &test).unwrap());
    let fit = fit_robot(&model, &train, &kernel).unwrap();
    let k = rms(&tip_errors(&fit.file, &test).unwrap());
    // measured: start 25.4 mm, geometry 19.1 mm, corrected 4.4 mm (3.5 mm when the
    // family was chosen by the training tips: `kernel` for the distal section, where the
    // held-out half picks `kernel_sqrt`)
    assert!(start > 0.02 && g > 0.015, "start {start}, geometry {g}");
    assert!(k < 5e-3, "start {start}, geometry {g}, corrected {k}");
    let shape = fit.shape.as_ref().unwrap();
    assert_eq!(shape.families.len(), 2);
    assert!(!shape.covariance_from_held_out);
    // the written file evaluates to the same tips and covariances after a JSON round trip
    let text = fit.file.to_json();
    let back = CalibrationFile::parse(&text, "refined").unwrap();
    let (a, b) = (fit.file.to_robot("a").unwrap(), back.to_robot("b").unwrap());
    for c in &test.counts {
        let (pa, pb) = (
            a.tip_with_covariance(c).unwrap(),
            b.tip_with_covariance(c).unwrap(),
        );
        assert!((pa.tip - pb.tip).norm() < 1e-12);
        assert!((pa.covariance - pb.covariance).norm() <= 1e-9 * pa.covariance.norm());
    }
}

/// The distilled file is the in-memory correction it came from, in the format's
/// families: on other configurations both are far better than the start, the in-memory
/// correction more so (the distillation into 48 kernel centres or a cubic costs a few
/// mm here).
#[test]
fn distilled_file_matches_the_in_memory_correction() {
    let model = thesis::robot().unwrap();
    let plant = shape_plant(&model);
    let mut rng = SplitMix(62);
    let train = shape_samples(&model, &plant, 150, 0.5e-3, &mut rng);
    let test = shape_samples(&model, &plant, 200, 0.0, &mut rng);
    let start = rms(&tip_errors(&model, &test).unwrap());
    let refined = shape_correction::refine(&model, &train, &Default::default()).unwrap();
    let memory = shape_correction::CorrectedRobot::new(&model, Some(&refined.correction)).unwrap();
    let file = refined.file.to_robot("distilled").unwrap();
    let mut to_plant = Vec::new();
    let mut between = Vec::new();
    for (q, t) in test.counts.iter().zip(&test.tips_m) {
        let m = memory.tip(q).unwrap();
        to_plant.push((m - cable_core::nalgebra::Vector3::from(*t)).norm());
        between.push((m - file.tip(q).unwrap()).norm());
    }
    let (m, d) = (rms(&to_plant), rms(&between));
    let f = rms(&tip_errors(&refined.file, &test).unwrap());
    // measured: start 22.2 mm, in memory 0.54 mm, file 3.5 mm, the two 3.5 mm apart
    assert!(start > 0.02, "start {start}");
    assert!(m < 1e-3 && f < 6e-3, "start {start}, in memory {m}, file {f}");
    assert!(d < 6e-3, "distilled vs in memory {d} (start {start})");
}

/// The covariance scale makes the residuals' mean squared Mahalanobis distance 3, with the
/// samples' own covariance added unscaled.
#[test]
fn covariance_scale_calibrates_the_mean_squared_mahalanobis_distance() {
    let mut rng = SplitMix(9);
    let residuals: Vec<shape_correction::Residual> = (0..50)
        .map(|i| {
            let p = [
                [4e-6, 1e-6, 0.0],
                [1e-6, 3e-6, 0.0],
                [0.0, 0.0, 2e-6 + 1e-7 * i as f64],
            ];
            shape_correction::Residual {
                error_m: [1e-3 * rng.normal(), 2e-3 * rng.normal(), 1e-3 * rng.normal()],
                predicted_m2: p,
                measured_m2: Some([[2.5e-7, 0.0, 0.0], [0.0, 2.5e-7, 0.0], [0.0, 0.0, 2.5e-7]]),
            }
        })
        .collect();
    let s = shape_correction::covariance_scale(&residuals);
    let mean: f64 = residuals
        .iter()
        .map(|r| {
            let c =
                nalgebra::Matrix3::from_fn(|a, b| s * r.predicted_m2[a][b] + r.measured_m2.unwrap()[a][b]);
            let e = nalgebra::Vector3::from(r.error_m);
            e.dot(&(c.try_inverse().unwrap() * e))
        })
        .sum::<f64>()
        / 50.0;
    assert!((mean - 3.0).abs() < 1e-6, "{s}: {mean}");
    assert!(s > 0.1 && s < 10.0, "{s}");
}
