//! `cable-cli fk`: forward kinematics of a calibrated cable for every row of a CSV of
//! encoder counts, streamed: one row is read, computed and written at a time, so memory
//! does not grow with the file.

use std::fs::File;
use std::io::{self, BufRead, BufReader, Write};
use std::path::Path;

use cable_core::{
    chain_pose, Arc, Coverage, Pose, Robot, RowStatus, TipPrediction, UncertaintyStatus, MAX_SECTIONS,
};
use cable_io::output_file::refuse_output_naming_input;
use cable_io::table::{split_fields, Table};
use cable_io::CalibrationFile;

use crate::cli::{FkArgs, RowErrors, TableFormat};
use crate::error::{CliError, CliResult};
use crate::interrupt;
use crate::output::{write_num, Output};
use crate::progress;

/// The CSV header of the output (`status`: the column of `--errors nan`).
pub fn csv_header(pose: bool, cov: bool, status: bool) -> String {
    let mut h = String::from("x_m,y_m,z_m");
    if pose {
        h.push_str(",r11,r12,r13,r21,r22,r23,r31,r32,r33");
    }
    if cov {
        h.push(',');
        h.push_str(&COV_COLUMNS.join(","));
        h.push_str(",uncertainty");
    }
    if status {
        h.push_str(",status");
    }
    h.push('\n');
    h
}

/// The covariance columns of `--cov` (m², the upper triangle of the 3 x 3 tip
/// covariance).
pub const COV_COLUMNS: [&str; 6] = [
    "cov_xx_m2",
    "cov_xy_m2",
    "cov_xz_m2",
    "cov_yy_m2",
    "cov_yz_m2",
    "cov_zz_m2",
];
/// (row, column) of each [`COV_COLUMNS`] entry.
const COV_ENTRIES: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];

fn status_name(s: UncertaintyStatus) -> &'static str {
    match s {
        UncertaintyStatus::Bounded => "bounded",
        UncertaintyStatus::Unbounded => "unbounded",
        UncertaintyStatus::Unavailable => "unavailable",
    }
}

/// How many rows out of coverage are listed by line in the warning.
const LISTED_ROWS: usize = 5;
/// Rows between progress updates.
const PROGRESS_EVERY: u64 = 4096;

/// `sigmaN` with N >= 1 written without leading zeros: N, else `None`.
fn sigma_index(name: &str) -> Option<usize> {
    let digits = name.strip_prefix("sigma")?;
    let n: usize = digits.parse().ok()?;
    (digits.bytes().all(|b| b.is_ascii_digit()) && format!("{n}") == digits).then_some(n)
}

/// The columns holding the counts, in count order (sigma1 first), for `count_len`
/// (= 3 S) counts: the columns named `sigma1`..`sigma{3S}` when the header has any
/// `sigmaN` column (other columns are ignored), otherwise all columns, of which there must
/// be exactly `count_len`. `headers` are lower-cased, as [`Table`] gives them.
pub fn select_columns(headers: &[String], count_len: usize) -> Result<Vec<usize>, String> {
    let sections = count_len / 3;
    let plural = if sections == 1 { "" } else { "s" };
    if !headers.is_empty() && headers.iter().all(|h| h.parse::<f64>().is_ok()) {
        return Err(
            "the first line looks like data, not a header: the file needs a header row \
                    (e.g. sigma1,sigma2,sigma3)"
                .into(),
        );
    }
    let named: Vec<(usize, usize)> = headers
        .iter()
        .enumerate()
        .filter_map(|(i, h)| sigma_index(h).map(|n| (n, i)))
        .collect();
    if named.is_empty() {
        if headers.len() != count_len {
            return Err(format!(
                "expected columns sigma1..sigma{count_len} or exactly {count_len} columns \
                 ({sections} section{plural} of 3 counts each), found {} columns",
                headers.len()
            ));
        }
        return Ok((0..count_len).collect());
    }
    if let Some((n, _)) = named.iter().find(|(n, _)| *n == 0 || *n > count_len) {
        return Err(format!(
            "column `sigma{n}`, but the calibration has {sections} section{plural}: counts \
             sigma1..sigma{count_len}"
        ));
    }
    (1..=count_len)
        .map(|n| {
            named
                .iter()
                .find(|(m, _)| *m == n)
                .map(|(_, i)| *i)
                .ok_or_else(|| {
                    format!(
                        "missing column `sigma{n}` (the calibration has {sections} section{plural}: \
                         counts sigma1..sigma{count_len})"
                    )
                })
        })
        .collect()
}

