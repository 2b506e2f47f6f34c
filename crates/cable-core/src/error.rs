//! Typed errors of the model. Small `Copy` enums with no strings, so they cost nothing on
//! a microcontroller; `Display` names the offending quantity.

use core::fmt;

/// A named input quantity, used by [`Error`] to say which value was wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Quantity {
    /// Relaxed section length L0 (m).
    Length,
    /// Tendon (cross-section) radius r (m).
    TendonRadius,
    /// Angular position of a tendon around the backbone (rad).
    TendonAngle,
    /// A tendon length change (m).
    LengthChange,
    /// Section compression c (m).
    Compression,
    /// Curvature kappa (1/m).
    Curvature,
    /// Bending angle phi (rad).
    BendingAngle,
    /// Bending-plane angle theta (rad).
    PlaneAngle,
    /// Arc length s (m).
    ArcLength,
    /// Radius of curvature lambda (m).
    Radius,
    /// An encoder count.
    Count,
    /// A model coefficient.
    Coefficient,
    /// A fitting target value.
    Target,
    /// Image chord width W (m).
    ImageWidth,
    /// Image sagitta height H (m).
    ImageHeight,
    /// Arc fraction along a section, in \[0, 1\].
    ArcFraction,
    /// Inter-section offset angle (rad).
    SectionOffset,
}

impl Quantity {
    /// The name used in messages, with the unit.
    pub const fn name(self) -> &'static str {
        match self {
            Quantity::Length => "section length L0 (m)",
            Quantity::TendonRadius => "tendon radius r (m)",
            Quantity::TendonAngle => "tendon angle (rad)",
            Quantity::LengthChange => "tendon length change (m)",
            Quantity::Compression => "compression c (m)",
            Quantity::Curvature => "curvature (1/m)",
            Quantity::BendingAngle => "bending angle phi (rad)",
            Quantity::PlaneAngle => "bending-plane angle theta (rad)",
            Quantity::ArcLength => "arc length s (m)",
            Quantity::Radius => "radius of curvature lambda (m)",
            Quantity::Count => "encoder count",
            Quantity::Coefficient => "model coefficient",
            Quantity::Target => "fit target",
            Quantity::ImageWidth => "image width W (m)",
            Quantity::ImageHeight => "image height H (m)",
            Quantity::ArcFraction => "arc fraction",
            Quantity::SectionOffset => "section offset angle (rad)",
        }
    }
}

/// Everything that can go wrong in the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Error {
    /// An input was NaN or infinite.
    NonFinite(Quantity),
    /// An input that must be positive was zero or negative.
    NotPositive(Quantity),
    /// An input that must not be negative was negative.
    Negative(Quantity),
    /// An input was outside its documented domain (for example an arc fraction outside
    /// \[0, 1\]).
    OutOfDomain(Quantity),
    /// Two tendons sit at the same angle (or the three are collinear through the axis), so
    /// length changes do not determine the shape.
    DegenerateTendonLayout,
    /// The length changes (with compression) give an arc length s <= 0: no physical shape.
    NonPositiveArcLength,
    /// A tendon length change is larger in magnitude than the section's relaxed length
    /// L0: outside the physical domain of a section shape ([`crate::Section::physical_arc`]).
    /// `tendon` is 0-based.
    LengthChangeBeyondSection {
        /// Which tendon (0-based).
        tendon: u8,
    },
    /// The radius of curvature lambda is smaller than the tendon radius r: a tendon on
    /// the inside of the bend would need a negative length (eq. 5.20), outside the
    /// physical domain of a section shape ([`crate::Section::physical_arc`]).
    RadiusBelowTendonRadius,
    /// The image measurement describes more than a half circle (H > W/2), where
    /// eqs. 5.39-5.40 do not apply.
    ImageBeyondHalfCircle,
    /// A robot needs between 1 and [`crate::MAX_SECTIONS`] sections.
    SectionCount,
    /// The number of counts does not match 3 per section.
    CountsLength,
    /// An output slice is too short.
    OutputLength,
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::NonFinite(q) => write!(f, "{} is not finite", q.name()),
            Error::NotPositive(q) => write!(f, "{} must be positive", q.name()),
            Error::Negative(q) => write!(f, "{} must not be negative", q.name()),
            Error::OutOfDomain(q) => write!(f, "{} is out of its domain", q.name()),
            Error::DegenerateTendonLayout => {
                f.write_str("tendon angles are degenerate: length changes do not determine the shape")
            }
            Error::NonPositiveArcLength => {
                f.write_str("length changes give a non-positive arc length (no physical shape)")
            }
            Error::LengthChangeBeyondSection { tendon } => write!(
                f,
                "the length change of tendon {} is larger in magnitude than the section length L0 (no physical shape)",
                tendon + 1
            ),
            Error::RadiusBelowTendonRadius => f.write_str(
                "the radius of curvature lambda is smaller than the tendon radius r (a tendon would need a negative length, eq. 5.20)",
            ),
            Error::ImageBeyondHalfCircle => {
                f.write_str("image height exceeds half the width: the arc is more than a half circle")
            }
            Error::SectionCount => write!(f, "a robot has 1 to {} sections", crate::MAX_SECTIONS),
            Error::CountsLength => f.write_str("expected exactly 3 encoder counts per section"),
            Error::OutputLength => f.write_str("output buffer is too short"),
        }
    }
}

/// Returns `Err(NonFinite(q))` unless `x` is finite.
#[inline]
pub(crate) fn finite<T: crate::Real>(x: T, q: Quantity) -> Result<T, Error> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(Error::NonFinite(q))
    }
}

/// Returns `Err` unless `x` is finite and > 0.
#[inline]
pub(crate) fn positive<T: crate::Real>(x: T, q: Quantity) -> Result<T, Error> {
    let x = finite(x, q)?;
    if x > T::zero() {
        Ok(x)
    } else {
        Err(Error::NotPositive(q))
    }
}

impl core::error::Error for Error {}
