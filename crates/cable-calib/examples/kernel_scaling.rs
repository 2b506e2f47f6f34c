//! Time and held-out error of the kernel fit against the number of rows, with the
//! hyperparameter search each size gets by default (exact up to
//! `gp::EXACT_SEARCH_MAX_ROWS` rows, inducing points beyond) and, where it can run in
//! reasonable time, the exact search for comparison.
//!
//! The data are synthetic (the thesis has 124 and 196 rows): counts of the distal
//! section with one to three tendons pulled 1 to 60 counts, a smooth non-linear shape
//! (s - L0, u_x, u_y) of the counts, and correlated Gaussian noise of about 0.15 mm on
//! the observed tendon lengths. The held-out error is the tip RMS against the noise-free
//! shapes of 1,000 fresh configurations.
//!
//! ```sh
//! cargo run --release -p cable-calib --example kernel_scaling               # 400 .. 10,000
//! cargo run --release -p cable-calib --example kernel_scaling -- 400 800   # chosen sizes
//! ```

use std::time::Instant;

use cable_calib::family::Warp;
use cable_calib::selection::{fit_kernel_with, tip_of, Search, SplitMix};
use cable_core::nalgebra::Vector3;
use cable_core::{Arc, Section};

/// Sizes up to this also get the exact search (it grows as n³).
const EXACT_UP_TO: usize = 800;

/// Noise-free shape (s - L0 in m, bending vector u_x, u_y in rad) of counts / 60.
fn truth(x: [f64; 3]) -> [f64; 3] {
    let (a, b, c) = (x[0], x[1], x[2]);
    let ux = 0.9 * (a - 0.5 * (b + c)) + 0.25 * (3.0 * a).sin() * b;
    let uy = 0.78 * (b - c) + 0.2 * (a * c).sqrt();
    [-0.004 * (a + b + c) - 0.002 * a * b * c, ux, uy]
}

fn random_counts(rng: &mut SplitMix) -> [f64; 3] {
    loop {
        let mut c = [0.0; 3];
        for v in c.iter_mut() {
            if rng.uniform() < 0.6 {
                *v = (1.0 + (rng.uniform() * 60.0).floor()).min(60.0);
            }
        }
        if c.iter().any(|&v| v > 0.0) {
            return c;
        }
    }
}

/// Counts, noisy observed lengths (m) and noise-free tips (m) of some rows.
struct Rows {
    counts: Vec<[f64; 3]>,
    observed: Vec<[f64; 3]>,
    tips: Vec<Vector3<f64>>,
}

/// `n` rows.
fn data(section: &Section<f64>, n: usize, seed: u64) -> Rows {
    const NOISE_L: [[f64; 3]; 3] = [
        [1.5e-4, 0.0, 0.0],
        [0.5e-4, 1.2e-4, 0.0],
        [-0.3e-4, 0.4e-4, 1.0e-4],
    ];
    let mut rng = SplitMix(seed);
    let (mut counts, mut observed, mut tips) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..n {
        let c = random_counts(&mut rng);
        let s = truth(c.map(|v| v / 60.0));
        let arc = Arc::from_bending_vector(s[1], s[2], section.length() + s[0]).expect("a physical shape");
        let clean = section.observed_lengths(&arc);
        let g = [rng.normal(), rng.normal(), rng.normal()];
        observed.push(std::array::from_fn(|i| {
            clean[i] + (0..3).map(|k| NOISE_L[i][k] * g[k]).sum::<f64>()
        }));
        counts.push(c);
        tips.push(arc.tip());
    }
    Rows {
        counts,
        observed,
        tips,
    }
}

fn main() {
    let sizes: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let sizes = if sizes.is_empty() {
        vec![400, 800, 1_600, 3_200, 10_000]
    } else {
        sizes
    };
    let section = Section::thesis_distal();
    let test = data(&section, 1_000, 999);
    let (tc, tt) = (&test.counts, &test.tips);
    println!(
        "{:>7} {:>14} {:>10} {:>18}   length scales (z units), signal variance",
        "rows", "search", "fit (s)", "held-out tip (mm)"
    );
    for &n in &sizes {
        let Rows { counts, observed, .. } = data(&section, n, n as u64);
        let mut searches = vec![Search::for_rows(n)];
        if n <= EXACT_UP_TO && searches[0] != Search::Exact {
            searches.push(Search::Exact);
        }
        if n <= EXACT_UP_TO && searches[0] == Search::Exact {
            searches.push(Search::Inducing(cable_calib::selection::gp::SEARCH_CENTRES));
        }
        for search in searches {
            let t0 = Instant::now();
            let fit = fit_kernel_with(
                "kernel",
                &section,
                &counts,
                &observed,
                Warp::Identity,
                None,
                true,
                search,
            )
            .expect("the kernel fit");
            let secs = t0.elapsed().as_secs_f64();
            let ss: f64 = tc
                .iter()
                .zip(tt)
                .map(|(c, t)| (tip_of(&section, fit.model.observed(*c)).expect("a shape") - t).norm_squared())
                .sum();
            let label = match search {
                Search::Exact => "exact".to_string(),
                Search::Inducing(m) => format!("inducing {m}"),
            };
            let h = fit.info.kernel.expect("a kernel fit has hyperparameters");
            println!(
                "{n:>7} {label:>14} {secs:>10.2} {:>18.4}   {:.3?}, {:.3}",
                (ss / tc.len() as f64).sqrt() * 1e3,
                h.length_scales,
                h.signal_variance
            );
        }
    }
}
