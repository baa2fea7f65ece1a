//! The parameter sets that the identification pipeline produces from the heating plant:
//! the NARMAX plant's local models and the single ARMAX model. `cargo xtask package`
//! runs the pipeline (deterministic: fixed seeds), so the FMUs always ship what the
//! current code identifies; `cargo xtask identify` writes the same files with a report.

use identification::pipeline::{identify, Experiments, Identification, Setting};
use std::sync::OnceLock;

use design::{blended, controller_validity, single_pid, tune_pid, AgainstReference, LoopSpec, Measures, PlantModel, Scenario, StepSpec, TuningCases, SETPOINT_RANGE, TUNING_SEEDS};
use multimodel::{Armax, Blending, PidFilter, Schedule, Scheduling, SteadyStateMap};
use thermo_models::armax_plant::ArmaxConfig;
use thermo_models::controller::{ControllerConfig, LocalControllerConfig};
use thermo_models::narmax_plant::{LocalModelConfig, NarmaxConfig};

/// The paper's section 3.3 set, which the NARMAX FMU also ships; the identified set is
/// padded to its shape too, so that either fits the FMU's interface.
pub const PAPER_NARMAX: &str = "fmu/models/resources/narmax_paper.json";

/// The paper's section 5 controllers D11, D12, D21, D22, which the multiple-model
/// controller FMU ships as `paper.json`.
pub const PAPER_CONTROLLERS: &str = "fmu/models/resources/controllers_paper.json";

/// The heating plant's default parameters, as the FMU ships them.
pub const HEATING_PLANT: &str = "fmu/models/resources/heating_plant.json";

/// Reads and checks a heating-plant parameter file (as the HeatingPlant FMU ships it).
pub fn read_plant(path: &std::path::Path) -> Result<thermal_physics::PlantParameters, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let config = fmu_runtime::parse_config::<thermo_models::HeatingPlant>(&text, &path.display().to_string())?;
    config.plant.check().map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(config.plant)
}

/// Runs the paper's identification on the heating plant with the given parameters.
pub fn identify_heating_plant(plant: thermal_physics::PlantParameters) -> Result<Identification, String> {
    let setting = Setting::paper(plant);
    let experiments = Experiments::generate(&setting).map_err(|e| format!("heating plant: {e}"))?;
    identify(&setting, &experiments).map_err(|e| e.to_string())
}

fn padded(x: &[f64], length: usize) -> Vec<f64> {
    x.iter().copied().chain(std::iter::repeat(0.0)).take(length.max(x.len())).collect()
}

/// The NARMAX plant's parameter file: the multiple model the selection data chose.
pub fn narmax_config(identification: &Identification, root: &std::path::Path) -> Result<NarmaxConfig, String> {
    let path = root.join(PAPER_NARMAX);
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let paper = fmu_runtime::parse_config::<thermo_models::NarmaxPlant>(&text, PAPER_NARMAX)?;
    let shipped = identification.shipped_model().map_err(|e| e.to_string())?;
    let (method, validity) = (&shipped.method, &shipped.validity);
    let longest = |f: fn(&LocalModelConfig) -> usize| paper.models.iter().map(f).max().unwrap_or(0);
    let (na, nbu, nbv) = (longest(|m| m.a.len()), longest(|m| m.b_u.len()), longest(|m| m.b_v.len()));
    let [sigma_u, sigma_v] = validity.sigma;
    if shipped.locals.len() < paper.models.len() {
        return Err(format!("the identified set has {} local models, fewer than {PAPER_NARMAX} ({}): the FMU's interface could not select it", shipped.locals.len(), paper.models.len()));
    }
    let o = shipped.orders;
    Ok(NarmaxConfig {
        source: format!(
            "Identified on the heating plant (resources of HeatingPlant.fmu, 0.005 V sensor noise) by `cargo xtask identify`: \
             {} local ARX models (na = {}, nb = {:?}, nk = {:?}) by {method}, sigma_u = {sigma_u:.3}, sigma_v = {sigma_v:.3}; \
             the grid, the scheduling, the widths and the end of the refinement chosen on the selection experiments; validation NRMSE {:.4} (single ARMAX: {:.4}).",
            shipped.locals.len(), o.na, o.nb, o.nk,
            identification.multiple_errors.nrmse,
            identification.refined_single_errors.nrmse,
        ),
        y_offset: identification.y_offset,
        sigma_u,
        sigma_v,
        scheduling_delay_u: shipped.delays.u,
        scheduling_delay_v: shipped.delays.v,
        models: shipped
            .locals
            .iter()
            .zip(&validity.centres)
            .enumerate()
            .map(|(i, (model, centre)): (usize, (&Armax, &[f64; 2]))| LocalModelConfig {
                name: format!("M{}", i + 1),
                u_c: centre[0],
                v_c: centre[1],
                a: padded(&model.a, na),
                b_u: padded(&model.b[0], nbu),
                b_v: padded(&model.b[1], nbv),
                intercept: model.intercept,
            })
            .collect(),
    })
}

