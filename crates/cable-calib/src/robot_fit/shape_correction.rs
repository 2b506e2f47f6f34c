//! Correcting each section's shape from tracked tips (issue 16, `--model-correction
//! kernel`): what the geometric corrections of [`super::params`] cannot express, a count
//! model that is wrong in its shape, learnt section by section.
//!
//! Each section j gets a correction delta_j(sigma_j) of its observed length changes
//! (l1, l2, l3 of eqs. 5.20-5.22, the count model's output) as a function of that
//! section's own three counts, with a Gaussian-process prior in its own 3-D count space
//! (far more sample-efficient than a kernel on the 3K counts of the tip). The tip is the
//! chain of eqs. 5.44-5.46 over the corrected arcs; to first order it is linear in the
//! corrections through the Jacobian J_ij of the tip with respect to section j's observed
//! changes at sample i (central differences of the chain), so the tip residuals are a
//! Gaussian process with the kernel sum_j J_j(q) K_j(q_j, q_j') J_j(q')^T. The prior is
//! in weight space: delta_j(sigma) = sum_m w_jm k_j(z(sigma), c_jm) with centres c_jm
//! chosen from the samples ([`super::super::selection::gp::farthest_points`]), a
//! squared-exponential k_j with one length scale ell_jk per count channel k (automatic
//! relevance determination) on counts scaled per channel to \[0, 1\], and
//! w_jm ~ N(0, s_j² I_3). The hyperparameters (ell_jk, s_j and the residual noise sd)
//! maximise the marginal likelihood (module `marginal_likelihood`: a coordinate search
//! on a coarse grid of the log-hyperparameters, then BFGS from its best); the posterior
//! mean is relinearised a few times (Gauss-Newton on the regularised least squares).
//!
//! The corrected robot is then written as an ordinary calibration file: every section's
//! corrected shape function (its count model plus delta_j) is distilled into a family
//! the format already has, fitted by [`crate::selection`] to pseudo-observations at the
//! section's sample counts and its training counts, the family chosen by held-out
//! measured tips (fitted without half the samples' counts, judged on their tips) and
//! refitted to every point. Its predictive covariance is rescaled (one factor
//! on every section's noise covariance) so that the tip residuals have a mean squared
//! Mahalanobis distance of 3 (the held-out ones when [`super::fit_robot`] runs folds).

use cable_core::nalgebra::Vector3;
use cable_core::{chain_tip, CalibratedSection, Robot};
use cable_io::calibration::{ModelEntry, SectionEntry};
use cable_io::tip_samples::TipSamples;
use cable_io::CalibrationFile;
use nalgebra::DVector;

use super::marginal_likelihood::{Evidence, Linearised};
use crate::family::Warp;
use crate::selection::gp::{farthest_points, SEARCH_CENTRES};
use crate::selection::{fit_kernel_with, Family, Learner, Search, SplitMix, WarmStart};

/// How the shape correction runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShapeCorrectionOptions {
    /// Kernel centres per section at most.
    pub centres: usize,
    /// Gauss-Newton relinearisations.
    pub iterations: usize,
    /// Square-root warp of the counts before scaling (as the `kernel_sqrt` family).
    pub sqrt_warp: bool,
}

impl Default for ShapeCorrectionOptions {
    fn default() -> Self {
        Self {
            centres: 200,
            iterations: 4,
            sqrt_warp: false,
        }
    }
}

/// One section's fitted correction delta_j (module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct SectionCorrection {
    /// Per-channel count scale: z = w(sigma) / scale.
    pub scale: [f64; 3],
    /// Square-root warp w(sigma) = sign(sigma) sqrt|sigma| (else w(sigma) = sigma).
    pub sqrt_warp: bool,
    /// Centres in z units.
    pub centres: Vec<[f64; 3]>,
    /// Length scales ell_jk per count channel (z units).
    pub length_scales: [f64; 3],
    /// Prior sd s_j of the weights (m).
    pub weight_sd_m: f64,
    /// Weights, one 3-vector (m) per centre.
    pub weights: Vec<[f64; 3]>,
}

impl SectionCorrection {
    /// The kernel between `counts` and every centre.
    pub(super) fn features(&self, counts: [f64; 3], out: &mut [f64]) {
        let inv = self.length_scales.map(|l| 1.0 / l);
        let z: [f64; 3] = std::array::from_fn(|k| self.z(counts[k]) / self.scale[k]);
        for (o, c) in out.iter_mut().zip(&self.centres) {
            let d2: f64 = (0..3).map(|k| ((z[k] - c[k]) * inv[k]).powi(2)).sum();
            *o = (-0.5 * d2).exp();
        }
    }

