//! Tests of the solver on planar and 27-term robots.

use nalgebra::Vector3;

use super::limits::maximal_faces;
use super::*;
use crate::error::{Error, Quantity};
use crate::fit::FitError;
use crate::model::{CountDomain, CountModel, PlanarModel, Poly27};
use crate::robot::CalibratedSection;
use crate::robot::Robot;
use crate::section::Section;

fn planar_robot() -> Robot<f64> {
    crate::robot::thesis_planar_robot(crate::THESIS_SECTION_OFFSET_RAD)
}

fn lcg(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*state >> 11) as f64) / ((1u64 << 53) as f64)
}

#[test]
fn maximal_faces_of_patterns() {
    // the thesis' middle data: every pattern but "all three" (and "none")
    assert_eq!(maximal_faces(0b0111_1110), (1 << 3) | (1 << 5) | (1 << 6));
    assert_eq!(maximal_faces(0xff), 1 << 7);
    assert_eq!(maximal_faces(0b1000_0000), 1 << 7);
    assert_eq!(maximal_faces(0b0001_0110), (1 << 1) | (1 << 2) | (1 << 4));
    assert_eq!(maximal_faces(0b0000_0001), 1);
}

#[test]
fn limits_from_a_middle_like_domain() {
    let domain = CountDomain {
        range: [[0.0f64, 66.0], [0.0, 108.0], [0.0, 46.0]],
        patterns: 0b0111_1110,
    };
    let lim = SectionLimits::from_domain(&domain);
    assert_eq!(lim.upper, [66.0, 108.0, 46.0]);
    assert!(lim.contains([10.0, 20.0, 0.0]));
    assert!(lim.contains([0.0, 0.0, 0.0]));
    assert!(!lim.contains([10.0, 20.0, 1.0]), "unseen pattern");
    assert!(!lim.contains([70.0, 0.0, 0.0]), "outside the range");
    assert!(!lim.contains([-1.0, 0.0, 0.0]));
    // the unseen pattern loses its smallest count
    assert_eq!(
        lim.project([10.0, 20.0, 1.0], lim.face_of([10.0, 20.0, 1.0])),
        [10.0, 20.0, 0.0]
    );
    let planar = SectionLimits::from_model(&CountModel::Planar(PlanarModel::<f64>::thesis_distal()));
    assert!(planar.contains([1e4, 3.0, 7.0]));
    assert!(!planar.contains([-0.5, 3.0, 7.0]));
}

#[test]
fn envelope_leverage_is_the_hat_value() {
    let mut st = 5u64;
    let mut counts = [[0.0f64; 3]; 60];
    for c in counts.iter_mut() {
        *c = [
            (lcg(&mut st) * 50.0).round(),
            (lcg(&mut st) * 60.0).round(),
            (lcg(&mut st) * 40.0).round(),
        ];
    }
    let env = CoverageEnvelope::from_training_counts(&counts, 1.0).unwrap();
    // hat values of the training rows: in [0, 1] and summing to the rank (27)
    let sum: f64 = counts.iter().map(|c| env.leverage(*c)).sum();
    assert!((sum - 27.0).abs() < 1e-6, "{sum}");
    assert!(counts.iter().all(|c| env.leverage(*c) <= 1.0 + 1e-9));
    assert!(!env.contains([500.0, 500.0, 500.0]));
    assert!(!env.seeds().is_empty() && env.seeds().iter().all(|s| env.contains(*s)));
    // gradient against central differences, full and masked
    for c in [[10.0, 20.0, 5.0], [30.0, 0.0, 12.0], [0.0, 0.0, 0.0]] {
        let (h, g) = env.leverage_with_gradient(c);
        assert!((h - env.leverage(c)).abs() < 1e-12);
        for i in 0..3 {
            let (mut p, mut q) = (c, c);
            p[i] += 1e-4;
            q[i] -= 1e-4;
            let fd = (env.leverage(p) - env.leverage(q)) / 2e-4;
            assert!(
                (fd - g[i]).abs() < 1e-6 * (1.0 + g[i].abs()),
                "{c:?} {i}: {fd} {}",
                g[i]
            );
        }
        let (hm, gm) = env.leverage_with_gradient_masked(c, 0b101);
        assert!((hm - h).abs() < 1e-12 * (1.0 + h));
        assert!((gm[0] - g[0]).abs() < 1e-9 * (1.0 + g[0].abs()) && gm[1] == 0.0);
    }
    // never-excited directions are (nearly) infinitely uncertain
    let mut pairs = [[0.0f64; 3]; 40];
    for (i, c) in pairs.iter_mut().enumerate() {
        c[i % 3] = 1.0 + (i / 3) as f64;
        c[(i + 1) % 3] = (i % 7) as f64;
    }
    let env2 = CoverageEnvelope::from_training_counts(&pairs, 1.0).unwrap();
    assert!(env2.leverage([5.0, 5.0, 5.0]) > 1e6);
    assert!(env2.leverage([5.0, 3.0, 0.0]) < 1.0);
    assert_eq!(
        CoverageEnvelope::<f64>::from_training_counts(&[], 1.0).unwrap_err(),
        FitError::NoRows
    );
}

