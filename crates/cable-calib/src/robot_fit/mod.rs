//! Calibrating a whole robot from tracked tips (issue 16): the geometric corrections of
//! [`params`] (each section's length, tendon radius, pattern rotation and encoder gains,
//! the inter-section offset) fitted jointly to samples of counts and measured tip
//! positions ([`cable_io::tip_samples::TipSamples`]), starting from the per-section
//! calibrations, as rigid-arm calibration identifies its geometric parameters.
//!
//! The fit is nonlinear least squares on the tip residuals of the chain (eqs. 5.44-5.46
//! over the count models of each section), by Levenberg-Marquardt with a central
//! difference Jacobian; a sample's residual is whitened by its covariance when the file
//! gives one. Uncertainties are the Gauss-Newton covariance s² (J^T J)^-1 at the solution
//! (s² the residual variance per coordinate, or 1 for whitened residuals). The held-out
//! tip error of the refined and of the starting robot is reported side by side (k-fold,
//! every fold refitted).
//!
//! With [`ModelCorrection::Kernel`] the count models are then corrected in shape, section
//! by section, and distilled back into the format's families ([`shape_correction`]); the
//! held-out folds correct and distil on their own training samples too.
//!
//! What the tip cannot tell apart is kept fixed and said so: the tip section's pattern
//! rotation (it turns the tip exactly as the offset before it does), gains of models that
//! cannot take them exactly, gains of channels that never move in the samples.

mod marginal_likelihood;
pub mod params;
mod report;
pub mod shape_correction;

use cable_io::tip_samples::TipSamples;
use cable_io::CalibrationFile;
use nalgebra::{DMatrix, DVector};

use crate::selection::cv::kfold;
use crate::{Error, Result};
pub use params::{Corrections, Parameter, ParameterKind};
pub use report::report_json;
use shape_correction::ShapeCorrectionOptions;

/// How [`fit_robot`] runs.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotFitOptions {
    /// Folds of the held-out tip error (0 or 1: none).
    pub folds: usize,
    /// Seed of the fold assignment.
    pub seed: u64,
    /// Levenberg-Marquardt iterations at most.
    pub max_iterations: usize,
    /// Also refine the coefficients of every `poly27` count model (eq. 5.38), with a
    /// Gaussian prior centred on the starting model: the weight w of the prior rows
    /// w delta (delta in metres of the output at the corner of the count range,
    /// [`params::ParameterKind::Coefficient`]) beside the tip residuals in metres, i.e. a
    /// prior standard deviation of (tip noise / w). `None`: the geometry only.
    pub model_prior: Option<f64>,
    /// After the geometry, correct each section's shape with a kernel learnt from the
    /// tips ([`shape_correction`], `--model-correction kernel`).
    pub model_correction: ModelCorrection,
}

/// Which count-model correction [`fit_robot`] adds after the geometric fit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ModelCorrection {
    /// None: the geometry (and, with a prior, the poly27 coefficients) only.
    #[default]
    None,
    /// Each section's shape corrected by a Gaussian process in its own count space, the
    /// result distilled into the format's families ([`shape_correction`]).
    Kernel,
}

impl ModelCorrection {
    /// The name on the command line and in Python (`none`, `kernel`).
    pub fn name(self) -> &'static str {
        match self {
            ModelCorrection::None => "none",
            ModelCorrection::Kernel => "kernel",
        }
    }

    /// The correction of a name ([`ModelCorrection::name`]).
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "none" => Some(ModelCorrection::None),
            "kernel" => Some(ModelCorrection::Kernel),
            _ => None,
        }
    }
}

impl Default for RobotFitOptions {
    fn default() -> Self {
        Self {
            folds: 5,
            seed: 1,
            max_iterations: 100,
            model_prior: None,
            model_correction: ModelCorrection::None,
        }
    }
}

/// One fitted correction.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// Which correction.
    pub parameter: Parameter,
    /// Its value in the starting file's terms (length change in m, radius scale and gain
    /// with 1 = unchanged, rotations in rad).
    pub value: f64,
    /// Its standard deviation (same units); infinite when the samples do not determine it.
    pub sd: f64,
}

