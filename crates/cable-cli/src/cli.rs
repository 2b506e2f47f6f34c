//! The command line: clap structs only. Doc comments are the `--help` text.
//!
//! Argument structs shared by several commands live here (`CalibrationArgs`,
//! `FormatArgs`, `SectionArgs`) so that every command spells a flag the same way.

use std::path::PathBuf;

use cable_calib::robot_fit::ModelCorrection;
use cable_calib::selection::Family;
use clap::{Args, Parser, Subcommand, ValueEnum};

/// Kinematics of tendon-driven robotic cables with compressible sections.
///
/// Units are SI throughout: metres, radians (degrees are printed beside them where a
/// person reads them); encoder counts are pulses, positive while a tendon shortens.
/// Exit status: 0 on success, 2 on bad input (the message names the file, line, column
/// or flag; an output path that cannot be opened for writing is bad input), 1 when a
/// write fails part way (a full disk, a device error: fk, fit and record alike) or the
/// robot does not do what was asked.
///
/// The live commands (ports, sim, monitor, send, goto, record, teleop, demo) talk to the
/// thesis robot's boards (firmware listing D.9, one board per section) or, without
/// --port, to built-in simulated boards.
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
    /// Inverse kinematics: target tip positions (m) -> encoder counts inside the
    /// calibrated region.
    Ik(IkArgs),
    /// Fit one section's count model to calibration data and write a calibration file.
    Fit(FitArgs),
    /// Calibrate a whole robot from tracked tips: every section's length, tendon radius,
    /// pattern rotation and encoder gains and the inter-section offset, fitted jointly to
    /// samples of counts and measured tip positions, starting from --calib; reports the
    /// held-out tip error of the refined and the starting robot and writes the refined
    /// calibration file.
    FitRobot(FitRobotArgs),
    /// Recompute the thesis results from the shipped data (planar constants, Appendix C,
    /// tip errors, the synthetic two-section comparison).
    Reproduce(ReproduceArgs),
    /// Write the calibration files shipped in data/calibration/.
    Calibrations(CalibrationsArgs),
    /// List this machine's serial ports (a board shows up as a USB serial port); with
    /// --probe, the firmware each board runs.
    Ports(PortsArgs),
    /// Start simulated boards (the D.9 firmware on an Uno, each on a pseudo-terminal):
    /// prints `board <i> <path>` per board, then runs until Ctrl-C or --duration.
    Sim(SimArgs),
    /// Live counts, signed positions and tip pose, as a terminal view or JSON lines.
    Monitor(MonitorArgs),
    /// Send raw firmware commands to one board, e.g. `zz7`.
    Send(SendArgs),
    /// Move one board's tendons to target positions (counts) by single moves.
    Goto(GotoArgs),
    /// Record timestamped samples (counts, positions, tip) to CSV, flushed line by line.
    Record(RecordArgs),
    /// Keyboard control of every section, with the live pose.
    Teleop(TeleopArgs),
    /// The demo: simulated boards, the cable moved through a few poses, true vs tracked tip.
    Demo(DemoArgs),
    /// Fit the rigid transform from a tip tracker's frame to the robot's base frame from
    /// paired points (docs/tip-tracking.md); prints it with its RMS residual.
    Register(RegisterArgs),
    /// Follow a path of tip waypoints in closed loop on a tip tracker, recording the
    /// measured error at each waypoint.
    Trace(TraceArgs),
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
#[command(
    after_help = "Shapes outside the physical domain of a section are refused (exit 2, naming the \
value): an arc length s <= 0 (eqs. 5.4, 5.6), a radius of curvature below the tendon radius (lambda < r, \
where a tendon would need a negative length, eq. 5.20), or an observed change larger in magnitude than \
the section length (|l_i| > L0).

Example: cable-cli shape --lengths=-0.004,0.001,0.0005 --section distal"
)]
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
    /// Also print the covariance of the tip (m²) that the calibration's models predict
    /// for a new measurement: CSV columns cov_xx_m2, cov_xy_m2, cov_xz_m2, cov_yy_m2,
    /// cov_yz_m2, cov_zz_m2 and `uncertainty` (bounded; unbounded, entries `inf`, where
    /// the data leave an excited direction undetermined; unavailable, entries empty, for
    /// models without uncertainty: poly27, planar); JSON keys `tip_cov_m2` (3 x 3, null
    /// unless bounded) and `uncertainty`.
    #[arg(long)]
    pub cov: bool,
    /// Output format.
    #[arg(long, value_enum, default_value_t = TableFormat::Csv)]
    pub format: TableFormat,
    /// Write to FILE instead of stdout.
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// What to do with a row the model gives no result for (counts whose length changes
    /// leave no arc length, or overflow). `raise`: stop at the first such row with its
    /// line, exit 2, write nothing. `nan`: write such rows as NaN (JSON: null) with a
    /// `status` column (JSON key) naming the reason (no_arc_length, non_finite_shape,
    /// model_error; `ok` for the other rows, which are exactly as with `raise`), exit 0.
    /// Malformed fields (not a number, not finite, beyond the plausible counts) exit 2
    /// either way.
    #[arg(long, value_enum, default_value_t = RowErrors::Raise)]
    pub errors: RowErrors,
}

