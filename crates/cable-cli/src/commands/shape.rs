//! `cable-cli shape`: the shape of one section from its tendon length changes
//! (eqs. 5.1-5.6, with the compression split of eqs. 5.23-5.25).

use cable_core::{Arc, Section};
use serde_json::json;

use crate::cli::{ReportFormat, ShapeArgs};
use crate::commands::{fmt_value, section_from};
use crate::error::{CliError, CliResult};
use crate::output::Output;

/// The computed shape and the inputs it came from.
#[derive(Debug, Clone, Copy)]
pub struct ShapeResult {
    /// Observed length changes (m).
    pub observed: [f64; 3],
    /// Compression c (m).
    pub compression: f64,
    /// Modeled length changes (m).
    pub modeled: [f64; 3],
    /// The arc.
    pub arc: Arc<f64>,
}

/// The shape from `--lengths` (observed, or modeled with `--compression`).
pub fn compute(
    section: &Section<f64>,
    lengths: [f64; 3],
    compression: Option<f64>,
) -> CliResult<ShapeResult> {
    let (observed, compression, modeled) = match compression {
        Some(c) => (lengths.map(|l| l + c), c, lengths),
        None => {
            let a = section
                .split_compression(lengths)
                .map_err(|e| CliError::Input(format!("--lengths: {e}")))?;
            (lengths, a.compression, a.modeled)
        }
    };
    let arc = section
        .physical_arc(observed)
        .map_err(|e| CliError::Input(domain_message(section, lengths, observed, e)))?;
    Ok(ShapeResult {
        observed,
        compression,
        modeled,
        arc,
    })
}

/// The message for a shape refused by [`Section::physical_arc`], naming the value.
fn domain_message(
    section: &Section<f64>,
    lengths: [f64; 3],
    observed: [f64; 3],
    e: cable_core::Error,
) -> String {
    // shortest round-trip forms, as the user would type them
    let v = |x: f64| {
        if x == 0.0 || (1e-4..1e6).contains(&x.abs()) {
            format!("{x}")
        } else {
            format!("{x:e}")
        }
    };
    let given = format!("--lengths={},{},{}", v(lengths[0]), v(lengths[1]), v(lengths[2]));
    match e {
        cable_core::Error::LengthChangeBeyondSection { tendon } => {
            let l = observed[tendon as usize];
            format!(
                "{given}: the observed change of tendon {} is {} m, larger in magnitude than the section length L0 = {} m ({})",
                tendon + 1,
                v(l),
                section.length(),
                if l < 0.0 {
                    "a tendon cannot shorten by more than its length, eq. 5.20"
                } else {
                    "a tendon cannot stretch to more than twice its relaxed length"
                }
            )
        }
        cable_core::Error::RadiusBelowTendonRadius => {
            let radius = section
                .arc_from_observed(observed)
                .map(|a| a.radius())
                .unwrap_or(f64::NAN);
            format!(
                "{given}: the radius of curvature would be {} m, smaller than the tendon radius r = {} m (a tendon would need a negative length, eq. 5.20)",
                fmt_value(radius),
                section.tendon_radius()
            )
        }
        e => format!("{given}: {e}"),
    }
}

/// Runs the command.
pub fn run(args: &ShapeArgs) -> CliResult {
    let (name, section) = section_from(&args.geometry)?;
    let r = compute(&section, args.lengths, args.compression)?;
    let text = match args.format.format {
        ReportFormat::Text => text(name, &section, &r),
        ReportFormat::Json => {
            let mut s = serde_json::to_string_pretty(&json_value(name, &section, &r))
                .unwrap_or_else(|_| unreachable!("finite numbers serialize"));
            s.push('\n');
            s
        }
    };
    let mut out = Output::stdout();
    out.text(&text)?;
    out.finish()
}

/// -0 as 0, for printing.
fn z(x: f64) -> f64 {
    x + 0.0
}

