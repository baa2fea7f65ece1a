//! The parameter sets that the identification pipeline produces from the heating plant:
//! the NARMAX plant's local models and the single ARMAX model. `cargo xtask package`
//! runs the pipeline (deterministic: fixed seeds), so the FMUs always ship what the
//! current code identifies; `cargo xtask identify` writes the same files with a report.

use identification::pipeline::{identify, Experiments, Identification, Setting};
use std::sync::OnceLock;

use design::simc::{FirstOrderDelay, Pi};
use design::two_degrees::{
    fit_reference, fit_to_logs, local_feedback, Log, ReferenceFit, ReferencePlant, FIT_FANS,
    FIT_STEPS, LOCAL_STEP,
};
use design::{controller_validity, PlantModel, StepSpec};
use multimodel::{Armax, Blending, PidFilter, Scheduling, SteadyStateMap};
use thermo_models::armax_plant::ArmaxConfig;
use thermo_models::controller::{ControllerConfig, LocalControllerConfig, ReferenceConfig};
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
    let config = fmu_runtime::parse_config::<thermo_models::HeatingPlant>(
        &text,
        &path.display().to_string(),
    )?;
    config
        .plant
        .check()
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(config.plant)
}

/// Runs the paper's identification on the heating plant with the given parameters.
pub fn identify_heating_plant(
    plant: thermal_physics::PlantParameters,
) -> Result<(Identification, Experiments), String> {
    let setting = Setting::paper(plant);
    let experiments = Experiments::generate(&setting).map_err(|e| format!("heating plant: {e}"))?;
    let identification = identify(&setting, &experiments).map_err(|e| e.to_string())?;
    Ok((identification, experiments))
}

fn padded(x: &[f64], length: usize) -> Vec<f64> {
    x.iter()
        .copied()
        .chain(std::iter::repeat(0.0))
        .take(length.max(x.len()))
        .collect()
}

/// What the shipped sets are identified on: the heating plant as HeatingPlant.fmu ships it.
pub const FACTORY_ORIGIN: &str = "the heating plant (resources of HeatingPlant.fmu, 0.005 V sensor noise) by `cargo xtask package`";

