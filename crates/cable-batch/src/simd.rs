//! The lane types the kernel runs on: one value per SIMD register, each operation one
//! instruction. [`Simd`] is implemented for `f64` (one lane: the scalar instance, and
//! the fallback off x86_64), [`Sse2`] (two lanes, the x86_64 baseline) and, on x86_64,
//! the crate-private `Avx2` (four lanes with fused multiply-add; only sound inside code compiled with
//! the `avx2` and `fma` target features, which the dispatch in [`crate`] guarantees).
//!
//! The intrinsics are written out rather than left to the auto-vectoriser, which
//! scalarises a block computation whose outputs are strided stores.

use core::ops::{Add, Mul, Neg, Sub};

/// Lanes of f64 for the batch kernel.
pub trait Simd:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Neg<Output = Self>
{
    /// Number of lanes.
    const N: usize;
    /// Every lane `x`.
    fn splat(x: f64) -> Self;
    /// Every lane `x[0]`, from a constant stored four times (one load, which the
    /// compiler folds into the instruction using it).
    fn splat4(x: &[f64; 4]) -> Self;
    /// `self * b + c`, fused where the type is for FMA hardware.
    fn mul_add(self, b: Self, c: Self) -> Self;
    /// Lane `l` from `src[l * stride]` (`src` holds at least `(N - 1) * stride + 1`).
    fn gather(src: &[f64], stride: usize) -> Self;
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
    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn splat4(x: &[f64; 4]) -> Self {
        x[0]
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        self * b + c
    }
    #[inline(always)]
    fn gather(src: &[f64], _: usize) -> Self {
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
pub(crate) use x86::Avx2;
#[cfg(target_arch = "x86_64")]
pub use x86::Sse2;

/// Two lanes in SSE2 registers (unfused: the baseline has no FMA).
#[cfg(not(target_arch = "x86_64"))]
pub type Sse2 = f64;

#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod x86 {
    use super::Simd;
    use core::arch::x86_64::*;
    use core::ops::{Add, Mul, Neg, Sub};

    /// Two f64 lanes in an SSE2 register (the x86_64 baseline), multiply-add unfused.
    #[derive(Debug, Clone, Copy)]
    pub struct Sse2(__m128d);

    // SAFETY (whole impl): SSE2 is part of the x86_64 baseline, so these intrinsics are
    // available on every x86_64 CPU; loads and stores are bounds-checked first.
    impl Simd for Sse2 {
        const N: usize = 2;
        #[inline(always)]
        fn splat(x: f64) -> Self {
            Sse2(unsafe { _mm_set1_pd(x) })
        }
        #[inline(always)]
        fn splat4(x: &[f64; 4]) -> Self {
            Sse2(unsafe { _mm_loadu_pd(x.as_ptr()) })
        }
        #[inline(always)]
        fn mul_add(self, b: Self, c: Self) -> Self {
            Sse2(unsafe { _mm_add_pd(_mm_mul_pd(self.0, b.0), c.0) })
        }
        #[inline(always)]
        fn gather(src: &[f64], stride: usize) -> Self {
            Sse2(unsafe { _mm_set_pd(src[stride], src[0]) })
        }
        #[inline(always)]
        fn scatter(self, dst: &mut [f64], stride: usize) {
            let mut a = [0.0; 2];
            unsafe { _mm_storeu_pd(a.as_mut_ptr(), self.0) };
            dst[0] = a[0];
            dst[stride] = a[1];
        }
        #[inline(always)]
        fn store3(v: [Self; 3], dst: &mut [f64]) {
            let d = &mut dst[..6];
            unsafe {
                let p = d.as_mut_ptr();
                _mm_storeu_pd(p, _mm_unpacklo_pd(v[0].0, v[1].0));
                _mm_storeu_pd(p.add(2), _mm_move_sd(v[0].0, v[2].0));
                _mm_storeu_pd(p.add(4), _mm_unpackhi_pd(v[1].0, v[2].0));
            }
        }
        #[inline(always)]
        fn store4(v: [Self; 4], dst: &mut [f64], stride: usize) {
            let (d0, d1) = dst[..stride + 4].split_at_mut(stride);
            let (d0, d1) = (&mut d0[..4], &mut d1[..4]);
            unsafe {
                _mm_storeu_pd(d0.as_mut_ptr(), _mm_unpacklo_pd(v[0].0, v[1].0));
                _mm_storeu_pd(d0.as_mut_ptr().add(2), _mm_unpacklo_pd(v[2].0, v[3].0));
                _mm_storeu_pd(d1.as_mut_ptr(), _mm_unpackhi_pd(v[0].0, v[1].0));
                _mm_storeu_pd(d1.as_mut_ptr().add(2), _mm_unpackhi_pd(v[2].0, v[3].0));
            }
        }
        #[inline(always)]
        fn valid(s: Self, w: Self, w_max: f64) -> u32 {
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
            Sse2(unsafe { _mm_add_pd(self.0, o.0) })
        }
    }
    impl Sub for Sse2 {
        type Output = Self;
        #[inline(always)]
        fn sub(self, o: Self) -> Self {
            Sse2(unsafe { _mm_sub_pd(self.0, o.0) })
        }
    }
    impl Mul for Sse2 {
        type Output = Self;
        #[inline(always)]
        fn mul(self, o: Self) -> Self {
            Sse2(unsafe { _mm_mul_pd(self.0, o.0) })
        }
    }
    impl Neg for Sse2 {
        type Output = Self;
        #[inline(always)]
        fn neg(self) -> Self {
            Sse2(unsafe { _mm_xor_pd(self.0, _mm_set1_pd(-0.0)) })
        }
    }

    /// Four f64 lanes in an AVX register with fused multiply-add. Only for code compiled
    /// with `avx2,fma` enabled (the dispatch's `#[target_feature]` functions), on a CPU
    /// that has them.
    #[derive(Debug, Clone, Copy)]
    pub(crate) struct Avx2(__m256d);

    // SAFETY (whole impl): used only inside functions compiled for avx2 and fma and
    // called after run-time detection of both; loads and stores are bounds-checked.
    impl Simd for Avx2 {
        const N: usize = 4;
        #[inline(always)]
        fn splat(x: f64) -> Self {
            Avx2(unsafe { _mm256_set1_pd(x) })
        }
        #[inline(always)]
        fn splat4(x: &[f64; 4]) -> Self {
            Avx2(unsafe { _mm256_loadu_pd(x.as_ptr()) })
        }
        #[inline(always)]
        fn mul_add(self, b: Self, c: Self) -> Self {
            Avx2(unsafe { _mm256_fmadd_pd(self.0, b.0, c.0) })
        }
        #[inline(always)]
        fn gather(src: &[f64], stride: usize) -> Self {
            Avx2(unsafe { _mm256_set_pd(src[3 * stride], src[2 * stride], src[stride], src[0]) })
        }
        #[inline(always)]
        fn scatter(self, dst: &mut [f64], stride: usize) {
            let mut a = [0.0; 4];
            unsafe { _mm256_storeu_pd(a.as_mut_ptr(), self.0) };
            dst[0] = a[0];
            dst[stride] = a[1];
            dst[2 * stride] = a[2];
            dst[3 * stride] = a[3];
        }
        #[inline(always)]
        fn store3(v: [Self; 3], dst: &mut [f64]) {
            let d = &mut dst[..12];
            unsafe {
                // a = (x0 y0 x2 y2), c = (z0 x1 z2 x3), e = (y1 z1 y3 z3)
                let a = _mm256_unpacklo_pd(v[0].0, v[1].0);
                let b = _mm256_unpackhi_pd(v[0].0, v[1].0);
                let c = _mm256_unpacklo_pd(v[2].0, b);
                let e = _mm256_unpackhi_pd(b, v[2].0);
                let p = d.as_mut_ptr();
                _mm256_storeu_pd(p, _mm256_permute2f128_pd::<0x20>(a, c));
                _mm256_storeu_pd(p.add(4), _mm256_permute2f128_pd::<0x30>(e, a));
                _mm256_storeu_pd(p.add(8), _mm256_permute2f128_pd::<0x31>(c, e));
            }
        }
        #[inline(always)]
        fn store4(v: [Self; 4], dst: &mut [f64], stride: usize) {
            let d = &mut dst[..3 * stride + 4];
            unsafe {
                // (a0 b0 a2 b2), (a1 b1 a3 b3), (c0 d0 c2 d2), (c1 d1 c3 d3)
                let ab0 = _mm256_unpacklo_pd(v[0].0, v[1].0);
                let ab1 = _mm256_unpackhi_pd(v[0].0, v[1].0);
                let cd0 = _mm256_unpacklo_pd(v[2].0, v[3].0);
                let cd1 = _mm256_unpackhi_pd(v[2].0, v[3].0);
                let p = d.as_mut_ptr();
                _mm256_storeu_pd(p, _mm256_permute2f128_pd::<0x20>(ab0, cd0));
                _mm256_storeu_pd(p.add(stride), _mm256_permute2f128_pd::<0x20>(ab1, cd1));
                _mm256_storeu_pd(p.add(2 * stride), _mm256_permute2f128_pd::<0x31>(ab0, cd0));
                _mm256_storeu_pd(p.add(3 * stride), _mm256_permute2f128_pd::<0x31>(ab1, cd1));
            }
        }
        #[inline(always)]
        fn valid(s: Self, w: Self, w_max: f64) -> u32 {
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
            Avx2(unsafe { _mm256_add_pd(self.0, o.0) })
        }
    }
    impl Sub for Avx2 {
        type Output = Self;
        #[inline(always)]
        fn sub(self, o: Self) -> Self {
            Avx2(unsafe { _mm256_sub_pd(self.0, o.0) })
        }
    }
    impl Mul for Avx2 {
        type Output = Self;
        #[inline(always)]
        fn mul(self, o: Self) -> Self {
            Avx2(unsafe { _mm256_mul_pd(self.0, o.0) })
        }
    }
    impl Neg for Avx2 {
        type Output = Self;
        #[inline(always)]
        fn neg(self) -> Self {
            Avx2(unsafe { _mm256_xor_pd(self.0, _mm256_set1_pd(-0.0)) })
        }
    }
}

/// Two lane values side by side: twice the lanes, two independent instruction streams
/// per operation (more work in flight for out-of-order cores).
#[derive(Debug, Clone, Copy)]
pub struct Pair<V>(V, V);

impl<V: Simd> Simd for Pair<V> {
    const N: usize = 2 * V::N;
    #[inline(always)]
    fn splat(x: f64) -> Self {
        Pair(V::splat(x), V::splat(x))
    }
    #[inline(always)]
    fn splat4(x: &[f64; 4]) -> Self {
        Pair(V::splat4(x), V::splat4(x))
    }
    #[inline(always)]
    fn mul_add(self, b: Self, c: Self) -> Self {
        Pair(self.0.mul_add(b.0, c.0), self.1.mul_add(b.1, c.1))
    }
    #[inline(always)]
    fn gather(src: &[f64], stride: usize) -> Self {
        Pair(V::gather(src, stride), V::gather(&src[V::N * stride..], stride))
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
