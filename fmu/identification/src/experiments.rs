//! The paper's experiments, generated on the heating plant (DESIGN section 5 parameters
//! or any others): random excitation over the full range (Fig. 3), one experiment inside
//! each regime, and step series for the steady-state map.
//!
//! Excitation: piecewise-constant levels, uniform in the range, each held for a random
//! time of 2 to 20 s (a few time constants at most, so that the slow dynamics show); the
//! fan voltage changes in the same way, independently.

use thermal_physics::{GaussianNoise, HeatingPlant, PlantError, PlantParameters};

use crate::data::Experiment;
use crate::multiple::Regime;

/// Sample time of every experiment (s).
pub const SAMPLE_TIME: f64 = 0.1;

/// Random piecewise-constant levels in `[low, high]`, each held for a uniform random
/// number of samples in `hold` (at least one).
fn random_levels(
    noise: &mut GaussianNoise,
    samples: usize,
    [low, high]: [f64; 2],
    hold: [f64; 2],
) -> Vec<f64> {
    let mut levels = Vec::with_capacity(samples);
    while levels.len() < samples {
        let level = low + (high - low) * noise.uniform();
        let held = ((hold[0] + (hold[1] - hold[0]) * noise.uniform()) as usize).max(1);
        levels.extend(std::iter::repeat_n(level, held));
    }
    levels.truncate(samples);
    levels
}

/// Holds of Fig. 3: 2 to 20 s.
const FIG3_HOLD: [f64; 2] = [20.0, 200.0];

/// Ramps between random levels in `[low, high]`, each 30 to 120 s long.
fn random_ramps(noise: &mut GaussianNoise, samples: usize, [low, high]: [f64; 2]) -> Vec<f64> {
    let mut signal = vec![low + (high - low) * noise.uniform()];
    while signal.len() < samples {
        let (from, to) = (
            *signal.last().expect("not empty"),
            low + (high - low) * noise.uniform(),
        );
        let length = (300.0 + 900.0 * noise.uniform()) as usize;
        signal.extend((1..=length).map(|i| from + (to - from) * i as f64 / length as f64));
    }
    signal.truncate(samples);
    signal
}

/// Runs the plant on given inputs from rest at the first input pair.
pub fn run_plant(
    parameters: &PlantParameters,
    u: Vec<f64>,
    v: Vec<f64>,
) -> Result<Experiment, PlantError> {
    let mut plant = HeatingPlant::at_rest(parameters.clone(), SAMPLE_TIME, u[0], v[0])?;
    let mut y = Vec::with_capacity(u.len());
    for (&uk, &vk) in u.iter().zip(&v) {
        y.push(plant.output());
        plant.step(uk, vk);
    }
    let time = (0..u.len()).map(|k| k as f64 * SAMPLE_TIME).collect();
    Ok(Experiment { time, u, v, y })
}

/// The inputs `(u, v)` of an experiment, before it runs on a plant or a rig.
pub type Inputs = (Vec<f64>, Vec<f64>);

/// Random excitation of `samples` samples inside `regime` (the full range is a regime too).
pub fn random_inputs(regime: &Regime, samples: usize, seed: u64) -> Inputs {
    let mut noise = GaussianNoise::new(seed);
    let u = random_levels(&mut noise, samples, regime.u, FIG3_HOLD);
    let v = random_levels(&mut noise, samples, regime.v, FIG3_HOLD);
    (u, v)
}

/// [`random_inputs`] run on the plant.
pub fn random_experiment(
    parameters: &PlantParameters,
    regime: &Regime,
    samples: usize,
    seed: u64,
) -> Result<Experiment, PlantError> {
    let (u, v) = random_inputs(regime, samples, seed);
    run_plant(parameters, u, v)
}

/// Random levels in `[low, high]`, each held for a log-uniform random time between
/// `hold[0]` and `hold[1]` samples: every time scale from the fastest to the slowest.
fn broadband_levels(
    noise: &mut GaussianNoise,
    samples: usize,
    [low, high]: [f64; 2],
    hold: [f64; 2],
) -> Vec<f64> {
    let mut levels = Vec::with_capacity(samples);
    while levels.len() < samples {
        let level = low + (high - low) * noise.uniform();
        let held = (hold[0] * (hold[1] / hold[0]).powf(noise.uniform()))
            .round()
            .max(1.0) as usize;
        levels.extend(std::iter::repeat_n(level, held));
    }
    levels.truncate(samples);
    levels
}

