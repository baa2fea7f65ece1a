//! The single global ARMAX plant model (seed paper, section 3.2):
//! `y = y_offset + H(z) u + G(z) v`, `T = 20 y`, sampled every 0.1 s.
//!
//! Two FMUs share this model and differ only in their name and default parameters:
//! [`ArmaxPlant`] with the paper's coefficients, and [`IdentifiedArmaxPlant`] with the
//! single model that the identification pipeline fits on the heating plant.
//!
//! Its coefficients are parameters `a1..an`, `bu0..`, `bv0..`, whose number and
//! defaults come from `resources/parameters.json`. At initialisation the poles are
//! checked (an unstable model is refused unless `allow_unstable`), and the history
//! starts either at rest under `u_start`, `v_start` (`start_in_equilibrium`, the
//! default) or at zero deviation from the offset, as if u = v = 0 had always held.
//! The initial state comes from parameters, so the outputs depend on an input at
//! initialisation only through a direct term (`bu0`, `bv0`), as within a step.

use std::marker::PhantomData;
use std::path::Path;

use fmu_runtime::{
    Model, ModelInfo, ModelResult, SampleClock, StateError, StateReader, StateWriter, StepOutcome,
    Values, Variable,
};
use multimodel::{pole_text, Armax, InformationVector, Regression};
use serde::{Deserialize, Serialize};

use crate::{operating_point, operating_point_parameters, DEGC_PER_VOLT, SAMPLE_TIME};

/// `resources/parameters.json` of the ARMAX plant.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmaxConfig {
    /// Where the coefficients come from (shown in the FMU's documentation).
    pub source: String,
    /// Output at zero input (V): the room temperature divided by 20 degC/V.
    pub y_offset: f64,
    /// `[a1, ..., an]` of `A(q) = 1 + a1 q^-1 + ...`.
    pub a: Vec<f64>,
    /// `[b0, b1, ...]` of the heater path `B_u(q)`.
    pub b_u: Vec<f64>,
    /// `[b0, b1, ...]` of the fan path `B_v(q)`.
    pub b_v: Vec<f64>,
}

/// Real value references.
pub mod vr {
    pub const U: u32 = 0;
    pub const V: u32 = 1;
    pub const Y: u32 = 2;
    pub const T: u32 = 3;
    pub const Y_OFFSET: u32 = 4;
    /// `u_start`, `v_start`.
    pub const U_START: u32 = 5;
    /// The coefficients follow: a1..an, then bu0.., then bv0...
    pub const FIRST_COEFFICIENT: u32 = 7;
    /// Boolean value references.
    pub const START_IN_EQUILIBRIUM: u32 = 0;
    pub const ALLOW_UNSTABLE: u32 = 1;
}

/// Where each coefficient sits among the Real value references.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Layout {
    na: usize,
    nbu: usize,
    nbv: usize,
}

impl Layout {
    fn of(config: &ArmaxConfig) -> Self {
        Layout {
            na: config.a.len(),
            nbu: config.b_u.len(),
            nbv: config.b_v.len(),
        }
    }

    /// `(name, polynomial, value reference)` of every coefficient, in order.
    fn coefficients(&self) -> impl Iterator<Item = (String, &'static str, u32)> {
        let named =
            |prefix: &'static str, polynomial: &'static str, indices: std::ops::Range<usize>| {
                indices.map(move |i| (format!("{prefix}{i}"), polynomial))
            };
        named("a", "denominator A(q)", 1..self.na + 1)
            .chain(named("bu", "heater numerator B_u(q)", 0..self.nbu))
            .chain(named("bv", "fan numerator B_v(q)", 0..self.nbv))
            .zip(vr::FIRST_COEFFICIENT..)
            .map(|((name, polynomial), vr)| (name, polynomial, vr))
    }

    fn read(&self, values: &Values) -> Armax {
        let all = |start: usize, n: usize| {
            (0..n)
                .map(|i| values.real(vr::FIRST_COEFFICIENT + (start + i) as u32))
                .collect()
        };
        Armax {
            a: all(0, self.na),
            b: vec![all(self.na, self.nbu), all(self.na + self.nbu, self.nbv)],
            intercept: 0.0,
        }
    }
}