/// `fk --errors`: what a row the model gives no result for does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RowErrors {
    /// Stop with the row's error (exit 2, nothing written).
    Raise,
    /// Write the row as NaN with a `status` naming the reason, and go on.
    Nan,
}

/// Output format of `ik`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum IkFormat {
    /// Readable text with units.
    Text,
    /// One JSON object per target (a list of them for --targets): `counts`,
    /// `residual_m`, `converged`, `status`, `iterations`, `target_m`, `tip_m`.
    Json,
    /// CSV with header `sigma1..sigmaK,residual_m,converged` (K = 3 per section, base to
    /// tip), one row per target; `fk` reads it back.
    Csv,
}

/// Arguments of `ik`.
#[derive(Debug, Clone, Args)]
#[command(
    group(clap::ArgGroup::new("goal").required(true).args(["target", "targets"])),
    after_help = "\
TARGETS.csv has a header row with columns x_m,y_m,z_m (any order, other columns ignored; \
x_mm or x_cm are converted) and one target per row; each target is warm-started from the \
previous solution. Solutions stay inside each section's count limits (counts >= 0, the \
fitted count range and tendon combinations) and, for models whose calibration stores \
training_counts, inside the coverage envelope of the fitted data. A target outside that \
region is not an error: the closest configuration is reported with converged = false (and \
a warning on stderr). Exit status 2 on bad input, naming the file and line or the flag.",
    after_long_help = None::<&str>
)]
pub struct IkArgs {
    #[command(flatten)]
    pub calibration: CalibrationArgs,
    /// One target tip position x,y,z (m, base frame).
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true, value_parser = parse_triple)]
    pub target: Option<[f64; 3]>,
    /// A CSV of target tip positions (columns x_m,y_m,z_m).
    #[arg(long, value_name = "TARGETS.csv")]
    pub targets: Option<PathBuf>,
    /// Output format.
    #[arg(long, value_enum, default_value_t = IkFormat::Text)]
    pub format: IkFormat,
    /// Counts to start from (and stay close to, where the target leaves freedom), 3 per
    /// section, base to tip [default: all 0].
    #[arg(
        long,
        value_name = "C1,...",
        allow_hyphen_values = true,
        value_delimiter = ',',
        value_parser = parse_finite
    )]
    pub initial: Option<Vec<f64>>,
}

/// The model family `fit` fits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelFamily {
    /// The 27-coefficient quadratic of eq. 5.38 (file family `poly27`, closed-form
    /// leave-one-out); data with sigma1, sigma2, sigma3, phi_*, theta_* and lambda_* or s_*.
    Poly27,
    /// The planar linear model of eqs. 5.11, 5.13; data with sigma, phi_*, s_*.
    Planar,
    /// Every family of `--families`, cross-validated; the best by repeated k-fold tip
    /// error is written.
    Auto,
    /// One family with predictive uncertainty (`thesis27`, `poly1`..`poly4`, `ridge27`,
    /// `ridge1`..`ridge4`, `polar1`..`polar4`, `kernel`, `kernel_sqrt`).
    Family(Family),
}

impl std::fmt::Display for ModelFamily {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ModelFamily::Poly27 => f.write_str("poly27"),
            ModelFamily::Planar => f.write_str("planar"),
            ModelFamily::Auto => f.write_str("auto"),
            ModelFamily::Family(x) => f.write_str(&x.name()),
        }
    }
}

/// `--model NAME`.
pub fn parse_model(s: &str) -> Result<ModelFamily, String> {
    match s {
        "poly27" => Ok(ModelFamily::Poly27),
        "planar" => Ok(ModelFamily::Planar),
        "auto" => Ok(ModelFamily::Auto),
        _ => Family::parse(s).map(ModelFamily::Family).ok_or_else(|| {
            format!(
                "unknown model `{s}`: expected poly27, planar, auto or a family (thesis27, poly1..poly4, \
                 ridge27, ridge1..ridge4, polar1..polar4, kernel, kernel_sqrt)"
            )
        }),
    }
}

