//! The paper's identification (sections 3.2 to 4) end to end on the heating plant:
//! experiments, orders, the single model, local models by local and by global learning,
//! the sigma search on selection data, and every error on validation data that no fit
//! and no choice has seen.

use multimodel::{Armax, Validity};
use thermal_physics::PlantParameters;

use crate::arx::{fit_armax, select_orders, Fit, Orders, Search};
use crate::data::Experiment;
use crate::experiments::{random_experiment, FULL_RANGE};
use crate::metrics::{fit_percent, paper_nrmse};
use crate::multiple::{global_learning, local_learning, sigma_grid, simulate_multiple, simulate_single, SigmaGrid, PAPER_REGIMES};
use crate::IdentificationError;

/// What to identify on.
#[derive(Debug, Clone)]
pub struct Setting {
    pub plant: PlantParameters,
    /// Samples of each experiment (the paper: about 10,000 at 0.1 s).
    pub samples: usize,
    /// Output offset the models work in deviations from (V): the room temperature / 20.
    pub y_offset: f64,
    /// Orders and delays, or `None` to choose them by Akaike's criterion.
    pub orders: Option<Orders>,
    /// The grid of widths searched (Fig. 7).
    pub sigma_u: Vec<f64>,
    pub sigma_v: Vec<f64>,
    /// The coarser grid for global learning, which refits at every point.
    pub global_sigmas: Vec<f64>,
}

/// 41 widths from 0.1 to 1.1 V.
pub fn default_sigmas() -> Vec<f64> {
    (0..41).map(|i| 0.1 + 0.025 * i as f64).collect()
}

impl Setting {
    /// The paper's setting on our heating plant, with 0.005 V (0.1 degC) of sensor noise.
    pub fn paper(plant: PlantParameters) -> Self {
        Setting {
            plant: PlantParameters { noise_std: 0.005, ..plant },
            samples: 10_000,
            y_offset: 1.0,
            orders: None,
            sigma_u: default_sigmas(),
            sigma_v: default_sigmas(),
            global_sigmas: (2..=10).map(|i| 0.1 * i as f64).collect(),
        }
    }
}

/// The experiments of one identification.
#[derive(Debug, Clone)]
pub struct Experiments {
    /// Full-range random excitation for the single model (Fig. 3).
    pub estimation: Experiment,
    /// One per regime, for local learning.
    pub regimes: Vec<Experiment>,
    /// Full-range data the widths of the validity functions are chosen on (Fig. 7).
    pub selection: Experiment,
    /// Full-range validation data (Fig. 8), used by no fit and no choice.
    pub validation: Experiment,
    /// One per regime, for Table 2.
    pub regime_validation: Vec<Experiment>,
}

impl Experiments {
    /// Generates them on the plant, each with its own seed for excitation and noise.
    pub fn generate(setting: &Setting) -> Result<Self, thermal_physics::PlantError> {
        let run = |regime, seed: u64| {
            let plant = PlantParameters { seed: setting.plant.seed.wrapping_add(1000 * seed), ..setting.plant.clone() };
            random_experiment(&plant, regime, setting.samples, seed)
        };
        Ok(Experiments {
            estimation: run(&FULL_RANGE, 1)?,
            regimes: PAPER_REGIMES.iter().zip(2..).map(|(r, seed)| run(r, seed)).collect::<Result<_, _>>()?,
            selection: run(&FULL_RANGE, 20)?,
            validation: run(&FULL_RANGE, 10)?,
            regime_validation: PAPER_REGIMES.iter().zip(11..).map(|(r, seed)| run(r, seed)).collect::<Result<_, _>>()?,
        })
    }
}

impl Experiments {
    /// Experiments from logs: each regime's log is split in halves, the first for local
    /// learning, the second for its validation (Table 2); the validation log is split the
    /// same way, its first half for choosing the widths, its second for the errors.
    pub fn from_logs(estimation: Experiment, validation: Experiment, regimes: Vec<Experiment>) -> Self {
        let half = validation.len() / 2;
        let (selection, validation) = (validation.slice(0..half), validation.slice(half..validation.len()));
        let (regimes, regime_validation) = regimes
            .into_iter()
            .map(|log| {
                let half = log.len() / 2;
                (log.slice(0..half), log.slice(half..log.len()))
            })
            .unzip();
        Experiments { estimation, regimes, selection, validation, regime_validation }
    }
}

