//! The multiple model of eq. 2.7: N local models on one shared information vector,
//! blended by the validity weights of the operating point.
//!
//! `y(k) = sum_i w_i(z(k)) f_i(psi(k-1), u(k))`, where `f_i` is local model `i` in
//! regression form and the past outputs in `psi` are the blended ones (not each local
//! model's own). The operating point `z(k)` is whatever the caller schedules on; the
//! plant schedules on its inputs of the same instant, `(u(k), v(k))`.

use crate::armax::{Armax, InformationVector, Lags, Regression};
use crate::validity::Validity;

/// N local models blended over a 2-D operating point.
#[derive(Debug, Clone, PartialEq)]
pub struct MultipleModel {
    pub locals: Vec<Regression>,
    pub validity: Validity,
    lags: Lags,
}

impl MultipleModel {
    /// Local models (any orders) and one validity function each.
    pub fn new(locals: &[Armax], validity: Validity) -> Self {
        assert_eq!(locals.len(), validity.len(), "one validity function per local model");
        let lags = locals.iter().map(Armax::lags).fold(Lags { outputs: 0, inputs: vec![] }, |all, l| all.union(&l));
        MultipleModel { locals: locals.iter().map(|m| m.regression(&lags)).collect(), validity, lags }
    }

    /// The lags of the shared information vector.
    pub fn lags(&self) -> &Lags {
        &self.lags
    }

    /// `y(k)` of eq. 2.7, with the normalised weights of `z` written into `weights`.
    #[inline]
    pub fn output(&self, psi: &InformationVector, inputs: &[f64], z: &[f64; 2], weights: &mut [f64]) -> f64 {
        self.validity.validity_weights(z, weights);
        self.locals.iter().zip(weights.iter()).map(|(local, w)| w * local.output(psi, inputs)).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn first_order(a: f64, b: f64, intercept: f64) -> Armax {
        Armax { a: vec![a], b: vec![vec![0.0, b], vec![0.0]], intercept }
    }

    #[test]
    fn one_sample_by_hand() {
        // Two first-order models on psi = [y(k-1), u(k-1)] = [2, 1]:
        // f_1 = 0.9 * 2 + 0.1 * 1 + 0 = 1.9, f_2 = 0.5 * 2 + 0.3 * 1 + 0.2 = 1.5.
        // Centres (0, 0) and (1, 0), sigma 1: at z = (0, 0) rho = 1, e^-0.5, so
        // y = (1.9 + 1.5 e^-0.5) / (1 + e^-0.5).
        let locals = [first_order(-0.9, 0.1, 0.0), first_order(-0.5, 0.3, 0.2)];
        let model = MultipleModel::new(&locals, Validity { centres: vec![[0.0, 0.0], [1.0, 0.0]], sigma: [1.0, 1.0] });
        let mut psi = InformationVector::zeros(model.lags());
        psi.shift(2.0, &[1.0, 0.0]);
        let mut w = [0.0; 2];
        let y = model.output(&psi, &[5.0, 0.0], &[0.0, 0.0], &mut w);
        let r = (-0.5f64).exp();
        assert!((y - (1.9 + 1.5 * r) / (1.0 + r)).abs() < 1e-15, "{y}");
    }

    #[test]
    fn equal_local_models_blend_into_themselves() {
        let m = first_order(-0.8, 0.2, 0.05);
        let model = MultipleModel::new(&[m.clone(), m.clone(), m.clone()], Validity {
            centres: vec![[0.0, 3.0], [1.0, 4.0], [2.0, 5.0]],
            sigma: [0.3, 0.2],
        });
        let single = m.regression(&m.lags());
        let (mut psi_multiple, mut psi_single) = (InformationVector::zeros(model.lags()), InformationVector::zeros(&m.lags()));
        let mut w = [0.0; 3];
        for k in 0..40 {
            let inputs = [(k % 5) as f64 * 0.4, 0.0];
            let y = model.output(&psi_multiple, &inputs, &[inputs[0], 4.0], &mut w);
            let expected = single.output(&psi_single, &inputs);
            assert!((y - expected).abs() < 1e-14);
            psi_multiple.shift(y, &inputs);
            psi_single.shift(expected, &inputs);
        }
    }
}
