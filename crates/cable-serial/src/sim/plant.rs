//! The tendons and encoders of one simulated section.
//!
//! Each tendon has a continuous travel `x` in encoder-edge units (wind positive). The
//! encoder produces one edge, which the firmware's CHANGE interrupt counts, whenever `x`
//! crosses an integer; the true signed position is `floor(x)` (x starts at 0.5, between
//! two edges). A move drives the tendon at a constant speed, drawn per move around the
//! configured rate; when the servo stops, the tendon coasts on by a few counts with an
//! exponential profile (time constant `coast_tau`, cut at five time constants). At rest,
//! an encoder sitting on an edge may chatter: a pair of edges with no motion, as a
//! Poisson process of the configured rate.

/// A small deterministic random generator (xorshift64*), so a simulation is reproducible
/// from its seed.
#[derive(Debug, Clone)]
pub(crate) struct Rng(u64);

impl Rng {
    pub(crate) fn new(seed: u64) -> Self {
        // SplitMix64 scrambles the seed so that nearby seeds give unrelated streams.
        let mut z = seed.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        Self((z ^ (z >> 31)) | 1)
    }

    pub(crate) fn next_u64(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    /// Uniform in [0, 1).
    pub(crate) fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box-Muller).
    pub(crate) fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.uniform();
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * core::f64::consts::PI * u2).cos()
    }

    /// Exponential with the given rate (1/s); infinite for a zero rate.
    pub(crate) fn exponential(&mut self, rate: f64) -> f64 {
        if rate > 0.0 {
            -(1.0 - self.uniform()).ln() / rate
        } else {
            f64::INFINITY
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    Idle,
    Driving { t0: f64, x0: f64, v: f64 },
    Coasting { t0: f64, x0: f64, amount: f64, tau: f64 },
}

/// One tendon with its encoder.
#[derive(Debug, Clone)]
pub(crate) struct TendonPlant {
    x: f64,
    t: f64,
    motion: Motion,
    jitter_hz: f64,
    next_chatter: f64,
    rng: Rng,
}

impl TendonPlant {
    pub(crate) fn new(t: f64, jitter_hz: f64, mut rng: Rng) -> Self {
        let next_chatter = t + rng.exponential(jitter_hz);
        Self {
            x: 0.5,
            t,
            motion: Motion::Idle,
            jitter_hz,
            next_chatter,
            rng,
        }
    }

    fn x_at(&self, t: f64) -> f64 {
        match self.motion {
            Motion::Idle => self.x,
            Motion::Driving { t0, x0, v } => x0 + v * (t - t0).max(0.0),
            Motion::Coasting { t0, x0, amount, tau } => {
                let dt = (t - t0).max(0.0);
                if dt >= 5.0 * tau {
                    x0 + amount
                } else {
                    x0 + amount * (1.0 - (-dt / tau).exp())
                }
            }
        }
    }

    /// Moves the plant to time `t` and returns the encoder edges in between.
    pub(crate) fn advance(&mut self, t: f64) -> u32 {
        if t <= self.t {
            return 0;
        }
        let x = self.x_at(t);
        let mut edges = (x.floor() - self.x.floor()).abs() as u32;
        if let Motion::Coasting { t0, tau, .. } = self.motion {
            if t - t0 >= 5.0 * tau {
                self.motion = Motion::Idle;
            }
        }
        // Chatter only at rest: a pair of edges each time.
        while self.next_chatter <= t {
            if self.motion == Motion::Idle {
                edges += 2;
            }
            self.next_chatter += self.rng.exponential(self.jitter_hz);
        }
        self.x = x;
        self.t = t;
        edges
    }

    /// Starts driving at `v` edges per second (signed) at time `t` (after `advance(t)`).
    pub(crate) fn drive(&mut self, t: f64, v: f64) {
        self.advance(t);
        self.motion = Motion::Driving { t0: t, x0: self.x, v };
    }

    /// Stops the servo at `t`; the tendon coasts on by `amount` edges (signed).
    pub(crate) fn stop(&mut self, t: f64, amount: f64, tau: f64) {
        self.advance(t);
        self.motion = if amount != 0.0 && tau > 0.0 {
            Motion::Coasting {
                t0: t,
                x0: self.x,
                amount,
                tau,
            }
        } else {
            Motion::Idle
        };
    }

    /// Whether the tendon is moving (driven or coasting).
    pub(crate) fn is_moving(&self) -> bool {
        self.motion != Motion::Idle
    }

    /// The true signed position (edges, wind positive) at the last `advance`.
    pub(crate) fn position(&self) -> i64 {
        self.x.floor() as i64
    }

    /// A draw from the plant's generator.
    pub(crate) fn rng(&mut self) -> &mut Rng {
        &mut self.rng
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drive_counts_edges_and_position() {
        let mut p = TendonPlant::new(0.0, 0.0, Rng::new(1));
        p.drive(0.0, 100.0);
        let e = p.advance(0.2);
        assert_eq!(e, 20);
        assert_eq!(p.position(), 20);
        p.stop(0.2, 3.0, 0.03);
        assert!(p.is_moving());
        let e = p.advance(1.0);
        assert_eq!(e, 3);
        assert!(!p.is_moving());
        p.drive(1.0, -100.0);
        let e = p.advance(1.2);
        p.stop(1.2, 0.0, 0.03);
        assert_eq!(e, 20);
        assert_eq!(p.position(), 3);
    }

    #[test]
    fn chatter_adds_edge_pairs_at_rest_only() {
        let mut p = TendonPlant::new(0.0, 50.0, Rng::new(7));
        let e = p.advance(10.0);
        assert_eq!(e % 2, 0);
        // 500 expected; a Poisson count is within 5 sigma of it.
        assert!((400..=600).contains(&(e / 2)), "{e}");
        assert_eq!(p.position(), 0);
    }

    #[test]
    fn rng_is_reproducible_and_spread() {
        let mut a = Rng::new(3);
        let mut b = Rng::new(3);
        let xs: Vec<f64> = (0..1000).map(|_| a.uniform()).collect();
        let ys: Vec<f64> = (0..1000).map(|_| b.uniform()).collect();
        assert_eq!(xs, ys);
        let mean = xs.iter().sum::<f64>() / 1000.0;
        assert!((mean - 0.5).abs() < 0.05, "{mean}");
        let n: Vec<f64> = (0..4000).map(|_| a.normal()).collect();
        let m = n.iter().sum::<f64>() / 4000.0;
        let v = n.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / 4000.0;
        assert!(m.abs() < 0.1 && (v - 1.0).abs() < 0.1, "{m} {v}");
    }
}