/// A correction kept at its starting value, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Fixed {
    /// Which correction.
    pub parameter: Parameter,
    /// Why it is not fitted.
    pub reason: &'static str,
}

/// Held-out tip error (k-fold, every fold refitted) beside the starting robot's on the
/// same samples.
#[derive(Debug, Clone, PartialEq)]
pub struct HeldOutTipError {
    /// Number of folds.
    pub folds: usize,
    /// RMS Euclidean tip error of the starting robot (m).
    pub start_rms_m: f64,
    /// RMS held-out tip error of the refined robot (m).
    pub refined_rms_m: f64,
    /// Median of the starting robot's tip errors (m).
    pub start_median_m: f64,
    /// Median of the refined robot's held-out tip errors (m).
    pub refined_median_m: f64,
}

/// The result of [`fit_robot`].
#[derive(Debug, Clone)]
pub struct RobotFit {
    /// The refined calibration file.
    pub file: CalibrationFile,
    /// The fitted corrections (flat, [`Corrections::layout`]).
    pub corrections: Corrections,
    /// The fitted corrections with their uncertainties.
    pub estimates: Vec<Estimate>,
    /// The corrections kept fixed.
    pub fixed: Vec<Fixed>,
    /// Number of samples.
    pub samples: usize,
    /// RMS tip error of the starting robot on the samples (m).
    pub start_rms_m: f64,
    /// RMS tip error of the refined robot on the samples it was fitted to (m).
    pub training_rms_m: f64,
    /// Levenberg-Marquardt iterations taken.
    pub iterations: usize,
    /// The held-out comparison, when folds were asked for.
    pub held_out: Option<HeldOutTipError>,
    /// The shape correction, when [`RobotFitOptions::model_correction`] asked for one.
    pub shape: Option<shape_correction::ShapeReport>,
}

