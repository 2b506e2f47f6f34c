//! The geometric parameters a real robot gets wrong (kinematic calibration): each
//! section's relaxed length, tendon radius, tendon-pattern rotation and encoder gain per
//! channel, and the inter-section offset, as corrections applied to a calibration file.
//!
//! A correction is applied by rewriting the file, so what the fit evaluates is exactly
//! what it writes, and the refined file works wherever a calibration does:
//!
//! * length: `length_m + dL` (the section's L0 in eqs. 5.1-5.6; a `polar` model's
//!   s = L0 + y1 moves with it);
//! * tendon radius: `tendon_radius_m * k` for models of tendon lengths (the bending
//!   phi = kappa s of eqs. 5.1-5.6 scales as 1/r); a `polar` model predicts phi itself,
//!   so its phi output is scaled by 1/k instead (and sqrt(phi) cos/sin theta by
//!   1/sqrt(k), the noise covariance with them);
//! * pattern rotation: `tendon_angles_rad + d` (eqs. 5.20-5.22; the bending plane theta
//!   turns by d); a `polar` model's (sqrt(phi) cos theta, sqrt(phi) sin theta) outputs are
//!   rotated by d instead;
//! * encoder gain g_i: the model then sees g_i sigma_i. Folded into the model where that
//!   is exact: `poly27` coefficients of sigma1^p1 sigma2^p2 sigma3^p3 (eq. 5.38) times
//!   g1^p1 g2^p2 g3^p3, a basis model's `input_scale` divided by g (identity warp only),
//!   `count_range` and `training_counts` divided by g. Models where it is not exact
//!   (`planar`, the `sqrt` warp) keep their gains at 1;
//! * offset: `section_offset_rad + d` (eq. 5.46).
//!
//! A basis model's weights posterior (`precision_factor`) is untouched by these maps: the
//! outputs are transformed, the features are not.

use cable_io::basis_entry::{OutputEntry, WarpEntry};
use cable_io::calibration::{ModelEntry, SectionEntry};
use cable_io::CalibrationFile;

/// Number of geometric corrections per section: length, radius, rotation, three gains.
pub const PER_SECTION: usize = 6;

/// Number of count-model corrections per section: the 27 x 4 coefficients of a `poly27`
/// model (eq. 5.38); zero and unused for the other families.
pub const MODEL_TERMS: usize = cable_core::POLY27_TERMS * 4;

/// What one correction is, for reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParameterKind {
    /// Change of the relaxed length (m).
    LengthM,
    /// Relative tendon radius r_new / r (1 = unchanged).
    RadiusScale,
    /// Rotation of the tendon pattern (rad).
    RotationRad,
    /// Encoder gain of a channel (1 = unchanged); the channel, 0-based.
    Gain(usize),
    /// Change of the inter-section offset (rad).
    OffsetRad,
    /// Change of a `poly27` coefficient (eq. 5.38): term k (Appendix C order), output
    /// (c, l1, l2, l3); in metres of that output at the corner of the count range
    /// (the coefficient times the largest count of each channel to its power).
    Coefficient {
        /// The monomial, 0..27.
        term: usize,
        /// The output, 0..4 (c, l1, l2, l3).
        output: usize,
    },
}

impl ParameterKind {
    /// A short name with its unit, e.g. `length_m`, `gain2`.
    pub fn name(self) -> String {
        match self {
            ParameterKind::LengthM => "length_m".into(),
            ParameterKind::RadiusScale => "tendon_radius_scale".into(),
            ParameterKind::RotationRad => "pattern_rotation_rad".into(),
            ParameterKind::Gain(i) => format!("gain{}", i + 1),
            ParameterKind::OffsetRad => "section_offset_rad".into(),
            ParameterKind::Coefficient { term, output } => format!("coefficient_m[{term}][{output}]"),
        }
    }
}

