//! A calibrated robot's batches: tip positions and frames (the SIMD kernel for large
//! batches, eq. 5.46), backbone points, section shapes, coverage and tip Jacobians.

use cable_core::nalgebra::Vector3;
use cable_core::{
    chain_backbone, chain_pose, chain_section_poses, Arc, Coverage, Error, Pose, Quantity, Robot,
    MAX_SECTIONS,
};

use crate::cancel::{Watch, CHECK_KERNEL_ROWS};
use crate::error::{check_len, BatchError, Result};
use crate::isa::{run_one, Isa, Job};
use crate::kernel::{write_pose, BatchRobot, Frames, LANES};
use crate::model::coverage_code;
use crate::section::ShapeColumns;
use crate::threads::{block_rows, run_parts, workers, Work};

/// The arcs of one configuration (`3 S` counts), section by section, so that an error
/// names the section. In strict mode, counts outside a section's fitted data are
/// refused.
#[inline]
pub(crate) fn row_arcs(
    robot: &Robot<f64>,
    row: usize,
    counts: &[f64],
    strict: bool,
    arcs: &mut [Arc<f64>; MAX_SECTIONS],
) -> Result<()> {
    for (j, sec) in robot.sections().enumerate() {
        let c = [counts[3 * j], counts[3 * j + 1], counts[3 * j + 2]];
        if strict {
            let cov = sec.coverage(c);
            if cov != Coverage::Covered {
                let range = match (cov, sec.model.domain()) {
                    (Coverage::OutsideRange { channel }, Some(d)) => d.range[channel as usize],
                    _ => [f64::NAN, f64::NAN],
                };
                // NaN counts are "outside the range"; report them as non-finite instead.
                if c.iter().all(|v| v.is_finite()) {
                    return Err(BatchError::Coverage {
                        row,
                        section: j,
                        coverage: cov,
                        counts: c,
                        range,
                    });
                }
            }
        }
        arcs[j] = sec.arc(c).map_err(|error| BatchError::Row {
            row,
            section: Some(j),
            error,
        })?;
    }
    Ok(())
}

fn robot_rows(robot: &Robot<f64>, counts: &[f64]) -> Result<usize> {
    let w = robot.count_len();
    let n = counts.len() / w;
    check_len("counts", counts.len(), w * n)?;
    Ok(n)
}

pub(crate) fn arc_buffer() -> [Arc<f64>; MAX_SECTIONS] {
    [Arc::straight(1.0).unwrap_or_else(|_| unreachable!("1 m is a valid arc length")); MAX_SECTIONS]
}

/// Below this many rows the per-row path is used: preparing the SIMD kernel costs more
/// than it saves.
pub(crate) const SIMD_MIN_ROWS: usize = 64;

/// Tip positions (m) for configurations (`3 S N` counts) into `out` (`3 N`).
///
/// Large batches go through the SIMD kernel ([`tip_positions`]: the CPU's widest
/// instruction set, threads by [`crate::threads`]); errors are the same either way.
/// `strict` (coverage checks) uses the per-row path.
pub fn robot_tip(robot: &Robot<f64>, counts: &[f64], strict: bool, out: &mut [f64]) -> Result<()> {
    let n = robot_rows(robot, counts)?;
    check_len("out", out.len(), 3 * n)?;
    match simd_robot(robot, n, strict) {
        Some(b) => tip_positions(&b, counts, out, Isa::detect(), None),
        None => robot_tip_rows(robot, counts, 0, strict, out),
    }
}

/// The SIMD kernel for a batch of `n` rows, when it applies: not strict (coverage checks
/// are per row), at least [`SIMD_MIN_ROWS`], and every section's model vectorised.
fn simd_robot(robot: &Robot<f64>, n: usize, strict: bool) -> Option<BatchRobot> {
    if strict || n < SIMD_MIN_ROWS {
        return None;
    }
    Some(BatchRobot::new(robot)).filter(|b| b.is_vectorised())
}

/// Tip positions (m) of `counts.len() / (3 S)` configurations through the SIMD kernel,
/// `counts` row-major with `3 S` counts per row (sections base to tip), written
/// row-major to `tips` (n x 3), with instruction set `isa` (the portable kernel where the
/// CPU lacks it).
///
/// `threads`: [`crate::threads::workers`] with [`Work::KERNEL`] (`None`:
/// `CABLE_NUM_THREADS`, else every available core from [`crate::PARALLEL_THRESHOLD`]
/// rows up). On failure, returns the first faulty row (0-based) with the section and the
/// model's error; all other rows are still written.
pub fn tip_positions(
    robot: &BatchRobot,
    counts: &[f64],
    tips: &mut [f64],
    isa: Isa,
    threads: Option<usize>,
) -> Result<()> {
    split(robot, Job::Tips, counts, tips, isa, threads)
}

