//! The paper's identification (sections 3.2 to 4) end to end on the heating plant:
//! experiments, orders, the single model, local models by local learning (the paper's
//! way, with the sigma search of Fig. 7) and by global learning refined on the
//! simulation error for each candidate grid of local models, the choice of the shipped
//! multiple model on selection data, and every error on validation data (of several
//! shapes) that no fit and no choice has seen.

use multimodel::{Armax, SchedulingDelays, Validity};
use rayon::prelude::*;
use thermal_physics::PlantParameters;

use crate::arx::{fit_armax, select_orders, Fit, Orders, Search};
use crate::data::Experiment;
use crate::experiments::{
    broadband_inputs, random_inputs, run_plant, shaped_inputs, Fan, Inputs, Shape, FULL_RANGE,
};
use crate::metrics::{akaike, fit_percent, lowest, paper_nrmse};
use crate::multiple::{
    global_learning, global_learning_with, grid_centres, local_learning, simulate_multiple,
    simulate_single, Sharing, PAPER_REGIMES,
};
use crate::refine::{refine, simulation_mse};
use crate::sigma_search::{sigma_grid, SigmaGrid};
use crate::IdentificationError;

/// What to identify on.
#[derive(Debug, Clone)]
pub struct Setting {
    pub plant: PlantParameters,
    /// Samples of each experiment (the paper: about 10,000 at 0.1 s).
    pub samples: usize,
    /// Output offset the models work in deviations from (V): the room temperature / 20.
    pub y_offset: f64,
    /// Orders and delays of the single model (and of the multiple models scheduled as the
    /// paper does), or `None` to choose them by Akaike's criterion.
    pub orders: Option<Orders>,
    /// Orders and delays of the local models scheduled at their heater delay (`nb_u = 1`),
    /// or `None` to choose them by Akaike's criterion ([`scheduled_structure`]).
    pub scheduled_orders: Option<Orders>,
    /// Orders and scheduling delays of the second-order local models sharing their
    /// denominators along u, or `None` to choose them by Akaike's criterion ([`shared_structure`]).
    pub shared_structure: Option<(Orders, SchedulingDelays)>,
    /// The orders and delays both searches try.
    pub search: Search,
    /// The grid of widths searched (Fig. 7).
    pub sigma_u: Vec<f64>,
    pub sigma_v: Vec<f64>,
    /// The candidate grids of local models for global learning, (along u, along v).
    pub grids: Vec<[usize; 2]>,
    /// Broadband estimation experiments added to the paper's (0: the paper's data only).
    pub broadband: usize,
    /// Samples of each validation experiment of another shape.
    pub shape_samples: usize,
}

/// 41 widths from 0.1 to 1.1 V.
pub fn default_sigmas() -> Vec<f64> {
    (0..41).map(|i| 0.1 + 0.025 * i as f64).collect()
}

