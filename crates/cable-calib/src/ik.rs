//! Inverse kinematics set up from a calibration file: a [`cable_core::IkSolver`] for the
//! file's robot, with each section's count limits from its model
//! ([`cable_core::SectionLimits::from_model`]: counts >= 0, inside a 27-term model's
//! `count_range`, on the `active_channel_sets`) and, for every model that stores
//! the `training_counts` of its fit, the coverage envelope of those rows
//! ([`cable_core::CoverageEnvelope`]), so solutions stay where the data supports the model.

use cable_core::{CoverageEnvelope, IkSolver};

use crate::Result;
use cable_io::calibration::CalibrationFile;
use cable_io::Error as FileError;

/// The leverage bound of the envelopes built here: 1, the largest leverage a training row
/// can have ("the fit knows the model there at least as well as one measurement would").
pub const MAX_LEVERAGE: f64 = 1.0;

/// The solver for the robot described by `file` (`source` names the file in errors):
/// limits from the models, envelopes from the stored training counts where present
/// (sections without them are limited by their count box and patterns only). Boxed: a
/// solver is about 125 KB.
pub fn solver(file: &CalibrationFile, source: &str) -> Result<Box<IkSolver<f64>>> {
    let robot = file.to_robot(source)?;
    let mut solver = Box::new(IkSolver::new(&robot));
    for (j, entry) in file.sections.iter().enumerate() {
        let Some(rows) = entry.training_counts() else {
            continue;
        };
        let envelope = CoverageEnvelope::from_training_counts(rows, MAX_LEVERAGE).map_err(|e| {
            FileError::calibration(
                source,
                format!("section `{}`: model.training_counts: {e}", entry.name),
            )
        })?;
        solver.set_envelope(j, envelope).map_err(|e| FileError::Model {
            context: format!("{source}: section `{}`", entry.name),
            source: e,
        })?;
    }
    Ok(solver)
}

/// The names of the sections whose solutions are confined to a coverage envelope.
pub fn enveloped_sections<'a>(file: &'a CalibrationFile, solver: &IkSolver<f64>) -> Vec<&'a str> {
    file.sections
        .iter()
        .enumerate()
        .filter(|(j, _)| solver.envelope(*j).is_some())
        .map(|(_, s)| s.name.as_str())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use cable_core::nalgebra::Vector3;
    use cable_core::IkTarget;
    use cable_io::calibration::ModelEntry;
    use cable_io::thesis;

    #[test]
    fn shipped_robot_gets_envelopes_and_round_trips() {
        let file = thesis::three_section_robot().unwrap();
        let s = solver(&file, "three").unwrap();
        assert_eq!(enveloped_sections(&file, &s), vec!["middle", "distal"]);
        assert!(s.envelope(0).is_none(), "the synthetic base has no training data");
        // a measured configuration of each section: reachable, reached inside the limits
        let m = file.sections[1].training_counts().unwrap()[40];
        let d = file.sections[2].training_counts().unwrap()[100];
        let counts = [30.0, 0.0, 60.0, m[0], m[1], m[2], d[0], d[1], d[2]];
        let tip = s.robot().tip(&counts).unwrap();
        let sol = s.solve(&IkTarget::position(tip), &[0.0; 9]).unwrap();
        assert!(sol.converged, "{sol:?}");
        assert!(sol.residual < 1e-6);
        assert!(s.is_supported(sol.counts()));
        let back = s.robot().tip(sol.counts()).unwrap();
        assert!((back - tip).norm() < 1e-6);
        // unreachable: the closest supported configuration, flagged
        let far = s.solve(&IkTarget::position(Vector3::new(2.0, 0.0, 0.0)), &[0.0; 9]);
        let far = far.unwrap();
        assert!(!far.converged && far.residual > 0.5);
        assert!(s.is_supported(far.counts()));
    }

    #[test]
    fn selected_families_get_envelopes_too() {
        let text = include_str!("../../../data/calibration/thesis_robot_selected.json");
        let file = CalibrationFile::parse(text, "selected").unwrap();
        let s = solver(&file, "selected").unwrap();
        assert_eq!(enveloped_sections(&file, &s), vec!["middle", "distal"]);
        // a measured configuration of each section is reached inside the envelope
        let m = file.sections[0].training_counts().unwrap()[40];
        let d = file.sections[1].training_counts().unwrap()[100];
        let counts = [m[0], m[1], m[2], d[0], d[1], d[2]];
        let tip = s.robot().tip(&counts).unwrap();
        let sol = s.solve(&IkTarget::position(tip), &[0.0; 6]).unwrap();
        assert!(sol.converged && sol.residual < 1e-6, "{sol:?}");
        assert!(s.is_supported(sol.counts()));
    }

    #[test]
    fn files_without_training_counts_use_limits_only() {
        let mut file = thesis::robot().unwrap();
        for sec in &mut file.sections {
            if let ModelEntry::Poly27 { training_counts, .. } = &mut sec.model {
                *training_counts = None;
            }
        }
        let s = solver(&file, "f").unwrap();
        assert!(enveloped_sections(&file, &s).is_empty());
        // and the planar robot: no 27-term model at all
        let p = thesis::planar_robot();
        assert!(enveloped_sections(&p, &solver(&p, "p").unwrap()).is_empty());
    }

    #[test]
    fn bad_training_counts_name_the_field() {
        let mut file = thesis::robot().unwrap();
        if let ModelEntry::Poly27 { training_counts, .. } = &mut file.sections[1].model {
            training_counts.as_mut().unwrap()[3][1] = f64::NAN;
        }
        let e = file.to_robot("x.json").unwrap_err().to_string();
        assert_eq!(
            e,
            "x.json: section `distal`: model.training_counts: row 4 is not finite"
        );
        // an empty list is refused too, when parsing
        let mut v: serde_json::Value = serde_json::from_str(&thesis::robot().unwrap().to_json()).unwrap();
        v["sections"][1]["model"]["training_counts"] = serde_json::json!([]);
        let e = CalibrationFile::parse(&v.to_string(), "y.json")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("section `distal`: model.training_counts: empty"),
            "{e}"
        );
    }
}
