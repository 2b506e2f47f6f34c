//! The fuzz/property suite of issue 12: the issue's cases and random garbage thrown at the
//! shape functions, the robot batches (strict and `errors="nan"`) and the CSV/JSON
//! readers. Asserted: no panic; no silent NaN (a non-finite output only in a row whose
//! status is not ok); every error names its row (or, for files, the file).
//!
//! Case counts are fixed ([`CASES`] per property) so the suite stays within seconds in
//! CI; `cargo test -p cable-batch --test robustness -- --nocapture` prints them.

use cable_batch::robot::{robot_backbone, robot_poses, robot_section_poses, robot_shapes, robot_tip};
use cable_batch::section::{lengths_from_shapes, shapes_from_lengths, ShapeColumns};
use cable_batch::status::{robot_status, status_of, GoodRows};
use cable_batch::BatchError;
use cable_core::{Robot, RowStatus, Section};
use cable_io::CalibrationFile;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

/// Cases per property.
const CASES: u32 = 1000;

fn runner() -> TestRunner {
    TestRunner::new(Config {
        cases: CASES,
        failure_persistence: None,
        ..Config::default()
    })
}

fn report(name: &str, cases: u32) {
    println!("robustness: {name}: {cases} cases");
}

/// Any f64: the ordinary, the huge, the tiny and the non-finite.
fn garbage() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1.0..1.0f64,
        2 => -1e-3..1e-3f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => prop_oneof![Just(1e300), Just(-1e300), Just(1e154), Just(-1.0), Just(0.0), Just(-0.0)],
        1 => any::<f64>(),
    ]
}

/// Counts: mostly within the thesis robot's fitted ranges, with garbage mixed in.
fn count() -> impl Strategy<Value = f64> {
    prop_oneof![
        8 => 0.0..110.0f64,
        1 => -200.0..1e4f64,
        1 => garbage().prop_map(|g| g * 1e6),
    ]
}

fn robot() -> Robot<f64> {
    cable_io::thesis::robot()
        .unwrap()
        .to_robot("thesis_robot.json")
        .unwrap()
}

fn first_bad_row(e: &BatchError) -> Option<usize> {
    match e {
        BatchError::Row { row, .. } | BatchError::Coverage { row, .. } => Some(*row),
        _ => None,
    }
}

fn columns(v: &mut [Vec<f64>; 5]) -> ShapeColumns<'_> {
    let [a, b, c, d, e] = v;
    ShapeColumns {
        curvature: a,
        phi: b,
        theta: c,
        arc_length: d,
        radius: e,
    }
}

/// Every (N, 3) block of garbage length changes: a shape inside the physical domain
/// for each row, or an error naming the first row outside it.
#[test]
fn shapes_from_garbage_lengths() {
    let section = Section::<f64>::thesis_distal();
    let strategy = proptest::collection::vec(garbage().prop_map(|g| g * 0.4), 3..30);
    runner()
        .run(&strategy, |mut l| {
            l.truncate(l.len() / 3 * 3);
            let n = l.len() / 3;
            let mut v: [Vec<f64>; 5] = core::array::from_fn(|_| vec![0.0; n]);
            let per_row: Vec<bool> = l
                .chunks(3)
                .map(|r| section.physical_arc([r[0], r[1], r[2]]).is_ok())
                .collect();
            match shapes_from_lengths(&section, &l, None, columns(&mut v)) {
                Ok(()) => {
                    prop_assert!(per_row.iter().all(|&ok| ok));
                    for i in 0..n {
                        prop_assert!(v[0][i].is_finite() && v[1][i].is_finite() && v[2][i].is_finite());
                        prop_assert!(v[3][i] > 0.0 && v[3][i].is_finite());
                        prop_assert!(v[4][i] >= section.tendon_radius(), "radius {}", v[4][i]);
                    }
                }
                Err(e) => {
                    let first = per_row.iter().position(|&ok| !ok);
                    prop_assert_eq!(first_bad_row(&e), first, "{}", e);
                    let prefix = format!("row {}", first.unwrap_or(usize::MAX));
                    prop_assert!(e.to_string().starts_with(&prefix), "{}", e);
                }
            }
            Ok(())
        })
        .unwrap();
    report("shapes_from_lengths", CASES);
}

