//! The outcome of one configuration (one row of a batch) as a small code: the one list
//! of reasons behind `errors="nan"` and `Robot.status` in Python and the `status` column
//! of `cable-cli fk --errors nan`.

use crate::error::{Error, Quantity};
use crate::model::Coverage;

/// Why a row of counts has no result (or [`RowStatus::Ok`] when it has one). The
/// discriminant is the code users see (`Robot.status` in Python); [`RowStatus::name`]
/// is the word of the CLI's `status` column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum RowStatus {
    /// 0: the row has a result.
    Ok = 0,
    /// 1: a count is NaN or infinite.
    NonFiniteCount = 1,
    /// 2: strict mode only: a count lies outside the range its section's model was
    /// fitted on ([`Coverage::OutsideRange`]).
    OutsideRange = 2,
    /// 3: strict mode only: the counts pull a combination of tendons the model never
    /// saw in its fit data ([`Coverage::UnseenPattern`]).
    UnseenPattern = 3,
    /// 4: strict mode only: the counts lie farther from the model's fit data than any
    /// fitted row ([`Coverage::BeyondData`]).
    BeyondData = 4,
    /// 5: a section's model gives length changes (with compression) that leave an arc
    /// length s <= 0 (eq. 5.6): no physical shape. The usual failure of counts far
    /// beyond the data, e.g. all three tendons pulled where the data pull one or two.
    NoArcLength = 5,
    /// 6: a section's model gives non-finite length changes (counts so large that the
    /// polynomial overflows) or the chain a non-finite pose.
    NonFiniteShape = 6,
    /// 7: any other refusal of the model.
    ModelError = 7,
}

impl RowStatus {
    /// Every status, in code order.
    pub const ALL: [RowStatus; 8] = [
        RowStatus::Ok,
        RowStatus::NonFiniteCount,
        RowStatus::OutsideRange,
        RowStatus::UnseenPattern,
        RowStatus::BeyondData,
        RowStatus::NoArcLength,
        RowStatus::NonFiniteShape,
        RowStatus::ModelError,
    ];

    /// The code (the discriminant).
    pub const fn code(self) -> u8 {
        self as u8
    }

    /// The status of a code, `None` for a code no status has.
    pub fn from_code(code: u8) -> Option<Self> {
        Self::ALL.get(code as usize).copied()
    }

    /// The word of the `status` column (`ok`, `no_arc_length`, ...).
    pub const fn name(self) -> &'static str {
        match self {
            RowStatus::Ok => "ok",
            RowStatus::NonFiniteCount => "non_finite_count",
            RowStatus::OutsideRange => "outside_range",
            RowStatus::UnseenPattern => "unseen_pattern",
            RowStatus::BeyondData => "beyond_data",
            RowStatus::NoArcLength => "no_arc_length",
            RowStatus::NonFiniteShape => "non_finite_shape",
            RowStatus::ModelError => "model_error",
        }
    }

    /// The status of a row the model refused with `error`.
    pub fn of_error(error: Error) -> Self {
        match error {
            Error::NonFinite(Quantity::Count) => RowStatus::NonFiniteCount,
            Error::NonPositiveArcLength => RowStatus::NoArcLength,
            Error::NonFinite(_) => RowStatus::NonFiniteShape,
            _ => RowStatus::ModelError,
        }
    }

    /// The status of counts that strict mode refuses for their coverage
    /// ([`RowStatus::Ok`] for [`Coverage::Covered`]).
    pub fn of_coverage(coverage: Coverage) -> Self {
        match coverage {
            Coverage::Covered => RowStatus::Ok,
            Coverage::OutsideRange { .. } => RowStatus::OutsideRange,
            Coverage::UnseenPattern => RowStatus::UnseenPattern,
            Coverage::BeyondData => RowStatus::BeyondData,
        }
    }
}

impl core::fmt::Display for RowStatus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_are_positions_and_names_unique() {
        for (i, s) in RowStatus::ALL.iter().enumerate() {
            assert_eq!(s.code() as usize, i);
            assert_eq!(RowStatus::from_code(i as u8), Some(*s));
        }
        assert_eq!(RowStatus::from_code(8), None);
        for a in RowStatus::ALL {
            for b in RowStatus::ALL {
                assert_eq!(a == b, a.name() == b.name());
            }
        }
        assert_eq!(RowStatus::of_error(Error::NonPositiveArcLength).code(), 5);
        assert_eq!(
            RowStatus::of_error(Error::NonFinite(Quantity::Count)),
            RowStatus::NonFiniteCount
        );
        assert_eq!(
            RowStatus::of_error(Error::NonFinite(Quantity::LengthChange)),
            RowStatus::NonFiniteShape
        );
        assert_eq!(RowStatus::of_coverage(Coverage::UnseenPattern).code(), 3);
    }
}
