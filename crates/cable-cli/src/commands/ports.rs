//! `cable-cli ports`: the serial ports of this machine, and with `--probe` the firmware
//! of the boards on them.

use std::io::{self, Write};

use cable_serial::driver::{Options, Robot};
use cable_serial::transport::{self, PortKind};

use crate::cli::PortsArgs;
use crate::error::{CliError, CliResult};
use crate::live;

/// Which firmware the board on `path` runs, for people (or why it is not known).
fn probe(path: &str, open_timeout_s: f64) -> String {
    let options = Options {
        session: None,
        open_timeout_s,
        ..Options::default()
    };
    match Robot::open(&[path], None, options) {
        Ok(robot) => format!("firmware {}", live::firmware_name(&robot, 0)),
        Err(e) => format!("no board answered ({e})"),
    }
}

/// Lists the ports, one per line: the path, what it is, and whether it looks like an
/// Arduino (by its USB ids); with `--probe`, the firmware of each Arduino-like port and
/// of each `--port`, after a tab.
pub fn run(args: &PortsArgs) -> CliResult {
    let probing = args.probe || !args.ports.is_empty();
    let ports = transport::list_ports().map_err(|e| CliError::Failed(e.to_string()))?;
    if !args.ports.is_empty() {
        let mut out = io::stdout().lock();
        for p in &args.ports {
            writeln!(out, "{p}\tgiven\t{}", probe(p, args.open.open_timeout_s))
                .map_err(CliError::output("stdout"))?;
        }
        out.flush().map_err(CliError::output("stdout"))?;
    }
    if ports.is_empty() {
        if !args.ports.is_empty() {
            return Ok(());
        }
        eprintln!("no serial ports found (without hardware: `cable-cli demo`, or `cable-cli sim`)");
        return Ok(());
    }
    let mut out = io::stdout().lock();
    for p in &ports {
        let kind = match &p.kind {
            PortKind::Usb {
                vid,
                pid,
                manufacturer,
                product,
                ..
            } => {
                let name = [manufacturer.as_deref(), product.as_deref()]
                    .into_iter()
                    .flatten()
                    .collect::<Vec<_>>()
                    .join(" ");
                format!("usb {vid:04x}:{pid:04x} {name}").trim_end().to_string()
            }
            PortKind::Pci => "pci".into(),
            PortKind::Bluetooth => "bluetooth".into(),
            _ => "unknown".into(),
        };
        let hint = if p.looks_like_arduino() {
            "  (looks like an Arduino)"
        } else {
            ""
        };
        let firmware = if probing && p.looks_like_arduino() {
            format!("\t{}", probe(&p.path, args.open.open_timeout_s))
        } else {
            String::new()
        };
        writeln!(out, "{}\t{kind}{hint}{firmware}", p.path).map_err(CliError::output("stdout"))?;
    }
    out.flush().map_err(CliError::output("stdout"))
}