/// Writes one output row (CSV) or one element of the JSON list (with its leading comma
/// unless `first`); with `cov`, the tip covariance of a new measurement and its status
/// (CSV: `inf` entries when unbounded, empty when the model has no uncertainty; JSON:
/// `tip_cov_m2` null unless bounded); with `status` (`--errors nan`), the row's status
/// last.
pub fn write_row(
    w: &mut impl Write,
    format: TableFormat,
    pose: bool,
    p: &Pose<f64>,
    cov: Option<&TipPrediction<f64>>,
    status: Option<RowStatus>,
    first: bool,
) -> io::Result<()> {
    let t = &p.translation;
    let r = &p.rotation;
    match format {
        TableFormat::Csv => {
            write_num(w, t.x)?;
            w.write_all(b",")?;
            write_num(w, t.y)?;
            w.write_all(b",")?;
            write_num(w, t.z)?;
            if pose {
                for i in 0..3 {
                    for j in 0..3 {
                        w.write_all(b",")?;
                        write_num(w, r[(i, j)])?;
                    }
                }
            }
            if let Some(c) = cov {
                for (i, j) in COV_ENTRIES {
                    w.write_all(b",")?;
                    match c.status {
                        UncertaintyStatus::Bounded => write_num(w, c.covariance[(i, j)])?,
                        UncertaintyStatus::Unbounded => w.write_all(b"inf")?,
                        UncertaintyStatus::Unavailable => {}
                    }
                }
                w.write_all(b",")?;
                w.write_all(status_name(c.status).as_bytes())?;
            }
            if let Some(s) = status {
                write!(w, ",{s}")?;
            }
            w.write_all(b"\n")
        }
        TableFormat::Json => {
            w.write_all(if first { b"  " } else { b",\n  " })?;
            w.write_all(b"{\"tip_m\": [")?;
            write_num(w, t.x)?;
            w.write_all(b", ")?;
            write_num(w, t.y)?;
            w.write_all(b", ")?;
            write_num(w, t.z)?;
            w.write_all(b"]")?;
            if pose {
                w.write_all(b", \"rotation\": [")?;
                for i in 0..3 {
                    w.write_all(if i == 0 { b"[" } else { b", [" })?;
                    for j in 0..3 {
                        if j > 0 {
                            w.write_all(b", ")?;
                        }
                        write_num(w, r[(i, j)])?;
                    }
                    w.write_all(b"]")?;
                }
                w.write_all(b"]")?;
            }
            if let Some(c) = cov {
                w.write_all(b", \"tip_cov_m2\": ")?;
                if c.status == UncertaintyStatus::Bounded {
                    w.write_all(b"[")?;
                    for i in 0..3 {
                        w.write_all(if i == 0 { b"[" } else { b", [" })?;
                        for j in 0..3 {
                            if j > 0 {
                                w.write_all(b", ")?;
                            }
                            write_num(w, c.covariance[(i, j)])?;
                        }
                        w.write_all(b"]")?;
                    }
                    w.write_all(b"]")?;
                } else {
                    w.write_all(b"null")?;
                }
                write!(w, ", \"uncertainty\": \"{}\"", status_name(c.status))?;
            }
            if let Some(s) = status {
                write!(w, ", \"status\": \"{s}\"")?;
            }
            w.write_all(b"}")
        }
    }
}

