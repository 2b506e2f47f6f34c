//! Shared helpers for the workspace-level tests and benchmarks: proptest strategies and
//! small independent reference computations.

#![allow(missing_docs)]

use cable_core::nalgebra::Vector3;
use cable_core::{Arc, IkSolver, Section};
use cable_io::CalibrationFile;

/// Three tendon length changes (m) in the range a section meets in practice.
pub fn length_change_range() -> core::ops::Range<f64> {
    -0.02..0.005
}

/// The thesis sections, by index 0 = base, 1 = middle, 2 = distal.
pub fn thesis_section(i: usize) -> Section<f64> {
    match i % 3 {
        0 => Section::thesis_base(),
        1 => Section::thesis_middle(),
        _ => Section::thesis_distal(),
    }
}

/// An arc from bending vector and arc length, for strategies.
pub fn arc(ux: f64, uy: f64, s: f64) -> Arc<f64> {
    Arc::from_bending_vector(ux, uy, s).expect("strategy produces valid arcs")
}

/// The robots of the inverse-kinematics goals (issue 14), from the shipped calibrations:
/// one section (the distal section of `thesis_robot.json`: the 27-term Appendix A fit),
/// two (`thesis_robot.json`) and three (`three_section_synthetic_base.json`).
pub fn ik_robots() -> Vec<(&'static str, CalibrationFile)> {
    let two = include_str!("../../data/calibration/thesis_robot.json");
    let three = include_str!("../../data/calibration/three_section_synthetic_base.json");
    let two = CalibrationFile::parse(two, "thesis_robot.json").expect("shipped calibration");
    let three =
        CalibrationFile::parse(three, "three_section_synthetic_base.json").expect("shipped calibration");
    let mut one = two.clone();
    one.sections.retain(|s| s.name == "distal");
    one.section_offset_rad = None;
    vec![
        ("one section (distal)", one),
        ("two sections", two),
        ("three sections", three),
    ]
}

/// A small deterministic generator (64-bit LCG) for test and benchmark inputs.
#[derive(Debug, Clone)]
pub struct Lcg(pub u64);

impl Lcg {
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64) / ((1u64 << 53) as f64)
    }
}

/// Counts of one in-coverage configuration: per section with training rows, a random
/// row with each of its non-zero counts moved by up to 3 counts (so the activity pattern
/// is one the data has), shrunk towards the row until the solver supports it (inside the
/// fitted range and the coverage envelope); per section without training rows, a random
/// point of its count box on a supported face.
pub fn in_coverage_counts(solver: &IkSolver<f64>, file: &CalibrationFile, rng: &mut Lcg) -> Vec<f64> {
    let mut out = Vec::with_capacity(3 * file.sections.len());
    for (j, entry) in file.sections.iter().enumerate() {
        let lim = solver.limits(j).expect("section");
        let counts = match entry.training_counts() {
            Some(rows) => {
                let row = rows[((rng.uniform() * rows.len() as f64) as usize).min(rows.len() - 1)];
                let delta: [f64; 3] = std::array::from_fn(|i| {
                    if row[i] != 0.0 {
                        rng.uniform() * 6.0 - 3.0
                    } else {
                        0.0
                    }
                });
                let at = |t: f64| -> [f64; 3] {
                    std::array::from_fn(|i| (row[i] + t * delta[i]).clamp(lim.lower[i], lim.upper[i]))
                };
                let mut t = 1.0;
                let mut x = at(t);
                for _ in 0..60 {
                    if solver.is_section_supported(j, x) {
                        break;
                    }
                    t *= 0.7;
                    x = at(t);
                }
                if solver.is_section_supported(j, x) {
                    x
                } else {
                    row
                }
            }
            None => loop {
                let top = |i: usize| {
                    if lim.upper[i].is_finite() {
                        lim.upper[i]
                    } else {
                        lim.lower[i] + 100.0
                    }
                };
                let x: [f64; 3] =
                    std::array::from_fn(|i| lim.lower[i] + rng.uniform() * (top(i) - lim.lower[i]));
                if solver.is_section_supported(j, x) {
                    break x;
                }
            },
        };
        out.extend_from_slice(&counts);
    }
    out
}

/// `n` in-coverage targets ([`in_coverage_counts`]) and the counts that reach them.
pub fn in_coverage_targets(
    solver: &IkSolver<f64>,
    file: &CalibrationFile,
    n: usize,
    seed: u64,
) -> Vec<(Vector3<f64>, Vec<f64>)> {
    let mut rng = Lcg(seed);
    (0..n)
        .map(|_| {
            let c = in_coverage_counts(solver, file, &mut rng);
            (solver.robot().tip(&c).expect("supported counts have a tip"), c)
        })
        .collect()
}

/// This thread's CPU time (s): unlike wall time it excludes the time the thread waits
/// while other processes run, which matters on a shared machine. NaN off Linux.
#[cfg(target_os = "linux")]
pub fn thread_cpu_time() -> f64 {
    #[repr(C)]
    struct Timespec {
        tv_sec: i64,
        tv_nsec: i64,
    }
    extern "C" {
        fn clock_gettime(clock: i32, ts: *mut Timespec) -> i32;
    }
    const CLOCK_THREAD_CPUTIME_ID: i32 = 3;
    let mut ts = Timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec to a valid pointer.
    let rc = unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0);
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// This thread's CPU time (s): NaN off Linux.
#[cfg(not(target_os = "linux"))]
pub fn thread_cpu_time() -> f64 {
    f64::NAN
}
