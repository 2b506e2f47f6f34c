//! Tests of fitting, cross-validation and selection.

use super::*;

fn thesis_problem(which: &str) -> Problem {
    match which {
        "distal" => problem_from_data(&Section::thesis_distal(), &cable_io::thesis::appendix_a()).unwrap(),
        _ => problem_from_data(
            &Section::thesis_middle(),
            &cable_io::thesis::appendix_b().thesis_fit_rows(),
        )
        .unwrap(),
    }
}

use cable_core::nalgebra::Vector3;
use cable_core::POLY27_TERMS;

use crate::family::{
    packed_index, section_tip_prediction, Basis, BasisModel, InputMap, KernelBasis, UncertaintyStatus,
    MAX_CENTRES, MAX_TERMS, PACKED_LEN,
};

/// Observed length changes of a shape (s - L0, u_x, u_y) on `section`.
fn observed_of(section: &Section<f64>, shape: [f64; 3]) -> [f64; 3] {
    let arc = cable_core::Arc::from_bending_vector(shape[1], shape[2], section.length() + shape[0]).unwrap();
    section.observed_lengths(&arc)
}

/// Random counts: 1 to 3 active channels, integers in 1..=60.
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

/// Lower Cholesky factor of the synthetic noise covariance (observed lengths, m).
const NOISE_L: [[f64; 3]; 3] = [
    [1.5e-4, 0.0, 0.0],
    [0.5e-4, 1.2e-4, 0.0],
    [-0.3e-4, 0.4e-4, 1.0e-4],
];

fn noise_cov() -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| NOISE_L[i][k] * NOISE_L[j][k]).sum()))
}

/// A synthetic problem: shape = truth(counts / 60), observed lengths plus correlated
/// Gaussian noise with covariance [`noise_cov`].
fn synthetic(n: usize, seed: u64, truth: &dyn Fn([f64; 3]) -> [f64; 3]) -> Problem {
    let section = Section::thesis_distal();
    let mut rng = SplitMix(seed);
    let mut counts = Vec::new();
    let mut observed = Vec::new();
    for _ in 0..n {
        let c = random_counts(&mut rng);
        let clean = observed_of(&section, truth(c.map(|v| v / 60.0)));
        let g = [rng.normal(), rng.normal(), rng.normal()];
        observed.push(std::array::from_fn(|i| {
            clean[i] + (0..3).map(|k| NOISE_L[i][k] * g[k]).sum::<f64>()
        }));
        counts.push(c);
    }
    Problem::new(section, counts, observed, (1..=n).collect()).unwrap()
}

fn linear_truth(x: [f64; 3]) -> [f64; 3] {
    let d = cable_core::DEFAULT_TENDON_ANGLES_RAD;
    let mut u = [0.0, 0.0];
    for i in 0..3 {
        u[0] += 0.35 * x[i] * d[i].cos();
        u[1] += 0.35 * x[i] * d[i].sin();
    }
    [-0.004 * (x[0] + x[1] + x[2]), u[0], u[1]]
}

fn quadratic_truth(x: [f64; 3]) -> [f64; 3] {
    let l = linear_truth(x);
    [
        l[0] - 0.004 * x[0] * x[0] + 0.003 * x[1] * x[2],
        l[1] - 0.3 * x[0] * x[0] + 0.25 * x[1] * x[2],
        l[2] + 0.3 * x[1] * x[1] - 0.25 * x[0] * x[2],
    ]
}

fn smooth_truth(x: [f64; 3]) -> [f64; 3] {
    let l = linear_truth(x);
    let b = (-((x[0] - 0.5).powi(2) + (x[1] - 0.4).powi(2)) / 0.02).exp();
    [l[0], l[1] + 0.25 * (6.0 * x[0]).sin() * x[1], l[2] + 0.3 * b]
}

/// Fraction of fresh rows whose error is inside the predicted 68% ellipsoid, and per axis.
fn coverage(model: &BasisModel<f64>, test: &Problem) -> (f64, [f64; 3]) {
    let (mut inside, mut axis) = (0usize, [0usize; 3]);
    for i in 0..test.len() {
        let t = section_tip_prediction(&test.section, model, test.counts[i]).unwrap();
        let e = t.tip - test.tips[i];
        if t.mahalanobis_squared(&e).unwrap() <= CHI2_3_68 {
            inside += 1;
        }
        for k in 0..3 {
            if e[k].abs() <= t.covariance[(k, k)].sqrt() {
                axis[k] += 1;
            }
        }
    }
    let n = test.len() as f64;
    (inside as f64 / n, axis.map(|a| a as f64 / n))
}

