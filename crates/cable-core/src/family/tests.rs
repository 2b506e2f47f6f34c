//! Unit tests of the evaluation side (fitting is tested in cable-calib).

use super::super as root;
use super::nalgebra::{Matrix3, Vector3};
use super::*;

fn lcg(state: &mut u64) -> f64 {
    *state = state
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*state >> 11) as f64) / ((1u64 << 53) as f64)
}

/// A model with random weights and a random well-conditioned precision factor.
fn random_model(basis: Basis<f64>, warp: Warp, seed: u64) -> BasisModel<f64> {
    let mut st = seed;
    let p = basis.len();
    let mut weights = [[0.0; OUTPUTS]; MAX_TERMS];
    for w in weights.iter_mut().take(p) {
        for v in w.iter_mut().take(3) {
            *v = (lcg(&mut st) - 0.5) * 0.01;
        }
    }
    let mut l = [0.0; PACKED_LEN];
    for i in 0..p {
        for j in 0..i {
            l[packed_index(i, j)] = (lcg(&mut st) - 0.5) * 0.3;
        }
        l[packed_index(i, i)] = 1.0 + lcg(&mut st);
    }
    BasisModel {
        input: InputMap {
            warp,
            scale: [60.0, 80.0, 90.0],
        },
        basis,
        output: Output::Observed,
        weights,
        precision_factor: l,
        noise: [
            [4e-6, 1e-6, 0.0, 0.0],
            [1e-6, 3e-6, -5e-7, 0.0],
            [0.0, -5e-7, 2e-6, 0.0],
            [0.0; 4],
        ],
        undetermined: 0,
        compresses: true,
        domain: CountDomain {
            range: [[0.0, 60.0], [0.0, 80.0], [0.0, 90.0]],
            patterns: 0b0111_1111,
        },
        max_training_leverage: 0.5,
        clamp: false,
    }
}

fn kernel_basis(seed: u64, m: usize) -> KernelBasis<f64> {
    let mut st = seed;
    let mut centres = [[0.0; 3]; MAX_CENTRES];
    for c in centres.iter_mut().take(m) {
        *c = [lcg(&mut st), lcg(&mut st), lcg(&mut st)];
    }
    KernelBasis {
        centres,
        len: m,
        length_scales: [0.3, 0.5, 0.4],
        signal_variance: 2.0,
        max_training_distance: 1.0,
    }
}

#[test]
fn bases_have_the_documented_sizes() {
    let n: [usize; 4] = core::array::from_fn(|d| MonomialBasis::total_degree(d as u8 + 1).unwrap().len);
    assert_eq!(n, [4, 10, 20, 35]);
    assert!(MonomialBasis::total_degree(0).is_none());
    assert!(MonomialBasis::total_degree(5).is_none());
    let t = MonomialBasis::tensor27();
    for k in 0..27 {
        assert_eq!(t.exponents[k], root::model::poly27_exponents(k), "{k}");
    }
    let d2 = MonomialBasis::total_degree(2).unwrap();
    assert_eq!(&d2.exponents[..4], &[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]);
    assert!((0..d2.len).all(|k| d2.degree(k) <= 2));
    // all distinct
    for a in 0..35 {
        for b in 0..a {
            let d4 = MonomialBasis::total_degree(4).unwrap();
            assert_ne!(d4.exponents[a], d4.exponents[b]);
        }
    }
    assert!(MonomialBasis::new(&[[5, 0, 0]]).is_none());
}

#[test]
fn warp_is_smooth_and_odd() {
    for x in [-30.0f64, -1.0, -1e-3, 0.0, 1e-3, 0.5, 7.0, 120.0] {
        let (w, dw) = Warp::Sqrt.apply(x);
        let h = 1e-6;
        let fd = (Warp::Sqrt.apply(x + h).0 - Warp::Sqrt.apply(x - h).0) / (2.0 * h);
        // one-sided curvature at 0 (the odd extension): O(h) there
        assert!((fd - dw).abs() < 1e-6, "{x}: {fd} vs {dw}");
        assert_eq!(Warp::Sqrt.apply(-x).0, -w);
    }
    assert_eq!(Warp::Sqrt.apply(0.0f64), (0.0, 0.5));
    assert_eq!(Warp::Sqrt.apply(3.0f64).0, 1.0);
}

