//! The inverse-kinematics goals of issue 14, measured: for one, two and three sections
//! (the shipped calibrations, [`cable_workspace::ik_robots`]), 10,000 in-coverage targets
//! each ([`cable_workspace::in_coverage_targets`]), solved one at a time on this thread
//! from zero counts (`IkSolver::solve`, as `robot.ik` does without `initial`). Prints the
//! share within 0.1 mm, the median, 99th percentile and maximum solve time in
//! microseconds, and the same as a ratio to one forward tip evaluation (`Robot::tip`,
//! timed in the same run on the same targets' counts).
//!
//! `cargo run --release --example ik_goals [-- N]`

use std::hint::black_box;
use std::time::Instant;

use cable_core::IkTarget;
use cable_workspace::{ik_robots, in_coverage_targets};

fn quantile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

fn main() {
    let n: usize = std::env::args().nth(1).map_or(10_000, |a| a.parse().expect("N"));
    for (name, file) in ik_robots() {
        let solver = cable_io::ik::solver(&file, name).expect("solver");
        let w = solver.robot().count_len();
        let problems = in_coverage_targets(&solver, &file, n, 14);
        // one forward tip evaluation, amortised over all the targets' counts
        let reps = 20;
        let t0 = Instant::now();
        for _ in 0..reps {
            for (_, c) in &problems {
                black_box(solver.robot().tip(black_box(c)).unwrap());
            }
        }
        let tip_us = t0.elapsed().as_secs_f64() * 1e6 / (reps * problems.len()) as f64;
        let zeros = vec![0.0; w];
        let mut times = Vec::with_capacity(n);
        let mut within = 0;
        let mut worst: f64 = 0.0;
        let t_all = Instant::now();
        for (p, _) in &problems {
            let t = Instant::now();
            let sol = solver
                .solve(black_box(&IkTarget::position(*p)), black_box(&zeros))
                .unwrap();
            times.push(t.elapsed().as_secs_f64() * 1e6);
            let err = (solver.robot().tip(sol.counts()).unwrap() - p).norm();
            worst = worst.max(err);
            within += (err <= 1e-4 && solver.is_supported(sol.counts())) as usize;
        }
        let total = t_all.elapsed().as_secs_f64();
        times.sort_by(f64::total_cmp);
        let (med, p99, max) = (
            quantile(&times, 0.5),
            quantile(&times, 0.99),
            quantile(&times, 1.0),
        );
        println!(
            "{name}: {within}/{n} within 0.1 mm ({:.2}%), worst {:.3} mm; solve median {med:.1} us \
             ({:.0} tips), p99 {p99:.1} us ({:.0} tips), max {max:.0} us; {:.0} solves/s; \
             one tip {:.3} us",
            100.0 * within as f64 / n as f64,
            worst * 1e3,
            med / tip_us,
            p99 / tip_us,
            n as f64 / total,
            tip_us,
        );
    }
}
