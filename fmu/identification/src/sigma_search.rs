//! The search over a grid of widths `(sigma_u, sigma_v)` (Fig. 7): for every pair, the
//! blended model simulated free on the selection data, for local models that are given
//! (local learning) or fitted by least squares at that pair (global learning).
//!
//! Grid points are computed [`LANES`] at a time, one per SIMD lane: the loops over the
//! lanes have no dependence between them, so the compiler vectorises them (compiled also
//! for AVX2 and AVX-512 with FMA, chosen at run time by `multiversion`), and rayon
//! shares the rows of the grid between the cores. The Gaussian of eq. 4.1 factors into a
//! u part and a v part, so each factor is computed once per width and sample, and the
//! part of every local model that the inputs drive is computed once for the whole grid.

use multimodel::Armax;
use multiversion::multiversion;
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use crate::arx::{regression_rows, Orders};
use crate::data::Experiment;

/// Grid points computed together.
pub const LANES: usize = 8;

/// The most local models [`global_sigma_grid`] fits together (a 3 x 3 grid).
pub const MAX_MODELS: usize = 9;

/// The paper's NRMSE of a multiple model for every pair of widths (Fig. 7).
#[derive(Debug, Clone, PartialEq)]
pub struct SigmaGrid {
    pub sigma_u: Vec<f64>,
    pub sigma_v: Vec<f64>,
    /// `nrmse[i][j]` at `(sigma_u[i], sigma_v[j])`.
    pub nrmse: Vec<Vec<f64>>,
    /// The pair with the lowest NRMSE, and that NRMSE.
    pub best: (f64, f64, f64),
}

impl SigmaGrid {
    fn new(sigma_u: &[f64], sigma_v: &[f64], nrmse: Vec<Vec<f64>>) -> Self {
        let mut best = (f64::NAN, f64::NAN, f64::INFINITY);
        for (row, &su) in nrmse.iter().zip(sigma_u) {
            for (&e, &sv) in row.iter().zip(sigma_v) {
                if e < best.2 {
                    best = (su, sv, e);
                }
            }
        }
        SigmaGrid {
            sigma_u: sigma_u.to_vec(),
            sigma_v: sigma_v.to_vec(),
            nrmse,
            best,
        }
    }
}

/// `factors[k * N + i] = exp(-1/2 ((x_k - c_i) / sigma)^2)` for one width.
fn factors(signal: &[f64], centres: &[[f64; 2]], axis: usize, sigma: f64) -> Vec<f64> {
    signal
        .iter()
        .flat_map(|x| {
            centres
                .iter()
                .map(move |c| (-0.5 * ((x - c[axis]) / sigma).powi(2)).exp())
        })
        .collect()
}

/// `values(lane)` of [`LANES`] lanes interleaved: `[index * LANES + lane]`.
fn interleave(values: impl Fn(usize) -> Vec<f64>) -> Vec<f64> {
    let lanes: Vec<Vec<f64>> = (0..LANES).map(values).collect();
    let mut interleaved = vec![0.0; lanes[0].len() * LANES];
    for (lane, values) in lanes.iter().enumerate() {
        for (slot, &x) in interleaved[lane..].iter_mut().step_by(LANES).zip(values) {
            *slot = x;
        }
    }
    interleaved
}

/// The widths of each chunk of [`LANES`], the last chunk repeating its last width into
/// the unused lanes.
fn lane_chunks(sigmas: &[f64]) -> Vec<[f64; LANES]> {
    sigmas
        .chunks(LANES)
        .map(|chunk| std::array::from_fn(|lane| chunk[lane.min(chunk.len() - 1)]))
        .collect()
}

/// The v factors of each chunk of widths, interleaved: `[(k * N + i) * LANES + lane]`.
fn interleaved_v_factors(
    v: &[f64],
    centres: &[[f64; 2]],
    chunks: &[[f64; LANES]],
) -> Vec<Vec<f64>> {
    chunks
        .par_iter()
        .map(|sv| interleave(|lane| factors(v, centres, 1, sv[lane])))
        .collect()
}

