//! Tests against a real board running the thesis firmware (listing D.9).
//!
//! ```text
//! CABLE_TEST_PORT=/dev/ttyACM0 cargo test -p cable-serial --features hardware-tests --test hardware
//! ```
//!
//! They move tendon 1 of that section by one move each way, and zero its counters.
//! Without `CABLE_TEST_PORT` they say so on stderr and pass without testing anything
//! (so that `--all-features` builds on machines without a board stay green).
#![cfg(feature = "hardware-tests")]

use std::sync::Mutex;

use cable_serial::driver::{Options, Quiet, Robot, Update};
use cable_serial::protocol::{Command, FaultKind, Tendon};
use cable_serial::tracker::ResetMode;

/// The tests share one port: one at a time.
static PORT: Mutex<()> = Mutex::new(());

fn open() -> Option<Robot> {
    let Ok(port) = std::env::var("CABLE_TEST_PORT") else {
        eprintln!(
            "hardware test skipped: set CABLE_TEST_PORT to the port of a board running the D.9 firmware"
        );
        return None;
    };
    Some(Robot::open(&[port], None, Options::default()).expect("open the board"))
}

#[test]
fn the_board_streams_valid_lines() {
    let _one = PORT.lock().unwrap_or_else(|p| p.into_inner());
    let Some(mut robot) = open() else { return };
    let end = robot.elapsed() + 2.0;
    let (mut samples, mut faults) = (0, Vec::new());
    while robot.elapsed() < end {
        match robot.next_update(0.1).unwrap() {
            Some(Update::Sample(_)) => samples += 1,
            Some(Update::Fault { fault, .. }) if fault.kind != FaultKind::PartialLine => faults.push(fault),
            _ => {}
        }
    }
    // At least 48 lines per second (the longest lines) at 9600 baud.
    assert!(samples >= 90, "{samples} lines in 2 s");
    assert!(faults.is_empty(), "{faults:?}");
}

#[test]
fn a_wind_and_an_unwind_move_tendon_1_and_back() {
    let _one = PORT.lock().unwrap_or_else(|p| p.into_inner());
    let Some(mut robot) = open() else { return };
    let before = robot.counts(0).unwrap();
    robot
        .pulse(0, Command::wind(Tendon::T1), true, &mut Quiet)
        .unwrap();
    let wound = robot.position(0).unwrap()[0];
    assert!(
        wound > 0,
        "the counter moved: {before:?} -> {:?}",
        robot.counts(0)
    );
    robot
        .pulse(0, Command::unwind(Tendon::T1), true, &mut Quiet)
        .unwrap();
    let back = robot.position(0).unwrap()[0];
    assert!(back.abs() < wound, "wound {wound}, back at {back}");
}

#[test]
fn seven_zeroes_the_counters() {
    let _one = PORT.lock().unwrap_or_else(|p| p.into_inner());
    let Some(mut robot) = open() else { return };
    robot.reset(0, ResetMode::Rezero, &mut Quiet).unwrap();
    assert_eq!(robot.counts(0), Some([0, 0, 0]));
    assert_eq!(robot.position(0), Some([0, 0, 0]));
}