impl Setting {
    /// The paper's setting on our heating plant, with 0.005 V (0.1 degC) of sensor noise.
    pub fn paper(plant: PlantParameters) -> Self {
        Setting {
            plant: PlantParameters {
                noise_std: 0.005,
                ..plant
            },
            samples: 10_000,
            y_offset: 1.0,
            orders: None,
            scheduled_orders: None,
            shared_structure: None,
            search: Search {
                max_delay: 24,
                ..Search::PAPER
            },
            sigma_u: default_sigmas(),
            sigma_v: default_sigmas(),
            grids: vec![[2, 2], [3, 2], [3, 3]],
            broadband: 4,
            shape_samples: 6000,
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
    /// Broadband full-range excitation (every hold time from 0.1 to 20 s) for the
    /// refinement on the simulation error.
    pub broadband: Vec<Experiment>,
    /// Full-range data the widths of the validity functions are chosen on (Fig. 7).
    pub selection: Experiment,
    /// Further selection data (broadband), for the choices of global learning.
    pub broadband_selection: Vec<Experiment>,
    /// Full-range validation data (Fig. 8), used by no fit and no choice.
    pub validation: Experiment,
    /// One per regime, for Table 2.
    pub regime_validation: Vec<Experiment>,
    /// Validation experiments of other shapes, used by no fit and no choice.
    pub shapes: Vec<ShapedValidation>,
}

/// One validation experiment of another shape than the estimation data.
#[derive(Debug, Clone)]
pub struct ShapedValidation {
    pub shape: Shape,
    pub fan: Fan,
    pub data: Experiment,
}

impl ShapedValidation {
    pub fn describe(&self) -> String {
        format!("{}, {}", self.shape.describe(), self.fan.describe())
    }
}

/// What an experiment of the plan is for: where its log goes in [`Experiments`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Role {
    Estimation,
    /// Local learning in `PAPER_REGIMES[i]`.
    Regime(usize),
    Broadband(usize),
    Selection,
    BroadbandSelection,
    Validation,
    /// Table 2's validation in `PAPER_REGIMES[i]`.
    RegimeValidation(usize),
    Shaped(Shape, Fan),
}

impl Role {
    /// The name of its log: `estimation`, `regime1` .. `regime4`, `broadband1` ..,
    /// `selection`, `broadband_selection`, `validation`, `regime_validation1` ..,
    /// `shaped_ramps_fan4.75`, `shaped_fig3_fan_random` ..
    pub fn name(self) -> String {
        match self {
            Role::Estimation => "estimation".to_owned(),
            Role::Regime(i) => format!("regime{}", i + 1),
            Role::Broadband(i) => format!("broadband{}", i + 1),
            Role::Selection => "selection".to_owned(),
            Role::BroadbandSelection => "broadband_selection".to_owned(),
            Role::Validation => "validation".to_owned(),
            Role::RegimeValidation(i) => format!("regime_validation{}", i + 1),
            Role::Shaped(shape, fan) => {
                let fan = match fan {
                    Fan::Constant(v) => format!("fan{v}"),
                    Fan::Random => "fan_random".to_owned(),
                };
                format!("shaped_{}_{fan}", shape.name())
            }
        }
    }
}

/// One experiment of the plan: what it is for, the plant it runs on (the setting's, with
/// the experiment's own noise seed), and its inputs.
#[derive(Debug, Clone)]
pub struct Planned {
    pub role: Role,
    pub plant: PlantParameters,
    pub inputs: Inputs,
}

impl Experiments {
    /// Generates them on the plant, each with its own seed for excitation and noise.
    pub fn generate(setting: &Setting) -> Result<Self, thermal_physics::PlantError> {
        Self::generate_with(setting, |planned| {
            let (u, v) = planned.inputs.clone();
            run_plant(&planned.plant, u, v)
        })
    }

    /// Every experiment the identification needs, in the order they run, each with its
    /// own seed for excitation and noise: the inputs a rig is driven with.
    pub fn plan(setting: &Setting) -> Vec<Planned> {
        let plant = |seed: u64| PlantParameters {
            seed: setting.plant.seed.wrapping_add(1000 * seed),
            ..setting.plant.clone()
        };
        let random = |role, regime, seed: u64| Planned {
            role,
            plant: plant(seed),
            inputs: random_inputs(regime, setting.samples, seed),
        };
        let broadband = |role, seed: u64| Planned {
            role,
            plant: plant(seed),
            inputs: broadband_inputs(setting.samples, seed),
        };
        let regimes = |role: fn(usize) -> Role, first_seed: u64| {
            PAPER_REGIMES
                .iter()
                .zip(first_seed..)
                .enumerate()
                .map(move |(i, (regime, seed))| random(role(i), regime, seed))
        };
        let mut plan = vec![random(Role::Estimation, &FULL_RANGE, 1)];
        plan.extend(regimes(Role::Regime, 2));
        plan.extend((0..setting.broadband).map(|i| broadband(Role::Broadband(i), 30 + i as u64)));
        plan.push(random(Role::Selection, &FULL_RANGE, 20));
        if setting.broadband > 0 {
            plan.push(broadband(Role::BroadbandSelection, 21));
        }
        plan.push(random(Role::Validation, &FULL_RANGE, 10));
        plan.extend(regimes(Role::RegimeValidation, 11));
        let shapes = Shape::ALL
            .iter()
            .flat_map(|&shape| Fan::ALL.iter().map(move |&fan| (shape, fan)));
        plan.extend(shapes.zip(60..).map(|((shape, fan), seed)| Planned {
            role: Role::Shaped(shape, fan),
            plant: plant(seed),
            inputs: shaped_inputs(shape, fan, setting.shape_samples, seed),
        }));
        plan
    }

