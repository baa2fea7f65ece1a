//! The controller FMUs (seed paper, section 5): a single digital PID, and the
//! multiple-model controller of Fig. 9 that blends N local PIDs by the validity functions
//! of eq. 4.1, 4.2. Both are [`multimodel::ScheduledController`]; the single PID is the case
//! N = 1 without scheduling, blended in the outputs form.
//!
//! Inputs `r` (setpoint, V), `y` (measurement, V) and, for the multiple model, `v` (fan
//! voltage, V); outputs `u` (saturated into `[u_min, u_max]`), the feedback's error `e`
//! (`y_reference - y` with the reference model on, `r - y` with it off), the blended output
//! before saturation `u_unsaturated`, the reference `y_reference`, and the weights `w1..wN`.
//!
//! The multiple model's choices (Integer and Boolean parameters, see
//! [`multimodel::pid`] and [`multimodel::scheduling`]): `blending` 0 = outputs (the
//! paper's), 1 = increments (velocity form), 2 = gains; `scheduling` 0 = at `(u(k-1),
//! v(k))` (the paper's), 1 = at the measurement `(u_ss(y, v), v)`, 2 = at the setpoint
//! `(u_ss(r, v), v)`; `feedforward`, static from `v` through the steady-state map
//! `u_ss(y, v)^2 = ss_1 + ss_v v + ss_v2 v^2 + ss_y y + ss_yv y v`, and a static
//! feedforward from the setpoint through the same map, scaled by
//! `setpoint_feedforward_gain` (0: none).
//!
//! Parameters: `u_min`, `u_max`, `u_start` (the signal held before the start, where
//! every filter starts at rest); each local filter's `a0, a1, a2, b1, b2` (`d<i>_a0` ...
//! for the multiple model); the steady-state map `ss_1..ss_yv` and the reference model's
//! `reference_time`, `heat_storage`, `sensor_time`, `model_delay` (two degrees of freedom,
//! [`multimodel::reference`]; `reference_time` = 0 turns it off); for the multiple model
//! `sigma_u`, `sigma_v`, the centres `u_c<i>`, `v_c<i>` and the static feedforwards'
//! scales `feedforward_gain`, `setpoint_feedforward_gain`; for the single PID `fan` (the
//! fan voltage its reference model assumes) and `Kp`, `Ki`, `Kd`, used instead of the
//! filter coefficients when `use_gains` is set (mapped by the paper's formulas). Both take
//! `parameter_file`: a set in `resources/` (the multiple model's `paper.json` holds the
//! paper's D11, D12, D21, D22) or an absolute path, a commissioned set say, replacing every
//! parameter but `u_start` at initialisation.

use std::marker::PhantomData;
use std::path::{Path, PathBuf};

use crate::parameter_set::{self, ParameterError};

use fmu_runtime::{
    Model, ModelInfo, ModelResult, SampleClock, StateError, StateReader, StateWriter, StepOutcome,
    Values, Variable,
};
use multimodel::{
    pole_text, Blending, BlendingError, FilterState, PidFilter, ReferenceModel, ReferenceState,
    Schedule, ScheduledController, Scheduling, SharedState, SteadyStateMap, Validity,
    MIN_RESPONSE_TIME,
};
use serde::{Deserialize, Serialize};

use crate::SAMPLE_TIME;

/// One local controller of a parameter file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocalControllerConfig {
    /// A name for messages (the paper's D11 ... D22).
    pub name: String,
    /// The centre of its validity function (ignored by the single PID).
    #[serde(default)]
    pub u_c: f64,
    #[serde(default)]
    pub v_c: f64,
    /// `[a0, a1, a2]`, `[b1, b2]` of eq. 5.1.
    pub a: [f64; 3],
    pub b: [f64; 2],
}