/// `--families a,b,...`: one family name.
fn parse_family(s: &str) -> Result<Family, String> {
    Family::parse(s).ok_or_else(|| {
        format!(
            "unknown family `{s}`: expected thesis27, poly1..poly4, ridge27, ridge1..ridge4, polar1..polar4, \
             kernel or kernel_sqrt"
        )
    })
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
    /// Model family to fit: poly27, planar, auto (cross-validate every family of
    /// --families and write the least complex one within 1% of the best repeated k-fold
    /// tip error) or one family
    /// by name (thesis27, poly1..poly4, ridge27, ridge1..ridge4, polar1..polar4, kernel,
    /// kernel_sqrt).
    #[arg(long, value_name = "MODEL", default_value = "poly27", value_parser = parse_model)]
    pub model: ModelFamily,
    /// With --model auto: the candidate families [default: thesis27, poly1, poly2, poly3,
    /// ridge27, ridge3, polar3, kernel, kernel_sqrt].
    #[arg(long, value_name = "LIST", value_delimiter = ',', value_parser = parse_family)]
    pub families: Option<Vec<Family>>,
    /// Folds of the repeated k-fold cross-validation (auto and named families).
    #[arg(long, value_name = "K", default_value_t = 5, value_parser = clap::value_parser!(u8).range(2..))]
    pub folds: u8,
    /// Repeats (seeds 1..N) of the k-fold cross-validation (auto and named families).
    #[arg(long, value_name = "N", default_value_t = 5, value_parser = clap::value_parser!(u8).range(1..))]
    pub repeats: u8,
    /// Skip leave-one-out (auto and named families; it refits every family once per row).
    #[arg(long)]
    pub no_loo: bool,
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

/// Arguments of `fit-robot`.
#[derive(Debug, Clone, Args)]
pub struct FitRobotArgs {
    #[command(flatten)]
    pub calibration: CalibrationArgs,
    /// Tip samples (CSV, docs/robot-calibration.md): counts sigma1..sigmaK (3 per section,
    /// base to tip), the measured tip x_m, y_m, z_m in the base frame, optional
    /// covariances cov_xx_m2, cov_xy_m2, cov_xz_m2, cov_yy_m2, cov_yz_m2, cov_zz_m2.
    #[arg(value_name = "SAMPLES.csv")]
    pub samples: PathBuf,
    /// Folds of the held-out tip error (every fold refitted); 0 skips it.
    #[arg(long, value_name = "K", default_value_t = 5, value_parser = parse_folds)]
    pub folds: u8,
    /// Also refine the coefficients of the poly27 count models, held near the starting
    /// model by a Gaussian prior of this weight (the prior's standard deviation of a
    /// coefficient's effect at the corner of the count range is the tip noise / W);
    /// without it only the geometry is fitted.
    #[arg(long, value_name = "W", allow_negative_numbers = true, value_parser = parse_prior_weight)]
    pub model_prior: Option<f64>,
    /// After the geometry, correct each section's count model from the tips: `kernel`
    /// (a Gaussian process in each section's own count space, distilled into the
    /// format's families; docs/robot-calibration.md) or `none`.
    #[arg(long, value_name = "KIND", default_value = "none", value_parser = parse_model_correction)]
    pub model_correction: ModelCorrection,
    /// The refined calibration file to write.
    #[arg(long, value_name = "ROBOT.json")]
    pub out: PathBuf,
    #[command(flatten)]
    pub format: FormatArgs,
}

fn parse_model_correction(s: &str) -> Result<ModelCorrection, String> {
    ModelCorrection::parse(s).ok_or_else(|| format!("`{s}` is not a model correction (kernel or none)"))
}

fn parse_prior_weight(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(w) if w.is_finite() && w > 0.0 => Ok(w),
        _ => Err(format!("`{s}` is not a positive, finite weight")),
    }
}

fn parse_folds(s: &str) -> Result<u8, String> {
    match s.parse::<u8>() {
        Ok(1) => Err("1 fold holds nothing out: use 0 (none) or 2 and more".into()),
        Ok(k) => Ok(k),
        Err(_) => Err(format!("`{s}` is not a number of folds (0, or 2 to 255)")),
    }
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
    /// Directory to write thesis_robot.json, thesis_robot_selected.json, thesis_planar.json,
    /// three_section_synthetic_base.json and synthetic_base.json to (created if missing).
    #[arg(long, value_name = "DIR")]
    pub out_dir: PathBuf,
}

/// `--port PATH ...`: the boards of the robot, shared by every live command.
#[derive(Debug, Clone, Args)]
pub struct PortArgs {
    /// Serial port of a board running the thesis firmware (listing D.9); repeat it once
    /// per board, in section order base to tip (one --port: a one-section robot). Without
    /// it, built-in simulated boards are used.
    #[arg(long = "port", value_name = "PATH", env = "CABLE_PORT")]
    pub ports: Vec<String>,
    /// Without --port: how many built-in simulated boards to start, 1 to 3 [default: one
    /// per section of --calib, else 1].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u8).range(1..=3))]
    pub sim_boards: Option<u8>,
    /// Without --port: the firmware the built-in simulated boards run: `builtin` (D.9,
    /// the thesis firmware) or `cable-fw` (ours: count-exact moves).
    #[arg(
        long,
        value_name = "NAME",
        value_enum,
        env = "CABLE_SIM_FIRMWARE",
        default_value_t = BuiltinFirmware::Builtin
    )]
    pub sim_firmware: BuiltinFirmware,
    #[command(flatten)]
    pub open: OpenTimeoutArgs,
    /// A board that sends no valid line for this many seconds has stopped talking (an
    /// error). A board is silent for about 0.22 s during a move; raise it for a slow
    /// link or an emulated board that runs slower than real time.
    #[arg(
        long = "silence-timeout",
        value_name = "S",
        env = "CABLE_SILENCE_TIMEOUT_S",
        default_value_t = 1.0,
        value_parser = parse_seconds
    )]
    pub silence_timeout_s: f64,
    /// Before it ends, a command waits up to this many seconds for every board it moved
    /// to come to rest (no counter change), so that the session saved holds the
    /// counters of a board at rest; a board still moving then is a warning naming it
    /// (the session file records it). A reset waits as long, and is refused if the
    /// board still moves. Raise it for an emulated board that runs far behind real time.
    #[arg(
        long = "settle-timeout",
        value_name = "S",
        env = "CABLE_SETTLE_TIMEOUT_S",
        default_value_t = 15.0,
        value_parser = parse_seconds
    )]
    pub settle_timeout_s: f64,
}

