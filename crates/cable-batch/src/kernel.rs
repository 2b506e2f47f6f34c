//! The batch path: tip positions and full frames of many configurations at once,
//! written so that the compiler turns each loop over a block of lanes into SIMD.
//!
//! The formulas are those of the scalar path (eqs. 5.38, 5.23-5.25, 5.2-5.6, 5.41-5.43,
//! 5.45, 5.46), rearranged so that a section costs three polynomials and a handful of
//! multiplications, with no branch, division, square root or libm call per
//! configuration:
//! * everything between the counts and the bending vector is linear in the 27 monomials
//!   of eq. 5.38: observed = modeled + c (eqs. 5.23-5.25), the layout inverse
//!   (eqs. 5.2-5.6) giving the extension e and the bending vector u = phi (cos theta,
//!   sin theta), and the inter-section rotation of eq. 5.46 folded into the plane angle
//!   (R_z(a) T(theta) = T(theta + a) R_z(a), so u is rotated by j a). `cable-core`'s
//!   [`cable_core::tip::FoldedArc`] (the scalar tip path's) folds all of it into three
//!   coefficient sets per section, for s = L + e and the two components of the rotated
//!   u, which [`BatchRobot::new`] broadcasts for the lanes and the kernel evaluates by
//!   nested Horner over the tensor-product quadratic (26 multiply-adds per output
//!   instead of 27 monomials and 27 products);
//! * eq. 5.45 depends on phi only through w = phi^2 = |u|^2 once it is written with
//!   P = sin(phi) / phi, V = (1 - cos phi) / phi^2 and cos phi = 1 - V w:
//!   R = I - V [u u^T, 0; 0, w] + P [0, u; -u^T, 0] and t = s (V u, P). [`arc_factors`]
//!   evaluates P and V from w with a polynomial (no sqrt, no division); straight sections
//!   (w = 0) give P = 1, V = 1/2, R = I and t = (0, 0, s) with no special case (the
//!   one implementation in `cable-core`, here on lanes with fused multiply-adds);
//! * a tip-only chain applies R p + t without forming R.
//!
//! Rows the polynomial does not cover (a section bent beyond [`PHI_MAX`]), rows that fail
//! (non-finite counts, arc length <= 0) and robots with a model family the kernel has no
//! form for go through the scalar path of `cable-core`, so every row gets the scalar
//! path's answer or its error.
//!
//! The kernel is generic over the lane type ([`Simd`]); [`crate`] instantiates it
//! inside a `#[target_feature]` function for AVX2/FMA, and for the portable baseline.

use crate::error::{BatchError, Result};
use crate::simd::Simd;
use cable_core::tip::arc_factors;
use cable_core::{Error, Pose, Robot, MAX_SECTIONS, POLY27_TERMS};

/// The largest number of configurations processed together (lanes of a [`Simd`]
/// type); threads split batches into multiples of it.
pub const LANES: usize = 8;

/// The largest bending angle per section (rad) [`arc_factors`] covers: one full turn
/// (as [`cable_core::tip::arc_factors`]). Sections bent further (only far outside any
/// calibration) go through the scalar path.
pub const PHI_MAX: f64 = cable_core::tip::ARC_FACTORS_PHI_MAX;
const W_MAX: f64 = cable_core::tip::ARC_FACTORS_W_MAX;

/// How a section's counts become (s, u): the three folded outputs of every family the
/// kernel has a form for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// The full tensor-product quadratic (eq. 5.38).
    Quadratic,
    /// Only the constant and linear terms are non-zero (the planar model, eqs. 5.11,
    /// 5.13, or a 27-term model without curvature): 3 multiply-adds per output.
    Linear,
}

/// One section prepared for the batch kernel.
#[derive(Debug, Clone, Copy)]
struct Prepared {
    /// Folded coefficients by output (s, ux', uy') then monomial k = 9 p1 + 3 p2 + p3,
    /// each stored four times so a lane type loads it ready for every lane.
    coef: [[[f64; 4]; POLY27_TERMS]; 3],
    kind: Kind,
    /// cos and sin of the accumulated offset j * offset (for full frames).
    cos_off: f64,
    sin_off: f64,
}

/// A robot prepared for the batch path (f64).
#[derive(Debug, Clone, Copy)]
pub struct BatchRobot {
    robot: Robot<f64>,
    sections: [Prepared; MAX_SECTIONS],
    len: usize,
    /// Some section's model has no kernel form: every row takes the scalar path.
    scalar_only: bool,
}

