//! A simulated tip tracker: the true tip of a simulated robot, sampled at a rate, with
//! Gaussian noise per axis, a latency and dropouts, like an electromagnetic tracker
//! (defaults 0.5 mm, 40 Hz, 25 ms). It feeds the in-process `sim` source
//! ([`crate::tip_source`]) and the TCP stream of `cable-cli sim --plant`
//! ([`TrackerServer`]).

use std::collections::VecDeque;
use std::io::Write;
use std::net::{TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};

use crate::error::{Result, TrackError};
use crate::sample::TipSample;

/// The true tip now (m, base frame), or `None` when it cannot be computed.
pub type TruthFn = Arc<dyn Fn() -> Option<[f64; 3]> + Send + Sync>;

/// How the simulated tracker measures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimTrackerSettings {
    /// Standard deviation of the Gaussian noise per axis (mm). Default 0.5.
    pub noise_mm: f64,
    /// Samples per second (Hz). Default 40.
    pub rate_hz: f64,
    /// Delay from measuring to delivering a sample (ms). Default 25.
    pub latency_ms: f64,
    /// Probability that a sample is lost. Default 0.02.
    pub dropout: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for SimTrackerSettings {
    fn default() -> Self {
        Self {
            noise_mm: 0.5,
            rate_hz: 40.0,
            latency_ms: 25.0,
            dropout: 0.02,
            seed: 16,
        }
    }
}

impl SimTrackerSettings {
    /// Checks the settings, naming the bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| TrackError::Input(m);
        if !(self.noise_mm >= 0.0 && self.noise_mm.is_finite()) {
            return Err(bad(format!(
                "tracker noise {} mm: must be finite and >= 0",
                self.noise_mm
            )));
        }
        if !(self.rate_hz > 0.0 && self.rate_hz <= 10_000.0) {
            return Err(bad(format!(
                "tracker rate {} Hz: must be in (0, 10000]",
                self.rate_hz
            )));
        }
        if !(self.latency_ms >= 0.0 && self.latency_ms <= 10_000.0) {
            return Err(bad(format!(
                "tracker latency {} ms: must be in [0, 10000]",
                self.latency_ms
            )));
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(bad(format!(
                "tracker dropout {}: must be in [0, 1)",
                self.dropout
            )));
        }
        Ok(())
    }
}

/// The measurement noise of the simulated tracker: Gaussian per axis and dropouts. The
/// one noise model, shared by the live simulated tracker and the benchmark.
#[derive(Debug, Clone)]
pub struct TrackerNoise {
    sigma_m: f64,
    dropout: f64,
    rng: SmallRng,
}

impl TrackerNoise {
    /// The noise of `settings`.
    pub fn new(settings: &SimTrackerSettings) -> Self {
        Self {
            sigma_m: settings.noise_mm * 1e-3,
            dropout: settings.dropout,
            rng: SmallRng::seed_from_u64(settings.seed),
        }
    }

    /// A measurement of `truth`, or `None` when the sample drops out.
    pub fn measure(&mut self, truth: [f64; 3]) -> Option<[f64; 3]> {
        if self.dropout > 0.0 && self.rng.random::<f64>() < self.dropout {
            return None;
        }
        let mut out = truth;
        for v in &mut out {
            *v += self.sigma_m * self.normal();
        }
        Some(out)
    }

    /// A standard normal draw (Box-Muller).
    fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.rng.random::<f64>();
        let u2 = self.rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }

    /// The covariance each sample reports (m^2): sigma^2 I.
    pub fn covariance(&self) -> [[f64; 3]; 3] {
        let v = self.sigma_m * self.sigma_m;
        [[v, 0.0, 0.0], [0.0, v, 0.0], [0.0, 0.0, v]]
    }
}