/// `--calib FILE` of the live commands: optional.
#[derive(Debug, Clone, Args)]
pub struct LiveCalibrationArgs {
    /// Calibration file (JSON, docs/calibration-format.md), one section per board, base to
    /// tip: gives the tip pose and the count limits that goto and moves respect. Built-in
    /// simulated boards follow it too [default for them: a synthetic calibration with
    /// counts 0..100, not a fit].
    #[arg(long, value_name = "FILE.json")]
    pub calib: Option<PathBuf>,
}

/// `--board I`: which board to command.
#[derive(Debug, Clone, Args)]
pub struct BoardArgs {
    /// The board to command, numbered from 0 at the base; required when there are several.
    #[arg(long, value_name = "I")]
    pub board: Option<usize>,
}

/// Output format of `monitor`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum LiveFormat {
    /// A view with one line per board (and the tip), rewritten in place on a terminal;
    /// plain lines, ten a second, otherwise.
    Text,
    /// One JSON object per line received: `t` (s since start), `board`, `counts` (as
    /// received), `position` (signed, counts) and, with a calibration, `tip` [x, y, z] (m).
    Jsonl,
}

/// Arguments of `ports`.
#[derive(Debug, Clone, Args)]
pub struct PortsArgs {
    /// Open each port that looks like an Arduino (and each --port) and say which firmware
    /// the board runs: D.9 or cable-fw with its version. Opening a port resets an Uno.
    #[arg(long)]
    pub probe: bool,
    /// A port to probe although it is not listed (the pseudo-terminal of `cable-cli sim`,
    /// say); repeat it. Implies --probe.
    #[arg(long = "port", value_name = "PATH")]
    pub ports: Vec<String>,
    #[command(flatten)]
    pub open: OpenTimeoutArgs,
}

/// `--open-timeout S` of every command that opens boards (the live commands, `ports
/// --probe`).
#[derive(Debug, Clone, Copy, Args)]
pub struct OpenTimeoutArgs {
    /// After opening the ports, wait up to this many seconds for every board's first lines
    /// (the check at open: its counters at rest, its firmware). An Uno is silent for about
    /// half a second after its port opens (it resets); raise it for a board that boots
    /// slowly or an emulated board that runs behind real time.
    #[arg(
        long = "open-timeout",
        value_name = "S",
        env = "CABLE_OPEN_TIMEOUT_S",
        default_value_t = 3.0,
        value_parser = parse_seconds
    )]
    pub open_timeout_s: f64,
}

/// Arguments of `sim`.
#[derive(Debug, Clone, Args)]
#[command(after_help = "\
builtin: each board emulates the D.9 firmware on an Arduino Uno in Rust: one-byte commands, \
200 ms moves of about 5 counts (the median step of Appendix A), CRLF count lines at 9600 baud, \
int16 wrap, the 64-byte receive buffer, and the reset when a host opens the port.
thesis: each board is our D.9-compatible sketch (firmware/d9) compiled for the ATmega328P and \
run in simavr by the harness in firmware/harness, its servos driving a tendon plant. It needs \
the harness and the firmware built by `bash scripts/build-firmware.sh` (Debian packages gcc-avr \
avr-libc arduino-core-avr simavr libsimavr-dev); CABLE_D9_HARNESS and CABLE_D9_FIRMWARE override \
where they are looked for (default: target/firmware/ of this repository).
cable-fw: each board emulates our firmware (docs/cable-fw-protocol.md) in Rust, on the same tendon \
plant as builtin: framed lines with a CRC, signed positions on the board, count-exact moves, \
limits, stall and watchdog stops.
cable-fw-avr: our cable-fw sketch (firmware/cable-fw) in simavr, as thesis runs D.9; \
CABLE_FW_FIRMWARE overrides where its ELF is looked for (default target/firmware/cable-fw.elf).
Point the other commands at the boards with --port PATH.")]
pub struct SimArgs {
    /// Number of boards (sections), 1 to 3.
    #[arg(long, value_name = "N", default_value_t = 1, value_parser = clap::value_parser!(u8).range(1..=3))]
    pub boards: u8,
    /// Which board: a built-in simulator (D.9 or cable-fw), or a sketch in an AVR
    /// emulator (the thesis firmware, or cable-fw).
    #[arg(long, value_enum, default_value_t = SimFirmware::Builtin)]
    pub firmware: SimFirmware,
    /// The boards do not reset when a host opens their port (a rig with the reset line
    /// cut, or a Leonardo-style board); an Uno does.
    #[arg(long)]
    pub no_reset_on_open: bool,
    #[command(flatten)]
    pub calibration: LiveCalibrationArgs,
    /// Stop after this many seconds [default: run until Ctrl-C].
    #[arg(long, value_name = "S", value_parser = parse_seconds)]
    pub duration: Option<f64>,
    /// Write each board's truth, which the host never sees, to DIR/boardN.txt (N: the
    /// board number) every 20 ms, for tests: `p1 p2 p3 moving z1 z2 z3 e1 e2 e3`: the signed tendon positions
    /// (net encoder edges, wind positive), whether anything moves (0 or 1), the positions
    /// when '7' last zeroed the counters, and the edges since the counters were last
    /// zeroed ('7' or a reset), as the int16 the firmware's counters should show.
    #[arg(long, value_name = "DIR")]
    pub truth: Option<PathBuf>,
    #[command(flatten)]
    pub plant: PlantArgs,
    /// cable-fw boards only (fault injection): each byte a board sends is hit by line
    /// noise with this probability (a flipped bit or a random byte; the emulator
    /// inserts the random byte).
    #[arg(long, value_name = "P", value_parser = parse_probability)]
    pub line_noise: Option<f64>,
    /// cable-fw boards only (fault injection): every board resets, as by its reset pin,
    /// this many seconds after the start (simulated seconds in the emulator).
    #[arg(long, value_name = "S", value_parser = parse_seconds)]
    pub reset_at: Option<f64>,
    /// cable-fw boards only (fault injection): tendon I (1-3) of every board is jammed
    /// from FROM to TO seconds after the start (no TO: for ever): its servo turns, its
    /// encoder sees nothing.
    #[arg(long, value_name = "I:FROM[:TO]", value_parser = parse_jam)]
    pub jam: Option<Jam>,
    /// Built-in boards only (fault injection): each tendon's encoder, at rest, chatters
    /// (a pair of edges with no motion) at this mean rate, pairs per second: a board this
    /// program moved then never comes to rest, and the commands that end on it warn once
    /// their --settle-timeout passes.
    #[arg(long, value_name = "HZ", value_parser = parse_non_negative)]
    pub chatter_hz: Option<f64>,
}