/// Fits the corrections of [`params`] to `samples`, starting from `start`; see the
/// module documentation. Errors name the samples' file and line, or what is wrong.
pub fn fit_robot(
    start: &CalibrationFile,
    samples: &TipSamples,
    options: &RobotFitOptions,
) -> Result<RobotFit> {
    let context = samples.source.clone();
    let bad = |message: String| Error::RobotFit {
        context: context.clone(),
        message,
    };
    let sections = start.sections.len();
    if samples.channels() != 3 * sections {
        return Err(bad(format!(
            "{} count columns, but the calibration has {sections} sections (expected sigma1..sigma{})",
            samples.channels(),
            3 * sections
        )));
    }
    if let Some(w) = options.model_prior {
        if !(w.is_finite() && w > 0.0) {
            return Err(bad(format!(
                "the model prior weight must be positive and finite, not {w}"
            )));
        }
    }
    let (free, fixed) = free_parameters(start, samples, options.model_prior.is_some());
    let geometric = first_coefficient(&free, sections);
    let needed = geometric.div_ceil(3) + 1;
    if samples.len() < needed {
        return Err(bad(format!(
            "{} samples are too few for {geometric} geometric parameters (at least {needed})",
            samples.len(),
        )));
    }
    let problem = Problem {
        start,
        samples,
        free: &free,
        prior: options.model_prior.unwrap_or(0.0),
        first_coefficient: geometric,
    };
    // the starting robot must evaluate every sample: a failure names the line
    let start_errors = tip_errors(start, samples)?;
    let solution = problem.solve(options.max_iterations).map_err(bad)?;
    let layout = Corrections::layout(sections);
    let estimates = free
        .iter()
        .enumerate()
        .filter(|(_, &p)| !matches!(layout[p].kind, ParameterKind::Coefficient { .. }))
        .map(|(i, &p)| Estimate {
            parameter: layout[p],
            value: Corrections::reported(layout[p].kind, solution.corrections.values[p]),
            sd: solution.sd[i],
        })
        .collect();
    let geometric_file = solution.corrections.apply(start);
    let corrected = match options.model_correction {
        ModelCorrection::None => None,
        ModelCorrection::Kernel => Some(
            shape_correction::refine(&geometric_file, samples, &ShapeCorrectionOptions::default())
                .map_err(&bad)?,
        ),
    };
    let mut held_out_residuals = Vec::new();
    let held_out = if options.folds >= 2 {
        let folds = kfold(samples.len(), options.folds, options.seed);
        let mut refined = Vec::with_capacity(samples.len());
        for test in &folds {
            let train: Vec<usize> = (0..samples.len()).filter(|i| !test.contains(i)).collect();
            let part = samples.select(&train);
            let fold_problem = Problem {
                start,
                samples: &part,
                free: &free,
                prior: problem.prior,
                first_coefficient: problem.first_coefficient,
            };
            let s = fold_problem
                .solve(options.max_iterations)
                .map_err(|m| bad(format!("a fold: {m}")))?;
            let mut fold_file = s.corrections.apply(start);
            let tested = samples.select(test);
            if corrected.is_some() {
                fold_file = shape_correction::refine(&fold_file, &part, &ShapeCorrectionOptions::default())
                    .map_err(|m| bad(format!("a fold: {m}")))?
                    .file;
                held_out_residuals.extend(shape_correction::residuals(&fold_file, &tested)?);
            }
            refined.extend(tip_errors(&fold_file, &tested)?);
        }
        Some(HeldOutTipError {
            folds: folds.len(),
            start_rms_m: rms(&start_errors),
            refined_rms_m: rms(&refined),
            start_median_m: median(&start_errors),
            refined_median_m: median(&refined),
        })
    } else {
        None
    };
    let (file, shape) = match corrected {
        None => (geometric_file, None),
        Some(c) => {
            // the covariance scale from the held-out residuals when there are folds,
            // else from the training ones (optimistic, and said so in the report)
            let held = !held_out_residuals.is_empty();
            let residuals = if held {
                held_out_residuals
            } else {
                shape_correction::residuals(&c.file, samples)?
            };
            let scale = shape_correction::covariance_scale(&residuals);
            let report = c.report(scale, held);
            (shape_correction::scale_noise(&c.file, scale), Some(report))
        }
    };
    let training = tip_errors(&file, samples)?;
    Ok(RobotFit {
        file,
        corrections: solution.corrections,
        estimates,
        fixed,
        samples: samples.len(),
        start_rms_m: rms(&start_errors),
        training_rms_m: rms(&training),
        iterations: solution.iterations,
        held_out,
        shape,
    })
}

/// The Euclidean tip error (m) of `file` at every sample; a sample the model cannot
/// evaluate is an error naming its line.
pub fn tip_errors(file: &CalibrationFile, samples: &TipSamples) -> Result<Vec<f64>> {
    let robot = file.to_robot("the calibration")?;
    (0..samples.len())
        .map(|i| {
            let t = robot.tip(&samples.counts[i]).map_err(|e| Error::RobotFit {
                context: format!("{}:{}", samples.source, samples.lines[i]),
                message: format!("the calibration cannot evaluate these counts: {e}"),
            })?;
            let m = samples.tips_m[i];
            Ok(((t.x - m[0]).powi(2) + (t.y - m[1]).powi(2) + (t.z - m[2]).powi(2)).sqrt())
        })
        .collect()
}

fn rms(v: &[f64]) -> f64 {
    (v.iter().map(|e| e * e).sum::<f64>() / v.len().max(1) as f64).sqrt()
}

fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    match s.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => s[n / 2],
        n => 0.5 * (s[n / 2 - 1] + s[n / 2]),
    }
}

