//! Property tests of the kinematic model: round trips, continuity through the straight
//! pose, orthonormality, the closed form of eq. 5.45 against its five factors, and the
//! planar model as the theta = 0 slice of the spatial one.

use cable_core::nalgebra::{Matrix3, Vector3};
use cable_core::{chain_pose, Arc, PlanarArc, Pose, Section, THESIS_SECTION_OFFSET_RAD};
use cable_workspace::{arc, length_change_range, thesis_section};
use proptest::prelude::*;

fn section_index() -> impl Strategy<Value = usize> {
    0usize..3
}

fn lengths() -> impl Strategy<Value = [f64; 3]> {
    [
        length_change_range(),
        length_change_range(),
        length_change_range(),
    ]
}

/// Bending vectors from exactly straight through tiny to large bends.
fn bending_component() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), -1e-9..1e-9, -1e-3..1e-3, -2.5..2.5]
}

fn arcs() -> impl Strategy<Value = Arc<f64>> {
    (bending_component(), bending_component(), 0.05..1.0).prop_map(|(ux, uy, s)| arc(ux, uy, s))
}

/// Eq. 5.44 as five explicit factors, from (lambda, phi, theta); only for phi > 0.
fn five_factor(lambda: f64, phi: f64, theta: f64) -> Pose<f64> {
    let px = |d: f64| Pose {
        rotation: Matrix3::identity(),
        translation: Vector3::new(d, 0.0, 0.0),
    };
    let (s, c) = phi.sin_cos();
    let ry = Pose {
        rotation: Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c),
        translation: Vector3::zeros(),
    };
    Pose::rotation_z(theta)
        .compose(&px(lambda))
        .compose(&ry)
        .compose(&px(-lambda))
        .compose(&Pose::rotation_z(-theta))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// shape -> observed lengths -> shape is exact to rounding.
    #[test]
    fn shape_lengths_shape(i in section_index(), a in arcs()) {
        let sec = thesis_section(i);
        let back = sec.arc_from_observed(sec.observed_lengths(&a)).unwrap();
        prop_assert!((back.arc_length() - a.arc_length()).abs() < 1e-15);
        let (u0, u1) = (a.bending_vector(), back.bending_vector());
        prop_assert!((u0[0] - u1[0]).abs() < 1e-12 && (u0[1] - u1[1]).abs() < 1e-12, "{:?} {:?}", u0, u1);
        // u is recovered from differences of lengths near s - L0: the error is eps (s - L0) / r
        prop_assert!((back.tip() - a.tip()).norm() < 1e-13);
    }

    /// lengths -> shape -> lengths, and the compression split leaves the shape unchanged.
    #[test]
    fn lengths_shape_lengths(i in section_index(), l in lengths()) {
        let sec = thesis_section(i);
        let a = sec.arc_from_observed(l).unwrap();
        let back = sec.observed_lengths(&a);
        for k in 0..3 {
            prop_assert!((back[k] - l[k]).abs() < 1e-16, "{:?} {:?}", l, back);
        }
        let split = sec.split_compression(l).unwrap();
        let b = sec.arc_from_modeled(split.modeled, split.compression).unwrap();
        prop_assert!((b.tip() - a.tip()).norm() < 1e-15);
        if sec.has_springs() {
            prop_assert!(split.modeled.iter().all(|&m| m <= 0.0));
            prop_assert!(split.modeled.contains(&0.0));
        }
        prop_assert!(a.plane_angle() > -core::f64::consts::PI && a.plane_angle() <= core::f64::consts::PI);
    }

    /// Rotations stay orthonormal to 1e-12 with det +1, and the tip equals the pose's translation.
    #[test]
    fn orthonormal(a in arcs()) {
        let p = a.transform();
        prop_assert!(p.orthonormality_error() < 1e-12);
        prop_assert!((p.rotation.determinant() - 1.0).abs() < 1e-12);
        prop_assert_eq!(a.tip(), p.translation);
        let id = p.compose(&p.inverse());
        prop_assert!((id.rotation - Matrix3::identity()).abs().max() < 1e-12);
        prop_assert!(id.translation.norm() < 1e-15);
    }

    /// The closed form equals the product of five transforms wherever lambda is finite.
    #[test]
    fn closed_form_is_five_factor_product(phi in 1e-3..3.0, theta in -3.1..3.1, s in 0.05..1.0) {
        let a = Arc::new(phi / s, theta, s).unwrap();
        let b = five_factor(s / phi, phi, theta);
        let p = a.transform();
        prop_assert!((p.rotation - b.rotation).abs().max() < 1e-12);
        // the five-factor product loses digits to lambda (1 - cos phi) cancellation
        prop_assert!((p.translation - b.translation).norm() < 1e-15 * (s / phi) / 1e-3 + 1e-13);
    }

    /// Continuity through straight: the tip moves by no more than |du| s, whatever theta.
    #[test]
    fn continuous_through_straight(theta in -3.1..3.1, eps in 1e-12..1e-4, s in 0.05..1.0) {
        let straight = Arc::straight(s).unwrap();
        let bent = Arc::new(eps / s, theta, s).unwrap();
        let d = (bent.tip() - straight.tip()).norm();
        prop_assert!(d <= eps * s * 0.5000001 + 1e-16, "{d}");
        let dr = (bent.transform().rotation - straight.transform().rotation).abs().max();
        prop_assert!(dr <= eps * 1.0000001);
    }

    /// The planar model's (x, y) equals the spatial model's (x, z) at theta = 0.
    #[test]
    fn planar_is_spatial_at_theta_zero(phi in 0.0f64..3.0, s in 0.05f64..1.0) {
        let p = PlanarArc::new(phi / s, s).unwrap().transform().translation;
        let q = Arc::new(phi / s, 0.0, s).unwrap().tip();
        prop_assert!((p.x - q.x).abs() < 1e-16 && (p.y - q.z).abs() < 1e-16 && q.y == 0.0);
    }

    /// f32 agrees with f64 to the precision of f32.
    #[test]
    fn f32_matches_f64(i in section_index(), l in lengths()) {
        let s64 = thesis_section(i);
        let s32 = match i {
            0 => Section::<f32>::thesis_base(),
            1 => Section::<f32>::thesis_middle(),
            _ => Section::<f32>::thesis_distal(),
        };
        let a64 = s64.arc_from_observed(l).unwrap();
        let a32 = s32.arc_from_observed(l.map(|x| x as f32)).unwrap();
        let t64 = a64.tip();
        let t32 = a32.tip();
        // length changes are rounded to f32 on input: tip error ~ s * phi-error
        let tol = 2e-6 * (1.0 + a64.bending_angle());
        for k in 0..3 {
            prop_assert!((t32[k] as f64 - t64[k]).abs() < tol, "{} {} {}", k, t32[k], t64[k]);
        }
        prop_assert!((a32.transform().orthonormality_error() as f64) < 1e-6);
    }

    /// Chaining is associative: (T1 Rz T2) Rz T3 = T1 Rz (T2 Rz T3).
    #[test]
    fn chain_associative(a in arcs(), b in arcs(), c in arcs()) {
        let rz = Pose::rotation_z(THESIS_SECTION_OFFSET_RAD);
        let whole = chain_pose(&[a, b, c], THESIS_SECTION_OFFSET_RAD);
        let left = chain_pose(&[a, b], THESIS_SECTION_OFFSET_RAD).compose(&rz).compose(&c.transform());
        let right = a.transform().compose(&rz).compose(&chain_pose(&[b, c], THESIS_SECTION_OFFSET_RAD));
        prop_assert!((whole.translation - left.translation).norm() < 1e-14);
        prop_assert!((whole.translation - right.translation).norm() < 1e-14);
        prop_assert!(whole.orthonormality_error() < 1e-12);
    }
}

