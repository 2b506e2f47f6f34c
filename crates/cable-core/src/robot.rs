//! A calibrated cable: sections with their count models, chained base to tip.

use nalgebra::Vector3;

use crate::actuation::Actuation;
use crate::chain::{chain_backbone, chain_pose, chain_section_poses};
use crate::error::{finite, Error, Quantity};
use crate::family::{chain_tip_prediction, SectionPrediction, TipPrediction};
use crate::model::{CountModel, Coverage};
use crate::real::math;
use crate::section::Section;
use crate::shape::Arc;
use crate::tip::{arc_factors, FoldedArc, ARC_FACTORS_W_MAX};
use crate::transform::Pose;
use crate::Real;

/// The largest number of sections a [`Robot`] holds (fixed capacity, no allocation).
pub const MAX_SECTIONS: usize = 8;

/// One section with the model that maps its encoder counts to length changes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibratedSection<T: Real> {
    /// The section geometry.
    pub section: Section<T>,
    /// The count model.
    pub model: CountModel<T>,
}

impl<T: Real> CalibratedSection<T> {
    /// Compression and modeled length changes from the three counts of this section,
    /// exactly as the count model gives them (eqs. 5.11, 5.13, 5.38). The section's
    /// springs flag is not applied here: a model fitted on a section without springs
    /// predicts compression 0 because its training targets were split that way
    /// ([`Section::split_compression`]), and the shape ([`Self::arc`]) depends only on
    /// the sum, the observed length changes, whichever way a model splits them.
    pub fn actuation(&self, counts: [T; 3]) -> Result<Actuation<T>, Error> {
        self.model.evaluate(counts)
    }

    /// The shape for three counts: the count model then eqs. 5.41-5.43.
    #[inline]
    pub fn arc(&self, counts: [T; 3]) -> Result<Arc<T>, Error> {
        let a = self.model.evaluate(counts)?;
        if !(a.compression.is_finite() && a.modeled.iter().all(|l| l.is_finite())) {
            return Err(Error::NonFinite(Quantity::LengthChange));
        }
        self.section.arc_from_modeled(a.modeled, a.compression)
    }

    /// Where `counts` lie relative to the model's training data.
    pub fn coverage(&self, counts: [T; 3]) -> Coverage {
        self.model.coverage(counts)
    }

    /// The predicted observed length changes with their covariance
    /// ([`crate::family::UncertaintyStatus::Unavailable`] for models without one).
    pub fn prediction(&self, counts: [T; 3]) -> Result<SectionPrediction<T>, Error> {
        Ok(match self.model.predict(counts)? {
            Some(p) => SectionPrediction {
                section: self.section,
                observed: p.observed,
                covariance: p.covariance,
                mean_covariance: p.mean_covariance,
                status: p.status,
            },
            None => {
                let a = self.model.evaluate(counts)?;
                let c = a.compression;
                SectionPrediction::without_uncertainty(
                    &self.section,
                    [a.modeled[0] + c, a.modeled[1] + c, a.modeled[2] + c],
                )
            }
        })
    }
}

/// A calibrated multi-section cable, sections ordered base to tip, with the signed
/// inter-section rotation of eq. 5.46.
///
/// ```
/// use cable_core::nalgebra::Vector3;
/// use cable_core::{CalibratedSection, CountModel, PlanarModel, Robot, Section};
/// use cable_core::THESIS_SECTION_OFFSET_RAD;
/// // The thesis' middle and distal sections with their planar count models.
/// let middle = CalibratedSection {
///     section: Section::thesis_middle(),
///     model: CountModel::Planar(PlanarModel::thesis_middle()),
/// };
/// let distal = CalibratedSection {
///     section: Section::thesis_distal(),
///     model: CountModel::Planar(PlanarModel::thesis_distal()),
/// };
/// let robot = Robot::new(&[middle, distal], THESIS_SECTION_OFFSET_RAD)?;
/// // At zero counts both sections are straight and relaxed: 0.45 m + 0.34 m up.
/// assert!((robot.tip(&[0.0; 6])? - Vector3::new(0.0, 0.0, 0.79)).norm() < 1e-15);
/// // Bent: the tip-only path equals the full pose (eqs. 5.44-5.46 as written).
/// let counts = [120.0, 0.0, 0.0, 0.0, 80.0, 0.0];
/// let tip = robot.tip(&counts)?;
/// assert!((tip - robot.pose(&counts)?.translation).norm() < 1e-12);
/// assert!(tip.x > 0.01 && tip.z < 0.79);
/// # Ok::<(), cable_core::Error>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Robot<T: Real> {
    sections: [Option<CalibratedSection<T>>; MAX_SECTIONS],
    len: usize,
    section_offset: T,
    /// Each section's model folded for [`Robot::tip`] (`None` for the basis families).
    folded: [Option<FoldedArc<T>>; MAX_SECTIONS],
}

