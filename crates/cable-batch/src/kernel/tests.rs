use super::*;
use crate::simd::{Pair, Sse2};
use cable_core::Quantity;
use cable_core::{CalibratedSection, CountDomain, CountModel, PlanarModel, Poly27, Section};

fn lcg(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*state >> 11) as f64 / (1u64 << 53) as f64
}

/// Worst errors of an [`arc_factors`] instance against libm over 10^6 bending angles in
/// [0, PHI_MAX]: |dP|, |dV|, |dcos| (absolute), then P (phi <= pi/2) and V (phi <= pi)
/// in ulp; panics beyond the documented bound.
pub(crate) fn check_arc_factors(f: impl Fn(f64) -> (f64, f64, f64)) -> [f64; 5] {
    let mut state = 7u64;
    let mut worst = [0.0f64; 5];
    for i in 0..1_000_000 {
        let phi = match i % 4 {
            0 => lcg(&mut state) * 1e-3,
            1 => lcg(&mut state) * core::f64::consts::PI,
            _ => lcg(&mut state) * PHI_MAX,
        };
        let phi = if i == 0 {
            0.0
        } else if i == 1 {
            PHI_MAX
        } else {
            phi
        };
        let (p, v, c) = f(phi * phi);
        let (p0, v0) = if phi == 0.0 {
            (1.0, 0.5)
        } else {
            let h = (0.5 * phi).sin();
            (phi.sin() / phi, 2.0 * h * h / (phi * phi))
        };
        let c0 = phi.cos();
        let errs = [(p - p0).abs(), (v - v0).abs(), (c - c0).abs()];
        for (w, e) in worst.iter_mut().zip(errs) {
            *w = w.max(e);
        }
        // relative where the functions are far from their zeros (P at pi, V at 2 pi)
        if phi <= core::f64::consts::FRAC_PI_2 {
            worst[3] = worst[3].max((p - p0).abs() / (p0 * f64::EPSILON));
        }
        if phi <= core::f64::consts::PI {
            worst[4] = worst[4].max((v - v0).abs() / (v0 * f64::EPSILON));
        }
    }
    assert!(
        worst[0] <= 5e-16 && worst[1] <= 5e-16 && worst[2] <= 2e-15,
        "{worst:?}"
    );
    assert!(worst[3] <= 4.0 && worst[4] <= 4.0, "{worst:?}");
    // exact where it matters for straight sections
    assert_eq!(f(0.0), (1.0, 0.5, 1.0));
    worst
}

/// The documented error bound of [`arc_factors`] (unfused here; fused in the crate's
/// tests when the CPU has FMA).
#[test]
fn arc_factors_error_bound() {
    check_arc_factors(arc_factors::<f64>);
    check_arc_factors(|w| {
        let (p, v, c) = arc_factors(Sse2::splat((), w));
        let mut o = [0.0; 6];
        p.scatter(&mut o, 3);
        v.scatter(&mut o[1..], 3);
        c.scatter(&mut o[2..], 3);
        assert_eq!(o[..3], o[3..]);
        (o[0], o[1], o[2])
    });
}

fn poly() -> CountModel<f64> {
    // a smooth synthetic 27-term model: length changes quadratic in the counts
    let mut coefficients = [[0.0; 4]; POLY27_TERMS];
    coefficients[0] = [-1e-3, 0.0, 0.0, 0.0];
    for (ch, k) in [9usize, 3, 1].into_iter().enumerate() {
        coefficients[k][0] = -2e-4;
        coefficients[k][1 + ch] = -3e-5;
        coefficients[k + 1][1 + ch] = 1e-8; // squared term
    }
    coefficients[13] = [1e-9, 2e-9, -1e-9, 3e-9]; // s1 s2 s3
    CountModel::Poly27(Poly27 {
        coefficients,
        domain: CountDomain::unbounded(),
    })
}

fn robot() -> Robot<f64> {
    let planar = CountModel::Planar(PlanarModel::thesis_middle());
    Robot::new(
        &[
            CalibratedSection {
                section: Section::thesis_base(),
                model: poly(),
            },
            CalibratedSection {
                section: Section::thesis_middle(),
                model: planar,
            },
            CalibratedSection {
                section: Section::thesis_distal(),
                model: poly(),
            },
        ],
        cable_core::THESIS_SECTION_OFFSET_RAD,
    )
    .unwrap()
}

/// Counts with every 7th row exactly straight.
fn counts(n: usize, stride: usize, max: u64, seed: u64) -> Vec<f64> {
    let mut state = seed;
    (0..n * stride)
        .map(|i| {
            let u = lcg(&mut state);
            if (i / stride).is_multiple_of(7) {
                0.0
            } else {
                (u * max as f64).floor()
            }
        })
        .collect()
}

fn worst_tip_error(r: &Robot<f64>, c: &[f64], tips: &[f64]) -> f64 {
    let w = r.count_len();
    let mut worst = 0.0f64;
    for (row, t) in c.chunks_exact(w).zip(tips.chunks_exact(3)) {
        // both scalar references: the tip-only path and the formulas as written
        let a = r.tip(row).unwrap();
        let b = r.pose(row).unwrap().translation;
        for k in 0..3 {
            worst = worst.max((t[k] - a[k]).abs()).max((t[k] - b[k]).abs());
        }
    }
    worst
}

