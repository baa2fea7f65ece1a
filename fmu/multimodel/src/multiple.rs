//! The multiple model of eq. 2.7: N local models on one shared information vector,
//! blended by weights of the operating point.
//!
//! `y(k) = sum_i w_i f_i(psi(k-1), u(k))`, where `f_i` is local model `i` in regression
//! form and the past outputs in `psi` are the blended ones (not each local model's own).
//! The weights come from the caller: the validity functions of eq. 4.1, 4.2
//! ([`crate::Validity`]) at whatever point it schedules on, or any others (a grid search
//! computes them its own way). Each sample splits into the free responses, fixed by the
//! past, and the blend with the inputs of the sample, so a model that needs the output
//! twice per sample computes the free responses once.
//!
//! [`ScheduledModel`] is the blended plant model as the NARMAX FMU, the identification and
//! the closed-loop tuning all run it: the weights of the validity functions at the
//! operating point of [`SchedulingDelays`], the past outputs the blended ones.

use crate::armax::{Armax, InformationVector, Lags, Regression};
use crate::validity::{CachedWeights, PointHistory, SchedulingDelays, Validity};

/// N local models on one shared information vector.
#[derive(Debug, Clone, PartialEq)]
pub struct MultipleModel {
    pub locals: Vec<Regression>,
    lags: Lags,
}

impl MultipleModel {
    /// Local models of any orders.
    pub fn new(locals: &[Armax]) -> Self {
        let lags = locals.iter().map(Armax::lags).fold(
            Lags {
                outputs: 0,
                inputs: vec![],
            },
            |all, l| all.union(&l),
        );
        MultipleModel {
            locals: locals.iter().map(|m| m.regression(&lags)).collect(),
            lags,
        }
    }

    /// The lags of the shared information vector.
    pub fn lags(&self) -> &Lags {
        &self.lags
    }

    /// Each local model's part of `y(k)` fixed by the past, into `out`.
    #[inline]
    pub fn free_responses(&self, psi: &InformationVector, out: &mut [f64]) {
        for (free, local) in out.iter_mut().zip(&self.locals) {
            *free = local.free_response(psi);
        }
    }

    /// `y(k)` of eq. 2.7 from the free responses and the inputs of the sample.
    #[inline]
    pub fn output(&self, free_responses: &[f64], inputs: &[f64], weights: &[f64]) -> f64 {
        self.locals
            .iter()
            .zip(free_responses)
            .zip(weights)
            .map(|((local, free), w)| w * (free + local.feedthrough(inputs)))
            .sum()
    }
}

/// The output at rest under constant inputs of local models blended with constant
/// weights: `y = sum_i w_i (-(A_i(1) - 1) y + B_i(1) . u + c_i)` is linear in y. `None`
/// when it has no solution (`1 + sum_i w_i (A_i(1) - 1) = 0`).
pub fn blended_steady_state(locals: &[Armax], weights: &[f64], inputs: &[f64]) -> Option<f64> {
    let (mut slope, mut constant) = (1.0, 0.0);
    for (local, w) in locals.iter().zip(weights) {
        slope += w * local.a.iter().sum::<f64>();
        let gains: f64 = local
            .b
            .iter()
            .zip(inputs)
            .map(|(b, u)| b.iter().sum::<f64>() * u)
            .sum();
        constant += w * (gains + local.intercept);
    }
    (slope.abs() > 1e-12).then(|| constant / slope)
}

/// The blend's output at rest under constant `inputs` (`None`: it has no equilibrium
/// there). At rest every past input is the present one, so whatever the scheduling delays
/// the weights are the validity functions' at `inputs`.
pub fn equilibrium(locals: &[Armax], validity: &Validity, inputs: [f64; 2]) -> Option<f64> {
    let mut weights = vec![0.0; locals.len()];
    validity.validity_weights(&inputs, &mut weights);
    blended_steady_state(locals, &weights, &inputs)
}

