//! Validity functions over the operating point and the interpolation weights built
//! from them (eq. 4.1, 4.2 of the paper; eq. 2.8 in general).
//!
//! `rho_i(z) = exp(-1/2 sum_k ((z_k - c_ik) / sigma_k)^2)` is a Gaussian around the centre
//! `c_i` of regime `i`, and `w_i = rho_i / sum_j rho_j`. The weights are computed with
//! the largest exponent subtracted first, which leaves the ratios unchanged and keeps
//! them defined far from every centre, where each `rho_i` underflows to zero.

use serde::{Deserialize, Serialize};

/// Gaussian validity functions over a two-dimensional operating point (for the plant:
/// heater voltage and fan voltage).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Validity {
    /// The centre of each regime.
    pub centres: Vec<[f64; 2]>,
    /// The width along each axis, shared by all regimes.
    pub sigma: [f64; 2],
}

impl Validity {
    pub fn len(&self) -> usize {
        self.centres.len()
    }

    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }

    /// The exponent of `rho_i(z)`.
    #[inline]
    fn exponent(&self, centre: &[f64; 2], z: &[f64; 2]) -> f64 {
        let mut sum = 0.0;
        for k in 0..2 {
            let d = (z[k] - centre[k]) / self.sigma[k];
            sum += d * d;
        }
        -0.5 * sum
    }

    /// The normalised weights `w_i(z)` of eq. 4.2 into `weights` (one per regime); they sum to one.
    #[inline]
    pub fn validity_weights(&self, z: &[f64; 2], weights: &mut [f64]) {
        let mut largest = f64::NEG_INFINITY;
        for (w, centre) in weights.iter_mut().zip(&self.centres) {
            *w = self.exponent(centre, z);
            largest = largest.max(*w);
        }
        let mut total = 0.0;
        for w in weights.iter_mut() {
            *w = (*w - largest).exp();
            total += *w;
        }
        for w in weights.iter_mut() {
            *w /= total;
        }
    }
}

/// The weights of the last operating point, recomputed only when the point changes (a
/// sampled model evaluates the same point twice per step: for the step and for the
/// outputs after it).
#[derive(Debug, Clone, PartialEq)]
pub struct CachedWeights {
    point: [f64; 2],
    weights: Vec<f64>,
}

impl CachedWeights {
    pub fn new(regimes: usize) -> Self {
        CachedWeights { point: [f64::NAN; 2], weights: vec![0.0; regimes] }
    }

    /// Forgets the cached point (call it when the validity functions change).
    pub fn invalidate(&mut self) {
        self.point = [f64::NAN; 2];
    }

    /// The weights of `validity` at `z`.
    #[inline]
    pub fn at(&mut self, validity: &Validity, z: &[f64; 2]) -> &[f64] {
        if self.point != *z {
            validity.validity_weights(z, &mut self.weights);
            self.point = *z;
        }
        &self.weights
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Validity {
        // DESIGN section 4: the centres of the four regime boxes, sigma_u = 0.43, sigma_v = 0.40.
        Validity { centres: vec![[0.5, 3.5], [0.5, 4.5], [1.5, 3.5], [1.5, 4.5]], sigma: [0.43, 0.40] }
    }

    #[test]
    fn weights_by_hand_at_a_centre() {
        // At z = (0.5, 3.5): exponents 0, -0.5 (1/0.4)^2 = -3.125, -0.5 (1/0.43)^2 = -2.70416,
        // and their sum -5.82916. w_1 = 1 / (1 + 0.04394 + 0.06693 + 0.00294) = 0.8979.
        let mut w = [0.0; 4];
        paper().validity_weights(&[0.5, 3.5], &mut w);
        let e = [0.0f64, -3.125, -0.5 / (0.43f64 * 0.43), -3.125 - 0.5 / (0.43f64 * 0.43)].map(f64::exp);
        let total: f64 = e.iter().sum();
        for (w, e) in w.iter().zip(e) {
            assert!((w - e / total).abs() < 1e-15, "{w} against {}", e / total);
        }
        assert!((w[0] - 0.8979).abs() < 1e-4, "{w:?}");
    }

    #[test]
    fn cached_weights_follow_the_point_and_the_validity() {
        let (mut validity, mut cache) = (paper(), CachedWeights::new(4));
        let mut fresh = [0.0; 4];
        for z in [[0.3, 3.9], [0.3, 3.9], [1.7, 4.1]] {
            validity.validity_weights(&z, &mut fresh);
            assert_eq!(cache.at(&validity, &z), fresh);
        }
        validity.sigma = [0.2, 0.9];
        cache.invalidate();
        validity.validity_weights(&[1.7, 4.1], &mut fresh);
        assert_eq!(cache.at(&validity, &[1.7, 4.1]), fresh);
    }

    #[test]
    fn weights_stay_defined_far_from_every_centre() {
        // At u = 100 every rho underflows to 0 in f64; the weights still sum to one and
        // favour the regimes with the nearer centre (u_c = 1.5), equally.
        let validity = paper();
        assert_eq!(validity.exponent(&validity.centres[2], &[100.0, 4.0]).exp(), 0.0);
        let mut w = [0.0; 4];
        validity.validity_weights(&[100.0, 4.0], &mut w);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        assert!((w[2] - 0.5).abs() < 1e-12 && (w[3] - 0.5).abs() < 1e-12, "{w:?}");
    }
}
