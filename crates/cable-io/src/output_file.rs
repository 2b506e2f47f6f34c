//! Output files that appear whole or not at all, and the refusal of an output that names
//! an input.
//!
//! [`OutputFile`] writes into a temporary file beside the target and renames it onto the
//! target when the writer commits ([`OutputFile::commit`]), as cargo and SQLite do: a
//! reader of the target sees the old contents or the new ones, never a half-written
//! file, and a failure or an interrupt leaves the old contents where they were. Targets
//! that are not regular files (a device such as `/dev/null`, a FIFO) cannot be replaced
//! by a rename: they are written in place and never removed. A symbolic link is followed,
//! so the link stays and its target is replaced.

use std::fs::{self, File, OpenOptions};
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;

use crate::error::{Error, Result};

/// Symbolic links followed at most when resolving a target (as Linux's `MAXSYMLINKS`).
const MAX_LINKS: usize = 40;

/// Temporary files not yet committed or removed, for [`remove_pending`].
static PENDING: Mutex<Vec<PathBuf>> = Mutex::new(Vec::new());

/// A file being written: bytes go to a temporary file beside the target (or straight to
/// a target that is not a regular file) and replace the target only on
/// [`commit`](Self::commit). Dropped without a commit, the temporary file is removed and
/// the target keeps its old contents.
#[derive(Debug)]
pub struct OutputFile {
    /// The path the user named.
    target: PathBuf,
    /// The regular file the rename replaces (the target, its links followed).
    resolved: PathBuf,
    /// The temporary file, while it exists; `None` when writing in place.
    staged: Option<PathBuf>,
    writer: BufWriter<File>,
}

impl OutputFile {
    /// Starts writing `target`. Fails (naming the path) when the directory cannot take a
    /// new file or the target cannot be opened.
    pub fn create(target: &Path) -> Result<Self> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| Error::Io { path, source }
        };
        let resolved = resolve_links(target).map_err(io(target))?;
        let existing = fs::metadata(&resolved).ok();
        if let Some(meta) = existing.as_ref().filter(|m| !m.is_file()) {
            if meta.is_dir() {
                return Err(Error::Io {
                    path: target.to_path_buf(),
                    source: io::Error::new(io::ErrorKind::InvalidInput, "is a directory, not a file"),
                });
            }
            // A device or FIFO: written in place; a rename would replace the node itself.
            let file = OpenOptions::new()
                .write(true)
                .open(&resolved)
                .map_err(io(target))?;
            return Ok(Self {
                target: target.to_path_buf(),
                resolved,
                staged: None,
                writer: BufWriter::with_capacity(1 << 16, file),
            });
        }
        let tmp = temporary_beside(&resolved);
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(io(target))?;
        register(&tmp);
        if let Some(meta) = existing {
            // The replacement keeps the permissions of the file it replaces.
            let _ = fs::set_permissions(&tmp, meta.permissions());
        }
        Ok(Self {
            target: target.to_path_buf(),
            resolved,
            staged: Some(tmp),
            writer: BufWriter::with_capacity(1 << 16, file),
        })
    }

    /// The path the user named.
    pub fn target(&self) -> &Path {
        &self.target
    }

    /// Flushes, syncs and renames the temporary file onto the target: from here on the
    /// target holds everything written, and nothing else.
    pub fn commit(mut self) -> Result<()> {
        let io = |source| Error::Io {
            path: self.target.clone(),
            source,
        };
        self.writer.flush().map_err(io)?;
        let Some(tmp) = self.staged.take() else {
            return Ok(());
        };
        let done = self
            .writer
            .get_ref()
            .sync_all()
            .and_then(|()| fs::rename(&tmp, &self.resolved));
        if done.is_err() {
            let _ = fs::remove_file(&tmp);
        }
        unregister(&tmp);
        done.map_err(io)
    }
}

impl Write for OutputFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.writer.write(buf)
    }
    fn write_all(&mut self, buf: &[u8]) -> io::Result<()> {
        self.writer.write_all(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.writer.flush()
    }
}

