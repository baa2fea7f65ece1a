//! Discrete-time ARMAX models with several inputs, simulated on an information vector.
//!
//! A model is `A(q) y(k) = sum_j B_j(q) u_j(k) + c` with `A(q) = 1 + a1 q^-1 + ... + an q^-n`
//! and `B_j(q) = b_j0 + b_j1 q^-1 + ...` (`q^-1` the delay by one sample). In the
//! paper's notation (eq. 3.2) `Y = H(z) U + G(z) V` with `H = B_u / A`, `G = B_v / A`.
//! `y` and `u_j` are deviations from an operating offset. The noise polynomial C of
//! an ARMAX model shapes the one-step predictor only; a simulation, which is what a
//! plant FMU computes, uses A and B alone.
//!
//! The past values live in a flat [`InformationVector`] (psi in eq. 2.2) that several
//! models can share (in the multiple model of eq. 2.7 the past outputs are the blended
//! ones); on it a model is a [`Regression`], `y(k) = theta . psi(k-1) + direct . u(k)`,
//! the same linear form that least squares identifies.

use serde::{Deserialize, Serialize};

use crate::poles::{roots, Complex};

/// `A(q) y = sum_j B_j(q) u_j + c`: `a = [a1, ..., an]`, `b[j] = [b_j0, b_j1, ...]`, and
/// the intercept `c` of a local model linearised about an operating point (zero for a
/// model of deviations).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Armax {
    pub a: Vec<f64>,
    pub b: Vec<Vec<f64>>,
    #[serde(default)]
    pub intercept: f64,
}

/// How many past outputs, and past values of each input, an information vector holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Lags {
    pub outputs: usize,
    pub inputs: Vec<usize>,
}

impl Lags {
    /// The smallest lags that hold both (for models sharing one information vector).
    pub fn union(&self, other: &Lags) -> Lags {
        let n = self.inputs.len().max(other.inputs.len());
        let lag = |lags: &Lags, j: usize| lags.inputs.get(j).copied().unwrap_or(0);
        Lags {
            outputs: self.outputs.max(other.outputs),
            inputs: (0..n).map(|j| lag(self, j).max(lag(other, j))).collect(),
        }
    }

    fn len(&self) -> usize {
        self.outputs + self.inputs.iter().sum::<usize>()
    }

    /// Where each input's past values start in the flat vector.
    fn input_starts(&self) -> Vec<usize> {
        self.inputs
            .iter()
            .scan(self.outputs, |start, &lag| {
                let this = *start;
                *start += lag;
                Some(this)
            })
            .collect()
    }
}

/// psi(k-1) of eq. 2.2 as one flat vector, most recent first within each part:
/// `[y(k-1), ..., y(k-ny), u_1(k-1), ..., u_1(k-n1), u_2(k-1), ...]`.
#[derive(Debug, Clone, PartialEq)]
pub struct InformationVector {
    pub values: Vec<f64>,
    lags: Lags,
    input_starts: Vec<usize>,
}

impl InformationVector {
    /// Zero history.
    pub fn zeros(lags: &Lags) -> Self {
        InformationVector {
            values: vec![0.0; lags.len()],
            input_starts: lags.input_starts(),
            lags: lags.clone(),
        }
    }

    pub fn lags(&self) -> &Lags {
        &self.lags
    }

    /// The history of a system that has rested at output `y` under constant inputs.
    pub fn fill(&mut self, y: f64, inputs: &[f64]) {
        self.values[..self.lags.outputs].fill(y);
        for ((&start, &lag), &u) in self.input_starts.iter().zip(&self.lags.inputs).zip(inputs) {
            self.values[start..start + lag].fill(u);
        }
    }

    /// Moves one sample on: `y` and `inputs` become the most recent past values.
    #[inline]
    pub fn shift(&mut self, y: f64, inputs: &[f64]) {
        // One pass over the whole vector moves every value one place on: the oldest value
        // of each part slides into the head of the next part, which is overwritten with
        // its new value just below. (A carried value rather than copy_within: for a few
        // values a memmove call costs more than the move.)
        let mut carried = 0.0;
        for slot in &mut self.values {
            carried = std::mem::replace(slot, carried);
        }
        if self.lags.outputs > 0 {
            self.values[0] = y;
        }
        for ((&start, &lag), &u) in self.input_starts.iter().zip(&self.lags.inputs).zip(inputs) {
            if lag > 0 {
                self.values[start] = u;
            }
        }
    }
}

/// A model in regression form on an information vector:
/// `y(k) = theta . psi(k-1) + direct . u(k) + intercept`, with only the nonzero entries of
/// `theta` kept (a model with long delays, or on the information vector of models with
/// longer ones, has mostly zeros there).
#[derive(Debug, Clone, PartialEq)]
pub struct Regression {
    /// `(place in psi, coefficient)` of every nonzero entry of `theta`, in order.
    pub terms: Vec<(usize, f64)>,
    pub direct: Vec<f64>,
    pub intercept: f64,
}

#[inline]
fn dot(x: &[f64], y: &[f64]) -> f64 {
    x.iter().zip(y).map(|(x, y)| x * y).sum()
}

impl Regression {
    /// The part of `y(k)` fixed by the past (and the intercept).
    #[inline]
    pub fn free_response(&self, psi: &InformationVector) -> f64 {
        self.past_response(psi) + self.intercept
    }

    /// `theta . psi(k-1)`: the past's part without the intercept (applied to a derivative
    /// of the information vector, the derivative of the free response).
    #[inline]
    pub fn past_response(&self, psi: &InformationVector) -> f64 {
        self.terms
            .iter()
            .map(|&(place, c)| c * psi.values[place])
            .sum::<f64>()
    }

