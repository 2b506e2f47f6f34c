//! Batch tip positions: the plain scalar loop (one configuration at a time through
//! `Robot::tip`, libm, the formulas as written) against the batch kernel on the portable
//! baseline, with AVX2/FMA chosen at run time, and on two threads; full
//! frames; small batches on one thread, two threads and the automatic choice; and the
//! single-configuration latency. One run, so the ratios compare like with like.

use std::hint::black_box;

use cable_batch::{poses, tip_positions, BatchRobot, Frames, Isa};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};

fn setup(n: usize) -> (cable_core::Robot<f64>, Vec<f64>) {
    let robot = cable_io::thesis::three_section_robot()
        .unwrap()
        .to_robot("three")
        .unwrap();
    let mut state = 11u64;
    let mut counts = Vec::with_capacity(n * 9);
    for _ in 0..n {
        for sec in robot.sections() {
            let cable_core::CountModel::Poly27(p) = sec.model else {
                unreachable!()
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
    (robot, counts)
}

fn bench(c: &mut Criterion) {
    let n = 1_000_000;
    let (robot, counts) = setup(n);
    let batch = BatchRobot::new(&robot);
    assert!(batch.is_vectorised());
    let mut tips = vec![0.0; n * 3];
    let mut g = c.benchmark_group("tip_1e6");
    g.throughput(Throughput::Elements(n as u64));
    g.sample_size(10);
    // the baseline: one configuration at a time, the formulas as written (shape with
    // atan2, eq. 5.45 per section, eq. 5.46 as matrix products), libm
    g.bench_function("scalar_loop_as_written", |b| {
        b.iter(|| {
            for (row, out) in counts.chunks_exact(9).zip(tips.chunks_exact_mut(3)) {
                let t = robot.pose(black_box(row)).unwrap().translation;
                out.copy_from_slice(t.as_slice());
            }
        })
    });
    // Robot::tip: scalar, tip-only (offset folded into plane angles, no atan2)
    g.bench_function("scalar_loop_tip_only", |b| {
        b.iter(|| {
            for (row, out) in counts.chunks_exact(9).zip(tips.chunks_exact_mut(3)) {
                let t = robot.tip(black_box(row)).unwrap();
                out.copy_from_slice(t.as_slice());
            }
        })
    });
    for isa in [Isa::Portable, Isa::Avx2Fma] {
        if !isa.supported() {
            continue;
        }
        g.bench_with_input(
            BenchmarkId::new("batch_1_thread", format!("{isa:?}")),
            &isa,
            |b, &isa| b.iter(|| tip_positions(&batch, black_box(&counts), &mut tips, isa, Some(1)).unwrap()),
        );
    }
    g.bench_function("batch_2_threads_detected_isa", |b| {
        b.iter(|| tip_positions(&batch, black_box(&counts), &mut tips, Isa::detect(), Some(2)).unwrap())
    });
    // full 4x4 frames of every section (48 values per row) and of the tip only
    let mut frames = vec![0.0; n * 48];
    g.bench_function("batch_section_frames_1_thread_detected_isa", |b| {
        b.iter(|| {
            poses(
                &batch,
                black_box(&counts),
                Frames::Sections,
                &mut frames,
                Isa::detect(),
                Some(1),
            )
            .unwrap()
        })
    });
    g.bench_function("batch_tip_frames_1_thread_detected_isa", |b| {
        b.iter(|| {
            poses(
                &batch,
                black_box(&counts),
                Frames::Tip,
                &mut frames[..n * 16],
                Isa::detect(),
                Some(1),
            )
            .unwrap()
        })
    });
    g.bench_function("batch_section_frames_2_threads_detected_isa", |b| {
        b.iter(|| {
            poses(
                &batch,
                black_box(&counts),
                Frames::Sections,
                &mut frames,
                Isa::detect(),
                Some(2),
            )
            .unwrap()
        })
    });
    g.finish();

    let mut small = c.benchmark_group("tip_small_n");
    for n in [1_000usize, 10_000, 100_000] {
        let (_, cs) = setup(n);
        let mut t = vec![0.0; n * 3];
        small.throughput(Throughput::Elements(n as u64));
        small.bench_with_input(BenchmarkId::new("one_thread", n), &n, |b, _| {
            b.iter(|| tip_positions(&batch, black_box(&cs), &mut t, Isa::detect(), Some(1)).unwrap())
        });
        small.bench_with_input(BenchmarkId::new("auto_threads", n), &n, |b, _| {
            b.iter(|| tip_positions(&batch, black_box(&cs), &mut t, Isa::detect(), None).unwrap())
        });
        small.bench_with_input(BenchmarkId::new("two_threads", n), &n, |b, _| {
            b.iter(|| tip_positions(&batch, black_box(&cs), &mut t, Isa::detect(), Some(2)).unwrap())
        });
    }
    small.finish();

    let one = &counts[..9];
    c.bench_function("latency_scalar_tip_3_sections", |b| {
        b.iter(|| robot.tip(black_box(one)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
