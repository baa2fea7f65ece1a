//! The modelDescription of a model, generated from its own variable table.
//!
//! The binary builds it at `fmi2Instantiate` to know its GUID, and the packager
//! builds it with the same function to write `modelDescription.xml`, so the two
//! cannot disagree.

use model_description::{
    BaseUnit, Category, CoSimulation, DefaultExperiment, LogCategories, ModelDescription,
    ModelStructure, ModelVariables, Unit, UnitDefinitions, Unknown, Unknowns, VariableKind,
};

use crate::{Model, ModelInfo, Variable, LOG_CATEGORIES};

/// Our units and their SI decomposition. A variable's unit must be one of these.
fn base_unit(name: &str) -> Option<BaseUnit> {
    let si = |kg, m, s, a, k| BaseUnit {
        kg,
        m,
        s,
        a,
        k,
        ..BaseUnit::default()
    };
    Some(match name {
        "1" => BaseUnit::default(),
        "s" => si(0, 0, 1, 0, 0),
        "V" => si(1, 2, -3, -1, 0),
        "K" => si(0, 0, 0, 0, 1),
        "degC" => BaseUnit {
            k: 1,
            offset: Some(273.15),
            ..BaseUnit::default()
        },
        "W" => si(1, 2, -3, 0, 0),
        "W/K" => si(1, 2, -3, 0, -1),
        "J/K" => si(1, 2, -2, 0, -1),
        "J/(kg.K)" => si(0, 2, -2, 0, -1),
        "kg/m3" => si(1, -3, 0, 0, 0),
        "m3/s" => si(0, 3, -1, 0, 0),
        "m3/(s.V)" => BaseUnit {
            kg: -1,
            m: 1,
            s: 2,
            a: 1,
            ..BaseUnit::default()
        },
        "W/V2" => si(-1, -2, 3, 2, 0),
        "1/V" => BaseUnit {
            kg: -1,
            m: -2,
            s: 3,
            a: 1,
            ..BaseUnit::default()
        },
        "1/s" => si(0, 0, -1, 0, 0),
        "V/s" => si(1, 2, -4, -1, 0),
        "V.s" => si(1, 2, -2, -1, 0),
        _ => return None,
    })
}

