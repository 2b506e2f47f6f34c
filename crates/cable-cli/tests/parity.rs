//! Parity of the calibration families (issue 6): for calibration files of every family,
//! fitted by `cable-cli fit`, the tips (and tip covariances) that `cable-cli fk` prints
//! equal those of `cable-core` on the file as `cable-io` loads it (`Robot::tip` and
//! `Robot::tip_with_covariance`), to 1e-12 m (1e-15 m^2). The Python half is
//! crates/cable-py/tests/test_parity.py.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use cable_core::{Robot, UncertaintyStatus, THESIS_SECTION_OFFSET_RAD};
use cable_io::CalibrationFile;
use serde_json::Value;

const TIP_TOL_M: f64 = 1e-12;
const COV_TOL_M2: f64 = 1e-15;

mod common;
use common::{data, ok as run, scratch};

fn fit(dir: &Path, family: &str, section: &str) -> PathBuf {
    let out = dir.join(format!("{section}_{family}.json"));
    let (csv, length, extra): (_, _, &[&str]) = match section {
        "distal" => ("appendix_a_distal.csv", "0.34", &[]),
        _ => ("appendix_b_middle.csv", "0.45", &["--thesis-rows"]),
    };
    let csv = data(csv);
    let mut args = vec![
        "fit",
        csv.to_str().unwrap(),
        "--length",
        length,
        "--tendon-radius",
        "0.00213",
        "--model",
        family,
        "--name",
        section,
        "--out",
        out.to_str().unwrap(),
    ];
    if family != "poly27" {
        args.extend(["--no-loo", "--repeats", "1"]);
    }
    args.extend(extra);
    run(&args);
    out
}

/// Counts to evaluate, `sections` x 3 columns: the thesis' training counts, a grid over
/// their range with rows pulling all three tendons (never seen in Appendix B: unbounded
/// there), and with `beyond`, counts beyond the range (extrapolation: clamped by every
/// family but thesis27 and poly27, which give no shape there).
fn counts(sections: usize, beyond: bool) -> Vec<Vec<f64>> {
    let a = cable_io::thesis::appendix_a();
    let b = cable_io::thesis::appendix_b();
    let mut rows = Vec::new();
    let n = a.len().min(b.len());
    for i in 0..n {
        let mut r = Vec::new();
        for j in 0..sections {
            let src = if (i + j).is_multiple_of(2) {
                &a.sigma
            } else {
                &b.sigma
            };
            r.extend_from_slice(&src[(i + 3 * j) % src.len()]);
        }
        rows.push(r);
    }
    for k in 0..40u32 {
        let f = k as f64;
        let mut r = Vec::new();
        for j in 0..sections {
            let g = f + 7.0 * j as f64;
            r.extend([
                (g * 13.0) % 45.0,
                (g * 29.0) % 45.0,
                if k.is_multiple_of(3) {
                    0.0
                } else {
                    (g * 7.0) % 45.0
                },
            ]);
        }
        rows.push(r);
    }
    rows.push(vec![0.0; 3 * sections]);
    rows.push((0..3 * sections).map(|c| 30.0 + c as f64).collect());
    if beyond {
        for far in [
            [150.0, 0.0, 0.0],
            [0.0, 160.0, 0.0],
            [0.0, 0.0, 170.0],
            [120.0, 130.0, 0.0],
        ] {
            rows.push((0..sections).flat_map(|_| far).collect());
        }
    }
    rows
}

fn write_counts(path: &Path, rows: &[Vec<f64>]) {
    let w = rows[0].len();
    let mut s = (1..=w).map(|c| format!("sigma{c}")).collect::<Vec<_>>().join(",");
    s.push('\n');
    for r in rows {
        let line: Vec<String> = r.iter().map(|v| format!("{v}")).collect();
        let _ = writeln!(s, "{}", line.join(","));
    }
    std::fs::write(path, s).unwrap();
}

