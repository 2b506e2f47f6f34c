//! `cable-cli teleop`: keyboard control of every section, as the thesis' keyboard
//! control (z x c wind, a s d unwind, 7 reset), with the live pose.

use std::io::{self, IsTerminal, Write};
use std::time::Duration;

use cable_serial::driver::{Quiet, Update};
use cable_serial::protocol::Command;
use crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
use crossterm::terminal;

use crate::cli::TeleopArgs;
use crate::error::{CliError, CliResult};
use crate::live;
use crate::view::View;

/// Raw terminal mode for as long as it lives (also when an error or a panic unwinds).
struct RawMode;

impl RawMode {
    fn enable() -> io::Result<Self> {
        terminal::enable_raw_mode()?;
        Ok(Self)
    }
}

impl Drop for RawMode {
    fn drop(&mut self) {
        let _ = terminal::disable_raw_mode();
    }
}

/// Reads keys until q, Esc or Ctrl-C. A key pressed while its board has a move in flight
/// is kept (the latest one per board) and sent as soon as the board is ready.
pub fn run(args: &TeleopArgs) -> CliResult {
    if !io::stdin().is_terminal() || !io::stdout().is_terminal() {
        return Err(CliError::Input(
            "teleop reads single keys from a terminal, and stdin or stdout is not one: use `cable-cli send` \
             for scripted commands"
                .into(),
        ));
    }
    let cancel = live::cancel_flag();
    let mut live = live::open(&args.ports, &args.calibration, cancel.clone())?;
    let robot = &mut live.robot;
    let n = robot.len();
    let mut view = View::new(n, robot.calibration().is_some(), true, Duration::ZERO).raw();
    let mut out = io::stdout().lock();
    let oe = || CliError::output("stdout");
    let raw = RawMode::enable().map_err(oe())?;
    let mut selected = 0usize;
    let mut pending: Vec<Option<Command>> = vec![None; n];
    let mut status = String::from("ready");
    let help = format!(
        "keys: z x c wind tendons 1 2 3, a s d unwind, 7 reset, 0-{} or Tab select the board, q quit",
        n - 1
    );
    loop {
        // Wait a little for the next update (a zero timeout would not read the ports),
        // then take everything queued.
        let mut wait = 0.01;
        while let Some(u) = robot.next_update(wait)? {
            wait = 0.0;
            match u {
                Update::Sample(r) => view.update(&r),
                other => {
                    if let Some(msg) = live::describe(&other) {
                        status = msg;
                    }
                }
            }
        }
        for (b, slot) in pending.iter_mut().enumerate() {
            let Some(cmd) = *slot else { continue };
            if robot.is_ready(b, cmd) {
                *slot = None;
                status = match robot.command(b, cmd, args.force) {
                    Ok(()) => format!("board {b}: {cmd}"),
                    Err(e @ cable_serial::Error::BeyondLimits { .. }) => e.to_string(),
                    Err(e) => return Err(e.into()),
                };
            }
        }
        view.footer = vec![format!("selected: board {selected}   {status}"), help.clone()];
        view.touch();
        view.draw(&mut out, false).map_err(oe())?;
        if live::cancelled(&cancel) {
            break;
        }
        if !event::poll(Duration::from_millis(5)).map_err(oe())? {
            continue;
        }
        let Event::Key(key) = event::read().map_err(oe())? else {
            continue;
        };
        if key.kind != KeyEventKind::Press {
            continue;
        }
        match key.code {
            KeyCode::Char('c') if key.modifiers.contains(KeyModifiers::CONTROL) => break,
            KeyCode::Char('q') | KeyCode::Esc => break,
            KeyCode::Tab => selected = (selected + 1) % n,
            KeyCode::Char(d @ '0'..='9') if d != '7' => {
                let i = usize::from(d as u8 - b'0');
                if i < n {
                    selected = i;
                } else {
                    status = format!("no board {i}: the robot has {n} (numbered from 0)");
                }
            }
            KeyCode::Char(ch) => match u8::try_from(ch).ok().and_then(Command::from_byte) {
                Some(cmd) => pending[selected] = Some(cmd),
                None => status = format!("key {ch:?} does nothing"),
            },
            _ => {}
        }
    }
    // Nothing more is sent; the moves in flight end by themselves.
    for b in 0..n {
        robot.wait_idle(b, &mut Quiet)?;
    }
    view.draw(&mut out, true).map_err(oe())?;
    drop(raw);
    writeln!(out).map_err(oe())?;
    live::close(live.robot)?;
    Ok(())
}
