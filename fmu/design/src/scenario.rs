//! Closed-loop scenarios that cross the regimes: setpoint steps up and down anywhere in a
//! range, and fan pulses up and down at random times around a nominal fan voltage, drawn
//! from a seed; and the measures of a run over its step windows.
//!
//! A scenario of `steps` setpoint steps: the loop starts at rest at the first setpoint, held
//! [`LEAD_IN`] s;
//! each later setpoint is drawn uniformly in the range, at least [`MIN_STEP`] from the one
//! before, and held for 60 to 90 s. The nominal fan voltage is drawn in [3.5, 4.5] V. Inside
//! each hold, from 20 s after the step, one fan pulse of 10 to 20 s moves the fan up or down
//! by 0.4 to 0.8 V (kept inside 3 to 5 V). A step's window runs from its step to the next.

use crate::step_response::{measure, total_variation, StepMeasures};

/// The smallest setpoint step of a generated scenario (V).
pub const MIN_STEP: f64 = 0.1;

/// The time at the first setpoint before the first step (s), unmeasured.
pub const LEAD_IN: f64 = 40.0;

/// The setpoints of the tuning scenarios (V): reachable with margin at every fan voltage
/// (the heating plant at u = 2 V holds 2.15 V at v = 5 V).
pub const SETPOINT_RANGE: [f64; 2] = [1.2, 1.85];

/// The seeds of the tuning scenarios; the tests judge on others.
pub const TUNING_SEEDS: [u64; 4] = [1, 2, 3, 4];

/// The tuning scenarios: four of four setpoint steps each, with a fan pulse after each step.
pub fn tuning_scenarios(sample_time: f64) -> Vec<Scenario> {
    TUNING_SEEDS
        .iter()
        .map(|&seed| Scenario::generate(seed, 4, SETPOINT_RANGE, sample_time))
        .collect()
}

/// A setpoint and fan schedule, sampled.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Scenario {
    pub samples: usize,
    /// `(first sample, setpoint)`: each holds until the next.
    pub setpoints: Vec<(usize, f64)>,
    pub fan_nominal: f64,
    /// `(first sample, samples, fan voltage)` of each pulse.
    pub pulses: Vec<(usize, usize, f64)>,
}

/// A small deterministic generator (splitmix64), so that a seed fixes a scenario.
struct Draw(u64);

impl Draw {
    fn uniform(&mut self, low: f64, high: f64) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        low + (high - low) * ((z >> 11) as f64 / (1u64 << 53) as f64)
    }

    fn sign(&mut self) -> f64 {
        if self.uniform(0.0, 1.0) < 0.5 {
            -1.0
        } else {
            1.0
        }
    }
}

impl Scenario {
    /// The scenario of `seed`: `steps` setpoint steps in `range` (V), sample time `t`.
    pub fn generate(seed: u64, steps: usize, [low, high]: [f64; 2], t: f64) -> Scenario {
        let mut draw = Draw(seed);
        let at = |seconds: f64| (seconds / t).round() as usize;
        let fan_nominal = draw.uniform(3.5, 4.5);
        let mut r = draw.uniform(low, high);
        let mut setpoints = vec![(0, r)];
        let mut pulses = Vec::new();
        let mut start = at(LEAD_IN);
        for _ in 0..steps {
            let next = loop {
                let candidate = draw.uniform(low, high);
                if (candidate - r).abs() >= MIN_STEP {
                    break candidate;
                }
            };
            r = next;
            setpoints.push((start, r));
            let hold = at(draw.uniform(60.0, 90.0));
            let pulse_start = start + at(20.0) + at(draw.uniform(0.0, 20.0));
            let pulse_length = at(draw.uniform(10.0, 20.0));
            let fan = (fan_nominal + draw.sign() * draw.uniform(0.4, 0.8)).clamp(3.0, 5.0);
            pulses.push((pulse_start, pulse_length, fan));
            start += hold;
        }
        Scenario {
            samples: start,
            setpoints,
            fan_nominal,
            pulses,
        }
    }