    fn z(&self, v: f64) -> f64 {
        warp(self.sqrt_warp, v)
    }

    /// The correction of the observed length changes (m) at these counts.
    pub fn delta(&self, counts: [f64; 3]) -> [f64; 3] {
        let mut f = vec![0.0; self.centres.len()];
        self.features(counts, &mut f);
        let mut d = [0.0; 3];
        for (fm, w) in f.iter().zip(&self.weights) {
            for k in 0..3 {
                d[k] += fm * w[k];
            }
        }
        d
    }
}

/// The fitted shape corrections of a robot.
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeCorrection {
    /// Per section, base to tip.
    pub sections: Vec<SectionCorrection>,
    /// Residual noise sd of a tip coordinate (m; in units of the samples' sd when the
    /// samples give covariances).
    pub noise_sd: f64,
    /// Negative log marginal likelihood at the hyperparameters (last linearisation).
    pub objective: f64,
}

fn warp(sqrt: bool, v: f64) -> f64 {
    if sqrt {
        v.signum() * v.abs().sqrt()
    } else {
        v
    }
}

fn counts_of(row: &[f64], j: usize) -> [f64; 3] {
    [row[3 * j], row[3 * j + 1], row[3 * j + 2]]
}

/// The robot of `file` with corrections on its sections' observed changes, evaluated in
/// memory (before distillation).
#[derive(Debug)]
pub struct CorrectedRobot<'a> {
    robot: Robot<f64>,
    correction: Option<&'a ShapeCorrection>,
}

impl<'a> CorrectedRobot<'a> {
    /// `file` corrected by `correction` (none: the file's own robot).
    pub fn new(file: &CalibrationFile, correction: Option<&'a ShapeCorrection>) -> crate::Result<Self> {
        Ok(Self {
            robot: file.to_robot("the calibration")?,
            correction,
        })
    }

    /// Each section's corrected observed changes at `row`.
    fn observed(&self, row: &[f64]) -> Result<Vec<[f64; 3]>, String> {
        (0..self.robot.len())
            .map(|j| {
                let s = self.robot.section(j).expect("section index in range");
                let q = counts_of(row, j);
                let mut o = s.prediction(q).map_err(|e| e.to_string())?.observed;
                if let Some(c) = self.correction {
                    let d = c.sections[j].delta(q);
                    for k in 0..3 {
                        o[k] += d[k];
                    }
                }
                Ok(o)
            })
            .collect()
    }

    fn tip_of_observed(&self, observed: &[[f64; 3]]) -> Result<Vector3<f64>, String> {
        let mut arcs = Vec::with_capacity(observed.len());
        for (j, o) in observed.iter().enumerate() {
            let s = self.robot.section(j).expect("section index in range");
            arcs.push(s.section.arc_from_observed(*o).map_err(|e| e.to_string())?);
        }
        Ok(chain_tip::<f64>(&arcs, self.robot.section_offset()))
    }

    /// The corrected tip (m).
    pub fn tip(&self, row: &[f64]) -> Result<Vector3<f64>, String> {
        self.tip_of_observed(&self.observed(row)?)
    }

    /// The tip (m) with section `j` evaluated by `section` instead.
    fn tip_with(
        &self,
        row: &[f64],
        j: usize,
        section: &CalibratedSection<f64>,
    ) -> Result<Vector3<f64>, String> {
        let mut o = self.observed(row)?;
        o[j] = section
            .prediction(counts_of(row, j))
            .map_err(|e| e.to_string())?
            .observed;
        self.tip_of_observed(&o)
    }

    /// The tip and its Jacobian (3 x 3 per section) with respect to every section's
    /// observed changes, by central differences (step 1 um).
    fn tip_and_jacobians(&self, row: &[f64]) -> Result<(Vector3<f64>, Vec<Matrix3>), String> {
        const H: f64 = 1e-6;
        let o = self.observed(row)?;
        let tip = self.tip_of_observed(&o)?;
        let mut jac = vec![[[0.0; 3]; 3]; o.len()];
        for j in 0..o.len() {
            for k in 0..3 {
                let mut a = o.clone();
                let mut b = o.clone();
                a[j][k] += H;
                b[j][k] -= H;
                let d = (self.tip_of_observed(&a)? - self.tip_of_observed(&b)?) / (2.0 * H);
                for r in 0..3 {
                    jac[j][r][k] = d[r];
                }
            }
        }
        Ok((tip, jac))
    }
}

/// A 3 x 3 matrix, row-major.
type Matrix3 = [[f64; 3]; 3];

