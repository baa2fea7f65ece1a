//! Tuning in the blended loop: the local controllers of a multiple-model controller (or a
//! single PID) tuned together, in closed loop with the identified multiple model (the blend
//! the NARMAX FMU runs), on a set of scenarios that cross the regimes, and the steady-state
//! map of that model, which the controller's scheduling and feedforward use.
//!
//! The cost of a set of gains is the worst, over the model and its robustness perturbations
//! (more input delay, more heating power), of the sum over every step window of every
//! scenario of: the IAE per unit step, the total variation of u per unit step weighted by
//! `effort_weight` (s), and 2 per % of overshoot beyond the bound. Given a reference
//! controller's runs on the same cases (the single PID's), the runs on the model also pay
//! for every window whose IAE or peak is not enough below the reference's and for a total
//! variation above it ([`AgainstReference`]). The search is Nelder-Mead on the logarithms
//! of the gains, from a start the caller gives, restarted once from its result.

use std::collections::VecDeque;

use multimodel::{
    equilibrium, Armax, Blending, PidFilter, Schedule, ScheduledController, ScheduledModel,
    SchedulingDelays, SteadyStateMap, Validity,
};

use crate::scenario::{window_measures, Scenario, WindowMeasures};
use crate::tuning::{nelder_mead, StepSpec};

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
        equilibrium(&self.locals, &self.validity, [u, v]).map(|y| y + self.y_offset)
    }

    /// The least-squares fit of [`SteadyStateMap`] (`u^2` on its terms) to the model's
    /// steady state on a grid of 21 x 11 points of `u` in `limits` and `v` in `[3, 5]`;
    /// with the largest error of the fitted heater voltage on the grid (V).
    pub fn fit_steady_state_map(
        &self,
        limits @ [low, high]: [f64; 2],
    ) -> Result<(SteadyStateMap, f64), String> {
        let mut points = Vec::new();
        for i in 0..=20 {
            let u = low + (high - low) * i as f64 / 20.0;
            for j in 0..=10 {
                let v = 3.0 + 2.0 * j as f64 / 10.0;
                let y = self.steady_state(u, v).ok_or_else(|| {
                    format!("the multiple model has no steady state at u = {u}, v = {v}")
                })?;
                points.push((u, v, y));
            }
        }
        let rows: Vec<f64> = points
            .iter()
            .flat_map(|&(_, v, y)| SteadyStateMap::terms(y, v))
            .collect();
        let a = nalgebra::DMatrix::from_row_slice(points.len(), 5, &rows);
        let b =
            nalgebra::DVector::from_iterator(points.len(), points.iter().map(|&(u, _, _)| u * u));
        let x = a
            .svd(true, true)
            .solve(&b, 1e-12)
            .map_err(|e| format!("steady-state map fit: {e}"))?;
        let map = SteadyStateMap {
            c: [x[0], x[1], x[2], x[3], x[4]],
        };
        let largest = points
            .iter()
            .map(|&(u, v, y)| (map.heater_voltage(y, v, limits) - u).abs())
            .fold(0.0, f64::max);
        Ok((map, largest))
    }

    /// The model as a plant in a loop, at rest under `(u, v)`.
    pub fn plant(&self, u: f64, v: f64) -> impl LoopPlant {
        Simulated::at_rest(self, Perturbation::NONE, u, v)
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

/// The model in a loop: its state, with `delay` extra samples on the heater input, and the
/// heater voltage scaled by `heater_scale` on its way into the model.
struct Simulated {
    y_offset: f64,
    blend: ScheduledModel,
    delayed: VecDeque<f64>,
    heater_scale: f64,
}

impl Simulated {
    /// At rest under `u` (as the model feels it, scaled) and `v`.
    fn at_rest(model: &PlantModel, perturbation: Perturbation, u: f64, v: f64) -> Self {
        let heater_scale = perturbation.heater_power.sqrt();
        let felt = [u * heater_scale, v];
        let rest = model.steady_state(felt[0], v).unwrap_or(model.y_offset) - model.y_offset;
        let blend = ScheduledModel::at_rest(
            &model.locals,
            model.validity.clone(),
            model.delays,
            rest,
            felt,
        );
        Simulated {
            y_offset: model.y_offset,
            blend,
            delayed: std::iter::repeat_n(u, perturbation.delay + 1).collect(),
            heater_scale,
        }
    }

    /// The inputs of the current sample as the model feels them: the heater input held from the last.
    fn inputs(&self, v: f64) -> [f64; 2] {
        [
            *self.delayed.back().expect("never empty") * self.heater_scale,
            v,
        ]
    }
}

/// A plant in the closed loop: the output of the current sample, then one sample on.
pub trait LoopPlant {
    /// The output of the current sample at fan voltage `v`.
    fn output(&mut self, v: f64) -> f64;
    /// Moves on with the heater voltage `u` applied from now (`y`, `v`: the current sample's).
    fn advance(&mut self, y: f64, u: f64, v: f64);
}

impl LoopPlant for Simulated {
    fn output(&mut self, v: f64) -> f64 {
        let inputs = self.inputs(v);
        self.y_offset + self.blend.output(inputs)
    }

    fn advance(&mut self, y: f64, u: f64, v: f64) {
        let inputs = self.inputs(v);
        self.blend.advance(y - self.y_offset, inputs);
        self.delayed.push_front(u);
        self.delayed.pop_back();
    }
}

/// A robustness case: the model with `delay` more samples on the heater input and
/// `heater_power` times the heating power. The heating power goes with the square of the
/// heater voltage, and the identified local models carry that square in their blend (their
/// intercepts), not in their heater coefficients, so the voltage into the model is scaled
/// by `sqrt(heater_power)`, weights and all: what a heater element of 1.5 times the
/// conductance does to the real plant.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Perturbation {
    pub delay: usize,
    pub heater_power: f64,
}

