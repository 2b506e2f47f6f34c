//! End-to-end tests of the `cable-cli` binary: each runs the built executable as a user
//! would and checks its stdout, stderr and exit status.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use serde_json::Value;

mod common;
use common::*;

/// The shipped calibrations, written to `dir` by the binary.
fn calibrations(dir: &Path) -> PathBuf {
    let d = dir.join("calibration");
    ok(&["calibrations", "--out-dir", p(&d)]);
    d
}

/// Parses `fk` CSV output into rows of numbers, checking the header.
fn parse_fk_csv(text: &str, pose: bool) -> Vec<Vec<f64>> {
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    if pose {
        assert_eq!(header, "x_m,y_m,z_m,r11,r12,r13,r21,r22,r23,r31,r32,r33");
    } else {
        assert_eq!(header, "x_m,y_m,z_m");
    }
    lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect::<Vec<f64>>())
        .collect()
}

// ---------------------------------------------------------------------------------------
// fit

#[test]
fn fit_distal_reproduces_rank_and_tip_errors() {
    let d = scratch("fit-distal");
    let out = d.join("distal.json");
    let a = data("appendix_a_distal.csv");
    let r = json(&ok(&[
        "fit",
        p(&a),
        "--length",
        "0.34",
        "--tendon-radius",
        "0.00213",
        "--out",
        p(&out),
        "--format",
        "json",
    ]));
    assert_eq!(r["model"], "poly27");
    assert_eq!(r["rows"], 196);
    assert_eq!(r["rank"], 27);
    assert_eq!(r["undetermined"], serde_json::json!([]));
    let cond = r["condition_number"].as_f64().unwrap();
    assert!(cond > 1.0 && cond.is_finite(), "{cond}");
    for key in ["rms", "cv_rms"] {
        for o in ["c", "l1", "l2", "l3"] {
            let v = r[key][o].as_f64().unwrap_or_else(|| panic!("{key}.{o}"));
            assert!(v > 0.0 && v < 0.05, "{key}.{o} = {v} (metres)");
        }
        assert!(r[key]["c"].as_f64() > r[key]["l1"].as_f64());
    }
    let tip = r["tip_rms"].as_f64().unwrap();
    let cv = r["tip_cv_rms"].as_f64().unwrap();
    assert!((tip - 0.0256).abs() < 0.0005, "tip_rms {tip}");
    assert!((cv - 0.0512).abs() < 0.0005, "tip_cv_rms {cv}");

    // The calibration file: one poly27 section with the geometry given.
    let f = json(&std::fs::read_to_string(&out).unwrap());
    assert_eq!(f["format"], "cable-calibration");
    assert_eq!(f["version"], 1);
    let s = &f["sections"][0];
    assert_eq!(s["length_m"], 0.34);
    assert_eq!(s["tendon_radius_m"], 0.00213);
    assert_eq!(s["springs"], true);
    assert_eq!(s["name"], "appendix_a_distal");
    assert_eq!(s["model"]["family"], "poly27");
    assert_eq!(s["model"]["coefficients_m"].as_array().unwrap().len(), 27);
    assert_eq!(s["model"]["fit"]["rank"], 27);
}

#[test]
fn fit_middle_reports_the_eight_undetermined_monomials() {
    let d = scratch("fit-middle");
    let out = d.join("middle.json");
    let b = data("appendix_b_middle.csv");
    let base = [
        "fit",
        p(&b),
        "--length",
        "0.45",
        "--tendon-radius",
        "0.00213",
        "--out",
        p(&out),
        "--format",
        "json",
        "--name",
        "middle",
    ];
    let all = json(&ok(&base));
    assert_eq!(all["rows"], 126);
    let mut args = base.to_vec();
    args.push("--thesis-rows");
    let thesis = json(&ok(&args));
    assert_eq!(thesis["rows"], 124);
    for r in [&all, &thesis] {
        let und: Vec<[u8; 3]> = serde_json::from_value(r["undetermined"].clone()).unwrap();
        assert_eq!(und.len(), 8, "{und:?}");
        // exactly the monomials containing s1 s2 s3: no row moves all three tendons
        for p1 in 1..=2 {
            for p2 in 1..=2 {
                for p3 in 1..=2 {
                    assert!(und.contains(&[p1, p2, p3]));
                }
            }
        }
        assert_eq!(r["rank"], 19);
    }
    let f = json(&std::fs::read_to_string(&out).unwrap());
    assert_eq!(f["sections"][0]["name"], "middle");
    let coef = &f["sections"][0]["model"]["coefficients_m"];
    assert_eq!(
        coef[13],
        serde_json::json!([0.0, 0.0, 0.0, 0.0]),
        "a(14) = s1 s2 s3 stored as 0"
    );

    // The text report names them and lists high-leverage rows.
    let text = ok(&[
        "fit",
        p(&b),
        "--length",
        "0.45",
        "--tendon-radius",
        "0.00213",
        "--out",
        p(&out),
        "--thesis-rows",
    ]);
    assert!(text.contains("rank 19 of 27"), "{text}");
    assert!(text.contains("undetermined monomials (8 of 27"), "{text}");
    assert!(
        text.contains("s1 s2 s3 [1,1,1]") && text.contains("s1^2 s2^2 s3^2 [2,2,2]"),
        "{text}"
    );
    assert!(text.contains("high-leverage rows"), "{text}");
    assert!(text.contains("leave-one-out RMS"), "{text}");
}

#[test]
fn fit_planar_gives_the_listing_slopes() {
    let d = scratch("fit-planar");
    let out = d.join("p.json");
    let f = data("planar_distal_left.csv");
    let r = json(&ok(&[
        "fit",
        p(&f),
        "--model",
        "planar",
        "--length",
        "0.34",
        "--tendon-radius",
        "0.00213",
        "--out",
        p(&out),
        "--format",
        "json",
    ]));
    assert_eq!(r["model"], "planar");
    assert_eq!(r["rows"], 7);
    let (m, n) = (r["m"].as_f64().unwrap(), r["n"].as_f64().unwrap());
    assert!((m / -3.415e-5 - 1.0).abs() < 1e-3, "{m}");
    assert!((n / -4.43e-4 - 1.0).abs() < 1e-3, "{n}");
    let file = json(&std::fs::read_to_string(&out).unwrap());
    assert_eq!(file["sections"][0]["model"]["family"], "planar");
    // planar data without --model planar is refused with a hint
    let e = bad(&[
        "fit",
        p(&f),
        "--length",
        "0.34",
        "--tendon-radius",
        "0.00213",
        "--out",
        p(&out),
    ]);
    assert!(e.contains("--model planar"), "{e}");
}