#[test]
fn round_trip_planar_robot() {
    let robot = planar_robot();
    let solver = IkSolver::new(&robot);
    let mut st = 9u64;
    for _ in 0..200 {
        let truth: [f64; 6] = core::array::from_fn(|_| lcg(&mut st) * 60.0);
        let start: [f64; 6] = core::array::from_fn(|_| lcg(&mut st) * 60.0);
        let p = robot.tip(&truth).unwrap();
        let sol = solver.solve(&IkTarget::position(p), &start).unwrap();
        assert!(sol.converged, "{sol:?}");
        assert_eq!(sol.status, IkStatus::Converged);
        assert!(sol.residual <= solver.options.tolerance);
        assert!((robot.tip(sol.counts()).unwrap() - p).norm() <= solver.options.tolerance);
        assert!(solver.is_supported(sol.counts()));
    }
}

#[test]
fn tangent_targets() {
    let robot = planar_robot();
    let solver = IkSolver::new(&robot);
    let mut st = 21u64;
    for _ in 0..50 {
        let truth: [f64; 6] = core::array::from_fn(|_| lcg(&mut st) * 50.0);
        let pose = robot.pose(&truth).unwrap();
        let t = pose.rotation.column(2).into_owned() * 3.0; // any length
        let sol = solver
            .solve(&IkTarget::with_tangent(pose.translation, t), &[0.0; 6])
            .unwrap();
        assert!(sol.converged, "{sol:?}");
        assert!(sol.tangent_error <= solver.options.tangent_tolerance);
        let got = robot.pose(sol.counts()).unwrap().rotation.column(2).into_owned();
        assert!(got.dot(&t.normalize()) > 1.0 - 1e-8);
    }
}

#[test]
fn current_configuration_that_already_reaches_is_returned() {
    let robot = planar_robot();
    let solver = IkSolver::new(&robot);
    let c = [10.0, 0.0, 5.0, 0.0, 20.0, 3.0];
    let sol = solver
        .solve(&IkTarget::position(robot.tip(&c).unwrap()), &c)
        .unwrap();
    assert_eq!(sol.counts(), &c);
    assert_eq!(sol.iterations, 0);
}

#[test]
fn deterministic_and_unreachable() {
    let robot = planar_robot();
    let solver = IkSolver::new(&robot);
    let far = IkTarget::position(Vector3::new(0.0, 0.0, 5.0));
    let a = solver.solve(&far, &[1.0; 6]).unwrap();
    let b = solver.solve(&far, &[1.0; 6]).unwrap();
    assert_eq!(a, b);
    assert!(!a.converged);
    assert_eq!(a.status, IkStatus::Unreachable);
    assert!(a.counts().iter().all(|c| c.is_finite() && *c >= 0.0));
    // the closest reachable point to a target far above is (nearly) straight up
    let tip = robot.tip(a.counts()).unwrap();
    assert!((a.residual - (5.0 - tip.z)).abs() < 1e-3 * 5.0);
    assert!(tip.z > 0.75, "{tip:?}");
}

