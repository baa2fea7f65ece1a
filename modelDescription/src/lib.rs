//! FMI 2.0 `modelDescription.xml` for co-simulation FMUs, and its FMI 3.0 form.
//!
//! This crate owns the schema types (serde, written and read with quick-xml),
//! the validation rules that the standard and fmpy apply ([`ModelDescription::validate`]),
//! and the GUID derived from the interface ([`ModelDescription::derive_guid`]); [`fmi3`]
//! makes the FMI 3.0 description of the same model from the FMI 2.0 one.
//! It knows nothing about any model or about the C API.

pub mod fmi3;
mod guid;
mod validate;
mod xml;

pub use validate::Problem;
pub use xml::XmlError;

use serde::{Deserialize, Serialize};

/// The root element, `<fmiModelDescription>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelDescription {
    #[serde(rename = "@fmiVersion")]
    pub fmi_version: String,
    #[serde(rename = "@modelName")]
    pub model_name: String,
    #[serde(rename = "@guid")]
    pub guid: String,
    #[serde(
        rename = "@description",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub description: Option<String>,
    #[serde(rename = "@author", default, skip_serializing_if = "Option::is_none")]
    pub author: Option<String>,
    #[serde(rename = "@version", default, skip_serializing_if = "Option::is_none")]
    pub version: Option<String>,
    #[serde(rename = "@license", default, skip_serializing_if = "Option::is_none")]
    pub license: Option<String>,
    #[serde(
        rename = "@generationTool",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub generation_tool: Option<String>,
    #[serde(rename = "@variableNamingConvention", default = "flat")]
    pub variable_naming_convention: String,
    #[serde(rename = "@numberOfEventIndicators", default)]
    pub number_of_event_indicators: u32,
    #[serde(rename = "CoSimulation")]
    pub co_simulation: CoSimulation,
    #[serde(
        rename = "UnitDefinitions",
        default,
        skip_serializing_if = "UnitDefinitions::is_empty"
    )]
    pub unit_definitions: UnitDefinitions,
    #[serde(
        rename = "LogCategories",
        default,
        skip_serializing_if = "LogCategories::is_empty"
    )]
    pub log_categories: LogCategories,
    #[serde(
        rename = "DefaultExperiment",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub default_experiment: Option<DefaultExperiment>,
    #[serde(rename = "ModelVariables")]
    pub model_variables: ModelVariables,
    #[serde(rename = "ModelStructure")]
    pub model_structure: ModelStructure,
}

fn flat() -> String {
    "flat".to_owned()
}

/// `<CoSimulation>`: the capability flags of a co-simulation FMU.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CoSimulation {
    #[serde(rename = "@modelIdentifier")]
    pub model_identifier: String,
    #[serde(rename = "@needsExecutionTool", default)]
    pub needs_execution_tool: bool,
    #[serde(rename = "@canHandleVariableCommunicationStepSize", default)]
    pub can_handle_variable_communication_step_size: bool,
    #[serde(rename = "@canInterpolateInputs", default)]
    pub can_interpolate_inputs: bool,
    #[serde(rename = "@maxOutputDerivativeOrder", default)]
    pub max_output_derivative_order: u32,
    #[serde(rename = "@canRunAsynchronuously", default)]
    pub can_run_asynchronuously: bool,
    #[serde(rename = "@canBeInstantiatedOnlyOncePerProcess", default)]
    pub can_be_instantiated_only_once_per_process: bool,
    #[serde(rename = "@canNotUseMemoryManagementFunctions", default)]
    pub can_not_use_memory_management_functions: bool,
    #[serde(rename = "@canGetAndSetFMUstate", default)]
    pub can_get_and_set_fmu_state: bool,
    #[serde(rename = "@canSerializeFMUstate", default)]
    pub can_serialize_fmu_state: bool,
    #[serde(rename = "@providesDirectionalDerivative", default)]
    pub provides_directional_derivative: bool,
}

/// `<UnitDefinitions>`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct UnitDefinitions {
    #[serde(rename = "Unit", default)]
    pub units: Vec<Unit>,
}

impl UnitDefinitions {
    fn is_empty(&self) -> bool {
        self.units.is_empty()
    }
}

