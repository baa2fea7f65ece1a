//! One FMU instance: the state machine of FMI 2.0 co-simulation, the checks of
//! every call, logging, and saving and restoring FMU states. Safe code only; the
//! C boundary in `ffi` turns pointers into the slices and strings used here.

use std::ffi::CString;
use std::path::Path;

use model_description::{Causality, VariableKind};

use crate::description::describe_table;
use crate::ffi::{Logger, Status};
use crate::state::{StateError, StateReader, StateWriter};
use crate::{load_config, Model, StepOutcome, Values, Variable, LOG_CATEGORIES};

/// The states of a co-simulation slave (FMI 2.0, section 4.2.4).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Phase {
    Instantiated,
    InitializationMode,
    StepComplete,
    StepFailed,
    StepCanceled,
    Terminated,
    Error,
    Fatal,
}

use Phase::*;

/// A set of phases, as a bit mask: the states in which a call is allowed.
#[derive(Clone, Copy)]
pub(crate) struct Phases(u8);

const fn phases(list: &[Phase]) -> Phases {
    let mut mask = 0;
    let mut i = 0;
    while i < list.len() {
        mask |= 1 << list[i] as u8;
        i += 1;
    }
    Phases(mask)
}

impl Phases {
    fn contains(self, phase: Phase) -> bool {
        self.0 & (1 << phase as u8) != 0
    }
}

const ALL_BUT_FATAL: Phases = phases(&[
    Instantiated,
    InitializationMode,
    StepComplete,
    StepFailed,
    StepCanceled,
    Terminated,
    Error,
]);
const GETTABLE: Phases = phases(&[
    InitializationMode,
    StepComplete,
    StepFailed,
    StepCanceled,
    Terminated,
    Error,
]);
const SETTABLE: Phases = phases(&[Instantiated, InitializationMode, StepComplete]);
const SAVABLE: Phases = phases(&[
    Instantiated,
    InitializationMode,
    StepComplete,
    StepFailed,
    StepCanceled,
    Terminated,
]);
const STATUS_QUERY: Phases = phases(&[StepComplete, StepFailed, StepCanceled, Terminated, Error]);
const TERMINABLE: Phases = phases(&[StepComplete, StepFailed, StepCanceled]);
/// The phases of an initialised model, where outputs can be calculated.
const STEPPED: Phases = phases(&[StepComplete, StepFailed, StepCanceled, Terminated]);
const ONLY_INSTANTIATED: Phases = phases(&[Instantiated]);
const ONLY_INITIALIZATION: Phases = phases(&[InitializationMode]);
const ONLY_STEP_COMPLETE: Phases = phases(&[StepComplete]);

impl Phase {
    fn code(self) -> u64 {
        self as u64
    }

    fn from_code(code: u64) -> Option<Self> {
        [
            Instantiated,
            InitializationMode,
            StepComplete,
            StepFailed,
            StepCanceled,
            Terminated,
            Error,
            Fatal,
        ]
        .get(code as usize)
        .copied()
    }
}

/// Why a call was refused. Every one is logged and turns into `fmi2Error`.
#[derive(Debug, thiserror::Error)]
pub(crate) enum CallError {
    #[error("illegal call sequence: {function} is not allowed in state {phase:?}")]
    IllegalCall {
        function: &'static str,
        phase: Phase,
    },
    #[error("{function}: {message}")]
    BadArgument {
        function: &'static str,
        message: String,
    },
    #[error("{function}: unknown {kind} value reference {vr}")]
    UnknownReference {
        function: &'static str,
        kind: &'static str,
        vr: u32,
    },
    #[error("{function}: variable {name:?} cannot be set {when}")]
    NotSettable {
        function: &'static str,
        name: String,
        when: &'static str,
    },
    #[error("{function}: variable {name:?} = {value} is not a finite number")]
    NotFinite {
        function: &'static str,
        name: String,
        value: f64,
    },
    #[error("{function}: variable {name:?} = {value} is outside its range [{min}, {max}]")]
    OutOfRange {
        function: &'static str,
        name: String,
        value: f64,
        min: f64,
        max: f64,
    },
    #[error("{function}: {source}")]
    State {
        function: &'static str,
        source: StateError,
    },
    #[error("{function}: {message}")]
    Model {
        function: &'static str,
        message: String,
    },
}

pub(crate) type CallResult<T = Status> = Result<T, CallError>;

