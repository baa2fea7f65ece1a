//! FMI 3.0 `modelDescription.xml` for co-simulation FMUs, made from the FMI 2.0
//! description of the same model ([`ModelDescription::from_fmi2`]), so that the two
//! cannot disagree on anything but what the standards write differently:
//! - the GUID becomes the `instantiationToken`;
//! - `Real`, `Integer`, `Boolean` and `String` become `Float64`, `Int32`, `Boolean` and
//!   `String` elements, their attributes on the element (a String's start in `<Start>`);
//! - value references are one space in FMI 3.0 (FMI 2.0 numbers each type apart): a
//!   variable's is its 1-based position in the table, which is its FMI 2.0 index, and the
//!   independent variable `time`, which FMI 3.0 requires, is 0;
//! - `ModelStructure` lists `Output` and `InitialUnknown` elements whose `dependencies`
//!   are value references, the same numbers as FMI 2.0's indices;
//! - an FMI 3.0 array variable may stand beside the scalars it gathers
//!   ([`ModelDescription::add_array`]: the validity weights as one signal `w`).

use std::io::Write;

use quick_xml::events::{BytesDecl, Event};
use quick_xml::writer::ElementWriter;

use crate::{
    Category, Causality, DefaultExperiment, Initial, Unit, Unknown, Variability, VariableKind,
};

/// The value reference of the independent variable `time`.
pub const TIME: u32 = 0;

/// The root element of an FMI 3.0 co-simulation description.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelDescription {
    pub model_name: String,
    pub instantiation_token: String,
    pub description: Option<String>,
    pub author: Option<String>,
    pub version: Option<String>,
    pub license: Option<String>,
    pub generation_tool: Option<String>,
    pub co_simulation: CoSimulation,
    pub units: Vec<Unit>,
    pub log_categories: Vec<Category>,
    pub default_experiment: Option<DefaultExperiment>,
    pub variables: Vec<Variable>,
    pub outputs: Vec<Dependency>,
    pub initial_unknowns: Vec<Dependency>,
}

/// `<CoSimulation>`: what FMI 3.0 asks of a co-simulation FMU without event mode,
/// intermediate update or early return.
#[derive(Debug, Clone, PartialEq)]
pub struct CoSimulation {
    pub model_identifier: String,
    pub can_be_instantiated_only_once_per_process: bool,
    pub can_get_and_set_fmu_state: bool,
    pub can_serialize_fmu_state: bool,
    pub can_handle_variable_communication_step_size: bool,
    /// The model's own sample time, where it steps on a fixed grid.
    pub fixed_internal_step_size: Option<f64>,
}

/// One variable: its element is its type's.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    pub name: String,
    pub value_reference: u32,
    pub description: Option<String>,
    pub causality: Causality,
    pub variability: Variability,
    pub initial: Option<Initial>,
    pub kind: Kind,
    /// An array variable's number of elements (its `<Dimension start>`); `None`: a scalar.
    pub dimension: Option<usize>,
}

/// The variable's type and the attributes only it has.
#[derive(Debug, Clone, PartialEq)]
pub enum Kind {
    Float64 {
        unit: Option<String>,
        min: Option<f64>,
        max: Option<f64>,
        nominal: Option<f64>,
        start: Option<f64>,
    },
    Int32 {
        min: Option<i32>,
        max: Option<i32>,
        start: Option<i32>,
    },
    Boolean {
        start: Option<bool>,
    },
    String {
        start: Option<String>,
    },
}

/// An `<Output>` or `<InitialUnknown>`: a value reference and those it depends on
/// (`None`: on all).
#[derive(Debug, Clone, PartialEq)]
pub struct Dependency {
    pub value_reference: u32,
    pub dependencies: Option<Vec<u32>>,
}

/// The FMI 3.0 terms of a text written in FMI 2.0's (a log category's description).
pub fn in_fmi3_terms(text: &str) -> String {
    text.replace("fmi2", "fmi3")
}

