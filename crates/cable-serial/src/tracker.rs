//! Signed tendon positions from counters that cannot tell direction.
//!
//! The firmware's counters add one on every edge of an encoder, whichever way the tendon
//! moves, and go down only when they are zeroed ('7', or the board's reset when a host
//! opens the port). A signed position exists only on the host, which knows what it
//! commanded. [`Tracker`] keeps it, in counts, wind (shortening) positive, one tracker per
//! board (three channels).
//!
//! # The rule
//!
//! Each accepted sample is compared with the previous one (the *baseline*); the change of
//! each counter, taken modulo 2^16 (so 32767 -> -32768 is one count, the int16 wrap), is
//! a number of pulses. Those pulses are *attributed* by the time `t` the host received the
//! sample, using the commands sent to that channel. For a move sent at `t0`:
//!
//! * `t < t0 + pre_move`: the sample was printed before the board started the move (the
//!   firmware reads a command only between two lines, and what it had already queued, at
//!   most 64 bytes, drains within about 70 ms). Pulses here belong to the channel's
//!   previous command, if its window is still open.
//! * from `t0 + pre_move` until `t0 + move + coast_grace`, or until `coast_lines` lines
//!   after the first line received at or after `t0 + move`, whichever is later: the
//!   move's window. Pulses count in the move's direction. This includes the first line
//!   after the move (the firmware prints nothing during its 200 ms `delay`) and the
//!   servo's coasting after it stops. The count of lines keeps the window right when the
//!   host reads late (a busy machine), as lines arrive in order whatever the delay.
//! * later, or with no command at all: the pulses are **unattributed**. They do not change
//!   the position and are reported as [`TrackEvent::Unattributed`] (an encoder jittering
//!   on an edge at rest, a tendon moved by hand, a command sent by someone else).
//!
//! Defaults ([`TrackerConfig::default`]): `move` 0.2 s (the firmware's `servotime`),
//! `pre_move` 0.15 s, `coast_grace` 0.4 s, `coast_lines` 40 (coasting lasts about 0.15
//! s: 18 short lines, 7 long ones).
//!
//! Two pulses in opposite directions on one channel cannot be told apart within one
//! line, so the driver does not reverse a channel until its previous move has stopped
//! coasting ([`crate::driver::Options::reversal_settle_s`]).
//!
//! # Jumps, decreases and resets
//!
//! * A change larger than `max_step` is not a plausible number of pulses for one line
//!   period. Torn reads are filtered out before the tracker by the
//!   [`Decoder`](crate::protocol::Decoder); a jump that survives it is reported as
//!   [`TrackEvent::UnexpectedJump`] and the baseline moves without changing the position.
//! * A decrease (negative change modulo 2^16) is never pulses. If the host announced a
//!   reset ([`Tracker::expect_reset`], after sending '7'), the first sample within
//!   `reset_window` (1 s, or 40 lines, whichever ends later) in which every counter is small (0 ..= `max_step`) and at least one
//!   went down (or all are zero) is the reset: the baseline is re-zeroed, the counts since
//!   the reset are attributed as above, and the positions are either re-zeroed
//!   ([`ResetMode::Rezero`], a user's explicit reset) or carried across
//!   ([`ResetMode::Carry`]). Any other decrease is reported as
//!   [`TrackEvent::UnexpectedDecrease`] and the baseline moves without changing the
//!   position: it is never mixed into the position silently.
//! * The first sample sets the baseline. With [`Start::Resume`] (a saved session), a
//!   first sample at or slightly above the saved counters (every counter 0 ..=
//!   `max_step` above, modulo 2^16) is the same board, perhaps still moving: the saved
//!   positions continue, with the saved counters as the baseline, so the difference is
//!   pulses (unattributed, as no move of this program caused them). A reset is counters
//!   that went down or restarted near zero: any other first sample means the board
//!   restarted its counters (an Uno resets when a host opens its port), and the saved
//!   positions are carried as offsets. [`TrackEvent::Started`] says
//!   which. Lines buffered before the port opened can arrive before that reset shows:
//!   [`Tracker::expect_open_reset`] takes the reset that follows them as expected (carry),
//!   and then reports [`Resumed::CarriedAsOffsets`] again.

