//! Where tip measurements come from, and the filtered measurement the closed loop uses.
//!
//! A source spec is one of `sim` (the simulated robot's true tip through
//! [`crate::sim_tracker`]), `tcp://127.0.0.1:PORT` (connect and read lines),
//! `udp://127.0.0.1:PORT` (bind that port and read one line per datagram), a file path,
//! or `-` (standard input). A background thread reads the source into an inbox; the
//! first bad line stops the stream, and the next measurement reports it (origin, line,
//! field). With a [`Registration`], positions in its `from_frame` (or with no `frame`)
//! are mapped to the base frame; a sample in any other frame is an error.
//!
//! **Live** sources (sim, TCP, UDP) are measured by time: a measurement ignores every
//! sample received before it started plus [`FilterOptions::settle_s`] (longer than the
//! tracker's latency, so that the samples show the robot at rest), then averages the
//! next [`FilterOptions::samples`]. **Replayed** sources (a file, standard input) are
//! measured in order: each measurement averages the next samples of the stream.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, ErrorKind, Read};
use std::net::{SocketAddr, TcpStream, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::error::{Result, TrackError};
use crate::registration::Registration;
use crate::sample::{parse_line, TipSample, BASE_FRAME};
use crate::sim_tracker::{self, SimTrackerSettings, TruthFn};

/// A parsed source spec.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceSpec {
    /// The simulated robot's true tip, with simulated tracker noise.
    Sim,
    /// Connect to a tracker streaming lines over TCP.
    Tcp(SocketAddr),
    /// Receive datagrams of one line each on this local address.
    Udp(SocketAddr),
    /// Replay a file of lines.
    File(PathBuf),
    /// Replay standard input.
    Stdin,
}

impl SourceSpec {
    /// Parses `sim`, `tcp://HOST:PORT`, `udp://HOST:PORT` (HOST a loopback address:
    /// trackers run beside the host), `-` or a path.
    pub fn parse(spec: &str) -> Result<Self> {
        let bad = |m: &str| TrackError::Source {
            spec: spec.into(),
            message: m.into(),
        };
        let addr = |rest: &str| -> Result<SocketAddr> {
            let a: SocketAddr = rest
                .parse()
                .map_err(|_| bad("expected an address like 127.0.0.1:5000 after the scheme"))?;
            if !a.ip().is_loopback() {
                return Err(bad("only a localhost tracker (127.0.0.1 or ::1) is supported"));
            }
            if a.port() == 0 {
                return Err(bad("port 0 names no tracker"));
            }
            Ok(a)
        };
        if spec == "sim" {
            Ok(SourceSpec::Sim)
        } else if spec == "-" {
            Ok(SourceSpec::Stdin)
        } else if let Some(rest) = spec.strip_prefix("tcp://") {
            Ok(SourceSpec::Tcp(addr(rest)?))
        } else if let Some(rest) = spec.strip_prefix("udp://") {
            Ok(SourceSpec::Udp(addr(rest)?))
        } else if spec.contains("://") {
            Err(bad(
                "unknown scheme: the sources are sim, tcp://, udp://, a file or -",
            ))
        } else if spec.is_empty() {
            Err(bad("empty"))
        } else {
            Ok(SourceSpec::File(PathBuf::from(spec)))
        }
    }

    /// Whether the source is measured by time (sim, TCP, UDP) rather than in order.
    pub fn is_live(&self) -> bool {
        matches!(self, SourceSpec::Sim | SourceSpec::Tcp(_) | SourceSpec::Udp(_))
    }
}

/// How a measurement is filtered from the samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterOptions {
    /// Samples received within this time after a measurement starts are ignored (s):
    /// longer than the tracker's latency plus the robot's settling. Default 0.1 s.
    pub settle_s: f64,
    /// Samples averaged (default 8: 0.2 s at 40 Hz; the noise per axis falls by
    /// sqrt(8), 0.5 mm to 0.18 mm).
    pub samples: usize,
    /// The tracker is silent when no sample arrives for this long (s). Default 1 s.
    pub silence_s: f64,
}

impl Default for FilterOptions {
    fn default() -> Self {
        Self {
            settle_s: 0.1,
            samples: 8,
            silence_s: 1.0,
        }
    }
}

/// A filtered tip measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// The mean of the samples (m, base frame).
    pub tip_m: [f64; 3],
    /// Samples averaged.
    pub samples: usize,
    /// The standard error of the mean per axis from the samples' scatter (m, RMS over
    /// the axes); 0 for one sample.
    pub standard_error_m: f64,
}