/// The JSON report (SI units; `radius_m` is null when straight).
pub fn json_value(name: &str, section: &Section<f64>, r: &ShapeResult) -> serde_json::Value {
    let a = &r.arc;
    let tip = a.tip();
    let radius = a.radius();
    json!({
        "section": {
            "name": name,
            "length_m": section.length(),
            "tendon_radius_m": section.tendon_radius(),
            "springs": section.has_springs(),
        },
        "observed_m": r.observed.map(z),
        "compression_m": z(r.compression),
        "modeled_m": r.modeled.map(z),
        "curvature_per_m": z(a.curvature()),
        "radius_m": radius.is_finite().then_some(radius),
        "bending_angle_rad": z(a.bending_angle()),
        "bending_angle_deg": z(a.bending_angle().to_degrees()),
        "plane_angle_rad": z(a.plane_angle()),
        "plane_angle_deg": z(a.plane_angle().to_degrees()),
        "arc_length_m": a.arc_length(),
        "tip_m": [z(tip.x), z(tip.y), z(tip.z)],
    })
}

/// The text report.
pub fn text(name: &str, section: &Section<f64>, r: &ShapeResult) -> String {
    let a = &r.arc;
    let tip = a.tip();
    let radius = if a.radius().is_finite() {
        format!("{} m", fmt_value(a.radius()))
    } else {
        "inf (straight)".into()
    };
    let f = fmt_value;
    format!(
        "section        {name}: L0 = {} m, r = {} m, {}\n\
         observed       l1 = {}, l2 = {}, l3 = {} m\n\
         compression    c = {} m; modeled l1 = {}, l2 = {}, l3 = {} m\n\
         curvature      {} 1/m\n\
         radius         {radius}\n\
         bending angle  {} rad ({} deg)\n\
         plane angle    {} rad ({} deg)\n\
         arc length     {} m\n\
         tip            x = {}, y = {}, z = {} m\n",
        section.length(),
        section.tendon_radius(),
        if section.has_springs() {
            "springs"
        } else {
            "no springs"
        },
        f(r.observed[0]),
        f(r.observed[1]),
        f(r.observed[2]),
        f(r.compression),
        f(r.modeled[0]),
        f(r.modeled[1]),
        f(r.modeled[2]),
        f(a.curvature()),
        f(a.bending_angle()),
        f(a.bending_angle().to_degrees()),
        f(a.plane_angle()),
        f(a.plane_angle().to_degrees()),
        f(a.arc_length()),
        f(tip.x),
        f(tip.y),
        f(tip.z),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn straight_and_modeled() {
        let s = Section::thesis_distal();
        let r = compute(&s, [-0.01; 3], None).unwrap();
        assert_eq!(r.compression, -0.01);
        assert_eq!(r.modeled, [0.0; 3]);
        let r = compute(&s, [0.0; 3], None).unwrap();
        assert_eq!(r.arc.curvature(), 0.0);
        let v = json_value("distal", &s, &r);
        assert!(v["radius_m"].is_null());
        assert_eq!(v["plane_angle_rad"], 0.0);
        // modeled + compression is the same shape as the observed changes
        let obs = [-0.004, 0.001, 0.0005];
        let a = compute(&s, obs, None).unwrap();
        let b = compute(&s, a.modeled, Some(a.compression)).unwrap();
        assert!((a.arc.curvature() - b.arc.curvature()).abs() < 1e-12);
        assert!((a.arc.plane_angle() - b.arc.plane_angle()).abs() < 1e-12);
        assert!(compute(&s, [-0.4; 3], None).is_err());
    }

    /// Issue 12 item 5: unphysical length changes are refused, naming the value.
    #[test]
    fn refuses_unphysical_shapes() {
        let s = Section::thesis_distal();
        for (l, value) in [([-1.0, 0.0, 0.0], "-1 m"), ([1e300, 0.0, 0.0], "1e300 m")] {
            let e = compute(&s, l, None).unwrap_err();
            assert_eq!(e.exit_code(), 2);
            let m = e.to_string();
            assert!(
                m.contains(value) && m.contains("tendon 1") && m.contains("0.34"),
                "{m}"
            );
        }
    }
}