#[test]
fn fit_accepts_spreadsheet_csv() {
    // Appendix A rewritten as a spreadsheet would: BOM, CRLF, quoted fields, reordered
    // columns, an extra column. The fit must be the same.
    let d = scratch("fit-spreadsheet");
    let text = std::fs::read_to_string(data("appendix_a_distal.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let order = [6, 0, 3, 2, 1, 4, 5];
    let mut out = String::from("\u{feff}");
    let quoted: Vec<String> = order.iter().map(|&i| format!("\"{}\"", header[i])).collect();
    out.push_str(&quoted.join(","));
    out.push_str(",\"note, with comma\"\r\n");
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let row: Vec<String> = order.iter().map(|&i| format!("\"{}\"", f[i])).collect();
        out.push_str(&row.join(","));
        out.push_str(",\"say \"\"hi\"\"\"\r\n");
    }
    let f = write(&d, "sheet.csv", &out);
    let fit = |file: &Path| {
        let mut r = json(&ok(&[
            "fit",
            p(file),
            "--length",
            "0.34",
            "--tendon-radius",
            "0.00213",
            "--out",
            p(&d.join("o.json")),
            "--format",
            "json",
            "--name",
            "distal",
        ]));
        let obj = r.as_object_mut().unwrap();
        obj.remove("data");
        r
    };
    assert_eq!(fit(&f), fit(&data("appendix_a_distal.csv")));
}

#[test]
fn fit_bad_inputs_exit_2_naming_file_line_column() {
    let d = scratch("fit-bad");
    let out = d.join("o.json");
    let fit = |f: &Path| {
        bad(&[
            "fit",
            p(f),
            "--length",
            "0.34",
            "--tendon-radius",
            "0.00213",
            "--out",
            p(&out),
        ])
    };
    let f = write(
        &d,
        "missing.csv",
        "sigma1,sigma2,phi_deg,lambda_cm,theta_deg\n1,2,3,4,5\n",
    );
    let e = fit(&f);
    assert!(e.contains("missing.csv:1:") && e.contains("`sigma3`"), "{e}");
    let f = write(
        &d,
        "cell.csv",
        "sigma1,sigma2,sigma3,phi_deg,lambda_cm,theta_deg\n1,2,3,4,5,6\n1,2,3,x4,5,6\n",
    );
    let e = fit(&f);
    assert!(
        e.ends_with("cell.csv:3: column `phi_deg`: `x4` is not a number"),
        "{e}"
    );
    let f = write(
        &d,
        "unit.csv",
        "sigma1,sigma2,sigma3,phi_ft,lambda_cm,theta_deg\n1,2,3,4,5,6\n",
    );
    let e = fit(&f);
    assert!(e.contains("unit.csv:1: column `phi_ft`: unknown unit"), "{e}");
    let e = fit(&d.join("nope.csv"));
    assert!(e.contains("nope.csv"), "{e}");
    let e = bad(&[
        "fit",
        p(&data("appendix_a_distal.csv")),
        "--length",
        "-1",
        "--tendon-radius",
        "0.00213",
        "--out",
        p(&out),
    ]);
    assert!(e.contains("--length"), "{e}");
    let e = bad(&[
        "fit",
        p(&data("appendix_a_distal.csv")),
        "--length",
        "0.34",
        "--tendon-radius",
        "0.00213",
        "--out",
        p(&out),
        "--thesis-rows",
    ]);
    assert!(e.contains("in_thesis_fit"), "{e}");
    let e = bad(&[
        "fit",
        p(&data("appendix_a_distal.csv")),
        "--length",
        "0.34",
        "--tendon-radius",
        "0.00213",
        "--out",
        p(&d.join("no/such/dir/o.json")),
    ]);
    assert!(e.contains("no/such/dir/o.json"), "{e}");
}

// ---------------------------------------------------------------------------------------
// fk

/// Listing D.5's closed form for a planar two-section tip (middle then distal bending the
/// same way), given radii and bending angles: (x, y) in the bending plane.
fn listing_d5(lm: f64, pm: f64, ld: f64, pd: f64) -> (f64, f64) {
    let x = pm.cos() * ld * (1.0 - pd.cos()) + ld * pm.sin() * pd.sin() + lm * (1.0 - pm.cos());
    let y = -(pm.sin() * ld * (1.0 - pd.cos())) + ld * pm.cos() * pd.sin() + lm * pm.sin();
    (x, y)
}

/// Independent planar model of one section pulled on tendon 1 by `sigma` counts
/// (eqs. 5.11, 5.13, 5.2, 5.6): radius and bending angle.
fn planar_section(l0: f64, r: f64, m: f64, n: f64, sigma: f64) -> (f64, f64) {
    let l = [m * sigma, 0.0, 0.0];
    let c = n * sigma;
    let q = l[0] * l[0] + l[1] * l[1] + l[2] * l[2] - l[0] * l[1] - l[1] * l[2] - l[0] * l[2];
    let phi = 2.0 * q.sqrt() / (3.0 * r);
    let s = l0 + c + (l[0] + l[1] + l[2]) / 3.0;
    (s / phi, phi)
}

#[test]
fn fk_planar_robot_straight_and_bent_match_independent_formulas() {
    let d = scratch("fk-planar");
    let cal = calibrations(&d).join("thesis_planar.json");
    let counts = write(
        &d,
        "c.csv",
        "sigma1,sigma2,sigma3,sigma4,sigma5,sigma6\n0,0,0,0,0,0\n40,0,0,30,0,0\n",
    );
    let rows = parse_fk_csv(&ok(&["fk", "--calib", p(&cal), p(&counts)]), false);
    assert_eq!(rows.len(), 2);
    // straight: exactly on the axis, at the sum of the relaxed lengths
    assert_eq!(rows[0][0], 0.0);
    assert_eq!(rows[0][1], 0.0);
    assert!((rows[0][2] - (0.45 + 0.34)).abs() < 1e-15, "{:?}", rows[0]);
    // bent in the x-z plane (theta = 0 for tendon 1, no inter-section rotation)
    let f = json(&std::fs::read_to_string(&cal).unwrap());
    let slope = |j: usize, k: &str| f["sections"][j]["model"][k].as_f64().unwrap();
    let (lm, pm) = planar_section(
        0.45,
        0.00213,
        slope(0, "m_m_per_count"),
        slope(0, "n_m_per_count"),
        40.0,
    );
    let (ld, pd) = planar_section(
        0.34,
        0.00213,
        slope(1, "m_m_per_count"),
        slope(1, "n_m_per_count"),
        30.0,
    );
    let (x, z) = listing_d5(lm, pm, ld, pd);
    assert!((rows[1][0] - x).abs() < 1e-12, "{} vs {x}", rows[1][0]);
    assert!(rows[1][1].abs() < 1e-15, "{}", rows[1][1]);
    assert!((rows[1][2] - z).abs() < 1e-12, "{} vs {z}", rows[1][2]);
    assert!(x > 0.05, "tendon 1 pulls towards +x: {x}");
}

#[test]
fn fk_pose_rotation_is_orthonormal_and_json_matches_csv() {
    let d = scratch("fk-pose");
    let cal = calibrations(&d).join("thesis_robot.json");
    let counts = write(
        &d,
        "c.csv",
        "sigma1,sigma2,sigma3,sigma4,sigma5,sigma6\n8,24,0,6,0,2\n0,40,10,0,30,20\n30,0,0,11,0,10\n",
    );
    let rows = parse_fk_csv(&ok(&["fk", "--calib", p(&cal), p(&counts), "--pose"]), true);
    assert_eq!(rows.len(), 3);
    for row in &rows {
        let r = |i: usize, j: usize| row[3 + 3 * i + j];
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|k| r(k, i) * r(k, j)).sum();
                let want = if i == j { 1.0 } else { 0.0 };
                assert!((dot - want).abs() < 1e-12, "R^T R [{i}{j}] = {dot}");
            }
        }
        let det = r(0, 0) * (r(1, 1) * r(2, 2) - r(1, 2) * r(2, 1))
            - r(0, 1) * (r(1, 0) * r(2, 2) - r(1, 2) * r(2, 0))
            + r(0, 2) * (r(1, 0) * r(2, 1) - r(1, 1) * r(2, 0));
        assert!((det - 1.0).abs() < 1e-12, "det {det}");
    }
    let j = json(&ok(&[
        "fk",
        "--calib",
        p(&cal),
        p(&counts),
        "--pose",
        "--format",
        "json",
    ]));
    let list = j.as_array().unwrap();
    assert_eq!(list.len(), 3);
    // (serde_json's default float parsing may differ from Rust's by an ulp)
    let same =
        |a: &[f64], b: &[f64]| a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-15);
    for (o, row) in list.iter().zip(&rows) {
        let tip: Vec<f64> = serde_json::from_value(o["tip_m"].clone()).unwrap();
        assert!(same(&tip, &row[..3]), "{tip:?} vs {row:?}");
        let rot: Vec<Vec<f64>> = serde_json::from_value(o["rotation"].clone()).unwrap();
        assert!(same(&rot.concat(), &row[3..]), "{rot:?} vs {row:?}");
    }
    let j = json(&ok(&["fk", "--calib", p(&cal), p(&counts), "--format", "json"]));
    assert!(j[0].get("rotation").is_none());
    assert_eq!(j[0].as_object().unwrap().len(), 1);
    // --out writes the same bytes as stdout
    let out = d.join("o.csv");
    let printed = ok(&["fk", "--calib", p(&cal), p(&counts), "--pose"]);
    assert_eq!(
        ok(&["fk", "--calib", p(&cal), p(&counts), "--pose", "--out", p(&out)]),
        ""
    );
    assert_eq!(std::fs::read_to_string(&out).unwrap(), printed);
}

