//! Inverse kinematics on the shipped calibrations (issue 14): in-coverage targets are
//! reached, unreachable ones report the closest point found and its distance. Not timed
//! (speed is measured by `examples/ik_goals.rs`).

use cable_core::nalgebra::Vector3;
use cable_core::{IkStatus, IkTarget};
use cable_workspace::{ik_robots, in_coverage_targets};

/// Targets per robot: the benchmark's 10,000 (same generator, same seed).
const TARGETS: usize = 10_000;

#[test]
fn in_coverage_targets_are_reached_within_0_1_mm() {
    for (name, file) in ik_robots() {
        let solver = cable_calib::ik::solver(&file, name).unwrap();
        let zeros = vec![0.0; solver.robot().count_len()];
        let problems = in_coverage_targets(&solver, &file, TARGETS, 14);
        let mut reached = 0;
        for (p, _) in &problems {
            let sol = solver.solve(&IkTarget::position(*p), &zeros).unwrap();
            let tip = solver.robot().tip(sol.counts()).unwrap();
            assert!(solver.is_supported(sol.counts()), "{name}: {sol:?}");
            reached += ((tip - p).norm() <= 1e-4) as usize;
        }
        // the goal: at least 99.9%
        assert!(
            reached * 1000 >= TARGETS * 999,
            "{name}: {reached} of {TARGETS} reached"
        );
    }
}

#[test]
fn unreachable_targets_report_the_closest_point_and_its_distance() {
    for (name, file) in ik_robots() {
        let solver = cable_calib::ik::solver(&file, name).unwrap();
        let robot = solver.robot();
        let zeros = vec![0.0; robot.count_len()];
        let straight_up = robot.tip(&zeros).unwrap();
        for target in [
            Vector3::new(2.0, 0.0, 0.0),
            Vector3::new(0.0, -1.0, 3.0),
            // just beyond the straight configuration's reach
            straight_up * 1.05,
        ] {
            let sol = solver.solve(&IkTarget::position(target), &zeros).unwrap();
            assert!(
                !sol.converged && sol.status != IkStatus::Converged,
                "{name}: {sol:?}"
            );
            assert!(solver.is_supported(sol.counts()));
            // the reported point is where the counts put the tip, the distance its distance
            let tip = robot.tip(sol.counts()).unwrap();
            assert!((sol.tip - tip).norm() < 1e-12, "{name}: {:?} vs {tip:?}", sol.tip);
            assert!((sol.residual - (tip - target).norm()).abs() < 1e-12);
            // at least as close as every configuration the solver started from could be
            let seeds = solver.seeds();
            let nearest_seed = (0..seeds.len())
                .map(|i| (seeds.get(i).unwrap().1 - target).norm())
                .fold(f64::INFINITY, f64::min);
            assert!(
                sol.residual <= nearest_seed + 1e-12,
                "{name}: {} > {nearest_seed}",
                sol.residual
            );
        }
    }
}
