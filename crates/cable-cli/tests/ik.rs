//! End-to-end tests of `cable-cli ik`: round trips FK -> IK -> FK through the binary on
//! targets made from measured counts, the csv/json/text shapes, warm starts, unreachable
//! targets and bad input.

use std::path::{Path, PathBuf};

mod common;
use common::{bad_output, json, ok_output, p, run, scratch, stderr, stdout, write};

fn shipped(name: &str) -> PathBuf {
    common::data("calibration").join(name)
}

/// Runs and expects success with nothing on stderr; returns stdout.
fn ok(args: &[&str]) -> String {
    let o = run(args);
    assert_eq!(stderr(&o), "", "{args:?}");
    ok_output(&o, args)
}

/// Runs and expects [`common::bad_output`]'s exit (clap's usage errors take several
/// lines) with nothing on stdout.
fn bad(args: &[&str]) -> String {
    let o = run(args);
    assert_eq!(stdout(&o), "", "nothing on stdout on bad input");
    bad_output(&o, args)
}

fn parse_csv(text: &str) -> (Vec<String>, Vec<Vec<String>>) {
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(str::to_string).collect();
    let rows = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    (header, rows)
}

fn numbers(row: &[String]) -> Vec<f64> {
    row.iter().map(|v| v.parse().unwrap()).collect()
}

/// The training counts stored in a shipped calibration file, per section (None for the
/// synthetic base).
fn training_counts(file: &Path) -> Vec<Option<Vec<[f64; 3]>>> {
    let f = json(&std::fs::read_to_string(file).unwrap());
    f["sections"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| serde_json::from_value(s["model"]["training_counts"].clone()).ok())
        .collect()
}

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64) / ((1u64 << 53) as f64)
    }
}

/// A counts CSV of `n` configurations made of measured rows (random rows of each
/// section's training data; the synthetic base draws from its box [0, 150]).
fn measured_counts(file: &Path, n: usize, seed: u64) -> String {
    let sections = training_counts(file);
    let k = 3 * sections.len();
    let mut rng = Lcg(seed);
    let mut text: Vec<String> = vec![(1..=k).map(|i| format!("sigma{i}")).collect::<Vec<_>>().join(",")];
    for _ in 0..n {
        let mut row = Vec::new();
        for s in &sections {
            let c = match s {
                Some(rows) => rows[((rng.next() * rows.len() as f64) as usize).min(rows.len() - 1)],
                None => [rng.next() * 150.0, rng.next() * 150.0, rng.next() * 150.0],
            };
            row.extend(c.map(|v| v.to_string()));
        }
        text.push(row.join(","));
    }
    text.join("\n") + "\n"
}

/// FK -> IK -> FK through the binary: every target converges and `fk` of the solution
/// gives the target back.
fn round_trip(calib: &str, test: &str, n: usize) {
    let d = scratch(test);
    let cal = shipped(calib);
    let counts = write(&d, "counts.csv", &measured_counts(&cal, n, 7));
    let tips = ok(&["fk", "--calib", p(&cal), p(&counts)]);
    let targets = write(&d, "targets.csv", &tips);
    let ik = ok(&[
        "ik",
        "--calib",
        p(&cal),
        "--targets",
        p(&targets),
        "--format",
        "csv",
    ]);
    let (header, rows) = parse_csv(&ik);
    let k = 3 * training_counts(&cal).len();
    assert_eq!(header.len(), k + 2);
    assert_eq!(rows.len(), n);
    for r in &rows {
        assert_eq!(r[k + 1], "true", "{r:?}");
        let residual: f64 = r[k].parse().unwrap();
        assert!((0.0..1e-6).contains(&residual), "{residual}");
        assert!(numbers(&r[..k]).iter().all(|&c| c >= 0.0), "{r:?}");
    }
    // the ik CSV is an fk input: sigma columns are picked by name
    let solution = write(&d, "solution.csv", &ik);
    let back = ok(&["fk", "--calib", p(&cal), p(&solution)]);
    let (_, want) = parse_csv(&tips);
    let (h2, got) = parse_csv(&back);
    assert_eq!(h2, ["x_m", "y_m", "z_m"]);
    for (w, g) in want.iter().zip(&got) {
        let (w, g) = (numbers(w), numbers(g));
        let err = ((w[0] - g[0]).powi(2) + (w[1] - g[1]).powi(2) + (w[2] - g[2]).powi(2)).sqrt();
        assert!(err < 2e-6, "{w:?} vs {g:?}: {err} m");
    }
}

#[test]
fn round_trip_two_sections() {
    round_trip("thesis_robot.json", "rt2", 25);
}

#[test]
fn round_trip_three_sections() {
    round_trip("three_section_synthetic_base.json", "rt3", 15);
}

