//! One section's batches: shapes from tendon length changes (eqs. 5.1-5.6) and back
//! (eqs. 5.20-5.22), frames of measured shapes chained by eq. 5.46, and the compression
//! split (eqs. 5.23-5.25).

use cable_core::{chain_section_poses, Arc, Error, Pose, Quantity, Section, MAX_SECTIONS};

use crate::error::{check_len, BatchError, Result};
use crate::kernel::write_pose;
use crate::robot::arc_buffer;

/// Output columns of a shape batch, each of the same length.
#[derive(Debug)]
pub struct ShapeColumns<'a> {
    /// Curvature kappa (1/m), 0 when straight.
    pub curvature: &'a mut [f64],
    /// Bending angle phi (rad), >= 0.
    pub phi: &'a mut [f64],
    /// Bending-plane angle theta (rad) in (-pi, pi], 0 when straight.
    pub theta: &'a mut [f64],
    /// Arc length s (m).
    pub arc_length: &'a mut [f64],
    /// Radius of curvature lambda (m), +inf when straight.
    pub radius: &'a mut [f64],
}

impl ShapeColumns<'_> {
    pub(crate) fn check(&self, n: usize) -> Result<()> {
        check_len("curvature", self.curvature.len(), n)?;
        check_len("phi", self.phi.len(), n)?;
        check_len("theta", self.theta.len(), n)?;
        check_len("arc_length", self.arc_length.len(), n)?;
        check_len("radius", self.radius.len(), n)
    }

    #[inline]
    pub(crate) fn write(&mut self, i: usize, arc: &Arc<f64>) {
        self.curvature[i] = arc.curvature();
        self.phi[i] = arc.bending_angle();
        self.theta[i] = arc.plane_angle();
        self.arc_length[i] = arc.arc_length();
        self.radius[i] = arc.radius();
    }
}

/// Shapes from observed tendon length changes (`compression = None`) or from modeled
/// changes plus compression (eqs. 5.1-5.6). `lengths` is `3 N`, `compression` `N`.
/// Rows outside the physical domain of a section shape
/// ([`Section::check_physical`]: lambda >= r, |l_i| <= L0, s > 0) are refused.
pub fn shapes_from_lengths(
    section: &Section<f64>,
    lengths: &[f64],
    compression: Option<&[f64]>,
    mut out: ShapeColumns<'_>,
) -> Result<()> {
    let n = lengths.len() / 3;
    check_len("lengths", lengths.len(), 3 * n)?;
    if let Some(c) = compression {
        check_len("compression", c.len(), n)?;
    }
    out.check(n)?;
    for (i, l) in lengths.chunks_exact(3).enumerate() {
        let l = [l[0], l[1], l[2]];
        let observed = match compression {
            None => Ok(l),
            Some(c) => finite_compression(c[i]).map(|c| l.map(|l| l + c)),
        };
        let arc = observed
            .and_then(|o| section.physical_arc(o))
            .map_err(|e| BatchError::row(i, e))?;
        out.write(i, &arc);
    }
    Ok(())
}

fn finite_compression(c: f64) -> core::result::Result<f64, Error> {
    if c.is_finite() {
        Ok(c)
    } else {
        Err(Error::NonFinite(Quantity::Compression))
    }
}

/// The arc of a row given as bending angle phi (rad, >= 0), plane angle theta (rad) and
/// arc length s (m, > 0).
fn arc_from_phi(phi: f64, theta: f64, s: f64) -> core::result::Result<Arc<f64>, Error> {
    if !phi.is_finite() {
        return Err(Error::NonFinite(Quantity::BendingAngle));
    }
    if phi < 0.0 {
        return Err(Error::Negative(Quantity::BendingAngle));
    }
    if !theta.is_finite() {
        return Err(Error::NonFinite(Quantity::PlaneAngle));
    }
    let (st, ct) = theta.sin_cos();
    Arc::from_bending_vector(phi * ct, phi * st, s)
}

/// Observed tendon length changes of shapes (eqs. 5.20-5.22): `phi`, `theta`,
/// `arc_length` are `N` each, `out` is `3 N`. Shapes outside the physical domain
/// ([`Section::check_physical`]) are refused with their row.
pub fn lengths_from_shapes(
    section: &Section<f64>,
    phi: &[f64],
    theta: &[f64],
    arc_length: &[f64],
    out: &mut [f64],
) -> Result<()> {
    let n = phi.len();
    check_len("theta", theta.len(), n)?;
    check_len("arc_length", arc_length.len(), n)?;
    check_len("out", out.len(), 3 * n)?;
    for (i, o) in out.chunks_exact_mut(3).enumerate() {
        let arc = arc_from_phi(phi[i], theta[i], arc_length[i]).map_err(|e| BatchError::row(i, e))?;
        o.copy_from_slice(
            &section
                .physical_lengths(&arc)
                .map_err(|e| BatchError::row(i, e))?,
        );
    }
    Ok(())
}

/// Frames at the end of each section for measured (or any) shapes chained by eq. 5.46:
/// `phi`, `theta`, `arc_length` are `S N` (index `i S + j`, sections base to tip),
/// `out` is `16 S N`.
pub fn shape_poses(
    sections: usize,
    phi: &[f64],
    theta: &[f64],
    arc_length: &[f64],
    section_offset: f64,
    out: &mut [f64],
) -> Result<()> {
    if !(1..=MAX_SECTIONS).contains(&sections) {
        return Err(BatchError::Argument(Error::SectionCount));
    }
    if !section_offset.is_finite() {
        return Err(BatchError::Argument(Error::NonFinite(Quantity::SectionOffset)));
    }
    let n = phi.len() / sections;
    check_len("phi", phi.len(), sections * n)?;
    check_len("theta", theta.len(), sections * n)?;
    check_len("arc_length", arc_length.len(), sections * n)?;
    check_len("out", out.len(), 16 * sections * n)?;
    let mut arcs = arc_buffer();
    let mut poses = [Pose::identity(); MAX_SECTIONS];
    for (i, o) in out.chunks_exact_mut(16 * sections).enumerate() {
        for j in 0..sections {
            let k = i * sections + j;
            arcs[j] = arc_from_phi(phi[k], theta[k], arc_length[k]).map_err(|error| BatchError::Row {
                row: i,
                section: (sections > 1).then_some(j),
                error,
            })?;
        }
        chain_section_poses(&arcs[..sections], section_offset, &mut poses).map_err(BatchError::Argument)?;
        for (p, o) in poses[..sections].iter().zip(o.chunks_exact_mut(16)) {
            write_pose(p, o);
        }
    }
    Ok(())
}

/// Splits observed changes (`3 N`) into compression (`N`) and modeled changes (`3 N`),
/// eqs. 5.23-5.25. The section only says whether it has springs.
pub fn split_compression(
    section: &Section<f64>,
    observed: &[f64],
    compression: &mut [f64],
    modeled: &mut [f64],
) -> Result<()> {
    let n = observed.len() / 3;
    check_len("observed", observed.len(), 3 * n)?;
    check_len("compression", compression.len(), n)?;
    check_len("modeled", modeled.len(), 3 * n)?;
    for (i, (l, m)) in observed
        .chunks_exact(3)
        .zip(modeled.chunks_exact_mut(3))
        .enumerate()
    {
        let a = section
            .split_compression([l[0], l[1], l[2]])
            .map_err(|e| BatchError::row(i, e))?;
        compression[i] = a.compression;
        m.copy_from_slice(&a.modeled);
    }
    Ok(())
}
