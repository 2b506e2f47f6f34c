//! Starts: the seed table of the model's own tips over its calibrated region, and the
//! nearest seeds of a target (module docs of [`super`]).
//!
//! Built once per solver (and again when its limits or envelopes change), in fixed
//! capacity: per section a pool of at most [`SEED_POOL`] supported counts (the
//! training rows the section's envelope keeps, up to seven eighths of the pool, then a grid over each supported face of
//! the count box, inside the envelope, added farthest-first), and at most [`SEED_TABLE`]
//! robot configurations combining one pool entry per section, each with its tip. A
//! solve starts from the configurations whose tips are nearest its target.

use nalgebra::Vector3;

use super::{CoverageEnvelope, SectionLimits};
use crate::jacobian::MAX_COUNTS;
use crate::robot::{Robot, MAX_SECTIONS};
use crate::Real;

/// Robot configurations a seed table holds, with their tips.
pub const SEED_TABLE: usize = 1024;
/// Counts per section a seed table draws its configurations from (at most; robots of
/// more than three sections share [`SEED_POOL_TOTAL`] equally).
pub const SEED_POOL: usize = 256;
/// Counts all sections' pools hold together.
pub const SEED_POOL_TOTAL: usize = 3 * SEED_POOL;
/// Upper bound on [`super::IkOptions::max_starts`].
pub const MAX_STARTS: usize = 16;
/// Seeds a solve considers, nearest first; those too close in counts to a start already
/// tried are skipped, so the starts stay diverse.
pub const NEAREST_SEEDS: usize = 32;
/// Grid levels per free channel of a face (0, 1/4, ..., 1 of the channel's range).
const GRID_LEVELS: usize = 5;
/// Grid candidates per section: every face's points (at most 8 faces of 5³).
const GRID_CAPACITY: usize = 8 * GRID_LEVELS * GRID_LEVELS * GRID_LEVELS;

/// The seed table of a solver: supported configurations of the robot with their tips
/// (module docs). Deterministic: the same robot, limits and envelopes give the same
/// table.
#[derive(Debug, Clone, PartialEq)]
pub struct SeedTable<T: Real> {
    /// The sections' pools one after the other: section j's from `pool_start[j]`.
    pool: [[T; 3]; SEED_POOL_TOTAL],
    pool_start: [usize; MAX_SECTIONS],
    pool_len: [usize; MAX_SECTIONS],
    /// Per configuration, the pool index of each section.
    entries: [[u8; MAX_SECTIONS]; SEED_TABLE],
    /// Tips by coordinate (separate arrays, so the nearest-tip scan vectorises).
    tip_x: [T; SEED_TABLE],
    tip_y: [T; SEED_TABLE],
    tip_z: [T; SEED_TABLE],
    len: usize,
    sections: usize,
}

