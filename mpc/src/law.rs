//! The control law: at each sample, the blend's prediction over the horizon linearised
//! along the last plan shifted one sample (successive linearisation, one quadratic program
//! per sample), corrected by an output disturbance so that the loop has no offset, and the
//! program's first block applied.
//!
//! At sample k the model's state holds the samples before k (run on the applied heater
//! voltages and the measured fan voltage, its own outputs fed back: a parallel model).
//! The disturbance is `d = y(k) - (y_offset + y_model(k))` (the model's output with the
//! heater held at `u(k-1)`), optionally low-pass filtered, and held over the horizon; the
//! fan voltage `v(k)` is held too. The horizon's samples are `k .. k + N - 1`: the first
//! one's output depends on `x` only through a model's direct feedthrough, if it has one. With the block values
//! `x` the predicted outputs are `y_offset + d + y_lin + S (x - x_lin)`, and the cost is
//! `sum_i (predicted_i - r)^2 + move_weight sum_j (x_j - x_(j-1))^2`, `x_(-1) = u(k-1)`:
//! `P = 2 (S'S + move_weight D'D)`, `q = 2 (S'e - move_weight u(k-1) e_0)` with `D` the
//! first differences and `e = y_offset + d + y_lin - S x_lin - r`. At rest at the
//! setpoint the moves cost nothing, so no weight biases the steady state.
//!
//! Optionally the model is not purely parallel: its own output, fed back into its past,
//! takes a share (`observer_gain`) of each sample's innovation, the measurement less the
//! disturbance and the model's output, so that the model's state follows the plant's.
//!
//! If the program has no solution, the last plan shifted one sample is applied instead,
//! and the failure is reported with the decision.

use multimodel::{equilibrium, Armax, ScheduledModel, SchedulingDelays, Validity};
use nalgebra::{DMatrix, DVector};

use crate::blocking::Blocking;
use crate::qp::{Qp, QpError};

/// The law's tuning and limits.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// `[u_min, u_max]` (V).
    pub bounds: [f64; 2],
    /// The weight of a squared move against one sample's squared error (both in V^2).
    pub move_weight: f64,
    /// The largest move from one sample to the next (V), if limited.
    pub rate: Option<f64>,
    /// The disturbance filter's gain per sample, in (0, 1]: 1 takes each sample's
    /// disturbance as it is.
    pub disturbance_gain: f64,
    /// How much of each sample's innovation (the measurement less the filtered disturbance
    /// and the model's output) the model's own past output takes, in [0, 1]: 0 runs the
    /// model in parallel to the plant, on its own outputs; 1 feeds it the measurement less
    /// the disturbance. With an unfiltered disturbance (`disturbance_gain` 1) the
    /// innovation of a model without feedthrough is 0, and the observer does nothing.
    pub observer_gain: f64,
    pub max_iterations: u32,
}

/// What the law decided for one sample's inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// The `[r, y, v]` it was decided for.
    pub inputs: [f64; 3],
    pub u: f64,
    /// The predicted output at the horizon's last sample (V).
    pub y_end: f64,
    pub iterations: u32,
    /// Why the program had no solution, when it had none (the last plan was applied).
    pub failure: Option<QpError>,
    plan: Vec<f64>,
    disturbance: f64,
}

/// The law with its state.
#[derive(Debug, Clone, PartialEq)]
pub struct Mpc {
    model: ScheduledModel,
    y_offset: f64,
    blocking: Blocking,
    starts: Vec<usize>,
    settings: Settings,
    /// The last plan, one value per horizon sample.
    plan: Vec<f64>,
    u_previous: f64,
    /// The filtered disturbance; `None` before the first sample.
    disturbance: Option<f64>,
    /// Samples whose program had no solution.
    pub failures: u32,
}

impl Mpc {
    /// The law with its model at rest under `u_start` and the fan voltage `v`; `None` when
    /// the blend has no equilibrium there.
    pub fn at_rest(
        blend: (&[Armax], Validity, SchedulingDelays),
        y_offset: f64,
        blocking: Blocking,
        settings: Settings,
        u_start: f64,
        v: f64,
    ) -> Option<Mpc> {
        let (locals, validity, delays) = blend;
        let rest = equilibrium(locals, &validity, [u_start, v])?;
        let model = ScheduledModel::at_rest(locals, validity, delays, rest, [u_start, v]);
        Some(Mpc {
            model,
            y_offset,
            starts: blocking.starts(),
            plan: vec![u_start; blocking.horizon()],
            blocking,
            settings,
            u_previous: u_start,
            disturbance: None,
            failures: 0,
        })
    }