#[test]
fn invalid_input_is_an_error() {
    let solver = IkSolver::new(&planar_robot());
    let ok = IkTarget::position(Vector3::new(0.0, 0.0, 0.7));
    assert_eq!(solver.solve(&ok, &[0.0; 3]).unwrap_err(), Error::CountsLength);
    assert_eq!(
        solver.solve(&ok, &[f64::NAN; 6]).unwrap_err(),
        Error::NonFinite(Quantity::Count)
    );
    let nan = IkTarget::position(Vector3::new(f64::NAN, 0.0, 0.7));
    assert_eq!(
        solver.solve(&nan, &[0.0; 6]).unwrap_err(),
        Error::NonFinite(Quantity::Target)
    );
    let zero_t = IkTarget::with_tangent(Vector3::new(0.0, 0.0, 0.7), Vector3::zeros());
    assert_eq!(
        solver.solve(&zero_t, &[0.0; 6]).unwrap_err(),
        Error::NonFinite(Quantity::Target)
    );
    let mut s2 = solver.clone();
    assert!(s2
        .set_limits(
            5,
            SectionLimits {
                lower: [0.0; 3],
                upper: [1.0; 3],
                faces: 1 << 7
            }
        )
        .is_err());
    assert!(s2
        .set_limits(
            0,
            SectionLimits {
                lower: [2.0; 3],
                upper: [1.0; 3],
                faces: 1 << 7
            }
        )
        .is_err());
}

