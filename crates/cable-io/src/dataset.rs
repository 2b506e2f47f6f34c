//! Calibration data sets: spatial (three counts and a measured arc per row, like
//! Appendices A and B) and planar (one count and a measured planar bend per row, like
//! listings D.1-D.3), read from CSV with units in the column names.

use cable_core::{Arc, Section};

use crate::error::{Error, Result};
use crate::table::{Dimension, Table};

/// A spatial calibration data set, SI units. Row `i` of every vector is one
/// measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct SpatialData {
    /// Where the data came from (file name or label), for messages.
    pub source: String,
    /// 1-based line of each record in the file.
    pub lines: Vec<usize>,
    /// The `row` column when present (the thesis' printed order), else 1..=n.
    pub row: Vec<usize>,
    /// Encoder counts sigma1, sigma2, sigma3.
    pub sigma: Vec<[f64; 3]>,
    /// Bending angle phi (rad).
    pub phi: Vec<f64>,
    /// Radius of curvature lambda (m).
    pub lambda: Vec<f64>,
    /// Bending-plane angle theta (rad).
    pub theta: Vec<f64>,
    /// The `in_thesis_fit` column when present (Appendix B: false for the two rows the
    /// thesis left out of its fit).
    pub in_thesis_fit: Option<Vec<bool>>,
}

impl SpatialData {
    /// Reads columns `sigma1`, `sigma2`, `sigma3`, `phi_*`, `theta_*` and either
    /// `lambda_*` or `s_*` (arc length; lambda = s / phi).
    pub fn from_table(t: &Table) -> Result<Self> {
        let s1 = t.require_counts("sigma1")?;
        let s2 = t.require_counts("sigma2")?;
        let s3 = t.require_counts("sigma3")?;
        let phi = t.require_quantity("phi", Dimension::Angle, false)?;
        let theta = t.require_quantity("theta", Dimension::Angle, false)?;
        let lambda = match t.quantity("lambda", Dimension::Length, true)? {
            Some(l) => l,
            None => {
                let s = t.quantity("s", Dimension::Length, false)?.ok_or_else(|| {
                    t.error_at(0, None, "missing column `lambda_<m|cm|mm>` or `s_<m|cm|mm>`")
                })?;
                s.iter()
                    .zip(&phi)
                    .map(|(s, p)| if *p == 0.0 { f64::INFINITY } else { s / p })
                    .collect()
            }
        };
        let row = match t.column("row") {
            Some(i) => t
                .numbers(i)?
                .iter()
                .enumerate()
                .map(|(k, v)| {
                    if *v >= 1.0 && v.fract() == 0.0 {
                        Ok(*v as usize)
                    } else {
                        Err(t.error_at(k, Some("row"), "row numbers are positive integers"))
                    }
                })
                .collect::<Result<Vec<_>>>()?,
            None => (1..=t.len()).collect(),
        };
        let in_thesis_fit = match t.column("in_thesis_fit") {
            Some(i) => Some(
                t.records()
                    .iter()
                    .enumerate()
                    .map(|(k, r)| match r.fields[i].to_ascii_lowercase().as_str() {
                        "true" | "1" | "yes" => Ok(true),
                        "false" | "0" | "no" => Ok(false),
                        other => {
                            Err(t.error_at(k, Some("in_thesis_fit"), format!("`{other}` is not true/false")))
                        }
                    })
                    .collect::<Result<Vec<_>>>()?,
            ),
            None => None,
        };
        let data = Self {
            source: t.source().to_string(),
            lines: t.records().iter().map(|r| r.line).collect(),
            row,
            sigma: s1
                .iter()
                .zip(&s2)
                .zip(&s3)
                .map(|((a, b), c)| [*a, *b, *c])
                .collect(),
            phi,
            lambda,
            theta,
            in_thesis_fit,
        };
        for i in 0..data.len() {
            if data.phi[i] < 0.0 {
                return Err(t.error_at(i, None, "bending angle phi must not be negative"));
            }
            if !(data.lambda[i] > 0.0) {
                return Err(t.error_at(i, None, "radius lambda must be positive"));
            }
        }
        Ok(data)
    }

    /// Parses CSV text.
    pub fn parse(text: &str, source: &str) -> Result<Self> {
        Self::from_table(&Table::parse(text, source)?)
    }

