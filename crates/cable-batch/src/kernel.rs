//! The batch path: tip positions (and full poses) of many configurations at once,
//! written so that the compiler turns each loop over a block of lanes into SIMD.
//!
//! The formulas are those of the scalar path (eqs. 5.38, 5.41-5.43, 5.45, 5.46), in a
//! form that needs no branch per configuration:
//! * the 27 monomials are the outer product of three quadratics (eq. 5.38);
//! * the plane angle is never formed: cos theta and sin theta come straight from the
//!   bending vector u = phi (cos theta, sin theta), and both are 0 when straight, which
//!   eq. 5.45 in half-angle form turns into the identity rotation and the tip (0, 0, s);
//! * the inter-section rotation R_z(offset) of eq. 5.46 is folded into the next
//!   section's plane angle: R_z(a) T(theta) = T(theta + a) R_z(a), so a tip-only chain
//!   needs no extra matrix product;
//! * sin and cos come from [`sin_cos`], a branch-free polynomial with Cody-Waite range
//!   reduction (error bound below), so lanes stay in step.
//!
//! The kernel is generic only over how it multiplies and adds ([`MulAdd`]); [`crate`]
//! instantiates it inside `#[target_feature]` functions for AVX2/FMA and AVX-512, and
//! for the portable baseline. It lives in this std crate rather than in cable-core
//! because it relies on the compiler's vectorisable sqrt, round and floor, which
//! `#![no_std]` code reaches only through scalar libm calls.

// The polynomial constants are written as published (more digits than an f64 holds).
#![allow(clippy::excessive_precision)]

use cable_core::{CountModel, Robot, MAX_SECTIONS, POLY27_TERMS};

/// Configurations processed together; a multiple of every SIMD width in use.
pub const LANES: usize = 8;

// Cody-Waite split of pi/2 (twice the classic pi/4 split): q * DP1 is exact for
// |q| < 2^26, so reduction is accurate for |x| < about 1e7.
const DP1: f64 = 1.570_796_251_296_997_070_31;
const DP2: f64 = 7.549_789_415_861_596_353_36e-8;
const DP3: f64 = 5.390_302_858_158_119_052_90e-15;
const TWO_OVER_PI: f64 = core::f64::consts::FRAC_2_PI;
/// Beyond this |x| the reduction above loses accuracy; the kernel reports such lanes so
/// the caller recomputes them with libm.
pub const SIN_COS_LIMIT: f64 = 1.0e7;

// Minimax coefficients on [-pi/4, pi/4] (Cephes `sin.c`).
const S: [f64; 6] = [
    1.589_623_015_765_465_680_60e-10,
    -2.505_074_776_285_780_728_66e-8,
    2.755_731_362_138_572_452_13e-6,
    -1.984_126_982_958_953_859_96e-4,
    8.333_333_333_322_118_588_78e-3,
    -1.666_666_666_666_663_072_95e-1,
];
const C: [f64; 6] = [
    -1.135_853_652_138_768_173_00e-11,
    2.087_570_084_197_473_167_78e-9,
    -2.755_731_417_929_673_881_12e-7,
    2.480_158_728_885_170_453_48e-5,
    -1.388_888_888_887_305_641_16e-3,
    4.166_666_666_666_659_292_18e-2,
];

/// sin(x) and cos(x) without branches, for |x| <= [`SIN_COS_LIMIT`].
///
/// Error: within 2 ulp of the correctly rounded value for |x| <= 1e4, and below
/// 4e-16 + 2e-16 |x| / 1e4 absolute up to the limit (tested against libm in
/// `sin_cos_error_bound`). Beyond the limit the result is not meaningful.
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    let q = (x * TWO_OVER_PI).round();
    let r = ((x - q * DP1) - q * DP2) - q * DP3;
    let z = r * r;
    let ps = ((((S[0] * z + S[1]) * z + S[2]) * z + S[3]) * z + S[4]) * z + S[5];
    let pc = ((((C[0] * z + C[1]) * z + C[2]) * z + C[3]) * z + C[4]) * z + C[5];
    let s = r + r * z * ps;
    let c = 1.0 - 0.5 * z + z * z * pc;
    // quadrant q mod 4 as a float in {0, 1, 2, 3}
    let m = q - 4.0 * (q * 0.25).floor();
    let swap = m == 1.0 || m == 3.0;
    let (s1, c1) = if swap { (c, s) } else { (s, c) };
    let sin_neg = m >= 2.0;
    let cos_neg = m == 1.0 || m == 2.0;
    (if sin_neg { -s1 } else { s1 }, if cos_neg { -c1 } else { c1 })
}