/// Which frames [`poses`] writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Frames {
    /// The tip frame only (eq. 5.46): 16 values per row.
    Tip,
    /// The end frame of every section in the base frame: 16 S values per row,
    /// section-major.
    Sections,
}

impl Frames {
    /// Values per row for a robot of `sections` sections.
    pub fn per_row(self, sections: usize) -> usize {
        match self {
            Frames::Tip => 16,
            Frames::Sections => 16 * sections,
        }
    }
}

impl BatchRobot {
    /// Prepares a robot. Every model family is accepted: planar and 27-term models run
    /// in the SIMD kernel, any other family (see [`BatchRobot::is_vectorised`]) row by
    /// row through the scalar path of `cable-core`, with the same results.
    pub fn new(robot: &Robot<f64>) -> Self {
        let blank = Prepared {
            coef: [[[0.0; 4]; POLY27_TERMS]; 3],
            kind: Kind::Linear,
            cos_off: 1.0,
            sin_off: 0.0,
        };
        let mut sections = [blank; MAX_SECTIONS];
        let mut scalar_only = false;
        let off = robot.section_offset();
        for (j, p) in sections.iter_mut().enumerate().take(robot.len()) {
            // the folded polynomials of the scalar tip path, broadcast for the lanes
            let Some(f) = robot.folded_arc(j) else {
                scalar_only = true;
                continue;
            };
            for k in 0..POLY27_TERMS {
                p.coef[0][k] = [f.s[k]; 4];
                p.coef[1][k] = [f.u[k][0]; 4];
                p.coef[2][k] = [f.u[k][1]; 4];
            }
            p.kind = if f.linear { Kind::Linear } else { Kind::Quadratic };
            (p.sin_off, p.cos_off) = (off * j as f64).sin_cos();
        }
        Self {
            robot: *robot,
            sections,
            len: robot.len(),
            scalar_only,
        }
    }

    /// Number of sections.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Always false.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Whether the SIMD kernel handles this robot (every section planar or 27-term);
    /// otherwise every row goes through the scalar path.
    pub fn is_vectorised(&self) -> bool {
        !self.scalar_only
    }

    /// The robot this was prepared from.
    pub fn robot(&self) -> &Robot<f64> {
        &self.robot
    }
}

/// Per-lane arc of one section: arc length, rotated bending vector, and the factors of
/// [`arc_factors`].
struct Terms<V> {
    s: V,
    ux: V,
    uy: V,
    p: V,
    v: V,
    c: V,
}

/// The folded tensor-product quadratic (eq. 5.38) by nested Horner:
/// sum_i a^i sum_j b^j sum_k c^k coef[9 i + 3 j + k].
#[inline(always)]
fn horner27<V: Simd>(k: &[[f64; 4]; POLY27_TERMS], a: V, b: V, c: V) -> V {
    // no closures for the constants: a closure would not inherit the caller's target
    // features (see `cable_core::tip::arc_factors`)
    let t = a.token();
    let mut mid = [V::splat(t, 0.0); 3];
    for (i, m) in mid.iter_mut().enumerate() {
        let mut q = [V::splat(t, 0.0); 3];
        for (j, qj) in q.iter_mut().enumerate() {
            let o = 9 * i + 3 * j;
            *qj = V::splat4(t, &k[o + 2])
                .mul_add(c, V::splat4(t, &k[o + 1]))
                .mul_add(c, V::splat4(t, &k[o]));
        }
        *m = q[2].mul_add(b, q[1]).mul_add(b, q[0]);
    }
    mid[2].mul_add(a, mid[1]).mul_add(a, mid[0])
}