impl Drop for OutputFile {
    fn drop(&mut self) {
        if let Some(tmp) = self.staged.take() {
            let _ = fs::remove_file(&tmp);
            unregister(&tmp);
        }
    }
}

/// Writes `bytes` to `target` whole or not at all ([`OutputFile`]).
pub fn write_whole(target: &Path, bytes: &[u8]) -> Result<()> {
    let mut out = OutputFile::create(target)?;
    out.write_all(bytes).map_err(|source| Error::Io {
        path: target.to_path_buf(),
        source,
    })?;
    out.commit()
}

/// Removes the temporary files of every [`OutputFile`] not yet committed: for a process
/// that must exit at once (a second Ctrl-C) without running destructors.
pub fn remove_pending() {
    let pending = match PENDING.lock() {
        Ok(p) => p,
        Err(poisoned) => poisoned.into_inner(),
    };
    for tmp in pending.iter() {
        let _ = fs::remove_file(tmp);
    }
}

/// Refuses an output that is one of the inputs (the same file, by any path or link),
/// before anything is opened for writing: `fk X.csv --out X.csv` would otherwise replace
/// its own input.
pub fn refuse_output_naming_input(output: &Path, inputs: &[&Path]) -> Result<()> {
    for input in inputs {
        if same_file(output, input) {
            return Err(Error::OutputIsInput {
                output: output.to_path_buf(),
                input: input.to_path_buf(),
            });
        }
    }
    Ok(())
}

/// Whether two paths name the same existing file (device and inode on Unix; the
/// canonical paths elsewhere).
fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        match (fs::metadata(a), fs::metadata(b)) {
            (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        match (fs::canonicalize(a), fs::canonicalize(b)) {
            (Ok(x), Ok(y)) => x == y,
            _ => false,
        }
    }
}

/// `path` with its symbolic links followed (a dangling link resolves to the file it
/// names, which is then created).
fn resolve_links(path: &Path) -> io::Result<PathBuf> {
    let mut current = path.to_path_buf();
    for _ in 0..MAX_LINKS {
        match fs::symlink_metadata(&current) {
            Ok(meta) if meta.file_type().is_symlink() => {
                let link = fs::read_link(&current)?;
                current = match current.parent() {
                    Some(dir) if link.is_relative() => dir.join(link),
                    _ => link,
                };
            }
            _ => return Ok(current),
        }
    }
    Err(io::Error::other("too many levels of symbolic links"))
}

/// A fresh name in the target's directory (a rename is atomic only within one
/// filesystem), hidden and naming the process: `.NAME.cable-tmp.PID.N`.
fn temporary_beside(target: &Path) -> PathBuf {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    let name = target
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = format!(".{name}.cable-tmp.{}.{n}", std::process::id());
    match target.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => dir.join(tmp),
        _ => PathBuf::from(tmp),
    }
}

fn register(tmp: &Path) {
    if let Ok(mut p) = PENDING.lock() {
        p.push(tmp.to_path_buf());
    }
}

