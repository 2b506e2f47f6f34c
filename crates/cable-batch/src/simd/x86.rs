//! The x86_64 lane types: [`Sse2`] (the baseline) and [`Avx2`] (behind its [`Avx2Fma`]
//! token).

use super::Simd;
use cable_core::tip::ArcLane;
use core::arch::x86_64::*;
use core::ops::{Add, Mul, Neg, Sub};

/// Two f64 lanes in an SSE2 register (the x86_64 baseline), multiply-add unfused.
#[derive(Debug, Clone, Copy)]
pub struct Sse2(__m128d);

/// Applies an SSE2 intrinsic expression to make an [`Sse2`].
macro_rules! sse2 {
    ($e:expr) => {
        // SAFETY: SSE2 is part of the x86_64 baseline (every x86_64 CPU has it), and
        // this intrinsic only reads and writes registers.
        Sse2(unsafe { $e })
    };
}

impl ArcLane for Sse2 {
    #[inline(always)]
    fn lit_like(self, x: f64) -> Self {
        Self::splat((), x)
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        sse2!(_mm_add_pd(_mm_mul_pd(self.0, b.0), c.0))
    }
}

impl Simd for Sse2 {
    const N: usize = 2;
    type Token = ();
    #[inline(always)]
    fn token(self) {}
    #[inline(always)]
    fn splat(_: (), x: f64) -> Self {
        sse2!(_mm_set1_pd(x))
    }
    #[inline(always)]
    fn splat4(_: (), x: &[f64; 4]) -> Self {
        // SAFETY: SSE2 is baseline; the load reads 2 of the 4 values behind a reference.
        Sse2(unsafe { _mm_loadu_pd(x.as_ptr()) })
    }
    #[inline(always)]
    fn gather(_: (), src: &[f64], stride: usize) -> Self {
        sse2!(_mm_set_pd(src[stride], src[0]))
    }
    #[inline(always)]
    fn scatter(self, dst: &mut [f64], stride: usize) {
        let mut a = [0.0; 2];
        // SAFETY: SSE2 is baseline; the store writes the 2 values of the local `a`.
        unsafe { _mm_storeu_pd(a.as_mut_ptr(), self.0) };
        dst[0] = a[0];
        dst[stride] = a[1];
    }
    #[inline(always)]
    fn store3(v: [Self; 3], dst: &mut [f64]) {
        let d = &mut dst[..6];
        let p = d.as_mut_ptr();
        // SAFETY: SSE2 is baseline; the three stores write d[0..2], d[2..4], d[4..6],
        // inside `d`, which holds 6 values (the slice above checked it).
        unsafe {
            _mm_storeu_pd(p, _mm_unpacklo_pd(v[0].0, v[1].0));
            _mm_storeu_pd(p.add(2), _mm_move_sd(v[0].0, v[2].0));
            _mm_storeu_pd(p.add(4), _mm_unpackhi_pd(v[1].0, v[2].0));
        }
    }
    #[inline(always)]
    fn store4(v: [Self; 4], dst: &mut [f64], stride: usize) {
        let (d0, d1) = dst[..stride + 4].split_at_mut(stride);
        let (d0, d1) = (&mut d0[..4], &mut d1[..4]);
        // SAFETY: SSE2 is baseline; each store writes 2 values at offset 0 or 2 of `d0`
        // or `d1`, which hold 4 values each (the slices above checked it).
        unsafe {
            _mm_storeu_pd(d0.as_mut_ptr(), _mm_unpacklo_pd(v[0].0, v[1].0));
            _mm_storeu_pd(d0.as_mut_ptr().add(2), _mm_unpacklo_pd(v[2].0, v[3].0));
            _mm_storeu_pd(d1.as_mut_ptr(), _mm_unpackhi_pd(v[0].0, v[1].0));
            _mm_storeu_pd(d1.as_mut_ptr().add(2), _mm_unpackhi_pd(v[2].0, v[3].0));
        }
    }
    #[inline(always)]
    fn valid(s: Self, w: Self, w_max: f64) -> u32 {
        // SAFETY: SSE2 is baseline; register operations only.
        unsafe {
            let ok = _mm_and_pd(
                _mm_and_pd(
                    _mm_cmpgt_pd(s.0, _mm_setzero_pd()),
                    _mm_cmplt_pd(s.0, _mm_set1_pd(f64::INFINITY)),
                ),
                _mm_cmple_pd(w.0, _mm_set1_pd(w_max)),
            );
            _mm_movemask_pd(ok) as u32
        }
    }
}

