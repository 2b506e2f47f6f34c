//! The robot: several boards, the calibration, commanding and goto.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use cable_core::nalgebra::Vector3;
use cable_core::{Coverage, Pose, MAX_SECTIONS};

use crate::clock::Clock;
use crate::protocol::cable_fw::MoveResult;
use crate::protocol::{Command, Direction, Firmware, Tendon};
use crate::session::{BoardState, SessionStore, StillMoving};
use crate::tracker::{ResetMode, Resumed, Start};
use crate::transport::{Link, SerialLink};

use super::{
    Board, BoardStats, Error, FwGotoState, GotoOptions, GotoOutcome, GotoReport, NotAtRest, Observer,
    Options, SettleTimeout, Update, DEFAULT_TOLERANCE,
};

/// A cable-fw goto whose moves all ended `ok` but whose tendons do not rest on target is
/// sent again this many times.
const FW_GOTO_RETRIES: u32 = 2;

/// The robot: one board per section, base to tip, and optionally its calibration.
///
/// Open it with [`Robot::open`] (serial ports) or [`Robot::from_links`] (any
/// [`Link`]); both return once every board has sent its first line. Then either pull
/// [`Robot::next_update`] (monitoring, recording), or call the commanding methods.
///
/// The state queries ([`Robot::counts`], [`Robot::positions`], [`Robot::tip`], ...)
/// include every line received so far, also those whose updates are still queued.
#[derive(Debug)]
pub struct Robot<L: Link = SerialLink> {
    boards: Vec<Board<L>>,
    calibration: Option<cable_core::Robot<f64>>,
    limits: Vec<[[f64; 2]; 3]>,
    options: Options,
    queue: VecDeque<Update>,
    live: Vec<[i64; 3]>,
    origin: f64,
    /// The boards the last [`Robot::settle`] found still moving (cleared by a command):
    /// the session saves say so.
    not_at_rest: Vec<NotAtRest>,
    /// Set by [`Robot::close`], after its settle and save: the drop has nothing to add.
    closed: bool,
}