/// `resources/parameters.json` of a controller FMU, and any file `parameter_file` names.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerConfig {
    /// Where the parameters come from (shown in the FMU's documentation).
    pub source: String,
    pub u_min: f64,
    pub u_max: f64,
    #[serde(default)]
    pub u_start: f64,
    /// Widths of the validity functions (the multiple-model controller only).
    #[serde(default)]
    pub sigma_u: f64,
    #[serde(default)]
    pub sigma_v: f64,
    /// How the local controllers are blended (the multiple-model controller only).
    #[serde(default)]
    pub blending: Blending,
    /// Where the weights are taken.
    #[serde(default)]
    pub scheduling: Scheduling,
    /// Static feedforward from the fan voltage through `steady_state`.
    #[serde(default)]
    pub feedforward: bool,
    /// The fan feedforward's scale (1: the map's change itself).
    #[serde(default = "unit_gain")]
    pub feedforward_gain: f64,
    /// The setpoint feedforward's scale (0, the default: none).
    #[serde(default)]
    pub setpoint_feedforward_gain: f64,
    /// The plant's steady-state map, for scheduling on y or r, for the feedforward and the
    /// reference model.
    #[serde(default)]
    pub steady_state: SteadyStateMap,
    /// The fan voltage the single PID's reference model assumes (it has no fan input).
    #[serde(default = "nominal_fan")]
    pub fan: f64,
    /// Two degrees of freedom: the reference model (absent: the error is r - y).
    #[serde(default)]
    pub reference: Option<ReferenceConfig>,
    pub controllers: Vec<LocalControllerConfig>,
}

/// The reference model of the two-degree-of-freedom form ([`multimodel::reference`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceConfig {
    /// `T_r` (s).
    pub response_time: f64,
    /// `K_h` (V s).
    pub heat_storage: f64,
    /// The sensor's time constant (s).
    pub sensor_time: f64,
    /// The transport delay (s, whole samples).
    pub delay: f64,
}

impl ReferenceConfig {
    /// The model at the sample time.
    pub fn model(&self) -> ReferenceModel {
        let delay = (self.delay / SAMPLE_TIME).round() as usize;
        ReferenceModel {
            response_time: self.response_time,
            heat_storage: self.heat_storage,
            sensor_time: self.sensor_time,
            delay,
        }
    }
}

fn unit_gain() -> f64 {
    1.0
}

fn nominal_fan() -> f64 {
    4.0
}

/// What tells the two controller FMUs apart.
pub trait ControllerKind: std::fmt::Debug + 'static {
    const INFO: ModelInfo;
    /// Whether it blends local controllers over an operating point.
    const SCHEDULED: bool;
}

#[derive(Debug)]
pub struct Single;

#[derive(Debug)]
pub struct Multiple;

impl ControllerKind for Single {
    const INFO: ModelInfo = ModelInfo {
        model_name: "PidController",
        model_identifier: "pid_controller",
        description: "Digital PID controller of eq. 5.1, D(z) = (a0 + a1 z^-1 + a2 z^-2) / (1 + b1 z^-1 + b2 z^-2), output saturated, unsaturated filter state, conditional-integration anti-windup; sample time 0.1 s",
        sample_time: SAMPLE_TIME,
        default_stop_time: 300.0,
        can_handle_variable_communication_step_size: true,
        single_instance: false,
    };
    const SCHEDULED: bool = false;
}

impl ControllerKind for Multiple {
    const INFO: ModelInfo = ModelInfo {
        model_name: "MultipleModelController",
        model_identifier: "multiple_model_controller",
        description: "Multiple-model controller (seed paper, Fig. 9): local digital PID controllers blended by Gaussian validity functions of the operating point (outputs, increments or gains blended; scheduled at u(k-1), at y or at r, with v), optional feedforward from v, then saturated; sample time 0.1 s",
        ..Single::INFO
    };
    const SCHEDULED: bool = true;
}

/// The single PID FMU.
pub type PidController = Controller<Single>;
/// The multiple-model controller FMU.
pub type MultipleModelController = Controller<Multiple>;

/// Value references, laid out for a kind and a number of local controllers.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Layout {
    scheduled: bool,
    locals: usize,
}

const R: u32 = 0;
const Y: u32 = 1;
/// Booleans: `use_gains` of the single PID, `feedforward` of the multiple model.
const USE_GAINS: u32 = 0;
const FEEDFORWARD: u32 = 0;
/// Integers (the multiple model).
const BLENDING: u32 = 0;
const SCHEDULING: u32 = 1;
/// Strings.
const PARAMETER_FILE: u32 = 0;

/// The reference model's parameters (two degrees of freedom), in value-reference order.
const REFERENCE_PARAMETERS: [(&str, &str, &str); 4] = [
    ("reference_time", "s", "Two degrees of freedom (0: off): the time constant with which the reference model asks its temperature to reach r when the heater is not at a bound; the feedback then acts on y_reference - y"),
    ("heat_storage", "V.s", "Reference model: heat stored per volt of output, in heating input u^2 (K_h dx/dt = u^2 - u_ss(x, v)^2)"),
    ("sensor_time", "s", "Reference model: time constant of the sensor"),
    ("model_delay", "s", "Reference model: transport delay from heater to sensor (whole samples)"),
];

