//! The thesis' numbers, recomputed from `data/`: planar constants (listings D.1-D.3),
//! Appendix C coefficients, undetermined middle monomials, and our tip errors.

use cable_calib::reproduce::reproduce;

/// Relative distance of `fit` from the printed value, in units of the printed value's
/// last digit for 4-significant-digit (m) and 3-significant-digit (n) constants.
fn rounds_to(fit: f64, printed: f64, significant: i32) -> bool {
    let ulp = 10f64.powi(printed.abs().log10().floor() as i32 - (significant - 1));
    (fit - printed).abs() <= 0.5 * ulp
}

#[test]
fn planar_constants_match_their_printed_rounding() {
    let r = reproduce().unwrap();
    for p in &r.planar {
        match p.set.as_str() {
            // D.1, D.2, D.3 left: to the printed rounding (m to 4, n to 3 significant digits)
            "distal_left" | "distal_right" | "middle_left" => {
                assert!(
                    rounds_to(p.m_fit, p.m_printed, 4),
                    "{}: m {} vs {}",
                    p.set,
                    p.m_fit,
                    p.m_printed
                );
                assert!(
                    rounds_to(p.n_fit, p.n_printed, 3),
                    "{}: n {} vs {}",
                    p.set,
                    p.n_fit,
                    p.n_printed
                );
            }
            // D.3 right: the printed constants do not quite reproduce (traps file): 1.5%
            "middle_right" => {
                assert!(p.m_rel_diff.abs() < 0.015, "{}", p.m_rel_diff);
                assert!(p.n_rel_diff.abs() < 0.015, "{}", p.n_rel_diff);
                // and it is genuinely off, not a rounding difference
                assert!(!rounds_to(p.n_fit, p.n_printed, 3));
            }
            other => panic!("unexpected set {other}"),
        }
    }
    // m3, n3 are the means of the distal left and right fits
    assert!(rounds_to(r.distal_mean.m_fit, -3.648e-5, 4));
    assert!(rounds_to(r.distal_mean.n_fit, -4.12e-4, 3));
}

#[test]
fn appendix_c_distal_reproduced_to_print_precision() {
    let r = reproduce().unwrap();
    let d = r.appendix_c.iter().find(|c| c.section == "distal").unwrap();
    assert_eq!(d.rows, 196);
    assert_eq!(d.rank, 27);
    assert!(d.undetermined.is_empty());
    // 108 cells, 5 illegible in the OCR
    assert_eq!(d.cells_illegible, 5);
    assert_eq!(d.cells_compared, 103);
    let bad: Vec<_> = d.cells.iter().filter(|c| c.matches == Some(false)).collect();
    assert!(bad.is_empty(), "cells off the printed digits: {bad:?}");
}

#[test]
fn appendix_c_middle_identifiable_coefficients_and_undetermined_monomials() {
    let r = reproduce().unwrap();
    let m = r.appendix_c.iter().find(|c| c.section == "middle").unwrap();
    assert_eq!(m.rows, 124);
    assert_eq!(m.rank, 19);
    // exactly the 8 monomials containing s1 s2 s3
    let mut und = m.undetermined.clone();
    und.sort();
    let mut want: Vec<[u8; 3]> = Vec::new();
    for p1 in 1..3u8 {
        for p2 in 1..3u8 {
            for p3 in 1..3u8 {
                want.push([p1, p2, p3]);
            }
        }
    }
    assert_eq!(und, want);
    assert_eq!(m.cells_compared, 76);
    let bad: Vec<_> = m.cells.iter().filter(|c| c.matches == Some(false)).collect();
    assert!(bad.is_empty(), "cells off the printed digits: {bad:?}");
    // undetermined coefficients are stored as 0, not the printed random start values
    assert!(m.cells.iter().filter(|c| c.undetermined).all(|c| c.fitted == 0.0));
}

/// The tip errors of the least-squares models against the measured shapes. The thesis
/// shows these only as figures; the values below are our reference figures, asserted
/// to +-0.5 mm so a regression in the model or data shows.
#[test]
fn tip_errors_of_the_fitted_models() {
    let r = reproduce().unwrap();
    let d = r.tip_errors.iter().find(|t| t.section == "distal").unwrap();
    let m = r.tip_errors.iter().find(|t| t.section == "middle").unwrap();
    let mm = |v: Option<f64>| v.unwrap() * 1e3;
    assert!((mm(d.train_rms_m) - 25.6).abs() < 0.5, "{}", mm(d.train_rms_m));
    assert!((mm(d.cv_rms_m) - 51.2).abs() < 0.5, "{}", mm(d.cv_rms_m));
    assert!((mm(m.train_rms_m) - 13.3).abs() < 0.5, "{}", mm(m.train_rms_m));
    assert!((mm(m.cv_rms_m) - 15.7).abs() < 0.5, "{}", mm(m.cv_rms_m));
    // leave-one-out is never better than training
    assert!(d.cv_rms_m > d.train_rms_m && m.cv_rms_m > m.train_rms_m);
    // the rows that dominate the distal figure have leverage near 1
    assert!(d.high_leverage_rows[0].1 > 0.99);
    assert!(r.two_section.synthetic);
}
