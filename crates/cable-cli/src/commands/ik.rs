//! `cable-cli ik`: inverse kinematics of a calibrated cable, for one target tip position
//! or a CSV of them. A target of a file within [`WARM_START_RADIUS_M`] of the previous
//! one is warm-started from (and regularised towards) the previous solution, so a
//! sequence of nearby targets gives a continuous sequence of counts; a farther target
//! starts from `--initial` (zeros by default), and the solver then starts from the
//! configurations of its seed table nearest the target. A target the
//! calibrated region cannot reach is not an input error: the closest configuration is
//! reported with `converged = false` and a warning on stderr.

use std::fmt::Write as _;
use std::path::Path;

use cable_core::nalgebra::Vector3;
use cable_core::{IkSolution, IkSolver, IkStatus, IkTarget};
use cable_io::table::{Dimension, Table};
use cable_io::CalibrationFile;
use serde_json::{json, Value};

use crate::cli::{IkArgs, IkFormat};
use crate::commands::fmt_value;
use crate::error::{CliError, CliResult};
use crate::output::{write_num, Output};

/// How many unreached targets the warning lists by line.
const LISTED_ROWS: usize = 5;

/// A target at most this far from the previous target (m) starts from the previous
/// solution.
pub const WARM_START_RADIUS_M: f64 = 0.01;

/// One target and where it came from.
#[derive(Debug, Clone)]
struct Goal {
    position: [f64; 3],
    /// `file:line` for targets read from a file.
    origin: Option<String>,
    /// The line number, for targets read from a file.
    line: Option<usize>,
}

/// One solved target.
#[derive(Debug, Clone)]
struct Solved {
    goal: Goal,
    solution: IkSolution<f64>,
    tip: [f64; 3],
}

/// The counts a target starts from: the previous solution when the previous target is
/// within [`WARM_START_RADIUS_M`], else `initial`.
fn start_counts<'a>(previous: Option<&'a Solved>, target: &[f64; 3], initial: &'a [f64]) -> &'a [f64] {
    match previous {
        Some(p)
            if (Vector3::from(p.goal.position) - Vector3::from(*target)).norm() <= WARM_START_RADIUS_M =>
        {
            p.solution.counts()
        }
        _ => initial,
    }
}

/// The name of an [`IkStatus`] in the JSON output.
pub fn status_name(s: IkStatus) -> &'static str {
    match s {
        IkStatus::Converged => "converged",
        IkStatus::Unreachable => "unreachable",
        IkStatus::IterationLimit => "iteration_limit",
    }
}

/// The CSV header for `count_len` counts: `sigma1..sigmaK,residual_m,converged`.
pub fn csv_header(count_len: usize) -> String {
    let mut h: String = (1..=count_len).map(|k| format!("sigma{k},")).collect();
    h.push_str("residual_m,converged\n");
    h
}

/// The targets of a CSV file with columns `x_*`, `y_*`, `z_*` (m, cm or mm).
fn read_targets(path: &Path) -> CliResult<Vec<Goal>> {
    let table = Table::read(path)?;
    let x = table.require_quantity("x", Dimension::Length, false)?;
    let y = table.require_quantity("y", Dimension::Length, false)?;
    let z = table.require_quantity("z", Dimension::Length, false)?;
    Ok(table
        .records()
        .iter()
        .enumerate()
        .map(|(i, r)| Goal {
            position: [x[i], y[i], z[i]],
            origin: Some(format!("{}:{}", table.source(), r.line)),
            line: Some(r.line),
        })
        .collect())
}

/// `v + 0.0`: writes -0 as 0.
fn clean(v: f64) -> f64 {
    v + 0.0
}

fn solution_json(s: &Solved) -> Value {
    let sol = &s.solution;
    json!({
        "target_m": s.goal.position.map(clean),
        "counts": sol.counts().iter().map(|&c| clean(c)).collect::<Vec<f64>>(),
        "tip_m": s.tip.map(clean),
        "residual_m": clean(sol.residual),
        "converged": sol.converged,
        "status": status_name(sol.status),
        "iterations": sol.iterations,
    })
}