#[test]
fn jacobian_matches_finite_differences() {
    let bases = [
        (Basis::Monomials(MonomialBasis::tensor27()), Warp::Identity),
        (
            Basis::Monomials(MonomialBasis::total_degree(4).unwrap()),
            Warp::Sqrt,
        ),
        (Basis::Kernel(kernel_basis(5, 20)), Warp::Sqrt),
        (Basis::Kernel(kernel_basis(6, MAX_CENTRES)), Warp::Identity),
    ];
    for (i, (b, w)) in bases.into_iter().enumerate() {
        for compresses in [true, false] {
            let mut m = random_model(b, w, 11 + i as u64);
            m.compresses = compresses;
            for counts in [[10.0, 20.0, 30.0], [0.0, 45.0, 3.0], [55.0, 0.0, 0.0]] {
                let (a, j) = m.evaluate_with_jacobian(counts);
                assert_eq!(a, m.evaluate(counts));
                let obs = m.observed(counts);
                for t in 0..3 {
                    assert!((a.modeled[t] + a.compression - obs[t]).abs() < 1e-15);
                }
                let jo = j.observed();
                for k in 0..3 {
                    let h = 1e-6;
                    let mut cp = counts;
                    let mut cm = counts;
                    cp[k] += h;
                    cm[k] -= h;
                    let (op, om) = (m.observed(cp), m.observed(cm));
                    for t in 0..3 {
                        let fd = (op[t] - om[t]) / (2.0 * h);
                        let scale = 1e-6 + jo[(t, k)].abs();
                        assert!(
                            (fd - jo[(t, k)]).abs() < 1e-5 * scale,
                            "basis {i} {counts:?} {t} {k}: {fd} {}",
                            jo[(t, k)]
                        );
                    }
                }
                if !compresses {
                    assert_eq!(a.compression, 0.0);
                } else {
                    assert!(a.modeled.iter().all(|&l| l <= 0.0) && a.modeled.contains(&0.0));
                }
            }
        }
    }
}

#[test]
fn leverage_is_a_triangular_solve() {
    let m = random_model(
        Basis::Monomials(MonomialBasis::total_degree(2).unwrap()),
        Warp::Identity,
        3,
    );
    let p = m.terms();
    // A = L L^T by hand, then f^T A^-1 f by solving A x = f with Gaussian elimination
    let mut a = [[0.0f64; 10]; 10];
    for i in 0..p {
        for j in 0..p {
            for k in 0..=i.min(j) {
                a[i][j] += m.precision_factor[packed_index(i, k)] * m.precision_factor[packed_index(j, k)];
            }
        }
    }
    let counts = [12.0, 33.0, 70.0];
    let (z, _) = m.input.map(counts);
    let mut f = [0.0; MAX_TERMS];
    m.basis.features(z, &mut f);
    let mut aug = [[0.0f64; 11]; 10];
    for i in 0..p {
        aug[i][..p].copy_from_slice(&a[i][..p]);
        aug[i][p] = f[i];
    }
    for c in 0..p {
        let piv = aug[c][c];
        for r in 0..p {
            if r != c {
                let fac = aug[r][c] / piv;
                for k in c..=p {
                    aug[r][k] -= fac * aug[c][k];
                }
            }
        }
    }
    let q: f64 = (0..p).map(|i| f[i] * aug[i][p] / aug[i][i]).sum();
    let pr = m.predict(counts);
    assert!((pr.leverage - q).abs() < 1e-10 * q, "{} {q}", pr.leverage);
    assert_eq!(pr.status, UncertaintyStatus::Bounded);
    for i in 0..3 {
        for j in 0..3 {
            assert!((pr.covariance[i][j] - (1.0 + q) * m.noise[i][j]).abs() < 1e-18);
            assert!((pr.mean_covariance[i][j] - q * m.noise[i][j]).abs() < 1e-18);
        }
    }
}

