//! The calibration file: a versioned JSON description of a cable's sections and their
//! count models, shared by the Rust crates, the Python package, `cable-cli` and the
//! simulator. See `docs/calibration-format.md` for the schema.

use std::path::Path;

use cable_core::{
    CalibratedSection, CountDomain, CountModel, PlanarModel, Poly27, Robot, Section, POLY27_TERMS,
};
use serde::{Deserialize, Serialize};

use crate::basis_entry::{FamilySummary, KernelEntry, PolynomialEntry};
use crate::error::{Error, Result};
use crate::family::BasisModel;

/// The `format` field of every calibration file.
pub const FORMAT: &str = "cable-calibration";
/// The schema version this crate writes and reads.
pub const VERSION: u32 = 1;

/// The largest magnitude of a number in a calibration file outside the `fit` summaries
/// (which only report): 10^9. The largest quantities a model holds are counts and count
/// scales (at most [`MAX_ABS_COUNT`](cable_core::model::MAX_ABS_COUNT), 10^6); lengths
/// are metres and coefficients metres per count^k, below 10 in every fit of the thesis
/// data. A value a thousand times the count bound is a corrupt or hand-edited file, and
/// with it and counts within their bound every model term (a coefficient times a
/// monomial of degree at most 2 per channel, 10^36 at most) stays far inside f64.
pub const MAX_CALIBRATION_VALUE: f64 = 1e9;

/// The JSON type of a value, for messages.
fn json_kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}

/// No null anywhere in `value`, and, where `bounded`, every number finite and at most
/// [`MAX_CALIBRATION_VALUE`] in magnitude. The `fit` summaries are reports only (their
/// condition numbers may be large): below a `fit` key the bound is off, the nulls still
/// checked. The error names the field (`path`, as `sections[0].model.coefficients_m[3][1]`).
fn check_values(
    value: &serde_json::Value,
    path: &mut String,
    bounded: bool,
) -> std::result::Result<(), String> {
    match value {
        serde_json::Value::Number(n) if bounded => match n.as_f64() {
            Some(x) if x.is_finite() && x.abs() <= MAX_CALIBRATION_VALUE => Ok(()),
            _ => Err(format!(
                "{path}: {n} is beyond the plausible +-{MAX_CALIBRATION_VALUE:e} of a calibration value"
            )),
        },
        // No writer of ours writes null (absent values are omitted); a null is what a JSON
        // writer makes of NaN or infinity, so name the field here, where its path is known.
        serde_json::Value::Null => Err(format!(
            "{path}: null is not a value (a non-finite number? omit an optional key instead)"
        )),
        serde_json::Value::Array(items) => {
            for (i, item) in items.iter().enumerate() {
                let len = path.len();
                path.push_str(&format!("[{i}]"));
                check_values(item, path, bounded)?;
                path.truncate(len);
            }
            Ok(())
        }
        serde_json::Value::Object(map) => {
            for (k, item) in map {
                let len = path.len();
                if !path.is_empty() {
                    path.push('.');
                }
                path.push_str(k);
                check_values(item, path, bounded && k != "fit")?;
                path.truncate(len);
            }
            Ok(())
        }
        _ => Ok(()),
    }
}

/// A calibration file: one section (as written by `cable-cli fit`) or a whole robot,
/// sections ordered base to tip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CalibrationFile {
    /// Always `"cable-calibration"`.
    pub format: String,
    /// Schema version, 1.
    pub version: u32,
    /// A short name.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Free text: provenance, caveats.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// Signed rotation about z from one section's end frame to the next section's base
    /// frame (rad); -2 pi / 9 for the thesis prototype (R_z^T(40 deg) of eq. 5.46).
    /// Required when there is more than one section.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub section_offset_rad: Option<f64>,
    /// The sections, base to tip.
    pub sections: Vec<SectionEntry>,
}

/// One section of a calibration file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SectionEntry {
    /// A name (`base`, `middle`, `distal`, ...).
    pub name: String,
    /// Relaxed length L0 (m).
    pub length_m: f64,
    /// Tendon radius r (m).
    pub tendon_radius_m: f64,
    /// Tendon angles around the backbone (rad); default 0, 2 pi/3, 4 pi/3.
    #[serde(default = "default_angles")]
    pub tendon_angles_rad: [f64; 3],
    /// Whether the section has springs (compresses).
    pub springs: bool,
    /// True when the model is not fitted to measurements (e.g. the synthetic base).
    #[serde(default, skip_serializing_if = "is_false")]
    pub synthetic: bool,
    /// The count model.
    pub model: ModelEntry,
}

