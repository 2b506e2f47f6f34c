//! A small CSV reader for data files: a header row, then one record a line.
//!
//! Accepts what spreadsheets write: CRLF or LF line ends, a UTF-8 byte-order mark,
//! fields in double quotes (with `""` for a quote inside). Column names are matched after
//! trimming, case-insensitively. Quantities are named `<quantity>_<unit>`: lengths in
//! `m`, `cm`, `mm`, angles in `rad`, `deg`; values are converted to SI on reading.
//!
//! Why not the `csv` crate: measured with csv 1.4.0 (`ReaderBuilder` with `flexible`
//! and `Trim::All`), it reads `ab"c` and `"abc"def` silently as `ab"c` and `abcdef`
//! where this reader names the malformed field, reads an unterminated quote on to the end
//! of the file across lines, keeps a whitespace-only line as a record, trims the inside of
//! quoted fields, and reports records of a CRLF file one line too early (lines 1, 2 for
//! records on lines 2, 3), so errors would name the wrong line of exactly the files
//! spreadsheets write. Keeping each behaviour would mean re-scanning every line by hand,
//! which is what this module does in about 50 lines.

use cable_core::model::MAX_ABS_COUNT;

use crate::error::{Error, Result};

/// Why `v` is not a plausible encoder count, if it is not: counts are finite and at most
/// [`MAX_ABS_COUNT`] (10^6) in magnitude, more than ten thousand full travels of a
/// tendon (the firmware's counters are 16-bit; see the constant's documentation).
pub fn count_error(v: f64) -> Option<String> {
    if !v.is_finite() {
        Some(format!("count `{v}` is not a finite number"))
    } else if v.abs() > MAX_ABS_COUNT as f64 {
        Some(format!(
            "count {v} is beyond the plausible +-{MAX_ABS_COUNT} (encoder counts of a tendon; a unit \
             mistake or a corrupt file?)"
        ))
    } else {
        None
    }
}

/// A parsed CSV table.
#[derive(Debug, Clone)]
pub struct Table {
    source: String,
    headers: Vec<String>,
    rows: Vec<Record>,
}

/// One data record with its 1-based line number in the file.
#[derive(Debug, Clone)]
pub struct Record {
    /// 1-based line number of the record.
    pub line: usize,
    /// The fields, unquoted and trimmed.
    pub fields: Vec<String>,
}

/// The physical dimension of a named quantity, which fixes its allowed units.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dimension {
    /// Metres, centimetres or millimetres.
    Length,
    /// Radians or degrees.
    Angle,
}

/// Scale to SI of a unit suffix for a dimension.
fn unit_scale(dim: Dimension, unit: &str) -> Option<f64> {
    match (dim, unit) {
        (Dimension::Length, "m") => Some(1.0),
        (Dimension::Length, "cm") => Some(0.01),
        (Dimension::Length, "mm") => Some(0.001),
        (Dimension::Angle, "rad") => Some(1.0),
        (Dimension::Angle, "deg") => Some(core::f64::consts::PI / 180.0),
        _ => None,
    }
}

/// Splits one CSV line (without its line end) into fields: RFC 4180 quoting with `""`
/// for a quote inside, no embedded newlines; unquoted fields are trimmed. The error says
/// what is malformed. [`Table::parse`] uses it for every line; readers that stream a file
/// record by record (`cable-cli fk`) use it directly so both accept the same files.
pub fn split_fields(line: &str) -> std::result::Result<Vec<String>, String> {
    let mut fields = Vec::new();
    let mut cur = String::new();
    let mut chars = line.chars().peekable();
    let mut in_quotes = false;
    let mut was_quoted = false;
    while let Some(ch) = chars.next() {
        if in_quotes {
            if ch == '"' {
                if chars.peek() == Some(&'"') {
                    cur.push('"');
                    chars.next();
                } else {
                    in_quotes = false;
                }
            } else {
                cur.push(ch);
            }
        } else if ch == '"' {
            if !cur.trim().is_empty() {
                return Err("a quote inside an unquoted field".into());
            }
            cur.clear();
            in_quotes = true;
            was_quoted = true;
        } else if ch == ',' {
            fields.push(if was_quoted {
                cur.clone()
            } else {
                cur.trim().to_string()
            });
            cur.clear();
            was_quoted = false;
        } else if was_quoted {
            if !ch.is_whitespace() {
                return Err("text after a closing quote".into());
            }
        } else {
            cur.push(ch);
        }
    }
    if in_quotes {
        return Err("unterminated quoted field".into());
    }
    fields.push(if was_quoted { cur } else { cur.trim().to_string() });
    Ok(fields)
}

