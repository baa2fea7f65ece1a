//! Validity functions over the operating point and the interpolation weights built
//! from them (eq. 4.1, 4.2 of the paper; eq. 2.8 in general).
//!
//! `rho_i(z) = exp(-1/2 sum_k ((z_k - c_ik) / sigma_k)^2)` is a Gaussian around the centre
//! `c_i` of regime `i`, and `w_i = rho_i / sum_j rho_j`. The weights are computed with
//! the largest exponent subtracted first, which leaves the ratios unchanged and keeps
//! them defined far from every centre, where each `rho_i` underflows to zero.
//!
//! A blended plant model takes the operating point of sample k some samples back along
//! each axis ([`SchedulingDelays`]): `z(k) = (u(k - d_u), v(k - d_v))`, so that its weights
//! can follow the plant's regime, which an input changes only after the plant's delay;
//! [`PointHistory`] keeps the past inputs that point needs.

use std::collections::VecDeque;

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
        for (w, centre) in weights.iter_mut().zip(&self.centres) {
            *w = self.exponent(centre, z);
        }
        normalised_exponentials(weights);
    }
}

/// Turns exponents into `exp(e_i) / sum_j exp(e_j)` in place, the largest subtracted first.
#[inline]
fn normalised_exponentials(exponents: &mut [f64]) {
    let largest = exponents.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let mut total = 0.0;
    for e in exponents.iter_mut() {
        *e = (*e - largest).exp();
        total += *e;
    }
    for e in exponents.iter_mut() {
        *e /= total;
    }
}

/// The weights of the last operating point, recomputed only when the point changes (a
/// sampled model evaluates the same point twice per step: for the step and for the
/// outputs after it).
///
/// When the centres are a grid (every pair of a set of heater and a set of fan
/// coordinates, once each, in any order), the Gaussian product separates: `w_ij = a_i b_j`,
/// with `a_i = rho_u(z_u - c_u,i) / sum_k rho_u(z_u - c_u,k)` along u and `b_j` likewise
/// along v (the sum over the grid is the product of the two sums, and the largest exponent
/// the sum of the two largest). So each axis costs one exponential per coordinate of the
/// grid, 3 + 3 for a 3 x 3 grid rather than 9, and an axis whose coordinate has not moved
/// keeps its factors. The weights agree with [`Validity::validity_weights`] to rounding.
#[derive(Debug, Clone, PartialEq)]
pub struct CachedWeights {
    point: [f64; 2],
    weights: Vec<f64>,
    /// The grid of the validity functions, found at the first point after
    /// [`CachedWeights::invalidate`] (`None` inside: the centres are not a grid).
    grid: Option<Option<Grid>>,
}

/// Centres on a grid, and each axis's factors at its last coordinate.
#[derive(Debug, Clone, PartialEq)]
struct Grid {
    /// The distinct coordinates of the centres along u and along v.
    axes: [Vec<f64>; 2],
    /// Each centre's place on each axis.
    places: Vec<[usize; 2]>,
    /// The coordinate each axis's factors are for, and the factors.
    at: [f64; 2],
    factors: [Vec<f64>; 2],
}

impl Grid {
    fn of(centres: &[[f64; 2]]) -> Option<Grid> {
        let mut axes: [Vec<f64>; 2] = [vec![], vec![]];
        for centre in centres {
            for (axis, &c) in axes.iter_mut().zip(centre) {
                if !axis.contains(&c) {
                    axis.push(c);
                }
            }
        }
        let place = |axis: &[f64], c: f64| {
            axis.iter()
                .position(|&x| x == c)
                .expect("every coordinate is on its axis")
        };
        let places: Vec<[usize; 2]> = centres
            .iter()
            .map(|c| [place(&axes[0], c[0]), place(&axes[1], c[1])])
            .collect();
        let mut seen = vec![false; axes[0].len() * axes[1].len()];
        for [i, j] in &places {
            if std::mem::replace(&mut seen[i * axes[1].len() + j], true) {
                return None;
            }
        }
        let factors = [vec![0.0; axes[0].len()], vec![0.0; axes[1].len()]];
        (seen.iter().all(|&s| s) && centres.len() > 1).then_some(Grid {
            axes,
            places,
            at: [f64::NAN; 2],
            factors,
        })
    }