/// What a set or get of one value reference needs to know, precomputed so the
/// per-cycle calls touch one small record instead of the variable table.
#[derive(Debug, Clone, Copy)]
struct Slot {
    /// Position in the variable table (for messages).
    position: usize,
    /// Whether the master may set it before initialisation ends, and after.
    settable: [bool; 2],
    /// An input a hair outside its range is clamped into it; a parameter is refused.
    is_input: bool,
    min: f64,
    max: f64,
}

/// The slots of each type, by value reference.
#[derive(Debug, Default)]
struct Index {
    real: Vec<Option<Slot>>,
    integer: Vec<Option<Slot>>,
    boolean: Vec<Option<Slot>>,
    string: Vec<Option<Slot>>,
}

impl Index {
    fn new(variables: &[Variable]) -> Self {
        let mut index = Index::default();
        for (position, variable) in variables.iter().enumerate() {
            let (list, min, max) = match &variable.scalar.kind {
                VariableKind::Real(r) => (&mut index.real, r.min, r.max),
                VariableKind::Integer(i) => (
                    &mut index.integer,
                    i.min.map(f64::from),
                    i.max.map(f64::from),
                ),
                // An enumeration is got and set as an Integer.
                VariableKind::Enumeration(e) => (
                    &mut index.integer,
                    e.min.map(f64::from),
                    e.max.map(f64::from),
                ),
                VariableKind::Boolean(_) => (&mut index.boolean, None, None),
                VariableKind::String(_) => (&mut index.string, None, None),
            };
            let vr = variable.scalar.value_reference as usize;
            if list.len() <= vr {
                list.resize(vr + 1, None);
            }
            list[vr] = Some(Slot {
                position,
                settable: [variable.settable(false), variable.settable(true)],
                is_input: variable.scalar.causality == Causality::Input,
                min: min.unwrap_or(f64::NEG_INFINITY),
                max: max.unwrap_or(f64::INFINITY),
            });
        }
        index
    }
}

/// What a master passed to `fmi2Instantiate`, already decoded.
pub(crate) struct InstantiateArgs<'a> {
    pub name: &'a str,
    pub guid: &'a str,
    pub resources: &'a Path,
    pub logging_on: bool,
}

pub(crate) struct Instance<M: Model> {
    name: CString,
    logger: Logger,
    logging_on: bool,
    categories: Vec<bool>,
    pub(crate) phase: Phase,
    variables: Vec<Variable>,
    index: Index,
    values: Values,
    start_values: Values,
    pub(crate) model: M,
    guid: String,
    time: f64,
    start_time: f64,
    stop_time: Option<f64>,
    outputs_stale: bool,
    /// In initialisation mode: whether the model's state was built by `initialize` from
    /// the values as they are (a write that changes a value it reads makes it stale).
    initial_state_current: bool,
    /// The Real outputs: (value reference, position in the table).
    real_outputs: Vec<(u32, usize)>,
    /// The Real inputs already clamped once (each is warned about only the first time).
    clamp_warned: Vec<bool>,
    last_step_status: Status,
    terminated_by_model: bool,
    /// Keeps the strings handed out by `fmi2GetString` alive until the next call.
    string_buffer: Vec<CString>,
}

/// How far past its declared range an input is clamped instead of refused, relative to
/// the range's largest bound (at least 1): a hair, as a solver's finite-difference
/// perturbation (about 1.5e-8 of the value) or a rounding, not a wrong connection.
const RANGE_TOLERANCE: f64 = 1e-6;

/// Whether `value` is outside `[min, max]` by no more than the tolerance.
fn within_a_hair(value: f64, min: f64, max: f64) -> bool {
    let scale = [1.0, min.abs(), max.abs()]
        .into_iter()
        .filter(|b| b.is_finite())
        .fold(1.0, f64::max);
    let tolerance = RANGE_TOLERANCE * scale;
    value >= min - tolerance && value <= max + tolerance
}

/// The most sample periods one `fmi2DoStep` may span. A longer step is refused, so that
/// every call returns within a bound (a step of 1e300 s would otherwise sample for ever);
/// 10^6 periods are about a second of computation for the heating plant.
const MAX_SAMPLES_PER_STEP: f64 = 1e6;

fn real_outputs(variables: &[Variable]) -> Vec<(u32, usize)> {
    (0..)
        .zip(variables)
        .filter(|(_, v)| {
            v.scalar.causality == Causality::Output
                && matches!(v.scalar.kind, VariableKind::Real(_))
        })
        .map(|(position, v)| (v.scalar.value_reference, position))
        .collect()
}

