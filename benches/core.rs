//! Criterion benchmarks of the core model: shape from lengths, the 27-term evaluation,
//! one 3-section tip pose, and fitting Appendix A.

use std::hint::black_box;

use cable_calib::calibrate::spatial_targets;
use cable_core::{CountModel, Poly27Fit, Robot, Section};
use cable_io::thesis;
use criterion::{criterion_group, criterion_main, Criterion};

fn three_section_robot() -> Robot<f64> {
    thesis::three_section_robot()
        .unwrap()
        .to_robot("three-section")
        .unwrap()
}

fn bench_shape(c: &mut Criterion) {
    let sec = Section::<f64>::thesis_distal();
    let lengths = [-0.0042, -0.0011, 0.0];
    c.bench_function("shape_from_lengths", |b| {
        b.iter(|| sec.arc_from_modeled(black_box(lengths), black_box(-0.01)))
    });
}

fn bench_poly27(c: &mut Criterion) {
    let robot = three_section_robot();
    let sec = robot.section(2).unwrap();
    let CountModel::Poly27(model) = sec.model else {
        unreachable!("distal is poly27")
    };
    c.bench_function("poly27_evaluate", |b| {
        b.iter(|| model.evaluate(black_box([31.0, 12.0, 5.0])))
    });
}

fn bench_tip(c: &mut Criterion) {
    let robot = three_section_robot();
    let counts = [40.0, 10.0, 0.0, 20.0, 35.0, 0.0, 31.0, 12.0, 5.0];
    c.bench_function("tip_pose_3_sections", |b| {
        b.iter(|| robot.pose(black_box(&counts)))
    });
    c.bench_function("tip_position_3_sections", |b| {
        b.iter(|| robot.tip(black_box(&counts)))
    });
}

fn bench_fit(c: &mut Criterion) {
    let sec = Section::thesis_distal();
    let data = thesis::appendix_a();
    let targets = spatial_targets(&sec, &data).unwrap();
    c.bench_function("fit_poly27_appendix_a", |b| {
        b.iter(|| Poly27Fit::fit(black_box(&data.sigma), black_box(&targets)))
    });
}

criterion_group!(benches, bench_shape, bench_poly27, bench_tip, bench_fit);
criterion_main!(benches);
