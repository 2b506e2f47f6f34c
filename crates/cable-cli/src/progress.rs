//! Progress on stderr for long runs: byte bars drawn only when stderr is a terminal,
//! and the progress of model selection in every mode ([`FitProgress`]).

use std::io::IsTerminal;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use cable_calib::selection::progress::{Position, Progress};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// Inputs smaller than this (bytes) finish too fast to need a bar.
pub const MIN_BYTES: u64 = 4 << 20;

/// A bar over `total` bytes of input labelled `label`, or `None` when the input is small
/// or stderr is not a terminal (a pipe, a file, CI).
pub fn bytes(total: u64, label: &str) -> Option<ProgressBar> {
    if total < MIN_BYTES || !std::io::stderr().is_terminal() {
        return None;
    }
    let bar = ProgressBar::with_draw_target(Some(total), ProgressDrawTarget::stderr());
    let style =
        ProgressStyle::with_template("{msg} [{bar:40}] {bytes}/{total_bytes} {bytes_per_sec} eta {eta}")
            .map(|s| s.progress_chars("=> "))
            .unwrap_or_else(|_| ProgressStyle::default_bar());
    bar.set_style(style);
    bar.set_message(label.to_string());
    Some(bar)
}

/// Plain progress lines (stderr not a terminal) come at most this often, and at every
/// new family.
pub const PLAIN_INTERVAL: Duration = Duration::from_secs(2);

/// The progress of a model selection (`fit --model auto|FAMILY`) on stderr: a live line
/// when stderr is a terminal, else plain lines (`fit: kernel family 8/9, 5-fold repeat
/// 2/5, fold 3/5`) at every new family and at most every [`PLAIN_INTERVAL`]; Ctrl-C
/// (the flag of [`crate::interrupt::cancel_flag`]) stops the selection.
#[derive(Debug)]
pub struct FitProgress {
    live: Option<ProgressBar>,
    /// When the last plain line was printed, and for which family.
    last: Mutex<Option<(Instant, usize)>>,
    cancel: Arc<AtomicBool>,
}

impl FitProgress {
    /// Progress on stderr, cancelled by Ctrl-C.
    pub fn new() -> Self {
        let live = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::with_draw_target(None, ProgressDrawTarget::stderr());
            bar.set_style(
                ProgressStyle::with_template("{spinner} fit: {msg} ({elapsed})")
                    .unwrap_or_else(|_| ProgressStyle::default_spinner()),
            );
            bar.enable_steady_tick(Duration::from_millis(200));
            bar
        });
        Self {
            live,
            last: Mutex::new(None),
            cancel: crate::interrupt::cancel_flag(),
        }
    }

    /// Clears the live line.
    pub fn finish(&self) {
        if let Some(bar) = &self.live {
            bar.finish_and_clear();
        }
    }
}

impl Progress for FitProgress {
    fn step(&self, at: &Position) {
        if let Some(bar) = &self.live {
            bar.set_message(at.to_string());
            return;
        }
        let mut last = self.last.lock().unwrap_or_else(|p| p.into_inner());
        let due = match *last {
            None => true,
            Some((t, family)) => family != at.family_index || t.elapsed() >= PLAIN_INTERVAL,
        };
        if due {
            eprintln!("fit: {at}");
            *last = Some((Instant::now(), at.family_index));
        }
    }

    fn cancelled(&self) -> bool {
        crate::interrupt::cancelled(&self.cancel)
    }
}
