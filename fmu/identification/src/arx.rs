//! ARX models by least squares and ARMAX models by extended least squares.
//!
//! The model, in deviations `y - y_offset` of the output and raw inputs:
//! `y(t) = -sum_j a_j y(t-j) + sum_k b_uk u(t-nk_u-k) + sum_k b_vk v(t-nk_v-k) + c
//!         + sum_j c_j e(t-j) + e(t)`
//! ARX has no `c_j` and is one linear least-squares problem, solved by QR (no normal
//! equations, so the condition number is not squared). ARMAX with `nc > 0` is fitted by
//! extended least squares: the residuals of the previous fit stand in for the unknown
//! e(t-j) as extra regressors, until the parameters settle. On coloured noise ARX is
//! biased and ELS is not.

use multimodel::Armax;
use nalgebra::{DMatrix, DVector};

use crate::data::Experiment;
use crate::metrics::{akaike, lowest};
use crate::IdentificationError;

/// Orders and delays: `na` past outputs; per input (u, v) `nb` coefficients from delay
/// `nk` on; `nc` noise coefficients (0 for ARX).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Orders {
    pub na: usize,
    pub nb: [usize; 2],
    pub nk: [usize; 2],
    pub nc: usize,
}

impl Orders {
    /// The first sample whose regressors are all inside the data.
    fn first_sample(&self) -> usize {
        let input_lag = (0..2)
            .map(|j| (self.nk[j] + self.nb[j]).saturating_sub(1))
            .max()
            .unwrap_or(0);
        self.na.max(input_lag).max(self.nc)
    }

    /// Parameters without the noise part: a, b_u, b_v, intercept.
    pub(crate) fn model_parameters(&self) -> usize {
        self.na + self.nb[0] + self.nb[1] + 1
    }

    pub fn parameters(&self) -> usize {
        self.model_parameters() + self.nc
    }

    /// The regressor of sample `t`: `[-y(t-1).., u.., v.., 1, e(t-1)..]`, and the target.
    fn regressor(
        &self,
        data: &Experiment,
        y_offset: f64,
        residuals: Option<&[f64]>,
        t: usize,
        row: &mut Vec<f64>,
    ) {
        row.clear();
        row.extend((1..=self.na).map(|j| -(data.y[t - j] - y_offset)));
        for (input, signal) in [&data.u, &data.v].into_iter().enumerate() {
            row.extend((0..self.nb[input]).map(|k| signal[t - self.nk[input] - k]));
        }
        row.push(1.0);
        if let Some(e) = residuals {
            row.extend((1..=self.nc).map(|j| e[t - j]));
        }
    }

    /// The fitted model: `theta` in regressor order.
    pub(crate) fn model(&self, theta: &[f64]) -> Armax {
        let a = theta[..self.na].to_vec();
        let mut b = Vec::with_capacity(2);
        let mut at = self.na;
        for input in 0..2 {
            let mut coefficients = vec![0.0; self.nk[input]];
            coefficients.extend_from_slice(&theta[at..at + self.nb[input]]);
            at += self.nb[input];
            b.push(coefficients);
        }
        Armax {
            a,
            b,
            intercept: theta[at],
        }
    }
}

/// The regressor rows and targets of every sample with a full regressor, and which
/// `(experiment, sample)` each row is.
pub(crate) fn regression_rows(
    orders: &Orders,
    experiments: &[&Experiment],
    y_offset: f64,
    residuals: Option<&[Vec<f64>]>,
) -> (Vec<Vec<f64>>, Vec<f64>, Vec<(usize, usize)>) {
    let mut rows = Vec::new();
    let mut targets = Vec::new();
    let mut samples = Vec::new();
    let start = orders.first_sample();
    for (index, data) in experiments.iter().enumerate() {
        for t in start..data.len() {
            let mut row = Vec::with_capacity(orders.parameters());
            orders.regressor(
                data,
                y_offset,
                residuals.map(|r| r[index].as_slice()),
                t,
                &mut row,
            );
            rows.push(row);
            targets.push(data.y[t] - y_offset);
            samples.push((index, t));
        }
    }
    (rows, targets, samples)
}

