//! The inverse-kinematics goals of issue 14, measured: for one, two and three sections
//! (the shipped calibrations, [`cable_workspace::ik_robots`]), 10,000 in-coverage targets
//! each ([`cable_workspace::in_coverage_targets`]), solved one at a time on this thread
//! from zero counts (`IkSolver::solve`, as `robot.ik` does without `initial`). Prints the
//! share within 0.1 mm, the median, 99th percentile and maximum solve time in
//! microseconds, and the same as a ratio to one forward tip evaluation (`Robot::tip`,
//! timed in the same run on the same targets' counts, in this thread's CPU time), and
//! the throughput in solves per second of wall time and of this thread's CPU time (the
//! figure that excludes other processes on a shared machine).
//!
//! `cargo run --release --example ik_goals [-- N]`; `IK_GOALS_WRITE=dir` also writes each
//! robot's targets to `dir/ik_targets_{sections}.csv`, `IK_GOALS_ONLY=k` runs the
//! k-section robot only; `IK_GOALS_STARTS`, `IK_GOALS_ITER` and `IK_GOALS_PATIENCE` override
//! the solver's `max_starts`, `max_iterations` and `patience`.

use std::hint::black_box;
use std::time::Instant;

use cable_core::IkTarget;
use cable_workspace::{ik_robots, in_coverage_targets, thread_cpu_time};

fn quantile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

fn main() {
    let n: usize = std::env::args().nth(1).map_or(10_000, |a| a.parse().expect("N"));
    let only: Option<usize> = std::env::var("IK_GOALS_ONLY").ok().and_then(|v| v.parse().ok());
    for (k, (name, file)) in ik_robots().into_iter().enumerate() {
        if only.is_some_and(|o| o != k + 1) {
            continue;
        }
        let mut solver = cable_calib::ik::solver(&file, name).expect("solver");
        if let Some(k) = std::env::var("IK_GOALS_STARTS").ok().and_then(|v| v.parse().ok()) {
            solver.options.max_starts = k;
        }
        if let Some(k) = std::env::var("IK_GOALS_ITER").ok().and_then(|v| v.parse().ok()) {
            solver.options.max_iterations = k;
        }
        if let Some(k) = std::env::var("IK_GOALS_PATIENCE")
            .ok()
            .and_then(|v| v.parse().ok())
        {
            solver.options.patience = k;
        }
        let w = solver.robot().count_len();
        let problems = in_coverage_targets(&solver, &file, n, 14);
        if let Some(dir) = std::env::var_os("IK_GOALS_WRITE") {
            // the targets as CSV (x_m,y_m,z_m), e.g. for the Python throughput measurement
            let mut text = String::from("x_m,y_m,z_m\n");
            for (p, _) in &problems {
                text.push_str(&format!("{:e},{:e},{:e}\n", p.x, p.y, p.z));
            }
            let path = std::path::Path::new(&dir).join(format!("ik_targets_{}.csv", k + 1));
            std::fs::write(&path, text).expect("write targets");
        }
        // one forward tip evaluation, amortised over all the targets' counts
        let reps = 20;
        let t0 = thread_cpu_time();
        for _ in 0..reps {
            for (_, c) in &problems {
                black_box(solver.robot().tip(black_box(c)).unwrap());
            }
        }
        // in this thread's CPU time: a long loop, which other processes interrupt
        let tip_us = (thread_cpu_time() - t0) * 1e6 / (reps * problems.len()) as f64;
        let zeros = vec![0.0; w];
        let mut times = Vec::with_capacity(n);
        let mut within = 0;
        let mut worst: f64 = 0.0;
        let mut starts = [0usize; 17];
        let mut iters = Vec::with_capacity(n);
        let t_all = Instant::now();
        let cpu_all = thread_cpu_time();
        for (p, truth) in &problems {
            let t = Instant::now();
            let sol = solver
                .solve(black_box(&IkTarget::position(*p)), black_box(&zeros))
                .unwrap();
            times.push(t.elapsed().as_secs_f64() * 1e6);
            let err = (solver.robot().tip(sol.counts()).unwrap() - p).norm();
            starts[sol.starts.min(16)] += 1;
            if std::env::var_os("IK_GOALS_FAILS").is_some() && !sol.converged {
                println!(
                    "  miss: status {:?} residual {:.3} mm iterations {}",
                    sol.status,
                    sol.residual * 1e3,
                    sol.iterations
                );
                println!(
                    "    truth {truth:?} h {:?}",
                    solver
                        .envelope(0)
                        .map(|e| e.leverage([truth[0], truth[1], truth[2]]))
                );
                println!(
                    "    got   {:?} h {:?}",
                    sol.counts(),
                    solver.envelope(0).map(|e| e.leverage([
                        sol.counts()[0],
                        sol.counts()[1],
                        sol.counts()[2]
                    ]))
                );
                let t = solver.seeds();
                let mut d: Vec<(f64, usize)> = (0..t.len())
                    .map(|i| ((t.get(i).unwrap().1 - p).norm(), i))
                    .collect();
                d.sort_by(|a, b| a.0.total_cmp(&b.0));
                for &(dd, i) in &d[..4] {
                    println!(
                        "    seed {i} at {:.2} mm: {:?}",
                        dd * 1e3,
                        &t.get(i).unwrap().0[..w]
                    );
                }
            }
            iters.push(sol.iterations);
            worst = worst.max(err);
            within += (err <= 1e-4 && solver.is_supported(sol.counts())) as usize;
        }
        let total = t_all.elapsed().as_secs_f64();
        let cpu_total = thread_cpu_time() - cpu_all;
        times.sort_by(f64::total_cmp);
        iters.sort();
        if std::env::var_os("IK_GOALS_DETAIL").is_some() {
            println!(
                "  starts histogram {:?}; iterations median {}, p99 {}, max {}",
                &starts[1..],
                iters[n / 2],
                iters[(n - 1) * 99 / 100],
                iters[n - 1]
            );
        }
        let (med, p99, max) = (
            quantile(&times, 0.5),
            quantile(&times, 0.99),
            quantile(&times, 1.0),
        );
        println!(
            "{name}: {within}/{n} within 0.1 mm ({:.2}%), worst {:.3} mm; solve median {med:.1} us \
             ({:.0} tips), p99 {p99:.1} us ({:.0} tips), max {max:.0} us; {:.0} solves/s \
             ({:.0} per CPU second, this thread); one tip {:.3} us",
            100.0 * within as f64 / n as f64,
            worst * 1e3,
            med / tip_us,
            p99 / tip_us,
            n as f64 / total,
            n as f64 / cpu_total,
            tip_us,
        );
    }
}