#[test]
fn undetermined_directions_are_unbounded() {
    let mut m = random_model(Basis::Monomials(MonomialBasis::tensor27()), Warp::Identity, 9);
    // like the thesis' middle section: every monomial with s1 s2 s3 undetermined
    for k in 0..27 {
        let e = MonomialBasis::tensor27().exponents[k];
        if e.iter().all(|&p| p >= 1) {
            m.undetermined |= 1 << k;
            m.weights[k] = [0.0; OUTPUTS];
            for j in 0..27 {
                let (a, b) = (k.max(j), k.min(j));
                m.precision_factor[packed_index(a, b)] = if j == k { 1.0 } else { 0.0 };
            }
        }
    }
    assert_eq!(m.undetermined.count_ones(), 8);
    m.validate().unwrap();
    let p = m.predict([10.0, 20.0, 0.0]);
    assert_eq!(p.status, UncertaintyStatus::Bounded);
    assert!(p.leverage.is_finite());
    let p = m.predict([10.0, 20.0, 5.0]);
    assert_eq!(p.status, UncertaintyStatus::Unbounded);
    assert!(p.covariance[0][0].is_infinite());
    let a = m.assess([10.0, 20.0, 5.0]);
    assert!(!a.bounded && a.extrapolates());
    let sec = root::Section::thesis_middle();
    let t = section_tip_prediction(&sec, &m, [10.0, 20.0, 5.0]).unwrap();
    assert_eq!(t.status, UncertaintyStatus::Unbounded);
    assert!(t.covariance[(1, 1)].is_infinite());
    assert!(t.tip.iter().all(|v| v.is_finite()));
}

#[test]
fn assessment_flags() {
    let mut m = random_model(Basis::Kernel(kernel_basis(4, 10)), Warp::Identity, 2);
    m.max_training_leverage = 1e9;
    let inside = m.assess([30.0, 40.0, 45.0]);
    assert_eq!(inside.coverage, Coverage::UnseenPattern); // patterns exclude all-three
    let mut m2 = m;
    m2.domain.patterns = 0xff;
    if let Basis::Kernel(k) = &mut m2.basis {
        k.max_training_distance = 1e9;
    }
    assert!(!m2.assess([30.0, 40.0, 45.0]).extrapolates());
    assert!(matches!(
        m2.assess([61.0, 0.0, 0.0]).coverage,
        Coverage::OutsideRange { channel: 0 }
    ));
    if let Basis::Kernel(k) = &mut m2.basis {
        k.max_training_distance = 1e-6;
    }
    assert!(m2.assess([30.0, 40.0, 45.0]).extrapolates());
}

#[test]
fn validation_rejects_bad_models() {
    let good = random_model(Basis::Kernel(kernel_basis(4, 10)), Warp::Sqrt, 2);
    good.validate().unwrap();
    let mut m = good;
    m.weights[3][1] = f64::NAN;
    assert_eq!(m.validate(), Err(ModelError::NonFiniteWeight));
    let mut m = good;
    m.precision_factor[packed_index(5, 5)] = 0.0;
    assert_eq!(m.validate(), Err(ModelError::InvalidPrecision));
    let mut m = good;
    m.noise[0][1] = 2.0;
    assert_eq!(m.validate(), Err(ModelError::InvalidNoise));
    let mut m = good;
    m.noise[0][1] = 4e-6;
    m.noise[1][0] = 4e-6; // |correlation| > 1
    assert_eq!(m.validate(), Err(ModelError::InvalidNoise));
    let mut m = good;
    m.noise[3][3] = 1e-6; // a slot the observed output does not use
    assert_eq!(m.validate(), Err(ModelError::InvalidNoise));
    let mut m = good;
    m.noise[0][0] = -1e-6;
    assert_eq!(m.validate(), Err(ModelError::InvalidNoise));
    let mut m = good;
    m.input.scale[2] = 0.0;
    assert_eq!(m.validate(), Err(ModelError::InvalidBasis));
    let mut m = good;
    if let Basis::Kernel(k) = &mut m.basis {
        k.length_scales[0] = -1.0;
    }
    assert_eq!(m.validate(), Err(ModelError::InvalidBasis));
    let mut m = good;
    if let Basis::Kernel(k) = &mut m.basis {
        k.len = MAX_CENTRES + 1;
    }
    assert_eq!(m.validate(), Err(ModelError::TermCount));
    let mut m = good;
    m.domain.range[1] = [5.0, 1.0];
    assert_eq!(m.validate(), Err(ModelError::InvalidDomain));
}