/// The arcs of one section for a block of lanes (counts of lane l at
/// `rows[l * stride + ch]`); clears the bits of `ok` for lanes the kernel cannot vouch
/// for (arc length not in (0, inf), w not in [0, W_MAX], NaN).
#[inline(always)]
fn section_terms<V: Simd>(t: V::Token, p: &Prepared, rows: &[f64], stride: usize, ok: &mut u32) -> Terms<V> {
    let (a, b, c) = (
        V::gather(t, rows, stride),
        V::gather(t, &rows[1..], stride),
        V::gather(t, &rows[2..], stride),
    );
    let (s, ux, uy) = match p.kind {
        Kind::Quadratic => (
            horner27(&p.coef[0], a, b, c),
            horner27(&p.coef[1], a, b, c),
            horner27(&p.coef[2], a, b, c),
        ),
        Kind::Linear => {
            let mut out = [V::splat(t, 0.0); 3];
            for (o, q) in out.iter_mut().zip(&p.coef) {
                let lin_c = V::splat4(t, &q[1]).mul_add(c, V::splat4(t, &q[0]));
                let lin_b = V::splat4(t, &q[3]).mul_add(b, lin_c);
                *o = V::splat4(t, &q[9]).mul_add(a, lin_b);
            }
            (out[0], out[1], out[2])
        }
    };
    let w = ux.mul_add(ux, uy * uy);
    // NaN fails every comparison, so non-finite counts land here too
    *ok &= V::valid(s, w, W_MAX);
    let (pp, v, cphi) = arc_factors(w);
    Terms {
        s,
        ux,
        uy,
        p: pp,
        v,
        c: cphi,
    }
}

/// Tip positions of one block of `V::N` rows (`rows`: `N * 3 S` counts, `tips`:
/// `N * 3`); returns a bit per lane, set where the lane is valid.
#[inline(always)]
fn tip_block<V: Simd, const SECS: usize>(
    tk: V::Token,
    secs: &[Prepared; SECS],
    rows: &[f64],
    tips: &mut [f64],
) -> u32 {
    let stride = 3 * SECS;
    assert!(rows.len() == V::N * stride && tips.len() == V::N * 3);
    let mut ok = u32::MAX;
    // tip-to-base: p <- R_j p + t_j (eq. 5.46 with the offsets folded into u)
    let zero = V::splat(tk, 0.0);
    let (mut x, mut y, mut z) = (zero, zero, zero);
    for j in (0..SECS).rev() {
        let t: Terms<V> = section_terms(tk, &secs[j], &rows[3 * j..], stride, &mut ok);
        if j == SECS - 1 {
            // p = 0: the section's own tip t = s (V u, P)
            let sv = t.s * t.v;
            x = sv * t.ux;
            y = sv * t.uy;
            z = t.s * t.p;
        } else {
            // R p + t = p + u (P pz + V (s - u.p)) in x, y; cos(phi) pz + P (s - u.p) in z
            let m = t.s - t.ux.mul_add(x, t.uy * y);
            let k = t.p.mul_add(z, t.v * m);
            x = t.ux.mul_add(k, x);
            y = t.uy.mul_add(k, y);
            z = t.c.mul_add(z, t.p * m);
        }
    }
    V::store3([x, y, z], tips);
    ok
}

/// Frames of one block: the end frame of every section (`Frames::Sections`, `out`:
/// `N * 16 S`) or of the last (`Frames::Tip`, `N * 16`), 4x4 row-major.
#[inline(always)]
fn pose_block<V: Simd, const SECS: usize>(
    tk: V::Token,
    secs: &[Prepared; SECS],
    rows: &[f64],
    frames: Frames,
    out: &mut [f64],
) -> u32 {
    let stride = 3 * SECS;
    let per_row = frames.per_row(SECS);
    assert!(rows.len() == V::N * stride && out.len() == V::N * per_row);
    let one = V::splat(tk, 1.0);
    let zero = V::splat(tk, 0.0);
    let mut ok = u32::MAX;
    // the accumulated frame T_1 T_2' .. T_j' (offsets folded into u), rows of [R | t]
    let mut fr = [[zero; 4]; 3];
    for j in 0..SECS {
        let t: Terms<V> = section_terms(tk, &secs[j], &rows[3 * j..], stride, &mut ok);
        // eq. 5.45: R = I - V [u u^T, 0; 0, w] + P [0, u; -u^T, 0], t = s (V u, P)
        let (vx, vy) = (t.v * t.ux, t.v * t.uy);
        let a01 = -(vx * t.uy);
        let (px, py) = (t.p * t.ux, t.p * t.uy);
        let a = [
            [(-vx).mul_add(t.ux, one), a01, px, t.s * vx],
            [a01, (-vy).mul_add(t.uy, one), py, t.s * vy],
            [-px, -py, t.c, t.s * t.p],
        ];
        if j == 0 {
            fr = a;
        } else {
            for r in fr.iter_mut() {
                let (f0, f1, f2, f3) = (r[0], r[1], r[2], r[3]);
                for c in 0..3 {
                    r[c] = f0.mul_add(a[0][c], f1.mul_add(a[1][c], f2 * a[2][c]));
                }
                r[3] = f0.mul_add(a[0][3], f1.mul_add(a[1][3], f2.mul_add(a[2][3], f3)));
            }
        }
        if frames == Frames::Sections || j == SECS - 1 {
            // the frame is F_j R_z(j a): undo the folding on the rotation's columns
            let (co, so) = (V::splat(tk, secs[j].cos_off), V::splat(tk, secs[j].sin_off));
            let slot = if frames == Frames::Sections { 16 * j } else { 0 };
            let o = &mut out[slot..];
            for r in 0..3 {
                let (c0, c1) = (fr[r][0], fr[r][1]);
                let row = [
                    c0.mul_add(co, c1 * so),
                    c1.mul_add(co, -(c0 * so)),
                    fr[r][2],
                    fr[r][3],
                ];
                V::store4(row, &mut o[4 * r..], per_row);
            }
            V::store4([zero, zero, zero, one], &mut o[12..], per_row);
        }
    }
    ok
}