#[test]
fn fk_column_selection_rule() {
    let d = scratch("fk-columns");
    let cal = calibrations(&d).join("thesis_robot.json");
    let run_fk = |name: &str, text: &str| ok(&["fk", "--calib", p(&cal), p(&write(&d, name, text))]);
    let plain = run_fk("plain.csv", "a,b,c,d,e,f\n8,24,0,6,0,2\n0,40,10,0,30,20\n");
    // named columns in any order, other columns ignored
    let named = run_fk(
        "named.csv",
        "row,sigma6,sigma5,sigma4,note,sigma3,sigma2,sigma1\n1,2,0,6,x,0,24,8\n2,20,30,0,y,10,40,0\n",
    );
    assert_eq!(named, plain);
    // spreadsheet quirks
    let sheet = run_fk(
        "sheet.csv",
        "\u{feff}\"sigma1\",\"sigma2\",sigma3,sigma4,sigma5,sigma6\r\n\"8\",24,0,6,0,2\r\n\r\n0,40,10,0,\"30\",20\r\n",
    );
    assert_eq!(sheet, plain);
    let fk_bad = |name: &str, text: &str| bad(&["fk", "--calib", p(&cal), p(&write(&d, name, text))]);
    let e = fk_bad("count.csv", "a,b,c,d,e\n1,2,3,4,5\n");
    assert!(
        e.contains("count.csv:1:") && e.contains("exactly 6 columns") && e.contains("found 5"),
        "{e}"
    );
    let e = fk_bad(
        "partial.csv",
        "sigma1,sigma2,sigma3,sigma4,sigma5,x\n1,2,3,4,5,6\n",
    );
    assert!(
        e.contains("partial.csv:1:") && e.contains("missing column `sigma6`"),
        "{e}"
    );
    let e = fk_bad(
        "extra.csv",
        "sigma1,sigma2,sigma3,sigma4,sigma5,sigma6,sigma7\n1,2,3,4,5,6,7\n",
    );
    assert!(e.contains("`sigma7`") && e.contains("2 sections"), "{e}");
    let e = fk_bad("noheader.csv", "1,2,3,4,5,6\n1,2,3,4,5,6\n");
    assert!(e.contains("noheader.csv:1:") && e.contains("header"), "{e}");
    let e = fk_bad("empty.csv", "");
    assert!(e.contains("empty.csv:1: no header row"), "{e}");
}

#[test]
fn fk_bad_inputs_exit_2_naming_file_and_line() {
    let d = scratch("fk-bad");
    let cal = calibrations(&d).join("thesis_robot.json");
    let fk_bad = |name: &str, text: &str| bad(&["fk", "--calib", p(&cal), p(&write(&d, name, text))]);
    let e = fk_bad(
        "counts.csv",
        "sigma1,sigma2,sigma3,sigma4,sigma5,sigma6\n1,2,3,4,5,6\n1,x,3,4,5,6\n",
    );
    assert!(
        e.ends_with("counts.csv:3: column `sigma2`: `x` is not a number"),
        "{e}"
    );
    let e = fk_bad(
        "nan.csv",
        "sigma1,sigma2,sigma3,sigma4,sigma5,sigma6\n1,2,3,4,NaN,6\n",
    );
    assert!(
        e.ends_with("nan.csv:2: column `sigma5`: `NaN` is not a finite number"),
        "{e}"
    );
    let e = fk_bad(
        "inf.csv",
        "sigma1,sigma2,sigma3,sigma4,sigma5,sigma6\n1,2,3,4,inf,6\n",
    );
    assert!(
        e.ends_with("inf.csv:2: column `sigma5`: `inf` is not a finite number"),
        "{e}"
    );
    let e = fk_bad("short.csv", "sigma1,sigma2,sigma3,sigma4,sigma5,sigma6\n1,2,3\n");
    assert!(
        e.ends_with("short.csv:2: expected 6 fields as in the header, found 3"),
        "{e}"
    );
    let e = fk_bad(
        "quote.csv",
        "sigma1,sigma2,sigma3,sigma4,sigma5,sigma6\n1,2,3,4,5,\"6\n",
    );
    assert!(e.ends_with("quote.csv:2: unterminated quoted field"), "{e}");
    let e = bad(&["fk", "--calib", p(&cal), p(&d.join("missing.csv"))]);
    assert!(e.contains("missing.csv"), "{e}");
    // non-UTF-8 bytes
    let f = d.join("latin1.csv");
    std::fs::write(
        &f,
        b"sigma1,sigma2,sigma3,sigma4,sigma5,sigma6\n1,2,3,4,5,\xe96\n",
    )
    .unwrap();
    let e = bad(&["fk", "--calib", p(&cal), p(&f)]);
    assert!(e.contains("latin1.csv:2:") && e.contains("UTF-8"), "{e}");

    // calibration files
    let counts = write(&d, "ok.csv", "a,b,c\n1,2,3\n");
    let e = bad(&["fk", "--calib", p(&d.join("nope.json")), p(&counts)]);
    assert!(e.contains("nope.json"), "{e}");
    let broken = write(
        &d,
        "broken.json",
        "{\"format\": \"cable-calibration\",\n \"version\": 1,\n",
    );
    let e = bad(&["fk", "--calib", p(&broken), p(&counts)]);
    assert!(e.contains("broken.json: line 3"), "{e}");
    let field = write(
        &d,
        "field.json",
        r#"{"format":"cable-calibration","version":1,"sections":[{"name":"d","length_m":0.34,
            "tendon_radius_m":0.00213,"springs":true,"model":{"family":"planar","m_m_per_count":-1e-5}}]}"#,
    );
    let e = bad(&["fk", "--calib", p(&field), p(&counts)]);
    assert!(e.contains("field.json") && e.contains("n_m_per_count"), "{e}");
}

/// One planar section with the thesis distal constants, written by hand.
const PLANAR_DISTAL: &str = r#"{"format": "cable-calibration", "version": 1, "sections": [
  {"name": "distal", "length_m": 0.34, "tendon_radius_m": 0.00213, "springs": true,
   "model": {"family": "planar", "m_m_per_count": -3.648e-5, "n_m_per_count": -4.12e-4}}]}"#;