use crate::protocol::{Command, Direction, DEFAULT_MAX_STEP};
use cable_core::model::MAX_ABS_COUNT;

/// Timing and plausibility settings of a [`Tracker`] (seconds, counts).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerConfig {
    /// Length of one firmware move (s): `servotime` = 200 ms.
    pub move_s: f64,
    /// After sending a move, samples received earlier than this (s) were printed before
    /// the move began.
    pub pre_move_s: f64,
    /// How long after the end of a move (s) its coasting pulses are still attributed to it.
    pub coast_grace_s: f64,
    /// How many lines after the first line that followed a move its coasting pulses are
    /// still attributed to it (whichever of this and `coast_grace_s` ends later).
    pub coast_lines: u32,
    /// The largest plausible change of a counter between two lines (counts).
    pub max_step: u16,
    /// How long after [`Tracker::expect_reset`] (s) a reset may show in the stream...
    pub reset_window_s: f64,
    /// ...or within how many lines after it, whichever ends later (the firmware reads
    /// the '7' at most a few lines after it arrives).
    pub reset_window_lines: u32,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            move_s: 0.2,
            pre_move_s: 0.15,
            coast_grace_s: 0.4,
            coast_lines: 40,
            max_step: DEFAULT_MAX_STEP,
            reset_window_s: 1.0,
            reset_window_lines: 40,
        }
    }
}

/// What happens to the positions at a reset the host asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ResetMode {
    /// Positions become zero: the current shape is the new origin (a user's reset).
    Rezero,
    /// Positions are kept: only the counters' baseline restarts.
    Carry,
}

/// How a tracker starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Start {
    /// Positions start at zero.
    Fresh,
    /// Continue a saved session: the last raw counters and positions.
    Resume {
        /// The counters last received.
        counts: [i16; 3],
        /// The positions then (counts).
        position: [i64; 3],
    },
}

/// How the first sample was taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resumed {
    /// No saved session: positions start at zero.
    Fresh,
    /// The board still had the saved counters: positions continue.
    Continued,
    /// The board's counters restarted (it reset when the port was opened): the saved
    /// positions are carried across as offsets.
    CarriedAsOffsets {
        /// The saved counters.
        saved_counts: [i16; 3],
        /// The first counters received.
        first_counts: [i16; 3],
    },
}

/// Something the tracker noticed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum TrackEvent {
    /// The first sample was taken (see [`Resumed`]).
    Started(Resumed),
    /// Pulses outside every command window: not added to the position.
    Unattributed {
        /// 0-based channel.
        channel: u8,
        /// How many.
        pulses: u32,
    },
    /// The announced reset showed in the stream.
    ResetObserved(ResetMode),
    /// Adding these pulses would take the position beyond
    /// [`MAX_ABS_COUNT`] counts (or overflow): they are
    /// not added, the position is kept.
    PositionOutOfRange {
        /// 0-based channel.
        channel: u8,
        /// The position kept (counts).
        position: i64,
        /// The signed pulses refused.
        pulses: i64,
    },
    /// The announced reset did not show within the window (all counters may already
    /// have been near zero); the baseline was left as it was.
    ResetNotObserved,
    /// A counter went down without a reset being expected: not a wrap, not a reset the
    /// host sent. The position is kept; the baseline moves.
    UnexpectedDecrease {
        /// 0-based channel.
        channel: u8,
        /// Previous value.
        from: i16,
        /// New value.
        to: i16,
    },
    /// A counter rose by more than one line period allows, on two consecutive lines. The
    /// position is kept; the baseline moves.
    UnexpectedJump {
        /// 0-based channel.
        channel: u8,
        /// Previous value.
        from: i16,
        /// New value.
        to: i16,
    },
}

/// One command on a channel: when it was sent and which way.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Stroke {
    t0: f64,
    sign: i64,
    /// The tracker's line number of the first line received at or after `t0 + move`.
    end_line: Option<u64>,
}

