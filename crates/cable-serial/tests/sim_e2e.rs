//! End-to-end tests: the driver opens simulated boards through pseudo-terminals, with the
//! same serial code as real hardware. The simulation and the driver share a clock that
//! runs faster than real time, so a 200 ms move takes 100 ms.
//!
//! Checks compare the host's tracked positions with the simulator's true positions
//! (encoder edges with their direction), which the host never sees.
// The simulated boards run on pseudo-terminals, which only Unix systems have.
#![cfg(unix)]

use std::io::{self, Read, Write};
use std::sync::{Arc, Mutex};

use cable_serial::clock::{self, Clock};
use cable_serial::driver::{Error, GotoOptions, GotoOutcome, Options, Quiet, Robot, Update};
use cable_serial::protocol::{Command, Decoder, Event, FaultKind, Tendon};
use cable_serial::recorder::{self, Recorder};
use cable_serial::session::SessionStore;
use cable_serial::sim::{self, SimConfig, SimRobot};
use cable_serial::tracker::{ResetMode, Resumed, TrackEvent};
use cable_serial::transport::{Link, OpenError, SerialLink, DEFAULT_READ_TIMEOUT};

/// Simulated seconds per real second. Timing margins of the driver (the 0.15 s pre-move
/// cutoff, the 1 s silence timeout) shrink by this factor in real time.
const SPEED: f64 = 2.0;

fn config(clock: &Arc<dyn Clock>) -> SimConfig {
    SimConfig {
        clock: Arc::clone(clock),
        ..SimConfig::default()
    }
}

/// The driver's options for these tests: longer silence and open timeouts than the
/// defaults (1 s, 3 s), because on a loaded machine a simulator thread can be held up
/// for a large part of a (scaled) second; the test of the watchdog itself stalls the
/// board for longer.
fn options(clock: &Arc<dyn Clock>) -> Options {
    Options {
        clock: Arc::clone(clock),
        silence_timeout_s: 3.0,
        open_timeout_s: 10.0,
        ..Options::default()
    }
}

fn start(boards: usize, tweak: impl FnOnce(&mut SimConfig)) -> (SimRobot, Robot, cable_core::Robot<f64>) {
    start_with(boards, tweak, |_| {})
}

fn start_with(
    boards: usize,
    tweak: impl FnOnce(&mut SimConfig),
    tweak_options: impl FnOnce(&mut Options),
) -> (SimRobot, Robot, cable_core::Robot<f64>) {
    let clock = clock::scaled(SPEED);
    let calib = sim::demo_robot(boards).unwrap();
    let mut cfg = config(&clock);
    tweak(&mut cfg);
    let sims = sim::spawn_boards(boards, Some(calib), &cfg).unwrap();
    let mut opts = options(&clock);
    tweak_options(&mut opts);
    let robot = Robot::open(&sims.paths(), Some(calib), opts).unwrap();
    (sims, robot, calib)
}

/// Reads updates until the simulated boards are idle and the driver has received their
/// final counters (then every pulse has been seen), plus `extra` seconds.
fn settle<L: Link>(robot: &mut Robot<L>, sims: &SimRobot, extra: f64) -> Vec<Update> {
    let mut got = Vec::new();
    let deadline = robot.elapsed() + 10.0;
    loop {
        let idle = sims.is_idle();
        let seen = sims
            .boards()
            .iter()
            .enumerate()
            .all(|(i, b)| robot.counts(i) == Some(b.counters()));
        if idle && seen {
            break;
        }
        assert!(robot.elapsed() < deadline, "the boards did not settle");
        got.extend(robot.next_update(0.01).unwrap());
    }
    let end = robot.elapsed() + extra;
    while robot.elapsed() < end {
        got.extend(robot.next_update(0.01).unwrap());
    }
    got
}

/// Stops the boards' output and reads what is still on its way (the robot's silence
/// timeout must be longer than 3 s).
fn drain(robot: &mut Robot, sims: &SimRobot) -> Vec<Update> {
    for b in sims.boards() {
        b.stall(3.0);
    }
    let mut got = Vec::new();
    let mut last = sims.boards().iter().map(|b| b.stats().lines_sent).sum::<u64>();
    // Until the boards' counts stop moving, then a little more.
    for _ in 0..8 {
        let end = robot.elapsed() + 0.3;
        while robot.elapsed() < end {
            got.extend(robot.next_update(0.02).unwrap());
        }
        let now = sims.boards().iter().map(|b| b.stats().lines_sent).sum::<u64>();
        if now == last {
            return got;
        }
        last = now;
    }
    panic!("the boards did not stop sending");
}