/// Solves `min ||A x - b||` by Householder QR; refuses a rank-deficient `A`.
pub(crate) fn least_squares(
    rows: &[Vec<f64>],
    targets: &[f64],
    what: &str,
) -> Result<Vec<f64>, IdentificationError> {
    let parameters = rows.first().map_or(0, Vec::len);
    if rows.len() <= parameters {
        return Err(IdentificationError::TooFewSamples {
            what: what.to_owned(),
            samples: rows.len(),
            parameters,
            needed: parameters,
        });
    }
    let a = DMatrix::from_fn(rows.len(), parameters, |i, j| rows[i][j]);
    let b = DVector::from_column_slice(targets);
    let qr = a.qr();
    let r = qr.r();
    let largest = r.diagonal().iter().fold(0.0f64, |m, d| m.max(d.abs()));
    if r.diagonal().iter().any(|d| d.abs() <= 1e-10 * largest) || largest == 0.0 {
        return Err(IdentificationError::RankDeficient {
            what: what.to_owned(),
        });
    }
    let qtb = qr.q().transpose() * b;
    let x = r
        .solve_upper_triangular(&qtb)
        .ok_or_else(|| IdentificationError::RankDeficient {
            what: what.to_owned(),
        })?;
    Ok(x.iter().copied().collect())
}

/// A fitted model and how well it predicts one step ahead on its own data.
#[derive(Debug, Clone, PartialEq)]
pub struct Fit {
    pub model: Armax,
    /// `[c1, ..., cnc]` of the noise polynomial C (empty for ARX).
    pub noise: Vec<f64>,
    /// Mean squared one-step prediction error.
    pub residual_variance: f64,
    /// Samples used.
    pub samples: usize,
}

fn residuals_of(rows: &[Vec<f64>], targets: &[f64], theta: &[f64]) -> Vec<f64> {
    rows.iter()
        .zip(targets)
        .map(|(row, y)| y - row.iter().zip(theta).map(|(x, t)| x * t).sum::<f64>())
        .collect()
}

fn mean_square(x: &[f64]) -> f64 {
    x.iter().map(|e| e * e).sum::<f64>() / x.len() as f64
}

/// ARX by least squares on one or more experiments (regressors never cross between them).
pub fn fit_arx(
    experiments: &[&Experiment],
    orders: Orders,
    y_offset: f64,
    what: &str,
) -> Result<Fit, IdentificationError> {
    let orders = Orders { nc: 0, ..orders };
    let (rows, targets, _) = regression_rows(&orders, experiments, y_offset, None);
    let theta = least_squares(&rows, &targets, what)?;
    let residuals = residuals_of(&rows, &targets, &theta);
    Ok(Fit {
        model: orders.model(&theta),
        noise: vec![],
        residual_variance: mean_square(&residuals),
        samples: rows.len(),
    })
}

/// Iterations of extended least squares.
const ELS_ITERATIONS: usize = 50;

/// ARMAX by extended least squares (ARX when `orders.nc == 0`).
pub fn fit_armax(
    experiments: &[&Experiment],
    orders: Orders,
    y_offset: f64,
    what: &str,
) -> Result<Fit, IdentificationError> {
    if orders.nc == 0 {
        return fit_arx(experiments, orders, y_offset, what);
    }
    // Start from the ARX residuals, zero before the first sample with a full regressor.
    let mut residuals: Vec<Vec<f64>> = experiments.iter().map(|e| vec![0.0; e.len()]).collect();
    let (rows, targets, samples) =
        regression_rows(&Orders { nc: 0, ..orders }, experiments, y_offset, None);
    let arx_theta = least_squares(&rows, &targets, what)?;
    for ((index, t), e) in samples
        .iter()
        .zip(residuals_of(&rows, &targets, &arx_theta))
    {
        residuals[*index][*t] = e;
    }
    let model_parameters = orders.model_parameters();
    let mut theta: Vec<f64> = Vec::new();
    for _ in 0..ELS_ITERATIONS {
        let (rows, targets, samples) =
            regression_rows(&orders, experiments, y_offset, Some(&residuals));
        let next = least_squares(&rows, &targets, what)?;
        // The predictor filters by 1/C: an estimate with C unstable would make the
        // residuals diverge, so the iteration stops at the last stable estimate.
        if !is_stable(&next[model_parameters..]) {
            break;
        }
        let change = if theta.is_empty() {
            f64::INFINITY
        } else {
            next.iter()
                .zip(&theta)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max)
        };
        theta = next;
        // The new residuals are the prediction errors of the fitted ARMAX predictor, computed
        // recursively (filtered by 1/C), not the posterior residuals of the stale regressors.
        let (model_theta, noise) = theta.split_at(model_parameters);
        for ((index, t), (row, target)) in samples.iter().zip(rows.iter().zip(&targets)) {
            let predicted: f64 = row[..model_parameters]
                .iter()
                .zip(model_theta)
                .map(|(x, p)| x * p)
                .sum();
            let past: f64 = noise
                .iter()
                .enumerate()
                .map(|(j, c)| c * residuals[*index][t - j - 1])
                .sum();
            residuals[*index][*t] = target - predicted - past;
        }
        if change < 1e-10 {
            break;
        }
    }
    if theta.is_empty() {
        let arx = Orders { nc: 0, ..orders };
        let mut fallback = fit_arx(experiments, arx, y_offset, what)?;
        fallback.noise = vec![0.0; orders.nc];
        return Ok(fallback);
    }
    let (rows, targets, _) = regression_rows(&orders, experiments, y_offset, Some(&residuals));
    let final_residuals = residuals_of(&rows, &targets, &theta);
    Ok(Fit {
        model: orders.model(&theta),
        noise: theta[model_parameters..].to_vec(),
        residual_variance: mean_square(&final_residuals),
        samples: rows.len(),
    })
}