/// Garbage shapes back to length changes: finite, physical changes, or an error naming
/// the row.
#[test]
fn lengths_from_garbage_shapes() {
    let section = Section::<f64>::thesis_distal();
    let row = (
        garbage().prop_map(|g| g * 50.0),
        garbage().prop_map(|g| g * 4.0),
        garbage(),
    );
    runner()
        .run(&proptest::collection::vec(row, 1..20), |rows| {
            let n = rows.len();
            let p: Vec<f64> = rows.iter().map(|r| r.0).collect();
            let t: Vec<f64> = rows.iter().map(|r| r.1).collect();
            let s: Vec<f64> = rows.iter().map(|r| r.2).collect();
            let mut out = vec![0.0; 3 * n];
            match lengths_from_shapes(&section, &p, &t, &s, &mut out) {
                Ok(()) => {
                    for l in &out {
                        prop_assert!(l.is_finite() && l.abs() <= section.length(), "{}", l);
                    }
                }
                Err(e) => prop_assert!(first_bad_row(&e).is_some_and(|r| r < n), "{}", e),
            }
            Ok(())
        })
        .unwrap();
    report("lengths_from_shapes", CASES);
}

/// The robot batches on garbage counts, strict or not: the status of each row is what
/// the row alone gives; the raising batch names the first failing row; with the good
/// rows only (errors="nan"), every output is finite and the failing rows are NaN.
#[test]
fn robot_batches_on_garbage_counts() {
    let robot = robot();
    let w = robot.count_len();
    let strategy = (proptest::collection::vec(count(), w..w * 40), any::<bool>());
    runner()
        .run(&strategy, |(mut c, strict)| {
            c.truncate(c.len() / w * w);
            let n = c.len() / w;
            let mut status = vec![0u8; n];
            robot_status(&robot, &c, strict, &mut status).unwrap();
            let mut one = [0.0; 3];
            for i in 0..n {
                let alone = robot_tip(&robot, &c[i * w..(i + 1) * w], strict, &mut one);
                let code = alone
                    .as_ref()
                    .err()
                    .and_then(status_of)
                    .map_or(0, RowStatus::code);
                prop_assert_eq!(code, status[i], "row {}", i);
                if alone.is_ok() {
                    prop_assert!(one.iter().all(|v| v.is_finite()), "silent NaN in row {}", i);
                }
            }
            let first = status.iter().position(|&s| s != 0);
            let mut tips = vec![0.0; 3 * n];
            match robot_tip(&robot, &c, strict, &mut tips) {
                Ok(()) => prop_assert!(first.is_none()),
                Err(e) => prop_assert_eq!(first_bad_row(&e), first, "{}", e),
            }
            let good = GoodRows::new(&robot, &c, strict, &mut status).unwrap();
            let gc = good.counts(&c, w);
            let s = robot.len();
            for (width, which) in [(3, 0), (16, 1), (16 * s, 2), (3 * (1 + 2 * s), 3)] {
                let mut compact = vec![0.0; width * good.len()];
                match which {
                    0 => robot_tip(&robot, &gc, strict, &mut compact),
                    1 => robot_poses(&robot, &gc, strict, &mut compact),
                    2 => robot_section_poses(&robot, &gc, strict, &mut compact),
                    _ => robot_backbone(&robot, &gc, 2, strict, &mut compact),
                }
                .unwrap();
                let mut out = vec![0.0; width * n];
                good.scatter(&compact, width, &mut out).unwrap();
                for i in 0..n {
                    let row = &out[i * width..(i + 1) * width];
                    if status[i] == 0 {
                        prop_assert!(row.iter().all(|v| v.is_finite()), "silent NaN: row {}", i);
                    } else {
                        prop_assert!(row.iter().all(|v| v.is_nan()), "row {}", i);
                    }
                }
            }
            let mut v: [Vec<f64>; 5] = core::array::from_fn(|_| vec![0.0; good.len() * s]);
            robot_shapes(&robot, &gc, strict, columns(&mut v)).unwrap();
            prop_assert!(v[..4].iter().all(|col| col.iter().all(|x| x.is_finite())));
            Ok(())
        })
        .unwrap();
    report("robot batches (status, raise, nan)", CASES);
}

