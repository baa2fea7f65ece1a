//! Output-error refinement of a blended model: the local models' coefficients (and,
//! with more than one local model, the two widths of the validity functions) fitted to
//! the free-run (simulation) error by Levenberg-Marquardt, from a least-squares start.
//!
//! The model is the one the NARMAX FMU runs: every local model has the same orders,
//! `d(k) = sum_i w_i(k) phi(k)' theta_i` with `d = y - y_offset`, the weights of
//! `(u(k - d_u), v(k - d_v))` (fixed delays), and the past outputs in `phi(k)` the model's own blended ones. The
//! Jacobian of the simulation comes from the sensitivity recursion
//! `s(k) = w_i(k) phi(k) + sum_l alpha_l(k) s(k-l)`, where `alpha_l(k) = -sum_i w_i(k) a_il`
//! is the blended coefficient of `d(k-l)`; for a width,
//! `d w_i / d ln sigma = w_i (g_i - sum_j w_j g_j)` with `g_i = ((z - c_i) / sigma)^2`.
//!
//! The refinement fits on the estimation experiments and keeps, of all the iterates it
//! accepts, the one whose simulation error on the selection experiment is lowest (the
//! start included), so it never makes the selection error worse than the start.

use multimodel::{Armax, SchedulingDelays, Validity};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::arx::Orders;
use crate::data::Experiment;
use crate::multiple::{simulate_multiple, Sharing};

/// What a refinement found.
#[derive(Debug, Clone, PartialEq)]
pub struct Refined {
    pub locals: Vec<Armax>,
    pub validity: Validity,
    /// The mean squared simulation error on the selection data at the start and at the end.
    pub selection_start: f64,
    pub selection_end: f64,
}

/// The largest number of Levenberg-Marquardt iterations.
pub const MAX_ITERATIONS: usize = 100;

/// A blended model as one parameter vector: per local model `[a, b_u, b_v, c]` in the
/// order of the regressor, then `ln sigma_u, ln sigma_v` when the widths are free.
#[derive(Debug, Clone)]
struct Layout {
    orders: Orders,
    centres: Vec<[f64; 2]>,
    delays: SchedulingDelays,
    free_widths: bool,
    /// For each coefficient of the full vector, the free parameter it is ([`Sharing`]),
    /// and the number of free coefficients.
    shared: (Vec<usize>, usize),
}

impl Layout {
    fn new(
        orders: Orders,
        centres: Vec<[f64; 2]>,
        delays: SchedulingDelays,
        free_widths: bool,
        sharing: Sharing,
    ) -> Self {
        let shared = sharing.map(&orders, centres.len());
        Layout {
            orders,
            centres,
            delays,
            free_widths,
            shared,
        }
    }

    fn per_model(&self) -> usize {
        self.orders.model_parameters()
    }

    /// The length of the full vector (every local model's coefficients, then the widths).
    fn len(&self) -> usize {
        self.centres.len() * self.per_model() + if self.free_widths { 2 } else { 0 }
    }

    /// The length of the free vector.
    fn free_len(&self) -> usize {
        self.shared.1 + if self.free_widths { 2 } else { 0 }
    }

    /// The free parameter of each entry of the full vector.
    fn free_index(&self, full: usize) -> usize {
        let coefficients = self.shared.0.len();
        if full < coefficients {
            self.shared.0[full]
        } else {
            self.shared.1 + full - coefficients
        }
    }

    /// The free vector of a full one whose shared entries agree.
    fn to_free(&self, p: &[f64]) -> Vec<f64> {
        let mut q = vec![0.0; self.free_len()];
        for (i, x) in p.iter().enumerate() {
            q[self.free_index(i)] = *x;
        }
        q
    }

    fn to_full(&self, q: &[f64]) -> Vec<f64> {
        (0..self.len()).map(|i| q[self.free_index(i)]).collect()
    }

    /// `J'J` and `J'e` of the free parameters from those of the full vector.
    fn contract(&self, normal: &Normal) -> (DMatrix<f64>, DVector<f64>) {
        let full = normal.matrix();
        let (mut jtj, mut jte) = (
            DMatrix::zeros(self.free_len(), self.free_len()),
            DVector::zeros(self.free_len()),
        );
        for i in 0..self.len() {
            jte[self.free_index(i)] += normal.jte[i];
            for j in 0..self.len() {
                jtj[(self.free_index(i), self.free_index(j))] += full[(i, j)];
            }
        }
        (jtj, jte)
    }