/// A blended plant model with its state: local models, validity functions scheduled at
/// `(u(k - d_u), v(k - d_v))`, and the past outputs and inputs. Outputs are deviations
/// from the caller's offset.
#[derive(Debug, Clone, PartialEq)]
pub struct ScheduledModel {
    model: MultipleModel,
    pub validity: Validity,
    history: PointHistory,
    psi: InformationVector,
    free: Vec<f64>,
    weights: CachedWeights,
}

impl ScheduledModel {
    /// At rest at output `y` under `inputs`.
    pub fn at_rest(
        locals: &[Armax],
        validity: Validity,
        delays: SchedulingDelays,
        y: f64,
        inputs: [f64; 2],
    ) -> Self {
        let model = MultipleModel::new(locals);
        let mut scheduled = ScheduledModel {
            psi: InformationVector::zeros(model.lags()),
            free: vec![0.0; locals.len()],
            weights: CachedWeights::new(locals.len()),
            history: PointHistory::at_rest(delays, inputs),
            model,
            validity,
        };
        scheduled.rest(y, inputs);
        scheduled
    }

    /// Puts the model at rest at output `y` under `inputs`.
    pub fn rest(&mut self, y: f64, inputs: [f64; 2]) {
        self.psi.fill(y, &inputs);
        self.history = PointHistory::at_rest(self.history.delays, inputs);
        self.weights.invalidate();
        self.model.free_responses(&self.psi, &mut self.free);
    }

    /// The weights of the sample whose inputs are `inputs`.
    #[inline]
    pub fn weights(&mut self, inputs: [f64; 2]) -> &[f64] {
        let point = self.history.point(inputs);
        self.weights.at(&self.validity, &point)
    }

    /// The output of the sample whose inputs are `inputs`.
    #[inline]
    pub fn output(&mut self, inputs: [f64; 2]) -> f64 {
        let point = self.history.point(inputs);
        let ScheduledModel {
            model,
            validity,
            free,
            weights,
            ..
        } = self;
        model.output(free, &inputs, weights.at(validity, &point))
    }

    /// Commits the sample whose inputs are `inputs`, with `y` its output (the model's own,
    /// or another the caller feeds back); the next sample follows.
    #[inline]
    pub fn advance(&mut self, y: f64, inputs: [f64; 2]) {
        self.psi.shift(y, &inputs);
        self.history.push(inputs);
        self.model.free_responses(&self.psi, &mut self.free);
    }

    /// The state as numbers (for an FMU state): the information vector, then the past inputs.
    pub fn state(&self) -> Vec<f64> {
        self.psi
            .values
            .iter()
            .copied()
            .chain(self.history.values())
            .collect()
    }

    /// The length of [`ScheduledModel::state`].
    pub fn state_len(&self) -> usize {
        self.psi.values.len() + self.history.value_count()
    }

    /// Restores what [`ScheduledModel::state`] gave; `false` when the count does not fit.
    pub fn set_state(&mut self, state: &[f64]) -> bool {
        let n = self.psi.values.len();
        if state.len() != self.state_len() || !self.history.set_values(&state[n..]) {
            return false;
        }
        self.psi.values.copy_from_slice(&state[..n]);
        self.weights.invalidate();
        self.model.free_responses(&self.psi, &mut self.free);
        true
    }
}

/// The blend's outputs over a horizon and their derivatives with respect to a few
/// decision variables that the heater input is a function of: [`ScheduledModel::linearised`].
#[derive(Debug, Clone, PartialEq)]
pub struct Linearisation {
    /// The outputs of the horizon's samples (deviations, as [`ScheduledModel::output`]).
    pub y: Vec<f64>,
    /// `d y(k) / d x_j`, row-major: `sensitivity[k * decisions + j]`.
    pub sensitivity: Vec<f64>,
    pub decisions: usize,
}