/// Each variance within `tol`, the overall level (determinant^(1/3)) within `tol / 2`,
/// correlations within 0.1 of the truth.
fn assert_noise_close(fitted4: &[[f64; crate::family::OUTPUTS]; crate::family::OUTPUTS], tol: f64) {
    let fitted: &[[f64; 3]; 3] = &std::array::from_fn(|i| std::array::from_fn(|j| fitted4[i][j]));
    let t = noise_cov();
    let det = |m: &[[f64; 3]; 3]| cable_core::nalgebra::Matrix3::from_fn(|i, j| m[i][j]).determinant();
    let level = (det(fitted) / det(&t)).cbrt();
    assert!((level - 1.0).abs() < tol / 2.0, "noise level ratio {level}");
    for i in 0..3 {
        let rel = fitted[i][i] / t[i][i] - 1.0;
        assert!(
            rel.abs() < tol,
            "variance {i}: fitted {:.3e}, true {:.3e}",
            fitted[i][i],
            t[i][i]
        );
        for j in 0..i {
            let rf = fitted[i][j] / (fitted[i][i] * fitted[j][j]).sqrt();
            let rt = t[i][j] / (t[i][i] * t[j][j]).sqrt();
            assert!(
                (rf - rt).abs() < 0.1,
                "correlation {i}{j}: fitted {rf:.3}, true {rt:.3}"
            );
        }
    }
}

#[test]
fn fitted_noise_and_coverage_match_the_truth() {
    let train = synthetic(400, 11, &quadratic_truth);
    let test = synthetic(1000, 12, &quadratic_truth);
    for (family, tol) in [(Family::Poly(2), 0.2), (Family::Kernel(Warp::Identity), 0.25)] {
        let fit = family
            .fit(&train.section, &train.counts, &train.observed, &WarmStart::new())
            .unwrap();
        assert_noise_close(&fit.model.noise, tol);
        let (c, axis) = coverage(&fit.model, &test);
        assert!((c - 0.68).abs() < 0.05, "{}: chi2 coverage {c}", family.name());
        for a in axis {
            assert!(
                (a - 0.68).abs() < 0.05,
                "{}: axis coverage {axis:?}",
                family.name()
            );
        }
    }
    // a truth outside every polynomial family, fitted by the kernel
    let train = synthetic(300, 21, &smooth_truth);
    let test = synthetic(1000, 22, &smooth_truth);
    let fit = Family::Kernel(Warp::Identity)
        .fit(&train.section, &train.counts, &train.observed, &WarmStart::new())
        .unwrap();
    assert_noise_close(&fit.model.noise, 0.25);
    let (c, _) = coverage(&fit.model, &test);
    assert!((c - 0.68).abs() < 0.06, "kernel on smooth truth: {c}");
}

#[test]
fn cross_validated_coverage_is_near_nominal() {
    let p = synthetic(200, 31, &quadratic_truth);
    let s = cross_validate(&Family::Poly(2), &p, &loo_folds(p.len()), &WarmStart::new()).summary();
    assert!((s.chi2_68 - 0.68).abs() < 0.08, "{s:?}");
    assert_eq!(s.missing, 0);
    assert!(s.axis_1sd.iter().all(|a| (a - 0.68).abs() < 0.08), "{s:?}");
}

#[test]
fn selection_picks_the_true_family() {
    let candidates = vec![
        Family::Poly(1),
        Family::Poly(2),
        Family::Poly(3),
        Family::Poly27,
        Family::Kernel(Warp::Identity),
    ];
    let auto = Auto {
        candidates: candidates.clone(),
        ..Auto::default()
    };
    type Truth = dyn Fn([f64; 3]) -> [f64; 3];
    let cases: [(&Truth, Family); 2] = [
        (&linear_truth, Family::Poly(1)),
        (&quadratic_truth, Family::Poly(2)),
    ];
    for (truth, want) in cases {
        for seed in [41, 42, 43] {
            let p = synthetic(160, seed, truth);
            let sel = auto.select(&p, &WarmStart::new());
            assert_eq!(candidates[sel.chosen], want, "seed {seed}: {:?}", sel.scores);
        }
    }
    // a smooth truth that no polynomial family contains
    let p = synthetic(160, 44, &smooth_truth);
    let sel = auto.select(&p, &WarmStart::new());
    assert_eq!(
        candidates[sel.chosen],
        Family::Kernel(Warp::Identity),
        "{:?}",
        sel.scores
    );
}

/// A learner that memorises its training rows: a kernel model with tiny length scales
/// that interpolates them and predicts (almost) nothing anywhere else. Any held-out row
/// that leaked into its training set would be predicted exactly.
struct Memoriser;

