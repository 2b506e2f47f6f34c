//! `RobotCore`: a calibrated robot and its batches, and the timing helper of the
//! benchmarks.

use std::path::PathBuf;
use std::sync::OnceLock;
use std::time::Instant;

use cable_batch::ik::IkColumns;
use cable_batch::robot as batch;
use cable_batch::status::GoodRows;
use cable_batch::BatchError;
use cable_core::{IkSolver, Robot};
use cable_io::CalibrationFile;
use numpy::{PyArrayDyn, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::arrays::*;
use crate::calibration::SectionCore;
use crate::errors::*;
use crate::interrupt::{detach_interruptible, KERNEL_ROWS, PER_ROW_ROWS, SOLVER_ROWS};

/// `strict` coverage checks, and `errors="nan"` (`nan`) of a robot batch.
#[derive(Debug, Clone, Copy)]
struct RowMode {
    strict: bool,
    nan: bool,
}

/// A calibrated multi-section cable and the calibration file it came from. Private: use
/// `cable.Robot`.
#[pyclass(name = "RobotCore", module = "cable._cable", frozen)]
#[derive(Debug)]
pub(crate) struct RobotCore {
    file: CalibrationFile,
    robot: Robot<f64>,
    /// Names the file in errors.
    source: String,
    /// The inverse-kinematics solver (`cable_calib::ik::solver`), built on first use; boxed,
    /// it is about 125 KB.
    solver: OnceLock<Box<IkSolver<f64>>>,
}

impl RobotCore {
    pub(crate) fn from_file(file: CalibrationFile, source: &str) -> PyResult<Self> {
        let robot = file.to_robot(source).map_err(io_error)?;
        Ok(Self {
            file,
            robot,
            source: source.to_string(),
            solver: OnceLock::new(),
        })
    }

    pub(crate) fn solver(&self, py: Python<'_>) -> PyResult<&IkSolver<f64>> {
        if let Some(s) = self.solver.get() {
            return Ok(s);
        }
        let built = py
            .detach(|| cable_calib::ik::solver(&self.file, &self.source))
            .map_err(calib_error)?;
        Ok(self.solver.get_or_init(|| built))
    }

    pub(crate) fn counts_rows(&self, counts: &PyReadonlyArrayDyn<'_, f64>) -> PyResult<usize> {
        rows_of(counts, "counts", self.robot.count_len())
    }

    /// A robot batch of `per_row` outputs per configuration (output shape `(N,) +
    /// row_shape`), by `run` over counts and an output slice. With `nan`
    /// (`errors="nan"`), only the rows that give a result are computed (by `run`, so
    /// exactly as the strict batch) and the others are NaN.
    fn rows_batch<'py>(
        &self,
        py: Python<'py>,
        counts: &PyReadonlyArrayDyn<'py, f64>,
        RowMode { strict, nan }: RowMode,
        what: &str,
        row_shape: &[usize],
        run: impl Fn(&[f64], &mut [f64]) -> Result<(), BatchError> + Sync,
    ) -> PyResult<F64Array<'py>> {
        let n = self.counts_rows(counts)?;
        let shape: Vec<usize> = [n].iter().chain(row_shape).copied().collect();
        let per_row = out_len::<f64>(what, row_shape)?;
        let mut out = zeros(what, &shape)?;
        let cv = counts.as_array();
        let c = c_order(&cv);
        // long enough to watch for Ctrl-C: by rows, or by output (backbones)
        let long = n >= if strict { PER_ROW_ROWS } else { KERNEL_ROWS }
            || n.saturating_mul(per_row) >= 3 * PER_ROW_ROWS;
        if !nan {
            detach_interruptible(py, long, || run(&c, &mut out))?.map_err(batch_error)?;
            return Ok(new_array(py, out, &shape));
        }
        let mut status = zeros("status", &[n])?;
        let good = detach_interruptible(py, long, || GoodRows::new(&self.robot, &c, strict, &mut status))?
            .map_err(batch_error)?;
        let mut compact = zeros(what, &[good.len(), per_row])?;
        detach_interruptible(py, long, || {
            run(&good.counts(&c, self.robot.count_len()), &mut compact)?;
            good.scatter(&compact, per_row, &mut out)
        })?
        .map_err(batch_error)?;
        Ok(new_array(py, out, &shape))
    }
}

#[pymethods]
impl RobotCore {
    /// from_json(text, source="<string>")
    /// --
    ///
    /// A robot from calibration-file JSON text.
    #[staticmethod]
    #[pyo3(signature = (text, source="<string>"))]
    fn from_json(text: &str, source: &str) -> PyResult<Self> {
        let file = CalibrationFile::parse(text, source).map_err(io_error)?;
        Self::from_file(file, source)
    }