fn default_angles() -> [f64; 3] {
    cable_core::DEFAULT_TENDON_ANGLES_RAD
}

fn is_false(b: &bool) -> bool {
    !*b
}

/// A count model, tagged by `family`.
#[allow(clippy::large_enum_variant)] // read once per file; boxing would only complicate the schema code
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "family", rename_all = "snake_case", deny_unknown_fields)]
pub enum ModelEntry {
    /// The planar linear model: l_i = m sigma_i, c = n (sigma_1 + sigma_2 + sigma_3)
    /// (eqs. 5.11, 5.13).
    Planar {
        /// m (m per count).
        m_m_per_count: f64,
        /// n (m per count).
        n_m_per_count: f64,
    },
    /// The 27-coefficient quadratic of eq. 5.38.
    Poly27 {
        /// 27 rows \[c, l1, l2, l3\] (m) in Appendix C order: row k multiplies
        /// sigma1^p1 sigma2^p2 sigma3^p3 with k = 9 p1 + 3 p2 + p3 (0-based), for raw counts.
        coefficients_m: Vec<[f64; 4]>,
        /// \[min, max\] of each count channel in the fitted data.
        count_range: [[f64; 2]; 3],
        /// The combinations of non-zero channels (1-based channel lists, `[]` for all
        /// zero) that occurred in the fitted data: the model's coverage.
        active_channel_sets: Vec<Vec<u8>>,
        /// Summary of the fit that produced the coefficients, when there was one.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        fit: Option<FitSummary>,
        /// The counts \[sigma1, sigma2, sigma3\] of the rows the model was fitted on, when
        /// known: inverse kinematics keeps its solutions inside their coverage envelope
        /// (`cable_core::CoverageEnvelope`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        training_counts: Option<Vec<[f64; 3]>>,
    },
    /// A polynomial model with uncertainty (`thesis27`, `poly3`, `ridge27`, `polar3`, ...).
    Polynomial(PolynomialEntry),
    /// The kernel model with uncertainty (`kernel`, `kernel_sqrt`).
    Kernel(KernelEntry),
}

impl ModelEntry {
    /// The entry of a model with uncertainty: `polynomial` or `kernel` by its basis.
    /// `family` names the family that produced it (default `polynomial` or `kernel`),
    /// `fit` says how it was fitted, `training_counts` are the counts it was fitted on.
    pub fn from_basis_model(
        model: &BasisModel<f64>,
        family: Option<&str>,
        fit: Option<FamilySummary>,
        training_counts: Option<Vec<[f64; 3]>>,
    ) -> Self {
        match PolynomialEntry::from_model(model, family.unwrap_or("polynomial"), fit.clone()) {
            Some(e) => ModelEntry::Polynomial(PolynomialEntry { training_counts, ..e }),
            None => {
                let e = KernelEntry::from_model(model, family.unwrap_or("kernel"), fit)
                    .unwrap_or_else(|| unreachable!("a basis is monomial or kernel"));
                ModelEntry::Kernel(KernelEntry { training_counts, ..e })
            }
        }
    }
}

/// How a model was fitted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitSummary {
    /// The data the model was fitted on (file, rows).
    pub data: String,
    /// Number of rows.
    pub rows: usize,
    /// Rank of the design.
    pub rank: usize,
    /// Condition number of the column-scaled design over the determined monomials.
    pub condition_number: f64,
    /// Exponent triples of the monomials the data cannot determine (coefficients 0).
    pub undetermined: Vec<[u8; 3]>,
    /// Training RMS residual per output (m).
    pub rms_m: OutputValues,
    /// Leave-one-out RMS residual per output (m), when defined.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cv_rms_m: Option<OutputValues>,
    /// Training RMS tip position error (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip_rms_m: Option<f64>,
    /// Leave-one-out RMS tip position error (m).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tip_cv_rms_m: Option<f64>,
}

/// One value per model output.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputValues {
    /// Compression c.
    pub c: f64,
    /// Modeled length change of tendon 1.
    pub l1: f64,
    /// Modeled length change of tendon 2.
    pub l2: f64,
    /// Modeled length change of tendon 3.
    pub l3: f64,
}

impl From<[f64; 4]> for OutputValues {
    fn from(v: [f64; 4]) -> Self {
        Self {
            c: v[0],
            l1: v[1],
            l2: v[2],
            l3: v[3],
        }
    }
}