impl Learner for Memoriser {
    fn name(&self) -> String {
        "memoriser".into()
    }
    fn complexity(&self) -> usize {
        0
    }
    fn fit(
        &self,
        section: &Section<f64>,
        counts: &[[f64; 3]],
        observed: &[[f64; 3]],
        _warm: &WarmStart,
    ) -> std::result::Result<Fitted, FamilyFitError> {
        assert!(counts.len() <= MAX_CENTRES);
        let input = InputMap {
            warp: Warp::Identity,
            scale: [60.0; 3],
        };
        // elsewhere it predicts every tendon 50 mm shorter: far from any row
        let mut centres = [[0.0; 3]; MAX_CENTRES];
        let mut weights = [[0.0; 4]; MAX_TERMS];
        weights[0] = [-0.05, -0.05, -0.05, 0.0];
        for (i, c) in counts.iter().enumerate() {
            centres[i] = input.map(*c).0;
            weights[4 + i] = [
                observed[i][0] + 0.05,
                observed[i][1] + 0.05,
                observed[i][2] + 0.05,
                0.0,
            ];
        }
        let p = 4 + counts.len();
        let mut factor = [0.0; PACKED_LEN];
        for i in 0..p {
            factor[packed_index(i, i)] = 1.0;
        }
        let model = BasisModel {
            input,
            basis: Basis::Kernel(KernelBasis {
                centres,
                len: counts.len(),
                length_scales: [1e-4; 3],
                signal_variance: 1.0,
                max_training_distance: 0.0,
            }),
            output: crate::family::Output::Observed,
            weights,
            precision_factor: factor,
            noise: std::array::from_fn(|i| {
                std::array::from_fn(|j| if i < 3 && j < 3 { noise_cov()[i][j] } else { 0.0 })
            }),
            undetermined: 0,
            compresses: section.has_springs(),
            domain: fit::domain_of(counts),
            max_training_leverage: 1.0,
            clamp: false,
        };
        let info = FitInfo {
            family: "memoriser".into(),
            rows: counts.len(),
            terms: p,
            rank: p,
            condition_number: 1.0,
            undetermined: vec![],
            effective_parameters: counts.len() as f64,
            penalty: None,
            kernel: None,
            leverage: vec![1.0; counts.len()],
            residuals: vec![[0.0; 4]; counts.len()],
        };
        Ok(Fitted { model, info })
    }
}

#[test]
fn cross_validation_cannot_leak() {
    let p = synthetic(40, 51, &quadratic_truth);
    // the memoriser reproduces every row it was fitted on...
    let all = Memoriser
        .fit(&p.section, &p.counts, &p.observed, &WarmStart::new())
        .unwrap();
    for i in 0..p.len() {
        let t = section_tip_prediction(&p.section, &all.model, p.counts[i]).unwrap();
        assert!((t.tip - p.tips[i]).norm() < 1e-9, "row {i}");
    }
    // ...so a held-out row predicted well would have leaked into its fold's fit
    for folds in [loo_folds(p.len()), kfold(p.len(), 5, 3)] {
        let r = cross_validate(&Memoriser, &p, &folds, &WarmStart::new());
        for h in &r.held_out {
            let e = h.tip_error().unwrap();
            assert!(
                e > 5e-3,
                "row {} predicted to {e} m: the held-out row leaked",
                h.index
            );
        }
    }
    // nested: the inner selection sees only its training rows, so the memoriser never
    // wins it, and the outer held-out errors are exactly those of the other candidate
    let auto: Auto<Box<dyn Learner>> = Auto {
        candidates: vec![Box::new(Memoriser), Box::new(Family::Poly(1))],
        k: 5,
        seeds: vec![1],
        rule: SelectionRule::MinRms,
    };
    let sel = auto.select(&p, &WarmStart::new());
    assert_eq!(sel.chosen, 1, "{:?}", sel.scores);
    let nested = cross_validate(&auto, &p, &loo_folds(p.len()), &WarmStart::new());
    let plain = cross_validate(&Family::Poly(1), &p, &loo_folds(p.len()), &WarmStart::new());
    assert_eq!(nested.held_out, plain.held_out);
}

#[test]
fn folds_partition_the_rows() {
    for (n, k) in [(10, 3), (196, 5), (7, 7)] {
        let f = kfold(n, k, 9);
        assert_eq!(f.len(), k);
        let mut all: Vec<usize> = f.concat();
        all.sort_unstable();
        assert_eq!(all, (0..n).collect::<Vec<_>>());
        assert!(f.iter().all(|x| x.len() == n / k || x.len() == n / k + 1));
        assert_eq!(f, kfold(n, k, 9));
        assert_ne!(f, kfold(n, k, 10));
    }
    for f in Family::defaults() {
        assert_eq!(Family::parse(&f.name()), Some(f));
    }
    assert_eq!(Family::parse("poly4"), Some(Family::Poly(4)));
    assert_eq!(Family::parse("poly5"), None);
}

#[test]
fn thesis27_is_the_least_squares_poly27() {
    let sec = Section::thesis_distal();
    let data = cable_io::thesis::appendix_a();
    let (reference, _) = crate::calibrate::fit_poly27(&sec, &data).unwrap();
    let p = problem_from_data(&sec, &data).unwrap();
    let fit = Family::Poly27
        .fit(&p.section, &p.counts, &p.observed, &WarmStart::new())
        .unwrap();
    assert_eq!(fit.info.rank, 27);
    for i in 0..p.len() {
        let a = reference.model.evaluate(p.counts[i]);
        let o = fit.model.observed(p.counts[i]);
        for t in 0..3 {
            assert!((a.modeled[t] + a.compression - o[t]).abs() < 1e-12, "row {i}");
        }
        assert!((reference.leverage(p.counts[i]) - fit.info.leverage[i]).abs() < 1e-9);
    }
}