/// Frames (row-major 4x4 homogeneous matrices) of `counts.len() / (3 S)`
/// configurations through the SIMD kernel: the tip frame of eq. 5.46 ([`Frames::Tip`],
/// n x 16) or the end frame of every section in the base frame ([`Frames::Sections`],
/// n x S x 16). Threads and errors as [`tip_positions`].
pub fn poses(
    robot: &BatchRobot,
    counts: &[f64],
    frames: Frames,
    out: &mut [f64],
    isa: Isa,
    threads: Option<usize>,
) -> Result<()> {
    split(robot, Job::Frames(frames), counts, out, isa, threads)
}

/// Splits a kernel batch into blocks of whole [`LANES`] rows across threads.
fn split(
    robot: &BatchRobot,
    job: Job,
    counts: &[f64],
    out: &mut [f64],
    isa: Isa,
    threads: Option<usize>,
) -> Result<()> {
    let stride = 3 * robot.len();
    let width = job.width(robot.len());
    let n = counts.len() / stride;
    check_len("counts", counts.len(), n * stride)?;
    check_len("out", out.len(), n * width)?;
    let workers = workers(n, threads, Work::KERNEL)?;
    let rows = block_rows(n, workers, LANES);
    let parts = counts
        .chunks(rows * stride)
        .zip(out.chunks_mut(rows * width))
        .enumerate();
    let watch = Watch::current();
    run_parts(parts, |(w, (c, t))| {
        // chunks of whole lanes, with a check of the cancel flag before each
        let chunks = c
            .chunks(CHECK_KERNEL_ROWS * stride)
            .zip(t.chunks_mut(CHECK_KERNEL_ROWS * width));
        for (k, (c, t)) in chunks.enumerate() {
            watch.check()?;
            run_one(isa, job, robot, c, t).map_err(|e| e.shifted(w * rows + k * CHECK_KERNEL_ROWS))?;
        }
        Ok(())
    })
    .map_err(|e| with_section(robot.robot(), counts, e))
}

/// A kernel error names no section: the per-row path of its row does.
fn with_section(robot: &Robot<f64>, counts: &[f64], e: BatchError) -> BatchError {
    let BatchError::Row {
        row, section: None, ..
    } = e
    else {
        return e;
    };
    let w = robot.count_len();
    match row_arcs(
        robot,
        row,
        &counts[row * w..(row + 1) * w],
        false,
        &mut arc_buffer(),
    ) {
        Err(named @ BatchError::Row { .. }) => named,
        _ => e,
    }
}

/// The per-row path of [`robot_tip`]; `first_row` numbers the rows in errors.
pub(crate) fn robot_tip_rows(
    robot: &Robot<f64>,
    counts: &[f64],
    first_row: usize,
    strict: bool,
    out: &mut [f64],
) -> Result<()> {
    let w = robot.count_len();
    let mut arcs = arc_buffer();
    let watch = Watch::current();
    for (i, (c, o)) in counts.chunks_exact(w).zip(out.chunks_exact_mut(3)).enumerate() {
        watch.check_row(i)?;
        row_arcs(robot, first_row + i, c, strict, &mut arcs)?;
        let t = chain_pose(&arcs[..robot.len()], robot.section_offset()).translation;
        o.copy_from_slice(&[t.x, t.y, t.z]);
    }
    Ok(())
}

/// Tip frames (row-major 4x4 homogeneous matrices) into `out` (`16 N`); large batches
/// through the SIMD kernel as [`robot_tip`].
pub fn robot_poses(robot: &Robot<f64>, counts: &[f64], strict: bool, out: &mut [f64]) -> Result<()> {
    let n = robot_rows(robot, counts)?;
    check_len("out", out.len(), 16 * n)?;
    match simd_robot(robot, n, strict) {
        Some(b) => poses(&b, counts, Frames::Tip, out, Isa::detect(), None),
        None => robot_poses_rows(robot, counts, 0, strict, out),
    }
}

pub(crate) fn robot_poses_rows(
    robot: &Robot<f64>,
    counts: &[f64],
    first_row: usize,
    strict: bool,
    out: &mut [f64],
) -> Result<()> {
    let w = robot.count_len();
    let mut arcs = arc_buffer();
    let watch = Watch::current();
    for (i, (c, o)) in counts.chunks_exact(w).zip(out.chunks_exact_mut(16)).enumerate() {
        watch.check_row(i)?;
        row_arcs(robot, first_row + i, c, strict, &mut arcs)?;
        write_pose(&chain_pose(&arcs[..robot.len()], robot.section_offset()), o);
    }
    Ok(())
}

/// The frame at the end of every section, in the base frame (eq. 5.46), into `out`
/// (`16 S N`, section-major within a row); large batches through the SIMD kernel as
/// [`robot_tip`].
pub fn robot_section_poses(robot: &Robot<f64>, counts: &[f64], strict: bool, out: &mut [f64]) -> Result<()> {
    let n = robot_rows(robot, counts)?;
    check_len("out", out.len(), 16 * robot.len() * n)?;
    match simd_robot(robot, n, strict) {
        Some(b) => poses(&b, counts, Frames::Sections, out, Isa::detect(), None),
        None => robot_section_poses_rows(robot, counts, 0, strict, out),
    }
}