#[derive(Debug, Default)]
struct Inbox {
    samples: VecDeque<(Instant, TipSample)>,
    error: Option<TrackError>,
    ended: bool,
    lines: usize,
}

#[derive(Debug, Default)]
struct Shared {
    inbox: Mutex<Inbox>,
    arrived: Condvar,
    stop: AtomicBool,
}

impl Shared {
    fn inbox(&self) -> std::sync::MutexGuard<'_, Inbox> {
        self.inbox.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The most samples kept unread (a minute at 40 Hz).
const INBOX_CAPACITY: usize = 2400;

/// An open tip source (module docs). Its reader stops when dropped.
#[derive(Debug)]
pub struct TipStream {
    origin: String,
    live: bool,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl TipStream {
    /// Opens `spec`. `truth` is the simulated robot's true tip, required by `sim`
    /// (ignored by the others); `sim` is how the simulated tracker measures.
    pub fn open(
        spec: &str,
        truth: Option<TruthFn>,
        sim: &SimTrackerSettings,
        registration: Option<Registration>,
    ) -> Result<Self> {
        let parsed = SourceSpec::parse(spec)?;
        let shared = Arc::new(Shared::default());
        let origin = spec.to_string();
        let frames = Frames { registration };
        let sink = {
            let shared = Arc::clone(&shared);
            let origin = origin.clone();
            move |line_no: usize, text: &str| -> bool { deliver(&shared, &origin, &frames, line_no, text) }
        };
        let thread = match &parsed {
            SourceSpec::Sim => {
                sim.validate()?;
                let truth = truth.ok_or_else(|| TrackError::Source {
                    spec: spec.into(),
                    message: "`sim` measures the simulated robot: it needs the built-in simulated boards \
                              (no --port)"
                        .into(),
                })?;
                let s = Arc::clone(&shared);
                let settings = *sim;
                spawn("tip-source sim", move || {
                    let mut n = 0;
                    sim_tracker::run(&truth, &settings, Instant::now(), &s.stop, |sample| {
                        n += 1;
                        sink(n, &sample.to_line())
                    });
                })?
            }
            SourceSpec::Tcp(addr) => {
                let stream = TcpStream::connect_timeout(addr, Duration::from_secs(2)).map_err(|e| {
                    TrackError::Source {
                        spec: spec.into(),
                        message: format!("cannot connect: {e}"),
                    }
                })?;
                stream
                    .set_read_timeout(Some(Duration::from_millis(100)))
                    .map_err(TrackError::io(spec))?;
                let s = Arc::clone(&shared);
                spawn("tip-source tcp", move || read_lines(stream, &s, sink))?
            }
            SourceSpec::Udp(addr) => {
                let socket = UdpSocket::bind(addr).map_err(|e| TrackError::Source {
                    spec: spec.into(),
                    message: format!("cannot bind the port to receive on: {e}"),
                })?;
                socket
                    .set_read_timeout(Some(Duration::from_millis(100)))
                    .map_err(TrackError::io(spec))?;
                let s = Arc::clone(&shared);
                spawn("tip-source udp", move || {
                    let mut buf = vec![0u8; 65536];
                    let mut n = 0;
                    while !s.stop.load(Ordering::Acquire) {
                        match socket.recv(&mut buf) {
                            Ok(len) => {
                                n += 1;
                                let text = String::from_utf8_lossy(&buf[..len]);
                                if !sink(n, &text) {
                                    return;
                                }
                            }
                            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
                            Err(e) => {
                                fail(&s, TrackError::io("udp receive")(e));
                                return;
                            }
                        }
                    }
                })?
            }
            SourceSpec::File(path) => {
                let file = std::fs::File::open(path).map_err(|e| TrackError::Source {
                    spec: spec.into(),
                    message: format!("cannot open: {e}"),
                })?;
                let s = Arc::clone(&shared);
                spawn("tip-source file", move || read_lines(file, &s, sink))?
            }
            SourceSpec::Stdin => {
                let s = Arc::clone(&shared);
                spawn("tip-source stdin", move || read_lines(std::io::stdin(), &s, sink))?
            }
        };
        Ok(Self {
            origin,
            live: parsed.is_live(),
            shared,
            thread: Some(thread),
        })
    }

    /// The spec it was opened with.
    pub fn origin(&self) -> &str {
        &self.origin
    }

    /// A filtered measurement (module docs): fails on a bad line, a silent tracker or a
    /// replay that ended.
    pub fn measure(&self, filter: &FilterOptions) -> Result<Measurement> {
        let wanted = filter.samples.max(1);
        let start = Instant::now() + Duration::from_secs_f64(filter.settle_s.max(0.0));
        let silence = Duration::from_secs_f64(filter.silence_s.max(0.01));
        let mut got: Vec<[f64; 3]> = Vec::with_capacity(wanted);
        let mut inbox = self.shared.inbox();
        let mut last_arrival = Instant::now().max(start);
        loop {
            while let Some((at, s)) = inbox.samples.pop_front() {
                if self.live && at < start {
                    continue;
                }
                got.push(s.tip_m);
                last_arrival = Instant::now();
                if got.len() == wanted {
                    return Ok(mean(&got));
                }
            }
            if let Some(e) = inbox.error.take() {
                inbox.ended = true;
                return Err(e);
            }
            if inbox.ended {
                return Err(TrackError::Ended {
                    origin: self.origin.clone(),
                    line: inbox.lines,
                });
            }
            let now = Instant::now();
            let deadline = last_arrival.max(start) + silence;
            if now >= deadline {
                return Err(TrackError::Silent {
                    origin: self.origin.clone(),
                    seconds: filter.silence_s,
                });
            }
            let (guard, _) = self
                .shared
                .arrived
                .wait_timeout(inbox, deadline - now)
                .unwrap_or_else(|p| p.into_inner());
            inbox = guard;
        }
    }
}

impl Drop for TipStream {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            // Standard input cannot be interrupted: its reader is left to the process.
            if !matches!(SourceSpec::parse(&self.origin), Ok(SourceSpec::Stdin)) {
                let _ = t.join();
            }
        }
    }
}