/// One rank rule (`cable_core::fit::determined_columns`): the core's streaming 27-term fit
/// and the `thesis27` family agree on the rank and on which monomials the data leave
/// undetermined, on the full data sets and on subsets where fewer monomials are
/// determined.
#[test]
fn both_27_term_fits_share_the_rank_rule() {
    let sets = [
        (
            Section::thesis_middle(),
            cable_io::thesis::appendix_b().thesis_fit_rows(),
        ),
        (Section::thesis_distal(), cable_io::thesis::appendix_a()),
    ];
    let mut ranks = Vec::new();
    for (sec, data) in &sets {
        for rows in [12, 30, 60, data.len()] {
            let sub = data.select(|i| i < rows);
            let (core, _) = crate::calibrate::fit_poly27(sec, &sub).unwrap();
            let p = problem_from_data(sec, &sub).unwrap();
            let fit = Family::Poly27
                .fit(&p.section, &p.counts, &p.observed, &WarmStart::new())
                .unwrap();
            let mut core_und: Vec<[u8; 3]> = (0..POLY27_TERMS)
                .filter(|&k| core.undetermined & (1 << k) != 0)
                .map(cable_core::model::poly27_exponents)
                .collect();
            let tensor = crate::family::MonomialBasis::tensor27();
            let mut family_und: Vec<[u8; 3]> = fit
                .info
                .undetermined
                .iter()
                .map(|&k| tensor.exponents[k])
                .collect();
            core_und.sort_unstable();
            family_und.sort_unstable();
            assert_eq!(core_und, family_und, "{rows} rows");
            assert_eq!(core.rank, fit.info.rank, "{rows} rows");
            ranks.push(core.rank);
        }
    }
    // the subsets do exercise the rule: some leave monomials undetermined, some none
    assert!(ranks.iter().any(|&r| r < 19) && ranks.contains(&27), "{ranks:?}");
}

#[test]
fn undetermined_directions_and_extrapolation_are_reported() {
    let p = thesis_problem("middle");
    let fit = Family::Poly27
        .fit(&p.section, &p.counts, &p.observed, &WarmStart::new())
        .unwrap();
    assert_eq!(fit.info.rank, 19);
    let und: Vec<[u8; 3]> = fit
        .info
        .undetermined
        .iter()
        .map(|&k| crate::family::MonomialBasis::tensor27().exponents[k])
        .collect();
    assert_eq!(und.len(), 8);
    assert!(und.iter().all(|e| e.iter().all(|&x| x >= 1)));
    let t = section_tip_prediction(&p.section, &fit.model, [10.0, 10.0, 10.0]).unwrap();
    assert_eq!(t.status, UncertaintyStatus::Unbounded);
    let t = section_tip_prediction(&p.section, &fit.model, [10.0, 10.0, 0.0]).unwrap();
    assert_eq!(t.status, UncertaintyStatus::Bounded);
    // the kernel model is bounded there, but knows it is outside the data
    let k = Family::Kernel(Warp::Identity)
        .fit(&p.section, &p.counts, &p.observed, &WarmStart::new())
        .unwrap();
    let a = k.model.assess([10.0, 10.0, 10.0]);
    assert!(a.bounded && a.extrapolates());
    assert_eq!(a.coverage, cable_core::Coverage::UnseenPattern);
    assert!(!k.model.assess(p.counts[3]).extrapolates());
    // a channel that never moved: its trend feature is undetermined
    let idx: Vec<usize> = (0..p.len()).filter(|&i| p.counts[i][2] == 0.0).collect();
    let s = p.subset(&idx);
    let k = Family::Kernel(Warp::Identity)
        .fit(&s.section, &s.counts, &s.observed, &WarmStart::new())
        .unwrap();
    assert_eq!(k.info.undetermined, vec![3]);
    let t = section_tip_prediction(&s.section, &k.model, [5.0, 5.0, 1.0]).unwrap();
    assert_eq!(t.status, UncertaintyStatus::Unbounded);
    let t = section_tip_prediction(&s.section, &k.model, [5.0, 5.0, 0.0]).unwrap();
    assert_eq!(t.status, UncertaintyStatus::Bounded);
    // too few rows is an error, not garbage
    let tiny = p.subset(&[0, 1, 2]);
    assert!(Family::Poly(2)
        .fit(&tiny.section, &tiny.counts, &tiny.observed, &WarmStart::new())
        .is_err());
    let exact = synthetic(4, 3, &linear_truth);
    assert!(matches!(
        Family::Poly(1).fit(&exact.section, &exact.counts, &exact.observed, &WarmStart::new()),
        Err(FamilyFitError::TooFewRows { .. })
    ));
}

#[test]
fn models_pass_core_validation_and_evaluate_in_f32_range() {
    let p = synthetic(120, 61, &smooth_truth);
    for f in Family::defaults() {
        let fit = f
            .fit(&p.section, &p.counts, &p.observed, &WarmStart::new())
            .unwrap();
        fit.model.validate().unwrap();
        let v: Vector3<f64> = section_tip_prediction(&p.section, &fit.model, p.counts[0])
            .unwrap()
            .tip;
        assert!(v.iter().all(|x| x.is_finite()));
    }
}

