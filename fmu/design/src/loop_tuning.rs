//! Tuning in the blended loop: the local controllers of a multiple-model controller (or a
//! single PID) tuned together, in closed loop with the identified multiple model (the blend
//! the NARMAX FMU runs), on a set of scenarios that cross the regimes, and the steady-state
//! map of that model, which the controller's scheduling and feedforward use.
//!
//! The cost of a set of gains is the worst, over the model and its robustness perturbations
//! (more input delay, more heater gain), of the sum over every step window of every
//! scenario of: the IAE per unit step, the total variation of u per unit step weighted by
//! `effort_weight` (s), and 2 per % of overshoot beyond the bound. The search is
//! Nelder-Mead on the logarithms of the gains, from a start the caller gives (the local
//! designs), restarted once from its result.

use std::collections::VecDeque;

use multimodel::{blended_steady_state, Armax, Blending, PidFilter, Schedule, ScheduledController, ScheduledModel, Scheduling, SchedulingDelays, SteadyStateMap, Validity};

use crate::scenario::{window_measures, Scenario};
use crate::tuning::nelder_mead;

/// The identified multiple model: local models, their validity functions over `(u, v)`,
/// where they are scheduled (as the NARMAX FMU, through [`ScheduledModel`]), and the
/// output offset.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantModel {
    pub locals: Vec<Armax>,
    pub validity: Validity,
    pub delays: SchedulingDelays,
    pub y_offset: f64,
}

impl PlantModel {
    /// The output at rest under constant `(u, v)`.
    pub fn steady_state(&self, u: f64, v: f64) -> Option<f64> {
        let mut w = vec![0.0; self.locals.len()];
        self.validity.validity_weights(&[u, v], &mut w);
        blended_steady_state(&self.locals, &w, &[u, v]).map(|y| y + self.y_offset)
    }

    /// The model with its heater gain scaled by `gain`.
    fn with_heater_gain(&self, gain: f64) -> PlantModel {
        let locals = self.locals.iter().map(|m| {
            let mut b = m.b.clone();
            b[0].iter_mut().for_each(|x| *x *= gain);
            Armax { b, ..m.clone() }
        });
        PlantModel { locals: locals.collect(), ..self.clone() }
    }

    /// The least-squares fit of [`SteadyStateMap`] (`u^2` on its terms) to the model's
    /// steady state on a grid of 21 x 11 points of `u` in `limits` and `v` in `[3, 5]`;
    /// with the largest error of the fitted heater voltage on the grid (V).
    pub fn fit_steady_state_map(&self, limits @ [low, high]: [f64; 2]) -> Result<(SteadyStateMap, f64), String> {
        let mut points = Vec::new();
        for i in 0..=20 {
            let u = low + (high - low) * i as f64 / 20.0;
            for j in 0..=10 {
                let v = 3.0 + 2.0 * j as f64 / 10.0;
                let y = self.steady_state(u, v).ok_or_else(|| format!("the multiple model has no steady state at u = {u}, v = {v}"))?;
                points.push((u, v, y));
            }
        }
        let rows: Vec<f64> = points.iter().flat_map(|&(_, v, y)| SteadyStateMap::terms(y, v)).collect();
        let a = nalgebra::DMatrix::from_row_slice(points.len(), 5, &rows);
        let b = nalgebra::DVector::from_iterator(points.len(), points.iter().map(|&(u, _, _)| u * u));
        let x = a.svd(true, true).solve(&b, 1e-12).map_err(|e| format!("steady-state map fit: {e}"))?;
        let map = SteadyStateMap { c: [x[0], x[1], x[2], x[3], x[4]] };
        let largest = points.iter().map(|&(u, v, y)| (map.heater_voltage(y, v, limits) - u).abs()).fold(0.0, f64::max);
        Ok((map, largest))
    }

    /// The heater voltage in `limits` that holds `y` at fan `v` (bisection on the model's
    /// steady state, which rises with u).
    pub fn heater_voltage_at_rest(&self, y: f64, v: f64, [mut low, mut high]: [f64; 2]) -> f64 {
        for _ in 0..50 {
            let mid = 0.5 * (low + high);
            if self.steady_state(mid, v).is_some_and(|at| at < y) {
                low = mid;
            } else {
                high = mid;
            }
        }
        0.5 * (low + high)
    }
}