/// The part of each local model's output that the inputs and the intercept fix:
/// `[k * N + i] = sum_j B_ij(q) x_j(k) + c_i`, with the inputs before the first sample at
/// their first value (the simulation starts at rest).
fn driven_parts(locals: &[Armax], data: &Experiment) -> Vec<f64> {
    let (n, samples) = (locals.len(), data.len());
    let mut driven = vec![0.0; samples * n];
    let mut part = vec![0.0; samples];
    for (i, m) in locals.iter().enumerate() {
        part.fill(m.intercept);
        for (b, x) in m.b.iter().zip([&data.u, &data.v]) {
            for (lag, &b) in b.iter().enumerate().filter(|(_, &b)| b != 0.0) {
                let lag = lag.min(samples);
                for (p, x) in part[lag..].iter_mut().zip(x) {
                    *p += b * x;
                }
                for p in &mut part[..lag] {
                    *p += b * x[0];
                }
            }
        }
        for (slot, &p) in driven[i..].iter_mut().step_by(n).zip(&part) {
            *slot = p;
        }
    }
    driven
}

/// The coefficients of the past outputs, `[i][l] = -a_i,l+1`, padded to `na`.
fn output_coefficients(locals: &[Armax], na: usize) -> Vec<Vec<f64>> {
    locals
        .iter()
        .map(|m| {
            (0..na)
                .map(|l| -m.a.get(l).copied().unwrap_or(0.0))
                .collect()
        })
        .collect()
}

/// [`LANES`] sets of local models (one per lane) prepared for [`simulate_lanes`]: the
/// driven parts interleaved, `[(k * N + i) * LANES + lane]`, and the coefficients of the
/// past outputs, `[i][l][lane]`.
struct LaneModels {
    driven: Vec<f64>,
    alpha: Vec<Vec<[f64; LANES]>>,
}

impl LaneModels {
    fn new(lanes: &[&[Armax]; LANES], data: &Experiment) -> Self {
        let na = lanes
            .iter()
            .flat_map(|locals| locals.iter().map(|m| m.a.len()))
            .max()
            .unwrap_or(0);
        let coefficients: Vec<Vec<Vec<f64>>> = lanes
            .iter()
            .map(|locals| output_coefficients(locals, na))
            .collect();
        let alpha = (0..lanes[0].len())
            .map(|i| {
                (0..na)
                    .map(|l| std::array::from_fn(|lane| coefficients[lane][i][l]))
                    .collect()
            })
            .collect();
        LaneModels {
            driven: interleave(|lane| driven_parts(lanes[lane], data)),
            alpha,
        }
    }
}

/// The sums of squared simulation errors at [`LANES`] grid points: `fu` the u factors
/// of one width, `fv` the interleaved v factors of a chunk of widths.
#[multiversion(targets("x86_64+avx512f+avx512dq+avx512vl+fma", "x86_64+avx2+fma"))]
fn simulate_lanes(
    fu: &[f64],
    fv: &[f64],
    models: &LaneModels,
    y: &[f64],
    y_offset: f64,
) -> [f64; LANES] {
    let n = models.alpha.len();
    let na = models.alpha.first().map_or(0, Vec::len);
    // past[l][lane] = d(k - 1 - l)
    let mut past = vec![[y[0] - y_offset; LANES]; na.max(1)];
    let mut squares = [0.0; LANES];
    for (k, &yk) in y.iter().enumerate() {
        let (mut numerator, mut denominator) = ([0.0; LANES], [0.0; LANES]);
        for i in 0..n {
            let at = (k * n + i) * LANES;
            let mut f: [f64; LANES] = models.driven[at..at + LANES]
                .try_into()
                .expect("LANES values");
            for (a, past) in models.alpha[i].iter().zip(&past) {
                for lane in 0..LANES {
                    f[lane] += a[lane] * past[lane];
                }
            }
            let (u_factor, v_factors) = (fu[k * n + i], &fv[at..at + LANES]);
            for lane in 0..LANES {
                let rho = u_factor * v_factors[lane];
                numerator[lane] += rho * f[lane];
                denominator[lane] += rho;
            }
        }
        let mut d = [0.0; LANES];
        for lane in 0..LANES {
            d[lane] = numerator[lane] / denominator[lane];
            let e = yk - y_offset - d[lane];
            squares[lane] += e * e;
        }
        if na > 0 {
            past.rotate_right(1);
            past[0] = d;
        }
    }
    squares
}

