//! The `MpcController` FMU's model: [`crate::law::Mpc`] on a NARMAX parameter set, with
//! the same inputs as the multiple-model controller (`r`, `y`, `v`) and output `u`, so
//! that it drops into the same loops.
//!
//! The prediction model is the set in `resources/parameters.json` (`model`: the NARMAX
//! plant's set, identified by the same pipeline), or the NARMAX parameter file that
//! `model_file` names (a file in `resources/` or an absolute path; a commissioned set drops
//! in as it is). `parameter_file` names a whole MpcController set instead (a commissioned
//! `MpcController.fmu`'s `resources/parameters.json`, say), which replaces every parameter
//! but `u_start` at initialisation and brings its own prediction model, as the other
//! controllers' `parameter_file` does. The decision for a sample is computed when its outputs are read (`u`
//! depends on all three inputs within the step) and committed when the step passes the
//! sample. Outputs besides `u`: the predicted `y` at the horizon's end, the interior-point
//! iterations of the sample's program (0: its unconstrained minimiser was feasible), the
//! count of samples whose program failed (each also a warning), and `solve_time`, the
//! wall-clock seconds of the decision, the only output that is not a function of the
//! inputs and parameters alone.

use std::path::{Path, PathBuf};
use std::time::Instant;

use fmu_runtime::{
    Model, ModelInfo, ModelResult, SampleClock, StateError, StateReader, StateWriter, StepOutcome,
    Values, Variable,
};
use serde::{Deserialize, Serialize};
use thermo_models::narmax_plant::{NarmaxConfig, NarmaxError};
use thermo_models::parameter_set::{self, ParameterError};
use thermo_models::SAMPLE_TIME;

use crate::blocking::{Blocking, BlockingError};
use crate::law::{Decision, Mpc, Settings};

/// `resources/parameters.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MpcConfig {
    /// Where the settings and the model come from (shown in the FMU's documentation).
    pub source: String,
    pub u_min: f64,
    pub u_max: f64,
    /// Samples predicted.
    pub horizon: i32,
    /// Blocks of held heater voltage in the horizon ([`Blocking::doubling`]).
    pub moves: i32,
    pub move_weight: f64,
    /// V/s; 0: none.
    #[serde(default)]
    pub rate_limit: f64,
    /// s; 0: none.
    #[serde(default)]
    pub disturbance_time_constant: f64,
    /// In [0, 1]; 0: a parallel model.
    #[serde(default)]
    pub observer_gain: f64,
    pub max_iterations: i32,
    /// The prediction model: a NARMAX plant's parameter set.
    pub model: NarmaxConfig,
}

mod vr {
    // Reals
    pub const R: u32 = 0;
    pub const Y: u32 = 1;
    pub const V: u32 = 2;
    pub const U: u32 = 3;
    pub const SOLVE_TIME: u32 = 4;
    pub const Y_END: u32 = 5;
    pub const U_MIN: u32 = 6;
    pub const U_MAX: u32 = 7;
    pub const U_START: u32 = 8;
    pub const MOVE_WEIGHT: u32 = 9;
    pub const RATE_LIMIT: u32 = 10;
    pub const DISTURBANCE_TIME_CONSTANT: u32 = 11;
    pub const OBSERVER_GAIN: u32 = 12;
    // Integers
    pub const HORIZON: u32 = 0;
    pub const MOVES: u32 = 1;
    pub const MAX_ITERATIONS: u32 = 2;
    pub const ITERATIONS: u32 = 3;
    pub const FAILURES: u32 = 4;
    // Strings
    pub const MODEL_FILE: u32 = 0;
    pub const PARAMETER_FILE: u32 = 1;
}

/// The default of `u_start` (V): mid-range, where the model rests near 29 degC at v = 4 V.
pub const U_START: f64 = 1.0;

/// The most interior-point iterations a sample may be given.
pub const MAX_ITERATIONS: i32 = 1000;

