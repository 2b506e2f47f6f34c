//! The number type of the model and the few special functions it needs.
//!
//! Every formula in this crate is written once, generic over [`Real`], so the same code
//! runs as `f32` on a microcontroller with a single-precision FPU and as `f64` on a
//! host. Every transcendental goes through [`math`], which calls `libm` explicitly: the
//! results do not change with the features other crates turn on in a build (nalgebra's
//! own `sin` switches between libm and the platform's libm when `std` is unified in).

use nalgebra::RealField;

/// Keeps [`Real`] to the two types it is written and tested for.
mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for f64 {}
}

/// A floating-point type the model can be evaluated in: `f32` or `f64`. Sealed: the
/// constants and accuracy statements of the crate are stated for these two types only,
/// so no other type can implement it.
pub trait Real: RealField + Copy + sealed::Sealed {
    /// Converts an `f64` constant to this type (rounding for `f32`).
    fn lit(x: f64) -> Self;
    /// Converts to `f64` (exact for both implementors).
    fn to_f64(self) -> f64;
    /// Machine epsilon of the type.
    const EPSILON: Self;
    /// Below this |x| sin(x)/x is evaluated by its series; chosen so that the first omitted
    /// term, x^6/5040, is below the type's epsilon.
    const SINC_SERIES_LIMIT: Self;
    #[doc(hidden)]
    fn libm_sin(self) -> Self;
    #[doc(hidden)]
    fn libm_cos(self) -> Self;
    #[doc(hidden)]
    fn libm_sqrt(self) -> Self;
    #[doc(hidden)]
    fn libm_atan2(self, x: Self) -> Self;
    #[doc(hidden)]
    fn libm_hypot(self, y: Self) -> Self;
    #[doc(hidden)]
    fn libm_asin(self) -> Self;
}

macro_rules! libm_impl {
    ($t:ty, $sin:ident, $cos:ident, $sqrt:ident, $atan2:ident, $hypot:ident, $asin:ident) => {
        #[inline(always)]
        fn libm_sin(self) -> Self {
            libm::$sin(self)
        }
        #[inline(always)]
        fn libm_cos(self) -> Self {
            libm::$cos(self)
        }
        #[inline(always)]
        fn libm_sqrt(self) -> Self {
            libm::$sqrt(self)
        }
        #[inline(always)]
        fn libm_atan2(self, x: Self) -> Self {
            libm::$atan2(self, x)
        }
        #[inline(always)]
        fn libm_hypot(self, y: Self) -> Self {
            libm::$hypot(self, y)
        }
        #[inline(always)]
        fn libm_asin(self) -> Self {
            libm::$asin(self)
        }
    };
}

/// The float functions of the model, always from `libm` (see the module docs).
pub mod math {
    use super::Real;

    /// sin(x)
    #[inline(always)]
    pub fn sin<T: Real>(x: T) -> T {
        x.libm_sin()
    }
    /// cos(x)
    #[inline(always)]
    pub fn cos<T: Real>(x: T) -> T {
        x.libm_cos()
    }
    /// (sin(x), cos(x))
    #[inline(always)]
    pub fn sin_cos<T: Real>(x: T) -> (T, T) {
        (x.libm_sin(), x.libm_cos())
    }
    /// Square root.
    #[inline(always)]
    pub fn sqrt<T: Real>(x: T) -> T {
        x.libm_sqrt()
    }
    /// atan2(y, x) in (-pi, pi].
    #[inline(always)]
    pub fn atan2<T: Real>(y: T, x: T) -> T {
        y.libm_atan2(x)
    }
    /// sqrt(x² + y²) without overflow.
    #[inline(always)]
    pub fn hypot<T: Real>(x: T, y: T) -> T {
        x.libm_hypot(y)
    }
    /// asin(x)
    #[inline(always)]
    pub fn asin<T: Real>(x: T) -> T {
        x.libm_asin()
    }
}

impl Real for f64 {
    #[inline(always)]
    fn lit(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    const EPSILON: Self = f64::EPSILON;
    // (5040 * 2.2e-16)^(1/6) = 0.0102
    const SINC_SERIES_LIMIT: Self = 1.0e-2;
    libm_impl!(f64, sin, cos, sqrt, atan2, hypot, asin);
}

impl Real for f32 {
    #[inline(always)]
    fn lit(x: f64) -> Self {
        x as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self as f64
    }
    const EPSILON: Self = f32::EPSILON;
    // (5040 * 1.2e-7)^(1/6) = 0.29
    const SINC_SERIES_LIMIT: Self = 0.25;
    libm_impl!(f32, sinf, cosf, sqrtf, atan2f, hypotf, asinf);
}

/// sin(x)/x, equal to 1 at x = 0, accurate to a few ulp of `T` for all finite x.
///
/// For |x| below [`Real::SINC_SERIES_LIMIT`] the Taylor series
/// 1 - x²/6 + x⁴/120 is used; its truncation error x⁶/5040 is below epsilon there.
#[inline]
pub fn sinc<T: Real>(x: T) -> T {
    if x.abs() < T::SINC_SERIES_LIMIT {
        let x2 = x * x;
        T::one() - x2 / T::lit(6.0) * (T::one() - x2 / T::lit(20.0))
    } else {
        math::sin(x) / x
    }
}

/// Maps an angle from `atan2` onto (-pi, pi] and turns -0 into +0, so that the straight
/// configuration reports a plane angle of exactly 0.
#[inline]
pub(crate) fn normalize_plane_angle<T: Real>(theta: T) -> T {
    if theta <= -T::pi() {
        T::pi()
    } else {
        // Adding +0 turns a negative zero into a positive one.
        theta + T::zero()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Test vectors of sinc against values computed independently to 17 digits.
    #[test]
    fn sinc_vectors_f64() {
        let table: [(f64, f64); 6] = [
            (0.0, 1.0),
            (1.0e-8, 1.0),
            (9.9e-3, 0.999_983_665_080_049_4),
            (1.0e-2, 0.999_983_333_416_666_5),
            (1.0, 0.841_470_984_807_896_5),
            (3.0, 0.047_040_002_686_622_4),
        ];
        for (x, want) in table {
            let got = sinc(x);
            // documented bound: 4 ulp relative
            assert!(
                ((got - want) / want).abs() < 4.0 * f64::EPSILON,
                "sinc({x}) = {got}, want {want}"
            );
            assert_eq!(sinc(-x), got, "sinc is even");
        }
    }

    #[test]
    fn sinc_continuous_across_series_switch_f64_f32() {
        let l = f64::SINC_SERIES_LIMIT;
        let below = sinc(l * (1.0 - 1e-12));
        let above = sinc(l);
        assert!((below - above).abs() < 4.0 * f64::EPSILON);
        let lf = f32::SINC_SERIES_LIMIT;
        let below = sinc(lf * (1.0 - 1e-6));
        let above = sinc(lf);
        assert!((below - above).abs() < 4.0 * f32::EPSILON);
        // f32 against f64 reference over a sweep
        for i in 0..2000 {
            let x = i as f64 * 1.7e-3;
            let r = sinc(x);
            let got = sinc(x as f32) as f64;
            assert!((got - r).abs() < 4.0 * f32::EPSILON as f64, "x={x}");
        }
    }

    #[test]
    fn plane_angle_normalisation() {
        assert_eq!(
            normalize_plane_angle(-core::f64::consts::PI),
            core::f64::consts::PI
        );
        assert!(normalize_plane_angle(-0.0f64).is_sign_positive());
        assert_eq!(normalize_plane_angle(0.5f64), 0.5);
    }
}