    /// The plan's experiments, each run by `run` (on a rig behind a card, say), their logs
    /// sorted into their roles.
    pub fn generate_with<E>(
        setting: &Setting,
        run: impl FnMut(&Planned) -> Result<Experiment, E>,
    ) -> Result<Self, E> {
        Self::run_plan(&Self::plan(setting), run)
    }

    /// The experiments of a plan already made, each run by `run`, their logs sorted into
    /// their roles.
    pub fn run_plan<E>(
        plan: &[Planned],
        mut run: impl FnMut(&Planned) -> Result<Experiment, E>,
    ) -> Result<Self, E> {
        let mut experiments = Experiments {
            estimation: Experiment::default(),
            regimes: vec![],
            broadband: vec![],
            selection: Experiment::default(),
            broadband_selection: vec![],
            validation: Experiment::default(),
            regime_validation: vec![],
            shapes: vec![],
        };
        for planned in plan {
            let data = run(planned)?;
            match planned.role {
                Role::Estimation => experiments.estimation = data,
                Role::Regime(_) => experiments.regimes.push(data),
                Role::Broadband(_) => experiments.broadband.push(data),
                Role::Selection => experiments.selection = data,
                Role::BroadbandSelection => experiments.broadband_selection.push(data),
                Role::Validation => experiments.validation = data,
                Role::RegimeValidation(_) => experiments.regime_validation.push(data),
                Role::Shaped(shape, fan) => {
                    experiments
                        .shapes
                        .push(ShapedValidation { shape, fan, data })
                }
            }
        }
        Ok(experiments)
    }
}

impl Experiments {
    /// Experiments from logs: each regime's log is split in halves, the first for local
    /// learning, the second for its validation (Table 2); the validation log is split the
    /// same way, its first half for choosing the widths, its second for the errors.
    pub fn from_logs(
        estimation: Experiment,
        validation: Experiment,
        regimes: Vec<Experiment>,
    ) -> Self {
        let half = validation.len() / 2;
        let (selection, validation) = (
            validation.slice(0..half),
            validation.slice(half..validation.len()),
        );
        let (regimes, regime_validation) = regimes
            .into_iter()
            .map(|log| {
                let half = log.len() / 2;
                (log.slice(0..half), log.slice(half..log.len()))
            })
            .unzip();
        Experiments {
            estimation,
            regimes,
            broadband: vec![],
            selection,
            broadband_selection: vec![],
            validation,
            regime_validation,
            shapes: vec![],
        }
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
        Errors {
            nrmse: paper_nrmse(y, simulated),
            fit_percent: fit_percent(y, simulated),
        }
    }
}

/// A multiple model that global learning and the refinement found for one grid of
/// local models, and how it did on the selection data.
#[derive(Debug, Clone)]
pub struct Candidate {
    /// Local models along u and along v.
    pub grid: [usize; 2],
    /// The local models' orders and delays.
    pub orders: Orders,
    /// Where the weights are taken.
    pub delays: SchedulingDelays,
    /// Which coefficients the local models share.
    pub sharing: Sharing,
    pub locals: Vec<Armax>,
    pub validity: Validity,
    /// Mean squared simulation error on the selection data, of the least-squares start and
    /// of the refined model.
    pub start_selection_mse: f64,
    pub selection_mse: f64,
    /// Free parameters: every local model's coefficients and the two widths.
    pub parameters: usize,
    /// Akaike's criterion on the selection data: `n ln(mse) + 2 parameters`.
    pub score: f64,
}

impl Candidate {
    pub fn describe(&self) -> String {
        let shared = if self.sharing == Sharing::None {
            ""
        } else {
            ", second order, denominators shared along u"
        };
        format!(
            "{} x {}, {}{shared}",
            self.grid[0],
            self.grid[1],
            describe_scheduling(self.delays)
        )
    }

    /// Every local model is stable and the selection error finite.
    pub fn usable(&self) -> bool {
        self.score.is_finite() && self.locals.iter().all(|m| m.unstable_pole().is_none())
    }
}

/// `w(u(k-3), v(k-1))` and the like.
pub fn describe_scheduling(delays: SchedulingDelays) -> String {
    let at = |name: &str, d: usize| {
        if d == 0 {
            format!("{name}(k)")
        } else {
            format!("{name}(k-{d})")
        }
    };
    format!("w({}, {})", at("u", delays.u), at("v", delays.v))
}

/// The shipped multiple model.
#[derive(Debug, Clone, PartialEq)]
pub struct ShippedModel {
    /// How it was found, for the parameter file.
    pub method: String,
    pub locals: Vec<Armax>,
    pub validity: Validity,
    pub delays: SchedulingDelays,
    /// The local models' orders and delays.
    pub orders: Orders,
}

/// The shipped single and multiple models on one validation experiment of another shape.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ShapeErrors {
    pub shape: String,
    pub single: Errors,
    pub multiple: Errors,
    /// The NRMSE of every candidate, in the order of [`Identification::candidates`].
    pub candidates: Vec<f64>,
}

