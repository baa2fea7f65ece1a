//! Multiple models: regimes, grids of centres, local and global learning, and simulation.
//!
//! Local learning (the paper's way) fits each local model on its own regime's data.
//! Global learning fits all local models at once on data from every regime with the
//! validity functions fixed: the one-step prediction `sum_i w_i(t) phi(t)' theta_i` is
//! linear in all `theta_i` together, so it is one least-squares problem with the row
//! `[w_1(t) phi(t)', ..., w_N(t) phi(t)']`. Local models may share coefficients ([`Sharing`]: a shared
//! coefficient's column is the sum of its copies'), and the problem may be solved by
//! instrumental variables instead of least squares ([`global_learning_with`]).
//!
//! The weights of sample k are taken at `(u(k - d_u), v(k - d_v))` ([`SchedulingDelays`];
//! zero delays are the paper's). Simulations run free (output error): the past outputs
//! fed back are the model's own, blended ones, from an initial history at rest at the
//! first measured sample.

use multimodel::{Armax, ScheduledModel, SchedulingDelays, Validity};
use nalgebra::{DMatrix, DVector};

use crate::arx::{least_squares, regression_rows, Fit, Orders};
use crate::data::Experiment;
use crate::IdentificationError;

/// An operating regime: a box in (u, v).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Regime {
    pub u: [f64; 2],
    pub v: [f64; 2],
}

impl Regime {
    pub fn centre(&self) -> [f64; 2] {
        [(self.u[0] + self.u[1]) / 2.0, (self.v[0] + self.v[1]) / 2.0]
    }

    pub fn describe(&self) -> String {
        format!(
            "u in [{}, {}], v in [{}, {}]",
            self.u[0], self.u[1], self.v[0], self.v[1]
        )
    }
}

/// The paper's four regimes (section 3.3), in the order of H11, H12, H21, H22.
pub const PAPER_REGIMES: [Regime; 4] = [
    Regime {
        u: [0.0, 1.0],
        v: [3.0, 4.0],
    },
    Regime {
        u: [0.0, 1.0],
        v: [4.0, 5.0],
    },
    Regime {
        u: [1.0, 2.0],
        v: [3.0, 4.0],
    },
    Regime {
        u: [1.0, 2.0],
        v: [4.0, 5.0],
    },
];

/// The centres of an `n_u` x `n_v` grid of equal cells over `range` (u outer, v inner),
/// and the spacing of the centres along each axis.
pub fn grid_centres([n_u, n_v]: [usize; 2], range: &Regime) -> (Vec<[f64; 2]>, [f64; 2]) {
    let spacing = [
        (range.u[1] - range.u[0]) / n_u as f64,
        (range.v[1] - range.v[0]) / n_v as f64,
    ];
    let centres = (0..n_u)
        .flat_map(|i| {
            (0..n_v).map(move |j| {
                [
                    range.u[0] + (i as f64 + 0.5) * spacing[0],
                    range.v[0] + (j as f64 + 0.5) * spacing[1],
                ]
            })
        })
        .collect();
    (centres, spacing)
}

/// Local learning: one model per regime, each on its own experiment, with the given
/// orders, or (`None`) orders chosen for each regime on its own data.
pub fn local_learning(
    regime_data: &[Experiment],
    orders: Option<Orders>,
    y_offset: f64,
) -> Result<Vec<Fit>, IdentificationError> {
    regime_data
        .iter()
        .zip(PAPER_REGIMES.iter().cycle())
        .enumerate()
        .map(|(i, (data, regime))| {
            if data.is_empty() {
                return Err(IdentificationError::EmptyRegime {
                    regime: i + 1,
                    description: regime.describe(),
                });
            }
            let orders = match orders {
                Some(orders) => orders,
                None => crate::arx::select_orders(&[data], y_offset, crate::arx::Search::PAPER)?,
            };
            crate::arx::fit_armax(&[data], orders, y_offset, &format!("local model {}", i + 1))
        })
        .collect()
}

/// Which coefficients the local models of a grid share.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub enum Sharing {
    /// Every local model has coefficients of its own.
    #[default]
    None,
    /// The local models of one fan level (one column of the grid along u, `fan_levels`
    /// columns, u outer as in [`grid_centres`]) share their denominator, so that the blend's
    /// poles move with the fan voltage only and its heater terms `sum_i w_i (b_i u + c_i)`
    /// are a static nonlinearity of the heater voltage, as the plant's energy balance has it.
    DenominatorsAlongU { fan_levels: usize },
}

impl Sharing {
    /// For each coefficient of the blend (local model by local model, in regressor order),
    /// the free parameter it is; and the number of free parameters.
    pub fn map(&self, orders: &Orders, models: usize) -> (Vec<usize>, usize) {
        let per = orders.model_parameters();
        let shared = match *self {
            Sharing::None => 0,
            Sharing::DenominatorsAlongU { fan_levels } => fan_levels * orders.na,
        };
        let mut own = shared;
        let mut map = Vec::with_capacity(models * per);
        for i in 0..models {
            for j in 0..per {
                map.push(match *self {
                    Sharing::DenominatorsAlongU { fan_levels } if j < orders.na => {
                        (i % fan_levels) * orders.na + j
                    }
                    _ => {
                        own += 1;
                        own - 1
                    }
                });
            }
        }
        (map, own)
    }
}

