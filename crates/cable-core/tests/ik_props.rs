//! Inverse and differential kinematics on robots built from the thesis data: the distal
//! section fitted to Appendix A, the middle section to Appendix B (the 124 rows of the
//! thesis' fit) and a synthetic base. Success rates of FK -> IK -> FK round trips on
//! targets near the measured configurations, Jacobians against central differences
//! (straight poses included), limits, determinism, unreachable targets and paths.
//!
//! Run `cargo test -p cable-core --test ik_props -- --nocapture` to see the rates.

use std::path::PathBuf;

use cable_core::jacobian::arc_jacobian;
use cable_core::nalgebra::{Matrix3, Vector3};
use cable_core::{
    Arc, CalibratedSection, CountDomain, CountModel, CoverageEnvelope, IkSolver, IkStatus, IkTarget, Poly27,
    Poly27Fit, Robot, Section, SectionLimits, THESIS_SECTION_OFFSET_RAD,
};
use proptest::prelude::*;
use proptest::test_runner::{Config as ProptestConfig, RngSeed};
use std::sync::OnceLock;

/// Training counts of one section.
struct Data {
    counts: Vec<[f64; 3]>,
}

fn data_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../data")
        .join(name)
}

/// Reads an Appendix A/B CSV (row,sigma1,sigma2,sigma3,phi_deg,lambda_cm,theta_deg[,in_thesis_fit])
/// and fits the 27-term model to c = max(l), modeled = l - c (listing D.6).
fn fitted_section(file: &str, section: Section<f64>) -> (CalibratedSection<f64>, Data) {
    let text = std::fs::read_to_string(data_path(file)).expect("data file");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let (s1, s2, s3) = (
        col("sigma1").unwrap(),
        col("sigma2").unwrap(),
        col("sigma3").unwrap(),
    );
    let (phi, lam, th) = (
        col("phi_deg").unwrap(),
        col("lambda_cm").unwrap(),
        col("theta_deg").unwrap(),
    );
    let keep = col("in_thesis_fit");
    let mut counts = Vec::new();
    let mut targets = Vec::new();
    for line in lines.filter(|l| !l.trim().is_empty()) {
        let f: Vec<&str> = line.split(',').collect();
        if let Some(k) = keep {
            if f[k].trim() != "true" {
                continue;
            }
        }
        let v = |i: usize| f[i].trim().parse::<f64>().unwrap();
        let arc = Arc::from_radius(v(lam) / 100.0, v(phi).to_radians(), v(th).to_radians()).unwrap();
        let a = section.actuation(&arc);
        counts.push([v(s1), v(s2), v(s3)]);
        targets.push([a.compression, a.modeled[0], a.modeled[1], a.modeled[2]]);
    }
    let fit = Poly27Fit::fit(&counts, &targets).unwrap();
    (
        CalibratedSection {
            section,
            model: CountModel::Poly27(fit.model),
        },
        Data { counts },
    )
}

/// The synthetic base: L0 = 0.60 m, no springs, l_i = m (sigma_i - mean sigma),
/// m = -1e-5 m/count, c = 0, counts in [0, 150], every pattern.
fn synthetic_base() -> CalibratedSection<f64> {
    let m = -1.0e-5;
    let mut coefficients = [[0.0; 4]; 27];
    // rows of sigma1, sigma2, sigma3: k = 9, 3, 1
    for (ch, k) in [(0usize, 9usize), (1, 3), (2, 1)] {
        for i in 0..3 {
            coefficients[k][1 + i] = if i == ch { m * 2.0 / 3.0 } else { -m / 3.0 };
        }
    }
    let domain = CountDomain {
        range: [[0.0, 150.0]; 3],
        patterns: 0xff,
    };
    CalibratedSection {
        section: Section::thesis_base(),
        model: CountModel::Poly27(Poly27 { coefficients, domain }),
    }
}

/// A robot with its solver and the training counts of each section (None: synthetic).
struct Bench {
    name: &'static str,
    /// Boxed: a solver is about 270 KB (f64), three of them do not fit a test thread's
    /// stack while the array is built.
    solver: Box<IkSolver<f64>>,
    data: Vec<Option<Data>>,
}