/// `sim --jam I:FROM[:TO]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Jam {
    /// Tendon, 1 to 3.
    pub tendon: u8,
    /// From (s).
    pub from_s: f64,
    /// To (s; infinite: for ever).
    pub to_s: f64,
}

fn parse_probability(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(p) if (0.0..=1.0).contains(&p) => Ok(p),
        _ => Err(format!("`{s}` is not a probability between 0 and 1")),
    }
}

fn parse_jam(s: &str) -> Result<Jam, String> {
    let bad = || format!("`{s}`: expected I:FROM[:TO] with I 1, 2 or 3 and times in seconds, FROM < TO");
    let parts: Vec<&str> = s.split(':').collect();
    if !(2..=3).contains(&parts.len()) {
        return Err(bad());
    }
    let tendon: u8 = parts[0].parse().map_err(|_| bad())?;
    let from_s: f64 = parts[1].parse().map_err(|_| bad())?;
    let to_s: f64 = match parts.get(2) {
        Some(t) => t.parse().map_err(|_| bad())?,
        None => f64::INFINITY,
    };
    if !((1..=3).contains(&tendon) && from_s >= 0.0 && to_s > from_s) {
        return Err(bad());
    }
    Ok(Jam { tendon, from_s, to_s })
}

/// A simulated robot whose truth differs from the host's model, and its simulated tip
/// tracker (issue 16, docs/tip-tracking.md).
#[derive(Debug, Clone, Args)]
pub struct PlantArgs {
    /// The simulated boards' true shapes come from this calibration (independent of the
    /// --calib the host uses); `sim` then also streams the true tip on a localhost TCP
    /// port (printed as `tracker tcp://127.0.0.1:<port>` after the board lines). Built-in
    /// boards only (no --port).
    #[arg(long, value_name = "FILE.json")]
    pub plant: Option<PathBuf>,
    /// The simulated tracker's Gaussian noise per axis (mm).
    #[arg(long, value_name = "MM", default_value_t = 0.5, value_parser = parse_millimetres)]
    pub tracker_noise_mm: f64,
    /// The simulated tracker's sample rate (Hz).
    #[arg(long, value_name = "HZ", default_value_t = 40.0, value_parser = parse_positive)]
    pub tracker_rate_hz: f64,
    /// The simulated tracker's latency (ms).
    #[arg(long, value_name = "MS", default_value_t = 25.0, value_parser = parse_non_negative)]
    pub tracker_latency_ms: f64,
}

/// The tip feedback of `goto --feedback` and `trace`.
#[derive(Debug, Clone, Args)]
pub struct FeedbackArgs {
    /// Apply this registration (from `cable-cli register`) to the tracker's positions.
    #[arg(long, value_name = "FILE.json")]
    pub registration: Option<PathBuf>,
    /// Samples averaged per measurement (after the robot comes to rest).
    #[arg(long, value_name = "N", default_value_t = 8, value_parser = clap::value_parser!(u32).range(1..=1000))]
    pub samples: u32,
    /// Samples arriving within this time after the robot came to rest are skipped (s):
    /// longer than the tracker's latency.
    #[arg(long, value_name = "S", default_value_t = 0.1, value_parser = parse_non_negative)]
    pub settle: f64,
    /// The tracker is silent after this long without a sample (s): the loop stops
    /// (outcome tracker_silent, exit status 1; a stream that ends, a closed connection or
    /// a file run out, stops it at once: outcome tracker_lost).
    #[arg(long, value_name = "S", default_value_t = 1.0, value_parser = parse_seconds)]
    pub tracker_timeout: f64,
    /// Keep every measurement of the loop as tip samples for fit-robot: one row per
    /// measurement, the counts at rest (sigma1..sigmaK) and the filtered measured tip
    /// (x_m, y_m, z_m, metres, base frame) with its covariance (cov_*_m2, m^2) when every
    /// row has one. An existing tip-samples file of the same robot keeps its rows and gets
    /// this run's appended; the file is rewritten whole at the end of the run (also after a
    /// failure or Ctrl-C), never half-written.
    #[arg(long, value_name = "FILE.csv")]
    pub samples_out: Option<PathBuf>,
    #[command(flatten)]
    pub plant: PlantArgs,
}