fn collect(robot: &mut Robot, seconds: f64) -> Vec<Update> {
    let end = robot.elapsed() + seconds;
    let mut got = Vec::new();
    while robot.elapsed() < end {
        got.extend(robot.next_update(0.05).unwrap());
    }
    // What is already queued (a zero timeout reads nothing new).
    while let Some(u) = robot.next_update(0.0).unwrap() {
        got.push(u);
    }
    got
}

fn temp_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("cable-serial-e2e-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn monitor_streams_counts_positions_and_tip() {
    let (sims, mut robot, calib) = start_with(2, |_| {}, |o| o.silence_timeout_s = 10.0);
    // The board resets when the port opens: open returns after its silence.
    assert!(robot.elapsed() >= 0.5, "{}", robot.elapsed());
    let mut updates = collect(&mut robot, 1.0);
    updates.extend(drain(&mut robot, &sims));
    for board in 0..2 {
        let samples: Vec<_> = updates
            .iter()
            .filter_map(|u| match u {
                Update::Sample(r) if r.board == board => Some(*r),
                _ => None,
            })
            .collect();
        // "0 0 0 \r\n" is 8 bytes: 120 lines per second at 9600 baud, and every line sent
        // arrives (but the first, which the driver cannot know to be whole).
        let sent = sims.board(board).unwrap().stats().lines_sent;
        assert!(sent >= 120, "board {board}: {sent} lines in more than a second");
        assert_eq!(samples.len() as u64, sent - 1, "board {board}");
        for r in &samples {
            assert_eq!(r.counts, [0, 0, 0]);
            assert_eq!(r.position, [0, 0, 0]);
            let tip = calib.tip(&[0.0; 6]).unwrap();
            assert_eq!(r.tip, Some([tip.x, tip.y, tip.z]));
        }
        // Timestamps increase.
        assert!(samples.windows(2).all(|w| w[1].t >= w[0].t));
        let json = serde_json::to_value(samples[0]).unwrap();
        for key in ["t", "board", "counts", "position", "tip"] {
            assert!(json.get(key).is_some(), "{key} in {json}");
        }
    }
    let faults: Vec<_> = updates
        .iter()
        .filter(|u| matches!(u, Update::Fault { fault, .. } if fault.kind != FaultKind::PartialLine))
        .collect();
    assert!(faults.is_empty(), "{faults:?}");
    assert_eq!(robot.resumed(0), Some(Resumed::Fresh));
}

#[test]
fn goto_reaches_the_target_and_matches_the_truth() {
    let (sims, mut robot, calib) = start(2, |_| {});
    let target = [40, 25, 0];
    let opts = GotoOptions::default();
    let report = robot.goto(1, target, &opts, &mut Quiet).unwrap();
    assert!(report.reached, "{report:?}");
    assert_eq!(report.outcome, GotoOutcome::Reached);
    let p = robot.position(1).unwrap();
    let tol = report.tolerance[1];
    for i in 0..3 {
        // Half a move of about 5 counts (servo 2 winds 6.7), coasting included.
        assert!(tol[i] >= 2 && tol[i] <= 5, "{tol:?}");
        assert!((p[i] - target[i]).abs() <= tol[i], "{p:?}");
    }
    assert_eq!(robot.position(0), Some([0, 0, 0]));
    settle(&mut robot, &sims, 0.1);
    assert_eq!(robot.positions(), sims.true_positions());
    let tip = robot.tip().unwrap().unwrap();
    let truth = sims.true_tip().unwrap().unwrap();
    assert!((tip - truth).norm() < 1e-12, "{tip} vs {truth}");
    let straight = calib.tip(&[0.0; 6]).unwrap();
    assert!((tip - straight).norm() > 0.005, "the tip moved");
    assert_eq!(robot.section_poses().unwrap().unwrap().len(), 2);
}