#[test]
fn agrees_with_the_scalar_path() {
    let r = robot();
    let b = BatchRobot::new(&r);
    assert!(b.is_vectorised());
    assert_eq!(b.sections[1].kind, Kind::Linear);
    assert_eq!(b.sections[0].kind, Kind::Quadratic);
    let n = 203; // not a multiple of LANES
    let c = counts(n, 9, 120, 99);
    let mut tips = vec![0.0f64; n * 3];
    tip_positions::<Sse2>((), &b, &c, &mut tips).unwrap();
    let e = worst_tip_error(&r, &c, &tips);
    assert!(e < 1e-12, "{e}");
    tip_positions::<f64>((), &b, &c, &mut tips).unwrap();
    let e = worst_tip_error(&r, &c, &tips);
    assert!(e < 1e-12, "{e}");
    tip_positions::<Pair<Pair<Sse2>>>((), &b, &c, &mut tips).unwrap();
    let e = worst_tip_error(&r, &c, &tips);
    assert!(e < 1e-12, "{e}");
    // straight rows are exactly the stacked lengths, like the scalar path
    let straight = r.tip(&[0.0; 9]).unwrap();
    assert_eq!(tips[0], straight[0]);
    assert_eq!(tips[1], straight[1]);
}

#[test]
fn one_to_eight_sections() {
    for s in 1..=MAX_SECTIONS {
        let sec = CalibratedSection {
            section: Section::thesis_distal(),
            model: if s.is_multiple_of(2) {
                poly()
            } else {
                CountModel::Planar(PlanarModel::thesis_distal())
            },
        };
        let r = Robot::new(&vec![sec; s], 0.3).unwrap();
        let b = BatchRobot::new(&r);
        let n = 37;
        let c = counts(n, 3 * s, 60, s as u64);
        let mut tips = vec![0.0; n * 3];
        tip_positions::<Pair<Sse2>>((), &b, &c, &mut tips).unwrap();
        let e = worst_tip_error(&r, &c, &tips);
        assert!(e < 1e-12, "{s} sections: {e}");
        let mut frames = vec![0.0; n * 16];
        poses::<Pair<Sse2>>((), &b, &c, Frames::Tip, &mut frames).unwrap();
        for (row, f) in c.chunks_exact(3 * s).zip(frames.chunks_exact(16)) {
            let want = r.pose(row).unwrap().translation;
            for k in 0..3 {
                assert!((f[4 * k + 3] - want[k]).abs() < 1e-12, "{s} sections");
            }
        }
    }
}

/// Sections bent beyond the polynomial's range go through the scalar path.
#[test]
fn rows_beyond_a_full_turn_use_the_scalar_path() {
    let sec = CalibratedSection {
        section: Section::thesis_distal(),
        model: CountModel::Planar(PlanarModel { m: -1e-5, n: 0.0 }),
    };
    let r = Robot::new(&[sec, sec], 0.5).unwrap();
    let b = BatchRobot::new(&r);
    let n = 64;
    let c = counts(n, 6, 4000, 3);
    let mut arcs = [cable_core::Arc::straight(1.0).unwrap(); 2];
    let beyond = c
        .chunks_exact(6)
        .filter(|row| {
            r.arcs(row, &mut arcs).unwrap();
            arcs.iter().any(|a| a.bending_angle() > PHI_MAX)
        })
        .count();
    assert!(beyond > 5 && beyond < n, "{beyond}");
    let mut tips = vec![0.0; n * 3];
    tip_positions::<Sse2>((), &b, &c, &mut tips).unwrap();
    let e = worst_tip_error(&r, &c, &tips);
    assert!(e < 1e-12, "{e}");
}

#[test]
fn reports_the_first_bad_row_and_keeps_the_rest() {
    let r = robot();
    let b = BatchRobot::new(&r);
    let mut c = vec![10.0f64; 20 * 9];
    c[13 * 9 + 4] = f64::NAN;
    c[15 * 9 + 8] = f64::INFINITY;
    c[17 * 9 + 1] = 1e9; // non-physical: huge compression
    let mut tips = vec![0.0f64; 60];
    assert_eq!(
        tip_positions::<Sse2>((), &b, &c, &mut tips),
        Err(BatchError::row(13, Error::NonFinite(Quantity::Count)))
    );
    let want = r.tip(&c[..9]).unwrap();
    assert!((tips[0] - want[0]).abs() < 1e-12);
    assert_eq!(
        tip_positions::<Sse2>((), &b, &c[16 * 9..], &mut tips[..12]),
        Err(BatchError::row(1, r.tip(&c[17 * 9..18 * 9]).unwrap_err()))
    );
    assert_eq!(
        tip_positions::<Sse2>((), &b, &c[15 * 9..16 * 9], &mut tips[..3]),
        Err(BatchError::row(0, Error::NonFinite(Quantity::Count)))
    );
    assert_eq!(
        tip_positions::<Sse2>((), &b, &c[..10], &mut tips),
        Err(BatchError::Length {
            what: "counts",
            expected: 9,
            found: 10
        })
    );
}