impl ShapeErrors {
    /// The multiple model's NRMSE over the single model's.
    pub fn ratio(&self) -> f64 {
        self.multiple.nrmse / self.single.nrmse
    }
}

/// Everything the identification found.
#[derive(Debug, Clone)]
pub struct Identification {
    pub orders: Orders,
    pub y_offset: f64,
    /// The single model by extended least squares on the estimation experiment.
    pub single: Fit,
    /// The shipped single model: `single` refined on the simulation error with the same
    /// data and the same refinement as the multiple models.
    pub refined_single: Armax,
    pub local: Vec<Fit>,
    /// Each local model on its own regime's validation data (Table 2).
    pub local_errors: Vec<Errors>,
    pub centres: Vec<[f64; 2]>,
    /// The sigma search of local learning (Fig. 7).
    pub grid: SigmaGrid,
    /// Global learning refined on the simulation error, one per candidate grid and
    /// scheduling, grid by grid in the order of [`Setting::grids`].
    pub candidates: Vec<Candidate>,
    /// The shipped candidate: of lowest score among those with every local model stable.
    pub chosen: Option<usize>,
    pub single_errors: Errors,
    pub refined_single_errors: Errors,
    pub local_learning_errors: Errors,
    /// The chosen candidate on the validation data.
    pub multiple_errors: Errors,
    /// The shipped single and multiple models on each validation experiment of another shape.
    pub shape_errors: Vec<ShapeErrors>,
    /// Simulations on the validation data (Fig. 8): single (shipped), local learning, chosen.
    pub single_simulation: Vec<f64>,
    pub local_simulation: Vec<f64>,
    pub multiple_simulation: Vec<f64>,
}

impl Identification {
    /// The validity functions of local learning at its best widths.
    pub fn local_validity(&self) -> Validity {
        Validity {
            centres: self.centres.clone(),
            sigma: [self.grid.best.0, self.grid.best.1],
        }
    }

    /// The shipped multiple model: the candidate of global learning that the selection
    /// data chose (the validation data judge neither this choice nor the widths).
    pub fn shipped_model(&self) -> Result<ShippedModel, IdentificationError> {
        let chosen = self
            .chosen
            .map(|i| &self.candidates[i])
            .ok_or(IdentificationError::NoStableMultipleModel)?;
        let method = format!(
            "global learning on a {}, refined on the simulation error",
            chosen.describe().replacen(',', " grid,", 1)
        );
        Ok(ShippedModel {
            method,
            locals: chosen.locals.clone(),
            validity: chosen.validity.clone(),
            delays: chosen.delays,
            orders: chosen.orders,
        })
    }

    /// The mean over the validation shapes of the multiple model's NRMSE over the single model's.
    pub fn mean_shape_ratio(&self) -> f64 {
        self.shape_errors
            .iter()
            .map(ShapeErrors::ratio)
            .sum::<f64>()
            / self.shape_errors.len() as f64
    }
}

/// Identifies single and multiple models on the experiments.
pub fn identify(
    setting: &Setting,
    data: &Experiments,
) -> Result<Identification, IdentificationError> {
    identify_with_progress(setting, data, &mut |_| {})
}