#[test]
fn csv_json_and_text_shapes() {
    let d = scratch("shapes");
    let cal = shipped("thesis_robot.json");
    let counts = write(&d, "c.csv", &measured_counts(&cal, 3, 11));
    let tips = ok(&["fk", "--calib", p(&cal), p(&counts)]);
    let targets = write(&d, "t.csv", &tips);
    let (_, t) = parse_csv(&tips);
    let first = t[0].join(",");

    // csv: header sigma1..sigma6,residual_m,converged; one row per target
    let c = ok(&["ik", "--calib", p(&cal), "--target", &first, "--format", "csv"]);
    let (header, rows) = parse_csv(&c);
    assert_eq!(
        header,
        [
            "sigma1",
            "sigma2",
            "sigma3",
            "sigma4",
            "sigma5",
            "sigma6",
            "residual_m",
            "converged"
        ]
    );
    assert_eq!(rows.len(), 1);
    let c3 = ok(&[
        "ik",
        "--calib",
        p(&cal),
        "--targets",
        p(&targets),
        "--format",
        "csv",
    ]);
    assert_eq!(parse_csv(&c3).1.len(), 3);
    assert_eq!(
        parse_csv(&c3).1[0],
        rows[0],
        "the first row does not depend on the rest"
    );

    // json: an object for --target, a list for --targets
    let one = json(&ok(&[
        "ik",
        "--calib",
        p(&cal),
        "--target",
        &first,
        "--format",
        "json",
    ]));
    assert!(one.is_object());
    let counts = one["counts"].as_array().unwrap();
    assert_eq!(counts.len(), 6);
    assert!(one["residual_m"].as_f64().unwrap() < 1e-6);
    assert_eq!(one["converged"], true);
    assert_eq!(one["status"], "converged");
    assert!(one["iterations"].as_u64().is_some());
    assert_eq!(one["target_m"].as_array().unwrap().len(), 3);
    assert_eq!(one["tip_m"].as_array().unwrap().len(), 3);
    for (a, b) in counts.iter().zip(&numbers(&rows[0][..6])) {
        assert_eq!(a.as_f64().unwrap(), *b, "csv and json give the same counts");
    }
    let list = json(&ok(&[
        "ik",
        "--calib",
        p(&cal),
        "--targets",
        p(&targets),
        "--format",
        "json",
    ]));
    let list = list.as_array().unwrap();
    assert_eq!(list.len(), 3);
    assert_eq!(list[0], one);

    // text (the default): units and section names
    let text = ok(&["ik", "--calib", p(&cal), "--targets", p(&targets)]);
    for needle in [
        "middle",
        "distal",
        "sigma6 =",
        " m, y = ",
        " mm (converged",
        "Coverage envelope of the fitted data: middle, distal",
    ] {
        assert!(text.contains(needle), "{needle:?} in\n{text}");
    }
    assert_eq!(text.matches("target ").count(), 3, "{text}");

    // targets in other length units
    let mm = write(
        &d,
        "mm.csv",
        &format!(
            "z_mm,note,x_mm,y_mm\n{},a,{},{}\n",
            t[0][2].parse::<f64>().unwrap() * 1e3,
            t[0][0].parse::<f64>().unwrap() * 1e3,
            t[0][1].parse::<f64>().unwrap() * 1e3
        ),
    );
    let from_mm = json(&ok(&[
        "ik",
        "--calib",
        p(&cal),
        "--targets",
        p(&mm),
        "--format",
        "json",
    ]));
    assert_eq!(from_mm[0]["converged"], true);
}

#[test]
fn warm_starts_and_initial_counts() {
    let d = scratch("warm");
    let cal = shipped("thesis_robot.json");
    let counts = write(&d, "c.csv", &measured_counts(&cal, 1, 5));
    let (_, c) = parse_csv(&std::fs::read_to_string(&counts).unwrap());
    let initial = c[0].join(",");
    let tips = ok(&["fk", "--calib", p(&cal), p(&counts)]);
    let (_, t) = parse_csv(&tips);
    let target = t[0].join(",");
    // target = tip(initial): the redundancy is resolved by staying at the initial counts
    let one = json(&ok(&[
        "ik",
        "--calib",
        p(&cal),
        "--target",
        &target,
        "--initial",
        &initial,
        "--format",
        "json",
    ]));
    let got: Vec<f64> = one["counts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    for (g, w) in got.iter().zip(numbers(&c[0])) {
        assert!((g - w).abs() < 1e-6, "{got:?} vs {initial}");
    }
    // the same target twice in a file: the second starts at the first solution and stays
    let twice = write(&d, "twice.csv", &format!("x_m,y_m,z_m\n{target}\n{target}\n"));
    let list = json(&ok(&[
        "ik",
        "--calib",
        p(&cal),
        "--targets",
        p(&twice),
        "--format",
        "json",
    ]));
    assert_eq!(list[0]["counts"], list[1]["counts"]);
    assert_eq!(list[1]["iterations"], 0);
}

