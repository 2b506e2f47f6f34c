//! A calibrated cable: sections with their count models, chained base to tip.

use nalgebra::Vector3;

use crate::actuation::Actuation;
use crate::chain::{chain_backbone, chain_pose, chain_section_poses};
use crate::error::{finite, Error, Quantity};
use crate::model::{CountModel, Coverage};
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
}

/// A calibrated multi-section cable, sections ordered base to tip, with the signed
/// inter-section rotation of eq. 5.46.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Robot<T: Real> {
    sections: [Option<CalibratedSection<T>>; MAX_SECTIONS],
    len: usize,
    section_offset: T,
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
        Ok(Self {
            sections: s,
            len: sections.len(),
            section_offset,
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

    /// The tip position (m) for one configuration.
    pub fn tip(&self, counts: &[T]) -> Result<Vector3<T>, Error> {
        Ok(self.pose(counts)?.translation)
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
