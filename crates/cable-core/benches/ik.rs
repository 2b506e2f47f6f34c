//! Inverse-kinematics timing on robots built from the thesis data (distal: Appendix A,
//! middle: Appendix B's 124 fitted rows, synthetic base), single-threaded.
//!
//! Before the criterion groups, each robot's solve-time *distribution* over a fixed set
//! of targets is printed (median, p90, p99 per single solve, wall and thread CPU time,
//! with the success rate), because criterion's per-iteration statistics over a cycle of
//! targets are a mean. Criterion then times the problem of median solve time
//! (`ik_solve_median_problem/*`) and the whole cycle (`ik_solve/*`, i.e. the mean), in
//! wall time and again in this thread's CPU time (`*_cpu/*`), which excludes the time
//! other processes hold the core on a shared machine.
//! Targets: forward kinematics of counts near the measured configurations (a data row
//! plus +-3 counts, clamped into the supported region), each solve warm-started from an
//! independent configuration near the data.
//!
//! `cargo bench -p cable-core --bench ik`

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use cable_core::{
    Arc, CalibratedSection, CountDomain, CountModel, CoverageEnvelope, IkSolver, IkTarget, Poly27, Poly27Fit,
    Robot, Section, SectionLimits, THESIS_SECTION_OFFSET_RAD,
};
use std::sync::OnceLock;

use criterion::measurement::{Measurement, ValueFormatter};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn fitted_section(file: &str, section: Section<f64>) -> (CalibratedSection<f64>, Vec<[f64; 3]>) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../data")
        .join(file);
    let text = std::fs::read_to_string(path).expect("data file");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let keep = col("in_thesis_fit");
    let mut counts = Vec::new();
    let mut targets = Vec::new();
    for line in lines.filter(|l| !l.trim().is_empty()) {
        let f: Vec<&str> = line.split(',').collect();
        if keep.is_some_and(|k| f[k].trim() != "true") {
            continue;
        }
        let v = |name: &str| f[col(name).unwrap()].trim().parse::<f64>().unwrap();
        let arc = Arc::from_radius(
            v("lambda_cm") / 100.0,
            v("phi_deg").to_radians(),
            v("theta_deg").to_radians(),
        )
        .unwrap();
        let a = section.actuation(&arc);
        counts.push([v("sigma1"), v("sigma2"), v("sigma3")]);
        targets.push([a.compression, a.modeled[0], a.modeled[1], a.modeled[2]]);
    }
    let fit = Poly27Fit::fit(&counts, &targets).unwrap();
    (
        CalibratedSection {
            section,
            model: CountModel::Poly27(fit.model),
        },
        counts,
    )
}

fn synthetic_base() -> CalibratedSection<f64> {
    let m = -1.0e-5;
    let mut coefficients = [[0.0; 4]; 27];
    for (ch, k) in [(0usize, 9usize), (1, 3), (2, 1)] {
        for i in 0..3 {
            coefficients[k][1 + i] = if i == ch { m * 2.0 / 3.0 } else { -m / 3.0 };
        }
    }
    let domain = CountDomain {
        range: [[0.0, 150.0]; 3],
        patterns: 0xff,
    };
    CalibratedSection {
        section: Section::thesis_base(),
        model: CountModel::Poly27(Poly27 { coefficients, domain }),
    }
}

struct Case {
    name: &'static str,
    solver: IkSolver<f64>,
    data: Vec<Option<Vec<[f64; 3]>>>,
}

fn case(sections: usize) -> Case {
    let (distal, dd) = fitted_section("appendix_a_distal.csv", Section::thesis_distal());
    let (middle, md) = fitted_section("appendix_b_middle.csv", Section::thesis_middle());
    let (secs, data, name) = match sections {
        1 => (vec![distal], vec![Some(dd)], "distal"),
        2 => (vec![middle, distal], vec![Some(md), Some(dd)], "middle+distal"),
        _ => (
            vec![synthetic_base(), middle, distal],
            vec![None, Some(md), Some(dd)],
            "base+middle+distal",
        ),
    };
    let robot = Robot::new(&secs, THESIS_SECTION_OFFSET_RAD).unwrap();
    let mut solver = IkSolver::new(&robot);
    for (j, d) in data.iter().enumerate() {
        if let Some(d) = d {
            solver
                .set_envelope(j, CoverageEnvelope::from_training_counts(d, 1.0).unwrap())
                .unwrap();
        }
    }
    Case { name, solver, data }
}

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64) / ((1u64 << 53) as f64)
    }
}