/// No panic and no NaN over the calibrated count box of the thesis robot: every
/// configuration gives a finite pose or a typed error.
#[test]
fn no_nan_over_the_calibrated_range() {
    let robot = cable_io::thesis::three_section_robot()
        .unwrap()
        .to_robot("three")
        .unwrap();
    let mut state = 0x9e37_79b9_7f4a_7c15u64;
    let mut uniform = |lo: f64, hi: f64| {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        lo + (hi - lo) * ((state >> 11) as f64 / (1u64 << 53) as f64)
    };
    let mut errors = 0;
    for _ in 0..20_000 {
        let mut counts = [0.0; 9];
        for (j, sec) in robot.sections().enumerate() {
            let cable_core::CountModel::Poly27(p) = sec.model else {
                unreachable!()
            };
            for ch in 0..3 {
                let [lo, hi] = p.domain.range[ch];
                counts[3 * j + ch] = uniform(lo, hi).round();
            }
        }
        match robot.pose(&counts) {
            Ok(p) => {
                assert!(p.translation.iter().all(|v| v.is_finite()), "{counts:?}");
                assert!(p.orthonormality_error() < 1e-12);
                // the tip-only path (offset folded into plane angles) equals the full chain
                let tip = robot.tip(&counts).unwrap();
                assert!((tip - p.translation).norm() < 1e-13, "{counts:?}");
            }
            Err(cable_core::Error::NonPositiveArcLength) => {
                assert_eq!(robot.tip(&counts), Err(cable_core::Error::NonPositiveArcLength));
                errors += 1
            }
            Err(e) => panic!("unexpected error {e} at {counts:?}"),
        }
    }
    // Uniform samples of the count box include activity patterns the data never covered,
    // where the 27-term models extrapolate into non-physical shapes: a typed error.
    assert!(errors < 20_000, "{errors}");
    // Every measured configuration gives a physical shape.
    for (j, data) in [
        (1, cable_io::thesis::appendix_b()),
        (2, cable_io::thesis::appendix_a()),
    ] {
        let sec = robot.section(j).unwrap();
        for c in &data.sigma {
            let arc = sec.arc(*c).unwrap();
            assert!(arc.tip().iter().all(|v| v.is_finite()));
        }
    }
}