/// One correction's place: its section (none for the offset) and kind.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Parameter {
    /// The section, 0-based from the base; `None` for the offset.
    pub section: Option<usize>,
    /// What it is.
    pub kind: ParameterKind,
}

/// All corrections of a robot of `n` sections, in a flat vector: per section
/// `[dL (m), k_r - 1, d (rad), g1 - 1, g2 - 1, g3 - 1]`, then the offset change (rad),
/// then per section the [`MODEL_TERMS`] coefficient changes of a `poly27` model
/// ([`ParameterKind::Coefficient`], term-major). Zero is the uncorrected robot.
#[derive(Debug, Clone, PartialEq)]
pub struct Corrections {
    /// The values, laid out as above.
    pub values: Vec<f64>,
}

impl Corrections {
    /// No correction, for a robot of `sections` sections.
    pub fn zero(sections: usize) -> Self {
        Self {
            values: vec![0.0; sections * (PER_SECTION + MODEL_TERMS) + 1],
        }
    }

    /// The layout of the vector.
    pub fn layout(sections: usize) -> Vec<Parameter> {
        let mut out = Vec::with_capacity(sections * (PER_SECTION + MODEL_TERMS) + 1);
        for j in 0..sections {
            for kind in [
                ParameterKind::LengthM,
                ParameterKind::RadiusScale,
                ParameterKind::RotationRad,
                ParameterKind::Gain(0),
                ParameterKind::Gain(1),
                ParameterKind::Gain(2),
            ] {
                out.push(Parameter {
                    section: Some(j),
                    kind,
                });
            }
        }
        out.push(Parameter {
            section: None,
            kind: ParameterKind::OffsetRad,
        });
        for j in 0..sections {
            for term in 0..cable_core::POLY27_TERMS {
                for output in 0..4 {
                    out.push(Parameter {
                        section: Some(j),
                        kind: ParameterKind::Coefficient { term, output },
                    });
                }
            }
        }
        out
    }

    /// The value as a user reads it: the length change (m), the radius scale and gains
    /// (1 = unchanged), the rotations (rad).
    pub fn reported(kind: ParameterKind, value: f64) -> f64 {
        match kind {
            ParameterKind::RadiusScale | ParameterKind::Gain(_) => 1.0 + value,
            _ => value,
        }
    }

    /// The file with the corrections applied (see the module documentation).
    pub fn apply(&self, file: &CalibrationFile) -> CalibrationFile {
        let mut out = file.clone();
        let n = out.sections.len();
        for (j, s) in out.sections.iter_mut().enumerate() {
            let start = n * PER_SECTION + 1 + j * MODEL_TERMS;
            refine_model(s, &self.values[start..start + MODEL_TERMS]);
            let v = &self.values[j * PER_SECTION..(j + 1) * PER_SECTION];
            apply_section(s, v[0], 1.0 + v[1], v[2], [1.0 + v[3], 1.0 + v[4], 1.0 + v[5]]);
        }
        let d_offset = self.values[n * PER_SECTION];
        if d_offset != 0.0 {
            out.section_offset_rad = Some(out.section_offset_rad.unwrap_or(0.0) + d_offset);
        }
        out
    }
}

/// Adds the coefficient changes `delta` (metres at the corner of the count range, see
/// [`ParameterKind::Coefficient`]) to a `poly27` model; other families are left alone.
fn refine_model(s: &mut SectionEntry, delta: &[f64]) {
    if let ModelEntry::Poly27 {
        coefficients_m,
        count_range,
        ..
    } = &mut s.model
    {
        let corner = count_range.map(|r| r[0].abs().max(r[1].abs()).max(1.0));
        for (k, row) in coefficients_m.iter_mut().enumerate() {
            let p = [k / 9, (k / 3) % 3, k % 3];
            let scale: f64 = (0..3).map(|i| corner[i].powi(p[i] as i32)).product();
            for (o, c) in row.iter_mut().enumerate() {
                *c += delta[4 * k + o] / scale;
            }
        }
    }
}