    fn pack(&self, locals: &[Armax], sigma: [f64; 2]) -> Vec<f64> {
        let o = &self.orders;
        let mut p = Vec::with_capacity(self.len());
        for m in locals {
            p.extend_from_slice(&m.a);
            p.extend_from_slice(&m.b[0][o.nk[0]..o.nk[0] + o.nb[0]]);
            p.extend_from_slice(&m.b[1][o.nk[1]..o.nk[1] + o.nb[1]]);
            p.push(m.intercept);
        }
        if self.free_widths {
            p.extend(sigma.map(f64::ln));
        }
        p
    }

    fn unpack(&self, p: &[f64], sigma: [f64; 2]) -> (Vec<Armax>, Validity) {
        let locals = p[..self.centres.len() * self.per_model()]
            .chunks(self.per_model())
            .map(|theta| self.orders.model(theta))
            .collect();
        let sigma = if self.free_widths {
            [p[p.len() - 2].exp(), p[p.len() - 1].exp()]
        } else {
            sigma
        };
        (
            locals,
            Validity {
                centres: self.centres.clone(),
                sigma,
            },
        )
    }
}

/// The normal equations of the simulation error on one experiment: `J'J`, `J'e` and
/// `e'e`, with `e` the measured minus the simulated output.
struct Normal {
    /// Row-major, upper triangle only until [`Normal::matrix`].
    jtj: Vec<f64>,
    jte: DVector<f64>,
    squares: f64,
    samples: usize,
}

impl Normal {
    fn zeros(n: usize) -> Self {
        Normal {
            jtj: vec![0.0; n * n],
            jte: DVector::zeros(n),
            squares: 0.0,
            samples: 0,
        }
    }

    fn add(mut self, other: Normal) -> Normal {
        for (a, b) in self.jtj.iter_mut().zip(&other.jtj) {
            *a += b;
        }
        self.jte += other.jte;
        self.squares += other.squares;
        self.samples += other.samples;
        self
    }

    /// `J'J` as a full symmetric matrix.
    fn matrix(&self) -> DMatrix<f64> {
        let n = self.jte.len();
        DMatrix::from_fn(n, n, |i, j| self.jtj[i.min(j) * n + i.max(j)])
    }
}

/// The free run of the blended model on `data` with its sensitivities, accumulated into
/// the normal equations. A run that diverges gives an infinite error.
fn normal_equations(
    layout: &Layout,
    p: &[f64],
    sigma: [f64; 2],
    data: &Experiment,
    y_offset: f64,
) -> Normal {
    let (locals, validity) = layout.unpack(p, sigma);
    let o = &layout.orders;
    let (n, per, total) = (locals.len(), layout.per_model(), layout.len());
    let history = o.na.max(1);
    let mut normal = Normal::zeros(total);
    // Ring buffers of the last `history` outputs and sensitivities.
    let mut d_past = vec![data.y[0] - y_offset; history];
    let mut s_past = vec![vec![0.0; total]; history];
    let (mut w, mut f, mut phi, mut s) =
        (vec![0.0; n], vec![0.0; n], vec![0.0; per], vec![0.0; total]);
    let input = |signal: &[f64], k: usize, lag: usize| signal[k.saturating_sub(lag)];
    for k in 0..data.len() {
        let head = k % history;
        for l in 0..o.na {
            phi[l] = -d_past[(head + history - 1 - l) % history];
        }
        for m in 0..o.nb[0] {
            phi[o.na + m] = input(&data.u, k, o.nk[0] + m);
        }
        for m in 0..o.nb[1] {
            phi[o.na + o.nb[0] + m] = input(&data.v, k, o.nk[1] + m);
        }
        phi[per - 1] = 1.0;
        let z = layout.delays.point(&data.u, &data.v, k);
        validity.validity_weights(&z, &mut w);
        let mut d = 0.0;
        for i in 0..n {
            f[i] = phi
                .iter()
                .zip(&p[i * per..(i + 1) * per])
                .map(|(x, t)| x * t)
                .sum();
            d += w[i] * f[i];
        }
        for i in 0..n {
            for j in 0..per {
                s[i * per + j] = w[i] * phi[j];
            }
        }
        if layout.free_widths {
            for axis in 0..2 {
                let g = |i: usize| {
                    ((z[axis] - validity.centres[i][axis]) / validity.sigma[axis]).powi(2)
                };
                let mean: f64 = (0..n).map(|i| w[i] * g(i)).sum();
                s[n * per + axis] = (0..n).map(|i| w[i] * (g(i) - mean) * f[i]).sum();
            }
        }
        for l in 0..o.na {
            let alpha: f64 = -(0..n).map(|i| w[i] * p[i * per + l]).sum::<f64>();
            let past = &s_past[(head + history - 1 - l) % history];
            for (s, past) in s.iter_mut().zip(past) {
                *s += alpha * past;
            }
        }
        let e = data.y[k] - y_offset - d;
        if !e.is_finite() || e.abs() > 1e6 {
            normal.squares = f64::INFINITY;
            return normal;
        }
        normal.squares += e * e;
        for (a, &sa) in s.iter().enumerate() {
            if sa != 0.0 {
                for (slot, sb) in normal.jtj[a * total + a..(a + 1) * total]
                    .iter_mut()
                    .zip(&s[a..])
                {
                    *slot += sa * sb;
                }
            }
        }
        for (jte, s) in normal.jte.iter_mut().zip(&s) {
            *jte += s * e;
        }
        d_past[head] = d;
        s_past[head].copy_from_slice(&s);
    }
    normal.samples = data.len();
    normal
}