/// The indices (into [`Corrections::layout`]) of the corrections to fit, and the fixed ones.
fn free_parameters(start: &CalibrationFile, samples: &TipSamples, models: bool) -> (Vec<usize>, Vec<Fixed>) {
    let sections = start.sections.len();
    let layout = Corrections::layout(sections);
    let mut free = Vec::new();
    let mut fixed = Vec::new();
    for (i, p) in layout.iter().enumerate() {
        if let (Some(j), ParameterKind::Coefficient { .. }) = (p.section, p.kind) {
            if models && params::is_poly27(&start.sections[j]) {
                free.push(i);
            }
            continue;
        }
        let reason = match (p.section, p.kind) {
            (None, _) if sections == 1 => Some("one section: no offset"),
            (Some(j), ParameterKind::RotationRad) if sections > 1 && j == sections - 1 => {
                Some("the tip section's rotation turns the tip as the offset does (it is in the offset)")
            }
            (Some(j), ParameterKind::Gain(c)) => {
                let ch = 3 * j + c;
                let first = samples.counts[0][ch];
                if !params::gains_fold(&start.sections[j]) {
                    Some("the model cannot take a gain exactly (planar or sqrt warp)")
                } else if samples.counts.iter().all(|r| r[ch] == first) {
                    Some("the channel does not move in the samples")
                } else {
                    None
                }
            }
            _ => None,
        };
        match reason {
            Some(reason) => fixed.push(Fixed {
                parameter: *p,
                reason,
            }),
            None => free.push(i),
        }
    }
    (free, fixed)
}

/// The position in `free` of the first coefficient correction (they come last).
fn first_coefficient(free: &[usize], sections: usize) -> usize {
    let first = sections * params::PER_SECTION + 1;
    free.iter().position(|&p| p >= first).unwrap_or(free.len())
}

struct Problem<'a> {
    start: &'a CalibrationFile,
    samples: &'a TipSamples,
    free: &'a [usize],
    /// Weight of the prior rows of the coefficient corrections.
    prior: f64,
    /// Where the coefficient corrections start in the free vector.
    first_coefficient: usize,
}

struct Solution {
    corrections: Corrections,
    sd: Vec<f64>,
    iterations: usize,
}

/// The encoder gains and tendon-radius scales a fit may reach: beyond them a sample set
/// does not calibrate the robot, it fails to determine it (and a gain through 0 would
/// reverse a channel's count range).
const SCALE_DOMAIN: (f64, f64) = (0.5, 2.0);

/// Central-difference steps: 1 um for lengths, 1e-6 for scales and radians.
const STEP: f64 = 1e-6;

