//! The lane types the kernel runs on: one value per SIMD register, each operation one
//! instruction. [`Simd`] is implemented for `f64` (one lane: the scalar instance, and
//! the fallback off x86_64), [`Sse2`] (two lanes, the x86_64 baseline) and, on x86_64,
//! [`Avx2`] (four lanes with fused multiply-add).
//!
//! A lane type whose instructions are not in the compilation target's baseline cannot
//! exist without proof that the CPU has them: every [`Avx2`] value carries an
//! [`Avx2Fma`] token, a zero-sized value that only [`Avx2Fma::try_new`] makes, after
//! run-time detection of AVX2 and FMA; the constructors ([`Simd::splat`],
//! [`Simd::gather`], ...) take the type's [`Simd::Token`] and every operation gets it
//! from its operands. Safe code therefore cannot run an AVX2 instruction on a CPU
//! without AVX2. (For speed, [`crate`] still runs the kernel inside functions compiled
//! with `#[target_feature(enable = "avx2,fma")]`, so the intrinsics inline.)
//!
//! The intrinsics are written out rather than left to the auto-vectoriser, which
//! scalarises a block computation whose outputs are strided stores.

use cable_core::tip::ArcLane;
use core::ops::{Add, Mul, Neg, Sub};

/// Lanes of f64 for the batch kernel.
pub trait Simd:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Neg<Output = Self> + ArcLane
{
    /// Number of lanes.
    const N: usize;
    /// The proof that the CPU runs this type's instructions (`()` for types of the
    /// compilation target's baseline).
    type Token: Copy + core::fmt::Debug;
    /// The token this value was made with.
    fn token(self) -> Self::Token;
    /// Every lane `x`.
    fn splat(t: Self::Token, x: f64) -> Self;
    /// Every lane `x[0]`, from a constant stored four times (one load, which the
    /// compiler folds into the instruction using it).
    fn splat4(t: Self::Token, x: &[f64; 4]) -> Self;
    /// Lane `l` from `src[l * stride]` (`src` holds at least `(N - 1) * stride + 1`).
    fn gather(t: Self::Token, src: &[f64], stride: usize) -> Self;
    /// Writes lane `l` to `dst[l * stride]`.
    fn scatter(self, dst: &mut [f64], stride: usize);
    /// Writes lane `l` of `v[0..3]` to `dst[3 l..3 l + 3]` (x, y, z of each
    /// configuration side by side).
    fn store3(v: [Self; 3], dst: &mut [f64]);
    /// Writes lane `l` of `v[0..4]` to `dst[l * stride..l * stride + 4]` (a transpose:
    /// four values of one configuration side by side).
    fn store4(v: [Self; 4], dst: &mut [f64], stride: usize);
    /// Bit `l` set where lane `l` has `s > 0`, `s < inf` and `w <= w_max` (false for NaN).
    fn valid(s: Self, w: Self, w_max: f64) -> u32;
}

impl Simd for f64 {
    const N: usize = 1;
    type Token = ();
    #[inline(always)]
    fn token(self) {}
    #[inline(always)]
    fn splat(_: (), x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn splat4(_: (), x: &[f64; 4]) -> Self {
        x[0]
    }
    #[inline(always)]
    fn gather(_: (), src: &[f64], _: usize) -> Self {
        src[0]
    }
    #[inline(always)]
    fn scatter(self, dst: &mut [f64], _: usize) {
        dst[0] = self;
    }
    #[inline(always)]
    fn store3(v: [Self; 3], dst: &mut [f64]) {
        dst[..3].copy_from_slice(&v);
    }
    #[inline(always)]
    fn store4(v: [Self; 4], dst: &mut [f64], _: usize) {
        dst[..4].copy_from_slice(&v);
    }
    #[inline(always)]
    fn valid(s: Self, w: Self, w_max: f64) -> u32 {
        ((s > 0.0) & (s < f64::INFINITY) & (w <= w_max)) as u32
    }
}

#[cfg(target_arch = "x86_64")]
pub use x86::{Avx2, Avx2Fma, Sse2};

/// Two lanes in SSE2 registers (unfused: the baseline has no FMA).
#[cfg(not(target_arch = "x86_64"))]
pub type Sse2 = f64;

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod x86;

/// Two lane values side by side: twice the lanes, two independent instruction streams
/// per operation (more work in flight for out-of-order cores).
#[derive(Debug, Clone, Copy)]
pub struct Pair<V>(V, V);

impl<V: Simd> ArcLane for Pair<V> {
    #[inline(always)]
    fn lit_like(self, x: f64) -> Self {
        Self::splat(self.token(), x)
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        Pair(self.0.mul_add(b.0, c.0), self.1.mul_add(b.1, c.1))
    }
}

impl<V: Simd> Simd for Pair<V> {
    const N: usize = 2 * V::N;
    type Token = V::Token;
    #[inline(always)]
    fn token(self) -> V::Token {
        self.0.token()
    }
    #[inline(always)]
    fn splat(t: V::Token, x: f64) -> Self {
        Pair(V::splat(t, x), V::splat(t, x))
    }
    #[inline(always)]
    fn splat4(t: V::Token, x: &[f64; 4]) -> Self {
        Pair(V::splat4(t, x), V::splat4(t, x))
    }
    #[inline(always)]
    fn gather(t: V::Token, src: &[f64], stride: usize) -> Self {
        Pair(
            V::gather(t, src, stride),
            V::gather(t, &src[V::N * stride..], stride),
        )
    }
    #[inline(always)]
    fn scatter(self, dst: &mut [f64], stride: usize) {
        self.0.scatter(dst, stride);
        self.1.scatter(&mut dst[V::N * stride..], stride);
    }
    #[inline(always)]
    fn store3(v: [Self; 3], dst: &mut [f64]) {
        V::store3(v.map(|p| p.0), dst);
        V::store3(v.map(|p| p.1), &mut dst[3 * V::N..]);
    }
    #[inline(always)]
    fn store4(v: [Self; 4], dst: &mut [f64], stride: usize) {
        V::store4(v.map(|p| p.0), dst, stride);
        V::store4(v.map(|p| p.1), &mut dst[V::N * stride..], stride);
    }
    #[inline(always)]
    fn valid(s: Self, w: Self, w_max: f64) -> u32 {
        V::valid(s.0, w.0, w_max) | V::valid(s.1, w.1, w_max) << V::N
    }
}

impl<V: Simd> Add for Pair<V> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        Pair(self.0 + o.0, self.1 + o.1)
    }
}
impl<V: Simd> Sub for Pair<V> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        Pair(self.0 - o.0, self.1 - o.1)
    }
}
impl<V: Simd> Mul for Pair<V> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        Pair(self.0 * o.0, self.1 * o.1)
    }
}
impl<V: Simd> Neg for Pair<V> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Pair(-self.0, -self.1)
    }
}