/// The longest reference-model delay accepted (s): the model keeps one value per sample.
pub const MAX_MODEL_DELAY: f64 = 60.0;

/// The steady-state map's coefficients as parameters: `u_ss(y, v)^2 = ss_1 + ss_v v +
/// ss_v2 v^2 + ss_y y + ss_yv y v` (ss_1 is in V^2, a unit the runtime does not define: "1").
const MAP_TERMS: [(&str, &str); 5] = [
    ("ss_1", "1"),
    ("ss_v", "V"),
    ("ss_v2", "1"),
    ("ss_y", "V"),
    ("ss_yv", "1"),
];

impl Layout {
    fn v(&self) -> u32 {
        2
    }
    fn inputs(&self) -> u32 {
        if self.scheduled {
            3
        } else {
            2
        }
    }
    fn u(&self) -> u32 {
        self.inputs()
    }
    fn e(&self) -> u32 {
        self.inputs() + 1
    }
    fn unsaturated(&self) -> u32 {
        self.inputs() + 2
    }
    fn reference_output(&self) -> u32 {
        self.inputs() + 3
    }
    fn first_weight(&self) -> u32 {
        self.inputs() + 4
    }
    fn weights(&self) -> u32 {
        if self.scheduled {
            self.locals as u32
        } else {
            0
        }
    }
    /// `u_min, u_max, u_start`, then `sigma_u, sigma_v` when scheduled, the map's
    /// `ss_1..ss_yv`, then `feedforward_gain, setpoint_feedforward_gain` when scheduled or
    /// `fan` for the single PID, the reference model's four, then per local
    /// `[u_c, v_c,] a0, a1, a2, b1, b2`, then `Kp, Ki, Kd` for the single PID.
    fn first_parameter(&self) -> u32 {
        self.first_weight() + self.weights()
    }

    /// `(name, unit, description)` of every Real parameter, in value-reference order.
    fn parameters(&self) -> Vec<(String, &'static str, String)> {
        let mut list = vec![
            (
                "u_min".to_owned(),
                "V",
                "Lower limit of the output u".to_owned(),
            ),
            (
                "u_max".to_owned(),
                "V",
                "Upper limit of the output u".to_owned(),
            ),
            (
                "u_start".to_owned(),
                "V",
                "Signal held before the start: every filter starts at rest there".to_owned(),
            ),
        ];
        if self.scheduled {
            list.push((
                "sigma_u".to_owned(),
                "V",
                "Width of the validity functions along u(k-1)".to_owned(),
            ));
            list.push((
                "sigma_v".to_owned(),
                "V",
                "Width of the validity functions along v(k)".to_owned(),
            ));
        }
        for (i, (name, unit)) in MAP_TERMS.into_iter().enumerate() {
            let term = ["1", "v", "v^2", "y", "y v"][i];
            list.push((
                name.to_owned(),
                unit,
                format!("Steady-state map u_ss(y, v)^2: coefficient of {term}"),
            ));
        }
        if self.scheduled {
            list.push(("feedforward_gain".to_owned(), "1", "Scale of the static feedforward from v (ignored while reference_time > 0): each change of its level is the map's change times this".to_owned()));
            list.push(("setpoint_feedforward_gain".to_owned(), "1", "Scale of the static feedforward from r (0: none; ignored while reference_time > 0): each change of r adds the map's change of u_ss(r, v) times this".to_owned()));
        } else {
            list.push((
                "fan".to_owned(),
                "V",
                "The fan voltage the reference model assumes (this controller has no fan input)"
                    .to_owned(),
            ));
        }
        for (name, unit, description) in REFERENCE_PARAMETERS {
            list.push((name.to_owned(), unit, description.to_owned()));
        }
        for n in 1..=self.locals {
            let prefix = if self.scheduled {
                format!("d{n}_")
            } else {
                String::new()
            };
            let of = if self.scheduled {
                format!("local controller {n}")
            } else {
                "the controller".to_owned()
            };
            if self.scheduled {
                list.push((
                    format!("u_c{n}"),
                    "V",
                    format!("Centre of validity function {n} along u(k-1)"),
                ));
                list.push((
                    format!("v_c{n}"),
                    "V",
                    format!("Centre of validity function {n} along v(k)"),
                ));
            }
            for (name, meaning) in [
                ("a0", "numerator, z^0"),
                ("a1", "numerator, z^-1"),
                ("a2", "numerator, z^-2"),
                ("b1", "denominator, z^-1"),
                ("b2", "denominator, z^-2"),
            ] {
                list.push((
                    format!("{prefix}{name}"),
                    "1",
                    format!("Eq. 5.1 coefficient of {of}: {meaning}"),
                ));
            }
        }
        if !self.scheduled {
            list.push((
                "Kp".to_owned(),
                "1",
                "Proportional gain (used when use_gains is set)".to_owned(),
            ));
            list.push((
                "Ki".to_owned(),
                "1/s",
                "Integral gain (used when use_gains is set)".to_owned(),
            ));
            list.push((
                "Kd".to_owned(),
                "s",
                "Derivative gain (used when use_gains is set)".to_owned(),
            ));
        }
        list
    }