pub(crate) fn robot_section_poses_rows(
    robot: &Robot<f64>,
    counts: &[f64],
    first_row: usize,
    strict: bool,
    out: &mut [f64],
) -> Result<()> {
    let s = robot.len();
    let w = robot.count_len();
    let mut arcs = arc_buffer();
    let mut poses = [Pose::identity(); MAX_SECTIONS];
    let watch = Watch::current();
    for (i, (c, o)) in counts
        .chunks_exact(w)
        .zip(out.chunks_exact_mut(16 * s))
        .enumerate()
    {
        watch.check_row(i)?;
        row_arcs(robot, first_row + i, c, strict, &mut arcs)?;
        chain_section_poses(&arcs[..s], robot.section_offset(), &mut poses).map_err(BatchError::Argument)?;
        for (p, o) in poses[..s].iter().zip(o.chunks_exact_mut(16)) {
            write_pose(p, o);
        }
    }
    Ok(())
}

/// Backbone points (m): the base origin, then `k` points per section at arc fractions
/// j/k, into `out` (`3 (1 + S k) N`).
pub fn robot_backbone(
    robot: &Robot<f64>,
    counts: &[f64],
    points_per_section: usize,
    strict: bool,
    out: &mut [f64],
) -> Result<()> {
    if points_per_section == 0 {
        return Err(BatchError::Argument(Error::OutOfDomain(Quantity::ArcFraction)));
    }
    let n = robot_rows(robot, counts)?;
    let s = robot.len();
    let m = 1 + s * points_per_section;
    check_len("out", out.len(), 3 * m * n)?;
    let w = robot.count_len();
    let mut arcs = arc_buffer();
    let mut pts = vec![Vector3::zeros(); m];
    let watch = Watch::current();
    for (i, (c, o)) in counts
        .chunks_exact(w)
        .zip(out.chunks_exact_mut(3 * m))
        .enumerate()
    {
        watch.check_row(i)?;
        row_arcs(robot, i, c, strict, &mut arcs)?;
        chain_backbone(&arcs[..s], robot.section_offset(), points_per_section, &mut pts)
            .map_err(BatchError::Argument)?;
        for (p, o) in pts.iter().zip(o.chunks_exact_mut(3)) {
            o.copy_from_slice(&[p.x, p.y, p.z]);
        }
    }
    Ok(())
}

/// The shape of every section, into columns of `S N` values (index `i S + j`).
pub fn robot_shapes(
    robot: &Robot<f64>,
    counts: &[f64],
    strict: bool,
    mut out: ShapeColumns<'_>,
) -> Result<()> {
    let n = robot_rows(robot, counts)?;
    let s = robot.len();
    out.check(s * n)?;
    let w = robot.count_len();
    let mut arcs = arc_buffer();
    let watch = Watch::current();
    for (i, c) in counts.chunks_exact(w).enumerate() {
        watch.check_row(i)?;
        row_arcs(robot, i, c, strict, &mut arcs)?;
        for (j, a) in arcs[..s].iter().enumerate() {
            out.write(i * s + j, a);
        }
    }
    Ok(())
}

/// Coverage codes ([`coverage_code`]) of every section, into `out` (`S N`).
pub fn robot_coverage(robot: &Robot<f64>, counts: &[f64], out: &mut [u8]) -> Result<()> {
    let n = robot_rows(robot, counts)?;
    let s = robot.len();
    check_len("out", out.len(), s * n)?;
    let w = robot.count_len();
    let watch = Watch::current();
    for (i, (c, o)) in counts.chunks_exact(w).zip(out.chunks_exact_mut(s)).enumerate() {
        watch.check_row(i)?;
        for (j, sec) in robot.sections().enumerate() {
            o[j] = coverage_code(sec.coverage([c[3 * j], c[3 * j + 1], c[3 * j + 2]]));
        }
    }
    Ok(())
}

/// Tip Jacobians d(tip position)/d(counts) (m per count, base frame; [`Robot::tip_jacobian`])
/// for configurations (`3 S N` counts) into `out` (`9 S N`, each a row-major (3, 3 S)
/// matrix: entry (a, k) = d tip_a / d sigma_k, columns 3 j .. 3 j + 3 for section j).
pub fn robot_jacobian(robot: &Robot<f64>, counts: &[f64], out: &mut [f64]) -> Result<()> {
    let n = robot_rows(robot, counts)?;
    let w = robot.count_len();
    check_len("out", out.len(), 3 * w * n)?;
    let mut arcs = arc_buffer();
    let watch = Watch::current();
    for (i, (c, o)) in counts
        .chunks_exact(w)
        .zip(out.chunks_exact_mut(3 * w))
        .enumerate()
    {
        watch.check_row(i)?;
        let j = match robot.tip_jacobian(c) {
            Ok(j) => j,
            Err(e) => {
                // the per-row path fails at the same section and says which
                row_arcs(robot, i, c, false, &mut arcs)?;
                return Err(BatchError::row(i, e));
            }
        };
        for a in 0..3 {
            for k in 0..w {
                o[a * w + k] = j.position[(a, k)];
            }
        }
    }
    Ok(())
}