/// [`identify`], announcing each stage to `progress` as it starts.
pub fn identify_with_progress(
    setting: &Setting,
    data: &Experiments,
    progress: &mut dyn FnMut(&str),
) -> Result<Identification, IdentificationError> {
    let y_offset = setting.y_offset;
    let orders = match setting.orders {
        Some(orders) => orders,
        None => {
            progress("choosing delays and orders (AIC)");
            select_orders(&[&data.estimation], y_offset, setting.search)?
        }
    };
    progress("fitting the single and the local models");
    let single = fit_armax(&[&data.estimation], orders, y_offset, "single model")?;
    let local = local_learning(&data.regimes, setting.orders, y_offset)?;
    let local_models: Vec<Armax> = local.iter().map(|f| f.model.clone()).collect();
    let local_errors = local_models
        .iter()
        .zip(&data.regime_validation)
        .map(|(model, validation)| {
            Errors::of(&validation.y, &simulate_single(model, validation, y_offset))
        })
        .collect();
    let centres: Vec<[f64; 2]> = PAPER_REGIMES.iter().map(|r| r.centre()).collect();
    progress("searching sigma for local learning");
    let grid = sigma_grid(
        &local_models,
        &centres,
        &data.selection,
        y_offset,
        &setting.sigma_u,
        &setting.sigma_v,
    );
    let mut estimation: Vec<&Experiment> = vec![&data.estimation];
    estimation.extend(&data.regimes);
    estimation.extend(&data.broadband);
    let mut selection = vec![&data.selection];
    selection.extend(&data.broadband_selection);
    progress("refining the single model on the simulation error");
    let one = Validity {
        centres: vec![[0.0, 0.0]],
        sigma: [1.0, 1.0],
    };
    let refined_single = refine(
        std::slice::from_ref(&single.model),
        &one,
        SchedulingDelays::SAME_SAMPLE,
        orders,
        Sharing::None,
        &estimation,
        &selection,
        y_offset,
    )
    .locals
    .remove(0);
    let scheduled_orders = match setting.scheduled_orders {
        Some(orders) => orders,
        None => {
            progress("choosing the delays and orders of the local models scheduled at their heater delay (AIC)");
            scheduled_structure(orders, setting.search, &estimation, &selection, y_offset)?
        }
    };
    let schedulings = [
        (SchedulingDelays::SAME_SAMPLE, orders),
        (
            SchedulingDelays {
                u: scheduled_orders.nk[0],
                v: 0,
            },
            scheduled_orders,
        ),
    ];
    let mut candidates = Vec::new();
    for &grid in &setting.grids {
        progress(&format!(
            "global learning on a {} x {} grid, each scheduling refined on the simulation error",
            grid[0], grid[1]
        ));
        let fitted: Result<Vec<_>, _> = schedulings
            .par_iter()
            .map(|&(delays, orders)| {
                candidate(
                    grid,
                    delays,
                    orders,
                    Sharing::None,
                    None,
                    &estimation,
                    &selection,
                    y_offset,
                )
            })
            .collect();
        candidates.extend(fitted?);
    }
    // The second-order local models sharing their denominators along u start from
    // instrumental variables: the free run of the best first-order blend scheduled at its
    // heater delay on the estimation experiments.
    let auxiliary = lowest(
        candidates
            .iter()
            .filter(|c| c.usable() && c.delays != SchedulingDelays::SAME_SAMPLE)
            .map(|c| (c.score, c)),
    );
    if let Some(auxiliary) = auxiliary {
        let instruments: Vec<Vec<f64>> = estimation
            .iter()
            .map(|d| {
                simulate_multiple(
                    &auxiliary.locals,
                    &auxiliary.validity,
                    auxiliary.delays,
                    d,
                    y_offset,
                )
            })
            .collect();
        let (shared_orders, shared_delays) = match setting.shared_structure {
            Some(structure) => structure,
            None => {
                progress("choosing the delays of the second-order local models sharing their denominators (AIC)");
                shared_structure(
                    setting.search,
                    &estimation,
                    &selection,
                    &instruments,
                    y_offset,
                )?
            }
        };
        progress("global learning of second-order local models sharing their denominators along u, on every grid, refined on the simulation error");
        let fitted: Result<Vec<_>, _> = setting
            .grids
            .par_iter()
            .map(|&grid| {
                candidate(
                    grid,
                    shared_delays,
                    shared_orders,
                    Sharing::DenominatorsAlongU {
                        fan_levels: grid[1],
                    },
                    Some(&instruments),
                    &estimation,
                    &selection,
                    y_offset,
                )
            })
            .collect();
        candidates.extend(fitted?);
    }
    let chosen = lowest(
        candidates
            .iter()
            .enumerate()
            .filter(|(_, c)| c.usable())
            .map(|(i, c)| (c.score, i)),
    );
    let shipped = chosen.map(|i| &candidates[i]);
    let simulate_shipped = |data: &Experiment| match shipped {
        Some(c) => simulate_multiple(&c.locals, &c.validity, c.delays, data, y_offset),
        None => vec![f64::NAN; data.len()],
    };
    let shape_errors = data
        .shapes
        .iter()
        .map(|s| ShapeErrors {
            shape: s.describe(),
            single: Errors::of(
                &s.data.y,
                &simulate_single(&refined_single, &s.data, y_offset),
            ),
            multiple: Errors::of(&s.data.y, &simulate_shipped(&s.data)),
            candidates: candidates
                .iter()
                .map(|c| {
                    paper_nrmse(
                        &s.data.y,
                        &simulate_multiple(&c.locals, &c.validity, c.delays, &s.data, y_offset),
                    )
                })
                .collect(),
        })
        .collect();
    let validity = Validity {
        centres: centres.clone(),
        sigma: [grid.best.0, grid.best.1],
    };
    let y = &data.validation.y;
    let single_simulation = simulate_single(&refined_single, &data.validation, y_offset);
    let local_simulation = simulate_multiple(
        &local_models,
        &validity,
        SchedulingDelays::SAME_SAMPLE,
        &data.validation,
        y_offset,
    );
    let multiple_simulation = simulate_shipped(&data.validation);
    Ok(Identification {
        orders,
        y_offset,
        single_errors: Errors::of(
            y,
            &simulate_single(&single.model, &data.validation, y_offset),
        ),
        refined_single_errors: Errors::of(y, &single_simulation),
        local_learning_errors: Errors::of(y, &local_simulation),
        multiple_errors: Errors::of(y, &multiple_simulation),
        single,
        refined_single,
        local,
        local_errors,
        centres,
        grid,
        candidates,
        chosen,
        shape_errors,
        single_simulation,
        local_simulation,
        multiple_simulation,
    })
}