#[test]
fn reversals_and_several_boards_track_exactly() {
    let (sims, mut robot, _) = start(2, |_| {});
    let mut sent = 0;
    let mut done = 0;
    let mut obs = |u: &Update| match u {
        Update::CommandSent { .. } => sent += 1,
        Update::CommandDone { .. } => done += 1,
        _ => {}
    };
    for targets in [
        [Some([60, 0, 30]), Some([0, 45, 20])],
        [Some([10, 50, 0]), Some([30, 0, 70])],
        [Some([30, 30, 30]), None],
    ] {
        let report = robot
            .goto_all(&targets, &GotoOptions::default(), &mut obs)
            .unwrap();
        assert!(report.reached, "{report:?}");
    }
    assert!(sent > 10 && sent == done, "{sent} sent, {done} done");
    settle(&mut robot, &sims, 0.1);
    assert_eq!(robot.positions(), sims.true_positions());
    let stats = robot.stats(0).unwrap();
    assert_eq!(stats.unattributed, [0, 0, 0], "{stats:?}");
}

#[test]
fn limits_are_refused_unless_forced() {
    let (sims, mut robot, _) = start(1, |_| {});
    assert_eq!(robot.limits(0), Some([[0.0, 100.0]; 3]));
    let e = robot
        .goto(0, [150, 0, 0], &GotoOptions::default(), &mut Quiet)
        .unwrap_err();
    assert!(
        matches!(
            e,
            Error::BeyondLimits {
                board: 0,
                tendon: Tendon::T1,
                value: 150,
                ..
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("outside the calibrated range"), "{e}");
    // Unwinding below the relaxed position is outside [0, 100] too.
    let e = robot.command(0, Command::unwind(Tendon::T2), false).unwrap_err();
    assert!(matches!(e, Error::BeyondLimits { .. }), "{e}");
    assert_eq!(sims.board(0).unwrap().stats().moves, 0, "nothing was sent");
    let forced = GotoOptions {
        force: true,
        tolerance: Some(12),
        ..GotoOptions::default()
    };
    let report = robot.goto(0, [0, -30, 0], &forced, &mut Quiet).unwrap();
    assert!(report.reached, "{report:?}");
    settle(&mut robot, &sims, 0.1);
    assert!(robot.position(0).unwrap()[1] < -15);
    assert_eq!(robot.positions(), sims.true_positions());
}

/// A link that keeps a copy of every byte the driver read.
struct Tee {
    inner: SerialLink,
    seen: Arc<Mutex<Vec<u8>>>,
}

impl Read for Tee {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.seen.lock().unwrap().extend_from_slice(&buf[..n]);
        Ok(n)
    }
}

impl Write for Tee {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.inner.write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

#[test]
fn recording_survives_a_vanished_device_with_no_lost_lines() {
    let clock = clock::scaled(SPEED);
    let calib = sim::demo_robot(1).unwrap();
    let cfg = SimConfig {
        log_lines: true,
        tear_probability: 0.0,
        ..config(&clock)
    };
    let mut sims = sim::spawn_boards(1, Some(calib), &cfg).unwrap();
    let path = sims.paths()[0].clone();
    let seen = Arc::new(Mutex::new(Vec::new()));
    let link = Tee {
        inner: SerialLink::open(&path, DEFAULT_READ_TIMEOUT).unwrap(),
        seen: Arc::clone(&seen),
    };
    let mut robot = Robot::from_links(vec![(path.clone(), link)], Some(calib), options(&clock)).unwrap();
    let dir = temp_dir("record");
    let file = dir.join("rec.csv");
    let mut rec = Recorder::create(&file, true).unwrap();
    let mut write = |u: &Update| {
        if let Update::Sample(r) = u {
            rec.record(r).unwrap();
        }
    };
    // Move a little while recording, so that the counts change.
    robot
        .goto(0, [30, 0, 20], &GotoOptions::default(), &mut write)
        .unwrap();
    let vanish_at = clock.now() + 1.0;
    let mut error = None;
    for u in robot.updates() {
        match u {
            Ok(u) => write(&u),
            Err(e) => error = Some(e),
        }
        // The iterator borrows the robot; its clock is the test's.
        if clock.now() > vanish_at && sims.board(0).unwrap().is_running() {
            sims.board_mut(0).unwrap().vanish();
        }
    }
    let error = error.expect("the iterator ends with the error");
    assert!(matches!(error, Error::DeviceVanished { board: 0, .. }), "{error}");
    assert!(error.to_string().contains(&path), "{error}");
    // The error stays.
    assert!(robot.next_update(0.0).is_err());

    let rows = recorder::parse(&std::fs::read_to_string(&file).unwrap()).unwrap();
    // Every line the driver read is in the file.
    let mut d = Decoder::default();
    let mut decoded: Vec<[i16; 3]> = Vec::new();
    let bytes = seen.lock().unwrap().clone();
    d.feed(&bytes, |e| {
        if let Event::Sample(s) = e {
            decoded.push(s.counts)
        }
    });
    d.flush(|e| {
        if let Event::Sample(s) = e {
            decoded.push(s.counts)
        }
    });
    let recorded: Vec<[i16; 3]> = rows.iter().map(|r| r.counts).collect();
    assert_eq!(recorded, decoded);
    assert!(rows.len() > 100, "{}", rows.len());
    assert!(rows.iter().all(|r| r.tip.is_some()));
    // And they are consecutive lines of what the board sent: none lost in between.
    let sent = sims.board(0).unwrap().transmitted_lines();
    let k = sent.len() - recorded.len();
    let start = (0..=k).find(|&s| sent[s..s + recorded.len()] == recorded[..]);
    assert!(
        start.is_some(),
        "recorded lines are a contiguous run of the sent ones"
    );
    let start = start.unwrap_or(0);
    assert!(start <= 1, "only the first line is skipped at open, not {start}");
    // Only what was still in the kernel's buffer when the device vanished can be missing.
    assert!(k - start < 64, "{} lines not received", k - start);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn reset_rezeroes_or_carries_the_positions() {
    let (sims, mut robot, _) = start(1, |_| {});
    robot
        .goto(0, [30, 0, 0], &GotoOptions::default(), &mut Quiet)
        .unwrap();
    settle(&mut robot, &sims, 0.0);
    let before = robot.position(0).unwrap();
    assert!(before[0] > 15);
    let mut observed = Vec::new();
    robot
        .reset(0, ResetMode::Carry, &mut |u: &Update| observed.push(*u))
        .unwrap();
    assert!(observed.iter().any(|u| matches!(
        u,
        Update::Tracking {
            event: TrackEvent::ResetObserved(ResetMode::Carry),
            ..
        }
    )));
    assert_eq!(sims.board(0).unwrap().counters(), [0, 0, 0]);
    assert_eq!(robot.counts(0), Some([0, 0, 0]));
    assert_eq!(robot.position(0), Some(before), "carried");
    robot
        .goto(0, [before[0] + 20, 0, 0], &GotoOptions::default(), &mut Quiet)
        .unwrap();
    settle(&mut robot, &sims, 0.1);
    assert_eq!(robot.positions(), sims.true_positions());

    // A user's reset ('7' through send) re-zeroes; the tendons stay where they are.
    let truth = sims.true_positions()[0];
    robot.send(0, b"7", false, &mut Quiet).unwrap();
    assert_eq!(robot.position(0), Some([0, 0, 0]));
    assert_eq!(sims.true_positions()[0], truth);
    robot.send(0, b"z", false, &mut Quiet).unwrap();
    settle(&mut robot, &sims, 0.1);
    let p = robot.position(0).unwrap();
    assert_eq!(p[0], sims.true_positions()[0][0] - truth[0]);
    assert!(p[0] >= 3, "{p:?}");
}

#[test]
fn int16_wraparound_is_unwrapped() {
    let (sims, mut robot, _) = start(1, |c| c.counter_origin = [32730, -30, 0]);
    assert_eq!(robot.counts(0).map(|c| c[0]), Some(32730));
    let mut saw_wrap = [false; 2];
    let mut log = Vec::new();
    let report = robot
        .goto(0, [70, 70, 0], &GotoOptions::default(), &mut |u: &Update| {
            if let Update::Sample(r) = u {
                saw_wrap[0] |= r.counts[0] < 0;
                saw_wrap[1] |= r.counts[1] > 0;
            }
            log.push(*u);
        })
        .unwrap();
    assert!(report.reached, "{report:?}");
    assert_eq!(
        saw_wrap,
        [true, true],
        "counter 1 wrapped past 32767, counter 2 crossed zero"
    );
    log.extend(settle(&mut robot, &sims, 0.1));
    let odd: Vec<_> = log
        .iter()
        .filter(|u| matches!(u, Update::Tracking { event, .. } if !matches!(event, TrackEvent::Started(_))))
        .collect();
    assert!(odd.is_empty(), "{odd:?}");
    assert_eq!(robot.positions(), sims.true_positions());
}

#[test]
fn session_carries_positions_across_a_reopen_that_resets_the_board() {
    let clock = clock::scaled(SPEED);
    let calib = sim::demo_robot(1).unwrap();
    let sims = sim::spawn_boards(1, Some(calib), &config(&clock)).unwrap();
    let dir = temp_dir("session");
    let opts = || Options {
        session: Some(SessionStore::new(&dir)),
        ..options(&clock)
    };
    {
        let mut robot = Robot::open(&sims.paths(), Some(calib), opts()).unwrap();
        assert_eq!(robot.resumed(0), Some(Resumed::Fresh));
        robot
            .goto(0, [0, 40, 20], &GotoOptions::default(), &mut Quiet)
            .unwrap();
        settle(&mut robot, &sims, 0.1);
        robot.close().unwrap();
    }
    // Separate runs are apart in time: let the board see the port closed.
    while sims.board(0).unwrap().is_host_connected() {
        std::thread::sleep(std::time::Duration::from_millis(1));
    }
    let saved = SessionStore::new(&dir).load(&sims.paths()[0]).unwrap().unwrap();
    assert_eq!(saved.position, sims.true_positions()[0]);
    assert_ne!(saved.counts, [0, 0, 0]);
    // Reopening resets the simulated Uno: counters back to zero, tendons unmoved.
    let mut robot = Robot::open(&sims.paths(), Some(calib), opts()).unwrap();
    assert_eq!(
        robot.resumed(0),
        Some(Resumed::CarriedAsOffsets {
            saved_counts: saved.counts,
            first_counts: [0, 0, 0]
        })
    );
    assert_eq!(robot.position(0), Some(saved.position));
    assert_eq!(sims.board(0).unwrap().stats().auto_resets, 2);
    robot
        .goto(0, [30, 10, 20], &GotoOptions::default(), &mut Quiet)
        .unwrap();
    settle(&mut robot, &sims, 0.1);
    assert_eq!(robot.positions(), sims.true_positions());
    drop(robot);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_board_too_slow_for_the_check_at_open_is_named_with_its_lines() {
    // 300 baud: a few lines a second, where the check at open watches counters that are
    // not near zero (a board that has moved) for 1 s and 40 lines, the window of the
    // reset that opening the port may cause; 3 s are not enough
    let clock = clock::scaled(SPEED);
    let cfg = SimConfig {
        baud: 300,
        auto_reset: false,
        counter_origin: [500, 500, 500],
        ..config(&clock)
    };
    let sims = sim::spawn_boards(1, None, &cfg).unwrap();
    let opts = Options {
        open_timeout_s: 3.0,
        ..options(&clock)
    };
    let e = Robot::open(&sims.paths(), None, opts).unwrap_err();
    match &e {
        Error::OpenCheckUnfinished {
            board: 0,
            lines,
            waited_s,
            ..
        } => {
            assert!(*lines > 0 && *lines < 40, "{e}");
            assert_eq!(*waited_s, 3.0);
        }
        e => panic!("expected OpenCheckUnfinished, got {e}"),
    }
    let m = e.to_string();
    assert!(
        m.contains("1.0 s and 40 lines") && m.contains("runs behind real time"),
        "{m}"
    );
    assert!(!m.contains("no valid line"), "{m}");
}

#[test]
fn busy_and_missing_ports_are_typed_errors() {
    let (sims, _robot, _) = start(1, |_| {});
    let path = sims.paths()[0].clone();
    let e = Robot::open(&[path.as_str()], None, Options::default()).unwrap_err();
    assert_eq!(e, Error::Open(OpenError::Busy { port: path }));
    let e = Robot::open(&["/dev/cable-test-missing"], None, Options::default()).unwrap_err();
    assert!(matches!(e, Error::Open(OpenError::Missing { .. })), "{e}");
    let e = Robot::open::<&str>(&[], None, Options::default()).unwrap_err();
    assert_eq!(e, Error::NoBoards);
    let e = Robot::open(
        &["/dev/a", "/dev/b"],
        Some(sim::demo_robot(1).unwrap()),
        Options::default(),
    )
    .unwrap_err();
    assert_eq!(
        e,
        Error::CalibrationMismatch {
            sections: 1,
            boards: 2
        }
    );
}

#[test]
fn a_silent_board_is_reported_after_its_samples() {
    let (sims, mut robot, _) = start(1, |_| {});
    let mut before = 0;
    while before < 20 {
        if let Some(Update::Sample(_)) = robot.next_update(0.1).unwrap() {
            before += 1;
        }
    }
    let sent_before_stall = sims.board(0).unwrap().stats().lines_sent;
    sims.board(0).unwrap().stall(8.0);
    let mut samples = before;
    let error = loop {
        match robot.next_update(0.1) {
            Ok(Some(Update::Sample(_))) => samples += 1,
            Ok(_) => {}
            Err(e) => break e,
        }
    };
    match &error {
        Error::BoardSilent {
            board: 0,
            silent_s,
            had_lines: true,
            ..
        } => assert!(*silent_s >= 3.0),
        e => panic!("expected BoardSilent, got {e}"),
    }
    assert!(error.to_string().contains("stopped talking"), "{error}");
    // Every line sent before the stall arrived (minus the first, skipped at open).
    let sent = sims.board(0).unwrap().stats().lines_sent;
    assert!(sent >= sent_before_stall);
    assert_eq!(samples as u64, sent - 1);
}

#[test]
fn garbage_and_torn_reads_are_faults_not_motion() {
    let (sims, mut robot, _) = start(1, |_| {});
    let board = sims.board(0).unwrap();
    board.inject(b"\x00\xffnoise\r\n");
    board.tear_next(Tendon::T2);
    let updates = collect(&mut robot, 0.5);
    let faults: Vec<FaultKind> = updates
        .iter()
        .filter_map(|u| match u {
            Update::Fault { fault, .. } => Some(fault.kind),
            _ => None,
        })
        .collect();
    assert!(faults.contains(&FaultKind::Garbage { position: 0 }), "{faults:?}");
    assert!(
        faults.contains(&FaultKind::TornValue {
            channel: 1,
            previous: 0,
            value: 256,
            next: 0
        }),
        "{faults:?}"
    );
    let odd: Vec<_> = updates
        .iter()
        .filter(|u| matches!(u, Update::Tracking { event, .. } if !matches!(event, TrackEvent::Started(_))))
        .collect();
    assert!(odd.is_empty(), "the tracker saw nothing odd: {odd:?}");
    assert_eq!(robot.position(0), Some([0, 0, 0]));
    assert!(updates.iter().filter(|u| matches!(u, Update::Sample(_))).count() > 40);
}

#[test]
fn raw_commands_are_checked_then_sent_one_at_a_time() {
    let (sims, mut robot, _) = start(1, |_| {});
    let e = robot.send(0, b"zzq", false, &mut Quiet).unwrap_err();
    assert!(matches!(e, Error::UnknownCommand(_)), "{e}");
    assert_eq!(sims.board(0).unwrap().stats().moves, 0, "nothing sent");
    let mut sent = 0;
    robot
        .send(0, b"zzxcc", false, &mut |u: &Update| {
            if matches!(u, Update::CommandSent { .. }) {
                sent += 1;
            }
        })
        .unwrap();
    assert_eq!(sent, 5);
    settle(&mut robot, &sims, 0.0);
    // One at a time: the board's 64-byte buffer never overflows and no byte is lost.
    let stats = sims.board(0).unwrap().stats();
    assert_eq!(stats.moves, 5, "{stats:?}");
    assert_eq!(stats.rx_dropped, 0);
    robot.send(0, b"a", false, &mut Quiet).unwrap();
    settle(&mut robot, &sims, 0.1);
    assert_eq!(robot.positions(), sims.true_positions());
    let e = robot.send(3, b"z", false, &mut Quiet).unwrap_err();
    assert_eq!(e, Error::NoSuchBoard { board: 3, boards: 1 });
}

#[test]
fn cancel_sends_nothing_more_and_waits_for_the_move() {
    let (sims, mut robot, _) = start(1, |_| {});
    let cancel = robot.cancel_flag();
    let mut sent = 0;
    let report = robot
        .goto(0, [90, 90, 90], &GotoOptions::default(), &mut |u: &Update| {
            if matches!(u, Update::CommandSent { .. }) {
                sent += 1;
                if sent == 2 {
                    cancel.store(true, std::sync::atomic::Ordering::Release);
                }
            }
        })
        .unwrap();
    assert_eq!(report.outcome, GotoOutcome::Cancelled);
    assert!(!report.reached);
    assert_eq!(sent, 2);
    assert!(!robot.is_busy(0), "the move in flight ended before goto returned");
    let e = robot
        .pulse(0, Command::wind(Tendon::T1), false, &mut Quiet)
        .unwrap_err();
    assert_eq!(e, Error::Cancelled);
    settle(&mut robot, &sims, 0.1);
    assert_eq!(sims.board(0).unwrap().stats().moves, 2);
    assert_eq!(robot.positions(), sims.true_positions());
}

#[test]
fn goto_times_out_and_reports() {
    let (_sims, mut robot, _) = start(1, |_| {});
    let opts = GotoOptions {
        timeout_s: 0.5,
        ..GotoOptions::default()
    };
    let report = robot.goto(0, [100, 100, 100], &opts, &mut Quiet).unwrap();
    assert_eq!(report.outcome, GotoOutcome::TimedOut);
    assert!(!report.reached);
    assert!(report.moves >= 1 && report.moves <= 3, "{report:?}");
    assert!(report.elapsed_s >= 0.5);
}

#[test]
fn a_tendon_that_does_not_move_is_reported_stalled() {
    let (_sims, mut robot, _) = start(1, |c| {
        c.counts_per_move[2] = [0.0, 0.0];
        c.coast_counts = 0.0;
    });
    let report = robot
        .goto(0, [0, 0, 50], &GotoOptions::default(), &mut Quiet)
        .unwrap();
    assert_eq!(report.outcome, GotoOutcome::Stalled { board: 0, tendon: 2 });
    assert_eq!(report.moves, 3);
}

#[test]
fn pulses_at_rest_are_unattributed() {
    let (sims, mut robot, _) = start(1, |c| c.chatter_hz = 20.0);
    let updates = collect(&mut robot, 1.0);
    let unattributed: u32 = updates
        .iter()
        .filter_map(|u| match u {
            Update::Tracking {
                event: TrackEvent::Unattributed { pulses, .. },
                ..
            } => Some(*pulses),
            _ => None,
        })
        .sum();
    assert!(unattributed > 0);
    assert_eq!(robot.position(0), Some([0, 0, 0]));
    assert_eq!(sims.true_positions()[0], [0, 0, 0]);
    let stats = robot.stats(0).unwrap();
    assert_eq!(stats.unattributed.iter().sum::<u64>(), u64::from(unattributed));
}

#[test]
fn a_board_vanishing_mid_goto_ends_it_after_the_other_moves() {
    let (mut sims, mut robot, _) = start(2, |_| {});
    let mut sent = 0;
    let targets = [Some([80, 0, 0]), Some([80, 0, 0])];
    let e = robot
        .goto_all(&targets, &GotoOptions::default(), &mut |u: &Update| {
            if matches!(u, Update::CommandSent { .. }) {
                sent += 1;
                if sent == 3 {
                    sims.board_mut(1).unwrap().vanish();
                }
            }
        })
        .unwrap_err();
    assert!(matches!(e, Error::DeviceVanished { board: 1, .. }), "{e}");
    assert!(!robot.is_busy(0), "board 0's move ended before goto returned");
    assert!(robot.position(0).unwrap()[0] > 0);
}

#[test]
fn a_decrease_without_a_reset_is_reported_and_not_mixed_in() {
    let (sims, mut robot, _) = start(1, |_| {});
    robot
        .goto(0, [40, 0, 0], &GotoOptions::default(), &mut Quiet)
        .unwrap();
    settle(&mut robot, &sims, 0.0);
    let before = robot.position(0).unwrap();
    // The board restarts its counters by itself (a brown-out, say).
    sims.board(0).unwrap().preset_counters([0, 0, 0]);
    let updates = collect(&mut robot, 0.3);
    let decreases: Vec<_> = updates
        .iter()
        .filter_map(|u| match u {
            Update::Tracking {
                event: TrackEvent::UnexpectedDecrease { channel, from, to },
                ..
            } => Some((*channel, *from, *to)),
            _ => None,
        })
        .collect();
    assert_eq!(decreases.len(), 1, "{decreases:?}");
    assert_eq!(decreases[0].0, 0);
    assert_eq!(decreases[0].2, 0);
    assert_eq!(robot.position(0), Some(before));
    assert_eq!(robot.counts(0), Some([0, 0, 0]));
}