#[test]
fn fk_model_error_exits_2_with_file_and_line() {
    let d = scratch("fk-model-error");
    let cal = write(&d, "planar.json", PLANAR_DISTAL);
    // 1000 counts compress the 0.34 m section by 0.41 m: no physical shape
    let counts = write(&d, "c.csv", "sigma1,sigma2,sigma3\n10,0,0\n1000,0,0\n");
    let out = d.join("o.csv");
    let e = bad(&["fk", "--calib", p(&cal), p(&counts), "--out", p(&out)]);
    assert!(
        e.contains("c.csv:3: section `distal`:") && e.contains("arc length"),
        "{e}"
    );
    assert!(!out.exists(), "a failed run leaves no partial output file");
}

#[test]
fn fk_warns_about_rows_outside_the_fitted_coverage() {
    let d = scratch("fk-coverage");
    let cal = calibrations(&d).join("thesis_robot.json");
    // middle counts (sigma1..3) with all three tendons pulled: never seen in Appendix B;
    // distal sigma4 = 70 is outside Appendix A's range (0..57).
    let counts = write(
        &d,
        "c.csv",
        "sigma1,sigma2,sigma3,sigma4,sigma5,sigma6\n8,24,0,6,0,2\n5,5,5,6,0,2\n8,24,0,70,0,0\n",
    );
    let o = run(&["fk", "--calib", p(&cal), p(&counts)]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(parse_fk_csv(&stdout(&o), false).len(), 3);
    let e = stderr(&o);
    assert_eq!(e.lines().count(), 1, "{e}");
    assert!(e.starts_with("warning: ") && e.contains("2 of 3 rows"), "{e}");
    assert!(
        e.contains(
            "line 3 (section `middle`: sigma1, sigma2, sigma3 all non-zero never occurs in the fitted data)"
        ),
        "{e}"
    );
    assert!(
        e.contains("line 4 (section `distal`: sigma4 = 70 outside the fitted range [0, 57]"),
        "{e}"
    );
}

#[test]
fn fk_closed_pipe_ends_quietly() {
    use std::io::Read;
    let d = scratch("fk-pipe");
    let cal = write(&d, "planar.json", PLANAR_DISTAL);
    let mut text = String::from("sigma1,sigma2,sigma3\n");
    for i in 0..200_000 {
        text.push_str(&format!("{},{},0\n", i % 50, (i / 50) % 50));
    }
    let counts = write(&d, "big.csv", &text);
    let mut child = Command::new(BIN)
        .args(["fk", "--calib", p(&cal), p(&counts)])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = [0u8; 64];
    child.stdout.as_mut().unwrap().read_exact(&mut first).unwrap();
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    assert!(first.starts_with(b"x_m,y_m,z_m\n"));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(stderr(&o).is_empty(), "{}", stderr(&o));
}

// ---------------------------------------------------------------------------------------
// shape

#[test]
fn shape_straight_and_bent() {
    let r = json(&ok(&["shape", "--lengths", "0,0,0", "--format", "json"]));
    assert_eq!(r["curvature_per_m"], 0.0);
    assert!(r["radius_m"].is_null());
    assert_eq!(r["plane_angle_rad"], 0.0);
    assert_eq!(r["arc_length_m"], 0.34);
    assert_eq!(r["tip_m"], serde_json::json!([0.0, 0.0, 0.34]));
    let t = ok(&["shape", "--lengths", "0,0,0"]);
    assert!(t.contains("inf (straight)"), "{t}");

    // eqs. 5.1-5.3 as printed, middle section
    let l = [-0.004f64, 0.001, 0.0005];
    let r = json(&ok(&[
        "shape",
        "--lengths",
        "-0.004,0.001,0.0005",
        "--section",
        "middle",
        "--format",
        "json",
    ]));
    let (l0, rad) = (0.45, 0.00213);
    let q = l[0] * l[0] + l[1] * l[1] + l[2] * l[2] - l[0] * l[1] - l[1] * l[2] - l[0] * l[2];
    let lambda = (3.0 * l0 + l[0] + l[1] + l[2]) * rad / (2.0 * q.sqrt());
    let phi = 2.0 * q.sqrt() / (3.0 * rad);
    let theta = (3f64.sqrt() * (l[2] - l[1])).atan2(l[1] + l[2] - 2.0 * l[0]);
    let close = |k: &str, v: f64| {
        let got = r[k].as_f64().unwrap();
        assert!((got - v).abs() < 1e-12 * v.abs().max(1.0), "{k}: {got} vs {v}");
    };
    close("radius_m", lambda);
    close("curvature_per_m", 1.0 / lambda);
    close("bending_angle_rad", phi);
    close("bending_angle_deg", phi.to_degrees());
    close("plane_angle_rad", theta);
    close("arc_length_m", lambda * phi);
    close("compression_m", 0.001);
    let tip: Vec<f64> = serde_json::from_value(r["tip_m"].clone()).unwrap();
    let want = [
        lambda * theta.cos() * (1.0 - phi.cos()),
        lambda * theta.sin() * (1.0 - phi.cos()),
        lambda * phi.sin(),
    ];
    for i in 0..3 {
        assert!((tip[i] - want[i]).abs() < 1e-12, "{tip:?} vs {want:?}");
    }
    // the same shape from modeled changes plus compression
    let r2 = json(&ok(&[
        "shape",
        "--lengths=-0.005,0,-0.0005",
        "--compression",
        "0.001",
        "--section",
        "middle",
        "--format",
        "json",
    ]));
    assert!((r2["plane_angle_rad"].as_f64().unwrap() - theta).abs() < 1e-12);
    assert!((r2["bending_angle_rad"].as_f64().unwrap() - phi).abs() < 1e-12);
    // geometry overrides
    let r3 = json(&ok(&[
        "shape",
        "--lengths",
        "0,0,0",
        "--length",
        "0.5",
        "--tendon-radius",
        "0.003",
        "--format",
        "json",
    ]));
    assert_eq!(r3["arc_length_m"], 0.5);
    assert_eq!(r3["section"]["tendon_radius_m"], 0.003);
}

#[test]
fn shape_bad_inputs_exit_2() {
    let e = bad(&["shape", "--lengths", "-0.5,-0.5,-0.5"]);
    assert!(e.contains("--lengths") && e.contains("arc length"), "{e}");
    let e = bad(&["shape", "--lengths", "0,0,0", "--length", "0"]);
    assert!(e.contains("--length"), "{e}");
    // clap's own usage errors: status 2 too (its message has a usage hint)
    for args in [
        &["shape", "--lengths", "1,2"][..],
        &["shape", "--lengths", "1,nan,2"],
        &["shape"],
        &["shape", "--lengths", "0,0,0", "--format", "xml"],
        &["nosuch"],
    ] {
        let o = run(args);
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        assert!(stderr(&o).starts_with("error:"), "{args:?}: {}", stderr(&o));
    }
    // no command at all: the help, on stderr, status 2
    assert_eq!(run(&[]).status.code(), Some(2));
    let o = run(&["--help"]);
    assert_eq!(o.status.code(), Some(0));
    for cmd in ["shape", "fk", "fit", "reproduce", "calibrations"] {
        assert!(stdout(&o).contains(cmd), "{cmd}");
        assert!(run(&[cmd, "--help"]).status.success(), "{cmd} --help");
    }
}

// ---------------------------------------------------------------------------------------
// reproduce and calibrations

#[test]
fn reproduce_text_and_json() {
    let t = ok(&["reproduce"]);
    for needle in [
        "Planar constants",
        "distal_left",
        "middle_right",
        "m3 =",
        "Appendix C",
        "illegible",
        "8 undetermined monomials",
        "s1 s2 s3 [1,1,1]",
        "Tip position error",
        "SYNTHETIC",
    ] {
        assert!(t.contains(needle), "missing {needle:?} in\n{t}");
    }
    let j = json(&ok(&["reproduce", "--format", "json"]));
    assert_eq!(j["planar"].as_array().unwrap().len(), 4);
    assert_eq!(j["two_section"]["synthetic"], true);
    let c = j["appendix_c"].as_array().unwrap();
    assert_eq!(c[0]["section"], "distal");
    assert_eq!(c[0]["cells_compared"], c[0]["cells_matching"]);
    assert_eq!(c[1]["undetermined"].as_array().unwrap().len(), 8);
    let tips = j["tip_errors"].as_array().unwrap();
    assert!((tips[0]["train_rms_m"].as_f64().unwrap() - 0.0256).abs() < 0.0005);

    // --data DIR with the shipped files gives the same numbers
    let mut from_dir = json(&ok(&["reproduce", "--format", "json", "--data", p(&data(""))]));
    let mut embedded = j;
    from_dir.as_object_mut().unwrap().remove("data");
    embedded.as_object_mut().unwrap().remove("data");
    assert_eq!(from_dir, embedded);
}

#[test]
fn reproduce_bad_data_dir_exits_2() {
    let d = scratch("reproduce-bad");
    let e = bad(&["reproduce", "--data", p(&d.join("none"))]);
    assert!(e.contains("appendix_a_distal.csv"), "{e}");
    for entry in std::fs::read_dir(data("")).unwrap() {
        let f = entry.unwrap().path();
        if f.extension().is_some_and(|x| x == "csv") {
            std::fs::copy(&f, d.join(f.file_name().unwrap())).unwrap();
        }
    }
    ok(&["reproduce", "--data", p(&d)]);
    let c = d.join("appendix_c_middle.csv");
    let text = std::fs::read_to_string(&c)
        .unwrap()
        .replacen("-6.72E-05", "-6.72E-O5", 1);
    std::fs::write(&c, text).unwrap();
    let e = bad(&["reproduce", "--data", p(&d)]);
    assert!(
        e.contains("appendix_c_middle.csv:3: column `c`: `-6.72E-O5`"),
        "{e}"
    );
    let a = d.join("appendix_a_distal.csv");
    let text = std::fs::read_to_string(&a).unwrap();
    let mut lines: Vec<&str> = text.lines().collect();
    lines[5] = "5,1,2";
    std::fs::write(&a, lines.join("\n")).unwrap();
    let e = bad(&["reproduce", "--data", p(&d)]);
    assert!(e.contains("appendix_a_distal.csv:6: expected 7 fields"), "{e}");
}

/// Equal JSON values, numbers to a relative 1e-9; `Err` names the first difference.
fn same_json(a: &Value, b: &Value, at: &str) -> Result<(), String> {
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            if x.keys().ne(y.keys()) {
                return Err(format!("{at} (keys)"));
            }
            x.iter()
                .try_for_each(|(k, v)| same_json(v, &y[k], &format!("{at}.{k}")))
        }
        (Value::Array(x), Value::Array(y)) => {
            if x.len() != y.len() {
                return Err(format!("{at} (length)"));
            }
            x.iter()
                .zip(y)
                .enumerate()
                .try_for_each(|(i, (v, w))| same_json(v, w, &format!("{at}[{i}]")))
        }
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            if (x - y).abs() <= 1e-9 * x.abs().max(y.abs()) {
                Ok(())
            } else {
                Err(format!("{at} ({x} vs {y})"))
            }
        }
        _ if a == b => Ok(()),
        _ => Err(format!("{at} ({a} vs {b})")),
    }
}