#[test]
fn unreachable_targets_report_the_closest_configuration() {
    let d = scratch("unreachable");
    let cal = shipped("thesis_robot.json");
    // one target far outside the workspace: exit 0, converged false, a warning
    let o = run(&[
        "ik",
        "--calib",
        p(&cal),
        "--target",
        "0.5,0,0.2",
        "--format",
        "json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.starts_with("warning: ") && e.contains("not reached"), "{e}");
    let v = json(&stdout(&o));
    assert_eq!(v["converged"], false);
    assert_ne!(v["status"], "converged");
    let r = v["residual_m"].as_f64().unwrap();
    assert!(r > 0.1 && r.is_finite(), "{r}");
    for c in v["counts"].as_array().unwrap() {
        let c = c.as_f64().unwrap();
        assert!(c.is_finite() && c >= 0.0, "{c}");
    }
    // the tip of the closest configuration is r away from the target
    let tip: Vec<f64> = v["tip_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let dist = ((tip[0] - 0.5).powi(2) + tip[1].powi(2) + (tip[2] - 0.2).powi(2)).sqrt();
    assert!((dist - r).abs() < 1e-9, "{dist} vs {r}");

    // in a file: the row says converged = false, the others are unaffected; exit 0
    let targets = write(&d, "t.csv", "x_m,y_m,z_m\n0,0,0.75\n0.5,0,0.2\n0.02,0.01,0.77\n");
    let o = run(&[
        "ik",
        "--calib",
        p(&cal),
        "--targets",
        p(&targets),
        "--format",
        "csv",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("1 of 3 targets not reached") && e.contains("line 3"),
        "{e}"
    );
    let (_, rows) = parse_csv(&stdout(&o));
    assert_eq!(rows.len(), 3);
    assert_eq!(rows[1][7], "false");
    assert!(numbers(&rows[1][..7]).iter().all(|v| v.is_finite()));
    // the text report says it plainly
    let o = run(&["ik", "--calib", p(&cal), "--target", "0.5,0,0.2"]);
    assert_eq!(o.status.code(), Some(0));
    assert!(stdout(&o).contains("NOT REACHED"), "{}", stdout(&o));
}

#[test]
fn bad_input_exits_2_naming_file_and_line() {
    let d = scratch("bad");
    let cal = shipped("thesis_robot.json");
    let c = p(&cal);
    let t = |name: &str, text: &str| write(&d, name, text);

    let f = t("word.csv", "x_m,y_m,z_m\n0,0,0.7\n0,abc,0.7\n");
    let e = bad(&["ik", "--calib", c, "--targets", p(&f)]);
    assert!(
        e.ends_with("word.csv:3: column `y_m`: `abc` is not a number"),
        "{e}"
    );
    let f = t("nan.csv", "x_m,y_m,z_m\n\n0,nan,0.7\n");
    let e = bad(&["ik", "--calib", c, "--targets", p(&f)]);
    assert!(
        e.contains("nan.csv:3: column `y_m`") && e.contains("not a finite number"),
        "{e}"
    );
    let f = t("fields.csv", "x_m,y_m,z_m\n0,0,0.7\n0,0\n");
    let e = bad(&["ik", "--calib", c, "--targets", p(&f)]);
    assert!(e.contains("fields.csv:3: expected 3 fields"), "{e}");
    let f = t("missing.csv", "x_m,y_m\n0,0\n");
    let e = bad(&["ik", "--calib", c, "--targets", p(&f)]);
    assert!(
        e.contains("missing.csv:1") && e.contains("missing column `z_"),
        "{e}"
    );
    let e = bad(&["ik", "--calib", c, "--targets", p(&d.join("none.csv"))]);
    assert!(e.contains("none.csv"), "{e}");

    // flags
    let e = bad(&["ik", "--calib", c, "--target", "0,0.7"]);
    assert!(e.contains("--target"), "{e}");
    let e = bad(&["ik", "--calib", c, "--target", "0,nan,0.7"]);
    assert!(e.contains("finite"), "{e}");
    let e = bad(&["ik", "--calib", c, "--target", "0,0,0.7", "--initial", "1,2,3"]);
    assert!(
        e.contains("--initial: expected 6 counts") && e.contains("found 3"),
        "{e}"
    );
    let e = bad(&[
        "ik",
        "--calib",
        c,
        "--target",
        "0,0,0.7",
        "--initial",
        "1,2,3,4,5,x",
    ]);
    assert!(e.contains("--initial"), "{e}");
    let f = t("ok.csv", "x_m,y_m,z_m\n0,0,0.7\n");
    bad(&["ik", "--calib", c, "--target", "0,0,0.7", "--targets", p(&f)]);
    bad(&["ik", "--calib", c]);
    bad(&["ik", "--calib", c, "--target", "0,0,0.7", "--format", "xml"]);

    // a bad calibration file: the message names the file and field
    let mut v = json(&std::fs::read_to_string(&cal).unwrap());
    v["sections"][0]["model"]["training_counts"] = serde_json::json!([]);
    let broken = t("broken.json", &v.to_string());
    let e = bad(&["ik", "--calib", p(&broken), "--target", "0,0,0.7"]);
    assert!(e.contains("broken.json") && e.contains("training_counts"), "{e}");
}