impl<T: Real> SeedTable<T> {
    /// The table for `robot` with these limits and envelopes (one per section).
    pub(super) fn build(
        robot: &Robot<T>,
        limits: &[SectionLimits<T>; MAX_SECTIONS],
        envelopes: &[Option<CoverageEnvelope<T>>; MAX_SECTIONS],
    ) -> Self {
        let sections = robot.len();
        let mut t = Self {
            pool: [[T::zero(); 3]; SEED_POOL_TOTAL],
            pool_start: [0; MAX_SECTIONS],
            pool_len: [0; MAX_SECTIONS],
            entries: [[0; MAX_SECTIONS]; SEED_TABLE],
            tip_x: [T::zero(); SEED_TABLE],
            tip_y: [T::zero(); SEED_TABLE],
            tip_z: [T::zero(); SEED_TABLE],
            len: 0,
            sections,
        };
        let cap = SEED_POOL.min(SEED_POOL_TOTAL / sections.max(1));
        let mut used = 0;
        for j in 0..sections {
            t.pool_start[j] = used;
            let out = &mut t.pool[used..used + cap];
            t.pool_len[j] = section_pool(&limits[j], envelopes[j].as_ref(), out);
            if t.pool_len[j] == 0 {
                return t;
            }
            used += t.pool_len[j];
        }
        let product = t.pool_len[..sections]
            .iter()
            .fold(1usize, |p, &l| p.saturating_mul(l));
        // every combination when they fit; else the tip section cycles through its pool
        // and the others are drawn by a fixed hash
        let attempts = if product <= SEED_TABLE {
            product
        } else {
            2 * SEED_TABLE
        };
        let mut x = [T::zero(); MAX_COUNTS];
        let n = 3 * sections;
        for a in 0..attempts {
            if t.len == SEED_TABLE {
                break;
            }
            let mut idx = [0u8; MAX_SECTIONS];
            let mut rest = a;
            for j in 0..sections {
                let l = t.pool_len[j];
                let i = if product <= SEED_TABLE {
                    let i = rest % l;
                    rest /= l;
                    i
                } else if j + 1 == sections {
                    a % l
                } else {
                    (splitmix(a as u64 * 8 + j as u64) % l as u64) as usize
                };
                idx[j] = i as u8;
                x[3 * j..3 * j + 3].copy_from_slice(&t.pool[t.pool_start[j] + i]);
            }
            if let Ok(p) = robot.tip(&x[..n]) {
                if p.iter().all(|v| v.is_finite()) {
                    let k = t.len;
                    t.entries[k] = idx;
                    t.tip_x[k] = p.x;
                    t.tip_y[k] = p.y;
                    t.tip_z[k] = p.z;
                    t.len += 1;
                }
            }
        }
        t
    }

    /// Number of configurations (at most [`SEED_TABLE`]).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the table is empty (only for a robot with a section that has no
    /// supported counts).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The number of counts section `section`'s pool holds (at most [`SEED_POOL`]).
    pub fn pool_len(&self, section: usize) -> usize {
        self.pool_len.get(section).copied().unwrap_or(0)
    }

    /// The counts of section `section`'s pool.
    pub fn pool(&self, section: usize) -> &[[T; 3]] {
        match (self.pool_start.get(section), self.pool_len.get(section)) {
            (Some(&s), Some(&l)) => &self.pool[s..s + l],
            _ => &[],
        }
    }

    /// Configuration `i`: its counts (3 per section, zeros past the robot's count) and
    /// its tip (m).
    pub fn get(&self, i: usize) -> Option<([T; MAX_COUNTS], Vector3<T>)> {
        (i < self.len).then(|| {
            (
                self.counts(i),
                Vector3::new(self.tip_x[i], self.tip_y[i], self.tip_z[i]),
            )
        })
    }

    /// The counts of configuration `i` (`i < len`).
    pub(super) fn counts(&self, i: usize) -> [T; MAX_COUNTS] {
        let mut x = [T::zero(); MAX_COUNTS];
        for j in 0..self.sections {
            let p = self.pool_start[j] + self.entries[i][j] as usize;
            x[3 * j..3 * j + 3].copy_from_slice(&self.pool[p]);
        }
        x
    }

    /// The squared distance of every configuration's tip to `p`, into `out` (the first
    /// `len` entries), and the index of the nearest (ties: lower index; `usize::MAX` for
    /// an empty table) with its squared distance. One pass over coordinate arrays, so it
    /// vectorises.
    pub(super) fn distances(&self, p: &Vector3<T>, out: &mut [T; SEED_TABLE]) -> (usize, T) {
        let (xs, ys, zs) = (
            &self.tip_x[..self.len],
            &self.tip_y[..self.len],
            &self.tip_z[..self.len],
        );
        for (((d, &x), &y), &z) in out[..self.len].iter_mut().zip(xs).zip(ys).zip(zs) {
            let (dx, dy, dz) = (x - p.x, y - p.y, z - p.z);
            *d = dx * dx + dy * dy + dz * dz;
        }
        let mut best = (usize::MAX, T::one() / T::zero());
        for (i, &d) in out[..self.len].iter().enumerate() {
            if d < best.1 {
                best = (i, d);
            }
        }
        best
    }