fn sample(c: &Case, rng: &mut Lcg) -> Vec<f64> {
    let mut out = Vec::new();
    for (j, d) in c.data.iter().enumerate() {
        let lim: &SectionLimits<f64> = c.solver.limits(j).unwrap();
        let counts = match d {
            None => [rng.next() * 150.0, rng.next() * 150.0, rng.next() * 150.0],
            Some(d) => {
                let row = d[((rng.next() * d.len() as f64) as usize).min(d.len() - 1)];
                let delta = [
                    rng.next() * 6.0 - 3.0,
                    rng.next() * 6.0 - 3.0,
                    rng.next() * 6.0 - 3.0,
                ];
                let at = |t: f64| {
                    let mut x: [f64; 3] =
                        std::array::from_fn(|i| (row[i] + t * delta[i]).clamp(lim.lower[i], lim.upper[i]));
                    if !lim.contains(x) {
                        let k = (0..3).min_by(|&a, &b| x[a].total_cmp(&x[b])).unwrap();
                        x[k] = 0.0;
                    }
                    x
                };
                let mut t = 1.0;
                let mut x = at(t);
                for _ in 0..60 {
                    if c.solver.is_section_supported(j, x) {
                        break;
                    }
                    t *= 0.7;
                    x = at(t);
                }
                x
            }
        };
        out.extend_from_slice(&counts);
    }
    out
}

/// (target, start) pairs.
fn problems(c: &Case, n: usize) -> Vec<(IkTarget<f64>, Vec<f64>)> {
    let mut rng = Lcg(7);
    (0..n)
        .map(|_| {
            let truth = sample(c, &mut rng);
            let start = sample(c, &mut rng);
            (IkTarget::position(c.solver.robot().tip(&truth).unwrap()), start)
        })
        .collect()
}

/// This thread's CPU time (s): unlike wall time it excludes the time the thread waits
/// while other processes run, which matters on a shared 2-core machine.
#[cfg(target_os = "linux")]
fn thread_cpu_time() -> f64 {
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

#[cfg(not(target_os = "linux"))]
fn thread_cpu_time() -> f64 {
    f64::NAN
}

fn summary(times: &mut [f64]) -> String {
    times.sort_by(f64::total_cmp);
    let q = |p: f64| times[((times.len() as f64 - 1.0) * p).round() as usize];
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    format!(
        "median {:.1} us, p90 {:.1} us, p99 {:.1} us, max {:.1} us, mean {:.1} us",
        q(0.5),
        q(0.9),
        q(0.99),
        q(1.0),
        mean
    )
}

/// Prints the distribution; returns the index of the problem with the median best CPU time.
fn distribution(c: &Case, probs: &[(IkTarget<f64>, Vec<f64>)]) -> usize {
    let mut wall = Vec::with_capacity(probs.len());
    let mut cpu = Vec::with_capacity(probs.len());
    let mut iterations = Vec::with_capacity(probs.len());
    let mut ok = 0;
    // a few passes; each solve's fastest pass is kept (the least disturbed by others)
    let passes = 5;
    let mut best_wall = vec![f64::INFINITY; probs.len()];
    let mut best_cpu = vec![f64::INFINITY; probs.len()];
    for pass in 0..passes {
        for (i, (t, s)) in probs.iter().enumerate() {
            let c0 = thread_cpu_time();
            let t0 = Instant::now();
            let sol = c.solver.solve(black_box(t), black_box(s)).unwrap();
            let w = t0.elapsed().as_secs_f64() * 1e6;
            let u = (thread_cpu_time() - c0) * 1e6;
            best_wall[i] = best_wall[i].min(w);
            best_cpu[i] = best_cpu[i].min(u);
            if pass == 0 {
                wall.push(w);
                cpu.push(u);
                iterations.push(sol.iterations as f64);
                ok += (sol.converged && sol.residual < 1e-4 && c.solver.is_supported(sol.counts())) as usize;
            }
        }
    }
    iterations.sort_by(f64::total_cmp);
    println!(
        "ik distribution {}: {} solves, success {:.1}%, median iterations {}\n  wall, one pass:            {}\n  thread CPU, one pass:      {}\n  wall, best of {passes} passes:    {}\n  thread CPU, best of {passes}:    {}",
        c.name,
        probs.len(),
        100.0 * ok as f64 / probs.len() as f64,
        iterations[iterations.len() / 2],
        summary(&mut wall),
        summary(&mut cpu),
        summary(&mut best_wall),
        summary(&mut best_cpu.clone()),
    );
    let mut order: Vec<usize> = (0..probs.len()).collect();
    order.sort_by(|&a, &b| best_cpu[a].total_cmp(&best_cpu[b]));
    order[order.len() / 2]
}

type Problems = Vec<(IkTarget<f64>, Vec<f64>)>;

/// The three robots with their 1000 problems and the index of the median problem,
/// measured (and the distributions printed) once.
fn cases() -> &'static [(Case, Problems, usize)] {
    static CASES: OnceLock<Vec<(Case, Problems, usize)>> = OnceLock::new();
    CASES.get_or_init(|| {
        [1, 2, 3]
            .into_iter()
            .map(|sections| {
                let c = case(sections);
                let probs = problems(&c, 1000);
                let median = distribution(&c, &probs);
                (c, probs, median)
            })
            .collect()
    })
}

