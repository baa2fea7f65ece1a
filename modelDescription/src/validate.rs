//! The rules of FMI 2.0 (section 2.2) that a co-simulation description must obey,
//! as the standard states them and as fmpy's validation checks them.

use std::collections::{HashMap, HashSet};
use std::fmt;

use crate::{
    Causality, Initial, ModelDescription, ScalarVariable, Unknown, Variability, VariableKind,
};

/// One broken rule: where it is broken and how.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    pub location: String,
    pub message: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.location, self.message)
    }
}

/// What `initial` may be for a causality/variability pair: the default and the allowed
/// values, or `None` when the pair itself is not allowed (FMI 2.0, section 2.2.7).
fn initial_rule(
    causality: Causality,
    variability: Variability,
) -> Option<(Option<Initial>, &'static [Initial])> {
    use Causality as C;
    use Initial::*;
    use Variability as V;
    match (causality, variability) {
        (C::Output | C::Local, V::Constant) => Some((Some(Exact), &[Exact])),
        (C::Parameter, V::Fixed | V::Tunable) => Some((Some(Exact), &[Exact])),
        (C::CalculatedParameter | C::Local, V::Fixed | V::Tunable) => {
            Some((Some(Calculated), &[Calculated, Approx]))
        }
        (C::Input, V::Discrete | V::Continuous) => Some((None, &[])),
        (C::Output | C::Local, V::Discrete | V::Continuous) => {
            Some((Some(Calculated), &[Calculated, Exact, Approx]))
        }
        (C::Independent, V::Continuous) => Some((None, &[])),
        _ => None,
    }
}

impl ScalarVariable {
    /// The `initial` value in force: the declared one, or the default for its causality and variability.
    pub fn effective_initial(&self) -> Option<Initial> {
        self.initial.or_else(|| {
            initial_rule(self.causality, self.variability).and_then(|(default, _)| default)
        })
    }
}

struct Checker<'a> {
    description: &'a ModelDescription,
    problems: Vec<Problem>,
}

