//! The driver against the simulated cable-fw board, in-process on virtual time
//! (deterministic): detection, exact goto, positions carried across a reset mid-session,
//! a stalled tendon, the host watchdog when the host falls silent, line noise that is
//! counted and never used, and D.9 on the same driver API.

use std::io::Read;
use std::sync::Arc;

use cable_serial::clock::{Clock, VirtualClock};
use cable_serial::driver::{Error, FirmwareEvent, GotoOptions, GotoOutcome, Options, Robot, Update};
use cable_serial::protocol::cable_fw::MoveResult;
use cable_serial::protocol::{Firmware, Tendon};
use cable_serial::sim::{self, SimConfig, VirtualBoard};

fn open(config: SimConfig, seed: u64) -> (Robot<VirtualBoard>, Arc<VirtualClock>) {
    open_with(config, seed, Options::default().silence_timeout_s)
}

fn open_with(
    config: SimConfig,
    seed: u64,
    silence_timeout_s: f64,
) -> (Robot<VirtualBoard>, Arc<VirtualClock>) {
    let clock = Arc::new(VirtualClock::new());
    let board = VirtualBoard::new(&config, seed, clock.clone());
    let calib = sim::demo_robot(1).unwrap();
    let options = Options {
        clock: clock.clone(),
        silence_timeout_s,
        ..Options::default()
    };
    let robot = Robot::from_links(vec![("virtual".into(), board)], Some(calib), options).unwrap();
    (robot, clock)
}

fn cable_fw() -> SimConfig {
    SimConfig {
        firmware: Firmware::CableFw,
        ..SimConfig::default()
    }
}

/// A small generator for targets (xorshift).
fn targets(seed: u64, n: usize) -> Vec<[i64; 3]> {
    let mut x = seed | 1;
    let mut next = move || {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        (x % 101) as i64
    };
    (0..n).map(|_| [next(), next(), next()]).collect()
}

fn collect(updates: &mut Vec<Update>) -> impl FnMut(&Update) + '_ {
    move |u: &Update| updates.push(*u)
}

#[test]
fn goto_on_cable_fw_is_exact_on_every_tendon() {
    let (mut robot, _clock) = open(cable_fw(), 3);
    assert_eq!(robot.firmware(0), Some(Firmware::CableFw));
    assert_eq!(robot.firmware_version(0), Some((1, 0)));
    for t in targets(11, 25) {
        let r = robot
            .goto(0, t, &GotoOptions::default(), &mut |_: &Update| {})
            .unwrap();
        assert!(r.reached, "{t:?}: {r:?}");
        assert_eq!(r.positions[0], t);
        assert_eq!(r.position_error_counts[0], Some([0; 3]));
        assert_eq!(r.tolerance[0], [0; 3]);
        assert_eq!(robot.link(0).unwrap().true_position(), t, "the plant agrees");
    }
    // Beyond the calibration's range [0, 100]: refused by the host before sending.
    let e = robot.goto(0, [101, 0, 0], &GotoOptions::default(), &mut |_: &Update| {});
    assert!(matches!(e, Err(Error::BeyondLimits { .. })), "{e:?}");
}

#[test]
fn d9_goto_reports_how_far_the_move_size_left_it() {
    let (mut robot, _clock) = open(SimConfig::default(), 3);
    assert_eq!(robot.firmware(0), Some(Firmware::D9));
    let t = [17, 0, 26];
    let r = robot
        .goto(0, t, &GotoOptions::default(), &mut |_: &Update| {})
        .unwrap();
    let err = r.position_error_counts[0].unwrap();
    assert_eq!(err, [0, 1, 2].map(|i| t[i] - r.positions[0][i]));
    assert!(
        err.iter().zip(r.tolerance[0]).all(|(e, tol)| e.abs() <= tol),
        "{r:?}"
    );
}