// ---- the thesis figures (data/ Appendices A and B), guarded both ways: a figure that
// gets worse is a regression, one that gets suspiciously better may be a leak ----

fn assert_window(what: &str, value_m: f64, want_mm: f64, tol_mm: f64) {
    let v = value_m * 1e3;
    assert!(
        (v - want_mm).abs() <= tol_mm,
        "{what}: {v:.2} mm, expected {want_mm} +- {tol_mm} mm"
    );
}

/// Leave-one-out of a kernel family with each fold's search warm-started at the fit on
/// all rows (faster; `warm_start_reaches_the_cold_optimum` shows it ends where a cold
/// start does).
fn kernel_loo(p: &Problem, f: Family) -> CvSummary {
    let full = f
        .fit(&p.section, &p.counts, &p.observed, &WarmStart::new())
        .unwrap();
    let mut w = WarmStart::new();
    w.insert(f.name(), full.info.kernel.unwrap().theta);
    cross_validate(&f, p, &loo_folds(p.len()), &w).summary()
}

#[test]
fn thesis_figures_distal() {
    let p = thesis_problem("distal");
    let opts = EvalOptions {
        seeds: vec![],
        ..EvalOptions::default()
    };
    let r = evaluate(&Family::Poly27, &p, &opts, &WarmStart::new());
    let loo = r.loo.unwrap();
    assert_window("thesis27 train", r.train_rms.unwrap(), 25.6, 0.5);
    assert_window("thesis27 LOO", loo.rms, 51.2, 0.5);
    assert_window("thesis27 LOO median", loo.median, 21.5, 0.5);
    let top: Vec<usize> = r.dominant_rows.iter().take(3).map(|d| d.row).collect();
    assert_eq!(top, vec![44, 43, 196]);
    assert!(r.dominant_rows[..3].iter().all(|d| d.leverage > 0.97));
    assert_window(
        "poly3 LOO",
        evaluate(&Family::Poly(3), &p, &opts, &WarmStart::new())
            .loo
            .unwrap()
            .rms,
        29.7,
        0.5,
    );
    let k = kernel_loo(&p, Family::Kernel(Warp::Sqrt));
    assert_window("kernel_sqrt LOO", k.rms, 25.5, 0.5);
    assert_window("kernel_sqrt LOO median", k.median, 15.5, 0.7);
    assert_eq!(k.missing, 0);
    assert!((0.6..0.8).contains(&k.chi2_68), "{k:?}");
    assert!(k.axis_1sd.iter().all(|a| (0.6..0.8).contains(a)), "{k:?}");
}

#[test]
fn thesis_figures_middle() {
    let p = thesis_problem("middle");
    let opts = EvalOptions {
        seeds: vec![],
        ..EvalOptions::default()
    };
    let r = evaluate(&Family::Poly27, &p, &opts, &WarmStart::new());
    assert_window("thesis27 train", r.train_rms.unwrap(), 13.3, 0.5);
    assert_window("thesis27 LOO", r.loo.unwrap().rms, 15.7, 0.5);
    assert_window("thesis27 LOO median", r.loo.unwrap().median, 11.8, 0.5);
    assert_eq!(r.fit.as_ref().unwrap().info.rank, 19);
    assert_window(
        "poly3 LOO",
        evaluate(&Family::Poly(3), &p, &opts, &WarmStart::new())
            .loo
            .unwrap()
            .rms,
        15.3,
        0.5,
    );
    let polar = evaluate(&Family::PolarPoly(3), &p, &opts, &WarmStart::new())
        .loo
        .unwrap();
    assert_window("polar3 LOO", polar.rms, 14.7, 0.4);
    assert!((0.6..0.8).contains(&polar.chi2_68), "{polar:?}");
    let k = kernel_loo(&p, Family::Kernel(Warp::Identity));
    assert_window("kernel LOO", k.rms, 15.6, 0.5);
    assert!((0.6..0.8).contains(&k.chi2_68), "{k:?}");
}

#[test]
fn auto_nested_figures() {
    // outer 5-fold around the whole selection (inner 5-fold x 2 seeds per outer fold)
    for (which, want) in [("distal", 26.7), ("middle", 16.9)] {
        let p = thesis_problem(which);
        let s = cross_validate(&Auto::default(), &p, &kfold(p.len(), 5, 1), &WarmStart::new()).summary();
        assert_window(&format!("{which} auto nested 5-fold"), s.rms, want, 1.0);
        assert_eq!(s.missing, 0);
    }
}

