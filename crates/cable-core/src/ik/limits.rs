//! The count limits of a section: the count box and the supported activity patterns
//! (module docs of [`super`], items 1 and 2).

use crate::model::{CountDomain, CountModel};
use crate::Real;

/// The count limits of one section: a box and the supported activity patterns
/// (module docs, items 1 and 2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SectionLimits<T: Real> {
    /// Lowest count per channel (>= 0).
    pub lower: [T; 3],
    /// Highest count per channel (may be +inf).
    pub upper: [T; 3],
    /// Bit p set when pattern p is a maximal supported face: channel i may be non-zero
    /// on that face when bit i of p is set. Counts are supported when their pattern is a
    /// subset of one of these faces.
    pub faces: u8,
}

impl<T: Real> SectionLimits<T> {
    /// The limits a count model supports: for a 27-term model, the training range (cut
    /// at 0) and the maximal faces of the seen patterns; for the planar model, counts
    /// >= 0 and every pattern.
    pub fn from_model(model: &CountModel<T>) -> Self {
        match model {
            CountModel::Poly27(m) => Self::from_domain(&m.domain),
            #[cfg(feature = "families")]
            CountModel::Basis(m) => Self::from_domain(&m.domain),
            CountModel::Planar(_) => {
                let inf = T::one() / T::zero();
                Self {
                    lower: [T::zero(); 3],
                    upper: [inf; 3],
                    faces: 1 << 7,
                }
            }
        }
    }

    /// The limits of a training domain: range cut at 0 and the maximal faces of the
    /// closure of its patterns.
    pub fn from_domain(domain: &CountDomain<T>) -> Self {
        let mut lower = [T::zero(); 3];
        let mut upper = [T::zero(); 3];
        for i in 0..3 {
            lower[i] = domain.range[i][0].max(T::zero());
            upper[i] = domain.range[i][1].max(lower[i]);
        }
        Self {
            lower,
            upper,
            faces: maximal_faces(domain.patterns),
        }
    }

    /// Whether `counts` are inside the box and on a supported face.
    pub fn contains(&self, counts: [T; 3]) -> bool {
        for i in 0..3 {
            if !(counts[i] >= self.lower[i] && counts[i] <= self.upper[i]) {
                return false;
            }
        }
        let p = CountDomain::pattern(counts);
        (0..8u8).any(|f| self.faces & (1 << f) != 0 && p & !f == 0)
    }

    /// Counts clamped into the box, with the channels outside `face` set to 0.
    #[inline]
    pub(super) fn project(&self, counts: [T; 3], face: u8) -> [T; 3] {
        core::array::from_fn(|i| {
            if face & (1 << i) == 0 {
                T::zero()
            } else {
                counts[i].max(self.lower[i]).min(self.upper[i])
            }
        })
    }

    /// The scale of each channel used to normalise steps: the count range, or 100
    /// counts when unbounded or empty.
    #[inline]
    pub(super) fn scale(&self, i: usize) -> T {
        let r = self.upper[i] - self.lower[i];
        if r.is_finite() && r > T::zero() {
            r
        } else {
            T::lit(100.0)
        }
    }

    /// The face `counts` belong to: the allowed face keeping the largest sum of counts
    /// (ties: lowest pattern index), so a configuration of an unseen pattern loses its
    /// smallest counts.
    pub(super) fn face_of(&self, counts: [T; 3]) -> u8 {
        let mut best = 0u8;
        let mut best_sum = -T::one();
        for f in 0..8u8 {
            if self.faces & (1 << f) == 0 {
                continue;
            }
            let sum = (0..3)
                .filter(|&i| f & (1 << i) != 0)
                .fold(T::zero(), |a, i| a + counts[i].abs());
            if sum > best_sum {
                best = f;
                best_sum = sum;
            }
        }
        best
    }
}

/// The maximal elements of the subset-closure of the patterns whose bits are set in
/// `patterns`, as a bit set over patterns.
pub(super) fn maximal_faces(patterns: u8) -> u8 {
    let allowed = |f: u8| (0..8u8).any(|p| patterns & (1 << p) != 0 && f & !p == 0);
    let mut out = 0u8;
    for f in 0..8u8 {
        if allowed(f) && !(0..8u8).any(|g| g != f && g & f == f && allowed(g)) {
            out |= 1 << f;
        }
    }
    out
}