impl Table {
    /// Parses CSV text; `source` names the file in errors.
    pub fn parse(text: &str, source: &str) -> Result<Self> {
        let text = text.strip_prefix('\u{feff}').unwrap_or(text);
        let mut headers: Option<Vec<String>> = None;
        let mut rows = Vec::new();
        for (i, raw) in text.split('\n').enumerate() {
            let line_no = i + 1;
            let line = raw.strip_suffix('\r').unwrap_or(raw);
            if line.trim().is_empty() {
                continue;
            }
            let fields = split_fields(line).map_err(|m| Error::csv(source, line_no, None, m))?;
            match &headers {
                None => {
                    let h: Vec<String> = fields.iter().map(|f| f.trim().to_ascii_lowercase()).collect();
                    for (j, name) in h.iter().enumerate() {
                        if name.is_empty() {
                            return Err(Error::csv(
                                source,
                                line_no,
                                None,
                                format!("header field {} is empty", j + 1),
                            ));
                        }
                        if h[..j].contains(name) {
                            return Err(Error::csv(source, line_no, Some(name), "duplicate column name"));
                        }
                    }
                    headers = Some(h);
                }
                Some(h) => {
                    if fields.len() != h.len() {
                        return Err(Error::csv(
                            source,
                            line_no,
                            None,
                            format!(
                                "expected {} fields as in the header, found {}",
                                h.len(),
                                fields.len()
                            ),
                        ));
                    }
                    rows.push(Record {
                        line: line_no,
                        fields,
                    });
                }
            }
        }
        let headers = headers.ok_or_else(|| Error::csv(source, 1, None, "no header row"))?;
        Ok(Self {
            source: source.to_string(),
            headers,
            rows,
        })
    }

