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
//!
//! The average is the inverse-covariance weighted mean when every sample carries its
//! `cov_m2` C_i: x = (sum C_i^-1)^-1 sum C_i^-1 x_i, the minimum-variance unbiased
//! combination of independent measurements, with covariance (sum C_i^-1)^-1. Otherwise
//! it is the plain mean, with the covariance s^2 I of the standard error s from the
//! samples' scatter (unknown for one sample, or samples without scatter).

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, ErrorKind, Read};
use std::net::{SocketAddr, TcpStream, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use cable_io::tip_samples::positive_definite;
use nalgebra::{Matrix3, Vector3};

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
    /// The mean of the samples (m, base frame): weighted by their inverse covariances
    /// when every sample has one (module docs).
    pub tip_m: [f64; 3],
    /// Samples averaged.
    pub samples: usize,
    /// The standard error of the mean per axis (m, RMS over the axes): from the samples'
    /// covariances when weighted, else from their scatter; 0 for one sample.
    pub standard_error_m: f64,
}

/// A filtered measurement with its covariance (m^2, base frame), when known: the
/// weighted mean's (sum C_i^-1)^-1, or the plain mean's s^2 I (module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasuredTip {
    /// The measurement.
    pub measurement: Measurement,
    /// Its covariance (m^2), symmetric positive definite; `None` when unknown.
    pub cov_m2: Option<[[f64; 3]; 3]>,
}

