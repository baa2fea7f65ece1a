//! Discrete-time ARMAX models with several inputs, simulated on an information vector.
//!
//! A model is `A(q) y(k) = sum_j B_j(q) u_j(k)` with `A(q) = 1 + a1 q^-1 + ... + an q^-n`
//! and `B_j(q) = b_j0 + b_j1 q^-1 + ...` (`q^-1` the delay by one sample). In the
//! paper's notation (eq. 3.2) `Y = H(z) U + G(z) V` with `H = B_u / A`, `G = B_v / A`.
//! `y` and `u_j` are deviations from an operating offset. The noise polynomial C of
//! an ARMAX model shapes the one-step predictor only; a simulation, which is what a
//! plant FMU computes, uses A and B alone.
//!
//! The past values live in an [`InformationVector`] (psi in eq. 2.2) that several models
//! can share: in the multiple model of eq. 2.7 the past outputs are the blended ones.

use serde::{Deserialize, Serialize};

use crate::poles::{roots, Complex};

/// `A(q) y = sum_j B_j(q) u_j`: `a = [a1, ..., an]`, `b[j] = [b_j0, b_j1, ...]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Armax {
    pub a: Vec<f64>,
    pub b: Vec<Vec<f64>>,
}

/// The past outputs and inputs, most recent first: `y(k-1), y(k-2), ...` and `u_j(k-1), ...`.
#[derive(Debug, Clone, PartialEq)]
pub struct InformationVector {
    pub past_outputs: Vec<f64>,
    pub past_inputs: Vec<Vec<f64>>,
}

impl InformationVector {
    /// Zero history of `output_lags` past outputs and `input_lags[j]` past values of input j.
    pub fn zeros(output_lags: usize, input_lags: &[usize]) -> Self {
        InformationVector {
            past_outputs: vec![0.0; output_lags],
            past_inputs: input_lags.iter().map(|&n| vec![0.0; n]).collect(),
        }
    }

    /// The history of a system that has rested at output `y` under constant inputs.
    pub fn fill(&mut self, y: f64, inputs: &[f64]) {
        self.past_outputs.fill(y);
        for (past, &u) in self.past_inputs.iter_mut().zip(inputs) {
            past.fill(u);
        }
    }

    /// Moves one sample on: `y` and `inputs` become the most recent past values.
    pub fn shift(&mut self, y: f64, inputs: &[f64]) {
        push_front(&mut self.past_outputs, y);
        for (past, &u) in self.past_inputs.iter_mut().zip(inputs) {
            push_front(past, u);
        }
    }
}

fn push_front(history: &mut [f64], x: f64) {
    if let Some(last) = history.len().checked_sub(1) {
        history.copy_within(0..last, 1);
        history[0] = x;
    }
}

impl Armax {
    /// How many past outputs and past values of each input the model reads.
    pub fn lags(&self) -> (usize, Vec<usize>) {
        (self.a.len(), self.b.iter().map(|b| b.len().saturating_sub(1)).collect())
    }

    /// `y(k)` from the history and the current inputs `u_j(k)` (through `b_j0`).
    /// The information vector must hold at least [`Armax::lags`] values.
    pub fn output(&self, psi: &InformationVector, inputs: &[f64]) -> f64 {
        let autoregressive: f64 = self.a.iter().zip(&psi.past_outputs).map(|(a, y)| a * y).sum();
        let exogenous: f64 = self
            .b
            .iter()
            .zip(inputs)
            .zip(&psi.past_inputs)
            .map(|((b, &u), past)| b[0] * u + b[1..].iter().zip(past).map(|(b, u)| b * u).sum::<f64>())
            .sum();
        exogenous - autoregressive
    }

    /// Whether `y(k)` depends on `u_j(k)` directly (`b_j0 != 0`).
    pub fn has_feedthrough(&self, input: usize) -> bool {
        self.b[input].first().is_some_and(|&b0| b0 != 0.0)
    }

