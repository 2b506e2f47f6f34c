//! Chaining sections into a cable (eqs. 5.19 and 5.46).
//!
//! The frame at the end of section j is carried to the base frame of section j+1 by a
//! fixed rotation about the local z axis, R_z(offset): the thesis prototype has
//! R_z^T(2 pi / 9), i.e. `offset = -2 pi / 9` ([`crate::THESIS_SECTION_OFFSET_RAD`]).
//! The planar chain of eq. 5.19 has no offset.

use nalgebra::Vector3;

use crate::error::{Error, Quantity};
use crate::shape::Arc;
use crate::transform::{PlanarArc, Pose};
use crate::Real;

/// The tip frame of a chain of arcs, base to tip (eq. 5.46):
/// T = T_1 R_z(offset) T_2 R_z(offset) ... T_n.
pub fn chain_pose<T: Real>(arcs: &[Arc<T>], offset: T) -> Pose<T> {
    let rz = Pose::rotation_z(offset);
    let mut pose = Pose::identity();
    for (j, arc) in arcs.iter().enumerate() {
        if j > 0 {
            pose = pose.compose(&rz);
        }
        pose = pose.compose(&arc.transform());
    }
    pose
}

/// The tip position of a chain of arcs (the translation of [`chain_pose`]).
pub fn chain_tip<T: Real>(arcs: &[Arc<T>], offset: T) -> Vector3<T> {
    chain_pose(arcs, offset).translation
}

/// The frame at the end of every section in the base frame (eq. 5.46 truncated after
/// each section), written to `out[..arcs.len()]`.
pub fn chain_section_poses<T: Real>(arcs: &[Arc<T>], offset: T, out: &mut [Pose<T>]) -> Result<(), Error> {
    if out.len() < arcs.len() {
        return Err(Error::OutputLength);
    }
    let rz = Pose::rotation_z(offset);
    let mut pose = Pose::identity();
    for (j, arc) in arcs.iter().enumerate() {
        if j > 0 {
            pose = pose.compose(&rz);
        }
        pose = pose.compose(&arc.transform());
        out[j] = pose;
    }
    Ok(())
}

/// Points along the backbone for drawing: the base origin, then for each section the
/// points at arc fractions j/k, j = 1..k (so the last point is the tip). Writes
/// `1 + arcs.len() * k` points to `out`.
pub fn chain_backbone<T: Real>(
    arcs: &[Arc<T>],
    offset: T,
    points_per_section: usize,
    out: &mut [Vector3<T>],
) -> Result<(), Error> {
    if points_per_section == 0 {
        return Err(Error::OutOfDomain(Quantity::ArcFraction));
    }
    let needed = 1 + arcs.len() * points_per_section;
    if out.len() < needed {
        return Err(Error::OutputLength);
    }
    out[0] = Vector3::zeros();
    let rz = Pose::rotation_z(offset);
    let mut base = Pose::identity();
    let k = T::lit(points_per_section as f64);
    for (j, arc) in arcs.iter().enumerate() {
        if j > 0 {
            base = base.compose(&rz);
        }
        for i in 1..=points_per_section {
            let f = if i == points_per_section {
                T::one()
            } else {
                T::lit(i as f64) / k
            };
            let local = arc.transform_at(f)?;
            out[1 + j * points_per_section + i - 1] = base.transform_point(&local.translation);
        }
        base = base.compose(&arc.transform());
    }
    Ok(())
}