#[test]
fn shipped_calibration_files_are_what_the_code_generates() {
    let d = scratch("calibrations");
    let generated = calibrations(&d);
    let shipped = data("calibration");
    let names = [
        "thesis_robot.json",
        "thesis_robot_selected.json",
        "thesis_planar.json",
        "three_section_synthetic_base.json",
        "synthetic_base.json",
    ];
    let mut listed: Vec<String> = std::fs::read_dir(&generated)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    listed.sort();
    let mut want: Vec<String> = names.iter().map(|s| s.to_string()).collect();
    want.sort();
    assert_eq!(listed, want);
    for name in names {
        let g = std::fs::read_to_string(generated.join(name)).unwrap();
        let s = std::fs::read_to_string(shipped.join(name))
            .unwrap_or_else(|e| panic!("data/calibration/{name}: {e}"));
        if g == s {
            continue;
        }
        // Not byte-identical: allowed only for last-bit differences of the floating-point
        // math backend (libm or std, depending on which features a build unifies).
        if let Err(at) = same_json(&json(&g), &json(&s), "") {
            panic!(
                "data/calibration/{name} differs from what the code generates at {at}; regenerate \
                 with `cargo run -p cable-cli -- calibrations --out-dir data/calibration`"
            );
        }
    }
    // every shipped file is usable by fk
    let counts = write(&d, "zero9.csv", "a,b,c,d,e,f,g,h,i\n0,0,0,0,0,0,0,0,0\n");
    let three = ok(&[
        "fk",
        "--calib",
        p(&shipped.join("three_section_synthetic_base.json")),
        p(&counts),
    ]);
    assert_eq!(parse_fk_csv(&three, false).len(), 1);
    let base = json(&std::fs::read_to_string(shipped.join("synthetic_base.json")).unwrap());
    assert_eq!(base["sections"][0]["synthetic"], true);
    assert!(base["description"].as_str().unwrap().contains("SYNTHETIC"));
}

// fit --model auto | FAMILY