fn mean(points: &[[f64; 3]]) -> Measurement {
    let n = points.len() as f64;
    let mut m = [0.0; 3];
    for p in points {
        for k in 0..3 {
            m[k] += p[k] / n;
        }
    }
    let mut var = 0.0;
    if points.len() > 1 {
        for p in points {
            for k in 0..3 {
                var += (p[k] - m[k]).powi(2);
            }
        }
        var /= 3.0 * (n - 1.0);
    }
    Measurement {
        tip_m: m,
        samples: points.len(),
        standard_error_m: (var / n).sqrt(),
    }
}

/// The frame rule of a stream (module docs).
#[derive(Debug)]
struct Frames {
    registration: Option<Registration>,
}

impl Frames {
    fn to_base(&self, mut s: TipSample) -> std::result::Result<TipSample, String> {
        match (&self.registration, s.frame.as_deref()) {
            (_, Some(BASE_FRAME)) => {}
            (None, None) => {}
            (Some(reg), None) => transform(reg, &mut s),
            (Some(reg), Some(f)) if f == reg.from_frame => transform(reg, &mut s),
            (Some(reg), Some(f)) => {
                return Err(format!(
                    "frame `{f}`: the registration maps `{}` to `{BASE_FRAME}`",
                    reg.from_frame
                ))
            }
            (None, Some(f)) => {
                return Err(format!(
                    "frame `{f}` is not the base frame: give a registration of `{f}` to `{BASE_FRAME}` \
                     (cable-cli register, then --registration FILE)"
                ))
            }
        }
        s.frame = Some(BASE_FRAME.into());
        Ok(s)
    }
}

fn transform(reg: &Registration, s: &mut TipSample) {
    s.tip_m = reg.apply(s.tip_m);
    s.cov_m2 = s.cov_m2.map(|c| reg.apply_covariance(c));
}

/// Parses one line into the inbox; false (stop reading) after an error.
fn deliver(shared: &Shared, origin: &str, frames: &Frames, line_no: usize, text: &str) -> bool {
    let result = parse_line(origin, line_no, text).and_then(|s| match s {
        None => Ok(None),
        Some(s) => frames.to_base(s).map(Some).map_err(|message| TrackError::Line {
            origin: origin.into(),
            line: line_no,
            field: "frame".into(),
            message,
        }),
    });
    let mut inbox = shared.inbox();
    inbox.lines = line_no;
    let ok = match result {
        Ok(Some(s)) => {
            if inbox.samples.len() == INBOX_CAPACITY {
                inbox.samples.pop_front();
            }
            inbox.samples.push_back((Instant::now(), s));
            true
        }
        Ok(None) => true,
        Err(e) => {
            inbox.error = Some(e);
            false
        }
    };
    drop(inbox);
    shared.arrived.notify_all();
    ok
}