/// Arguments of `register`.
#[derive(Debug, Clone, Args)]
#[command(after_help = "\
Columns: tracker_x_m,tracker_y_m,tracker_z_m,base_x_m,base_y_m,base_z_m: one physical point \
per row, as the tracker measured it and where it is in the robot's base frame (at least 3 \
points not on one line; more average the tracker's noise). The fit is the SVD method of \
Kabsch and Horn; the registration file is read by --registration of goto and trace.")]
pub struct RegisterArgs {
    /// The paired points (CSV).
    #[arg(value_name = "POINTS.csv")]
    pub points: PathBuf,
    /// Write the registration here (JSON).
    #[arg(long, value_name = "FILE.json")]
    pub out: Option<PathBuf>,
    /// The name of the tracker's frame (the `frame` its lines carry, if any).
    #[arg(long, value_name = "NAME", default_value = "tracker")]
    pub from_frame: String,
    #[command(flatten)]
    pub format: FormatArgs,
}

/// Arguments of `trace`.
#[derive(Debug, Clone, Args)]
#[command(after_help = "\
The path: a CSV with the columns t_s,x_m,y_m,z_m (base frame). Output, one row per \
waypoint: t_s,x_m,y_m,z_m,reached,iterations,error_m,tip_measured_x_m,tip_measured_y_m,\
tip_measured_z_m (m). Exit status 1 when a waypoint was not reached, the tracker fell silent or \
its stream ended (outcomes tracker_silent, tracker_lost: the trace stops there) or Ctrl-C \
stopped it, 2 for a bad path file (naming its line and column). --out FILE appears whole or not \
at all: the rows go to a temporary file beside it, renamed onto FILE when the run ends, with \
every row written so far once there is one (also after a tracker stop, the first Ctrl-C or a \
failure); a run that ends before its first row leaves no file.")]
pub struct TraceArgs {
    #[command(flatten)]
    pub ports: PortArgs,
    #[command(flatten)]
    pub calibration: LiveCalibrationArgs,
    /// The tip measurements: sim, tcp://127.0.0.1:PORT, udp://127.0.0.1:PORT, a file or -.
    #[arg(long, value_name = "SOURCE")]
    pub feedback: String,
    /// The waypoints (CSV: t_s,x_m,y_m,z_m).
    #[arg(long, value_name = "PATH.csv")]
    pub path: PathBuf,
    /// Write the rows here instead of standard output (whole or not at all: absent while
    /// the run is in progress, renamed into place with the rows so far when it ends).
    #[arg(long, value_name = "FILE.csv")]
    pub out: Option<PathBuf>,
    /// A waypoint is reached when the filtered measured tip is within T mm of it.
    #[arg(long, value_name = "T", default_value_t = 1.5, value_parser = parse_millimetres)]
    pub tolerance_mm: f64,
    /// The most moves per waypoint.
    #[arg(long, value_name = "K", default_value_t = 30, value_parser = clap::value_parser!(u32).range(1..))]
    pub max_moves: u32,
    /// Give up one move of the boards after this many seconds.
    #[arg(long, value_name = "S", default_value_t = 30.0, value_parser = parse_seconds)]
    pub timeout: f64,
    #[command(flatten)]
    pub feedback_args: FeedbackArgs,
}

/// The board kind of `sim --firmware`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SimFirmware {
    /// The built-in simulator of the D.9 firmware (cable-serial's `sim`).
    Builtin,
    /// The thesis firmware (our D.9-compatible sketch) in simavr.
    Thesis,
    /// The built-in simulator of our firmware, cable-fw (docs/cable-fw-protocol.md).
    #[value(name = "cable-fw")]
    CableFw,
    /// Our cable-fw sketch in simavr.
    #[value(name = "cable-fw-avr")]
    CableFwAvr,
}

/// The firmware of the built-in simulated boards (`--sim-firmware`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BuiltinFirmware {
    /// The D.9 firmware of the thesis.
    Builtin,
    /// Our firmware, cable-fw.
    #[value(name = "cable-fw")]
    CableFw,
}

/// Arguments of `monitor`.
#[derive(Debug, Clone, Args)]
pub struct MonitorArgs {
    #[command(flatten)]
    pub ports: PortArgs,
    #[command(flatten)]
    pub calibration: LiveCalibrationArgs,
    /// Output format.
    #[arg(long, value_enum, default_value_t = LiveFormat::Text)]
    pub format: LiveFormat,
    /// Stop after this many seconds [default: run until Ctrl-C].
    #[arg(long, value_name = "S", value_parser = parse_seconds)]
    pub duration: Option<f64>,
}