impl ScheduledModel {
    /// Simulates the samples whose inputs are `inputs` from the current state (which it
    /// leaves as it is), and differentiates each output with respect to the decision
    /// variables `x_j`, where the heater input of sample `k` is `x_{decision_of[k]}` and the
    /// fan input does not depend on them. Forward-mode: the information vector's derivative
    /// with respect to each `x_j` is itself an information vector that moves on as the
    /// state does, fed with `d y / d x_j` and the heater's derivative (0 or 1). The weights
    /// add their own term through the heater axis of the scheduling point,
    /// `d w_i / d z_u = w_i (g_i - sum_l w_l g_l)` with `g_i = -(z_u - c_iu) / sigma_u^2`
    /// (`d ln rho_i / d z_u`).
    pub fn linearised(
        &self,
        inputs: &[[f64; 2]],
        decision_of: &[usize],
        decisions: usize,
    ) -> Linearisation {
        assert_eq!(inputs.len(), decision_of.len(), "one decision per sample");
        let mut state = self.clone();
        let mut tangents = vec![InformationVector::zeros(self.model.lags()); decisions];
        let mut outputs = vec![0.0; self.model.locals.len()];
        let mut slopes = vec![0.0; self.model.locals.len()];
        let (mut y_all, mut sensitivity) = (
            Vec::with_capacity(inputs.len()),
            Vec::with_capacity(inputs.len() * decisions),
        );
        let (delay_u, sigma_u) = (self.history.delays.u, self.validity.sigma[0]);
        for (k, (&sample, &decision)) in inputs.iter().zip(decision_of).enumerate() {
            let point = state.history.point(sample);
            let ScheduledModel {
                model,
                validity,
                free,
                weights,
                ..
            } = &mut state;
            let w = weights.at(validity, &point);
            let (mut y, mut mean_slope) = (0.0, 0.0);
            for i in 0..outputs.len() {
                outputs[i] = free[i] + model.locals[i].feedthrough(&sample);
                slopes[i] = -(point[0] - validity.centres[i][0]) / (sigma_u * sigma_u);
                y += w[i] * outputs[i];
                mean_slope += w[i] * slopes[i];
            }
            // sum_i (d w_i / d z_u) f_i.
            let through_weights: f64 = (0..outputs.len())
                .map(|i| w[i] * (slopes[i] - mean_slope) * outputs[i])
                .sum();
            // The decision the scheduling point's heater voltage belongs to (none: `decisions`,
            // a sample before the horizon). A plain index, not an Option: compared with each
            // decision below, an Option's unset payload was read by the optimised code, which
            // valgrind reports as a jump on an uninitialised value.
            let scheduled_on = if delay_u == 0 {
                decision
            } else {
                k.checked_sub(delay_u)
                    .map_or(decisions, |past| decision_of[past])
            };
            for (j, tangent) in tangents.iter_mut().enumerate() {
                let du = if decision == j { 1.0 } else { 0.0 };
                let dz = if scheduled_on == j { 1.0 } else { 0.0 };
                let dy: f64 = model
                    .locals
                    .iter()
                    .zip(w)
                    .map(|(local, w)| w * (local.past_response(tangent) + local.direct[0] * du))
                    .sum::<f64>()
                    + through_weights * dz;
                sensitivity.push(dy);
                tangent.shift(dy, &[du, 0.0]);
            }
            y_all.push(y);
            state.advance(y, sample);
        }
        Linearisation {
            y: y_all,
            sensitivity,
            decisions,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn first_order(a: f64, b: f64, intercept: f64) -> Armax {
        Armax {
            a: vec![a],
            b: vec![vec![0.0, b], vec![0.0]],
            intercept,
        }
    }

    fn output(
        model: &MultipleModel,
        psi: &InformationVector,
        inputs: &[f64],
        weights: &[f64],
    ) -> f64 {
        let mut free = vec![0.0; model.locals.len()];
        model.free_responses(psi, &mut free);
        model.output(&free, inputs, weights)
    }

    #[test]
    fn one_sample_by_hand() {
        // Two first-order models on psi = [y(k-1), u(k-1)] = [2, 1]:
        // f_1 = 0.9 * 2 + 0.1 * 1 + 0 = 1.9, f_2 = 0.5 * 2 + 0.3 * 1 + 0.2 = 1.5.
        // Centres (0, 0) and (1, 0), sigma 1: at z = (0, 0) rho = 1, e^-0.5, so
        // y = (1.9 + 1.5 e^-0.5) / (1 + e^-0.5).
        let locals = [first_order(-0.9, 0.1, 0.0), first_order(-0.5, 0.3, 0.2)];
        let model = MultipleModel::new(&locals);
        let validity = Validity {
            centres: vec![[0.0, 0.0], [1.0, 0.0]],
            sigma: [1.0, 1.0],
        };
        let mut psi = InformationVector::zeros(model.lags());
        psi.shift(2.0, &[1.0, 0.0]);
        let mut w = [0.0; 2];
        validity.validity_weights(&[0.0, 0.0], &mut w);
        let y = output(&model, &psi, &[5.0, 0.0], &w);
        let r = (-0.5f64).exp();
        assert!((y - (1.9 + 1.5 * r) / (1.0 + r)).abs() < 1e-15, "{y}");
    }

    #[test]
    fn equal_local_models_blend_into_themselves() {
        let m = first_order(-0.8, 0.2, 0.05);
        let model = MultipleModel::new(&[m.clone(), m.clone(), m.clone()]);
        let validity = Validity {
            centres: vec![[0.0, 3.0], [1.0, 4.0], [2.0, 5.0]],
            sigma: [0.3, 0.2],
        };
        let single = m.regression(&m.lags());
        let (mut psi_multiple, mut psi_single) = (
            InformationVector::zeros(model.lags()),
            InformationVector::zeros(&m.lags()),
        );
        let mut w = [0.0; 3];
        for k in 0..40 {
            let inputs = [(k % 5) as f64 * 0.4, 0.0];
            validity.validity_weights(&[inputs[0], 4.0], &mut w);
            let y = output(&model, &psi_multiple, &inputs, &w);
            let expected = single.output(&psi_single, &inputs);
            assert!((y - expected).abs() < 1e-14);
            psi_multiple.shift(y, &inputs);
            psi_single.shift(expected, &inputs);
        }
    }

    #[test]
    fn the_blended_rest_is_an_equilibrium() {
        let locals = [first_order(-0.9, 0.1, 0.0), first_order(-0.5, 0.3, 0.2)];
        let model = MultipleModel::new(&locals);
        let (weights, inputs) = ([0.3, 0.7], [1.5, 0.0]);
        let rest = blended_steady_state(&locals, &weights, &inputs).unwrap();
        let mut psi = InformationVector::zeros(model.lags());
        psi.fill(rest, &inputs);
        assert!((output(&model, &psi, &inputs, &weights) - rest).abs() < 1e-14);
    }

    #[test]
    fn a_delayed_schedule_weighs_the_sample_by_the_inputs_it_names() {
        // Two first-order models, centres u = 0 and u = 1 (v ignored: sigma_v huge), u
        // delayed by 2: from rest at y = 0, u = 0, the inputs u = 1, 1, 1. The weights of
        // samples 1 and 2 are those of u = 0 (w = (1, e^-0.5) / (1 + e^-0.5) for sigma 1),
        // of sample 3 those of u = 1. Each output is sum_i w_i (-a_i y(k-1) + b_i u(k-1)).
        let locals = [first_order(-0.9, 0.1, 0.0), first_order(-0.5, 0.3, 0.0)];
        let validity = Validity {
            centres: vec![[0.0, 0.0], [1.0, 0.0]],
            sigma: [1.0, 1e9],
        };
        let delays = SchedulingDelays { u: 2, v: 0 };
        let mut model = ScheduledModel::at_rest(&locals, validity, delays, 0.0, [0.0, 0.0]);
        let r = (-0.5f64).exp();
        let (near_zero, near_one) = (
            [1.0 / (1.0 + r), r / (1.0 + r)],
            [r / (1.0 + r), 1.0 / (1.0 + r)],
        );
        let (mut y, mut u_past) = (0.0, 0.0);
        for (k, w) in [near_zero, near_zero, near_one].iter().enumerate() {
            let inputs = [1.0, 0.0];
            assert_eq!(model.weights(inputs).len(), 2);
            for (got, expected) in model.weights(inputs).to_vec().iter().zip(w) {
                assert!((got - expected).abs() < 1e-15, "sample {k}");
            }
            let expected = w[0] * (0.9 * y + 0.1 * u_past) + w[1] * (0.5 * y + 0.3 * u_past);
            let out = model.output(inputs);
            assert!(
                (out - expected).abs() < 1e-15,
                "sample {k}: {out} against {expected}"
            );
            let saved = model.state();
            model.advance(out, inputs);
            let mut restored =
                ScheduledModel::at_rest(&locals, model.validity.clone(), delays, 5.0, [2.0, 0.0]);
            assert!(restored.set_state(&model.state()) && restored.state() == model.state());
            assert_eq!(restored.output([0.3, 0.0]), model.output([0.3, 0.0]));
            assert!(!restored.set_state(&saved[1..]));
            (y, u_past) = (out, 1.0);
        }
    }
    /// A blend whose weights move along u within the horizon: local models with
    /// feedthrough and intercepts, scheduled `delay_u` samples back along u (one along v).
    fn moving_blend(delay_u: usize) -> ScheduledModel {
        let locals = [
            Armax {
                a: vec![-1.5, 0.6],
                b: vec![vec![0.05, 0.2], vec![0.01]],
                intercept: 0.02,
            },
            Armax {
                a: vec![-0.7],
                b: vec![vec![0.0, 0.4, 0.1], vec![0.0]],
                intercept: -0.1,
            },
            Armax {
                a: vec![-1.2, 0.35],
                b: vec![vec![0.1], vec![0.0, 0.02]],
                intercept: 0.0,
            },
        ];
        let validity = Validity {
            centres: vec![[0.0, 4.0], [1.0, 3.5], [2.0, 4.5]],
            sigma: [0.6, 0.8],
        };
        let mut model = ScheduledModel::at_rest(
            &locals,
            validity,
            SchedulingDelays { u: delay_u, v: 1 },
            0.3,
            [0.7, 4.0],
        );
        for k in 0..7 {
            let inputs = [0.7 + 0.1 * k as f64, 4.0 - 0.05 * k as f64];
            let y = model.output(inputs);
            model.advance(y, inputs);
        }
        model
    }

    /// The outputs of `inputs` from the model's state, run as the FMU runs it.
    fn simulated(model: &ScheduledModel, inputs: &[[f64; 2]]) -> Vec<f64> {
        let mut model = model.clone();
        inputs
            .iter()
            .map(|&sample| {
                let y = model.output(sample);
                model.advance(y, sample);
                y
            })
            .collect()
    }

    #[test]
    fn the_linearisation_is_the_simulation_and_its_derivative() {
        // The oracle: the plain simulation, and its central differences in each decision
        // variable (the blend is smooth, so they agree with the exact derivative to
        // O(h^2) ~ 1e-8 at h = 1e-4).
        for delay_u in [0, 2] {
            let model = moving_blend(delay_u);
            let decision_of = [0, 1, 1, 2, 2, 2, 2, 3, 3, 3, 3, 3];
            let x = [1.4, 0.3, 1.9, 1.0];
            let inputs = |x: &[f64]| {
                decision_of
                    .iter()
                    .enumerate()
                    .map(|(k, &j)| [x[j], 4.0 + 0.02 * k as f64])
                    .collect::<Vec<_>>()
            };
            let lin = model.linearised(&inputs(&x), &decision_of, 4);
            assert_eq!(
                lin.y,
                simulated(&model, &inputs(&x)),
                "the outputs are the simulation's, bit for bit"
            );
            let h = 1e-4;
            for j in 0..4 {
                let (mut up, mut down) = (x, x);
                up[j] += h;
                down[j] -= h;
                let (y_up, y_down) = (
                    simulated(&model, &inputs(&up)),
                    simulated(&model, &inputs(&down)),
                );
                for k in 0..decision_of.len() {
                    let difference = (y_up[k] - y_down[k]) / (2.0 * h);
                    let exact = lin.sensitivity[k * 4 + j];
                    assert!(
                        (exact - difference).abs() < 1e-7,
                        "delay {delay_u}, sample {k}, x{j}: {exact} against {difference}"
                    );
                }
            }
        }
    }
}