impl ModelDescription {
    /// The FMI 3.0 description of the model `fmi2` describes. An Enumeration variable,
    /// which none of ours has, has no FMI 3.0 form here: `None`.
    pub fn from_fmi2(fmi2: &crate::ModelDescription) -> Option<ModelDescription> {
        let time = Variable {
            name: "time".to_owned(),
            value_reference: TIME,
            description: Some("Simulation time".to_owned()),
            causality: Causality::Independent,
            variability: Variability::Continuous,
            initial: None,
            dimension: None,
            kind: Kind::Float64 {
                unit: fmi2
                    .unit_definitions
                    .units
                    .iter()
                    .any(|unit| unit.name == "s")
                    .then(|| "s".to_owned()),
                min: None,
                max: None,
                nominal: None,
                start: None,
            },
        };
        let mut variables = vec![time];
        for (position, v) in fmi2.model_variables.variables.iter().enumerate() {
            let kind = match &v.kind {
                VariableKind::Real(a) => Kind::Float64 {
                    unit: a.unit.clone(),
                    min: a.min,
                    max: a.max,
                    nominal: a.nominal,
                    start: a.start,
                },
                VariableKind::Integer(a) => Kind::Int32 {
                    min: a.min,
                    max: a.max,
                    start: a.start,
                },
                VariableKind::Boolean(a) => Kind::Boolean { start: a.start },
                VariableKind::String(a) => Kind::String {
                    start: a.start.clone(),
                },
                VariableKind::Enumeration(_) => return None,
            };
            variables.push(Variable {
                name: v.name.clone(),
                value_reference: position as u32 + 1,
                description: v.description.clone(),
                causality: v.causality,
                variability: v.variability,
                initial: v.initial,
                kind,
                dimension: None,
            });
        }
        // FMI 2.0's indices are these value references.
        let dependencies = |unknowns: &[Unknown]| {
            unknowns
                .iter()
                .map(|u| Dependency {
                    value_reference: u.index,
                    dependencies: u.dependencies.clone(),
                })
                .collect()
        };
        let co = &fmi2.co_simulation;
        Some(ModelDescription {
            model_name: fmi2.model_name.clone(),
            instantiation_token: fmi2.guid.clone(),
            description: fmi2.description.clone(),
            author: fmi2.author.clone(),
            version: fmi2.version.clone(),
            license: fmi2.license.clone(),
            generation_tool: fmi2.generation_tool.clone(),
            co_simulation: CoSimulation {
                model_identifier: co.model_identifier.clone(),
                can_be_instantiated_only_once_per_process: co
                    .can_be_instantiated_only_once_per_process,
                can_get_and_set_fmu_state: co.can_get_and_set_fmu_state,
                can_serialize_fmu_state: co.can_serialize_fmu_state,
                can_handle_variable_communication_step_size: co
                    .can_handle_variable_communication_step_size,
                fixed_internal_step_size: None,
            },
            units: fmi2.unit_definitions.units.clone(),
            log_categories: fmi2
                .log_categories
                .categories
                .iter()
                .map(|c| Category {
                    name: c.name.clone(),
                    description: c.description.as_deref().map(in_fmi3_terms),
                })
                .collect(),
            default_experiment: fmi2.default_experiment.clone(),
            variables,
            outputs: dependencies(&fmi2.model_structure.outputs.unknowns),
            initial_unknowns: dependencies(&fmi2.model_structure.initial_unknowns.unknowns),
        })
    }

    /// Adds the Float64 output array `name` of the scalar outputs at `elements` (value
    /// references), after every other variable: its value reference is the next free one,
    /// its unit the first element's, and it depends on what any element depends on.
    pub fn add_array(&mut self, name: &str, description: String, elements: &[u32]) {
        let value_reference = self.variables.len() as u32;
        let unit = self
            .variables
            .iter()
            .find(|v| Some(&v.value_reference) == elements.first())
            .and_then(|v| match &v.kind {
                Kind::Float64 { unit, .. } => unit.clone(),
                _ => None,
            });
        self.variables.push(Variable {
            name: name.to_owned(),
            value_reference,
            description: Some(description),
            causality: Causality::Output,
            variability: Variability::Continuous,
            initial: None,
            kind: Kind::Float64 {
                unit,
                min: None,
                max: None,
                nominal: None,
                start: None,
            },
            dimension: Some(elements.len()),
        });
        for list in [&mut self.outputs, &mut self.initial_unknowns] {
            let mut union: Vec<u32> = list
                .iter()
                .filter(|d| elements.contains(&d.value_reference))
                .flat_map(|d| d.dependencies.clone().unwrap_or_default())
                .collect();
            union.sort_unstable();
            union.dedup();
            list.push(Dependency {
                value_reference,
                dependencies: Some(union),
            });
        }
    }