    /// The decision for the sample whose setpoint, measurement and fan voltage are `inputs`.
    pub fn decide(&self, inputs: [f64; 3]) -> Decision {
        let [r, y, v] = inputs;
        let s = &self.settings;
        let mut model = self.model.clone();
        let measured = y - (self.y_offset + model.output([self.u_previous, v]));
        let disturbance = self
            .disturbance
            .map_or(measured, |d| d + s.disturbance_gain * (measured - d));
        let mut shifted: Vec<f64> = self.plan[1..].to_vec();
        shifted.push(self.plan[self.plan.len() - 1]);
        let x_lin =
            DVector::from_iterator(self.blocking.moves, self.starts.iter().map(|&k| shifted[k]));
        let samples: Vec<[f64; 2]> = self
            .blocking
            .block_of
            .iter()
            .map(|&j| [x_lin[j], v])
            .collect();
        let lin = self
            .model
            .linearised(&samples, &self.blocking.block_of, self.blocking.moves);
        let (n, m) = (lin.y.len(), lin.decisions);
        let sensitivity = DMatrix::from_row_slice(n, m, &lin.sensitivity);
        let level = self.y_offset + disturbance;
        let e =
            DVector::from_iterator(n, lin.y.iter().map(|y| level + y - r)) - &sensitivity * &x_lin;
        let st = sensitivity.transpose();
        let mut p = &st * &sensitivity;
        for j in 0..m {
            p[(j, j)] += s.move_weight * if j + 1 < m { 2.0 } else { 1.0 };
            if j + 1 < m {
                p[(j, j + 1)] -= s.move_weight;
                p[(j + 1, j)] -= s.move_weight;
            }
        }
        let mut q = &st * &e;
        q[0] -= s.move_weight * self.u_previous;
        // The rate limit counts from the last voltage within the bounds (u_start may lie below u_min).
        let qp = Qp {
            p: 2.0 * p,
            q: 2.0 * q,
            bounds: s.bounds,
            rate: s.rate,
            previous: self.u_previous.clamp(s.bounds[0], s.bounds[1]),
        };
        let valid = inputs.iter().all(|x| x.is_finite());
        let solved = if valid {
            qp.solve(s.max_iterations)
        } else {
            Err(QpError::NotFinite)
        };
        let fallback = || x_lin.map(|x| x.clamp(s.bounds[0], s.bounds[1]));
        let (x, iterations, failure) = match solved {
            Ok(solution) => (solution.x, solution.iterations, None),
            Err(QpError::Solver { status, iterations }) => (
                fallback(),
                iterations,
                Some(QpError::Solver { status, iterations }),
            ),
            Err(failure) => (fallback(), 0, Some(failure)),
        };
        let y_end = level + lin.y[n - 1] + (sensitivity.row(n - 1) * (&x - &x_lin))[0];
        let plan = if failure.is_some() {
            shifted
                .iter()
                .map(|x| x.clamp(s.bounds[0], s.bounds[1]))
                .collect()
        } else {
            self.blocking.expand(x.as_slice())
        };
        Decision {
            inputs,
            u: plan[0],
            y_end,
            iterations,
            failure,
            plan,
            disturbance,
        }
    }

    /// Moves on one sample with `decision` applied (it must be one of this state's).
    pub fn commit(&mut self, decision: Decision) {
        let sample = [decision.u, decision.inputs[2]];
        let y = self.model.output(sample);
        let innovation = decision.inputs[1] - self.y_offset - decision.disturbance - y;
        self.model
            .advance(y + self.settings.observer_gain * innovation, sample);
        self.u_previous = decision.u;
        self.disturbance = Some(decision.disturbance);
        self.failures += u32::from(decision.failure.is_some());
        self.plan = decision.plan;
    }

