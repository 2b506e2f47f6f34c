//! `cable-cli demo`: the whole loop without hardware. Simulated D.9 boards on
//! pseudo-terminals follow the shipped thesis calibration; the driver opens them through
//! the real serial code, moves the cable through a few poses with goto, and compares the
//! tip it tracks with the simulator's true tip.

use std::io::{self, IsTerminal, Write};
use std::time::{Duration, Instant};

use cable_serial::driver::{GotoOptions, Options, Robot, Update};
use cable_serial::sim::{self, SimConfig};

use crate::cli::DemoArgs;
use crate::error::{CliError, CliResult};
use crate::live;
use crate::view::{fmt_mm, View};

/// The poses: a label and the targets of the middle and distal sections (counts, inside
/// the fitted ranges of data/calibration/thesis_robot.json). A three-section demo also
/// bends the synthetic base in the first pose.
/// Tendon 2 is left alone: its servo winds a third faster than it unwinds (its trim in
/// D.9), so a round trip could not end within a few counts of straight.
const POSES: [(&str, [i64; 3], [i64; 3]); 4] = [
    ("middle section bends toward tendon 1", [40, 0, 0], [0, 0, 0]),
    ("distal section bends toward tendon 3", [40, 0, 0], [0, 0, 60]),
    (
        "middle toward tendon 3, distal toward tendon 1",
        [0, 0, 40],
        [50, 0, 0],
    ),
    ("straight again", [0, 0, 0], [0, 0, 0]),
];

/// Runs the demo: exit status 0 when every pose was reached.
pub fn run(args: &DemoArgs) -> CliResult {
    let n = usize::from(args.sections);
    let (file, source) = match n {
        3 => (
            cable_io::thesis::three_section_robot()?,
            "data/calibration/three_section_synthetic_base.json: a SYNTHETIC base, then the thesis' fitted middle and distal sections",
        ),
        _ => (
            cable_io::thesis::robot()?,
            "data/calibration/thesis_robot.json: the thesis' middle and distal sections, 27-term fits",
        ),
    };
    let calibration = file.to_robot("the embedded thesis calibration")?;
    let cancel = live::cancel_flag();
    let config = SimConfig::default();
    let sims = sim::spawn_boards(n, Some(calibration), &config)?;
    let stdout = io::stdout();
    let mut view = View::new(n, true, stdout.is_terminal(), Duration::from_secs(1));
    let mut out = stdout.lock();
    let e = || CliError::output("stdout");
    writeln!(
        out,
        "cable-cli demo: {n} SIMULATED boards (the D.9 firmware on an Uno, 9600 baud, 200 ms moves of about \
         {:.0} counts, real time), each on a pseudo-terminal opened through the real serial code\n\
         calibration: {source}",
        config.counts_per_move[0][0]
    )
    .map_err(e())?;
    let options = Options {
        cancel: cancel.clone(),
        session: None,
        ..Options::default()
    };
    let started = Instant::now();
    let mut robot = Robot::open(&sims.paths(), Some(calibration), options)?;
    let goto = GotoOptions {
        timeout_s: 15.0,
        ..GotoOptions::default()
    };
    let (mut reached, mut moves, mut worst) = (0, 0, 0.0_f64);
    for (i, (label, middle, distal)) in POSES.iter().enumerate() {
        let mut targets = vec![Some([0; 3]); n];
        targets[n - 2] = Some(*middle);
        targets[n - 1] = Some(*distal);
        if n == 3 && i == 0 {
            targets[0] = Some([30, 0, 0]);
        }
        let shown: Vec<String> = targets
            .iter()
            .map(|t| format!("{:?}", t.unwrap_or_default()))
            .collect();
        view.message(
            &mut out,
            &format!(
                "pose {}/{}: {label}: targets {}",
                i + 1,
                POSES.len(),
                shown.join(" ")
            ),
        )
        .map_err(e())?;
        let mut failure = None;
        let mut obs = |u: &Update| {
            let r = match u {
                Update::Sample(r) => {
                    view.update(r);
                    view.draw(&mut out, false)
                }
                other => match live::describe(other) {
                    Some(msg) => view.message(&mut out, &msg),
                    None => Ok(()),
                },
            };
            if let Err(err) = r {
                failure.get_or_insert(err);
            }
        };
        let report = robot.goto_all(&targets, &goto, &mut obs)?;
        if let Some(err) = failure {
            return Err(e()(err));
        }
        view.draw(&mut out, true).map_err(e())?;
        moves += report.moves;
        let tracked = robot.tip().and_then(Result::ok).map(|v| [v.x, v.y, v.z]);
        let truth = sims.true_tip().and_then(Result::ok).map(|v| [v.x, v.y, v.z]);
        let tips = match (tracked, truth) {
            (Some(a), Some(b)) => {
                let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt();
                worst = worst.max(d);
                format!(
                    "tip tracked {}\n    tip true    {}  (differ by {:.2} mm)",
                    fmt_mm(a),
                    fmt_mm(b),
                    d * 1e3
                )
            }
            _ => "tip: outside what the model places".into(),
        };
        let status = if report.reached {
            reached += 1;
            "reached"
        } else {
            "NOT reached"
        };
        view.message(
            &mut out,
            &format!(
                "  {status} in {} moves, {:.1} s; positions {:?}\n    {tips}",
                report.moves, report.elapsed_s, report.positions
            ),
        )
        .map_err(e())?;
        if live::cancelled(&cancel) {
            break;
        }
    }
    live::close(robot)?;
    drop(sims);
    writeln!(
        out,
        "demo: {reached}/{} poses reached with {moves} moves in {:.1} s on simulated boards; the tracked tip \
         stayed within {:.2} mm of the simulator's true tip",
        POSES.len(),
        started.elapsed().as_secs_f64(),
        worst * 1e3
    )
    .map_err(e())?;
    out.flush().map_err(e())?;
    if reached == POSES.len() {
        Ok(())
    } else {
        Err(CliError::Failed(format!(
            "demo: only {reached} of {} poses were reached",
            POSES.len()
        )))
    }
}