#[test]
fn fit_auto_middle_chooses_by_kfold_tip_error_and_reports_every_family() {
    let d = scratch("fit-auto-middle");
    let out = d.join("middle.json");
    let data = data("appendix_b_middle.csv");
    let args = [
        "fit",
        p(&data),
        "--length",
        "0.45",
        "--tendon-radius",
        "0.00213",
        "--thesis-rows",
        "--model",
        "auto",
        "--no-loo",
        "--out",
        p(&out),
        "--format",
        "json",
    ];
    let r = json(&ok(&args));
    // the fit contract's keys are all present
    for k in [
        "model",
        "rows",
        "rank",
        "condition_number",
        "undetermined",
        "rms",
        "cv_rms",
        "tip_rms",
        "tip_cv_rms",
        "models",
    ] {
        assert!(r.get(k).is_some(), "key {k} missing: {r}");
    }
    assert_eq!(r["rows"], 124);
    assert_eq!(r["selection"], "auto");
    let models = r["models"].as_array().unwrap();
    let names: Vec<&str> = models.iter().map(|m| m["family"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "thesis27",
            "poly1",
            "poly2",
            "poly3",
            "ridge27",
            "ridge3",
            "polar3",
            "kernel",
            "kernel_sqrt"
        ]
    );
    let chosen: Vec<&Value> = models.iter().filter(|m| m["chosen"] == true).collect();
    assert_eq!(chosen.len(), 1);
    assert_eq!(chosen[0]["family"], r["model"]);
    // polar3 (issue 6 research figures: 5-fold 15.5 +- 0.7 mm; thesis27 18.2 +- 3.4)
    assert_eq!(r["model"], "polar3");
    let kf = |name: &str| {
        let m = models.iter().find(|m| m["family"] == name).unwrap();
        m["tip_kfold_rms_m"].as_f64().unwrap() * 1e3
    };
    assert!((kf("polar3") - 15.5).abs() < 0.5, "{}", kf("polar3"));
    assert!((kf("thesis27") - 18.2).abs() < 0.5, "{}", kf("thesis27"));
    // the chosen one is within 1% of the best of all
    let best = names.iter().map(|n| kf(n)).fold(f64::INFINITY, f64::min);
    assert!(kf("polar3") <= 1.01 * best + 1e-9);
    // the s1 s2 s3 monomial is never excited by Appendix B (19 of 20 determined)
    assert_eq!(r["rank"], 19);
    assert_eq!(r["undetermined"], serde_json::json!([[1, 1, 1]]));
    // no leave-one-out requested: null, not a made-up value
    assert!(r["cv_rms"].is_null() && r["tip_cv_rms"].is_null());
    for k in ["c", "l1", "l2", "l3"] {
        assert!(r["rms"][k].as_f64().unwrap() > 0.0);
    }
    let train = r["tip_rms"].as_f64().unwrap() * 1e3;
    assert!((train - 12.83).abs() < 0.1, "{train}");
    // chi-squared coverage of the held-out covariances is near 68%
    for m in models {
        let c = m["chi2_68"].as_f64().unwrap();
        assert!((0.55..0.8).contains(&c), "{}: {c}", m["family"]);
    }
    // the written file is a polynomial entry that fk evaluates, and the same in text
    let file = json(&std::fs::read_to_string(&out).unwrap());
    let model = &file["sections"][0]["model"];
    assert_eq!(model["family"], "polynomial");
    assert_eq!(model["name"], "polar3");
    assert_eq!(model["output"], "polar");
    let text = ok(&args[..args.len() - 2]);
    assert!(text.contains("* polar3"), "{text}");
    assert!(text.contains("undetermined monomials"), "{text}");
}

#[test]
fn fit_named_family_with_leave_one_out_fills_cv_rms() {
    let d = scratch("fit-family-loo");
    let out = d.join("middle.json");
    let data = data("appendix_b_middle.csv");
    let r = json(&ok(&[
        "fit",
        p(&data),
        "--length",
        "0.45",
        "--tendon-radius",
        "0.00213",
        "--thesis-rows",
        "--model",
        "poly2",
        "--repeats",
        "2",
        "--out",
        p(&out),
        "--format",
        "json",
    ]));
    assert_eq!(r["model"], "poly2");
    assert_eq!(r["models"].as_array().unwrap().len(), 1);
    assert_eq!(r["rank"], 10);
    assert_eq!(r["undetermined"], serde_json::json!([]));
    // research figure: poly2 leave-one-out 16.4 mm on the 124 rows
    let loo = r["tip_cv_rms"].as_f64().unwrap() * 1e3;
    assert!((loo - 16.43).abs() < 0.1, "{loo}");
    assert!(r["tip_cv_median"].as_f64().unwrap() * 1e3 < loo);
    // held-out residuals per output exceed the training ones
    for k in ["c", "l1", "l2", "l3"] {
        let (cv, tr) = (r["cv_rms"][k].as_f64().unwrap(), r["rms"][k].as_f64().unwrap());
        assert!(cv > tr && cv < 2.0 * tr, "{k}: {cv} vs {tr}");
    }
}

#[test]
fn fit_kernel_reports_null_undetermined() {
    let d = scratch("fit-kernel");
    let out = d.join("distal.json");
    let data = data("appendix_a_distal.csv");
    let r = json(&ok(&[
        "fit",
        p(&data),
        "--length",
        "0.34",
        "--tendon-radius",
        "0.00213",
        "--model",
        "kernel_sqrt",
        "--no-loo",
        "--repeats",
        "1",
        "--out",
        p(&out),
        "--format",
        "json",
    ]));
    assert_eq!(r["model"], "kernel_sqrt");
    assert!(r["undetermined"].is_null(), "{}", r["undetermined"]);
    let train = r["tip_rms"].as_f64().unwrap() * 1e3;
    assert!((train - 19.99).abs() < 0.1, "{train}");
    let file = json(&std::fs::read_to_string(&out).unwrap());
    assert_eq!(file["sections"][0]["model"]["family"], "kernel");
    assert_eq!(file["sections"][0]["model"]["warp"], "sqrt");
}

#[test]
fn fit_auto_bad_inputs_exit_2() {
    let d = scratch("fit-auto-bad");
    let out = d.join("o.json");
    let data = data("appendix_b_middle.csv");
    let base = [
        "fit",
        p(&data),
        "--length",
        "0.45",
        "--tendon-radius",
        "0.00213",
        "--out",
        p(&out),
    ];
    // clap's own usage errors: exit 2, the message names the flag and the value
    let with = |extra: &[&str]| {
        let mut v: Vec<&str> = base.to_vec();
        v.extend_from_slice(extra);
        let o = run(&v);
        assert_eq!(o.status.code(), Some(2), "{v:?}");
        stderr(&o)
    };
    assert!(with(&["--model", "poly9"]).contains("unknown model `poly9`"));
    assert!(with(&["--model", "auto", "--families", "poly3,nope"]).contains("unknown family `nope`"));
    assert!(with(&["--model", "auto", "--folds", "1"]).contains("--folds"));
    assert!(bad(&[&base[..], &["--model", "poly27", "--no-loo"]].concat()).contains("apply to --model auto"));
    assert!(
        bad(&[&base[..], &["--model", "poly3", "--families", "poly1"]].concat())
            .contains("--families applies")
    );
    let tiny = write(
        &d,
        "tiny.csv",
        "sigma1,sigma2,sigma3,phi_deg,theta_deg,lambda_cm\n10,0,0,10,0,44\n0,10,0,10,120,44\n0,0,10,10,240,44\n",
    );
    let e = bad(&[
        "fit",
        p(&tiny),
        "--length",
        "0.45",
        "--tendon-radius",
        "0.00213",
        "--model",
        "auto",
        "--out",
        p(&out),
    ]);
    assert!(
        e.contains("tiny.csv") && e.contains("3 rows, fewer than the 5 folds"),
        "{e}"
    );
    assert!(!out.exists());
}