/// `message` with its control characters escaped (`\n`, `\u{1b}`), so that a value a user
/// set (a file name, a table) cannot write raw escapes or false lines into the master's log.
pub(crate) fn printable(message: &str) -> std::borrow::Cow<'_, str> {
    if message.chars().any(char::is_control) {
        message
            .chars()
            .map(|c| {
                if c.is_control() {
                    c.escape_default().to_string()
                } else {
                    c.to_string()
                }
            })
            .collect::<String>()
            .into()
    } else {
        message.into()
    }
}

/// Accept a communication point this close to the FMU's own time.
fn time_tolerance(time: f64) -> f64 {
    1e-9 * time.abs().max(1.0)
}

impl<M: Model> Instance<M> {
    /// Loads the configuration, checks the GUID and creates the model.
    pub(crate) fn new(args: InstantiateArgs, logger: Logger) -> Result<Self, String> {
        let config = load_config::<M>(args.resources)?;
        let variables = M::variables(&config);
        let description = describe_table(&M::INFO, &variables).map_err(|e| e.to_string())?;
        if args.guid != description.guid {
            return Err(format!(
                "GUID {:?} does not match this FMU's {:?}: the modelDescription.xml belongs to another build, or resources/parameters.json describes another interface",
                args.guid, description.guid
            ));
        }
        let model = M::new(&config, args.resources).map_err(|e| e.to_string())?;
        let start_values = Values::from_starts(&variables);
        let real_outputs = real_outputs(&variables);
        let reals = start_values.reals.len();
        let name =
            CString::new(args.name).map_err(|_| "instanceName contains a NUL byte".to_owned())?;
        Ok(Instance {
            name,
            logger,
            logging_on: args.logging_on,
            categories: vec![true; LOG_CATEGORIES.len()],
            phase: Instantiated,
            index: Index::new(&variables),
            variables,
            values: start_values.clone(),
            start_values,
            model,
            guid: description.guid,
            time: 0.0,
            start_time: 0.0,
            stop_time: None,
            outputs_stale: true,
            initial_state_current: false,
            real_outputs,
            clamp_warned: vec![false; reals],
            last_step_status: Status::OK,
            terminated_by_model: false,
            string_buffer: Vec::new(),
        })
    }

    /// The variable table, in the order of the modelDescription.
    pub(crate) fn variables(&self) -> &[Variable] {
        &self.variables
    }

    /// The FMU's time: the start time, then the end of the last step.
    pub(crate) fn time(&self) -> f64 {
        self.time
    }

    // ---- logging -------------------------------------------------------------------------

    fn category_enabled(&self, category: &str) -> bool {
        LOG_CATEGORIES
            .iter()
            .position(|(name, _)| *name == category)
            .is_some_and(|i| self.categories[i])
    }

    /// Errors and fatal errors are always logged: their status promises the master a logged
    /// reason (FMI 2.0, section 2.1.3), whatever debug logging was switched off. Warnings and
    /// discards are logged unless their category was switched off; the rest only with debug
    /// logging on.
    pub(crate) fn log(&self, status: Status, category: &str, message: &str) {
        let promised = matches!(status, Status::Error | Status::Fatal);
        let notable = matches!(status, Status::Warning | Status::Discard);
        if promised || ((notable || self.logging_on) && self.category_enabled(category)) {
            self.logger
                .emit(&self.name, status, category, &printable(message));
        }
    }

    #[inline]
    pub(crate) fn log_call(&self, message: impl FnOnce() -> String) {
        if self.logging_on && self.categories[LOG_CATEGORIES.len() - 1] {
            self.logger
                .emit(&self.name, Status::OK, "logCalls", &message());
        }
    }

    /// Logs a refused call, enters the Error state and makes an owned device safe.
    pub(crate) fn fail(&mut self, error: &CallError) -> Status {
        self.log(Status::Error, "logStatusError", &error.to_string());
        self.model.enter_safe_state();
        self.log_model_warnings();
        // In Error the master may still read the outputs: bring them up to date, the device
        // already safe, while the model is known to be initialised.
        if STEPPED.contains(self.phase) {
            self.outputs_stale = true;
            let _ = self.calculate_outputs("fmi2GetReal");
        }
        if self.phase != Fatal {
            self.phase = Error;
        }
        Status::Error
    }

    /// Logs what the model has to warn of.
    fn log_model_warnings(&mut self) {
        for warning in self.model.take_warnings() {
            self.log(Status::Warning, "logStatusWarning", &warning);
        }
    }

    /// After a caught panic only `fmi2FreeInstance` is allowed.
    pub(crate) fn fail_fatally(&mut self, function: &str, panic_message: &str) {
        self.phase = Fatal;
        self.log(
            Status::Fatal,
            "logStatusFatal",
            &format!("{function}: internal error (panic): {panic_message}"),
        );
    }