fn bench(sections: usize) -> Bench {
    let (distal, dd) = fitted_section("appendix_a_distal.csv", Section::thesis_distal());
    let (middle, md) = fitted_section("appendix_b_middle.csv", Section::thesis_middle());
    let (secs, data, name): (Vec<CalibratedSection<f64>>, Vec<Option<Data>>, &str) = match sections {
        1 => (vec![distal], vec![Some(dd)], "distal"),
        2 => (vec![middle, distal], vec![Some(md), Some(dd)], "middle+distal"),
        _ => (
            vec![synthetic_base(), middle, distal],
            vec![None, Some(md), Some(dd)],
            "base+middle+distal",
        ),
    };
    let robot = Robot::new(&secs, THESIS_SECTION_OFFSET_RAD).unwrap();
    let mut solver = Box::new(IkSolver::new(&robot));
    for (j, d) in data.iter().enumerate() {
        if let Some(d) = d {
            solver
                .set_envelope(j, CoverageEnvelope::from_training_counts(&d.counts, 1.0).unwrap())
                .unwrap();
        }
    }
    Bench { name, solver, data }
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
    fn index(&mut self, n: usize) -> usize {
        ((self.next() * n as f64) as usize).min(n - 1)
    }
}

/// Counts near the measured configurations: a data row of each section plus a uniform
/// perturbation of +-3 counts, clamped into the supported region (box, then the face
/// keeping the largest counts, then shrunk towards the row until inside the envelope).
/// The synthetic base draws uniformly from its box.
fn sample_near_data(b: &Bench, rng: &mut Lcg) -> Vec<f64> {
    let mut out = Vec::new();
    for (j, d) in b.data.iter().enumerate() {
        let lim: &SectionLimits<f64> = b.solver.limits(j).unwrap();
        let c = match d {
            None => [rng.next() * 150.0, rng.next() * 150.0, rng.next() * 150.0],
            Some(d) => {
                let row = d.counts[rng.index(d.counts.len())];
                let delta = [
                    rng.next() * 6.0 - 3.0,
                    rng.next() * 6.0 - 3.0,
                    rng.next() * 6.0 - 3.0,
                ];
                let at = |t: f64| -> [f64; 3] {
                    let mut c: [f64; 3] =
                        std::array::from_fn(|i| (row[i] + t * delta[i]).clamp(lim.lower[i], lim.upper[i]));
                    if !lim.contains(c) {
                        // unseen pattern: release the smallest count
                        let k = (0..3).min_by(|&a, &b| c[a].total_cmp(&c[b])).unwrap();
                        c[k] = 0.0;
                    }
                    c
                };
                let mut t = 1.0;
                let mut c = at(t);
                let mut tries = 0;
                while !(b.solver.is_section_supported(j, c)) && tries < 60 {
                    t *= 0.7;
                    c = at(t);
                    tries += 1;
                }
                c
            }
        };
        out.extend_from_slice(&c);
    }
    out
}

/// Success statistics of one protocol.
#[derive(Default, Debug)]
struct Stats {
    n: usize,
    success: usize,
    converged: usize,
    supported: usize,
    worst_residual: f64,
    iterations: usize,
    starts: usize,
}

/// FK of counts near the data -> IK from another configuration near the data -> FK.
fn round_trips(b: &Bench, trials: usize, seed: u64, from_rest: bool) -> Stats {
    let mut rng = Lcg(seed);
    let mut s = Stats::default();
    let robot = b.solver.robot();
    for _ in 0..trials {
        let truth = sample_near_data(b, &mut rng);
        let start = if from_rest {
            vec![0.0; truth.len()]
        } else {
            sample_near_data(b, &mut rng)
        };
        let target = robot.tip(&truth).unwrap();
        let sol = b.solver.solve(&IkTarget::position(target), &start).unwrap();
        let achieved = robot.tip(sol.counts()).unwrap();
        let residual = (achieved - target).norm();
        assert!((residual - sol.residual).abs() < 1e-12);
        let supported = b.solver.is_supported(sol.counts());
        s.n += 1;
        s.converged += sol.converged as usize;
        s.supported += supported as usize;
        s.success += (sol.converged && residual < 1e-4 && supported) as usize;
        if sol.converged {
            s.worst_residual = s.worst_residual.max(residual);
        }
        s.iterations += sol.iterations;
        s.starts += sol.starts;
    }
    s
}

#[test]
fn success_rates_near_measured_configurations() {
    for sections in [1, 2, 3] {
        let b = bench(sections);
        for from_rest in [false, true] {
            let s = round_trips(&b, 1000, 42 + sections as u64, from_rest);
            let rate = s.success as f64 / s.n as f64;
            println!(
                "{:>20} start={:<14} success {:.1}% ({}/{}), converged {}, supported {}, worst converged residual {:.2e} m, mean iterations {:.1}, mean starts {:.2}",
                b.name,
                if from_rest { "zero counts" } else { "other config" },
                100.0 * rate,
                s.success,
                s.n,
                s.converged,
                s.supported,
                s.worst_residual,
                s.iterations as f64 / s.n as f64,
                s.starts as f64 / s.n as f64
            );
            assert_eq!(s.supported, s.n, "limits violated");
            assert!(rate >= 0.99, "{}: success {rate}", b.name);
        }
    }
}