impl Perturbation {
    pub const NONE: Perturbation = Perturbation {
        delay: 0,
        heater_power: 1.0,
    };
}

/// `y` as an A/D converter of step `resolution` (V) gives it; exact for 0.
fn measured(y: f64, resolution: f64) -> f64 {
    if resolution > 0.0 {
        (y / resolution).round() * resolution
    } else {
        y
    }
}

/// One closed-loop run: the output and the control signal at every sample. Each sample
/// the controller sees `r(k), v(k)` and `y(k)` rounded to `resolution` (V; 0: exact), and
/// its `u(k)` acts from the next sample on (the heating plant has no feedthrough).
pub fn run_loop(
    plant: &mut impl LoopPlant,
    mut controller: ScheduledController,
    scenario: &Scenario,
    resolution: f64,
) -> (Vec<f64>, Vec<f64>) {
    let mut ys = Vec::with_capacity(scenario.samples);
    let mut us = Vec::with_capacity(scenario.samples);
    for k in 0..scenario.samples {
        let (r, v) = (scenario.setpoint(k), scenario.fan(k));
        let y = plant.output(v);
        let inputs = [r, measured(y, resolution), v];
        let (_, out) = controller.output(inputs);
        controller.advance(inputs);
        plant.advance(y, out.u, v);
        ys.push(y);
        us.push(out.u);
    }
    (ys, us)
}

/// One closed-loop run on `model` under `perturbation`, starting at rest at the
/// controller's `u_start` and the scenario's first fan voltage ([`run_loop`]).
pub fn simulate(
    model: &PlantModel,
    perturbation: Perturbation,
    controller: ScheduledController,
    scenario: &Scenario,
    resolution: f64,
) -> (Vec<f64>, Vec<f64>) {
    let mut plant = Simulated::at_rest(model, perturbation, controller.u_previous, scenario.fan(0));
    run_loop(&mut plant, controller, scenario, resolution)
}