/// `<Unit>` with its optional SI decomposition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Unit {
    #[serde(rename = "@name")]
    pub name: String,
    #[serde(rename = "BaseUnit", default, skip_serializing_if = "Option::is_none")]
    pub base_unit: Option<BaseUnit>,
}

/// `<BaseUnit>`: exponents of the SI base units, factor and offset.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BaseUnit {
    #[serde(rename = "@kg", default, skip_serializing_if = "is_zero")]
    pub kg: i32,
    #[serde(rename = "@m", default, skip_serializing_if = "is_zero")]
    pub m: i32,
    #[serde(rename = "@s", default, skip_serializing_if = "is_zero")]
    pub s: i32,
    #[serde(rename = "@A", default, skip_serializing_if = "is_zero")]
    pub a: i32,
    #[serde(rename = "@K", default, skip_serializing_if = "is_zero")]
    pub k: i32,
    #[serde(rename = "@factor", default, skip_serializing_if = "Option::is_none")]
    pub factor: Option<f64>,
    #[serde(rename = "@offset", default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<f64>,
}

fn is_zero(x: &i32) -> bool {
    *x == 0
}

/// `<LogCategories>`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LogCategories {
    #[serde(rename = "Category", default)]
    pub categories: Vec<Category>,
}

impl LogCategories {
    fn is_empty(&self) -> bool {
        self.categories.is_empty()
    }
}

/// `<Category>`: one log category the FMU understands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Category {
    #[serde(rename = "@name")]
    pub name: String,
    #[serde(
        rename = "@description",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub description: Option<String>,
}

/// `<DefaultExperiment>`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DefaultExperiment {
    #[serde(
        rename = "@startTime",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub start_time: Option<f64>,
    #[serde(rename = "@stopTime", default, skip_serializing_if = "Option::is_none")]
    pub stop_time: Option<f64>,
    #[serde(
        rename = "@tolerance",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub tolerance: Option<f64>,
    #[serde(rename = "@stepSize", default, skip_serializing_if = "Option::is_none")]
    pub step_size: Option<f64>,
}

/// `<ModelVariables>`: the scalar variables, in index order (index = position + 1).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ModelVariables {
    #[serde(rename = "ScalarVariable", default)]
    pub variables: Vec<ScalarVariable>,
}

/// `<ScalarVariable>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScalarVariable {
    #[serde(rename = "@name")]
    pub name: String,
    #[serde(rename = "@valueReference")]
    pub value_reference: u32,
    #[serde(
        rename = "@description",
        default,
        skip_serializing_if = "Option::is_none"
    )]
    pub description: Option<String>,
    #[serde(rename = "@causality", default)]
    pub causality: Causality,
    #[serde(rename = "@variability", default)]
    pub variability: Variability,
    #[serde(rename = "@initial", default, skip_serializing_if = "Option::is_none")]
    pub initial: Option<Initial>,
    #[serde(rename = "$value")]
    pub kind: VariableKind,
}

/// `causality` attribute.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub enum Causality {
    Parameter,
    CalculatedParameter,
    Input,
    Output,
    #[default]
    Local,
    Independent,
}

/// `variability` attribute.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub enum Variability {
    Constant,
    Fixed,
    Tunable,
    Discrete,
    #[default]
    Continuous,
}

/// `initial` attribute.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "camelCase")]
pub enum Initial {
    Exact,
    Approx,
    Calculated,
}

/// The type element inside a `<ScalarVariable>`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum VariableKind {
    Real(RealAttributes),
    Integer(IntegerAttributes),
    Boolean(BooleanAttributes),
    String(StringAttributes),
    /// Read from other FMUs' descriptions (the Reference FMUs declare them); none of ours
    /// has one. A master gets and sets it as an Integer (FMI 2.0, section 2.2.7).
    Enumeration(EnumerationAttributes),
}

/// `<Real>`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RealAttributes {
    #[serde(rename = "@unit", default, skip_serializing_if = "Option::is_none")]
    pub unit: Option<String>,
    #[serde(rename = "@min", default, skip_serializing_if = "Option::is_none")]
    pub min: Option<f64>,
    #[serde(rename = "@max", default, skip_serializing_if = "Option::is_none")]
    pub max: Option<f64>,
    #[serde(rename = "@nominal", default, skip_serializing_if = "Option::is_none")]
    pub nominal: Option<f64>,
    #[serde(rename = "@start", default, skip_serializing_if = "Option::is_none")]
    pub start: Option<f64>,
}