    /// The setpoint at sample k.
    pub fn setpoint(&self, k: usize) -> f64 {
        self.setpoints
            .iter()
            .rev()
            .find(|(start, _)| k >= *start)
            .map_or(self.setpoints[0].1, |&(_, r)| r)
    }

    /// The fan voltage at sample k.
    pub fn fan(&self, k: usize) -> f64 {
        self.pulses
            .iter()
            .find(|&&(start, length, _)| k >= start && k < start + length)
            .map_or(self.fan_nominal, |&(_, _, v)| v)
    }

    /// The window `[from, to)` (samples) of every setpoint step, with its `(r0, r1)`.
    pub fn windows(&self) -> Vec<([usize; 2], [f64; 2])> {
        self.setpoints
            .windows(2)
            .enumerate()
            .map(|(i, pair)| {
                let end = self.setpoints.get(i + 2).map_or(self.samples, |&(k, _)| k);
                ([pair[1].0, end], [pair[0].1, pair[1].1])
            })
            .collect()
    }
}

/// What a closed-loop run gives over one step window.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct WindowMeasures {
    pub step: StepMeasures,
    /// Total variation of the control signal over the window (V).
    pub variation: f64,
}

/// The measures of the output `y` and control signal `u` over each window of `scenario`;
/// the steady state is read over the last `steady_span` seconds.
pub fn window_measures(
    scenario: &Scenario,
    y: &[f64],
    u: &[f64],
    t: f64,
    steady_span: f64,
) -> Vec<WindowMeasures> {
    scenario
        .windows()
        .into_iter()
        .map(|([from, to], [r0, r1])| WindowMeasures {
            step: measure(&y[from..to], r0, r1, t, steady_span),
            // From the sample before the step, whose move into the window counts.
            variation: total_variation(u[from.saturating_sub(1)], &u[from..to]),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_generated_scenario_keeps_its_rules() {
        for seed in 0..50 {
            let s = Scenario::generate(seed, 4, [1.2, 1.85], 0.1);
            assert_eq!(s.setpoints.len(), 5);
            for pair in s.setpoints.windows(2) {
                assert!((pair[1].1 - pair[0].1).abs() >= MIN_STEP);
                assert!((1.2..=1.85).contains(&pair[1].1));
            }
            for (([from, to], _), &(start, length, fan)) in s.windows().iter().zip(&s.pulses) {
                // Each pulse lies inside its window, 20 to 40 s after the step.
                assert!(
                    start >= from + 200 && start <= from + 400 && start + length <= *to,
                    "{s:?}"
                );
                assert!((3.0..=5.0).contains(&fan));
            }
            assert_eq!(s.windows().last().unwrap().0[1], s.samples);
        }
        assert_ne!(
            Scenario::generate(1, 4, [1.2, 1.85], 0.1),
            Scenario::generate(2, 4, [1.2, 1.85], 0.1)
        );
    }

    #[test]
    fn the_total_variation_of_a_window_by_hand() {
        // One step at sample 2 of 6; u = 0, 1, 0.5, 2, 2, 1: the window [2, 6) has the move
        // into its first sample, |0.5 - 1|, then |2 - 0.5| + 0 + |1 - 2|: 0.5 + 2.5 = 3.0.
        // The move before, |1 - 0|, belongs to the hold before the step.
        let s = Scenario {
            samples: 6,
            setpoints: vec![(0, 1.0), (2, 2.0)],
            fan_nominal: 4.0,
            pulses: vec![],
        };
        let m = window_measures(&s, &[1.0; 6], &[0.0, 1.0, 0.5, 2.0, 2.0, 1.0], 0.1, 0.1);
        assert!((m[0].variation - 3.0).abs() < 1e-12, "{}", m[0].variation);
    }
}