/// Inverse of the lower Cholesky factor of a 3 x 3 covariance (the whitening of a
/// sample's residual).
fn whitener(c: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let m = nalgebra::Matrix3::from_fn(|i, j| c[i][j]);
    let l = m
        .cholesky()
        .map(|ch| ch.l())
        .unwrap_or_else(nalgebra::Matrix3::identity);
    let inv = l.try_inverse().unwrap_or_else(nalgebra::Matrix3::identity);
    std::array::from_fn(|i| std::array::from_fn(|j| inv[(i, j)]))
}

fn mul3(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

fn linearise(
    robot: &CorrectedRobot,
    samples: &TipSamples,
    correction: Option<&ShapeCorrection>,
) -> Result<Linearised, String> {
    let n = samples.len();
    let sections = robot.robot.len();
    let mut y = DVector::zeros(3 * n);
    let mut jac = vec![Vec::with_capacity(n); sections];
    let mut counts = vec![Vec::with_capacity(n); sections];
    for i in 0..n {
        let row = &samples.counts[i];
        let (tip, jj) = robot
            .tip_and_jacobians(row)
            .map_err(|e| format!("line {}: {e}", samples.lines[i]))?;
        let m = samples.tips_m[i];
        let mut r = [m[0] - tip.x, m[1] - tip.y, m[2] - tip.z];
        // the linear model is for the whole correction: add back the current one
        if let Some(c) = correction {
            for (j, jm) in jj.iter().enumerate() {
                let d = c.sections[j].delta(counts_of(row, j));
                for a in 0..3 {
                    r[a] += (0..3).map(|k| jm[a][k] * d[k]).sum::<f64>();
                }
            }
        }
        let w = samples.covariances_m2.as_ref().map(|c| whitener(&c[i]));
        if let Some(w) = &w {
            r = std::array::from_fn(|a| (0..3).map(|k| w[a][k] * r[k]).sum());
        }
        for a in 0..3 {
            y[3 * i + a] = r[a];
        }
        for (j, jm) in jj.into_iter().enumerate() {
            jac[j].push(match &w {
                Some(w) => mul3(w, &jm),
                None => jm,
            });
            counts[j].push(counts_of(row, j));
        }
    }
    Ok(Linearised { y, jac, counts })
}

/// Hyperparameters in log form: per section its three ln ell_jk, then per section ln s_j,
/// then ln sd.
struct Hyper {
    theta: Vec<f64>,
}

fn with_length_scales(sections: &[SectionCorrection], theta: &[f64]) -> Vec<SectionCorrection> {
    sections
        .iter()
        .enumerate()
        .map(|(j, s)| SectionCorrection {
            length_scales: std::array::from_fn(|k| theta[3 * j + k].exp()),
            ..s.clone()
        })
        .collect()
}

/// The marginal likelihood and posterior mean at the hyperparameters `h`.
fn score(ev: &mut Evidence, sections: &[SectionCorrection], h: &Hyper) -> Option<(f64, DVector<f64>)> {
    let k = sections.len();
    let sd: Vec<f64> = h.theta[3 * k..4 * k].iter().map(|t| t.exp()).collect();
    ev.score(&with_length_scales(sections, &h.theta), &sd, h.theta[4 * k].exp())
}

/// Coordinate search of the log-hyperparameters on a coarse grid (steps of a factor 2,
/// then 1.41), the start of [`refine_continuously`].
fn search(ev: &mut Evidence, sections: &[SectionCorrection], h: &mut Hyper) -> Option<f64> {
    let mut best = score(ev, sections, h)?.0;
    let ell_bounds = (0.02f64.ln(), 2.0f64.ln());
    for step in [2.0f64.ln(), 1.41f64.ln()] {
        for _ in 0..4 {
            let mut moved = false;
            for p in 0..h.theta.len() {
                for dir in [1.0, -1.0] {
                    let old = h.theta[p];
                    let t = old + dir * step;
                    if p < 3 * sections.len() && !(ell_bounds.0..=ell_bounds.1).contains(&t) {
                        continue;
                    }
                    h.theta[p] = t;
                    match score(ev, sections, h) {
                        Some((v, _)) if v < best - 1e-9 => {
                            best = v;
                            moved = true;
                            break;
                        }
                        _ => h.theta[p] = old,
                    }
                }
            }
            if !moved {
                break;
            }
        }
    }
    Some(best)
}

/// BFGS iterations of [`refine_continuously`] after the coordinate search (each about
/// 4 x sections + 2 evaluations of the marginal likelihood).
const CONTINUOUS_ITERATIONS: usize = 12;

/// The log-hyperparameters of `h` refined continuously from where they are by BFGS
/// ([`crate::selection::gp::bfgs_n`]) on the negative log marginal likelihood, its
/// gradient by forward differences (step 1e-4 in log units); the length scales kept in
/// 0.02..2 (z units). Returns the objective at the end, never worse than at the start.
fn refine_continuously(
    ev: &mut Evidence,
    sections: &[SectionCorrection],
    h: &mut Hyper,
    max_iter: usize,
) -> Option<f64> {
    const STEP: f64 = 1e-4;
    let ell = 3 * sections.len();
    let (lo, hi) = (0.02f64.ln(), 2.0f64.ln());
    let mut value = |theta: &[f64]| -> Option<f64> {
        if theta[..ell].iter().any(|t| !(lo..=hi).contains(t)) {
            return None;
        }
        score(
            ev,
            sections,
            &Hyper {
                theta: theta.to_vec(),
            },
        )
        .map(|(v, _)| v)
    };
    let start = value(&h.theta)?;
    let (theta, best, _) = crate::selection::gp::bfgs_n(
        |theta: &[f64]| {
            let f = value(theta)?;
            let mut g = Vec::with_capacity(theta.len());
            let mut t = theta.to_vec();
            for p in 0..theta.len() {
                // a step off a bound goes the other way
                let step = if p < ell && t[p] + STEP > hi { -STEP } else { STEP };
                t[p] += step;
                g.push((value(&t)? - f) / step);
                t[p] = theta[p];
            }
            Some((f, g))
        },
        &h.theta,
        max_iter,
    )?;
    if best < start {
        h.theta = theta;
        Some(best)
    } else {
        Some(start)
    }
}

/// Fits the shape corrections of `file`'s sections to `samples` (module documentation).
/// Errors say which sample the model cannot evaluate or what failed.
pub fn fit_shape_correction(
    file: &CalibrationFile,
    samples: &TipSamples,
    options: &ShapeCorrectionOptions,
) -> Result<ShapeCorrection, String> {
    let robot = CorrectedRobot::new(file, None).map_err(|e| e.to_string())?;
    let k = robot.robot.len();
    let mut sections = Vec::with_capacity(k);
    for j in 0..k {
        let q: Vec<[f64; 3]> = samples.counts.iter().map(|r| counts_of(r, j)).collect();
        let mut scale = [0.0f64; 3];
        for c in &q {
            for d in 0..3 {
                scale[d] = scale[d].max(warp(options.sqrt_warp, c[d]).abs());
            }
        }
        let scale = scale.map(|s| if s > 0.0 { s } else { 1.0 });
        let z: Vec<[f64; 3]> = q
            .iter()
            .map(|c| std::array::from_fn(|d| warp(options.sqrt_warp, c[d]) / scale[d]))
            .collect();
        let centres: Vec<[f64; 3]> = farthest_points(&z, options.centres)
            .into_iter()
            .map(|i| z[i])
            .collect();
        sections.push(SectionCorrection {
            scale,
            sqrt_warp: options.sqrt_warp,
            weights: vec![[0.0; 3]; centres.len()],
            centres,
            length_scales: [0.2; 3],
            weight_sd_m: 1e-3,
        });
    }
    let mut hyper = Hyper {
        theta: [
            vec![0.2f64.ln(); 3 * k],
            vec![1e-3f64.ln(); k],
            vec![1e-3f64.ln()],
        ]
        .concat(),
    };
    if samples.covariances_m2.is_some() {
        hyper.theta[4 * k] = 0.0;
    }
    let mut current: Option<ShapeCorrection> = None;
    for it in 0..options.iterations.max(1) {
        let robot = CorrectedRobot::new(file, current.as_ref()).map_err(|e| e.to_string())?;
        let lin = linearise(&robot, samples, current.as_ref())?;
        let mut ev = Evidence::new(
            &lin,
            &sections.iter().map(|s| s.centres.len()).collect::<Vec<_>>(),
        );
        if it < 1 {
            search(&mut ev, &sections, &mut hyper)
                .ok_or("the shape correction's hyperparameter search failed")?;
            refine_continuously(&mut ev, &sections, &mut hyper, CONTINUOUS_ITERATIONS)
                .ok_or("the shape correction's hyperparameter refinement failed")?;
        }
        let (objective, w) = score(&mut ev, &sections, &hyper)
            .ok_or("the shape correction's posterior is not positive definite")?;
        let mut off = 0;
        let fitted: Vec<SectionCorrection> = with_length_scales(&sections, &hyper.theta)
            .into_iter()
            .enumerate()
            .map(|(j, s)| {
                let m = s.centres.len();
                let weights = (0..m)
                    .map(|c| std::array::from_fn(|d| w[off + 3 * c + d]))
                    .collect();
                off += 3 * m;
                SectionCorrection {
                    weights,
                    weight_sd_m: hyper.theta[3 * k + j].exp(),
                    ..s
                }
            })
            .collect();
        current = Some(ShapeCorrection {
            sections: fitted,
            noise_sd: hyper.theta[4 * k].exp(),
            objective,
        });
    }
    Ok(current.expect("at least one iteration"))
}

/// The noise (m, per observed length change) added to the pseudo-observations of a
/// distillation: far below what a measured shape leaves (the thesis fits: 70 to 300 um)
/// and enough that no family's fit believes the data exact (a near-singular precision
/// factor, which the format refuses).
pub const PSEUDO_NOISE_M: f64 = 1e-5;

/// The families a corrected section is distilled into.
fn distillation_families() -> [Family; 4] {
    [
        Family::Kernel(Warp::Identity),
        Family::Kernel(Warp::Sqrt),
        Family::PolarPoly(3),
        Family::Poly(3),
    ]
}

/// Writes `file` corrected by `correction` as an ordinary calibration file: every
/// section's corrected shape distilled into a family of the format (module
/// documentation), fitted at the section's sample counts and training counts.
pub fn distil(
    file: &CalibrationFile,
    correction: &ShapeCorrection,
    samples: &TipSamples,
) -> Result<CalibrationFile, String> {
    let corrected = CorrectedRobot::new(file, Some(correction)).map_err(|e| e.to_string())?;
    let mut out = file.clone();
    // the sections are distilled independently: one thread each
    let models: Vec<Result<ModelEntry, String>> = std::thread::scope(|scope| {
        let corrected = &corrected;
        let handles: Vec<_> = out
            .sections
            .iter()
            .enumerate()
            .map(|(j, entry)| scope.spawn(move || distil_section(corrected, correction, samples, j, entry)))
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err("a section's distillation panicked".into()))
            })
            .collect()
    });
    for (entry, model) in out.sections.iter_mut().zip(models) {
        entry.model = model?;
    }
    Ok(out)
}

