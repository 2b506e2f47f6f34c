//! `--open-timeout` of the live commands: how long the open waits for every board's first
//! lines. A built-in simulated board resets when its port opens and is then silent for
//! about half a second, as an Uno is: 0.2 s is too short, and the error says which flag
//! to raise; the flag's environment variable does the same; the default waits long
//! enough. A value that is not a positive number of seconds is refused before any port
//! is opened.
// The boards run on pseudo-terminals: Unix only.
#![cfg(unix)]

mod common;

use common::scratch;
use common::sim_board::{live, live_command, SimBoard};

#[test]
fn a_board_silent_beyond_the_open_timeout_names_the_flag() {
    let d = scratch("open-timeout");
    let sim = SimBoard::start(&d, "builtin", &[]);
    let port = sim.port.as_str();
    let o = live(&d, &["send", "--port", port, "--open-timeout", "0.2", "z"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("board 0 ({port}) has sent no valid line for 0.2 s")),
        "{err}"
    );
    assert!(err.contains("slower than --open-timeout allows"), "{err}");
    // the same from the environment
    let o = live_command(&d, &["send", "--port", port, "z"])
        .env("CABLE_OPEN_TIMEOUT_S", "0.2")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("for 0.2 s"), "{err}");
    // nothing was sent: the default waits for the board, and its first move starts at 0
    let o = live(&d, &["send", "--port", port, "z"]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(out.contains("board 0: sent z (1 command)"), "{out}");
    for bad in ["0", "-1", "nan", "abc"] {
        let flag = format!("--open-timeout={bad}");
        let o = live(&d, &["send", "--port", port, &flag, "z"]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{bad}: {err}");
        assert!(err.contains("--open-timeout"), "{bad}: {err}");
    }
}