/// NRMSE from sums of squares; infinite where the simulation diverged.
fn nrmse(squares: f64, scale: f64) -> f64 {
    let e = (squares / scale).sqrt();
    if e.is_finite() {
        e
    } else {
        f64::INFINITY
    }
}

/// Simulates the multiple model of `locals` on `data` for every `(sigma_u, sigma_v)` of
/// the grid (local learning: the local models do not depend on the widths).
pub fn sigma_grid(
    locals: &[Armax],
    centres: &[[f64; 2]],
    data: &Experiment,
    y_offset: f64,
    sigma_u: &[f64],
    sigma_v: &[f64],
) -> SigmaGrid {
    let chunks = lane_chunks(sigma_v);
    let v_factors = interleaved_v_factors(&data.v, centres, &chunks);
    let models = LaneModels::new(&[locals; LANES], data);
    let scale: f64 = data.y.iter().map(|y| y * y).sum();
    let rows = sigma_u
        .par_iter()
        .map(|&su| {
            let fu = factors(&data.u, centres, 0, su);
            let row: Vec<f64> = v_factors
                .iter()
                .flat_map(|fv| simulate_lanes(&fu, fv, &models, &data.y, y_offset))
                .take(sigma_v.len())
                .map(|s| nrmse(s, scale))
                .collect();
            row
        })
        .collect();
    SigmaGrid::new(sigma_u, sigma_v, rows)
}

/// What global learning needs of the estimation data, the same for all widths: the
/// regressors, the products of every pair of them and with the target, and the inputs of
/// every row.
struct Regressors {
    parameters: usize,
    /// `[(t, index(a, b))]` = `phi_a phi_b`, a <= b.
    products: DMatrix<f64>,
    /// `[(t, a)]` = `phi_a target`.
    weighted_targets: DMatrix<f64>,
    /// The heater and fan voltage of each row.
    u: Vec<f64>,
    v: Vec<f64>,
}

impl Regressors {
    fn new(experiments: &[&Experiment], orders: Orders, y_offset: f64) -> Self {
        let (rows, targets, samples) = regression_rows(&orders, experiments, y_offset, None);
        let p = rows.first().map_or(0, Vec::len);
        let pairs: Vec<(usize, usize)> = (0..p).flat_map(|a| (a..p).map(move |b| (a, b))).collect();
        let products = DMatrix::from_fn(rows.len(), pairs.len(), |t, pair| {
            rows[t][pairs[pair].0] * rows[t][pairs[pair].1]
        });
        let weighted_targets = DMatrix::from_fn(rows.len(), p, |t, a| rows[t][a] * targets[t]);
        let (u, v) = samples
            .iter()
            .map(|&(e, t)| (experiments[e].u[t], experiments[e].v[t]))
            .unzip();
        Regressors {
            parameters: p,
            products,
            weighted_targets,
            u,
            v,
        }
    }
}