/// Counts and the corrected observed changes (m) there, as a family is fitted to them.
type PseudoObservations = (Vec<[f64; 3]>, Vec<[f64; 3]>);

/// Section `j` of `corrected` distilled (see [`distil`]). The family is chosen by
/// held-out tips: every family is fitted to the pseudo-observations at the training
/// counts and the even samples' counts and judged by the odd samples' measured tips (the
/// other sections corrected in memory), so that the choice rewards how a family
/// interpolates the corrected shape between the points it was fitted to, not how closely
/// it passes through them; the best is then refitted to every point (the next best when
/// that fails or the format refuses it), a kernel family's hyperparameter search
/// starting from where the choice's fit ended.
fn distil_section(
    corrected: &CorrectedRobot,
    correction: &ShapeCorrection,
    samples: &TipSamples,
    j: usize,
    entry: &SectionEntry,
) -> Result<ModelEntry, String> {
    let cs = *corrected.robot.section(j).expect("section index in range");
    let training: Vec<[f64; 3]> = entry.training_counts().map(|t| t.to_vec()).unwrap_or_default();
    // the pseudo-observations at the section counts of `rows` and its training counts
    let pseudo = |rows: &mut dyn Iterator<Item = usize>| -> Result<PseudoObservations, String> {
        let mut points: Vec<[f64; 3]> = rows.map(|i| counts_of(&samples.counts[i], j)).collect();
        points.extend(training.iter().copied());
        points.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
        points.dedup();
        let mut observed = Vec::with_capacity(points.len());
        let mut rng = SplitMix(0x5eed + j as u64);
        for q in &points {
            let mut o = cs
                .prediction(*q)
                .map_err(|e| format!("section {}: {e}", entry.name))?
                .observed;
            let d = correction.sections[j].delta(*q);
            for k in 0..3 {
                o[k] += d[k] + PSEUDO_NOISE_M * rng.normal();
            }
            observed.push(o);
        }
        Ok((points, observed))
    };
    let fit =
        |family: &Family, points: &[[f64; 3]], observed: &[[f64; 3]], warm: Option<[f64; 4]>| match family {
            // the approximate search: O(n m²) on the many pseudo-observations
            Family::Kernel(w) => fit_kernel_with(
                &Family::name(family),
                &cs.section,
                points,
                observed,
                *w,
                warm,
                true,
                Search::Inducing(SEARCH_CENTRES),
            ),
            _ => family.fit(&cs.section, points, observed, &WarmStart::new()),
        };
    // RMS distance (m) of the tips at `rows` to the measured ones with this section's
    // model; `None` when a tip cannot be evaluated
    let tip_rms = |model: &cable_core::BasisModel<f64>, rows: &[usize]| -> Option<f64> {
        let sec = CalibratedSection {
            section: cs.section,
            model: cable_core::CountModel::Basis(*model),
        };
        let mut sum = 0.0;
        for &i in rows {
            let t = corrected.tip_with(&samples.counts[i], j, &sec).ok()?;
            sum += (t - Vector3::from(samples.tips_m[i])).norm_squared();
        }
        Some((sum / rows.len().max(1) as f64).sqrt())
    };
    let n = samples.len();
    let judged: Vec<usize> = (1..n).step_by(2).collect();
    let (choice_points, choice_observed) = if judged.is_empty() {
        pseudo(&mut (0..n))?
    } else {
        pseudo(&mut (0..n).step_by(2))?
    };
    let judged = if judged.is_empty() {
        (0..n).collect()
    } else {
        judged
    };
    // (rms, family, the kernel hyperparameters that warm-start the refit)
    let mut ranked: Vec<(f64, Family, Option<[f64; 4]>)> = distillation_families()
        .into_iter()
        .filter_map(|family| {
            let fitted = fit(&family, &choice_points, &choice_observed, None).ok()?;
            let warm = fitted.info.kernel.map(|k| k.theta);
            Some((tip_rms(&fitted.model, &judged)?, family, warm))
        })
        .collect();
    ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (points, observed) = pseudo(&mut (0..n))?;
    let every: Vec<usize> = (0..n).collect();
    for (_, family, warm) in ranked {
        let Ok(fitted) = fit(&family, &points, &observed, warm) else {
            continue;
        };
        let name = Family::name(&family);
        let model = ModelEntry::from_basis_model(&fitted.model, Some(&name), None, Some(points.clone()));
        // only a model the format reads back is kept (the reader's plausibility checks
        // refuse, e.g., a near-singular precision factor)
        let mut candidate = entry.clone();
        candidate.model = model.clone();
        let one = CalibrationFile::single(candidate);
        if tip_rms(&fitted.model, &every).is_some()
            && CalibrationFile::parse(&one.to_json(), "distilled").is_ok()
        {
            return Ok(model);
        }
    }
    Err(format!(
        "section {}: no family fits the corrected shape",
        entry.name
    ))
}