    fn sigma(&self) -> u32 {
        self.first_parameter() + 3
    }

    fn map(&self) -> u32 {
        self.first_parameter() + if self.scheduled { 5 } else { 3 }
    }

    /// `feedforward_gain` of the multiple model, `fan` of the single PID.
    fn feedforward_gain(&self) -> u32 {
        self.map() + MAP_TERMS.len() as u32
    }

    fn setpoint_feedforward_gain(&self) -> u32 {
        self.feedforward_gain() + 1
    }

    fn fan(&self) -> u32 {
        self.feedforward_gain()
    }

    fn reference(&self) -> u32 {
        self.feedforward_gain() + if self.scheduled { 2 } else { 1 }
    }

    /// The first value reference of local `i`'s parameters.
    fn local_start(&self, i: usize) -> u32 {
        let per_local = if self.scheduled { 7 } else { 5 };
        self.reference() + REFERENCE_PARAMETERS.len() as u32 + (i * per_local) as u32
    }

    fn gains(&self) -> u32 {
        self.local_start(self.locals)
    }

    fn real_count(&self) -> usize {
        (self.first_parameter() as usize) + self.parameters().len()
    }

    /// An empty store with room for every value.
    fn store(&self) -> Values {
        Values {
            reals: vec![0.0; self.real_count()],
            integers: vec![0; 2],
            booleans: vec![false],
            ..Values::default()
        }
    }

    /// Writes a parameter set into the values.
    fn write(&self, config: &ControllerConfig, values: &mut Values) {
        let p = self.first_parameter();
        values.set_real(p, config.u_min);
        values.set_real(p + 1, config.u_max);
        values.set_real(p + 2, config.u_start);
        for (&c, vr) in config.steady_state.c.iter().zip(self.map()..) {
            values.set_real(vr, c);
        }
        let reference = config.reference.map_or([0.0; 4], |r| {
            [r.response_time, r.heat_storage, r.sensor_time, r.delay]
        });
        for (x, vr) in reference.into_iter().zip(self.reference()..) {
            values.set_real(vr, x);
        }
        if !self.scheduled {
            values.set_real(self.fan(), config.fan);
        }
        if self.scheduled {
            values.set_real(self.sigma(), config.sigma_u);
            values.set_real(self.sigma() + 1, config.sigma_v);
            values.set_real(self.feedforward_gain(), config.feedforward_gain);
            values.set_real(
                self.setpoint_feedforward_gain(),
                config.setpoint_feedforward_gain,
            );
            values.integers[BLENDING as usize] = Blending::ALL
                .iter()
                .position(|&b| b == config.blending)
                .unwrap_or(0) as i32;
            values.integers[SCHEDULING as usize] = Scheduling::ALL
                .iter()
                .position(|&s| s == config.scheduling)
                .unwrap_or(0) as i32;
            values.booleans[FEEDFORWARD as usize] = config.feedforward;
        }
        for (i, local) in config.controllers.iter().enumerate() {
            let centre = if self.scheduled {
                vec![local.u_c, local.v_c]
            } else {
                vec![]
            };
            let numbers = centre.into_iter().chain(local.a).chain(local.b);
            for (vr, x) in (self.local_start(i)..).zip(numbers) {
                values.set_real(vr, x);
            }
        }
        if !self.scheduled {
            if let Some(local) = config.controllers.first() {
                let (kp, ki, kd) = PidFilter {
                    a: local.a,
                    b: local.b,
                }
                .gains(SAMPLE_TIME);
                for (vr, x) in (self.gains()..).zip([kp, ki, kd]) {
                    values.set_real(vr, x);
                }
            }
        }
    }

    /// The steady-state map the values describe.
    fn steady_state(&self, values: &Values) -> SteadyStateMap {
        let mut map = SteadyStateMap::default();
        for (c, vr) in map.c.iter_mut().zip(self.map()..) {
            *c = values.real(vr);
        }
        map
    }

