//! Output files appear whole or not at all: a failed write, a bad row half way or Ctrl-C
//! leaves the target as it was (a device stays a device, a link stays a link), and an
//! output that names an input is refused before anything is opened.

mod common;

use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;

const HEADER: &str = "sigma1,sigma2,sigma3,sigma4,sigma5,sigma6\n";

/// A counts file of `rows` good rows of the thesis robot, then `tail`.
fn counts(dir: &Path, name: &str, rows: usize, tail: &str) -> PathBuf {
    let mut s = String::with_capacity(HEADER.len() + rows * 16 + tail.len());
    s.push_str(HEADER);
    for i in 0..rows {
        let k = i % 7;
        s.push_str(&format!("{k},0,0,0,{},0\n", (i / 7) % 5));
    }
    s.push_str(tail);
    write(dir, name, &s)
}

fn calib() -> PathBuf {
    data("calibration/thesis_robot.json")
}

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn a_bad_row_half_way_leaves_the_old_output_and_no_temporary() {
    let d = scratch("bad-row");
    let input = counts(&d, "in.csv", 5000, "1,x,0,0,0,0\n");
    let out = write(&d, "out.csv", "old contents\n");
    let e = bad(&["fk", "--calib", p(&calib()), p(&input), "--out", p(&out)]);
    assert!(e.contains("in.csv:5002: column `sigma2`"), "{e}");
    assert_eq!(fs::read_to_string(&out).unwrap(), "old contents\n");
    assert_eq!(names(&d), ["in.csv", "out.csv"]);
    // A target that did not exist is not created.
    let fresh = d.join("fresh.csv");
    bad(&["fk", "--calib", p(&calib()), p(&input), "--out", p(&fresh)]);
    assert!(!fresh.exists());
    assert_eq!(names(&d), ["in.csv", "out.csv"]);
    // And a good run replaces the old contents whole.
    let good = counts(&d, "good.csv", 10, "");
    ok(&["fk", "--calib", p(&calib()), p(&good), "--out", p(&out)]);
    let text = fs::read_to_string(&out).unwrap();
    assert!(text.starts_with("x_m,y_m,z_m\n"), "{text}");
    assert_eq!(text.lines().count(), 11);
}