/// The paper's NRMSE and the usual fit percent of one simulation.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Errors {
    pub nrmse: f64,
    pub fit_percent: f64,
}

impl Errors {
    pub fn of(y: &[f64], simulated: &[f64]) -> Self {
        Errors { nrmse: paper_nrmse(y, simulated), fit_percent: fit_percent(y, simulated) }
    }
}

/// Everything the identification found.
#[derive(Debug, Clone)]
pub struct Identification {
    pub orders: Orders,
    pub y_offset: f64,
    pub single: Fit,
    pub local: Vec<Fit>,
    /// Each local model on its own regime's validation data (Table 2).
    pub local_errors: Vec<Errors>,
    pub centres: Vec<[f64; 2]>,
    /// The sigma search of local learning (Fig. 7).
    pub grid: SigmaGrid,
    /// Local models of global learning, and the widths they were fitted for (the best of
    /// the coarse grid on validation data).
    pub global: Vec<Armax>,
    pub global_sigma: [f64; 2],
    /// The NRMSE of global learning on the selection data at those widths.
    pub global_selection_nrmse: f64,
    pub single_errors: Errors,
    pub local_learning_errors: Errors,
    pub global_learning_errors: Errors,
    /// Simulations on the validation data (Fig. 8): single, local and global learning.
    pub single_simulation: Vec<f64>,
    pub multiple_simulation: Vec<f64>,
    pub global_simulation: Vec<f64>,
}

impl Identification {
    /// The validity functions of local learning at its best widths.
    pub fn local_validity(&self) -> Validity {
        Validity { centres: self.centres.clone(), sigma: [self.grid.best.0, self.grid.best.1] }
    }

    /// The validity functions of global learning.
    pub fn global_validity(&self) -> Validity {
        Validity { centres: self.centres.clone(), sigma: self.global_sigma }
    }

    /// The better of local and global learning on the selection data (the validation data
    /// judge neither this choice nor the widths), among the sets whose every local model is
    /// stable (an FMU refuses an unstable one).
    pub fn best_local_models(&self) -> Result<(&'static str, Vec<Armax>, Validity), IdentificationError> {
        let local: Vec<Armax> = self.local.iter().map(|f| f.model.clone()).collect();
        let stable = |models: &[Armax]| models.iter().all(|m| m.unstable_pole().is_none());
        let candidates = [
            ("local learning", local, self.grid.best.2, self.local_validity()),
            ("global learning", self.global.clone(), self.global_selection_nrmse, self.global_validity()),
        ];
        candidates
            .into_iter()
            .filter(|(_, models, nrmse, _)| stable(models) && nrmse.is_finite())
            .min_by(|a, b| a.2.total_cmp(&b.2))
            .map(|(method, models, _, validity)| (method, models, validity))
            .ok_or(IdentificationError::NoStableMultipleModel)
    }
}

/// Identifies single and multiple models on the experiments.
pub fn identify(setting: &Setting, data: &Experiments) -> Result<Identification, IdentificationError> {
    identify_with_progress(setting, data, &mut |_| {})
}

