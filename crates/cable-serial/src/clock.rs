//! Time for the driver and the simulator, so that tests can run faster than real time.
//!
//! Everything time-related in the host logic (move windows, timeouts, sample timestamps)
//! and in the simulated firmware (baud rate, 200 ms moves, reset silence) reads one
//! [`Clock`]. The default is [`RealClock`]; a [`ScaledClock`] shared by a simulator and a
//! driver runs both `speed` times faster than real time, consistently. Operating-system
//! waits (serial read timeouts) stay in real time.

use std::fmt;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A monotonic clock in seconds.
pub trait Clock: Send + Sync + fmt::Debug {
    /// Seconds since the clock's epoch (monotonic).
    fn now(&self) -> f64;

    /// Clock seconds per real second (1 for real time).
    fn speed(&self) -> f64 {
        1.0
    }

    /// Waits `seconds` of this clock.
    fn sleep(&self, seconds: f64) {
        if seconds > 0.0 {
            std::thread::sleep(Duration::from_secs_f64(seconds / self.speed()));
        }
    }
}

/// Real time, from the moment the clock was made.
#[derive(Debug, Clone, Copy)]
pub struct RealClock {
    epoch: Instant,
}

impl RealClock {
    /// A clock starting now.
    pub fn new() -> Self {
        Self {
            epoch: Instant::now(),
        }
    }
}

impl Default for RealClock {
    fn default() -> Self {
        Self::new()
    }
}

impl Clock for RealClock {
    fn now(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }
}

/// Time running `speed` times faster than real time (for tests).
#[derive(Debug, Clone, Copy)]
pub struct ScaledClock {
    epoch: Instant,
    speed: f64,
}

impl ScaledClock {
    /// A clock starting now, running `speed` times real time. Non-finite or
    /// non-positive speeds are taken as 1.
    pub fn new(speed: f64) -> Self {
        let speed = if speed.is_finite() && speed > 0.0 {
            speed
        } else {
            1.0
        };
        Self {
            epoch: Instant::now(),
            speed,
        }
    }
}

impl Clock for ScaledClock {
    fn now(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64() * self.speed
    }

    fn speed(&self) -> f64 {
        self.speed
    }
}

/// Virtual time that moves only when told to: [`Clock::sleep`] and
/// [`VirtualClock::advance`] move it forward, nothing waits. Used with
/// [`VirtualBoard`](crate::sim::VirtualBoard) for deterministic tests that run as fast as
/// the processor allows.
#[derive(Debug, Default)]
pub struct VirtualClock {
    bits: AtomicU64,
}

impl VirtualClock {
    /// A clock at 0 s.
    pub fn new() -> Self {
        Self::default()
    }

    /// Moves time forward by `seconds` (ignored unless positive and finite).
    pub fn advance(&self, seconds: f64) {
        if seconds > 0.0 && seconds.is_finite() {
            let _ = self.bits.fetch_update(Ordering::AcqRel, Ordering::Acquire, |b| {
                Some((f64::from_bits(b) + seconds).to_bits())
            });
        }
    }
}

impl Clock for VirtualClock {
    fn now(&self) -> f64 {
        f64::from_bits(self.bits.load(Ordering::Acquire))
    }

    fn speed(&self) -> f64 {
        f64::INFINITY
    }

    fn sleep(&self, seconds: f64) {
        self.advance(seconds);
    }
}

/// A shared real-time clock.
pub fn real() -> Arc<dyn Clock> {
    Arc::new(RealClock::new())
}

/// A shared clock `speed` times faster than real time.
pub fn scaled(speed: f64) -> Arc<dyn Clock> {
    Arc::new(ScaledClock::new(speed))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scaled_clock_runs_faster() {
        let c = ScaledClock::new(50.0);
        let t0 = c.now();
        c.sleep(0.5);
        let dt = c.now() - t0;
        // Sleeping never returns early; the upper bound only guards against a unit error.
        assert!(dt >= 0.5, "{dt}");
        assert!(dt < 50.0, "{dt}");
        assert_eq!(ScaledClock::new(f64::NAN).speed(), 1.0);
        assert_eq!(ScaledClock::new(-2.0).speed(), 1.0);
    }

    #[test]
    fn virtual_clock_moves_only_when_told() {
        let c = VirtualClock::new();
        assert_eq!(c.now(), 0.0);
        c.sleep(1.5);
        c.advance(f64::NAN);
        c.advance(-1.0);
        assert_eq!(c.now(), 1.5);
    }
}