    /// load(path)
    /// --
    ///
    /// A robot from a calibration file.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let file = CalibrationFile::load(&path).map_err(io_error)?;
        Self::from_file(file, &path.display().to_string())
    }

    /// save(path)
    /// --
    ///
    /// Writes the calibration file.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        self.file.save(&path).map_err(io_error)
    }

    /// to_json()
    /// --
    ///
    /// The calibration file as pretty JSON text.
    fn to_json(&self) -> String {
        self.file.to_json()
    }

    /// from_sections(sections, section_offset, name=None, description=None)
    /// --
    ///
    /// A robot from `SectionCore`s, base to tip, validated as a file would be.
    #[staticmethod]
    #[pyo3(signature = (sections, section_offset, name=None, description=None))]
    fn from_sections(
        py: Python<'_>,
        sections: Vec<PyRef<'_, SectionCore>>,
        section_offset: f64,
        name: Option<String>,
        description: Option<String>,
    ) -> PyResult<Self> {
        let file = CalibrationFile {
            format: cable_io::calibration::FORMAT.to_string(),
            version: 1,
            name,
            description,
            section_offset_rad: Some(section_offset),
            sections: sections.iter().map(|s| s.to_entry(py)).collect(),
        };
        Self::from_file(file, "<Robot.from_sections>")
    }

    /// The file's name field, or None.
    #[getter]
    fn name(&self) -> Option<String> {
        self.file.name.clone()
    }

    /// The file's description field, or None.
    #[getter]
    fn description(&self) -> Option<String> {
        self.file.description.clone()
    }

    /// The sections of the file, base to tip (new `SectionCore`s).
    #[getter]
    fn section_entries(&self, py: Python<'_>) -> PyResult<Vec<SectionCore>> {
        self.file
            .sections
            .iter()
            .map(|e| SectionCore::from_entry(py, e))
            .collect()
    }

    #[getter]
    fn sections(&self) -> usize {
        self.robot.len()
    }

    #[getter]
    fn section_offset(&self) -> f64 {
        self.robot.section_offset()
    }

    /// tip(counts, strict=False, nan=False)
    /// --
    ///
    /// (N, 3) tip positions (m) for counts (N, 3 S); with `nan`, failing rows are NaN.
    #[pyo3(signature = (counts, strict=false, nan=false))]
    fn tip<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
        strict: bool,
        nan: bool,
    ) -> PyResult<F64Array<'py>> {
        self.rows_batch(py, &counts, RowMode { strict, nan }, "tips", &[3], |c, o| {
            batch::robot_tip(&self.robot, c, strict, o)
        })
    }

    /// tip_cov(counts, strict=False)
    /// --
    ///
    /// (tips (N, 3) m, covariances (N, 3, 3) m^2) of a new measurement for counts
    /// (N, 3 S), by `Robot::tip_with_covariance` (each section's predictive covariance
    /// carried through the chain of eq. 5.46): +inf where unbounded, NaN where a model
    /// has no uncertainty.
    #[pyo3(signature = (counts, strict=false))]
    fn tip_cov<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
        strict: bool,
    ) -> PyResult<(F64Array<'py>, F64Array<'py>)> {
        let n = self.counts_rows(&counts)?;
        let w = self.robot.count_len();
        let cv = counts.as_array();
        let mut tips = zeros("tips", &[n, 3])?;
        let mut cov = zeros("covariances", &[n, 3, 3])?;
        detach_interruptible(py, n >= PER_ROW_ROWS, || {
            let c = c_order(&cv);
            // the checks (and errors) of `tip`: non-finite counts, no shape, strict coverage
            batch::robot_tip(&self.robot, &c, strict, &mut tips)?;
            for (i, row) in c.chunks_exact(w).enumerate() {
                if i.is_multiple_of(cable_batch::cancel::CHECK_ROWS) && cable_batch::cancel::is_cancelled() {
                    return Err(BatchError::Cancelled);
                }
                let p = self
                    .robot
                    .tip_with_covariance(row)
                    .map_err(|error| BatchError::Row {
                        row: i,
                        section: None,
                        error,
                    })?;
                tips[3 * i..3 * i + 3].copy_from_slice(&[p.tip.x, p.tip.y, p.tip.z]);
                for a in 0..3 {
                    for b in 0..3 {
                        cov[9 * i + 3 * a + b] = p.covariance[(a, b)];
                    }
                }
            }
            Ok(())
        })?
        .map_err(batch_error)?;
        Ok((new_array(py, tips, &[n, 3]), new_array(py, cov, &[n, 3, 3])))
    }

    /// poses(counts, strict=False, nan=False)
    /// --
    ///
    /// (N, 4, 4) tip frames; with `nan`, failing rows are NaN.
    #[pyo3(signature = (counts, strict=false, nan=false))]
    fn poses<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
        strict: bool,
        nan: bool,
    ) -> PyResult<F64Array<'py>> {
        self.rows_batch(py, &counts, RowMode { strict, nan }, "poses", &[4, 4], |c, o| {
            batch::robot_poses(&self.robot, c, strict, o)
        })
    }

    /// section_poses(counts, strict=False, nan=False)
    /// --
    ///
    /// (N, S, 4, 4) section end frames in the base frame; with `nan`, failing rows are
    /// NaN.
    #[pyo3(signature = (counts, strict=false, nan=false))]
    fn section_poses<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
        strict: bool,
        nan: bool,
    ) -> PyResult<F64Array<'py>> {
        let s = self.robot.len();
        self.rows_batch(
            py,
            &counts,
            RowMode { strict, nan },
            "section poses",
            &[s, 4, 4],
            |c, o| batch::robot_section_poses(&self.robot, c, strict, o),
        )
    }

    /// backbone(counts, points_per_section, strict=False, nan=False)
    /// --
    ///
    /// (N, 1 + S k, 3) backbone points (m); with `nan`, failing rows are NaN. Sizes are
    /// checked before anything is allocated.
    #[pyo3(signature = (counts, points_per_section, strict=false, nan=false))]
    fn backbone<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
        points_per_section: usize,
        strict: bool,
        nan: bool,
    ) -> PyResult<F64Array<'py>> {
        let m = self
            .robot
            .len()
            .checked_mul(points_per_section)
            .and_then(|p| p.checked_add(1))
            .ok_or_else(|| {
                ShapeError::new_err((
                    format!("backbone: {points_per_section} points per section is too many for any array"),
                    None::<usize>,
                    None::<usize>,
                ))
            })?;
        self.rows_batch(
            py,
            &counts,
            RowMode { strict, nan },
            "backbone",
            &[m, 3],
            |c, o| batch::robot_backbone(&self.robot, c, points_per_section, strict, o),
        )
    }

    /// shapes(counts, strict=False, nan=False)
    /// --
    ///
    /// Section shapes (curvature, phi, theta, arc_length, radius), each (N, S); with
    /// `nan`, failing rows are NaN.
    #[pyo3(signature = (counts, strict=false, nan=false))]
    fn shapes<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
        strict: bool,
        nan: bool,
    ) -> PyResult<ShapeArrays<'py>> {
        let n = self.counts_rows(&counts)?;
        let s = self.robot.len();
        let mut out = ShapeBuffers::new("shapes", &[n, s])?;
        let cv = counts.as_array();
        let c = c_order(&cv);
        if !nan {
            detach_interruptible(py, n >= PER_ROW_ROWS, || {
                batch::robot_shapes(&self.robot, &c, strict, out.columns())
            })?
            .map_err(batch_error)?;
            return Ok(out.into_arrays(py, &[n, s]));
        }
        let mut status = zeros("status", &[n])?;
        let good = detach_interruptible(py, n >= PER_ROW_ROWS, || {
            GoodRows::new(&self.robot, &c, strict, &mut status)
        })?
        .map_err(batch_error)?;
        let mut compact = ShapeBuffers::new("shapes", &[good.len(), s])?;
        detach_interruptible(py, n >= PER_ROW_ROWS, || {
            batch::robot_shapes(
                &self.robot,
                &good.counts(&c, self.robot.count_len()),
                strict,
                compact.columns(),
            )?;
            compact.scatter(&good, s, &mut out)
        })?
        .map_err(batch_error)?;
        Ok(out.into_arrays(py, &[n, s]))
    }

    /// status(counts, strict=False)
    /// --
    ///
    /// (N,) uint8 `RowStatus` codes of counts (N, 3 S): 0 where the batch gives a result.
    #[pyo3(signature = (counts, strict=false))]
    fn status<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
        strict: bool,
    ) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
        let n = self.counts_rows(&counts)?;
        let mut out = zeros("status", &[n])?;
        let cv = counts.as_array();
        py.detach(|| cable_batch::status::robot_status(&self.robot, &c_order(&cv), strict, &mut out))
            .map_err(batch_error)?;
        Ok(u8_array(py, out, &[n]))
    }

    /// jacobian(counts)
    /// --
    ///
    /// (N, 3, 3 S) tip Jacobians d(tip)/d(counts) (m per count) for counts (N, 3 S).
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<F64Array<'py>> {
        let n = self.counts_rows(&counts)?;
        let w = self.robot.count_len();
        let cv = counts.as_array();
        let mut out = zeros("jacobians", &[n, 3, w])?;
        detach_interruptible(py, n >= PER_ROW_ROWS, || {
            batch::robot_jacobian(&self.robot, &c_order(&cv), &mut out)
        })?
        .map_err(batch_error)?;
        Ok(new_array(py, out, &[n, 3, w]))
    }

    /// ik(targets, initial=None, threads=0)
    /// --
    ///
    /// Inverse kinematics of (N, 3) target tip positions (m), each row started from its row
    /// of `initial` (N, 3 S) (zeros when None), on `threads` threads (0: CABLE_NUM_THREADS, else all cores):
    /// (counts (N, 3 S), residual (N,) in m, converged (N,) bool).
    #[pyo3(signature = (targets, initial=None, threads=0))]
    fn ik<'py>(
        &self,
        py: Python<'py>,
        targets: PyReadonlyArrayDyn<'py, f64>,
        initial: Option<PyReadonlyArrayDyn<'py, f64>>,
        threads: usize,
    ) -> PyResult<(F64Array<'py>, F64Array<'py>, Bound<'py, PyArrayDyn<bool>>)> {
        let n = rows_of(&targets, "targets", 3)?;
        let w = self.robot.count_len();
        if let Some(i) = &initial {
            let m = rows_of(i, "initial", w)?;
            if m != n {
                return Err(ShapeError::new_err((
                    format!("initial: expected shape ({n}, {w}) to match targets, got shape ({m}, {w})"),
                    None::<usize>,
                    None::<usize>,
                )));
            }
        }
        let solver = self.solver(py)?;
        let tv = targets.as_array();
        let iv = initial.as_ref().map(|i| i.as_array());
        let (mut counts, mut residual, mut converged) = (
            zeros("counts", &[n, w])?,
            zeros("residual", &[n])?,
            zeros("converged", &[n])?,
        );
        detach_interruptible(py, n >= SOLVER_ROWS, || {
            let t = c_order(&tv);
            let i = iv.as_ref().map(c_order);
            cable_batch::ik::robot_ik(
                solver,
                &t,
                i.as_deref(),
                Some(threads).filter(|&t| t > 0),
                IkColumns {
                    counts: &mut counts,
                    residual: &mut residual,
                    converged: &mut converged,
                },
            )
        })?
        .map_err(batch_error)?;
        Ok((
            new_array(py, counts, &[n, w]),
            new_array(py, residual, &[n]),
            bool_array(py, converged, &[n]),
        ))
    }

    /// coverage(counts)
    /// --
    ///
    /// (N, S) uint8 coverage codes.
    fn coverage<'py>(
        &self,
        py: Python<'py>,
        counts: PyReadonlyArrayDyn<'py, f64>,
    ) -> PyResult<Bound<'py, PyArrayDyn<u8>>> {
        let n = self.counts_rows(&counts)?;
        let s = self.robot.len();
        let cv = counts.as_array();
        let mut out = zeros("coverage", &[n, s])?;
        detach_interruptible(py, n >= PER_ROW_ROWS, || {
            batch::robot_coverage(&self.robot, &c_order(&cv), &mut out)
        })?
        .map_err(batch_error)?;
        Ok(u8_array(py, out, &[n, s]))
    }
}