    /// The roots of `z^n A(z^-1)`.
    pub fn poles(&self) -> Vec<Complex<f64>> {
        roots(&self.a)
    }

    /// The pole of largest modulus, if any pole lies on or outside the unit circle.
    pub fn unstable_pole(&self) -> Option<Complex<f64>> {
        self.poles().into_iter().filter(|p| p.norm() >= 1.0).max_by(|p, q| p.norm().total_cmp(&q.norm()))
    }

    /// The steady-state gains `B_j(1) / A(1)`; infinite or NaN with a pole at z = 1.
    pub fn static_gains(&self) -> Vec<f64> {
        let a_at_one = 1.0 + self.a.iter().sum::<f64>();
        self.b.iter().map(|b| b.iter().sum::<f64>() / a_at_one).collect()
    }

    /// The output at rest under constant inputs.
    pub fn steady_state(&self, inputs: &[f64]) -> f64 {
        self.static_gains().iter().zip(inputs).map(|(g, u)| g * u).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's single ARMAX model (section 3.2) in powers of q^-1.
    fn paper_single() -> Armax {
        Armax { a: vec![-1.7722, 0.77269], b: vec![vec![0.0, -0.000616, 0.001445], vec![0.0, -0.0048629, 0.004855]] }
    }

    #[test]
    fn static_gains_are_the_papers() {
        // DESIGN section 4: DC gains 1.692 and -0.0161.
        // A(1) = 1 - 1.7722 + 0.77269 = 0.00049; B_u(1) = 0.000829; B_v(1) = -0.0000079.
        let g = paper_single().static_gains();
        assert!((g[0] - 0.000829 / 0.00049).abs() < 1e-9 && (g[0] - 1.692).abs() < 1e-3);
        assert!((g[1] + 0.0000079 / 0.00049).abs() < 1e-9 && (g[1] + 0.0161).abs() < 1e-4);
    }

    #[test]
    fn first_samples_of_a_step_by_hand() {
        // Unit step in u from rest, v = 0:
        // y(0) = b_u0 * 1 = 0
        // y(1) = -a1 y(0) + b_u1 = -0.000616
        // y(2) = -a1 y(1) - a2 y(0) + b_u1 + b_u2 = 1.7722 * -0.000616 - 0.000616 + 0.001445
        let m = paper_single();
        let (ny, nu) = m.lags();
        let mut psi = InformationVector::zeros(ny, &nu);
        let mut ys = Vec::new();
        for _ in 0..3 {
            let y = m.output(&psi, &[1.0, 0.0]);
            ys.push(y);
            psi.shift(y, &[1.0, 0.0]);
        }
        let expected = [0.0, -0.000616, 1.7722 * -0.000616 - 0.000616 + 0.001445];
        for (y, e) in ys.iter().zip(expected) {
            assert!((y - e).abs() < 1e-15, "{ys:?}");
        }
    }

    #[test]
    fn rest_is_an_equilibrium() {
        let m = paper_single();
        let (ny, nu) = m.lags();
        let mut psi = InformationVector::zeros(ny, &nu);
        let inputs = [1.3, 4.2];
        let y_rest = m.steady_state(&inputs);
        psi.fill(y_rest, &inputs);
        assert!((m.output(&psi, &inputs) - y_rest).abs() < 1e-12);
    }

    #[test]
    fn single_model_is_stable() {
        // Poles of z^2 - 1.7722 z + 0.77269: (1.7722 +- sqrt(3.14069 - 3.09076)) / 2 = (1.7722 +- 0.22345) / 2 = 0.99783, 0.77437.
        let mut moduli: Vec<f64> = paper_single().poles().iter().map(|p| p.norm()).collect();
        moduli.sort_by(f64::total_cmp);
        assert!((moduli[0] - 0.77437).abs() < 1e-4 && (moduli[1] - 0.99783).abs() < 1e-4, "{moduli:?}");
        assert_eq!(paper_single().unstable_pole(), None);
    }
}
