//! `cable-cli sim`: simulated boards on pseudo-terminals, for the other commands'
//! `--port`: any kind cable-serial's [`sim::kinds`] offers by name (the built-in
//! simulators of D.9 and of cable-fw, and either sketch in simavr).

use std::io::{self, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use cable_serial::protocol::Tendon;
use cable_serial::session::SessionStore;
use cable_serial::sim::{self, SimConfig};
use clap::ValueEnum;

use crate::cli::{SimArgs, SimFirmware};
use crate::error::{CliError, CliResult};
use crate::live;

/// Writes `p1 p2 p3 moving z1 z2 z3 c1 c2 c3` for every built-in board to
/// `dir/board<i>.txt`, replacing each file at once: the true positions, whether
/// anything moves, the true positions when '7' last zeroed the counters, and the
/// counters (the edges since then, as int16).
fn write_truth(dir: &Path, sims: &sim::SimRobot) -> CliResult {
    for (i, b) in sims.boards().iter().enumerate() {
        let (p, z, c) = (b.true_position(), b.true_position_at_zero(), b.counters());
        let file = dir.join(format!("board{i}.txt"));
        let tmp = dir.join(format!("board{i}.txt.tmp"));
        let line = format!(
            "{} {} {} {} {} {} {} {} {} {}\n",
            p[0],
            p[1],
            p[2],
            u8::from(!b.is_idle()),
            z[0],
            z[1],
            z[2],
            c[0],
            c[1],
            c[2]
        );
        std::fs::write(&tmp, line)
            .and_then(|()| std::fs::rename(&tmp, &file))
            .map_err(CliError::output(file.display().to_string()))?;
    }
    Ok(())
}

/// Starts the boards, prints `board <i> <path>` for each (flushed), then runs until
/// Ctrl-C or `--duration`.
pub fn run(args: &SimArgs) -> CliResult {
    let n = usize::from(args.boards);
    let calibration = match live::calibration(&args.calibration)? {
        Some(c) if c.len() != n => {
            return Err(CliError::Input(format!(
                "--calib: the calibration has {} section(s) but --boards is {n}: one board per section",
                c.len()
            )))
        }
        Some(c) => c,
        None => sim::demo_robot(n).map_err(|e| CliError::Input(format!("--boards {n}: {e}")))?,
    };
    if let Some(dir) = &args.truth {
        std::fs::create_dir_all(dir).map_err(CliError::output(dir.display().to_string()))?;
    }
    let cable_fw = matches!(args.firmware, SimFirmware::CableFw | SimFirmware::CableFwAvr);
    if !cable_fw && (args.line_noise.is_some() || args.reset_at.is_some() || args.jam.is_some()) {
        return Err(CliError::Input(
            "--line-noise, --reset-at and --jam inject faults into cable-fw boards: use them with \
             --firmware cable-fw or cable-fw-avr"
                .into(),
        ));
    }
    let mut harness_args = Vec::new();
    if let Some(p) = args.line_noise {
        harness_args.extend(["--noise-rate".to_string(), p.to_string()]);
    }
    if let Some(s) = args.reset_at {
        harness_args.extend(["--reset-at".to_string(), s.to_string()]);
    }
    if let Some(j) = args.jam {
        let to = if j.to_s.is_finite() {
            format!(":{}", j.to_s)
        } else {
            String::new()
        };
        harness_args.extend(["--stall".to_string(), format!("{}:{}{to}", j.tendon, j.from_s)]);
    }
    if args.chatter_hz.is_some() && matches!(args.firmware, SimFirmware::Thesis | SimFirmware::CableFwAvr) {
        return Err(CliError::Input(
            "--chatter-hz makes the encoders of built-in boards chatter: use it with --firmware builtin or \
             cable-fw (an emulated firmware's plant is the harness's)"
                .into(),
        ));
    }
    let cancel = live::cancel_flag();
    let reset = !args.no_reset_on_open;
    // --plant: the boards' truth, streamed by a simulated tracker (issue 16)
    let plant = crate::commands::feedback::plant(&args.plant)?;
    let has_plant = plant.is_some();
    let truth = match plant {
        Some(_) if matches!(args.firmware, SimFirmware::Thesis | SimFirmware::CableFwAvr) => {
            return Err(CliError::Input(
                "--plant needs built-in boards (--firmware builtin or cable-fw): an emulated firmware \
                     keeps no pose"
                    .into(),
            ))
        }
        Some(p) if p.len() != n => {
            return Err(CliError::Input(format!(
                "--plant: the calibration has {} section(s) but --boards is {n}: one board per section",
                p.len()
            )))
        }
        Some(p) => *p,
        None => calibration,
    };
    let config = SimConfig {
        auto_reset: reset,
        line_noise: args.line_noise.unwrap_or(0.0),
        chatter_hz: args.chatter_hz.unwrap_or(0.0),
        ..SimConfig::default()
    };
    let kind = args
        .firmware
        .to_possible_value()
        .map_or_else(|| "builtin".to_string(), |v| v.get_name().to_string());
    let mut boards = sim::spawn_kind(
        &kind,
        n,
        Some(truth),
        &config,
        args.truth.as_deref(),
        &harness_args,
    )?;
    // A new simulated board starts with its tendons at zero: positions saved for a board
    // that had the same pseudo-terminal path before do not apply to it.
    let store = SessionStore::from_env();
    for path in boards.paths() {
        store.forget(&path).map_err(cable_serial::Error::from)?;
    }
    let mut out = io::stdout().lock();
    for (i, path) in boards.paths().iter().enumerate() {
        writeln!(out, "board {i} {path}").map_err(CliError::output("stdout"))?;
    }
    let _tracker = match (boards.builtin(), has_plant) {
        (Some(sims), true) => {
            let sims = std::sync::Arc::clone(sims);
            let truth: cable_track::sim_tracker::TruthFn = std::sync::Arc::new(move || {
                let v = sims.true_tip()?.ok()?;
                Some([v.x, v.y, v.z])
            });
            let server = cable_track::TrackerServer::spawn(
                truth,
                crate::commands::feedback::tracker_settings(&args.plant),
            )?;
            writeln!(out, "tracker {}", server.url()).map_err(CliError::output("stdout"))?;
            Some(server)
        }
        _ => None,
    };
    out.flush().map_err(CliError::output("stdout"))?;
    drop(out);
    let (what, moves) = match args.firmware {
        SimFirmware::Builtin => ("the built-in D.9 simulator", "about 5 counts per 200 ms move"),
        SimFirmware::Thesis => ("the thesis firmware in simavr", "about 5 counts per 200 ms move"),
        SimFirmware::CableFw => ("the built-in cable-fw simulator", "count-exact moves"),
        SimFirmware::CableFwAvr => ("our cable-fw sketch in simavr", "count-exact moves"),
    };
    eprintln!(
        "{n} simulated board{} running ({what} on an Uno, 9600 baud, {moves}, \
         {}reset when a host opens the port); {}",
        if n == 1 { "" } else { "s" },
        if reset { "" } else { "no " },
        match args.duration {
            Some(d) => format!("stopping after {d} s or at Ctrl-C"),
            None => "Ctrl-C stops them".into(),
        }
    );
    let start = Instant::now();
    // The timed faults of the built-in boards (the emulator times its own).
    let mut reset_due = args.reset_at;
    let mut jam_due = args.jam.map(|j| (j, false));
    while !live::cancelled(&cancel) && !live::expired(start, args.duration) {
        if let Some(sims) = boards.builtin() {
            let now = start.elapsed().as_secs_f64();
            if reset_due.is_some_and(|s| now >= s) {
                reset_due = None;
                sims.boards().iter().for_each(sim::SimHandle::reset_board);
            }
            if let Some((j, on)) = &mut jam_due {
                let tendon = Tendon::from_index(usize::from(j.tendon - 1)).unwrap_or(Tendon::T1);
                let want = now >= j.from_s && now < j.to_s;
                if want != *on {
                    *on = want;
                    sims.boards().iter().for_each(|b| b.jam(tendon, want));
                }
            }
        }
        if boards.builtin().is_none() && !boards.all_running() {
            return Err(CliError::Failed(format!(
                "--firmware {kind}: a board's harness stopped (see its message above)"
            )));
        }
        if let (Some(sims), Some(dir)) = (boards.builtin(), &args.truth) {
            write_truth(dir, sims)?;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    if let (Some(sims), Some(dir)) = (boards.builtin(), &args.truth) {
        write_truth(dir, sims)?;
    }
    drop(boards);
    Ok(())
}