/// A setting or model that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum MpcError {
    #[error(transparent)]
    Blocking(#[from] BlockingError),
    #[error(transparent)]
    Model(NarmaxError),
    #[error("the prediction model's local model {index} ({name}) is unstable (pole {pole}, modulus {modulus:.4}): the MPC predicts with stable local models only")]
    Unstable {
        index: usize,
        name: String,
        pole: String,
        modulus: f64,
    },
    #[error(transparent)]
    Parameter(#[from] ParameterError),
    #[error("{name} = {value}: {reason}")]
    Setting {
        name: &'static str,
        value: f64,
        reason: &'static str,
    },
    #[error("u_start = {u_start}, v = {v}: the prediction model has no equilibrium there")]
    NoEquilibrium { u_start: f64, v: f64 },
    #[error("parameter_file {parameter_file} and model_file {model_file} are both set: the parameter file brings its own prediction model; set one of them")]
    BothFiles {
        parameter_file: String,
        model_file: String,
    },
}

#[derive(Debug)]
pub struct MpcController {
    shipped: NarmaxConfig,
    resources: PathBuf,
    law: Mpc,
    clock: SampleClock<3>,
    /// The decision for the current state and the inputs it names, once computed.
    decided: Option<Decision>,
    warnings: Vec<String>,
}

fn setting(
    values: &Values,
    vr: u32,
    name: &'static str,
    valid: fn(f64) -> bool,
    reason: &'static str,
) -> Result<f64, MpcError> {
    let value = values.real(vr);
    if value.is_finite() && valid(value) {
        Ok(value)
    } else {
        Err(MpcError::Setting {
            name,
            value,
            reason,
        })
    }
}

/// Replaces every parameter but `u_start` with the set `parameter_file` names, if it names one.
fn load_parameter_file(resources: &Path, values: &mut Values) -> Result<(), MpcError> {
    let Some((set, path)) =
        parameter_set::read::<MpcConfig>(resources, values.string(vr::PARAMETER_FILE))?
    else {
        return Ok(());
    };
    let model_file = values.string(vr::MODEL_FILE);
    if !model_file.is_empty() {
        return Err(MpcError::BothFiles {
            parameter_file: path,
            model_file: model_file.to_owned(),
        });
    }
    for (vr, value) in [
        (vr::U_MIN, set.u_min),
        (vr::U_MAX, set.u_max),
        (vr::MOVE_WEIGHT, set.move_weight),
        (vr::RATE_LIMIT, set.rate_limit),
        (vr::DISTURBANCE_TIME_CONSTANT, set.disturbance_time_constant),
        (vr::OBSERVER_GAIN, set.observer_gain),
    ] {
        values.set_real(vr, value);
    }
    for (vr, value) in [
        (vr::HORIZON, set.horizon),
        (vr::MOVES, set.moves),
        (vr::MAX_ITERATIONS, set.max_iterations),
    ] {
        values.integers[vr as usize] = value;
    }
    Ok(())
}

/// The law the values describe, at rest under `u_start` and the fan voltage `v`: on the
/// model of the set `parameter_file` names, or the set `model_file` names (in
/// `resources`), or on `shipped`.
fn law(shipped: &NarmaxConfig, resources: &Path, values: &Values) -> Result<Mpc, MpcError> {
    let u_min = setting(
        values,
        vr::U_MIN,
        "u_min",
        |u| u >= 0.0,
        "the heater's lower bound is a voltage of at least 0",
    )?;
    let u_max = values.real(vr::U_MAX);
    if !(u_max.is_finite() && u_max > u_min) {
        return Err(MpcError::Setting {
            name: "u_max",
            value: u_max,
            reason: "the heater's upper bound must be finite and above u_min",
        });
    }
    let u_start = values.real(vr::U_START);
    if !(0.0..=u_max).contains(&u_start) {
        return Err(MpcError::Setting {
            name: "u_start",
            value: u_start,
            reason: "the voltage held before the start lies within [0, u_max]",
        });
    }
    let move_weight = setting(
        values,
        vr::MOVE_WEIGHT,
        "move_weight",
        |w| w > 0.0,
        "the weight of the moves must be positive",
    )?;
    let rate = setting(
        values,
        vr::RATE_LIMIT,
        "rate_limit",
        |r| r >= 0.0,
        "a rate limit is at least 0 (0: none)",
    )?;
    let tau = setting(
        values,
        vr::DISTURBANCE_TIME_CONSTANT,
        "disturbance_time_constant",
        |t| t >= 0.0,
        "a time constant is at least 0 (0: no filter)",
    )?;
    let observer_gain = setting(
        values,
        vr::OBSERVER_GAIN,
        "observer_gain",
        |l| (0.0..=1.0).contains(&l),
        "the observer's gain lies in [0, 1]",
    )?;
    let max_iterations = values.integer(vr::MAX_ITERATIONS);
    if !(1..=MAX_ITERATIONS).contains(&max_iterations) {
        return Err(MpcError::Setting {
            name: "max_iterations",
            value: f64::from(max_iterations),
            reason: "from 1 to 1000 iterations of the solver",
        });
    }
    let blocking = Blocking::doubling(
        values.integer(vr::HORIZON).into(),
        values.integer(vr::MOVES).into(),
    )?;
    let whole = parameter_set::read::<MpcConfig>(resources, values.string(vr::PARAMETER_FILE))?;
    let loaded = parameter_set::read::<NarmaxConfig>(resources, values.string(vr::MODEL_FILE))?;
    let set = match (&whole, &loaded) {
        (Some((whole, _)), _) => &whole.model,
        (None, Some((set, _))) => set,
        (None, None) => shipped,
    };
    let (locals, validity, delays) = set.blend().map_err(|e| match e {
        NarmaxError::Unstable {
            index,
            name,
            pole,
            modulus,
        } => MpcError::Unstable {
            index,
            name,
            pole,
            modulus,
        },
        other => MpcError::Model(other),
    })?;
    let settings = Settings {
        bounds: [u_min, u_max],
        move_weight,
        rate: (rate > 0.0).then_some(rate * SAMPLE_TIME),
        disturbance_gain: SAMPLE_TIME / (SAMPLE_TIME + tau),
        observer_gain,
        max_iterations: max_iterations as u32,
    };
    let v = values.real(vr::V);
    Mpc::at_rest(
        (&locals, validity, delays),
        set.y_offset,
        blocking,
        settings,
        u_start,
        v,
    )
    .ok_or(MpcError::NoEquilibrium { u_start, v })
}

impl MpcController {
    /// The decision for `inputs` in the current state: the one computed already, if it
    /// was for these inputs; else a new one, with the seconds it took.
    fn decision(
        law: &Mpc,
        decided: &mut Option<Decision>,
        warnings: &mut Vec<String>,
        inputs: [f64; 3],
    ) -> (Decision, Option<f64>) {
        if let Some(decision) = decided.take().filter(|d| d.inputs == inputs) {
            return (decision, None);
        }
        let started = Instant::now();
        let decision = law.decide(inputs);
        let seconds = started.elapsed().as_secs_f64();
        if let Some(failure) = &decision.failure {
            warnings.push(format!(
                "the quadratic program of r = {}, y = {}, v = {} has no solution ({failure}): the last plan, shifted, applies (u = {}); {} such samples so far",
                inputs[0], inputs[1], inputs[2], decision.u, law.failures + 1
            ));
        }
        (decision, Some(seconds))
    }

    fn inputs(values: &Values) -> [f64; 3] {
        [values.real(vr::R), values.real(vr::Y), values.real(vr::V)]
    }
}

impl Model for MpcController {
    const INFO: ModelInfo = ModelInfo {
        model_name: "MpcController",
        model_identifier: "mpc_controller",
        description: "Model-predictive controller of the air heater on the identified multiple model: the NARMAX blend's prediction linearised along the last plan each sample, move blocking, 0 <= u_min <= u <= u_max and an optional rate limit, offset-free by an output disturbance, one quadratic program per sample (Clarabel); sample time 0.1 s",
        sample_time: SAMPLE_TIME,
        default_stop_time: 300.0,
        can_handle_variable_communication_step_size: true,
        single_instance: false,
    };

    type Config = MpcConfig;

    fn variables(config: &MpcConfig) -> Vec<Variable> {
        let inputs = [vr::R, vr::Y, vr::V];
        vec![
            Variable::real_input(vr::R, "r", "V", 1.0, "Setpoint, in the unit of y"),
            Variable::real_input(vr::Y, "y", "V", 1.0, "Measured temperature sensor voltage"),
            Variable::real_input(vr::V, "v", "V", 4.0, "Measured fan voltage (held over the horizon)").range(3.0, 5.0),
            Variable::real_output(vr::U, "u", "V", "Control signal (heater voltage), the first block of the sample's plan").depends_on(&inputs),
            Variable::real_output(vr::SOLVE_TIME, "solve_time", "s", "Wall-clock time of the sample's decision (linearisation and program)").depends_on(&inputs),
            Variable::real_output(vr::Y_END, "y_predicted", "V", "Predicted y at the horizon's last sample, with the disturbance").depends_on(&inputs),
            Variable::real_parameter(vr::U_MIN, "u_min", "V", config.u_min, "Lower bound of the heater voltage"),
            Variable::real_parameter(vr::U_MAX, "u_max", "V", config.u_max, "Upper bound of the heater voltage"),
            Variable::real_parameter(vr::U_START, "u_start", "V", U_START, "Heater voltage held before the start: the prediction model starts at rest there, at the fan voltage v of initialisation"),
            Variable::real_parameter(vr::MOVE_WEIGHT, "move_weight", "1", config.move_weight, "Weight of a squared move between blocks against one sample's squared error").min(0.0),
            Variable::real_parameter(vr::RATE_LIMIT, "rate_limit", "V/s", config.rate_limit, "Largest rate of change of u (0: none)").min(0.0),
            Variable::real_parameter(vr::DISTURBANCE_TIME_CONSTANT, "disturbance_time_constant", "s", config.disturbance_time_constant, "Time constant of the output disturbance's low-pass filter (0: none)").min(0.0),
            Variable::real_parameter(vr::OBSERVER_GAIN, "observer_gain", "1", config.observer_gain, "How much of each sample's innovation (y less the filtered disturbance and the model's output) the model's past output takes: 0 a parallel model, 1 the measurement less the disturbance; without a disturbance filter it does nothing; with one, the two share each error, and the share the model holds fades only with its slow pole (minutes: docs/control.md)").range(0.0, 1.0),
            Variable::integer_parameter(vr::HORIZON, "horizon", config.horizon, "Samples predicted").integer_range(1, crate::blocking::MAX_HORIZON as i32),
            Variable::integer_parameter(vr::MOVES, "moves", config.moves, "Blocks of held heater voltage over the horizon, 1, 2, 4, ... samples long, the last taking the rest").integer_range(1, crate::blocking::MAX_MOVES as i32),
            Variable::integer_parameter(vr::MAX_ITERATIONS, "max_iterations", config.max_iterations, "Most interior-point iterations per sample; a program not solved in them is a failure").integer_range(1, MAX_ITERATIONS),
            Variable::integer_output(vr::ITERATIONS, "iterations", "Interior-point iterations of the sample's program (0: its unconstrained minimiser met every constraint)"),
            Variable::integer_output(vr::FAILURES, "solver_failures", "Samples since initialisation whose program had no solution (the last plan, shifted, applied)"),
            Variable::string_parameter(vr::MODEL_FILE, "model_file", "", "The prediction model: a NarmaxPlant parameter file in resources/ or an absolute path; empty: the shipped identified set"),
            Variable::string_parameter(vr::PARAMETER_FILE, "parameter_file", "", "Replace every parameter but u_start at initialisation with this MpcController set, its prediction model included (a commissioned one, say): a file in resources/ or an absolute path; empty: the parameters as set (model_file must then be empty)"),
        ]
    }

    fn new(config: &MpcConfig, resources: &Path) -> ModelResult<Self> {
        let values = Values::from_starts(&Self::variables(config));
        Ok(MpcController {
            law: law(&config.model, resources, &values)?,
            shipped: config.model.clone(),
            resources: resources.to_owned(),
            clock: SampleClock::new(SAMPLE_TIME, 0.0),
            decided: None,
            warnings: Vec::new(),
        })
    }

    fn initialize(&mut self, start_time: f64, values: &mut Values) -> ModelResult<()> {
        load_parameter_file(&self.resources, values)?;
        self.law = law(&self.shipped, &self.resources, values)?;
        self.clock = SampleClock::new(SAMPLE_TIME, start_time);
        self.decided = None;
        Ok(())
    }

    fn calculate_outputs(&mut self, values: &mut Values) {
        let inputs = self.clock.inputs_in_force(Self::inputs(values));
        let (decision, seconds) =
            Self::decision(&self.law, &mut self.decided, &mut self.warnings, inputs);
        if let Some(seconds) = seconds {
            values.set_real(vr::SOLVE_TIME, seconds);
        }
        values.set_real(vr::U, decision.u);
        values.set_real(vr::Y_END, decision.y_end);
        values.integers[vr::ITERATIONS as usize] = decision.iterations as i32;
        values.integers[vr::FAILURES as usize] =
            i32::try_from(self.law.failures + u32::from(decision.failure.is_some()))
                .unwrap_or(i32::MAX);
        self.decided = Some(decision);
    }

    fn do_step(&mut self, time: f64, h: f64, values: &mut Values) -> ModelResult<StepOutcome> {
        let MpcController {
            law,
            clock,
            decided,
            warnings,
            ..
        } = self;
        clock.step(time + h, Self::inputs(values), |&sampled| {
            let (decision, _) = Self::decision(law, decided, warnings, sampled);
            law.commit(decision);
        });
        Ok(StepOutcome::Continue)
    }

    fn save_state(&self, writer: &mut StateWriter) {
        self.clock.save(writer);
        writer.put_f64s(&self.law.state());
    }

    /// The law is built again from the restored parameters (the state may come from before
    /// a reset and another setting), then takes the saved state; nothing changes unless
    /// all of it fits.
    fn restore_state(
        &mut self,
        reader: &mut StateReader,
        values: &Values,
    ) -> Result<(), StateError> {
        let mut clock = self.clock.clone();
        clock.restore(reader)?;
        let mut law = law(&self.shipped, &self.resources, values).map_err(|_| {
            StateError::Damaged("the MPC's restored parameters do not describe a law")
        })?;
        let state = reader.get_f64s(law.state().len())?;
        if !law.set_state(&state) {
            return Err(StateError::Damaged(
                "the MPC's state does not fit its model and horizon",
            ));
        }
        (self.clock, self.law, self.decided) = (clock, law, None);
        Ok(())
    }

    fn take_warnings(&mut self) -> Vec<String> {
        std::mem::take(&mut self.warnings)
    }
}