/// Global learning: every local model at once, ARX orders, validity functions fixed,
/// scheduled with `delays`.
pub fn global_learning(
    experiments: &[&Experiment],
    orders: Orders,
    validity: &Validity,
    delays: SchedulingDelays,
    y_offset: f64,
) -> Result<Vec<Armax>, IdentificationError> {
    global_learning_with(
        experiments,
        orders,
        validity,
        delays,
        Sharing::None,
        None,
        y_offset,
    )
}

/// [`global_learning`] with coefficients shared as `sharing` says, by least squares or,
/// given `instruments` (the free-run output of an auxiliary model on each experiment), by
/// instrumental variables: the normal equations `Z' Phi theta = Z' y` with `Z` the rows
/// built on the auxiliary model's outputs, which the measurement noise does not enter, so
/// that the denominator is not biased by the noise as least squares' is (which matters
/// for poles near one, where a biased start leads the refinement into a poor minimum).
pub fn global_learning_with(
    experiments: &[&Experiment],
    orders: Orders,
    validity: &Validity,
    delays: SchedulingDelays,
    sharing: Sharing,
    instruments: Option<&[Vec<f64>]>,
    y_offset: f64,
) -> Result<Vec<Armax>, IdentificationError> {
    let orders = Orders { nc: 0, ..orders };
    let (map, free) = sharing.map(&orders, validity.len());
    let blended = |experiments: &[&Experiment]| -> (Vec<Vec<f64>>, Vec<f64>) {
        let (rows, targets, samples) = regression_rows(&orders, experiments, y_offset, None);
        let mut weights = vec![0.0; validity.len()];
        let rows = rows
            .iter()
            .zip(&samples)
            .map(|(row, &(index, t))| {
                let data = experiments[index];
                validity.validity_weights(&delays.point(&data.u, &data.v, t), &mut weights);
                let mut shared = vec![0.0; free];
                for (index, x) in map
                    .iter()
                    .zip(weights.iter().flat_map(|w| row.iter().map(move |x| w * x)))
                {
                    shared[*index] += x;
                }
                shared
            })
            .collect();
        (rows, targets)
    };
    let (rows, targets) = blended(experiments);
    let free_theta = match instruments {
        None => least_squares(&rows, &targets, "global learning")?,
        Some(outputs) => {
            let auxiliary: Vec<Experiment> = experiments
                .iter()
                .zip(outputs)
                .map(|(d, y)| Experiment {
                    y: y.clone(),
                    ..(*d).clone()
                })
                .collect();
            let (z_rows, _) = blended(&auxiliary.iter().collect::<Vec<_>>());
            instrumental_variables(
                &z_rows,
                &rows,
                &targets,
                "global learning by instrumental variables",
            )?
        }
    };
    let theta: Vec<f64> = map.iter().map(|&i| free_theta[i]).collect();
    Ok(theta
        .chunks(orders.parameters())
        .map(|chunk| orders.model(chunk))
        .collect())
}

/// Solves `Z' Phi theta = Z' y`; refuses a singular `Z' Phi`.
fn instrumental_variables(
    z: &[Vec<f64>],
    phi: &[Vec<f64>],
    y: &[f64],
    what: &str,
) -> Result<Vec<f64>, IdentificationError> {
    let n = phi.first().map_or(0, Vec::len);
    let (mut zp, mut zy) = (DMatrix::<f64>::zeros(n, n), DVector::<f64>::zeros(n));
    for ((z, phi), y) in z.iter().zip(phi).zip(y) {
        for a in 0..n {
            zy[a] += z[a] * y;
            for b in 0..n {
                zp[(a, b)] += z[a] * phi[b];
            }
        }
    }
    let solution = zp
        .full_piv_lu()
        .solve(&zy)
        .filter(|x| x.iter().all(|v| v.is_finite()));
    Ok(solution
        .ok_or_else(|| IdentificationError::RankDeficient {
            what: what.to_owned(),
        })?
        .iter()
        .copied()
        .collect())
}

/// The free-run output of a single model on the inputs of `data`.
pub fn simulate_single(model: &Armax, data: &Experiment, y_offset: f64) -> Vec<f64> {
    let one = Validity {
        centres: vec![[0.0, 0.0]],
        sigma: [1.0, 1.0],
    };
    simulate_multiple(
        std::slice::from_ref(model),
        &one,
        SchedulingDelays::SAME_SAMPLE,
        data,
        y_offset,
    )
}

/// The free-run output of a multiple model scheduled with `delays` on the inputs of
/// `data`, from rest at the first sample.
pub fn simulate_multiple(
    locals: &[Armax],
    validity: &Validity,
    delays: SchedulingDelays,
    data: &Experiment,
    y_offset: f64,
) -> Vec<f64> {
    let mut model = ScheduledModel::at_rest(
        locals,
        validity.clone(),
        delays,
        data.y[0] - y_offset,
        [data.u[0], data.v[0]],
    );
    (0..data.len())
        .map(|k| {
            let inputs = [data.u[k], data.v[k]];
            let y = model.output(inputs);
            model.advance(y, inputs);
            y + y_offset
        })
        .collect()
}
