//! A model's variable table and the store of its current values.
//!
//! Each variable is a [`ScalarVariable`] of the schema plus, for outputs, the
//! value references of the inputs it depends on within a step (and so at initialisation). Value references
//! are dense per type (0, 1, 2, ... among the Reals, among the Booleans, ...), so
//! the store is four plain vectors indexed by value reference.

use model_description::{
    BooleanAttributes, Causality, Initial, IntegerAttributes, RealAttributes, ScalarVariable,
    StringAttributes, Variability, VariableKind,
};

/// One variable of a model's table.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    pub scalar: ScalarVariable,
    /// For an output: the Real value references of the inputs it depends on directly.
    pub depends_on: Vec<u32>,
    /// The FMI 3.0 array variable this Real output is an element of (the validity weights
    /// `w`), in table order; FMI 2.0 has the scalars only.
    pub array: Option<&'static str>,
}

/// The FMI 3.0 array variables of a table, in the order of their first elements: each
/// name with the table positions of its elements.
pub fn arrays(variables: &[Variable]) -> Vec<(&'static str, Vec<usize>)> {
    let mut arrays: Vec<(&'static str, Vec<usize>)> = Vec::new();
    for (position, variable) in variables.iter().enumerate() {
        let Some(name) = variable.array else { continue };
        match arrays.iter_mut().find(|(n, _)| *n == name) {
            Some((_, elements)) => elements.push(position),
            None => arrays.push((name, vec![position])),
        }
    }
    arrays
}

impl Variable {
    fn new(
        vr: u32,
        name: &str,
        description: &str,
        causality: Causality,
        variability: Variability,
        kind: VariableKind,
    ) -> Self {
        Variable {
            scalar: ScalarVariable {
                name: name.to_owned(),
                value_reference: vr,
                description: Some(description.to_owned()),
                causality,
                variability,
                initial: None,
                kind,
            },
            depends_on: Vec::new(),
            array: None,
        }
    }

    /// A Real's attributes; an empty `unit` declares none (its unit is then a parameter's, or none).
    fn real(unit: &str, start: Option<f64>) -> VariableKind {
        VariableKind::Real(RealAttributes {
            unit: (!unit.is_empty()).then(|| unit.to_owned()),
            start,
            ..RealAttributes::default()
        })
    }

    /// A continuous Real input with its start value.
    pub fn real_input(vr: u32, name: &str, unit: &str, start: f64, description: &str) -> Self {
        Self::new(
            vr,
            name,
            description,
            Causality::Input,
            Variability::Continuous,
            Self::real(unit, Some(start)),
        )
    }

    /// A continuous Real output, calculated by the model.
    pub fn real_output(vr: u32, name: &str, unit: &str, description: &str) -> Self {
        Self::new(
            vr,
            name,
            description,
            Causality::Output,
            Variability::Continuous,
            Self::real(unit, None),
        )
    }

    /// A fixed Real parameter (settable before initialisation ends).
    pub fn real_parameter(vr: u32, name: &str, unit: &str, start: f64, description: &str) -> Self {
        Self::new(
            vr,
            name,
            description,
            Causality::Parameter,
            Variability::Fixed,
            Self::real(unit, Some(start)),
        )
    }

    /// A fixed Boolean parameter.
    pub fn boolean_parameter(vr: u32, name: &str, start: bool, description: &str) -> Self {
        let kind = VariableKind::Boolean(BooleanAttributes { start: Some(start) });
        Self::new(
            vr,
            name,
            description,
            Causality::Parameter,
            Variability::Fixed,
            kind,
        )
    }

    /// A fixed Integer parameter.
    pub fn integer_parameter(vr: u32, name: &str, start: i32, description: &str) -> Self {
        let kind = VariableKind::Integer(IntegerAttributes {
            start: Some(start),
            ..IntegerAttributes::default()
        });
        Self::new(
            vr,
            name,
            description,
            Causality::Parameter,
            Variability::Fixed,
            kind,
        )
    }

    /// An Integer output, discrete as the standard requires (no start value).
    pub fn integer_output(vr: u32, name: &str, description: &str) -> Self {
        Self::new(
            vr,
            name,
            description,
            Causality::Output,
            Variability::Discrete,
            VariableKind::Integer(IntegerAttributes::default()),
        )
    }

    /// A Boolean output, discrete as the standard requires (no start value).
    pub fn boolean_output(vr: u32, name: &str, description: &str) -> Self {
        Self::new(
            vr,
            name,
            description,
            Causality::Output,
            Variability::Discrete,
            VariableKind::Boolean(BooleanAttributes { start: None }),
        )
    }

    /// A fixed String parameter.
    pub fn string_parameter(vr: u32, name: &str, start: &str, description: &str) -> Self {
        let kind = VariableKind::String(StringAttributes {
            start: Some(start.to_owned()),
        });
        Self::new(
            vr,
            name,
            description,
            Causality::Parameter,
            Variability::Fixed,
            kind,
        )
    }

    /// Declares the closed range `[min, max]` of a Real; values outside it are refused.
    pub fn range(mut self, min: f64, max: f64) -> Self {
        if let VariableKind::Real(real) = &mut self.scalar.kind {
            real.min = Some(min);
            real.max = Some(max);
        }
        self
    }

    /// Declares the closed range `[min, max]` of an Integer; values outside it are refused.
    pub fn integer_range(mut self, min: i32, max: i32) -> Self {
        if let VariableKind::Integer(integer) = &mut self.scalar.kind {
            integer.min = Some(min);
            integer.max = Some(max);
        }
        self
    }

    /// Declares a lower bound of a Real only.
    pub fn min(mut self, min: f64) -> Self {
        if let VariableKind::Real(real) = &mut self.scalar.kind {
            real.min = Some(min);
        }
        self
    }

    /// Declares the inputs (Real value references) an output depends on within a step.
    /// Makes this Real output an element of the FMI 3.0 array variable `name`.
    pub fn element_of(mut self, name: &'static str) -> Self {
        self.array = Some(name);
        self
    }

    pub fn depends_on(mut self, inputs: &[u32]) -> Self {
        self.depends_on = inputs.to_vec();
        self
    }

    /// Whether a master may set this variable in the current phase.
    pub(crate) fn settable(&self, initialized: bool) -> bool {
        let v = &self.scalar;
        match v.causality {
            Causality::Input => true,
            Causality::Parameter => !initialized || v.variability == Variability::Tunable,
            _ => !initialized && v.effective_initial() == Some(Initial::Approx),
        }
    }
}

/// The current values of every variable, indexed by value reference within each type.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Values {
    pub reals: Vec<f64>,
    pub integers: Vec<i32>,
    pub booleans: Vec<bool>,
    pub strings: Vec<String>,
}

