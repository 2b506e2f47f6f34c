//! Tip rates on one thread, two threads and the automatic choice, for N = 1e3 .. 1e6
//! (three sections, 27-term models, the CPU's widest instruction set), and the frames
//! rates at 1e6: the minimum time over interleaved repeats, so that load from other
//! processes hits every variant alike.
//!
//! ```sh
//! cargo run --release -p cable-batch --example scaling [repeats]
//! ```

use cable_batch::{poses, tip_positions, BatchRobot, Frames, Isa};

fn counts(robot: &cable_core::Robot<f64>, n: usize) -> Vec<f64> {
    let mut state = 11u64;
    let mut out = Vec::with_capacity(n * 9);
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
                out.push(if ch == zero { 0.0 } else { (r[1] * u).round() });
            }
        }
    }
    out
}

fn main() {
    let repeats: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(30);
    let robot = cable_io::thesis::three_section_robot()
        .expect("shipped")
        .to_robot("three")
        .expect("valid");
    let b = BatchRobot::new(&robot);
    let isa = Isa::detect();
    println!("isa {isa:?}, {repeats} repeats, minimum time; M rows/s");
    println!("| N | 1 thread | 2 threads | auto | 2 / 1 | auto / 1 |");
    println!("|---:|---:|---:|---:|---:|---:|");
    for n in [1_000usize, 4_096, 16_384, 32_768, 65_536, 100_000, 1_000_000] {
        let c = counts(&robot, n);
        let mut t = vec![0.0; n * 3];
        let inner = (1_000_000 / n).clamp(1, 200);
        let mut best = [f64::MAX; 3];
        for _ in 0..repeats {
            for (k, threads) in [Some(1), Some(2), None].into_iter().enumerate() {
                let t0 = std::time::Instant::now();
                for _ in 0..inner {
                    tip_positions(&b, &c, &mut t, isa, threads).expect("covered");
                }
                best[k] = best[k].min(t0.elapsed().as_secs_f64() / inner as f64);
            }
        }
        let r = best.map(|s| n as f64 / s / 1e6);
        println!(
            "| {n} | {:.1} | {:.1} | {:.1} | {:.2} | {:.2} |",
            r[0],
            r[1],
            r[2],
            r[1] / r[0],
            r[2] / r[0]
        );
    }
    let n = 1_000_000;
    let c = counts(&robot, n);
    let mut tips = vec![0.0; n * 3];
    let mut frames = vec![0.0; n * 48];
    let mut best = [f64::MAX; 4];
    for _ in 0..repeats.div_ceil(3) {
        for (k, best) in best.iter_mut().enumerate() {
            let t0 = std::time::Instant::now();
            match k {
                0 => tip_positions(&b, &c, &mut tips, isa, Some(1)),
                1 => poses(&b, &c, Frames::Sections, &mut frames, isa, Some(1)),
                2 => poses(&b, &c, Frames::Tip, &mut frames[..n * 16], isa, Some(1)),
                _ => poses(&b, &c, Frames::Sections, &mut frames, isa, Some(2)),
            }
            .expect("covered");
            *best = best.min(t0.elapsed().as_secs_f64());
        }
    }
    let r = best.map(|s| n as f64 / s / 1e6);
    println!(
        "N = 1e6, one thread: tips {:.1}, every section's 4x4 frame {:.1} ({:.2} of the tip rate), tip frame {:.1}; \
         section frames on 2 threads {:.1}",
        r[0],
        r[1],
        r[1] / r[0],
        r[2],
        r[3]
    );
}
