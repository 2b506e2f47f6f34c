//! The count models on arrays: predictions, leverage, leave-one-out predictions and
//! coverage of the 27-term model (eq. 5.38), and the fits of the 27-term and planar
//! models (listings D.1-D.3).

use cable_core::{Coverage, Error, FitError, PlanarFit, PlanarModel, Poly27, Poly27Fit, Quantity, Section};

use crate::error::{check_len, BatchError, Result};

fn finite_counts(row: usize, c: &[f64]) -> Result<[f64; 3]> {
    let c = [c[0], c[1], c[2]];
    if c.iter().all(|v| v.is_finite()) {
        Ok(c)
    } else {
        Err(BatchError::row(row, Error::NonFinite(Quantity::Count)))
    }
}

/// Predictions (c, l1, l2, l3) of the 27-term model for counts (`3 N`) into `out`
/// (`4 N`), metres.
pub fn poly_predict(model: &Poly27<f64>, counts: &[f64], out: &mut [f64]) -> Result<()> {
    let n = counts.len() / 3;
    check_len("counts", counts.len(), 3 * n)?;
    check_len("out", out.len(), 4 * n)?;
    for (i, (c, o)) in counts.chunks_exact(3).zip(out.chunks_exact_mut(4)).enumerate() {
        let a = model.evaluate(finite_counts(i, c)?);
        o.copy_from_slice(&[a.compression, a.modeled[0], a.modeled[1], a.modeled[2]]);
    }
    Ok(())
}

/// Leverage (hat value) of each row of counts (`3 N`) under a fit, into `out` (`N`).
pub fn poly_leverage(fit: &Poly27Fit<f64>, counts: &[f64], out: &mut [f64]) -> Result<()> {
    let n = counts.len() / 3;
    check_len("counts", counts.len(), 3 * n)?;
    check_len("out", out.len(), n)?;
    for (i, c) in counts.chunks_exact(3).enumerate() {
        out[i] = fit.leverage(finite_counts(i, c)?);
    }
    Ok(())
}

/// Leave-one-out predictions for training rows (counts `3 N`, targets `4 N`) into `out`
/// (`4 N`); NaN for a row with leverage 1 (nothing else constrains the fit there).
pub fn poly_loo(fit: &Poly27Fit<f64>, counts: &[f64], targets: &[f64], out: &mut [f64]) -> Result<()> {
    let n = counts.len() / 3;
    check_len("counts", counts.len(), 3 * n)?;
    check_len("targets", targets.len(), 4 * n)?;
    check_len("out", out.len(), 4 * n)?;
    for i in 0..n {
        let c = finite_counts(i, &counts[3 * i..3 * i + 3])?;
        let t: [f64; 4] = core::array::from_fn(|o| targets[4 * i + o]);
        if let Some(o) = t.iter().position(|v| !v.is_finite()) {
            return Err(BatchError::Fit(FitError::NonFiniteTarget { row: i, output: o }));
        }
        let p = fit.loo_prediction(c, t).unwrap_or([f64::NAN; 4]);
        out[4 * i..4 * i + 4].copy_from_slice(&p);
    }
    Ok(())
}

/// The coverage code of [`Coverage`]: 0 covered, 1 outside the fitted range of a
/// channel, 2 an activity pattern not seen in the fit data, 3 inside both but farther
/// from the fit data than any fitted row.
pub fn coverage_code(c: Coverage) -> u8 {
    match c {
        Coverage::Covered => 0,
        Coverage::OutsideRange { .. } => 1,
        Coverage::UnseenPattern => 2,
        Coverage::BeyondData => 3,
    }
}

/// Coverage codes ([`coverage_code`]) of counts (`3 N`) for a model domain, into `out`
/// (`N`). NaN counts are outside every range.
pub fn poly_coverage(model: &Poly27<f64>, counts: &[f64], out: &mut [u8]) -> Result<()> {
    let n = counts.len() / 3;
    check_len("counts", counts.len(), 3 * n)?;
    check_len("out", out.len(), n)?;
    for (i, c) in counts.chunks_exact(3).enumerate() {
        out[i] = coverage_code(model.domain.classify([c[0], c[1], c[2]]));
    }
    Ok(())
}

/// A least-squares fit of the 27-term model with its leave-one-out RMS.
#[derive(Debug, Clone)]
pub struct PolyFitOutcome {
    /// The fit (model, rank, conditioning, undetermined monomials, RMS).
    pub fit: Poly27Fit<f64>,
    /// Leave-one-out RMS residual per output (m); `None` when some row has leverage 1.
    pub cv_rms: Option<[f64; 4]>,
}

/// Fits the 27-term model (eq. 5.38) to counts (`3 N`) and targets (`4 N`, columns c,
/// l1, l2, l3 in metres).
pub fn fit_poly(counts: &[f64], targets: &[f64]) -> Result<PolyFitOutcome> {
    let n = counts.len() / 3;
    check_len("counts", counts.len(), 3 * n)?;
    check_len("targets", targets.len(), 4 * n)?;
    let c: Vec<[f64; 3]> = counts.chunks_exact(3).map(|r| [r[0], r[1], r[2]]).collect();
    let t: Vec<[f64; 4]> = targets
        .chunks_exact(4)
        .map(|r| [r[0], r[1], r[2], r[3]])
        .collect();
    let fit = Poly27Fit::fit(&c, &t).map_err(BatchError::Fit)?;
    let mut sq = [0.0f64; 4];
    let mut ok = true;
    for (ci, ti) in c.iter().zip(&t) {
        match fit.loo_prediction(*ci, *ti) {
            Some(p) => {
                for o in 0..4 {
                    sq[o] += (p[o] - ti[o]) * (p[o] - ti[o]);
                }
            }
            None => ok = false,
        }
    }
    let cv_rms = ok.then(|| sq.map(|s| (s / n as f64).sqrt()));
    Ok(PolyFitOutcome { fit, cv_rms })
}

/// Planar slopes (m, n) of listings D.1-D.3 from counts, bending angles (rad) and arc
/// lengths (m), `N` each.
pub fn fit_planar(
    section: &Section<f64>,
    counts: &[f64],
    phi: &[f64],
    arc_length: &[f64],
) -> Result<PlanarModel<f64>> {
    let n = counts.len();
    check_len("phi", phi.len(), n)?;
    check_len("arc_length", arc_length.len(), n)?;
    let mut f = PlanarFit::new(section);
    for i in 0..n {
        let (c, p, s) = (counts[i], phi[i], arc_length[i]);
        let bad = if !c.is_finite() {
            Some(Error::NonFinite(Quantity::Count))
        } else if !p.is_finite() {
            Some(Error::NonFinite(Quantity::BendingAngle))
        } else if !s.is_finite() {
            Some(Error::NonFinite(Quantity::ArcLength))
        } else if c < 0.0 {
            Some(Error::Negative(Quantity::Count))
        } else if p < 0.0 {
            Some(Error::Negative(Quantity::BendingAngle))
        } else if s <= 0.0 {
            Some(Error::NonPositiveArcLength)
        } else {
            None
        };
        if let Some(e) = bad {
            return Err(BatchError::row(i, e));
        }
        f.push(c, p, s).map_err(BatchError::Fit)?;
    }
    f.finish().map_err(BatchError::Fit)
}