#[test]
fn warm_start_reaches_the_cold_optimum() {
    let p = thesis_problem("distal");
    let f = Family::Kernel(Warp::Sqrt);
    let full = f
        .fit(&p.section, &p.counts, &p.observed, &WarmStart::new())
        .unwrap();
    let mut w = WarmStart::new();
    w.insert(f.name(), full.info.kernel.unwrap().theta);
    for i in [0usize, 43, 150] {
        let idx: Vec<usize> = (0..p.len()).filter(|&j| j != i).collect();
        let s = p.subset(&idx);
        let warm = f.fit(&s.section, &s.counts, &s.observed, &w).unwrap();
        let cold = f
            .fit(&s.section, &s.counts, &s.observed, &WarmStart::new())
            .unwrap();
        let (a, b) = (warm.info.kernel.unwrap().theta, cold.info.kernel.unwrap().theta);
        assert!(
            (0..4).all(|k| (a[k] - b[k]).abs() < 1e-3),
            "fold {i}: {a:?} vs {b:?}"
        );
        let ta = section_tip_prediction(&p.section, &warm.model, p.counts[i])
            .unwrap()
            .tip;
        let tb = section_tip_prediction(&p.section, &cold.model, p.counts[i])
            .unwrap()
            .tip;
        assert!((ta - tb).norm() < 1e-5, "fold {i}");
    }
}

