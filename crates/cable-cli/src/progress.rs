//! Progress bars for long runs, drawn on stderr only when it is a terminal.

use std::io::IsTerminal;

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
