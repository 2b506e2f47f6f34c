//! `cable-cli fit-robot` end to end: samples of a plant that differs from the shipped
//! model by its geometry, the refined file written and read back by `fk`.

mod common;

use std::path::Path;

use cable_calib::robot_fit::Corrections;
use cable_calib::selection::cv::SplitMix;
use cable_io::tip_samples::TipSamples;
use cable_io::CalibrationFile;
use common::*;

/// Counts near the training rows of each section (inside the models' coverage).
fn configurations(file: &CalibrationFile, n: usize, rng: &mut SplitMix) -> Vec<Vec<f64>> {
    (0..n)
        .map(|_| {
            let mut row = Vec::new();
            for s in &file.sections {
                let rows = s.training_counts().unwrap();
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

fn write_samples(dir: &Path, plant: &CalibrationFile, counts: Vec<Vec<f64>>, rng: &mut SplitMix) -> String {
    let robot = plant.to_robot("plant").unwrap();
    let tips_m = counts
        .iter()
        .map(|c| {
            let t = robot.tip(c).unwrap();
            [t.x, t.y, t.z].map(|v| v + 0.5e-3 * rng.normal())
        })
        .collect();
    let s = TipSamples {
        source: "plant".into(),
        lines: vec![0; counts.len()],
        counts,
        tips_m,
        covariances_m2: None,
    };
    let path = dir.join("samples.csv");
    std::fs::write(&path, s.to_csv()).unwrap();
    path.display().to_string()
}

#[test]
fn fit_robot_refines_a_perturbed_plant_and_fk_reads_the_result() {
    let dir = scratch("fit_robot");
    let calib = data("calibration/thesis_robot.json");
    let model = CalibrationFile::load(&calib).unwrap();
    let deg = std::f64::consts::PI / 180.0;
    let mut truth = Corrections::zero(2);
    truth.values[..13].copy_from_slice(&[
        -0.003,
        0.03,
        -2.0 * deg,
        0.05,
        0.07,
        -0.08, //
        0.004,
        -0.05,
        3.0 * deg,
        0.09,
        -0.04,
        0.06, //
        -4.0 * deg,
    ]);
    let plant = truth.apply(&model);
    let mut rng = SplitMix(7);
    let samples = write_samples(&dir, &plant, configurations(&model, 150, &mut rng), &mut rng);
    let out = dir.join("refined.json").display().to_string();
    let calib_s = calib.display().to_string();
    let args = [
        "fit-robot",
        "--calib",
        &calib_s,
        &samples,
        "--out",
        &out,
        "--format",
        "json",
    ];
    let report: serde_json::Value = serde_json::from_str(&ok(&args)).unwrap();
    let h = &report["held_out"];
    let start = h["start_tip_rms_m"].as_f64().unwrap();
    let refined = h["refined_tip_rms_m"].as_f64().unwrap();
    assert!(start > 0.01 && refined < 2e-3, "{h}");
    assert_eq!(report["estimates"].as_array().unwrap().len(), 12, "{report}");
    assert_eq!(report["samples"], 150);

    // fk with the refined file on new configurations: the plant's tips to 2 mm RMS
    let counts = configurations(&model, 40, &mut rng);
    let mut csv = String::from("sigma1,sigma2,sigma3,sigma4,sigma5,sigma6\n");
    for c in &counts {
        csv.push_str(&c.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(","));
        csv.push('\n');
    }
    let counts_path = write(&dir, "counts.csv", &csv).display().to_string();
    let fk: serde_json::Value =
        serde_json::from_str(&ok(&["fk", "--calib", &out, &counts_path, "--format", "json"])).unwrap();
    let rows = fk
        .as_array()
        .or_else(|| fk["rows"].as_array())
        .expect("fk JSON rows");
    let robot = plant.to_robot("plant").unwrap();
    let mut sum = 0.0;
    for (row, c) in rows.iter().zip(&counts) {
        let t = robot.tip(c).unwrap();
        let p = &row["tip_m"];
        let d = [
            t.x - p[0].as_f64().unwrap(),
            t.y - p[1].as_f64().unwrap(),
            t.z - p[2].as_f64().unwrap(),
        ];
        sum += d.iter().map(|v| v * v).sum::<f64>();
    }
    assert_eq!(rows.len(), counts.len());
    let rms = (sum / counts.len() as f64).sqrt();
    assert!(
        rms < 2e-3,
        "fk of the refined file misses the plant by {rms} m RMS"
    );

    // the text report names the fixed correction and the held-out comparison
    let text = ok(&["fit-robot", "--calib", &calib_s, &samples, "--out", &out]);
    assert!(
        text.contains("held-out tip error (5-fold)") && text.contains("fixed: the tip section"),
        "{text}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn fit_robot_refuses_bad_samples_naming_the_line() {
    let dir = scratch("fit_robot_bad");
    let calib = data("calibration/thesis_robot.json").display().to_string();
    let out = dir.join("refined.json").display().to_string();
    let bad = write(
        &dir,
        "bad.csv",
        "sigma1,sigma2,sigma3,sigma4,sigma5,sigma6,x_m,y_m,z_m\n1,0,0,0,0,0,0,0,0.7\n1,0,x,0,0,0,0,0,0.7\n",
    )
    .display()
    .to_string();
    let args = ["fit-robot", "--calib", &calib, &bad, "--out", &out];
    let e = bad_output(&run(&args), &args);
    assert!(e.contains("bad.csv:3") && e.contains("sigma3"), "{e}");
    let three = write(
        &dir,
        "three.csv",
        "sigma1,sigma2,sigma3,x_m,y_m,z_m\n1,0,0,0,0,0.4\n",
    )
    .display()
    .to_string();
    let args = ["fit-robot", "--calib", &calib, &three, "--out", &out];
    let e = bad_output(&run(&args), &args);
    assert!(e.contains("2 sections"), "{e}");
    for (flag, value) in [
        ("--folds", "1"),
        ("--model-prior", "-1"),
        ("--model-prior", "nan"),
        ("--model-correction", "gp"),
    ] {
        let args = ["fit-robot", "--calib", &calib, &three, "--out", &out, flag, value];
        let o = run(&args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).contains(flag), "{}", stderr(&o));
    }
    assert!(!Path::new(&out).exists());
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--model-correction kernel`: a plant whose count models differ in shape from the
/// model's (`thesis_robot_selected.json` against `thesis_robot.json`), 200 tracked tips:
/// the written file, read by `fk`, misses new configurations of the plant by well under
/// the starting model's error, and the report says what the sections became.
#[test]
fn fit_robot_model_correction_kernel_writes_a_file_fk_reads() {
    let dir = scratch("fit_robot_kernel");
    let calib = data("calibration/thesis_robot.json");
    let model = CalibrationFile::load(&calib).unwrap();
    let plant = CalibrationFile::load(&data("calibration/thesis_robot_selected.json")).unwrap();
    let mut rng = SplitMix(11);
    let samples = write_samples(&dir, &plant, configurations(&model, 200, &mut rng), &mut rng);
    let out = dir.join("refined.json").display().to_string();
    let calib_s = calib.display().to_string();
    let args = [
        "fit-robot",
        "--calib",
        &calib_s,
        &samples,
        "--out",
        &out,
        "--folds",
        "0",
        "--model-correction",
        "kernel",
        "--format",
        "json",
    ];
    let report: serde_json::Value = serde_json::from_str(&ok(&args)).unwrap();
    let c = &report["model_correction"];
    assert_eq!(c["families"].as_array().unwrap().len(), 2, "{report}");
    assert_eq!(c["covariance_from_held_out"], false, "{report}");
    assert!(c["covariance_scale"].as_f64().unwrap() > 0.0, "{report}");

    let counts = configurations(&model, 100, &mut rng);
    let mut csv = String::from("sigma1,sigma2,sigma3,sigma4,sigma5,sigma6\n");
    for c in &counts {
        csv.push_str(&c.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(","));
        csv.push('\n');
    }
    let counts_path = write(&dir, "counts.csv", &csv).display().to_string();
    let fk: serde_json::Value =
        serde_json::from_str(&ok(&["fk", "--calib", &out, &counts_path, "--format", "json"])).unwrap();
    let rows = fk
        .as_array()
        .or_else(|| fk["rows"].as_array())
        .expect("fk JSON rows");
    assert_eq!(rows.len(), counts.len());
    let (truth, start) = (plant.to_robot("plant").unwrap(), model.to_robot("model").unwrap());
    let (mut refined, mut before) = (0.0, 0.0);
    for (row, c) in rows.iter().zip(&counts) {
        let t = truth.tip(c).unwrap();
        let p = &row["tip_m"];
        let p = cable_core::nalgebra::Vector3::new(
            p[0].as_f64().unwrap(),
            p[1].as_f64().unwrap(),
            p[2].as_f64().unwrap(),
        );
        refined += (t - p).norm_squared();
        before += (t - start.tip(c).unwrap()).norm_squared();
    }
    let (refined, before) = (
        (refined / counts.len() as f64).sqrt(),
        (before / counts.len() as f64).sqrt(),
    );
    // measured: start 24.2 mm, refined 10.0 mm
    assert!(
        before > 0.018 && refined < 0.7 * before,
        "start {before}, refined {refined}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