    /// The reference model the values describe (None: `reference_time` = 0).
    fn reference_model(&self, values: &Values) -> Option<ReferenceConfig> {
        let x = |k: u32| values.real(self.reference() + k);
        (x(0) != 0.0).then(|| ReferenceConfig {
            response_time: x(0),
            heat_storage: x(1),
            sensor_time: x(2),
            delay: x(3),
        })
    }

    /// The blending form, scheduling and feedforward the values choose (the single PID:
    /// outputs, previous output, none); an error names a choice out of range.
    fn choices(&self, values: &Values) -> Result<(Blending, Schedule), ControllerError> {
        let reference = self.reference_model(values).map(|r| r.model());
        if !self.scheduled {
            let schedule = Schedule {
                reference,
                ..Schedule::unscheduled(self.steady_state(values))
            };
            return Ok((Blending::Outputs, schedule));
        }
        fn choose<T: Copy>(
            name: &'static str,
            value: i32,
            all: &[T],
            names: fn(T) -> &'static str,
        ) -> Result<T, ControllerError> {
            usize::try_from(value)
                .ok()
                .and_then(|i| all.get(i).copied())
                .ok_or_else(|| ControllerError::Choice {
                    name,
                    value,
                    choices: all
                        .iter()
                        .enumerate()
                        .map(|(i, &c)| format!("{i} ({})", names(c)))
                        .collect::<Vec<_>>()
                        .join(", "),
                })
        }
        let blending = choose(
            "blending",
            values.integer(BLENDING),
            &Blending::ALL,
            Blending::name,
        )?;
        let scheduling = choose(
            "scheduling",
            values.integer(SCHEDULING),
            &Scheduling::ALL,
            Scheduling::name,
        )?;
        let schedule = Schedule {
            scheduling,
            map: self.steady_state(values),
            feedforward: values.boolean(FEEDFORWARD),
            feedforward_gain: values.real(self.feedforward_gain()),
            setpoint_feedforward_gain: values.real(self.setpoint_feedforward_gain()),
            reference,
        };
        Ok((blending, schedule))
    }

    /// The controller the values describe, at rest at `u_start` and the fan's start value.
    fn build(&self, values: &Values) -> Result<ScheduledController, ControllerError> {
        let p = self.first_parameter();
        let limits = [values.real(p), values.real(p + 1)];
        let mut filters = Vec::with_capacity(self.locals);
        let mut centres = Vec::with_capacity(self.locals);
        for i in 0..self.locals {
            let mut vr = self.local_start(i);
            if self.scheduled {
                centres.push([values.real(vr), values.real(vr + 1)]);
                vr += 2;
            } else {
                centres.push([0.0, 0.0]);
            }
            let x = |k: u32| values.real(vr + k);
            filters.push(PidFilter {
                a: [x(0), x(1), x(2)],
                b: [x(3), x(4)],
            });
        }
        if !self.scheduled && values.boolean(USE_GAINS) {
            let g = |k: u32| values.real(self.gains() + k);
            filters[0] = PidFilter::from_gains(g(0), g(1), g(2), SAMPLE_TIME);
        }
        // Checked like the local models: an unstable filter would run away (to u = NaN
        // once its past overflows) whatever the plant does.
        for (i, filter) in filters.iter().enumerate() {
            if let Some(pole) = filter.unstable_pole() {
                return Err(ControllerError::Unstable {
                    local: i + 1,
                    b: filter.b,
                    pole: pole_text(&pole),
                    modulus: pole.norm(),
                }
                .into());
            }
        }
        let sigma = if self.scheduled {
            [values.real(self.sigma()), values.real(self.sigma() + 1)]
        } else {
            [1.0, 1.0]
        };
        let (blending, schedule) = self.choices(values)?;
        let v_start = if self.scheduled {
            values.real(self.v())
        } else {
            values.real(self.fan())
        };
        let start = [values.real(p + 2), v_start];
        Ok(ScheduledController::new(
            filters,
            limits,
            blending,
            Validity { centres, sigma },
            schedule,
            start,
            SAMPLE_TIME,
        )?)
    }
}

