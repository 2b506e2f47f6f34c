//! A tracker on a localhost TCP port for the closed-loop tests: it streams one fixed tip,
//! then falls silent, then closes its connection, when the test says so.

use std::io::Write;
use std::net::TcpListener;
use std::process::Child;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::sleep;
use std::time::{Duration, Instant};

/// Streams `tip` (m) at 40 Hz to the first client until `quiet`, then keeps the connection
/// open without sending until `done`, then closes it (setting both closes it at once).
/// Returns the port.
pub fn fixed_tip_tracker(tip: [f64; 3], quiet: Arc<AtomicBool>, done: Arc<AtomicBool>) -> u16 {
    let listener = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = listener.local_addr().unwrap().port();
    std::thread::spawn(move || {
        let Ok((mut stream, _)) = listener.accept() else {
            return;
        };
        let start = Instant::now();
        while !quiet.load(Ordering::Acquire) {
            let line = format!(
                "{{\"t_s\": {}, \"tip_m\": [{}, {}, {}]}}\n",
                start.elapsed().as_secs_f64(),
                tip[0],
                tip[1],
                tip[2]
            );
            if stream.write_all(line.as_bytes()).is_err() {
                return;
            }
            sleep(Duration::from_millis(25));
        }
        while !done.load(Ordering::Acquire) {
            sleep(Duration::from_millis(20));
        }
        drop(stream);
    });
    port
}

/// A command under test and the `done` flag of its tracker: dropped, the tracker closes
/// and the command is killed.
pub struct Guard(pub Child, pub Arc<AtomicBool>);

impl Drop for Guard {
    fn drop(&mut self) {
        self.1.store(true, Ordering::Release);
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}