/// Arguments of `send`.
#[derive(Debug, Clone, Args)]
#[command(after_help = "\
Commands: z x c wind (shorten) tendons 1 2 3 for one 200 ms move, a s d unwind them, 7 stops \
the servos and zeroes the counters (and the signed positions). They are sent one at a time, \
each after the previous ended; every byte is checked before anything is sent.")]
pub struct SendArgs {
    #[command(flatten)]
    pub ports: PortArgs,
    #[command(flatten)]
    pub calibration: LiveCalibrationArgs,
    #[command(flatten)]
    pub board: BoardArgs,
    /// Move past the calibration's count range.
    #[arg(long)]
    pub force: bool,
    /// The command bytes, e.g. `zz7`.
    #[arg(value_name = "BYTES")]
    pub bytes: String,
}

/// Arguments of `goto`.
#[derive(Debug, Clone, Args)]
#[command(after_help = "\
Exit status 0 when every tendon ends within the tolerance (and, with --xyz, the tip within \
--tolerance-mm of the target), 1 when the goto timed out, was cancelled or a tendon stalled, or \
with --xyz when the target is unreachable (the message gives the closest point the inverse \
kinematics found and its distance) or the moves left the tip farther than --tolerance-mm, 2 \
when the target is refused (beyond the calibration's count range without --force). With \
--format json: {\"reached\": bool, \"position\": [p1, p2, p3], \"target\", \"board\", \
\"outcome\", \"tolerance\", \"position_error_counts\", \"firmware\", \"moves\", \"elapsed_s\", \
\"tip\"?}; with --xyz: {\"reached\", \"position\", \"target_counts\", \"target_m\", \
\"ik_converged\", \"ik_residual_m\", \"planned_tip_m\", \"tip_m\", \"tip_error_m\", \
\"tip_tolerance_m\", \"position_error_counts\", \"firmware\", \"moves\", \"elapsed_s\"}, where \
reached means tip_error_m <= tip_tolerance_m and every tendon within its tolerance. \
position_error_counts is target minus position per tendon (counts; per board with --xyz, null \
for a board not moved): how far the move size left a D.9 board. firmware is \"D.9\" or \
\"cable-fw\" (per board with --xyz). On cable-fw the board moves by count: the tolerance is 0 \
and reached means every tendon exactly on its target (--tolerance does not apply). With \
--feedback (docs/tip-tracking.md) the JSON has the keys of --xyz and error_m, tip_measured_m, \
iterations, outcome (reached, unreachable, limits, stalled, move_limit, tracker_silent, \
tracker_lost) and message; exit status 1 when not reached (a tracker that falls silent during \
the loop ends it with outcome tracker_silent, one whose stream ends, a closed connection or a \
file run out, with tracker_lost; the message names the source and what it did), 2 for a bad \
tracker line or source.")]
pub struct GotoArgs {
    #[command(flatten)]
    pub ports: PortArgs,
    #[command(flatten)]
    pub calibration: LiveCalibrationArgs,
    #[command(flatten)]
    pub board: BoardArgs,
    /// Target signed positions of tendons 1, 2, 3 (counts, wind positive).
    #[arg(
        long,
        value_name = "P1,P2,P3",
        allow_hyphen_values = true,
        value_parser = parse_counts,
        required_unless_present = "xyz",
        conflicts_with = "xyz"
    )]
    pub target: Option<[i64; 3]>,
    /// Target tip position x,y,z (m, base frame) for the whole robot: solved by inverse
    /// kinematics (within the calibration's limits and coverage), then every board moves
    /// to the solution rounded to whole counts; reports the achieved tip.
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true, value_parser = parse_triple)]
    pub xyz: Option<[f64; 3]>,
    /// Reached when every tendon is within N counts [default: what one 200 ms move can
    /// achieve, half the largest step a move of that tendon has made, 10 before any].
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(i64).range(0..))]
    pub tolerance: Option<i64>,
    /// With --xyz: reached when the tip ends within T mm of the target [default: what the
    /// moves can resolve where the tendons stopped, the tip displacement of moving each
    /// tendon by its count tolerance (half a count at least), root sum of squares over the
    /// tendons, and at most 10 mm].
    #[arg(long, value_name = "T", requires = "xyz", value_parser = parse_millimetres)]
    pub tolerance_mm: Option<f64>,
    /// Give up after this many seconds.
    #[arg(long, value_name = "S", default_value_t = 30.0, value_parser = parse_seconds)]
    pub timeout: f64,
    /// Go past the calibration's count range.
    #[arg(long)]
    pub force: bool,
    #[command(flatten)]
    pub format: FormatArgs,
    /// With --xyz: close the loop on measured tips from SOURCE (sim, tcp://127.0.0.1:PORT,
    /// udp://127.0.0.1:PORT, a file or -; docs/tip-tracking.md): reached only when the
    /// filtered measured tip is within --tolerance-mm [default with it: 1.5 mm].
    #[arg(long, value_name = "SOURCE", requires = "xyz")]
    pub feedback: Option<String>,
    /// With --feedback: the most moves (iterations of the loop) [default: 30].
    #[arg(long, value_name = "K", requires = "feedback", value_parser = clap::value_parser!(u32).range(1..))]
    pub max_moves: Option<u32>,
    #[command(flatten)]
    pub feedback_args: FeedbackArgs,
}