/// Activity-pattern bits of `CountDomain` as 1-based channel lists.
pub fn patterns_to_sets(patterns: u8) -> Vec<Vec<u8>> {
    (0..8u8)
        .filter(|p| patterns & (1 << p) != 0)
        .map(|p| (0..3u8).filter(|c| p & (1 << c) != 0).map(|c| c + 1).collect())
        .collect()
}

/// 1-based channel lists as activity-pattern bits of `CountDomain`; the error names the
/// offending channel.
pub(crate) fn sets_to_patterns(sets: &[Vec<u8>]) -> Result<u8, String> {
    let mut bits = 0u8;
    for set in sets {
        let mut p = 0u8;
        for &c in set {
            if !(1..=3).contains(&c) {
                return Err(format!("active_channel_sets: channel {c} is not 1, 2 or 3"));
            }
            p |= 1 << (c - 1);
        }
        bits |= 1 << p;
    }
    Ok(bits)
}

impl SectionEntry {
    /// An entry from core types.
    pub fn from_core(
        name: &str,
        cs: &CalibratedSection<f64>,
        synthetic: bool,
        fit: Option<FitSummary>,
    ) -> Self {
        let model = match cs.model {
            CountModel::Poly27(p) => ModelEntry::Poly27 {
                coefficients_m: p.coefficients.to_vec(),
                count_range: p.domain.range,
                active_channel_sets: patterns_to_sets(p.domain.patterns),
                fit,
                training_counts: None,
            },
            CountModel::Planar(p) => ModelEntry::Planar {
                m_m_per_count: p.m,
                n_m_per_count: p.n,
            },
            CountModel::Basis(m) => ModelEntry::from_basis_model(&m, None, None, None),
            _ => unreachable!("every CountModel family has a file form"),
        };
        Self {
            name: name.to_string(),
            length_m: cs.section.length(),
            tendon_radius_m: cs.section.tendon_radius(),
            tendon_angles_rad: cs.section.tendon_angles(),
            springs: cs.section.has_springs(),
            synthetic,
            model,
        }
    }

    /// The counts of the rows the model was fitted on, when the entry stores them.
    pub fn training_counts(&self) -> Option<&[[f64; 3]]> {
        match &self.model {
            ModelEntry::Poly27 { training_counts, .. } => training_counts.as_deref(),
            ModelEntry::Polynomial(e) => e.training_counts.as_deref(),
            ModelEntry::Kernel(e) => e.training_counts.as_deref(),
            ModelEntry::Planar { .. } => None,
        }
    }

    /// The core section with its model; `file` names the file in errors.
    pub fn to_core(&self, file: &str) -> Result<CalibratedSection<f64>> {
        let ctx = |field: &str, msg: String| {
            Error::calibration(file, format!("section `{}`: {field}: {msg}", self.name))
        };
        if let Some(rows) = self.training_counts() {
            if rows.is_empty() {
                return Err(ctx(
                    "model.training_counts",
                    "empty (omit the key instead)".into(),
                ));
            }
            if let Some(k) = rows.iter().position(|r| r.iter().any(|v| !v.is_finite())) {
                return Err(ctx(
                    "model.training_counts",
                    format!("row {} is not finite", k + 1),
                ));
            }
        }
        let section = Section::with_tendon_angles(
            self.length_m,
            self.tendon_radius_m,
            self.tendon_angles_rad,
            self.springs,
        )
        .map_err(|e| {
            ctx(
                "geometry (length_m, tendon_radius_m, tendon_angles_rad)",
                e.to_string(),
            )
        })?;
        let model = match &self.model {
            ModelEntry::Planar {
                m_m_per_count,
                n_m_per_count,
            } => {
                if !m_m_per_count.is_finite() || !n_m_per_count.is_finite() {
                    return Err(ctx("model", "slopes must be finite".into()));
                }
                CountModel::Planar(PlanarModel {
                    m: *m_m_per_count,
                    n: *n_m_per_count,
                })
            }
            ModelEntry::Poly27 {
                coefficients_m,
                count_range,
                active_channel_sets,
                ..
            } => {
                if coefficients_m.len() != POLY27_TERMS {
                    return Err(ctx(
                        "model.coefficients_m",
                        format!("expected 27 rows, found {}", coefficients_m.len()),
                    ));
                }
                let mut coefficients = [[0.0; 4]; POLY27_TERMS];
                for (k, row) in coefficients_m.iter().enumerate() {
                    if row.iter().any(|v| !v.is_finite()) {
                        return Err(ctx(
                            "model.coefficients_m",
                            format!("row {} is not finite", k + 1),
                        ));
                    }
                    coefficients[k] = *row;
                }
                for (ch, r) in count_range.iter().enumerate() {
                    if r.iter().any(|v| v.is_nan()) || r[0] > r[1] {
                        return Err(ctx(
                            "model.count_range",
                            format!("channel {} range is invalid", ch + 1),
                        ));
                    }
                }
                let patterns = sets_to_patterns(active_channel_sets)
                    .map_err(|m| Error::calibration(file, format!("section `{}`: {m}", self.name)))?;
                CountModel::Poly27(Poly27 {
                    coefficients,
                    domain: CountDomain {
                        range: *count_range,
                        patterns,
                    },
                })
            }
            ModelEntry::Polynomial(e) => {
                CountModel::Basis(e.to_model(&section).map_err(|m| ctx("model", m))?)
            }
            ModelEntry::Kernel(e) => CountModel::Basis(e.to_model(&section).map_err(|m| ctx("model", m))?),
        };
        Ok(CalibratedSection { section, model })
    }
}