    /// The weights at `z` into `weights`, each axis's factors computed again only where
    /// its coordinate moved: along each axis, the normalised exponentials of its exponents.
    fn weights(&mut self, sigma: &[f64; 2], z: &[f64; 2], weights: &mut [f64]) {
        for axis in 0..2 {
            if self.at[axis] == z[axis] {
                continue;
            }
            let factors = &mut self.factors[axis];
            for (f, c) in factors.iter_mut().zip(&self.axes[axis]) {
                let d = (z[axis] - c) / sigma[axis];
                *f = -0.5 * d * d;
            }
            normalised_exponentials(factors);
            self.at[axis] = z[axis];
        }
        for (w, [i, j]) in weights.iter_mut().zip(&self.places) {
            *w = self.factors[0][*i] * self.factors[1][*j];
        }
    }
}

impl CachedWeights {
    pub fn new(regimes: usize) -> Self {
        CachedWeights {
            point: [f64::NAN; 2],
            weights: vec![0.0; regimes],
            grid: None,
        }
    }

    /// Forgets the cached point (call it when the validity functions change).
    pub fn invalidate(&mut self) {
        self.point = [f64::NAN; 2];
        self.grid = None;
    }

    /// The weights of `validity` at `z`.
    #[inline]
    pub fn at(&mut self, validity: &Validity, z: &[f64; 2]) -> &[f64] {
        if self.point != *z {
            match self.grid.get_or_insert_with(|| Grid::of(&validity.centres)) {
                Some(grid) => grid.weights(&validity.sigma, z, &mut self.weights),
                None => validity.validity_weights(z, &mut self.weights),
            }
            self.point = *z;
        }
        &self.weights
    }
}

/// How many samples back a blended plant model takes its operating point along u and
/// along v; zero along both is the paper's `w_i(u(k), v(k))`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SchedulingDelays {
    pub u: usize,
    pub v: usize,
}

impl SchedulingDelays {
    /// The paper's: the inputs of the same sample.
    pub const SAME_SAMPLE: SchedulingDelays = SchedulingDelays { u: 0, v: 0 };

    /// The operating point of sample `k` of a record that rested at its first inputs
    /// before it started.
    #[inline]
    pub fn point(&self, u: &[f64], v: &[f64], k: usize) -> [f64; 2] {
        [u[k.saturating_sub(self.u)], v[k.saturating_sub(self.v)]]
    }
}

/// The inputs of the last samples, as many as [`SchedulingDelays`] reach back, most
/// recent first.
#[derive(Debug, Clone, PartialEq)]
pub struct PointHistory {
    pub delays: SchedulingDelays,
    past: VecDeque<[f64; 2]>,
}

impl PointHistory {
    /// The history of inputs held at `inputs`.
    pub fn at_rest(delays: SchedulingDelays, inputs: [f64; 2]) -> Self {
        PointHistory {
            delays,
            past: std::iter::repeat_n(inputs, delays.u.max(delays.v)).collect(),
        }
    }

    /// The operating point of the sample whose inputs are `inputs`.
    #[inline]
    pub fn point(&self, inputs: [f64; 2]) -> [f64; 2] {
        let at = |delay: usize, axis: usize| {
            if delay == 0 {
                inputs[axis]
            } else {
                self.past[delay - 1][axis]
            }
        };
        [at(self.delays.u, 0), at(self.delays.v, 1)]
    }

    /// Moves one sample on: `inputs` become the most recent past ones.
    #[inline]
    pub fn push(&mut self, inputs: [f64; 2]) {
        if self.past.pop_back().is_some() {
            self.past.push_front(inputs);
        }
    }

    /// How many numbers [`PointHistory::values`] gives.
    pub fn value_count(&self) -> usize {
        2 * self.past.len()
    }

