//! End-to-end tests of the live commands: each runs the built `cable-cli` against
//! simulated boards (built-in ones, or those of a `cable-cli sim` process through
//! `--port`) and checks the interface contract of issue 4: flags, JSON keys, CSV columns,
//! exit statuses. Each takes a few seconds of real time.
// The `cable-cli sim` boards run on pseudo-terminals, which only Unix systems have.
#![cfg(unix)]

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};

use serde_json::Value;

mod common;
use common::{scratch, BIN};

/// The command with a private session store and no CABLE_PORT from the environment.
fn cli(dir: &Path, args: &[&str]) -> Command {
    let mut c = Command::new(BIN);
    c.args(args)
        .env_remove("CABLE_PORT")
        .env("CABLE_STATE_DIR", dir.join("state"))
        .stdin(Stdio::null());
    c
}

fn run(dir: &Path, args: &[&str]) -> Output {
    cli(dir, args).output().expect("run cable-cli")
}

fn text(b: &[u8]) -> String {
    String::from_utf8(b.to_vec()).unwrap()
}

/// Runs and expects success; returns stdout.
fn ok(dir: &Path, args: &[&str]) -> String {
    let o = run(dir, args);
    assert!(o.status.success(), "{args:?} failed: {}", text(&o.stderr));
    text(&o.stdout)
}

fn json(line: &str) -> Value {
    serde_json::from_str(line).unwrap_or_else(|e| panic!("not JSON ({e}): {line}"))
}

/// A `cable-cli sim` process and the paths it printed; killed when dropped.
struct Sim {
    child: Child,
    paths: Vec<String>,
}

impl Sim {
    fn start(dir: &Path, boards: usize, duration: &str) -> Sim {
        let n = boards.to_string();
        let mut child = cli(dir, &["sim", "--boards", &n, "--duration", duration])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("start cable-cli sim");
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        let paths = (0..boards)
            .map(|i| {
                let line = lines.next().expect("a board line").unwrap();
                let f: Vec<&str> = line.split(' ').collect();
                assert_eq!(f.len(), 3, "{line}");
                assert_eq!((f[0], f[1]), ("board", i.to_string().as_str()), "{line}");
                f[2].to_string()
            })
            .collect();
        Sim { child, paths }
    }
}

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[test]
fn sim_prints_one_board_line_per_board_with_existing_paths() {
    let d = scratch("sim");
    let mut sim = Sim::start(&d, 2, "2");
    assert_eq!(sim.paths.len(), 2);
    for p in &sim.paths {
        assert!(Path::new(p).exists(), "{p} does not exist");
    }
    assert_ne!(sim.paths[0], sim.paths[1]);
    let status = sim.child.wait().unwrap();
    assert!(status.success(), "sim ended with {status}");
}