impl Add for Sse2 {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        sse2!(_mm_add_pd(self.0, o.0))
    }
}
impl Sub for Sse2 {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        sse2!(_mm_sub_pd(self.0, o.0))
    }
}
impl Mul for Sse2 {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        sse2!(_mm_mul_pd(self.0, o.0))
    }
}
impl Neg for Sse2 {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        sse2!(_mm_xor_pd(self.0, _mm_set1_pd(-0.0)))
    }
}

/// Proof that this CPU has AVX2 and FMA: a zero-sized value that only
/// [`Avx2Fma::try_new`] makes, after run-time detection of both features.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Avx2Fma(());

impl Avx2Fma {
    /// The token, if this CPU has AVX2 and FMA.
    #[inline]
    pub fn try_new() -> Option<Self> {
        (std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"))
            .then_some(Avx2Fma(()))
    }
}

/// Four f64 lanes in an AVX register with fused multiply-add. Every value carries the
/// [`Avx2Fma`] token it was made with, so one exists only on a CPU with AVX2 and FMA.
#[derive(Debug, Clone, Copy)]
pub struct Avx2(__m256d, Avx2Fma);

/// Applies an AVX2/FMA intrinsic expression to make an [`Avx2`] with token `$t`.
macro_rules! avx2 {
    ($t:expr, $e:expr) => {{
        let t: Avx2Fma = $t;
        // SAFETY: `t` is an `Avx2Fma`, which exists only once `Avx2Fma::try_new` has
        // detected AVX2 and FMA on this CPU; this intrinsic only reads and writes
        // registers.
        Avx2(unsafe { $e }, t)
    }};
}

impl ArcLane for Avx2 {
    #[inline(always)]
    fn lit_like(self, x: f64) -> Self {
        Self::splat(self.1, x)
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        avx2!(self.1, _mm256_fmadd_pd(self.0, b.0, c.0))
    }
}

impl Simd for Avx2 {
    const N: usize = 4;
    type Token = Avx2Fma;
    #[inline(always)]
    fn token(self) -> Avx2Fma {
        self.1
    }
    #[inline(always)]
    fn splat(t: Avx2Fma, x: f64) -> Self {
        avx2!(t, _mm256_set1_pd(x))
    }
    #[inline(always)]
    fn splat4(t: Avx2Fma, x: &[f64; 4]) -> Self {
        // SAFETY: `t` proves AVX2 (see `Avx2Fma`); the load reads the 4 values behind a
        // reference to `[f64; 4]`.
        Avx2(unsafe { _mm256_loadu_pd(x.as_ptr()) }, t)
    }
    #[inline(always)]
    fn gather(t: Avx2Fma, src: &[f64], stride: usize) -> Self {
        avx2!(
            t,
            _mm256_set_pd(src[3 * stride], src[2 * stride], src[stride], src[0])
        )
    }
    #[inline(always)]
    fn scatter(self, dst: &mut [f64], stride: usize) {
        let mut a = [0.0; 4];
        // SAFETY: `self.1` proves AVX2 (see `Avx2Fma`); the store writes the 4 values of
        // the local `a`.
        unsafe { _mm256_storeu_pd(a.as_mut_ptr(), self.0) };
        dst[0] = a[0];
        dst[stride] = a[1];
        dst[2 * stride] = a[2];
        dst[3 * stride] = a[3];
    }
    #[inline(always)]
    fn store3(v: [Self; 3], dst: &mut [f64]) {
        let d = &mut dst[..12];
        let p = d.as_mut_ptr();
        // SAFETY: `v[0].1` proves AVX2 (see `Avx2Fma`); the three stores write d[0..4],
        // d[4..8] and d[8..12], inside `d`, which holds 12 values (checked above).
        unsafe {
            // a = (x0 y0 x2 y2), c = (z0 x1 z2 x3), e = (y1 z1 y3 z3)
            let a = _mm256_unpacklo_pd(v[0].0, v[1].0);
            let b = _mm256_unpackhi_pd(v[0].0, v[1].0);
            let c = _mm256_unpacklo_pd(v[2].0, b);
            let e = _mm256_unpackhi_pd(b, v[2].0);
            _mm256_storeu_pd(p, _mm256_permute2f128_pd::<0x20>(a, c));
            _mm256_storeu_pd(p.add(4), _mm256_permute2f128_pd::<0x30>(e, a));
            _mm256_storeu_pd(p.add(8), _mm256_permute2f128_pd::<0x31>(c, e));
        }
    }
    #[inline(always)]
    fn store4(v: [Self; 4], dst: &mut [f64], stride: usize) {
        let d = &mut dst[..3 * stride + 4];
        let p = d.as_mut_ptr();
        // SAFETY: `v[0].1` proves AVX2 (see `Avx2Fma`); the stores write 4 values at
        // offsets 0, stride, 2 stride and 3 stride of `d`, which holds 3 stride + 4
        // values (checked above).
        unsafe {
            // (a0 b0 a2 b2), (a1 b1 a3 b3), (c0 d0 c2 d2), (c1 d1 c3 d3)
            let ab0 = _mm256_unpacklo_pd(v[0].0, v[1].0);
            let ab1 = _mm256_unpackhi_pd(v[0].0, v[1].0);
            let cd0 = _mm256_unpacklo_pd(v[2].0, v[3].0);
            let cd1 = _mm256_unpackhi_pd(v[2].0, v[3].0);
            _mm256_storeu_pd(p, _mm256_permute2f128_pd::<0x20>(ab0, cd0));
            _mm256_storeu_pd(p.add(stride), _mm256_permute2f128_pd::<0x20>(ab1, cd1));
            _mm256_storeu_pd(p.add(2 * stride), _mm256_permute2f128_pd::<0x31>(ab0, cd0));
            _mm256_storeu_pd(p.add(3 * stride), _mm256_permute2f128_pd::<0x31>(ab1, cd1));
        }
    }
    #[inline(always)]
    fn valid(s: Self, w: Self, w_max: f64) -> u32 {
        // SAFETY: `s.1` proves AVX2 (see `Avx2Fma`); register operations only.
        unsafe {
            let ok = _mm256_and_pd(
                _mm256_and_pd(
                    _mm256_cmp_pd::<_CMP_GT_OQ>(s.0, _mm256_setzero_pd()),
                    _mm256_cmp_pd::<_CMP_LT_OQ>(s.0, _mm256_set1_pd(f64::INFINITY)),
                ),
                _mm256_cmp_pd::<_CMP_LE_OQ>(w.0, _mm256_set1_pd(w_max)),
            );
            _mm256_movemask_pd(ok) as u32
        }
    }
}

impl Add for Avx2 {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        avx2!(self.1, _mm256_add_pd(self.0, o.0))
    }
}
impl Sub for Avx2 {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        avx2!(self.1, _mm256_sub_pd(self.0, o.0))
    }
}
impl Mul for Avx2 {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        avx2!(self.1, _mm256_mul_pd(self.0, o.0))
    }
}
impl Neg for Avx2 {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        avx2!(self.1, _mm256_xor_pd(self.0, _mm256_set1_pd(-0.0)))
    }
}
