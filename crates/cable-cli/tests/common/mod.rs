//! Helpers shared by the end-to-end tests of the `cable-cli` binary (each test file is its
//! own crate and uses a subset of them).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

pub mod sim_board;
pub mod tracker;

/// The binary under test.
pub const BIN: &str = env!("CARGO_BIN_EXE_cable-cli");

/// A file of the repository's data/ directory.
pub fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../data")
        .join(name)
}

/// A fresh scratch directory for one test, unique to the test file, the test and the
/// process.
pub fn scratch(test: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!(
        "cable-cli-{}-{test}-{}",
        env!("CARGO_CRATE_NAME"),
        std::process::id()
    ));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub fn run(args: &[&str]) -> Output {
    Command::new(BIN).args(args).output().expect("run cable-cli")
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8(o.stdout.clone()).unwrap()
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8(o.stderr.clone()).unwrap()
}

/// Expects success; returns stdout.
pub fn ok_output(o: &Output, args: &[&str]) -> String {
    assert!(o.status.success(), "{args:?} failed: {}", stderr(o));
    stdout(o)
}

/// Runs and expects success; returns stdout.
pub fn ok(args: &[&str]) -> String {
    ok_output(&run(args), args)
}

/// Expects exit status 2 with an `error: ...` message and no panic; returns it.
pub fn bad_output(o: &Output, args: &[&str]) -> String {
    assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(o));
    let e = stderr(o);
    assert!(e.starts_with("error: "), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    e.trim_end().to_string()
}

/// Runs and expects [`bad_output`]'s exit with a one-line message; returns it.
pub fn bad(args: &[&str]) -> String {
    let e = bad_output(&run(args), args);
    assert_eq!(e.lines().count(), 1, "one line expected: {e:?}");
    e
}

pub fn json(text: &str) -> Value {
    serde_json::from_str(text).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

pub fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let f = dir.join(name);
    std::fs::write(&f, text).unwrap();
    f
}