const HISTORY: usize = 4;

#[derive(Debug, Clone, Copy, PartialEq)]
struct PendingReset {
    t0: f64,
    mode: ResetMode,
    /// The reset an Uno does when its port is opened.
    at_open: bool,
    /// The tracker's line count when it was announced.
    lines0: u64,
}

/// Signed positions of one board's three tendons. See the [module documentation](self).
#[derive(Debug, Clone)]
pub struct Tracker {
    config: TrackerConfig,
    start: Start,
    baseline: Option<[i16; 3]>,
    position: [i64; 3],
    /// Newest first.
    history: [[Option<Stroke>; HISTORY]; 3],
    reset: Option<PendingReset>,
    unattributed: [u64; 3],
    lines: u64,
}

impl Tracker {
    /// A tracker; nothing is known until the first sample.
    pub fn new(config: TrackerConfig, start: Start) -> Self {
        let position = match start {
            Start::Fresh => [0; 3],
            Start::Resume { position, .. } => position,
        };
        Self {
            config,
            start,
            baseline: None,
            position,
            history: [[None; HISTORY]; 3],
            reset: None,
            unattributed: [0; 3],
            lines: 0,
        }
    }

    /// The settings.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// Signed positions (counts, wind positive).
    pub fn position(&self) -> [i64; 3] {
        self.position
    }

    /// The counters of the last accepted sample.
    pub fn baseline(&self) -> Option<[i16; 3]> {
        self.baseline
    }

    /// Pulses seen outside every command window, per channel, since the start.
    pub fn unattributed(&self) -> [u64; 3] {
        self.unattributed
    }

    /// Whether an announced reset has not shown yet.
    pub fn reset_pending(&self) -> bool {
        self.reset.is_some()
    }

    /// Sets the positions (the host decides the origin), keeping the baseline.
    pub fn set_position(&mut self, position: [i64; 3]) {
        self.position = position;
    }

    /// Tells the tracker that `command` was sent at time `t` (s). A reset is announced as
    /// [`ResetMode::Carry`]; use [`Tracker::expect_reset`] to choose.
    pub fn command_sent(&mut self, t: f64, command: Command) {
        match command {
            Command::Move { tendon, direction } => self.move_sent(t, tendon.index(), direction),
            Command::Reset => self.expect_reset(t, ResetMode::Carry),
        }
    }

    fn move_sent(&mut self, t: f64, channel: usize, direction: Direction) {
        let h = &mut self.history[channel];
        h.rotate_right(1);
        h[0] = Some(Stroke {
            t0: t,
            sign: direction.sign(),
            end_line: None,
        });
    }

    /// Announces that '7' was sent at `t` (s), and what to do with the positions.
    pub fn expect_reset(&mut self, t: f64, mode: ResetMode) {
        self.reset = Some(PendingReset {
            t0: t,
            mode,
            at_open: false,
            lines0: self.lines,
        });
    }

    /// Announces that the port was opened at `t` (s), so the board may reset (an Uno
    /// does): lines that arrive first may be from before the reset. If the first sample
    /// is not already small (every counter in 0 ..= `max_step`), a reset within
    /// `reset_window` is expected and carries the positions across; a board that does
    /// not reset just ends the expectation, silently, when the window passes.
    pub fn expect_open_reset(&mut self, t: f64) {
        self.reset = Some(PendingReset {
            t0: t,
            mode: ResetMode::Carry,
            at_open: true,
            lines0: self.lines,
        });
    }

    /// Whether the reset that may follow opening the port is still expected.
    pub fn open_reset_pending(&self) -> bool {
        self.reset.is_some_and(|r| r.at_open)
    }

    fn small(&self, counts: [i16; 3]) -> bool {
        counts
            .iter()
            .all(|&c| (0..=i32::from(self.config.max_step)).contains(&i32::from(c)))
    }