fn fail(shared: &Shared, e: TrackError) {
    let mut inbox = shared.inbox();
    if inbox.error.is_none() {
        inbox.error = Some(e);
    }
    drop(inbox);
    shared.arrived.notify_all();
}

/// Reads lines until the end, an error or stop; read timeouts just poll the stop flag.
fn read_lines(reader: impl Read, shared: &Shared, mut sink: impl FnMut(usize, &str) -> bool) {
    let mut r = BufReader::new(reader);
    let mut buf = Vec::new();
    let mut n = 0;
    while !shared.stop.load(Ordering::Acquire) {
        match r.read_until(b'\n', &mut buf) {
            Ok(0) => {
                if !buf.is_empty() {
                    n += 1;
                    sink(n, &String::from_utf8_lossy(&buf));
                }
                break;
            }
            Ok(_) if buf.last() == Some(&b'\n') => {
                n += 1;
                let keep = sink(n, &String::from_utf8_lossy(&buf));
                buf.clear();
                if !keep {
                    return;
                }
            }
            Ok(_) => {}
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::WouldBlock | ErrorKind::TimedOut | ErrorKind::Interrupted
                ) => {}
            Err(e) => {
                fail(shared, TrackError::io("tip stream")(e));
                return;
            }
        }
    }
    let mut inbox = shared.inbox();
    inbox.ended = true;
    drop(inbox);
    shared.arrived.notify_all();
}

fn spawn(name: &str, f: impl FnOnce() + Send + 'static) -> Result<JoinHandle<()>> {
    std::thread::Builder::new()
        .name(name.into())
        .spawn(f)
        .map_err(TrackError::io("tip source thread"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn specs_parse_and_bad_ones_say_why() {
        assert_eq!(SourceSpec::parse("sim").unwrap(), SourceSpec::Sim);
        assert_eq!(SourceSpec::parse("-").unwrap(), SourceSpec::Stdin);
        assert!(matches!(
            SourceSpec::parse("tcp://127.0.0.1:5000").unwrap(),
            SourceSpec::Tcp(_)
        ));
        assert!(matches!(
            SourceSpec::parse("udp://127.0.0.1:5001").unwrap(),
            SourceSpec::Udp(_)
        ));
        assert!(matches!(
            SourceSpec::parse("feed.jsonl").unwrap(),
            SourceSpec::File(_)
        ));
        for bad in ["tcp://10.0.0.1:5000", "tcp://localhost", "ws://127.0.0.1:1", ""] {
            assert!(SourceSpec::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_file_replays_in_order_and_stops_at_the_bad_line() {
        let dir = std::env::temp_dir().join(format!("cable-track-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("feed.jsonl");
        let mut text = String::new();
        for i in 0..4 {
            text += &format!("{{\"t_s\": {i}, \"tip_m\": [{i}, 0, 1]}}\n");
        }
        text += "\n{\"t_s\": 5, \"tip_m\": [1, 0]}\n";
        std::fs::write(&path, text).unwrap();
        let s = TipStream::open(path.to_str().unwrap(), None, &SimTrackerSettings::default(), None).unwrap();
        let f = FilterOptions {
            samples: 2,
            ..FilterOptions::default()
        };
        assert_eq!(s.measure(&f).unwrap().tip_m, [0.5, 0.0, 1.0]);
        assert_eq!(s.measure(&f).unwrap().tip_m, [2.5, 0.0, 1.0]);
        let e = s.measure(&f).unwrap_err().to_string();
        assert!(e.contains("line 6") && e.contains("`tip_m`"), "{e}");
    }

    #[test]
    fn frames_need_a_registration_and_it_is_applied() {
        let f = Frames { registration: None };
        let s = TipSample {
            t_s: 0.0,
            tip_m: [1.0, 2.0, 3.0],
            cov_m2: None,
            frame: Some("em".into()),
        };
        assert!(f.to_base(s.clone()).unwrap_err().contains("registration"));
        let mut reg = Registration::identity("em");
        reg.rotation = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        reg.translation_m = [0.0, 0.0, 0.5];
        let f = Frames {
            registration: Some(reg),
        };
        assert_eq!(f.to_base(s.clone()).unwrap().tip_m, [-2.0, 1.0, 3.5]);
        let other = TipSample {
            frame: Some("camera".into()),
            ..s
        };
        assert!(f.to_base(other).is_err());
    }
}