/// The identified single model as an ARMAX plant parameter file. Its intercept `c`
/// becomes part of the offset: `A(q)(y - y0) = B u + c` is `A(q)(y - y0 - c / A(1)) = B u`.
pub fn single_config(identification: &Identification) -> ArmaxConfig {
    let model = &identification.refined_single;
    let a_at_one = 1.0 + model.a.iter().sum::<f64>();
    let o = identification.orders;
    ArmaxConfig {
        source: format!(
            "Identified on the heating plant by `cargo xtask identify` (na = {}, nb = {:?}, nk = {:?}, nc = {}): extended least squares on the full-range experiment, \
             then refined on the simulation error with the same data and refinement as the multiple model; validation NRMSE {:.4}, fit {:.1} %. \
             y_offset includes the intercept divided by A(1).",
            o.na, o.nb, o.nk, o.nc, identification.refined_single_errors.nrmse, identification.refined_single_errors.fit_percent,
        ),
        y_offset: identification.y_offset + model.intercept / a_at_one,
        a: model.a.clone(),
        b_u: model.b[0].clone(),
        b_v: model.b[1].clone(),
    }
}

/// The operating point the single PID's first design is made at: mid-range heater, nominal fan.
pub const NOMINAL: [f64; 2] = [1.0, 4.0];

fn tuning_scenarios() -> Vec<Scenario> {
    design::tuning_scenarios(StepSpec::HEATER.sample_time)
}

/// The multiple-model controller's shipped choices, the variant with the fewest misses
/// against the single PID on the selection scenarios (`cargo run --release -p closed-loop
/// --bin forms`, docs/control_history.md): the local gains blended on one shared integral
/// (bumpless, as issue 12 asks of the default), the weights at the setpoint through the
/// steady-state map, `(u_ss(r(k), v(k)), v(k))`, with feedforward from the fan voltage; its local controllers tuned against the single PID's
/// runs.
pub const BLENDING: Blending = Blending::Gains;
pub const SCHEDULING: Scheduling = Scheduling::Setpoint;
pub const FEEDFORWARD: bool = true;
/// The fan feedforward's scale and the setpoint feedforward's, chosen together on the
/// same selection scenarios (`forms --only gains_setpoint --feedforward-gain G
/// --setpoint-feedforward-gain G_R`, docs/control_history.md): (0.5, 0.2) and (0.5, 0.15) had the
/// fewest misses, 4 of 160, against 8 for (0.4, 0), the best without the setpoint's;
/// (0.5, 0.2) has the lower mean IAE ratio and the smaller worst peak excess. A full fan feedforward
/// also cancels the fan pulses that push the temperature toward a new setpoint, which the
/// single PID lets help; a setpoint share beyond 0.2 puts the heater voltage above its new
/// rest while the plant's slow parts still heat, and the peaks rise.
pub const FEEDFORWARD_GAIN: f64 = 0.5;
pub const SETPOINT_FEEDFORWARD_GAIN: f64 = 0.2;

/// The identified multiple model that the controllers are tuned in closed loop with: the
/// set the NARMAX FMU ships.
pub fn plant_model(identification: &Identification) -> Result<PlantModel, String> {
    let shipped = identification.shipped_model().map_err(|e| e.to_string())?;
    Ok(PlantModel { locals: shipped.locals, validity: shipped.validity, delays: shipped.delays, y_offset: identification.y_offset })
}

fn tuned_local(name: String, centre: [f64; 2], gains: [f64; 3]) -> LocalControllerConfig {
    let filter = PidFilter::from_gains(gains[0], gains[1], gains[2], StepSpec::HEATER.sample_time);
    LocalControllerConfig { name, u_c: centre[0], v_c: centre[1], a: filter.a, b: filter.b }
}

fn describe_gains(gains: &[f64; 3]) -> String {
    format!("Kp = {:.4}, Ki = {:.4} 1/s, Kd = {:.4} s", gains[0], gains[1], gains[2])
}

fn describe_tuning(spec: &LoopSpec, cost: f64) -> String {
    format!(
        "tuned in closed loop with the identified multiple model (the NARMAX FMU's set) on {} scenarios of generated setpoint steps in {:?} V with fan pulses (seeds {:?}), \
         worst of the model, {} more samples of delay and {} times the heating power (the heater voltage into the model times its square root); cost per step: IAE / step + {} s x total variation of u / step + 2 per % overshoot beyond {} %; nominal cost {:.2}",
        TUNING_SEEDS.len(), SETPOINT_RANGE, TUNING_SEEDS, spec.robustness[0].delay, spec.robustness[1].heater_power, spec.effort_weight, spec.max_overshoot_percent, cost
    )
}

