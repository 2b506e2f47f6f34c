//! The pseudo-terminal behind a simulated board: Unix only.
//!
//! On Unix the master side is a [`TTYPort`](serialport::TTYPort) from
//! `TTYPort::pair`, and the slave's path is what a host opens. Other systems (Windows)
//! have no pseudo-terminals: [`open`] fails with [`SimError::Unsupported`] and
//! [`Master`] is an empty type, so that the rest of the simulator (and every crate that
//! uses it) builds unchanged.

use super::SimError;

#[cfg(unix)]
pub(super) use unix::{open, Master};

#[cfg(not(unix))]
pub(super) use other::{open, Master};

#[cfg(unix)]
mod unix {
    use std::time::Duration;

    use serialport::{SerialPort, TTYPort};

    use super::SimError;

    /// The board's side of the terminal.
    pub(in crate::sim) type Master = TTYPort;

    /// A new pseudo-terminal: its master side, with a 1 ms read timeout, and the path of
    /// its slave side. The slave is closed again: a host opening and closing it is what
    /// the board sees (a read on the master reports a hang-up while no host has it).
    pub(in crate::sim) fn open() -> Result<(Master, String), SimError> {
        let pty_err = |e: serialport::Error| SimError::Pty {
            message: e.to_string(),
        };
        let (mut master, slave) = TTYPort::pair().map_err(pty_err)?;
        let path = slave.name().ok_or(SimError::Pty {
            message: "the pseudo-terminal has no name".into(),
        })?;
        drop(slave);
        master.set_timeout(Duration::from_millis(1)).map_err(pty_err)?;
        Ok((master, path))
    }
}

#[cfg(not(unix))]
mod other {
    use std::io::{self, Read, Write};

    use super::SimError;

    /// No pseudo-terminal exists on this system: a type with no values.
    #[derive(Debug)]
    pub(in crate::sim) enum Master {}

    impl Read for Master {
        fn read(&mut self, _: &mut [u8]) -> io::Result<usize> {
            match *self {}
        }
    }

    impl Write for Master {
        fn write(&mut self, _: &[u8]) -> io::Result<usize> {
            match *self {}
        }

        fn flush(&mut self) -> io::Result<()> {
            match *self {}
        }
    }

    /// Always [`SimError::Unsupported`].
    pub(in crate::sim) fn open() -> Result<(Master, String), SimError> {
        Err(SimError::Unsupported)
    }
}

#[cfg(test)]
mod tests {
    #[cfg(not(unix))]
    #[test]
    fn open_is_a_clear_error_without_ptys() {
        assert_eq!(super::open().unwrap_err(), super::SimError::Unsupported);
    }

    #[cfg(unix)]
    #[test]
    fn open_gives_a_path_a_host_can_open() {
        let (_master, path) = super::open().unwrap();
        assert!(std::path::Path::new(&path).exists(), "{path}");
    }
}
