//! Serial ports: opening a board's port at 9600 8N1, listing ports, and the [`Link`]
//! trait the driver is generic over (so a simulator, a recording or a test double can
//! stand in for a port).
//!
//! serialport is used without default features (no libudev): on Linux, ports are listed
//! from `/sys/class/tty`. Its error types stay behind [`OpenError`] and
//! [`ListError`].

use std::io::{self, Read, Write};
use std::path::Path;
use std::time::Duration;

use serialport::{DataBits, FlowControl, Parity, SerialPort, SerialPortType, StopBits};

use crate::protocol::BAUD_RATE;

/// A byte link to one board, as the driver uses it.
///
/// `read` must return within a short time (the driver polls the boards in turn): with
/// data, `Ok(n)`; with none yet, an error of kind `TimedOut` or `WouldBlock` (or
/// `Interrupted`). `Ok(0)` or any other error means the device is gone.
pub trait Link: Read + Write + Send {}

impl<T: Read + Write + Send + ?Sized> Link for T {}

/// Default read timeout of a [`SerialLink`]: how long one poll of a silent board waits
/// (real time).
pub const DEFAULT_READ_TIMEOUT: Duration = Duration::from_millis(5);

/// Why a port could not be opened.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum OpenError {
    /// No such device.
    #[error(
        "serial port {port} does not exist (is the board plugged in? `cable-cli ports` lists the ports)"
    )]
    Missing {
        /// The path asked for.
        port: String,
    },
    /// Another program holds the port.
    #[error("serial port {port} is busy: another program (a serial monitor, another cable-cli) has it open")]
    Busy {
        /// The path asked for.
        port: String,
    },
    /// Not allowed to open it.
    #[error(
        "no permission to open serial port {port} (on Linux, join the `dialout` group and log in again)"
    )]
    PermissionDenied {
        /// The path asked for.
        port: String,
    },
    /// Anything else.
    #[error("cannot open serial port {port}: {message}")]
    Other {
        /// The path asked for.
        port: String,
        /// What the system said.
        message: String,
    },
}

impl OpenError {
    /// The port concerned.
    pub fn port(&self) -> &str {
        match self {
            OpenError::Missing { port }
            | OpenError::Busy { port }
            | OpenError::PermissionDenied { port }
            | OpenError::Other { port, .. } => port,
        }
    }
}

/// Why ports could not be listed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("cannot list serial ports: {message}")]
pub struct ListError {
    /// What the system said.
    pub message: String,
}

/// An open serial port to one board: 9600 baud, 8 data bits, no parity, 1 stop bit, no
/// flow control, opened exclusively.
pub struct SerialLink {
    port: Box<dyn SerialPort>,
    path: String,
}

impl std::fmt::Debug for SerialLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialLink").field("path", &self.path).finish()
    }
}

impl SerialLink {
    /// Opens `path` for the firmware (9600 8N1). Opening an Arduino Uno resets it: it is
    /// silent for about half a second and then starts with its counters at zero.
    pub fn open(path: &str, read_timeout: Duration) -> Result<Self, OpenError> {
        if cfg!(unix) && !Path::new(path).exists() {
            return Err(OpenError::Missing {
                port: path.to_string(),
            });
        }
        let port = serialport::new(path, BAUD_RATE)
            .data_bits(DataBits::Eight)
            .parity(Parity::None)
            .stop_bits(StopBits::One)
            .flow_control(FlowControl::None)
            .timeout(read_timeout)
            .open()
            .map_err(|e| map_open_error(path, e))?;
        // Bytes the system buffered before we opened the port are from before the board
        // reset (an Uno resets on open): drop them.
        port.clear(serialport::ClearBuffer::Input)
            .map_err(|e| map_open_error(path, e))?;
        Ok(Self {
            port,
            path: path.to_string(),
        })
    }

    /// The path it was opened with.
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Changes the read timeout (real time).
    pub fn set_read_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        self.port.set_timeout(timeout).map_err(io::Error::other)
    }
}

