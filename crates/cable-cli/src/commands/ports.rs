//! `cable-cli ports`: the serial ports of this machine.

use std::io::{self, Write};

use cable_serial::transport::{self, PortKind};

use crate::error::{CliError, CliResult};

/// Lists the ports, one per line: the path, what it is, and whether it looks like an
/// Arduino (by its USB ids).
pub fn run() -> CliResult {
    let ports = transport::list_ports().map_err(|e| CliError::Failed(e.to_string()))?;
    if ports.is_empty() {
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
        writeln!(out, "{}\t{kind}{hint}", p.path).map_err(CliError::output("stdout"))?;
    }
    out.flush().map_err(CliError::output("stdout"))
}
