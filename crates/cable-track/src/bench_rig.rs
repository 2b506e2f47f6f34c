//! The simulated rig of the closed-loop benchmark and its goal test (issue 16): a plant
//! (the true robot, from one calibration) moved by an ideal count-exact actuator or by
//! the quantised moves of the built-in D.9 board, measured by the simulated tracker's
//! noise, and random reachable targets. The plant's truth is read directly, so a result
//! is scored by its TRUE tip error, not by what the tracker saw.

use std::cell::RefCell;
use std::rc::Rc;

use cable_core::IkSolver;
use cable_serial::sim::SimConfig;
use rand::rngs::SmallRng;
use rand::{RngExt, SeedableRng};

use crate::closed_loop::{Actuator, TipMeter};
use crate::sim_tracker::TrackerNoise;
use crate::tip_source::Measurement;
use crate::Result;

/// The plant's tip at counts (m). Panics where the plant has no tip: the rig only moves
/// inside the supported region.
pub fn true_tip(plant: &IkSolver<f64>, counts: &[f64]) -> [f64; 3] {
    let v = plant
        .robot()
        .tip(counts)
        .expect("the plant's tip at supported counts");
    [v.x, v.y, v.z]
}

/// Whole counts as floats.
pub fn as_f64(c: &[i64]) -> Vec<f64> {
    c.iter().map(|&c| c as f64).collect()
}

/// The counts where the robot is, shared by the actuator and the meter.
pub type Where = Rc<RefCell<Vec<i64>>>;

/// A robot at zero counts.
pub fn at_zero(n: usize) -> Where {
    Rc::new(RefCell::new(vec![0; n]))
}

/// Moves land exactly on the commanded counts (the cable-fw firmware's moves).
#[derive(Debug)]
pub struct ExactActuator {
    /// Where the robot is.
    pub at: Where,
}

impl Actuator for ExactActuator {
    fn counts(&mut self) -> Result<Vec<i64>> {
        Ok(self.at.borrow().clone())
    }
    fn move_to(&mut self, counts: &[i64]) -> Result<()> {
        *self.at.borrow_mut() = counts.to_vec();
        Ok(())
    }
}

/// The built-in D.9 board's moves: each tendon moves by whole moves (counts per move
/// with the speed noise, then the coasting, of [`SimConfig::default`]) until it is within
/// `tolerance` counts of its target; the position is the encoder's floor of the
/// continuous travel.
#[derive(Debug)]
pub struct QuantisedActuator {
    at: Where,
    travel: Vec<f64>,
    config: SimConfig,
    tolerance: f64,
    rng: SmallRng,
}

impl QuantisedActuator {
    /// At `at`, with the driver's default goto tolerance before a move was seen (half a
    /// move, rounded up) and seeded speed noise.
    pub fn new(at: Where, seed: u64) -> Self {
        let config = SimConfig::default();
        let tolerance = (config.counts_per_move[0][0] / 2.0).ceil();
        let n = at.borrow().len();
        Self {
            at,
            travel: vec![0.5; n],
            config,
            tolerance,
            rng: SmallRng::seed_from_u64(seed),
        }
    }

    fn normal(&mut self) -> f64 {
        let u1 = 1.0 - self.rng.random::<f64>();
        let u2 = self.rng.random::<f64>();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

impl Actuator for QuantisedActuator {
    fn counts(&mut self) -> Result<Vec<i64>> {
        Ok(self.at.borrow().clone())
    }
    fn move_to(&mut self, counts: &[i64]) -> Result<()> {
        for (i, &t) in counts.iter().enumerate() {
            let ch = i % 3;
            for _ in 0..1000 {
                let d = t as f64 - self.travel[i].floor();
                if d.abs() <= self.tolerance {
                    break;
                }
                let per_move = self.config.counts_per_move[ch][usize::from(d < 0.0)];
                let speed = 1.0 + self.config.speed_noise * self.normal();
                let coast = self.config.coast_counts * (1.0 + self.config.speed_noise * self.normal());
                self.travel[i] += d.signum() * (per_move * speed + coast);
            }
        }
        *self.at.borrow_mut() = self.travel.iter().map(|x| x.floor() as i64).collect();
        Ok(())
    }
}

/// The simulated tracker's noise on the plant's tip, averaged over `samples` samples as
/// `goto --feedback` does.
#[derive(Debug)]
pub struct NoisyMeter<'a> {
    /// The plant.
    pub plant: &'a IkSolver<f64>,
    /// The tracker's noise and dropouts.
    pub noise: TrackerNoise,
    /// Samples per measurement.
    pub samples: usize,
    /// Where the robot is.
    pub at: Where,
}

impl TipMeter for NoisyMeter<'_> {
    fn measure(&mut self) -> Result<Measurement> {
        let truth = true_tip(self.plant, &as_f64(&self.at.borrow()));
        let mut sum = [0.0; 3];
        let mut n = 0;
        while n < self.samples {
            if let Some(m) = self.noise.measure(truth) {
                for k in 0..3 {
                    sum[k] += m[k];
                }
                n += 1;
            }
        }
        Ok(Measurement {
            tip_m: sum.map(|s| s / n as f64),
            samples: n,
            standard_error_m: 0.0,
        })
    }
}

