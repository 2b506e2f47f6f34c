//! Host to board: the one-byte commands of the D.9 firmware.

use std::fmt;
use std::io::{self, Write};

/// One of the three tendons (and servos, and encoders) of a section.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Tendon {
    /// Tendon 1: servo on pin 3, encoder on pin 2 (INT0); keys `z` / `a`.
    T1,
    /// Tendon 2: servo on pin 5, encoder on pin 4; keys `x` / `s`.
    T2,
    /// Tendon 3: servo on pin 6, encoder on pin 7; keys `c` / `d`.
    T3,
}

impl Tendon {
    /// The three tendons in order.
    pub const ALL: [Tendon; 3] = [Tendon::T1, Tendon::T2, Tendon::T3];

    /// 0-based index (the column of the count line).
    pub const fn index(self) -> usize {
        match self {
            Tendon::T1 => 0,
            Tendon::T2 => 1,
            Tendon::T3 => 2,
        }
    }

    /// The tendon of a 0-based index, if it is 0, 1 or 2.
    pub const fn from_index(i: usize) -> Option<Tendon> {
        match i {
            0 => Some(Tendon::T1),
            1 => Some(Tendon::T2),
            2 => Some(Tendon::T3),
            _ => None,
        }
    }
}

impl fmt::Display for Tendon {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "tendon {}", self.index() + 1)
    }
}

/// Which way a servo turns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// Wind the tendon in: it shortens. The positive direction of positions (encoder
    /// counts are positive while a tendon shortens, as in the thesis' data).
    Wind,
    /// Unwind the tendon: it lengthens. The negative direction.
    Unwind,
}

impl Direction {
    /// +1 for [`Direction::Wind`], -1 for [`Direction::Unwind`].
    pub const fn sign(self) -> i64 {
        match self {
            Direction::Wind => 1,
            Direction::Unwind => -1,
        }
    }

    /// The direction that moves a position by `delta` (None for 0).
    pub const fn toward(delta: i64) -> Option<Direction> {
        if delta > 0 {
            Some(Direction::Wind)
        } else if delta < 0 {
            Some(Direction::Unwind)
        } else {
            None
        }
    }

    /// The other direction.
    pub const fn reverse(self) -> Direction {
        match self {
            Direction::Wind => Direction::Unwind,
            Direction::Unwind => Direction::Wind,
        }
    }
}

/// A command of the D.9 firmware: one byte each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Command {
    /// Run one servo for one move (`delay(servotime)`, 200 ms), then stop it.
    Move {
        /// Which servo.
        tendon: Tendon,
        /// Which way.
        direction: Direction,
    },
    /// `7`: stop all servos and set the three counters to zero.
    Reset,
}

impl Command {
    /// Wind (shorten) `tendon` for one move.
    pub const fn wind(tendon: Tendon) -> Command {
        Command::Move {
            tendon,
            direction: Direction::Wind,
        }
    }

    /// Unwind (lengthen) `tendon` for one move.
    pub const fn unwind(tendon: Tendon) -> Command {
        Command::Move {
            tendon,
            direction: Direction::Unwind,
        }
    }

    /// The byte the firmware expects.
    pub const fn byte(self) -> u8 {
        match self {
            Command::Move {
                tendon: Tendon::T1,
                direction: Direction::Wind,
            } => b'z',
            Command::Move {
                tendon: Tendon::T2,
                direction: Direction::Wind,
            } => b'x',
            Command::Move {
                tendon: Tendon::T3,
                direction: Direction::Wind,
            } => b'c',
            Command::Move {
                tendon: Tendon::T1,
                direction: Direction::Unwind,
            } => b'a',
            Command::Move {
                tendon: Tendon::T2,
                direction: Direction::Unwind,
            } => b's',
            Command::Move {
                tendon: Tendon::T3,
                direction: Direction::Unwind,
            } => b'd',
            Command::Reset => b'7',
        }
    }