    fn require(&self, function: &'static str, allowed: Phases) -> CallResult<()> {
        if allowed.contains(self.phase) {
            Ok(())
        } else {
            Err(CallError::IllegalCall {
                function,
                phase: self.phase,
            })
        }
    }

    // ---- life cycle ----------------------------------------------------------------------

    pub(crate) fn set_debug_logging(&mut self, on: bool, categories: &[&str]) -> CallResult {
        self.require("fmi2SetDebugLogging", ALL_BUT_FATAL)?;
        if categories.is_empty() {
            self.logging_on = on;
            self.categories.iter_mut().for_each(|c| *c = on);
            return Ok(Status::OK);
        }
        for &category in categories {
            let i = LOG_CATEGORIES
                .iter()
                .position(|(name, _)| *name == category)
                .ok_or_else(|| CallError::BadArgument {
                    function: "fmi2SetDebugLogging",
                    message: format!("unknown log category {category:?}"),
                })?;
            self.categories[i] = on;
        }
        if on {
            self.logging_on = true;
        }
        Ok(Status::OK)
    }

    pub(crate) fn setup_experiment(&mut self, start: f64, stop: Option<f64>) -> CallResult {
        const F: &str = "fmi2SetupExperiment";
        self.require(F, ONLY_INSTANTIATED)?;
        if !start.is_finite() {
            return Err(CallError::BadArgument {
                function: F,
                message: format!("startTime {start} is not finite"),
            });
        }
        if let Some(stop) = stop {
            if stop.is_nan() || stop < start {
                return Err(CallError::BadArgument {
                    function: F,
                    message: format!("stopTime {stop} is before startTime {start}"),
                });
            }
        }
        self.start_time = start;
        self.time = start;
        self.stop_time = stop;
        Ok(Status::OK)
    }

    pub(crate) fn enter_initialization_mode(&mut self) -> CallResult {
        self.require("fmi2EnterInitializationMode", ONLY_INSTANTIATED)?;
        self.phase = InitializationMode;
        self.outputs_stale = true;
        self.initial_state_current = false;
        Ok(Status::OK)
    }

    fn initialize_model(&mut self, function: &'static str) -> CallResult<()> {
        let initialised = self.model.initialize(self.start_time, &mut self.values);
        self.log_model_warnings();
        initialised.map_err(|e| CallError::Model {
            function,
            message: e.to_string(),
        })?;
        self.outputs_stale = true;
        self.initial_state_current = true;
        Ok(())
    }

    /// Brings the outputs up to date. A master is never handed a non-finite output: one
    /// (parameters or inputs that make the model overflow) is an error naming it.
    fn calculate_outputs(&mut self, function: &'static str) -> CallResult<()> {
        if !self.outputs_stale {
            return Ok(());
        }
        self.model.calculate_outputs(&mut self.values);
        self.outputs_stale = false;
        match self.real_outputs.iter().find(|&&(vr, _)| !self.values.reals[vr as usize].is_finite()) {
            Some(&(vr, position)) => Err(CallError::Model {
                function,
                message: format!(
                    "output {:?} = {} is not finite: the parameters or inputs make the model overflow",
                    self.variables[position].scalar.name,
                    self.values.reals[vr as usize]
                ),
            }),
            None => Ok(()),
        }
    }

    pub(crate) fn exit_initialization_mode(&mut self) -> CallResult {
        const F: &str = "fmi2ExitInitializationMode";
        self.require(F, ONLY_INITIALIZATION)?;
        if !self.initial_state_current {
            self.initialize_model(F)?;
        }
        self.phase = StepComplete;
        self.log(
            Status::OK,
            "logEvents",
            &format!("initialised at t = {}", self.time),
        );
        Ok(Status::OK)
    }

    pub(crate) fn terminate(&mut self) -> CallResult {
        self.require("fmi2Terminate", TERMINABLE)?;
        self.model.enter_safe_state();
        self.log_model_warnings();
        self.outputs_stale = true;
        self.phase = Terminated;
        self.log(
            Status::OK,
            "logEvents",
            &format!("terminated at t = {}", self.time),
        );
        Ok(Status::OK)
    }

    pub(crate) fn reset(&mut self) -> CallResult {
        self.require("fmi2Reset", ALL_BUT_FATAL)?;
        self.model.enter_safe_state();
        self.log_model_warnings();
        self.values = self.start_values.clone();
        self.phase = Instantiated;
        self.time = 0.0;
        self.start_time = 0.0;
        self.stop_time = None;
        self.outputs_stale = true;
        self.clamp_warned
            .iter_mut()
            .for_each(|warned| *warned = false);
        self.last_step_status = Status::OK;
        self.terminated_by_model = false;
        self.log(Status::OK, "logEvents", "reset");
        Ok(Status::OK)
    }