    /// The past inputs as numbers (for an FMU state), most recent first.
    pub fn values(&self) -> Vec<f64> {
        self.past.iter().flatten().copied().collect()
    }

    /// Restores what [`PointHistory::values`] gave; `false` when the count does not fit.
    pub fn set_values(&mut self, values: &[f64]) -> bool {
        if values.len() != 2 * self.past.len() {
            return false;
        }
        self.past = values.chunks(2).map(|pair| [pair[0], pair[1]]).collect();
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Validity {
        // DESIGN section 4: the centres of the four regime boxes, sigma_u = 0.43, sigma_v = 0.40.
        Validity {
            centres: vec![[0.5, 3.5], [0.5, 4.5], [1.5, 3.5], [1.5, 4.5]],
            sigma: [0.43, 0.40],
        }
    }

    #[test]
    fn weights_by_hand_at_a_centre() {
        // At z = (0.5, 3.5): exponents 0, -0.5 (1/0.4)^2 = -3.125, -0.5 (1/0.43)^2 = -2.70416,
        // and their sum -5.82916. w_1 = 1 / (1 + 0.04394 + 0.06693 + 0.00294) = 0.8979.
        let mut w = [0.0; 4];
        paper().validity_weights(&[0.5, 3.5], &mut w);
        let e = [
            0.0f64,
            -3.125,
            -0.5 / (0.43f64 * 0.43),
            -3.125 - 0.5 / (0.43f64 * 0.43),
        ]
        .map(f64::exp);
        let total: f64 = e.iter().sum();
        for (w, e) in w.iter().zip(e) {
            assert!((w - e / total).abs() < 1e-15, "{w} against {}", e / total);
        }
        assert!((w[0] - 0.8979).abs() < 1e-4, "{w:?}");
    }

    /// `w` within `tolerance` of `expected`, each weight relative to itself (the smallest
    /// weights far from a centre are many orders below the largest).
    fn assert_close(w: &[f64], expected: &[f64], tolerance: f64) {
        for (a, b) in w.iter().zip(expected) {
            assert!(
                (a - b).abs() <= tolerance * b.abs().max(f64::MIN_POSITIVE),
                "{w:?} against {expected:?}"
            );
        }
    }

    #[test]
    fn cached_weights_follow_the_point_and_the_validity() {
        let (mut validity, mut cache) = (paper(), CachedWeights::new(4));
        let mut fresh = [0.0; 4];
        for z in [[0.3, 3.9], [0.3, 3.9], [1.7, 3.9], [1.7, 4.1]] {
            validity.validity_weights(&z, &mut fresh);
            assert_close(cache.at(&validity, &z), &fresh, 1e-15);
        }
        validity.sigma = [0.2, 0.9];
        cache.invalidate();
        validity.validity_weights(&[1.7, 4.1], &mut fresh);
        assert_close(cache.at(&validity, &[1.7, 4.1]), &fresh, 1e-15);
    }

    #[test]
    fn on_a_grid_in_any_order_the_separated_weights_are_the_full_ones() {
        // A 3 x 3 grid listed column by column and shuffled, and points near, between and
        // far from the centres (u = 100: every full exponential underflows, as above),
        // the heater moving alone, then the fan: the separated product against the
        // Gaussian of each centre.
        let mut centres: Vec<[f64; 2]> = [0.5, 3.5, 1.2]
            .iter()
            .flat_map(|&v| [0.1, 1.9, 1.0].map(|u| [u, v]))
            .collect();
        centres.swap(0, 7);
        centres.swap(2, 5);
        let validity = Validity {
            centres,
            sigma: [0.45, 0.6],
        };
        let mut cache = CachedWeights::new(9);
        let mut fresh = [0.0; 9];
        // Both compute `exp(e - largest)` from exponents `e` that carry their own rounding,
        // about |e| 2.2e-16: near the centres they agree to 1e-14 of each weight; at
        // (-3, 9), with exponents near -400, to 3e-13 of the largest weight.
        for z in [[0.1, 3.5], [0.7, 3.5], [1.3, 3.5], [1.3, 2.2], [0.55, 1.2]] {
            validity.validity_weights(&z, &mut fresh);
            assert_close(cache.at(&validity, &z), &fresh, 1e-14);
            assert!(
                cache.grid.as_ref().is_some_and(Option::is_some),
                "the grid was not found"
            );
        }
        for z in [[100.0, 2.2], [-3.0, 9.0]] {
            validity.validity_weights(&z, &mut fresh);
            let largest = cache
                .at(&validity, &z)
                .iter()
                .zip(&fresh)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(largest < 1e-12, "{z:?}: {largest}");
            assert!(
                cache.grid.as_ref().is_some_and(Option::is_some),
                "the grid was not found"
            );
        }
    }

    #[test]
    fn centres_that_are_not_a_grid_keep_the_full_weights() {
        // Three corners of a square (one pair missing), and a centre listed twice.
        for centres in [
            vec![[0.5, 3.5], [1.5, 3.5], [0.5, 4.5]],
            vec![[0.5, 3.5], [0.5, 3.5], [1.5, 4.5], [1.5, 3.5]],
        ] {
            let validity = Validity {
                centres,
                sigma: [0.43, 0.4],
            };
            let (mut cache, mut fresh) = (
                CachedWeights::new(validity.len()),
                vec![0.0; validity.len()],
            );
            validity.validity_weights(&[0.9, 4.1], &mut fresh);
            assert_eq!(cache.at(&validity, &[0.9, 4.1]), fresh.as_slice());
            assert_eq!(cache.grid, Some(None));
        }
    }

    #[test]
    fn weights_stay_defined_far_from_every_centre() {
        // At u = 100 every rho underflows to 0 in f64; the weights still sum to one and
        // favour the regimes with the nearer centre (u_c = 1.5), equally.
        let validity = paper();
        assert_eq!(
            validity.exponent(&validity.centres[2], &[100.0, 4.0]).exp(),
            0.0
        );
        let mut w = [0.0; 4];
        validity.validity_weights(&[100.0, 4.0], &mut w);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        assert!(
            (w[2] - 0.5).abs() < 1e-12 && (w[3] - 0.5).abs() < 1e-12,
            "{w:?}"
        );
    }

    #[test]
    fn the_history_gives_the_delayed_inputs() {
        // Delays 2 along u, 1 along v, at rest at (0.5, 4); then inputs (1, 3), (2, 5), (0, 4):
        // the points are (0.5, 4), (0.5, 3)... by the definition z(k) = (u(k-2), v(k-1)).
        let delays = SchedulingDelays { u: 2, v: 1 };
        let mut history = PointHistory::at_rest(delays, [0.5, 4.0]);
        let inputs = [[1.0, 3.0], [2.0, 5.0], [0.0, 4.0], [1.5, 3.5]];
        let expected = [[0.5, 4.0], [0.5, 3.0], [1.0, 5.0], [2.0, 4.0]];
        let u: Vec<f64> = std::iter::once(0.5)
            .chain(inputs.iter().map(|x| x[0]))
            .collect();
        let v: Vec<f64> = std::iter::once(4.0)
            .chain(inputs.iter().map(|x| x[1]))
            .collect();
        for (k, (x, e)) in inputs.iter().zip(expected).enumerate() {
            assert_eq!(history.point(*x), e, "sample {k}");
            // The same point from a record whose sample 0 is the rest.
            assert_eq!(delays.point(&u, &v, k + 1), e);
            history.push(*x);
        }
        let mut restored = PointHistory::at_rest(delays, [0.0, 0.0]);
        assert!(restored.set_values(&history.values()) && restored == history);
        assert!(!restored.set_values(&[1.0]));
        // No delay: the inputs themselves, and nothing to keep.
        let same = PointHistory::at_rest(SchedulingDelays::SAME_SAMPLE, [0.5, 4.0]);
        assert_eq!(same.point([1.2, 3.3]), [1.2, 3.3]);
        assert!(same.values().is_empty());
    }
}