impl Robot<SerialLink> {
    /// Opens one serial port per section, base to tip, and waits for every board's first
    /// line (an Uno resets when its port opens: about half a second). A board whose first
    /// line shows large counters may be about to reset: open then waits up to
    /// [`TrackerConfig::reset_window_s`](crate::tracker::TrackerConfig::reset_window_s)
    /// for it.
    pub fn open<S: AsRef<str>>(
        ports: &[S],
        calibration: Option<cable_core::Robot<f64>>,
        options: Options,
    ) -> Result<Self, Error> {
        check_sections(ports.len(), calibration.as_ref())?;
        let links = ports
            .iter()
            .map(|p| {
                let p = p.as_ref();
                SerialLink::open(p, options.read_timeout).map(|l| (p.to_string(), l))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Self::from_links(links, calibration, options)
    }
}

fn check_sections(boards: usize, calibration: Option<&cable_core::Robot<f64>>) -> Result<(), Error> {
    if boards == 0 {
        return Err(Error::NoBoards);
    }
    if let Some(c) = calibration {
        if c.len() != boards {
            return Err(Error::CalibrationMismatch {
                sections: c.len(),
                boards,
            });
        }
    }
    Ok(())
}

fn calibration_limits(c: Option<&cable_core::Robot<f64>>, boards: usize) -> Vec<[[f64; 2]; 3]> {
    let open = [[f64::NEG_INFINITY, f64::INFINITY]; 3];
    (0..boards)
        .map(|j| {
            c.and_then(|c| c.section(j))
                .and_then(|s| s.model.domain().map(|d| d.range))
                .unwrap_or(open)
        })
        .collect()
}

impl<L: Link> Robot<L> {
    /// A robot over ready links, named by their ports (base to tip). Loads saved
    /// positions from [`Options::session`] and waits for every board's first line (and
    /// its reset on open, see [`Robot::open`]).
    pub fn from_links(
        links: Vec<(String, L)>,
        calibration: Option<cable_core::Robot<f64>>,
        options: Options,
    ) -> Result<Self, Error> {
        check_sections(links.len(), calibration.as_ref())?;
        if links.len() > MAX_SECTIONS {
            return Err(Error::CalibrationMismatch {
                sections: MAX_SECTIONS,
                boards: links.len(),
            });
        }
        let limits = match &options.limits {
            Some(l) if l.len() != links.len() => {
                return Err(Error::TargetCount {
                    given: l.len(),
                    boards: links.len(),
                });
            }
            Some(l) => l.clone(),
            None => calibration_limits(calibration.as_ref(), links.len()),
        };
        let origin = options.clock.now();
        let mut boards = Vec::with_capacity(links.len());
        for (i, (port, link)) in links.into_iter().enumerate() {
            let start = match &options.session {
                Some(store) => match store.load(&port)? {
                    Some(s) => Start::Resume {
                        counts: s.counts,
                        position: s.position,
                    },
                    None => Start::Fresh,
                },
                None => Start::Fresh,
            };
            boards.push(Board::new(
                i,
                port,
                link,
                options.tracker,
                start,
                origin,
                limits[i],
            ));
        }
        let live = boards.iter().map(Board::position).collect();
        let mut robot = Self {
            boards,
            calibration,
            limits,
            options,
            queue: VecDeque::new(),
            live,
            origin,
            not_at_rest: Vec::new(),
            closed: false,
        };
        robot.wait_first_lines()?;
        Ok(robot)
    }

    fn wait_first_lines(&mut self) -> Result<(), Error> {
        let deadline = self.clock().now() + self.options.open_timeout_s;
        // The silence watchdog must not fire before the open timeout does.
        let silence = self.options.silence_timeout_s.max(self.options.open_timeout_s);
        loop {
            if let Some(e) = self.boards.iter().find_map(Board::failure) {
                return Err(e.clone());
            }
            if self.boards.iter().all(Board::is_settled) {
                return Ok(());
            }
            let now = self.clock().now();
            if now >= deadline {
                let b = self
                    .boards
                    .iter()
                    .find(|b| !b.is_settled())
                    .unwrap_or(&self.boards[0]);
                let stats = b.stats();
                if stats.samples == 0 {
                    return Err(Error::BoardSilent {
                        board: b.index(),
                        port: b.port().to_string(),
                        silent_s: self.options.open_timeout_s,
                        bytes_since_last_line: stats.bytes,
                        had_lines: false,
                    });
                }
                // valid lines came, too slowly for the check at open
                return Err(Error::OpenCheckUnfinished {
                    board: b.index(),
                    port: b.port().to_string(),
                    waited_s: self.options.open_timeout_s,
                    lines: stats.samples,
                    waiting_for: b.open_check(&self.options.tracker),
                });
            }
            self.pump_with(silence);
        }
    }

    fn clock(&self) -> &dyn Clock {
        self.options.clock.as_ref()
    }

    fn pump(&mut self) {
        self.pump_with(self.options.silence_timeout_s);
    }

    /// Reads every board once and queues what came.
    fn pump_with(&mut self, silence: f64) {
        let started = std::time::Instant::now();
        let mut got = false;
        let mut out = Vec::new();
        let clock = Arc::clone(&self.options.clock);
        for i in 0..self.boards.len() {
            got |= self.boards[i].poll(clock.as_ref(), silence, &mut out);
            for mut u in out.drain(..) {
                if let Update::Sample(r) = &mut u {
                    self.live[r.board] = r.position;
                    r.tip = self.tip_of_live();
                }
                self.queue.push_back(u);
            }
        }
        // A link that returns at once when it has nothing must not make this spin.
        if !got && started.elapsed() < std::time::Duration::from_millis(1) {
            clock.sleep(0.001);
        }
    }

    fn counts_of(&self, positions: &[[i64; 3]]) -> ([f64; 3 * MAX_SECTIONS], usize) {
        let mut c = [0.0; 3 * MAX_SECTIONS];
        for (j, p) in positions.iter().enumerate() {
            for k in 0..3 {
                c[3 * j + k] = p[k] as f64;
            }
        }
        (c, 3 * positions.len())
    }

    fn tip_of_live(&self) -> Option<[f64; 3]> {
        let cal = self.calibration.as_ref()?;
        let (c, n) = self.counts_of(&self.live);
        cal.tip(&c[..n]).ok().map(|v| [v.x, v.y, v.z])
    }

    /// The next update, waiting at most `timeout_s` (s; None when nothing came). Once
    /// the queue is empty, a board's failure (vanished, silent) is returned as the error,
    /// and again on every later call.
    pub fn next_update(&mut self, timeout_s: f64) -> Result<Option<Update>, Error> {
        let deadline = self.clock().now() + timeout_s.max(0.0);
        loop {
            if let Some(u) = self.queue.pop_front() {
                return Ok(Some(u));
            }
            if let Some(e) = self.boards.iter().find_map(Board::failure) {
                return Err(e.clone());
            }
            if self.clock().now() >= deadline {
                return Ok(None);
            }
            self.pump();
        }
    }

    /// The updates as a blocking iterator: each item waits until something arrives. It
    /// ends when the cancel flag is set (checked every 0.1 s), and after yielding an
    /// error once.
    pub fn updates(&mut self) -> Updates<'_, L> {
        Updates {
            robot: self,
            done: false,
        }
    }

    /// Pumps once, hands the queue to the observer, and returns a board's failure.
    fn step(&mut self, obs: &mut dyn Observer) -> Result<(), Error> {
        self.pump();
        while let Some(u) = self.queue.pop_front() {
            obs.update(&u);
        }
        match self.boards.iter().find_map(Board::failure) {
            Some(e) => Err(e.clone()),
            None => Ok(()),
        }
    }

    fn board(&self, board: usize) -> Result<&Board<L>, Error> {
        self.boards.get(board).ok_or(Error::NoSuchBoard {
            board,
            boards: self.boards.len(),
        })
    }

    /// Number of boards (sections).
    pub fn len(&self) -> usize {
        self.boards.len()
    }

    /// Always false: a robot has at least one board.
    pub fn is_empty(&self) -> bool {
        self.boards.is_empty()
    }

    /// The port of a board.
    pub fn port(&self, board: usize) -> Option<&str> {
        self.boards.get(board).map(Board::port)
    }

    /// A board's link (a [`VirtualBoard`](crate::sim::VirtualBoard), say).
    pub fn link(&self, board: usize) -> Option<&L> {
        self.boards.get(board).map(Board::link)
    }

    /// A board's link, mutably (for fault injection in tests; writing to it bypasses the
    /// driver's bookkeeping).
    pub fn link_mut(&mut self, board: usize) -> Option<&mut L> {
        self.boards.get_mut(board).map(Board::link_mut)
    }

    /// The calibration.
    pub fn calibration(&self) -> Option<&cable_core::Robot<f64>> {
        self.calibration.as_ref()
    }

    /// The cancel flag (set it to abort blocking calls).
    pub fn cancel_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.options.cancel)
    }

    /// Seconds since the robot was opened.
    pub fn elapsed(&self) -> f64 {
        self.clock().now() - self.origin
    }

    /// The counters last received from a board.
    pub fn counts(&self, board: usize) -> Option<[i16; 3]> {
        self.boards.get(board).and_then(Board::counts)
    }

    /// A board's signed positions (counts, wind positive).
    pub fn position(&self, board: usize) -> Option<[i64; 3]> {
        self.boards.get(board).map(Board::position)
    }

    /// Every board's signed positions, base to tip.
    pub fn positions(&self) -> Vec<[i64; 3]> {
        self.boards.iter().map(Board::position).collect()
    }

    /// How a board's positions started (fresh, continued, carried as offsets).
    pub fn resumed(&self, board: usize) -> Option<Resumed> {
        self.boards.get(board).and_then(Board::resumed)
    }

    /// Which firmware a board runs (known once it sent its first lines, so always after
    /// [`Robot::open`]).
    pub fn firmware(&self, board: usize) -> Option<Firmware> {
        self.boards.get(board).and_then(Board::firmware)
    }

    /// cable-fw's version (major, minor), once the board sent its boot or information
    /// line.
    pub fn firmware_version(&self, board: usize) -> Option<(u8, u8)> {
        self.boards.get(board).and_then(Board::firmware_version)
    }

    /// Traffic counters of a board.
    pub fn stats(&self, board: usize) -> Option<BoardStats> {
        self.boards.get(board).map(Board::stats)
    }

    /// The count limits `[min, max]` of a board's tendons.
    pub fn limits(&self, board: usize) -> Option<[[f64; 2]; 3]> {
        self.limits.get(board).copied()
    }

    /// Sets a board's positions (the host chooses the origin; no command is sent).
    pub fn set_position(&mut self, board: usize, position: [i64; 3]) -> Result<(), Error> {
        self.board(board)?;
        self.boards[board].set_position(position);
        self.live[board] = position;
        Ok(())
    }

    /// The positions as the model's counts (3 per section, base to tip).
    pub fn model_counts(&self) -> Vec<f64> {
        self.positions().iter().flatten().map(|&p| p as f64).collect()
    }

    /// The tip (m), with a calibration.
    pub fn tip(&self) -> Option<Result<Vector3<f64>, cable_core::Error>> {
        self.calibration.as_ref().map(|c| c.tip(&self.model_counts()))
    }

    /// The tip frame, with a calibration.
    pub fn pose(&self) -> Option<Result<Pose<f64>, cable_core::Error>> {
        self.calibration.as_ref().map(|c| c.pose(&self.model_counts()))
    }

    /// The frame at the end of every section (base frame), with a calibration.
    pub fn section_poses(&self) -> Option<Result<Vec<Pose<f64>>, cable_core::Error>> {
        self.calibration.as_ref().map(|c| {
            let mut out = vec![Pose::identity(); c.len()];
            c.section_poses(&self.model_counts(), &mut out).map(|()| out)
        })
    }

    /// Whether each section's positions lie where its model was fitted.
    pub fn coverage(&self) -> Option<Vec<Coverage>> {
        let c = self.calibration.as_ref()?;
        Some(
            self.positions()
                .iter()
                .enumerate()
                .map(|(j, p)| {
                    c.section(j)
                        .map_or(Coverage::Covered, |s| s.coverage(p.map(|v| v as f64)))
                })
                .collect(),
        )
    }

    /// Saves every board's counters and positions to the session store (if any). A
    /// board the last [`Robot::settle`] found still moving (no command since) is saved
    /// with [`BoardState::still_moving`].
    pub fn save_session(&self) -> Result<(), Error> {
        let Some(store) = &self.options.session else {
            return Ok(());
        };
        for b in &self.boards {
            if let Some(counts) = b.counts() {
                let mut state = BoardState::now(b.port(), counts, b.position());
                state.still_moving =
                    self.not_at_rest
                        .iter()
                        .find(|n| n.board == b.index())
                        .map(|n| StillMoving {
                            counts_changed: n.counts_changed,
                            waited_ms: (n.waited_s * 1e3).round() as u64,
                        });
                store.save(&state)?;
            }
        }
        Ok(())
    }

    /// The session store.
    pub fn session(&self) -> Option<&SessionStore> {
        self.options.session.as_ref()
    }

    /// Waits until every board this robot moved is at rest: the move in flight ends
    /// (Ctrl-C does not cut it short), then no counter changes for
    /// [`Options::settle_s`] and [`Options::settle_lines`] after the last move's end (at most
    /// [`Options::settle_timeout_s`]). The updates meanwhile go to `obs`, so that
    /// coasting pulses are attributed to the move that caused them before the program
    /// ends.
    ///
    /// A board still not at rest after the timeout is not waited for any longer: the
    /// result is then a [`SettleTimeout`] naming it, which tendon's counter changed and
    /// by how much during the wait (the caller decides: warn, refuse, wait again). The
    /// session saves until the next command record it ([`BoardState::still_moving`]).
    pub fn settle(&mut self, obs: &mut dyn Observer) -> Result<(), SettleTimeout> {
        let clock = Arc::clone(&self.options.clock);
        let start = clock.now();
        let deadline = start + self.options.settle_timeout_s;
        let travel: Vec<[u64; 3]> = self.boards.iter().map(Board::counter_travel).collect();
        let (settle, lines) = (self.options.settle_s, self.options.settle_lines);
        loop {
            let now = clock.now();
            let moving: Vec<usize> = (0..self.boards.len())
                .filter(|&i| !self.boards[i].is_at_rest(now, settle, lines))
                .collect();
            if moving.is_empty() {
                self.not_at_rest.clear();
                return Ok(());
            }
            if now >= deadline {
                self.not_at_rest = moving
                    .into_iter()
                    .map(|i| self.boards[i].not_at_rest(now, travel[i], now - start, lines))
                    .collect();
                return Err(SettleTimeout {
                    boards: self.not_at_rest.clone(),
                });
            }
            self.pump();
            while let Some(u) = self.queue.pop_front() {
                obs.update(&u);
            }
        }
    }

    /// Waits for every board it moved to be at rest ([`Robot::settle`]), saves the
    /// session and closes the ports. `Ok(Some(_))`: a board was still moving after
    /// [`Options::settle_timeout_s`]; its session was saved so (see
    /// [`BoardState::still_moving`]), the next program may see the rest of its coast as
    /// pulses with no move in flight.
    pub fn close(mut self) -> Result<Option<SettleTimeout>, Error> {
        let rest = self.settle(&mut super::Quiet).err();
        self.save_session()?;
        // The drop would wait for rest again: for a board that never rests (an encoder
        // that chatters), a second timeout for nothing.
        self.closed = true;
        Ok(rest)
    }

    /// Whether a board has a command in flight.
    pub fn is_busy(&self, board: usize) -> bool {
        self.boards.get(board).is_some_and(Board::is_busy)
    }

    /// Whether `command` can be sent to `board` now: nothing in flight, and not a
    /// reversal of a tendon that may still coast (see [`Options::reversal_settle_s`]).
    pub fn is_ready(&self, board: usize, command: Command) -> bool {
        let now = self.clock().now();
        self.boards
            .get(board)
            .is_some_and(|b| b.is_ready(command, now, self.options.reversal_settle_s))
    }

    fn check_move_limits(&self, board: usize, command: Command) -> Result<(), Error> {
        let Command::Move { tendon, direction } = command else {
            return Ok(());
        };
        let [min, max] = self.limits[board][tendon.index()];
        let p = self.boards[board].position()[tendon.index()];
        let beyond = match direction {
            Direction::Wind => p as f64 >= max,
            Direction::Unwind => p as f64 <= min,
        };
        if beyond {
            return Err(Error::BeyondLimits {
                board,
                tendon,
                value: p,
                min,
                max,
            });
        }
        Ok(())
    }

    /// Sends one command now, without waiting (for interactive control): a move, or a
    /// reset that re-zeroes the positions (a user's reset; see [`Robot::reset`]).
    /// Refused with [`Error::Busy`] unless [`Robot::is_ready`], and a move outward from a
    /// tendon already at its limit with [`Error::BeyondLimits`] unless `force`.
    pub fn command(&mut self, board: usize, command: Command, force: bool) -> Result<(), Error> {
        self.command_with(board, command, ResetMode::Rezero, force)
    }

    fn command_with(
        &mut self,
        board: usize,
        command: Command,
        mode: ResetMode,
        force: bool,
    ) -> Result<(), Error> {
        self.board(board)?;
        if let Some(e) = self.boards[board].failure() {
            return Err(e.clone());
        }
        if !self.is_ready(board, command) {
            return Err(Error::Busy { board });
        }
        if !force {
            self.check_move_limits(board, command)?;
        }
        let clock = Arc::clone(&self.options.clock);
        let mut out = Vec::new();
        // What the last settle found no longer describes the boards once one moves.
        self.not_at_rest.clear();
        let r = self.boards[board].send(command, mode, clock.as_ref(), &mut out);
        self.queue.extend(out);
        r
    }

    /// Waits until `board` has nothing in flight.
    pub fn wait_idle(&mut self, board: usize, obs: &mut dyn Observer) -> Result<(), Error> {
        self.board(board)?;
        while self.boards[board].is_busy() {
            self.step(obs)?;
        }
        Ok(())
    }

    /// Waits for every move in flight to end, on every board still working (a board
    /// that fails meanwhile has nothing in flight any more), delivering the updates.
    fn finish_in_flight(&mut self, obs: &mut dyn Observer) {
        while self.boards.iter().any(Board::is_busy) {
            self.pump();
            while let Some(u) = self.queue.pop_front() {
                obs.update(&u);
            }
        }
    }

    fn cancelled(&self) -> bool {
        self.options.cancel.load(Ordering::Acquire)
    }

    /// Waits until `command` may be sent (in flight done, reversal settled), then sends
    /// it and waits for it to end. A move is over when the first line after it arrives;
    /// a reset when it shows in the stream.
    fn run_command(
        &mut self,
        board: usize,
        command: Command,
        mode: ResetMode,
        force: bool,
        obs: &mut dyn Observer,
    ) -> Result<(), Error> {
        self.board(board)?;
        while !self.is_ready(board, command) {
            if self.cancelled() {
                self.wait_idle(board, obs)?;
                return Err(Error::Cancelled);
            }
            self.step(obs)?;
        }
        if command == Command::Reset {
            // Zero the counters of a board at rest: a tendon still coasting would put
            // its last pulses on either side of the new origin, by chance. One still
            // moving after the timeout is not reset (an origin off by a coast would stay
            // in every later position, saved sessions included; the error costs a retry).
            let clock = Arc::clone(&self.options.clock);
            let start = clock.now();
            let deadline = start + self.options.settle_timeout_s;
            let travel = self.boards[board].counter_travel();
            let (settle, lines) = (self.options.settle_s, self.options.settle_lines);
            while !self.boards[board].is_at_rest(clock.now(), settle, lines) {
                let now = clock.now();
                if now >= deadline {
                    let b = &self.boards[board];
                    return Err(Error::NotAtRest(b.not_at_rest(now, travel, now - start, lines)));
                }
                if self.cancelled() {
                    return Err(Error::Cancelled);
                }
                self.step(obs)?;
            }
        }
        if self.cancelled() {
            return Err(Error::Cancelled);
        }
        self.command_with(board, command, mode, force)?;
        self.wait_idle(board, obs)
    }

    /// One move (a single 200 ms pulse of a servo), waiting for it to end.
    pub fn pulse(
        &mut self,
        board: usize,
        command: Command,
        force: bool,
        obs: &mut dyn Observer,
    ) -> Result<(), Error> {
        let r = self.run_command(board, command, ResetMode::Rezero, force, obs);
        let _ = self.save_session();
        r
    }

    /// Sends raw firmware commands such as `zz7`, one at a time, each after the previous
    /// ended. Every byte is checked first: nothing is sent if one is not a command. A '7'
    /// is a user's reset: positions are re-zeroed.
    pub fn send(
        &mut self,
        board: usize,
        bytes: &[u8],
        force: bool,
        obs: &mut dyn Observer,
    ) -> Result<(), Error> {
        self.board(board)?;
        let commands = Command::parse(bytes)?;
        let mut r = Ok(());
        for c in commands {
            r = self.run_command(board, c, ResetMode::Rezero, force, obs);
            if r.is_err() {
                break;
            }
        }
        let _ = self.save_session();
        r
    }

    /// Sends '7' (stop the servos, zero the counters) and waits for the reset to show;
    /// `mode` says whether positions are re-zeroed or carried across.
    pub fn reset(&mut self, board: usize, mode: ResetMode, obs: &mut dyn Observer) -> Result<(), Error> {
        let r = self.run_command(board, Command::Reset, mode, true, obs);
        let _ = self.save_session();
        r
    }

    /// The tolerance (counts) goto uses for a board's tendons with `options`.
    pub fn tolerance(&self, board: usize, options: &GotoOptions) -> Option<[i64; 3]> {
        let b = self.boards.get(board)?;
        if b.firmware() == Some(Firmware::CableFw) {
            return Some([0; 3]);
        }
        Some([0, 1, 2].map(|i| match options.tolerance {
            Some(t) => t.max(0),
            None => match b.step_seen(i) {
                0 => DEFAULT_TOLERANCE,
                s => ((s + 1) / 2).max(1),
            },
        }))
    }

    /// Moves one board's tendons to `target` (counts); see [`Robot::goto_all`].
    pub fn goto(
        &mut self,
        board: usize,
        target: [i64; 3],
        options: &GotoOptions,
        obs: &mut dyn Observer,
    ) -> Result<GotoReport, Error> {
        self.board(board)?;
        let mut targets = vec![None; self.boards.len()];
        targets[board] = Some(target);
        self.goto_all(&targets, options, obs)
    }

    /// Moves tendons to target positions (counts; None leaves a board alone). A D.9
    /// board gets single moves until every tendon is within the tolerance (see
    /// [`GotoOptions::tolerance`] and [`Robot::tolerance`]); a cable-fw board gets one
    /// `G` frame and moves by count: reached only when every tendon's `D` says `ok`,
    /// exactly on its target (a `stall` is [`GotoOutcome::Stalled`], a board-side
    /// `timeout` [`GotoOutcome::TimedOut`], a limit, watchdog or emergency stop
    /// [`Error::MoveStopped`], a reset mid-move [`Error::BoardReset`]).
    ///
    /// Targets outside the calibration's count range are refused before anything is
    /// sent, unless `force`. Each board has at most one move in flight; the boards move
    /// in parallel. On a board, the tendon furthest from its target moves next; a
    /// reversal waits for the tendon to stop coasting. Once within tolerance, the goto
    /// waits `settle_s` and checks again. It stops on timeout, cancel or a stalled
    /// tendon (the report says which), or with an error, always after the moves in
    /// flight have ended.
    pub fn goto_all(
        &mut self,
        targets: &[Option<[i64; 3]>],
        options: &GotoOptions,
        obs: &mut dyn Observer,
    ) -> Result<GotoReport, Error> {
        if targets.len() != self.boards.len() {
            return Err(Error::TargetCount {
                given: targets.len(),
                boards: self.boards.len(),
            });
        }
        if !options.force {
            for (board, t) in targets.iter().enumerate() {
                let Some(t) = t else { continue };
                for tendon in Tendon::ALL {
                    let [min, max] = self.limits[board][tendon.index()];
                    let value = t[tendon.index()];
                    if !((value as f64) >= min && (value as f64) <= max) {
                        return Err(Error::BeyondLimits {
                            board,
                            tendon,
                            value,
                            min,
                            max,
                        });
                    }
                }
            }
        }
        let start = self.clock().now();
        let mut moves = 0u32;
        let mut settle_until: Option<f64> = None;
        // A cable-fw goto starts with a frame, not `command_with`: what the last settle
        // found no longer describes the boards either.
        self.not_at_rest.clear();
        let cable_fw: Vec<bool> = (0..self.boards.len())
            .map(|b| targets[b].is_some() && self.boards[b].firmware() == Some(Firmware::CableFw))
            .collect();
        for (board, t) in targets.iter().enumerate() {
            if let (true, Some(t)) = (cable_fw[board], t) {
                if self.boards[board].fw_start_goto(*t).is_err() {
                    let tendon = Tendon::T1;
                    let [min, max] = self.limits[board][0];
                    return Err(Error::BeyondLimits {
                        board,
                        tendon,
                        value: t[0],
                        min,
                        max,
                    });
                }
                moves += 1;
            }
        }
        let mut fw_error = None;
        let mut fw_retries = vec![0u32; self.boards.len()];
        let outcome = loop {
            if let Err(e) = self.step(obs) {
                self.finish_in_flight(obs);
                let _ = self.save_session();
                return Err(e);
            }
            let now = self.clock().now();
            if self.cancelled() {
                break GotoOutcome::Cancelled;
            }
            if now - start > options.timeout_s {
                break GotoOutcome::TimedOut;
            }
            let mut all_within = true;
            let mut stalled = None;
            for board in 0..self.boards.len() {
                let Some(target) = targets[board] else { continue };
                if cable_fw[board] {
                    match self.boards[board].fw_goto_state() {
                        Some(FwGotoState::Reached) => {
                            // The board said every move ended on target; the status lines
                            // must agree, also after settling (a tendon that moved on after
                            // its `D`, by coasting or by hand, is sent again).
                            let pos = self.boards[board].position();
                            if let Some(ch) = (0..3).find(|&i| pos[i] != target[i]) {
                                all_within = false;
                                settle_until = None;
                                if fw_retries[board] >= FW_GOTO_RETRIES {
                                    stalled = Some(GotoOutcome::OffTarget { board, tendon: ch });
                                } else if self.boards[board].fw_start_goto(target).is_ok() {
                                    fw_retries[board] += 1;
                                    moves += 1;
                                }
                            }
                        }
                        Some(FwGotoState::Running) | None => all_within = false,
                        Some(FwGotoState::Ended {
                            tendon,
                            result,
                            position,
                        }) => {
                            all_within = false;
                            match result {
                                MoveResult::Stall => {
                                    stalled = Some(GotoOutcome::Stalled {
                                        board,
                                        tendon: tendon.index(),
                                    })
                                }
                                MoveResult::Timeout => stalled = Some(GotoOutcome::TimedOut),
                                _ => {
                                    fw_error = Some(Error::MoveStopped {
                                        board,
                                        tendon,
                                        result,
                                        position,
                                    })
                                }
                            }
                        }
                        Some(FwGotoState::Refused(refusal)) => {
                            all_within = false;
                            fw_error = Some(Error::Refused { board, refusal });
                        }
                        Some(FwGotoState::Reset(cause)) => {
                            all_within = false;
                            fw_error = Some(Error::BoardReset { board, cause });
                        }
                    }
                    continue;
                }
                let tol = self.tolerance(board, options).unwrap_or([DEFAULT_TOLERANCE; 3]);
                let b = &self.boards[board];
                let pos = b.position();
                let err = [0, 1, 2].map(|i| target[i] - pos[i]);
                if (0..3).all(|i| err[i].abs() <= tol[i]) {
                    if b.is_busy() {
                        all_within = false;
                    }
                    continue;
                }
                all_within = false;
                settle_until = None;
                if b.is_busy() {
                    continue;
                }
                // The tendon furthest from its target (the first of equals).
                let ch = (0..3)
                    .filter(|&i| err[i].abs() > tol[i])
                    .max_by_key(|&i| (err[i].abs(), -(i as i64)));
                let Some(ch) = ch else { continue };
                if b.zero_moves(ch) >= options.stall_moves.max(1) {
                    stalled = Some(GotoOutcome::Stalled { board, tendon: ch });
                    break;
                }
                let tendon = Tendon::from_index(ch).unwrap_or(Tendon::T1);
                let command = match Direction::toward(err[ch]) {
                    Some(Direction::Wind) | None => Command::wind(tendon),
                    Some(Direction::Unwind) => Command::unwind(tendon),
                };
                if !self.is_ready(board, command) {
                    continue;
                }
                if let Err(e) = self.command_with(board, command, ResetMode::Carry, true) {
                    self.finish_in_flight(obs);
                    let _ = self.save_session();
                    return Err(e);
                }
                moves += 1;
            }
            if let Some(s) = stalled {
                break s;
            }
            if fw_error.is_some() {
                break GotoOutcome::Cancelled;
            }
            if all_within {
                match settle_until {
                    None => settle_until = Some(now + options.settle_s.max(0.0)),
                    Some(t) if now >= t => break GotoOutcome::Reached,
                    Some(_) => {}
                }
            }
        };
        self.finish_in_flight(obs);
        for (board, &fw) in cable_fw.iter().enumerate() {
            if fw {
                self.boards[board].fw_end_goto();
            }
        }
        if outcome != GotoOutcome::Reached && cable_fw.iter().any(|&f| f) {
            // A goto that ends early on the host must not leave a board moving: wait
            // for the boards to come to rest (a move ended by the board already has;
            // a cancelled one is stopped by the board's watchdog once the host stops
            // feeding it). A board still moving after the timeout is recorded by
            // `settle` for the session saved next, and found again by the settle that
            // ends the program.
            let _ = self.settle(obs);
        }
        let _ = self.save_session();
        if let Some(e) = self.boards.iter().find_map(Board::failure) {
            return Err(e.clone());
        }
        if let Some(e) = fw_error {
            return Err(e);
        }
        let positions = self.positions();
        let tolerance = (0..self.boards.len())
            .map(|b| self.tolerance(b, options).unwrap_or_default())
            .collect();
        let reached = outcome == GotoOutcome::Reached;
        let position_error_counts = targets
            .iter()
            .zip(&positions)
            .map(|(t, p)| t.map(|t| [0, 1, 2].map(|i| t[i] - p[i])))
            .collect();
        let firmware = self.boards.iter().map(Board::firmware).collect();
        Ok(GotoReport {
            reached,
            outcome,
            targets: targets.to_vec(),
            positions,
            tolerance,
            position_error_counts,
            firmware,
            moves,
            elapsed_s: self.clock().now() - start,
        })
    }
}

/// The iterator of [`Robot::updates`].
#[derive(Debug)]
pub struct Updates<'a, L: Link> {
    robot: &'a mut Robot<L>,
    done: bool,
}

impl<L: Link> Iterator for Updates<'_, L> {
    type Item = Result<Update, Error>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            if self.robot.cancelled() {
                self.done = true;
                break;
            }
            match self.robot.next_update(0.1) {
                Ok(Some(u)) => return Some(Ok(u)),
                Ok(None) => {}
                Err(e) => {
                    self.done = true;
                    return Some(Err(e));
                }
            }
        }
        None
    }
}

impl<L: Link> Drop for Robot<L> {
    fn drop(&mut self) {
        // Best effort: the state is also saved after every command. A robot dropped
        // without `close` (an error ended the program) still waits for its boards to
        // come to rest first (a board that does not is recorded in the session).
        if self.closed {
            return;
        }
        let _ = self.settle(&mut super::Quiet);
        let _ = self.save_session();
    }
}
