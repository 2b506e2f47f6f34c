//! The thesis calibrations shipped in `data/calibration/` (and embedded by
//! [`cable_io::thesis`]), recomputed from the thesis data: what `cable-cli calibrations`
//! writes, so the shipped copies can be checked against the code.

use cable_core::Section;
use cable_io::calibration::{CalibrationFile, ModelEntry, SectionEntry};
use cable_io::dataset::SpatialData;
use cable_io::thesis::{appendix_a, appendix_b, file, synthetic_base_entry};

use crate::calibrate::{fit_poly27, poly27_entry};
use crate::selection::{select_section, SelectionOptions};
use crate::Result;

/// The distal section fitted by least squares to all 196 rows of Appendix A.
pub fn distal_entry() -> Result<SectionEntry> {
    let sec = Section::thesis_distal();
    let data = appendix_a();
    let (fit, report) = fit_poly27(&sec, &data)?;
    Ok(poly27_entry(
        "distal",
        &sec,
        &fit,
        &report,
        "data/appendix_a_distal.csv (all 196 rows)",
        &data.sigma,
    ))
}

/// The middle section fitted to the 124 Appendix B rows the thesis used.
pub fn middle_entry() -> Result<SectionEntry> {
    let sec = Section::thesis_middle();
    let data = appendix_b().thesis_fit_rows();
    let (fit, report) = fit_poly27(&sec, &data)?;
    Ok(poly27_entry(
        "middle",
        &sec,
        &fit,
        &report,
        "data/appendix_b_middle.csv (124 rows with in_thesis_fit = true)",
        &data.sigma,
    ))
}

/// The two-section cable the thesis measured (middle, distal), with our least-squares
/// fits of Appendices B and A. Its base section is absent: the thesis has no
/// calibration data for it.
pub fn robot() -> Result<CalibrationFile> {
    Ok(file(
        "thesis-two-section",
        "Middle and distal sections of the thesis prototype, 27-term models fitted by least squares \
         to Appendix B (124 rows, as the thesis) and Appendix A (196 rows). Sections base to tip.",
        vec![middle_entry()?, distal_entry()?],
    ))
}

/// The two-section cable with, per section, the family that model selection picks
/// ([`crate::selection::select_section`] with its default candidates, repeated 5-fold
/// cross-validation over 5 seeds; leave-one-out skipped to keep generation quick): the
/// models with the smallest held-out tip error, each prediction with a covariance.
pub fn selected_robot() -> Result<CalibrationFile> {
    let options = SelectionOptions {
        loo: false,
        ..SelectionOptions::default()
    };
    let entry = |name: &str, section: Section<f64>, data: &SpatialData, note: &str| -> Result<SectionEntry> {
        let sel = select_section(&section, data, note, &options)?;
        Ok(sel.section_entry(name, note))
    };
    let middle = entry(
        "middle",
        Section::thesis_middle(),
        &appendix_b().thesis_fit_rows(),
        "data/appendix_b_middle.csv (124 rows with in_thesis_fit = true)",
    )?;
    let distal = entry(
        "distal",
        Section::thesis_distal(),
        &appendix_a(),
        "data/appendix_a_distal.csv (all 196 rows)",
    )?;
    let family = |e: &SectionEntry| match &e.model {
        ModelEntry::Polynomial(p) => p.name.clone(),
        ModelEntry::Kernel(k) => k.name.clone(),
        _ => unreachable!("selection writes polynomial or kernel entries"),
    };
    Ok(file(
        "thesis-two-section-selected",
        &format!(
            "Middle and distal sections of the thesis prototype, each with the model family chosen by \
             cross-validated tip error (cable-calib selection, repeated 5-fold over 5 seeds): middle {}, \
             distal {}; fitted to Appendix B (124 rows, as the thesis) and Appendix A (196 rows). \
             Every prediction carries a covariance. Sections base to tip.",
            family(&middle),
            family(&distal)
        ),
        vec![middle, distal],
    ))
}

/// A three-section cable: the synthetic base, then the thesis' middle and distal fits.
pub fn three_section_robot() -> Result<CalibrationFile> {
    Ok(file(
        "thesis-three-section-synthetic-base",
        "SYNTHETIC base (no thesis data exists for it) followed by the thesis middle and distal \
         fits. For examples and benchmarks only.",
        vec![synthetic_base_entry(), middle_entry()?, distal_entry()?],
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped 27-term calibrations are what the fits compute, coefficients to a
    /// relative 1e-9 (the last bits depend on the floating-point backend a build links).
    #[test]
    fn shipped_27_term_robots_are_the_fits() {
        for (fitted, shipped) in [
            (robot().unwrap(), cable_io::thesis::robot().unwrap()),
            (
                three_section_robot().unwrap(),
                cable_io::thesis::three_section_robot().unwrap(),
            ),
        ] {
            assert_eq!(fitted.name, shipped.name);
            assert_eq!(fitted.description, shipped.description);
            assert_eq!(fitted.sections.len(), shipped.sections.len());
            for (f, s) in fitted.sections.iter().zip(&shipped.sections) {
                assert_eq!(f.name, s.name);
                let (
                    ModelEntry::Poly27 {
                        coefficients_m: a,
                        training_counts: ta,
                        ..
                    },
                    ModelEntry::Poly27 {
                        coefficients_m: b,
                        training_counts: tb,
                        ..
                    },
                ) = (&f.model, &s.model)
                else {
                    panic!("section `{}` is not a 27-term model", f.name);
                };
                assert_eq!(ta, tb, "section `{}`", f.name);
                for (ra, rb) in a.iter().zip(b) {
                    for (x, y) in ra.iter().zip(rb) {
                        assert!(
                            (x - y).abs() <= 1e-9 * x.abs().max(y.abs()),
                            "section `{}`",
                            f.name
                        );
                    }
                }
            }
        }
    }
}