impl<T: Real> Robot<T> {
    /// A robot from 1 to [`MAX_SECTIONS`] sections (base to tip) and the rotation about z
    /// from one section's end frame to the next one's base frame (rad;
    /// [`crate::THESIS_SECTION_OFFSET_RAD`] for the thesis prototype).
    pub fn new(sections: &[CalibratedSection<T>], section_offset: T) -> Result<Self, Error> {
        if sections.is_empty() || sections.len() > MAX_SECTIONS {
            return Err(Error::SectionCount);
        }
        let section_offset = finite(section_offset, Quantity::SectionOffset)?;
        let mut s = [None; MAX_SECTIONS];
        for (dst, src) in s.iter_mut().zip(sections) {
            *dst = Some(*src);
        }
        let mut folded = [None; MAX_SECTIONS];
        for (j, (f, cs)) in folded.iter_mut().zip(sections).enumerate() {
            let (sin, cos) = math::sin_cos(section_offset * T::lit(j as f64));
            *f = FoldedArc::new(&cs.section, &cs.model, cos, sin);
        }
        Ok(Self {
            sections: s,
            len: sections.len(),
            section_offset,
            folded,
        })
    }

    /// Number of sections.
    #[inline]
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false: a robot has at least one section.
    #[inline]
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Number of encoder counts a configuration has: 3 per section.
    #[inline]
    pub fn count_len(&self) -> usize {
        3 * self.len
    }

    /// The inter-section rotation about z (rad).
    #[inline]
    pub fn section_offset(&self) -> T {
        self.section_offset
    }

    /// Section `j` (0 = base).
    pub fn section(&self, j: usize) -> Option<&CalibratedSection<T>> {
        self.sections.get(j).and_then(|s| s.as_ref())
    }

    /// Iterator over the sections, base to tip.
    pub fn sections(&self) -> impl Iterator<Item = &CalibratedSection<T>> {
        self.sections[..self.len].iter().flatten()
    }

    /// The shapes of all sections for one configuration. `counts` holds 3 counts per
    /// section, base to tip; the arcs are written to `out[..len]`.
    pub fn arcs(&self, counts: &[T], out: &mut [Arc<T>]) -> Result<(), Error> {
        if counts.len() != self.count_len() {
            return Err(Error::CountsLength);
        }
        if out.len() < self.len {
            return Err(Error::OutputLength);
        }
        for (j, sec) in self.sections().enumerate() {
            out[j] = sec.arc([counts[3 * j], counts[3 * j + 1], counts[3 * j + 2]])?;
        }
        Ok(())
    }

    fn arc_buffer(&self, counts: &[T]) -> Result<[Arc<T>; MAX_SECTIONS], Error> {
        let straight = Arc::straight(T::one())?;
        let mut arcs = [straight; MAX_SECTIONS];
        self.arcs(counts, &mut arcs)?;
        Ok(arcs)
    }

    /// The tip frame for one configuration (eq. 5.46).
    pub fn pose(&self, counts: &[T]) -> Result<Pose<T>, Error> {
        let arcs = self.arc_buffer(counts)?;
        Ok(chain_pose(&arcs[..self.len], self.section_offset))
    }

    /// The tip position with its covariance ([`crate::family::chain_tip_prediction`]):
    /// bounded when every section's model carries uncertainty and no undetermined
    /// direction is excited.
    pub fn tip_with_covariance(&self, counts: &[T]) -> Result<TipPrediction<T>, Error> {
        if counts.len() != self.count_len() {
            return Err(Error::CountsLength);
        }
        let at = |j: usize| [counts[3 * j], counts[3 * j + 1], counts[3 * j + 2]];
        let mut secs = self.sections();
        let first = secs.next().ok_or(Error::SectionCount)?.prediction(at(0))?;
        let mut buf = [first; MAX_SECTIONS];
        for (j, s) in secs.enumerate() {
            buf[j + 1] = s.prediction(at(j + 1))?;
        }
        chain_tip_prediction(&buf[..self.len], self.section_offset)
    }

