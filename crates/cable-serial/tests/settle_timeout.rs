//! A wait for rest that gives up says so: on in-process simulated boards on virtual time
//! (deterministic), a board whose encoder chatters after a move never comes to rest, so
//! `settle` and `close` return a `SettleTimeout` naming it (the tendons whose counters
//! changed, by how much, how long it waited), the session saved records it, and a reset
//! of it is refused with `Error::NotAtRest` instead of zeroing counters that still move.
//! The same session on boards that do not chatter reports nothing.

use std::path::PathBuf;
use std::sync::Arc;

use cable_serial::clock::{Clock, VirtualClock};
use cable_serial::driver::{Error, Options, Quiet, Robot};
use cable_serial::protocol::Firmware;
use cable_serial::session::SessionStore;
use cable_serial::sim::{self, SimConfig, VirtualBoard};
use cable_serial::tracker::ResetMode;

/// Short, so that the tests spend little virtual time; the default is 15 s.
const TIMEOUT_S: f64 = 2.0;

fn state_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("cable-settle-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// One board (`chatter_hz` pairs of edges a second per tendon at rest) with a session
/// store in `dir`.
fn open(firmware: Firmware, chatter_hz: f64, dir: &PathBuf) -> (Robot<VirtualBoard>, Arc<VirtualClock>) {
    let clock = Arc::new(VirtualClock::new());
    let config = SimConfig {
        firmware,
        chatter_hz,
        ..SimConfig::default()
    };
    let board = VirtualBoard::new(&config, 5, clock.clone());
    let options = Options {
        clock: clock.clone(),
        settle_timeout_s: TIMEOUT_S,
        session: Some(SessionStore::new(dir)),
        ..Options::default()
    };
    let robot = Robot::from_links(
        vec![("virtual".into(), board)],
        Some(sim::demo_robot(1).unwrap()),
        options,
    )
    .unwrap();
    (robot, clock)
}

fn chattering_board_is_named(firmware: Firmware, tag: &str) {
    let dir = state_dir(tag);
    let (mut robot, clock) = open(firmware, 20.0, &dir);
    robot.send(0, b"zx", false, &mut Quiet).unwrap();
    let start = clock.now();
    let t = robot
        .settle(&mut Quiet)
        .expect_err("a chattering encoder never rests");
    let waited = clock.now() - start;
    assert_eq!(t.boards.len(), 1, "{t}");
    let b = &t.boards[0];
    assert_eq!((b.board, b.port.as_str()), (0, "virtual"));
    assert!(t.names(0) && !t.names(1));
    // It waited the timeout (and at most a poll more), and says so.
    assert!(
        (TIMEOUT_S..TIMEOUT_S + 0.05).contains(&waited),
        "waited {waited} s"
    );
    assert!((b.waited_s - waited).abs() < 0.01, "{} vs {waited}", b.waited_s);
    // 20 pairs of edges a second on each tendon for 2 s: about 80 counts each, and at
    // least a few on every tendon (the chance of none in 2 s is e^-40).
    for i in 0..3 {
        assert!(
            (20..=200).contains(&b.counts_changed[i]),
            "tendon {}: {:?}",
            i + 1,
            b.counts_changed
        );
    }
    assert_eq!(b.changed_tendons(), vec![1, 2, 3]);
    assert!(
        b.still_s < 0.25,
        "a change came within settle_s of the end: {}",
        b.still_s
    );
    let msg = t.to_string();
    assert!(
        msg.starts_with("board 0 (virtual) was not at rest after 2.0 s: tendon 1 changed by"),
        "{msg}"
    );
    // The session saved says the board still moved.
    robot.save_session().unwrap();
    let saved = SessionStore::new(&dir).load("virtual").unwrap().unwrap();
    let still = saved.still_moving.expect("recorded in the session");
    assert_eq!(still.counts_changed, b.counts_changed);
    assert_eq!(still.waited_ms, (b.waited_s * 1e3).round() as u64);
    // A reset of the board still moving is refused, naming it; nothing was zeroed.
    let before = robot.link(0).unwrap().stats().counter_resets;
    let e = robot.reset(0, ResetMode::Rezero, &mut Quiet).unwrap_err();
    let Error::NotAtRest(n) = &e else {
        panic!("expected NotAtRest, got {e:?}")
    };
    assert_eq!(n.board, 0);
    assert!(n.counts_changed.iter().sum::<u64>() > 0, "{n:?}");
    assert!(e.to_string().contains("the reset was not sent"), "{e}");
    assert_eq!(
        robot.link(0).unwrap().stats().counter_resets,
        before,
        "no '7' reached the board"
    );
    assert_ne!(robot.counts(0), Some([0; 3]), "the counters were not zeroed");
    assert_ne!(robot.position(0), Some([0; 3]), "nor the positions");
    // close says it too, after one timeout (the drop that follows does not wait again).
    let start = clock.now();
    let t = robot
        .close()
        .unwrap()
        .expect("close reports the board still moving");
    assert!(t.names(0), "{t}");
    let took = clock.now() - start;
    assert!(
        (TIMEOUT_S..TIMEOUT_S + 0.05).contains(&took),
        "close and drop took {took} s"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_chattering_d9_board_is_named_by_settle_close_and_reset() {
    chattering_board_is_named(Firmware::D9, "d9-chatter");
}

#[test]
fn a_chattering_cable_fw_board_is_named_by_settle_close_and_reset() {
    chattering_board_is_named(Firmware::CableFw, "fw-chatter");
}

fn normal_session_reports_nothing(firmware: Firmware, tag: &str) {
    let dir = state_dir(tag);
    let (mut robot, clock) = open(firmware, 0.0, &dir);
    robot.send(0, b"zxc", false, &mut Quiet).unwrap();
    let start = clock.now();
    robot.settle(&mut Quiet).unwrap();
    assert!(clock.now() - start < TIMEOUT_S, "rested before the timeout");
    robot.save_session().unwrap();
    let saved = SessionStore::new(&dir).load("virtual").unwrap().unwrap();
    assert_eq!(saved.still_moving, None);
    let text = std::fs::read_to_string(SessionStore::new(&dir).file_for("virtual")).unwrap();
    assert!(
        !text.contains("still_moving"),
        "files saved at rest keep their format: {text}"
    );
    // A reset of a board at rest goes through.
    assert_ne!(robot.position(0), Some([0; 3]));
    robot.reset(0, ResetMode::Rezero, &mut Quiet).unwrap();
    assert_eq!(robot.position(0), Some([0; 3]), "re-zeroed");
    robot.send(0, b"z", false, &mut Quiet).unwrap();
    assert_eq!(robot.close().unwrap(), None);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_normal_d9_session_reports_no_timeout() {
    normal_session_reports_nothing(Firmware::D9, "d9-normal");
}

#[test]
fn a_normal_cable_fw_session_reports_no_timeout() {
    normal_session_reports_nothing(Firmware::CableFw, "fw-normal");
}

#[test]
fn a_board_this_program_did_not_move_is_not_waited_for() {
    // Chatter on a board nobody moved is not this program's coast: nothing to report.
    let dir = state_dir("unmoved");
    let (mut robot, clock) = open(Firmware::D9, 20.0, &dir);
    let start = clock.now();
    robot.settle(&mut Quiet).unwrap();
    assert!(clock.now() - start < 0.01);
    let _ = std::fs::remove_dir_all(&dir);
}