    // ---- get and set ---------------------------------------------------------------------

    /// Brings the outputs up to date before they are read. Outputs are calculated only
    /// here, when read: a step or a set input only marks them stale, so a master that sets
    /// inputs before it reads (every closed loop) pays for one calculation per step. In
    /// initialisation mode the model is initialised first if a write changed a value its
    /// initialisation reads, so that outputs follow what was written, and only then: a
    /// master that sets and reads there (solving its initial system) does not rebuild the
    /// model, or reopen its device, for each read.
    fn refresh_outputs(&mut self, function: &'static str) -> CallResult<()> {
        if self.phase == InitializationMode && !self.initial_state_current {
            self.initialize_model(function)?;
        }
        if self.phase == InitializationMode || STEPPED.contains(self.phase) {
            self.calculate_outputs(function)?;
        }
        Ok(())
    }

    /// Writes a value the master set; one that changes a value the model's initialisation
    /// reads (any, except an input when [`Model::INITIALIZE_READS_INPUTS`] is false) makes
    /// the initial state stale.
    fn store<T: PartialEq>(slot: Slot, place: &mut T, value: T, initial_state_current: &mut bool) {
        if *place != value {
            *place = value;
            if !slot.is_input || M::INITIALIZE_READS_INPUTS {
                *initial_state_current = false;
            }
        }
    }

    fn slot(
        function: &'static str,
        kind: &'static str,
        list: &[Option<Slot>],
        vr: u32,
    ) -> CallResult<Slot> {
        list.get(vr as usize)
            .copied()
            .flatten()
            .ok_or(CallError::UnknownReference { function, kind, vr })
    }

    fn name(&self, slot: Slot) -> String {
        self.variables[slot.position].scalar.name.clone()
    }

    fn check_settable(&self, function: &'static str, slot: Slot) -> CallResult<()> {
        let initialized = self.phase == StepComplete;
        if slot.settable[usize::from(initialized)] {
            return Ok(());
        }
        let when = match (self.variables[slot.position].scalar.causality, initialized) {
            (Causality::Parameter, true) => "after initialisation (it is a fixed parameter)",
            _ => "by the master (it is calculated by the FMU)",
        };
        Err(CallError::NotSettable {
            function,
            name: self.name(slot),
            when,
        })
    }

    pub(crate) fn get_real(&mut self, vrs: &[u32], out: &mut [f64]) -> CallResult {
        const F: &str = "fmi2GetReal";
        self.require(F, GETTABLE)?;
        self.refresh_outputs(F)?;
        for (&vr, slot) in vrs.iter().zip(out) {
            Self::slot(F, "Real", &self.index.real, vr)?;
            *slot = self.values.reals[vr as usize];
        }
        Ok(Status::OK)
    }

    /// Sets Reals. NaN and infinite values are refused for every variable, a parameter
    /// outside its range is refused, and an input a hair outside its range (see
    /// [`RANGE_TOLERANCE`]) is clamped into it, with one message of status `fmi2Warning`
    /// the first time. The call itself returns `fmi2OK`: a solver that perturbs an input
    /// (OMSimulator's KINSOL) treats any other status as a failed evaluation.
    pub(crate) fn set_real(&mut self, vrs: &[u32], values: &[f64]) -> CallResult {
        const F: &str = "fmi2SetReal";
        self.require(F, SETTABLE)?;
        for (&vr, &value) in vrs.iter().zip(values) {
            let slot = Self::slot(F, "Real", &self.index.real, vr)?;
            self.check_settable(F, slot)?;
            if !value.is_finite() {
                return Err(CallError::NotFinite {
                    function: F,
                    name: self.name(slot),
                    value,
                });
            }
            let mut accepted = value;
            if value < slot.min || value > slot.max {
                let out_of_range = CallError::OutOfRange {
                    function: F,
                    name: self.name(slot),
                    value,
                    min: slot.min,
                    max: slot.max,
                };
                if !(slot.is_input && within_a_hair(value, slot.min, slot.max)) {
                    return Err(out_of_range);
                }
                accepted = value.clamp(slot.min, slot.max);
                if !std::mem::replace(&mut self.clamp_warned[vr as usize], true) {
                    let message =
                        format!("{out_of_range}; clamped to {accepted} (said once per input)");
                    self.log(Status::Warning, "logStatusWarning", &message);
                }
            }
            Self::store(
                slot,
                &mut self.values.reals[vr as usize],
                accepted,
                &mut self.initial_state_current,
            );
        }
        self.outputs_stale = true;
        Ok(Status::OK)
    }