/// [`identify`], announcing each stage to `progress` as it starts.
pub fn identify_with_progress(
    setting: &Setting,
    data: &Experiments,
    progress: &mut dyn FnMut(&'static str),
) -> Result<Identification, IdentificationError> {
    let y_offset = setting.y_offset;
    let orders = match setting.orders {
        Some(orders) => orders,
        None => {
            progress("choosing delays and orders (AIC)");
            select_orders(&[&data.estimation], y_offset, Search::PAPER)?
        }
    };
    progress("fitting the single and the local models");
    let single = fit_armax(&[&data.estimation], orders, y_offset, "single model")?;
    let local = local_learning(&data.regimes, setting.orders, y_offset)?;
    let local_models: Vec<Armax> = local.iter().map(|f| f.model.clone()).collect();
    let local_errors = local_models
        .iter()
        .zip(&data.regime_validation)
        .map(|(model, validation)| Errors::of(&validation.y, &simulate_single(model, validation, y_offset)))
        .collect();
    let centres: Vec<[f64; 2]> = PAPER_REGIMES.iter().map(|r| r.centre()).collect();
    progress("searching sigma for local learning");
    let grid = sigma_grid(&local_models, &centres, &data.selection, y_offset, &setting.sigma_u, &setting.sigma_v);
    let validity = Validity { centres: centres.clone(), sigma: [grid.best.0, grid.best.1] };
    let mut all: Vec<&Experiment> = vec![&data.estimation];
    all.extend(&data.regimes);
    progress("global learning on a grid of sigma");
    let (global, global_sigma, global_selection_nrmse) = global_sigma_search(&all, orders, &centres, &setting.global_sigmas, &data.selection, y_offset)?;
    let global_simulation = simulate_multiple(&global, &Validity { centres: centres.clone(), sigma: global_sigma }, &data.validation, y_offset);
    let single_simulation = simulate_single(&single.model, &data.validation, y_offset);
    let multiple_simulation = simulate_multiple(&local_models, &validity, &data.validation, y_offset);
    let y = &data.validation.y;
    Ok(Identification {
        orders,
        y_offset,
        single_errors: Errors::of(y, &single_simulation),
        local_learning_errors: Errors::of(y, &multiple_simulation),
        global_learning_errors: Errors::of(y, &global_simulation),
        single,
        local,
        local_errors,
        centres,
        grid,
        global,
        global_sigma,
        global_selection_nrmse,
        single_simulation,
        multiple_simulation,
        global_simulation,
    })
}

/// Global learning at every pair of a coarse grid of widths; the pair whose fit simulates
/// the selection data best, its models, and that NRMSE.
fn global_sigma_search(
    experiments: &[&Experiment],
    orders: Orders,
    centres: &[[f64; 2]],
    sigmas: &[f64],
    selection: &Experiment,
    y_offset: f64,
) -> Result<(Vec<Armax>, [f64; 2], f64), IdentificationError> {
    let mut best: Option<(f64, Vec<Armax>, [f64; 2])> = None;
    for &sigma_u in sigmas {
        for &sigma_v in sigmas {
            let validity = Validity { centres: centres.to_vec(), sigma: [sigma_u, sigma_v] };
            let models = global_learning(experiments, orders, &validity, y_offset)?;
            let simulated = simulate_multiple(&models, &validity, selection, y_offset);
            let nrmse = paper_nrmse(&selection.y, &simulated);
            if nrmse.is_finite() && best.as_ref().is_none_or(|b| nrmse < b.0) {
                best = Some((nrmse, models, [sigma_u, sigma_v]));
            }
        }
    }
    best.map(|(nrmse, models, sigma)| (models, sigma, nrmse)).ok_or(IdentificationError::NoStableMultipleModel)
}

/// A single model identified on one log: estimated on its first half, validated on its
/// second, each half with its means removed (the usual practice on DaISy's dryer.dat).
#[derive(Debug, Clone)]
pub struct SplitIdentification {
    pub orders: Orders,
    pub fit: Fit,
    pub validation: Errors,
    pub estimation: Experiment,
    pub validation_data: Experiment,
    pub simulated: Vec<f64>,
}

pub fn identify_split(log: &Experiment, search: Search) -> Result<SplitIdentification, IdentificationError> {
    let half = log.len() / 2;
    let (estimation, validation_data) = (log.slice(0..half).without_means(), log.slice(half..log.len()).without_means());
    let orders = select_orders(&[&estimation], 0.0, search)?;
    let fit = fit_armax(&[&estimation], orders, 0.0, "single model")?;
    let simulated = simulate_single(&fit.model, &validation_data, 0.0);
    Ok(SplitIdentification { orders, validation: Errors::of(&validation_data.y, &simulated), fit, estimation, validation_data, simulated })
}