#[test]
fn non_finite_input_is_an_error_not_nan() {
    let robot = cable_io::thesis::robot().unwrap().to_robot("two").unwrap();
    let mut counts = [1.0; 6];
    counts[4] = f64::NAN;
    let count_error = Err(cable_core::Error::NonFinite(cable_core::Quantity::Count));
    assert_eq!(robot.tip(&counts), count_error);
    counts[4] = f64::INFINITY;
    assert_eq!(robot.tip(&counts), count_error);
    assert!(robot.tip(&[1.0; 5]).is_err());
    let sec = Section::<f64>::thesis_distal();
    assert!(sec.arc_from_observed([0.0, f64::NAN, 0.0]).is_err());
    assert!(sec.arc_from_modeled([0.0, 0.0, 0.0], f64::NEG_INFINITY).is_err());
    // a compression longer than the section is refused, not a negative arc
    assert_eq!(
        sec.arc_from_observed([-0.5, -0.5, -0.5]),
        Err(cable_core::Error::NonPositiveArcLength)
    );
}

/// `Robot::tip` on the basis-family models of the selected calibration (no folded form:
/// each such section goes through its arc) against the formulas as written, on every
/// training row of both sections (the other section straight, then at a training row
/// too), and the same error as `Robot::pose` for a non-finite count in either section.
#[test]
fn tip_of_basis_family_sections_equals_the_formulas_as_written() {
    let text = include_str!("../data/calibration/thesis_robot_selected.json");
    let file = cable_io::calibration::CalibrationFile::parse(text, "selected").unwrap();
    let robot = file.to_robot("selected").unwrap();
    assert!((0..robot.len()).all(|j| robot.folded_arc(j).is_none()));
    let rows: Vec<Vec<[f64; 3]>> = (0..robot.len())
        .map(|j| file.sections[j].training_counts().unwrap().to_vec())
        .collect();
    let (mut worst, mut checked) = (0.0f64, 0);
    for j in 0..2 {
        for (i, r) in rows[j].iter().enumerate() {
            let other = if i.is_multiple_of(2) {
                [0.0; 3]
            } else {
                rows[1 - j][i % rows[1 - j].len()]
            };
            let mut counts = [0.0; 6];
            counts[3 * j..3 * j + 3].copy_from_slice(r);
            counts[3 * (1 - j)..3 * (1 - j) + 3].copy_from_slice(&other);
            let pose = robot.pose(&counts).map(|p| p.translation);
            let tip = robot.tip(&counts);
            match (tip, pose) {
                (Ok(a), Ok(b)) => worst = worst.max((a - b).norm()),
                (a, b) => assert_eq!(a, b, "{counts:?}"),
            }
            checked += 1;
        }
    }
    assert_eq!(checked, rows[0].len() + rows[1].len());
    assert!(worst < 1e-13, "{worst}");
    for bad in [0, 5] {
        let mut counts = [10.0; 6];
        counts[bad] = f64::NAN;
        assert_eq!(
            robot.tip(&counts),
            Err(cable_core::Error::NonFinite(cable_core::Quantity::Count))
        );
        assert_eq!(robot.tip(&counts), robot.pose(&counts).map(|p| p.translation));
    }
}