fn arc_ok_model(seed: u64) -> BasisModel<f64> {
    // a physically sensible model: observed l_i = -2e-4 sigma_i - 1e-4 (sum) + small kernel terms
    let mut m = random_model(Basis::Kernel(kernel_basis(seed, 12)), Warp::Identity, seed);
    for k in 0..m.terms() {
        m.weights[k] = m.weights[k].map(|w| w * 0.1);
    }
    m.weights[0] = [0.0; OUTPUTS];
    for i in 0..3 {
        for j in 0..3 {
            m.weights[1 + i][j] = m.input.scale[i] * (if i == j { -2e-4 } else { 0.0 } - 1e-4);
        }
    }
    m
}

#[test]
fn chain_covariance_is_the_linearised_propagation() {
    let secs = [root::Section::thesis_middle(), root::Section::thesis_distal()];
    let models = [arc_ok_model(21), arc_ok_model(22)];
    let counts = [[20.0, 5.0, 0.0], [3.0, 30.0, 12.0]];
    let preds: [SectionPrediction<f64>; 2] =
        core::array::from_fn(|j| SectionPrediction::new(&secs[j], &models[j], counts[j]));
    let offset = root::THESIS_SECTION_OFFSET_RAD;
    let tip_of = |obs: [[f64; 3]; 2]| {
        let arcs: [root::Arc<f64>; 2] = core::array::from_fn(|j| secs[j].arc_from_observed(obs[j]).unwrap());
        root::chain_tip(&arcs, offset)
    };
    let obs0 = [preds[0].observed, preds[1].observed];
    // small covariances: the unscented propagation is the linear one
    let mut small = preds;
    for p in small.iter_mut() {
        p.covariance = p.covariance.map(|r| r.map(|v| v * 1e-8));
    }
    let t = chain_tip_prediction(&small, offset).unwrap();
    assert!((t.tip - tip_of(obs0)).norm() < 1e-14);
    // Jacobians against finite differences
    let mut want = Matrix3::zeros();
    for j in 0..2 {
        let jac = chain_observed_jacobian(&preds, offset, j).unwrap();
        for k in 0..3 {
            let h = 1e-7;
            let mut p = obs0;
            let mut m = obs0;
            p[j][k] += h;
            m[j][k] -= h;
            let fd: Vector3<f64> = (tip_of(p) - tip_of(m)) / (2.0 * h);
            for r in 0..3 {
                assert!(
                    (fd[r] - jac[(r, k)]).abs() < 1e-6 * (1.0 + jac[(r, k)].abs()),
                    "{j} {k} {r}"
                );
            }
        }
        let c = Matrix3::from_fn(|a, b| small[j].covariance[a][b]);
        want += jac * c * jac.transpose();
    }
    assert!(
        (t.covariance - want).norm() < 1e-4 * want.norm(),
        "{} {}",
        t.covariance,
        want
    );
    assert_eq!(t.status, UncertaintyStatus::Bounded);
    let t = chain_tip_prediction(&preds, offset).unwrap();
    // positive definite, and the mean covariance is smaller
    assert!(t.covariance.cholesky().is_some());
    assert!(t.mean_covariance.trace() < t.covariance.trace());
    let e = Vector3::new(1e-3, -2e-3, 5e-4);
    let m2 = t.mahalanobis_squared(&e).unwrap();
    let direct = (e.transpose() * t.covariance.try_inverse().unwrap() * e)[(0, 0)];
    assert!((m2 - direct).abs() < 1e-9 * direct);
    // a section without uncertainty makes the chain's unavailable
    let mut p2 = preds;
    p2[1] = SectionPrediction::without_uncertainty(&secs[1], preds[1].observed);
    let u = chain_tip_prediction(&p2, offset).unwrap();
    assert_eq!(u.status, UncertaintyStatus::Unavailable);
    assert!(u.covariance[(0, 0)].is_nan());
    assert!(u.mahalanobis_squared(&e).is_none());
    assert_eq!(chain_tip_prediction::<f64>(&[], 0.0), Err(Error::SectionCount));
}

