//! Per-row outcomes of robot batches: the [`RowStatus`] of every row, and the
//! `errors="nan"` mode that computes the good rows exactly as the strict batch does and
//! leaves the failing rows NaN.

use std::borrow::Cow;

use cable_core::{Robot, RowStatus};

use crate::error::{check_len, BatchError, Result};
use crate::robot::{arc_buffer, row_arcs};

/// The status a batch error gives its row, `None` for an error that is not about one row
/// (an argument, a slice length).
pub fn status_of(e: &BatchError) -> Option<RowStatus> {
    match e {
        BatchError::Row { error, .. } => Some(RowStatus::of_error(*error)),
        BatchError::Coverage { coverage, .. } => Some(RowStatus::of_coverage(*coverage)),
        _ => None,
    }
}

/// The [`RowStatus`] code of every configuration (`3 S N` counts) into `out` (`N`): 0
/// where the batch (with `strict` coverage checks or not) gives a result, else the reason
/// the per-row path refuses it.
pub fn robot_status(robot: &Robot<f64>, counts: &[f64], strict: bool, out: &mut [u8]) -> Result<()> {
    let w = robot.count_len();
    let n = counts.len() / w;
    check_len("counts", counts.len(), w * n)?;
    check_len("out", out.len(), n)?;
    let mut arcs = arc_buffer();
    for (i, (c, o)) in counts.chunks_exact(w).zip(out.iter_mut()).enumerate() {
        *o = match row_arcs(robot, i, c, strict, &mut arcs) {
            Ok(()) => RowStatus::Ok.code(),
            Err(e) => status_of(&e).ok_or(e)?.code(),
        };
    }
    Ok(())
}

/// The rows of a batch that give a result, for `errors="nan"`: run the batch on
/// [`GoodRows::counts`] (the good rows only, in order), then [`GoodRows::scatter`] each
/// output into the full-size array, NaN in the failing rows.
#[derive(Debug, Clone)]
pub struct GoodRows {
    /// Row index of each good row; `None` when every row is good.
    good: Option<Vec<usize>>,
    rows: usize,
}

impl GoodRows {
    /// The good rows of `counts` (`3 S N`), with every row's status code in `status`
    /// (`N`, as [`robot_status`]).
    pub fn new(robot: &Robot<f64>, counts: &[f64], strict: bool, status: &mut [u8]) -> Result<Self> {
        robot_status(robot, counts, strict, status)?;
        let rows = status.len();
        let good = status
            .iter()
            .any(|&s| s != 0)
            .then(|| (0..rows).filter(|&i| status[i] == 0).collect());
        Ok(Self { good, rows })
    }

    /// Rows of the full batch.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Good rows.
    pub fn len(&self) -> usize {
        self.good.as_ref().map_or(self.rows, Vec::len)
    }

    /// Whether no row is good.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The counts of the good rows (`3 S` per row), borrowed when every row is good.
    pub fn counts<'a>(&self, counts: &'a [f64], count_len: usize) -> Cow<'a, [f64]> {
        match &self.good {
            None => Cow::Borrowed(counts),
            Some(g) => Cow::Owned(
                g.iter()
                    .flat_map(|&i| &counts[i * count_len..(i + 1) * count_len])
                    .copied()
                    .collect(),
            ),
        }
    }

    /// Writes `compact` (`width` values per good row) into `out` (`width` per row of the
    /// full batch), NaN in every failing row.
    pub fn scatter(&self, compact: &[f64], width: usize, out: &mut [f64]) -> Result<()> {
        check_len("compact", compact.len(), width * self.len())?;
        check_len("out", out.len(), width * self.rows)?;
        match &self.good {
            None => out.copy_from_slice(compact),
            Some(g) => {
                out.fill(f64::NAN);
                for (k, &i) in g.iter().enumerate() {
                    out[i * width..(i + 1) * width].copy_from_slice(&compact[k * width..(k + 1) * width]);
                }
            }
        }
        Ok(())
    }
}