    /// The XML text, UTF-8, indented by two spaces, ending in a newline.
    pub fn to_xml(&self) -> String {
        let mut writer = quick_xml::Writer::new_with_indent(Vec::new(), b' ', 2);
        writer
            .write_event(Event::Decl(BytesDecl::new("1.0", Some("UTF-8"), None)))
            .expect("writing to memory");
        let co = &self.co_simulation;
        let root = writer
            .create_element("fmiModelDescription")
            .with_attribute(("fmiVersion", "3.0"))
            .with_attribute(("modelName", self.model_name.as_str()))
            .with_attribute(("instantiationToken", self.instantiation_token.as_str()));
        let root = optional(root, "description", &self.description);
        let root = optional(root, "author", &self.author);
        let root = optional(root, "version", &self.version);
        let root = optional(root, "license", &self.license);
        let root = optional(root, "generationTool", &self.generation_tool);
        root.with_attribute(("variableNamingConvention", "flat"))
            .write_inner_content(|w| {
                let element = w
                    .create_element("CoSimulation")
                    .with_attribute(("modelIdentifier", co.model_identifier.as_str()))
                    .with_attribute((
                        "canBeInstantiatedOnlyOncePerProcess",
                        flag(co.can_be_instantiated_only_once_per_process),
                    ))
                    .with_attribute(("canGetAndSetFMUState", flag(co.can_get_and_set_fmu_state)))
                    .with_attribute(("canSerializeFMUState", flag(co.can_serialize_fmu_state)))
                    .with_attribute((
                        "canHandleVariableCommunicationStepSize",
                        flag(co.can_handle_variable_communication_step_size),
                    ));
                optional(
                    element,
                    "fixedInternalStepSize",
                    &co.fixed_internal_step_size.map(number),
                )
                .with_attribute(("hasEventMode", "false"))
                .write_empty()?;
                if !self.units.is_empty() {
                    w.create_element("UnitDefinitions")
                        .write_inner_content(|w| {
                            self.units.iter().try_for_each(|unit| write_unit(w, unit))
                        })?;
                }
                if !self.log_categories.is_empty() {
                    w.create_element("LogCategories").write_inner_content(|w| {
                        self.log_categories.iter().try_for_each(|c| {
                            optional(
                                w.create_element("Category")
                                    .with_attribute(("name", c.name.as_str())),
                                "description",
                                &c.description,
                            )
                            .write_empty()
                            .map(drop)
                        })
                    })?;
                }
                if let Some(e) = &self.default_experiment {
                    let element = w.create_element("DefaultExperiment");
                    let element = optional(element, "startTime", &e.start_time.map(number));
                    let element = optional(element, "stopTime", &e.stop_time.map(number));
                    let element = optional(element, "tolerance", &e.tolerance.map(number));
                    optional(element, "stepSize", &e.step_size.map(number)).write_empty()?;
                }
                w.create_element("ModelVariables")
                    .write_inner_content(|w| {
                        self.variables.iter().try_for_each(|v| write_variable(w, v))
                    })?;
                w.create_element("ModelStructure")
                    .write_inner_content(|w| {
                        for (element, list) in [
                            ("Output", &self.outputs),
                            ("InitialUnknown", &self.initial_unknowns),
                        ] {
                            for d in list {
                                let e = w.create_element(element).with_attribute((
                                    "valueReference",
                                    d.value_reference.to_string().as_str(),
                                ));
                                let text = d.dependencies.as_ref().map(|list| {
                                    list.iter()
                                        .map(u32::to_string)
                                        .collect::<Vec<_>>()
                                        .join(" ")
                                });
                                optional(e, "dependencies", &text).write_empty()?;
                            }
                        }
                        Ok(())
                    })?;
                Ok(())
            })
            .expect("writing to memory");
        let mut text = String::from_utf8(writer.into_inner()).expect("the writer writes UTF-8");
        text.push('\n');
        text
    }
}

fn flag(value: bool) -> &'static str {
    if value {
        "true"
    } else {
        "false"
    }
}

