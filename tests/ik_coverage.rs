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

#[test]
fn patience_saves_iterations_and_loses_no_target() {
    // The two-section robot, where about 6% of the targets need a second start: cutting
    // short the starts that have stopped converging fast must spend fewer iterations in
    // all and reach as many targets as running each start to the end (not always the
    // same ones: a start cut short hands over to another seed, which may converge where
    // the first would not, and the other way round).
    let (name, file) = ik_robots().into_iter().nth(1).unwrap();
    let fast = cable_calib::ik::solver(&file, name).unwrap();
    let mut full = fast.clone();
    full.options.patience = full.options.max_iterations;
    assert!(fast.options.patience < fast.options.max_iterations);
    let zeros = vec![0.0; fast.robot().count_len()];
    let problems = in_coverage_targets(&fast, &file, 2_000, 14);
    let (mut it_fast, mut it_full, mut reached_fast, mut reached_full) = (0, 0, 0, 0);
    for (p, _) in &problems {
        let target = IkTarget::position(*p);
        let a = fast.solve(&target, &zeros).unwrap();
        let b = full.solve(&target, &zeros).unwrap();
        it_fast += a.iterations;
        it_full += b.iterations;
        reached_fast += a.converged as usize;
        reached_full += b.converged as usize;
    }
    assert!(
        reached_fast >= reached_full,
        "{name}: {reached_fast} reached with patience, {reached_full} without"
    );
    assert!(it_fast < it_full, "{name}: {it_fast} iterations vs {it_full}");
}