/// A robot refined by [`refine`]: the distilled file (covariances not yet rescaled), the
/// correction it came from and the family each section was distilled into.
#[derive(Debug, Clone)]
pub struct Refined {
    /// The distilled calibration file.
    pub file: CalibrationFile,
    /// The fitted correction.
    pub correction: ShapeCorrection,
    /// The family name of each section's distilled model.
    pub families: Vec<String>,
}

/// What the shape correction reports.
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeReport {
    /// The family name of each section's distilled model.
    pub families: Vec<String>,
    /// Each section's kernel length scales, one per count channel (counts scaled to
    /// \[0, 1\]).
    pub length_scales: Vec<[f64; 3]>,
    /// Each section's prior sd of the kernel weights (m of observed length change).
    pub weight_sd_m: Vec<f64>,
    /// The residual sd of a tip coordinate the correction left (m, or units of the
    /// samples' sd when they give covariances).
    pub noise_sd: f64,
    /// The factor applied to every section's noise covariance.
    pub covariance_scale: f64,
    /// Whether that factor comes from held-out residuals (k-fold) or training ones.
    pub covariance_from_held_out: bool,
}

impl Refined {
    /// The report, with the covariance factor chosen by [`covariance_scale`].
    pub fn report(&self, covariance_scale: f64, held_out: bool) -> ShapeReport {
        ShapeReport {
            families: self.families.clone(),
            length_scales: self.correction.sections.iter().map(|s| s.length_scales).collect(),
            weight_sd_m: self.correction.sections.iter().map(|s| s.weight_sd_m).collect(),
            noise_sd: self.correction.noise_sd,
            covariance_scale,
            covariance_from_held_out: held_out,
        }
    }
}

