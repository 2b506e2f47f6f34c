//! The command line: clap structs only. Doc comments are the `--help` text.
//!
//! Argument structs shared by several commands live here (`CalibrationArgs`,
//! `FormatArgs`, `SectionArgs`) so that every command spells a flag the same way.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

/// Kinematics of tendon-driven robotic cables with compressible sections.
///
/// Units are SI throughout: metres, radians (degrees are printed beside them where a
/// person reads them); encoder counts are pulses, positive while a tendon shortens.
/// Exit status: 0 on success, 2 on bad input (the message names the file, line, column
/// or flag), 1 when writing the output fails.
#[derive(Debug, Parser)]
#[command(name = "cable-cli", version, propagate_version = true, max_term_width = 100)]
pub struct Cli {
    /// The command to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Shape of one section from its three tendon length changes (eqs. 5.1-5.6).
    Shape(ShapeArgs),
    /// Forward kinematics: a CSV of encoder counts -> tip positions (and poses), metres.
    Fk(FkArgs),
    /// Fit one section's count model to calibration data and write a calibration file.
    Fit(FitArgs),
    /// Recompute the thesis results from the shipped data (planar constants, Appendix C,
    /// tip errors, the synthetic two-section comparison).
    Reproduce(ReproduceArgs),
    /// Write the calibration files shipped in data/calibration/.
    Calibrations(CalibrationsArgs),
}

/// Output format of commands that print a report.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ReportFormat {
    /// Readable text with units.
    Text,
    /// One JSON object, SI units, for machines.
    Json,
}

/// `--format text|json`, shared by the commands that print a report.
#[derive(Debug, Clone, Args)]
pub struct FormatArgs {
    /// Output format.
    #[arg(long, value_enum, default_value_t = ReportFormat::Text)]
    pub format: ReportFormat,
}

/// `--calib FILE`: a calibration file, shared by every command that needs a robot.
#[derive(Debug, Clone, Args)]
pub struct CalibrationArgs {
    /// Calibration file (JSON, docs/calibration-format.md): one section as written by
    /// `cable-cli fit`, or a robot with sections ordered base to tip.
    #[arg(long, value_name = "FILE.json")]
    pub calib: PathBuf,
}

/// A named section of the thesis prototype.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SectionPreset {
    /// Distal: L0 = 0.34 m, r = 0.00213 m, springs.
    Distal,
    /// Middle: L0 = 0.45 m, r = 0.00213 m, springs.
    Middle,
    /// Base: L0 = 0.60 m, r = 0.00213 m, no springs.
    Base,
}

/// The geometry of one section: a thesis preset, with optional overrides.
#[derive(Debug, Clone, Args)]
pub struct SectionArgs {
    /// Thesis section whose geometry to use.
    #[arg(long, value_enum, default_value_t = SectionPreset::Distal)]
    pub section: SectionPreset,
    /// Relaxed section length L0 (m); overrides the preset's.
    #[arg(long, value_name = "L0_M", allow_negative_numbers = true, value_parser = parse_finite)]
    pub length: Option<f64>,
    /// Tendon radius r, the distance of the tendons from the backbone (m); overrides the
    /// preset's.
    #[arg(long, value_name = "R_M", allow_negative_numbers = true, value_parser = parse_finite)]
    pub tendon_radius: Option<f64>,
    /// Whether the section has springs (compresses); overrides the preset's.
    #[arg(long, value_name = "BOOL", action = clap::ArgAction::Set)]
    pub springs: Option<bool>,
}

/// Arguments of `shape`.
#[derive(Debug, Clone, Args)]
#[command(after_help = "Example: cable-cli shape --lengths=-0.004,0.001,0.0005 --section distal")]
pub struct ShapeArgs {
    /// The three tendon length changes l1,l2,l3 (m; negative when a tendon shortens):
    /// observed changes, or modeled changes when --compression is given.
    #[arg(long, value_name = "L1,L2,L3", allow_hyphen_values = true, value_parser = parse_triple)]
    pub lengths: [f64; 3],
    /// Compression c (m, <= 0 when compressed): the --lengths are then the modeled
    /// changes, and the observed ones are modeled + c (eqs. 5.23-5.25).
    #[arg(long, value_name = "C_M", allow_negative_numbers = true, value_parser = parse_finite)]
    pub compression: Option<f64>,
    #[command(flatten)]
    pub geometry: SectionArgs,
    #[command(flatten)]
    pub format: FormatArgs,
}

/// Output format of `fk`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum TableFormat {
    /// CSV with header `x_m,y_m,z_m` (then `r11,...,r33` with --pose).
    Csv,
    /// A JSON list of `{"tip_m": [x, y, z]}` (with --pose also `"rotation"`).
    Json,
}