    pub(crate) fn get_integer(&mut self, vrs: &[u32], out: &mut [i32]) -> CallResult {
        const F: &str = "fmi2GetInteger";
        self.require(F, GETTABLE)?;
        self.refresh_outputs(F)?;
        for (&vr, slot) in vrs.iter().zip(out) {
            Self::slot(F, "Integer", &self.index.integer, vr)?;
            *slot = self.values.integers[vr as usize];
        }
        Ok(Status::OK)
    }

    pub(crate) fn set_integer(&mut self, vrs: &[u32], values: &[i32]) -> CallResult {
        const F: &str = "fmi2SetInteger";
        self.require(F, SETTABLE)?;
        for (&vr, &value) in vrs.iter().zip(values) {
            let slot = Self::slot(F, "Integer", &self.index.integer, vr)?;
            self.check_settable(F, slot)?;
            let value_as_real = f64::from(value);
            if value_as_real < slot.min || value_as_real > slot.max {
                return Err(CallError::OutOfRange {
                    function: F,
                    name: self.name(slot),
                    value: value_as_real,
                    min: slot.min,
                    max: slot.max,
                });
            }
            Self::store(
                slot,
                &mut self.values.integers[vr as usize],
                value,
                &mut self.initial_state_current,
            );
        }
        self.outputs_stale = true;
        Ok(Status::OK)
    }

    pub(crate) fn get_boolean(&mut self, vrs: &[u32], out: &mut [bool]) -> CallResult {
        const F: &str = "fmi2GetBoolean";
        self.require(F, GETTABLE)?;
        self.refresh_outputs(F)?;
        for (&vr, slot) in vrs.iter().zip(out) {
            Self::slot(F, "Boolean", &self.index.boolean, vr)?;
            *slot = self.values.booleans[vr as usize];
        }
        Ok(Status::OK)
    }

    pub(crate) fn set_boolean(&mut self, vrs: &[u32], values: &[bool]) -> CallResult {
        const F: &str = "fmi2SetBoolean";
        self.require(F, SETTABLE)?;
        for (&vr, &value) in vrs.iter().zip(values) {
            let slot = Self::slot(F, "Boolean", &self.index.boolean, vr)?;
            self.check_settable(F, slot)?;
            Self::store(
                slot,
                &mut self.values.booleans[vr as usize],
                value,
                &mut self.initial_state_current,
            );
        }
        self.outputs_stale = true;
        Ok(Status::OK)
    }

    /// The strings stay valid until the next call of this function.
    pub(crate) fn get_string(&mut self, vrs: &[u32]) -> CallResult<&[CString]> {
        const F: &str = "fmi2GetString";
        self.require(F, GETTABLE)?;
        self.refresh_outputs(F)?;
        self.string_buffer.clear();
        for &vr in vrs {
            Self::slot(F, "String", &self.index.string, vr)?;
            let text = self.values.strings[vr as usize].replace('\0', " ");
            self.string_buffer
                .push(CString::new(text).expect("NUL bytes were replaced"));
        }
        Ok(&self.string_buffer)
    }

    pub(crate) fn set_string(&mut self, vrs: &[u32], values: &[&[u8]]) -> CallResult {
        const F: &str = "fmi2SetString";
        self.require(F, SETTABLE)?;
        for (&vr, bytes) in vrs.iter().zip(values) {
            let slot = Self::slot(F, "String", &self.index.string, vr)?;
            self.check_settable(F, slot)?;
            let value = std::str::from_utf8(bytes).map_err(|e| CallError::BadArgument {
                function: F,
                message: format!("the value of {} is not UTF-8 text (byte {:#04x} at offset {}); it is refused rather than read as other text", self.name(slot), bytes[e.valid_up_to()], e.valid_up_to()),
            })?;
            Self::store(
                slot,
                &mut self.values.strings[vr as usize],
                value.to_owned(),
                &mut self.initial_state_current,
            );
        }
        self.outputs_stale = true;
        Ok(Status::OK)
    }

    // ---- stepping ------------------------------------------------------------------------