    /// The sign (+1 wind, -1 unwind) pulses on `channel` received at `t` are attributed
    /// to, or None when they are unattributed.
    pub fn attribution(&self, channel: usize, t: f64) -> Option<i64> {
        let c = &self.config;
        let stroke = self
            .history
            .get(channel)?
            .iter()
            .flatten()
            .find(|s| t >= s.t0 + c.pre_move_s)?;
        let in_time = t < stroke.t0 + c.move_s + c.coast_grace_s;
        let in_lines = stroke
            .end_line
            .is_none_or(|e| self.lines - e <= u64::from(c.coast_lines));
        (in_time || in_lines).then_some(stroke.sign)
    }

    fn add_pulses(&mut self, channel: usize, t: f64, pulses: u32, emit: &mut impl FnMut(TrackEvent)) {
        if pulses == 0 {
            return;
        }
        match self.attribution(channel, t) {
            Some(sign) => {
                let step = sign * i64::from(pulses);
                match self.position[channel].checked_add(step) {
                    Some(p) if p.abs() <= MAX_ABS_COUNT => self.position[channel] = p,
                    _ => emit(TrackEvent::PositionOutOfRange {
                        channel: channel as u8,
                        position: self.position[channel],
                        pulses: step,
                    }),
                }
            }
            None => {
                self.unattributed[channel] = self.unattributed[channel].saturating_add(u64::from(pulses));
                emit(TrackEvent::Unattributed {
                    channel: channel as u8,
                    pulses,
                });
            }
        }
    }

    /// Takes a sample received at `t` (s) and returns the positions after it.
    pub fn observe(&mut self, t: f64, counts: [i16; 3], mut emit: impl FnMut(TrackEvent)) -> [i64; 3] {
        self.lines += 1;
        let move_s = self.config.move_s;
        for s in self.history.iter_mut().flatten().flatten() {
            if s.end_line.is_none() && t >= s.t0 + move_s {
                s.end_line = Some(self.lines);
            }
        }
        if let Some(r) = self.reset {
            let lines = self.lines - r.lines0;
            if t > r.t0 + self.config.reset_window_s && lines > u64::from(self.config.reset_window_lines) {
                self.reset = None;
                if !r.at_open {
                    emit(TrackEvent::ResetNotObserved);
                }
            }
        }
        let Some(base) = self.baseline else {
            let resumed = match self.start {
                Start::Fresh => Resumed::Fresh,
                Start::Resume { counts: saved, .. } if self.continues(saved, counts) => {
                    // The same board, perhaps still moving: the pulses since the save
                    // are pulses, never a reset.
                    self.baseline = Some(saved);
                    emit(TrackEvent::Started(Resumed::Continued));
                    if saved == counts {
                        return self.position;
                    }
                    return self.observe_from(saved, t, counts, &mut emit);
                }
                Start::Resume { counts: saved, .. } => Resumed::CarriedAsOffsets {
                    saved_counts: saved,
                    first_counts: counts,
                },
            };
            self.baseline = Some(counts);
            if self.open_reset_pending() && self.small(counts) {
                // Already after the reset (or a board that starts near zero).
                self.reset = None;
            }
            emit(TrackEvent::Started(resumed));
            return self.position;
        };
        self.observe_from(base, t, counts, &mut emit)
    }

    /// Whether `first` continues `saved`: every counter at or at most `max_step` above
    /// its saved value (modulo 2^16). A reset is counters that went down or restarted
    /// near zero; a board still coasting when the last program saved shows slightly
    /// more.
    fn continues(&self, saved: [i16; 3], first: [i16; 3]) -> bool {
        let max = i32::from(self.config.max_step);
        (0..3).all(|i| (0..=max).contains(&i32::from(first[i].wrapping_sub(saved[i]))))
    }