    /// The command a byte means to the firmware, if any (the firmware ignores the rest).
    pub const fn from_byte(byte: u8) -> Option<Command> {
        Some(match byte {
            b'z' => Command::wind(Tendon::T1),
            b'x' => Command::wind(Tendon::T2),
            b'c' => Command::wind(Tendon::T3),
            b'a' => Command::unwind(Tendon::T1),
            b's' => Command::unwind(Tendon::T2),
            b'd' => Command::unwind(Tendon::T3),
            b'7' => Command::Reset,
            _ => return None,
        })
    }

    /// Parses a string of command bytes such as `zz7`. Every byte must be a command:
    /// a typo is an error, not a byte the firmware would silently ignore.
    pub fn parse(bytes: &[u8]) -> Result<Vec<Command>, UnknownCommand> {
        bytes
            .iter()
            .enumerate()
            .map(|(index, &byte)| Command::from_byte(byte).ok_or(UnknownCommand { byte, index }))
            .collect()
    }

    /// Writes the command byte.
    pub fn write_to<W: Write + ?Sized>(self, w: &mut W) -> io::Result<()> {
        w.write_all(&[self.byte()])
    }

    /// The tendon a move drives (None for [`Command::Reset`]).
    pub const fn tendon(self) -> Option<Tendon> {
        match self {
            Command::Move { tendon, .. } => Some(tendon),
            Command::Reset => None,
        }
    }
}

impl fmt::Display for Command {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Command::Move {
                tendon,
                direction: Direction::Wind,
            } => write!(f, "wind {tendon} ('{}')", self.byte() as char),
            Command::Move {
                tendon,
                direction: Direction::Unwind,
            } => {
                write!(f, "unwind {tendon} ('{}')", self.byte() as char)
            }
            Command::Reset => f.write_str("stop and reset the counters ('7')"),
        }
    }
}

/// A byte that is not a firmware command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error(
    "byte {shown} at position {index} is not a firmware command: the commands are z x c (wind tendon 1 2 3), \
     a s d (unwind), 7 (stop and zero the counters)",
    shown = EscapedByte(*byte)
)]
pub struct UnknownCommand {
    /// The byte.
    pub byte: u8,
    /// Its 0-based position in the input.
    pub index: usize,
}

struct EscapedByte(u8);

impl fmt::Display for EscapedByte {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "'{}'", self.0.escape_ascii())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn command_bytes_round_trip_and_match_the_listing() {
        let expected = [
            (b'z', Command::wind(Tendon::T1)),
            (b'x', Command::wind(Tendon::T2)),
            (b'c', Command::wind(Tendon::T3)),
            (b'a', Command::unwind(Tendon::T1)),
            (b's', Command::unwind(Tendon::T2)),
            (b'd', Command::unwind(Tendon::T3)),
            (b'7', Command::Reset),
        ];
        for (b, c) in expected {
            assert_eq!(c.byte(), b);
            assert_eq!(Command::from_byte(b), Some(c));
        }
        let valid: Vec<u8> = expected.iter().map(|e| e.0).collect();
        for b in 0..=255u8 {
            assert_eq!(Command::from_byte(b).is_some(), valid.contains(&b), "byte {b}");
        }
        assert_eq!(Direction::Wind.sign(), 1);
        assert_eq!(Direction::Unwind.sign(), -1);
    }

    #[test]
    fn parse_commands_rejects_typos() {
        assert_eq!(
            Command::parse(b"zz7").unwrap(),
            vec![
                Command::wind(Tendon::T1),
                Command::wind(Tendon::T1),
                Command::Reset
            ]
        );
        let e = Command::parse(b"zq").unwrap_err();
        assert_eq!(e, UnknownCommand { byte: b'q', index: 1 });
        assert!(e.to_string().contains("'q' at position 1"), "{e}");
        let mut v = Vec::new();
        Command::unwind(Tendon::T3).write_to(&mut v).unwrap();
        assert_eq!(v, b"d");
    }
}