fn num(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Runs `cable-cli fk --cov --format json` on `calib` and compares every row with
/// cable-core on the file as cable-io loads it. Returns the uncertainty statuses seen.
fn check(calib: &Path, rows: &[Vec<f64>], dir: &Path) -> Vec<UncertaintyStatus> {
    let csv = dir.join("counts.csv");
    write_counts(&csv, rows);
    let printed: Value = serde_json::from_str(&run(&[
        "fk",
        "--calib",
        calib.to_str().unwrap(),
        csv.to_str().unwrap(),
        "--format",
        "json",
        "--cov",
    ]))
    .unwrap();
    let printed = printed.as_array().unwrap();
    assert_eq!(printed.len(), rows.len());
    let file = CalibrationFile::load(calib).unwrap();
    let robot: Robot<f64> = file.to_robot("parity").unwrap();
    let mut seen = Vec::new();
    for (i, (r, p)) in rows.iter().zip(printed).enumerate() {
        let tip = robot.tip(r).unwrap();
        let pred = robot.tip_with_covariance(r).unwrap();
        let cli: Vec<f64> = p["tip_m"].as_array().unwrap().iter().map(num).collect();
        for a in 0..3 {
            assert!(
                (cli[a] - tip[a]).abs() <= TIP_TOL_M && (pred.tip[a] - tip[a]).abs() <= TIP_TOL_M,
                "{}: row {i}, axis {a}: fk {} / Robot::tip {} / tip_with_covariance {}",
                calib.display(),
                cli[a],
                tip[a],
                pred.tip[a]
            );
        }
        let status = match p["uncertainty"].as_str().unwrap() {
            "bounded" => UncertaintyStatus::Bounded,
            "unbounded" => UncertaintyStatus::Unbounded,
            "unavailable" => UncertaintyStatus::Unavailable,
            other => panic!("status {other}"),
        };
        assert_eq!(status, pred.status, "{}: row {i}", calib.display());
        match status {
            UncertaintyStatus::Bounded => {
                let c = p["tip_cov_m2"].as_array().unwrap();
                for a in 0..3 {
                    for b in 0..3 {
                        let v = num(&c[a][b]);
                        assert!(
                            (v - pred.covariance[(a, b)]).abs() <= COV_TOL_M2,
                            "{}: row {i}, cov[{a}][{b}]: fk {v} / core {}",
                            calib.display(),
                            pred.covariance[(a, b)]
                        );
                    }
                }
                assert!(pred.covariance.iter().all(|v| v.is_finite()));
            }
            UncertaintyStatus::Unbounded => {
                assert!(p["tip_cov_m2"].is_null());
                assert!(pred.covariance.iter().all(|v| *v == f64::INFINITY));
            }
            UncertaintyStatus::Unavailable => {
                assert!(p["tip_cov_m2"].is_null());
                assert!(pred.covariance.iter().all(|v| v.is_nan()));
            }
        }
        if !seen.contains(&status) {
            seen.push(status);
        }
    }
    seen
}

#[test]
fn every_family_agrees_between_fk_and_cable_core() {
    let dir = scratch("families");
    for family in [
        "thesis27",
        "poly3",
        "ridge27",
        "ridge3",
        "polar3",
        "kernel",
        "kernel_sqrt",
        "poly27",
    ] {
        let calib = fit(&dir, family, "distal");
        let text = std::fs::read_to_string(&calib).unwrap();
        let expected_family = match family {
            "poly27" => "poly27",
            "kernel" | "kernel_sqrt" => "kernel",
            _ => "polynomial",
        };
        assert!(
            text.contains(&format!("\"family\": \"{expected_family}\"")),
            "{family}: {text:.300}"
        );
        let beyond = !matches!(family, "thesis27" | "poly27");
        let seen = check(&calib, &counts(1, beyond), &dir);
        let expected = if family == "poly27" {
            UncertaintyStatus::Unavailable
        } else {
            UncertaintyStatus::Bounded
        };
        assert!(seen.contains(&expected), "{family}: {seen:?}");
    }
}

#[test]
fn unbounded_rows_agree_and_say_so() {
    // Appendix B never pulls all three tendons: the thesis basis' s1 s2 s3 monomials are
    // undetermined, so such rows have unbounded uncertainty, the others bounded.
    let dir = scratch("unbounded");
    let calib = fit(&dir, "thesis27", "middle");
    let mut rows = counts(1, false);
    rows.push(vec![30.0, 20.0, 10.0]);
    let seen = check(&calib, &rows, &dir);
    assert!(seen.contains(&UncertaintyStatus::Bounded), "{seen:?}");
    assert!(seen.contains(&UncertaintyStatus::Unbounded), "{seen:?}");
}

#[test]
fn a_chain_of_families_agrees() {
    // middle (polar3) then distal (kernel_sqrt), chained by eq. 5.46 with the thesis
    // offset: covariances carried through the chain.
    let dir = scratch("chain");
    let m: Value =
        serde_json::from_str(&std::fs::read_to_string(fit(&dir, "polar3", "middle")).unwrap()).unwrap();
    let d: Value =
        serde_json::from_str(&std::fs::read_to_string(fit(&dir, "kernel_sqrt", "distal")).unwrap()).unwrap();
    let mut two = m.clone();
    two["sections"] = Value::Array(vec![m["sections"][0].clone(), d["sections"][0].clone()]);
    two["section_offset_rad"] = serde_json::json!(THESIS_SECTION_OFFSET_RAD);
    let calib = dir.join("chain.json");
    std::fs::write(&calib, serde_json::to_string_pretty(&two).unwrap()).unwrap();
    let rows: Vec<Vec<f64>> = counts(2, true)
        .into_iter()
        // two tendons at most in the middle section: bounded there
        .map(|mut r| {
            if r[..3].iter().all(|v| *v != 0.0) {
                r[2] = 0.0;
            }
            r
        })
        .collect();
    let seen = check(&calib, &rows, &dir);
    assert_eq!(seen, vec![UncertaintyStatus::Bounded]);
}