#[test]
fn fk_cov_gives_the_tip_covariance_of_the_selected_models() {
    let d = scratch("fk-cov");
    let cal = data("calibration/thesis_robot_selected.json");
    // inside the data; then all three middle tendons at once (polar3 leaves s1 s2 s3
    // undetermined: unbounded)
    let counts = write(
        &d,
        "c.csv",
        "sigma1,sigma2,sigma3,sigma4,sigma5,sigma6\n20,0,0,0,30,0\n0,30,10,12,0,20\n10,10,10,0,0,0\n",
    );
    let plain = parse_fk_csv(&ok(&["fk", "--calib", p(&cal), p(&counts)]), false);
    let text = ok(&["fk", "--calib", p(&cal), p(&counts), "--cov"]);
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "x_m,y_m,z_m,cov_xx_m2,cov_xy_m2,cov_xz_m2,cov_yy_m2,cov_yz_m2,cov_zz_m2,uncertainty"
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 3);
    for (r, tip) in rows.iter().zip(&plain) {
        let xyz: Vec<f64> = r[..3].iter().map(|v| v.parse().unwrap()).collect();
        assert_eq!(&xyz, tip, "--cov changes no tip");
    }
    for r in &rows[..2] {
        assert_eq!(r[9], "bounded");
        let c: Vec<f64> = r[3..9].iter().map(|v| v.parse().unwrap()).collect();
        let m = cable_core::nalgebra::Matrix3::new(c[0], c[1], c[2], c[1], c[3], c[4], c[2], c[4], c[5]);
        let eig = m.symmetric_eigenvalues();
        assert!(eig.iter().all(|&e| e > 0.0), "positive definite: {eig}");
        // an error bar of the size of the held-out errors (tens of mm), not 0 or metres
        let sd = m.trace().sqrt();
        assert!((0.005..0.1).contains(&sd), "{sd}");
    }
    assert_eq!(rows[2][9], "unbounded");
    assert!(rows[2][3..9].iter().all(|v| *v == "inf"));
    // JSON: the same matrix, null where unbounded
    let j = json(&ok(&[
        "fk",
        "--calib",
        p(&cal),
        p(&counts),
        "--cov",
        "--format",
        "json",
    ]));
    let c00 = j[0]["tip_cov_m2"][0][0].as_f64().unwrap();
    assert_eq!(c00, rows[0][3].parse::<f64>().unwrap());
    assert_eq!(j[0]["tip_cov_m2"][1][0], j[0]["tip_cov_m2"][0][1]);
    assert!(j[2]["tip_cov_m2"].is_null());
    assert_eq!(j[2]["uncertainty"], "unbounded");
    // the 27-term models carry no uncertainty
    let thesis = data("calibration/thesis_robot.json");
    let t = ok(&["fk", "--calib", p(&thesis), p(&counts), "--cov"]);
    assert!(
        t.lines().skip(1).all(|l| l.ends_with(",,,,,,,unavailable")),
        "{t}"
    );
}