/// The three test robots, built once.
fn benches() -> &'static [Bench; 3] {
    static B: OnceLock<[Bench; 3]> = OnceLock::new();
    B.get_or_init(|| [bench(1), bench(2), bench(3)])
}

/// Fixed-seed configuration: the IK properties are checked on the same cases every run
/// (a >= 99% success rate is a statistical target, so a random seed would be flaky).
fn fixed(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        rng_seed: RngSeed::Fixed(20140807),
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

fn vee_body(r: &Matrix3<f64>, dr: &Matrix3<f64>) -> Vector3<f64> {
    let w = r.transpose() * dr;
    Vector3::new(
        0.5 * (w[(2, 1)] - w[(1, 2)]),
        0.5 * (w[(0, 2)] - w[(2, 0)]),
        0.5 * (w[(1, 0)] - w[(0, 1)]),
    )
}

/// A bending-vector component: exactly 0, tiny (near straight), or anything.
fn bend() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), -1e-7..1e-7f64, -1e-3..1e-3f64, -2.5..2.5f64]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    /// The section Jacobian in (u_x, u_y, s) against central differences of the
    /// transform (eq. 5.45), at, near and away from zero curvature.
    #[test]
    fn arc_jacobian_matches_central_differences(ux in bend(), uy in bend(), s in 0.1..0.8f64) {
        let j = arc_jacobian(ux, uy, s);
        let eps = 1e-6;
        for k in 0..3 {
            let (mut p, mut m) = ([ux, uy, s], [ux, uy, s]);
            p[k] += eps;
            m[k] -= eps;
            let (tp, tm) = (arc_jacobian(p[0], p[1], p[2]).pose, arc_jacobian(m[0], m[1], m[2]).pose);
            let dp = (tp.translation - tm.translation) / (2.0 * eps);
            let dw = vee_body(&j.pose.rotation, &((tp.rotation - tm.rotation) / (2.0 * eps)));
            prop_assert!((dp - j.position.column(k)).norm() < 1e-8, "position col {}: {:e}", k, (dp - j.position.column(k)).norm());
            prop_assert!((dw - j.angular_body.column(k)).norm() < 1e-8, "angular col {}", k);
        }
        // and the pose is eq. 5.45 itself, to rounding: the two forms of the rotation
        // differ by up to 1.6e-15 (7 ulps of 1) over 2 million draws of these ranges
        // (1.1e-15 at ux = -4.3e-8, uy = 2.50, s = 0.28, which a CI run drew)
        let t = Arc::from_bending_vector(ux, uy, s).unwrap().transform();
        prop_assert!((t.translation - j.pose.translation).norm() < 1e-15);
        prop_assert!((t.rotation - j.pose.rotation).abs().max() < 4e-15);
    }

    /// Tip Jacobian with respect to the observed tendon length changes, at and near the
    /// straight configuration (all changes equal), against central differences.
    #[test]
    fn observed_length_jacobian_near_straight(common in -0.02..0.0f64, d in prop::array::uniform3(prop_oneof![Just(0.0), -1e-9..1e-9f64, -3e-3..3e-3f64])) {
        let sec = Section::<f64>::thesis_distal();
        let obs = [common + d[0], common + d[1], common + d[2]];
        let j = sec.jacobian_from_observed(obs).unwrap();
        let eps = 1e-8;
        for k in 0..3 {
            let (mut p, mut m) = (obs, obs);
            p[k] += eps;
            m[k] -= eps;
            let tp = sec.jacobian_from_observed(p).unwrap().pose;
            let tm = sec.jacobian_from_observed(m).unwrap().pose;
            let dp = (tp.translation - tm.translation) / (2.0 * eps);
            let dw = vee_body(&j.pose.rotation, &((tp.rotation - tm.rotation) / (2.0 * eps)));
            let col = j.position.column(k);
            prop_assert!((dp - col).norm() < 1e-6 * (1.0 + col.norm()), "col {}: {:e}", k, (dp - col).norm());
            prop_assert!((dw - j.angular_body.column(k)).norm() < 1e-5 * (1.0 + j.angular_body.column(k).norm()));
        }
    }
}