#[test]
fn a_reset_mid_session_is_reported_and_positions_carry_across() {
    let (mut robot, _clock) = open(cable_fw(), 4);
    let r = robot
        .goto(0, [40, 10, 60], &GotoOptions::default(), &mut |_: &Update| {})
        .unwrap();
    assert!(r.reached);
    robot.link_mut(0).unwrap().reset_board();
    let mut seen = Vec::new();
    while seen.len() < 200 {
        if let Some(u) = robot.next_update(0.1).unwrap() {
            seen.push(u);
        }
    }
    let resets: Vec<_> = seen
        .iter()
        .filter_map(|u| match u {
            Update::Firmware {
                event: FirmwareEvent::BoardReset { carried, .. },
                ..
            } => Some(*carried),
            _ => None,
        })
        .collect();
    assert_eq!(resets, vec![[40, 10, 60]]);
    assert_eq!(robot.position(0), Some([40, 10, 60]));
    assert_eq!(robot.stats(0).unwrap().board_resets, 1);
    // Moves continue from there, exactly, with the limits set again.
    let r = robot
        .goto(0, [20, 30, 60], &GotoOptions::default(), &mut |_: &Update| {})
        .unwrap();
    assert!(r.reached);
    assert_eq!(robot.link(0).unwrap().true_position(), [20, 30, 60]);
}

#[test]
fn a_goto_the_host_gives_up_on_leaves_nothing_moving() {
    let (mut robot, _clock) = open(cable_fw(), 6);
    let opts = GotoOptions {
        timeout_s: 0.8,
        ..GotoOptions::default()
    };
    let r = robot.goto(0, [90, 0, 0], &opts, &mut |_: &Update| {}).unwrap();
    assert_eq!(r.outcome, GotoOutcome::TimedOut);
    assert!(!r.reached);
    // The host gave up: it stopped feeding the watchdog, so the board stopped itself.
    let p = robot.position(0).unwrap();
    assert!(p[0] > 0 && p[0] < 90, "{p:?}");
    let board = robot.link(0).unwrap();
    assert!(board.is_idle(), "no move left running after the goto returned");
    assert_eq!(board.true_position(), p);
}

/// Over a pseudo-terminal, with the board reset from another thread during a goto.
#[cfg(unix)]
#[test]
fn a_reset_during_a_goto_ends_it_with_nothing_moving() {
    let sims = sim::spawn_boards(1, None, &cable_fw()).unwrap();
    let mut robot = Robot::open(
        &sims.paths(),
        Some(sim::demo_robot(1).unwrap()),
        Options::default(),
    )
    .unwrap();
    assert_eq!(robot.firmware(0), Some(Firmware::CableFw));
    let r = std::thread::scope(|s| {
        s.spawn(|| {
            std::thread::sleep(std::time::Duration::from_millis(1500));
            sims.board(0).unwrap().reset_board();
        });
        robot.goto(0, [90, 0, 0], &GotoOptions::default(), &mut |_: &Update| {})
    });
    assert!(matches!(r, Err(Error::BoardReset { board: 0, .. })), "{r:?}");
    std::thread::sleep(std::time::Duration::from_millis(700));
    let b = sims.board(0).unwrap();
    assert!(b.is_idle(), "nothing moves after the reset");
    // Positions carried across the reset: those of the last status line before it, so
    // they miss what the tendon made in the last status period (at most 0.1 s at 25
    // counts/s) and its coasting (about a count); nothing is guessed beyond that.
    let mut last = None;
    for _ in 0..20 {
        if let Some(Update::Sample(r)) = robot.next_update(0.2).unwrap() {
            last = Some(r.position);
        }
    }
    let (host, truth) = (last.unwrap(), b.true_position());
    assert!(
        (truth[0] - host[0]).abs() <= 5 && host[1..] == truth[1..],
        "{host:?} {truth:?}"
    );
    assert_eq!(robot.stats(0).unwrap().board_resets, 1);
}

#[test]
fn a_stalled_tendon_is_reported_as_stalled() {
    let (mut robot, _clock) = open(cable_fw(), 7);
    robot.link_mut(0).unwrap().jam(Tendon::T2, true);
    let mut ups = Vec::new();
    let r = robot
        .goto(0, [10, 50, 10], &GotoOptions::default(), &mut collect(&mut ups))
        .unwrap();
    assert!(!r.reached);
    assert_eq!(r.outcome, GotoOutcome::Stalled { board: 0, tendon: 1 });
    assert!(ups.iter().any(|u| matches!(
        u,
        Update::Firmware {
            event: FirmwareEvent::MoveEnded {
                tendon: Tendon::T2,
                result: MoveResult::Stall,
                ..
            },
            ..
        }
    )));
    assert_eq!(robot.position(0).unwrap(), robot.link(0).unwrap().true_position());
}

