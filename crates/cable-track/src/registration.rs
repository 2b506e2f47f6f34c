//! The rigid transform from a tracker's frame to the robot's base frame, fitted to paired
//! points (the same physical points measured by the tracker and known in the base
//! frame), by the SVD method of Kabsch and Horn; the file that stores it.
//!
//! With the centroids a0 and b0 of the tracker points a_i and base points b_i and the
//! cross-covariance H = sum (a_i - a0)(b_i - b0)^T = U S V^T, the rotation minimising
//! sum |R a_i + t - b_i|^2 is R = V diag(1, 1, d) U^T with d = sign det(V U^T) (a proper
//! rotation, never a reflection), and t = b0 - R a0.

use std::path::Path;

use cable_io::table::Table;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Result, TrackError};
use crate::sample::BASE_FRAME;

/// The version of the registration file this build writes and reads.
pub const REGISTRATION_VERSION: u32 = 1;

/// The default name of the tracker's frame.
pub const TRACKER_FRAME: &str = "tracker";

/// A rigid transform p_base = R p_tracker + t, with the residual of its fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Registration {
    /// File version ([`REGISTRATION_VERSION`]).
    pub version: u32,
    /// The frame the transform maps from (the tracker's; samples with this `frame`, or
    /// none, are transformed).
    pub from_frame: String,
    /// The frame it maps to: always `base`.
    pub to_frame: String,
    /// R, row by row.
    pub rotation: [[f64; 3]; 3],
    /// t (m).
    pub translation_m: [f64; 3],
    /// RMS distance of the transformed tracker points from their base points (m).
    pub rms_residual_m: f64,
    /// The largest such distance (m).
    pub max_residual_m: f64,
    /// Number of point pairs fitted.
    pub points: usize,
}

impl Registration {
    /// The identity from `from_frame` (residual 0, no points).
    pub fn identity(from_frame: &str) -> Self {
        Self {
            version: REGISTRATION_VERSION,
            from_frame: from_frame.into(),
            to_frame: BASE_FRAME.into(),
            rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            translation_m: [0.0; 3],
            rms_residual_m: 0.0,
            max_residual_m: 0.0,
            points: 0,
        }
    }

    /// R as a matrix.
    pub fn rotation_matrix(&self) -> Matrix3<f64> {
        let r = &self.rotation;
        Matrix3::new(
            r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
        )
    }

    /// A tracker point in the base frame.
    pub fn apply(&self, p: [f64; 3]) -> [f64; 3] {
        let v = self.rotation_matrix() * Vector3::from(p) + Vector3::from(self.translation_m);
        [v.x, v.y, v.z]
    }

    /// A tracker covariance in the base frame, R C R^T.
    pub fn apply_covariance(&self, c: [[f64; 3]; 3]) -> [[f64; 3]; 3] {
        let r = self.rotation_matrix();
        let m = Matrix3::from_fn(|i, j| c[i][j]);
        let out = r * m * r.transpose();
        let mut o = [[0.0; 3]; 3];
        for (i, row) in o.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = out[(i, j)];
            }
        }
        o
    }

    /// Reads a registration file, checking that R is a rotation.
    pub fn load(path: &Path) -> Result<Self> {
        let origin = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(TrackError::io(origin.clone()))?;
        let reg: Registration = serde_json::from_str(&text).map_err(|e| TrackError::Registration {
            origin: origin.clone(),
            message: format!("not a registration file: {e}"),
        })?;
        let bad = |message: String| TrackError::Registration {
            origin: origin.clone(),
            message,
        };
        if reg.version != REGISTRATION_VERSION {
            return Err(bad(format!(
                "version {} (this build reads version {REGISTRATION_VERSION})",
                reg.version
            )));
        }
        if reg.to_frame != BASE_FRAME {
            return Err(bad(format!("to_frame is `{}`, not `{BASE_FRAME}`", reg.to_frame)));
        }
        let r = reg.rotation_matrix();
        let orth = (r.transpose() * r - Matrix3::identity()).abs().max();
        if !(orth < 1e-6 && (r.determinant() - 1.0).abs() < 1e-6) {
            return Err(bad(format!(
                "rotation is not a rotation matrix (|R^T R - I| = {orth:.1e}, det R = {:.6})",
                r.determinant()
            )));
        }
        if !reg.translation_m.iter().all(|t| t.is_finite()) {
            return Err(bad("translation_m is not finite".into()));
        }
        Ok(reg)
    }

    /// Writes the file whole (cable-io's [`cable_io::output_file`]: a temporary file
    /// beside the target, renamed over it).
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).expect("a registration serialises") + "\n";
        Ok(cable_io::output_file::write_whole(path, text.as_bytes())?)
    }
}

/// One pair: the same point in the tracker's frame and in the base frame (m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointPair {
    /// Measured by the tracker.
    pub tracker_m: [f64; 3],
    /// Known in the base frame.
    pub base_m: [f64; 3],
}