impl Problem<'_> {
    fn corrections(&self, x: &DVector<f64>) -> Corrections {
        let mut c = Corrections::zero(self.start.sections.len());
        for (k, &p) in self.free.iter().enumerate() {
            c.values[p] = x[k];
        }
        c
    }

    /// Whitened residuals (metres, or units of the sample's standard deviation).
    fn residuals(&self, x: &DVector<f64>) -> std::result::Result<DVector<f64>, String> {
        let corrections = self.corrections(x);
        let layout = Corrections::layout(self.start.sections.len());
        for (p, kind) in layout.iter().map(|l| l.kind).enumerate() {
            let v = Corrections::reported(kind, corrections.values[p]);
            let scale = matches!(kind, ParameterKind::Gain(_) | ParameterKind::RadiusScale);
            if scale && !(SCALE_DOMAIN.0..=SCALE_DOMAIN.1).contains(&v) {
                return Err(format!(
                    "{} of {}: {v} is outside [{}, {}]",
                    kind.name(),
                    layout[p]
                        .section
                        .map_or("the robot".into(), |j| format!("section {}", j + 1)),
                    SCALE_DOMAIN.0,
                    SCALE_DOMAIN.1
                ));
            }
        }
        let file = corrections.apply(self.start);
        let robot = file
            .to_robot("the corrected calibration")
            .map_err(|e| e.to_string())?;
        let n = self.samples.len();
        let mut r = DVector::zeros(3 * n + x.len() - self.first_coefficient);
        for k in self.first_coefficient..x.len() {
            r[3 * n + k - self.first_coefficient] = self.prior * x[k];
        }
        for i in 0..n {
            let t = robot
                .tip(&self.samples.counts[i])
                .map_err(|e| format!("line {}: {e}", self.samples.lines[i]))?;
            let m = self.samples.tips_m[i];
            let d = [t.x - m[0], t.y - m[1], t.z - m[2]];
            let w = match &self.samples.covariances_m2 {
                Some(c) => whiten(&c[i], d),
                None => d,
            };
            for k in 0..3 {
                r[3 * i + k] = w[k];
            }
        }
        Ok(r)
    }

    /// The Jacobian of the residuals `r` at `x`: central differences, or one-sided where
    /// a step on one side leaves the domain of the corrected calibration (a gain or a
    /// radius scale at the edge of what a calibration file can hold).
    fn jacobian(&self, x: &DVector<f64>, r: &DVector<f64>) -> std::result::Result<DMatrix<f64>, String> {
        let mut j = DMatrix::zeros(3 * self.samples.len() + x.len() - self.first_coefficient, x.len());
        for k in 0..x.len() {
            let mut a = x.clone();
            let mut b = x.clone();
            a[k] += STEP;
            b[k] -= STEP;
            let d = match (self.residuals(&a), self.residuals(&b)) {
                (Ok(ra), Ok(rb)) => (ra - rb) / (2.0 * STEP),
                (Ok(ra), Err(_)) => (ra - r) / STEP,
                (Err(_), Ok(rb)) => (r - rb) / STEP,
                (Err(e), Err(_)) => return Err(e),
            };
            j.set_column(k, &d);
        }
        Ok(j)
    }

    fn solve(&self, max_iterations: usize) -> std::result::Result<Solution, String> {
        let p = self.free.len();
        let mut x = DVector::zeros(p);
        let mut r = self.residuals(&x)?;
        let mut cost = r.norm_squared();
        let mut lambda = 1e-3;
        let mut iterations = 0;
        while iterations < max_iterations {
            iterations += 1;
            let j = self.jacobian(&x, &r)?;
            let a = j.transpose() * &j;
            let g = j.transpose() * &r;
            let mut improved = false;
            while lambda < 1e12 {
                let mut damped = a.clone();
                for k in 0..p {
                    damped[(k, k)] += lambda * a[(k, k)].max(1e-12);
                }
                let Some(ch) = damped.cholesky() else {
                    lambda *= 4.0;
                    continue;
                };
                let step = -ch.solve(&g);
                let trial = &x + &step;
                match self.residuals(&trial) {
                    Ok(rt) if rt.norm_squared() < cost => {
                        let new_cost = rt.norm_squared();
                        let decrease = (cost - new_cost) / cost.max(f64::MIN_POSITIVE);
                        x = trial;
                        r = rt;
                        cost = new_cost;
                        lambda = (lambda / 3.0).max(1e-9);
                        improved = decrease > 1e-12 && step.norm() > 1e-12;
                        break;
                    }
                    _ => lambda *= 4.0,
                }
            }
            if !improved {
                break;
            }
        }
        if x.iter().any(|v| !v.is_finite()) {
            return Err("the fit diverged".into());
        }
        let j = self.jacobian(&x, &r)?;
        // the residual variance from the tip rows and the geometric parameters (the
        // coefficient corrections are held by their prior)
        let m = 3 * self.samples.len();
        let data_cost = r.rows(0, m).norm_squared();
        let scale = if self.samples.covariances_m2.is_some() || m <= self.first_coefficient {
            1.0
        } else {
            data_cost / (m - self.first_coefficient) as f64
        };
        let a = j.transpose() * &j;
        let sd = match a.clone().cholesky() {
            Some(ch) => {
                let inv = ch.inverse();
                (0..p).map(|k| (scale * inv[(k, k)]).sqrt()).collect()
            }
            None => vec![f64::INFINITY; p],
        };
        Ok(Solution {
            corrections: self.corrections(&x),
            sd,
            iterations,
        })
    }
}

/// L^-1 d for the Cholesky factor L of the covariance c (c = L L^T).
fn whiten(c: &[[f64; 3]; 3], d: [f64; 3]) -> [f64; 3] {
    let l00 = c[0][0].sqrt();
    let l10 = c[1][0] / l00;
    let l20 = c[2][0] / l00;
    let l11 = (c[1][1] - l10 * l10).sqrt();
    let l21 = (c[2][1] - l20 * l10) / l11;
    let l22 = (c[2][2] - l20 * l20 - l21 * l21).sqrt();
    let y0 = d[0] / l00;
    let y1 = (d[1] - l10 * y0) / l11;
    let y2 = (d[2] - l20 * y0 - l21 * y1) / l22;
    [y0, y1, y2]
}

#[cfg(test)]
mod tests;