/// The widths global learning starts from, as fractions of the spacing of the centres
/// along each axis: every pair is fitted by least squares, and the pair whose fit
/// simulates the selection data best starts the refinement (the simulation error has
/// local minima in the widths).
const START_WIDTHS: [f64; 3] = [0.4, 0.7, 1.0];

/// Global learning on a grid of local models scheduled with `delays`, sharing coefficients
/// as `sharing` says (least squares, or instrumental variables on `instruments`, under
/// each pair of [`START_WIDTHS`]), the best start on `selection` refined on the simulation
/// error of `estimation`, widths included; scored on `selection`.
#[allow(clippy::too_many_arguments)]
pub fn candidate(
    grid: [usize; 2],
    delays: SchedulingDelays,
    orders: Orders,
    sharing: Sharing,
    instruments: Option<&[Vec<f64>]>,
    estimation: &[&Experiment],
    selection: &[&Experiment],
    y_offset: f64,
) -> Result<Candidate, IdentificationError> {
    let (centres, spacing) = grid_centres(grid, &FULL_RANGE);
    let starts = START_WIDTHS.iter().flat_map(|&fu| {
        START_WIDTHS
            .iter()
            .map(move |&fv| [fu * spacing[0], fv * spacing[1]])
    });
    let fits = starts
        .map(|sigma| {
            let validity = Validity {
                centres: centres.clone(),
                sigma,
            };
            let start = global_learning_with(
                estimation,
                orders,
                &validity,
                delays,
                sharing,
                instruments,
                y_offset,
            )?;
            Ok((
                simulation_mse(&start, &validity, delays, selection, y_offset),
                start,
                validity,
            ))
        })
        .collect::<Result<Vec<_>, IdentificationError>>()?;
    let (start, validity) = lowest(
        fits.into_iter()
            .map(|(mse, start, validity)| (mse, (start, validity))),
    )
    .expect("START_WIDTHS is not empty");
    let refined = refine(
        &start, &validity, delays, orders, sharing, estimation, selection, y_offset,
    );
    let orders = Orders { nc: 0, ..orders };
    let parameters = sharing.map(&orders, refined.locals.len()).1 + 2;
    let samples: usize = selection.iter().map(|s| s.len()).sum();
    Ok(Candidate {
        grid,
        orders,
        delays,
        sharing,
        locals: refined.locals,
        validity: refined.validity,
        start_selection_mse: refined.selection_start,
        selection_mse: refined.selection_end,
        parameters,
        score: akaike(samples, refined.selection_end, parameters),
    })
}

/// The grid on which [`scheduled_structure`] compares structures, and the widths there
/// (as fractions of the spacing of the centres).
const STRUCTURE_GRID: [usize; 2] = [2, 2];
const STRUCTURE_WIDTHS: [f64; 2] = [0.7, 0.7];

