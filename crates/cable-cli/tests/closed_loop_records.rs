//! Issue 16, the records of the closed loop through the real CLI: `--samples-out` of
//! `goto --feedback` and `trace` read back by `fit-robot` (and kept on Ctrl-C), `trace`'s
//! per-waypoint records against the plant's truth and its bad path files, and a TCP
//! tracker that falls silent mid-loop. The simulated robot's truth is
//! `thesis_robot_selected.json`, the host's model `thesis_robot.json`.
// The tests signal processes with kill -INT: Unix only.
#![cfg(unix)]

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use cable_io::tip_samples::TipSamples;
use common::tracker::{fixed_tip_tracker, Guard};
use common::{bad, data, json, p, scratch, write, BIN};

fn tip_of(calibration: &str, counts: &[f64]) -> [f64; 3] {
    let file = cable_io::CalibrationFile::load(&data(calibration)).unwrap();
    let robot = Box::new(file.to_robot(calibration).unwrap());
    let v = robot.tip(counts).unwrap();
    [v.x, v.y, v.z]
}

fn plant_tip(counts: &[f64]) -> [f64; 3] {
    tip_of("calibration/thesis_robot_selected.json", counts)
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn xyz(t: [f64; 3]) -> String {
    format!("{},{},{}", t[0], t[1], t[2])
}

/// The variance of the filtered measurement of the default simulated tracker: 8 samples,
/// each with cov_m2 = (0.5 mm)^2 I, weighted by their inverses: (0.5 mm)^2 / 8.
const FILTERED_VARIANCE_M2: f64 = 0.25e-6 / 8.0;

/// Three sigma of the filtered measurement's distance error: 3 x 0.5 mm / sqrt(8) x
/// sqrt(3) = 0.92 mm (as in tests/closed_loop.rs).
const MEASUREMENT_MARGIN_M: f64 = 0.92e-3;

/// `goto --feedback sim` on the built-in boards with the plant; JSON on stdout.
fn goto_sim(dir: &std::path::Path, target: [f64; 3], extra: &[&str]) -> Output {
    let plant = data("calibration/thesis_robot_selected.json");
    let model = data("calibration/thesis_robot.json");
    let target = xyz(target);
    let mut args = vec![
        "goto",
        "--calib",
        p(&model),
        "--plant",
        p(&plant),
        "--xyz",
        &target,
        "--feedback",
        "sim",
        "--format",
        "json",
    ];
    args.extend_from_slice(extra);
    Command::new(BIN)
        .args(&args)
        .env("CABLE_STATE_DIR", dir.join("state"))
        .output()
        .unwrap()
}

fn flat_positions(v: &serde_json::Value) -> Vec<f64> {
    v["position"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|b| b.as_array().unwrap().iter().map(|c| c.as_f64().unwrap()))
        .collect()
}

fn leftovers(dir: &std::path::Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("cable-tmp"))
        .collect()
}