/// time_robot_tip(robot, counts, repeats, allocate=True)
/// --
///
/// Benchmark helper: seconds of each of `repeats` runs of the Rust batch kernel behind
/// `Robot.tip` on a C-contiguous float64 (N, 3 S) array, with no Python in the timed
/// region (GIL released). With `allocate`, each run allocates its (N, 3) output as the
/// Python call does; without, it writes into one buffer allocated up front.
#[pyfunction]
#[pyo3(signature = (robot, counts, repeats, allocate=true))]
pub(crate) fn time_robot_tip(
    py: Python<'_>,
    robot: &RobotCore,
    counts: PyReadonlyArrayDyn<'_, f64>,
    repeats: usize,
    allocate: bool,
) -> PyResult<Vec<f64>> {
    let n = robot.counts_rows(&counts)?;
    let slice = counts
        .as_slice()
        .ok()
        .filter(|_| counts.is_c_contiguous())
        .ok_or_else(|| {
            ShapeError::new_err((
                "counts: the timing helper needs a C-contiguous array".to_string(),
                None::<usize>,
                None::<usize>,
            ))
        })?;
    py.detach(|| {
        let mut times = Vec::with_capacity(repeats);
        let mut buf = vec![0.0; 3 * n];
        for _ in 0..repeats {
            let t0 = Instant::now();
            if allocate {
                let mut out = vec![0.0; 3 * n];
                batch::robot_tip(&robot.robot, slice, false, &mut out)?;
                std::hint::black_box(&out);
            } else {
                batch::robot_tip(&robot.robot, slice, false, &mut buf)?;
                std::hint::black_box(&buf);
            }
            times.push(t0.elapsed().as_secs_f64());
        }
        Ok(times)
    })
    .map_err(batch_error)
}
