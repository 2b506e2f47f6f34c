//! The thesis' data and calibrations, embedded from the single copy in `data/` at build
//! time.

use cable_core::{
    CalibratedSection, CountDomain, CountModel, PlanarModel, Poly27, Section, POLY27_TERMS,
    THESIS_SECTION_OFFSET_RAD,
};

use crate::calibration::{CalibrationFile, SectionEntry, FORMAT, VERSION};
use crate::dataset::{PlanarData, SpatialData};
use crate::error::Result;
use crate::table::Table;

/// `data/calibration/thesis_robot.json`.
pub const THESIS_ROBOT_JSON: &str = include_str!("../../../data/calibration/thesis_robot.json");
/// `data/calibration/thesis_robot_selected.json`.
pub const THESIS_ROBOT_SELECTED_JSON: &str =
    include_str!("../../../data/calibration/thesis_robot_selected.json");
/// `data/calibration/three_section_synthetic_base.json`.
pub const THREE_SECTION_SYNTHETIC_BASE_JSON: &str =
    include_str!("../../../data/calibration/three_section_synthetic_base.json");

/// Appendix A as shipped (`data/appendix_a_distal.csv`).
pub const APPENDIX_A_CSV: &str = include_str!("../../../data/appendix_a_distal.csv");
/// Appendix B as shipped, phi and lambda columns un-swapped (`data/appendix_b_middle.csv`).
pub const APPENDIX_B_CSV: &str = include_str!("../../../data/appendix_b_middle.csv");
/// Appendix C, distal matrix (`data/appendix_c_distal.csv`).
pub const APPENDIX_C_DISTAL_CSV: &str = include_str!("../../../data/appendix_c_distal.csv");
/// Appendix C, middle matrix (`data/appendix_c_middle.csv`).
pub const APPENDIX_C_MIDDLE_CSV: &str = include_str!("../../../data/appendix_c_middle.csv");

/// The planar data sets: (name, listing, CSV text).
pub const PLANAR_SETS: [(&str, &str, &str); 4] = [
    (
        "distal_left",
        "D.1",
        include_str!("../../../data/planar_distal_left.csv"),
    ),
    (
        "distal_right",
        "D.2",
        include_str!("../../../data/planar_distal_right.csv"),
    ),
    (
        "middle_right",
        "D.3",
        include_str!("../../../data/planar_middle_right.csv"),
    ),
    (
        "middle_left",
        "D.3 (comments)",
        include_str!("../../../data/planar_middle_left.csv"),
    ),
];

/// The planar constants printed in the listings (m, n), per planar set.
pub const PRINTED_PLANAR: [(&str, f64, f64); 4] = [
    ("distal_left", -3.415e-05, -0.000443),
    ("distal_right", -3.881e-05, -0.000381),
    ("middle_right", -1.329e-05, -0.000236),
    ("middle_left", -1.351e-05, -0.000207),
];

/// Appendix A: 196 rows of 3D distal data.
pub fn appendix_a() -> SpatialData {
    SpatialData::parse(APPENDIX_A_CSV, "data/appendix_a_distal.csv")
        .unwrap_or_else(|e| panic!("shipped data: {e}"))
}

/// Appendix B: 126 rows of 3D middle data (`in_thesis_fit` marks the 124 the thesis fitted).
pub fn appendix_b() -> SpatialData {
    SpatialData::parse(APPENDIX_B_CSV, "data/appendix_b_middle.csv")
        .unwrap_or_else(|e| panic!("shipped data: {e}"))
}

/// A planar data set by name: `distal_left`, `distal_right`, `middle_right`, `middle_left`.
pub fn planar(name: &str) -> Option<PlanarData> {
    PLANAR_SETS
        .iter()
        .find(|(n, _, _)| *n == name)
        .map(|(n, _, text)| {
            PlanarData::parse(text, &format!("data/planar_{n}.csv"))
                .unwrap_or_else(|e| panic!("shipped data: {e}"))
        })
}

/// The section geometry of a planar set's name.
pub fn planar_section(name: &str) -> Section<f64> {
    if name.starts_with("distal") {
        Section::thesis_distal()
    } else {
        Section::thesis_middle()
    }
}

/// An Appendix C matrix as printed: `None` for illegible cells. `which` is `distal` or
/// `middle`.
pub fn appendix_c(which: &str) -> Option<[[Option<f64>; 4]; POLY27_TERMS]> {
    let (text, src) = match which {
        "distal" => (APPENDIX_C_DISTAL_CSV, "data/appendix_c_distal.csv"),
        "middle" => (APPENDIX_C_MIDDLE_CSV, "data/appendix_c_middle.csv"),
        _ => return None,
    };
    let t = Table::parse(text, src).unwrap_or_else(|e| panic!("shipped data: {e}"));
    let mut out = [[None; 4]; POLY27_TERMS];
    for (j, name) in ["c", "l1", "l2", "l3"].iter().enumerate() {
        let col = t
            .column(name)
            .unwrap_or_else(|| panic!("shipped data: {src} lacks {name}"));
        for (k, r) in t.records().iter().enumerate() {
            let f = r.fields[col].trim();
            if !f.is_empty() {
                out[k][j] = Some(
                    f.parse()
                        .unwrap_or_else(|_| panic!("shipped data: {src}:{}", r.line)),
                );
            }
        }
    }
    Some(out)
}

