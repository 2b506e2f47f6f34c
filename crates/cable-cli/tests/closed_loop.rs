//! Issue 16 end to end: `sim --plant` in one process (the simulated robot's truth is
//! `thesis_robot_selected.json`, its tracker on a TCP port), `goto --xyz --feedback` in
//! another with the model `thesis_robot.json`; the final TRUE tip is read from the
//! simulator's truth files and the plant. Also: a bad tracker line is refused naming the
//! line, and `register` recovers a known transform to within the noise.
// The boards run on pseudo-terminals: Unix only.
#![cfg(unix)]

mod common;

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

use common::{data, json, p, scratch, write, BIN};

struct Sim(Child);

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn plant_tip(counts: &[f64]) -> [f64; 3] {
    let path = data("calibration/thesis_robot_selected.json");
    let file = cable_io::CalibrationFile::load(&path).unwrap();
    let robot = Box::new(file.to_robot("plant").unwrap());
    let v = robot.tip(counts).unwrap();
    [v.x, v.y, v.z]
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn goto_feedback_closes_the_loop_through_the_tracker_of_another_process() {
    let d = scratch("goto-feedback");
    let truth = d.join("truth");
    let plant = data("calibration/thesis_robot_selected.json");
    let model = data("calibration/thesis_robot.json");
    let mut child = Command::new(BIN)
        .args(["sim", "--boards", "2", "--plant", p(&plant), "--truth", p(&truth)])
        .env("CABLE_STATE_DIR", d.join("state"))
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let _sim = Sim(child);
    let mut lines = Vec::new();
    for _ in 0..3 {
        let mut l = String::new();
        out.read_line(&mut l).unwrap();
        lines.push(l.trim().to_string());
    }
    let port0 = lines[0].strip_prefix("board 0 ").expect(&lines[0]).to_string();
    let port1 = lines[1].strip_prefix("board 1 ").expect(&lines[1]).to_string();
    let tracker = lines[2].strip_prefix("tracker ").expect(&lines[2]).to_string();
    assert!(tracker.starts_with("tcp://127.0.0.1:"), "{tracker}");
    // a reachable target: the plant's own tip at whole counts
    let target = plant_tip(&[0.0, 0.0, 0.0, 20.0, 20.0, 0.0]);
    let xyz = format!("{},{},{}", target[0], target[1], target[2]);
    // The built-in board's moves are about 5 counts (6 with coasting) and a goto stops
    // within 3 counts of its target: on this robot such moves land 5-12 mm from a target
    // (docs/tip-tracking.md, the benchmark); 12 mm is what they resolve reliably here.
    let tolerance_mm = 12.0;
    let o = Command::new(BIN)
        .args([
            "goto",
            "--port",
            &port0,
            "--port",
            &port1,
            "--calib",
            p(&model),
            "--xyz",
            &xyz,
            "--feedback",
            &tracker,
            "--tolerance-mm",
            "12",
            "--format",
            "json",
        ])
        .env("CABLE_STATE_DIR", d.join("state"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    let v = json(stdout.trim());
    for key in [
        "error_m",
        "tip_measured_m",
        "iterations",
        "reached",
        "position",
        "target_m",
        "tip_tolerance_m",
        "firmware",
        "position_error_counts",
    ] {
        assert!(v.get(key).is_some(), "{key} missing: {stdout}");
    }
    // the keys an open-loop goto prints too: the boards run (simulated) D.9
    assert_eq!(v["firmware"], serde_json::json!(["D.9", "D.9"]), "{stdout}");
    assert_eq!(
        v["position_error_counts"].as_array().map(Vec::len),
        Some(2),
        "{stdout}"
    );
    let reached = v["reached"].as_bool().unwrap();
    assert_eq!(o.status.success(), reached, "{stderr}");
    assert!(
        reached,
        "the loop should reach a 12 mm tolerance on the plant's own tip: {stdout}\n{stderr}"
    );
    let measured = v["error_m"].as_f64().unwrap();
    assert!(measured <= tolerance_mm * 1e-3, "{stdout}");
    assert!(v["iterations"].as_u64().unwrap() >= 1, "{stdout}");
    // the truth: the plant's tip at the boards' true positions once they are at rest
    std::thread::sleep(std::time::Duration::from_millis(300));
    let mut counts = Vec::new();
    for b in 0..2 {
        let t: Vec<f64> = std::fs::read_to_string(truth.join(format!("board{b}.txt")))
            .unwrap()
            .split_whitespace()
            .take(3)
            .map(|x| x.parse().unwrap())
            .collect();
        counts.extend(t);
    }
    let positions: Vec<f64> = v["position"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|b| b.as_array().unwrap().iter().map(|c| c.as_f64().unwrap()))
        .collect();
    assert_eq!(positions, counts, "the host's positions are the true ones");
    let true_error = distance(plant_tip(&counts), target);
    // The filtered measurement averages 8 samples of 0.5 mm per axis: its error is below
    // 3 sigma of the mean, 3 x 0.5 / sqrt(8) x sqrt(3) = 0.92 mm, beyond the tolerance.
    assert!(
        true_error <= tolerance_mm * 1e-3 + 0.92e-3,
        "true error {:.2} mm, measured {:.2} mm",
        true_error * 1e3,
        measured * 1e3
    );
    // and the model alone is far off here: the loop did the work
    let model_error = v["tip_error_m"].as_f64().unwrap();
    assert!(model_error > true_error, "{stdout}");
}

#[test]
fn a_bad_tracker_line_is_refused_naming_the_line() {
    let d = scratch("bad-line");
    let mut text = String::new();
    text += "{\"t_s\": 0.0, \"tip_m\": [0.05, 0.02, 0.75]}\n";
    text += "{\"t_s\": 0.025, \"tip_m\": [0.05, 0.02, 0.75]}\n";
    text += "{\"t_s\": 0.05, \"tip_m\": [0.05, \"0.02\", 0.75]}\n";
    let feed = write(&d, "feed.jsonl", &text);
    let model = data("calibration/thesis_robot.json");
    let args = [
        "goto",
        "--calib",
        p(&model),
        "--xyz",
        "0.05,0.02,0.75",
        "--feedback",
        p(&feed),
    ];
    let o = Command::new(BIN)
        .args(args)
        .env("CABLE_STATE_DIR", d.join("state"))
        .output()
        .unwrap();
    // exit status 2 (bad input), the last line of stderr the error (a note about the
    // built-in boards comes before it)
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
    assert!(!err.contains("panicked"), "{err}");
    let e = err.trim_end().lines().last().unwrap_or_default();
    assert!(
        e.starts_with("error: ") && e.contains("feed.jsonl: line 3") && e.contains("`tip_m`"),
        "{e}"
    );
    assert!(String::from_utf8_lossy(&o.stdout).is_empty());
}

#[test]
fn register_recovers_a_known_transform_to_within_the_noise() {
    use cable_core::nalgebra::{Rotation3, Unit, Vector3};
    let d = scratch("register");
    let r = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(0.2, 0.9, -0.4)), 0.7);
    let t = Vector3::new(0.30, -0.12, 0.05);
    let sigma = 0.5e-3;
    // 30 points over a 0.2 m cube, the base points exact, the tracker's with 0.5 mm noise
    // per axis (a deterministic generator: the test's result does not depend on chance)
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut uniform = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut csv = String::from("tracker_x_m,tracker_y_m,tracker_z_m,base_x_m,base_y_m,base_z_m\n");
    for _ in 0..30 {
        let b = Vector3::new(
            uniform() * 0.2 - 0.1,
            uniform() * 0.2 - 0.1,
            0.6 + uniform() * 0.2,
        );
        let mut a = r.inverse() * (b - t);
        for k in 0..3 {
            // a sum of 12 uniforms: close to a normal of standard deviation 1
            let n: f64 = (0..12).map(|_| uniform()).sum::<f64>() - 6.0;
            a[k] += sigma * n;
        }
        csv += &format!("{},{},{},{},{},{}\n", a.x, a.y, a.z, b.x, b.y, b.z);
    }
    let points = write(&d, "points.csv", &csv);
    let out = d.join("reg.json");
    let o = Command::new(BIN)
        .args(["register", p(&points), "--out", p(&out), "--format", "json"])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v = json(String::from_utf8_lossy(&o.stdout).trim());
    let file = json(&std::fs::read_to_string(&out).unwrap());
    assert_eq!(v, file);
    let rot = &v["rotation"];
    let fitted = cable_core::nalgebra::Matrix3::from_fn(|i, j| rot[i][j].as_f64().unwrap());
    let angle = Rotation3::from_matrix_unchecked(fitted * r.matrix().transpose()).angle();
    // the noise over 30 points 0.2 m apart moves the rotation by about
    // 0.5 mm / (0.06 m x sqrt(30)) = 1.5 mrad: 5 mrad is beyond three such
    assert!(angle < 5e-3, "rotation off by {angle} rad");
    let tt: Vec<f64> = (0..3).map(|k| v["translation_m"][k].as_f64().unwrap()).collect();
    let dt = (Vector3::new(tt[0], tt[1], tt[2]) - t).norm();
    assert!(dt < 3e-3, "translation off by {dt} m");
    // the residual is the noise: sqrt(3) sigma per point, less the 6 fitted parameters
    let rms = v["rms_residual_m"].as_f64().unwrap();
    assert!(
        rms > 0.5 * sigma * 3f64.sqrt() && rms < 1.5 * sigma * 3f64.sqrt(),
        "rms {rms}"
    );
    assert_eq!(v["points"], 30);
}