impl Checker<'_> {
    fn report(&mut self, location: impl Into<String>, message: impl Into<String>) {
        self.problems.push(Problem {
            location: location.into(),
            message: message.into(),
        });
    }

    fn header(&mut self) {
        let d = self.description;
        if d.fmi_version != "2.0" {
            self.report(
                "fmiModelDescription",
                format!("fmiVersion is {:?}, expected \"2.0\"", d.fmi_version),
            );
        }
        if d.model_name.trim().is_empty() {
            self.report("fmiModelDescription", "modelName is empty");
        }
        if d.guid.trim().is_empty() {
            self.report("fmiModelDescription", "guid is empty");
        }
        if !matches!(d.variable_naming_convention.as_str(), "flat" | "structured") {
            self.report(
                "fmiModelDescription",
                "variableNamingConvention must be \"flat\" or \"structured\"",
            );
        }
        let id = &d.co_simulation.model_identifier;
        let is_c_identifier = id
            .chars()
            .next()
            .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && id.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        if !is_c_identifier {
            self.report(
                "CoSimulation",
                format!("modelIdentifier {id:?} is not a valid C identifier"),
            );
        }
        if let Some(experiment) = &d.default_experiment {
            if let (Some(start), Some(stop)) = (experiment.start_time, experiment.stop_time) {
                if stop < start {
                    self.report(
                        "DefaultExperiment",
                        format!("stopTime {stop} is before startTime {start}"),
                    );
                }
            }
            if experiment.step_size.is_some_and(|h| h.is_nan() || h <= 0.0) {
                self.report("DefaultExperiment", "stepSize must be positive");
            }
            if experiment
                .tolerance
                .is_some_and(|tol| tol.is_nan() || tol <= 0.0)
            {
                self.report("DefaultExperiment", "tolerance must be positive");
            }
        }
        let mut categories = HashSet::new();
        for category in &d.log_categories.categories {
            if !categories.insert(category.name.as_str()) {
                self.report(
                    "LogCategories",
                    format!("category {:?} is declared twice", category.name),
                );
            }
        }
        let mut units = HashSet::new();
        for unit in &d.unit_definitions.units {
            if !units.insert(unit.name.as_str()) {
                self.report(
                    "UnitDefinitions",
                    format!("unit {:?} is declared twice", unit.name),
                );
            }
        }
    }

    fn variables(&mut self) {
        let d = self.description;
        let units: HashSet<&str> = d
            .unit_definitions
            .units
            .iter()
            .map(|u| u.name.as_str())
            .collect();
        let mut names = HashSet::new();
        let mut references = HashMap::new();
        for variable in &d.model_variables.variables {
            let at = format!("variable {:?}", variable.name);
            if variable.name.trim().is_empty() {
                self.report(&at, "name is empty");
            }
            if !names.insert(variable.name.as_str()) {
                self.report(&at, "name is not unique");
            }
            if let Some(other) = references.insert(
                (variable.kind.type_name(), variable.value_reference),
                &variable.name,
            ) {
                self.report(
                    &at,
                    format!(
                        "{} valueReference {} is also used by {other:?}",
                        variable.kind.type_name(),
                        variable.value_reference
                    ),
                );
            }
            self.combination(&at, variable);
            self.values(&at, variable, &units);
        }
    }

    fn combination(&mut self, at: &str, variable: &ScalarVariable) {
        let Some((_, allowed)) = initial_rule(variable.causality, variable.variability) else {
            self.report(
                at,
                format!(
                    "causality {:?} with variability {:?} is not allowed",
                    variable.causality, variable.variability
                ),
            );
            return;
        };
        if variable.variability == Variability::Continuous
            && !matches!(variable.kind, VariableKind::Real(_))
        {
            self.report(
                at,
                format!(
                    "a {} variable cannot be continuous",
                    variable.kind.type_name()
                ),
            );
        }
        match variable.initial {
            Some(initial) if !allowed.contains(&initial) => self.report(
                at,
                format!(
                    "initial {initial:?} is not allowed with causality {:?} and variability {:?}",
                    variable.causality, variable.variability
                ),
            ),
            _ => {}
        }
        let needs_start = variable.causality == Causality::Input
            || matches!(
                variable.effective_initial(),
                Some(Initial::Exact | Initial::Approx)
            );
        let forbids_start = variable.causality == Causality::Independent
            || variable.effective_initial() == Some(Initial::Calculated);
        if needs_start && !variable.kind.has_start() {
            self.report(at, "needs a start value");
        }
        if forbids_start && variable.kind.has_start() {
            self.report(at, "must not have a start value (initial is calculated)");
        }
    }

    fn values(&mut self, at: &str, variable: &ScalarVariable, units: &HashSet<&str>) {
        match &variable.kind {
            VariableKind::Real(real) => {
                if let Some(unit) = &real.unit {
                    if !units.contains(unit.as_str()) {
                        self.report(at, format!("unit {unit:?} is not in UnitDefinitions"));
                    }
                }
                self.range(at, real.min, real.max, real.start);
                if real.start.is_some_and(f64::is_nan) {
                    self.report(at, "start is NaN");
                }
            }
            VariableKind::Integer(integer) => {
                self.range(at, integer.min, integer.max, integer.start)
            }
            VariableKind::Enumeration(enumeration) => {
                self.range(at, enumeration.min, enumeration.max, enumeration.start)
            }
            VariableKind::Boolean(_) | VariableKind::String(_) => {}
        }
    }

    fn range<T: PartialOrd + fmt::Display + Copy>(
        &mut self,
        at: &str,
        min: Option<T>,
        max: Option<T>,
        start: Option<T>,
    ) {
        if let (Some(min), Some(max)) = (min, max) {
            if min > max {
                self.report(at, format!("min {min} is greater than max {max}"));
            }
        }
        if let Some(start) = start {
            if min.is_some_and(|min| start < min) || max.is_some_and(|max| start > max) {
                self.report(at, format!("start {start} is outside [min, max]"));
            }
        }
    }

    /// The 1-based indices of the variables that satisfy `keep`.
    fn indices(&self, keep: impl Fn(&ScalarVariable) -> bool) -> Vec<u32> {
        (1u32..)
            .zip(&self.description.model_variables.variables)
            .filter(|(_, variable)| keep(variable))
            .map(|(index, _)| index)
            .collect()
    }

    fn structure(&mut self) {
        let d = self.description;
        let outputs = self.indices(|v| v.causality == Causality::Output);
        self.unknowns(
            "Outputs",
            &d.model_structure.outputs.unknowns,
            &outputs,
            |v| v.causality == Causality::Input,
        );

        let initial_unknowns = self.indices(|v| {
            matches!(
                v.effective_initial(),
                Some(Initial::Approx | Initial::Calculated)
            ) && matches!(
                v.causality,
                Causality::Output | Causality::CalculatedParameter
            )
        });
        self.unknowns(
            "InitialUnknowns",
            &d.model_structure.initial_unknowns.unknowns,
            &initial_unknowns,
            |v| v.causality == Causality::Input || v.effective_initial() == Some(Initial::Exact),
        );
    }

    /// Checks one `ModelStructure` list: it holds exactly `expected`, in ascending order,
    /// and every dependency is a valid index of a variable that `may_depend_on` accepts.
    fn unknowns(
        &mut self,
        list: &str,
        unknowns: &[Unknown],
        expected: &[u32],
        may_depend_on: impl Fn(&ScalarVariable) -> bool,
    ) {
        let listed: Vec<u32> = unknowns.iter().map(|u| u.index).collect();
        if listed != expected {
            self.report(
                format!("ModelStructure/{list}"),
                format!("lists variables {listed:?}, the standard requires exactly {expected:?} in ascending order"),
            );
        }
        for unknown in unknowns {
            let at = format!("ModelStructure/{list}/Unknown index={}", unknown.index);
            if self.description.variable_at(unknown.index).is_none() {
                self.report(&at, "index is not a variable");
            }
            let dependencies = unknown.dependencies.as_deref().unwrap_or_default();
            if dependencies.windows(2).any(|pair| pair[0] >= pair[1]) {
                self.report(&at, "dependencies are not strictly ascending");
            }
            for &dependency in dependencies {
                match self.description.variable_at(dependency) {
                    None => self.report(&at, format!("dependency {dependency} is not a variable")),
                    Some(known) if !may_depend_on(known) => self.report(
                        &at,
                        format!(
                            "dependency {dependency} ({:?}) is not a known of this list",
                            known.name
                        ),
                    ),
                    Some(_) => {}
                }
            }
        }
    }
}

impl ModelDescription {
    /// Every rule this description breaks; empty when it is valid.
    pub fn validate(&self) -> Vec<Problem> {
        let mut checker = Checker {
            description: self,
            problems: Vec::new(),
        };
        checker.header();
        checker.variables();
        checker.structure();
        checker.problems
    }
}