    /// Reads a CSV file.
    pub fn read(path: &std::path::Path) -> Result<Self> {
        Self::from_table(&Table::read(path)?)
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.sigma.len()
    }
    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.sigma.is_empty()
    }

    /// The measured shape of row `i`. A straight row (phi = 0) has arc length L0 of the
    /// given section (the data cannot give it: lambda is infinite).
    pub fn arc(&self, i: usize, section: &Section<f64>) -> Result<Arc<f64>> {
        let r = if self.phi[i] == 0.0 {
            Arc::straight(section.length())
        } else {
            Arc::from_radius(self.lambda[i], self.phi[i], self.theta[i])
        };
        r.map_err(|source| Error::Model {
            context: self.row_context(i),
            source,
        })
    }

    /// "file:line" of row `i`, for messages.
    pub fn row_context(&self, i: usize) -> String {
        format!("{}:{}", self.source, self.lines.get(i).copied().unwrap_or(0))
    }

    /// The rows for which `keep` is true, as a new data set.
    pub fn select(&self, keep: impl Fn(usize) -> bool) -> Self {
        let idx: Vec<usize> = (0..self.len()).filter(|&i| keep(i)).collect();
        Self {
            source: self.source.clone(),
            lines: idx.iter().map(|&i| self.lines[i]).collect(),
            row: idx.iter().map(|&i| self.row[i]).collect(),
            sigma: idx.iter().map(|&i| self.sigma[i]).collect(),
            phi: idx.iter().map(|&i| self.phi[i]).collect(),
            lambda: idx.iter().map(|&i| self.lambda[i]).collect(),
            theta: idx.iter().map(|&i| self.theta[i]).collect(),
            in_thesis_fit: self
                .in_thesis_fit
                .as_ref()
                .map(|v| idx.iter().map(|&i| v[i]).collect()),
        }
    }

    /// The rows the thesis used for its fit (all rows when the column is absent).
    pub fn thesis_fit_rows(&self) -> Self {
        match &self.in_thesis_fit {
            Some(v) => self.select(|i| v[i]),
            None => self.clone(),
        }
    }
}

/// A planar data set (one tendon pulled), SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanarData {
    /// Where the data came from.
    pub source: String,
    /// 1-based line of each record.
    pub lines: Vec<usize>,
    /// Encoder count of the pulled tendon.
    pub sigma: Vec<f64>,
    /// Bending angle phi (rad), >= 0.
    pub phi: Vec<f64>,
    /// Radius lambda (m); +inf for the straight row.
    pub lambda: Vec<f64>,
    /// Arc length s (m).
    pub s: Vec<f64>,
}

impl PlanarData {
    /// Reads columns `sigma`, `phi_*`, `s_*` and optionally `lambda_*` (computed as
    /// s / phi when absent).
    pub fn from_table(t: &Table) -> Result<Self> {
        let sigma = t.require_counts("sigma")?;
        let phi = t.require_quantity("phi", Dimension::Angle, false)?;
        let s = t.require_quantity("s", Dimension::Length, false)?;
        let lambda = match t.quantity("lambda", Dimension::Length, true)? {
            Some(l) => l,
            None => s
                .iter()
                .zip(&phi)
                .map(|(s, p)| if *p == 0.0 { f64::INFINITY } else { s / p })
                .collect(),
        };
        for i in 0..sigma.len() {
            if sigma[i] < 0.0 {
                return Err(t.error_at(i, Some("sigma"), "counts must not be negative"));
            }
            if phi[i] < 0.0 {
                return Err(t.error_at(i, None, "bending angle phi must not be negative"));
            }
            if !(s[i] > 0.0) {
                return Err(t.error_at(i, None, "arc length s must be positive"));
            }
        }
        Ok(Self {
            source: t.source().to_string(),
            lines: t.records().iter().map(|r| r.line).collect(),
            sigma,
            phi,
            lambda,
            s,
        })
    }

    /// Parses CSV text.
    pub fn parse(text: &str, source: &str) -> Result<Self> {
        Self::from_table(&Table::parse(text, source)?)
    }

    /// Reads a CSV file.
    pub fn read(path: &std::path::Path) -> Result<Self> {
        Self::from_table(&Table::read(path)?)
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.sigma.len()
    }
    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.sigma.is_empty()
    }
}

/// Whether a table looks planar (has `sigma` but not `sigma1`).
pub fn is_planar(t: &Table) -> bool {
    t.column("sigma").is_some() && t.column("sigma1").is_none()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 12, item 7: counts beyond the plausible 10^6 are refused naming the line
    /// and the column; the bound itself is read.
    #[test]
    fn implausible_counts_are_refused_naming_line_and_column() {
        let spatial = |c: &str| {
            format!("sigma1,sigma2,sigma3,phi_rad,theta_rad,s_m\n1,2,3,0.1,0,0.3\n1,{c},3,0.1,0,0.3\n")
        };
        for bad in ["1e154", "1e20", "-1000001", "1e300"] {
            let e = SpatialData::parse(&spatial(bad), "d.csv")
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("d.csv:3: column `sigma2`: count "), "{e}");
            assert!(e.contains("beyond the plausible +-1000000"), "{e}");
        }
        assert_eq!(
            SpatialData::parse(&spatial("1e6"), "d.csv").unwrap().sigma[1][1],
            1e6
        );
        let planar = |c: &str| format!("sigma,phi_rad,s_m\n{c},0.1,0.3\n");
        let e = PlanarData::parse(&planar("1e154"), "p.csv")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("p.csv:2: column `sigma`: count 1"), "{e}");
        assert!(PlanarData::parse(&planar("10"), "p.csv").is_ok());
    }
}
