//! Samples of a whole robot: every section's encoder counts and the tip position a
//! tracker measured there (`sigma1..sigmaK`, `x_m`, `y_m`, `z_m`, optional covariances),
//! in the robot's base frame. `cable-cli fit-robot` calibrates a robot from them.
//!
//! Columns (any order, names case-insensitive):
//!
//! * `sigma1` .. `sigmaK`: the counts, three per section, base to tip (K = 3 sections);
//! * `x_<unit>`, `y_<unit>`, `z_<unit>` with unit `m`, `cm` or `mm`: the measured tip;
//! * optional, all six or none: `cov_xx_m2`, `cov_xy_m2`, `cov_xz_m2`, `cov_yy_m2`,
//!   `cov_yz_m2`, `cov_zz_m2`, the covariance of the measured tip (m²), positive definite.

use crate::table::{Dimension, Table};
use crate::Result;

/// The covariance columns, in the order xx, xy, xz, yy, yz, zz.
pub const COVARIANCE_COLUMNS: [&str; 6] = [
    "cov_xx_m2",
    "cov_xy_m2",
    "cov_xz_m2",
    "cov_yy_m2",
    "cov_yz_m2",
    "cov_zz_m2",
];

/// Counts and measured tips of a robot, one row per sample.
#[derive(Debug, Clone, PartialEq)]
pub struct TipSamples {
    /// The file (or text) the samples came from, for messages.
    pub source: String,
    /// One row of `3 x sections` counts per sample.
    pub counts: Vec<Vec<f64>>,
    /// The measured tip of each sample (m, base frame).
    pub tips_m: Vec<[f64; 3]>,
    /// The covariance of each measured tip (m²), when the file gives one.
    pub covariances_m2: Option<Vec<[[f64; 3]; 3]>>,
    /// The 1-based line of each sample in its file.
    pub lines: Vec<usize>,
}

impl TipSamples {
    /// Samples from a parsed table; errors name the line and the column.
    pub fn from_table(t: &Table) -> Result<Self> {
        let mut channels = 0;
        while t.column(&format!("sigma{}", channels + 1)).is_some() {
            channels += 1;
        }
        if channels == 0 {
            return Err(t.error_at(usize::MAX, None, "missing column `sigma1`"));
        }
        if let Some(extra) = t.headers().iter().find(|h| {
            h.strip_prefix("sigma")
                .and_then(|n| n.parse::<usize>().ok())
                .is_some_and(|n| n > channels || n == 0)
        }) {
            return Err(t.error_at(
                usize::MAX,
                Some(extra),
                format!(
                    "count columns must be sigma1..sigmaK without gaps (sigma{} is missing)",
                    channels + 1
                ),
            ));
        }
        if channels % 3 != 0 {
            return Err(t.error_at(
                usize::MAX,
                None,
                format!("{channels} count columns: expected 3 per section (sigma1..sigma3K)"),
            ));
        }
        if t.is_empty() {
            return Err(t.error_at(usize::MAX, None, "no samples"));
        }
        let columns = (1..=channels)
            .map(|i| t.require_counts(&format!("sigma{i}")))
            .collect::<Result<Vec<_>>>()?;
        let xyz = ["x", "y", "z"]
            .iter()
            .map(|q| t.require_quantity(q, Dimension::Length, false))
            .collect::<Result<Vec<_>>>()?;
        let present: Vec<bool> = COVARIANCE_COLUMNS.iter().map(|c| t.column(c).is_some()).collect();
        let covariances_m2 = if present.iter().all(|p| *p) {
            let c = COVARIANCE_COLUMNS
                .iter()
                .map(|name| t.require_numbers(name))
                .collect::<Result<Vec<_>>>()?;
            let mut out = Vec::with_capacity(t.len());
            for i in 0..t.len() {
                let m = [
                    [c[0][i], c[1][i], c[2][i]],
                    [c[1][i], c[3][i], c[4][i]],
                    [c[2][i], c[4][i], c[5][i]],
                ];
                if !positive_definite(&m) {
                    return Err(t.error_at(i, Some("cov_xx_m2"), "the covariance is not positive definite"));
                }
                out.push(m);
            }
            Some(out)
        } else if let Some(k) = present.iter().position(|p| *p) {
            let missing = COVARIANCE_COLUMNS[present.iter().position(|p| !*p).unwrap_or(0)];
            return Err(t.error_at(
                usize::MAX,
                Some(COVARIANCE_COLUMNS[k]),
                format!("covariance columns come all six or none (`{missing}` is missing)"),
            ));
        } else {
            None
        };
        Ok(Self {
            source: t.source().to_string(),
            counts: (0..t.len())
                .map(|i| columns.iter().map(|c| c[i]).collect())
                .collect(),
            tips_m: (0..t.len()).map(|i| [xyz[0][i], xyz[1][i], xyz[2][i]]).collect(),
            covariances_m2,
            lines: t.records().iter().map(|r| r.line).collect(),
        })
    }