    fn observe_from(
        &mut self,
        base: [i16; 3],
        t: f64,
        counts: [i16; 3],
        mut emit: impl FnMut(TrackEvent),
    ) -> [i64; 3] {
        let max = self.config.max_step;
        let delta = [0, 1, 2].map(|i| counts[i].wrapping_sub(base[i]));
        if let Some(r) = self.reset {
            let small = self.small(counts);
            let continues = delta.iter().all(|&d| (0..=max as i32).contains(&i32::from(d)));
            let zero = counts == [0; 3];
            if small && (zero || !continues) {
                self.reset = None;
                self.baseline = Some(counts);
                if r.mode == ResetMode::Rezero {
                    self.position = [0; 3];
                }
                for (i, &c) in counts.iter().enumerate() {
                    self.add_pulses(i, t, c as u32, &mut emit);
                }
                emit(TrackEvent::ResetObserved(r.mode));
                if let (
                    true,
                    Start::Resume {
                        counts: saved_counts, ..
                    },
                ) = (r.at_open, self.start)
                {
                    // The first lines were from before the board's reset on open.
                    emit(TrackEvent::Started(Resumed::CarriedAsOffsets {
                        saved_counts,
                        first_counts: counts,
                    }));
                }
                return self.position;
            }
        }
        for (i, &d) in delta.iter().enumerate() {
            if d > 0 && d.unsigned_abs() <= max {
                self.add_pulses(i, t, u32::from(d.unsigned_abs()), &mut emit);
            } else if d < 0 {
                emit(TrackEvent::UnexpectedDecrease {
                    channel: i as u8,
                    from: base[i],
                    to: counts[i],
                });
            } else if d > 0 {
                emit(TrackEvent::UnexpectedJump {
                    channel: i as u8,
                    from: base[i],
                    to: counts[i],
                });
            }
        }
        self.baseline = Some(counts);
        self.position
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::Tendon;

    fn run(tr: &mut Tracker, t: f64, counts: [i16; 3]) -> ([i64; 3], Vec<TrackEvent>) {
        let mut ev = Vec::new();
        let p = tr.observe(t, counts, |e| ev.push(e));
        (p, ev)
    }

    fn fresh() -> Tracker {
        let mut tr = Tracker::new(TrackerConfig::default(), Start::Fresh);
        let (p, ev) = run(&mut tr, 0.0, [0, 0, 0]);
        assert_eq!(p, [0; 3]);
        assert_eq!(ev, vec![TrackEvent::Started(Resumed::Fresh)]);
        tr
    }

    #[test]
    fn wind_and_unwind_sign_the_pulses() {
        let mut tr = fresh();
        tr.command_sent(1.0, Command::wind(Tendon::T1));
        // Pre-move lines: nothing new.
        assert_eq!(run(&mut tr, 1.05, [0, 0, 0]).0, [0, 0, 0]);
        // First line after the move.
        assert_eq!(run(&mut tr, 1.21, [20, 0, 0]).0, [20, 0, 0]);
        // Coasting within the grace.
        assert_eq!(run(&mut tr, 1.3, [22, 0, 0]).0, [22, 0, 0]);
        tr.command_sent(2.0, Command::unwind(Tendon::T1));
        let (p, ev) = run(&mut tr, 2.21, [40, 0, 0]);
        assert_eq!(p, [4, 0, 0]);
        assert!(ev.is_empty());
    }

    /// Issue 12, item 9: a position at the limit (or at i64::MAX, which only a corrupt
    /// resume could give) plus one wind does not wrap: the pulses are refused with an
    /// event and the position is kept; below the limit they are added.
    #[test]
    fn positions_never_wrap_nor_pass_the_limit() {
        let cases = [
            (i64::MAX, Tendon::T1, 5),
            (MAX_ABS_COUNT - 2, Tendon::T1, 5),
            (i64::MIN, Tendon::T2, -5),
            (-MAX_ABS_COUNT + 2, Tendon::T2, -5),
        ];
        for (start, tendon, pulses) in cases {
            let ch = tendon as usize;
            let mut position = [0; 3];
            position[ch] = start;
            let resume = Start::Resume {
                counts: [0; 3],
                position,
            };
            let mut tr = Tracker::new(TrackerConfig::default(), resume);
            run(&mut tr, 0.0, [0, 0, 0]);
            let towards = if pulses > 0 {
                Command::wind(tendon)
            } else {
                Command::unwind(tendon)
            };
            tr.command_sent(1.0, towards);
            let mut counts = [0; 3];
            counts[ch] = 5;
            let (p, ev) = run(&mut tr, 1.21, counts);
            assert_eq!(p, position, "start {start}");
            assert_eq!(
                ev,
                vec![TrackEvent::PositionOutOfRange {
                    channel: ch as u8,
                    position: start,
                    pulses
                }]
            );
            // back the other way: added when that is inside the limit
            let back = if pulses > 0 {
                Command::unwind(tendon)
            } else {
                Command::wind(tendon)
            };
            tr.command_sent(2.0, back);
            counts[ch] = 9;
            let (p, _) = run(&mut tr, 2.21, counts);
            let inside = start.unsigned_abs() <= MAX_ABS_COUNT as u64;
            let expect = if inside { start - pulses / 5 * 4 } else { start };
            assert_eq!(p[ch], expect, "start {start}");
        }
    }

    #[test]
    fn pre_move_pulses_belong_to_the_previous_command() {
        let mut tr = fresh();
        tr.command_sent(1.0, Command::wind(Tendon::T2));
        run(&mut tr, 1.21, [0, 20, 0]);
        // Reversal sent at 1.25 while the last wind still coasts: lines received before
        // 1.25 + pre_move still belong to the wind.
        tr.command_sent(1.25, Command::unwind(Tendon::T2));
        assert_eq!(run(&mut tr, 1.30, [0, 22, 0]).0, [0, 22, 0]);
        assert_eq!(run(&mut tr, 1.46, [0, 40, 0]).0, [0, 4, 0]);
    }

    #[test]
    fn coasting_after_the_grace_is_unattributed() {
        let mut tr = fresh();
        tr.command_sent(1.0, Command::wind(Tendon::T3));
        run(&mut tr, 1.21, [0, 0, 20]);
        // Past the time grace, but within 40 lines of the move's end: still the move's.
        let (p, _) = run(&mut tr, 1.0 + 0.2 + 0.4 + 0.01, [0, 0, 21]);
        assert_eq!(p, [0, 0, 21]);
        for k in 0..40 {
            run(&mut tr, 1.7 + 0.01 * k as f64, [0, 0, 21]);
        }
        let (p, ev) = run(&mut tr, 2.2, [0, 0, 22]);
        assert_eq!(p, [0, 0, 21]);
        assert_eq!(
            ev,
            vec![TrackEvent::Unattributed {
                channel: 2,
                pulses: 1
            }]
        );
        // Pulses with no command ever sent are unattributed too.
        let (p, ev) = run(&mut tr, 5.0, [2, 0, 22]);
        assert_eq!(p, [0, 0, 21]);
        assert_eq!(
            ev,
            vec![TrackEvent::Unattributed {
                channel: 0,
                pulses: 2
            }]
        );
        assert_eq!(tr.unattributed(), [2, 0, 1]);

        // Many lines within the time grace: still the move's.
        let mut tr = fresh();
        tr.command_sent(1.0, Command::wind(Tendon::T1));
        for k in 0..100 {
            run(&mut tr, 1.2 + 0.001 * k as f64, [20, 0, 0]);
        }
        assert_eq!(run(&mut tr, 1.35, [21, 0, 0]).0, [21, 0, 0]);
    }

    #[test]
    fn unwraps_int16() {
        let mut tr = Tracker::new(TrackerConfig::default(), Start::Fresh);
        run(&mut tr, 0.0, [32760, 0, 0]);
        tr.command_sent(1.0, Command::wind(Tendon::T1));
        let (p, ev) = run(&mut tr, 1.21, [-32766, 0, 0]);
        assert_eq!(p, [10, 0, 0]);
        assert!(ev.is_empty());
        tr.command_sent(2.0, Command::unwind(Tendon::T1));
        assert_eq!(run(&mut tr, 2.21, [-32750, 0, 0]).0, [-6, 0, 0]);
    }

    #[test]
    fn expected_reset_rezeroes_or_carries() {
        for (mode, want) in [(ResetMode::Rezero, [2, 0, 0]), (ResetMode::Carry, [62, 30, 0])] {
            let mut tr = fresh();
            tr.command_sent(1.0, Command::wind(Tendon::T1));
            run(&mut tr, 1.21, [60, 0, 0]);
            tr.command_sent(2.0, Command::wind(Tendon::T2));
            run(&mut tr, 2.21, [60, 30, 0]);
            tr.command_sent(2.3, Command::wind(Tendon::T1));
            tr.expect_reset(2.3, mode);
            // Lines printed before the board read the '7' still show the old counters.
            let (_, ev) = run(&mut tr, 2.31, [60, 30, 0]);
            assert!(ev.is_empty());
            assert!(tr.reset_pending());
            // Then zeros plus pulses since the reset (the pending wind of T1).
            let (p, ev) = run(&mut tr, 2.51, [2, 0, 0]);
            assert_eq!(ev, vec![TrackEvent::ResetObserved(mode)]);
            assert_eq!(p, want, "{mode:?}");
            assert!(!tr.reset_pending());
        }
    }

    #[test]
    fn reset_that_never_shows_is_reported() {
        let mut tr = fresh();
        tr.expect_reset(1.0, ResetMode::Carry);
        let (_, ev) = run(&mut tr, 1.5, [1, 0, 0]);
        assert_eq!(
            ev,
            vec![TrackEvent::Unattributed {
                channel: 0,
                pulses: 1
            }]
        );
        // Late, but not yet 40 lines later: still expected.
        assert!(run(&mut tr, 2.5, [1, 0, 0]).1.is_empty());
        let mut events = Vec::new();
        for k in 0..40 {
            events.extend(run(&mut tr, 2.6 + 0.01 * k as f64, [1, 0, 0]).1);
        }
        assert_eq!(events, vec![TrackEvent::ResetNotObserved]);
    }

    #[test]
    fn unexpected_decrease_is_reported_not_mixed() {
        let mut tr = fresh();
        tr.command_sent(1.0, Command::wind(Tendon::T1));
        run(&mut tr, 1.21, [50, 0, 0]);
        // Within the command window, a decrease is still not pulses.
        let (p, ev) = run(&mut tr, 1.3, [45, 0, 0]);
        assert_eq!(p, [50, 0, 0]);
        assert_eq!(
            ev,
            vec![TrackEvent::UnexpectedDecrease {
                channel: 0,
                from: 50,
                to: 45
            }]
        );
        // The baseline moved: the next pulses count from 45.
        assert_eq!(run(&mut tr, 1.35, [47, 0, 0]).0, [52, 0, 0]);
    }

    #[test]
    fn implausible_jump_is_reported() {
        let mut tr = fresh();
        tr.command_sent(1.0, Command::wind(Tendon::T1));
        let (p, ev) = run(&mut tr, 1.21, [1000, 0, 0]);
        assert_eq!(p, [0, 0, 0]);
        assert_eq!(
            ev,
            vec![TrackEvent::UnexpectedJump {
                channel: 0,
                from: 0,
                to: 1000
            }]
        );
    }

    #[test]
    fn stale_lines_before_the_open_reset_are_carried() {
        let start = Start::Resume {
            counts: [400, 81, 23],
            position: [-20, 50, 3],
        };
        let mut tr = Tracker::new(TrackerConfig::default(), start);
        tr.expect_open_reset(0.0);
        // A line from before the reset, buffered somewhere.
        let (p, ev) = run(&mut tr, 0.01, [400, 81, 23]);
        assert_eq!(p, [-20, 50, 3]);
        assert_eq!(ev, vec![TrackEvent::Started(Resumed::Continued)]);
        assert!(tr.open_reset_pending());
        let (p, ev) = run(&mut tr, 0.55, [0, 0, 0]);
        assert_eq!(p, [-20, 50, 3]);
        assert_eq!(
            ev,
            vec![
                TrackEvent::ResetObserved(ResetMode::Carry),
                TrackEvent::Started(Resumed::CarriedAsOffsets {
                    saved_counts: [400, 81, 23],
                    first_counts: [0; 3]
                })
            ]
        );
        // A board that starts near zero ends the expectation at once; one that does not
        // reset ends it silently when the window passes.
        let mut tr = Tracker::new(TrackerConfig::default(), Start::Fresh);
        tr.expect_open_reset(0.0);
        run(&mut tr, 0.01, [0, 2, 0]);
        assert!(!tr.open_reset_pending());
        let mut tr = Tracker::new(TrackerConfig::default(), Start::Fresh);
        tr.expect_open_reset(0.0);
        run(&mut tr, 0.01, [500, 2, 0]);
        assert!(tr.open_reset_pending());
        for k in 0..41 {
            assert!(run(&mut tr, 1.5 + 0.01 * k as f64, [500, 2, 0]).1.is_empty());
        }
        assert!(!tr.open_reset_pending());
    }

    #[test]
    fn resume_continues_or_carries_offsets() {
        let start = Start::Resume {
            counts: [40, 0, 3],
            position: [-20, 5, 3],
        };
        let mut tr = Tracker::new(TrackerConfig::default(), start);
        let (p, ev) = run(&mut tr, 0.0, [40, 0, 3]);
        assert_eq!(p, [-20, 5, 3]);
        assert_eq!(ev, vec![TrackEvent::Started(Resumed::Continued)]);

        let mut tr = Tracker::new(TrackerConfig::default(), start);
        let (p, ev) = run(&mut tr, 0.0, [0, 0, 0]);
        assert_eq!(p, [-20, 5, 3]);
        assert_eq!(
            ev,
            vec![TrackEvent::Started(Resumed::CarriedAsOffsets {
                saved_counts: [40, 0, 3],
                first_counts: [0, 0, 0]
            })]
        );
        tr.command_sent(1.0, Command::wind(Tendon::T1));
        assert_eq!(run(&mut tr, 1.21, [20, 0, 0]).0, [0, 5, 3]);
    }

    #[test]
    fn a_first_sample_slightly_above_the_saved_counters_is_not_a_reset() {
        // The case: saved [123, 0, 0], the board (which does not reset on open)
        // coasted one more pulse after the last program saved.
        let start = Start::Resume {
            counts: [123, 0, 0],
            position: [123, 0, 0],
        };
        let mut tr = Tracker::new(TrackerConfig::default(), start);
        tr.expect_open_reset(0.0);
        let (p, ev) = run(&mut tr, 0.0, [124, 0, 0]);
        assert_eq!(p, [123, 0, 0], "no move of this program: not added");
        assert_eq!(
            ev,
            vec![
                TrackEvent::Started(Resumed::Continued),
                TrackEvent::Unattributed {
                    channel: 0,
                    pulses: 1
                }
            ]
        );
        assert_eq!(tr.baseline(), Some([124, 0, 0]));
        // The counter keeps counting from there: a wind adds its pulses.
        tr.command_sent(1.0, Command::wind(Tendon::T1));
        assert_eq!(run(&mut tr, 1.21, [129, 0, 0]).0, [128, 0, 0]);
        // Across the int16 wrap too.
        let start = Start::Resume {
            counts: [32766, 0, 0],
            position: [7, 0, 0],
        };
        let mut tr = Tracker::new(TrackerConfig::default(), start);
        let (_, ev) = run(&mut tr, 0.0, [-32767, 0, 0]);
        assert_eq!(ev[0], TrackEvent::Started(Resumed::Continued));
        // Counters that went down, or far above, are a restart.
        for first in [[122, 0, 0], [0, 0, 0], [123 + 200, 0, 0]] {
            let mut tr = Tracker::new(
                TrackerConfig::default(),
                Start::Resume {
                    counts: [123, 0, 0],
                    position: [123, 0, 0],
                },
            );
            let (p, ev) = run(&mut tr, 0.0, first);
            assert_eq!(p, [123, 0, 0]);
            assert!(
                matches!(ev[0], TrackEvent::Started(Resumed::CarriedAsOffsets { .. })),
                "{first:?}: {ev:?}"
            );
        }
    }
}