/// Fits the rigid transform (module docs) to at least three pairs whose points are not
/// all on one line.
pub fn fit(pairs: &[PointPair], from_frame: &str) -> Result<Registration> {
    let bad = |message: String| TrackError::Registration {
        origin: "points".into(),
        message,
    };
    if pairs.len() < 3 {
        return Err(bad(format!(
            "{} point pair(s): a rigid transform needs at least 3 not on one line",
            pairs.len()
        )));
    }
    for (i, p) in pairs.iter().enumerate() {
        if !p.tracker_m.iter().chain(&p.base_m).all(|v| v.is_finite()) {
            return Err(bad(format!("pair {} has a non-finite coordinate", i + 1)));
        }
    }
    let n = pairs.len() as f64;
    let a0 = pairs
        .iter()
        .map(|p| Vector3::from(p.tracker_m))
        .sum::<Vector3<f64>>()
        / n;
    let b0 = pairs
        .iter()
        .map(|p| Vector3::from(p.base_m))
        .sum::<Vector3<f64>>()
        / n;
    let mut h = Matrix3::zeros();
    let mut spread: f64 = 0.0;
    for p in pairs {
        let a = Vector3::from(p.tracker_m) - a0;
        let b = Vector3::from(p.base_m) - b0;
        h += a * b.transpose();
        spread = spread.max(a.norm());
    }
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(bad("the SVD of the cross-covariance failed".into()));
    };
    let mut s = svd.singular_values.as_slice().to_vec();
    s.sort_by(|x, y| y.total_cmp(x));
    if !(spread > 0.0 && s[1] > 1e-9 * s[0].max(f64::MIN_POSITIVE) && s[0] > 0.0) {
        return Err(bad(
            "the points are all on one line (or in one place): the rotation about that line is undetermined"
                .into(),
        ));
    }
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant().signum();
    let r = v * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * u.transpose();
    let t = b0 - r * a0;
    let mut sum2 = 0.0;
    let mut max: f64 = 0.0;
    for p in pairs {
        let e = (r * Vector3::from(p.tracker_m) + t - Vector3::from(p.base_m)).norm();
        sum2 += e * e;
        max = max.max(e);
    }
    let mut rotation = [[0.0; 3]; 3];
    for (i, row) in rotation.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x = r[(i, j)];
        }
    }
    Ok(Registration {
        version: REGISTRATION_VERSION,
        from_frame: from_frame.into(),
        to_frame: BASE_FRAME.into(),
        rotation,
        translation_m: [t.x, t.y, t.z],
        rms_residual_m: (sum2 / n).sqrt(),
        max_residual_m: max,
        points: pairs.len(),
    })
}

/// The columns of a point-pair file, in order.
pub const PAIR_COLUMNS: [&str; 6] = [
    "tracker_x_m",
    "tracker_y_m",
    "tracker_z_m",
    "base_x_m",
    "base_y_m",
    "base_z_m",
];

/// Reads point pairs from CSV text with the header [`PAIR_COLUMNS`] (in any order, names
/// case-insensitive; other columns are ignored) with cable-io's table reader: errors name
/// `origin`, the line and the column.
pub fn parse_pairs(origin: &str, text: &str) -> Result<Vec<PointPair>> {
    let table = Table::parse(text, origin)?;
    let v = PAIR_COLUMNS
        .iter()
        .map(|c| table.require_numbers(c))
        .collect::<cable_io::Result<Vec<_>>>()?;
    Ok((0..table.len())
        .map(|i| PointPair {
            tracker_m: [v[0][i], v[1][i], v[2][i]],
            base_m: [v[3][i], v[4][i], v[5][i]],
        })
        .collect())
}

/// Reads a point-pair file ([`parse_pairs`]).
pub fn read_pairs(path: &Path) -> Result<Vec<PointPair>> {
    let origin = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| cable_io::Error::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_pairs(&origin, &text)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, Unit};

    #[test]
    fn fit_recovers_a_known_transform_exactly_without_noise() {
        let r = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(0.3, -1.0, 0.5)), 2.1);
        let t = Vector3::new(0.1, -0.25, 0.8);
        let pts = [
            [0.0, 0.0, 0.0],
            [0.1, 0.0, 0.02],
            [0.0, 0.2, -0.05],
            [0.03, 0.04, 0.3],
            [-0.1, 0.05, 0.1],
        ];
        let pairs: Vec<PointPair> = pts
            .iter()
            .map(|&p| {
                let b = r * Vector3::from(p) + t;
                PointPair {
                    tracker_m: p,
                    base_m: [b.x, b.y, b.z],
                }
            })
            .collect();
        let reg = fit(&pairs, TRACKER_FRAME).unwrap();
        assert!((reg.rotation_matrix() - r.matrix()).abs().max() < 1e-12);
        assert!((Vector3::from(reg.translation_m) - t).norm() < 1e-12);
        assert!(reg.rms_residual_m < 1e-12);
    }

    #[test]
    fn collinear_or_too_few_points_are_refused() {
        let line: Vec<PointPair> = (0..5)
            .map(|i| {
                let x = i as f64 * 0.1;
                PointPair {
                    tracker_m: [x, 2.0 * x, 0.0],
                    base_m: [x, 2.0 * x, 0.0],
                }
            })
            .collect();
        assert!(fit(&line, "t").unwrap_err().to_string().contains("one line"));
        assert!(fit(&line[..2], "t")
            .unwrap_err()
            .to_string()
            .contains("at least 3"));
    }

    #[test]
    fn pair_files_name_the_bad_cell() {
        let text =
            "tracker_x_m,tracker_y_m,tracker_z_m,base_x_m,base_y_m,base_z_m\n1,2,3,4,5,6\n1,2,x,4,5,6\n";
        let e = parse_pairs("p.csv", text).unwrap_err().to_string();
        assert_eq!(e, "p.csv:3: column `tracker_z_m`: `x` is not a number");
        let e = parse_pairs("p.csv", "tracker_x_m,tracker_y_m\n1,2\n")
            .unwrap_err()
            .to_string();
        assert_eq!(e, "p.csv:1: missing column `tracker_z_m`");
        let ok = parse_pairs("p.csv", &text.replace(",x,", ",3,")).unwrap();
        assert_eq!(ok.len(), 2);
    }
}