/// How a run is judged against a reference controller's run on the same model and
/// scenario, window by window (the target: a lower IAE and a peak no higher on
/// every window, at most 1.2 times the total variation): the penalties added to the cost.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct AgainstReference {
    /// Each window's IAE ratio to the reference's beyond this bound costs `iae_weight` per unit.
    pub iae_ratio_bound: f64,
    pub iae_weight: f64,
    /// Each window's peak past the setpoint beyond the reference's minus this margin (% of
    /// the step) costs `peak_weight` per %.
    pub peak_margin: f64,
    pub peak_weight: f64,
    /// The scenario's total variation ratio to the reference's beyond this bound costs
    /// `variation_weight` per unit.
    pub variation_ratio_bound: f64,
    pub variation_weight: f64,
    /// Whether the penalties apply on the robustness perturbations too, or on the model only.
    pub on_perturbations: bool,
}

impl AgainstReference {
    /// With margins for the model's errors: the IAE at most 0.95 times the reference's, the
    /// peak 0.5 % of the step below it, the total variation at most the reference's.
    pub const HEATER: AgainstReference = AgainstReference {
        iae_ratio_bound: 0.95,
        iae_weight: 100.0,
        peak_margin: 0.5,
        peak_weight: 10.0,
        variation_ratio_bound: 1.0,
        variation_weight: 100.0,
        on_perturbations: false,
    };

    /// The penalty of one scenario's windows `run` against the reference's `reference`.
    pub fn penalty(&self, run: &[WindowMeasures], reference: &[WindowMeasures]) -> f64 {
        let windows: f64 = run
            .iter()
            .zip(reference)
            .map(|(m, p)| {
                self.iae_weight * (m.step.iae / p.step.iae - self.iae_ratio_bound).max(0.0)
                    + self.peak_weight
                        * (m.step.overshoot_percent - p.step.overshoot_percent + self.peak_margin)
                            .max(0.0)
            })
            .sum();
        let variation = |w: &[WindowMeasures]| w.iter().map(|m| m.variation).sum::<f64>();
        windows
            + self.variation_weight
                * (variation(run) / variation(reference) - self.variation_ratio_bound).max(0.0)
    }
}

/// What the closed-loop tuning judges.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LoopSpec {
    pub sample_time: f64,
    pub max_overshoot_percent: f64,
    /// Weight of the control signal's total variation (s).
    pub effort_weight: f64,
    /// Perturbations the design must also survive.
    pub robustness: &'static [Perturbation],
    /// Nelder-Mead iterations of each of the two passes.
    pub iterations: usize,
    /// The penalties against a reference controller, when the tuning is given one.
    pub against: AgainstReference,
    /// The step of the measured output the controller sees (V; 0: exact).
    pub resolution: f64,
}

impl LoopSpec {
    /// Our rule for the heater: 5 % overshoot, control variation weighted 1 s, also with
    /// 0.5 s more delay and with 1.5 times the heating power; the output measured exactly.
    pub const HEATER: LoopSpec = LoopSpec {
        sample_time: 0.1,
        max_overshoot_percent: 5.0,
        effort_weight: 1.0,
        robustness: &[
            Perturbation {
                delay: 5,
                heater_power: 1.0,
            },
            Perturbation {
                delay: 0,
                heater_power: 1.5,
            },
        ],
        iterations: 400,
        against: AgainstReference::HEATER,
        resolution: 0.0,
    };
}

/// The cost of one run's windows on their own: the sum over them of the IAE per unit
/// step, the total variation per unit step weighted by `effort_weight`, and 2 per % of
/// overshoot beyond the bound.
pub fn run_cost(scenario: &Scenario, measures: &[WindowMeasures], spec: &LoopSpec) -> f64 {
    measures
        .iter()
        .zip(scenario.windows())
        .map(|(m, (_, [r0, r1]))| {
            let step = (r1 - r0).abs();
            m.step.iae / step
                + spec.effort_weight * m.variation / step
                + 2.0 * (m.step.overshoot_percent - spec.max_overshoot_percent).max(0.0)
        })
        .sum()
}

/// A controller from one filter per local, at rest at the `(u, v)` it is given (`None`: it
/// cannot be built).
pub type Build<'a> = &'a dyn Fn(Vec<PidFilter>, [f64; 2]) -> Option<ScheduledController>;

/// The window measures of a controller on every tuning case: `[case][scenario][window]`.
pub type Measures = Vec<Vec<Vec<WindowMeasures>>>;