/// Global learning at [`LANES`] pairs of widths at once: the normal equations of the
/// rows `[w_1 phi', ..., w_N phi']`, `sum_t w_i w_j phi_a phi_b` (each block symmetric in
/// a, b), as two matrix products over the rows (`Q' P` with `Q[(t, (block, lane))] = w_i w_j`),
/// solved by Cholesky; the local models of each lane, or `None` where the data do not
/// determine them. `fu` are the u factors of one width on the rows, `fv` the interleaved
/// v factors of a chunk of widths.
fn fit_lanes(
    regressors: &Regressors,
    n: usize,
    fu: &[f64],
    fv: &[f64],
    orders: Orders,
) -> Vec<Option<Vec<Armax>>> {
    let (samples, p) = (regressors.u.len(), regressors.parameters);
    let blocks = n * (n + 1) / 2;
    // q[((block, lane), t)] = w_i w_j and weights[((i, lane), t)] = w_i: column t is the row t
    // of the regression, written contiguously.
    let mut q = DMatrix::zeros(blocks * LANES, samples);
    let mut weights = DMatrix::zeros(n * LANES, samples);
    for t in 0..samples {
        let mut total = [0.0; LANES];
        let mut w = [[0.0; LANES]; MAX_MODELS];
        for (i, wi) in w.iter_mut().enumerate().take(n) {
            let (u_factor, v_factors) = (
                fu[t * n + i],
                &fv[(t * n + i) * LANES..(t * n + i + 1) * LANES],
            );
            for lane in 0..LANES {
                wi[lane] = u_factor * v_factors[lane];
                total[lane] += wi[lane];
            }
        }
        let mut column = weights.column_mut(t);
        for (i, wi) in w.iter_mut().enumerate().take(n) {
            for lane in 0..LANES {
                wi[lane] /= total[lane];
                column[i * LANES + lane] = wi[lane];
            }
        }
        let mut column = q.column_mut(t);
        let mut block = 0;
        for i in 0..n {
            for j in i..n {
                for lane in 0..LANES {
                    column[block * LANES + lane] = w[i][lane] * w[j][lane];
                }
                block += 1;
            }
        }
    }
    // gram[((block, lane), pair)], right[((i, lane), a)]
    let gram = &q * &regressors.products;
    let right = &weights * &regressors.weighted_targets;
    let block_index = |i: usize, j: usize| i * n - i * (i + 1) / 2 + j;
    let pair_index = |a: usize, b: usize| a * p - a * (a + 1) / 2 + b;
    (0..LANES)
        .map(|lane| {
            let size = n * p;
            let matrix = DMatrix::from_fn(size, size, |r, c| {
                let ((i, a), (j, b)) = ((r / p, r % p), (c / p, c % p));
                gram[(
                    block_index(i.min(j), i.max(j)) * LANES + lane,
                    pair_index(a.min(b), a.max(b)),
                )]
            });
            let vector = DVector::from_fn(size, |r, _| right[((r / p) * LANES + lane, r % p)]);
            let theta = matrix.cholesky()?.solve(&vector);
            theta.iter().all(|x| x.is_finite()).then(|| {
                theta
                    .as_slice()
                    .chunks(p)
                    .map(|chunk| orders.model(chunk))
                    .collect()
            })
        })
        .collect()
}

/// Global learning at every `(sigma_u, sigma_v)` of the grid, on `experiments`, each fit
/// simulated free on `selection` (Fig. 7 for global learning). The fits solve the normal
/// equations, not a QR factorisation: the same answer to about 1e-8 on this plant's data
/// (the regressors are well scaled), at a fraction of the cost per grid point.
pub fn global_sigma_grid(
    experiments: &[&Experiment],
    orders: Orders,
    centres: &[[f64; 2]],
    selection: &Experiment,
    y_offset: f64,
    sigma_u: &[f64],
    sigma_v: &[f64],
) -> SigmaGrid {
    let orders = Orders { nc: 0, ..orders };
    let regressors = Regressors::new(experiments, orders, y_offset);
    let n = centres.len();
    assert!(
        n <= MAX_MODELS,
        "global_sigma_grid fits at most {MAX_MODELS} local models, not {n}"
    );
    let chunks = lane_chunks(sigma_v);
    let (fit_v, simulation_v) = (
        interleaved_v_factors(&regressors.v, centres, &chunks),
        interleaved_v_factors(&selection.v, centres, &chunks),
    );
    let scale: f64 = selection.y.iter().map(|y| y * y).sum();
    let rows = sigma_u
        .par_iter()
        .map(|&su| {
            let (fit_u, simulation_u) = (
                factors(&regressors.u, centres, 0, su),
                factors(&selection.u, centres, 0, su),
            );
            let row: Vec<f64> = fit_v
                .iter()
                .zip(&simulation_v)
                .flat_map(|(fit_v, simulation_v)| {
                    let fits = fit_lanes(&regressors, n, &fit_u, fit_v, orders);
                    let Some(first) = fits.iter().flatten().next() else {
                        return [f64::INFINITY; LANES];
                    };
                    // A lane without a fit simulates the first fit, and is then marked infinite.
                    let lanes: [&[Armax]; LANES] =
                        std::array::from_fn(|lane| fits[lane].as_deref().unwrap_or(first));
                    let squares = simulate_lanes(
                        &simulation_u,
                        simulation_v,
                        &LaneModels::new(&lanes, selection),
                        &selection.y,
                        y_offset,
                    );
                    std::array::from_fn(|lane| {
                        if fits[lane].is_some() {
                            nrmse(squares[lane], scale)
                        } else {
                            f64::INFINITY
                        }
                    })
                })
                .take(sigma_v.len())
                .collect();
            row
        })
        .collect();
    SigmaGrid::new(sigma_u, sigma_v, rows)
}

