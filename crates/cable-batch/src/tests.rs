//! Tests of the slice API against the per-row path of `cable-core`.

use crate::ik::*;
use crate::model::*;
use crate::robot::*;
use crate::robot::{robot_poses_rows, robot_section_poses_rows, robot_tip_rows, SIMD_MIN_ROWS};
use crate::section::*;
use crate::*;
use cable_core::{CalibratedSection, CountModel, THESIS_SECTION_OFFSET_RAD};
use cable_core::{Error, FitError, PlanarModel, Quantity, Robot, Section};

fn planar_robot() -> Robot<f64> {
    let sec = |s: Section<f64>, m: PlanarModel<f64>| CalibratedSection {
        section: s,
        model: CountModel::Planar(m),
    };
    Robot::new(
        &[
            sec(Section::thesis_middle(), PlanarModel::thesis_middle()),
            sec(Section::thesis_distal(), PlanarModel::thesis_distal()),
        ],
        THESIS_SECTION_OFFSET_RAD,
    )
    .unwrap()
}

fn columns(n: usize) -> [Vec<f64>; 5] {
    core::array::from_fn(|_| vec![0.0; n])
}

fn cols(v: &mut [Vec<f64>; 5]) -> ShapeColumns<'_> {
    let [a, b, c, d, e] = v;
    ShapeColumns {
        curvature: a,
        phi: b,
        theta: c,
        arc_length: d,
        radius: e,
    }
}

#[test]
fn shapes_match_core_row_by_row() {
    let sec = Section::thesis_distal();
    let lengths = [-0.004, 0.001, 0.0005, 0.0, 0.0, 0.0, -0.001, -0.003, -0.002];
    let mut v = columns(3);
    shapes_from_lengths(&sec, &lengths, None, cols(&mut v)).unwrap();
    for i in 0..3 {
        let a = sec
            .arc_from_observed([lengths[3 * i], lengths[3 * i + 1], lengths[3 * i + 2]])
            .unwrap();
        assert_eq!(v[0][i], a.curvature());
        assert_eq!(v[1][i], a.bending_angle());
        assert_eq!(v[2][i], a.plane_angle());
        assert_eq!(v[3][i], a.arc_length());
        assert_eq!(v[4][i], a.radius());
    }
    assert!(v[4][1].is_infinite());
    // modeled + compression gives the same shape
    let mut comp = [0.0; 3];
    let mut modeled = [0.0; 9];
    split_compression(&sec, &lengths, &mut comp, &mut modeled).unwrap();
    let mut w = columns(3);
    shapes_from_lengths(&sec, &modeled, Some(&comp), cols(&mut w)).unwrap();
    for k in 0..4 {
        for i in 0..3 {
            assert!((v[k][i] - w[k][i]).abs() < 1e-12);
        }
    }
}

#[test]
fn round_trip_lengths_shapes() {
    let sec = Section::thesis_middle();
    let phi = [0.0, 0.3, 1.2];
    let theta = [0.0, -2.0, 3.0];
    let s = [0.45, 0.44, 0.43];
    let mut l = [0.0; 9];
    lengths_from_shapes(&sec, &phi, &theta, &s, &mut l).unwrap();
    let mut v = columns(3);
    shapes_from_lengths(&sec, &l, None, cols(&mut v)).unwrap();
    for i in 0..3 {
        assert!((v[1][i] - phi[i]).abs() < 1e-12);
        assert!((v[3][i] - s[i]).abs() < 1e-12);
        if phi[i] > 0.0 {
            assert!((v[2][i] - theta[i]).abs() < 1e-9);
        }
    }
}