#[test]
fn host_silence_mid_move_trips_the_board_watchdog() {
    // The host's own silence watchdog must not fire while it reads nothing.
    let (mut robot, clock) = open_with(cable_fw(), 8, 10.0);
    // A G frame written by hand, then the host reads nothing for 2 s (the board runs
    // on: the virtual board advances on every read of the link).
    let frame = cable_serial::protocol::cable_fw::Frame {
        id: 77,
        request: cable_serial::protocol::cable_fw::Request::Goto([100, 0, 0]),
    };
    let board = robot.link_mut(0).unwrap();
    std::io::Write::write_all(board, &frame.to_bytes()).unwrap();
    let mut sink = [0u8; 256];
    let mut bytes = Vec::new();
    let t0 = clock.now();
    while clock.now() - t0 < 2.5 {
        if let Ok(n) = board.read(&mut sink) {
            bytes.extend_from_slice(&sink[..n]);
        }
    }
    let text = String::from_utf8_lossy(&bytes);
    assert!(text.contains(" watchdog "), "{text}");
    assert!(board.is_idle());
    let stopped = board.true_position();
    assert!(stopped[0] > 0 && stopped[0] < 100, "{stopped:?}");
    // The host (which missed those lines) reads the right position from the next
    // status lines.
    for _ in 0..10 {
        let _ = robot.next_update(0.1).unwrap();
    }
    assert_eq!(robot.position(0), Some(stopped));
}

#[test]
fn line_noise_is_counted_and_never_yields_a_wrong_position() {
    let (mut robot, _clock) = open(
        SimConfig {
            line_noise: 1e-3,
            ..cable_fw()
        },
        9,
    );
    let mut ups = Vec::new();
    for t in targets(5, 30) {
        let r = robot
            .goto(0, t, &GotoOptions::default(), &mut collect(&mut ups))
            .unwrap();
        assert!(r.reached, "{t:?}: {r:?}");
        assert_eq!(robot.link(0).unwrap().true_position(), t);
    }
    let stats = robot.stats(0).unwrap();
    assert!(stats.noise_lines > 0, "{stats:?}");
    // Every position the host reported was one the board had been at: between moves
    // the positions only move towards the targets, so none lies outside [0, 100].
    for u in &ups {
        if let Update::Sample(r) = u {
            assert!(r.position.iter().all(|p| (0..=100).contains(p)), "{r:?}");
        }
    }
}

#[test]
fn the_boards_limits_are_the_calibrated_range_widened_by_a_margin() {
    // The demo calibration's range is [0, 100]: the board must accept a move to -3 (a
    // tendon coasting past 0 is corrected, not stopped) and refuse one to -4.
    let (mut robot, clock) = open(cable_fw(), 12);
    let board = robot.link_mut(0).unwrap();
    let mut answers = Vec::new();
    for (id, position) in [(90u8, -3), (91, -4), (92, 103), (93, 104)] {
        let frame = cable_serial::protocol::cable_fw::Frame {
            id,
            request: cable_serial::protocol::cable_fw::Request::MoveTo {
                tendon: Tendon::T1,
                position,
            },
        };
        std::io::Write::write_all(board, &frame.to_bytes()).unwrap();
        let mut reader = cable_serial::protocol::cable_fw::LineReader::new();
        let mut sink = [0u8; 256];
        let t0 = clock.now();
        while clock.now() - t0 < 0.3 {
            if let Ok(n) = board.read(&mut sink) {
                reader.feed(&sink[..n], |r| {
                    if let cable_serial::protocol::cable_fw::Received::Line(l) = r {
                        if let cable_serial::protocol::cable_fw::Message::Answer { id: Some(a), result } =
                            l.message
                        {
                            // only this frame's answer: one to the robot's own connect
                            // frames may still be on the line, with any id
                            if a == id {
                                answers.push((a, result.is_ok()));
                            }
                        }
                    }
                });
            }
        }
    }
    assert_eq!(answers, vec![(90, true), (91, false), (92, true), (93, false)]);
}
