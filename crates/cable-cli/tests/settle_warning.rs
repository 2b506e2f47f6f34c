//! A live command whose boards do not come to rest before it ends says so: against a
//! `cable-cli sim --chatter-hz` board (its encoders chatter at rest, so a board that was
//! moved never rests), `send` warns on stderr naming the board once `--settle-timeout`
//! passes and still succeeds (the moves were done), its session file records it, the
//! next command's open notes it, and a reset of the chattering board is refused. The
//! same commands against a board that does not chatter say nothing of the kind.
// The boards run on pseudo-terminals: Unix only.
#![cfg(unix)]

mod common;

use std::path::Path;

use cable_serial::session::SessionStore;
use common::sim_board::{live, SimBoard};
use common::{bad, scratch};

fn stderr_of(dir: &Path, args: &[&str]) -> (bool, String) {
    let o = live(dir, args);
    let err = String::from_utf8_lossy(&o.stderr).to_string();
    eprintln!("{args:?}: {err}");
    (o.status.success(), err)
}

#[test]
fn a_board_still_moving_at_the_end_is_a_warning_naming_it() {
    let d = scratch("chatter");
    let sim = SimBoard::start(&d, "builtin", &["--chatter-hz", "30"]);
    let port = sim.port.as_str();
    let (ok, err) = stderr_of(&d, &["send", "--port", port, "--settle-timeout", "1", "z"]);
    assert!(ok, "the move was done: the command succeeds: {err}");
    let head = format!("warning: board 0 ({port}) was not at rest after 1.0 s: tendon ");
    assert!(err.contains(&head), "{err}");
    assert!(err.contains("during the wait"), "{err}");
    assert!(
        err.contains("the session was saved while it still moved"),
        "{err}"
    );
    let saved = SessionStore::new(d.join("state")).load(port).unwrap().unwrap();
    let still = saved.still_moving.expect("the session records it");
    assert!(still.counts_changed.iter().sum::<u64>() > 0, "{still:?}");
    assert!((1000..1500).contains(&still.waited_ms), "{still:?}");

    // The next command's open says what the saved session holds.
    let (ok, err) = stderr_of(&d, &["send", "--port", port, "--settle-timeout", "1", "x"]);
    assert!(ok, "{err}");
    let note = format!("note: board 0 ({port}): its saved session was written while it still moved");
    assert!(err.contains(&note), "{err}");

    // A reset of a board still moving is refused, naming it, and not sent.
    let (ok, err) = stderr_of(&d, &["send", "--port", port, "--settle-timeout", "1", "c7"]);
    assert!(!ok, "{err}");
    assert!(
        err.contains(&format!("board 0 ({port}) was not at rest after 1.0 s")),
        "{err}"
    );
    assert!(err.contains("the reset was not sent"), "{err}");
    let truth = sim.truth();
    assert_eq!(truth.at_zero, [0; 3], "no '7' reached the board: {truth:?}");
}

#[test]
fn a_board_that_rests_gives_no_warning() {
    let d = scratch("rests");
    let sim = SimBoard::start(&d, "builtin", &[]);
    let port = sim.port.as_str();
    for bytes in ["zx", "c7", "z"] {
        let (ok, err) = stderr_of(&d, &["send", "--port", port, "--settle-timeout", "5", bytes]);
        assert!(ok, "{bytes}: {err}");
        assert!(!err.contains("not at rest"), "{bytes}: {err}");
        assert!(!err.contains("while it still moved"), "{bytes}: {err}");
        let saved = SessionStore::new(d.join("state")).load(port).unwrap().unwrap();
        assert_eq!(saved.still_moving, None, "{bytes}");
    }
    assert_ne!(sim.truth_at_rest().at_zero, [0; 3], "the '7' was sent");
}

#[test]
fn chatter_is_for_built_in_boards() {
    let err = bad(&[
        "sim",
        "--firmware",
        "thesis",
        "--chatter-hz",
        "5",
        "--duration",
        "1",
    ]);
    assert!(
        err.contains("--chatter-hz makes the encoders of built-in boards chatter"),
        "{err}"
    );
}