    /// The direct part of `y(k)`: `sum_j b_j0 u_j(k)`.
    #[inline]
    pub fn feedthrough(&self, inputs: &[f64]) -> f64 {
        dot(&self.direct, inputs)
    }

    #[inline]
    pub fn output(&self, psi: &InformationVector, inputs: &[f64]) -> f64 {
        self.free_response(psi) + self.feedthrough(inputs)
    }
}

impl Armax {
    /// The lags the model reads.
    pub fn lags(&self) -> Lags {
        Lags {
            outputs: self.a.len(),
            inputs: self.b.iter().map(|b| b.len().saturating_sub(1)).collect(),
        }
    }

    /// The model in regression form on an information vector with the given lags,
    /// which must hold at least the model's own (coefficients beyond them are zero).
    pub fn regression(&self, lags: &Lags) -> Regression {
        assert_eq!(
            lags.union(&self.lags()),
            *lags,
            "the information vector is shorter than the model"
        );
        let mut theta = vec![0.0; lags.len()];
        for (slot, a) in theta.iter_mut().zip(&self.a) {
            *slot = -a;
        }
        for ((b, &start), &lag) in self.b.iter().zip(&lags.input_starts()).zip(&lags.inputs) {
            for (slot, b) in theta[start..start + lag].iter_mut().zip(b.iter().skip(1)) {
                *slot = *b;
            }
        }
        let direct = self
            .b
            .iter()
            .map(|b| b.first().copied().unwrap_or(0.0))
            .collect();
        let terms = theta
            .into_iter()
            .enumerate()
            .filter(|&(_, c)| c != 0.0)
            .collect();
        Regression {
            terms,
            direct,
            intercept: self.intercept,
        }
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
        self.poles()
            .into_iter()
            .filter(|p| p.norm() >= 1.0)
            .max_by(|p, q| p.norm().total_cmp(&q.norm()))
    }

    /// The steady-state gains `B_j(1) / A(1)`; infinite or NaN with a pole at z = 1.
    pub fn static_gains(&self) -> Vec<f64> {
        let a_at_one = 1.0 + self.a.iter().sum::<f64>();
        self.b
            .iter()
            .map(|b| b.iter().sum::<f64>() / a_at_one)
            .collect()
    }

    /// The output at rest under constant inputs.
    pub fn steady_state(&self, inputs: &[f64]) -> f64 {
        let a_at_one = 1.0 + self.a.iter().sum::<f64>();
        self.static_gains()
            .iter()
            .zip(inputs)
            .map(|(g, u)| g * u)
            .sum::<f64>()
            + self.intercept / a_at_one
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's single ARMAX model (section 3.2) in powers of q^-1.
    fn paper_single() -> Armax {
        Armax {
            a: vec![-1.7722, 0.77269],
            b: vec![
                vec![0.0, -0.000616, 0.001445],
                vec![0.0, -0.0048629, 0.004855],
            ],
            intercept: 0.0,
        }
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
        let mut psi = InformationVector::zeros(&m.lags());
        let r = m.regression(&m.lags());
        let mut ys = Vec::new();
        for _ in 0..3 {
            let y = r.output(&psi, &[1.0, 0.0]);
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
        let m = Armax {
            intercept: 0.0123,
            ..paper_single()
        };
        let mut psi = InformationVector::zeros(&m.lags());
        let inputs = [1.3, 4.2];
        let y_rest = m.steady_state(&inputs);
        psi.fill(y_rest, &inputs);
        assert!((m.regression(&m.lags()).output(&psi, &inputs) - y_rest).abs() < 1e-12);
    }

    #[test]
    fn a_longer_shared_vector_gives_the_same_output() {
        // The same model on an information vector padded for a model of higher orders.
        let m = paper_single();
        let wide = Lags {
            outputs: 3,
            inputs: vec![4, 3],
        };
        let (narrow_r, wide_r) = (m.regression(&m.lags()), m.regression(&wide));
        let (mut narrow, mut wide) = (
            InformationVector::zeros(&m.lags()),
            InformationVector::zeros(&wide),
        );
        for k in 0..50 {
            let inputs = [(k % 7) as f64 * 0.3, 3.0 + (k % 3) as f64];
            let (y1, y2) = (
                narrow_r.output(&narrow, &inputs),
                wide_r.output(&wide, &inputs),
            );
            assert_eq!(y1, y2);
            narrow.shift(y1, &inputs);
            wide.shift(y2, &inputs);
        }
    }

    #[test]
    fn shift_keeps_each_part_in_order() {
        let lags = Lags {
            outputs: 2,
            inputs: vec![3, 0, 1],
        };
        let mut psi = InformationVector::zeros(&lags);
        psi.shift(1.0, &[10.0, 20.0, 30.0]);
        psi.shift(2.0, &[11.0, 21.0, 31.0]);
        assert_eq!(psi.values, vec![2.0, 1.0, 11.0, 10.0, 0.0, 31.0]);
    }

    #[test]
    fn single_model_is_stable() {
        // Poles of z^2 - 1.7722 z + 0.77269: (1.7722 +- sqrt(3.14069 - 3.09076)) / 2 = (1.7722 +- 0.22345) / 2 = 0.99783, 0.77437.
        let mut moduli: Vec<f64> = paper_single().poles().iter().map(|p| p.norm()).collect();
        moduli.sort_by(f64::total_cmp);
        assert!(
            (moduli[0] - 0.77437).abs() < 1e-4 && (moduli[1] - 0.99783).abs() < 1e-4,
            "{moduli:?}"
        );
        assert_eq!(paper_single().unstable_pole(), None);
    }
}
