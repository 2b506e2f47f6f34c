//! A fixed workload for `valgrind --tool=callgrind`, whose instruction counts are
//! repeatable where wall time on a shared machine is not:
//!
//! ```sh
//! cargo build --release -p cable-batch --example instructions
//! valgrind --tool=callgrind target/release/examples/instructions as_written 100000
//! valgrind --tool=callgrind target/release/examples/instructions scalar 100000
//! valgrind --tool=callgrind target/release/examples/instructions batch 100000
//! valgrind --tool=callgrind target/release/examples/instructions single 1
//! ```
//! Subtract a `none` run (set-up only) to get the cost of the kinematics alone.

use std::hint::black_box;

use cable_batch::{tip_positions, BatchRobot, Isa};

fn main() {
    let mut args = std::env::args().skip(1);
    let mode = args.next().unwrap_or_else(|| "batch".into());
    let n: usize = args.next().and_then(|s| s.parse().ok()).unwrap_or(100_000);
    let robot = cable_io::thesis::three_section_robot()
        .expect("shipped")
        .to_robot("three")
        .expect("valid");
    let mut state = 11u64;
    let mut counts = Vec::with_capacity(n * 9);
    for _ in 0..n {
        for sec in robot.sections() {
            let cable_core::CountModel::Poly27(p) = sec.model else {
                unreachable!("poly27 robot")
            };
            let zero = (state >> 40) as usize % 3;
            for (ch, r) in p.domain.range.iter().enumerate() {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let u = (state >> 11) as f64 / (1u64 << 53) as f64;
                counts.push(if ch == zero { 0.0 } else { (r[1] * u).round() });
            }
        }
    }
    let mut tips = vec![0.0; n * 3];
    match mode.as_str() {
        "as_written" => {
            for (row, out) in counts.chunks_exact(9).zip(tips.chunks_exact_mut(3)) {
                out.copy_from_slice(
                    robot
                        .pose(black_box(row))
                        .expect("covered")
                        .translation
                        .as_slice(),
                );
            }
        }
        "scalar" | "single" => {
            for (row, out) in counts.chunks_exact(9).zip(tips.chunks_exact_mut(3)) {
                out.copy_from_slice(robot.tip(black_box(row)).expect("covered").as_slice());
            }
        }
        "batch" => {
            let b = BatchRobot::new(&robot);
            tip_positions(&b, black_box(&counts), &mut tips, Isa::detect(), Some(1)).expect("covered");
        }
        "none" => {}
        other => panic!("mode {other}: use as_written, scalar, batch, single or none"),
    }
    println!("{}", tips.iter().sum::<f64>());
}