fn normal_equations_all(
    layout: &Layout,
    p: &[f64],
    sigma: [f64; 2],
    experiments: &[&Experiment],
    y_offset: f64,
) -> Normal {
    // Each experiment on its own thread, summed in their order: the same sums, to the bit,
    // however the threads ran.
    let each: Vec<Normal> = experiments
        .par_iter()
        .map(|data| normal_equations(layout, p, sigma, data, y_offset))
        .collect();
    each.into_iter()
        .fold(Normal::zeros(layout.len()), Normal::add)
}

/// The mean squared simulation error of a blended model over the experiments (infinite
/// if it diverges).
pub fn simulation_mse(
    locals: &[Armax],
    validity: &Validity,
    delays: SchedulingDelays,
    experiments: &[&Experiment],
    y_offset: f64,
) -> f64 {
    let (squares, samples) = experiments
        .iter()
        .fold((0.0, 0), |(squares, samples), data| {
            let simulated = simulate_multiple(locals, validity, delays, data, y_offset);
            (
                squares
                    + data
                        .y
                        .iter()
                        .zip(&simulated)
                        .map(|(y, s)| (y - s).powi(2))
                        .sum::<f64>(),
                samples + data.len(),
            )
        });
    let mse = squares / samples as f64;
    if mse.is_finite() {
        mse
    } else {
        f64::INFINITY
    }
}

/// The largest pole modulus a refined local model may have: a time constant of 100 s at
/// T = 0.1 s, five times the heater's slowest (about 20 s, pole 0.995). Without it the
/// refinement of shared denominators stopped with the low-fan models' pole at 1 - 3e-12,
/// each of them alone an integrator with no steady state, though their blend was fine.
pub const MAX_POLE_MODULUS: f64 = 0.999;

/// How many of the local models have a pole beyond [`MAX_POLE_MODULUS`].
fn beyond_pole_margin(locals: &[Armax]) -> usize {
    locals
        .iter()
        .filter(|m| m.poles().iter().any(|p| p.norm() > MAX_POLE_MODULUS))
        .count()
}