/// Writes a row the model gave no result for (`--errors nan`): NaN in every number (JSON:
/// null), `unavailable` uncertainty, and the status naming the reason; the columns of
/// [`write_row`].
pub fn write_failed_row(
    w: &mut impl Write,
    format: TableFormat,
    pose: bool,
    cov: bool,
    status: RowStatus,
    first: bool,
) -> io::Result<()> {
    match format {
        TableFormat::Csv => {
            w.write_all(b"nan,nan,nan")?;
            if pose {
                w.write_all(&b",nan".repeat(9))?;
            }
            if cov {
                w.write_all(&b",nan".repeat(COV_COLUMNS.len()))?;
                w.write_all(b",unavailable")?;
            }
            writeln!(w, ",{status}")
        }
        TableFormat::Json => {
            w.write_all(if first { b"  " } else { b",\n  " })?;
            w.write_all(b"{\"tip_m\": null")?;
            if pose {
                w.write_all(b", \"rotation\": null")?;
            }
            if cov {
                w.write_all(b", \"tip_cov_m2\": null, \"uncertainty\": \"unavailable\"")?;
            }
            write!(w, ", \"status\": \"{status}\"}}")
        }
    }
}

/// Why a configuration lies outside a section model's training data, for the warning.
fn coverage_note(robot: &Robot<f64>, names: &[String], counts: &[f64]) -> Option<String> {
    for (j, sec) in robot.sections().enumerate() {
        let c = [counts[3 * j], counts[3 * j + 1], counts[3 * j + 2]];
        match sec.coverage(c) {
            Coverage::Covered => {}
            Coverage::OutsideRange { channel } => {
                let ch = channel as usize;
                let range = match sec.model.domain() {
                    Some(d) => format!(" [{}, {}]", d.range[ch][0], d.range[ch][1]),
                    None => String::new(),
                };
                return Some(format!(
                    "section `{}`: sigma{} = {} outside the fitted range{range}",
                    names[j],
                    3 * j + ch + 1,
                    c[ch]
                ));
            }
            Coverage::UnseenPattern => return Some(unseen_pattern_note(&names[j], 3 * j, c)),
            Coverage::BeyondData => {
                return Some(format!(
                    "section `{}`: farther from the fitted data than any fitted row (leverage)",
                    names[j]
                ))
            }
        }
    }
    None
}

/// The warning for counts whose pattern of non-zero channels the fitted data never had:
/// the home pose (no count non-zero) is said as such, otherwise the non-zero channels
/// are named (`first` is the index of the section's first count, 0-based).
fn unseen_pattern_note(name: &str, first: usize, c: [f64; 3]) -> String {
    let nonzero: Vec<String> = (0..3)
        .filter(|&ch| c[ch] != 0.0)
        .map(|ch| format!("sigma{}", first + ch + 1))
        .collect();
    match nonzero.as_slice() {
        [] => format!("section `{name}`: the home pose (all counts zero) does not occur in the fitted data"),
        [one] => format!("section `{name}`: {one} alone non-zero never occurs in the fitted data"),
        [_, _, _] => format!(
            "section `{name}`: {} all non-zero never occurs in the fitted data",
            nonzero.join(", ")
        ),
        many => format!(
            "section `{name}`: {} non-zero together (the others zero) never occurs in the fitted data",
            many.join(", ")
        ),
    }
}

/// A CSV error at `line` of `file`.
fn csv_error(file: &str, line: usize, column: Option<&str>, message: impl Into<String>) -> CliError {
    CliError::File(cable_io::Error::Csv {
        file: file.to_string(),
        line,
        column: column.map(str::to_string),
        message: message.into(),
    })
}

/// Rows between two looks at the Ctrl-C flag.
const INTERRUPT_EVERY: u64 = 1024;

/// The output file's name, for messages.
fn out_name(args: &FkArgs) -> String {
    args.out
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_else(|| "stdout".into())
}