/// Broadband excitation over the full range for estimation: heater levels held 0.1 to
/// 20 s, fan levels held 1 to 60 s, each hold log-uniform (the validation shapes each
/// hold for times of one narrow band instead).
pub fn broadband_inputs(samples: usize, seed: u64) -> Inputs {
    let mut noise = GaussianNoise::new(seed);
    let u = broadband_levels(&mut noise, samples, FULL_RANGE.u, [1.0, 200.0]);
    let v = broadband_levels(&mut noise, samples, FULL_RANGE.v, [10.0, 600.0]);
    (u, v)
}

/// How the heater voltage of a validation experiment moves.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Shape {
    /// The random excitation of Fig. 3 (levels held 2 to 20 s).
    Fig3,
    /// Random levels held 1 to 5 s.
    HeldSteps,
    /// Random levels held 0.2 to 1.2 s: the weights move quickly.
    FastSteps,
    /// Slow ramps between random levels, 30 to 120 s each.
    Ramps,
}

/// What the fan does in a validation experiment.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub enum Fan {
    /// Held at one voltage throughout.
    Constant(f64),
    /// Random levels in [3, 5] V held 10 to 60 s.
    Random,
}

impl Shape {
    pub const ALL: [Shape; 4] = [
        Shape::Fig3,
        Shape::HeldSteps,
        Shape::FastSteps,
        Shape::Ramps,
    ];

    pub fn describe(self) -> &'static str {
        match self {
            Shape::Fig3 => "Fig. 3 excitation (held 2-20 s)",
            Shape::HeldSteps => "steps held 1-5 s",
            Shape::FastSteps => "fast steps held 0.2-1.2 s",
            Shape::Ramps => "ramps of 30-120 s",
        }
    }

    /// A short name, for file names.
    pub fn name(self) -> &'static str {
        match self {
            Shape::Fig3 => "fig3",
            Shape::HeldSteps => "held_steps",
            Shape::FastSteps => "fast_steps",
            Shape::Ramps => "ramps",
        }
    }
}

impl Fan {
    /// The fan settings every validation shape is run at.
    pub const ALL: [Fan; 3] = [Fan::Constant(3.25), Fan::Constant(4.75), Fan::Random];

    pub fn describe(self) -> String {
        match self {
            Fan::Constant(v) => format!("fan {v} V"),
            Fan::Random => "fan random, held 10-60 s".to_owned(),
        }
    }
}

/// [`shaped_inputs`] run on the plant.
pub fn shaped_experiment(
    parameters: &PlantParameters,
    shape: Shape,
    fan: Fan,
    samples: usize,
    seed: u64,
) -> Result<Experiment, PlantError> {
    let (u, v) = shaped_inputs(shape, fan, samples, seed);
    run_plant(parameters, u, v)
}

/// A validation experiment of `shape` over the full heater range with `fan`.
pub fn shaped_inputs(shape: Shape, fan: Fan, samples: usize, seed: u64) -> Inputs {
    let mut noise = GaussianNoise::new(seed);
    let range = FULL_RANGE.u;
    let u = match shape {
        Shape::Fig3 => random_levels(&mut noise, samples, range, FIG3_HOLD),
        Shape::HeldSteps => random_levels(&mut noise, samples, range, [10.0, 50.0]),
        Shape::FastSteps => random_levels(&mut noise, samples, range, [2.0, 12.0]),
        Shape::Ramps => random_ramps(&mut noise, samples, range),
    };
    let v = match fan {
        Fan::Constant(v) => vec![v; samples],
        Fan::Random => random_levels(&mut noise, samples, FULL_RANGE.v, [100.0, 600.0]),
    };
    (u, v)
}

/// The whole operating range, u in [0, 2] V and v in [3, 5] V.
pub const FULL_RANGE: Regime = Regime {
    u: [0.0, 2.0],
    v: [3.0, 5.0],
};

/// The settled output at every `(u, v)` of a grid, each reached by a step from the last
/// and held for `hold` seconds (long enough to settle: five of the slowest time constants).
pub fn steady_state_map(
    parameters: &PlantParameters,
    us: &[f64],
    vs: &[f64],
    hold: f64,
) -> Result<Vec<Vec<f64>>, PlantError> {
    let quiet = PlantParameters {
        noise_std: 0.0,
        ..parameters.clone()
    };
    let mut plant = HeatingPlant::at_rest(quiet, SAMPLE_TIME, us[0], vs[0])?;
    let steps = (hold / SAMPLE_TIME).round() as usize;
    Ok(vs
        .iter()
        .map(|&v| {
            us.iter()
                .map(|&u| {
                    for _ in 0..steps {
                        plant.step(u, v);
                    }
                    plant.output()
                })
                .collect()
        })
        .collect())
}