#[test]
fn straight_section_has_finite_covariance() {
    let sec = root::Section::thesis_distal();
    let mut m = arc_ok_model(3);
    for w in m.weights.iter_mut() {
        *w = [0.0; OUTPUTS];
    }
    m.weights[0] = [-0.01, -0.01, -0.01, 0.0]; // equal shortening: straight, s = L0 - 0.01
    let t = section_tip_prediction(&sec, &m, [1.0, 1.0, 1.0]).unwrap();
    assert!((t.tip - Vector3::new(0.0, 0.0, 0.33)).norm() < 1e-15);
    assert!(t.covariance.iter().all(|v| v.is_finite()));
    assert!(t.covariance.cholesky().is_some());
}

#[test]
fn f32_evaluation_matches_f64() {
    let m64 = arc_ok_model(8);
    let conv = |x: f64| x as f32;
    let basis32 = match m64.basis {
        Basis::Kernel(k) => Basis::Kernel(KernelBasis {
            centres: k.centres.map(|c| c.map(conv)),
            len: k.len,
            length_scales: k.length_scales.map(conv),
            signal_variance: conv(k.signal_variance),
            max_training_distance: conv(k.max_training_distance),
        }),
        Basis::Monomials(b) => Basis::Monomials(b),
    };
    let m32 = BasisModel::<f32> {
        input: InputMap {
            warp: m64.input.warp,
            scale: m64.input.scale.map(conv),
        },
        basis: basis32,
        output: Output::Observed,
        weights: m64.weights.map(|w| w.map(conv)),
        precision_factor: m64.precision_factor.map(conv),
        noise: m64.noise.map(|r| r.map(conv)),
        undetermined: 0,
        compresses: true,
        domain: CountDomain {
            range: m64.domain.range.map(|r| r.map(conv)),
            patterns: m64.domain.patterns,
        },
        max_training_leverage: 0.5,
        clamp: false,
    };
    m32.validate().unwrap();
    let s64 = root::Section::<f64>::thesis_distal();
    let s32 = root::Section::<f32>::thesis_distal();
    for counts in [[0.0, 0.0, 0.0], [10.0, 50.0, 3.0], [57.0, 0.0, 80.0]] {
        let t64 = section_tip_prediction(&s64, &m64, counts).unwrap();
        let t32 = section_tip_prediction(&s32, &m32, counts.map(conv)).unwrap();
        for r in 0..3 {
            assert!((t64.tip[r] - t32.tip[r] as f64).abs() < 2e-6, "{counts:?}");
            for c in 0..3 {
                let v = t64.covariance[(r, c)];
                assert!((v - t32.covariance[(r, c)] as f64).abs() < 1e-4 * t64.covariance.norm() + 1e-12);
            }
        }
    }
}

#[test]
fn model_size_is_bounded() {
    let b = core::mem::size_of::<BasisModel<f64>>();
    assert!(b < 14_500, "{b}");
    assert!(core::mem::size_of::<BasisModel<f32>>() < 7_500);
}