#[test]
fn monitor_jsonl_has_the_contract_keys() {
    let d = scratch("monitor");
    let o = run(&d, &["monitor", "--format", "jsonl", "--duration", "1.5"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("built-in simulated"),
        "{}",
        text(&o.stderr)
    );
    let out = text(&o.stdout);
    let lines: Vec<&str> = out.lines().collect();
    // About 120 lines/s after the half second an Uno is silent after its port opens.
    assert!(lines.len() > 50, "{} lines", lines.len());
    let mut last_t = 0.0;
    for l in lines {
        let v = json(l);
        let obj = v.as_object().unwrap();
        for k in obj.keys() {
            assert!(
                ["t", "board", "counts", "position", "tip"].contains(&k.as_str()),
                "{l}"
            );
        }
        let t = v["t"].as_f64().unwrap();
        assert!(t >= last_t, "{l}");
        last_t = t;
        assert_eq!(v["board"], 0, "{l}");
        assert_eq!(v["counts"].as_array().unwrap().len(), 3, "{l}");
        assert_eq!(v["position"].as_array().unwrap().len(), 3, "{l}");
        // The built-in board follows a calibration: the tip is there, in metres.
        let tip: Vec<f64> = v["tip"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(tip.len(), 3, "{l}");
        assert!(tip[2] > 0.2 && tip[2] < 0.5, "{l}");
    }
}

#[test]
fn goto_reaches_a_target_and_refuses_one_beyond_the_limits() {
    let d = scratch("goto");
    let out = ok(&d, &["goto", "--target", "40,0,20", "--format", "json"]);
    let v = json(out.trim());
    assert_eq!(v["reached"], true, "{v}");
    let pos: Vec<i64> = v["position"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_i64().unwrap())
        .collect();
    let tol: Vec<i64> = v["tolerance"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_i64().unwrap())
        .collect();
    for (i, target) in [40, 0, 20].into_iter().enumerate() {
        assert!((pos[i] - target).abs() <= tol[i], "{v}");
    }
    assert!(v["moves"].as_u64().unwrap() >= 2, "{v}");
    assert_eq!(v["tip"].as_array().unwrap().len(), 3, "{v}");

    // The built-in board's calibration covers counts 0..100: refused, nothing sent.
    let o = run(&d, &["goto", "--target", "500,0,0"]);
    assert!(!o.status.success());
    let e = text(&o.stderr);
    assert!(
        e.contains("outside the calibrated range") && e.contains("force"),
        "{e}"
    );
}

#[test]
fn record_writes_the_contract_columns() {
    let d = scratch("record");
    let f = d.join("rec.csv");
    ok(&d, &["record", "--out", f.to_str().unwrap(), "--duration", "1.5"]);
    let csv = std::fs::read_to_string(&f).unwrap();
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("t_s,board,c1,c2,c3,p1,p2,p3,x_m,y_m,z_m"));
    let rows: Vec<&str> = lines.collect();
    assert!(rows.len() > 50, "{} rows", rows.len());
    for r in rows {
        let f: Vec<&str> = r.split(',').collect();
        assert_eq!(f.len(), 11, "{r}");
        f[0].parse::<f64>().unwrap();
        assert_eq!(f[1], "0");
        for x in &f[2..8] {
            x.parse::<i64>().unwrap();
        }
    }
}

#[test]
fn send_runs_raw_commands() {
    let d = scratch("send");
    let out = ok(&d, &["send", "zz7"]);
    assert!(out.contains("sent zz7 (3 commands)"), "{out}");
    // '7' is a user's reset: positions are re-zeroed.
    assert!(out.contains("position [0, 0, 0]"), "{out}");
}

/// Issue 12: a session state file holding garbage is bad input (exit 2), naming the
/// file, not a failure of the robot (exit 1).
#[test]
fn corrupt_state_file_exits_2() {
    let d = scratch("corrupt-state");
    let sim = Sim::start(&d, 1, "20");
    let port = sim.paths[0].as_str();
    ok(&d, &["send", "--port", port, "z"]);
    let mut files = 0;
    for entry in std::fs::read_dir(d.join("state")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "json") {
            std::fs::write(&path, b"\x00garbage{{{").unwrap();
            files += 1;
        }
    }
    assert!(files >= 1, "send saved no state file");
    let o = run(&d, &["send", "--port", port, "z"]);
    let e = text(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("session state file") && e.contains("not valid"), "{e}");
}

#[test]
fn demo_runs_to_its_summary() {
    let d = scratch("demo");
    let out = ok(&d, &["demo"]);
    assert!(out.contains("SIMULATED"), "{out}");
    let last = out.lines().last().unwrap();
    assert!(last.starts_with("demo: 4/4 poses reached"), "{last}");
}