#[cfg(unix)]
#[test]
fn a_symlink_stays_a_link_and_its_target_keeps_its_contents_on_failure() {
    let d = scratch("symlink");
    let input = counts(&d, "in.csv", 100, "1,2,3\n");
    let real = write(&d, "real.csv", "precious\n");
    let link = d.join("link.csv");
    std::os::unix::fs::symlink("real.csv", &link).unwrap();
    bad(&["fk", "--calib", p(&calib()), p(&input), "--out", p(&link)]);
    assert!(fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
    assert_eq!(fs::read_to_string(&real).unwrap(), "precious\n");
    // On success the link still stands and the file it names holds the output.
    let good = counts(&d, "good.csv", 3, "");
    ok(&["fk", "--calib", p(&calib()), p(&good), "--out", p(&link)]);
    assert!(fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
    assert_eq!(fs::read_to_string(&real).unwrap().lines().count(), 4);
    assert_eq!(names(&d), ["good.csv", "in.csv", "link.csv", "real.csv"]);
}

#[cfg(unix)]
#[test]
fn a_device_that_fails_the_write_is_not_removed() {
    let d = scratch("device");
    let input = counts(&d, "in.csv", 20_000, "");
    // The character device of /dev/full (1, 7): every write fails with ENOSPC.
    let node = d.join("full");
    let made = Command::new("mknod").arg(&node).args(["c", "1", "7"]).status();
    let node = if made.map(|s| s.success()).unwrap_or(false) {
        node
    } else {
        // Not allowed to make device nodes here: /dev/full itself serves.
        PathBuf::from("/dev/full")
    };
    if !node.exists() {
        eprintln!("skipped: no full device on this system");
        return;
    }
    let o = run(&["fk", "--calib", p(&calib()), p(&input), "--out", p(&node)]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains(p(&node)) && !e.contains("panicked"), "{e}");
    let meta = fs::metadata(&node).expect("the device node is still there");
    use std::os::unix::fs::FileTypeExt;
    assert!(meta.file_type().is_char_device());
}

#[test]
fn an_output_that_names_an_input_is_refused_before_anything_is_opened() {
    let d = scratch("same-file");
    let input = counts(&d, "x.csv", 3, "");
    let before = fs::read_to_string(&input).unwrap();
    let e = bad(&["fk", "--calib", p(&calib()), p(&input), "--out", p(&input)]);
    assert!(e.contains("the output is the input"), "{e}");
    assert_eq!(fs::read_to_string(&input).unwrap(), before);
    // By another spelling of the same path.
    let dotted = d.join(".").join("x.csv");
    bad(&["fk", "--calib", p(&calib()), p(&input), "--out", p(&dotted)]);
    assert_eq!(fs::read_to_string(&input).unwrap(), before);

    // The calibration is an input too.
    let cal = d.join("c.json");
    fs::copy(calib(), &cal).unwrap();
    let cal_before = fs::read_to_string(&cal).unwrap();
    let e = bad(&["fk", "--calib", p(&cal), p(&input), "--out", p(&cal)]);
    assert!(e.contains("c.json"), "{e}");
    assert_eq!(fs::read_to_string(&cal).unwrap(), cal_before);

    // fit's data file.
    let dist = d.join("d.csv");
    fs::copy(data("appendix_a_distal.csv"), &dist).unwrap();
    let data_before = fs::read_to_string(&dist).unwrap();
    let e = bad(&[
        "fit",
        p(&dist),
        "--length",
        "0.34",
        "--tendon-radius",
        "0.00213",
        "--out",
        p(&dist),
    ]);
    assert!(e.contains("the output is the input"), "{e}");
    assert_eq!(fs::read_to_string(&dist).unwrap(), data_before);
    assert_eq!(names(&d), ["c.json", "d.csv", "x.csv"]);
}

#[cfg(unix)]
#[test]
fn ctrl_c_during_fk_leaves_the_old_output_whole() {
    let d = scratch("sigint");
    let input = counts(&d, "big.csv", 3_000_000, "");
    let out = write(&d, "out.csv", "old contents\n");
    let mut child = Command::new(BIN)
        .args(["fk", "--calib", p(&calib()), p(&input), "--out", p(&out)])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until the temporary output exists (the command is streaming), then signal.
    let start = Instant::now();
    while names(&d).len() < 3 && start.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(50));
    assert!(
        child.try_wait().unwrap().is_none(),
        "fk finished 3e6 rows before Ctrl-C could reach it"
    );
    let _ = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status();
    let o = child.wait_with_output().unwrap();
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{e}");
    assert!(e.contains("interrupted") && e.contains("out.csv"), "{e}");
    assert_eq!(fs::read_to_string(&out).unwrap(), "old contents\n");
    assert_eq!(names(&d), ["big.csv", "out.csv"]);
}

/// One rule for fk, fit and record (issue 12, item 12): an output path that cannot be
/// opened for writing is bad input (exit 2); a write that fails part way (the full
/// device: every write fails with ENOSPC) is a failure (exit 1).
#[cfg(unix)]
#[test]
fn unopenable_output_exits_2_and_a_failed_write_exits_1() {
    let d = scratch("exit-rule");
    let input = counts(&d, "in.csv", 3, "");
    let full = Path::new("/dev/full");
    let missing = d.join("no/such/dir/out");
    let fk = |out: &Path| run(&["fk", "--calib", p(&calib()), p(&input), "--out", p(out)]);
    let fit = |out: &Path| {
        run(&[
            "fit",
            p(&data("appendix_a_distal.csv")),
            "--length",
            "0.34",
            "--tendon-radius",
            "0.00213",
            "--out",
            p(out),
        ])
    };
    let record = |out: &Path| {
        Command::new(BIN)
            .args(["record", "--duration", "0.5", "--out", p(out)])
            .env_remove("CABLE_PORT")
            .env("CABLE_STATE_DIR", d.join("state"))
            .stdin(Stdio::null())
            .output()
            .unwrap()
    };
    type Run<'a> = &'a dyn Fn(&Path) -> std::process::Output;
    let cases: [(&str, Run); 3] = [("fk", &fk), ("fit", &fit), ("record", &record)];
    for (name, cmd) in cases {
        let o = cmd(&missing);
        assert_eq!(o.status.code(), Some(2), "{name}: {}", stderr(&o));
        assert!(stderr(&o).contains("no/such/dir/out"), "{name}: {}", stderr(&o));
        if full.exists() {
            let o = cmd(full);
            assert_eq!(o.status.code(), Some(1), "{name}: {}", stderr(&o));
            assert!(stderr(&o).contains("/dev/full"), "{name}: {}", stderr(&o));
        }
    }
}