/// The model in a loop: its state, with `delay` extra samples on the heater input.
struct Simulated {
    y_offset: f64,
    blend: ScheduledModel,
    delayed: VecDeque<f64>,
}

impl Simulated {
    fn at_rest(model: &PlantModel, delay: usize, u: f64, v: f64) -> Self {
        let rest = model.steady_state(u, v).unwrap_or(model.y_offset) - model.y_offset;
        let blend = ScheduledModel::at_rest(&model.locals, model.validity.clone(), model.delays, rest, [u, v]);
        Simulated { y_offset: model.y_offset, blend, delayed: std::iter::repeat_n(u, delay + 1).collect() }
    }

    /// The inputs of the current sample: the heater input held from the last.
    fn inputs(&self, v: f64) -> [f64; 2] {
        [*self.delayed.back().expect("never empty"), v]
    }

    /// The output of the current sample.
    fn output(&mut self, v: f64) -> f64 {
        let inputs = self.inputs(v);
        self.y_offset + self.blend.output(inputs)
    }

    /// Moves on with the heater voltage `u` applied from now.
    fn advance(&mut self, y: f64, u: f64, v: f64) {
        let inputs = self.inputs(v);
        self.blend.advance(y - self.y_offset, inputs);
        self.delayed.push_front(u);
        self.delayed.pop_back();
    }
}

/// One closed-loop run on `model` with `delay` extra samples: the output and the control
/// signal at every sample. The loop starts at rest at the first setpoint; each sample the
/// controller sees `r(k), y(k), v(k)` and its `u(k)` acts from the next sample on (the
/// heating plant has no feedthrough).
pub fn simulate(model: &PlantModel, delay: usize, mut controller: ScheduledController, scenario: &Scenario) -> (Vec<f64>, Vec<f64>) {
    let u0 = controller.u_previous;
    let mut plant = Simulated::at_rest(model, delay, u0, scenario.fan(0));
    let mut ys = Vec::with_capacity(scenario.samples);
    let mut us = Vec::with_capacity(scenario.samples);
    for k in 0..scenario.samples {
        let (r, v) = (scenario.setpoint(k), scenario.fan(k));
        let y = plant.output(v);
        let inputs = [r, y, v];
        let (_, out) = controller.output(inputs);
        controller.advance(inputs);
        plant.advance(y, out.u, v);
        ys.push(y);
        us.push(out.u);
    }
    (ys, us)
}

/// What the closed-loop tuning judges.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LoopSpec {
    pub sample_time: f64,
    pub max_overshoot_percent: f64,
    /// Weight of the control signal's total variation (s).
    pub effort_weight: f64,
    /// Perturbations the design must also survive: (extra input delay in samples, heater gain factor).
    pub robustness: &'static [(usize, f64)],
    /// Nelder-Mead iterations of each of the two passes.
    pub iterations: usize,
}

impl LoopSpec {
    /// Our rule for the heater: 5 % overshoot, control variation weighted 1 s, also with
    /// 0.5 s more delay and with 1.5 times the heater gain.
    pub const HEATER: LoopSpec = LoopSpec { sample_time: 0.1, max_overshoot_percent: 5.0, effort_weight: 1.0, robustness: &[(5, 1.0), (0, 1.5)], iterations: 400 };
}

/// The cost of one run: the sum over its windows.
pub fn run_cost(scenario: &Scenario, y: &[f64], u: &[f64], spec: &LoopSpec) -> f64 {
    let cost: f64 = window_measures(scenario, y, u, spec.sample_time, 5.0)
        .iter()
        .zip(scenario.windows())
        .map(|(m, (_, [r0, r1]))| {
            let step = (r1 - r0).abs();
            m.step.iae / step + spec.effort_weight * m.variation / step + 2.0 * (m.step.overshoot_percent - spec.max_overshoot_percent).max(0.0)
        })
        .sum();
    if cost.is_finite() { cost } else { f64::INFINITY }
}

/// A controller from one filter per local, at rest at the `(u, v)` it is given (`None`: it
/// cannot be built).
pub type Build<'a> = &'a dyn Fn(Vec<PidFilter>, [f64; 2]) -> Option<ScheduledController>;