/// The cases a controller is tuned on: the model and its robustness perturbations (with
/// their extra delays), each on every scenario, starting at rest at the first setpoint.
pub struct TuningCases {
    model: PlantModel,
    /// The nominal case first, then [`LoopSpec::robustness`].
    cases: Vec<Perturbation>,
    scenarios: Vec<Scenario>,
    /// The heater voltage at rest at each scenario's first setpoint and fan voltage (on the model).
    starts: Vec<[f64; 2]>,
    spec: LoopSpec,
}

impl TuningCases {
    pub fn new(model: &PlantModel, scenarios: &[Scenario], spec: &LoopSpec) -> Self {
        let cases = std::iter::once(Perturbation::NONE)
            .chain(spec.robustness.iter().copied())
            .collect();
        let starts = scenarios
            .iter()
            .map(|s| {
                [
                    model.heater_voltage_at_rest(s.setpoints[0].1, s.fan(0), [0.0, 2.0]),
                    s.fan(0),
                ]
            })
            .collect();
        TuningCases {
            model: model.clone(),
            cases,
            scenarios: scenarios.to_vec(),
            starts,
            spec: *spec,
        }
    }

    /// The window measures of the controller `build` makes from `filters` on every case
    /// (`None`: it cannot be built).
    pub fn measures(&self, filters: &[PidFilter], build: Build) -> Option<Measures> {
        self.cases
            .iter()
            .map(|&perturbation| {
                self.scenarios
                    .iter()
                    .zip(&self.starts)
                    .map(|(scenario, &start)| {
                        let (y, u) = simulate(
                            &self.model,
                            perturbation,
                            build(filters.to_vec(), start)?,
                            scenario,
                            self.spec.resolution,
                        );
                        Some(window_measures(
                            scenario,
                            &y,
                            &u,
                            self.spec.sample_time,
                            5.0,
                        ))
                    })
                    .collect()
            })
            .collect()
    }

    /// The cost of `measures` on the cases `cases` (indices): per case the sum over its
    /// scenarios of [`run_cost`] and, with a reference, [`AgainstReference::penalty`]; the
    /// worst over the cases.
    fn cost(&self, measures: &Measures, reference: Option<&Measures>, cases: usize) -> f64 {
        let worst = (0..cases)
            .map(|c| {
                (0..self.scenarios.len())
                    .map(|s| {
                        let own = run_cost(&self.scenarios[s], &measures[c][s], &self.spec);
                        let judged = c == 0 || self.spec.against.on_perturbations;
                        own + reference.filter(|_| judged).map_or(0.0, |r| {
                            self.spec.against.penalty(&measures[c][s], &r[c][s])
                        })
                    })
                    .sum::<f64>()
            })
            .fold(0.0, f64::max);
        if worst.is_finite() {
            worst
        } else {
            f64::INFINITY
        }
    }

    /// Tunes `(Kp, Ki, Kd)` of every local controller together: `build` makes the
    /// controller; `start` holds the start gains; with `reference`, the penalties against
    /// that controller's measures on the same cases. Returns the gains and the nominal
    /// cost (on the model alone, without the penalties against the reference, so that it
    /// compares with the reference's own).
    pub fn tune(
        &self,
        start: &[[f64; 3]],
        build: Build,
        reference: Option<&Measures>,
    ) -> (Vec<[f64; 3]>, f64) {
        let t = self.spec.sample_time;
        let gains = |x: &[f64]| -> Vec<[f64; 3]> {
            x.chunks(3)
                .map(|g| [g[0].exp(), g[1].exp(), g[2].exp()])
                .collect()
        };
        let filters = |x: &[f64]| -> Vec<PidFilter> {
            gains(x)
                .iter()
                .map(|g| PidFilter::from_gains(g[0], g[1], g[2], t))
                .collect()
        };
        let cost = |x: &[f64], reference: Option<&Measures>, cases: usize| {
            self.measures(&filters(x), build)
                .map_or(f64::INFINITY, |m| self.cost(&m, reference, cases))
        };
        let objective = |x: &[f64]| cost(x, reference, self.cases.len());
        let x0: Vec<f64> = start
            .iter()
            .flat_map(|g| g.map(|x| x.max(1e-4).ln()))
            .collect();
        let first = nelder_mead(&objective, &x0, 0.3, self.spec.iterations);
        let best = nelder_mead(&objective, &first, 0.15, self.spec.iterations);
        let nominal = cost(&best, None, 1);
        (gains(&best), nominal)
    }
}