/// A polar-output model on `section`: outputs (s - L0, phi, sqrt(phi) cos, sqrt(phi) sin).
fn polar_model(section: &root::Section<f64>) -> BasisModel<f64> {
    let mut m = random_model(
        Basis::Monomials(MonomialBasis::total_degree(2).unwrap()),
        Warp::Identity,
        17,
    );
    m.output = Output::Polar {
        layout: Output::layout_of(section),
    };
    // e = -0.004 (z1 + z2 + z3), phi = 0.3 (z1 + z2 + z3) + 0.05, direction from z
    for w in m.weights.iter_mut() {
        *w = [0.0; OUTPUTS];
    }
    m.weights[0] = [0.0, 0.05, 0.1, 0.0];
    for i in 0..3 {
        let b = root::DEFAULT_TENDON_ANGLES_RAD[i];
        m.weights[1 + i] = [-0.004, 0.3, 0.5 * b.cos(), 0.5 * b.sin()];
    }
    m.weights[4] = [0.0, -0.05, 0.02, -0.03];
    m.noise = [
        [1e-8, 0.0, 0.0, 0.0],
        [0.0, 1e-3, 1e-4, 0.0],
        [0.0, 1e-4, 2e-3, 0.0],
        [0.0, 0.0, 0.0, 2e-3],
    ];
    m.validate().unwrap();
    m
}

#[test]
fn polar_output_maps_to_the_shape() {
    let sec = root::Section::<f64>::thesis_distal();
    let m = polar_model(&sec);
    for counts in [[10.0, 20.0, 30.0], [0.0, 45.0, 3.0], [55.0, 0.0, 0.0]] {
        let y = m.outputs(counts);
        let obs = m.observed(counts);
        // the shape of the observed changes is (phi cos theta, phi sin theta, s)
        let [ux, uy, s] = sec.bending_parameters(obs);
        let th = y[3].atan2(y[2]);
        assert!((s - sec.length() - y[0]).abs() < 1e-12);
        assert!((ux - y[1] * th.cos()).abs() < 1e-12 && (uy - y[1] * th.sin()).abs() < 1e-12);
        // derivatives against finite differences
        let (_, j) = m.evaluate_with_jacobian(counts);
        let jo = j.observed();
        for k in 0..3 {
            let h = 1e-6;
            let (mut cp, mut cm) = (counts, counts);
            cp[k] += h;
            cm[k] -= h;
            let (op, om) = (m.observed(cp), m.observed(cm));
            for t in 0..3 {
                let fd = (op[t] - om[t]) / (2.0 * h);
                assert!(
                    (fd - jo[(t, k)]).abs() < 1e-5 * (1e-6 + jo[(t, k)].abs()),
                    "{counts:?} {t} {k}"
                );
            }
        }
        // the covariance is the output covariance carried by d(observed)/dy
        let p = m.predict(counts);
        let (_, jy) = m.output.apply(&y);
        for a in 0..3 {
            for b in 0..3 {
                let mut want = 0.0;
                for r in 0..OUTPUTS {
                    for c in 0..OUTPUTS {
                        want += jy[a][r] * m.noise[r][c] * jy[b][c];
                    }
                }
                want *= 1.0 + p.leverage;
                assert!((p.covariance[a][b] - want).abs() < 1e-12 * (1e-12 + want.abs()) + 1e-20);
            }
        }
        // and d(observed)/dy matches finite differences of the map
        for c in 0..OUTPUTS {
            let h = 1e-7;
            let (mut yp, mut ym) = (y, y);
            yp[c] += h;
            ym[c] -= h;
            let (a, _) = m.output.apply(&yp);
            let (b, _) = m.output.apply(&ym);
            for r in 0..3 {
                assert!(((a[r] - b[r]) / (2.0 * h) - jy[r][c]).abs() < 1e-6 * (1e-6 + jy[r][c].abs()));
            }
        }
    }
}
