//! The report of a robot fit as JSON, SI units: what `cable-cli fit-robot --format json`
//! prints and `cable.fit_robot` returns.

use serde_json::{json, Value};

use super::{Estimate, RobotFit};

/// The report: `samples`, `iterations`, `estimates` (`section` name or null for the
/// offset, `parameter` with its unit in the name, `value`, `sd`, `"inf"` when the samples
/// do not determine it), `fixed` (`section`, `parameter`, `reason`), `start_tip_rms_m`,
/// `training_tip_rms_m` and `held_out` (`folds`, `start_tip_rms_m`, `refined_tip_rms_m`,
/// `start_tip_median_m`, `refined_tip_median_m`; null without folds) and
/// `model_correction` (null, or for `kernel`: `families`, `length_scales` (three per
/// section, one per count channel), `weight_sd_m` per section, `noise_sd`, `covariance_scale`,
/// `covariance_from_held_out`). `names` are the sections' names, base to tip.
pub fn report_json(fit: &RobotFit, names: &[String]) -> Value {
    let section = |j: Option<usize>| j.map(|j| names[j].clone());
    let estimate = |e: &Estimate| {
        json!({
            "section": section(e.parameter.section),
            "parameter": e.parameter.kind.name(),
            "value": e.value,
            "sd": if e.sd.is_finite() { json!(e.sd) } else { json!("inf") },
        })
    };
    json!({
        "samples": fit.samples,
        "iterations": fit.iterations,
        "estimates": fit.estimates.iter().map(estimate).collect::<Vec<_>>(),
        "fixed": fit.fixed.iter().map(|f| json!({
            "section": section(f.parameter.section),
            "parameter": f.parameter.kind.name(),
            "reason": f.reason,
        })).collect::<Vec<_>>(),
        "start_tip_rms_m": fit.start_rms_m,
        "training_tip_rms_m": fit.training_rms_m,
        "held_out": fit.held_out.as_ref().map(|h| json!({
            "folds": h.folds,
            "start_tip_rms_m": h.start_rms_m,
            "refined_tip_rms_m": h.refined_rms_m,
            "start_tip_median_m": h.start_median_m,
            "refined_tip_median_m": h.refined_median_m,
        })),
        "model_correction": fit.shape.as_ref().map(|c| json!({
            "families": c.families,
            "length_scales": c.length_scales,
            "weight_sd_m": c.weight_sd_m,
            "noise_sd": c.noise_sd,
            "covariance_scale": c.covariance_scale,
            "covariance_from_held_out": c.covariance_from_held_out,
        })),
    })
}