#[test]
fn fit_thesis27_names_the_rows_that_dominate_the_distal_fit() {
    let d = scratch("fit-influence");
    let r = json(&ok(&[
        "fit",
        p(&data("appendix_a_distal.csv")),
        "--length",
        "0.34",
        "--tendon-radius",
        "0.00213",
        "--model",
        "thesis27",
        "--no-loo",
        "--repeats",
        "1",
        "--out",
        p(&d.join("t.json")),
        "--format",
        "json",
    ]));
    let m = &r["models"][0];
    let rows: Vec<u64> = m["influential_rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["row"].as_u64().unwrap())
        .collect();
    // the rows the least-squares fit can only reach by spending a coefficient each
    assert_eq!(&rows[..3], &[44, 43, 196], "{}", m["influential_rows"]);
    let cooks: Vec<f64> = m["influential_rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x["cooks_distance"].as_f64().unwrap())
        .collect();
    assert!(
        cooks.windows(2).all(|w| w[0] >= w[1]) && cooks[2] > 1.0,
        "{cooks:?}"
    );
    for x in m["influential_rows"].as_array().unwrap().iter().take(3) {
        assert!(x["leverage"].as_f64().unwrap() > 0.97);
    }
    // 27 terms on 196 rows: training 25.6 mm as the poly27 fit
    assert!((r["tip_rms"].as_f64().unwrap() * 1e3 - 25.62).abs() < 0.05);
    assert_eq!(r["rank"], 27);
    assert_eq!(r["undetermined"], serde_json::json!([]));
}

// ---------------------------------------------------------------------------------------
// plausibility (issue 12, item 7)

/// The rows of Appendix A whose third count is zero (a rank-deficient fit: every
/// monomial with sigma3 is undetermined), as a data file.
fn degenerate_data(d: &Path) -> PathBuf {
    let text = std::fs::read_to_string(data("appendix_a_distal.csv")).unwrap();
    let mut lines = text.lines();
    let mut out = format!("{}\n", lines.next().unwrap());
    for l in lines.filter(|l| l.split(',').nth(3) == Some("0")) {
        out.push_str(l);
        out.push('\n');
    }
    write(d, "no_sigma3.csv", &out)
}

/// Everything `fit` writes, `fk` reads: the full fit, a rank-deficient poly27 fit and a
/// model selected on the rank-deficient data are each read back by `fk`.
#[test]
fn every_fitted_file_is_read_by_fk() {
    let d = scratch("fit-fk-round-trip");
    // tips of a 0.34 m section: z a little beyond L0 where a fit extends the section
    let counts = write(&d, "c.csv", "sigma1,sigma2,sigma3\n10,5,0\n0,0,0\n30,0,0\n");
    let full = data("appendix_a_distal.csv");
    let degenerate = degenerate_data(&d);
    for (i, (data_file, model)) in [(&full, "poly27"), (&degenerate, "poly27"), (&degenerate, "auto")]
        .into_iter()
        .enumerate()
    {
        let out = d.join(format!("fit{i}.json"));
        let mut args = vec![
            "fit",
            p(data_file),
            "--length",
            "0.34",
            "--tendon-radius",
            "0.00213",
            "--out",
            p(&out),
            "--model",
            model,
        ];
        if model == "auto" {
            args.extend(["--folds", "3", "--repeats", "1", "--no-loo"]);
        }
        ok(&args);
        let fk = ok(&["fk", p(&counts), "--calib", p(&out)]);
        let rows: Vec<&str> = fk.lines().collect();
        assert_eq!(rows.len(), 4, "{fk}");
        for r in &rows[1..] {
            let v: Vec<f64> = r.split(',').map(|x| x.parse().unwrap()).collect();
            assert!(
                v.iter().all(|x| x.is_finite()) && v[2] > 0.2 && v[2] < 0.36,
                "{model}: {r}"
            );
        }
    }
}

/// Counts beyond the plausible 10^6 are refused by `fit` and `fk` (exit 2, line and
/// column named); counts that do not vary are refused by `fit` as a fit error; a
/// calibration value of 1e308 is refused by `fk` naming the field.
#[test]
fn implausible_counts_and_coefficients_exit_2() {
    let d = scratch("implausible");
    let out = d.join("o.json");
    let text = std::fs::read_to_string(data("appendix_a_distal.csv")).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    lines[3] = lines[3].replacen(",0,", ",1e154,", 1);
    let huge = write(&d, "huge.csv", &(lines.join("\n") + "\n"));
    let fit = |f: &Path, model: &str| {
        bad(&[
            "fit",
            p(f),
            "--length",
            "0.34",
            "--tendon-radius",
            "0.00213",
            "--out",
            p(&out),
            "--model",
            model,
        ])
    };
    for model in ["poly27", "auto"] {
        let e = fit(&huge, model);
        assert!(e.contains("huge.csv:4: column `sigma2`: count 1"), "{e}");
        assert!(e.contains("beyond the plausible +-1000000"), "{e}");
    }
    let zeros = write(
        &d,
        "zeros.csv",
        &format!(
            "sigma1,sigma2,sigma3,phi_deg,lambda_cm,theta_deg\n{}",
            "0,0,0,1,100,0\n".repeat(10)
        ),
    );
    for model in ["poly27", "auto"] {
        let e = fit(&zeros, model);
        assert!(
            e.contains("zeros.csv") && e.contains("determine none"),
            "{model}: {e}"
        );
    }
    assert!(!out.exists());
    let counts = write(&d, "c.csv", "sigma1,sigma2,sigma3\n1,2,3\n1e20,0,0\n");
    let calib = data("calibration/thesis_robot.json");
    let text = std::fs::read_to_string(&calib).unwrap();
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let one = write(&d, "one.json", &{
        let mut s = v["sections"][0].clone();
        s["name"] = "distal".into();
        serde_json::json!({"format": "cable-calibration", "version": 1, "sections": [s]}).to_string()
    });
    let e = bad(&["fk", p(&counts), "--calib", p(&one)]);
    assert!(
        e.contains("c.csv:3: column `sigma1`: count 100000000000000000000 is beyond"),
        "{e}"
    );
    v["sections"][1]["model"]["coefficients_m"][0][1] = serde_json::json!(1e308);
    let big = write(&d, "big.json", &v.to_string());
    let counts = write(
        &d,
        "c2.csv",
        "sigma1,sigma2,sigma3,sigma4,sigma5,sigma6\n1,2,3,4,5,6\n",
    );
    let e = bad(&["fk", p(&counts), "--calib", p(&big)]);
    assert!(
        e.contains("sections[1].model.coefficients_m[0][1]: 1e+308 is beyond"),
        "{e}"
    );
}

#[test]
fn fit_reports_progress_on_stderr_when_it_is_not_a_terminal() {
    let d = scratch("fit-progress");
    let out = d.join("middle.json");
    let b = data("appendix_b_middle.csv");
    let args = [
        "fit",
        p(&b),
        "--length",
        "0.45",
        "--tendon-radius",
        "0.00213",
        "--thesis-rows",
        "--model",
        "auto",
        "--families",
        "poly1,poly2",
        "--repeats",
        "1",
        "--no-loo",
        "--out",
        p(&out),
    ];
    let o = run(&args);
    ok_output(&o, &args);
    // a plain line at each family (stderr is a pipe here), nothing on stdout but the report
    let err = stderr(&o);
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("fit: ")).collect();
    assert_eq!(
        lines[..2],
        [
            "fit: poly1 family 1/2, fit on all rows",
            "fit: poly2 family 2/2, fit on all rows"
        ],
        "{err}"
    );
    assert!(!stdout(&o).contains("fit: poly1 family"));
}

/// Ctrl-C during a long fit: exit 130, the reason on stderr, no output file.
#[cfg(unix)]
#[test]
fn ctrl_c_stops_a_fit_with_nothing_written() {
    use std::io::BufRead as _;
    let d = scratch("fit-interrupt");
    let out = d.join("kernel.json");
    let a = data("appendix_a_distal.csv");
    let mut child = Command::new(common::BIN)
        .args([
            "fit",
            p(&a),
            "--length",
            "0.34",
            "--tendon-radius",
            "0.00213",
            "--model",
            "kernel",
            "--out",
            p(&out),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = std::io::BufReader::new(child.stderr.take().unwrap());
    let mut first = String::new();
    err.read_line(&mut first).unwrap();
    // the fit on all rows has started (one kernel fit, a leave-one-out of 196 refits and
    // 25 k-fold refits to come)
    assert_eq!(first.trim(), "fit: kernel family 1/1, fit on all rows");
    std::thread::sleep(std::time::Duration::from_millis(100));
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut err, &mut rest).unwrap();
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "{rest}");
    assert!(
        rest.contains("interrupted") && rest.contains("kernel.json"),
        "{rest}"
    );
    assert!(!out.exists());
}

// ---------------------------------------------------------------------------------------
// issue 12: unphysical shapes and rows without a result

#[test]
fn shape_refuses_unphysical_lengths_naming_the_value() {
    for (arg, value) in [("--lengths=-1,0,0", "-1 m"), ("--lengths=1e300,0,0", "1e300 m")] {
        let e = bad(&["shape", arg]);
        assert!(
            e.contains(arg) && e.contains(value) && e.contains("tendon 1"),
            "{e}"
        );
    }
}

/// 3,000 rows uniform within `count_range` of the shipped thesis robot, as in the issue:
/// `--errors raise` stops at the first row without a shape; `--errors nan` writes every
/// row, NaN with its status where the model gives no shape, and the others exactly as
/// `raise` writes them.
#[test]
fn fk_errors_nan_keeps_the_good_rows() {
    let d = scratch("fk-errors-nan");
    let cal = data("calibration/thesis_robot.json");
    let file: Value = serde_json::from_str(&std::fs::read_to_string(&cal).unwrap()).unwrap();
    let ranges: Vec<[f64; 2]> = file["sections"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|s| {
            s["model"]["count_range"]
                .as_array()
                .unwrap()
                .iter()
                .map(|r| [r[0].as_f64().unwrap(), r[1].as_f64().unwrap()])
                .collect::<Vec<_>>()
        })
        .collect();
    assert_eq!(ranges.len(), 6);
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut rows = Vec::new();
    for _ in 0..3000 {
        let row: Vec<String> = ranges
            .iter()
            .map(|[lo, hi]| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let u = (state >> 11) as f64 / (1u64 << 53) as f64;
                format!("{}", (lo + (hi - lo) * u).round())
            })
            .collect();
        rows.push(row.join(","));
    }
    let header = "sigma1,sigma2,sigma3,sigma4,sigma5,sigma6\n";
    let counts = write(&d, "box.csv", &format!("{header}{}\n", rows.join("\n")));
    // raise: today's behaviour, exit 2 naming the line, no output
    let out = d.join("raise.csv");
    let e = bad(&["fk", "--calib", p(&cal), p(&counts), "--out", p(&out)]);
    assert!(e.contains("box.csv:") && e.contains("arc length"), "{e}");
    assert!(!out.exists());
    // nan: every row, with a status
    let text = ok(&["fk", "--calib", p(&cal), p(&counts), "--errors", "nan", "--pose"]);
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "x_m,y_m,z_m,r11,r12,r13,r21,r22,r23,r31,r32,r33,status"
    );
    let out_rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(out_rows.len(), 3000);
    let good: Vec<usize> = (0..3000).filter(|&i| out_rows[i][12] == "ok").collect();
    let failed = 3000 - good.len();
    assert!((100..1000).contains(&failed), "{failed} rows failed");
    for r in &out_rows {
        if r[12] != "ok" {
            assert_eq!(r[12], "no_arc_length", "{r:?}");
            assert!(r[..12].iter().all(|v| *v == "nan"), "{r:?}");
        }
    }
    // the good rows alone, strict: the same numbers, row by row
    let good_counts: Vec<&str> = good.iter().map(|&i| rows[i].as_str()).collect();
    let good_file = write(&d, "good.csv", &format!("{header}{}\n", good_counts.join("\n")));
    let strict = parse_fk_csv(&ok(&["fk", "--calib", p(&cal), p(&good_file), "--pose"]), true);
    assert_eq!(strict.len(), good.len());
    for (k, &i) in good.iter().enumerate() {
        let nan_row: Vec<f64> = out_rows[i][..12].iter().map(|v| v.parse().unwrap()).collect();
        assert_eq!(nan_row, strict[k], "row {i}");
    }
    // JSON: null tips with the status
    let text = ok(&[
        "fk",
        "--calib",
        p(&cal),
        p(&counts),
        "--errors",
        "nan",
        "--format",
        "json",
    ]);
    let v = json(&text);
    let list = v.as_array().unwrap();
    assert_eq!(list.len(), 3000);
    let nulls = list.iter().filter(|r| r["tip_m"].is_null()).count();
    assert_eq!(nulls, failed);
    assert!(list.iter().all(|r| r["status"].is_string()));
}
