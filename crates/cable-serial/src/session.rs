//! Positions that survive between program runs.
//!
//! Separate invocations of a tool are one session of the robot: `send a` and a later
//! `monitor` must agree on where the tendons are. The last raw counters and signed
//! positions of each port are kept in a small JSON file in the state directory:
//! `CABLE_STATE_DIR` if set, else `$XDG_CACHE_HOME/cable`, else `~/.cache/cable`
//! (`%LOCALAPPDATA%\cable` on Windows).
//!
//! When the port is opened again, the [`Tracker`](crate::tracker::Tracker) compares the
//! first counters with the saved ones: an Arduino Uno resets when its port is opened
//! (counters back to zero, tendons where they were), so the saved positions are carried
//! across as offsets and the driver says so.
//!
//! A pseudo-terminal path (`/dev/pts/N`) of a simulator may be reused by an unrelated
//! simulator later; [`SessionStore::forget`] clears a port's state.

use std::fs;
use std::io;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use cable_core::model::MAX_ABS_COUNT;
use serde::{Deserialize, Serialize};

/// Version of the state file format.
pub const STATE_VERSION: u32 = 1;

/// The saved state of one board.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct BoardState {
    /// Format version ([`STATE_VERSION`]).
    pub version: u32,
    /// The port path.
    pub port: String,
    /// The counters last received, as printed.
    pub counts: [i16; 3],
    /// The signed positions then (counts, wind positive).
    pub position: [i64; 3],
    /// When it was saved (seconds since 1970-01-01 UTC).
    pub saved_unix_s: u64,
    /// Present when the board was still moving as the state was saved (the wait for
    /// rest before it timed out): the counters may not be final, and the next program
    /// may see the last pulses of that coast as pulses with no move in flight. Absent
    /// from files saved at rest (and from files written before it existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub still_moving: Option<StillMoving>,
}

/// What a board was doing when its state was saved before it came to rest (see
/// [`crate::driver::NotAtRest`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct StillMoving {
    /// How much each tendon's counter changed during the wait for rest (counts).
    pub counts_changed: [u64; 3],
    /// How long the wait lasted (ms).
    pub waited_ms: u64,
}

impl BoardState {
    /// A state saved now.
    pub fn now(port: &str, counts: [i16; 3], position: [i64; 3]) -> Self {
        let saved_unix_s = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs())
            .unwrap_or(0);
        Self {
            version: STATE_VERSION,
            port: port.to_string(),
            counts,
            position,
            saved_unix_s,
            still_moving: None,
        }
    }
}

impl BoardState {
    /// What makes this state impossible for a board to have produced, if anything: a
    /// position beyond [`MAX_ABS_COUNT`] counts (the tracker never goes past it, so such
    /// a file was not written by it). The counters are int16 as the firmware prints
    /// them; the file's parser refuses anything else.
    pub fn implausible(&self) -> Option<String> {
        let (i, p) = self
            .position
            .iter()
            .enumerate()
            .find(|(_, p)| p.unsigned_abs() > MAX_ABS_COUNT as u64)?;
        Some(format!(
            "field `position[{i}]` is {p}, beyond the +-{MAX_ABS_COUNT} counts a tendon can travel \
             (corrupt state)"
        ))
    }
}

/// Why state could not be read or written.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SessionError {
    /// Reading or writing the file failed.
    #[error("session state file {path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What the system said.
        message: String,
    },
    /// The file is not a state file of this version.
    #[error("session state file {path} is not valid (delete it to start from zero): {message}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
}

/// Where state files live; one file per port.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SessionStore {
    dir: PathBuf,
}

impl SessionStore {
    /// A store in `dir` (created on the first save).
    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// The store of the environment: `CABLE_STATE_DIR`, else the user's cache directory
    /// (`$XDG_CACHE_HOME/cable`, `~/.cache/cable`, `%LOCALAPPDATA%\cable`), else a
    /// `cable-state` directory in the system's temporary directory.
    pub fn from_env() -> Self {
        let var = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
        let dir = var("CABLE_STATE_DIR")
            .or_else(|| var("XDG_CACHE_HOME").map(|d| d.join("cable")))
            .or_else(|| {
                if cfg!(windows) {
                    var("LOCALAPPDATA").map(|d| d.join("cable"))
                } else {
                    None
                }
            })
            .or_else(|| var("HOME").map(|d| d.join(".cache").join("cable")))
            .unwrap_or_else(|| std::env::temp_dir().join("cable-state"));
        Self { dir }
    }

    /// The directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The state file of `port`: the path with every character other than ASCII letters,
    /// digits, `-` and `.` replaced by `_`, plus `.json`.
    pub fn file_for(&self, port: &str) -> PathBuf {
        let name: String = port
            .trim_start_matches(['/', '\\'])
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' || c == '.' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        self.dir.join(format!("{name}.json"))
    }