fn unregister(tmp: &Path) {
    if let Ok(mut p) = PENDING.lock() {
        p.retain(|q| q != tmp);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `remove_pending` acts on every output of the process, so the tests of this module
    /// (threads of one process) take turns.
    static SERIAL: Mutex<()> = Mutex::new(());

    fn scratch(name: &str) -> (PathBuf, std::sync::MutexGuard<'static, ()>) {
        let turn = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
        let dir = std::env::temp_dir().join(format!("cable-output-file-{}-{name}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        fs::create_dir_all(&dir).unwrap();
        (dir, turn)
    }

    fn entries(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn the_target_changes_only_on_commit() {
        let (dir, _turn) = scratch("commit");
        let target = dir.join("out.csv");
        fs::write(&target, "old\n").unwrap();
        let mut out = OutputFile::create(&target).unwrap();
        out.write_all(b"new, part").unwrap();
        out.flush().unwrap();
        assert_eq!(fs::read_to_string(&target).unwrap(), "old\n");
        assert_eq!(
            entries(&dir).len(),
            2,
            "the temporary file sits beside the target"
        );
        out.write_all(b" two\n").unwrap();
        out.commit().unwrap();
        assert_eq!(fs::read_to_string(&target).unwrap(), "new, part two\n");
        assert_eq!(entries(&dir), vec!["out.csv".to_string()]);
    }

    #[test]
    fn an_abandoned_output_leaves_the_old_contents_and_no_temporary() {
        let (dir, _turn) = scratch("abandon");
        let target = dir.join("out.csv");
        fs::write(&target, "old\n").unwrap();
        {
            let mut out = OutputFile::create(&target).unwrap();
            out.write_all(&[b'x'; 200_000]).unwrap();
        }
        assert_eq!(fs::read_to_string(&target).unwrap(), "old\n");
        assert_eq!(entries(&dir), vec!["out.csv".to_string()]);
        // A target that did not exist does not appear.
        let fresh = dir.join("fresh.csv");
        drop(OutputFile::create(&fresh).unwrap());
        assert!(!fresh.exists());
    }

    #[test]
    fn remove_pending_cleans_up_uncommitted_temporaries() {
        let (dir, _turn) = scratch("pending");
        let out = OutputFile::create(&dir.join("a.json")).unwrap();
        assert_eq!(entries(&dir).len(), 1);
        remove_pending();
        assert!(entries(&dir).is_empty());
        drop(out);
    }

    #[cfg(unix)]
    #[test]
    fn a_symlink_stays_and_its_target_is_replaced_whole() {
        let (dir, _turn) = scratch("link");
        let real = dir.join("real.csv");
        fs::write(&real, "old\n").unwrap();
        let link = dir.join("link.csv");
        std::os::unix::fs::symlink("real.csv", &link).unwrap();
        // Abandoned: both untouched.
        {
            let mut out = OutputFile::create(&link).unwrap();
            out.write_all(b"partial").unwrap();
        }
        assert!(fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
        assert_eq!(fs::read_to_string(&real).unwrap(), "old\n");
        // Committed: the link still points at the real file, which has the new contents.
        write_whole(&link, b"new\n").unwrap();
        assert!(fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
        assert_eq!(fs::read_to_string(&real).unwrap(), "new\n");
        assert_eq!(
            entries(&dir),
            vec!["link.csv".to_string(), "real.csv".to_string()]
        );
    }

    #[cfg(unix)]
    #[test]
    fn a_device_is_written_in_place_and_never_removed() {
        let _turn = SERIAL.lock().unwrap_or_else(|p| p.into_inner());
        let null = Path::new("/dev/null");
        if !null.exists() {
            return;
        }
        let mut out = OutputFile::create(null).unwrap();
        out.write_all(b"anything").unwrap();
        drop(out);
        assert!(null.exists());
        write_whole(null, b"anything").unwrap();
        assert!(null.exists());
    }

    #[test]
    fn a_directory_is_refused_by_name() {
        let (dir, _turn) = scratch("dir");
        let e = OutputFile::create(&dir).unwrap_err();
        assert!(e.to_string().contains("is a directory"), "{e}");
    }

    #[test]
    fn an_output_naming_an_input_is_refused_by_any_path() {
        let (dir, _turn) = scratch("same");
        let data = dir.join("d.csv");
        fs::write(&data, "sigma1\n").unwrap();
        let other = dir.join("other.csv");
        assert!(refuse_output_naming_input(&other, &[&data]).is_ok());
        let e = refuse_output_naming_input(&data, &[&other, &data]).unwrap_err();
        assert!(matches!(e, Error::OutputIsInput { .. }));
        assert!(e.to_string().contains("d.csv"), "{e}");
        let dotted = dir.join(".").join("d.csv");
        assert!(refuse_output_naming_input(&dotted, &[&data]).is_err());
        #[cfg(unix)]
        {
            let link = dir.join("alias.csv");
            std::os::unix::fs::symlink(&data, &link).unwrap();
            assert!(refuse_output_naming_input(&link, &[&data]).is_err());
        }
        assert_eq!(fs::read_to_string(&data).unwrap(), "sigma1\n");
    }
}