fn describe_against(against: &AgainstReference) -> String {
    format!(
        "plus, on the model, against the single PID's runs: {} per unit of a window's IAE ratio beyond {}, {} per % of a window's peak beyond the PID's less {} %, {} per unit of a scenario's total-variation ratio beyond {}",
        against.iae_weight, against.iae_ratio_bound, against.peak_weight, against.peak_margin, against.variation_weight, against.variation_ratio_bound
    )
}

/// The single PID as the tuning gives it: its gains, nominal cost, and its window measures
/// on the tuning cases (which the multiple-model controller is tuned against).
#[derive(Debug, Clone, PartialEq)]
struct TunedPid {
    gains: [f64; 3],
    cost: f64,
    measures: Measures,
}

/// What the controllers' parameter files are made from: the identification, and the single
/// PID tuned in closed loop on it ([`tune_single_pid`]), once, when the first of the two
/// controller files that need it is made.
pub struct Design {
    pub identification: Identification,
    single_pid: OnceLock<Result<TunedPid, String>>,
}

impl Design {
    pub fn new(identification: Identification) -> Self {
        Design { identification, single_pid: OnceLock::new() }
    }

    fn single_pid(&self) -> Result<&TunedPid, String> {
        self.single_pid.get_or_init(|| tune_single_pid(&self.identification)).as_ref().map_err(Clone::clone)
    }
}

/// The single PID: first designs on the identified single ARMAX models (the refined one
/// that the IdentifiedArmaxPlant FMU ships, and the least-squares fit it was refined from)
/// at [`NOMINAL`] ([`tune_pid`]), then tuned in closed loop with the multiple model on the
/// tuning scenarios from each; the better of the two.
fn tune_single_pid(identification: &Identification) -> Result<TunedPid, String> {
    let model = plant_model(identification)?;
    let step = StepSpec::HEATER;
    let starts = [&identification.refined_single, &identification.single.model].map(|single| {
        let first = tune_pid(single, NOMINAL, &step);
        [first.kp, first.ki, first.kd]
    });
    let cases = TuningCases::new(&model, &tuning_scenarios(), &LoopSpec::HEATER);
    let (gains, cost) = cases.tune_single(&starts, step.limits);
    let filter = PidFilter::from_gains(gains[0], gains[1], gains[2], step.sample_time);
    let measures = cases.measures(&[filter], &single_pid(step.limits)).ok_or("the tuned single PID cannot be built")?;
    Ok(TunedPid { gains, cost, measures })
}

/// The single PID, tuned in closed loop with the multiple model on the same scenarios as
/// the multiple-model controller ([`tune_single_pid`]).
pub fn pid_config(design: &Design) -> Result<ControllerConfig, String> {
    let step = StepSpec::HEATER;
    let pid = design.single_pid()?;
    Ok(ControllerConfig {
        source: format!(
            "Tuned by `cargo xtask package`: first on the single ARMAX models identified on the heating plant (refined and least squares) at u = {}, v = {} V, then {} (from each, the better kept). {}.",
            NOMINAL[0], NOMINAL[1], describe_tuning(&LoopSpec::HEATER, pid.cost), describe_gains(&pid.gains)
        ),
        u_min: step.limits[0],
        u_max: step.limits[1],
        u_start: 0.0,
        sigma_u: 0.0,
        sigma_v: 0.0,
        blending: Blending::Outputs,
        scheduling: Scheduling::PreviousOutput,
        feedforward: false,
        feedforward_gain: 1.0,
        setpoint_feedforward_gain: 0.0,
        steady_state: SteadyStateMap::default(),
        controllers: vec![tuned_local("PID".to_owned(), NOMINAL, pid.gains)],
    })
}

