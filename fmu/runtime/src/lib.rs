//! FMI 2.0 and FMI 3.0 co-simulation export runtime.
//!
//! A model implements the safe [`Model`] trait: its variable table, how it
//! initialises, computes outputs, steps and saves its state. [`export_fmi2!`] and
//! [`export_fmi3!`] then export every function of `fmi2Functions.h` and
//! `fmi3Functions.h` from the model's `cdylib`, unprefixed: one library, two standards.
//! Everything between the C ABI and the trait lives here:
//!
//! - [`ffi`]: the C types and the generic entry points of FMI 2.0, the handle tables, the
//!   panic guard; [`ffi3`]: FMI 3.0's entry points over them; the crate's only `unsafe` code;
//! - `instance`: the state machine of the standard, logging, checks of every argument;
//! - [`state`]: the versioned byte format of saved FMU states;
//! - [`description`]: the modelDescription generated from the variable table;
//! - [`clock`]: the sample clock of discrete-time models;
//! - [`resources`]: decoding `fmuResourceLocation`.

pub mod clock;
pub mod description;
pub mod ffi;
pub mod ffi3;
mod instance;
pub mod resources;
pub mod state;
mod variables;

use std::path::Path;

pub use clock::SampleClock;
pub use description::{describe, describe_fmi3};
pub use state::{StateError, StateReader, StateWriter};
pub use variables::{Values, Variable};

/// The error a model reports; its message reaches the master's logger.
pub type ModelError = Box<dyn std::error::Error + Send + Sync>;
pub type ModelResult<T> = Result<T, ModelError>;

/// The file in `resources/` that holds a model's configuration and default parameters.
pub const PARAMETER_FILE: &str = "parameters.json";

/// The most bytes a parameter file may have (16 MiB; the shipped ones have a few kB).
pub const PARAMETER_FILE_LIMIT: u64 = 16 << 20;

/// The log categories every FMU declares, with their meaning.
pub const LOG_CATEGORIES: &[(&str, &str)] = &[
    (
        "logEvents",
        "Initialisation, termination, reset and other events",
    ),
    ("logStatusWarning", "Messages with status fmi2Warning"),
    (
        "logStatusError",
        "Messages with status fmi2Error: every refused call and its reason",
    ),
    (
        "logStatusFatal",
        "Messages with status fmi2Fatal: caught panics",
    ),
    ("logCalls", "Every call of an fmi2 function (verbose)"),
];

/// Static facts about a model.
#[derive(Debug, Clone, Copy)]
pub struct ModelInfo {
    /// `modelName`, also the name of the `.fmu` file.
    pub model_name: &'static str,
    /// `modelIdentifier`: the shared library's file name without extension.
    pub model_identifier: &'static str,
    pub description: &'static str,
    /// Sample time of a discrete-time model, or the suggested step of a continuous one (s).
    pub sample_time: f64,
    /// Stop time of the default experiment (s).
    pub default_stop_time: f64,
    pub can_handle_variable_communication_step_size: bool,
    /// A model that owns a device may allow only one instance per process.
    pub single_instance: bool,
}

/// What a step asks of the master.
#[derive(Debug, Clone, PartialEq)]
pub enum StepOutcome {
    Continue,
    /// The model cannot go on (say, a safety limit of a device tripped): `fmi2DoStep`
    /// returns `fmi2Discard`, and `fmi2GetBooleanStatus(fmi2Terminated)` is true.
    Terminate(String),
}

/// A co-simulation model. The runtime calls these methods only in the states the
/// standard allows, with arguments already checked, never concurrently on one instance.
pub trait Model: Sized + 'static {
    const INFO: ModelInfo;

    /// The contents of `resources/parameters.json`.
    type Config: serde::de::DeserializeOwned;

    /// The variable table: start values of parameters come from the configuration.
    fn variables(config: &Self::Config) -> Vec<Variable>;

    /// A new instance; `resources` is the unzipped `resources/` folder.
    fn new(config: &Self::Config, resources: &Path) -> ModelResult<Self>;

    /// Whether [`Model::initialize`] reads inputs. A model whose initial state depends on
    /// parameters alone (one that owns a device, say) sets it to false: a master's writes
    /// of inputs in initialisation mode then do not initialise it again.
    const INITIALIZE_READS_INPUTS: bool = true;

    /// (Re)builds the internal state from the current parameters and inputs. Called in
    /// initialisation mode before outputs are read and when it ends, whenever a write since
    /// the last call changed a value it reads (and once in any case). An error refuses
    /// initialisation.
    fn initialize(&mut self, start_time: f64, values: &mut Values) -> ModelResult<()>;

    /// Writes the outputs for the current state and inputs. The runtime calls it when the
    /// master reads an output that an initialisation, a step or a set input made stale.
    fn calculate_outputs(&mut self, values: &mut Values);

    /// Advances the state from `time` to `time + h` (both already checked); may block to
    /// keep real time. The outputs are calculated afterwards, when read.
    fn do_step(&mut self, time: f64, h: f64, values: &mut Values) -> ModelResult<StepOutcome>;

    /// Writes the internal state that is not in `values`.
    fn save_state(&self, writer: &mut StateWriter);

    /// Reads what `save_state` wrote; `values` have already been restored.
    fn restore_state(
        &mut self,
        reader: &mut StateReader,
        values: &Values,
    ) -> Result<(), StateError>;

    /// Puts the outputs of an owned device into a safe state (heater off). Called on
    /// terminate, reset, free, every error and every caught panic. Must not panic.
    fn enter_safe_state(&mut self) {}

    /// What the model has to warn the master of since it was last asked (a real-time
    /// priority refused, an input it ignores). The runtime logs each with status
    /// `fmi2Warning` after initialisation, each step, terminate, reset and every error.
    fn take_warnings(&mut self) -> Vec<String> {
        Vec::new()
    }
}

/// Reads and parses a model's configuration from a `resources/` folder.
pub fn load_config<M: Model>(resources: &Path) -> Result<M::Config, String> {
    let path = resources.join(PARAMETER_FILE);
    let text = files::read_text(&path, PARAMETER_FILE_LIMIT)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    parse_config::<M>(&text, &path.display().to_string())
}

/// Parses a model's configuration; `origin` names the file in the error.
pub fn parse_config<M: Model>(text: &str, origin: &str) -> Result<M::Config, String> {
    serde_json::from_str(text).map_err(|e| format!("{origin} is not a valid parameter file: {e}"))
}