/// Random reachable targets: the plant's tip at continuous counts uniform in the plant's
/// count box, on a supported face drawn at random (the channels outside its pattern
/// exactly 0), kept where both calibrations support them. Returns the counts and the
/// targets (m), and the draws it took.
pub fn reachable_targets(
    plant: &IkSolver<f64>,
    model: &IkSolver<f64>,
    count: usize,
    seed: u64,
) -> (Vec<Vec<f64>>, Vec<[f64; 3]>, usize) {
    let n = plant.robot().count_len();
    let mut rng = SmallRng::seed_from_u64(seed);
    let mut counts: Vec<Vec<f64>> = Vec::new();
    let mut draws = 0;
    while counts.len() < count {
        draws += 1;
        let mut q: Vec<f64> = (0..n)
            .map(|i| {
                let l = plant.limits(i / 3).expect("limits");
                let (lo, hi) = (l.lower[i % 3], l.upper[i % 3]);
                lo + (hi - lo) * rng.random::<f64>()
            })
            .collect();
        for j in 0..n / 3 {
            let faces = plant.limits(j).expect("limits").faces;
            let choices: Vec<u8> = (0..8u8).filter(|f| faces & (1 << f) != 0).collect();
            let f = choices[(rng.random::<f64>() * choices.len() as f64) as usize % choices.len()];
            for ch in 0..3 {
                if f & (1 << ch) == 0 {
                    q[3 * j + ch] = 0.0;
                }
            }
        }
        if plant.is_supported(&q) && model.is_supported(&q) {
            counts.push(q);
        }
    }
    let targets = counts.iter().map(|q| true_tip(plant, q)).collect();
    (counts, targets, draws)
}

/// One target's closed loop on the rig.
#[derive(Debug, Clone, PartialEq)]
pub struct RigResult {
    /// The TRUE final tip error (m): the plant's tip at the final counts.
    pub true_error_m: f64,
    /// Moves made.
    pub moves: usize,
    /// How the loop ended ([`crate::LoopOutcome::name`]).
    pub outcome: &'static str,
    /// The filtered measured error after each measurement (m), the first included.
    pub measured_m: Vec<f64>,
    /// The final counts.
    pub counts: Vec<i64>,
}

/// Closes the loop to every target from zero counts on the rig: `plant` the truth, `model`
/// the controller's robot, the default simulated tracker (seeded per target) averaged as
/// `goto --feedback` does, and the actuator `actuator(at, seed)` makes.
pub fn run_targets<A: Actuator>(
    plant: &IkSolver<f64>,
    model: &IkSolver<f64>,
    targets: &[[f64; 3]],
    options: &crate::LoopOptions,
    actuator: impl Fn(Where, u64) -> A,
) -> Result<Vec<RigResult>> {
    let n = model.robot().count_len();
    let mut out = Vec::with_capacity(targets.len());
    for (i, &target) in targets.iter().enumerate() {
        let at = at_zero(n);
        let settings = crate::SimTrackerSettings {
            seed: 1000 + i as u64,
            ..crate::SimTrackerSettings::default()
        };
        let mut act = actuator(Rc::clone(&at), 5000 + i as u64);
        let mut meter = NoisyMeter {
            plant,
            noise: TrackerNoise::new(&settings),
            samples: crate::FilterOptions::default().samples,
            at: Rc::clone(&at),
        };
        let report = crate::close_loop(model, target, &mut act, &mut meter, options, &mut |_| {})?;
        out.push(RigResult {
            true_error_m: crate::closed_loop::distance(true_tip(plant, &as_f64(&report.counts)), target),
            moves: report.iterations,
            outcome: report.outcome.name(),
            measured_m: report.history.iter().map(|h| h.error_m).collect(),
            counts: report.counts,
        });
    }
    Ok(out)
}
