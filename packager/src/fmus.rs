//! The list of FMUs the workspace ships, and how to describe each one.
//!
//! Adding an FMU: a model file in `fmu/models/src/`, its parameter file in
//! `fmu/models/resources/`, a `cdylib` crate under `fmu/` that exports it, and a
//! line in [`FMUS`].

use fmu_runtime::{describe, parse_config, Model};
use model_description::ModelDescription;
use thermo_models::{ArmaxPlant, HeatingPlant};

/// One FMU to build and package.
pub struct Fmu {
    /// The cargo package of its `cdylib`.
    pub package: &'static str,
    /// The library name cargo gives the `cdylib` (`lib<name>.so`).
    pub lib_name: &'static str,
    /// Its parameter file, relative to the workspace root; shipped as `resources/parameters.json`.
    pub parameter_file: &'static str,
    /// The description generated from the model's own table for that parameter file.
    pub describe: fn(&str, &str) -> Result<ModelDescription, String>,
}

fn describe_model<M: Model>(config_text: &str, origin: &str) -> Result<ModelDescription, String> {
    let config = parse_config::<M>(config_text, origin)?;
    describe::<M>(&config).map_err(|e| e.to_string())
}

pub const FMUS: &[Fmu] = &[
    Fmu {
        package: "armax-plant-fmu",
        lib_name: "armax_plant",
        parameter_file: "fmu/models/resources/armax_plant.json",
        describe: describe_model::<ArmaxPlant>,
    },
    Fmu {
        package: "heating-plant-fmu",
        lib_name: "heating_plant",
        parameter_file: "fmu/models/resources/heating_plant.json",
        describe: describe_model::<HeatingPlant>,
    },
];
