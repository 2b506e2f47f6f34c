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
    /// The plane angle is never formed, and the inter-section rotation of eq. 5.46 is
    /// folded into the next section's plane angle, R_z(a) T(theta) = T(theta + a) R_z(a),
    /// so the tip is T_1 T_2(theta_2 + a) T_3(theta_3 + 2a) applied to the origin. With
    /// the bending vector u = phi (cos theta, sin theta) (eqs. 5.2-5.6), eq. 5.45 depends
    /// on phi only through w = |u|^2: R = I - V [u u^T, 0; 0, w] + P [0, u; -u^T, 0] and
    /// t = s (V u, P), with P = sin(phi) / phi and V = (1 - cos phi) / phi^2 from a
    /// polynomial in w (no square root, division or libm call; within 5e-16 of libm, see
    /// `tip_arc_factors`) up to phi = 2 pi, and from libm beyond. Straight sections need
    /// no special case (P = 1, V = 1/2). 27-term models (eq. 5.38) are evaluated by nested
    /// Horner over the tensor-product quadratic.
    pub fn tip(&self, counts: &[T]) -> Result<Vector3<T>, Error> {
        if counts.len() != self.count_len() {
            return Err(Error::CountsLength);
        }
        // three passes, so the independent work of the sections can overlap: the arcs
        // (s, rotated u, w), the factors of eq. 5.45, then the chain
        let mut arcs = [[T::zero(); 4]; MAX_SECTIONS];
        for j in (0..self.len).rev() {
            let sec = self.sections[j].as_ref().ok_or(Error::SectionCount)?;
            let c = [counts[3 * j], counts[3 * j + 1], counts[3 * j + 2]];
            let a = match &sec.model {
                CountModel::Poly27(m) => {
                    for v in c {
                        finite(v, Quantity::Count)?;
                    }
                    let y = poly27_horner(&m.coefficients, c);
                    Actuation {
                        compression: y[0],
                        modeled: [y[1], y[2], y[3]],
                    }
                }
                model => model.evaluate(c)?,
            };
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
            let ux0 = inv[1][1] * d2 + inv[1][2] * d3;
            let uy0 = inv[2][1] * d2 + inv[2][2] * d3;
            // the offset folded into theta: u rotated by j a
            let (co, so) = self.offset_cs[j];
            arcs[j] = [s, ux0 * co - uy0 * so, uy0 * co + ux0 * so, T::zero()];
        }
        let mut factors = [(T::zero(), T::zero(), T::zero()); MAX_SECTIONS];
        for (f, a) in factors.iter_mut().zip(&arcs).take(self.len) {
            let w = a[1] * a[1] + a[2] * a[2];
            *f = if w <= T::lit(TIP_W_MAX) {
                tip_arc_factors(w)
            } else {
                let phi = math::sqrt(w);
                let cp = math::cos(phi);
                (sinc(phi), (T::one() - cp) / w, cp)
            };
        }
        let (mut x, mut y, mut z) = (T::zero(), T::zero(), T::zero());
        for j in (0..self.len).rev() {
            let ([s, ux, uy, _], (pp, v, cphi)) = (arcs[j], factors[j]);
            // R p + t = p + u (P z + V (s - u.p)) in x, y; cos(phi) z + P (s - u.p) in z
            let m = s - (ux * x + uy * y);
            let k = pp * z + v * m;
            x += ux * k;
            y += uy * k;
            z = cphi * z + pp * m;
        }
        Ok(Vector3::new(x, y, z))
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

/// w = phi^2 up to which [`Robot::tip`] uses [`tip_arc_factors`]: phi <= 2 pi.
const TIP_W_MAX: f64 = 4.0 * core::f64::consts::PI * core::f64::consts::PI;

// Minimax coefficients of sin and cos on [-pi/4, pi/4] (Cephes `sin.c`).
#[allow(clippy::excessive_precision)]
const TIP_SIN: [f64; 6] = [
    1.589_623_015_765_465_680_60e-10,
    -2.505_074_776_285_780_728_66e-8,
    2.755_731_362_138_572_452_13e-6,
    -1.984_126_982_958_953_859_96e-4,
    8.333_333_333_322_118_588_78e-3,
    -1.666_666_666_666_663_072_95e-1,
];
#[allow(clippy::excessive_precision)]
const TIP_COS: [f64; 6] = [
    -1.135_853_652_138_768_173_00e-11,
    2.087_570_084_197_473_167_78e-9,
    -2.755_731_417_929_673_881_12e-7,
    2.480_158_728_885_170_453_48e-5,
    -1.388_888_888_887_305_641_16e-3,
    4.166_666_666_666_659_292_18e-2,
];

/// The factors of eq. 5.45 from w = phi^2, phi in [0, 2 pi]: (P, V, cos phi) with
/// P = sin(phi) / phi and V = (1 - cos phi) / phi^2. sin(r) / r and cos(r) at r = phi / 8
/// come from the Cephes polynomials in r^2 = w / 64, then two double-angle steps give
/// h = phi / 2: P = sinc(h) cos(h), V = sinc(h)^2 / 2, cos phi = 1 - V w. In f64 within
/// 5e-16 (P, V) and 2e-15 (cos phi) of libm (tested); the same as `cable-batch`'s
/// `arc_factors`.
#[inline]
fn tip_arc_factors<T: Real>(w: T) -> (T, T, T) {
    let z = w * T::lit(1.0 / 64.0);
    // Estrin's scheme: a short dependency chain for one configuration at a time
    let (z2, z4) = (z * z, z * z * (z * z));
    let poly = |k: &[f64; 6]| {
        let l = |a: usize| T::lit(k[a]) * z + T::lit(k[a + 1]);
        l(0) * z4 + (l(2) * z2 + l(4))
    };
    let (ps, pc) = (poly(&TIP_SIN), poly(&TIP_COS));
    let one = T::one();
    let s1 = z * ps + one;
    let c1 = z2 * pc + (one - T::lit(0.5) * z);
    let s2 = s1 * c1;
    let c2 = one - T::lit(2.0) * z * s1 * s1;
    let sh = s2 * c2;
    let ch = one - T::lit(8.0) * z * s2 * s2;
    let v = T::lit(0.5) * sh * sh;
    (sh * ch, v, one - v * w)
}

/// The 27-term model (eq. 5.38) at `c` by nested Horner over the tensor-product
/// quadratic (sum_i s1^i sum_j s2^j sum_k s3^k a(9i + 3j + k)), all four outputs
/// (c, l1, l2, l3) at once: `k` in Appendix C order.
#[inline]
fn poly27_horner<T: Real>(k: &[[T; 4]; crate::model::POLY27_TERMS], c: [T; 3]) -> [T; 4] {
    // q0 + q1 x + q2 x^2 with x^2 precomputed: two independent products per step
    let quad = |q: [[T; 4]; 3], x: T, x2: T| {
        let mut r = [T::zero(); 4];
        for (o, r) in r.iter_mut().enumerate() {
            *r = q[2][o] * x2 + (q[1][o] * x + q[0][o]);
        }
        r
    };
    let sq = [c[0] * c[0], c[1] * c[1], c[2] * c[2]];
    let mut mid = [[T::zero(); 4]; 3];
    for (i, m) in mid.iter_mut().enumerate() {
        let mut q = [[T::zero(); 4]; 3];
        for (j, qj) in q.iter_mut().enumerate() {
            let o = 9 * i + 3 * j;
            *qj = quad([k[o], k[o + 1], k[o + 2]], c[2], sq[2]);
        }
        *m = quad(q, c[1], sq[1]);
    }
    quad(mid, c[0], sq[0])
}
