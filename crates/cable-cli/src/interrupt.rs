//! Ctrl-C: a flag the long-running commands poll, so that they stop cleanly (moves in
//! flight end, recordings close, output files are abandoned whole).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

/// The flag that Ctrl-C sets (the handler is installed on first use): blocking calls of
/// the driver then send nothing more and wait for the move in flight to end, the loops of
/// the live commands stop, and `fk --out` abandons its output. A second Ctrl-C ends the
/// process at once (status 130), removing the temporary files of outputs not yet
/// complete; recordings are complete up to their last line even then, since every line is
/// flushed as it is written.
pub fn cancel_flag() -> Arc<AtomicBool> {
    static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();
    FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        let f = Arc::clone(&flag);
        // This fails only when a handler is already installed; Ctrl-C then keeps the
        // default action, which is still safe for every file this tool writes.
        let _ = ctrlc::set_handler(move || {
            if f.swap(true, Ordering::AcqRel) {
                cable_io::output_file::remove_pending();
                std::process::exit(130);
            }
        });
        flag
    })
    .clone()
}

/// Whether Ctrl-C was pressed.
pub fn cancelled(flag: &AtomicBool) -> bool {
    flag.load(Ordering::Acquire)
}
