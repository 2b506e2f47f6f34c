//! What a wait for the boards to come to rest reports when it gives up: which board was
//! still moving, which tendon's counter changed and by how much, how long it waited.
//!
//! [`Robot::settle`](super::Robot::settle) (and so [`Robot::close`](super::Robot::close))
//! waits for every board it moved to be at rest before the session is saved, so that the
//! next program does not see the coast of this one as pulses "with no move in flight". It
//! gives up after [`Options::settle_timeout_s`](super::Options::settle_timeout_s) (an
//! encoder that chatters for ever must not hang the program) and then returns a
//! [`SettleTimeout`]; a reset of a board still moving is refused with
//! [`Error::NotAtRest`](super::Error::NotAtRest).

use std::fmt;

use serde::Serialize;

/// One board that was not at rest when a wait for rest gave up.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct NotAtRest {
    /// Board index (0 = base).
    pub board: usize,
    /// Its port.
    pub port: String,
    /// How much each tendon's counter changed during the wait (counts: the sum of the
    /// changes from line to line, so a chattering encoder's pairs of edges add up).
    pub counts_changed: [u64; 3],
    /// How long the wait lasted (s of the driver's clock).
    pub waited_s: f64,
    /// How long before the wait gave up a counter last changed (s).
    pub still_s: f64,
    /// Lines received since a counter last changed (or a move was sent).
    pub still_lines: u64,
    /// Lines with no change a board must send to count as at rest
    /// ([`Options::settle_lines`](super::Options::settle_lines); 0 on cable-fw, whose
    /// board says itself whether a tendon moves).
    pub lines_needed: u64,
    /// A command was still in flight, or the board (cable-fw) still reported a tendon
    /// moving.
    pub moving: bool,
}

impl NotAtRest {
    /// The tendons (1-3) whose counters changed during the wait.
    pub fn changed_tendons(&self) -> Vec<usize> {
        (0..3)
            .filter(|&i| self.counts_changed[i] > 0)
            .map(|i| i + 1)
            .collect()
    }
}

impl fmt::Display for NotAtRest {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "board {} ({}) was not at rest after {:.1} s: ",
            self.board, self.port, self.waited_s
        )?;
        let changed: Vec<String> = (0..3)
            .filter(|&i| self.counts_changed[i] > 0)
            .map(|i| format!("tendon {} changed by {} count(s)", i + 1, self.counts_changed[i]))
            .collect();
        if self.moving {
            write!(f, "a move was still running")?;
            if !changed.is_empty() {
                write!(f, ", ")?;
            }
        }
        if !changed.is_empty() {
            write!(
                f,
                "{} during the wait, the last change {:.2} s before it ended",
                changed.join(", "),
                self.still_s
            )
        } else if !self.moving {
            write!(
                f,
                "no counter changed during the wait, but only {} line(s) came since the last change ({} needed): \
                 the board sends slowly or runs behind real time",
                self.still_lines, self.lines_needed
            )
        } else {
            Ok(())
        }
    }
}

/// A wait for rest ([`Robot::settle`](super::Robot::settle)) that gave up: the boards
/// still moving, base to tip (never empty).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SettleTimeout {
    /// The boards not at rest.
    pub boards: Vec<NotAtRest>,
}

impl SettleTimeout {
    /// Whether `board` was among those not at rest.
    pub fn names(&self, board: usize) -> bool {
        self.boards.iter().any(|b| b.board == board)
    }
}

impl fmt::Display for SettleTimeout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, b) in self.boards.iter().enumerate() {
            if i > 0 {
                write!(f, "; ")?;
            }
            write!(f, "{b}")?;
        }
        Ok(())
    }
}

impl std::error::Error for SettleTimeout {}

#[cfg(test)]
mod tests {
    use super::*;

    fn board(counts_changed: [u64; 3], moving: bool) -> NotAtRest {
        NotAtRest {
            board: 1,
            port: "/dev/pts/7".into(),
            counts_changed,
            waited_s: 15.0,
            still_s: 0.013,
            still_lines: 3,
            lines_needed: 40,
            moving,
        }
    }

    #[test]
    fn messages_name_the_board_the_tendon_and_the_counts() {
        let b = board([0, 0, 42], false);
        assert_eq!(b.changed_tendons(), vec![3]);
        assert_eq!(
            b.to_string(),
            "board 1 (/dev/pts/7) was not at rest after 15.0 s: tendon 3 changed by 42 count(s) during the \
             wait, the last change 0.01 s before it ended"
        );
        let slow = board([0; 3], false).to_string();
        assert!(
            slow.contains("only 3 line(s) came since the last change (40 needed)"),
            "{slow}"
        );
        let moving = board([0; 3], true).to_string();
        assert!(moving.ends_with("a move was still running"), "{moving}");
        let t = SettleTimeout {
            boards: vec![
                board([1, 0, 0], false),
                NotAtRest {
                    board: 2,
                    ..board([0, 2, 0], true)
                },
            ],
        };
        assert!(t.names(2) && t.names(1) && !t.names(0));
        assert!(t.to_string().contains(
            "; board 2 (/dev/pts/7) was not at rest after 15.0 s: a move was still running, tendon 2"
        ));
    }
}
