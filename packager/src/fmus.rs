//! The list of FMUs the workspace ships, and how to describe each one.
//!
//! Adding an FMU: a model file in `fmu/models/src/`, its parameter file in
//! `fmu/models/resources/` (or a function that generates it), a `cdylib` crate under
//! `fmu/` that exports it, and a line in [`FMUS`].

use fmu_runtime::{describe, describe_fmi3, parse_config, Model};
use hw_bridge::HwBridge;
use model_description::fmi3::ModelDescription as Fmi3Description;
use model_description::ModelDescription;
use mpc::MpcController;
use scope::Scope;
use thermo_models::{
    ArmaxPlant, HeatingPlant, IdentifiedArmaxPlant, MultipleModelController, NarmaxPlant,
    PidController, Scenario,
};

use crate::identified::{
    mpc_config, multiple_controller_config, pid_config, Design, PAPER_CONTROLLERS, PAPER_NARMAX,
};
use crate::vendor::NpmPackage;

/// Where an FMU's `resources/parameters.json` comes from.
pub enum Parameters {
    /// A file, relative to the workspace root.
    File(&'static str),
    /// Generated from the identification on the heating plant (identified models, or
    /// controllers tuned on them); the function gets the workspace root too, to read any
    /// file it builds on.
    Generated(fn(&Design, &std::path::Path) -> Result<String, String>),
}

/// One FMU to build and package.
pub struct Fmu {
    /// The cargo package of its `cdylib`.
    pub package: &'static str,
    /// The library name cargo gives the `cdylib` (`lib<name>.so`).
    pub lib_name: &'static str,
    /// Its `resources/parameters.json`.
    pub parameters: Parameters,
    /// Further files for `resources/`: (name there, path from the workspace root).
    pub extra_resources: &'static [(&'static str, &'static str)],
    /// Executables of the workspace shipped beside the library in `binaries/<platform>/`
    /// (HwBridge's guardian), by their cargo target names.
    pub executables: &'static [&'static str],
    /// Files for `resources/` from an npm package, vendored by `cargo xtask package`
    /// (`vendor.rs`).
    pub vendored: Option<NpmPackage>,
    /// The FMI 2.0 and FMI 3.0 descriptions generated from the model's own table for a
    /// parameter file.
    pub describe: fn(&str, &str) -> Result<Descriptions, String>,
}

/// A model's descriptions in both standards.
pub type Descriptions = (ModelDescription, Fmi3Description);

fn describe_model<M: Model>(config_text: &str, origin: &str) -> Result<Descriptions, String> {
    let config = parse_config::<M>(config_text, origin)?;
    let fmi2 = describe::<M>(&config).map_err(|e| e.to_string())?;
    let fmi3 = describe_fmi3::<M>(&config).map_err(|e| e.to_string())?;
    Ok((fmi2, fmi3))
}

/// A parameter file's text.
pub fn to_json(value: &impl serde::Serialize) -> Result<String, String> {
    serde_json::to_string_pretty(value)
        .map(|text| text + "\n")
        .map_err(|e| e.to_string())
}

fn identified_narmax(design: &Design, _root: &std::path::Path) -> Result<String, String> {
    to_json(&design.narmax)
}

fn identified_single(design: &Design, _root: &std::path::Path) -> Result<String, String> {
    to_json(
        design.single.as_ref().ok_or(
            "no single model: the design was given a multiple model, not an identification",
        )?,
    )
}

fn tuned_pid(design: &Design, _root: &std::path::Path) -> Result<String, String> {
    to_json(&pid_config(design)?)
}

fn tuned_mpc(design: &Design, _root: &std::path::Path) -> Result<String, String> {
    to_json(&mpc_config(design)?)
}

fn tuned_multiple_controller(design: &Design, _root: &std::path::Path) -> Result<String, String> {
    to_json(&multiple_controller_config(design)?)
}

pub const FMUS: &[Fmu] = &[
    Fmu {
        package: "armax-plant-fmu",
        lib_name: "armax_plant",
        parameters: Parameters::File("fmu/models/resources/armax_plant.json"),
        extra_resources: &[],
        executables: &[],
        vendored: None,
        describe: describe_model::<ArmaxPlant>,
    },
    Fmu {
        package: "heating-plant-fmu",
        lib_name: "heating_plant",
        parameters: Parameters::File(crate::identified::HEATING_PLANT),
        extra_resources: &[],
        executables: &[],
        vendored: None,
        describe: describe_model::<HeatingPlant>,
    },
    Fmu {
        package: "narmax-plant-fmu",
        lib_name: "narmax_plant",
        parameters: Parameters::Generated(identified_narmax),
        extra_resources: &[("paper.json", PAPER_NARMAX)],
        executables: &[],
        vendored: None,
        describe: describe_model::<NarmaxPlant>,
    },
    Fmu {
        package: "identified-armax-plant-fmu",
        lib_name: "identified_armax_plant",
        parameters: Parameters::Generated(identified_single),
        extra_resources: &[],
        executables: &[],
        vendored: None,
        describe: describe_model::<IdentifiedArmaxPlant>,
    },
    Fmu {
        package: "pid-controller-fmu",
        lib_name: "pid_controller",
        parameters: Parameters::Generated(tuned_pid),
        extra_resources: &[],
        executables: &[],
        vendored: None,
        describe: describe_model::<PidController>,
    },
    Fmu {
        package: "multiple-model-controller-fmu",
        lib_name: "multiple_model_controller",
        parameters: Parameters::Generated(tuned_multiple_controller),
        extra_resources: &[("paper.json", PAPER_CONTROLLERS)],
        executables: &[],
        vendored: None,
        describe: describe_model::<MultipleModelController>,
    },
    Fmu {
        package: "mpc-controller-fmu",
        lib_name: "mpc_controller",
        parameters: Parameters::Generated(tuned_mpc),
        extra_resources: &[],
        executables: &[],
        vendored: None,
        describe: describe_model::<MpcController>,
    },
    Fmu {
        package: "scenario-fmu",
        lib_name: "scenario",
        parameters: Parameters::File("fmu/models/resources/scenario.json"),
        extra_resources: &[],
        executables: &[],
        vendored: None,
        describe: describe_model::<Scenario>,
    },
    Fmu {
        package: "hw-bridge-fmu",
        lib_name: "hw_bridge",
        parameters: Parameters::File("hw_bridge/resources/hw_bridge.json"),
        extra_resources: &[("heating_plant.json", crate::identified::HEATING_PLANT)],
        executables: &[hw_bridge::guardian::EXECUTABLE],
        vendored: None,
        describe: describe_model::<HwBridge>,
    },
    Fmu {
        package: "scope-fmu",
        lib_name: "scope",
        parameters: Parameters::File("scope/resources/scope.json"),
        extra_resources: &[(scope::page::TEMPLATE, "scope/resources/scope.html")],
        executables: &[],
        vendored: Some(UPLOT),
        describe: describe_model::<Scope>,
    },
];

/// uPlot for the Scope's page: its script, style and licence.
const UPLOT: NpmPackage = NpmPackage {
    name: "uplot",
    version: "1.6.32",
    integrity: "sha512-KIMVnG68zvu5XXUbC4LQEPnhwOxBuLyW1AHtpm6IKTXImkbLgkMy+jabjLgSLMasNuGGzQm/ep3tOkyTxpiQIw==",
    files: &[
        (scope::page::SCRIPT, "package/dist/uPlot.iife.min.js"),
        (scope::page::STYLE, "package/dist/uPlot.min.css"),
        ("uPlot.LICENSE", "package/LICENSE"),
    ],
};
