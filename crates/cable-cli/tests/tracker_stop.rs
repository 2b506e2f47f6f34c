//! A tracker that stops mid-run, through the real CLI: a TCP tracker that closes its
//! connection and a replayed file that runs out end `goto --feedback` with the outcome
//! `tracker_lost` (the JSON and --samples-out kept), and `trace` at the waypoint where it
//! happened, its `--out` file absent while the run is in progress and whole after it (and
//! after Ctrl-C).
// The boards run on pseudo-terminals: Unix only.
#![cfg(unix)]

mod common;

use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::process::{Child, ChildStderr, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use cable_io::tip_samples::TipSamples;
use common::tracker::{fixed_tip_tracker, Guard};
use common::{data, json, p, scratch, write, BIN};

fn model_tip(counts: &[f64]) -> [f64; 3] {
    let file = cable_io::CalibrationFile::load(&data("calibration/thesis_robot.json")).unwrap();
    let robot = Box::new(file.to_robot("model").unwrap());
    let v = robot.tip(counts).unwrap();
    [v.x, v.y, v.z]
}

fn xyz(t: [f64; 3]) -> String {
    format!("{},{},{}", t[0], t[1], t[2])
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Reads stderr until `n` lines starting with `measured` were seen; returns what was read.
fn until_measured(err: &mut BufReader<ChildStderr>, n: usize) -> String {
    let mut seen = String::new();
    let mut measured = 0;
    while measured < n {
        let mut l = String::new();
        assert!(err.read_line(&mut l).unwrap() > 0, "ended early: {seen}");
        measured += usize::from(l.starts_with("measured"));
        seen += &l;
    }
    seen
}

/// Waits (at most a minute: a stopped tracker must never hang the run) for the command.
fn wait(child: &mut Child, seen: &str) -> std::process::ExitStatus {
    let t0 = Instant::now();
    loop {
        if let Some(s) = child.try_wait().unwrap() {
            return s;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "the run hangs: {seen}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

/// The model's tip at zero counts, where the built-in boards start: the fixed tracker
/// reports it, and the loop (model = truth here) is at the first waypoint at once.
fn start_tip() -> [f64; 3] {
    model_tip(&[0.0; 6])
}

#[test]
fn a_tcp_tracker_that_closes_its_connection_ends_goto_as_tracker_lost() {
    let d = scratch("goto-closed");
    let model = data("calibration/thesis_robot.json");
    let samples = d.join("samples.csv");
    let start = start_tip();
    let target = xyz(model_tip(&[0.0, 0.0, 0.0, 20.0, 20.0, 0.0]));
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
    let seen = until_measured(&mut err, 1);
    // the first measurement is made: the tracker closes its connection
    quiet.store(true, Ordering::Release);
    done.store(true, Ordering::Release);
    let status = wait(&mut guard.0, &seen);
    let mut rest = String::new();
    err.read_to_string(&mut rest).unwrap();
    let mut stdout = String::new();
    out.read_to_string(&mut stdout).unwrap();
    let all = seen + &rest;
    assert_eq!(status.code(), Some(1), "{all}");
    assert!(!all.contains("panicked"), "{all}");
    let v = json(stdout.trim());
    assert_eq!(v["outcome"], "tracker_lost", "{stdout}");
    assert_eq!(v["reached"], false);
    let message = v["message"].as_str().unwrap();
    let closed = format!("tracker lost: {source}: the tracker closed the connection after line ");
    assert!(message.starts_with(&closed), "{message}");
    // the measurements made before the stream ended: the first, and one per move but the
    // last (the move after which nothing came)
    let iterations = v["iterations"].as_u64().unwrap() as usize;
    assert!(iterations >= 1, "{stdout}");
    assert!(
        message.contains(&format!(", after move {iterations};")),
        "{message}"
    );
    let measured: Vec<f64> = (0..3).map(|k| v["tip_measured_m"][k].as_f64().unwrap()).collect();
    assert!(distance([measured[0], measured[1], measured[2]], start) < 1e-12);
    let last = all.trim_end().lines().last().unwrap_or_default();
    assert!(last.starts_with("error: ") && last.contains(&closed), "{all}");
    let s = TipSamples::read(&samples).unwrap_or_else(|e| panic!("{e}\n{all}"));
    assert_eq!(s.len(), iterations, "{all}");
    assert_eq!(s.counts[0], vec![0.0; 6]);
    // the robot moved: it is where the last move left it, not at the last measurement
    let position: Vec<i64> = v["position"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|b| b.as_array().unwrap().iter().map(|c| c.as_i64().unwrap()))
        .collect();
    assert_ne!(position, vec![0; 6], "{stdout}");
}

/// `n` lines of the tip `tip`, 40 Hz time stamps.
fn feed(tip: [f64; 3], n: usize) -> String {
    (0..n)
        .map(|i| {
            format!(
                "{{\"t_s\": {}, \"tip_m\": [{}, {}, {}]}}\n",
                i as f64 * 0.025,
                tip[0],
                tip[1],
                tip[2]
            )
        })
        .collect()
}

#[test]
fn a_replayed_file_that_runs_out_ends_goto_as_tracker_lost() {
    let d = scratch("goto-runs-out");
    let model = data("calibration/thesis_robot.json");
    // 8 samples per measurement: 12 lines make one measurement and half of the next
    let path = write(&d, "feed.jsonl", &feed(start_tip(), 12));
    let target = xyz(model_tip(&[0.0, 0.0, 0.0, 20.0, 20.0, 0.0]));
    let o = Command::new(BIN)
        .args([
            "goto",
            "--calib",
            p(&model),
            "--xyz",
            &target,
            "--feedback",
            p(&path),
            "--format",
            "json",
        ])
        .env("CABLE_STATE_DIR", d.join("state"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    let v = json(stdout.trim());
    assert_eq!(v["outcome"], "tracker_lost", "{stdout}");
    assert_eq!(v["iterations"], 1, "{stdout}");
    let ran_out = format!(
        "tracker lost: {}: the file ran out after line 12, after move 1;",
        path.display()
    );
    assert!(v["message"].as_str().unwrap().starts_with(&ran_out), "{stdout}");
    let last = stderr.trim_end().lines().last().unwrap_or_default();
    assert!(last.starts_with("error: ") && last.contains(&ran_out), "{stderr}");
}

/// `cable-cli trace` on the thesis model from `source` along `path` into `out`, its
/// session state in `d`.
fn trace_command(d: &Path, source: &str, path: &Path, out: &Path) -> Command {
    let mut c = Command::new(BIN);
    c.args([
        "trace",
        "--calib",
        p(&data("calibration/thesis_robot.json")),
        "--feedback",
        source,
        "--path",
        p(path),
        "--out",
        p(out),
    ])
    .env("CABLE_STATE_DIR", d.join("state"));
    c
}

/// Two waypoints: the start tip (reached at once, no move) and another.
fn two_waypoints(d: &Path) -> std::path::PathBuf {
    let w = [start_tip(), model_tip(&[0.0, 0.0, 0.0, 20.0, 20.0, 0.0])];
    write(
        d,
        "path.csv",
        &format!(
            "t_s,x_m,y_m,z_m\n0,{},{},{}\n1,{},{},{}\n",
            w[0][0], w[0][1], w[0][2], w[1][0], w[1][1], w[1][2]
        ),
    )
}

const HEADER: &str =
    "t_s,x_m,y_m,z_m,reached,iterations,error_m,tip_measured_x_m,tip_measured_y_m,tip_measured_z_m";

#[test]
fn trace_out_is_absent_while_it_runs_and_whole_after_the_tracker_closed() {
    let d = scratch("trace-closed");
    let path = two_waypoints(&d);
    let out = d.join("trace.csv");
    let quiet = Arc::new(AtomicBool::new(false));
    let done = Arc::new(AtomicBool::new(false));
    let port = fixed_tip_tracker(start_tip(), Arc::clone(&quiet), Arc::clone(&done));
    let source = format!("tcp://127.0.0.1:{port}");
    let mut child = trace_command(&d, &source, &path, &out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut guard = Guard(child, Arc::clone(&done));
    // waypoint 1 measured (and reached), waypoint 2's first measurement made: its row is
    // written to the temporary file, the file itself is not there yet
    let seen = until_measured(&mut err, 2);
    assert!(!out.exists(), "{seen}");
    assert!(
        entries(&d).iter().any(|n| n.starts_with(".trace.csv.cable-tmp.")),
        "{:?}",
        entries(&d)
    );
    quiet.store(true, Ordering::Release);
    done.store(true, Ordering::Release);
    let status = wait(&mut guard.0, &seen);
    let mut rest = String::new();
    err.read_to_string(&mut rest).unwrap();
    let all = seen + &rest;
    assert_eq!(status.code(), Some(1), "{all}");
    let last = all.trim_end().lines().last().unwrap_or_default();
    assert!(
        last.starts_with("error: trace: waypoint 2 of 2: tracker lost: ")
            && last.contains(&format!("{source}: the tracker closed the connection"))
            && last.contains("(outcome tracker_lost)")
            && last.ends_with("2 row(s) written"),
        "{all}"
    );
    // whole: the header and both rows, nothing else beside it
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 3, "{text}");
    assert_eq!(lines[0], HEADER);
    assert!(text.ends_with('\n'));
    let rows: Vec<Vec<f64>> = lines[1..]
        .iter()
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    // waypoint 1: reached with no move, measured exactly where the tracker says
    assert_eq!(&rows[0][4..7], &[1.0, 0.0, 0.0], "{text}");
    // waypoint 2: not reached, the last measurement the tracker's tip
    assert_eq!(rows[1][4], 0.0, "{text}");
    assert!(rows[1][5] >= 1.0, "{text}");
    let measured = [rows[1][7], rows[1][8], rows[1][9]];
    assert!(distance(measured, start_tip()) < 1e-12, "{text}");
    assert_eq!(entries(&d).iter().filter(|n| n.contains("cable-tmp")).count(), 0);
}

#[test]
fn trace_ends_at_a_waypoint_whose_first_measurement_finds_the_file_run_out() {
    let d = scratch("trace-runs-out");
    let path = two_waypoints(&d);
    let out = d.join("trace.csv");
    // one measurement of 8 samples: waypoint 1's; waypoint 2 finds the file ended
    let feed_path = write(&d, "feed.jsonl", &feed(start_tip(), 8));
    let o = trace_command(&d, p(&feed_path), &path, &out).output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    let last = stderr.trim_end().lines().last().unwrap_or_default();
    assert!(
        last.starts_with("error: trace: waypoint 2 of 2: tracker lost: ")
            && last.contains(
                "feed.jsonl: the file ran out after line 8, before the waypoint's first measurement"
            )
            && last.ends_with("1 row(s) written"),
        "{stderr}"
    );
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 2, "{text}");
    assert_eq!(lines[0], HEADER);
    assert!(
        lines[1].starts_with("0,") && lines[1].contains(",1,0,0,"),
        "{text}"
    );
}

#[test]
fn trace_out_is_absent_after_a_failed_start() {
    let d = scratch("trace-no-tracker");
    let path = two_waypoints(&d);
    let out = d.join("trace.csv");
    // a port nobody listens on: bind one and let it go
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let source = format!("tcp://127.0.0.1:{port}");
    // and a tracker silent from the start: nothing measured, nothing written
    let quiet = Arc::new(AtomicBool::new(true));
    let done = Arc::new(AtomicBool::new(false));
    let silent = format!(
        "tcp://127.0.0.1:{}",
        fixed_tip_tracker(start_tip(), quiet, Arc::clone(&done))
    );
    for (source, code, want) in [
        (source.as_str(), 2, "cannot connect"),
        (silent.as_str(), 1, "the tracker is silent"),
    ] {
        let o = trace_command(&d, source, &path, &out)
            .args(["--tracker-timeout", "0.5"])
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(code), "{source}: {stderr}");
        assert!(stderr.contains(want), "{source}: {stderr}");
        assert!(!out.exists(), "{source}: {stderr}");
        // (the built-in boards' session state aside)
        let left: Vec<String> = entries(&d).into_iter().filter(|n| n != "state").collect();
        assert_eq!(left, vec!["path.csv".to_string()], "{source}");
    }
    done.store(true, Ordering::Release);
}

#[test]
fn trace_out_is_whole_after_ctrl_c() {
    let d = scratch("trace-ctrl-c");
    let path = two_waypoints(&d);
    let out = d.join("trace.csv");
    let quiet = Arc::new(AtomicBool::new(false));
    let done = Arc::new(AtomicBool::new(false));
    // the tracker never shows the tip moving: waypoint 2's loop moves on and on
    let port = fixed_tip_tracker(start_tip(), quiet, Arc::clone(&done));
    let source = format!("tcp://127.0.0.1:{port}");
    let mut child = trace_command(&d, &source, &path, &out)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut err = BufReader::new(child.stderr.take().unwrap());
    let mut guard = Guard(child, Arc::clone(&done));
    // waypoint 1's measurement, then two of waypoint 2's
    let seen = until_measured(&mut err, 3);
    assert!(!out.exists(), "{seen}");
    let _ = Command::new("kill")
        .args(["-INT", &guard.0.id().to_string()])
        .status();
    let status = wait(&mut guard.0, &seen);
    let mut rest = String::new();
    err.read_to_string(&mut rest).unwrap();
    let all = seen + &rest;
    // the move in flight ended, the trace stopped: status 1, as a cancelled goto
    assert_eq!(status.code(), Some(1), "{all}");
    assert!(all.contains("cancelled (Ctrl-C)"), "{all}");
    // the row of waypoint 1, whole; waypoint 2 was cut short and has none
    let text = std::fs::read_to_string(&out).unwrap_or_else(|e| panic!("{e}\n{all}"));
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 2, "{text}");
    assert_eq!(lines[0], HEADER);
    assert!(
        lines[1].starts_with("0,") && lines[1].contains(",1,0,0,"),
        "{text}"
    );
    assert!(text.ends_with('\n'));
    assert_eq!(entries(&d).iter().filter(|n| n.contains("cable-tmp")).count(), 0);
}

#[test]
fn trace_out_naming_an_input_is_refused_before_anything_moves() {
    let d = scratch("trace-out-input");
    let model = data("calibration/thesis_robot.json");
    let path = two_waypoints(&d);
    let before = std::fs::read_to_string(&path).unwrap();
    let e = common::bad(&[
        "trace",
        "--calib",
        p(&model),
        "--feedback",
        "sim",
        "--path",
        p(&path),
        "--out",
        p(&path),
    ]);
    assert!(e.contains("path.csv"), "{e}");
    assert_eq!(std::fs::read_to_string(&path).unwrap(), before);
}
