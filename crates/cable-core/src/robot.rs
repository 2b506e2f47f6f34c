//! A calibrated cable: sections with their count models, chained base to tip.

use nalgebra::Vector3;

use crate::actuation::Actuation;
use crate::chain::{chain_backbone, chain_pose, chain_section_poses};
use crate::error::{finite, Error, Quantity};
use crate::family::{chain_tip_prediction, SectionPrediction, TipPrediction};
use crate::model::{CountModel, Coverage};
use crate::real::{math, sinc};
use crate::section::Section;
use crate::shape::Arc;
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
    /// Compression and modeled length changes from the three counts of this section.
    /// A section without springs does not compress: the model's compression is folded
    /// into the length changes so the observed changes are unchanged.
    pub fn actuation(&self, counts: [T; 3]) -> Result<Actuation<T>, Error> {
        let a = self.model.evaluate(counts)?;
        Ok(a)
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
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Robot<T: Real> {
    sections: [Option<CalibratedSection<T>>; MAX_SECTIONS],
    len: usize,
    section_offset: T,
    /// cos and sin of j * section_offset, for folding the offset into plane angles.
    offset_cs: [(T, T); MAX_SECTIONS],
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
        let mut offset_cs = [(T::one(), T::zero()); MAX_SECTIONS];
        for (j, cs) in offset_cs.iter_mut().enumerate() {
            let (sn, c) = math::sin_cos(section_offset * T::lit(j as f64));
            *cs = (c, sn);
        }
        Ok(Self {
            sections: s,
            len: sections.len(),
            section_offset,
            offset_cs,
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

    /// The tip position (m) for one configuration: the translation of [`Robot::pose`],
    /// computed without forming any frame but the sections' own.
    ///
    /// The plane angle is never formed (cos and sin of theta come from the bending vector
    /// directly, both 0 when straight), and the inter-section rotation of eq. 5.46 is
    /// folded into the next section's plane angle, R_z(a) T(theta) = T(theta + a) R_z(a),
    /// so the tip is T_1 T_2(theta_2 + a) T_3(theta_3 + 2a) applied to the origin.
    pub fn tip(&self, counts: &[T]) -> Result<Vector3<T>, Error> {
        if counts.len() != self.count_len() {
            return Err(Error::CountsLength);
        }
        let mut p = Vector3::zeros();
        for j in (0..self.len).rev() {
            let sec = self.sections[j].as_ref().ok_or(Error::SectionCount)?;
            let c = [counts[3 * j], counts[3 * j + 1], counts[3 * j + 2]];
            let a = sec.model.evaluate(c)?;
            if !(a.compression.is_finite() && a.modeled.iter().all(|l| l.is_finite())) {
                return Err(Error::NonFinite(Quantity::LengthChange));
            }
            let o = [
                a.modeled[0] + a.compression,
                a.modeled[1] + a.compression,
                a.modeled[2] + a.compression,
            ];
            let inv = sec.section.inverse_layout();
            let s = sec.section.length() + inv[0][0] * o[0] + inv[0][1] * o[1] + inv[0][2] * o[2];
            if !(s > T::zero()) {
                return Err(Error::NonPositiveArcLength);
            }
            let (d2, d3) = (o[1] - o[0], o[2] - o[0]);
            let ux = inv[1][1] * d2 + inv[1][2] * d3;
            let uy = inv[2][1] * d2 + inv[2][2] * d3;
            // |u| is a bending angle: far from overflow, so no need for hypot's care
            let phi = math::sqrt(ux * ux + uy * uy);
            let (ct0, st0) = if phi > T::zero() {
                (ux / phi, uy / phi)
            } else {
                (T::zero(), T::zero())
            };
            let (co, so) = self.offset_cs[j];
            let (ct, st) = (ct0 * co - st0 * so, st0 * co + ct0 * so);
            // eq. 5.45 in half-angle form (as `Arc::transform`)
            let h = phi / T::lit(2.0);
            let (sh, ch) = math::sin_cos(h);
            let sinc_h = sinc(h);
            let (sp, vers) = (T::lit(2.0) * sh * ch, T::lit(2.0) * sh * sh);
            let g = sh * sinc_h;
            let (vc, vs) = (vers * ct, vers * st);
            let (x, y, z) = (p.x, p.y, p.z);
            p = Vector3::new(
                (T::one() - vc * ct) * x - vc * st * y + ct * sp * z + s * g * ct,
                -vc * st * x + (T::one() - vs * st) * y + st * sp * z + s * g * st,
                -ct * sp * x - st * sp * y + (T::one() - vers) * z + s * sinc_h * ch,
            );
        }
        Ok(p)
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