/// A robot with a model the kernel has no form for runs row by row through the scalar
/// path, with the same results and errors.
#[test]
fn scalar_only_robots_give_the_scalar_answer() {
    let r = robot();
    let b = BatchRobot {
        scalar_only: true,
        ..BatchRobot::new(&r)
    };
    let n = 21;
    let mut c = counts(n, 9, 120, 5);
    let mut tips = vec![0.0; n * 3];
    tip_positions::<Sse2>((), &b, &c, &mut tips).unwrap();
    for (row, t) in c.chunks_exact(9).zip(tips.chunks_exact(3)) {
        assert_eq!(t, r.tip(row).unwrap().as_slice());
    }
    let mut frames = vec![0.0; n * 48];
    poses::<Sse2>((), &b, &c, Frames::Sections, &mut frames).unwrap();
    assert_eq!(
        frames[48 * 20 + 32 + 3],
        r.pose(&c[20 * 9..]).unwrap().translation.x
    );
    c[9 * 5] = f64::NAN;
    assert_eq!(
        tip_positions::<Sse2>((), &b, &c, &mut tips),
        Err(BatchError::row(5, Error::NonFinite(Quantity::Count)))
    );
}

#[test]
fn frames_agree_with_the_scalar_path() {
    let r = robot();
    let b = BatchRobot::new(&r);
    let n = 51;
    let c = counts(n, 9, 120, 17);
    let mut all = vec![0.0; n * 48];
    let mut tip = vec![0.0; n * 16];
    poses::<f64>((), &b, &c, Frames::Sections, &mut all).unwrap();
    poses::<Sse2>((), &b, &c, Frames::Tip, &mut tip).unwrap();
    let mut want = [Pose::identity(); MAX_SECTIONS];
    let mut worst = 0.0f64;
    for i in 0..n {
        let row = &c[i * 9..i * 9 + 9];
        r.section_poses(row, &mut want).unwrap();
        let pose = r.pose(row).unwrap();
        for (j, w) in want[..3].iter().chain([&pose]).enumerate() {
            let got = if j < 3 {
                &all[i * 48 + 16 * j..i * 48 + 16 * j + 16]
            } else {
                &tip[i * 16..i * 16 + 16]
            };
            let mut m = [0.0; 16];
            write_pose(w, &mut m);
            for k in 0..16 {
                worst = worst.max((got[k] - m[k]).abs());
            }
        }
    }
    assert!(worst < 1e-12, "{worst}");
}

/// `Robot::tip` (the scalar path, polynomial arc factors up to a full turn, libm
/// beyond) against the formulas as written (`Robot::pose`), in f64 and f32.
#[test]
fn scalar_tip_agrees_with_the_formulas_as_written() {
    let big = CalibratedSection {
        section: Section::thesis_distal(),
        model: CountModel::Planar(PlanarModel { m: -1e-5, n: 0.0 }),
    };
    let r = Robot::new(
        &[
            CalibratedSection {
                section: Section::thesis_base(),
                model: poly(),
            },
            big,
            big,
        ],
        cable_core::THESIS_SECTION_OFFSET_RAD,
    )
    .unwrap();
    let n = 2000;
    let mut c = counts(n, 9, 4000, 21);
    // the 27-term base inside its data's scale, the planar sections bent up to ~20 rad
    for (i, v) in c.iter_mut().enumerate() {
        if i % 9 < 3 {
            *v = (*v / 40.0).floor();
        }
    }
    let mut arcs = [cable_core::Arc::straight(1.0).unwrap(); 3];
    let (mut beyond, mut worst) = (0, 0.0f64);
    for row in c.chunks_exact(9) {
        if r.arcs(row, &mut arcs).is_err() {
            continue;
        }
        beyond += arcs.iter().any(|a| a.bending_angle() > PHI_MAX) as usize;
        let (a, b) = (r.tip(row).unwrap(), r.pose(row).unwrap().translation);
        worst = worst.max((a - b).abs().max());
    }
    assert!(beyond > 100 && beyond < n, "{beyond}");
    assert!(worst < 1e-12, "{worst}");

    let s32 = CalibratedSection {
        section: Section::<f32>::thesis_distal(),
        model: CountModel::Planar(PlanarModel::<f32>::thesis_distal()),
    };
    let r32 = Robot::new(&[s32, s32, s32], -0.7f32).unwrap();
    let mut worst = 0.0f32;
    for row in c.chunks_exact(9) {
        let row: Vec<f32> = row.iter().map(|&v| (v / 100.0) as f32).collect();
        let (a, b) = (r32.tip(&row).unwrap(), r32.pose(&row).unwrap().translation);
        worst = worst.max((a - b).abs().max());
    }
    assert!(worst < 1e-5, "{worst}");
}