/// The shape correction of `file` fitted to `samples` and distilled
/// ([`fit_shape_correction`], [`distil`]).
pub fn refine(
    file: &CalibrationFile,
    samples: &TipSamples,
    options: &ShapeCorrectionOptions,
) -> Result<Refined, String> {
    let correction = fit_shape_correction(file, samples, options)?;
    let distilled = distil(file, &correction, samples)?;
    let families = distilled
        .sections
        .iter()
        .map(|s| match &s.model {
            ModelEntry::Polynomial(e) => e.name.clone(),
            ModelEntry::Kernel(e) => e.name.clone(),
            ModelEntry::Poly27 { .. } => "poly27".into(),
            ModelEntry::Planar { .. } => "planar".into(),
        })
        .collect();
    Ok(Refined {
        file: distilled,
        correction,
        families,
    })
}

/// One tip residual with the covariance the file predicts for it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Residual {
    /// Measured minus predicted tip (m).
    pub error_m: [f64; 3],
    /// The file's predicted covariance of a new tip (m²).
    pub predicted_m2: [[f64; 3]; 3],
    /// The sample's own covariance (m²), when the samples give one.
    pub measured_m2: Option<[[f64; 3]; 3]>,
}

/// The residuals of `file` at `samples` with its predicted covariances; a sample whose
/// predicted covariance is unbounded or unavailable is left out.
pub fn residuals(file: &CalibrationFile, samples: &TipSamples) -> crate::Result<Vec<Residual>> {
    let robot = file.to_robot("the calibration")?;
    let mut out = Vec::with_capacity(samples.len());
    for i in 0..samples.len() {
        let p = robot
            .tip_with_covariance(&samples.counts[i])
            .map_err(|e| crate::Error::RobotFit {
                context: format!("{}:{}", samples.source, samples.lines[i]),
                message: format!("the calibration cannot evaluate these counts: {e}"),
            })?;
        if p.status != cable_core::UncertaintyStatus::Bounded || p.covariance.iter().any(|v| !v.is_finite()) {
            continue;
        }
        let m = samples.tips_m[i];
        out.push(Residual {
            error_m: [m[0] - p.tip.x, m[1] - p.tip.y, m[2] - p.tip.z],
            predicted_m2: std::array::from_fn(|a| std::array::from_fn(|b| p.covariance[(a, b)])),
            measured_m2: samples.covariances_m2.as_ref().map(|c| c[i]),
        });
    }
    Ok(out)
}