    /// The tip position (m) for one configuration: the translation of [`Robot::pose`]
    /// (its errors too), computed without forming any frame.
    ///
    /// Each section's model is folded into three polynomials for s and the bending vector
    /// u = phi (cos theta, sin theta) with the inter-section rotation of eq. 5.46 already
    /// in the plane angle ([`FoldedArc`], built by [`Robot::new`]), so the tip is
    /// T_1 T_2(theta_2 + a) T_3(theta_3 + 2a) applied to the origin. Eq. 5.45 depends on
    /// phi only through w = |u|^2: R = I - V [u u^T, 0; 0, w] + P [0, u; -u^T, 0] and
    /// t = s (V u, P), with P = sin(phi) / phi and V = (1 - cos phi) / phi^2 from
    /// [`arc_factors`] (no square root, division or libm call) up to phi = 2 pi. Straight
    /// sections need no special case (P = 1, V = 1/2). A configuration the fast path
    /// cannot vouch for (a non-finite count, an arc length <= 0, a section bent beyond a
    /// full turn) is answered by [`Robot::pose`]; sections of the basis families go
    /// through [`CalibratedSection::arc`].
    pub fn tip(&self, counts: &[T]) -> Result<Vector3<T>, Error> {
        if counts.len() != self.count_len() {
            return Err(Error::CountsLength);
        }
        // one pass from the tip section to the base, p <- R_j p + t_j: the only work
        // carried from one section to the next is the chain update, so the out-of-order
        // core overlaps a section's polynomials with the previous one's update
        let (mut x, mut y, mut z) = (T::zero(), T::zero(), T::zero());
        for j in (0..self.len).rev() {
            let c = [counts[3 * j], counts[3 * j + 1], counts[3 * j + 2]];
            let (s, [ux, uy]) = match &self.folded[j] {
                Some(f) => f.evaluate(c),
                None => match self.basis_arc(j, c) {
                    Some(a) => a,
                    None => return self.pose(counts).map(|p| p.translation),
                },
            };
            let w = ux * ux + uy * uy;
            // NaN fails every comparison: a non-finite count lands here too
            if !(s > T::zero() && s.is_finite() && w <= T::lit(ARC_FACTORS_W_MAX)) {
                return self.pose(counts).map(|p| p.translation);
            }
            let (pp, v, cphi) = arc_factors(w);
            // R p + t = p + u (P z + V (s - u.p)) in x, y; cos(phi) z + P (s - u.p) in z
            let m = s - (ux * x + uy * y);
            let k = pp * z + v * m;
            x += ux * k;
            y += uy * k;
            z = cphi * z + pp * m;
        }
        Ok(Vector3::new(x, y, z))
    }

    /// (s, rotated u) of section `j` whose model has no [`FoldedArc`]: its arc, with the
    /// accumulated offset j a added to the plane angle; `None` where the arc is an error
    /// (which [`Robot::pose`] then reports, in the order it checks the sections).
    #[cold]
    fn basis_arc(&self, j: usize, c: [T; 3]) -> Option<(T, [T; 2])> {
        let sec = self.sections[j].as_ref()?;
        let a = sec.model.evaluate(c).ok()?;
        let arc = sec.section.arc_from_modeled(a.modeled, a.compression).ok()?;
        let s = arc.arc_length();
        let (sin, cos) = math::sin_cos(arc.plane_angle() + self.section_offset * T::lit(j as f64));
        let phi = arc.curvature() * s;
        Some((s, [phi * cos, phi * sin]))
    }

    /// Section `j`'s model folded for the tip path (`None` for the basis families), with
    /// u rotated by j times the section offset; what `cable-batch` evaluates on SIMD lanes.
    pub fn folded_arc(&self, j: usize) -> Option<&FoldedArc<T>> {
        self.folded.get(j).and_then(|f| f.as_ref())
    }

    /// The frame at the end of every section, in the base frame; `out[..len]`.
    pub fn section_poses(&self, counts: &[T], out: &mut [Pose<T>]) -> Result<(), Error> {
        let arcs = self.arc_buffer(counts)?;
        chain_section_poses(&arcs[..self.len], self.section_offset, out)
    }

    /// Backbone points for drawing: the base origin, then `k` points per section at arc
    /// fractions j/k (the last is the tip); `1 + len * k` points.
    pub fn backbone(
        &self,
        counts: &[T],
        points_per_section: usize,
        out: &mut [Vector3<T>],
    ) -> Result<(), Error> {
        let arcs = self.arc_buffer(counts)?;
        chain_backbone(&arcs[..self.len], self.section_offset, points_per_section, out)
    }
}

/// The thesis' planar two-section robot (middle and distal sections with their planar
/// count models, eq. 5.32) with the inter-section offset `offset` (rad): the robot the
/// solver's and the controller's tests run on.
#[cfg(test)]
pub(crate) fn thesis_planar_robot(offset: f64) -> Robot<f64> {
    use crate::model::{CountModel, PlanarModel};
    use crate::section::Section;
    let m = CalibratedSection {
        section: Section::thesis_middle(),
        model: CountModel::Planar(PlanarModel::thesis_middle()),
    };
    let d = CalibratedSection {
        section: Section::thesis_distal(),
        model: CountModel::Planar(PlanarModel::thesis_distal()),
    };
    Robot::new(&[m, d], offset).expect("the thesis sections make a robot")
}