/// How the kernel computes a*b + c: fused where the CPU has FMA, as a multiply and an
/// add where it does not (a software fma would be far slower than both).
pub trait MulAdd {
    /// a * b + c
    fn mul_add(a: f64, b: f64, c: f64) -> f64;
}

/// a * b + c with one rounding; use only inside code compiled for FMA.
#[derive(Debug, Clone, Copy)]
pub struct Fused;
impl MulAdd for Fused {
    #[inline(always)]
    fn mul_add(a: f64, b: f64, c: f64) -> f64 {
        a.mul_add(b, c)
    }
}

/// a * b + c with two roundings (portable).
#[derive(Debug, Clone, Copy)]
pub struct Unfused;
impl MulAdd for Unfused {
    #[inline(always)]
    fn mul_add(a: f64, b: f64, c: f64) -> f64 {
        a * b + c
    }
}

/// One section prepared for the batch kernel.
#[derive(Debug, Clone, Copy)]
struct Prepared {
    /// Coefficients by output then monomial: `coef[o][k]`.
    coef: [[f64; POLY27_TERMS]; 4],
    /// Whether the model is planar (then `coef` holds m, n in slots \[1\]\[0\], \[0\]\[0\]).
    planar: bool,
    /// Layout inverse: (s - L0, ux, uy) from observed lengths.
    inv: [[f64; 3]; 3],
    length: f64,
    /// cos and sin of the accumulated offset j * offset.
    cos_off: f64,
    sin_off: f64,
}

/// A robot prepared for the batch path (f64).
#[derive(Debug, Clone, Copy)]
pub struct BatchRobot {
    robot: Robot<f64>,
    sections: [Prepared; MAX_SECTIONS],
    len: usize,
}

/// Why a configuration failed in the batch path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BatchFault {
    /// `counts` is not a whole number of rows of `3 * sections`, or `tips` is too short.
    Shape,
    /// A count was NaN or infinite.
    NonFiniteCount,
    /// The model gave a non-physical shape (arc length <= 0) or a non-finite one.
    NonPhysical,
}

impl BatchRobot {
    /// Prepares a robot; `None` when a section's model family has no batch kernel (only
    /// the planar and 27-term models have one), in which case callers use the scalar path.
    pub fn new(robot: &Robot<f64>) -> Option<Self> {
        let blank = Prepared {
            coef: [[0.0; POLY27_TERMS]; 4],
            planar: false,
            inv: [[0.0; 3]; 3],
            length: 0.0,
            cos_off: 1.0,
            sin_off: 0.0,
        };
        let mut sections = [blank; MAX_SECTIONS];
        let off = robot.section_offset();
        for (j, cs) in robot.sections().enumerate() {
            let p = &mut sections[j];
            match cs.model {
                CountModel::Poly27(m) => {
                    for k in 0..POLY27_TERMS {
                        for o in 0..4 {
                            p.coef[o][k] = m.coefficients[k][o];
                        }
                    }
                }
                CountModel::Planar(m) => {
                    p.planar = true;
                    p.coef[0][0] = m.n;
                    p.coef[1][0] = m.m;
                }
                _ => return None,
            }
            p.inv = *cs.section.inverse_layout();
            p.length = cs.section.length();
            let (s, c) = (off * j as f64).sin_cos();
            p.cos_off = c;
            p.sin_off = s;
        }
        Some(Self {
            robot: *robot,
            sections,
            len: robot.len(),
        })
    }

    /// Number of sections.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false.
    pub fn is_empty(&self) -> bool {
        false
    }
}

/// Per-lane results of one section: rotation (row-major) and translation, and a fault
/// code (0 = ok).
struct SectionBlock {
    r: [[f64; LANES]; 9],
    t: [[f64; LANES]; 3],
}