/// The tip frame of a planar chain (eq. 5.19): T = T_1 T_2 ... T_n with the planar HTM
/// of eq. 5.18.
pub fn planar_chain_pose<T: Real>(arcs: &[PlanarArc<T>]) -> Pose<T> {
    arcs.iter()
        .fold(Pose::identity(), |p, a| p.compose(&a.transform()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Listing D.5's closed form for the two-section planar tip (middle then distal).
    #[test]
    fn planar_chain_matches_listing_d5() {
        let (lm, pm, ld, pd) = (0.9f64, 0.4f64, 0.3f64, 0.8f64);
        let m = PlanarArc::new(1.0 / lm, lm * pm).unwrap();
        let d = PlanarArc::new(1.0 / ld, ld * pd).unwrap();
        let p = planar_chain_pose(&[m, d]).translation;
        let x = pm.cos() * ld * (1.0 - pd.cos()) + ld * pm.sin() * pd.sin() + lm * (1.0 - pm.cos());
        let y = -(pm.sin() * ld * (1.0 - pd.cos())) + ld * pm.cos() * pd.sin() + lm * pm.sin();
        assert!((p.x - x).abs() < 1e-15 && (p.y - y).abs() < 1e-15);
    }

    /// Listing D.8's expanded two-section tip, with exact cos/sin of 40 degrees in place
    /// of the listing's 0.7660/0.6428.
    #[test]
    fn spatial_chain_matches_listing_d8() {
        let (lm, pm, tm) = (0.8f64, 0.5f64, 1.1f64);
        let (ld, pd, td) = (0.4f64, 0.7f64, -2.2f64);
        let am = Arc::from_radius(lm, pm, tm).unwrap();
        let ad = Arc::from_radius(ld, pd, td).unwrap();
        let p = chain_tip(&[am, ad], crate::THESIS_SECTION_OFFSET_RAD);
        let (c40, s40) = (40f64.to_radians().cos(), 40f64.to_radians().sin());
        let (ct_m, st_m, cp_m, sp_m) = (tm.cos(), tm.sin(), pm.cos(), pm.sin());
        let (ct_d, st_d, cp_d, sp_d) = (td.cos(), td.sin(), pd.cos(), pd.sin());
        let x = ct_m * ld * sp_d * sp_m
            - ct_m * lm * (cp_m - 1.0)
            - ct_d
                * ld
                * (cp_d - 1.0)
                * (c40 * cp_m * ct_m * ct_m + c40 * st_m * st_m - s40 * ct_m * st_m * (cp_m - 1.0))
            - ld * st_d
                * (cp_d - 1.0)
                * (s40 * cp_m * ct_m * ct_m + s40 * st_m * st_m + c40 * ct_m * st_m * (cp_m - 1.0));
        let y = ld * sp_d * sp_m * st_m
            - lm * st_m * (cp_m - 1.0)
            - ld * st_d
                * (cp_d - 1.0)
                * (c40 * cp_m * st_m * st_m + c40 * ct_m * ct_m + s40 * ct_m * st_m * (cp_m - 1.0))
            + ct_d
                * ld
                * (cp_d - 1.0)
                * (s40 * cp_m * st_m * st_m + s40 * ct_m * ct_m - c40 * ct_m * st_m * (cp_m - 1.0));
        let z = lm * sp_m
            + cp_m * ld * sp_d
            + ct_d * ld * (c40 * ct_m * sp_m - s40 * sp_m * st_m) * (cp_d - 1.0)
            + ld * st_d * (s40 * ct_m * sp_m + c40 * sp_m * st_m) * (cp_d - 1.0);
        assert!((p.x - x).abs() < 1e-14, "{} {}", p.x, x);
        assert!((p.y - y).abs() < 1e-14, "{} {}", p.y, y);
        assert!((p.z - z).abs() < 1e-14, "{} {}", p.z, z);
    }

    #[test]
    fn backbone_ends_at_tip_and_starts_at_origin() {
        let a = Arc::from_radius(0.5f64, 0.6, 0.3).unwrap();
        let b = Arc::from_radius(0.3f64, 0.9, -1.0).unwrap();
        let mut pts = [Vector3::zeros(); 1 + 2 * 5];
        chain_backbone(&[a, b], -0.7, 5, &mut pts).unwrap();
        assert_eq!(pts[0], Vector3::zeros());
        let tip = chain_tip(&[a, b], -0.7);
        assert!((pts[10] - tip).norm() < 1e-15);
        assert!((pts[5] - a.tip()).norm() < 1e-15);
        let mut short = [Vector3::zeros(); 3];
        assert_eq!(
            chain_backbone(&[a, b], -0.7, 5, &mut short),
            Err(Error::OutputLength)
        );
    }
}