/// `<Integer>`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct IntegerAttributes {
    #[serde(rename = "@min", default, skip_serializing_if = "Option::is_none")]
    pub min: Option<i32>,
    #[serde(rename = "@max", default, skip_serializing_if = "Option::is_none")]
    pub max: Option<i32>,
    #[serde(rename = "@start", default, skip_serializing_if = "Option::is_none")]
    pub start: Option<i32>,
}

/// `<Boolean>`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct BooleanAttributes {
    #[serde(rename = "@start", default, skip_serializing_if = "Option::is_none")]
    pub start: Option<bool>,
}

/// `<String>`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StringAttributes {
    #[serde(rename = "@start", default, skip_serializing_if = "Option::is_none")]
    pub start: Option<String>,
}

/// `<Enumeration>`: its `declaredType` names a type of `<TypeDefinitions>`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EnumerationAttributes {
    #[serde(rename = "@declaredType")]
    pub declared_type: String,
    #[serde(rename = "@min", default, skip_serializing_if = "Option::is_none")]
    pub min: Option<i32>,
    #[serde(rename = "@max", default, skip_serializing_if = "Option::is_none")]
    pub max: Option<i32>,
    #[serde(rename = "@start", default, skip_serializing_if = "Option::is_none")]
    pub start: Option<i32>,
}

impl VariableKind {
    /// Whether a `start` attribute is present.
    pub fn has_start(&self) -> bool {
        match self {
            VariableKind::Real(a) => a.start.is_some(),
            VariableKind::Integer(a) => a.start.is_some(),
            VariableKind::Boolean(a) => a.start.is_some(),
            VariableKind::String(a) => a.start.is_some(),
            VariableKind::Enumeration(a) => a.start.is_some(),
        }
    }

    /// Removes the `start` attribute (used to fingerprint the interface only).
    fn clear_start(&mut self) {
        match self {
            VariableKind::Real(a) => a.start = None,
            VariableKind::Integer(a) => a.start = None,
            VariableKind::Boolean(a) => a.start = None,
            VariableKind::String(a) => a.start = None,
            VariableKind::Enumeration(a) => a.start = None,
        }
    }

    /// The element name: `Real`, `Integer`, `Boolean`, `String` or `Enumeration`.
    pub fn type_name(&self) -> &'static str {
        match self {
            VariableKind::Real(_) => "Real",
            VariableKind::Integer(_) => "Integer",
            VariableKind::Boolean(_) => "Boolean",
            VariableKind::String(_) => "String",
            VariableKind::Enumeration(_) => "Enumeration",
        }
    }
}

/// `<ModelStructure>`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ModelStructure {
    #[serde(
        rename = "Outputs",
        default,
        skip_serializing_if = "Unknowns::is_empty"
    )]
    pub outputs: Unknowns,
    #[serde(
        rename = "InitialUnknowns",
        default,
        skip_serializing_if = "Unknowns::is_empty"
    )]
    pub initial_unknowns: Unknowns,
}

/// A list of `<Unknown>` elements.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Unknowns {
    #[serde(rename = "Unknown", default)]
    pub unknowns: Vec<Unknown>,
}

impl Unknowns {
    fn is_empty(&self) -> bool {
        self.unknowns.is_empty()
    }
}

/// `<Unknown>`: a variable (1-based index into `ModelVariables`) and what it depends on.
///
/// `dependencies: None` means "depends on all knowns"; `Some(vec![])` means "on none".
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Unknown {
    #[serde(rename = "@index")]
    pub index: u32,
    #[serde(
        rename = "@dependencies",
        default,
        skip_serializing_if = "Option::is_none",
        with = "xml::index_list"
    )]
    pub dependencies: Option<Vec<u32>>,
}

impl ModelDescription {
    /// The variable at a 1-based `ModelVariables` index.
    pub fn variable_at(&self, index: u32) -> Option<&ScalarVariable> {
        let position = usize::try_from(index).ok()?.checked_sub(1)?;
        self.model_variables.variables.get(position)
    }
}