#[inline(always)]
fn section_block<M: MulAdd>(
    p: &Prepared,
    sig: &[[f64; LANES]; 3],
    fault: &mut [u8; LANES],
    out: &mut SectionBlock,
) {
    let mut y = [[0.0f64; LANES]; 4];
    if p.planar {
        for l in 0..LANES {
            let sum = sig[0][l] + sig[1][l] + sig[2][l];
            y[0][l] = p.coef[0][0] * sum;
            y[1][l] = p.coef[1][0] * sig[0][l];
            y[2][l] = p.coef[1][0] * sig[1][l];
            y[3][l] = p.coef[1][0] * sig[2][l];
        }
    } else {
        // the 27 monomials as the outer product of three quadratics (eq. 5.38)
        let mut mono = [[0.0f64; LANES]; POLY27_TERMS];
        for l in 0..LANES {
            let (a, b, c) = (sig[0][l], sig[1][l], sig[2][l]);
            let qa = [1.0, a, a * a];
            let qb = [1.0, b, b * b];
            let qc = [1.0, c, c * c];
            for i in 0..3 {
                for j in 0..3 {
                    let w = qa[i] * qb[j];
                    for k in 0..3 {
                        mono[9 * i + 3 * j + k][l] = w * qc[k];
                    }
                }
            }
        }
        for o in 0..4 {
            let mut acc = [0.0f64; LANES];
            for k in 0..POLY27_TERMS {
                let ck = p.coef[o][k];
                for l in 0..LANES {
                    acc[l] = M::mul_add(ck, mono[k][l], acc[l]);
                }
            }
            y[o] = acc;
        }
    }
    for l in 0..LANES {
        // observed = modeled + c (eqs. 5.23-5.25), then the layout inverse (eqs. 5.2-5.6)
        let c = y[0][l];
        let o = [y[1][l] + c, y[2][l] + c, y[3][l] + c];
        let e = p.inv[0][0] * o[0] + p.inv[0][1] * o[1] + p.inv[0][2] * o[2];
        // bending from differences, exactly 0 for equal changes (as `Section::arc_from_observed`)
        let (d2, d3) = (o[1] - o[0], o[2] - o[0]);
        let ux = p.inv[1][1] * d2 + p.inv[1][2] * d3;
        let uy = p.inv[2][1] * d2 + p.inv[2][2] * d3;
        let s = p.length + e;
        let phi = (ux * ux + uy * uy).sqrt();
        // 2: no physical shape; 3: bending angle beyond the polynomial sine's range
        let code = if !(s > 0.0 && s.is_finite() && phi.is_finite()) {
            2
        } else if phi > 2.0 * SIN_COS_LIMIT {
            3
        } else {
            0
        };
        // cos/sin of theta from u; both 0 when straight (harmless: eq. 5.45 then reduces
        // to the identity and (0, 0, s) because 1 - cos phi = sin phi = 0).
        let inv_phi = if phi > 0.0 { 1.0 / phi } else { 0.0 };
        let (ct0, st0) = (ux * inv_phi, uy * inv_phi);
        // fold the accumulated inter-section offset into theta
        let ct = ct0 * p.cos_off - st0 * p.sin_off;
        let st = st0 * p.cos_off + ct0 * p.sin_off;
        let h = 0.5 * phi;
        let (sh, ch) = sin_cos(h);
        let h2 = h * h;
        let series = 1.0 - h2 / 6.0 * (1.0 - h2 / 20.0);
        let sinc_h = if h < 1.0e-2 { series } else { sh / h };
        let sp = 2.0 * sh * ch;
        let vers = 2.0 * sh * sh;
        let g = sh * sinc_h;
        let sinc_phi = sinc_h * ch;
        let (vc, vs) = (vers * ct, vers * st);
        out.r[0][l] = 1.0 - vc * ct;
        out.r[1][l] = -vc * st;
        out.r[2][l] = ct * sp;
        out.r[3][l] = -vc * st;
        out.r[4][l] = 1.0 - vs * st;
        out.r[5][l] = st * sp;
        out.r[6][l] = -ct * sp;
        out.r[7][l] = -st * sp;
        out.r[8][l] = 1.0 - vers;
        out.t[0][l] = s * g * ct;
        out.t[1][l] = s * g * st;
        out.t[2][l] = s * sinc_phi;
        fault[l] = fault[l].max(code);
    }
}

/// Loads block `b` of the row-major counts (`stride` counts per row) for section `j`,
/// flagging non-finite counts.
#[inline(always)]
fn load(counts: &[f64], stride: usize, row0: usize, j: usize, fault: &mut [u8; LANES]) -> [[f64; LANES]; 3] {
    let mut sig = [[0.0f64; LANES]; 3];
    for l in 0..LANES {
        for ch in 0..3 {
            let v = counts[(row0 + l) * stride + 3 * j + ch];
            let finite = v.is_finite();
            sig[ch][l] = if finite { v } else { 0.0 };
            if !finite {
                fault[l] = 1;
            }
        }
    }
    sig
}