fn chi2(r: &Residual, scale: f64) -> f64 {
    let c = nalgebra::Matrix3::from_fn(|a, b| {
        scale * r.predicted_m2[a][b] + r.measured_m2.map_or(0.0, |m| m[a][b])
    });
    let e = nalgebra::Vector3::from(r.error_m);
    match c.cholesky() {
        Some(ch) => e.dot(&ch.solve(&e)),
        None => f64::INFINITY,
    }
}

/// The factor on the predicted covariances that gives the residuals a mean squared
/// Mahalanobis distance of 3 (the samples' own covariance, when given, added unscaled);
/// 1 without residuals. Bisection on log scale over 1e-6..1e8.
pub fn covariance_scale(residuals: &[Residual]) -> f64 {
    if residuals.is_empty() {
        return 1.0;
    }
    let mean = |s: f64| residuals.iter().map(|r| chi2(r, s)).sum::<f64>() / residuals.len() as f64;
    let (mut lo, mut hi) = (1e-6f64.ln(), 1e8f64.ln());
    if mean(hi.exp()) > 3.0 {
        return hi.exp();
    }
    if mean(lo.exp()) < 3.0 {
        return lo.exp();
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if mean(mid.exp()) > 3.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (0.5 * (lo + hi)).exp()
}

/// `file` with every basis model's noise covariance times `scale` (the predicted
/// covariances, both a new shape's and the mean's, scale with it: `cable-core`'s
/// `BasisModel::predict`).
pub fn scale_noise(file: &CalibrationFile, scale: f64) -> CalibrationFile {
    let mut out = file.clone();
    for s in &mut out.sections {
        let noise = match &mut s.model {
            ModelEntry::Polynomial(e) => &mut e.noise_covariance,
            ModelEntry::Kernel(e) => &mut e.noise_covariance,
            _ => continue,
        };
        for row in noise.iter_mut() {
            for v in row.iter_mut() {
                *v *= scale;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::marginal_likelihood::tests::problem;
    use super::*;
    use nalgebra::DMatrix;

    /// The negative log marginal likelihood 0.5 (y^T K^-1 y + ln|K|) from the dense kernel
    /// K = Phi D Phi^T + sd² I, Phi built entry by entry: an evaluation independent of
    /// [`Evidence`]'s factorisations and caches.
    fn dense_objective(lin: &Linearised, sections: &[SectionCorrection], theta: &[f64]) -> f64 {
        let k = sections.len();
        let sections = with_length_scales(sections, theta);
        let n = lin.y.len() / 3;
        let columns: usize = sections.iter().map(|s| 3 * s.centres.len()).sum();
        let mut phi = DMatrix::zeros(3 * n, columns);
        let mut prior = Vec::with_capacity(columns);
        let mut off = 0;
        for (j, s) in sections.iter().enumerate() {
            let mut f = vec![0.0; s.centres.len()];
            for i in 0..n {
                s.features(lin.counts[j][i], &mut f);
                for (c, fc) in f.iter().enumerate() {
                    for a in 0..3 {
                        for ch in 0..3 {
                            phi[(3 * i + a, off + 3 * c + ch)] = lin.jac[j][i][a][ch] * fc;
                        }
                    }
                }
            }
            prior.extend(std::iter::repeat_n(
                (2.0 * theta[3 * k + j]).exp(),
                3 * s.centres.len(),
            ));
            off += 3 * s.centres.len();
        }
        let d = DMatrix::from_diagonal(&DVector::from_vec(prior));
        let kernel =
            &phi * d * phi.transpose() + DMatrix::identity(3 * n, 3 * n) * (2.0 * theta[4 * k]).exp();
        let ch = kernel.cholesky().unwrap();
        let log_det: f64 = 2.0 * ch.l_dirty().diagonal().iter().map(|v| v.ln()).sum::<f64>();
        0.5 * (lin.y.dot(&ch.solve(&lin.y)) + log_det)
    }

    /// The continuous refinement ends at a marginal likelihood at least as good as the
    /// coordinate search's grid point (here strictly better), its value is the dense
    /// evaluation's, and the dense objective is stationary there (central differences:
    /// measured largest component 0.064 against 89 at the grid point).
    #[test]
    fn continuous_refinement_improves_on_the_grid() {
        let mut rng = SplitMix(17);
        let (mut lin, sections) = problem(40, 8, &mut rng);
        // targets drawn from the model: weights of sd 2 mm and 0.3 mm, noise 0.2 mm
        let truth = [2e-3, 0.3e-3];
        let mut y = DVector::zeros(lin.y.len());
        for (j, s) in sections.iter().enumerate() {
            let w: Vec<[f64; 3]> = (0..s.centres.len())
                .map(|_| std::array::from_fn(|_| truth[j] * rng.normal()))
                .collect();
            let mut f = vec![0.0; s.centres.len()];
            for i in 0..lin.counts[j].len() {
                s.features(lin.counts[j][i], &mut f);
                for a in 0..3 {
                    y[3 * i + a] += (0..3)
                        .map(|ch| {
                            lin.jac[j][i][a][ch] * f.iter().zip(&w).map(|(fc, wc)| fc * wc[ch]).sum::<f64>()
                        })
                        .sum::<f64>();
                }
            }
        }
        for v in y.iter_mut() {
            *v += 0.2e-3 * rng.normal();
        }
        lin.y = y;
        let k = sections.len();
        let mut h = Hyper {
            theta: [
                vec![0.2f64.ln(); 3 * k],
                vec![1e-3f64.ln(); k],
                vec![1e-3f64.ln()],
            ]
            .concat(),
        };
        let mut ev = Evidence::new(&lin, &[8, 8]);
        let grid = search(&mut ev, &sections, &mut h).unwrap();
        let grid_theta = h.theta.clone();
        let refined = refine_continuously(&mut ev, &sections, &mut h, 50).unwrap();
        assert!(refined < grid - 1e-3, "grid {grid}, refined {refined}");
        let dense = dense_objective(&lin, &sections, &h.theta);
        assert!(
            (dense - refined).abs() < 1e-8 * dense.abs(),
            "{dense} vs {refined}"
        );
        assert!((dense_objective(&lin, &sections, &grid_theta) - grid).abs() < 1e-8 * grid.abs());
        let gradient = |theta: &[f64]| -> f64 {
            let mut largest = 0.0f64;
            for p in 0..theta.len() {
                let (mut a, mut b) = (theta.to_vec(), theta.to_vec());
                a[p] += 1e-4;
                b[p] -= 1e-4;
                let g = (dense_objective(&lin, &sections, &a) - dense_objective(&lin, &sections, &b)) / 2e-4;
                largest = largest.max(g.abs());
            }
            largest
        };
        let (at_refined, at_grid) = (gradient(&h.theta), gradient(&grid_theta));
        // (forward differences steer the refinement: it stops within their error)
        assert!(
            at_refined < 0.1 && at_grid > 100.0 * at_refined,
            "gradient {at_refined} (grid {at_grid})"
        );
    }
}