/// Error in a model's own table: a programming error, reported by the packager and at instantiation.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    #[error("variable {name:?} uses unit {unit:?}, which the runtime does not define")]
    UnknownUnit { name: String, unit: String },
    #[error("the {kind} value references are not 0..{count} without gaps")]
    SparseValueReferences { kind: &'static str, count: usize },
    #[error("output {name:?} depends on Real value reference {vr}, which is not an input")]
    BadDependency { name: String, vr: u32 },
    #[error(transparent)]
    Xml(#[from] model_description::XmlError),
    #[error("an Enumeration variable has no FMI 3.0 form here")]
    NoFmi3Form,
}

/// Checks that each type's value references are exactly 0..n.
fn check_dense(variables: &[Variable]) -> Result<(), TableError> {
    for kind in ["Real", "Integer", "Boolean", "String"] {
        let mut refs: Vec<u32> = variables
            .iter()
            .filter(|v| v.scalar.kind.type_name() == kind)
            .map(|v| v.scalar.value_reference)
            .collect();
        refs.sort_unstable();
        if refs.iter().enumerate().any(|(i, &vr)| vr as usize != i) {
            return Err(TableError::SparseValueReferences {
                kind,
                count: refs.len(),
            });
        }
    }
    Ok(())
}

/// Builds the complete description (with its derived GUID) of `M` for a configuration.
pub fn describe<M: Model>(config: &M::Config) -> Result<ModelDescription, TableError> {
    let variables = M::variables(config);
    describe_table(&M::INFO, &variables)
}

/// The FMI 3.0 description of the same table: the FMI 2.0 one in FMI 3.0's form, and the
/// table's array variables ([`crate::variables::arrays`]) after every other variable, in
/// the order the runtime numbers them.
pub fn describe_fmi3<M: Model>(
    config: &M::Config,
) -> Result<model_description::fmi3::ModelDescription, TableError> {
    let variables = M::variables(config);
    let fmi2 = describe_table(&M::INFO, &variables)?;
    let mut description = model_description::fmi3::ModelDescription::from_fmi2(&fmi2)
        .ok_or(TableError::NoFmi3Form)?;
    for (name, elements) in crate::variables::arrays(&variables) {
        let names = |position: usize| &variables[position].scalar.name;
        let text = format!(
            "{} to {} as one array",
            names(elements[0]),
            names(elements[elements.len() - 1])
        );
        // A table variable's FMI 3.0 value reference is its 1-based position.
        let references: Vec<u32> = elements.iter().map(|&p| p as u32 + 1).collect();
        description.add_array(name, text, &references);
    }
    Ok(description)
}

pub(crate) fn describe_table(
    info: &ModelInfo,
    variables: &[Variable],
) -> Result<ModelDescription, TableError> {
    check_dense(variables)?;
    let mut unit_names: Vec<&str> = Vec::new();
    for variable in variables {
        if let VariableKind::Real(real) = &variable.scalar.kind {
            if let Some(unit) = real.unit.as_deref() {
                if base_unit(unit).is_none() {
                    return Err(TableError::UnknownUnit {
                        name: variable.scalar.name.clone(),
                        unit: unit.to_owned(),
                    });
                }
                if !unit_names.contains(&unit) {
                    unit_names.push(unit);
                }
            }
        }
    }
    unit_names.sort_unstable();

    // 1-based index of the Real input with a given value reference.
    let input_index = |vr: u32| {
        (1u32..).zip(variables).find_map(|(index, v)| {
            let is_real_input = v.scalar.causality == model_description::Causality::Input
                && matches!(v.scalar.kind, VariableKind::Real(_));
            (is_real_input && v.scalar.value_reference == vr).then_some(index)
        })
    };
    // At initialisation an output depends on the same inputs as within a step (every model
    // here starts from parameters, not from its initial inputs), and may depend on any of
    // the other knowns there, the parameters (initial = exact).
    let parameters: Vec<u32> = (1u32..)
        .zip(variables)
        .filter(|(_, v)| v.scalar.effective_initial() == Some(model_description::Initial::Exact))
        .map(|(index, _)| index)
        .collect();
    let mut outputs = Vec::new();
    let mut initial_unknowns = Vec::new();
    for (index, variable) in (1u32..).zip(variables) {
        if variable.scalar.causality != model_description::Causality::Output {
            continue;
        }
        let mut inputs = variable
            .depends_on
            .iter()
            .map(|&vr| {
                input_index(vr).ok_or(TableError::BadDependency {
                    name: variable.scalar.name.clone(),
                    vr,
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        inputs.sort_unstable();
        let mut knowns = [inputs.as_slice(), &parameters].concat();
        knowns.sort_unstable();
        outputs.push(Unknown {
            index,
            dependencies: Some(inputs),
        });
        initial_unknowns.push(Unknown {
            index,
            dependencies: Some(knowns),
        });
    }

    let mut description = ModelDescription {
        fmi_version: "2.0".to_owned(),
        model_name: info.model_name.to_owned(),
        guid: String::new(),
        description: Some(info.description.to_owned()),
        author: Some("thermo-fmu project".to_owned()),
        version: Some(env!("CARGO_PKG_VERSION").to_owned()),
        license: Some("MIT OR Apache-2.0".to_owned()),
        generation_tool: Some(format!("fmu-runtime {}", env!("CARGO_PKG_VERSION"))),
        variable_naming_convention: "flat".to_owned(),
        number_of_event_indicators: 0,
        co_simulation: CoSimulation {
            model_identifier: info.model_identifier.to_owned(),
            needs_execution_tool: false,
            can_handle_variable_communication_step_size: info
                .can_handle_variable_communication_step_size,
            can_interpolate_inputs: false,
            max_output_derivative_order: 0,
            can_run_asynchronuously: false,
            can_be_instantiated_only_once_per_process: info.single_instance,
            can_not_use_memory_management_functions: true,
            can_get_and_set_fmu_state: true,
            can_serialize_fmu_state: true,
            provides_directional_derivative: false,
        },
        unit_definitions: UnitDefinitions {
            units: unit_names
                .iter()
                .map(|&name| Unit {
                    name: name.to_owned(),
                    base_unit: base_unit(name),
                })
                .collect(),
        },
        log_categories: LogCategories {
            categories: LOG_CATEGORIES
                .iter()
                .map(|(name, text)| Category {
                    name: (*name).to_owned(),
                    description: Some((*text).to_owned()),
                })
                .collect(),
        },
        default_experiment: Some(DefaultExperiment {
            start_time: Some(0.0),
            stop_time: Some(info.default_stop_time),
            tolerance: None,
            step_size: Some(info.sample_time),
        }),
        model_variables: ModelVariables {
            variables: variables.iter().map(|v| v.scalar.clone()).collect(),
        },
        model_structure: ModelStructure {
            outputs: Unknowns { unknowns: outputs },
            initial_unknowns: Unknowns {
                unknowns: initial_unknowns,
            },
        },
    };
    description.guid = description.derive_guid()?;
    Ok(description)
}