fn map_open_error(path: &str, e: serialport::Error) -> OpenError {
    let port = path.to_string();
    match e.kind() {
        serialport::ErrorKind::NoDevice => OpenError::Busy { port },
        serialport::ErrorKind::Io(io::ErrorKind::NotFound) => OpenError::Missing { port },
        serialport::ErrorKind::Io(io::ErrorKind::PermissionDenied) => OpenError::PermissionDenied { port },
        _ => OpenError::Other {
            port,
            message: e.to_string(),
        },
    }
}

impl Read for SerialLink {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        self.port.read(buf)
    }
}

impl Write for SerialLink {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.port.write(buf)
    }

    fn flush(&mut self) -> io::Result<()> {
        self.port.flush()
    }
}

/// What kind of device a port is.
#[derive(Debug, Clone, PartialEq, Eq)]
#[non_exhaustive]
pub enum PortKind {
    /// A USB serial adapter or board.
    Usb {
        /// USB vendor id.
        vid: u16,
        /// USB product id.
        pid: u16,
        /// Serial number, if the device reports one.
        serial_number: Option<String>,
        /// Manufacturer string.
        manufacturer: Option<String>,
        /// Product string.
        product: Option<String>,
    },
    /// A PCI serial port.
    Pci,
    /// A Bluetooth serial port.
    Bluetooth,
    /// Anything else.
    Unknown,
}

/// A serial port found on the system.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PortInfo {
    /// The path to open (`/dev/ttyACM0`, `COM3`).
    pub path: String,
    /// What it is.
    pub kind: PortKind,
}

impl PortInfo {
    /// Whether the USB ids are those of an Arduino or of a USB-serial chip common on
    /// Arduino-compatible boards (Arduino, CH340, FTDI, CP210x).
    pub fn looks_like_arduino(&self) -> bool {
        match self.kind {
            PortKind::Usb { vid, .. } => matches!(vid, 0x2341 | 0x2a03 | 0x1a86 | 0x0403 | 0x10c4),
            _ => false,
        }
    }
}

/// The serial ports of this system.
pub fn list_ports() -> Result<Vec<PortInfo>, ListError> {
    // serialport panics when /sys/class/tty is missing (some containers).
    if cfg!(target_os = "linux") && !Path::new("/sys/class/tty").is_dir() {
        return Ok(Vec::new());
    }
    let ports = serialport::available_ports().map_err(|e| ListError {
        message: e.to_string(),
    })?;
    Ok(ports
        .into_iter()
        .map(|p| PortInfo {
            path: p.port_name,
            kind: match p.port_type {
                SerialPortType::UsbPort(u) => PortKind::Usb {
                    vid: u.vid,
                    pid: u.pid,
                    serial_number: u.serial_number,
                    manufacturer: u.manufacturer,
                    product: u.product,
                },
                SerialPortType::PciPort => PortKind::Pci,
                SerialPortType::BluetoothPort => PortKind::Bluetooth,
                SerialPortType::Unknown => PortKind::Unknown,
            },
        })
        .collect())
}

/// Whether an I/O error from a [`Link`] read only means "no data yet".
pub fn is_no_data(e: &io::Error) -> bool {
    matches!(
        e.kind(),
        io::ErrorKind::TimedOut | io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_port_is_typed() {
        let e = SerialLink::open("/dev/cable-no-such-port", DEFAULT_READ_TIMEOUT).unwrap_err();
        assert_eq!(
            e,
            OpenError::Missing {
                port: "/dev/cable-no-such-port".into()
            }
        );
        assert!(e.to_string().contains("does not exist"));
    }

    #[test]
    fn listing_does_not_fail() {
        // Whatever the machine has, listing returns (possibly nothing) without panicking.
        let ports = list_ports().unwrap();
        for p in ports {
            assert!(!p.path.is_empty());
        }
    }

    #[test]
    fn arduino_ids() {
        let usb = |vid| PortInfo {
            path: "/dev/ttyACM0".into(),
            kind: PortKind::Usb {
                vid,
                pid: 0x43,
                serial_number: None,
                manufacturer: None,
                product: None,
            },
        };
        assert!(usb(0x2341).looks_like_arduino());
        assert!(!usb(0x1234).looks_like_arduino());
        assert!(!PortInfo {
            path: "x".into(),
            kind: PortKind::Pci
        }
        .looks_like_arduino());
    }
}