    pub(crate) fn do_step(&mut self, t: f64, h: f64) -> CallResult {
        const F: &str = "fmi2DoStep";
        self.require(F, ONLY_STEP_COMPLETE)?;
        let bad = |message: String| CallError::BadArgument {
            function: F,
            message,
        };
        if !(h > 0.0 && h.is_finite()) {
            return Err(bad(format!("communicationStepSize {h} must be positive")));
        }
        if h > MAX_SAMPLES_PER_STEP * M::INFO.sample_time {
            return Err(bad(format!(
                "communicationStepSize {h} s spans more than {MAX_SAMPLES_PER_STEP} sample periods of {} s, which would not return in reasonable time: take shorter steps",
                M::INFO.sample_time
            )));
        }
        if !t.is_finite() || (t - self.time).abs() > time_tolerance(self.time) {
            return Err(bad(format!(
                "currentCommunicationPoint {t} is not the FMU's time {}",
                self.time
            )));
        }
        let end = t + h;
        if let Some(stop) = self.stop_time {
            if end > stop + time_tolerance(stop) {
                return Err(bad(format!(
                    "a step to {end} goes past the stop time {stop}"
                )));
            }
        }
        let outcome = self.model.do_step(t, h, &mut self.values);
        self.log_model_warnings();
        self.outputs_stale = true;
        match outcome {
            Ok(StepOutcome::Continue) => {
                self.time = end;
                self.last_step_status = Status::OK;
                Ok(Status::OK)
            }
            Ok(StepOutcome::Terminate(reason)) => {
                self.time = end;
                self.phase = StepFailed;
                self.terminated_by_model = true;
                self.last_step_status = Status::Discard;
                self.model.enter_safe_state();
                self.log(
                    Status::Discard,
                    "logStatusWarning",
                    &format!("{F}: the FMU asks to terminate: {reason}"),
                );
                Ok(Status::Discard)
            }
            Err(e) => {
                self.last_step_status = Status::Error;
                Err(CallError::Model {
                    function: F,
                    message: e.to_string(),
                })
            }
        }
    }

    pub(crate) fn do_step_status(&self) -> CallResult<Status> {
        self.require("fmi2GetStatus", STATUS_QUERY)?;
        Ok(self.last_step_status)
    }

    pub(crate) fn last_successful_time(&self) -> CallResult<f64> {
        self.require("fmi2GetRealStatus", STATUS_QUERY)?;
        Ok(self.time)
    }

    /// The standard's answer to a status kind this FMU does not have: `fmi2Discard`, in the
    /// states where a status may be asked at all.
    pub(crate) fn status_not_available(
        &self,
        function: &'static str,
        kind: i32,
    ) -> CallResult<Status> {
        self.require(function, STATUS_QUERY)?;
        let why = if kind == crate::ffi::PENDING_STATUS {
            "steps are never asynchronous here"
        } else {
            "not provided by this function"
        };
        self.log(
            Status::Discard,
            "logStatusWarning",
            &format!("{function}: status kind {kind} is not available: {why}"),
        );
        Ok(Status::Discard)
    }

    pub(crate) fn terminated(&self) -> CallResult<bool> {
        self.require("fmi2GetBooleanStatus", STATUS_QUERY)?;
        Ok(self.terminated_by_model)
    }

    // ---- FMU state -----------------------------------------------------------------------

    pub(crate) fn save_state(&self) -> CallResult<Vec<u8>> {
        self.require("fmi2GetFMUstate", SAVABLE)?;
        let mut w = StateWriter::default();
        w.put_u64(self.phase.code());
        w.put_f64(self.time);
        w.put_f64(self.start_time);
        w.put_bool(self.stop_time.is_some());
        w.put_f64(self.stop_time.unwrap_or(0.0));
        w.put_bool(self.outputs_stale);
        w.put_bool(self.terminated_by_model);
        w.put_u64(self.last_step_status as u64);
        w.put_f64s(&self.values.reals);
        let integers: Vec<f64> = self.values.integers.iter().map(|&i| f64::from(i)).collect();
        w.put_f64s(&integers);
        self.values.booleans.iter().for_each(|&b| w.put_bool(b));
        self.values.strings.iter().for_each(|s| w.put_str(s));
        // The model's own state exists from initialisation on; before it, the values are
        // the whole state (initialisation rebuilds the rest from them, and they may not yet
        // be a valid set of parameters).
        if STEPPED.contains(self.phase) {
            self.model.save_state(&mut w);
        }
        Ok(w.seal(&self.guid))
    }

    /// Checks that a blob is a state of this model without applying it.
    pub(crate) fn check_state(&self, blob: &[u8]) -> Result<(), StateError> {
        StateReader::open(blob, &self.guid).map(|_| ())
    }