/// A single PID: one local controller, no scheduling (its centre is irrelevant), outputs form.
pub fn single_pid(
    limits: [f64; 2],
) -> impl Fn(Vec<PidFilter>, [f64; 2]) -> Option<ScheduledController> {
    let validity = Validity {
        centres: vec![[1.0, 4.0]],
        sigma: [1.0, 1.0],
    };
    let schedule = Schedule::unscheduled(SteadyStateMap::default());
    move |filters, at_rest| {
        ScheduledController::new(
            filters,
            limits,
            Blending::Outputs,
            validity.clone(),
            schedule,
            at_rest,
            StepSpec::HEATER.sample_time,
        )
        .ok()
    }
}

impl TuningCases {
    /// The single PID tuned from each of `starts` ([`TuningCases::tune`], [`single_pid`]),
    /// one thread each: the gains of the lowest cost, with that cost. (Nelder-Mead finds a
    /// local minimum; the single PID is the reference the multiple-model controller is
    /// judged against, so it gets the best of several starts.)
    pub fn tune_single(&self, starts: &[[f64; 3]], limits: [f64; 2]) -> ([f64; 3], f64) {
        std::thread::scope(|scope| {
            let runs: Vec<_> = starts
                .iter()
                .map(|&start| {
                    scope.spawn(move || {
                        let (gains, cost) = self.tune(&[start], &single_pid(limits), None);
                        (gains[0], cost)
                    })
                })
                .collect();
            runs.into_iter()
                .map(|run| run.join().expect("a tuning thread panicked"))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .expect("at least one start")
        })
    }
}

/// A multiple-model controller blended by `validity` in `blending` and `schedule`.
pub fn blended(
    limits: [f64; 2],
    validity: Validity,
    blending: Blending,
    schedule: Schedule,
) -> impl Fn(Vec<PidFilter>, [f64; 2]) -> Option<ScheduledController> {
    move |filters, at_rest| {
        ScheduledController::new(
            filters,
            limits,
            blending,
            validity.clone(),
            schedule,
            at_rest,
            StepSpec::HEATER.sample_time,
        )
        .ok()
    }
}