/// Error found at initialisation.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    #[error("u_min = {u_min} must be below u_max = {u_max}")]
    Limits { u_min: f64, u_max: f64 },
    #[error(transparent)]
    Parameter(#[from] ParameterError),
    #[error("parameter file {origin} has {found} local controllers, this FMU's interface has {expected}")]
    Count {
        origin: String,
        found: usize,
        expected: usize,
    },
    #[error("the parameter file has no local controller")]
    NoControllers,
    #[error("a single PID has exactly one controller in its parameter file, not {0}")]
    NotSingle(usize),
    #[error("{name} = {value} is not one of {choices}")]
    Choice {
        name: &'static str,
        value: i32,
        choices: String,
    },
    #[error(transparent)]
    Blending(#[from] BlendingError),
    #[error("local controller {local} is unstable: its denominator 1 + b1 z^-1 + b2 z^-2 with [b1, b2] = {b:?} has the pole {pole} of modulus {modulus:.4} (only one pole at z = 1, the integrator, may lie on the unit circle, and none outside it)")]
    Unstable {
        local: usize,
        b: [f64; 2],
        pole: String,
        modulus: f64,
    },
    #[error("scheduling = {scheduling}, feedforward, setpoint_feedforward_gain > 0 and reference_time > 0 need a steady-state map u_ss(y, v) that rises with y (ss_y + ss_yv v > 0); at v = {v} V it does not")]
    Map { scheduling: &'static str, v: f64 },
    #[error("{name} = {value}: {reason}")]
    Reference {
        name: &'static str,
        value: f64,
        reason: &'static str,
    },
}

/// The reference model's settings when it is on: a positive response time and heat
/// storage, a sensor time not negative, a delay in `[0, MAX_MODEL_DELAY]`.
fn check_reference(r: &ReferenceConfig) -> Result<(), ControllerError> {
    let refuse = |name, value, reason| {
        Err(ControllerError::Reference {
            name,
            value,
            reason,
        })
    };
    if r.response_time < MIN_RESPONSE_TIME * SAMPLE_TIME {
        return refuse("reference_time", r.response_time, "must be at least one sample, 0.1 s (0 turns the reference model off): held over a sample, a faster law carries the model past the setpoint");
    }
    if r.heat_storage <= 0.0 {
        return refuse(
            "heat_storage",
            r.heat_storage,
            "must be positive when reference_time > 0",
        );
    }
    if r.sensor_time < 0.0 {
        return refuse("sensor_time", r.sensor_time, "must not be negative");
    }
    if !(0.0..=MAX_MODEL_DELAY).contains(&r.delay) {
        return refuse("model_delay", r.delay, "must be in [0, 60] s");
    }
    Ok(())
}

#[derive(Debug)]
pub struct Controller<K: ControllerKind> {
    kind: PhantomData<K>,
    layout: Layout,
    resources: PathBuf,
    scheduled: ScheduledController,
    clock: SampleClock<3>,
}

impl<K: ControllerKind> Controller<K> {
    fn inputs(&self, values: &Values) -> [f64; 3] {
        let v = if K::SCHEDULED {
            values.real(self.layout.v())
        } else {
            values.real(self.layout.fan())
        };
        [values.real(R), values.real(Y), v]
    }

    fn load_parameter_file(&self, values: &mut Values) -> Result<(), ControllerError> {
        let Some((config, path)) = parameter_set::read::<ControllerConfig>(
            &self.resources,
            values.string(PARAMETER_FILE),
        )?
        else {
            return Ok(());
        };
        if config.controllers.len() != self.layout.locals {
            return Err(ControllerError::Count {
                origin: path,
                found: config.controllers.len(),
                expected: self.layout.locals,
            });
        }
        // u_start is where the loop starts, the master's to say: the set keeps it.
        let u_start = self.layout.first_parameter() + 2;
        let held = values.real(u_start);
        self.layout.write(&config, values);
        values.set_real(u_start, held);
        Ok(())
    }

    fn check(&self, values: &Values) -> Result<(), ControllerError> {
        let names = self.layout.parameters();
        parameter_set::check(
            values,
            self.layout.first_parameter(),
            names.iter().map(|(name, _, _)| name.as_str()),
        )?;
        let p = self.layout.first_parameter();
        let (u_min, u_max) = (values.real(p), values.real(p + 1));
        if u_min >= u_max {
            return Err(ControllerError::Limits { u_min, u_max });
        }
        let (_, schedule) = self.layout.choices(values)?;
        if let Some(reference) = self.layout.reference_model(values) {
            check_reference(&reference)?;
        }
        if schedule.scheduling != Scheduling::PreviousOutput
            || schedule.feedforward
            || schedule.setpoint_feedforward_gain != 0.0
            || schedule.reference.is_some()
        {
            let fans = if K::SCHEDULED {
                vec![3.0, 5.0]
            } else {
                vec![values.real(self.layout.fan())]
            };
            if let Some(v) = fans.into_iter().find(|&v| !schedule.map.rises_at(v)) {
                return Err(ControllerError::Map {
                    scheduling: schedule.scheduling.name(),
                    v,
                });
            }
        }
        Ok(())
    }
}

impl<K: ControllerKind> Model for Controller<K> {
    const INFO: ModelInfo = K::INFO;

    type Config = ControllerConfig;

    fn variables(config: &ControllerConfig) -> Vec<Variable> {
        let layout = Layout {
            scheduled: K::SCHEDULED,
            locals: config.controllers.len(),
        };
        let inputs: Vec<u32> = (0..layout.inputs()).collect();
        let mut variables = vec![
            Variable::real_input(R, "r", "V", 1.0, "Setpoint, in the unit of y"),
            Variable::real_input(Y, "y", "V", 1.0, "Measured temperature sensor voltage"),
        ];
        if K::SCHEDULED {
            variables.push(
                Variable::real_input(
                    layout.v(),
                    "v",
                    "V",
                    4.0,
                    "Measured fan voltage (scheduling variable)",
                )
                .range(3.0, 5.0),
            );
        }
        // Scheduling on y or r makes the weights, and so u, depend on every input.
        variables.push(
            Variable::real_output(
                layout.u(),
                "u",
                "V",
                "Control signal (heater voltage), saturated into [u_min, u_max]",
            )
            .depends_on(&inputs),
        );
        variables.push(Variable::real_output(layout.e(), "e", "V", "The feedback's error: y_reference - y with the reference model on (reference_time > 0), r - y with it off").depends_on(&inputs[..2]));
        variables.push(
            Variable::real_output(
                layout.unsaturated(),
                "u_unsaturated",
                "V",
                "Blended filter output before saturation (after anti-windup)",
            )
            .depends_on(&inputs),
        );
        variables.push(Variable::real_output(layout.reference_output(), "y_reference", "V", "The reference model's output y_m, which the feedback makes y follow (reference_time > 0; else r); at the first sample the model starts at rest at y").depends_on(&inputs[..2]));
        for i in 0..layout.weights() {
            let description = format!(
                "Normalised weight of local controller {} at the scheduling point",
                i + 1
            );
            variables.push(
                Variable::real_output(
                    layout.first_weight() + i,
                    &format!("w{}", i + 1),
                    "1",
                    &description,
                )
                .depends_on(&inputs)
                .element_of("w"),
            );
        }
        let mut values = layout.store();
        layout.write(config, &mut values);
        for ((name, unit, description), vr) in layout
            .parameters()
            .into_iter()
            .zip(layout.first_parameter()..)
        {
            let parameter =
                Variable::real_parameter(vr, &name, unit, values.real(vr), &description);
            let not_negative = name.starts_with("sigma")
                || name.ends_with("feedforward_gain")
                || REFERENCE_PARAMETERS.iter().any(|(n, _, _)| *n == name);
            variables.push(if not_negative {
                parameter.min(0.0)
            } else {
                parameter
            });
        }
        let presets = if K::SCHEDULED {
            " (paper.json: the paper's D11..D22)"
        } else {
            ""
        };
        let file = format!("Replace every controller parameter but u_start at initialisation with this set (a commissioned one, say): a file in resources/{presets} or an absolute path; empty: the parameters as set");
        variables.push(Variable::string_parameter(
            PARAMETER_FILE,
            "parameter_file",
            "",
            &file,
        ));
        if K::SCHEDULED {
            let blending = values.integers[BLENDING as usize];
            variables.push(Variable::integer_parameter(BLENDING, "blending", blending, "How the local controllers are blended: 0 their outputs, each with its own past (the paper's), 1 their increments on the shared applied output (velocity form), 2 their gains on one shared integral"));
            let scheduling = values.integers[SCHEDULING as usize];
            variables.push(Variable::integer_parameter(SCHEDULING, "scheduling", scheduling, "Where the weights are taken along u: 0 the last output u(k-1) (the paper's), 1 u_ss(y, v) of the measurement, 2 u_ss(r, v) of the setpoint"));
            variables.push(Variable::boolean_parameter(FEEDFORWARD, "feedforward", values.booleans[FEEDFORWARD as usize], "Static feedforward from v through the steady-state map at the setpoint, scaled by feedforward_gain (ignored while reference_time > 0)"));
        } else {
            variables.push(Variable::boolean_parameter(
                USE_GAINS,
                "use_gains",
                false,
                "Use Kp, Ki, Kd (mapped by the paper's formulas) instead of a0..b2",
            ));
        }
        variables
    }

    fn new(config: &ControllerConfig, resources: &Path) -> ModelResult<Self> {
        if config.controllers.is_empty() {
            return Err(ControllerError::NoControllers.into());
        }
        if !K::SCHEDULED && config.controllers.len() != 1 {
            return Err(ControllerError::NotSingle(config.controllers.len()).into());
        }
        let layout = Layout {
            scheduled: K::SCHEDULED,
            locals: config.controllers.len(),
        };
        let mut values = layout.store();
        layout.write(config, &mut values);
        Ok(Controller {
            kind: PhantomData,
            scheduled: layout.build(&values)?,
            layout,
            resources: resources.to_owned(),
            clock: SampleClock::new(SAMPLE_TIME, 0.0),
        })
    }

    fn initialize(&mut self, start_time: f64, values: &mut Values) -> ModelResult<()> {
        self.load_parameter_file(values)?;
        self.check(values)?;
        self.scheduled = self.layout.build(values)?;
        self.clock = SampleClock::new(SAMPLE_TIME, start_time);
        Ok(())
    }

    fn calculate_outputs(&mut self, values: &mut Values) {
        let inputs = self.clock.inputs_in_force(self.inputs(values));
        let (e, out) = self.scheduled.output(inputs);
        values.set_real(self.layout.u(), out.u);
        values.set_real(self.layout.e(), e);
        values.set_real(self.layout.unsaturated(), out.unsaturated);
        values.set_real(
            self.layout.reference_output(),
            self.scheduled.reference_output(inputs),
        );
        if K::SCHEDULED {
            for (vr, &w) in (self.layout.first_weight()..).zip(self.scheduled.weights(inputs)) {
                values.set_real(vr, w);
            }
        }
    }

    fn do_step(&mut self, time: f64, h: f64, values: &mut Values) -> ModelResult<StepOutcome> {
        let current = self.inputs(values);
        let Controller {
            scheduled, clock, ..
        } = self;
        clock.step(time + h, current, |&sampled| scheduled.advance(sampled));
        Ok(StepOutcome::Continue)
    }

    fn save_state(&self, writer: &mut StateWriter) {
        self.clock.save(writer);
        let s = &self.scheduled;
        let shared = s.controller.shared;
        // The feedforward's reference heater voltage is NaN before the first sample.
        let u_reference = s.u_reference.unwrap_or(f64::NAN);
        writer.put_f64s(&[
            s.u_previous,
            u_reference,
            s.v_reference,
            shared.e[0],
            shared.e[1],
            shared.u,
            shared.integral,
            shared.feedforward,
        ]);
        for state in &s.controller.states {
            writer.put_f64s(&[state.e[0], state.e[1], state.x[0], state.x[1]]);
        }
        // The reference model's state: whether it started, then x, y_m and the delayed x.
        match &s.reference {
            Some(r) => {
                writer.put_f64s(&[1.0]);
                writer.put_f64s(&[r.temperature, r.sensor]);
                writer.put_f64s(&r.delayed.iter().copied().collect::<Vec<_>>());
            }
            None => writer.put_f64s(&[0.0]),
        }
    }

    fn restore_state(
        &mut self,
        reader: &mut StateReader,
        values: &Values,
    ) -> Result<(), StateError> {
        // The state is read, and goes on, with the controller of the restored values (an
        // instance not yet initialised still has the one of its packaged parameters).
        self.scheduled = self
            .layout
            .build(values)
            .map_err(|e| StateError::Inconsistent(e.to_string()))?;
        self.clock.restore(reader)?;
        let s = &mut self.scheduled;
        let x = reader.get_f64s(8)?;
        (s.u_previous, s.u_reference, s.v_reference) =
            (x[0], Some(x[1]).filter(|u| !u.is_nan()), x[2]);
        s.controller.shared = SharedState {
            e: [x[3], x[4]],
            u: x[5],
            integral: x[6],
            feedforward: x[7],
        };
        for state in &mut s.controller.states {
            let f = reader.get_f64s(4)?;
            *state = FilterState {
                e: [f[0], f[1]],
                x: [f[2], f[3]],
            };
        }
        s.reference = if reader.get_f64s(1)?[0] == 0.0 {
            None
        } else {
            let x = reader.get_f64s(2)?;
            let delay = s.schedule.reference.map_or(0, |m| m.delay);
            Some(ReferenceState {
                temperature: x[0],
                sensor: x[1],
                delayed: reader.get_f64s(delay)?.into(),
            })
        };
        Ok(())
    }
}