fn csv(solved: &[Solved], count_len: usize) -> String {
    let mut v = csv_header(count_len).into_bytes();
    for s in solved {
        for &c in s.solution.counts() {
            // writing to a Vec cannot fail
            let _ = write_num(&mut v, c);
            v.push(b',');
        }
        let _ = write_num(&mut v, s.solution.residual);
        v.extend_from_slice(if s.solution.converged {
            b",true\n"
        } else {
            b",false\n"
        });
    }
    String::from_utf8(v).unwrap_or_else(|_| unreachable!("numbers and ASCII"))
}

fn xyz(p: &[f64; 3]) -> String {
    format!(
        "x = {} m, y = {} m, z = {} m",
        fmt_value(p[0]),
        fmt_value(p[1]),
        fmt_value(p[2])
    )
}

fn text(calib: &CalibrationFile, source: &str, solver: &IkSolver<f64>, solved: &[Solved]) -> String {
    let names: Vec<&str> = calib.sections.iter().map(|s| s.name.as_str()).collect();
    let enveloped = cable_calib::ik::enveloped_sections(calib, solver);
    let mut t = String::new();
    let _ = writeln!(
        t,
        "Inverse kinematics with {source}: {} section{} ({}), base to tip",
        names.len(),
        if names.len() == 1 { "" } else { "s" },
        names.join(", ")
    );
    let _ = writeln!(
        t,
        "Coverage envelope of the fitted data: {}",
        if enveloped.is_empty() {
            "none (count limits only)".to_string()
        } else {
            enveloped.join(", ")
        }
    );
    if solved.is_empty() {
        t.push_str("\nNo targets.\n");
    }
    let width = names.iter().map(|n| n.len()).max().unwrap_or(0);
    for (i, s) in solved.iter().enumerate() {
        let sol = &s.solution;
        t.push('\n');
        match &s.goal.origin {
            Some(o) => {
                let _ = writeln!(t, "target {} ({o}): {}", i + 1, xyz(&s.goal.position));
            }
            None => {
                let _ = writeln!(t, "target: {}", xyz(&s.goal.position));
            }
        }
        for (j, name) in names.iter().enumerate() {
            let c = &sol.counts()[3 * j..3 * j + 3];
            let _ = writeln!(
                t,
                "  {:<9}{name:<width$}  sigma{} = {}, sigma{} = {}, sigma{} = {} (counts)",
                if j == 0 { "counts" } else { "" },
                3 * j + 1,
                fmt_value(c[0]),
                3 * j + 2,
                fmt_value(c[1]),
                3 * j + 3,
                fmt_value(c[2]),
            );
        }
        let _ = writeln!(t, "  {:<9}{}", "tip", xyz(&s.tip));
        let verdict = match sol.status {
            IkStatus::Converged => format!("converged, {} iterations", sol.iterations),
            IkStatus::Unreachable => format!(
                "NOT REACHED: outside the calibrated workspace; the closest configuration found, {} iterations",
                sol.iterations
            ),
            IkStatus::IterationLimit => format!(
                "NOT REACHED: iteration limit; the closest configuration found, {} iterations",
                sol.iterations
            ),
        };
        let _ = writeln!(
            t,
            "  {:<9}{:.4} mm ({verdict})",
            "residual",
            sol.residual * crate::commands::MM
        );
    }
    t
}