#[test]
fn goto_feedback_samples_out_appends_every_measurement_and_fit_robot_reads_them() {
    let d = scratch("samples-out");
    let samples = d.join("samples.csv");
    let targets = [
        plant_tip(&[0.0, 0.0, 0.0, 20.0, 20.0, 0.0]),
        plant_tip(&[10.0, 0.0, 0.0, 0.0, 25.0, 10.0]),
    ];
    let mut rows = 0;
    let mut previous: Option<TipSamples> = None;
    for target in targets {
        let o = goto_sim(
            &d,
            target,
            &[
                "--tolerance-mm",
                "3",
                "--max-moves",
                "8",
                "--samples-out",
                p(&samples),
            ],
        );
        let stdout = String::from_utf8_lossy(&o.stdout);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(!stdout.trim().is_empty(), "no report: {stderr}");
        let v = json(stdout.trim());
        // the outcome keys: the process's status agrees with them
        let outcome = v["outcome"].as_str().unwrap().to_string();
        assert_eq!(o.status.success(), outcome == "reached", "{stdout}\n{stderr}");
        assert_eq!(v["reached"].as_bool().unwrap(), outcome == "reached");
        assert!(!v["message"].as_str().unwrap().is_empty());
        // one measurement before any move and one after each: iterations + 1 rows
        let iterations = v["iterations"].as_u64().unwrap() as usize;
        let s = TipSamples::read(&samples).unwrap();
        assert_eq!(s.len(), rows + iterations + 1, "{stderr}");
        assert_eq!(s.channels(), 6);
        // the file's earlier rows are the previous run's, unchanged
        if let Some(prev) = &previous {
            assert_eq!(s.counts[..prev.len()], prev.counts[..]);
            assert_eq!(s.tips_m[..prev.len()], prev.tips_m[..]);
        }
        // the new rows are the loop's history, as it reported each measurement on stderr
        // (`measured ... at [c1, ..., c6]`)
        let history: Vec<Vec<f64>> = stderr
            .lines()
            .filter(|l| l.starts_with("measured"))
            .map(|l| {
                let list = l.rsplit_once(" at [").unwrap().1.trim_end_matches(']');
                list.split(", ").map(|c| c.parse().unwrap()).collect()
            })
            .collect();
        assert_eq!(s.counts[rows..], history[..], "{stderr}");
        // the last row is where the robot ended, its tip the final measurement
        assert_eq!(s.counts.last().unwrap(), &flat_positions(&v), "{stdout}");
        let measured: Vec<f64> = (0..3).map(|k| v["tip_measured_m"][k].as_f64().unwrap()).collect();
        assert_eq!(s.tips_m.last().unwrap().to_vec(), measured);
        // every row measured by the sim tracker (cov_m2 on every sample) has the
        // covariance of the weighted mean of 8 samples
        let cov = s.covariances_m2.as_ref().expect("covariance columns");
        for c in cov {
            for (i, row) in c.iter().enumerate() {
                for (j, x) in row.iter().enumerate() {
                    let want = if i == j { FILTERED_VARIANCE_M2 } else { 0.0 };
                    assert!((x - want).abs() <= 1e-9 * FILTERED_VARIANCE_M2, "{c:?}");
                }
            }
        }
        // and the measured tips are the plant's at those counts, within the noise
        for (counts, tip) in s.counts.iter().zip(&s.tips_m) {
            assert!(distance(plant_tip(counts), *tip) < MEASUREMENT_MARGIN_M);
        }
        rows = s.len();
        previous = Some(s);
    }
    assert!(leftovers(&d).is_empty(), "{:?}", leftovers(&d));
    // the round trip: fit-robot reads the file (every row, the covariances)
    let model = data("calibration/thesis_robot.json");
    let out = d.join("robot.json");
    let o = Command::new(BIN)
        .args([
            "fit-robot",
            "--calib",
            p(&model),
            p(&samples),
            "--out",
            p(&out),
            "--folds",
            "0",
            "--format",
            "json",
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    if o.status.success() {
        let v = json(String::from_utf8_lossy(&o.stdout).trim());
        assert_eq!(v["samples"].as_u64(), Some(rows as u64), "{v}");
        assert!(out.exists());
    } else {
        // The fit itself can fail on a dozen closed-loop samples (cable-calib's robot_fit:
        // e.g. "the corrected calibration: section `distal`: model.count_range: channel 1
        // range is invalid"); the file must still have been read whole: no CSV error,
        // which names a line of it (`samples.csv:LINE: ...`).
        let file = format!("error: {}:", p(&samples));
        let csv_error = stderr.lines().any(|l| {
            l.strip_prefix(&file)
                .is_some_and(|rest| rest.starts_with(|c: char| c.is_ascii_digit()))
        });
        assert!(!csv_error, "{stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        assert!(!out.exists());
    }
}

#[test]
fn samples_out_refuses_another_file_and_an_input_before_moving() {
    let d = scratch("samples-out-refused");
    let target = plant_tip(&[0.0, 0.0, 0.0, 20.0, 20.0, 0.0]);
    let notes = write(&d, "notes.csv", "a,b\n1,2\n");
    let o = goto_sim(&d, target, &["--samples-out", p(&notes)]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("notes.csv") && e.contains("not a tip-samples file"),
        "{e}"
    );
    assert!(!e.contains("measured"), "nothing moved or was measured: {e}");
    assert_eq!(std::fs::read_to_string(&notes).unwrap(), "a,b\n1,2\n");
    let model = data("calibration/thesis_robot.json");
    let o = goto_sim(&d, target, &["--samples-out", p(&model)]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("the output is the input"), "{e}");
    // without --feedback it means nothing
    let e = bad(&["goto", "--xyz", "0,0,0.7", "--samples-out", p(&d.join("s.csv"))]);
    assert!(e.contains("--samples-out") && e.contains("--feedback"), "{e}");
}

#[test]
fn ctrl_c_during_the_loop_keeps_the_measurements_made_whole() {
    let d = scratch("samples-ctrl-c");
    let samples = d.join("samples.csv");
    let plant = data("calibration/thesis_robot_selected.json");
    let model = data("calibration/thesis_robot.json");
    // far from the start: the loop makes several moves
    let target = xyz(plant_tip(&[0.0, 30.0, 0.0, 30.0, 0.0, 30.0]));
    let mut child = Command::new(BIN)
        .args([
            "goto",
            "--calib",
            p(&model),
            "--plant",
            p(&plant),
            "--xyz",
            &target,
            "--feedback",
            "sim",
            "--tolerance-mm",
            "0.1",
            "--format",
            "json",
            "--samples-out",
            p(&samples),
        ])
        .env("CABLE_STATE_DIR", d.join("state"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut seen = String::new();
    let mut measured = 0;
    while measured < 2 {
        let mut l = String::new();
        assert!(err.read_line(&mut l).unwrap() > 0, "ended early: {seen}");
        measured += usize::from(l.starts_with("measured"));
        seen += &l;
    }
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut err, &mut rest).unwrap();
    let status = child.wait().unwrap();
    let all = seen + &rest;
    // the goto was cancelled: it did not reach its target (status 1, as an open-loop goto)
    assert_eq!(status.code(), Some(1), "{all}");
    assert!(!all.contains("panicked"), "{all}");
    // every measurement reported before the interrupt is in the file, which is whole
    let reported = all.lines().filter(|l| l.starts_with("measured")).count();
    let s = TipSamples::read(&samples).unwrap_or_else(|e| panic!("{e}\n{all}"));
    assert_eq!(s.len(), reported, "{all}");
    assert!(s.len() >= 2);
    assert!(
        all.contains(&format!("{reported} tip sample(s) appended")),
        "{all}"
    );
    assert!(leftovers(&d).is_empty(), "{:?}", leftovers(&d));
}

// ---------------------------------------------------------------------------------------
// trace

#[test]
fn trace_records_each_waypoint_and_a_reached_one_is_within_tolerance_of_the_truth() {
    let d = scratch("trace");
    let plant = data("calibration/thesis_robot_selected.json");
    let model = data("calibration/thesis_robot.json");
    let waypoints = [
        plant_tip(&[0.0, 0.0, 0.0, 20.0, 20.0, 0.0]),
        plant_tip(&[0.0, 0.0, 0.0, 10.0, 25.0, 5.0]),
    ];
    let mut csv = String::from("t_s,x_m,y_m,z_m\n");
    for (i, w) in waypoints.iter().enumerate() {
        csv += &format!("{},{},{},{}\n", i, w[0], w[1], w[2]);
    }
    let path = write(&d, "path.csv", &csv);
    let samples = d.join("samples.csv");
    // on boards running cable-fw (count-exact moves), as the closed loop is meant to run
    let tolerance_mm = 4.0;
    let o = Command::new(BIN)
        .args([
            "trace",
            "--sim-firmware",
            "cable-fw",
            "--calib",
            p(&model),
            "--plant",
            p(&plant),
            "--feedback",
            "sim",
            "--path",
            p(&path),
            "--tolerance-mm",
            "4",
            "--max-moves",
            "12",
            "--samples-out",
            p(&samples),
        ])
        .env("CABLE_STATE_DIR", d.join("state"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(
        lines[0],
        "t_s,x_m,y_m,z_m,reached,iterations,error_m,tip_measured_x_m,tip_measured_y_m,tip_measured_z_m"
    );
    assert_eq!(lines.len(), 1 + waypoints.len(), "{stdout}\n{stderr}");
    let s = TipSamples::read(&samples).unwrap();
    let mut row = 0;
    let mut reached_any = false;
    let mut missed = 0;
    for (i, (line, w)) in lines[1..].iter().zip(&waypoints).enumerate() {
        let f: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        assert_eq!(f.len(), 10, "{line}");
        assert_eq!(f[0], i as f64);
        assert_eq!([f[1], f[2], f[3]], *w, "the waypoint as given");
        let reached = f[4] == 1.0;
        let iterations = f[5] as usize;
        let error_m = f[6];
        let measured = [f[7], f[8], f[9]];
        // the error recorded is the measured tip's distance from the waypoint
        assert!((error_m - distance(measured, *w)).abs() < 1e-12, "{line}");
        assert_eq!(reached, error_m <= tolerance_mm * 1e-3, "{line}");
        // the waypoint's measurements are the next iterations + 1 rows of the samples; the
        // last is where it ended, at the measured tip recorded
        row += iterations + 1;
        let end = &s.counts[row - 1];
        assert_eq!(s.tips_m[row - 1], measured, "{line}");
        let true_error = distance(plant_tip(end), *w);
        if reached {
            reached_any = true;
            assert!(
                true_error <= tolerance_mm * 1e-3 + MEASUREMENT_MARGIN_M,
                "waypoint {i}: true error {:.2} mm, measured {:.2} mm",
                true_error * 1e3,
                error_m * 1e3
            );
        } else {
            missed += 1;
        }
    }
    assert_eq!(row, s.len(), "every measurement is in the samples, no more");
    assert!(reached_any, "{stdout}\n{stderr}");
    assert_eq!(o.status.success(), missed == 0, "{stderr}");
}

#[test]
fn trace_names_the_bad_row_and_column_of_its_path() {
    let d = scratch("trace-bad");
    let model = data("calibration/thesis_robot.json");
    let cases = [
        (
            "t_s,x_m,y_m,z_m\n0,0.01,0,0.7\n1,0.02,abc,0.7\n",
            "path.csv:3: column `y_m`: `abc` is not a number",
        ),
        ("t_s,x_m,y_m\n0,0.01,0\n", "path.csv:1: missing column `z_m`"),
        (
            "t_s,x_m,y_m,z_m\n0,0.01,0,0.7\n1,0.02,0\n",
            "path.csv:3: expected 4 fields as in the header, found 3",
        ),
        (
            "t_s,x_m,y_m,z_m\n1,0.01,0,0.7\n0,0.02,0,0.7\n",
            "path.csv:3: column `t_s`: 0 is before the previous waypoint's 1",
        ),
        (
            "t_s,x_m,y_m,z_m\n0,0.01,inf,0.7\n",
            "path.csv:2: column `y_m`: `inf` is not a finite number",
        ),
    ];
    for (text, want) in cases {
        let path = write(&d, "path.csv", text);
        let e = bad(&[
            "trace",
            "--calib",
            p(&model),
            "--feedback",
            "sim",
            "--path",
            p(&path),
        ]);
        assert!(e.ends_with(want), "{text:?}: {e}");
    }
    let e = bad(&[
        "trace",
        "--calib",
        p(&model),
        "--feedback",
        "sim",
        "--path",
        p(&d.join("missing.csv")),
    ]);
    assert!(e.contains("missing.csv"), "{e}");
}

// ---------------------------------------------------------------------------------------
// a tracker that falls silent

#[test]
fn a_tcp_tracker_that_falls_silent_ends_the_loop_with_tracker_silent() {
    let d = scratch("silent");
    let model = data("calibration/thesis_robot.json");
    let samples = d.join("samples.csv");
    // the built-in boards start at zero counts, where the model's tip is; the tracker
    // reports exactly that, and the target is the model's tip elsewhere: the loop moves
    let start = tip_of("calibration/thesis_robot.json", &[0.0; 6]);
    let target = xyz(tip_of(
        "calibration/thesis_robot.json",
        &[0.0, 0.0, 0.0, 20.0, 20.0, 0.0],
    ));
    let quiet = Arc::new(AtomicBool::new(false));
    let done = Arc::new(AtomicBool::new(false));
    let port = fixed_tip_tracker(start, Arc::clone(&quiet), Arc::clone(&done));
    let source = format!("tcp://127.0.0.1:{port}");
    let mut child = Command::new(BIN)
        .args([
            "goto",
            "--calib",
            p(&model),
            "--xyz",
            &target,
            "--feedback",
            &source,
            "--tracker-timeout",
            "1",
            "--format",
            "json",
            "--samples-out",
            p(&samples),
        ])
        .env("CABLE_STATE_DIR", d.join("state"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut out = child.stdout.take().unwrap();
    let mut guard = Guard(child, Arc::clone(&done));
    let mut seen = String::new();
    loop {
        let mut l = String::new();
        assert!(err.read_line(&mut l).unwrap() > 0, "ended early: {seen}");
        seen += &l;
        if l.starts_with("measured") {
            break;
        }
    }
    // the first measurement is made: the tracker stops sending, the connection stays
    quiet.store(true, Ordering::Release);
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = guard.0.try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the loop hangs on a silent tracker: {seen}"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut err, &mut rest).unwrap();
    let mut stdout = String::new();
    std::io::Read::read_to_string(&mut out, &mut stdout).unwrap();
    let all = seen + &rest;
    assert_eq!(status.code(), Some(1), "{all}");
    let v = json(stdout.trim());
    assert_eq!(v["outcome"], "tracker_silent", "{stdout}");
    assert_eq!(v["reached"], false);
    assert!(
        v["message"].as_str().unwrap().starts_with("tracker silent"),
        "{stdout}"
    );
    assert_eq!(v["iterations"], 1, "one move, then nothing measured: {stdout}");
    // the report keeps the last measurement: the tracker's tip
    let measured: Vec<f64> = (0..3).map(|k| v["tip_measured_m"][k].as_f64().unwrap()).collect();
    assert!(distance([measured[0], measured[1], measured[2]], start) < 1e-12);
    let last = all.trim_end().lines().last().unwrap_or_default();
    assert!(
        last.starts_with("error: ") && last.contains("tracker silent"),
        "{all}"
    );
    // the one measurement made is kept, at the counts it was made at (zero)
    let s = TipSamples::read(&samples).unwrap();
    assert_eq!(s.len(), 1);
    assert_eq!(s.counts[0], vec![0.0; 6]);
    assert!(
        s.covariances_m2.is_none(),
        "identical samples: no scatter, no covariance"
    );
}
