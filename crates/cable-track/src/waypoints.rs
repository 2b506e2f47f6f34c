//! The path file of `cable-cli trace`: CSV with the columns `t_s,x_m,y_m,z_m` (base
//! frame), and the rows it writes.

use std::path::Path;

use cable_io::table::Table;

use crate::error::Result;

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

/// Parses a path file (the columns in any order, names case-insensitive, others
/// ignored; times non-decreasing) with cable-io's table reader, so its errors name
/// `origin`, the line and the column as every CSV reader of the workspace does.
pub fn parse_path(origin: &str, text: &str) -> Result<Vec<Waypoint>> {
    let table = Table::parse(text, origin)?;
    let columns = PATH_COLUMNS
        .iter()
        .map(|c| table.require_numbers(c))
        .collect::<cable_io::Result<Vec<_>>>()?;
    if table.is_empty() {
        return Err(table
            .error_at(usize::MAX, None, "no waypoints after the header")
            .into());
    }
    let mut out: Vec<Waypoint> = Vec::with_capacity(table.len());
    for i in 0..table.len() {
        let t_s = columns[0][i];
        if let Some(prev) = out.last() {
            if t_s < prev.t_s {
                return Err(table
                    .error_at(
                        i,
                        Some("t_s"),
                        format!("{t_s} is before the previous waypoint's {}", prev.t_s),
                    )
                    .into());
            }
        }
        out.push(Waypoint {
            t_s,
            tip_m: [columns[1][i], columns[2][i], columns[3][i]],
        });
    }
    Ok(out)
}

/// Reads a path file ([`parse_path`]).
pub fn read_path(path: &Path) -> Result<Vec<Waypoint>> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| cable_io::Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_path(&origin, &text)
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
        assert_eq!(
            e.to_string(),
            "p.csv:3: column `y_m`: `nan` is not a finite number"
        );
        let e = parse_path("p.csv", "t_s,x_m,y_m\n0,0,0\n").unwrap_err();
        assert_eq!(e.to_string(), "p.csv:1: missing column `z_m`");
        let e = parse_path("p.csv", "t_s,x_m,y_m,z_m\n1,0,0,0.7\n0,0,0,0.7\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "p.csv:3: column `t_s`: 0 is before the previous waypoint's 1"
        );
        let e = parse_path("p.csv", "t_s,x_m,y_m,z_m\n1,0,0\n").unwrap_err();
        assert_eq!(
            e.to_string(),
            "p.csv:2: expected 4 fields as in the header, found 3"
        );
        let e = parse_path("p.csv", "t_s,x_m,y_m,z_m\n").unwrap_err();
        assert!(e.to_string().contains("no waypoints"), "{e}");
        // the columns in any order, names in any case, other columns ignored
        let ok = parse_path("p.csv", "note,Z_M,y_m,x_m,t_s\na,0.7,0.01,0.02,3\n").unwrap();
        assert_eq!(
            ok,
            vec![Waypoint {
                t_s: 3.0,
                tip_m: [0.02, 0.01, 0.7]
            }]
        );
    }
}