    /// The indices of the [`NEAREST_SEEDS`] smallest of `dist` (from
    /// [`Self::distances`]), nearest first (ties: lower index); `usize::MAX` past the
    /// table's end.
    pub(super) fn nearest(&self, dist: &[T; SEED_TABLE]) -> [usize; NEAREST_SEEDS] {
        let mut idx = [usize::MAX; NEAREST_SEEDS];
        let mut best = [T::one() / T::zero(); NEAREST_SEEDS];
        for (i, &d) in dist[..self.len].iter().enumerate() {
            if !(d < best[NEAREST_SEEDS - 1]) {
                continue;
            }
            let mut k = NEAREST_SEEDS - 1;
            while k > 0 && d < best[k - 1] {
                best[k] = best[k - 1];
                idx[k] = idx[k - 1];
                k -= 1;
            }
            best[k] = d;
            idx[k] = i;
        }
        idx
    }
}

/// The pool of one section (module docs); returns its length.
fn section_pool<T: Real>(
    lim: &SectionLimits<T>,
    env: Option<&CoverageEnvelope<T>>,
    out: &mut [[T; 3]],
) -> usize {
    let capacity = out.len();
    let supported = |c: [T; 3]| lim.contains(c) && env.is_none_or(|e| e.contains(c));
    // the grid over every supported face, inside the envelope
    let mut grid = [[T::zero(); 3]; GRID_CAPACITY];
    let mut grid_len = 0;
    let top = |i: usize| {
        if lim.upper[i].is_finite() {
            lim.upper[i]
        } else {
            lim.lower[i] + T::lit(100.0)
        }
    };
    for face in 0..8u8 {
        if lim.faces & (1 << face) == 0 {
            continue;
        }
        let levels = |i: usize| if face & (1 << i) != 0 { GRID_LEVELS } else { 1 };
        for a in 0..levels(0) {
            for b in 0..levels(1) {
                for c in 0..levels(2) {
                    let at = |i: usize, l: usize| {
                        let f = T::lit(l as f64 / (GRID_LEVELS - 1) as f64);
                        lim.lower[i] + (top(i) - lim.lower[i]) * f
                    };
                    let p = lim.project([at(0, a), at(1, b), at(2, c)], face);
                    if supported(p) && !grid[..grid_len].contains(&p) {
                        grid[grid_len] = p;
                        grid_len += 1;
                    }
                }
            }
        }
    }
    // the training rows first (up to their share when there are grid points)
    let mut len = 0;
    if let Some(e) = env {
        // the training rows may take all but an eighth of the pool when there are grid
        // points
        let cap = if grid_len > 0 {
            capacity - capacity / 8
        } else {
            capacity
        };
        for &c in e.seeds() {
            if len == cap {
                break;
            }
            if supported(c) {
                out[len] = c;
                len += 1;
            }
        }
    }
    // then the grid points, farthest first from what the pool holds (in range units)
    let scale: [T; 3] = core::array::from_fn(|i| lim.scale(i));
    let dist = |a: &[T; 3], b: &[T; 3]| {
        (0..3).fold(T::zero(), |acc, i| {
            let d = (a[i] - b[i]) / scale[i];
            acc + d * d
        })
    };
    let mut nearest = [T::one() / T::zero(); GRID_CAPACITY];
    for (g, m) in grid[..grid_len].iter().zip(nearest.iter_mut()) {
        for p in &out[..len] {
            *m = m.min(dist(g, p));
        }
    }
    while len < capacity {
        let mut best: Option<usize> = None;
        for (k, &m) in nearest[..grid_len].iter().enumerate() {
            if m > T::zero() && best.is_none_or(|b| m > nearest[b]) {
                best = Some(k);
            }
        }
        let Some(b) = best else { break };
        let p = grid[b];
        out[len] = p;
        len += 1;
        for (g, m) in grid[..grid_len].iter().zip(nearest.iter_mut()) {
            *m = m.min(dist(g, &p));
        }
    }
    len
}

/// SplitMix64: a fixed integer hash, for deterministic mixing.
pub(super) fn splitmix(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}