/// The orders and delays of local models scheduled at their heater delay: one heater
/// coefficient (`nb_u = 1`) at delay `nk_u`, the weights at `u(k - nk_u)`, so that the
/// blend of the local models' heater terms, `sum_i w_i (b_i u(k - nk_u) + c_i)`, is a
/// static nonlinearity of the heater voltage whose heat is arriving (the heating power is
/// `G u^2`); the fan terms as the single model's (`fan`). Chosen as [`select_orders`]
/// chooses the single model's, by Akaike's criterion on the simulation error, but of the
/// blend on the [`STRUCTURE_GRID`] fitted by global learning on `estimation` and run on
/// `selection`: first `nk_u` (up to `search.max_delay`) with `na = 2`, then `na` (1 to
/// `search.max_order`) at that delay.
pub fn scheduled_structure(
    fan: Orders,
    search: Search,
    estimation: &[&Experiment],
    selection: &[&Experiment],
    y_offset: f64,
) -> Result<Orders, IdentificationError> {
    let (centres, spacing) = grid_centres(STRUCTURE_GRID, &FULL_RANGE);
    let validity = Validity {
        centres,
        sigma: [
            STRUCTURE_WIDTHS[0] * spacing[0],
            STRUCTURE_WIDTHS[1] * spacing[1],
        ],
    };
    let samples: usize = selection.iter().map(|s| s.len()).sum();
    let score = |orders: Orders| -> Result<f64, IdentificationError> {
        let delays = SchedulingDelays {
            u: orders.nk[0],
            v: 0,
        };
        let locals = global_learning(estimation, orders, &validity, delays, y_offset)?;
        Ok(akaike(
            samples,
            simulation_mse(&locals, &validity, delays, selection, y_offset),
            locals.len() * orders.parameters(),
        ))
    };
    let structure = |na: usize, nk_u: usize| Orders {
        na,
        nb: [1, fan.nb[1]],
        nk: [nk_u, fan.nk[1]],
        nc: 0,
    };
    let best_of =
        |candidates: &mut dyn Iterator<Item = Orders>| -> Result<Orders, IdentificationError> {
            let scored = candidates
                .map(|orders| Ok((score(orders)?, orders)))
                .collect::<Result<Vec<_>, IdentificationError>>()?;
            Ok(lowest(scored).expect("a search offers at least one structure"))
        };
    let nk_u = best_of(&mut (0..=search.max_delay).map(|nk| structure(2, nk)))?.nk[0];
    best_of(&mut (1..=search.max_order).map(|na| structure(na, nk_u)))
}

