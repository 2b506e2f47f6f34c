//! Single-configuration latency of the scalar no_std path (`Robot::tip`, three
//! sections, 27-term models) as the minimum over many windows of 1000 calls: on a shared
//! machine the minimum is repeatable where criterion's mean is not.
//!
//! ```sh
//! cargo run --release -p cable-batch --example latency
//! ```

use std::hint::black_box;

fn main() {
    let robot = cable_io::thesis::three_section_robot()
        .expect("shipped")
        .to_robot("three")
        .expect("valid");
    // the first row of the benchmark workload: inside every channel's calibrated range
    let one = [0.0, 88.0, 12.0, 13.0, 99.0, 0.0, 17.0, 12.0, 0.0];
    let time = |f: &dyn Fn()| {
        let mut best = f64::MAX;
        for _ in 0..2000 {
            let t = std::time::Instant::now();
            for _ in 0..1000 {
                f();
            }
            best = best.min(t.elapsed().as_secs_f64() / 1000.0);
        }
        best * 1e9
    };
    let tip = time(&|| {
        black_box(robot.tip(black_box(&one)).expect("covered"));
    });
    let pose = time(&|| {
        black_box(robot.pose(black_box(&one)).expect("covered"));
    });
    println!(
        "Robot::tip {tip:.1} ns, Robot::pose (as written) {pose:.1} ns (minimum over 2000 x 1000 calls)"
    );
}