/// Writes a pose as a row-major 4x4 homogeneous matrix (16 values).
pub(crate) fn write_pose(p: &Pose<f64>, out: &mut [f64]) {
    for r in 0..3 {
        for c in 0..3 {
            out[4 * r + c] = p.rotation[(r, c)];
        }
        out[4 * r + 3] = p.translation[r];
    }
    out[12..16].copy_from_slice(&[0.0, 0.0, 0.0, 1.0]);
}

/// What one row produces, and its scalar path.
trait Output {
    /// Values per row.
    fn width(&self, sections: usize) -> usize;
    fn block<V: Simd, const SECS: usize>(
        &self,
        t: V::Token,
        secs: &[Prepared; SECS],
        rows: &[f64],
        out: &mut [f64],
    ) -> u32;
    fn scalar(&self, robot: &Robot<f64>, counts: &[f64], out: &mut [f64]) -> core::result::Result<(), Error>;
}

struct Tips;
impl Output for Tips {
    fn width(&self, _: usize) -> usize {
        3
    }
    #[inline(always)]
    fn block<V: Simd, const SECS: usize>(
        &self,
        t: V::Token,
        secs: &[Prepared; SECS],
        rows: &[f64],
        out: &mut [f64],
    ) -> u32 {
        tip_block::<V, SECS>(t, secs, rows, out)
    }
    fn scalar(&self, robot: &Robot<f64>, counts: &[f64], out: &mut [f64]) -> core::result::Result<(), Error> {
        out.copy_from_slice(robot.tip(counts)?.as_slice());
        Ok(())
    }
}

impl Output for Frames {
    fn width(&self, sections: usize) -> usize {
        self.per_row(sections)
    }
    #[inline(always)]
    fn block<V: Simd, const SECS: usize>(
        &self,
        t: V::Token,
        secs: &[Prepared; SECS],
        rows: &[f64],
        out: &mut [f64],
    ) -> u32 {
        pose_block::<V, SECS>(t, secs, rows, *self, out)
    }
    fn scalar(&self, robot: &Robot<f64>, counts: &[f64], out: &mut [f64]) -> core::result::Result<(), Error> {
        match self {
            Frames::Tip => write_pose(&robot.pose(counts)?, out),
            Frames::Sections => {
                let mut buf = [Pose::identity(); MAX_SECTIONS];
                robot.section_poses(counts, &mut buf)?;
                for (p, o) in buf.iter().zip(out.chunks_exact_mut(16)) {
                    write_pose(p, o);
                }
            }
        }
        Ok(())
    }
}