    /// Parses CSV text; `source` names it in errors.
    pub fn parse(text: &str, source: &str) -> Result<Self> {
        Self::from_table(&Table::parse(text, source)?)
    }

    /// Reads a file.
    pub fn read(path: &std::path::Path) -> Result<Self> {
        Self::from_table(&Table::read(path)?)
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.tips_m.len()
    }

    /// Whether there are no samples.
    pub fn is_empty(&self) -> bool {
        self.tips_m.is_empty()
    }

    /// Number of count channels (3 per section).
    pub fn channels(&self) -> usize {
        self.counts.first().map_or(0, Vec::len)
    }

    /// The samples at `rows` (0-based), in that order.
    pub fn select(&self, rows: &[usize]) -> Self {
        Self {
            source: self.source.clone(),
            counts: rows.iter().map(|&i| self.counts[i].clone()).collect(),
            tips_m: rows.iter().map(|&i| self.tips_m[i]).collect(),
            covariances_m2: self
                .covariances_m2
                .as_ref()
                .map(|c| rows.iter().map(|&i| c[i]).collect()),
            lines: rows.iter().map(|&i| self.lines[i]).collect(),
        }
    }

    /// The samples as CSV text in the columns above (metres), readable by [`TipSamples::parse`].
    pub fn to_csv(&self) -> String {
        let mut s = String::new();
        let mut header: Vec<String> = (1..=self.channels()).map(|i| format!("sigma{i}")).collect();
        header.extend(["x_m", "y_m", "z_m"].map(String::from));
        if self.covariances_m2.is_some() {
            header.extend(COVARIANCE_COLUMNS.map(String::from));
        }
        s.push_str(&header.join(","));
        s.push('\n');
        for i in 0..self.len() {
            let mut row: Vec<String> = self.counts[i].iter().map(|v| format!("{v}")).collect();
            row.extend(self.tips_m[i].iter().map(|v| format!("{v:e}")));
            if let Some(c) = &self.covariances_m2 {
                let m = c[i];
                row.extend([m[0][0], m[0][1], m[0][2], m[1][1], m[1][2], m[2][2]].map(|v| format!("{v:e}")));
            }
            s.push_str(&row.join(","));
            s.push('\n');
        }
        s
    }
}

/// Whether a symmetric 3x3 matrix is positive definite (its leading minors are positive).
pub fn positive_definite(m: &[[f64; 3]; 3]) -> bool {
    let d1 = m[0][0];
    let d2 = m[0][0] * m[1][1] - m[0][1] * m[1][0];
    let d3 = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    d1 > 0.0 && d2 > 0.0 && d3 > 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_counts_tips_and_units() {
        let s = TipSamples::parse(
            "sigma1,sigma2,sigma3,sigma4,sigma5,sigma6,x_mm,y_m,z_m\n1,2,3,4,5,6,10,0.5,0.75\n",
            "s.csv",
        )
        .unwrap();
        assert_eq!(s.channels(), 6);
        assert_eq!(s.counts[0], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert!((s.tips_m[0][0] - 0.01).abs() < 1e-15);
        assert_eq!(s.lines, vec![2]);
        assert!(s.covariances_m2.is_none());
        let again = TipSamples::parse(&s.to_csv(), "again.csv").unwrap();
        assert_eq!(again.counts, s.counts);
        assert_eq!(again.tips_m, s.tips_m);
    }

    #[test]
    fn refuses_bad_files_naming_what_is_wrong() {
        let e = |text: &str| TipSamples::parse(text, "s.csv").unwrap_err().to_string();
        assert!(e("sigma1,sigma2,x_m,y_m,z_m\n1,2,0,0,0\n").contains("3 per section"));
        assert!(e("sigma1,sigma2,sigma4,x_m,y_m,z_m\n1,2,3,0,0,0\n").contains("sigma3 is missing"));
        assert!(e("sigma1,sigma2,sigma3,x_m,y_m\n1,2,3,0,0\n").contains("z_"));
        let bad = e("sigma1,sigma2,sigma3,x_m,y_m,z_m\n1,2,3,0,0,0\n1,x,3,0,0,0\n");
        assert!(bad.contains("s.csv:3") && bad.contains("sigma2"), "{bad}");
        assert!(e("sigma1,sigma2,sigma3,x_m,y_m,z_m,cov_xx_m2\n1,2,3,0,0,0,1\n").contains("all six"));
        let cov =
            "sigma1,sigma2,sigma3,x_m,y_m,z_m,cov_xx_m2,cov_xy_m2,cov_xz_m2,cov_yy_m2,cov_yz_m2,cov_zz_m2\n";
        assert!(e(&format!("{cov}1,2,3,0,0,0,1,2,0,1,0,1\n")).contains("not positive definite"));
        let ok = TipSamples::parse(&format!("{cov}1,2,3,0,0,0,1e-6,0,0,1e-6,0,2e-6\n"), "s.csv").unwrap();
        assert_eq!(ok.covariances_m2.unwrap()[0][2][2], 2e-6);
        assert!(e("sigma1,sigma2,sigma3,x_m,y_m,z_m\n").contains("no samples"));
    }
}