#[test]
fn errors_name_the_row() {
    let sec = Section::thesis_distal();
    let lengths = [0.0, 0.0, 0.0, 0.0, f64::NAN, 0.0];
    let mut v = columns(2);
    let e = shapes_from_lengths(&sec, &lengths, None, cols(&mut v)).unwrap_err();
    assert_eq!(
        e,
        BatchError::Row {
            row: 1,
            section: None,
            error: Error::NonFinite(Quantity::LengthChange)
        }
    );
    assert_eq!(e.to_string(), "row 1: tendon length change (m) is not finite");
    // A length change that leaves no arc length.
    let mut v = columns(1);
    let e = shapes_from_lengths(&sec, &[-0.34, -0.34, -0.34], None, cols(&mut v)).unwrap_err();
    assert!(matches!(
        e,
        BatchError::Row {
            row: 0,
            error: Error::NonPositiveArcLength,
            ..
        }
    ));
    // A tendon shortened by more than the section is long: outside the physical domain.
    let e = shapes_from_lengths(
        &sec,
        &[0.0, 0.0, 0.0, -1.0, 0.0, 0.0],
        None,
        cols(&mut columns(2)),
    )
    .unwrap_err();
    assert_eq!(
        e,
        BatchError::Row {
            row: 1,
            section: None,
            error: Error::LengthChangeBeyondSection { tendon: 0 }
        }
    );
    let mut out = [0.0; 3];
    let e = lengths_from_shapes(&sec, &[-0.1], &[0.0], &[0.3], &mut out).unwrap_err();
    assert!(matches!(
        e,
        BatchError::Row {
            error: Error::Negative(Quantity::BendingAngle),
            ..
        }
    ));
}