/// The orders and scheduling delays of second-order local models sharing their
/// denominators along u (the plant has two lags, heater-and-air and sensor, and its
/// poles move with the fan's flow only): `na = 2`, one heater coefficient at delay `nk_u`
/// with the weights at `u(k - nk_u)`, so that the blend's heater terms are a static
/// nonlinearity of the heater voltage whose heat enters, and no fan coefficient (the fan
/// acts through the poles and intercepts that the weights of `v(k - d_v)` blend). Chosen
/// by Akaike's criterion on the simulation error on `selection` of the blend on the
/// [`STRUCTURE_GRID`], fitted by instrumental variables on `instruments` (unrefined):
/// first `nk_u` with `d_v = 0`, then `d_v`, each up to `search.max_delay`.
pub fn shared_structure(
    search: Search,
    estimation: &[&Experiment],
    selection: &[&Experiment],
    instruments: &[Vec<f64>],
    y_offset: f64,
) -> Result<(Orders, SchedulingDelays), IdentificationError> {
    let (centres, spacing) = grid_centres(STRUCTURE_GRID, &FULL_RANGE);
    let validity = Validity {
        centres,
        sigma: [
            STRUCTURE_WIDTHS[0] * spacing[0],
            STRUCTURE_WIDTHS[1] * spacing[1],
        ],
    };
    let sharing = Sharing::DenominatorsAlongU {
        fan_levels: STRUCTURE_GRID[1],
    };
    let structure = |nk_u: usize, d_v: usize| {
        (
            Orders {
                na: 2,
                nb: [1, 0],
                nk: [nk_u, 0],
                nc: 0,
            },
            SchedulingDelays { u: nk_u, v: d_v },
        )
    };
    // Every structure searched has the same number of parameters: the criterion orders them as the error does.
    let error = |(orders, delays): (Orders, SchedulingDelays)| -> Result<f64, IdentificationError> {
        let locals = global_learning_with(
            estimation,
            orders,
            &validity,
            delays,
            sharing,
            Some(instruments),
            y_offset,
        )?;
        Ok(simulation_mse(
            &locals, &validity, delays, selection, y_offset,
        ))
    };
    let best_of = |candidates: Vec<(Orders, SchedulingDelays)>| -> Result<(Orders, SchedulingDelays), IdentificationError> {
        let errors = candidates.par_iter().map(|&c| error(c)).collect::<Result<Vec<f64>, _>>()?;
        Ok(lowest(errors.into_iter().zip(candidates)).expect("a search offers at least one structure"))
    };
    let nk_u = best_of((1..=search.max_delay).map(|nk| structure(nk, 0)).collect())?
        .0
        .nk[0];
    best_of(
        (0..=search.max_delay)
            .map(|d_v| structure(nk_u, d_v))
            .collect(),
    )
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

pub fn identify_split(
    log: &Experiment,
    search: Search,
) -> Result<SplitIdentification, IdentificationError> {
    let half = log.len() / 2;
    let (estimation, validation_data) = (
        log.slice(0..half).without_means(),
        log.slice(half..log.len()).without_means(),
    );
    let orders = select_orders(&[&estimation], 0.0, search)?;
    let fit = fit_armax(&[&estimation], orders, 0.0, "single model")?;
    let simulated = simulate_single(&fit.model, &validation_data, 0.0);
    Ok(SplitIdentification {
        orders,
        validation: Errors::of(&validation_data.y, &simulated),
        fit,
        estimation,
        validation_data,
        simulated,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_plan_names_and_seeds_each_experiment_once_and_sorts_their_logs() {
        // 1 estimation, 4 regimes, 4 broadband, 1 selection, 1 broadband selection,
        // 1 validation, 4 regime validations and 4 shapes at 3 fan settings: 28; 16 of
        // 10,000 samples and 12 of 6,000: 232,000.
        let setting = Setting::paper(PlantParameters::default());
        let plan = Experiments::plan(&setting);
        assert_eq!(plan.len(), 28);
        assert_eq!(
            plan.iter().map(|p| p.inputs.0.len()).sum::<usize>(),
            232_000
        );
        let mut names: Vec<String> = plan.iter().map(|p| p.role.name()).collect();
        let mut seeds: Vec<u64> = plan.iter().map(|p| p.plant.seed).collect();
        assert_eq!(
            &names[..6],
            [
                "estimation",
                "regime1",
                "regime2",
                "regime3",
                "regime4",
                "broadband1"
            ]
        );
        assert!(
            names.contains(&"shaped_fast_steps_fan3.25".to_owned())
                && names.contains(&"shaped_ramps_fan_random".to_owned()),
            "{names:?}"
        );
        names.sort();
        names.dedup();
        seeds.sort_unstable();
        seeds.dedup();
        assert_eq!((names.len(), seeds.len()), (28, 28));
        // Each log carries its experiment's seed: the roles receive them in the plan's order.
        let tagged = Experiments::generate_with(&setting, |p| {
            Ok::<_, ()>(Experiment {
                y: vec![p.plant.seed as f64],
                ..Experiment::default()
            })
        })
        .unwrap();
        let seed_of = |role: Role| plan.iter().find(|p| p.role == role).unwrap().plant.seed as f64;
        assert_eq!(tagged.estimation.y, [seed_of(Role::Estimation)]);
        assert_eq!(tagged.validation.y, [seed_of(Role::Validation)]);
        assert_eq!(
            tagged.regimes.iter().map(|e| e.y[0]).collect::<Vec<_>>(),
            (0..4).map(|i| seed_of(Role::Regime(i))).collect::<Vec<_>>()
        );
        assert_eq!(
            tagged.regime_validation[3].y,
            [seed_of(Role::RegimeValidation(3))]
        );
        assert_eq!(
            (
                tagged.broadband.len(),
                tagged.broadband_selection.len(),
                tagged.shapes.len()
            ),
            (4, 1, 12)
        );
        assert_eq!(
            tagged.shapes[11].data.y,
            [seed_of(Role::Shaped(Shape::Ramps, Fan::Random))]
        );
    }
}