/// Runs the command.
pub fn run(args: &FkArgs) -> CliResult {
    let calib_path = &args.calibration.calib;
    let calib = CalibrationFile::load(calib_path)?;
    let robot = calib.to_robot(&calib_path.display().to_string())?;
    let names: Vec<String> = calib.sections.iter().map(|s| s.name.clone()).collect();
    if let Some(out) = &args.out {
        refuse_output_naming_input(out, &[&args.counts, calib_path])?;
        // Ctrl-C then stops the stream between rows and leaves the output as it was.
        let _ = interrupt::cancel_flag();
    }
    let mut out = Output::to(args.out.as_deref())?;
    match stream(args, &robot, &names, &mut out) {
        Ok(()) => out.finish(),
        Err(e) => {
            out.abandon();
            Err(e)
        }
    }
}

/// A row's tip pose and covariance, or why it has none (status and message).
type RowResult = Result<(Pose<f64>, Option<TipPrediction<f64>>), (RowStatus, String)>;

/// The tip pose (and with `cov` its covariance) of one row of counts, or the status and
/// message of why the model gives none.
fn row_result(
    robot: &Robot<f64>,
    names: &[String],
    counts: &[f64],
    cov: bool,
    arcs: &mut [Arc<f64>; MAX_SECTIONS],
) -> RowResult {
    for (j, sec) in robot.sections().enumerate() {
        arcs[j] = sec
            .arc([counts[3 * j], counts[3 * j + 1], counts[3 * j + 2]])
            .map_err(|e| (RowStatus::of_error(e), format!("section `{}`: {e}", names[j])))?;
    }
    let pose = chain_pose(&arcs[..robot.len()], robot.section_offset());
    if !(pose.translation.iter().all(|v| v.is_finite()) && pose.rotation.iter().all(|v| v.is_finite())) {
        return Err((
            RowStatus::NonFiniteShape,
            "the model gives a non-finite pose".into(),
        ));
    }
    if !cov {
        return Ok((pose, None));
    }
    let c = robot
        .tip_with_covariance(counts)
        .map_err(|e| (RowStatus::of_error(e), e.to_string()))?;
    if c.status == UncertaintyStatus::Bounded && !c.covariance.iter().all(|v| v.is_finite()) {
        return Err((
            RowStatus::NonFiniteShape,
            "the model gives a non-finite covariance".into(),
        ));
    }
    Ok((pose, Some(c)))
}