impl CalibrationFile {
    /// A file describing one section.
    pub fn single(section: SectionEntry) -> Self {
        Self {
            format: FORMAT.into(),
            version: VERSION,
            name: None,
            description: None,
            section_offset_rad: None,
            sections: vec![section],
        }
    }

    /// Parses JSON text; `file` names the source in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self> {
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| {
            Error::calibration(file, format!("line {}, column {}: {e}", e.line(), e.column()))
        })?;
        match value.get("format").and_then(|f| f.as_str()) {
            Some(FORMAT) => {}
            Some(other) => {
                return Err(Error::calibration(
                    file,
                    format!("format: expected `{FORMAT}`, found `{other}`"),
                ))
            }
            None => {
                return Err(Error::calibration(
                    file,
                    format!("format: missing (expected `{FORMAT}`)"),
                ))
            }
        }
        match value.get("version") {
            None => return Err(Error::calibration(file, "version: missing")),
            Some(v) => match v.as_u64() {
                Some(n) if n == VERSION as u64 => {}
                Some(n) => {
                    return Err(Error::calibration(
                        file,
                        format!("version: {n} is not supported (this build reads {VERSION})"),
                    ))
                }
                None => {
                    return Err(Error::calibration(
                        file,
                        format!(
                            "version: expected the number {VERSION}, found {v} ({})",
                            json_kind(v)
                        ),
                    ))
                }
            },
        }
        check_values(&value, &mut String::new(), true).map_err(|m| Error::calibration(file, m))?;
        // typed, from the text again, so that an error names the field and the line
        let mut de = serde_json::Deserializer::from_str(text);
        let parsed: Self = serde_path_to_error::deserialize(&mut de).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner();
            let at = if inner.line() > 0 {
                format!("line {}, column {}: ", inner.line(), inner.column())
            } else {
                String::new()
            };
            // serde_json appends " at line L column C" to its message; the line is said first
            let message = inner.to_string();
            let message = message.split(" at line ").next().unwrap_or(&message).to_string();
            Error::calibration(file, format!("{at}{path}: {message}"))
        })?;
        parsed.to_robot(file)?;
        Ok(parsed)
    }

    /// Reads a file.
    pub fn load(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let file = path.display().to_string();
        let text = String::from_utf8(bytes).map_err(|e| {
            Error::calibration(
                &file,
                format!(
                    "not UTF-8 text: invalid byte at offset {} (a calibration file is JSON)",
                    e.utf8_error().valid_up_to()
                ),
            )
        })?;
        Self::parse(&text, &file)
    }

    /// Pretty JSON text.
    pub fn to_json(&self) -> String {
        let mut s =
            serde_json::to_string_pretty(self).unwrap_or_else(|_| unreachable!("plain data serializes"));
        s.push('\n');
        s
    }

    /// Writes the file, whole or not at all ([`crate::output_file`]). The text is first
    /// read back with [`CalibrationFile::parse`], so that a file this writes is always
    /// one that the readers accept (a non-finite value, which JSON cannot hold, or one
    /// beyond [`MAX_CALIBRATION_VALUE`] is refused here, naming the field).
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = self.to_checked_json(&path.display().to_string())?;
        crate::output_file::write_whole(path, text.as_bytes())
    }

    /// [`CalibrationFile::to_json`], read back with [`CalibrationFile::parse`] first: the
    /// text of a file the readers accept, or the error naming the field (`file` names
    /// the destination in it).
    pub fn to_checked_json(&self, file: &str) -> Result<String> {
        let text = self.to_json();
        Self::parse(&text, file).map_err(|e| match e {
            Error::Calibration { file, message } => Error::Calibration {
                file,
                message: format!("not written, it would not be readable: {message}"),
            },
            other => other,
        })?;
        Ok(text)
    }

    /// The robot described by the file.
    pub fn to_robot(&self, file: &str) -> Result<Robot<f64>> {
        if self.sections.is_empty() || self.sections.len() > cable_core::MAX_SECTIONS {
            return Err(Error::calibration(
                file,
                format!(
                    "sections: expected 1 to {} sections, found {}",
                    cable_core::MAX_SECTIONS,
                    self.sections.len()
                ),
            ));
        }
        let offset = match (self.section_offset_rad, self.sections.len()) {
            (Some(o), _) if !o.is_finite() => {
                return Err(Error::calibration(file, "section_offset_rad: not finite"))
            }
            (Some(o), _) => o,
            (None, 1) => 0.0,
            (None, _) => {
                return Err(Error::calibration(
                    file,
                    "section_offset_rad: required when there is more than one section",
                ))
            }
        };
        let sections = self
            .sections
            .iter()
            .map(|s| s.to_core(file))
            .collect::<Result<Vec<_>>>()?;
        Robot::new(&sections, offset).map_err(|source| Error::Model {
            context: file.to_string(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cable_core::Coverage;

    /// Issue 12: a file that is not UTF-8 is a calibration error naming the file and the
    /// byte offset, not an I/O error.
    #[test]
    fn non_utf8_file_names_the_offset() {
        let path = std::env::temp_dir().join(format!("cable-io-latin1-{}.json", std::process::id()));
        std::fs::write(&path, b"{\"format\": \"caf\xe9\"}").unwrap();
        let e = CalibrationFile::load(&path).unwrap_err();
        std::fs::remove_file(&path).unwrap();
        assert!(matches!(e, Error::Calibration { .. }), "{e:?}");
        let m = e.to_string();
        assert!(
            m.contains(&path.display().to_string()) && m.contains("offset 15"),
            "{m}"
        );
    }

    #[test]
    fn pattern_sets_round_trip() {
        for bits in [0u8, 1, 0b0111_1111, 0xff, 0b1000_0010] {
            let sets = patterns_to_sets(bits);
            assert_eq!(sets_to_patterns(&sets).unwrap(), bits);
        }
        assert_eq!(
            patterns_to_sets(0b1000_0011),
            vec![vec![], vec![1], vec![1, 2, 3]]
        );
    }

    #[test]
    fn errors_name_the_field() {
        let e = CalibrationFile::parse(
            "{\"format\":\"cable-calibration\",\"version\":2,\"sections\":[]}",
            "x.json",
        )
        .unwrap_err()
        .to_string();
        assert_eq!(e, "x.json: version: 2 is not supported (this build reads 1)");
        let e = CalibrationFile::parse("{\"format\":\"other\"}", "x.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("format: expected"), "{e}");
        let e = CalibrationFile::parse("{", "x.json").unwrap_err().to_string();
        assert!(e.starts_with("x.json: line 1, column 1"), "{e}");
        let text = r#"{"format":"cable-calibration","version":1,"sections":[
            {"name":"d","length_m":-1,"tendon_radius_m":0.002,"springs":true,
             "model":{"family":"planar","m_m_per_count":-1e-5,"n_m_per_count":-1e-4}}]}"#;
        let e = CalibrationFile::parse(text, "x.json").unwrap_err().to_string();
        assert!(e.contains("section `d`: geometry"), "{e}");
        let text2 = text
            .replace("-1,\"t", "0.3,\"t")
            .replace("\"springs\"", "\"sprngs\"");
        let e = CalibrationFile::parse(&text2, "x.json").unwrap_err().to_string();
        assert!(e.contains("sprngs"), "{e}");
    }

    /// Issue 12, item 12: a version of the wrong type says so; a type error names the
    /// field path and the line.
    #[test]
    fn wrong_types_name_the_field_and_the_line() {
        let e = CalibrationFile::parse(
            r#"{"format":"cable-calibration","version":"1","sections":[]}"#,
            "x.json",
        )
        .unwrap_err()
        .to_string();
        assert_eq!(
            e,
            "x.json: version: expected the number 1, found \"1\" (a string)"
        );
        let text = "{\"format\":\"cable-calibration\",\"version\":1,\"sections\":[\n\
            {\"name\":\"d\",\"length_m\":0.34,\"tendon_radius_m\":\"0.002\",\"springs\":true,\n\
             \"model\":{\"family\":\"planar\",\"m_m_per_count\":-1e-5,\"n_m_per_count\":-1e-4}}]}";
        let e = CalibrationFile::parse(text, "x.json").unwrap_err().to_string();
        assert!(e.starts_with("x.json: line 2, column "), "{e}");
        assert!(
            e.contains("sections[0].tendon_radius_m: invalid type: string \"0.002\", expected f64"),
            "{e}"
        );
        let e = CalibrationFile::parse(&text.replace("\"0.002\"", "null"), "x.json")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("sections[0].tendon_radius_m: null is not a value"),
            "{e}"
        );
    }

    /// Issue 12, item 7: values beyond the plausible bound are refused naming the field;
    /// the bound itself is accepted; the `fit` summaries are not bounded.
    #[test]
    fn implausible_values_are_refused_naming_the_field() {
        let file = |m: &str| {
            format!(
                r#"{{"format":"cable-calibration","version":1,"sections":[
            {{"name":"d","length_m":0.34,"tendon_radius_m":0.002,"springs":true,
             "model":{{"family":"planar","m_m_per_count":{m},"n_m_per_count":-1e-4}}}}]}}"#
            )
        };
        for (m, ok) in [
            ("1e308", false),
            ("-1.5e9", false),
            ("1e9", true),
            ("-4e-5", true),
        ] {
            match CalibrationFile::parse(&file(m), "x.json") {
                Ok(_) => assert!(ok, "{m} accepted"),
                Err(e) => {
                    let e = e.to_string();
                    assert!(!ok, "{m}: {e}");
                    assert!(e.contains("sections[0].model.m_m_per_count:"), "{e}");
                }
            }
        }
        let robot = crate::thesis::robot().unwrap();
        let mut v: serde_json::Value = serde_json::from_str(&robot.to_json()).unwrap();
        // A fit summary beyond the bound is a report, read as it is.
        v["sections"][0]["model"]["fit"]["condition_number"] = serde_json::json!(1e300);
        CalibrationFile::parse(&v.to_string(), "r.json").unwrap();
        v["sections"][0]["model"]["coefficients_m"][3][1] = serde_json::json!(1e308);
        let e = CalibrationFile::parse(&v.to_string(), "r.json")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("sections[0].model.coefficients_m[3][1]: 1e+308 is beyond"),
            "{e}"
        );
    }

    /// Everything `save` writes, `parse` reads: a summary with a non-finite value (which
    /// JSON writes as null) is refused before anything is written.
    #[test]
    fn save_refuses_what_could_not_be_read_back() {
        let mut file = crate::thesis::robot().unwrap();
        if let ModelEntry::Poly27 { fit: Some(f), .. } = &mut file.sections[0].model {
            f.cv_rms_m = Some(OutputValues::from([f64::NAN, 0.0, 0.0, 0.0]));
        } else {
            panic!("the thesis robot's distal section is a fitted poly27");
        }
        let dir = std::env::temp_dir().join(format!("cable-io-save-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("c.json");
        let e = file.save(&path).unwrap_err().to_string();
        assert!(
            e.contains("not written") && e.contains("sections[0].model.fit.cv_rms_m.c: null"),
            "{e}"
        );
        assert!(!path.exists());
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Every fitted row of the selected models is covered; a corner of the count box on
    /// a pattern the data has is beyond the data (a leverage no fitted row reaches), which
    /// the per-channel range and the patterns alone would call covered.
    #[test]
    fn selected_models_flag_counts_beyond_their_data() {
        let text = include_str!("../../../data/calibration/thesis_robot_selected.json");
        let file = CalibrationFile::parse(text, "selected").unwrap();
        let robot = file.to_robot("selected").unwrap();
        for (j, sec) in robot.sections().enumerate() {
            let rows = file.sections[j].training_counts().unwrap();
            for r in rows {
                assert_eq!(sec.coverage(*r), Coverage::Covered, "section {j} row {r:?}");
            }
            let d = sec.model.domain().unwrap();
            let corner = [d.range[0][1], d.range[1][1], 0.0];
            assert_eq!(
                d.classify(corner),
                Coverage::Covered,
                "inside the box, seen pattern"
            );
            assert_eq!(sec.coverage(corner), Coverage::BeyondData, "section {j}");
        }
    }
}