/// What tells the FMUs of this model apart: name, identifier and description.
pub trait ArmaxVariant: std::fmt::Debug + 'static {
    const INFO: ModelInfo;
}

/// The paper's single model (section 3.2).
#[derive(Debug)]
pub struct Paper;

/// The single model identified on the heating plant.
#[derive(Debug)]
pub struct Identified;

impl ArmaxVariant for Paper {
    const INFO: ModelInfo = ModelInfo {
        model_name: "ArmaxPlant",
        model_identifier: "armax_plant",
        description: "Single global ARMAX model of the air heater (seed paper, section 3.2): y = y_offset + H(z) u + G(z) v, T = 20 y, sample time 0.1 s",
        ..IDENTIFIED_INFO
    };
}

const IDENTIFIED_INFO: ModelInfo = ModelInfo {
    model_name: "IdentifiedArmaxPlant",
    model_identifier: "identified_armax_plant",
    description: "Single global ARMAX model identified on the heating plant by the pipeline of the seed paper's section 3.2: y = y_offset + H(z) u + G(z) v, T = 20 y, sample time 0.1 s",
    sample_time: SAMPLE_TIME,
    default_stop_time: 300.0,
    can_handle_variable_communication_step_size: true,
    single_instance: false,
};

impl ArmaxVariant for Identified {
    const INFO: ModelInfo = IDENTIFIED_INFO;
}

/// The ARMAX plant with the paper's coefficients.
pub type ArmaxPlant = ArmaxModel<Paper>;
/// The ARMAX plant identified on the heating plant.
pub type IdentifiedArmaxPlant = ArmaxModel<Identified>;

#[derive(Debug)]
pub struct ArmaxModel<V: ArmaxVariant> {
    variant: PhantomData<V>,
    layout: Layout,
    /// Which inputs the modelDescription declares as direct feedthrough.
    declared_feedthrough: [bool; 2],
    regression: Regression,
    psi: InformationVector,
    /// `regression.free_response(psi)`, kept so that each sample computes it once.
    free_response: f64,
    clock: SampleClock<2>,
}

/// Error found at initialisation.
#[derive(Debug, thiserror::Error)]
pub enum ArmaxError {
    #[error("{name} = {value}: the modelDescription declares y independent of {input} within a step, so {name} must stay 0")]
    UndeclaredFeedthrough {
        name: &'static str,
        value: f64,
        input: &'static str,
    },
    #[error("the model is unstable: pole {pole} has modulus {modulus:.4} >= 1 (set allow_unstable to simulate it anyway)")]
    Unstable { pole: String, modulus: f64 },
    #[error("the configuration must give at least one coefficient in a, b_u and b_v")]
    EmptyPolynomial,
}

impl<V: ArmaxVariant> ArmaxModel<V> {
    fn inputs(values: &Values) -> [f64; 2] {
        [values.real(vr::U), values.real(vr::V)]
    }
}

impl<V: ArmaxVariant> Model for ArmaxModel<V> {
    const INFO: ModelInfo = V::INFO;

    type Config = ArmaxConfig;

    fn variables(config: &ArmaxConfig) -> Vec<Variable> {
        let feedthrough: Vec<u32> = [(vr::U, &config.b_u), (vr::V, &config.b_v)]
            .into_iter()
            .filter(|(_, b)| b.first().is_some_and(|&b0| b0 != 0.0))
            .map(|(input, _)| input)
            .collect();
        let mut variables = vec![
            Variable::real_input(vr::U, "u", "V", 0.0, "Heater voltage").range(0.0, 2.0),
            Variable::real_input(vr::V, "v", "V", 4.0, "Fan voltage (measured disturbance)")
                .range(3.0, 5.0),
            Variable::real_output(vr::Y, "y", "V", "Temperature sensor voltage")
                .depends_on(&feedthrough),
            Variable::real_output(vr::T, "T", "degC", "Air temperature, 20 y")
                .depends_on(&feedthrough),
            Variable::real_parameter(
                vr::Y_OFFSET,
                "y_offset",
                "V",
                config.y_offset,
                "Output at zero input (room temperature / 20 degC per V)",
            ),
        ];
        variables.extend(operating_point_parameters(vr::U_START));
        let defaults = config.a.iter().chain(&config.b_u).chain(&config.b_v);
        for ((name, polynomial, vr), &start) in Layout::of(config).coefficients().zip(defaults) {
            let description = format!("Coefficient of the {polynomial}, powers of q^-1");
            variables.push(Variable::real_parameter(
                vr,
                &name,
                "1",
                start,
                &description,
            ));
        }
        variables.push(Variable::boolean_parameter(
            vr::START_IN_EQUILIBRIUM,
            "start_in_equilibrium",
            true,
            "Start at rest under u_start and v_start (else at zero deviation from y_offset)",
        ));
        variables.push(Variable::boolean_parameter(
            vr::ALLOW_UNSTABLE,
            "allow_unstable",
            false,
            "Simulate the model even if a pole lies on or outside the unit circle",
        ));
        variables
    }