/// Whether all roots of `z^n + c1 z^(n-1) + ... + cn` lie inside the unit circle.
fn is_stable(c: &[f64]) -> bool {
    c.iter().all(|x| x.is_finite()) && multimodel::roots(c).iter().all(|root| root.norm() < 1.0)
}

/// What [`select_orders`] searches.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Search {
    pub max_delay: usize,
    pub max_order: usize,
    /// The noise order of every candidate (0: ARX).
    pub noise_order: usize,
    /// Inputs the model uses: 2 for (u, v), 1 for u alone (then `nb[1] = 0`).
    pub inputs: usize,
}

impl Search {
    /// The paper's setting: delays up to 12 samples (1.2 s), orders up to 3, and a noise
    /// model of order 2 (measurement noise on a second-order plant is ARMAX with C = A).
    pub const PAPER: Search = Search {
        max_delay: 12,
        max_order: 3,
        noise_order: 2,
        inputs: 2,
    };
}

/// Akaike's criterion on the simulation error: `N ln V + 2 p`, with V the mean squared
/// error of the model run free on the inputs (output error, not one-step prediction: with
/// measurement noise and slow dynamics the one-step error barely sees the inputs, and
/// its criterion drifts to the longest delay offered). Infinite for an unstable fit.
fn simulation_aic(fit: &Fit, experiments: &[&Experiment], y_offset: f64, parameters: usize) -> f64 {
    let (mut squares, mut samples) = (0.0, 0usize);
    for data in experiments {
        let simulated = crate::multiple::simulate_single(&fit.model, data, y_offset);
        squares += data
            .y
            .iter()
            .zip(&simulated)
            .map(|(y, s)| (y - s).powi(2))
            .sum::<f64>();
        samples += data.len();
    }
    akaike(samples, squares / samples as f64, parameters)
}

/// Chooses delays, then orders, by Akaike's criterion on the simulation error of fits
/// with the noise order of `search` (ELS; plain ARX is biased under measurement noise,
/// and its bias moves the best delay). First each input's delay `nk` (up to
/// `max_delay`, the other input's at 1) with `na = nb = 2`, then `na` and `nb` (1 to
/// `max_order`) at those delays.
pub fn select_orders(
    experiments: &[&Experiment],
    y_offset: f64,
    search: Search,
) -> Result<Orders, IdentificationError> {
    let structure = |na: usize, nb: usize, nk: [usize; 2]| {
        let second = usize::from(search.inputs > 1);
        Orders {
            na,
            nb: [nb, nb * second],
            nk: [nk[0], nk[1] * second],
            nc: search.noise_order,
        }
    };
    let score = |orders: Orders| -> Result<f64, IdentificationError> {
        let fit = fit_armax(experiments, orders, y_offset, "order selection")?;
        Ok(simulation_aic(
            &fit,
            experiments,
            y_offset,
            orders.parameters(),
        ))
    };
    let best_of = |candidates: Vec<Orders>| -> Result<Orders, IdentificationError> {
        let scored = candidates
            .into_iter()
            .map(|orders| Ok((score(orders)?, orders)))
            .collect::<Result<Vec<_>, IdentificationError>>()?;
        Ok(lowest(scored).unwrap_or(structure(2, 2, [1, 1])))
    };
    let mut nk = [1, 1];
    for input in 0..search.inputs.min(2) {
        let candidates = (0..=search.max_delay)
            .map(|delay| {
                let mut candidate = nk;
                candidate[input] = delay;
                structure(2, 2, candidate)
            })
            .collect();
        nk = best_of(candidates)?.nk;
    }
    let orders =
        (1..=search.max_order).flat_map(|na| (1..=search.max_order).map(move |nb| (na, nb)));
    best_of(orders.map(|(na, nb)| structure(na, nb, nk)).collect())
}