/// Runs the simulated tracker until `stop`: every 1/rate a measurement of `truth`, handed
/// to `sink` one latency later (time stamps in seconds since `epoch`, at the moment of
/// measuring). `sink` returns false to stop.
pub(crate) fn run(
    truth: &TruthFn,
    settings: &SimTrackerSettings,
    epoch: Instant,
    stop: &AtomicBool,
    mut sink: impl FnMut(TipSample) -> bool,
) {
    let mut noise = TrackerNoise::new(settings);
    let period = Duration::from_secs_f64(1.0 / settings.rate_hz);
    let latency = Duration::from_secs_f64(settings.latency_ms * 1e-3);
    let mut pending: VecDeque<(Instant, TipSample)> = VecDeque::new();
    let mut next = Instant::now();
    while !stop.load(Ordering::Acquire) {
        let now = Instant::now();
        if now >= next {
            next += period;
            if next < now {
                next = now + period;
            }
            if let Some(tip_m) = truth().and_then(|t| noise.measure(t)) {
                pending.push_back((
                    now + latency,
                    TipSample {
                        t_s: now.duration_since(epoch).as_secs_f64(),
                        tip_m,
                        // an exact tracker (no noise) knows no covariance to weight by
                        cov_m2: (settings.noise_mm > 0.0).then(|| noise.covariance()),
                        frame: None,
                    },
                ));
            }
        }
        while pending.front().is_some_and(|(at, _)| *at <= now) {
            let (_, s) = pending.pop_front().expect("checked");
            if !sink(s) {
                return;
            }
        }
        let wake = pending.front().map_or(next, |(at, _)| (*at).min(next));
        let wait = wake
            .saturating_duration_since(Instant::now())
            .min(Duration::from_millis(20));
        std::thread::sleep(wait);
    }
}

/// The simulated tracker on a localhost TCP port: every client that connects receives
/// the samples as lines of the schema. Stops when dropped.
#[derive(Debug)]
pub struct TrackerServer {
    port: u16,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

impl TrackerServer {
    /// Binds 127.0.0.1 on a free port and starts streaming `truth`.
    pub fn spawn(truth: TruthFn, settings: SimTrackerSettings) -> Result<Self> {
        settings.validate()?;
        let listener = TcpListener::bind("127.0.0.1:0").map_err(TrackError::io("tracker: bind 127.0.0.1"))?;
        let port = listener
            .local_addr()
            .map_err(TrackError::io("tracker: local address"))?
            .port();
        listener
            .set_nonblocking(true)
            .map_err(TrackError::io("tracker: listener"))?;
        let stop = Arc::new(AtomicBool::new(false));
        let clients: Arc<Mutex<Vec<TcpStream>>> = Arc::default();
        let accept = {
            let (stop, clients) = (Arc::clone(&stop), Arc::clone(&clients));
            std::thread::Builder::new()
                .name("tracker-accept".into())
                .spawn(move || {
                    while !stop.load(Ordering::Acquire) {
                        match listener.accept() {
                            Ok((s, _)) => {
                                let _ = s.set_nodelay(true);
                                let _ = s.set_write_timeout(Some(Duration::from_millis(200)));
                                clients.lock().unwrap_or_else(|p| p.into_inner()).push(s);
                            }
                            Err(_) => std::thread::sleep(Duration::from_millis(10)),
                        }
                    }
                })
                .map_err(TrackError::io("tracker: thread"))?
        };
        let stream = {
            let (stop, clients) = (Arc::clone(&stop), Arc::clone(&clients));
            let epoch = Instant::now();
            std::thread::Builder::new()
                .name("tracker-stream".into())
                .spawn(move || {
                    run(&truth, &settings, epoch, &stop, |s| {
                        let line = s.to_line() + "\n";
                        let mut c = clients.lock().unwrap_or_else(|p| p.into_inner());
                        // a client that went away is dropped
                        c.retain_mut(|stream| stream.write_all(line.as_bytes()).is_ok());
                        true
                    })
                })
                .map_err(TrackError::io("tracker: thread"))?
        };
        Ok(Self {
            port,
            stop,
            threads: vec![accept, stream],
        })
    }

    /// The port.
    pub fn port(&self) -> u16 {
        self.port
    }

    /// The source spec a host passes to `--feedback`: `tcp://127.0.0.1:PORT`.
    pub fn url(&self) -> String {
        format!("tcp://127.0.0.1:{}", self.port)
    }
}

impl Drop for TrackerServer {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}
