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

/// Random piecewise-constant levels in `[low, high]`, held 2 to 20 s each.
fn random_levels(noise: &mut GaussianNoise, samples: usize, [low, high]: [f64; 2]) -> Vec<f64> {
    let mut levels = Vec::with_capacity(samples);
    while levels.len() < samples {
        let level = low + (high - low) * noise.uniform();
        let hold = (20.0 + 180.0 * noise.uniform()) as usize;
        levels.extend(std::iter::repeat_n(level, hold));
    }
    levels.truncate(samples);
    levels
}

/// Runs the plant on given inputs from rest at the first input pair.
pub fn run_plant(parameters: &PlantParameters, u: Vec<f64>, v: Vec<f64>) -> Result<Experiment, PlantError> {
    let mut plant = HeatingPlant::at_rest(parameters.clone(), SAMPLE_TIME, u[0], v[0])?;
    let mut y = Vec::with_capacity(u.len());
    for (&uk, &vk) in u.iter().zip(&v) {
        y.push(plant.output());
        plant.step(uk, vk);
    }
    let time = (0..u.len()).map(|k| k as f64 * SAMPLE_TIME).collect();
    Ok(Experiment { time, u, v, y })
}

/// Random excitation of `samples` samples inside `regime` (the full range is a regime too).
pub fn random_experiment(parameters: &PlantParameters, regime: &Regime, samples: usize, seed: u64) -> Result<Experiment, PlantError> {
    let mut noise = GaussianNoise::new(seed);
    let u = random_levels(&mut noise, samples, regime.u);
    let v = random_levels(&mut noise, samples, regime.v);
    run_plant(parameters, u, v)
}

/// The whole operating range, u in [0, 2] V and v in [3, 5] V.
pub const FULL_RANGE: Regime = Regime { u: [0.0, 2.0], v: [3.0, 5.0] };

/// The settled output at every `(u, v)` of a grid, each reached by a step from the last
/// and held for `hold` seconds (long enough to settle: five of the slowest time constants).
pub fn steady_state_map(parameters: &PlantParameters, us: &[f64], vs: &[f64], hold: f64) -> Result<Vec<Vec<f64>>, PlantError> {
    let quiet = PlantParameters { noise_std: 0.0, ..parameters.clone() };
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