proptest! {
    #![proptest_config(fixed(96))]

    /// The 3 x 3S tip Jacobian of the thesis robots with respect to the counts against
    /// central differences of forward kinematics, near the measured configurations and
    /// with the base exactly straight (equal base counts).
    #[test]
    fn robot_jacobian_matches_central_differences(which in 0usize..3, seed in any::<u64>(), straight_base in any::<bool>()) {
        let b = &benches()[which];
        let robot = b.solver.robot();
        let mut counts = sample_near_data(b, &mut Lcg(seed));
        if which == 2 && straight_base {
            let v = counts[0];
            counts[1] = v;
            counts[2] = v;
            let arc = robot.section(0).unwrap().arc([v, v, v]).unwrap();
            prop_assert_eq!(arc.curvature(), 0.0);
        }
        let j = robot.tip_jacobian(&counts).unwrap();
        let pose = robot.pose(&counts).unwrap();
        prop_assert!((pose.translation - j.pose.translation).norm() < 1e-14);
        let eps = 1e-3;
        for k in 0..counts.len() {
            let (mut p, mut m) = (counts.clone(), counts.clone());
            p[k] += eps;
            m[k] -= eps;
            let (tp, tm) = (robot.pose(&p).unwrap(), robot.pose(&m).unwrap());
            let dp = (tp.translation - tm.translation) / (2.0 * eps);
            let dw = vee_body(&pose.rotation, &((tp.rotation - tm.rotation) / (2.0 * eps)));
            let col = j.position.column(k);
            prop_assert!((dp - col).norm() < 1e-9 + 1e-5 * col.norm(), "position col {}: {:e} of {:e}", k, (dp - col).norm(), col.norm());
            let wc = j.angular_body.column(k);
            prop_assert!((dw - wc).norm() < 1e-9 + 1e-5 * wc.norm(), "angular col {}", k);
        }
    }

    /// FK -> IK -> FK round trips from configurations near the measured ones, warm
    /// started from another such configuration: converged to the tolerance, inside the
    /// supported region, and the reported residual is the forward-kinematics one.
    #[test]
    fn round_trip_near_measured_configurations(which in 0usize..3, seed in any::<u64>()) {
        let b = &benches()[which];
        let robot = b.solver.robot();
        let mut rng = Lcg(seed);
        let truth = sample_near_data(b, &mut rng);
        let start = sample_near_data(b, &mut rng);
        let target = robot.tip(&truth).unwrap();
        let sol = b.solver.solve(&IkTarget::position(target), &start).unwrap();
        let residual = (robot.tip(sol.counts()).unwrap() - target).norm();
        prop_assert!((residual - sol.residual).abs() < 1e-12);
        prop_assert!(b.solver.is_supported(sol.counts()));
        prop_assert!(sol.converged, "{:?}", sol);
        prop_assert!(residual <= b.solver.options.tolerance);
    }

    /// Any target at all (reachable or not): finite counts inside the supported region,
    /// the same answer twice, and `converged` exactly when the tolerance was reached.
    #[test]
    fn limits_hold_and_answers_repeat_for_any_target(
        which in 0usize..3,
        seed in any::<u64>(),
        x in -1.5..1.5f64, y in -1.5..1.5f64, z in -0.5..2.0f64,
    ) {
        let b = &benches()[which];
        let start = sample_near_data(b, &mut Lcg(seed));
        let target = IkTarget::position(Vector3::new(x, y, z));
        let a = b.solver.solve(&target, &start).unwrap();
        let again = b.solver.solve(&target, &start).unwrap();
        prop_assert_eq!(a, again);
        prop_assert!(a.counts().iter().all(|c| c.is_finite()));
        prop_assert!(b.solver.is_supported(a.counts()));
        prop_assert!(a.residual.is_finite());
        prop_assert_eq!(a.converged, a.status == IkStatus::Converged);
        prop_assert_eq!(a.converged, a.residual <= b.solver.options.tolerance);
    }
}

#[test]
fn unreachable_targets_return_the_closest_supported_configuration() {
    for b in benches() {
        let robot = b.solver.robot();
        let start = vec![0.0; robot.count_len()];
        for target in [
            Vector3::new(0.0, 0.0, 3.0),
            Vector3::new(2.0, -1.0, 0.2),
            Vector3::new(0.0, 0.0, -1.0),
        ] {
            let sol = b.solver.solve(&IkTarget::position(target), &start).unwrap();
            assert!(
                matches!(sol.status, IkStatus::Unreachable | IkStatus::IterationLimit),
                "{} {target:?}",
                b.name
            );
            assert!(!sol.converged);
            assert!(b.solver.is_supported(sol.counts()));
            let tip = robot.tip(sol.counts()).unwrap();
            assert!(((tip - target).norm() - sol.residual).abs() < 1e-12);
            // no sampled supported configuration is closer than the answer (to 1 mm)
            let mut rng = Lcg(5);
            for _ in 0..2000 {
                let c = sample_near_data(b, &mut rng);
                let d = (robot.tip(&c).unwrap() - target).norm();
                assert!(
                    d > sol.residual - 1e-3,
                    "{}: sample {d} vs solution {}",
                    b.name,
                    sol.residual
                );
            }
        }
    }
}