/// Runs the command.
pub fn run(args: &IkArgs) -> CliResult {
    let calib_path = &args.calibration.calib;
    let source = calib_path.display().to_string();
    let calib = CalibrationFile::load(calib_path)?;
    let solver = cable_calib::ik::solver(&calib, &source)?;
    let count_len = solver.robot().count_len();
    let sections = count_len / 3;
    let initial = match &args.initial {
        Some(v) if v.len() != count_len => {
            return Err(CliError::Input(format!(
                "--initial: expected {count_len} counts (3 per section, {sections} section{}), found {}",
                if sections == 1 { "" } else { "s" },
                v.len()
            )))
        }
        Some(v) => v.clone(),
        None => vec![0.0; count_len],
    };
    let goals = match (&args.target, &args.targets) {
        (Some(t), _) => vec![Goal {
            position: *t,
            origin: None,
            line: None,
        }],
        (None, Some(path)) => read_targets(path)?,
        (None, None) => unreachable!("clap requires --target or --targets"),
    };

    let mut solved: Vec<Solved> = Vec::with_capacity(goals.len());
    for goal in goals {
        let target = IkTarget::position(Vector3::from(goal.position));
        let current = start_counts(solved.last(), &goal.position, &initial);
        let at = || goal.origin.clone().unwrap_or_else(|| "--target".into());
        let solution = solver
            .solve(&target, current)
            .map_err(|e| CliError::Input(format!("{}: {e}", at())))?;
        let tip = solver
            .robot()
            .tip(solution.counts())
            .map_err(|e| CliError::Input(format!("{}: {e}", at())))?;
        solved.push(Solved {
            goal,
            solution,
            tip: [tip.x, tip.y, tip.z],
        });
    }

    let body = match args.format {
        IkFormat::Csv => csv(&solved, count_len),
        IkFormat::Json => {
            let v = if args.target.is_some() {
                solution_json(&solved[0])
            } else {
                Value::Array(solved.iter().map(solution_json).collect())
            };
            let mut s =
                serde_json::to_string_pretty(&v).unwrap_or_else(|_| unreachable!("plain data serializes"));
            s.push('\n');
            s
        }
        IkFormat::Text => text(&calib, &source, &solver, &solved),
    };
    let mut out = Output::stdout();
    out.text(&body)?;
    out.finish()?;

    let missed: Vec<&Solved> = solved.iter().filter(|s| !s.solution.converged).collect();
    if args.target.is_some() {
        if let Some(s) = missed.first() {
            eprintln!(
                "warning: target ({}, {}, {}) m not reached: the closest configuration in the \
                 calibrated region leaves the tip {:.4} mm away (status {}; converged = false)",
                s.goal.position[0],
                s.goal.position[1],
                s.goal.position[2],
                s.solution.residual * crate::commands::MM,
                status_name(s.solution.status)
            );
        }
    } else if !missed.is_empty() {
        let listed: Vec<String> = missed
            .iter()
            .take(LISTED_ROWS)
            .map(|s| {
                format!(
                    "line {} ({:.4} mm)",
                    s.goal.line.unwrap_or(0),
                    s.solution.residual * crate::commands::MM
                )
            })
            .collect();
        let more = if missed.len() > LISTED_ROWS { ", ..." } else { "" };
        eprintln!(
            "warning: {}: {} of {} targets not reached (converged = false; closest configurations \
             reported): {}{more}",
            args.targets
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or_default(),
            missed.len(),
            solved.len(),
            listed.join(", ")
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_a_near_previous_target_warm_starts() {
        let calib = cable_io::thesis::robot().unwrap();
        let solver = cable_calib::ik::solver(&calib, "thesis").unwrap();
        let target = solver.robot().tip(&[0.0, 40.0, 20.0, 30.0, 0.0, 50.0]).unwrap();
        let previous = Solved {
            goal: Goal {
                position: [target.x, target.y, target.z],
                origin: None,
                line: None,
            },
            solution: solver.solve(&IkTarget::position(target), &[0.0; 6]).unwrap(),
            tip: [target.x, target.y, target.z],
        };
        let initial = [1.0; 6];
        let near = [target.x + 0.009, target.y, target.z];
        let far = [target.x + 0.011, target.y, target.z];
        assert_eq!(
            start_counts(Some(&previous), &near, &initial),
            previous.solution.counts()
        );
        assert_eq!(start_counts(Some(&previous), &far, &initial), &initial);
        assert_eq!(start_counts(None, &near, &initial), &initial);
    }

    #[test]
    fn header_and_status_names() {
        assert_eq!(csv_header(3), "sigma1,sigma2,sigma3,residual_m,converged\n");
        assert_eq!(csv_header(6).split(',').count(), 8);
        assert_eq!(status_name(IkStatus::IterationLimit), "iteration_limit");
    }
}
