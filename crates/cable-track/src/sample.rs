//! One tip measurement and its line schema (docs/tip-tracking.md):
//! `{"t_s": 12.5, "tip_m": [x, y, z]}` with optional `"cov_m2"` (3x3, m^2) and `"frame"`.

use cable_io::tip_samples::positive_definite;
use serde_json::{Map, Value};

use crate::error::{Result, TrackError};

/// The frame name of the robot's base frame (eqs. 5.44-5.46): samples in it need no
/// registration.
pub const BASE_FRAME: &str = "base";

/// One tip measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct TipSample {
    /// The tracker's time stamp (s; any origin, increasing).
    pub t_s: f64,
    /// The measured tip position (m), in `frame`.
    pub tip_m: [f64; 3],
    /// The covariance of the measurement (m^2), symmetric positive definite.
    pub cov_m2: Option<[[f64; 3]; 3]>,
    /// The frame the position is in (`None`: the base frame, or the tracker's frame when
    /// a registration is applied).
    pub frame: Option<String>,
}

impl TipSample {
    /// The sample as one line of the schema (no newline).
    pub fn to_line(&self) -> String {
        let mut m = Map::new();
        m.insert("t_s".into(), self.t_s.into());
        m.insert("tip_m".into(), serde_json::json!(self.tip_m));
        if let Some(c) = self.cov_m2 {
            m.insert("cov_m2".into(), serde_json::json!(c));
        }
        if let Some(f) = &self.frame {
            m.insert("frame".into(), f.clone().into());
        }
        Value::Object(m).to_string()
    }
}

/// Parses one line of a tip stream. `Ok(None)` for a blank line; every other line is a
/// sample or an error naming `origin`, the line number and the field.
pub fn parse_line(origin: &str, line: usize, text: &str) -> Result<Option<TipSample>> {
    let text = text.trim();
    if text.is_empty() {
        return Ok(None);
    }
    let err = |field: &str, message: String| TrackError::Line {
        origin: origin.to_string(),
        line,
        field: field.to_string(),
        message,
    };
    let value: Value =
        serde_json::from_str(text).map_err(|e| err("line", format!("not a JSON object: {e}")))?;
    let Value::Object(obj) = value else {
        return Err(err("line", "not a JSON object".into()));
    };
    for key in obj.keys() {
        if !matches!(key.as_str(), "t_s" | "tip_m" | "cov_m2" | "frame") {
            return Err(err(
                key,
                "unknown field (the schema has t_s, tip_m, cov_m2, frame)".into(),
            ));
        }
    }
    let number = |field: &str, v: &Value| -> Result<f64> {
        match v.as_f64() {
            Some(x) if x.is_finite() => Ok(x),
            _ => Err(err(field, format!("expected a finite number, got {v}"))),
        }
    };
    let t_s = match obj.get("t_s") {
        Some(v) => number("t_s", v)?,
        None => return Err(err("t_s", "missing (the time stamp in seconds)".into())),
    };
    let triple = |field: &str, v: &Value| -> Result<[f64; 3]> {
        let Some(a) = v.as_array().filter(|a| a.len() == 3) else {
            return Err(err(field, format!("expected an array of 3 numbers, got {v}")));
        };
        let mut out = [0.0; 3];
        for (o, x) in out.iter_mut().zip(a) {
            *o = number(field, x)?;
        }
        Ok(out)
    };
    let tip_m = match obj.get("tip_m") {
        Some(v) => triple("tip_m", v)?,
        None => {
            return Err(err(
                "tip_m",
                "missing (the tip position [x, y, z] in metres)".into(),
            ))
        }
    };
    let cov_m2 = match obj.get("cov_m2") {
        None | Some(Value::Null) => None,
        Some(v) => {
            let Some(rows) = v.as_array().filter(|a| a.len() == 3) else {
                return Err(err("cov_m2", format!("expected 3 rows of 3 numbers, got {v}")));
            };
            let mut c = [[0.0; 3]; 3];
            for (r, row) in c.iter_mut().zip(rows) {
                *r = triple("cov_m2", row)?;
            }
            for i in 0..3 {
                for j in 0..i {
                    let scale = c[i][i].abs().max(c[j][j].abs()).max(f64::MIN_POSITIVE);
                    if (c[i][j] - c[j][i]).abs() > 1e-9 * scale {
                        return Err(err("cov_m2", format!("not symmetric ([{i}][{j}] != [{j}][{i}])")));
                    }
                }
            }
            if !positive_definite(&c) {
                return Err(err(
                    "cov_m2",
                    "not positive definite (a covariance the filter can weight by its inverse; \
                     leave cov_m2 out when the tracker does not know it)"
                        .into(),
                ));
            }
            Some(c)
        }
    };
    let frame = match obj.get("frame") {
        None | Some(Value::Null) => None,
        Some(Value::String(s)) if !s.is_empty() => Some(s.clone()),
        Some(v) => return Err(err("frame", format!("expected a frame name (a string), got {v}"))),
    };
    Ok(Some(TipSample {
        t_s,
        tip_m,
        cov_m2,
        frame,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sample_round_trips_through_its_line() {
        let s = TipSample {
            t_s: 1.25,
            tip_m: [0.01, -0.02, 0.7],
            cov_m2: Some([[2.5e-7, 0.0, 0.0], [0.0, 2.5e-7, 1e-8], [0.0, 1e-8, 2.5e-7]]),
            frame: Some("tracker".into()),
        };
        assert_eq!(parse_line("x", 1, &s.to_line()).unwrap(), Some(s));
        assert_eq!(parse_line("x", 1, "   ").unwrap(), None);
    }

    #[test]
    fn bad_lines_name_the_line_and_the_field() {
        let cases = [
            ("{\"t_s\": 1, \"tip_m\": [1, 2]}", "tip_m"),
            ("{\"tip_m\": [1, 2, 3]}", "t_s"),
            ("{\"t_s\": \"a\", \"tip_m\": [1, 2, 3]}", "t_s"),
            ("{\"t_s\": 1, \"tip_m\": [1, 2, 3], \"tip_mm\": 1}", "tip_mm"),
            (
                "{\"t_s\": 1, \"tip_m\": [1, 2, 3], \"cov_m2\": [[1,0,0],[0,1,0],[0,0,-1]]}",
                "cov_m2",
            ),
            (
                "{\"t_s\": 1, \"tip_m\": [1, 2, 3], \"cov_m2\": [[1,2,0],[0,1,0],[0,0,1]]}",
                "cov_m2",
            ),
            (
                "{\"t_s\": 1, \"tip_m\": [1, 2, 3], \"cov_m2\": [[1,0,0],[0,0,0],[0,0,1]]}",
                "cov_m2",
            ),
            (
                "{\"t_s\": 1, \"tip_m\": [1, 2, 3], \"cov_m2\": [[1,1,0],[1,1,0],[0,0,1]]}",
                "cov_m2",
            ),
            ("{\"t_s\": 1, \"tip_m\": [1, 2, 3], \"frame\": 3}", "frame"),
            ("[1, 2, 3]", "line"),
            ("{\"t_s\": 1, \"tip_m\": [1, 2, 3]", "line"),
        ];
        for (text, field) in cases {
            let e = parse_line("feed.jsonl", 7, text).unwrap_err();
            let msg = e.to_string();
            assert!(
                msg.starts_with(&format!("feed.jsonl: line 7: `{field}`")),
                "{text}: {msg}"
            );
        }
    }
}