/// Criterion over a measurement `M`: the median problem, and the cycle of all problems
/// (whose per-iteration time is the mean solve time).
fn bench_cases<M: Measurement + 'static>(cr: &mut Criterion<M>, label: &str) {
    for (c, probs, median) in cases() {
        let (mt, ms) = &probs[*median];
        cr.bench_function(&format!("ik_solve_median_problem{label}/{}", c.name), |b| {
            b.iter(|| c.solver.solve(black_box(mt), black_box(ms)).unwrap())
        });
        let mut i = 0;
        cr.bench_function(&format!("ik_solve{label}/{}", c.name), |b| {
            b.iter(|| {
                let (t, s) = &probs[i % probs.len()];
                i += 1;
                c.solver.solve(black_box(t), black_box(s)).unwrap()
            })
        });
    }
}

fn bench_ik(cr: &mut Criterion) {
    bench_cases(cr, "");
}

fn bench_ik_cpu(cr: &mut Criterion<ThreadCpu>) {
    bench_cases(cr, "_cpu");
}

/// Thread CPU time as a criterion measurement: on a shared 2-core machine, wall time
/// over criterion's millisecond batches includes the time other processes hold the
/// core; this thread's CPU time does not.
struct ThreadCpu;

impl Measurement for ThreadCpu {
    type Intermediate = f64;
    type Value = f64;
    fn start(&self) -> f64 {
        thread_cpu_time()
    }
    fn end(&self, start: f64) -> f64 {
        (thread_cpu_time() - start) * 1e9
    }
    fn add(&self, a: &f64, b: &f64) -> f64 {
        a + b
    }
    fn zero(&self) -> f64 {
        0.0
    }
    fn to_f64(&self, v: &f64) -> f64 {
        *v
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        &NsFormatter
    }
}

/// Formats nanoseconds like criterion's wall-time formatter.
struct NsFormatter;

impl ValueFormatter for NsFormatter {
    fn scale_values(&self, ns: f64, values: &mut [f64]) -> &'static str {
        let (factor, unit) = if ns < 1e3 {
            (1.0, "ns")
        } else if ns < 1e6 {
            (1e-3, "us")
        } else {
            (1e-6, "ms")
        };
        for v in values {
            *v *= factor;
        }
        unit
    }
    fn scale_throughputs(&self, _typical: f64, throughput: &Throughput, values: &mut [f64]) -> &'static str {
        let n = match *throughput {
            Throughput::Bytes(b) | Throughput::BytesDecimal(b) => b as f64,
            Throughput::Elements(e) => e as f64,
        };
        for v in values {
            *v = n * 1e9 / *v;
        }
        "per s"
    }
    fn scale_for_machines(&self, _values: &mut [f64]) -> &'static str {
        "ns"
    }
}

fn cpu_criterion() -> Criterion<ThreadCpu> {
    Criterion::default().with_measurement(ThreadCpu)
}

fn bench_jacobian(cr: &mut Criterion) {
    let c = case(3);
    let counts = [40.0, 10.0, 0.0, 20.0, 35.0, 0.0, 31.0, 12.0, 5.0];
    cr.bench_function("tip_jacobian/base+middle+distal", |b| {
        b.iter(|| c.solver.robot().tip_jacobian(black_box(&counts)).unwrap())
    });
}

criterion_group!(benches, bench_ik, bench_jacobian);

/// The pieces of one iteration, for profiling.
fn bench_parts(cr: &mut Criterion) {
    let c = case(2);
    let e = *c.solver.envelope(1).unwrap();
    cr.bench_function("ik_parts/leverage_with_gradient", |b| {
        b.iter(|| e.leverage_with_gradient(black_box([10.0, 20.0, 5.0])))
    });
    let sec = *c.solver.robot().section(1).unwrap();
    cr.bench_function("ik_parts/section_jacobian", |b| {
        b.iter(|| sec.jacobian(black_box([10.0, 20.0, 5.0])).unwrap())
    });
    let CountModel::Poly27(m) = sec.model else {
        unreachable!()
    };
    cr.bench_function("ik_parts/poly27_jac", |b| {
        b.iter(|| m.evaluate_with_jacobian(black_box([10.0, 20.0, 5.0])))
    });
    cr.bench_function("ik_parts/arc_jacobian", |b| {
        b.iter(|| cable_core::jacobian::arc_jacobian(black_box(0.3), black_box(0.2), black_box(0.33)))
    });
}
criterion_group!(parts, bench_parts);
criterion_group! {
    name = cpu;
    config = cpu_criterion();
    targets = bench_ik_cpu
}
criterion_main!(benches, cpu, parts);