    /// The saved state of `port`, if any. A file for another port (name clash) counts as
    /// none.
    pub fn load(&self, port: &str) -> Result<Option<BoardState>, SessionError> {
        let path = self.file_for(port);
        let text = match fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(io_error(&path, &e)),
        };
        let state: BoardState = serde_json::from_str(&text).map_err(|e| SessionError::Invalid {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        if state.version != STATE_VERSION {
            return Err(SessionError::Invalid {
                path: path.display().to_string(),
                message: format!("version {} (expected {STATE_VERSION})", state.version),
            });
        }
        if let Some(message) = state.implausible() {
            return Err(SessionError::Invalid {
                path: path.display().to_string(),
                message,
            });
        }
        Ok((state.port == port).then_some(state))
    }

    /// Saves the state of its port, atomically (a temporary file renamed over the old).
    pub fn save(&self, state: &BoardState) -> Result<(), SessionError> {
        fs::create_dir_all(&self.dir).map_err(|e| io_error(&self.dir, &e))?;
        let path = self.file_for(&state.port);
        let tmp = path.with_extension("json.tmp");
        let text = serde_json::to_string_pretty(state).map_err(|e| SessionError::Invalid {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        fs::write(&tmp, text + "\n").map_err(|e| io_error(&tmp, &e))?;
        fs::rename(&tmp, &path).map_err(|e| io_error(&path, &e))
    }

    /// Deletes the state of `port` (no error if there was none).
    pub fn forget(&self, port: &str) -> Result<(), SessionError> {
        let path = self.file_for(port);
        match fs::remove_file(&path) {
            Err(e) if e.kind() != io::ErrorKind::NotFound => Err(io_error(&path, &e)),
            _ => Ok(()),
        }
    }
}

fn io_error(path: &Path, e: &io::Error) -> SessionError {
    SessionError::Io {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn temp_dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("cable-serial-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn save_load_forget() {
        let dir = temp_dir("session");
        let store = SessionStore::new(&dir);
        assert_eq!(store.load("/dev/ttyACM0").unwrap(), None);
        let s = BoardState::now("/dev/ttyACM0", [1, -2, 3], [10, -20, 30]);
        store.save(&s).unwrap();
        assert_eq!(store.load("/dev/ttyACM0").unwrap(), Some(s.clone()));
        assert!(store.file_for("/dev/ttyACM0").ends_with("dev_ttyACM0.json"));
        // Another port whose name maps to the same file is not mistaken for this one.
        assert_eq!(store.file_for("dev/ttyACM0"), store.file_for("/dev/ttyACM0"));
        assert_eq!(store.load("dev/ttyACM0").unwrap(), None);
        store.forget("/dev/ttyACM0").unwrap();
        store.forget("/dev/ttyACM0").unwrap();
        assert_eq!(store.load("/dev/ttyACM0").unwrap(), None);
        let _ = fs::remove_dir_all(&dir);
    }

    #[test]
    fn invalid_file_is_a_typed_error() {
        let dir = temp_dir("session-bad");
        let store = SessionStore::new(&dir);
        fs::create_dir_all(&dir).unwrap();
        fs::write(store.file_for("COM3"), "{not json").unwrap();
        let e = store.load("COM3").unwrap_err();
        assert!(matches!(e, SessionError::Invalid { .. }), "{e}");
        let mut s = BoardState::now("COM3", [0; 3], [0; 3]);
        s.version = 99;
        fs::write(store.file_for("COM3"), serde_json::to_string(&s).unwrap()).unwrap();
        assert!(store.load("COM3").unwrap_err().to_string().contains("version 99"));
        let _ = fs::remove_dir_all(&dir);
    }

    /// Issue 12, item 9: a position no tracker can produce is refused as corrupt,
    /// naming the file and the field; the bound itself is accepted.
    #[test]
    fn implausible_position_is_refused_naming_file_and_field() {
        let dir = temp_dir("session-corrupt");
        let store = SessionStore::new(&dir);
        fs::create_dir_all(&dir).unwrap();
        let file = store.file_for("/dev/pts/9");
        for (p, bad) in [
            (i64::MAX, true),
            (i64::MIN, true),
            (MAX_ABS_COUNT + 1, true),
            (-MAX_ABS_COUNT - 1, true),
            (MAX_ABS_COUNT, false),
            (-MAX_ABS_COUNT, false),
        ] {
            let s = BoardState::now("/dev/pts/9", [0; 3], [0, 0, p]);
            fs::write(&file, serde_json::to_string(&s).unwrap()).unwrap();
            match store.load("/dev/pts/9") {
                Err(e) if bad => {
                    let m = e.to_string();
                    assert!(matches!(e, SessionError::Invalid { .. }), "{m}");
                    assert!(m.contains(&file.display().to_string()), "{m}");
                    assert!(m.contains("position[2]") && m.contains(&p.to_string()), "{m}");
                }
                Ok(Some(loaded)) if !bad => assert_eq!(loaded.position, [0, 0, p]),
                other => panic!("position {p}: {other:?}"),
            }
        }
        // counters outside int16 are refused by the parser, naming the field
        fs::write(
            &file,
            r#"{"version":1,"port":"/dev/pts/9","counts":[0,40000,0],"position":[0,0,0],"saved_unix_s":0}"#,
        )
        .unwrap();
        let m = store.load("/dev/pts/9").unwrap_err().to_string();
        assert!(
            m.contains("40000") && m.contains(&file.display().to_string()),
            "{m}"
        );
        let _ = fs::remove_dir_all(&dir);
    }
}