    /// The state as numbers: the model's, the plan, `u(k-1)`, the disturbance (NaN before
    /// the first sample) and the failure count.
    pub fn state(&self) -> Vec<f64> {
        let mut state = self.model.state();
        state.extend(&self.plan);
        state.extend([
            self.u_previous,
            self.disturbance.unwrap_or(f64::NAN),
            f64::from(self.failures),
        ]);
        state
    }

    /// Restores what [`Mpc::state`] gave; `false`, and the law unchanged, when it does not
    /// fit this law (its lengths, a plan or voltage that is not a finite number, a count
    /// that is not a whole number). A disturbance of NaN is the one before the first sample.
    pub fn set_state(&mut self, state: &[f64]) -> bool {
        let (model_len, horizon) = (self.model.state_len(), self.plan.len());
        if state.len() != model_len + horizon + 3 {
            return false;
        }
        let (model, rest) = state.split_at(model_len);
        let (plan, [u_previous, disturbance, failures]) = rest.split_at(horizon) else {
            return false;
        };
        let counted =
            *failures >= 0.0 && *failures <= f64::from(u32::MAX) && failures.fract() == 0.0;
        let finite =
            plan.iter().chain([u_previous]).all(|x| x.is_finite()) && !disturbance.is_infinite();
        let mut restored = self.model.clone();
        if !(counted && finite && restored.set_state(model)) {
            return false;
        }
        self.model = restored;
        self.plan.copy_from_slice(plan);
        (self.u_previous, self.disturbance, self.failures) = (
            *u_previous,
            Some(*disturbance).filter(|d| !d.is_nan()),
            *failures as u32,
        );
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A linear first-order model `y(k) = 0.9 y(k-1) + 0.05 u(k-1)` (one local model: the
    /// blend is the model), resting at `y = 0.5 u`, and its law on a short horizon.
    fn first_order() -> (Vec<Armax>, Validity) {
        (
            vec![Armax {
                a: vec![-0.9],
                b: vec![vec![0.0, 0.05], vec![0.0]],
                intercept: 0.0,
            }],
            Validity {
                centres: vec![[1.0, 4.0]],
                sigma: [1.0, 1.0],
            },
        )
    }

    fn law(settings: Settings) -> Mpc {
        let (locals, validity) = first_order();
        Mpc::at_rest(
            (&locals, validity, SchedulingDelays::SAME_SAMPLE),
            1.0,
            Blocking::doubling(60, 4).unwrap(),
            settings,
            1.0,
            4.0,
        )
        .unwrap()
    }

    fn settings() -> Settings {
        Settings {
            bounds: [0.0, 2.0],
            move_weight: 1.0,
            rate: None,
            disturbance_gain: 1.0,
            observer_gain: 0.0,
            max_iterations: 100,
        }
    }

    /// Runs the law against `plant` (its output from the applied input's history) for
    /// `samples`, returning the outputs and inputs.
    fn run(
        mut law: Mpc,
        r: f64,
        samples: usize,
        mut plant: impl FnMut(f64) -> f64,
    ) -> (Vec<f64>, Vec<f64>) {
        let (mut ys, mut us) = (Vec::new(), Vec::new());
        let mut y = plant(f64::NAN);
        for _ in 0..samples {
            let decision = law.decide([r, y, 4.0]);
            us.push(decision.u);
            ys.push(y);
            y = plant(decision.u);
            law.commit(decision);
        }
        (ys, us)
    }

    /// The model's own plant, plus a constant `offset` on its output, at rest under u = 1.
    fn plant(gain: f64, offset: f64) -> impl FnMut(f64) -> f64 {
        let mut x = 0.5;
        move |u: f64| {
            if !u.is_nan() {
                x = 0.9 * x + 0.05 * gain * (u - 1.0) + 0.05;
            }
            1.0 + x + offset
        }
    }

    #[test]
    fn a_constant_disturbance_and_a_gain_error_leave_no_offset() {
        // The plant's output is the model's plus 0.05 V, and its gain 1.3 times the model's:
        // the output disturbance takes up both, and y settles at r.
        let (ys, us) = run(law(settings()), 1.8, 600, plant(1.3, 0.05));
        let y_end = ys[ys.len() - 1];
        assert!((y_end - 1.8).abs() < 1e-9, "{y_end}");
        // At rest 1 + x + 0.05 = 1.8 with x = 0.5 + 0.65 (u - 1): u = 1 + 0.25 / 0.65, by hand.
        assert!(
            (us[us.len() - 1] - (1.0 + 0.25 / 0.65)).abs() < 1e-9,
            "{}",
            us[us.len() - 1]
        );
    }

    #[test]
    fn an_observer_changes_nothing_when_the_model_is_the_plant() {
        // Without mismatch every innovation is 0 (to rounding), so any observer gain gives
        // the same run.
        let filtered = Settings {
            disturbance_gain: 0.5,
            ..settings()
        };
        let parallel = run(law(filtered.clone()), 1.8, 300, plant(1.0, 0.0));
        let observed = run(
            law(Settings {
                observer_gain: 0.7,
                ..filtered.clone()
            }),
            1.8,
            300,
            plant(1.0, 0.0),
        );
        let differs = |a: &[f64], b: &[f64]| {
            a.iter()
                .zip(b)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        assert!(
            differs(&parallel.0, &observed.0) < 1e-12 && differs(&parallel.1, &observed.1) < 1e-12
        );
        // With another gain the innovation is not 0 and the runs differ, each without offset.
        let (ys, _) = run(
            law(Settings {
                observer_gain: 0.7,
                ..filtered.clone()
            }),
            1.8,
            900,
            plant(1.3, 0.05),
        );
        assert!(differs(&ys, &run(law(filtered), 1.8, 900, plant(1.3, 0.05)).0) > 1e-4);
        assert!(
            (ys[ys.len() - 1] - 1.8).abs() < 1e-9,
            "{}",
            ys[ys.len() - 1]
        );
    }

    #[test]
    fn a_setpoint_out_of_reach_holds_the_heater_at_its_bound() {
        // At u = 2 the model rests at 1 + 1 = 2 V: 2.5 V is out of reach.
        let (_, us) = run(law(settings()), 2.5, 100, plant(1.0, 0.0));
        // (An interior point stops within its tolerance of the bound.)
        assert!(
            us[5..].iter().all(|&u| (2.0 - u) < 1e-6 && u <= 2.0),
            "{:?}",
            &us[..10]
        );
    }

    #[test]
    fn a_rate_limit_holds_every_move() {
        let limited = Settings {
            rate: Some(0.02),
            ..settings()
        };
        let (_, us) = run(law(limited), 1.9, 200, plant(1.0, 0.0));
        let largest = std::iter::once(1.0)
            .chain(us.iter().copied())
            .collect::<Vec<_>>()
            .windows(2)
            .map(|w| (w[1] - w[0]).abs())
            .fold(0.0, f64::max);
        assert!(largest <= 0.02 + 1e-9 && largest > 0.019, "{largest}");
    }

    #[test]
    fn the_same_inputs_give_the_same_bits() {
        let first = run(law(settings()), 1.7, 200, plant(1.2, 0.01));
        let second = run(law(settings()), 1.7, 200, plant(1.2, 0.01));
        assert_eq!(first, second);
    }

    #[test]
    fn a_program_without_solution_applies_the_last_plan_shifted_and_counts() {
        // One interior-point iteration cannot solve a program with an active bound (a setpoint
        // out of reach): each such sample fails, applies the last plan (u_start, clamped), and counts.
        let starved = Settings {
            max_iterations: 1,
            ..settings()
        };
        let mut law = law(starved);
        for k in 0..3 {
            let decision = law.decide([2.5, 1.5, 4.0]);
            assert!(
                matches!(decision.failure, Some(QpError::Solver { .. })),
                "{decision:?}"
            );
            assert_eq!(decision.u, 1.0);
            law.commit(decision);
            assert_eq!(law.failures, k + 1);
        }
        // Inputs that are not numbers fail the same way.
        assert!(law.decide([f64::NAN, 1.5, 4.0]).failure.is_some());
    }

    #[test]
    fn the_state_round_trips() {
        let mut law = law(settings());
        let decision = law.decide([1.7, 1.5, 4.0]);
        law.commit(decision);
        let mut restored = self::law(settings());
        assert!(restored.set_state(&law.state()));
        assert_eq!(restored.state(), law.state());
        assert_eq!(
            restored.decide([1.8, 1.52, 4.1]),
            law.decide([1.8, 1.52, 4.1])
        );
        assert!(!restored.set_state(&law.state()[1..]));
    }
}