/// The model and its robustness perturbations: (model, extra delay).
fn perturbations(model: &PlantModel, spec: &LoopSpec) -> Vec<(PlantModel, usize)> {
    std::iter::once((model.clone(), 0)).chain(spec.robustness.iter().map(|&(delay, gain)| (model.with_heater_gain(gain), delay))).collect()
}

/// The cost of the controller `build` makes from `filters`: the sum over `scenarios`, the
/// worst over `models` (with their extra delays).
fn cost_on(models: &[(PlantModel, usize)], scenarios: &[Scenario], spec: &LoopSpec, filters: &[PidFilter], build: Build) -> f64 {
    let mut worst: f64 = 0.0;
    for (m, delay) in models {
        let mut total = 0.0;
        for scenario in scenarios {
            let at_rest = [models[0].0.heater_voltage_at_rest(scenario.setpoints[0].1, scenario.fan(0), [0.0, 2.0]), scenario.fan(0)];
            let Some(controller) = build(filters.to_vec(), at_rest) else { return f64::INFINITY };
            let (y, u) = simulate(m, *delay, controller, scenario);
            total += run_cost(scenario, &y, &u, spec);
        }
        worst = worst.max(total);
    }
    worst
}

/// Tunes `(Kp, Ki, Kd)` of every local controller together: `build` makes the controller;
/// `start` holds the start gains. Returns the gains and the nominal cost.
pub fn tune_in_loop(model: &PlantModel, scenarios: &[Scenario], spec: &LoopSpec, start: &[[f64; 3]], build: Build) -> (Vec<[f64; 3]>, f64) {
    let models = perturbations(model, spec);
    let gains = |x: &[f64]| -> Vec<[f64; 3]> { x.chunks(3).map(|g| [g[0].exp(), g[1].exp(), g[2].exp()]).collect() };
    let filters = |x: &[f64]| -> Vec<PidFilter> { gains(x).iter().map(|g| PidFilter::from_gains(g[0], g[1], g[2], spec.sample_time)).collect() };
    let objective = |x: &[f64]| cost_on(&models, scenarios, spec, &filters(x), build);
    let x0: Vec<f64> = start.iter().flat_map(|g| g.map(|x| x.max(1e-4).ln())).collect();
    let first = nelder_mead(&objective, &x0, 0.3, spec.iterations);
    let best = nelder_mead(&objective, &first, 0.15, spec.iterations);
    let nominal = cost_on(&models[..1], scenarios, spec, &filters(&best), build);
    (gains(&best), nominal)
}
/// A single PID tuned in the loop from the gains `start`: one local controller, no
/// scheduling (its centre is irrelevant), outputs form. Returns its gains and nominal cost.
pub fn tune_single(model: &PlantModel, scenarios: &[Scenario], spec: &LoopSpec, start: [f64; 3], limits: [f64; 2]) -> ([f64; 3], f64) {
    let validity = Validity { centres: vec![[1.0, 4.0]], sigma: [1.0, 1.0] };
    let schedule = Schedule { scheduling: Scheduling::PreviousOutput, map: SteadyStateMap::default(), feedforward: false };
    let build = |filters: Vec<PidFilter>, at_rest: [f64; 2]| ScheduledController::new(filters, limits, Blending::Outputs, validity.clone(), schedule, at_rest).ok();
    let (gains, cost) = tune_in_loop(model, scenarios, spec, &[start], &build);
    (gains[0], cost)
}

/// The validity functions of the multiple-model controller: the paper's four regimes
/// (Fig. 9), centred in the boxes u in [0, 1] or [1, 2] V by v in [3, 4] or [4, 5] V, whatever
/// grid the identified plant model has, so that the paper's D11..D22 fit the same interface;
/// widths 1.0 V along u and 0.2 V along v (the widths with which the first pass blended them).
pub fn controller_validity() -> Validity {
    Validity { centres: vec![[0.5, 3.5], [0.5, 4.5], [1.5, 3.5], [1.5, 4.5]], sigma: [1.0, 0.2] }
}