/// Tip positions of a block of `LANES` rows starting at `row0`; returns the first
/// faulty lane, if any.
#[inline(always)]
fn tip_block<M: MulAdd>(robot: &BatchRobot, counts: &[f64], row0: usize, tips: &mut [f64]) -> [u8; LANES] {
    let stride = 3 * robot.len;
    let mut fault = [0u8; LANES];
    let mut blk = SectionBlock {
        r: [[0.0; LANES]; 9],
        t: [[0.0; LANES]; 3],
    };
    // tip-to-base: p <- R_j p + t_j
    let mut p = [[0.0f64; LANES]; 3];
    for j in (0..robot.len).rev() {
        let sig = load(counts, stride, row0, j, &mut fault);
        section_block::<M>(&robot.sections[j], &sig, &mut fault, &mut blk);
        for l in 0..LANES {
            let (x, y, z) = (p[0][l], p[1][l], p[2][l]);
            p[0][l] = M::mul_add(
                blk.r[0][l],
                x,
                M::mul_add(blk.r[1][l], y, M::mul_add(blk.r[2][l], z, blk.t[0][l])),
            );
            p[1][l] = M::mul_add(
                blk.r[3][l],
                x,
                M::mul_add(blk.r[4][l], y, M::mul_add(blk.r[5][l], z, blk.t[1][l])),
            );
            p[2][l] = M::mul_add(
                blk.r[6][l],
                x,
                M::mul_add(blk.r[7][l], y, M::mul_add(blk.r[8][l], z, blk.t[2][l])),
            );
        }
    }
    for l in 0..LANES {
        for a in 0..3 {
            tips[(row0 + l) * 3 + a] = p[a][l];
        }
    }
    fault
}