/// Arguments of `record`.
#[derive(Debug, Clone, Args)]
#[command(after_help = "\
Columns: t_s,board,c1,c2,c3,p1,p2,p3 (counters as received, signed positions), then \
x_m,y_m,z_m with a calibration. Every line is flushed as it is written: the file is complete \
up to the last sample when the device vanishes or on Ctrl-C.")]
pub struct RecordArgs {
    #[command(flatten)]
    pub ports: PortArgs,
    #[command(flatten)]
    pub calibration: LiveCalibrationArgs,
    /// The CSV file to write (truncated when it exists).
    #[arg(long, value_name = "FILE.csv")]
    pub out: PathBuf,
    /// Stop after this many seconds [default: run until Ctrl-C].
    #[arg(long, value_name = "S", value_parser = parse_seconds)]
    pub duration: Option<f64>,
}

/// Arguments of `teleop`.
#[derive(Debug, Clone, Args)]
#[command(after_help = "\
Keys (as the thesis' keyboard control, for the selected board): z x c wind tendons 1 2 3, \
a s d unwind them, 7 resets the board (counters and positions to zero); 0 1 2 or Tab select \
the board; q or Esc quits. Needs a terminal.")]
pub struct TeleopArgs {
    #[command(flatten)]
    pub ports: PortArgs,
    #[command(flatten)]
    pub calibration: LiveCalibrationArgs,
    /// Move past the calibration's count range.
    #[arg(long)]
    pub force: bool,
}

/// Arguments of `demo`.
#[derive(Debug, Clone, Args)]
pub struct DemoArgs {
    /// Number of sections of the simulated cable: 2 (the thesis' fitted middle and distal
    /// sections) or 3 (with the synthetic base).
    #[arg(long, value_name = "N", default_value_t = 2, value_parser = clap::value_parser!(u8).range(2..=3))]
    pub sections: u8,
}

/// A positive, finite number of seconds.
pub fn parse_seconds(s: &str) -> Result<f64, String> {
    let v = parse_finite(s)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(format!("`{s}` is not a positive number of seconds"))
    }
}

/// A positive, finite number.
pub fn parse_positive(s: &str) -> Result<f64, String> {
    let v = parse_finite(s)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(format!("`{s}` is not a positive number"))
    }
}

/// A non-negative, finite number.
pub fn parse_non_negative(s: &str) -> Result<f64, String> {
    let v = parse_finite(s)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("`{s}` is not a non-negative number"))
    }
}

/// A non-negative, finite length in millimetres.
pub fn parse_millimetres(s: &str) -> Result<f64, String> {
    let v = parse_finite(s)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("`{s}` is not a non-negative number of millimetres"))
    }
}

/// Three integer counts separated by commas.
pub fn parse_counts(s: &str) -> Result<[i64; 3], String> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 3 {
        return Err(format!(
            "expected three comma-separated counts P1,P2,P3, found {}",
            parts.len()
        ));
    }
    let mut out = [0; 3];
    for (o, p) in out.iter_mut().zip(parts) {
        *o = p
            .trim()
            .parse()
            .map_err(|_| format!("`{}` is not a whole number of counts", p.trim()))?;
    }
    Ok(out)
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

    #[test]
    fn live_flags() {
        let cli = Cli::try_parse_from([
            "cable-cli",
            "goto",
            "--port",
            "/dev/a",
            "--port",
            "/dev/b",
            "--board",
            "1",
            "--target",
            "40,-5,0",
        ])
        .unwrap();
        let Command::Goto(a) = cli.command else {
            panic!("parsed {cli:?}")
        };
        assert_eq!(a.ports.ports, ["/dev/a", "/dev/b"]);
        assert_eq!(
            (a.board.board, a.target, a.tolerance),
            (Some(1), Some([40, -5, 0]), None)
        );
        assert_eq!(
            (a.timeout, a.force, a.format.format),
            (30.0, false, ReportFormat::Text)
        );
        assert!(parse_counts("1,2").is_err());
        assert!(parse_counts("1,2.5,3").unwrap_err().contains("`2.5`"));
        assert!(parse_seconds("0").is_err());
        let cli = Cli::try_parse_from(["cable-cli", "sim"]).unwrap();
        let Command::Sim(a) = cli.command else {
            panic!("parsed {cli:?}")
        };
        assert_eq!(
            (a.boards, a.duration, a.firmware),
            (1, None, SimFirmware::Builtin)
        );
        assert!(!a.no_reset_on_open);
        for bad in [
            &["sim", "--boards", "4"][..],
            &["demo", "--sections", "1"],
            &["goto"],
        ] {
            let args = std::iter::once("cable-cli").chain(bad.iter().copied());
            assert_eq!(Cli::try_parse_from(args).unwrap_err().exit_code(), 2, "{bad:?}");
        }
    }
}