#[test]
fn straight_line_path_is_continuous() {
    let robot = planar_robot();
    let solver = IkSolver::new(&robot);
    let start = [20.0, 0.0, 5.0, 0.0, 10.0, 0.0];
    let goal = robot.tip(&[0.0, 30.0, 0.0, 25.0, 0.0, 4.0]).unwrap();
    let p0 = robot.tip(&start).unwrap();
    let step = 0.005;
    let n = solver.path_steps(&start, &[goal], step).unwrap();
    assert_eq!(n, ((goal - p0).norm() / step).ceil() as usize);
    let mut out = [solver.solve(&IkTarget::position(p0), &start).unwrap(); 256];
    assert_eq!(
        solver.path(&start, &[goal], step, &mut out[..n - 1]).unwrap_err(),
        Error::OutputLength
    );
    assert_eq!(solver.path(&start, &[goal], step, &mut out).unwrap(), n);
    let mut prev = start;
    for (i, s) in out[..n].iter().enumerate() {
        assert!(s.converged, "step {i}");
        let target = p0 + (goal - p0) * ((i + 1) as f64 / n as f64);
        assert!((robot.tip(s.counts()).unwrap() - target).norm() < 1e-5);
        let jump = s
            .counts()
            .iter()
            .zip(prev.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(jump < 10.0, "step {i}: jump of {jump} counts");
        prev.copy_from_slice(s.counts());
    }
}

#[test]
fn poly27_faces_are_respected() {
    // a middle-like section: linear model, data never pulls all three tendons
    let mut c = [[0.0; 4]; 27];
    for (ch, k) in [(0usize, 9usize), (1, 3), (2, 1)] {
        c[k][0] = -2e-4;
        c[k][1 + ch] = -1.3e-5;
    }
    let domain = CountDomain {
        range: [[0.0, 100.0]; 3],
        patterns: 0b0111_1110,
    };
    let sec = CalibratedSection {
        section: Section::thesis_middle(),
        model: CountModel::Poly27(Poly27 {
            coefficients: c,
            domain,
        }),
    };
    let robot = Robot::new(&[sec, sec], -0.7).unwrap();
    let solver = IkSolver::new(&robot);
    let mut st = 3u64;
    for _ in 0..100 {
        let mut truth: [f64; 6] = core::array::from_fn(|_| lcg(&mut st) * 80.0);
        truth[(lcg(&mut st) * 3.0) as usize] = 0.0;
        truth[3 + (lcg(&mut st) * 3.0) as usize] = 0.0;
        // a start with all three counts pulled (unsupported) is projected first
        let start: [f64; 6] = core::array::from_fn(|_| 5.0 + lcg(&mut st) * 50.0);
        let sol = solver
            .solve(&IkTarget::position(robot.tip(&truth).unwrap()), &start)
            .unwrap();
        assert!(solver.is_supported(sol.counts()));
        for j in 0..2 {
            assert!(sol.counts()[3 * j..3 * j + 3].contains(&0.0));
        }
        assert!(sol.converged, "{sol:?}");
    }
}

#[test]
fn f32_solver_works() {
    let m = CalibratedSection {
        section: Section::<f32>::thesis_distal(),
        model: CountModel::Planar(PlanarModel::thesis_distal()),
    };
    let robot = Robot::new(&[m], 0.0f32).unwrap();
    let solver = IkSolver::new(&robot);
    let truth = [20.0f32, 0.0, 7.0];
    let p = robot.tip(&truth).unwrap();
    let sol = solver.solve(&IkTarget::position(p), &[1.0, 1.0, 1.0]).unwrap();
    assert!(sol.converged, "{sol:?}");
    assert!(sol.residual <= solver.options.tolerance);
}

/// A middle-like 27-term section (no pattern with all three tendons) with an envelope of
/// 300 training rows: more than a pool holds.
fn enveloped_section() -> (CalibratedSection<f64>, CoverageEnvelope<f64>) {
    let mut c = [[0.0; 4]; 27];
    for (ch, k) in [(0usize, 9usize), (1, 3), (2, 1)] {
        c[k][0] = -2e-4;
        c[k][1 + ch] = -1.3e-5;
    }
    c[4][1] = 2e-8; // s2 s3: curved
    let mut st = 11u64;
    let rows: [[f64; 3]; 300] = core::array::from_fn(|i| {
        let mut r: [f64; 3] = core::array::from_fn(|_| lcg(&mut st) * 100.0);
        r[i % 3] = 0.0;
        r
    });
    let sec = CalibratedSection {
        section: Section::thesis_middle(),
        model: CountModel::Poly27(Poly27 {
            coefficients: c,
            domain: CountDomain {
                range: [[0.0, 100.0]; 3],
                patterns: 0b0111_1110,
            },
        }),
    };
    (sec, CoverageEnvelope::from_training_counts(&rows, 1.0).unwrap())
}

#[test]
fn seed_table_is_deterministic_supported_and_within_capacity() {
    let (sec, env) = enveloped_section();
    let build = |sections: usize| {
        let robot = Robot::new(&[sec; 3][..sections], -0.7).unwrap();
        let mut solver = IkSolver::new(&robot);
        for j in 0..sections {
            solver.set_envelope(j, env).unwrap();
        }
        solver
    };
    for sections in 1..=3 {
        let a = build(sections);
        let b = build(sections);
        assert_eq!(a.seeds(), b.seeds(), "{sections} sections: not deterministic");
        let t = a.seeds();
        assert!(!t.is_empty() && t.len() <= SEED_TABLE);
        let n = a.robot().count_len();
        for j in 0..sections {
            // the envelope keeps at most ENVELOPE_SEEDS rows; the pool adds grid points
            assert!(t.pool_len(j) <= SEED_POOL && t.pool_len(j) > 0);
            assert_eq!(t.pool(j).len(), t.pool_len(j));
            assert!(t.pool(j).iter().all(|&c| a.is_section_supported(j, c)));
        }
        assert_eq!(t.pool_len(sections), 0);
        for i in 0..t.len() {
            let (counts, tip) = t.get(i).unwrap();
            assert!(a.is_supported(&counts[..n]), "seed {i}");
            assert!(counts[n..].iter().all(|&c| c == 0.0));
            assert!((a.robot().tip(&counts[..n]).unwrap() - tip).norm() < 1e-12);
        }
        assert!(t.get(t.len()).is_none());
        // one section: every pool entry is a configuration; more: the table is full
        if sections == 1 {
            assert_eq!(t.len(), t.pool_len(0));
        } else {
            assert_eq!(t.len(), SEED_TABLE);
        }
    }
    // 300 rows (those inside the envelope), more than a pool: the training rows take
    // seven eighths of it, the grid the rest
    assert!(env.seeds().len() > 200 && env.seeds().len() <= ENVELOPE_SEEDS);
    let pool = build(1).seeds().pool_len(0);
    assert!(pool > SEED_POOL * 7 / 8 && pool <= SEED_POOL, "{pool}");
}

#[test]
fn a_far_current_configuration_does_not_go_first() {
    let (sec, env) = enveloped_section();
    let robot = Robot::new(&[sec, sec], -0.7).unwrap();
    let mut solver = IkSolver::new(&robot);
    solver.set_envelope(0, env).unwrap();
    solver.set_envelope(1, env).unwrap();
    // a seed's own tip: the nearest seed reaches it at once, whatever the current
    // configuration, in the fewest iterations
    let (counts, tip) = solver.seeds().get(100).unwrap();
    let far = [0.0; 6];
    let sol = solver.solve(&IkTarget::position(tip), &far).unwrap();
    assert!(sol.converged && sol.starts == 1 && sol.iterations == 0, "{sol:?}");
    // a current configuration at the target goes first
    let sol = solver.solve(&IkTarget::position(tip), &counts[..6]).unwrap();
    assert!(sol.converged && sol.starts == 1 && sol.iterations == 0, "{sol:?}");
    assert_eq!(sol.counts(), &counts[..6]);
}