/// The comparison tables of the report (slow: every kernel fold from a cold start, and
/// the nested leave-one-out of the selection). `cargo test -p cable-calib --release --
/// --ignored report_thesis_tables --nocapture`.
#[test]
#[ignore]
fn report_thesis_tables() {
    let only = std::env::var("SECTIONS").unwrap_or_else(|_| "distal,middle".into());
    let with_auto_loo = std::env::var("AUTO_LOO").map_or(true, |v| v != "0");
    let mm = |v: f64| v * 1e3;
    for which in only.split(',') {
        let p = thesis_problem(which);
        println!("\n### {which} ({} rows)\n", p.len());
        println!("| family | train RMS | LOO RMS | LOO median | 5-fold RMS (5 seeds) | chi2 68% | 1-sigma x/y/z | edf | rows dominating LOO (row: mm, share, leverage) |");
        println!("|---|---|---|---|---|---|---|---|---|");
        for f in Family::defaults() {
            let t = std::time::Instant::now();
            let r = evaluate(&f, &p, &EvalOptions::default(), &WarmStart::new());
            let loo = r.loo.unwrap();
            let (m, sd) = r.kfold_rms().unwrap();
            let fit = r.fit.as_ref().unwrap();
            let dom: Vec<String> = r
                .dominant_rows
                .iter()
                .take(4)
                .map(|d| {
                    format!(
                        "{}: {:.0}, {:.0}%, {:.2}",
                        d.row,
                        mm(d.tip_error),
                        100.0 * d.share,
                        d.leverage
                    )
                })
                .collect();
            println!(
                "| {} | {:.1} | {:.1}{} | {:.1} | {:.1} ± {:.1} | {:.2} | {:.2}/{:.2}/{:.2} | {:.1} | {} |",
                r.family,
                mm(r.train_rms.unwrap_or(f64::NAN)),
                mm(loo.rms),
                if loo.missing > 0 {
                    format!(" ({} missing)", loo.missing)
                } else {
                    String::new()
                },
                mm(loo.median),
                mm(m),
                mm(sd),
                loo.chi2_68,
                loo.axis_1sd[0],
                loo.axis_1sd[1],
                loo.axis_1sd[2],
                fit.info.effective_parameters,
                dom.join("; ")
            );
            eprintln!(
                "  {} {:.0}s {:?} penalty {:?}",
                r.family,
                t.elapsed().as_secs_f64(),
                fit.info.kernel.map(|k| (k.length_scales, k.signal_variance)),
                fit.info.penalty
            );
        }
        let auto = Auto::default();
        let sel = auto.select(&p, &WarmStart::new());
        println!(
            "\nauto on all rows selects {} (inner CV RMS: {})",
            sel.scores[sel.chosen].family,
            sel.scores
                .iter()
                .map(|s| format!("{} {:.1}", s.family, mm(s.rms)))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let k: Vec<f64> = repeated_kfold(&auto, &p, 5, &[1, 2, 3, 4, 5], &WarmStart::new())
            .iter()
            .map(|r| mm(r.summary().rms))
            .collect();
        let (m, sd) = mean_sd(&k);
        println!("auto nested 5-fold x 5 seeds: {m:.1} ± {sd:.1} mm ({k:.1?})");
        if with_auto_loo {
            let t = std::time::Instant::now();
            let s = cross_validate(&auto, &p, &loo_folds(p.len()), &WarmStart::new()).summary();
            println!(
                "auto nested LOO: {:.1} mm, median {:.1} mm, chi2 68% {:.2}, 1-sigma {:.2}/{:.2}/{:.2}, flagged extrapolation {} ({:.0} s)",
                mm(s.rms), mm(s.median), s.chi2_68, s.axis_1sd[0], s.axis_1sd[1], s.axis_1sd[2], s.extrapolated, t.elapsed().as_secs_f64()
            );
        }
    }
}

#[test]
fn models_round_trip_through_calibration_json() {
    use cable_io::basis_entry::{KernelEntry, PolynomialEntry};
    /// What `calibration::ModelEntry` gets: newtype variants tagged by `family`.
    #[derive(Debug, PartialEq, serde::Serialize, serde::Deserialize)]
    #[serde(tag = "family", rename_all = "snake_case", deny_unknown_fields)]
    enum Mirror {
        Polynomial(PolynomialEntry),
        Kernel(KernelEntry),
    }
    let p = thesis_problem("middle");
    for f in [
        Family::Poly27,
        Family::Ridge27,
        Family::PolarPoly(3),
        Family::Kernel(Warp::Sqrt),
    ] {
        let fit = f
            .fit(&p.section, &p.counts, &p.observed, &WarmStart::new())
            .unwrap();
        let entry = match PolynomialEntry::from_model(&fit.model, &f.name(), None) {
            Some(e) => Mirror::Polynomial(e),
            None => Mirror::Kernel(KernelEntry::from_model(&fit.model, &f.name(), None).unwrap()),
        };
        let text = serde_json::to_string(&entry).unwrap();
        let back: Mirror = serde_json::from_str(&text).unwrap();
        assert_eq!(back, entry);
        let model = match &back {
            Mirror::Polynomial(e) => e.to_model(&p.section).unwrap(),
            Mirror::Kernel(e) => e.to_model(&p.section).unwrap(),
        };
        assert_eq!(model, fit.model, "{}", f.name());
        // unknown fields are refused, as everywhere in the file
        let bad = text.replacen("\"name\"", "\"nmae\"", 1);
        assert!(serde_json::from_str::<Mirror>(&bad).is_err());
    }
    // a corrupted factor is refused with a message
    let fit = Family::Poly(2)
        .fit(&p.section, &p.counts, &p.observed, &WarmStart::new())
        .unwrap();
    let mut e = PolynomialEntry::from_model(&fit.model, "poly2", None).unwrap();
    e.precision_factor[3].pop();
    assert!(e.to_model(&p.section).unwrap_err().contains("precision_factor"));
}

#[test]
fn kernel_objective_gradient_matches_finite_differences() {
    let p = synthetic(40, 71, &smooth_truth);
    let z: Vec<[f64; 3]> = p.counts.iter().map(|c| c.map(|v| v / 60.0)).collect();
    for trend in [[true; 3], [true, false, true]] {
        let theta = [-1.2, -0.7, -0.9, 0.4];
        let (_, g) = gp::objective(&z, &p.observed, &trend, &theta).unwrap();
        for k in 0..4 {
            let h = 1e-5;
            let (mut tp, mut tm) = (theta, theta);
            tp[k] += h;
            tm[k] -= h;
            let fd = (gp::objective(&z, &p.observed, &trend, &tp).unwrap().0
                - gp::objective(&z, &p.observed, &trend, &tm).unwrap().0)
                / (2.0 * h);
            assert!(
                (fd - g[k]).abs() < 1e-5 * (1.0 + g[k].abs()),
                "{k}: {fd} vs {}",
                g[k]
            );
        }
    }
    // and the optimiser finds the minimum of a plain quadratic
    let (x, _, _) = gp::bfgs(
        |t| {
            let d: [f64; 4] = std::array::from_fn(|i| t[i] - i as f64);
            let f = d.iter().enumerate().map(|(i, v)| (1.0 + i as f64) * v * v).sum();
            Some((f, std::array::from_fn(|i| 2.0 * (1.0 + i as f64) * d[i])))
        },
        [5.0; 4],
        100,
    )
    .unwrap();
    assert!((0..4).all(|i| (x[i] - i as f64).abs() < 1e-6), "{x:?}");
}

#[test]
fn a_selection_reports_every_fold_and_stops_within_one_when_cancelled() {
    use progress::{watching, Position, Progress, Stage};
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::sync::{Arc, Mutex};
    /// Counts the steps; asks to stop from step `stop_at` on.
    struct StopAt(usize, AtomicUsize, Mutex<Vec<Position>>);
    impl Progress for StopAt {
        fn step(&self, at: &Position) {
            self.1.fetch_add(1, Ordering::Relaxed);
            self.2.lock().unwrap().push(at.clone());
        }
        fn cancelled(&self) -> bool {
            self.1.load(Ordering::Relaxed) >= self.0
        }
    }
    let data = cable_io::thesis::appendix_b().thesis_fit_rows();
    let section = Section::thesis_middle();
    let options = SelectionOptions {
        families: vec![Family::Poly(1), Family::Kernel(Warp::Identity)],
        folds: 5,
        repeats: 2,
        loo: false,
        ..SelectionOptions::default()
    };
    // uncancelled: per family, the fit on all rows, then 2 repeats of 5 folds
    let all = Arc::new(StopAt(usize::MAX, AtomicUsize::new(0), Mutex::new(Vec::new())));
    let sel = watching(all.clone(), || {
        select_section(&section, &data, "middle", &options)
    });
    assert!(sel.is_ok());
    let steps = all.2.lock().unwrap().clone();
    assert_eq!(steps.len(), 2 * (1 + 2 * 5));
    assert_eq!(steps[0].to_string(), "poly1 family 1/2, fit on all rows");
    assert_eq!(
        steps[11 + 8].to_string(),
        "kernel family 2/2, 5-fold repeat 2/2, fold 3/5"
    );
    assert_eq!(
        steps[11 + 8].stage,
        Stage::KFold {
            repeat: 2,
            repeats: 2
        }
    );
    // cancelled at the kernel's second fold: the error, and no step after it
    let stop = Arc::new(StopAt(11 + 3, AtomicUsize::new(0), Mutex::new(Vec::new())));
    let r = watching(stop.clone(), || {
        select_section(&section, &data, "middle", &options)
    });
    assert!(matches!(r, Err(crate::Error::Cancelled)), "{r:?}");
    assert_eq!(stop.1.load(Ordering::Relaxed), 11 + 3);
}

#[test]
fn the_inducing_objective_is_the_exact_one_when_every_row_is_a_centre() {
    let p = synthetic(40, 72, &smooth_truth);
    let z: Vec<[f64; 3]> = p.counts.iter().map(|c| c.map(|v| v / 60.0)).collect();
    // distinct rows only: duplicated centres make K_mm singular
    let mut rows: Vec<[f64; 3]> = Vec::new();
    for r in &z {
        if !rows.contains(r) {
            rows.push(*r);
        }
    }
    let centres = gp::farthest_points(&z, z.len());
    assert_eq!(
        centres.len(),
        rows.len(),
        "farthest points stop at the distinct rows"
    );
    let c: Vec<[f64; 3]> = centres.iter().map(|&i| z[i]).collect();
    for trend in [[true; 3], [true, false, true]] {
        // long length scales make K_mm ill-conditioned: moderate ones here
        let theta = [-1.6, -1.4, -1.5, 0.2];
        let (f, g) = gp::objective(&z, &p.observed, &trend, &theta).unwrap();
        let (fi, gi) = gp::objective_inducing_gradient(&z, &p.observed, &trend, &theta, &c).unwrap();
        assert!((f - fi).abs() < 1e-5 * (1.0 + f.abs()), "{f} vs {fi}");
        for k in 0..4 {
            assert!(
                (g[k] - gi[k]).abs() < 1e-3 * (1.0 + g[k].abs()),
                "{k}: {g:?} vs {gi:?}"
            );
        }
    }
    // fewer centres: a different, finite objective
    let few: Vec<[f64; 3]> = gp::farthest_points(&z, 8).iter().map(|&i| z[i]).collect();
    let f8 = gp::objective_inducing(&z, &p.observed, &[true; 3], &[-1.6, -1.4, -1.5, 0.2], &few).unwrap();
    assert!(f8.is_finite());
}

#[test]
fn farthest_points_spread_over_the_data() {
    // a 5 x 5 x 5 grid: the first 8 picks after the centre are the corners
    let mut z = Vec::new();
    for i in 0..5 {
        for j in 0..5 {
            for k in 0..5 {
                z.push([i as f64 / 4.0, j as f64 / 4.0, k as f64 / 4.0]);
            }
        }
    }
    let f = gp::farthest_points(&z, 9);
    assert_eq!(z[f[0]], [0.5; 3]);
    for &i in &f[1..] {
        assert!(z[i].iter().all(|&v| v == 0.0 || v == 1.0), "{:?}", z[i]);
    }
    assert_eq!(gp::farthest_points(&z, 0), Vec::<usize>::new());
    assert_eq!(gp::farthest_points(&z, 1000).len(), 125);
}

#[test]
fn large_kernel_fits_search_on_inducing_points_and_predict_as_well() {
    // above the threshold the approximate search is used; its held-out error is within
    // a few percent of the exact search's on the same rows (here on fewer rows than the
    // threshold, where the exact search is quick; `examples/kernel_scaling.rs` compares
    // them at 400 and 800 rows)
    let train = synthetic(250, 81, &smooth_truth);
    let test = synthetic(400, 82, &smooth_truth);
    assert_eq!(
        gp::Search::for_rows(gp::EXACT_SEARCH_MAX_ROWS + 1),
        gp::Search::Inducing(gp::SEARCH_CENTRES)
    );
    assert_eq!(gp::Search::for_rows(gp::EXACT_SEARCH_MAX_ROWS), gp::Search::Exact);
    let rms = |search| {
        let f = fit_kernel_with(
            "kernel",
            &train.section,
            &train.counts,
            &train.observed,
            Warp::Identity,
            None,
            true,
            search,
        )
        .unwrap();
        assert!(f.info.rows == train.len() && f.info.kernel.is_some());
        let mut ss = 0.0;
        for i in 0..test.len() {
            let t = tip_of(&test.section, f.model.observed(test.counts[i])).unwrap();
            ss += (t - test.tips[i]).norm_squared();
        }
        (ss / test.len() as f64).sqrt()
    };
    let exact = rms(gp::Search::Exact);
    let approx = rms(gp::Search::Inducing(gp::SEARCH_CENTRES));
    assert!(
        approx < 1.05 * exact,
        "held-out RMS: exact {exact}, inducing {approx}"
    );
}