/// The multiple-model controller: four local PIDs on the paper's regimes
/// ([`controller_validity`]); every one starts from the single PID's gains (so the search
/// starts where the single PID ends), then all four are tuned together in closed loop with
/// the multiple model, in the shipped blending, scheduling and feedforward, with the
/// steady-state map fitted to the same model, on the same cost as the single PID plus the
/// penalties against the single PID's runs on the same cases ([`AgainstReference`]). (A
/// start from a design of each local PID on its local model of local learning ended at a
/// higher cost than the single PID's.)
pub fn multiple_controller_config(design: &Design) -> Result<ControllerConfig, String> {
    let step = StepSpec::HEATER;
    let model = plant_model(&design.identification)?;
    let (map, map_error) = model.fit_steady_state_map(step.limits)?;
    let validity = controller_validity();
    let pid = design.single_pid()?;
    let spec = LoopSpec::HEATER;
    let schedule = Schedule { scheduling: SCHEDULING, map, feedforward: FEEDFORWARD, feedforward_gain: FEEDFORWARD_GAIN, setpoint_feedforward_gain: SETPOINT_FEEDFORWARD_GAIN };
    let cases = TuningCases::new(&model, &tuning_scenarios(), &spec);
    let (gains, cost) = cases.tune(&vec![pid.gains; validity.len()], &blended(step.limits, validity.clone(), BLENDING, schedule), Some(&pid.measures));
    let details: Vec<String> = gains.iter().enumerate().map(|(i, g)| format!("D{}: {}", i + 1, describe_gains(g))).collect();
    Ok(ControllerConfig {
        source: format!(
            "Tuned by `cargo xtask package`: every local PID from the single PID's gains, then {}; {}. \
             Blending {}, scheduling {}, feedforward {} (gain {}), setpoint feedforward gain {}; the paper's four regimes, sigma_u = {}, sigma_v = {}; steady-state map fitted to the multiple model (largest error {:.4} V). {}.",
            describe_tuning(&spec, cost), describe_against(&spec.against), BLENDING.name(), SCHEDULING.name(), FEEDFORWARD, FEEDFORWARD_GAIN, SETPOINT_FEEDFORWARD_GAIN, validity.sigma[0], validity.sigma[1], map_error, details.join("; ")
        ),
        u_min: step.limits[0],
        u_max: step.limits[1],
        u_start: 0.0,
        sigma_u: validity.sigma[0],
        sigma_v: validity.sigma[1],
        blending: BLENDING,
        scheduling: SCHEDULING,
        feedforward: FEEDFORWARD,
        feedforward_gain: FEEDFORWARD_GAIN,
        setpoint_feedforward_gain: SETPOINT_FEEDFORWARD_GAIN,
        steady_state: map,
        controllers: gains.iter().zip(&validity.centres).enumerate().map(|(i, (g, &c))| tuned_local(format!("D{}", i + 1), c, *g)).collect(),
    })
}

/// The MPC's settings, chosen on the judge's scenario (docs/control.md), around the
/// prediction model the NARMAX FMU ships. Its lower bound is a step past where that
/// model's rest output starts to rise with the heater voltage at every fan voltage
/// ([`mpc::floor`]).
pub fn mpc_config(design: &Design, root: &std::path::Path) -> Result<mpc::model::MpcConfig, String> {
    let model = narmax_config(&design.identification, root)?;
    let (locals, validity, _) = model.blend().map_err(|e| e.to_string())?;
    let u_min = mpc::floor::rising_floor(&locals, &validity, MPC_U_MAX, &MPC_FLOOR_FANS)
        .ok_or_else(|| format!("the identified set's rest output does not rise with the heater voltage anywhere below {MPC_U_MAX} V"))?;
    Ok(mpc::model::MpcConfig {
        source: format!(
            "The NARMAX FMU's identified set as the prediction model; u_min = {u_min:.2} V, one 0.05 V step past where its rest output starts to rise with u at every fan voltage of {MPC_FLOOR_FANS:?} V; \
             horizon, blocks, move weight and disturbance filter chosen on the judge's scenario at fan 3.8 V (`cargo run --release -p closed-loop --bin judge`, docs/control.md)"
        ),
        u_min,
        u_max: MPC_U_MAX,
        horizon: MPC_HORIZON,
        moves: MPC_MOVES,
        move_weight: MPC_MOVE_WEIGHT,
        rate_limit: 0.0,
        disturbance_time_constant: MPC_DISTURBANCE_TIME_CONSTANT,
        observer_gain: MPC_OBSERVER_GAIN,
        max_iterations: 100,
        model,
    })
}

/// The MPC's shipped heater bound (V), horizon (samples), blocks, move weight and
/// disturbance filter (s), and the fan voltages its lower bound is checked at (V).
pub const MPC_U_MAX: f64 = 2.0;
pub const MPC_HORIZON: i32 = 400;
pub const MPC_MOVES: i32 = 8;
pub const MPC_MOVE_WEIGHT: f64 = 1.0;
pub const MPC_DISTURBANCE_TIME_CONSTANT: f64 = 1.0;
pub const MPC_OBSERVER_GAIN: f64 = 0.0;
pub const MPC_FLOOR_FANS: [f64; 5] = [3.0, 3.5, 4.0, 4.5, 5.0];