#[test]
fn robot_batches_agree_with_core() {
    let robot = planar_robot();
    let counts = [10.0, 0.0, 0.0, 0.0, 20.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let mut tip = [0.0; 6];
    robot_tip(&robot, &counts, false, &mut tip).unwrap();
    let mut poses = [0.0; 32];
    robot_poses(&robot, &counts, false, &mut poses).unwrap();
    let mut sp = [0.0; 64];
    robot_section_poses(&robot, &counts, false, &mut sp).unwrap();
    let mut bb = [0.0; 2 * 3 * 9];
    robot_backbone(&robot, &counts, 4, false, &mut bb).unwrap();
    for i in 0..2 {
        let want = robot.tip(&counts[6 * i..6 * i + 6]).unwrap();
        for k in 0..3 {
            assert!((tip[3 * i + k] - want[k]).abs() < 1e-15);
            // the pose path chains frames; `Robot::tip` folds the offsets: equal to rounding
            assert!((poses[16 * i + 4 * k + 3] - want[k]).abs() < 1e-15);
            assert!((sp[32 * i + 16 + 4 * k + 3] - want[k]).abs() < 1e-15);
            assert!((bb[27 * i + 24 + k] - want[k]).abs() < 1e-15);
            assert_eq!(bb[27 * i + k], 0.0);
        }
        assert_eq!(&poses[16 * i + 12..16 * i + 16], &[0.0, 0.0, 0.0, 1.0]);
    }
    // the straight configuration is (0, 0, L0 total + compression 0)
    assert_eq!(&tip[3..], &[0.0, 0.0, 0.45 + 0.34]);
    let e = robot_tip(&robot, &counts[..5], false, &mut tip[..3]).unwrap_err();
    assert!(matches!(e, BatchError::Length { .. }));
    let bad = [0.0, 0.0, 0.0, 0.0, f64::INFINITY, 0.0];
    let e = robot_tip(&robot, &bad, false, &mut tip[..3]).unwrap_err();
    assert_eq!(e.to_string(), "row 0, section 1: encoder count is not finite");
    assert!(robot_backbone(&robot, &counts, 0, false, &mut []).is_err());
    let mut empty: [f64; 0] = [];
    robot_tip(&robot, &[], false, &mut empty).unwrap();
}

/// Batches of at least SIMD_MIN_ROWS go through cable-batch: the same frames and tips
/// as the per-row path (to 1e-12 m), and the same error for a bad row.
#[test]
fn simd_batches_match_the_per_row_path() {
    let robot = planar_robot();
    let n = 3 * SIMD_MIN_ROWS + 5;
    let mut counts: Vec<f64> = (0..n * 6).map(|i| ((i * 37) % 50) as f64).collect();
    let mut tips = vec![0.0; 3 * n];
    let mut want_tips = tips.clone();
    robot_tip(&robot, &counts, false, &mut tips).unwrap();
    robot_tip_rows(&robot, &counts, 0, false, &mut want_tips).unwrap();
    let mut frames = vec![0.0; 16 * n];
    let mut want_frames = frames.clone();
    robot_poses(&robot, &counts, false, &mut frames).unwrap();
    robot_poses_rows(&robot, &counts, 0, false, &mut want_frames).unwrap();
    let mut sections = vec![0.0; 32 * n];
    let mut want_sections = sections.clone();
    robot_section_poses(&robot, &counts, false, &mut sections).unwrap();
    robot_section_poses_rows(&robot, &counts, 0, false, &mut want_sections).unwrap();
    for (got, want) in [
        (&tips, &want_tips),
        (&frames, &want_frames),
        (&sections, &want_sections),
    ] {
        let worst = got
            .iter()
            .zip(want.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-12, "{worst}");
    }
    counts[6 * 100 + 4] = f64::NAN;
    let e = robot_section_poses(&robot, &counts, false, &mut sections).unwrap_err();
    assert_eq!(e.to_string(), "row 100, section 1: encoder count is not finite");
    let e = robot_poses(&robot, &counts, false, &mut frames).unwrap_err();
    assert_eq!(e.to_string(), "row 100, section 1: encoder count is not finite");
}

#[test]
fn poly_fit_recovers_a_polynomial_and_strict_mode_refuses_extrapolation() {
    // exact quadratic data on a 4x4x4 grid: full rank, zero residual
    let mut counts = Vec::new();
    let mut targets = Vec::new();
    for a in 0..4 {
        for b in 0..4 {
            for c in 0..4 {
                let (x, y, z) = (a as f64 * 10.0, b as f64 * 7.0, c as f64 * 5.0);
                counts.extend_from_slice(&[x, y, z]);
                targets.extend_from_slice(&[
                    -1e-4 * x - 1e-6 * x * y * z,
                    -2e-5 * y + 1e-7 * x * x,
                    3e-6 * z * z * y,
                    1e-3,
                ]);
            }
        }
    }
    let out = fit_poly(&counts, &targets).unwrap();
    assert_eq!(out.fit.rank, 27);
    assert_eq!(out.fit.undetermined, 0);
    let mut pred = vec![0.0; targets.len()];
    poly_predict(&out.fit.model, &counts, &mut pred).unwrap();
    for (p, t) in pred.iter().zip(&targets) {
        assert!((p - t).abs() < 1e-12, "{p} {t}");
    }
    assert!(out.cv_rms.unwrap().iter().all(|v| *v < 1e-10));
    let robot = Robot::new(
        &[CalibratedSection {
            section: Section::thesis_distal(),
            model: CountModel::Poly27(out.fit.model),
        }],
        0.0,
    )
    .unwrap();
    let mut tip = [0.0; 3];
    let e = robot_tip(&robot, &[31.0, 0.0, 0.0], true, &mut tip).unwrap_err();
    assert_eq!(
        e.to_string(),
        "row 0, section 0: count sigma1 = 31 is outside the range the model was fitted on [0, 30]"
    );
    robot_tip(&robot, &[31.0, 0.0, 0.0], false, &mut tip).unwrap();
    let mut codes = [9u8; 2];
    robot_coverage(&robot, &[31.0, 0.0, 0.0, 1.0, 1.0, 1.0], &mut codes).unwrap();
    assert_eq!(codes, [1, 0]);
}

#[test]
fn shape_poses_chain_like_the_robot() {
    let robot = planar_robot();
    let counts = [10.0, 0.0, 3.0, 0.0, 20.0, 5.0];
    let mut v = columns(2);
    robot_shapes(&robot, &counts, false, cols(&mut v)).unwrap();
    let mut out = [0.0; 32];
    shape_poses(2, &v[1], &v[2], &v[3], robot.section_offset(), &mut out).unwrap();
    let mut want = [0.0; 32];
    robot_section_poses(&robot, &counts, false, &mut want).unwrap();
    for (a, b) in out.iter().zip(&want) {
        assert!((a - b).abs() < 1e-15);
    }
    let e = shape_poses(2, &[0.1, f64::NAN], &[0.0; 2], &[0.3; 2], 0.0, &mut out).unwrap_err();
    assert_eq!(
        e.to_string(),
        "row 0, section 1: bending angle phi (rad) is not finite"
    );
}

#[test]
fn planar_fit_rejects_bad_rows() {
    let sec = Section::thesis_distal();
    let e = fit_planar(&sec, &[0.0, -1.0], &[0.0, 0.1], &[0.34, 0.33]).unwrap_err();
    assert_eq!(e.to_string(), "row 1: encoder count must not be negative");
    let m = fit_planar(&sec, &[0.0, 10.0], &[0.0, 0.1], &[0.34, 0.33]).unwrap();
    assert!(m.m < 0.0);
    assert!(matches!(
        fit_planar(&sec, &[], &[], &[]),
        Err(BatchError::Fit(FitError::NoRows))
    ));
}

#[test]
fn jacobian_rows_match_core_and_name_bad_rows() {
    let robot = planar_robot();
    let counts = [10.0, 0.0, 3.0, 0.0, 20.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let mut out = [0.0; 36];
    robot_jacobian(&robot, &counts, &mut out).unwrap();
    for i in 0..2 {
        let j = robot.tip_jacobian(&counts[6 * i..6 * i + 6]).unwrap();
        for a in 0..3 {
            for k in 0..6 {
                assert_eq!(out[18 * i + 6 * a + k], j.position[(a, k)]);
            }
        }
    }
    let mut bad = counts;
    bad[10] = f64::NAN;
    let e = robot_jacobian(&robot, &bad, &mut out).unwrap_err();
    assert_eq!(e.to_string(), "row 1, section 1: encoder count is not finite");
}

#[test]
fn batch_ik_is_the_same_on_any_number_of_threads() {
    let file = cable_io::thesis::robot().unwrap();
    let solver = cable_calib::ik::solver(&file, "thesis").unwrap();
    let robot = *solver.robot();
    let n = 23;
    let mut targets = vec![0.0; 3 * n];
    for i in 0..n {
        let c = [
            i as f64,
            40.0 - i as f64,
            0.0,
            2.0 * i as f64,
            0.0,
            30.0 - i as f64,
        ];
        let t = robot.tip(&c).unwrap();
        targets[3 * i..3 * i + 3].copy_from_slice(&[t.x, t.y, t.z]);
    }
    targets[3 * 5] = 1.0; // unreachable
    let solve = |threads: usize| {
        let (mut c, mut r, mut v) = (vec![0.0; 6 * n], vec![0.0; n], vec![false; n]);
        robot_ik(
            &solver,
            &targets,
            None,
            Some(threads),
            IkColumns {
                counts: &mut c,
                residual: &mut r,
                converged: &mut v,
            },
        )
        .unwrap();
        (c, r, v)
    };
    let one = solve(1);
    assert_eq!(one.2.iter().filter(|&&v| !v).count(), 1);
    assert!(!one.2[5] && one.1[5] > 0.1);
    for threads in [2, 3, 8, 0] {
        assert_eq!(solve(threads), one, "{threads} threads");
    }
    // errors name the first failing row, whichever block it is in
    targets[3 * 17 + 1] = f64::INFINITY;
    targets[3 * 20] = f64::NAN;
    let (mut c, mut r, mut v) = (vec![0.0; 6 * n], vec![0.0; n], vec![false; n]);
    let e = robot_ik(
        &solver,
        &targets,
        None,
        Some(2),
        IkColumns {
            counts: &mut c,
            residual: &mut r,
            converged: &mut v,
        },
    )
    .unwrap_err();
    assert_eq!(e, BatchError::NonFiniteTarget { row: 17 });
}

/// The kernel batches on every instruction set and thread count, against the scalar
/// path (from the crate's former `lib.rs`).
fn three_section_robot() -> Robot<f64> {
    cable_io::thesis::three_section_robot()
        .unwrap()
        .to_robot("three")
        .unwrap()
}

fn three_section_counts(n: usize) -> Vec<f64> {
    let r = three_section_robot();
    let mut state = 5u64;
    let mut out = Vec::with_capacity(n * 9);
    for _ in 0..n {
        for sec in r.sections() {
            let cable_core::CountModel::Poly27(p) = sec.model else {
                unreachable!()
            };
            // two active channels at most: inside the data's coverage
            let zero = (state >> 40) as usize % 3;
            for (ch, range) in p.domain.range.iter().enumerate() {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let u = (state >> 11) as f64 / (1u64 << 53) as f64;
                out.push(if ch == zero { 0.0 } else { (range[1] * u).round() });
            }
        }
    }
    out
}

#[test]
fn every_isa_and_thread_count_agrees_with_the_scalar_path() {
    let r = three_section_robot();
    let b = BatchRobot::new(&r);
    let n = 40_001;
    let c = three_section_counts(n);
    let mut want = vec![0.0; n * 3];
    for i in 0..n {
        match r.tip(&c[i * 9..i * 9 + 9]) {
            Ok(t) => want[i * 3..i * 3 + 3].copy_from_slice(t.as_slice()),
            Err(e) => panic!("row {i}: {e}"),
        }
    }
    for isa in [Isa::Portable, Isa::Avx2Fma] {
        if !isa.supported() {
            continue;
        }
        for threads in [Some(1), Some(2), Some(3), None] {
            let mut got = vec![0.0; n * 3];
            tip_positions(&b, &c, &mut got, isa, threads).unwrap();
            let worst = got
                .iter()
                .zip(&want)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(worst < 1e-12, "{isa:?} {threads:?}: {worst}");
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[test]
fn fused_arc_factors_meet_the_error_bound() {
    if let Some(t) = simd::Avx2Fma::try_new() {
        kernel::tests::check_arc_factors(|w| isa::arc_factors_fused(t, w));
    }
}

#[test]
fn kernel_faults_name_the_global_row_and_the_section() {
    let r = three_section_robot();
    let b = BatchRobot::new(&r);
    let n = 50_000;
    let mut c = three_section_counts(n);
    c[45_678 * 9 + 5] = f64::INFINITY;
    let mut got = vec![0.0; n * 3];
    assert_eq!(
        tip_positions(&b, &c, &mut got, Isa::detect(), Some(2)),
        Err(BatchError::Row {
            row: 45_678,
            section: Some(1),
            error: Error::NonFinite(Quantity::Count)
        })
    );
    assert_eq!(
        tip_positions(&b, &c[..10], &mut got[..3], Isa::detect(), None),
        Err(BatchError::Length {
            what: "counts",
            expected: 9,
            found: 10
        })
    );
}

#[test]
fn a_cancelled_scope_stops_every_batch_before_its_first_chunk() {
    use std::sync::atomic::AtomicBool;
    use std::sync::Arc;
    let r = three_section_robot();
    let n = 3 * cancel::CHECK_KERNEL_ROWS + 5;
    let counts = three_section_counts(n);
    let flag = Arc::new(AtomicBool::new(true));
    let cancelled = |e: Result<()>| assert_eq!(e, Err(BatchError::Cancelled));
    cancel::cancellable(&flag, || {
        for strict in [false, true] {
            let mut out = vec![f64::NAN; 16 * 3 * n];
            cancelled(robot_tip(&r, &counts, strict, &mut out[..3 * n]));
            cancelled(robot_poses(&r, &counts, strict, &mut out[..16 * n]));
            cancelled(robot_section_poses(&r, &counts, strict, &mut out));
            // nothing was computed: the flag is checked before the first chunk
            assert!(out.iter().all(|v| v.is_nan()));
        }
        let b = BatchRobot::new(&r);
        let mut tips = vec![f64::NAN; 3 * n];
        for threads in [1, 2, 4] {
            cancelled(tip_positions(
                &b,
                &counts,
                &mut tips,
                Isa::detect(),
                Some(threads),
            ));
        }
        assert!(tips.iter().all(|v| v.is_nan()));
        let m = 200;
        let c = &counts[..9 * m];
        cancelled(robot_backbone(&r, c, 4, false, &mut vec![0.0; 3 * 13 * m]));
        cancelled(robot_jacobian(&r, c, &mut vec![0.0; 27 * m]));
        cancelled(robot_coverage(&r, c, &mut vec![0; 3 * m]));
        let mut v = columns(3 * m);
        cancelled(robot_shapes(&r, c, false, cols(&mut v)));
    });
    // outside the scope the same batch runs, and agrees with the per-row path
    let mut tips = vec![0.0; 3 * n];
    robot_tip(&r, &counts, false, &mut tips).unwrap();
    let mut rows = vec![0.0; 3 * n];
    robot_tip_rows(&r, &counts, 0, false, &mut rows).unwrap();
    for (a, b) in tips.iter().zip(&rows) {
        assert!((a - b).abs() < 1e-12, "{a} {b}");
    }
}

#[test]
fn a_cancelled_scope_stops_inverse_kinematics_on_every_thread() {
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;
    let file = cable_io::thesis::robot().unwrap();
    let solver = cable_calib::ik::solver(&file, "thesis").unwrap();
    let n = 16;
    let targets: Vec<f64> = (0..n).flat_map(|i| [0.01 * i as f64, 0.0, 0.75]).collect();
    let flag = Arc::new(AtomicBool::new(false));
    let solve = |threads| {
        let (mut c, mut r, mut v) = (vec![f64::NAN; 6 * n], vec![f64::NAN; n], vec![false; n]);
        let e = robot_ik(
            &solver,
            &targets,
            None,
            Some(threads),
            IkColumns {
                counts: &mut c,
                residual: &mut r,
                converged: &mut v,
            },
        );
        (e, r)
    };
    let (e, r) = cancel::cancellable(&flag, || solve(2));
    assert_eq!(e, Ok(()));
    assert!(r.iter().all(|v| v.is_finite()));
    flag.store(true, Ordering::Relaxed);
    for threads in [1, 2, 4] {
        let (e, r) = cancel::cancellable(&flag, || solve(threads));
        assert_eq!(e, Err(BatchError::Cancelled), "{threads} threads");
        assert!(r.iter().all(|v| v.is_nan()));
    }
}

/// Issue 12 item 6: 3,000 rows uniform within the fitted count ranges of the shipped
/// thesis robot, some of which have no shape. Each row's status is what the row alone
/// gives, and the good rows computed alone equal the per-row results.
#[test]
fn status_and_good_rows_of_a_box_sweep() {
    use crate::status::{robot_status, status_of, GoodRows};
    use cable_core::RowStatus;
    let robot = cable_io::thesis::robot()
        .unwrap()
        .to_robot("thesis_robot.json")
        .unwrap();
    let ranges: Vec<[f64; 2]> = robot
        .sections()
        .flat_map(|s| s.model.domain().unwrap().range)
        .collect();
    let w = robot.count_len();
    let n = 3000;
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut uniform = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let counts: Vec<f64> = (0..n * w)
        .map(|k| {
            let [lo, hi] = ranges[k % w];
            lo + (hi - lo) * uniform()
        })
        .collect();
    let mut status = vec![0u8; n];
    robot_status(&robot, &counts, false, &mut status).unwrap();
    let failing = status.iter().filter(|&&s| s != 0).count();
    assert!((100..1000).contains(&failing), "{failing} of {n} rows fail");
    let mut one = [0.0; 3];
    for (i, &s) in status.iter().enumerate() {
        let row = &counts[i * w..(i + 1) * w];
        match robot_tip(&robot, row, false, &mut one) {
            Ok(()) => assert_eq!(s, 0, "row {i}"),
            Err(e) => assert_eq!(Some(s), status_of(&e).map(RowStatus::code), "row {i}: {e}"),
        }
    }
    // the strict batch refuses the whole block, naming the first failing row
    let first = status.iter().position(|&s| s != 0).unwrap();
    let mut tips = vec![0.0; 3 * n];
    match robot_tip(&robot, &counts, false, &mut tips).unwrap_err() {
        BatchError::Row { row, .. } => assert_eq!(row, first),
        e => panic!("{e}"),
    }
    // the good rows alone, scattered back: NaN exactly in the failing rows
    let good = GoodRows::new(&robot, &counts, false, &mut status).unwrap();
    assert_eq!(good.len(), n - failing);
    let compact_counts = good.counts(&counts, w);
    let mut compact = vec![0.0; 3 * good.len()];
    robot_tip(&robot, &compact_counts, false, &mut compact).unwrap();
    good.scatter(&compact, 3, &mut tips).unwrap();
    for i in 0..n {
        let t = &tips[3 * i..3 * i + 3];
        if status[i] == 0 {
            robot_tip(&robot, &counts[i * w..(i + 1) * w], false, &mut one).unwrap();
            for a in 0..3 {
                assert!((t[a] - one[a]).abs() < 1e-12, "row {i}");
            }
        } else {
            assert!(t.iter().all(|v| v.is_nan()), "row {i}");
        }
    }
    // strict mode adds the coverage reasons
    let mut strict = vec![0u8; n];
    robot_status(&robot, &counts, true, &mut strict).unwrap();
    assert!(strict.iter().filter(|&&s| s != 0).count() >= failing);
    assert!(strict.iter().any(|&s| s == RowStatus::UnseenPattern.code()));
}
