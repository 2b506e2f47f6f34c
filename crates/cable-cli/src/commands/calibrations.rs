//! `cable-cli calibrations`: writes the calibration files shipped in `data/calibration/`,
//! so the shipped copies can be checked against what the code computes
//! ([`cable_calib::thesis_fits`]).

use cable_calib::thesis_fits;
use cable_io::calibration::{CalibrationFile, FORMAT, VERSION};
use cable_io::thesis;

use crate::cli::CalibrationsArgs;
use crate::error::{CliError, CliResult};
use crate::output::Output;

/// The shipped files: (file name, contents).
pub fn files() -> CliResult<Vec<(&'static str, CalibrationFile)>> {
    let synthetic_base = CalibrationFile {
        format: FORMAT.into(),
        version: VERSION,
        name: Some("synthetic-base".into()),
        description: Some(
            "SYNTHETIC base section (L0 = 0.60 m, no springs): the thesis has no calibration data \
             for its base, so this linear model (l_i = -1e-5 m per count times (sigma_i - mean \
             sigma), c = 0) is invented for examples and benchmarks. Not a measurement."
                .into(),
        ),
        section_offset_rad: None,
        sections: vec![thesis::synthetic_base_entry()],
    };
    Ok(vec![
        ("thesis_robot.json", thesis_fits::robot()?),
        ("thesis_robot_selected.json", thesis_fits::selected_robot()?),
        ("thesis_planar.json", thesis::planar_robot()),
        (
            "three_section_synthetic_base.json",
            thesis_fits::three_section_robot()?,
        ),
        ("synthetic_base.json", synthetic_base),
    ])
}

/// Runs the command.
pub fn run(args: &CalibrationsArgs) -> CliResult {
    let dir = &args.out_dir;
    std::fs::create_dir_all(dir).map_err(|source| {
        CliError::File(cable_io::Error::Io {
            path: dir.clone(),
            source,
        })
    })?;
    let mut out = Output::stdout();
    for (name, file) in files()? {
        let path = dir.join(name);
        file.save(&path)?;
        out.text(&format!("wrote {}\n", path.display()))?;
    }
    out.finish()
}