/// Refines `locals` (all of `orders`, sharing coefficients as `sharing` says) under
/// `validity`, scheduled with `delays`, on the free-run error of
/// `estimation`, keeping the iterate best on `selection`. The widths are refined too
/// when there is more than one local model. A step that gives more local models a pole
/// beyond [`MAX_POLE_MODULUS`] than the current iterate has is refused (an FMU refuses an
/// unstable local model; a start with one may still be refined towards a stable set).
#[allow(clippy::too_many_arguments)]
pub fn refine(
    locals: &[Armax],
    validity: &Validity,
    delays: SchedulingDelays,
    orders: Orders,
    sharing: Sharing,
    estimation: &[&Experiment],
    selection: &[&Experiment],
    y_offset: f64,
) -> Refined {
    let orders = Orders { nc: 0, ..orders };
    let layout = Layout::new(
        orders,
        validity.centres.clone(),
        delays,
        locals.len() > 1,
        sharing,
    );
    let sigma = validity.sigma;
    let mut p = layout.to_free(&layout.pack(locals, sigma));
    let selection_start = simulation_mse(locals, validity, delays, selection, y_offset);
    let mut best = (selection_start, p.clone());
    let mut normal =
        normal_equations_all(&layout, &layout.to_full(&p), sigma, estimation, y_offset);
    let mut lambda = 1e-3;
    // A start whose simulation diverges gives no gradient to follow.
    let iterations = if normal.squares.is_finite() {
        MAX_ITERATIONS
    } else {
        0
    };
    for _ in 0..iterations {
        let (mut system, jte) = layout.contract(&normal);
        for i in 0..system.nrows() {
            system[(i, i)] *= 1.0 + lambda;
            system[(i, i)] += 1e-12;
        }
        let Some(step) = system.cholesky().map(|c| c.solve(&jte)) else {
            lambda *= 10.0;
            continue;
        };
        let candidate: Vec<f64> = p.iter().zip(step.iter()).map(|(p, s)| p + s).collect();
        let (models, _) = layout.unpack(&layout.to_full(&candidate), sigma);
        let next = (beyond_pole_margin(&models)
            <= beyond_pole_margin(&layout.unpack(&layout.to_full(&p), sigma).0))
        .then(|| {
            normal_equations_all(
                &layout,
                &layout.to_full(&candidate),
                sigma,
                estimation,
                y_offset,
            )
        })
        .filter(|next| next.squares < normal.squares);
        if let Some(next) = next {
            let relative = (normal.squares - next.squares) / normal.squares;
            p = candidate;
            normal = next;
            lambda = (lambda / 3.0).max(1e-9);
            let (models, validity) = layout.unpack(&layout.to_full(&p), sigma);
            let on_selection = simulation_mse(&models, &validity, delays, selection, y_offset);
            if on_selection < best.0 {
                best = (on_selection, p.clone());
            }
            if relative < 1e-7 {
                break;
            }
        } else {
            lambda *= 4.0;
            if lambda > 1e8 {
                break;
            }
        }
    }
    let (locals, validity) = layout.unpack(&layout.to_full(&best.1), sigma);
    Refined {
        locals,
        validity,
        selection_start,
        selection_end: best.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sensitivities_are_the_derivatives_of_the_simulation_error() {
        // -2 J'e is the gradient of e'e: compared with central differences of e'e itself,
        // in every parameter, and with the denominators shared (four models on a 2 x 2
        // grid, two fan levels) in every free parameter, where a shared coefficient moves
        // in every local model that shares it.
        let orders = Orders {
            na: 2,
            nb: [2, 1],
            nk: [1, 2],
            nc: 0,
        };
        let delays = SchedulingDelays { u: 3, v: 1 };
        let centres = vec![[0.5, 3.5], [0.5, 4.5], [1.5, 3.5], [1.5, 4.5]];
        let locals: Vec<Armax> = (0..4)
            .map(|i| {
                let x = i as f64;
                Armax {
                    a: vec![-1.2 + 0.1 * (i % 2) as f64, 0.3],
                    b: vec![vec![0.0, 0.05, 0.02 * x], vec![0.0, 0.0, -0.01]],
                    intercept: 0.02 * x,
                }
            })
            .collect();
        let sigma = [0.6, 0.7];
        let mut noise = thermal_physics::GaussianNoise::new(3);
        let n = 300;
        let u: Vec<f64> = (0..n)
            .map(|k| {
                if (k / 7) % 2 == 0 {
                    2.0 * noise.uniform()
                } else {
                    1.0
                }
            })
            .collect();
        let v: Vec<f64> = (0..n)
            .map(|k| 3.0 + 2.0 * ((k / 13) as f64 * 0.37).fract())
            .collect();
        let y: Vec<f64> = (0..n)
            .map(|k| 1.0 + 0.3 * (k as f64 * 0.05).sin())
            .collect();
        let data = Experiment {
            time: (0..n).map(|k| k as f64).collect(),
            u,
            v,
            y,
        };
        for sharing in [Sharing::None, Sharing::DenominatorsAlongU { fan_levels: 2 }] {
            let layout = Layout::new(orders, centres.clone(), delays, true, sharing);
            let q = layout.to_free(&layout.pack(&locals, sigma));
            assert_eq!(layout.to_full(&q), layout.pack(&locals, sigma));
            let (_, jte) = layout.contract(&normal_equations(
                &layout,
                &layout.to_full(&q),
                sigma,
                &data,
                1.0,
            ));
            for i in 0..q.len() {
                let h = 1e-6;
                let cost = |delta: f64| {
                    let mut q = q.clone();
                    q[i] += delta;
                    normal_equations(&layout, &layout.to_full(&q), sigma, &data, 1.0).squares
                };
                let numeric = (cost(h) - cost(-h)) / (2.0 * h);
                let analytic = -2.0 * jte[i];
                assert!(
                    (numeric - analytic).abs() <= 1e-5 * (1.0 + analytic.abs()),
                    "{sharing:?}, parameter {i}: {numeric} against {analytic}"
                );
            }
        }
    }
}
