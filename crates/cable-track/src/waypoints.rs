//! The path file of `cable-cli trace`: CSV with the columns `t_s,x_m,y_m,z_m` (base
//! frame), and the rows it writes.

use crate::error::{Result, TrackError};

/// One waypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    /// Its time on the path (s).
    pub t_s: f64,
    /// The tip target (m, base frame).
    pub tip_m: [f64; 3],
}

/// The columns of a path file.
pub const PATH_COLUMNS: [&str; 4] = ["t_s", "x_m", "y_m", "z_m"];

/// The header of the rows `trace` writes.
pub const TRACE_HEADER: &str =
    "t_s,x_m,y_m,z_m,reached,iterations,error_m,tip_measured_x_m,tip_measured_y_m,tip_measured_z_m";

/// Parses a path file (the columns in any order, others ignored; times non-decreasing).
/// Errors name `origin`, the line and the column.
pub fn parse_path(origin: &str, text: &str) -> Result<Vec<Waypoint>> {
    let bad = |line: usize, message: String| TrackError::Input(format!("{origin}: line {line}: {message}"));
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let Some((h, header)) = lines.next() else {
        return Err(bad(1, "empty: expected the header t_s,x_m,y_m,z_m".into()));
    };
    let names: Vec<&str> = header.split(',').map(str::trim).collect();
    let mut index = [0usize; 4];
    for (k, col) in PATH_COLUMNS.iter().enumerate() {
        index[k] = names
            .iter()
            .position(|n| n == col)
            .ok_or_else(|| bad(h + 1, format!("missing column `{col}`")))?;
    }
    let mut out: Vec<Waypoint> = Vec::new();
    for (i, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        let mut v = [0.0; 4];
        for (k, col) in PATH_COLUMNS.iter().enumerate() {
            let cell = cells
                .get(index[k])
                .ok_or_else(|| bad(i + 1, format!("column `{col}` is missing")))?;
            v[k] = cell
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| bad(i + 1, format!("column `{col}`: `{cell}` is not a finite number")))?;
        }
        if let Some(prev) = out.last() {
            if v[0] < prev.t_s {
                return Err(bad(
                    i + 1,
                    format!(
                        "column `t_s`: {} is before the previous waypoint's {}",
                        v[0], prev.t_s
                    ),
                ));
            }
        }
        out.push(Waypoint {
            t_s: v[0],
            tip_m: [v[1], v[2], v[3]],
        });
    }
    if out.is_empty() {
        return Err(bad(h + 1, "no waypoints after the header".into()));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_parse_and_bad_cells_are_named() {
        let ok = parse_path("p.csv", "t_s,x_m,y_m,z_m\n0,0.01,0,0.7\n1,0.02,0,0.7\n").unwrap();
        assert_eq!(ok.len(), 2);
        assert_eq!(ok[1].tip_m, [0.02, 0.0, 0.7]);
        let e = parse_path("p.csv", "t_s,x_m,y_m,z_m\n0,0.01,0,0.7\n1,0.02,nan,0.7\n").unwrap_err();
        assert!(e.to_string().contains("p.csv: line 3: column `y_m`"), "{e}");
        let e = parse_path("p.csv", "t_s,x_m,y_m\n").unwrap_err();
        assert!(e.to_string().contains("`z_m`"), "{e}");
        let e = parse_path("p.csv", "t_s,x_m,y_m,z_m\n1,0,0,0.7\n0,0,0,0.7\n").unwrap_err();
        assert!(e.to_string().contains("before"), "{e}");
    }
}