/// A number as the shortest text that reads back as the same `f64` (xs:double's INF).
fn number(value: f64) -> String {
    match value {
        f64::INFINITY => "INF".to_owned(),
        f64::NEG_INFINITY => "-INF".to_owned(),
        _ => value.to_string(),
    }
}

/// `element` with the attribute `name` if `value` is there.
fn optional<'a, W: Write>(
    element: ElementWriter<'a, W>,
    name: &str,
    value: &Option<String>,
) -> ElementWriter<'a, W> {
    match value {
        Some(value) => element.with_attribute((name, value.as_str())),
        None => element,
    }
}

fn write_unit<W: Write>(w: &mut quick_xml::Writer<W>, unit: &Unit) -> std::io::Result<()> {
    let element = w
        .create_element("Unit")
        .with_attribute(("name", unit.name.as_str()));
    let Some(base) = &unit.base_unit else {
        return element.write_empty().map(drop);
    };
    element.write_inner_content(|w| {
        let mut e = w.create_element("BaseUnit");
        for (name, exponent) in [
            ("kg", base.kg),
            ("m", base.m),
            ("s", base.s),
            ("A", base.a),
            ("K", base.k),
        ] {
            if exponent != 0 {
                e = e.with_attribute((name, exponent.to_string().as_str()));
            }
        }
        let e = optional(e, "factor", &base.factor.map(number));
        optional(e, "offset", &base.offset.map(number))
            .write_empty()
            .map(drop)
    })?;
    Ok(())
}

fn write_variable<W: Write>(w: &mut quick_xml::Writer<W>, v: &Variable) -> std::io::Result<()> {
    let element = match &v.kind {
        Kind::Float64 { .. } => "Float64",
        Kind::Int32 { .. } => "Int32",
        Kind::Boolean { .. } => "Boolean",
        Kind::String { .. } => "String",
    };
    let e = w
        .create_element(element)
        .with_attribute(("name", v.name.as_str()))
        .with_attribute(("valueReference", v.value_reference.to_string().as_str()));
    let e = optional(e, "description", &v.description)
        .with_attribute(("causality", causality(v.causality)))
        .with_attribute(("variability", variability(v.variability)));
    let e = optional(e, "initial", &v.initial.map(|i| initial(i).to_owned()));
    match &v.kind {
        Kind::Float64 {
            unit,
            min,
            max,
            nominal,
            start,
        } => {
            let e = optional(e, "unit", unit);
            let e = optional(e, "min", &min.map(number));
            let e = optional(e, "max", &max.map(number));
            let e = optional(e, "nominal", &nominal.map(number));
            let e = optional(e, "start", &start.map(number));
            match v.dimension {
                None => drop(e.write_empty()?),
                Some(n) => drop(e.write_inner_content(|w| {
                    w.create_element("Dimension")
                        .with_attribute(("start", n.to_string().as_str()))
                        .write_empty()
                        .map(drop)
                })?),
            }
        }
        Kind::Int32 { min, max, start } => {
            let e = optional(e, "min", &min.map(|x| x.to_string()));
            let e = optional(e, "max", &max.map(|x| x.to_string()));
            optional(e, "start", &start.map(|x| x.to_string())).write_empty()?;
        }
        Kind::Boolean { start } => {
            optional(e, "start", &start.map(|x| flag(x).to_owned())).write_empty()?;
        }
        Kind::String { start: None } => {
            e.write_empty()?;
        }
        Kind::String { start: Some(start) } => {
            e.write_inner_content(|w| {
                w.create_element("Start")
                    .with_attribute(("value", start.as_str()))
                    .write_empty()
                    .map(drop)
            })?;
        }
    }
    Ok(())
}

fn causality(c: Causality) -> &'static str {
    match c {
        Causality::Parameter => "parameter",
        Causality::CalculatedParameter => "calculatedParameter",
        Causality::Input => "input",
        Causality::Output => "output",
        Causality::Local => "local",
        Causality::Independent => "independent",
    }
}

fn variability(v: Variability) -> &'static str {
    match v {
        Variability::Constant => "constant",
        Variability::Fixed => "fixed",
        Variability::Tunable => "tunable",
        Variability::Discrete => "discrete",
        Variability::Continuous => "continuous",
    }
}

fn initial(i: Initial) -> &'static str {
    match i {
        Initial::Exact => "exact",
        Initial::Approx => "approx",
        Initial::Calculated => "calculated",
    }
}