/// Data CSV files: random edits of Appendix A and random text never panic, and every
/// error names the file.
#[test]
fn csv_reader_on_garbage() {
    let base = cable_io::thesis::APPENDIX_A_CSV;
    let lines: Vec<String> = base.lines().take(12).map(str::to_string).collect();
    let edit = (
        0usize..12,
        0usize..200,
        prop_oneof![
            "[ -~]{0,8}",
            Just("nan".to_string()),
            Just("inf".to_string()),
            Just("-1e400".to_string()),
            Just(",,".to_string()),
            Just("\"".to_string()),
            Just("\u{feff}".to_string()),
            Just("\r".to_string()),
        ],
    );
    let strategy = prop_oneof![
        proptest::collection::vec(edit, 1..6).prop_map(move |edits| {
            let mut ls = lines.clone();
            for (l, at, text) in edits {
                let k = l % ls.len();
                let line = &mut ls[k];
                let mut at = at.min(line.len());
                while !line.is_char_boundary(at) {
                    at -= 1;
                }
                line.insert_str(at, &text);
            }
            ls.join("\n")
        }),
        ".{0,200}",
    ];
    runner()
        .run(&strategy, |text| {
            if let Err(e) = cable_io::dataset::SpatialData::parse(&text, "fuzz.csv") {
                let m = e.to_string();
                prop_assert!(m.starts_with("fuzz.csv"), "{}", m);
            }
            Ok(())
        })
        .unwrap();
    report("CSV reader", CASES);
}

/// Calibration JSON: random edits of the shipped file never panic; an accepted file
/// gives a robot or an error naming the file.
#[test]
fn calibration_reader_on_garbage() {
    let base = cable_io::thesis::THESIS_ROBOT_JSON;
    let edit = (
        0usize..base.len(),
        0usize..40,
        prop_oneof![
            Just(String::new()),
            Just("null".to_string()),
            Just("1e308".to_string()),
            Just("-".to_string()),
            Just("\"".to_string()),
            Just("NaN".to_string()),
            Just("9".repeat(30)),
            "[ -~]{0,6}",
        ],
    );
    runner()
        .run(&proptest::collection::vec(edit, 1..4), |edits| {
            let mut text = base.to_string();
            for (at, cut, insert) in edits {
                let mut at = at.min(text.len());
                while !text.is_char_boundary(at) {
                    at -= 1;
                }
                let mut end = (at + cut).min(text.len());
                while !text.is_char_boundary(end) {
                    end -= 1;
                }
                text.replace_range(at..end, &insert);
            }
            match CalibrationFile::parse(&text, "fuzz.json") {
                Ok(f) => {
                    if let Err(e) = f.to_robot("fuzz.json") {
                        prop_assert!(e.to_string().contains("fuzz.json"), "{}", e);
                    }
                }
                Err(e) => prop_assert!(e.to_string().starts_with("fuzz.json"), "{}", e),
            }
            Ok(())
        })
        .unwrap();
    report("calibration JSON reader", CASES);
}

/// The issue's cases, exactly.
#[test]
fn issue_cases() {
    let distal = Section::<f64>::thesis_distal();
    for l in [[-1.0, 0.0, 0.0], [1e300, 0.0, 0.0]] {
        assert!(distal.physical_arc(l).is_err(), "{l:?}");
    }
    let mut out = [0.0; 3];
    let e = lengths_from_shapes(&distal, &[1000.0], &[0.0], &[0.34], &mut out).unwrap_err();
    assert_eq!(first_bad_row(&e), Some(0));
    report("issue cases", 3);
}
