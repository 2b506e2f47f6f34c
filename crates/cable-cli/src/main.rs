//! `cable-cli`: the command-line tool of the cable toolkit.
//!
//! `main` parses the command line, dispatches to one module of [`commands`] per
//! subcommand and turns an error into one line on stderr and an exit status: 0 success,
//! 2 bad input (clap's usage errors too; an output path that cannot be opened for
//! writing), 1 a write that failed part way or a robot that did not do what was asked. A closed output pipe ends the command quietly.

mod cli;
mod commands;
mod error;
mod interrupt;
mod live;
mod output;
mod progress;
mod view;

use std::process::ExitCode;

use clap::Parser;

use crate::cli::{Cli, Command};
use crate::error::{CliError, EXIT_FAILURE};

/// Runs one command. Each arm may return its own error type; they meet here as
/// `anyhow::Error`, and `main` picks the exit status from the concrete type.
fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.command {
        Command::Shape(a) => commands::shape::run(&a)?,
        Command::Fk(a) => commands::fk::run(&a)?,
        Command::Ik(a) => commands::ik::run(&a)?,
        Command::Fit(a) => commands::fit::run(&a)?,
        Command::FitRobot(a) => commands::fit_robot::run(&a)?,
        Command::Reproduce(a) => commands::reproduce::run(&a)?,
        Command::Calibrations(a) => commands::calibrations::run(&a)?,
        Command::Ports(a) => commands::ports::run(&a)?,
        Command::Sim(a) => commands::sim::run(&a)?,
        Command::Monitor(a) => commands::monitor::run(&a)?,
        Command::Send(a) => commands::send::run(&a)?,
        Command::Goto(a) => commands::goto::run(&a)?,
        Command::Record(a) => commands::record::run(&a)?,
        Command::Teleop(a) => commands::teleop::run(&a)?,
        Command::Demo(a) => commands::demo::run(&a)?,
        Command::Register(a) => commands::register::run(&a)?,
        Command::Trace(a) => commands::trace::run(&a)?,
    }
    Ok(())
}

fn main() -> ExitCode {
    // Usage errors exit with status 2, --help and --version with 0 (clap's convention).
    let cli = Cli::parse();
    match dispatch(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let code = match e.downcast_ref::<CliError>() {
                Some(c) if c.is_broken_pipe() => return ExitCode::SUCCESS,
                Some(c) => c.exit_code(),
                None => EXIT_FAILURE,
            };
            // One line, whatever the message holds.
            let msg = e.to_string().replace(['\n', '\r'], " ");
            eprintln!("error: {msg}");
            ExitCode::from(code)
        }
    }
}