fn stream(args: &FkArgs, robot: &Robot<f64>, names: &[String], out: &mut Output) -> CliResult {
    let nan_rows = args.errors == RowErrors::Nan;
    let path: &Path = &args.counts;
    let file_name = path.display().to_string();
    let io_err = |source: io::Error| {
        CliError::File(cable_io::Error::Io {
            path: path.to_path_buf(),
            source,
        })
    };
    let file = File::open(path).map_err(io_err)?;
    let size = file.metadata().map(|m| m.len()).unwrap_or(0);
    let mut reader = BufReader::with_capacity(1 << 16, file);
    let bar = progress::bytes(size, &file_name);

    let count_len = robot.count_len();
    let mut line = String::new();
    let mut line_no = 0usize;
    let mut consumed = 0u64;
    let mut header: Option<(Vec<String>, Vec<usize>)> = None;
    let mut counts = [0.0f64; 3 * MAX_SECTIONS];
    let mut arcs = [Arc::straight(1.0).unwrap_or_else(|_| unreachable!("valid")); MAX_SECTIONS];
    let (mut rows, mut outside) = (0u64, 0u64);
    let mut listed: Vec<String> = Vec::new();

    loop {
        line.clear();
        let n = reader.read_line(&mut line).map_err(|e| {
            if e.kind() == io::ErrorKind::InvalidData {
                csv_error(&file_name, line_no + 1, None, "the line is not valid UTF-8 text")
            } else {
                io_err(e)
            }
        })?;
        if n == 0 {
            break;
        }
        line_no += 1;
        consumed += n as u64;
        let mut text = line.strip_suffix('\n').unwrap_or(&line);
        text = text.strip_suffix('\r').unwrap_or(text);
        if line_no == 1 {
            text = text.strip_prefix('\u{feff}').unwrap_or(text);
        }
        if text.trim().is_empty() {
            continue;
        }
        let Some((headers, columns)) = &header else {
            // The header line, validated by the same parser as every data file (blank
            // lines keep the line number right).
            let padded = format!("{}{text}", "\n".repeat(line_no - 1));
            let table = Table::parse(&padded, &file_name)?;
            let headers = table.headers().to_vec();
            let columns =
                select_columns(&headers, count_len).map_err(|m| csv_error(&file_name, line_no, None, m))?;
            let e = out.error();
            match args.format {
                TableFormat::Csv => out
                    .writer()
                    .write_all(csv_header(args.pose, args.cov, nan_rows).as_bytes()),
                TableFormat::Json => out.writer().write_all(b"[\n"),
            }
            .map_err(e)?;
            header = Some((headers, columns));
            continue;
        };
        let fields = split_fields(text).map_err(|m| csv_error(&file_name, line_no, None, m))?;
        if fields.len() != headers.len() {
            return Err(csv_error(
                &file_name,
                line_no,
                None,
                format!(
                    "expected {} fields as in the header, found {}",
                    headers.len(),
                    fields.len()
                ),
            ));
        }
        for (slot, &col) in counts.iter_mut().zip(columns.iter()) {
            let f = fields[col].as_str();
            let v: f64 = f.parse().map_err(|_| {
                csv_error(
                    &file_name,
                    line_no,
                    Some(&headers[col]),
                    format!("`{f}` is not a number"),
                )
            })?;
            if !v.is_finite() {
                return Err(csv_error(
                    &file_name,
                    line_no,
                    Some(&headers[col]),
                    format!("`{f}` is not a finite number"),
                ));
            }
            if let Some(m) = cable_io::table::count_error(v) {
                return Err(csv_error(&file_name, line_no, Some(&headers[col]), m));
            }
            *slot = v;
        }
        let counts = &counts[..count_len];
        if let Some(note) = coverage_note(robot, names, counts) {
            outside += 1;
            if listed.len() < LISTED_ROWS {
                listed.push(format!("line {line_no} ({note})"));
            }
        }
        let e = out.error();
        match row_result(robot, names, counts, args.cov, &mut arcs) {
            Ok((pose, cov)) => write_row(
                &mut out.writer(),
                args.format,
                args.pose,
                &pose,
                cov.as_ref(),
                nan_rows.then_some(RowStatus::Ok),
                rows == 0,
            ),
            Err((status, _)) if nan_rows => write_failed_row(
                &mut out.writer(),
                args.format,
                args.pose,
                args.cov,
                status,
                rows == 0,
            ),
            Err((_, message)) => return Err(CliError::Input(format!("{file_name}:{line_no}: {message}"))),
        }
        .map_err(e)?;
        rows += 1;
        if rows % INTERRUPT_EVERY == 0
            && args.out.is_some()
            && interrupt::cancelled(&interrupt::cancel_flag())
        {
            return Err(CliError::Interrupted(out_name(args)));
        }
        if let Some(b) = &bar {
            if rows.is_multiple_of(PROGRESS_EVERY) {
                b.set_position(consumed);
            }
        }
    }
    if let Some(b) = &bar {
        b.finish_and_clear();
    }
    if header.is_none() {
        return Err(csv_error(&file_name, 1, None, "no header row"));
    }
    if args.format == TableFormat::Json {
        let e = out.error();
        out.writer()
            .write_all(if rows == 0 { b"]\n" } else { b"\n]\n" })
            .map_err(e)?;
    }
    if outside > 0 {
        let more = if outside as usize > listed.len() {
            ", ..."
        } else {
            ""
        };
        eprintln!(
            "warning: {file_name}: {outside} of {rows} rows lie outside the data the calibration was \
             fitted on (extrapolated): {}{more}",
            listed.join("; ")
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn h(names: &[&str]) -> Vec<String> {
        names.iter().map(|s| s.to_string()).collect()
    }

    /// Issue 12, item 12: the home pose is not described as "non-zero counts".
    #[test]
    fn unseen_patterns_name_the_channels_or_the_home_pose() {
        assert_eq!(
            unseen_pattern_note("distal", 3, [0.0; 3]),
            "section `distal`: the home pose (all counts zero) does not occur in the fitted data"
        );
        assert_eq!(
            unseen_pattern_note("middle", 0, [5.0, 0.0, 2.0]),
            "section `middle`: sigma1, sigma3 non-zero together (the others zero) never occurs in the \
             fitted data"
        );
        assert!(unseen_pattern_note("d", 3, [0.0, 4.0, 0.0]).contains("sigma5 alone non-zero"));
    }

    #[test]
    fn named_columns_win_in_any_order() {
        let hs = h(&["row", "sigma3", "note", "sigma1", "sigma2"]);
        assert_eq!(select_columns(&hs, 3), Ok(vec![3, 4, 1]));
        let hs = h(&["sigma4", "sigma5", "sigma6", "sigma1", "sigma2", "sigma3", "t"]);
        assert_eq!(select_columns(&hs, 6), Ok(vec![3, 4, 5, 0, 1, 2]));
    }

    #[test]
    fn named_columns_must_be_complete_and_in_range() {
        let e = select_columns(&h(&["sigma1", "sigma2", "x"]), 3).unwrap_err();
        assert!(e.contains("missing column `sigma3`"), "{e}");
        let e = select_columns(&h(&["sigma1", "sigma2", "sigma3", "sigma4"]), 3).unwrap_err();
        assert!(e.contains("`sigma4`") && e.contains("1 section:"), "{e}");
        let e = select_columns(&h(&["sigma0", "sigma1", "sigma2", "sigma3"]), 3).unwrap_err();
        assert!(e.contains("`sigma0`"), "{e}");
    }

    #[test]
    fn unnamed_columns_are_taken_in_order_when_exactly_3s() {
        assert_eq!(select_columns(&h(&["a", "b", "c"]), 3), Ok(vec![0, 1, 2]));
        // `sigma` (planar) and `sigma01` are not sigmaN names
        assert_eq!(
            select_columns(&h(&["sigma", "sigma01", "c"]), 3),
            Ok(vec![0, 1, 2])
        );
        let e = select_columns(&h(&["a", "b", "c", "d"]), 3).unwrap_err();
        assert!(e.contains("exactly 3 columns") && e.contains("found 4"), "{e}");
        let e = select_columns(&h(&["a", "b", "c"]), 6).unwrap_err();
        assert!(e.contains("2 sections"), "{e}");
        let e = select_columns(&h(&["0", "10", "2.5"]), 3).unwrap_err();
        assert!(e.contains("header row"), "{e}");
    }

    #[test]
    fn rows_are_formatted() {
        let p = Pose {
            rotation: cable_core::nalgebra::Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0),
            translation: cable_core::nalgebra::Vector3::new(0.0, -0.0, 0.79),
        };
        let mut v = Vec::new();
        write_row(&mut v, TableFormat::Csv, false, &p, None, None, true).unwrap();
        write_row(&mut v, TableFormat::Csv, true, &p, None, None, false).unwrap();
        assert_eq!(
            String::from_utf8(v).unwrap(),
            "0.0,0.0,0.79\n0.0,0.0,0.79,1.0,0.0,0.0,0.0,0.0,-1.0,0.0,1.0,0.0\n"
        );
        let mut v = b"[\n".to_vec();
        write_row(&mut v, TableFormat::Json, true, &p, None, None, true).unwrap();
        write_row(&mut v, TableFormat::Json, false, &p, None, None, false).unwrap();
        v.extend_from_slice(b"\n]\n");
        let parsed: serde_json::Value = serde_json::from_slice(&v).unwrap();
        assert_eq!(parsed[0]["tip_m"], serde_json::json!([0.0, 0.0, 0.79]));
        assert_eq!(parsed[0]["rotation"][1], serde_json::json!([0.0, 0.0, -1.0]));
        assert!(parsed[1].get("rotation").is_none());
        assert_eq!(csv_header(false, false, false), "x_m,y_m,z_m\n");
        assert_eq!(csv_header(true, false, false).trim_end().split(',').count(), 12);
        assert_eq!(csv_header(false, true, false).trim_end().split(',').count(), 10);
    }

    #[test]
    fn covariances_are_formatted_by_status() {
        let p = Pose {
            rotation: cable_core::nalgebra::Matrix3::identity(),
            translation: cable_core::nalgebra::Vector3::new(0.1, 0.0, 0.3),
        };
        let m = cable_core::nalgebra::Matrix3::new(4.0, 1.0, 0.5, 1.0, 3.0, 0.25, 0.5, 0.25, 2.0);
        let pred = |status| TipPrediction {
            tip: p.translation,
            covariance: m,
            mean_covariance: m,
            status,
        };
        let mut v = Vec::new();
        for s in [
            UncertaintyStatus::Bounded,
            UncertaintyStatus::Unbounded,
            UncertaintyStatus::Unavailable,
        ] {
            write_row(&mut v, TableFormat::Csv, false, &p, Some(&pred(s)), None, true).unwrap();
        }
        assert_eq!(
            String::from_utf8(v).unwrap(),
            "0.1,0.0,0.3,4.0,1.0,0.5,3.0,0.25,2.0,bounded\n\
             0.1,0.0,0.3,inf,inf,inf,inf,inf,inf,unbounded\n\
             0.1,0.0,0.3,,,,,,,unavailable\n"
        );
        let mut v = b"[\n".to_vec();
        write_row(
            &mut v,
            TableFormat::Json,
            false,
            &p,
            Some(&pred(UncertaintyStatus::Bounded)),
            None,
            true,
        )
        .unwrap();
        write_row(
            &mut v,
            TableFormat::Json,
            false,
            &p,
            Some(&pred(UncertaintyStatus::Unbounded)),
            None,
            false,
        )
        .unwrap();
        v.extend_from_slice(b"\n]\n");
        let parsed: serde_json::Value = serde_json::from_slice(&v).unwrap();
        assert_eq!(parsed[0]["tip_cov_m2"][0], serde_json::json!([4.0, 1.0, 0.5]));
        assert_eq!(parsed[0]["uncertainty"], "bounded");
        assert!(parsed[1]["tip_cov_m2"].is_null());
        assert_eq!(parsed[1]["uncertainty"], "unbounded");
    }

    /// `--errors nan`: a failed row has the columns of a good one, NaN (JSON: null) in
    /// every number, and its status last.
    #[test]
    fn failed_rows_keep_the_columns() {
        let p = Pose::<f64>::identity();
        for (pose, cov) in [(false, false), (true, false), (true, true)] {
            let mut v = Vec::new();
            write_row(
                &mut v,
                TableFormat::Csv,
                pose,
                &p,
                None,
                Some(RowStatus::Ok),
                true,
            )
            .unwrap();
            let header = csv_header(pose, cov, true);
            let mut f = Vec::new();
            write_failed_row(&mut f, TableFormat::Csv, pose, cov, RowStatus::NoArcLength, false).unwrap();
            let f = String::from_utf8(f).unwrap();
            assert_eq!(f.split(',').count(), header.split(',').count(), "{f}");
            assert!(
                f.ends_with(",no_arc_length\n") && f.starts_with("nan,nan,nan"),
                "{f}"
            );
            if !cov {
                let v = String::from_utf8(v).unwrap();
                assert_eq!(v.split(',').count(), header.split(',').count(), "{v}");
                assert!(v.ends_with(",ok\n"), "{v}");
            }
        }
        let mut v = b"[\n".to_vec();
        write_failed_row(
            &mut v,
            TableFormat::Json,
            true,
            true,
            RowStatus::NonFiniteShape,
            true,
        )
        .unwrap();
        v.extend_from_slice(b"\n]\n");
        let parsed: serde_json::Value = serde_json::from_slice(&v).unwrap();
        assert!(parsed[0]["tip_m"].is_null() && parsed[0]["rotation"].is_null());
        assert_eq!(parsed[0]["status"], "non_finite_shape");
    }
}
