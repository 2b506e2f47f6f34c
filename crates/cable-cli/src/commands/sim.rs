//! `cable-cli sim`: simulated boards on pseudo-terminals, for the other commands'
//! `--port`: the built-in simulators (D.9 or cable-fw), or a sketch in simavr (the
//! thesis firmware or ours, [`crate::thesis_boards`]).

use std::io::{self, Write};
use std::path::Path;
use std::time::{Duration, Instant};

use cable_serial::protocol::{Firmware, Tendon};
use cable_serial::session::SessionStore;
use cable_serial::sim::{self, SimConfig};

use crate::cli::{SimArgs, SimFirmware};
use crate::error::{CliError, CliResult};
use crate::live;
use crate::thesis_boards::{Sketch, ThesisBoards};

/// The boards of either kind, kept running while held.
enum Boards {
    Builtin(Box<sim::SimRobot>),
    Thesis(ThesisBoards),
}

impl Boards {
    fn paths(&self) -> Vec<String> {
        match self {
            Boards::Builtin(s) => s.paths(),
            Boards::Thesis(t) => t.paths().to_vec(),
        }
    }
}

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
    let cancel = live::cancel_flag();
    let reset = !args.no_reset_on_open;
    let builtin = |firmware| -> CliResult<Boards> {
        let config = SimConfig {
            auto_reset: reset,
            firmware,
            line_noise: args.line_noise.unwrap_or(0.0),
            ..SimConfig::default()
        };
        Ok(Boards::Builtin(Box::new(sim::spawn_boards(
            n,
            Some(calibration),
            &config,
        )?)))
    };
    let mut boards = match args.firmware {
        SimFirmware::Builtin => builtin(Firmware::D9)?,
        SimFirmware::CableFw => builtin(Firmware::CableFw)?,
        SimFirmware::Thesis => Boards::Thesis(ThesisBoards::spawn(n, reset, args.truth.as_deref())?),
        SimFirmware::CableFwAvr => Boards::Thesis(ThesisBoards::spawn_sketch(
            Sketch::CableFw,
            n,
            reset,
            args.truth.as_deref(),
            &harness_args,
        )?),
    };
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
        if let Boards::Builtin(sims) = &boards {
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
        if let Boards::Thesis(t) = &mut boards {
            if !t.all_running() {
                return Err(CliError::Failed(format!(
                    "--firmware {}: a board's harness stopped (see its message above)",
                    match args.firmware {
                        SimFirmware::CableFwAvr => Sketch::CableFw.flag(),
                        _ => Sketch::D9.flag(),
                    }
                )));
            }
        }
        if let (Boards::Builtin(sims), Some(dir)) = (&boards, &args.truth) {
            write_truth(dir, sims)?;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    if let (Boards::Builtin(sims), Some(dir)) = (&boards, &args.truth) {
        write_truth(dir, sims)?;
    }
    drop(boards);
    Ok(())
}