#[derive(Debug, Default)]
struct Inbox {
    samples: VecDeque<(Instant, TipSample)>,
    error: Option<TrackError>,
    ended: bool,
    /// How the stream ended (for [`TrackError::Ended`]).
    how: &'static str,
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
                spawn("tip-source tcp", move || {
                    read_lines(stream, &s, "the tracker closed the connection", sink)
                })?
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
                spawn("tip-source file", move || {
                    read_lines(file, &s, "the file ran out", sink)
                })?
            }
            SourceSpec::Stdin => {
                let s = Arc::clone(&shared);
                spawn("tip-source stdin", move || {
                    read_lines(std::io::stdin(), &s, "standard input ran out", sink)
                })?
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
        self.measure_tip(filter).map(|m| m.measurement)
    }

    /// A filtered measurement with its covariance ([`TipStream::measure`]).
    pub fn measure_tip(&self, filter: &FilterOptions) -> Result<MeasuredTip> {
        let wanted = filter.samples.max(1);
        let start = Instant::now() + Duration::from_secs_f64(filter.settle_s.max(0.0));
        let silence = Duration::from_secs_f64(filter.silence_s.max(0.01));
        let mut got: Vec<TipSample> = Vec::with_capacity(wanted);
        let mut inbox = self.shared.inbox();
        let mut last_arrival = Instant::now().max(start);
        loop {
            while let Some((at, s)) = inbox.samples.pop_front() {
                if self.live && at < start {
                    continue;
                }
                got.push(s);
                last_arrival = Instant::now();
                if got.len() == wanted {
                    return Ok(filter_samples(&got));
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
                    how: if inbox.how.is_empty() {
                        "the stream stopped at a bad line"
                    } else {
                        inbox.how
                    },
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

/// The filtered measurement of `samples` (module docs): the inverse-covariance weighted
/// mean when every sample has a covariance, else the plain mean.
pub fn filter_samples(samples: &[TipSample]) -> MeasuredTip {
    let weighted = samples
        .iter()
        .map(|s| s.cov_m2.map(|c| (s.tip_m, c)))
        .collect::<Option<Vec<_>>>()
        .and_then(|w| weighted_mean(&w));
    weighted.unwrap_or_else(|| plain_mean(samples))
}

/// sum C_i^-1, its inverse and the weighted mean; `None` if a covariance or the sum
/// cannot be inverted (the parser admits only positive definite ones, so only when a
/// matrix is too close to singular in floating point).
fn weighted_mean(samples: &[([f64; 3], [[f64; 3]; 3])]) -> Option<MeasuredTip> {
    if samples.is_empty() {
        return None;
    }
    let mut information = Matrix3::zeros();
    let mut weighted_sum = Vector3::zeros();
    for (x, c) in samples {
        let w = Matrix3::from_fn(|i, j| c[i][j]).try_inverse()?;
        information += w;
        weighted_sum += w * Vector3::from(*x);
    }
    let cov = information.try_inverse()?;
    let cov = (cov + cov.transpose()) * 0.5;
    let tip = cov * weighted_sum;
    let cov_m2: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| cov[(i, j)]));
    if !(tip.iter().all(|v| v.is_finite()) && positive_definite(&cov_m2)) {
        return None;
    }
    Some(MeasuredTip {
        measurement: Measurement {
            tip_m: [tip.x, tip.y, tip.z],
            samples: samples.len(),
            standard_error_m: (cov.trace() / 3.0).sqrt(),
        },
        cov_m2: Some(cov_m2),
    })
}

fn plain_mean(samples: &[TipSample]) -> MeasuredTip {
    let n = samples.len() as f64;
    let mut m = [0.0; 3];
    for s in samples {
        for k in 0..3 {
            m[k] += s.tip_m[k] / n;
        }
    }
    let mut var = 0.0;
    if samples.len() > 1 {
        for s in samples {
            for k in 0..3 {
                var += (s.tip_m[k] - m[k]).powi(2);
            }
        }
        var /= 3.0 * (n - 1.0);
    }
    let se2 = var / n;
    MeasuredTip {
        measurement: Measurement {
            tip_m: m,
            samples: samples.len(),
            standard_error_m: se2.sqrt(),
        },
        cov_m2: (se2 > 0.0 && se2.is_finite()).then_some([[se2, 0.0, 0.0], [0.0, se2, 0.0], [0.0, 0.0, se2]]),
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

/// Reads lines until the end (`how` it ended, for [`TrackError::Ended`]), an error or
/// stop; read timeouts just poll the stop flag. A connection reset or aborted by the
/// peer (a tracker process killed) ends the stream as a closed one does.
fn read_lines(
    reader: impl Read,
    shared: &Shared,
    mut how: &'static str,
    mut sink: impl FnMut(usize, &str) -> bool,
) {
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
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::ConnectionReset | ErrorKind::ConnectionAborted
                ) =>
            {
                how = "the tracker reset the connection";
                break;
            }
            Err(e) => {
                fail(shared, TrackError::io("tip stream")(e));
                return;
            }
        }
    }
    let mut inbox = shared.inbox();
    inbox.ended = true;
    inbox.how = how;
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

    fn replay(name: &str, text: &str) -> TipStream {
        let dir = std::env::temp_dir().join(format!("cable-track-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("feed.jsonl");
        std::fs::write(&path, text).unwrap();
        TipStream::open(path.to_str().unwrap(), None, &SimTrackerSettings::default(), None).unwrap()
    }

    #[test]
    fn a_stream_that_ends_says_how_and_after_which_line() {
        let s = replay(
            "runs-out",
            "{\"t_s\": 0, \"tip_m\": [0, 0, 1]}\n{\"t_s\": 1, \"tip_m\": [0, 0, 1]}\n",
        );
        let f = FilterOptions {
            samples: 3,
            ..FilterOptions::default()
        };
        let e = s.measure(&f).unwrap_err();
        assert!(matches!(e, TrackError::Ended { line: 2, .. }), "{e}");
        assert!(
            e.tracker_stop()
                .unwrap()
                .ends_with("feed.jsonl: the file ran out after line 2"),
            "{e}"
        );
        // a TCP tracker that sends one line and closes its connection
        let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let spec = format!("tcp://{}", listener.local_addr().unwrap());
        let server = std::thread::spawn(move || {
            let (mut c, _) = listener.accept().unwrap();
            std::io::Write::write_all(&mut c, b"{\"t_s\": 0, \"tip_m\": [0, 0, 1]}\n").unwrap();
        });
        let s = TipStream::open(&spec, None, &SimTrackerSettings::default(), None).unwrap();
        server.join().unwrap();
        let e = s.measure(&f).unwrap_err();
        assert_eq!(
            e.tracker_stop().unwrap(),
            format!("{spec}: the tracker closed the connection after line 1"),
            "{e}"
        );
    }

    #[test]
    fn covariances_weight_the_mean_by_their_inverses() {
        // Two samples 3 mm apart in x; the second's variance is 4 times the first's on
        // every axis. Weights 1 and 1/4: x = (0 + 3 / 4) / (5 / 4) = 0.6 mm, where the
        // plain mean is 1.5 mm (0.9 mm further); the variance of the mean is
        // (1 + 1/4)^-1 = 0.8 of the first's.
        let v = 1e-6;
        let text = format!(
            "{{\"t_s\": 0, \"tip_m\": [0, 0, 0.7], \"cov_m2\": [[{v},0,0],[0,{v},0],[0,0,{v}]]}}\n\
             {{\"t_s\": 1, \"tip_m\": [0.003, 0, 0.7], \"cov_m2\": [[{w},0,0],[0,{w},0],[0,0,{w}]]}}\n\
             {{\"t_s\": 2, \"tip_m\": [0, 0, 0.7], \"cov_m2\": [[{v},0,0],[0,{v},0],[0,0,{v}]]}}\n\
             {{\"t_s\": 3, \"tip_m\": [0.003, 0, 0.7]}}\n",
            w = 4.0 * v
        );
        let s = replay("weighted", &text);
        let f = FilterOptions {
            samples: 2,
            ..FilterOptions::default()
        };
        let m = s.measure_tip(&f).unwrap();
        assert!((m.measurement.tip_m[0] - 0.6e-3).abs() < 1e-12, "{m:?}");
        assert!((m.measurement.tip_m[2] - 0.7).abs() < 1e-12, "{m:?}");
        let c = m.cov_m2.unwrap();
        for (i, row) in c.iter().enumerate() {
            for (j, x) in row.iter().enumerate() {
                let want = if i == j { 0.8 * v } else { 0.0 };
                assert!((x - want).abs() < 1e-18, "cov[{i}][{j}] = {x}");
            }
        }
        assert!((m.measurement.standard_error_m - (0.8 * v).sqrt()).abs() < 1e-12);
        // one sample without a covariance: the plain mean, with the scatter's covariance
        // (pooled variance over the axes: (2 x 1.5^2 mm^2) / (3 x 1), over n = 2)
        let m = s.measure_tip(&f).unwrap();
        assert!((m.measurement.tip_m[0] - 1.5e-3).abs() < 1e-12, "{m:?}");
        let se2 = 2.0 * 1.5e-3f64.powi(2) / 3.0 / 2.0;
        assert!((m.cov_m2.unwrap()[1][1] - se2).abs() < 1e-15, "{m:?}");
        assert_eq!(m.cov_m2.unwrap()[0][1], 0.0);
    }

    #[test]
    fn a_correlated_covariance_moves_the_mean_along_its_long_axis() {
        // Sample A at the origin with an isotropic variance v; sample B at (3, 0, 0) mm
        // whose covariance has variances 2v on x and y and covariance 1.5v between them.
        // By hand: B^-1 on the xy block is [[2, -1.5], [-1.5, 2]] / (1.75 v); with A^-1 =
        // I / v the information is [[3.75, -1.5], [-1.5, 3.75]] / (1.75 v) and the
        // weighted sum B^-1 (3, 0) mm = (6, -4.5) mm / (1.75 v).
        let v = 1e-6;
        let text = format!(
            "{{\"t_s\": 0, \"tip_m\": [0, 0, 0.7], \"cov_m2\": [[{v},0,0],[0,{v},0],[0,0,{v}]]}}\n\
             {{\"t_s\": 1, \"tip_m\": [0.003, 0, 0.7], \"cov_m2\": [[{a},{b},0],[{b},{a},0],[0,0,{v}]]}}\n",
            a = 2.0 * v,
            b = 1.5 * v
        );
        let s = replay("correlated", &text);
        let f = FilterOptions {
            samples: 2,
            ..FilterOptions::default()
        };
        let m = s.measure_tip(&f).unwrap().measurement;
        // [[3.75, -1.5], [-1.5, 3.75]] (x, y) = (6, -4.5) mm: det = 11.8125,
        // x = (3.75 x 6 - 1.5 x 4.5) / det = 15.75 / 11.8125 = 1.3333 mm,
        // y = (-3.75 x 4.5 + 1.5 x 6) / det = -7.875 / 11.8125 = -0.6667 mm
        assert!((m.tip_m[0] - 4e-3 / 3.0).abs() < 1e-12, "{m:?}");
        assert!((m.tip_m[1] + 2e-3 / 3.0).abs() < 1e-12, "{m:?}");
        // (the plain mean would be (1.5, 0) mm)
        assert!((m.tip_m[2] - 0.7).abs() < 1e-12, "{m:?}");
    }

    #[test]
    fn a_covariance_that_is_not_positive_definite_names_the_line() {
        let text = "{\"t_s\": 0, \"tip_m\": [0, 0, 0.7], \"cov_m2\": [[1e-6,0,0],[0,1e-6,0],[0,0,1e-6]]}\n\
                    {\"t_s\": 1, \"tip_m\": [0, 0, 0.7], \"cov_m2\": [[1e-6,0,0],[0,1e-6,0],[0,0,0]]}\n";
        let s = replay("not-pd", text);
        let e = s.measure_tip(&FilterOptions::default()).unwrap_err().to_string();
        assert!(e.contains("line 2: `cov_m2`: not positive definite"), "{e}");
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