/// All rows of one output kind for a robot of `SECS` sections.
#[inline(always)]
fn run_secs<V: Simd, O: Output, const SECS: usize>(
    t: V::Token,
    robot: &BatchRobot,
    o: &O,
    counts: &[f64],
    out: &mut [f64],
) -> Result<()> {
    let secs: &[Prepared; SECS] = robot.sections[..SECS].try_into().expect("SECS = len");
    let (stride, width) = (3 * SECS, o.width(SECS));
    let n = counts.len() / stride;
    const { assert!(V::N <= LANES) };
    let n_l = V::N;
    let full = n / n_l * n_l;
    let mut first: Option<(usize, Error)> = None;
    let mut redo = |row: usize, out: &mut [f64]| {
        if let Err(e) = o.scalar(
            &robot.robot,
            &counts[row * stride..(row + 1) * stride],
            &mut out[row * width..(row + 1) * width],
        ) {
            first = first.or(Some((row, e)));
        }
    };
    let all = (1u32 << n_l) - 1;
    for b in 0..full / n_l {
        let rows = &counts[b * n_l * stride..(b + 1) * n_l * stride];
        let ok = o.block::<V, SECS>(t, secs, rows, &mut out[b * n_l * width..(b + 1) * n_l * width]);
        if ok & all != all {
            for l in 0..n_l {
                if ok & (1 << l) == 0 {
                    redo(b * n_l + l, out);
                }
            }
        }
    }
    if full < n {
        // the remainder through a zero-padded block (zero counts are a valid shape)
        let rest = n - full;
        let mut c = [0.0f64; LANES * 3 * MAX_SECTIONS];
        c[..rest * stride].copy_from_slice(&counts[full * stride..]);
        let mut buf = [0.0f64; LANES * 16 * MAX_SECTIONS];
        let ok = o.block::<V, SECS>(t, secs, &c[..n_l * stride], &mut buf[..n_l * width]);
        out[full * width..n * width].copy_from_slice(&buf[..rest * width]);
        for l in 0..rest {
            if ok & (1 << l) == 0 {
                redo(full + l, out);
            }
        }
    }
    first.map_or(Ok(()), |(row, error)| Err(BatchError::row(row, error)))
}

#[inline(always)]
fn run<V: Simd, O: Output>(
    t: V::Token,
    robot: &BatchRobot,
    o: &O,
    counts: &[f64],
    out: &mut [f64],
) -> Result<()> {
    let stride = 3 * robot.len;
    let n = counts.len() / stride;
    crate::error::check_len("counts", counts.len(), n * stride)?;
    crate::error::check_len("out", out.len(), n * o.width(robot.len))?;
    if robot.scalar_only {
        let width = o.width(robot.len);
        let mut first = None;
        for (i, (c, d)) in counts
            .chunks_exact(stride)
            .zip(out.chunks_exact_mut(width))
            .enumerate()
        {
            if let Err(e) = o.scalar(&robot.robot, c, d) {
                first = first.or(Some((i, e)));
            }
        }
        return first.map_or(Ok(()), |(row, error)| Err(BatchError::row(row, error)));
    }
    match robot.len {
        1 => run_secs::<V, O, 1>(t, robot, o, counts, out),
        2 => run_secs::<V, O, 2>(t, robot, o, counts, out),
        3 => run_secs::<V, O, 3>(t, robot, o, counts, out),
        4 => run_secs::<V, O, 4>(t, robot, o, counts, out),
        5 => run_secs::<V, O, 5>(t, robot, o, counts, out),
        6 => run_secs::<V, O, 6>(t, robot, o, counts, out),
        7 => run_secs::<V, O, 7>(t, robot, o, counts, out),
        _ => run_secs::<V, O, MAX_SECTIONS>(t, robot, o, counts, out),
    }
}

/// Tip positions for `n` configurations: `counts` row-major, `3 * sections` per row
/// (base to tip); `tips` row-major `n x 3` (m). Agrees with [`Robot::tip`] and
/// [`Robot::pose`] to 1e-12 m.
///
/// `t` is the lane type's proof of its CPU feature (`()` for baseline types). Every row
/// is computed. On failure the first faulty row is returned with the scalar path's error
/// ([`BatchError::Row`], no section); the other rows' outputs are still valid.
#[inline(always)]
pub fn tip_positions<V: Simd>(
    t: V::Token,
    robot: &BatchRobot,
    counts: &[f64],
    tips: &mut [f64],
) -> Result<()> {
    run::<V, Tips>(t, robot, &Tips, counts, tips)
}

/// Frames for `n` configurations as row-major 4x4 homogeneous matrices: the tip frame
/// of eq. 5.46 ([`Frames::Tip`], `n x 16`) or the end frame of every section in the
/// base frame ([`Frames::Sections`], `n x S x 16`, as [`Robot::section_poses`]).
/// Errors as [`tip_positions`].
#[inline(always)]
pub fn poses<V: Simd>(
    t: V::Token,
    robot: &BatchRobot,
    counts: &[f64],
    frames: Frames,
    out: &mut [f64],
) -> Result<()> {
    run::<V, Frames>(t, robot, &frames, counts, out)
}

#[cfg(test)]
pub(crate) mod tests;