#[test]
fn bad_input_exits_2_with_one_line() {
    let d = scratch("bad");
    let o = run(&d, &["goto", "--target", "1,2"]);
    assert_eq!(o.status.code(), Some(2));
    let e = text(&o.stderr);
    let first = e.lines().next().unwrap();
    assert!(
        first.starts_with("error:") && first.contains("--target") && first.contains("three"),
        "{e}"
    );

    for (args, needle) in [
        (&["send", "zq"][..], "'q' at position 1"),
        (&["send", ""], "empty"),
        (&["send", "--board", "3", "z"], "--board 3"),
        (&["teleop"], "terminal"),
    ] {
        let o = run(&d, args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", text(&o.stderr));
        let e = text(&o.stderr);
        let errors: Vec<&str> = e.lines().filter(|l| l.starts_with("error:")).collect();
        assert_eq!(errors.len(), 1, "{args:?}: {e}");
        assert!(errors[0].contains(needle), "{args:?}: {e}");
    }
    // The unknown byte is caught before anything is opened: the message is all there is.
    assert_eq!(text(&run(&d, &["send", "zq"]).stderr).lines().count(), 1);
    let o = run(&d, &["goto", "--port", "/nonexistent/tty", "--target", "0,0,0"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o.stderr).contains("does not exist"), "{}", text(&o.stderr));
}

#[test]
fn separate_invocations_continue_positions_through_the_session() {
    let d = scratch("session");
    let sim = Sim::start(&d, 1, "20");
    let port = sim.paths[0].as_str();
    ok(&d, &["send", "--port", port, "zz"]);
    // The board resets when monitor opens its port: the saved positions carry across.
    let o = run(
        &d,
        &["monitor", "--port", port, "--format", "jsonl", "--duration", "1"],
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains("carried across as offsets"),
        "{}",
        text(&o.stderr)
    );
    let out = text(&o.stdout);
    let v = json(out.lines().last().unwrap());
    let p1 = v["position"][0].as_i64().unwrap();
    assert!(
        (8..=15).contains(&p1),
        "two moves of about 5 counts (and 1 of coasting), then {v}"
    );
    assert_eq!(v["counts"][0], 0, "the counters restarted at zero: {v}");
    assert!(v.get("tip").is_none(), "no calibration, no tip: {v}");
    // goto continues from there: back to zero takes unwinding moves.
    let v = json(
        ok(
            &d,
            &["goto", "--port", port, "--target", "0,0,0", "--format", "json"],
        )
        .trim(),
    );
    assert_eq!(v["reached"], true, "{v}");
    assert!(v["moves"].as_u64().unwrap() >= 1, "{v}");
}

#[test]
fn record_is_complete_when_the_device_vanishes() {
    let d = scratch("vanish");
    let sim = Sim::start(&d, 1, "2");
    let f = d.join("rec.csv");
    let o = run(
        &d,
        &["record", "--port", &sim.paths[0], "--out", f.to_str().unwrap()],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o.stderr));
    assert!(text(&o.stderr).contains("vanished"), "{}", text(&o.stderr));
    let csv = std::fs::read_to_string(&f).unwrap();
    assert!(csv.ends_with('\n'));
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("t_s,board,c1,c2,c3,p1,p2,p3"));
    let rows: Vec<&str> = lines.collect();
    assert!(rows.len() > 20, "{} rows", rows.len());
    assert!(rows.iter().all(|r| r.split(',').count() == 8), "{csv}");
}