/// Arguments of `fk`.
#[derive(Debug, Clone, Args)]
#[command(after_help = "\
COUNTS.csv has a header row and one configuration per row. With S sections, the counts are \
the columns named sigma1..sigma{3S} (any order, other columns ignored) when the header has \
them, otherwise the file must have exactly 3S columns, read in order. Rows whose counts lie \
outside the data the calibration was fitted on are still computed, with a warning on \
stderr.")]
pub struct FkArgs {
    #[command(flatten)]
    pub calibration: CalibrationArgs,
    /// CSV of encoder counts, 3 per section, base to tip.
    #[arg(value_name = "COUNTS.csv")]
    pub counts: PathBuf,
    /// Also print the tip rotation r11..r33 (row-major, base frame).
    #[arg(long)]
    pub pose: bool,
    /// Output format.
    #[arg(long, value_enum, default_value_t = TableFormat::Csv)]
    pub format: TableFormat,
    /// Write to FILE instead of stdout.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

/// The model family `fit` fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModelFamily {
    /// The 27-coefficient quadratic of eq. 5.38; data with sigma1, sigma2, sigma3,
    /// phi_*, theta_* and lambda_* or s_*.
    Poly27,
    /// The planar linear model of eqs. 5.11, 5.13; data with sigma, phi_*, s_*.
    Planar,
}

/// Arguments of `fit`.
#[derive(Debug, Clone, Args)]
#[command(after_help = "\
Column names carry units: phi_deg|phi_rad, lambda_m|lambda_cm|lambda_mm (or s_*), \
theta_deg|theta_rad; counts sigma1..sigma3 (poly27) or sigma (planar). Any column order; \
other columns are ignored. The report gives RMS residuals per output (c, l1, l2, l3), rank, \
condition number, leave-one-out RMS and the tip position errors against the measured \
shapes.")]
pub struct FitArgs {
    /// Calibration data (CSV with units in the column names, like data/appendix_a_distal.csv).
    #[arg(value_name = "DATA.csv")]
    pub data: PathBuf,
    /// Relaxed section length L0 (m).
    #[arg(long, value_name = "L0_M", allow_negative_numbers = true, value_parser = parse_finite)]
    pub length: f64,
    /// Tendon radius r (m).
    #[arg(long, value_name = "R_M", allow_negative_numbers = true, value_parser = parse_finite)]
    pub tendon_radius: f64,
    /// Model family to fit.
    #[arg(long, value_enum, default_value_t = ModelFamily::Poly27)]
    pub model: ModelFamily,
    /// Whether the section has springs (compresses); false for a base section.
    #[arg(long, value_name = "BOOL", default_value_t = true, action = clap::ArgAction::Set)]
    pub springs: bool,
    /// Name of the section in the calibration file [default: the data file's stem].
    #[arg(long)]
    pub name: Option<String>,
    /// Fit only the rows whose `in_thesis_fit` column is true (Appendix B: the 124 rows the
    /// thesis used); by default every row is fitted.
    #[arg(long)]
    pub thesis_rows: bool,
    /// The calibration file to write (one section).
    #[arg(long, value_name = "SECTION.json")]
    pub out: PathBuf,
    #[command(flatten)]
    pub format: FormatArgs,
}

/// Arguments of `reproduce`.
#[derive(Debug, Clone, Args)]
pub struct ReproduceArgs {
    /// Read the data sets from DIR (the file names of data/) instead of the copy embedded
    /// in this build.
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    #[command(flatten)]
    pub format: FormatArgs,
}

/// Arguments of `calibrations`.
#[derive(Debug, Clone, Args)]
pub struct CalibrationsArgs {
    /// Directory to write thesis_robot.json, thesis_planar.json,
    /// three_section_synthetic_base.json and synthetic_base.json to (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out_dir: PathBuf,
}

/// A finite number.
pub fn parse_finite(s: &str) -> Result<f64, String> {
    let v: f64 = s.trim().parse().map_err(|_| format!("`{s}` is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("`{s}` is not a finite number"))
    }
}

/// Three finite numbers separated by commas.
pub fn parse_triple(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 3 {
        return Err(format!(
            "expected three comma-separated numbers, found {}",
            parts.len()
        ));
    }
    let mut out = [0.0; 3];
    for (o, p) in out.iter_mut().zip(parts) {
        *o = parse_finite(p)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn clap_definition_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn triples_and_negative_values() {
        assert_eq!(parse_triple("-0.004, 0.001,0"), Ok([-0.004, 0.001, 0.0]));
        assert!(parse_triple("1,2").is_err());
        assert!(parse_triple("1,nan,2").unwrap_err().contains("finite"));
        assert!(parse_triple("1,x,2").unwrap_err().contains("`x`"));
        let cli = Cli::try_parse_from([
            "cable-cli",
            "shape",
            "--lengths",
            "-0.004,0.001,0.0005",
            "--compression",
            "-0.002",
            "--section",
            "middle",
        ])
        .unwrap();
        let Command::Shape(a) = cli.command else {
            panic!("parsed {cli:?}")
        };
        assert_eq!(a.lengths, [-0.004, 0.001, 0.0005]);
        assert_eq!(a.compression, Some(-0.002));
        assert_eq!(a.geometry.section, SectionPreset::Middle);
    }

    #[test]
    fn fit_defaults() {
        let cli = Cli::try_parse_from([
            "cable-cli",
            "fit",
            "d.csv",
            "--length",
            "0.34",
            "--tendon-radius",
            "0.00213",
            "--out",
            "s.json",
        ])
        .unwrap();
        let Command::Fit(a) = cli.command else {
            panic!("parsed {cli:?}")
        };
        assert_eq!(a.model, ModelFamily::Poly27);
        assert!(a.springs && !a.thesis_rows);
        assert_eq!(a.format.format, ReportFormat::Text);
        let e = Cli::try_parse_from(["cable-cli", "fit", "d.csv", "--out", "s.json"]).unwrap_err();
        assert_eq!(e.exit_code(), 2);
    }
}