/// Tip positions for `n` configurations: `counts` row-major, `3 * sections` per row
/// (base to tip); `tips` row-major `n x 3` (m). Agrees with [`Robot::tip`] to 1e-12 m.
///
/// Every row is computed. On failure the first faulty row is returned with its fault;
/// the other rows' outputs are still valid. Rows whose bending angle is beyond the
/// polynomial sine's range (a model evaluated far outside its data) are recomputed by
/// the scalar path.
#[inline(always)]
pub fn tip_positions<M: MulAdd>(
    robot: &BatchRobot,
    counts: &[f64],
    tips: &mut [f64],
) -> Result<(), (usize, BatchFault)> {
    let stride = 3 * robot.len;
    let n = counts.len() / stride;
    if counts.len() != n * stride || tips.len() < 3 * n {
        return Err((0, BatchFault::Shape));
    }
    let full = n / LANES * LANES;
    let mut first: Option<(usize, BatchFault)> = None;
    let handle = |row: usize, code: u8, tips: &mut [f64]| -> Option<(usize, BatchFault)> {
        match code {
            1 => Some((row, BatchFault::NonFiniteCount)),
            3 => match robot.robot.tip(&counts[row * stride..(row + 1) * stride]) {
                Ok(t) => {
                    tips[row * 3..row * 3 + 3].copy_from_slice(t.as_slice());
                    None
                }
                Err(_) => Some((row, BatchFault::NonPhysical)),
            },
            _ => Some((row, BatchFault::NonPhysical)),
        }
    };
    let mut row0 = 0;
    while row0 < full {
        let faults = tip_block::<M>(robot, counts, row0, tips);
        if faults.iter().any(|&f| f != 0) {
            for (l, &f) in faults.iter().enumerate() {
                if f != 0 {
                    if let Some(e) = handle(row0 + l, f, tips) {
                        first = first.or(Some(e));
                    }
                }
            }
        }
        row0 += LANES;
    }
    if full < n {
        // the remainder through a zero-padded block
        let rest = n - full;
        let mut c = [0.0f64; LANES * 3 * MAX_SECTIONS];
        c[..rest * stride].copy_from_slice(&counts[full * stride..]);
        let mut t = [0.0f64; LANES * 3];
        let faults = tip_block::<M>(robot, &c[..LANES * stride], 0, &mut t);
        tips[full * 3..n * 3].copy_from_slice(&t[..rest * 3]);
        for (l, &f) in faults.iter().enumerate().take(rest) {
            if f != 0 {
                if let Some(e) = handle(full + l, f, tips) {
                    first = first.or(Some(e));
                }
            }
        }
    }
    match first {
        None => Ok(()),
        Some(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The documented error bound of the polynomial sin/cos against libm.
    #[test]
    fn sin_cos_error_bound() {
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut worst_ulp = 0.0f64;
        for i in 0..200_000 {
            let x = match i % 4 {
                0 => (next() - 0.5) * 1e-6,
                1 => (next() - 0.5) * 8.0,
                2 => (next() - 0.5) * 200.0,
                _ => (next() - 0.5) * 2e4,
            };
            let (s, c) = sin_cos(x);
            let (rs, rc) = x.sin_cos();
            for (got, want) in [(s, rs), (c, rc)] {
                let ulp = if want == 0.0 {
                    f64::MIN_POSITIVE
                } else {
                    want.abs() * f64::EPSILON
                };
                let err = (got - want).abs();
                // relative 2 ulp, or absolute 4e-16 near the zeros of sin/cos
                assert!(
                    err <= 2.0 * ulp.max(f64::EPSILON * 0.5) || err <= 4e-16,
                    "x={x}: {got} vs {want}"
                );
                worst_ulp = worst_ulp.max(err / ulp.max(f64::EPSILON * 0.5));
            }
        }
        assert!(worst_ulp <= 8.0, "{worst_ulp}");
        // exact at 0 and the quadrant boundaries are continuous
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        let (s, c) = sin_cos(core::f64::consts::FRAC_PI_2);
        assert!((s - 1.0).abs() < 1e-16 && c.abs() < 1e-16);
    }
}

#[cfg(test)]
mod kernel_tests {
    use super::*;
    use cable_core::{CalibratedSection, CountDomain, CountModel, PlanarModel, Poly27, Section};

    fn robot() -> Robot<f64> {
        // a smooth synthetic 27-term model: length changes quadratic in the counts
        let mut coefficients = [[0.0; 4]; POLY27_TERMS];
        coefficients[0] = [-1e-3, 0.0, 0.0, 0.0];
        for (ch, k) in [9usize, 3, 1].into_iter().enumerate() {
            coefficients[k][0] = -2e-4;
            coefficients[k][1 + ch] = -3e-5;
            coefficients[k + 1][1 + ch] = 1e-8; // squared term
        }
        coefficients[13] = [1e-9, 2e-9, -1e-9, 3e-9]; // s1 s2 s3
        let poly = CountModel::Poly27(Poly27 {
            coefficients,
            domain: CountDomain::unbounded(),
        });
        let planar = CountModel::Planar(PlanarModel::thesis_middle());
        Robot::new(
            &[
                CalibratedSection {
                    section: Section::thesis_base(),
                    model: poly,
                },
                CalibratedSection {
                    section: Section::thesis_middle(),
                    model: planar,
                },
                CalibratedSection {
                    section: Section::thesis_distal(),
                    model: poly,
                },
            ],
            cable_core::THESIS_SECTION_OFFSET_RAD,
        )
        .unwrap()
    }

    #[test]
    fn agrees_with_the_scalar_path() {
        let r = robot();
        let b = BatchRobot::new(&r).unwrap();
        let n = 203; // not a multiple of LANES
        let mut counts = [0.0f64; 203 * 9];
        let mut state = 99u64;
        for (i, c) in counts.iter_mut().enumerate() {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            // every 7th row is exactly straight
            *c = if (i / 9) % 7 == 0 {
                0.0
            } else {
                ((state >> 11) % 120) as f64
            };
        }
        let mut tips = [0.0f64; 203 * 3];
        tip_positions::<Unfused>(&b, &counts, &mut tips).unwrap();
        for i in 0..n {
            let want = r.tip(&counts[i * 9..i * 9 + 9]).unwrap();
            for a in 0..3 {
                assert!(
                    (tips[i * 3 + a] - want[a]).abs() < 1e-12,
                    "row {i}: {} vs {}",
                    tips[i * 3 + a],
                    want[a]
                );
            }
        }
    }

    #[test]
    fn reports_the_first_bad_row_and_keeps_the_rest() {
        let r = robot();
        let b = BatchRobot::new(&r).unwrap();
        let mut counts = [10.0f64; 20 * 9];
        counts[13 * 9 + 4] = f64::NAN;
        counts[17 * 9 + 1] = 1e9; // non-physical: huge compression
        let mut tips = [0.0f64; 60];
        assert_eq!(
            tip_positions::<Unfused>(&b, &counts, &mut tips),
            Err((13, BatchFault::NonFiniteCount))
        );
        let want = r.tip(&counts[..9]).unwrap();
        assert!((tips[0] - want[0]).abs() < 1e-12);
        assert_eq!(
            tip_positions::<Unfused>(&b, &counts[..10], &mut tips),
            Err((0, BatchFault::Shape))
        );
    }
}