/// The NARMAX plant's parameter file: the multiple model the selection data chose, on the
/// data of `origin` (what the source text names).
pub fn narmax_config(
    identification: &Identification,
    origin: &str,
    root: &std::path::Path,
) -> Result<NarmaxConfig, String> {
    let path = root.join(PAPER_NARMAX);
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let paper = fmu_runtime::parse_config::<thermo_models::NarmaxPlant>(&text, PAPER_NARMAX)?;
    let shipped = identification.shipped_model().map_err(|e| e.to_string())?;
    let (method, validity) = (&shipped.method, &shipped.validity);
    let longest = |f: fn(&LocalModelConfig) -> usize| paper.models.iter().map(f).max().unwrap_or(0);
    let (na, nbu, nbv) = (
        longest(|m| m.a.len()),
        longest(|m| m.b_u.len()),
        longest(|m| m.b_v.len()),
    );
    let [sigma_u, sigma_v] = validity.sigma;
    if shipped.locals.len() < paper.models.len() {
        return Err(format!("the identified set has {} local models, fewer than {PAPER_NARMAX} ({}): the FMU's interface could not select it", shipped.locals.len(), paper.models.len()));
    }
    let o = shipped.orders;
    Ok(NarmaxConfig {
        source: format!(
            "Identified on {origin}: \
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

/// The operating point the single PID is designed at: mid-range heater, nominal fan.
pub const NOMINAL: [f64; 2] = [1.0, 4.0];

/// The controllers' shipped form (docs/control.md): two degrees of freedom, a reference
/// model on the steady-state map fitted to the identified multiple model, with feedback
/// PIs by SIMC on that model; the multiple model's local gains blended on one shared
/// integral (bumpless), weighted at the setpoint through the map, `(u_ss(r(k), v(k)), v(k))`.
pub const BLENDING: Blending = Blending::Gains;
pub const SCHEDULING: Scheduling = Scheduling::Setpoint;
/// `T_r` as a share of the fitted sensor time: the sensor smooths whatever corner of the
/// model's temperature a faster law would sharpen, so a rig with a faster sensor gets a
/// faster law. On the heating plant (sensor 1.9 s fitted) the multiple model settled at
/// 1.21, 1.14 and 1.13 times the bound on average with `T_r` = 2, 1 and 0.5 s, no
/// overshoot in any: below about the sensor's half the gain is a hundredth of the bound,
/// and a slower law keeps more margin on a rig the fit got wrong. At least one sample
/// ([`multimodel::MIN_RESPONSE_TIME`]).
pub const RESPONSE_SHARE: f64 = 0.5;
/// SIMC's closed-loop time constant for the feedback (s). The feedback closes only the
/// plant's departure from the reference model, so it need not be tight; with `tau_c =
/// theta` (1.6 s on the identified model) the single PID's gain at u = 1 V was 7, and its
/// heater moved 1.6 to 1.8 times as much as SIMC's under the rig's sensor noise. At 5 s
/// its proportional gain is about SIMC's (issue 19, item 2: noise sensitivity no higher).
pub const FEEDBACK_TIME: f64 = 5.0;

/// The identified multiple model that the controllers are designed on: the set the NARMAX
/// FMU ships.
pub fn plant_model(identification: &Identification) -> Result<PlantModel, String> {
    let shipped = identification.shipped_model().map_err(|e| e.to_string())?;
    Ok(PlantModel {
        locals: shipped.locals,
        validity: shipped.validity,
        delays: shipped.delays,
        y_offset: identification.y_offset,
    })
}

fn local(name: String, centre: [f64; 2], pi: &Pi) -> LocalControllerConfig {
    let (kp, ki, kd) = pi.gains();
    let filter = PidFilter::from_gains(kp, ki, kd, StepSpec::HEATER.sample_time);
    LocalControllerConfig {
        name,
        u_c: centre[0],
        v_c: centre[1],
        a: filter.a,
        b: filter.b,
    }
}

/// What both controllers are designed from: the identified multiple model, the
/// steady-state map fitted to it, and the reference model fitted to the rig's regime logs
/// (`log_count` of them), or to the model's steps where there are none.
#[derive(Debug, Clone)]
struct ReferenceDesign {
    model: PlantModel,
    map: SteadyStateMap,
    map_error: f64,
    fit: ReferenceFit,
    log_count: usize,
}

impl ReferenceDesign {
    fn config(&self) -> ReferenceConfig {
        let t = StepSpec::HEATER.sample_time;
        ReferenceConfig {
            response_time: self.response_time(),
            heat_storage: self.fit.heat_storage,
            sensor_time: self.fit.sensor_time,
            delay: self.fit.delay as f64 * t,
        }
    }

    fn response_time(&self) -> f64 {
        (RESPONSE_SHARE * self.fit.sensor_time)
            .max(multimodel::MIN_RESPONSE_TIME * StepSpec::HEATER.sample_time)
    }

    fn describe(&self) -> String {
        let f = &self.fit;
        let fitted_to = match self.log_count {
            0 => format!("that model's heater steps {FIT_STEPS:?} V at fans {FIT_FANS:?} V (their shapes, rms error {:.4} of each step)", f.rms_error),
            logs => format!("the {logs} regime experiments' logs (each with the heating bias that fits it best, rms error {:.4} of each log's standard deviation)", f.rms_error),
        };
        format!(
            "two degrees of freedom: a reference model on the steady-state map fitted to the identified multiple model (the NARMAX FMU's set; largest error {:.4} V), \
             its heat storage {:.2} V s, sensor time {:.2} s and delay {:.1} s fitted to {fitted_to}, \
             response time {:.2} s ({RESPONSE_SHARE} of the sensor time); feedback on y_reference - y by SIMC (tau_c = {FEEDBACK_TIME} s) on a first-order-plus-delay fit of the model's step of +-{LOCAL_STEP} V at each controller's centre",
            self.map_error,
            f.heat_storage,
            f.sensor_time,
            f.delay as f64 * StepSpec::HEATER.sample_time,
            self.response_time(),
        )
    }
}

/// What the controllers' parameter files are made from: the multiple model (as the NARMAX
/// FMU takes it, and as the design simulates it), the identified single model when there
/// was an identification, and the reference design on the multiple model, once, when the
/// first of the controller files that need it is made.
pub struct Design {
    pub narmax: NarmaxConfig,
    pub model: PlantModel,
    pub single: Option<ArmaxConfig>,
    /// What the model's data came from, for the parameter files' source texts.
    pub origin: String,
    /// The rig's own logs (the regime experiments) that the reference model is fitted to;
    /// none for a model identified elsewhere, whose own steps it is fitted to then.
    logs: Vec<identification::Experiment>,
    reference: OnceLock<Result<ReferenceDesign, String>>,
}

impl Design {
    /// On an identification of data from `origin`, with the regime experiments `logs` of
    /// that data.
    pub fn identified(
        identification: &Identification,
        logs: &[identification::Experiment],
        origin: &str,
        root: &std::path::Path,
    ) -> Result<Self, String> {
        Ok(Design {
            narmax: narmax_config(identification, origin, root)?,
            model: plant_model(identification)?,
            single: Some(single_config(identification)),
            origin: origin.to_owned(),
            logs: logs.to_vec(),
            reference: OnceLock::new(),
        })
    }

    /// On a multiple model identified elsewhere, given as a NARMAX parameter file.
    pub fn from_model(narmax: NarmaxConfig, origin: &str) -> Result<Self, String> {
        let (locals, validity, delays) = narmax
            .blend()
            .map_err(|e| format!("the multiple model of {origin}: {e}"))?;
        let model = PlantModel {
            locals,
            validity,
            delays,
            y_offset: narmax.y_offset,
        };
        Ok(Design {
            narmax,
            model,
            single: None,
            origin: origin.to_owned(),
            logs: vec![],
            reference: OnceLock::new(),
        })
    }

    /// The lowest and highest output the identified model rests at under a heater voltage
    /// of 0 to [`MPC_U_MAX`] (every 0.05 V) at fan voltage `fan` (V): the range the judge's
    /// setpoints are fractions of. Not simply its rest under the two bounds: below about
    /// 0.2 V, where the experiments rarely go, an identified blend's rest output may fall
    /// as the heater rises ([`mpc::floor`]).
    pub fn rest_range(&self, fan: f64) -> Result<[f64; 2], String> {
        let steps = (MPC_U_MAX / 0.05).round() as usize;
        (0..=steps).try_fold([f64::INFINITY, f64::NEG_INFINITY], |[low, high], i| {
            let u = MPC_U_MAX * i as f64 / steps as f64;
            let y = self.model.steady_state(u, fan).ok_or_else(|| {
                format!("the identified model has no rest output at u = {u} V, fan {fan} V")
            })?;
            Ok([low.min(y), high.max(y)])
        })
    }

    fn reference(&self) -> Result<&ReferenceDesign, String> {
        self.reference
            .get_or_init(|| {
                let model = self.model.clone();
                let (map, map_error) = model.fit_steady_state_map(StepSpec::HEATER.limits)?;
                let t = StepSpec::HEATER.sample_time;
                let on_the_model = fit_reference(&model, &map, t);
                let logs: Vec<Log> = self
                    .logs
                    .iter()
                    .map(|log| Log {
                        u: &log.u,
                        v: &log.v,
                        y: &log.y,
                    })
                    .collect();
                let fit = if logs.is_empty() {
                    on_the_model
                } else {
                    fit_to_logs(&logs, &map, t, &on_the_model)
                };
                Ok(ReferenceDesign {
                    model,
                    map,
                    map_error,
                    fit,
                    log_count: logs.len(),
                })
            })
            .as_ref()
            .map_err(Clone::clone)
    }
}

fn describe_pi((pi, fit): &(Pi, FirstOrderDelay)) -> String {
    format!(
        "Kp = {:.4}, Ti = {:.2} s (fit K = {:.3}, tau = {:.2} s, theta = {:.2} s)",
        pi.kc, pi.ti, fit.gain, fit.time_constant, fit.delay
    )
}

/// A controller of the two-degree-of-freedom form on `reference`, with the heater's limits,
/// at rest at 0 V, the static feedforwards off.
fn two_degrees(
    reference: &ReferenceDesign,
    source: String,
    [sigma_u, sigma_v]: [f64; 2],
    blending: Blending,
    scheduling: Scheduling,
    controllers: Vec<LocalControllerConfig>,
) -> ControllerConfig {
    let [u_min, u_max] = StepSpec::HEATER.limits;
    ControllerConfig {
        source,
        u_min,
        u_max,
        u_start: 0.0,
        sigma_u,
        sigma_v,
        blending,
        scheduling,
        feedforward: false,
        feedforward_gain: 1.0,
        setpoint_feedforward_gain: 0.0,
        steady_state: reference.map,
        fan: NOMINAL[1],
        reference: Some(reference.config()),
        controllers,
    }
}

/// The single PID: the reference model at the nominal fan voltage (it has no fan input),
/// and one feedback PI designed at [`NOMINAL`].
pub fn pid_config(design: &Design) -> Result<ControllerConfig, String> {
    let reference = design.reference()?;
    let pi = local_feedback(
        &reference.model,
        NOMINAL,
        FEEDBACK_TIME,
        StepSpec::HEATER.sample_time,
    );
    let source = format!("Designed on the model identified on {}: {}, at u = {} V, v = {} V, the fan voltage it assumes. {}.", design.origin, reference.describe(), NOMINAL[0], NOMINAL[1], describe_pi(&pi));
    Ok(two_degrees(
        reference,
        source,
        [0.0, 0.0],
        Blending::Outputs,
        Scheduling::PreviousOutput,
        vec![local("PID".to_owned(), NOMINAL, &pi.0)],
    ))
}

/// The multiple-model controller: four local feedback PIs on the paper's regimes
/// ([`controller_validity`]), each by SIMC on the identified model at its centre, blended
/// at the setpoint; the reference model on the map at the measured fan voltage.
pub fn multiple_controller_config(design: &Design) -> Result<ControllerConfig, String> {
    let reference = design.reference()?;
    let validity = controller_validity();
    let pis: Vec<(Pi, FirstOrderDelay)> = validity
        .centres
        .iter()
        .map(|&c| {
            local_feedback(
                &reference.model,
                c,
                FEEDBACK_TIME,
                StepSpec::HEATER.sample_time,
            )
        })
        .collect();
    let details: Vec<String> = pis
        .iter()
        .enumerate()
        .map(|(i, pi)| format!("D{}: {}", i + 1, describe_pi(pi)))
        .collect();
    let source = format!(
        "Designed on the model identified on {}: {}. Blending {}, scheduling {}; the paper's four regimes, sigma_u = {}, sigma_v = {}. {}.",
        design.origin,
        reference.describe(),
        BLENDING.name(),
        SCHEDULING.name(),
        validity.sigma[0],
        validity.sigma[1],
        details.join("; ")
    );
    let controllers = pis
        .iter()
        .zip(&validity.centres)
        .enumerate()
        .map(|(i, ((pi, _), &c))| local(format!("D{}", i + 1), c, pi))
        .collect();
    Ok(two_degrees(
        reference,
        source,
        validity.sigma,
        BLENDING,
        SCHEDULING,
        controllers,
    ))
}

/// The MPC's settings around the prediction model the NARMAX FMU ships. Its horizon,
/// blocks and disturbance filter were chosen on the judge's scenario (docs/control.md). Its
/// lower bound is a step past where that model's rest output starts to rise with the
/// heater voltage, by at least [`mpc::floor::MIN_RISE_SHARE`] of its largest rise a step,
/// at every fan voltage ([`mpc::floor`]). Its move weight is chosen for the rig on the
/// reference model fitted to the rig's logs ([`mpc::weight`]).
pub fn mpc_config(design: &Design) -> Result<mpc::model::MpcConfig, String> {
    let model = design.narmax.clone();
    let (locals, validity, _) = model.blend().map_err(|e| e.to_string())?;
    let u_min = mpc::floor::rising_floor(&locals, &validity, MPC_U_MAX, &MPC_FLOOR_FANS)
        .ok_or_else(|| format!("the identified set's rest output does not rise with the heater voltage anywhere below {MPC_U_MAX} V"))?;
    let mut config = mpc::model::MpcConfig {
        source: String::new(),
        u_min,
        u_max: MPC_U_MAX,
        horizon: MPC_HORIZON,
        moves: MPC_MOVES,
        move_weight: mpc::weight::WEIGHTS[0],
        rate_limit: 0.0,
        disturbance_time_constant: MPC_DISTURBANCE_TIME_CONSTANT,
        observer_gain: MPC_OBSERVER_GAIN,
        max_iterations: 100,
        model,
    };
    let reference = design.reference()?;
    let fan = design::judge::FAN;
    let choice = mpc::weight::choose(
        &config,
        design.rest_range(fan)?,
        |y| {
            design
                .model
                .heater_voltage_at_rest(y, fan, [0.0, MPC_U_MAX])
        },
        &|at| {
            ReferencePlant::at_rest(
                &reference.fit,
                &reference.map,
                at,
                StepSpec::HEATER.sample_time,
            )
        },
    )?;
    config.move_weight = choice.move_weight;
    config.source = format!(
        "The multiple model identified on {} as the prediction model; u_min = {u_min:.2} V, one 0.05 V step past where its rest output starts to rise with u, each step by at least {:.0} % of its largest rise, at every fan voltage of {MPC_FLOOR_FANS:?} V; \
         horizon, blocks and disturbance filter chosen on the judge's scenario at fan {} V (`cargo run --release -p closed-loop --bin judge`, docs/control.md); {}",
        design.origin,
        100.0 * mpc::floor::MIN_RISE_SHARE,
        design::judge::FAN,
        choice.describe()
    );
    Ok(config)
}

/// The MPC's shipped heater bound (V), horizon (samples), blocks and disturbance filter
/// (s), and the fan voltages its lower bound is checked at (V).
pub const MPC_U_MAX: f64 = 2.0;
pub const MPC_HORIZON: i32 = 400;
pub const MPC_MOVES: i32 = 8;
pub const MPC_DISTURBANCE_TIME_CONSTANT: f64 = 1.0;
pub const MPC_OBSERVER_GAIN: f64 = 0.0;
pub const MPC_FLOOR_FANS: [f64; 5] = [3.0, 3.5, 4.0, 4.5, 5.0];