/// The local controllers of a multiple-model controller blended by `validity`, tuned
/// together in the loop in `blending` and `schedule`, every one from the gains `start`.
/// Returns their gains and the nominal cost.
#[allow(clippy::too_many_arguments)]
pub fn tune_blend(
    model: &PlantModel,
    scenarios: &[Scenario],
    spec: &LoopSpec,
    start: [f64; 3],
    limits: [f64; 2],
    validity: &Validity,
    blending: Blending,
    schedule: Schedule,
) -> (Vec<[f64; 3]>, f64) {
    let build = |filters: Vec<PidFilter>, at_rest: [f64; 2]| ScheduledController::new(filters, limits, blending, validity.clone(), schedule, at_rest).ok();
    tune_in_loop(model, scenarios, spec, &vec![start; validity.len()], &build)
}

#[cfg(test)]
mod tests {
    use super::*;
    use multimodel::{Blending, Schedule, Scheduling};

    fn first_order() -> PlantModel {
        // y(k) = 0.95 y(k-1) + 0.05 u(k-1) (+ 1 V offset): gain 1 everywhere.
        let m = Armax { a: vec![-0.95], b: vec![vec![0.0, 0.05], vec![0.0, 0.0]], intercept: 0.0 };
        PlantModel { locals: vec![m.clone(), m], validity: Validity { centres: vec![[0.5, 4.0], [1.5, 4.0]], sigma: [1.0, 1.0] }, delays: SchedulingDelays::SAME_SAMPLE, y_offset: 1.0 }
    }

    #[test]
    fn the_fitted_map_of_a_linear_model_by_hand() {
        // y_ss = 1 + u, so the fit regresses u^2 = x^2 on x = y - 1 = u over the grid
        // x = 0, 0.1, ..., 2 (the same at every v): E[x] = 1, E[x^2] = 28.7 / 21, E[x^3] =
        // 44.1 / 21 = 2.1, slope = (E[x^3] - E[x] E[x^2]) / (E[x^2] - E[x]^2) = 2, intercept
        // E[x^2] - 2 E[x] = -0.6333. So u^2 = 2 y - 2.6333: c = [-2.6333, 0, 0, 2, 0].
        let (map, largest) = first_order().fit_steady_state_map([0.0, 2.0]).unwrap();
        let expected = [28.7 / 21.0 - 2.0 - 2.0, 0.0, 0.0, 2.0, 0.0];
        for (c, e) in map.c.iter().zip(expected) {
            assert!((c - e).abs() < 1e-8, "{map:?}");
        }
        // The worst point is u = 0 (y = 1), where u^2 = -0.6333 clamps to 0: no error; at
        // u = 0.1, sqrt(0.2 - 0.6333) clamps to 0 too: error 0.1; the largest is at u = 0.3,
        // sqrt(0.6 - 0.6333) -> 0, error 0.3.
        assert!((largest - 0.3).abs() < 1e-9, "{largest}");
        assert!((first_order().heater_voltage_at_rest(1.7, 4.0, [0.0, 2.0]) - 0.7).abs() < 1e-9);
    }

    #[test]
    fn a_proportional_loop_settles_where_the_hand_calculation_says() {
        // Kp = 1, no integral, on y_ss = 1 + u: from rest at u0 = 0.5 (y = 1.5, zero error),
        // a setpoint of 1.9 gives u = 0.5 + (1.9 - y) in the outputs form, so at rest
        // y = 1 + 0.5 + 1.9 - y: y = 1.7.
        let scenario = Scenario { samples: 3000, setpoints: vec![(0, 1.5), (10, 1.9)], fan_nominal: 4.0, pulses: vec![] };
        let filter = PidFilter::from_gains(1.0, 0.0, 0.0, 0.1);
        let schedule = Schedule { scheduling: Scheduling::PreviousOutput, map: SteadyStateMap::default(), feedforward: false };
        let model = first_order();
        let controller = ScheduledController::new(vec![filter; 2], [0.0, 2.0], Blending::Outputs, model.validity.clone(), schedule, [0.5, 4.0]).unwrap();
        let (y, _) = simulate(&model, 0, controller, &scenario);
        assert!((y[0] - 1.5).abs() < 1e-12);
        assert!((y[2999] - 1.7).abs() < 1e-6, "{}", y[2999]);
    }
}