/// Largest change of any count between consecutive configurations.
fn max_jump(prev: &[f64], out: &[cable_core::IkSolution<f64>]) -> f64 {
    let mut prev = prev.to_vec();
    let mut worst = 0.0f64;
    for s in out {
        worst = worst.max(
            s.counts()
                .iter()
                .zip(&prev)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f64::max),
        );
        prev = s.counts().to_vec();
    }
    worst
}

#[test]
fn cartesian_paths_are_continuous() {
    for b in benches() {
        let robot = b.solver.robot();
        let mut rng = Lcg(77);
        let step = 0.002;
        // 1. A followable path: the tips of a ray in count space through configurations
        //    near the data (counts scaled by 1 -> 0.6), as waypoints 1 to 3 mm apart.
        let (mut followed, mut worst_followed, mut steps_followed, mut folds) = (0, 0.0f64, 0, 0);
        let mut converged_followed = 0;
        for _ in 0..20 {
            let a = sample_near_data(b, &mut rng);
            let ray: Vec<Vec<f64>> = (0..=20)
                .map(|i| a.iter().map(|c| c * (1.0 - 0.02 * i as f64)).collect())
                .collect();
            if !ray.iter().all(|c| b.solver.is_supported(c)) {
                continue;
            }
            // A single section has no redundancy: where the fitted model folds (the 3x3
            // Jacobian changes sign, which happens inside the distal data) the tip path
            // turns back and no continuous solution follows it.
            if robot.len() == 1 {
                let det = |c: &Vec<f64>| {
                    robot
                        .tip_jacobian(c)
                        .unwrap()
                        .position
                        .fixed_view::<3, 3>(0, 0)
                        .determinant()
                };
                let d0 = det(&ray[0]).signum();
                if ray.iter().any(|c| det(c).signum() != d0) {
                    folds += 1;
                    continue;
                }
            }
            let waypoints: Vec<Vector3<f64>> = ray[1..].iter().map(|c| robot.tip(c).unwrap()).collect();
            let n = b.solver.path_steps(&a, &waypoints, step).unwrap();
            let mut out = vec![b.solver.solve(&IkTarget::position(waypoints[0]), &a).unwrap(); n];
            assert_eq!(b.solver.path(&a, &waypoints, step, &mut out).unwrap(), n);
            // every step on the path (0.1 mm); most to the 1 um tolerance (sliding along an
            // envelope wall converges only linearly)
            assert!(
                out.iter()
                    .all(|s| s.residual < 1e-4 && b.solver.is_supported(s.counts())),
                "{}",
                b.name
            );
            converged_followed += out.iter().filter(|s| s.converged).count();
            worst_followed = worst_followed.max(max_jump(&a, &out));
            followed += 1;
            steps_followed += n;
        }
        assert!(followed >= 3, "{}: only {followed} followable rays", b.name);
        // 2. Straight lines between two measured configurations: they may leave the
        //    supported workspace, where the path stops at the closest configuration it
        //    can reach continuously instead of jumping.
        let (mut reached, mut total, mut worst_line) = (0, 0, 0.0f64);
        for _ in 0..10 {
            let a = sample_near_data(b, &mut rng);
            let goal = robot.tip(&sample_near_data(b, &mut rng)).unwrap();
            let n = b.solver.path_steps(&a, &[goal], step).unwrap();
            let mut out = vec![b.solver.solve(&IkTarget::position(goal), &a).unwrap(); n];
            b.solver.path(&a, &[goal], step, &mut out).unwrap();
            assert!(out.iter().all(|s| b.solver.is_supported(s.counts())));
            reached += out.iter().filter(|s| s.converged).count();
            total += n;
            worst_line = worst_line.max(max_jump(&a, &out));
        }
        println!(
            "{:>20}: {followed} followable paths ({folds} crossing a fold skipped), {steps_followed} steps within 0.1 mm ({converged_followed} within 1 um), largest count change per 2 mm step {worst_followed:.2}; straight lines between measured configurations: {reached}/{total} steps reached, largest change {worst_line:.2}",
            b.name
        );
        assert!(
            worst_followed < 10.0 && worst_line < 15.0,
            "{}: jumps {worst_followed} {worst_line}",
            b.name
        );
    }
}