impl Values {
    /// The value of `variable` in this store, as text for a message (a String quoted).
    pub fn text(&self, variable: &Variable) -> String {
        let vr = variable.scalar.value_reference as usize;
        match variable.scalar.kind {
            VariableKind::Real(_) => self.reals[vr].to_string(),
            VariableKind::Integer(_) | VariableKind::Enumeration(_) => {
                self.integers[vr].to_string()
            }
            VariableKind::Boolean(_) => self.booleans[vr].to_string(),
            VariableKind::String(_) => format!("{:?}", self.strings[vr]),
        }
    }

    /// Whether `variable` holds the same value in both stores (Reals bit for bit).
    pub fn same(&self, other: &Values, variable: &Variable) -> bool {
        let vr = variable.scalar.value_reference as usize;
        match variable.scalar.kind {
            VariableKind::Real(_) => self.reals[vr].to_bits() == other.reals[vr].to_bits(),
            VariableKind::Integer(_) | VariableKind::Enumeration(_) => {
                self.integers[vr] == other.integers[vr]
            }
            VariableKind::Boolean(_) => self.booleans[vr] == other.booleans[vr],
            VariableKind::String(_) => self.strings[vr] == other.strings[vr],
        }
    }

    /// The store holding every variable's start value (0, false or "" where it has none).
    pub fn from_starts(variables: &[Variable]) -> Self {
        let mut values = Values::default();
        for variable in variables {
            let vr = variable.scalar.value_reference as usize;
            match &variable.scalar.kind {
                VariableKind::Real(a) => place(&mut values.reals, vr, a.start.unwrap_or(0.0)),
                VariableKind::Integer(a) => place(&mut values.integers, vr, a.start.unwrap_or(0)),
                VariableKind::Enumeration(a) => {
                    place(&mut values.integers, vr, a.start.unwrap_or(0))
                }
                VariableKind::Boolean(a) => {
                    place(&mut values.booleans, vr, a.start.unwrap_or(false))
                }
                VariableKind::String(a) => {
                    place(&mut values.strings, vr, a.start.clone().unwrap_or_default())
                }
            }
        }
        values
    }

    #[inline]
    pub fn real(&self, vr: u32) -> f64 {
        self.reals[vr as usize]
    }

    #[inline]
    pub fn set_real(&mut self, vr: u32, value: f64) {
        self.reals[vr as usize] = value;
    }

    #[inline]
    pub fn integer(&self, vr: u32) -> i32 {
        self.integers[vr as usize]
    }

    #[inline]
    pub fn boolean(&self, vr: u32) -> bool {
        self.booleans[vr as usize]
    }

    #[inline]
    pub fn string(&self, vr: u32) -> &str {
        &self.strings[vr as usize]
    }
}

fn place<T: Clone + Default>(store: &mut Vec<T>, index: usize, value: T) {
    if store.len() <= index {
        store.resize(index + 1, T::default());
    }
    store[index] = value;
}