#[test]
fn ports_and_help_work() {
    let d = scratch("ports");
    let o = run(&d, &["ports"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    for cmd in [
        "ports", "sim", "monitor", "send", "goto", "record", "teleop", "demo",
    ] {
        let out = ok(&d, &[cmd, "--help"]);
        assert!(out.contains("Usage: cable-cli"), "{cmd}: {out}");
    }
    assert!(ok(&d, &["goto", "--help"]).contains("CABLE_PORT"));
}

#[cfg(unix)]
#[test]
fn record_ends_with_a_complete_file_on_ctrl_c() {
    let d = scratch("ctrlc");
    let f = d.join("rec.csv");
    let child = cli(&d, &["record", "--out", f.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
    while std::fs::read_to_string(&f).map_or(0, |s| s.lines().count()) < 20 {
        assert!(std::time::Instant::now() < deadline, "no samples recorded");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let pid = child.id().to_string();
    assert!(Command::new("kill")
        .args(["-INT", &pid])
        .status()
        .unwrap()
        .success());
    let o = child.wait_with_output().unwrap();
    assert!(
        o.status.success(),
        "Ctrl-C ends a recording normally: {}",
        text(&o.stderr)
    );
    assert!(text(&o.stderr).contains("recorded"), "{}", text(&o.stderr));
    let csv = std::fs::read_to_string(&f).unwrap();
    assert!(csv.ends_with('\n'));
    assert!(csv.lines().skip(1).all(|r| r.split(',').count() == 11), "{csv}");
}

/// A Cartesian goto end to end: IK on the shipped calibration, then the simulated boards
/// move to the rounded solution. The achieved tip is the model's tip at the tracked
/// positions. With 200 ms moves of about 5 counts the tendons stop within a few counts of
/// the solution, which near this target can leave the tip tens of millimetres away (the
/// move size, not the model: issue 15): `reached` then says false and the exit is 1, with
/// the distance named. Either way the report holds what happened.
#[test]
fn goto_xyz_solves_and_moves_the_simulated_cable() {
    let dir = scratch("goto_xyz");
    let calib = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/calibration/thesis_robot.json");
    let calib = calib.to_str().unwrap();
    let args = [
        "goto",
        "--xyz",
        "0.05,0.02,0.75",
        "--calib",
        calib,
        "--format",
        "json",
    ];
    let o = run(&dir, &args);
    let out = text(&o.stdout);
    let err = text(&o.stderr);
    assert!(!err.contains("panicked"), "{err}");
    let v = json(out.lines().last().unwrap());
    assert!(v["moves"].as_u64().unwrap() > 0, "{v}");
    assert_eq!(v["ik_converged"], true, "{v}");
    assert!(v["ik_residual_m"].as_f64().unwrap() < 1e-4, "{v}");
    // the plan (IK rounded to whole counts) is close to the target
    let planned: Vec<f64> = v["planned_tip_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let d = ((planned[0] - 0.05).powi(2) + (planned[1] - 0.02).powi(2) + (planned[2] - 0.75).powi(2)).sqrt();
    assert!(d < 0.01, "{d}");
    // counts stay inside the limits: non-negative
    for board in v["target_counts"].as_array().unwrap() {
        for c in board.as_array().unwrap() {
            assert!(c.as_i64().unwrap() >= 0);
        }
    }
    let e = v["tip_error_m"].as_f64().unwrap();
    let tol = v["tip_tolerance_m"].as_f64().unwrap();
    // reached means within the stated tolerance in metres (default at most 10 mm), and
    // only then is the exit 0; otherwise the message names the distance
    assert!(tol > 0.0 && tol <= 0.010, "{v}");
    assert!(e.is_finite(), "{v}");
    let reached = v["reached"].as_bool().unwrap();
    assert_eq!(reached, o.status.success(), "{v} {err}");
    if reached {
        assert!(e <= tol, "{v}");
    } else {
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(
            e > tol && err.contains(&format!("{:.2} mm from the target", e * 1e3)),
            "{v} {err}"
        );
    }
    // tip_error_m is the distance of the reported tip from the target
    let tip: Vec<f64> = v["tip_m"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    let d = ((tip[0] - 0.05).powi(2) + (tip[1] - 0.02).powi(2) + (tip[2] - 0.75).powi(2)).sqrt();
    assert!((d - e).abs() < 1e-12, "{d} vs {e}");
}

/// An unreachable target (issue 12, item 8) is not "reached": exit 1, `reached` false in
/// the report, and the reason names the closest point the inverse kinematics found.
#[test]
fn goto_xyz_unreachable_is_not_reached() {
    let dir = scratch("goto_xyz_unreachable");
    let calib = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/calibration/thesis_robot.json");
    let o = run(
        &dir,
        &[
            "goto",
            "--xyz",
            "10,10,10",
            "--calib",
            calib.to_str().unwrap(),
            "--format",
            "json",
        ],
    );
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let out = text(&o.stdout);
    let v = json(out.lines().last().unwrap());
    assert_eq!(v["reached"], false, "{v}");
    assert_eq!(v["ik_converged"], false, "{v}");
    let e = v["tip_error_m"].as_f64().unwrap();
    assert!(e > 16.0 && e > v["tip_tolerance_m"].as_f64().unwrap(), "{v}");
    assert!(
        err.contains("unreachable") && err.contains("closest point"),
        "{err}"
    );
}

/// A tip tolerance tighter than the moves can achieve: the tendons reach their counts but
/// the tip is farther than `--tolerance-mm`, so exit 1 saying so.
#[test]
fn goto_xyz_tighter_than_the_moves_fails_with_the_distance() {
    let dir = scratch("goto_xyz_tight");
    let calib = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/calibration/thesis_robot.json");
    let o = run(
        &dir,
        &[
            "goto",
            "--xyz",
            "0.05,0.02,0.75",
            "--calib",
            calib.to_str().unwrap(),
            "--tolerance-mm",
            "0.001",
            "--format",
            "json",
        ],
    );
    let err = text(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let v = json(text(&o.stdout).lines().last().unwrap());
    assert_eq!(v["reached"], false, "{v}");
    assert_eq!(v["tip_tolerance_m"].as_f64().unwrap(), 1e-6, "{v}");
    assert!(err.contains("beyond the tolerance 0.00 mm"), "{err}");
}