#[cfg(test)]
mod tests {
    use multimodel::Validity;
    use thermal_physics::PlantParameters;

    use super::*;
    use crate::experiments::{random_experiment, FULL_RANGE};
    use crate::metrics::paper_nrmse;
    use crate::multiple::{global_learning, simulate_multiple, PAPER_REGIMES};
    use multimodel::SchedulingDelays;

    const ORDERS: Orders = Orders {
        na: 2,
        nb: [2, 1],
        nk: [4, 2],
        nc: 0,
    };

    fn data(seed: u64) -> Experiment {
        random_experiment(
            &PlantParameters {
                noise_std: 0.005,
                seed,
                ..PlantParameters::default()
            },
            &FULL_RANGE,
            3000,
            seed,
        )
        .unwrap()
    }

    fn centres() -> Vec<[f64; 2]> {
        PAPER_REGIMES.iter().map(|r| r.centre()).collect()
    }

    // Ten widths of v: a full chunk of eight lanes and a padded one.
    const SIGMA_U: [f64; 3] = [0.2, 0.45, 0.9];
    const SIGMA_V: [f64; 10] = [0.15, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.1];

    #[test]
    fn every_lane_of_the_local_grid_is_the_blend_simulated_on_its_own() {
        let (estimation, selection) = (data(1), data(2));
        let locals: Vec<Armax> = (0..4)
            .map(|i| {
                crate::fit_arx(
                    &[&estimation],
                    Orders {
                        na: 1 + i % 2,
                        ..ORDERS
                    },
                    1.0,
                    "t",
                )
                .unwrap()
                .model
            })
            .collect();
        let grid = sigma_grid(&locals, &centres(), &selection, 1.0, &SIGMA_U, &SIGMA_V);
        for (i, &su) in SIGMA_U.iter().enumerate() {
            for (j, &sv) in SIGMA_V.iter().enumerate() {
                let expected = paper_nrmse(
                    &selection.y,
                    &simulate_multiple(
                        &locals,
                        &Validity {
                            centres: centres(),
                            sigma: [su, sv],
                        },
                        SchedulingDelays::SAME_SAMPLE,
                        &selection,
                        1.0,
                    ),
                );
                assert!(
                    (grid.nrmse[i][j] - expected).abs() <= 1e-12 * expected,
                    "({su}, {sv}): {} against {expected}",
                    grid.nrmse[i][j]
                );
            }
        }
        let best = grid
            .nrmse
            .iter()
            .flatten()
            .fold(f64::INFINITY, |a, &b| a.min(b));
        assert_eq!(grid.best.2, best);
    }

    #[test]
    fn every_lane_of_the_global_grid_is_global_learning_by_qr_simulated_on_its_own() {
        let (estimation, selection) = (data(3), data(4));
        let grid = global_sigma_grid(
            &[&estimation],
            ORDERS,
            &centres(),
            &selection,
            1.0,
            &SIGMA_U,
            &SIGMA_V,
        );
        for (i, &su) in SIGMA_U.iter().enumerate() {
            for (j, &sv) in SIGMA_V.iter().enumerate() {
                let validity = Validity {
                    centres: centres(),
                    sigma: [su, sv],
                };
                let models = global_learning(
                    &[&estimation],
                    ORDERS,
                    &validity,
                    SchedulingDelays::SAME_SAMPLE,
                    1.0,
                )
                .unwrap();
                let expected = paper_nrmse(
                    &selection.y,
                    &simulate_multiple(
                        &models,
                        &validity,
                        SchedulingDelays::SAME_SAMPLE,
                        &selection,
                        1.0,
                    ),
                );
                assert!(
                    (grid.nrmse[i][j] - expected).abs() <= 1e-6 * expected,
                    "({su}, {sv}): {} against {expected}",
                    grid.nrmse[i][j]
                );
            }
        }
    }
}