    /// Reads and parses a file.
    pub fn read(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// The file name used in errors.
    pub fn source(&self) -> &str {
        &self.source
    }
    /// Column names (lower-cased).
    pub fn headers(&self) -> &[String] {
        &self.headers
    }
    /// The data records.
    pub fn records(&self) -> &[Record] {
        &self.rows
    }
    /// Number of data records.
    pub fn len(&self) -> usize {
        self.rows.len()
    }
    /// Whether there are no data records.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Index of a column by exact (case-insensitive) name.
    pub fn column(&self, name: &str) -> Option<usize> {
        let name = name.to_ascii_lowercase();
        self.headers.iter().position(|h| *h == name)
    }

    /// A column parsed as finite numbers; errors name line and column.
    pub fn numbers(&self, index: usize) -> Result<Vec<f64>> {
        self.numbers_scaled(index, 1.0, false)
    }

    fn numbers_scaled(&self, index: usize, scale: f64, allow_inf: bool) -> Result<Vec<f64>> {
        let name = &self.headers[index];
        self.rows
            .iter()
            .map(|r| {
                let f = &r.fields[index];
                let v: f64 = f.parse().map_err(|_| {
                    Error::csv(&self.source, r.line, Some(name), format!("`{f}` is not a number"))
                })?;
                if v.is_nan() || (v.is_infinite() && !allow_inf) {
                    return Err(Error::csv(
                        &self.source,
                        r.line,
                        Some(name),
                        format!("`{f}` is not a finite number"),
                    ));
                }
                Ok(v * scale)
            })
            .collect()
    }

    /// Finds the column of `quantity` (named `<quantity>_<unit>`) and returns its values in
    /// SI units (m or rad), or `None` when no such column exists. `allow_inf` admits
    /// `inf` (a straight section's radius).
    pub fn quantity(&self, quantity: &str, dim: Dimension, allow_inf: bool) -> Result<Option<Vec<f64>>> {
        let prefix = format!("{}_", quantity.to_ascii_lowercase());
        let mut found = None;
        for (i, h) in self.headers.iter().enumerate() {
            if let Some(unit) = h.strip_prefix(&prefix) {
                let scale = unit_scale(dim, unit).ok_or_else(|| {
                    let allowed = match dim {
                        Dimension::Length => "m, cm, mm",
                        Dimension::Angle => "rad, deg",
                    };
                    Error::csv(
                        &self.source,
                        1,
                        Some(h),
                        format!("unknown unit `{unit}` (use one of {allowed})"),
                    )
                })?;
                if found.is_some() {
                    return Err(Error::csv(
                        &self.source,
                        1,
                        Some(h),
                        format!("more than one `{quantity}_*` column"),
                    ));
                }
                found = Some((i, scale));
            }
        }
        match found {
            None => Ok(None),
            Some((i, scale)) => self.numbers_scaled(i, scale, allow_inf).map(Some),
        }
    }

    /// Like [`Table::quantity`] but the column must exist.
    pub fn require_quantity(&self, quantity: &str, dim: Dimension, allow_inf: bool) -> Result<Vec<f64>> {
        self.quantity(quantity, dim, allow_inf)?.ok_or_else(|| {
            let units = match dim {
                Dimension::Length => "m|cm|mm",
                Dimension::Angle => "rad|deg",
            };
            Error::csv(
                &self.source,
                1,
                None,
                format!("missing column `{quantity}_<{units}>`"),
            )
        })
    }

    /// A required plain numeric column by name (e.g. `sigma1`).
    pub fn require_numbers(&self, name: &str) -> Result<Vec<f64>> {
        let i = self
            .column(name)
            .ok_or_else(|| Error::csv(&self.source, 1, None, format!("missing column `{name}`")))?;
        self.numbers(i)
    }

    /// A required column of encoder counts (e.g. `sigma1`): finite numbers of magnitude
    /// at most [`MAX_ABS_COUNT`]; errors name line and column.
    pub fn require_counts(&self, name: &str) -> Result<Vec<f64>> {
        let values = self.require_numbers(name)?;
        if let Some(k) = values.iter().position(|v| count_error(*v).is_some()) {
            let message = count_error(values[k]).unwrap_or_default();
            return Err(self.error_at(k, Some(name), message));
        }
        Ok(values)
    }

    /// An error about record `row` (0-based) and optional column, for callers.
    pub fn error_at(&self, row: usize, column: Option<&str>, message: impl Into<String>) -> Error {
        let line = self.rows.get(row).map(|r| r.line).unwrap_or(1);
        Error::csv(&self.source, line, column, message)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spreadsheet_quirks() {
        let text = "\u{feff}\"phi_deg\",Lambda_cm,sigma,extra\r\n\"90\",\"1,5\",3,x\r\n\r\n45, 2 ,4,\"say \"\"hi\"\"\"\r\n";
        let t = Table::parse(text, "t.csv").unwrap();
        assert_eq!(t.len(), 2);
        assert_eq!(t.records()[1].fields[3], "say \"hi\"");
        let phi = t.require_quantity("phi", Dimension::Angle, false).unwrap();
        assert!((phi[0] - core::f64::consts::FRAC_PI_2).abs() < 1e-15);
        let err = t
            .require_quantity("lambda", Dimension::Length, false)
            .unwrap_err()
            .to_string();
        assert_eq!(err, "t.csv:2: column `lambda_cm`: `1,5` is not a number");
        assert_eq!(t.require_numbers("sigma").unwrap(), vec![3.0, 4.0]);
    }

    #[test]
    fn errors_name_line_and_column() {
        let t = Table::parse("sigma,s_cm\n1,2\n3,nan\n", "f.csv").unwrap();
        let e = t
            .require_quantity("s", Dimension::Length, false)
            .unwrap_err()
            .to_string();
        assert_eq!(e, "f.csv:3: column `s_cm`: `nan` is not a finite number");
        let e = Table::parse("a,b\n1\n", "g.csv").unwrap_err().to_string();
        assert_eq!(e, "g.csv:2: expected 2 fields as in the header, found 1");
        let t = Table::parse("s_ft\n1\n", "h.csv").unwrap();
        let e = t.quantity("s", Dimension::Length, false).unwrap_err().to_string();
        assert!(e.contains("unknown unit `ft`"), "{e}");
        let e = Table::parse("a,\"b\n", "q.csv").unwrap_err().to_string();
        assert_eq!(e, "q.csv:1: unterminated quoted field");
    }
}