    fn new(config: &ArmaxConfig, _resources: &Path) -> ModelResult<Self> {
        if config.a.is_empty() || config.b_u.is_empty() || config.b_v.is_empty() {
            return Err(ArmaxError::EmptyPolynomial.into());
        }
        let model = Armax {
            a: config.a.clone(),
            b: vec![config.b_u.clone(), config.b_v.clone()],
            intercept: 0.0,
        };
        Ok(ArmaxModel {
            variant: PhantomData,
            layout: Layout::of(config),
            declared_feedthrough: [model.has_feedthrough(0), model.has_feedthrough(1)],
            psi: InformationVector::zeros(&model.lags()),
            free_response: 0.0,
            regression: model.regression(&model.lags()),
            clock: SampleClock::new(SAMPLE_TIME, 0.0),
        })
    }

    fn initialize(&mut self, start_time: f64, values: &mut Values) -> ModelResult<()> {
        let model = self.layout.read(values);
        for (input, (name, input_name)) in [("bu0", "u"), ("bv0", "v")].into_iter().enumerate() {
            if model.has_feedthrough(input) && !self.declared_feedthrough[input] {
                return Err(ArmaxError::UndeclaredFeedthrough {
                    name,
                    value: model.b[input][0],
                    input: input_name,
                }
                .into());
            }
        }
        if let Some(pole) = model.unstable_pole() {
            if !values.boolean(vr::ALLOW_UNSTABLE) {
                return Err(ArmaxError::Unstable {
                    pole: pole_text(&pole),
                    modulus: pole.norm(),
                }
                .into());
            }
        }
        if values.boolean(vr::START_IN_EQUILIBRIUM) {
            let rest = operating_point(values, vr::U_START);
            self.psi.fill(model.steady_state(&rest), &rest);
        } else {
            self.psi.fill(0.0, &[0.0, 0.0]);
        }
        self.regression = model.regression(&model.lags());
        self.free_response = self.regression.free_response(&self.psi);
        self.clock = SampleClock::new(SAMPLE_TIME, start_time);
        Ok(())
    }

    fn calculate_outputs(&mut self, values: &mut Values) {
        let current = Self::inputs(values);
        let y = values.real(vr::Y_OFFSET)
            + self.free_response
            + self
                .regression
                .feedthrough(&self.clock.inputs_in_force(current));
        values.set_real(vr::Y, y);
        values.set_real(vr::T, DEGC_PER_VOLT * y);
    }

    fn do_step(&mut self, time: f64, h: f64, values: &mut Values) -> ModelResult<StepOutcome> {
        let (regression, psi, free_response) =
            (&self.regression, &mut self.psi, &mut self.free_response);
        self.clock.step(time + h, Self::inputs(values), |sampled| {
            let y = *free_response + regression.feedthrough(sampled);
            psi.shift(y, sampled);
            *free_response = regression.free_response(psi);
        });
        Ok(StepOutcome::Continue)
    }

    fn save_state(&self, writer: &mut StateWriter) {
        self.clock.save(writer);
        writer.put_f64s(&self.psi.values);
    }

    fn restore_state(
        &mut self,
        reader: &mut StateReader,
        values: &Values,
    ) -> Result<(), StateError> {
        self.clock.restore(reader)?;
        self.psi.values = reader.get_f64s(self.psi.values.len())?;
        let model = self.layout.read(values);
        self.regression = model.regression(&model.lags());
        self.free_response = self.regression.free_response(&self.psi);
        Ok(())
    }
}