/// Whether a section's model is the 27-term model, whose coefficients can be refined.
pub fn is_poly27(section: &SectionEntry) -> bool {
    matches!(section.model, ModelEntry::Poly27 { .. })
}

/// Whether a section's model can take encoder gains exactly (see the module documentation).
pub fn gains_fold(section: &SectionEntry) -> bool {
    match &section.model {
        ModelEntry::Poly27 { .. } => true,
        ModelEntry::Planar { .. } => false,
        ModelEntry::Polynomial(e) => e.warp == WarpEntry::Identity,
        ModelEntry::Kernel(e) => e.warp == WarpEntry::Identity,
    }
}

/// Whether a section's model predicts its bending (phi, theta) itself (`polar` output).
fn is_polar(section: &SectionEntry) -> bool {
    match &section.model {
        ModelEntry::Polynomial(e) => e.output == OutputEntry::Polar,
        ModelEntry::Kernel(e) => e.output == OutputEntry::Polar,
        _ => false,
    }
}

/// The fields of a basis entry the corrections touch (both entry kinds have them).
struct BasisFields<'a> {
    input_scale: &'a mut [f64; 3],
    weights: &'a mut Vec<Vec<f64>>,
    noise_covariance: &'a mut Vec<Vec<f64>>,
}

fn apply_section(s: &mut SectionEntry, d_length: f64, radius_scale: f64, rotation: f64, gains: [f64; 3]) {
    let polar = is_polar(s);
    s.length_m += d_length;
    if !polar {
        s.tendon_radius_m *= radius_scale;
        for a in &mut s.tendon_angles_rad {
            *a += rotation;
        }
    }
    let fold = gains_fold(s) && gains != [1.0; 3];
    let divide_counts = |range: &mut [[f64; 2]; 3], training: &mut Option<Vec<[f64; 3]>>| {
        for (r, g) in range.iter_mut().zip(gains) {
            r[0] /= g;
            r[1] /= g;
        }
        if let Some(rows) = training {
            for row in rows {
                for (v, g) in row.iter_mut().zip(gains) {
                    *v /= g;
                }
            }
        }
    };
    let basis = match &mut s.model {
        ModelEntry::Planar { .. } => None,
        ModelEntry::Poly27 {
            coefficients_m,
            count_range,
            training_counts,
            ..
        } => {
            if fold {
                for (k, row) in coefficients_m.iter_mut().enumerate() {
                    let p = [k / 9, (k / 3) % 3, k % 3];
                    let factor: f64 = (0..3).map(|i| gains[i].powi(p[i] as i32)).product();
                    for c in row.iter_mut() {
                        *c *= factor;
                    }
                }
                divide_counts(count_range, training_counts);
            }
            None
        }
        ModelEntry::Polynomial(e) => {
            if fold {
                divide_counts(&mut e.count_range, &mut e.training_counts);
            }
            Some(BasisFields {
                input_scale: &mut e.input_scale,
                weights: &mut e.weights,
                noise_covariance: &mut e.noise_covariance,
            })
        }
        ModelEntry::Kernel(e) => {
            if fold {
                divide_counts(&mut e.count_range, &mut e.training_counts);
            }
            Some(BasisFields {
                input_scale: &mut e.input_scale,
                weights: &mut e.weights,
                noise_covariance: &mut e.noise_covariance,
            })
        }
    };
    let Some(b) = basis else { return };
    if fold {
        for (sc, g) in b.input_scale.iter_mut().zip(gains) {
            *sc /= g;
        }
    }
    if polar && (radius_scale != 1.0 || rotation != 0.0) {
        // outputs y = (s - L0, phi, sqrt(phi) cos theta, sqrt(phi) sin theta) -> M y
        let (c, sn) = (rotation.cos(), rotation.sin());
        let q = 1.0 / radius_scale.sqrt();
        let m = [
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 1.0 / radius_scale, 0.0, 0.0],
            [0.0, 0.0, q * c, -q * sn],
            [0.0, 0.0, q * sn, q * c],
        ];
        for row in b.weights.iter_mut() {
            let old = row.clone();
            for (i, mi) in m.iter().enumerate() {
                row[i] = (0..4).map(|k| mi[k] * old[k]).sum();
            }
        }
        let old = b.noise_covariance.clone();
        // M Sigma M^T, computed once per pair so that it stays exactly symmetric
        for i in 0..4 {
            for j in i..4 {
                let v = (0..4)
                    .map(|k| (0..4).map(|l| m[i][k] * old[k][l] * m[j][l]).sum::<f64>())
                    .sum();
                b.noise_covariance[i][j] = v;
                b.noise_covariance[j][i] = v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cable_io::thesis;

    fn rz(a: f64, p: [f64; 3]) -> [f64; 3] {
        [
            a.cos() * p[0] - a.sin() * p[1],
            a.sin() * p[0] + a.cos() * p[1],
            p[2],
        ]
    }

    fn tip(file: &CalibrationFile, counts: &[f64]) -> [f64; 3] {
        let t = file.to_robot("test").unwrap().tip(counts).unwrap();
        [t.x, t.y, t.z]
    }

    fn single(file: &CalibrationFile, j: usize) -> CalibrationFile {
        CalibrationFile::single(file.sections[j].clone())
    }

    /// Every family: a pattern rotation turns the section's tip about its z axis by the
    /// rotation; a gain equals the unchanged model at scaled counts; a radius scale k
    /// divides the bending angle by k (checked on the tip of a planar-equivalent bend).
    #[test]
    fn corrections_act_as_documented_on_every_family() {
        let files = [thesis::robot().unwrap(), thesis::selected_robot().unwrap()];
        let counts = [20.0, 5.0, 0.0];
        for file in &files {
            for j in 0..file.sections.len() {
                let one = single(file, j);
                let name = format!("{} section {j}", file.name.clone().unwrap_or_default());
                let base = tip(&one, &counts);
                let mut c = Corrections::zero(1);
                c.values[2] = 0.07;
                let turned = tip(&c.apply(&one), &counts);
                let want = rz(0.07, base);
                for i in 0..3 {
                    assert!(
                        (turned[i] - want[i]).abs() < 1e-9,
                        "{name}: {turned:?} vs {want:?}"
                    );
                }
                if gains_fold(&one.sections[0]) {
                    let mut c = Corrections::zero(1);
                    c.values[3..6].copy_from_slice(&[0.1, -0.05, 0.08]);
                    let scaled = [counts[0] * 1.1, counts[1] * 0.95, counts[2] * 1.08];
                    let got = tip(&c.apply(&one), &counts);
                    let want = tip(&one, &scaled);
                    for i in 0..3 {
                        assert!(
                            (got[i] - want[i]).abs() < 1e-9,
                            "{name}: gain {got:?} vs {want:?}"
                        );
                    }
                }
                let mut c = Corrections::zero(1);
                c.values[1] = 0.05;
                c.values[0] = 0.004;
                let arc0 = one
                    .to_robot("t")
                    .unwrap()
                    .section(0)
                    .unwrap()
                    .arc(counts)
                    .unwrap();
                let arc1 = c
                    .apply(&one)
                    .to_robot("t")
                    .unwrap()
                    .section(0)
                    .unwrap()
                    .arc(counts)
                    .unwrap();
                let phi = |a: &cable_core::Arc<f64>| a.bending_angle();
                assert!(
                    (phi(&arc1) * 1.05 - phi(&arc0)).abs() < 1e-9 * phi(&arc0).max(1.0),
                    "{name}: phi {} vs {}",
                    phi(&arc1),
                    phi(&arc0)
                );
            }
        }
    }
}