    pub(crate) fn restore_state(&mut self, blob: &[u8]) -> CallResult {
        const F: &str = "fmi2SetFMUstate";
        self.require(F, ALL_BUT_FATAL)?;
        let state_error = |source| CallError::State {
            function: F,
            source,
        };
        let mut r = StateReader::open(blob, &self.guid).map_err(state_error)?;
        let restored = self.read_runtime_state(&mut r).map_err(state_error)?;
        if STEPPED.contains(restored.phase) {
            self.same_parameters(&restored.values)
                .map_err(state_error)?;
        }
        let previous_values = std::mem::replace(&mut self.values, restored.values);
        let model_result = if STEPPED.contains(restored.phase) {
            self.model.restore_state(&mut r, &self.values)
        } else {
            Ok(())
        }
        .and_then(|()| r.finish());
        if let Err(source) = model_result {
            self.values = previous_values;
            return Err(state_error(source));
        }
        // A state from before initialisation ended has no model state: initialisation rebuilds
        // it from the values, so the model is initialised again before outputs are read or
        // initialisation ends, and until then a device it owns is left safe (the heater was
        // off there).
        let before_initialisation = !STEPPED.contains(restored.phase);
        if before_initialisation {
            self.model.enter_safe_state();
            self.log_model_warnings();
        }
        self.initial_state_current = false;
        self.phase = restored.phase;
        self.time = restored.time;
        self.start_time = restored.start_time;
        self.stop_time = restored.stop_time;
        self.outputs_stale = restored.outputs_stale;
        self.terminated_by_model = restored.terminated_by_model;
        self.last_step_status = restored.last_step_status;
        Ok(Status::OK)
    }

    /// A state saved after initialisation belongs to the parameters it was saved under: the
    /// model's own state (a blend of so many local models, a horizon of so many samples)
    /// was built from them. Restoring it into an instance with other parameters (initialised
    /// or not) is refused, naming the first that differs and both its values.
    fn same_parameters(&self, saved: &Values) -> Result<(), StateError> {
        let parameter = |v: &&Variable| v.scalar.causality == Causality::Parameter;
        match self.variables.iter().filter(parameter).find(|v| !self.values.same(saved, v)) {
            None => Ok(()),
            Some(v) => Err(StateError::Inconsistent(format!(
                "it was saved under other parameters: {} is {} there and {} here (initialise this instance with the parameters of the state first)",
                v.scalar.name,
                printable(&saved.text(v)),
                printable(&self.values.text(v))
            ))),
        }
    }

    fn read_runtime_state(&self, r: &mut StateReader) -> Result<RuntimeState, StateError> {
        let damaged = StateError::Damaged;
        let phase = Phase::from_code(r.get_u64()?)
            .filter(|&p| SAVABLE.contains(p))
            .ok_or(damaged("unknown state"))?;
        let time = r.get_f64()?;
        let start_time = r.get_f64()?;
        let has_stop = r.get_bool()?;
        let stop = r.get_f64()?;
        let outputs_stale = r.get_bool()?;
        let terminated_by_model = r.get_bool()?;
        let last_step_status =
            Status::from_code(r.get_u64()?).ok_or(damaged("unknown step status"))?;
        let inconsistent = |what: String| Err(StateError::Inconsistent(what));
        if !(time.is_finite() && start_time.is_finite()) {
            return inconsistent(format!(
                "its time {time} s and start time {start_time} s must be finite"
            ));
        }
        if time < start_time - time_tolerance(start_time) {
            return inconsistent(format!(
                "its time {time} s is before its start time {start_time} s"
            ));
        }
        if has_stop && !(stop.is_finite() && time <= stop + time_tolerance(stop)) {
            return inconsistent(format!("its time {time} s is past its stop time {stop} s"));
        }
        r.set_time(time);
        let reals = r.get_f64s(self.values.reals.len())?;
        let integers = r
            .get_f64s(self.values.integers.len())?
            .into_iter()
            .map(|x| x as i32)
            .collect();
        let booleans = (0..self.values.booleans.len())
            .map(|_| r.get_bool())
            .collect::<Result<_, _>>()?;
        let strings = (0..self.values.strings.len())
            .map(|_| r.get_string())
            .collect::<Result<_, _>>()?;
        Ok(RuntimeState {
            phase,
            time,
            start_time,
            stop_time: has_stop.then_some(stop),
            outputs_stale,
            terminated_by_model,
            last_step_status,
            values: Values {
                reals,
                integers,
                booleans,
                strings,
            },
        })
    }
}

struct RuntimeState {
    phase: Phase,
    time: f64,
    start_time: f64,
    stop_time: Option<f64>,
    outputs_stale: bool,
    terminated_by_model: bool,
    last_step_status: Status,
    values: Values,
}
