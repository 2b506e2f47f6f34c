//! Inverse kinematics of many targets at once, split across threads.

use cable_core::nalgebra::Vector3;
use cable_core::{IkSolver, IkTarget, MAX_COUNTS};

use crate::cancel::Watch;
use crate::error::{check_len, BatchError, Result};
use crate::threads::{block_rows, run_parts, workers, Work};

/// Output columns of a batch of inverse kinematics, `N` rows.
#[derive(Debug)]
pub struct IkColumns<'a> {
    /// Counts (`3 S N`), 3 per section, base to tip.
    pub counts: &'a mut [f64],
    /// Distance from the achieved tip to the target (m), `N`.
    pub residual: &'a mut [f64],
    /// Whether the target was reached to the solver's tolerance, `N`.
    pub converged: &'a mut [bool],
}

/// Inverse kinematics ([`IkSolver::solve`], position targets) for every row of `targets`
/// (`3 N`, m, base frame), each row warm-started from (and regularised towards) its row of
/// `initial` (`3 S N` counts; all zeros when `None`). Rows are independent, so they are
/// split into contiguous blocks over scoped threads sharing the solver, as many as
/// [`crate::threads::workers`] gives with [`Work::SOLVER`] (`threads = None`:
/// `CABLE_NUM_THREADS`, else every available core); the results do not depend on the
/// number of threads. An unreachable target is not an error: its row gets the closest
/// configuration and `converged = false`. Errors: non-finite targets or initial counts,
/// first failing row.
pub fn robot_ik(
    solver: &IkSolver<f64>,
    targets: &[f64],
    initial: Option<&[f64]>,
    threads: Option<usize>,
    out: IkColumns<'_>,
) -> Result<()> {
    let w = solver.robot().count_len();
    let n = targets.len() / 3;
    check_len("targets", targets.len(), 3 * n)?;
    if let Some(init) = initial {
        check_len("initial", init.len(), w * n)?;
    }
    check_len("counts", out.counts.len(), w * n)?;
    check_len("residual", out.residual.len(), n)?;
    check_len("converged", out.converged.len(), n)?;
    let workers = workers(n, threads, Work::SOLVER)?;
    let block = block_rows(n, workers, Work::SOLVER.granule);
    let IkColumns {
        counts,
        residual,
        converged,
    } = out;
    let parts = targets
        .chunks(3 * block)
        .zip(counts.chunks_mut(w * block))
        .zip(residual.chunks_mut(block).zip(converged.chunks_mut(block)))
        .enumerate();
    run_parts(parts, |(b, ((t, c), (r, v)))| {
        let init = initial.map(|i| &i[b * block * w..(b * block * w + c.len())]);
        let cols = IkColumns {
            counts: c,
            residual: r,
            converged: v,
        };
        ik_rows(solver, t, init, cols).map_err(|e| e.shifted(b * block))
    })
}

/// The rows of one block of [`robot_ik`], numbered from 0 in errors.
fn ik_rows(
    solver: &IkSolver<f64>,
    targets: &[f64],
    initial: Option<&[f64]>,
    out: IkColumns<'_>,
) -> Result<()> {
    let w = solver.robot().count_len();
    let zeros = [0.0; MAX_COUNTS];
    let watch = Watch::current();
    for (row, t) in targets.chunks_exact(3).enumerate() {
        // tens of microseconds per row: a check before each
        watch.check()?;
        if !t.iter().all(|v| v.is_finite()) {
            return Err(BatchError::NonFiniteTarget { row });
        }
        let i = row;
        let current = match initial {
            Some(init) => &init[i * w..(i + 1) * w],
            None => &zeros[..w],
        };
        let target = IkTarget::position(Vector3::new(t[0], t[1], t[2]));
        let sol = solver
            .solve(&target, current)
            .map_err(|e| BatchError::row(row, e))?;
        out.counts[i * w..(i + 1) * w].copy_from_slice(sol.counts());
        out.residual[i] = sol.residual;
        out.converged[i] = sol.converged;
    }
    Ok(())
}