/// The validity functions of the multiple-model controller: the paper's four regimes
/// (Fig. 9), centred in the boxes u in [0, 1] or [1, 2] V by v in [3, 4] or [4, 5] V, whatever
/// grid the identified plant model has, so that the paper's D11..D22 fit the same interface;
/// widths 1.0 V along u and 0.2 V along v (the widths with which the first pass blended them).
pub fn controller_validity() -> Validity {
    Validity {
        centres: vec![[0.5, 3.5], [0.5, 4.5], [1.5, 3.5], [1.5, 4.5]],
        sigma: [1.0, 0.2],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use multimodel::{Blending, Schedule};

    fn first_order() -> PlantModel {
        // y(k) = 0.95 y(k-1) + 0.05 u(k-1) (+ 1 V offset): gain 1 everywhere.
        let m = Armax {
            a: vec![-0.95],
            b: vec![vec![0.0, 0.05], vec![0.0, 0.0]],
            intercept: 0.0,
        };
        PlantModel {
            locals: vec![m.clone(), m],
            validity: Validity {
                centres: vec![[0.5, 4.0], [1.5, 4.0]],
                sigma: [1.0, 1.0],
            },
            delays: SchedulingDelays::SAME_SAMPLE,
            y_offset: 1.0,
        }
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

    fn window(iae: f64, overshoot_percent: f64, variation: f64) -> WindowMeasures {
        let step = crate::StepMeasures {
            overshoot_percent,
            rise_time: 0.0,
            settling_time: 0.0,
            steady_state_error_percent: 0.0,
            iae,
            ise: 0.0,
        };
        WindowMeasures { step, variation }
    }

    #[test]
    fn the_penalty_against_a_reference_by_hand() {
        // Reference windows (IAE, peak %, TV): (1.0, 0, 1), (2.0, 3, 1); the run: (0.9, 1, 1.5),
        // (2.0, 2, 1.5). Window 1: IAE ratio 0.9 is below 0.95, no cost; peak 1 - 0 + 0.5 =
        // 1.5 % at 10 per %: 15. Window 2: ratio 1.0, (1.0 - 0.95) * 100 = 5; peak 2 - 3 + 0.5
        // < 0, no cost. Total variation 3 against 2: (1.5 - 1) * 100 = 50. In all 70.
        let reference = [window(1.0, 0.0, 1.0), window(2.0, 3.0, 1.0)];
        let run = [window(0.9, 1.0, 1.5), window(2.0, 2.0, 1.5)];
        assert!((AgainstReference::HEATER.penalty(&run, &reference) - 70.0).abs() < 1e-9);
        // The reference against itself pays the margins: the IAE bound, 2 * (1 - 0.95) * 100 =
        // 10, and the peak margin, 2 * 0.5 % * 10 = 10.
        assert!((AgainstReference::HEATER.penalty(&reference, &reference) - 20.0).abs() < 1e-9);
    }

    #[test]
    fn the_controller_sees_the_output_at_the_resolution() {
        // At rest at u0 = 0.5 on y_ss = 1 + u: y(0) = 1.5 = r(0). At a resolution of 0.4 V
        // the controller sees round(1.5 / 0.4) * 0.4 = 4 * 0.4 = 1.6, an error of -0.1, and
        // Kp = 1 gives u(0) = 0.5 - 0.1 = 0.4; measured exactly, u(0) = 0.5.
        let scenario = Scenario {
            samples: 2,
            setpoints: vec![(0, 1.5)],
            fan_nominal: 4.0,
            pulses: vec![],
        };
        let schedule = Schedule::unscheduled(SteadyStateMap::default());
        let model = first_order();
        let controller = || {
            ScheduledController::new(
                vec![PidFilter::from_gains(1.0, 0.0, 0.0, 0.1); 2],
                [0.0, 2.0],
                Blending::Outputs,
                model.validity.clone(),
                schedule,
                [0.5, 4.0],
                0.1,
            )
            .unwrap()
        };
        let (y, u) = simulate(&model, Perturbation::NONE, controller(), &scenario, 0.4);
        assert!(
            (y[0] - 1.5).abs() < 1e-12 && (u[0] - 0.4).abs() < 1e-12,
            "{y:?} {u:?}"
        );
        let (_, u) = simulate(&model, Perturbation::NONE, controller(), &scenario, 0.0);
        assert!((u[0] - 0.5).abs() < 1e-12, "{u:?}");
    }

    #[test]
    fn a_proportional_loop_settles_where_the_hand_calculation_says() {
        // Kp = 1, no integral, on y_ss = 1 + u: from rest at u0 = 0.5 (y = 1.5, zero error),
        // a setpoint of 1.9 gives u = 0.5 + (1.9 - y) in the outputs form, so at rest
        // y = 1 + 0.5 + 1.9 - y: y = 1.7.
        let scenario = Scenario {
            samples: 3000,
            setpoints: vec![(0, 1.5), (10, 1.9)],
            fan_nominal: 4.0,
            pulses: vec![],
        };
        let filter = PidFilter::from_gains(1.0, 0.0, 0.0, 0.1);
        let schedule = Schedule::unscheduled(SteadyStateMap::default());
        let model = first_order();
        let controller = ScheduledController::new(
            vec![filter; 2],
            [0.0, 2.0],
            Blending::Outputs,
            model.validity.clone(),
            schedule,
            [0.5, 4.0],
            0.1,
        )
        .unwrap();
        let (y, _) = simulate(&model, Perturbation::NONE, controller, &scenario, 0.0);
        assert!((y[0] - 1.5).abs() < 1e-12);
        assert!((y[2999] - 1.7).abs() < 1e-6, "{}", y[2999]);
    }
}