/// Slope of the synthetic base model (m per count).
pub const SYNTHETIC_BASE_SLOPE_M_PER_COUNT: f64 = -1.0e-5;
/// Count range of the synthetic base model, per channel.
pub const SYNTHETIC_BASE_MAX_COUNT: f64 = 150.0;

/// A synthetic base section (L0 = 0.60 m, no springs). The thesis has no calibration data
/// for its base, so this model is invented for three-section examples and benchmarks:
/// the base backbone does not compress or extend, so the modeled changes are
/// l_i = m (sigma_i - mean(sigma)) with m = -1e-5 m per count and c = 0, written as a
/// 27-term model (only the linear terms are non-zero).
pub fn synthetic_base_entry() -> SectionEntry {
    let m = SYNTHETIC_BASE_SLOPE_M_PER_COUNT;
    let mut coefficients = [[0.0; 4]; POLY27_TERMS];
    // linear terms: k = 9 (sigma1), 3 (sigma2), 1 (sigma3)
    for (ch, k) in [9usize, 3, 1].into_iter().enumerate() {
        for i in 0..3 {
            coefficients[k][1 + i] = if i == ch { m * 2.0 / 3.0 } else { -m / 3.0 };
        }
    }
    let cs = CalibratedSection {
        section: Section::thesis_base(),
        model: CountModel::Poly27(Poly27 {
            coefficients,
            domain: CountDomain {
                range: [[0.0, SYNTHETIC_BASE_MAX_COUNT]; 3],
                patterns: 0xff,
            },
        }),
    };
    SectionEntry::from_core("base (synthetic)", &cs, true, None)
}

/// A calibration file of the thesis prototype: its name, description and sections (base to
/// tip), with the prototype's section offset (eq. 5.46).
pub fn file(name: &str, description: &str, sections: Vec<SectionEntry>) -> CalibrationFile {
    CalibrationFile {
        format: FORMAT.into(),
        version: VERSION,
        name: Some(name.into()),
        description: Some(description.into()),
        section_offset_rad: Some(THESIS_SECTION_OFFSET_RAD),
        sections,
    }
}

/// `data/calibration/thesis_robot.json` as shipped: the two-section cable the thesis
/// measured (middle, distal), 27-term models fitted by least squares to Appendices B and A
/// (`cable_calib::thesis_fits::robot` computes it; a test of `cable-cli` keeps the two
/// equal). Its base section is absent: the thesis has no calibration data for it.
pub fn robot() -> Result<CalibrationFile> {
    CalibrationFile::parse(THESIS_ROBOT_JSON, "data/calibration/thesis_robot.json")
}

/// `data/calibration/thesis_robot_selected.json` as shipped: the two-section cable with,
/// per section, the family that model selection picks, each prediction with a covariance
/// (`cable_calib::thesis_fits::selected_robot` computes it).
pub fn selected_robot() -> Result<CalibrationFile> {
    CalibrationFile::parse(
        THESIS_ROBOT_SELECTED_JSON,
        "data/calibration/thesis_robot_selected.json",
    )
}

/// `data/calibration/three_section_synthetic_base.json` as shipped: the synthetic base,
/// then the thesis' middle and distal fits (`cable_calib::thesis_fits::three_section_robot`
/// computes it). For examples and benchmarks only.
pub fn three_section_robot() -> Result<CalibrationFile> {
    CalibrationFile::parse(
        THREE_SECTION_SYNTHETIC_BASE_JSON,
        "data/calibration/three_section_synthetic_base.json",
    )
}

/// The planar robot with the thesis' printed constants: middle (m2, n2) then distal
/// (m3, n3) (Section 5.1.1, listing D.5).
pub fn planar_robot() -> CalibrationFile {
    let entry = |name: &str, section: Section<f64>, m: PlanarModel<f64>| {
        SectionEntry::from_core(
            name,
            &CalibratedSection {
                section,
                model: CountModel::Planar(m),
            },
            false,
            None,
        )
    };
    let mut f = file(
        "thesis-planar",
        "Planar linear models with the constants printed in the thesis: middle m2 = -1.329e-5 m, \
         n2 = -2.36e-4 m; distal m3 = -3.648e-5 m, n3 = -4.12e-4 m (per count).",
        vec![
            entry("middle", Section::thesis_middle(), PlanarModel::thesis_middle()),
            entry("distal", Section::thesis_distal(), PlanarModel::thesis_distal()),
        ],
    );
    // The planar chain of eq. 5.19 has no inter-section rotation.
    f.section_offset_rad = Some(0.0);
    f
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_data_sizes() {
        assert_eq!(appendix_a().len(), 196);
        let b = appendix_b();
        assert_eq!(b.len(), 126);
        assert_eq!(b.thesis_fit_rows().len(), 124);
        for (n, _, _) in PLANAR_SETS {
            assert!(planar(n).unwrap().len() >= 4);
        }
        assert!(planar("nope").is_none());
    }

    #[test]
    fn synthetic_base_is_inextensible() {
        let e = synthetic_base_entry();
        let cs = e.to_core("x").unwrap();
        for counts in [[10.0, 0.0, 0.0], [30.0, 70.0, 5.0], [0.0, 0.0, 150.0]] {
            let arc = cs.arc(counts).unwrap();
            assert!((arc.arc_length() - 0.60).abs() < 1e-15);
        }
    }
}
