//! The multiple-model NARMAX plant (seed paper, sections 3.3 and 4): N local ARMAX
//! models blended by Gaussian validity functions on one shared information vector,
//! `y = y_offset + sum_i w_i(z(k)) f_i(psi)` (eq. 2.7, 3.2, 4.1, 4.2), `T = 20 y`.
//! It starts at rest under `u_start`, `v_start` (parameters), unless
//! `start_in_equilibrium` is false.
//!
//! Scheduling: the weights of the output at sample k are taken at
//! `z(k) = (u(k - scheduling_delay_u), v(k - scheduling_delay_v))` (Integer parameters, in
//! samples; [`multimodel::ScheduledModel`] runs the blend). With both delays 0 it is the
//! paper's `w_i(u(k), v(k))`, the operating point of eq. 4.1 as its Fig. 6 draws it, and
//! `y` depends on `u` and `v` within a step through the weights even where no local
//! model has a direct term. The past outputs in psi are the blended ones.
//!
//! The interface has a fixed shape, taken from `resources/parameters.json`: N local
//! models with up to `na` denominator and `nbu`, `nbv` numerator coefficients each (shorter
//! models are padded with zeros). Every coefficient, each centre `u_c<i>`, `v_c<i>`,
//! `sigma_u`, `sigma_v`, `y_offset` and the scheduling delays is a parameter.
//! `parameter_file` replaces them all at initialisation with another set that fits the
//! shape: a file name in `resources/` (`paper.json` holds the paper's section 3.3 models
//! verbatim, scheduled at the same sample) or an absolute path. A set of fewer models than
//! the interface fills the first ones; the parameters of the others read 0, and so do
//! their weights.
//! Every local model's poles are checked at initialisation; an unstable one is refused,
//! naming it and its pole, unless `allow_unstable` is set (the paper's H21 is unstable).

use std::path::{Path, PathBuf};

use crate::parameter_set::{self, ParameterError};

use fmu_runtime::{
    Model, ModelInfo, ModelResult, SampleClock, StateError, StateReader, StateWriter, StepOutcome,
    Values, Variable,
};
use multimodel::{equilibrium, pole_text, Armax, ScheduledModel, SchedulingDelays, Validity};
use serde::{Deserialize, Serialize};

use crate::{operating_point, operating_point_parameters, DEGC_PER_VOLT, SAMPLE_TIME};

/// One local model of the parameter file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocalModelConfig {
    /// A name for messages (the paper's H11, H12, H21, H22).
    pub name: String,
    /// The centre of its validity function.
    pub u_c: f64,
    pub v_c: f64,
    /// `[a1, ...]`, `[b_u0, ...]`, `[b_v0, ...]` in powers of q^-1, and the intercept.
    pub a: Vec<f64>,
    pub b_u: Vec<f64>,
    pub b_v: Vec<f64>,
    #[serde(default)]
    pub intercept: f64,
}

/// `resources/parameters.json` of the NARMAX plant, and any file `parameter_file` names.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NarmaxConfig {
    /// Where the parameters come from (shown in the FMU's documentation).
    pub source: String,
    /// Output at zero deviation (V).
    pub y_offset: f64,
    pub sigma_u: f64,
    pub sigma_v: f64,
    /// Samples back along u and v at which the weights are taken (absent: 0, the paper's).
    #[serde(default)]
    pub scheduling_delay_u: usize,
    #[serde(default)]
    pub scheduling_delay_v: usize,
    pub models: Vec<LocalModelConfig>,
}

impl NarmaxConfig {
    /// The set as a whole, checked: its local models, validity functions and scheduling
    /// delays (for a model that runs a set as it stands, as the MPC's prediction does).
    /// Every number must be finite, both widths positive, the delays within
    /// [`MAX_SCHEDULING_DELAY`], every local model stable, and there must be a model.
    pub fn blend(&self) -> Result<(Vec<Armax>, Validity, SchedulingDelays), NarmaxError> {
        if self.models.is_empty() {
            return Err(NarmaxError::NoModels);
        }
        let finite = |name: String, value: f64| {
            if value.is_finite() {
                Ok(())
            } else {
                Err(ParameterError::NotFinite { name, value })
            }
        };
        for (name, value) in [("sigma_u", self.sigma_u), ("sigma_v", self.sigma_v)] {
            finite(name.to_owned(), value)?;
            if value <= 0.0 {
                return Err(ParameterError::Sigma {
                    name: name.to_owned(),
                    value,
                }
                .into());
            }
        }
        finite("y_offset".to_owned(), self.y_offset)?;
        for model in &self.models {
            let numbers = [model.u_c, model.v_c, model.intercept]
                .into_iter()
                .chain(model.a.iter().chain(&model.b_u).chain(&model.b_v).copied());
            for value in numbers {
                finite(
                    format!("a centre or coefficient of local model {}", model.name),
                    value,
                )?;
            }
        }
        let delays = self.scheduling_delays()?;
        let locals: Vec<Armax> = self
            .models
            .iter()
            .map(|m| Armax {
                a: m.a.clone(),
                b: vec![m.b_u.clone(), m.b_v.clone()],
                intercept: m.intercept,
            })
            .collect();
        for (index, (local, model)) in locals.iter().zip(&self.models).enumerate() {
            if let Some(pole) = local.unstable_pole() {
                return Err(NarmaxError::Unstable {
                    index: index + 1,
                    name: model.name.clone(),
                    pole: pole_text(&pole),
                    modulus: pole.norm(),
                });
            }
        }
        let validity = Validity {
            centres: self.models.iter().map(|m| [m.u_c, m.v_c]).collect(),
            sigma: [self.sigma_u, self.sigma_v],
        };
        Ok((locals, validity, delays))
    }

    /// The scheduling delays, within [`MAX_SCHEDULING_DELAY`]; one past it is named as the
    /// file gives it (an Integer parameter would hold it clamped).
    pub fn scheduling_delays(&self) -> Result<SchedulingDelays, NarmaxError> {
        for (name, delay) in [
            ("scheduling_delay_u", self.scheduling_delay_u),
            ("scheduling_delay_v", self.scheduling_delay_v),
        ] {
            if delay > MAX_SCHEDULING_DELAY {
                return Err(NarmaxError::SchedulingDelay {
                    name,
                    value: delay as i128,
                });
            }
        }
        Ok(SchedulingDelays {
            u: self.scheduling_delay_u,
            v: self.scheduling_delay_v,
        })
    }
}

/// The longest scheduling delay accepted (samples): 10 s.
pub const MAX_SCHEDULING_DELAY: usize = 100;

/// The fixed shape of the interface.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Shape {
    models: usize,
    na: usize,
    nbu: usize,
    nbv: usize,
}

/// Real value references: inputs, outputs, global parameters, then per model.
mod vr {
    pub const U: u32 = 0;
    pub const V: u32 = 1;
    pub const Y: u32 = 2;
    pub const T: u32 = 3;
    /// The weights w1..wN follow T.
    pub const FIRST_WEIGHT: u32 = 4;
    /// Integer, Boolean and String value references.
    pub const SCHEDULING_DELAY_U: u32 = 0;
    pub const SCHEDULING_DELAY_V: u32 = 1;
    pub const START_IN_EQUILIBRIUM: u32 = 0;
    pub const ALLOW_UNSTABLE: u32 = 1;
    pub const PARAMETER_FILE: u32 = 0;
}

impl Shape {
    fn of(config: &NarmaxConfig) -> Self {
        let longest = |length: fn(&LocalModelConfig) -> usize| {
            config.models.iter().map(length).max().unwrap_or(0)
        };
        Shape {
            models: config.models.len(),
            na: longest(|m| m.a.len()),
            nbu: longest(|m| m.b_u.len()).max(1),
            nbv: longest(|m| m.b_v.len()).max(1),
        }
    }

    fn y_offset(&self) -> u32 {
        vr::FIRST_WEIGHT + self.models as u32
    }

    fn sigma_u(&self) -> u32 {
        self.y_offset() + 1
    }

    fn sigma_v(&self) -> u32 {
        self.y_offset() + 2
    }

    fn per_model(&self) -> u32 {
        (3 + self.na + self.nbu + self.nbv) as u32
    }

    /// The first value reference of model `i`: `u_c, v_c, c, a.., bu.., bv..`.
    fn model_start(&self, i: usize) -> u32 {
        self.y_offset() + 3 + i as u32 * self.per_model()
    }

    /// `u_start`, `v_start` follow the last model.
    fn u_start(&self) -> u32 {
        self.model_start(self.models)
    }

    /// `(name, unit, description)` of every Real parameter, in value-reference order from
    /// `y_offset`: the global ones, then each model's `u_c, v_c, c, a.., bu.., bv..`.
    fn parameters(&self) -> Vec<(String, &'static str, String)> {
        let mut list = vec![
            (
                "y_offset".to_owned(),
                "V",
                "Output at zero deviation (room temperature / 20 degC per V)".to_owned(),
            ),
            (
                "sigma_u".to_owned(),
                "V",
                "Width of the validity functions along u (eq. 4.1)".to_owned(),
            ),
            (
                "sigma_v".to_owned(),
                "V",
                "Width of the validity functions along v (eq. 4.1)".to_owned(),
            ),
        ];
        for n in 1..=self.models {
            list.push((
                format!("u_c{n}"),
                "V",
                format!("Centre of validity function {n} along u"),
            ));
            list.push((
                format!("v_c{n}"),
                "V",
                format!("Centre of validity function {n} along v"),
            ));
            list.push((
                format!("m{n}_c"),
                "V",
                format!("Intercept of local model {n}"),
            ));
            let coefficient = |prefix: &str, k: usize, polynomial: &str| {
                (
                    format!("m{n}_{prefix}{k}"),
                    "1",
                    format!("Local model {n}: coefficient of {polynomial}, powers of q^-1"),
                )
            };
            list.extend((1..=self.na).map(|k| coefficient("a", k, "A(q)")));
            list.extend((0..self.nbu).map(|k| coefficient("bu", k, "B_u(q)")));
            list.extend((0..self.nbv).map(|k| coefficient("bv", k, "B_v(q)")));
        }
        list
    }

    /// Whether a parameter set fits this interface (it may have fewer models).
    fn check(&self, config: &NarmaxConfig, origin: &str) -> Result<(), NarmaxError> {
        let other = Shape::of(config);
        if other.models > self.models
            || other.na > self.na
            || other.nbu > self.nbu
            || other.nbv > self.nbv
        {
            return Err(NarmaxError::Shape {
                origin: origin.to_owned(),
                found: format!(
                    "{} models, up to {} / {} / {}",
                    other.models, other.na, other.nbu, other.nbv
                ),
                expected: format!(
                    "{} models, up to {} / {} / {}",
                    self.models, self.na, self.nbu, self.nbv
                ),
            });
        }
        Ok(())
    }

    fn padded(values: &[f64], length: usize) -> impl Iterator<Item = f64> + '_ {
        values
            .iter()
            .copied()
            .chain(std::iter::repeat(0.0))
            .take(length)
    }

    /// Writes a parameter set into the values (after [`Shape::check`]); the models it
    /// does not have read 0.
    fn write(&self, config: &NarmaxConfig, values: &mut Values) {
        values.set_real(self.y_offset(), config.y_offset);
        values.set_real(self.sigma_u(), config.sigma_u);
        values.set_real(self.sigma_v(), config.sigma_v);
        let delay = |d: usize| i32::try_from(d).unwrap_or(i32::MAX);
        values.integers[vr::SCHEDULING_DELAY_U as usize] = delay(config.scheduling_delay_u);
        values.integers[vr::SCHEDULING_DELAY_V as usize] = delay(config.scheduling_delay_v);
        for vr in self.model_start(config.models.len())..self.u_start() {
            values.set_real(vr, 0.0);
        }
        for (i, model) in config.models.iter().enumerate() {
            let numbers = [model.u_c, model.v_c, model.intercept]
                .into_iter()
                .chain(Self::padded(&model.a, self.na))
                .chain(Self::padded(&model.b_u, self.nbu))
                .chain(Self::padded(&model.b_v, self.nbv));
            for (vr, x) in (self.model_start(i)..).zip(numbers) {
                values.set_real(vr, x);
            }
        }
    }

    /// The first `models` local models and their validity functions in the values.
    fn read(&self, values: &Values, models: usize) -> (Vec<Armax>, Validity) {
        let mut locals = Vec::with_capacity(models);
        let mut centres = Vec::with_capacity(models);
        for i in 0..models {
            let start = self.model_start(i);
            let take = |from: u32, n: usize| {
                (from..from + n as u32)
                    .map(|vr| values.real(vr))
                    .collect::<Vec<_>>()
            };
            centres.push([values.real(start), values.real(start + 1)]);
            let a_start = start + 3;
            let (bu_start, bv_start) = (
                a_start + self.na as u32,
                a_start + (self.na + self.nbu) as u32,
            );
            locals.push(Armax {
                a: take(a_start, self.na),
                b: vec![take(bu_start, self.nbu), take(bv_start, self.nbv)],
                intercept: values.real(start + 2),
            });
        }
        (
            locals,
            Validity {
                centres,
                sigma: [values.real(self.sigma_u()), values.real(self.sigma_v())],
            },
        )
    }
}

/// Error found at initialisation.
#[derive(Debug, thiserror::Error)]
pub enum NarmaxError {
    #[error("local model {index} ({name}) is unstable: pole {pole} has modulus {modulus:.4} >= 1 (set allow_unstable to simulate it anyway)")]
    Unstable {
        index: usize,
        name: String,
        pole: String,
        modulus: f64,
    },
    #[error(transparent)]
    Parameter(#[from] ParameterError),
    #[error("parameter file {origin} has {found}, this FMU's interface has at most {expected} (models, na / nbu / nbv)")]
    Shape {
        origin: String,
        found: String,
        expected: String,
    },
    #[error("the parameter file has no local models")]
    NoModels,
    #[error("at rest under u = {u}, v = {v} the blended model has no equilibrium (1 + sum w_i A_i(1) = 0)")]
    NoEquilibrium { u: f64, v: f64 },
    #[error("the validity functions give no weight at (u, v) = ({u}, {v}): with sigma_u = {sigma_u:?} and sigma_v = {sigma_v:?} every regime's exponent overflows, so the widths are too narrow for the distance to the nearest centre")]
    NoWeight {
        u: f64,
        v: f64,
        sigma_u: f64,
        sigma_v: f64,
    },
    #[error("{name} = {value}: a scheduling delay is a whole number of samples from 0 to {MAX_SCHEDULING_DELAY}")]
    /// The value as the file or the parameter gave it (a file's may pass any Integer's range).
    SchedulingDelay { name: &'static str, value: i128 },
}

#[derive(Debug)]
pub struct NarmaxPlant {
    shape: Shape,
    /// Local model names, for messages: those of the shipped set, or of `parameter_file`'s
    /// (as many as the models in use: all of the interface's, or as many as that set has).
    names: Vec<String>,
    shipped_names: Vec<String>,
    resources: PathBuf,
    blend: ScheduledModel,
    clock: SampleClock<2>,
}

impl NarmaxPlant {
    fn inputs(values: &Values) -> [f64; 2] {
        [values.real(vr::U), values.real(vr::V)]
    }

    /// Loads the set `parameter_file` names, if any, into the values (and its model names).
    fn load_parameter_file(&mut self, values: &mut Values) -> Result<(), NarmaxError> {
        let Some((config, path)) = parameter_set::read::<NarmaxConfig>(
            &self.resources,
            values.string(vr::PARAMETER_FILE),
        )?
        else {
            return Ok(());
        };
        self.shape.check(&config, &path)?;
        config.scheduling_delays()?;
        self.shape.write(&config, values);
        self.names = config.models.iter().map(|m| m.name.clone()).collect();
        Ok(())
    }

    /// The scheduling delays in the values.
    fn delays(values: &Values) -> Result<SchedulingDelays, NarmaxError> {
        let delay = |name: &'static str, vr: u32| {
            let value = values.integer(vr);
            usize::try_from(value)
                .ok()
                .filter(|&d| d <= MAX_SCHEDULING_DELAY)
                .ok_or(NarmaxError::SchedulingDelay {
                    name,
                    value: value.into(),
                })
        };
        Ok(SchedulingDelays {
            u: delay("scheduling_delay_u", vr::SCHEDULING_DELAY_U)?,
            v: delay("scheduling_delay_v", vr::SCHEDULING_DELAY_V)?,
        })
    }

    /// The blend the values describe, at zero history.
    fn blend(&self, values: &Values) -> Result<(Vec<Armax>, ScheduledModel), NarmaxError> {
        let (locals, validity) = self.shape.read(values, self.names.len());
        let blend =
            ScheduledModel::at_rest(&locals, validity, Self::delays(values)?, 0.0, [0.0, 0.0]);
        Ok((locals, blend))
    }
}

impl Model for NarmaxPlant {
    const INFO: ModelInfo = ModelInfo {
        model_name: "NarmaxPlant",
        model_identifier: "narmax_plant",
        description: "Multiple-model NARMAX plant of the air heater (seed paper, sections 3.3 and 4): local ARMAX models blended by Gaussian validity functions of (u, v), T = 20 y, sample time 0.1 s",
        sample_time: SAMPLE_TIME,
        default_stop_time: 300.0,
        can_handle_variable_communication_step_size: true,
        single_instance: false,
    };

    type Config = NarmaxConfig;

    fn variables(config: &NarmaxConfig) -> Vec<Variable> {
        let shape = Shape::of(config);
        let inputs = [vr::U, vr::V];
        let mut variables = vec![
            Variable::real_input(vr::U, "u", "V", 0.0, "Heater voltage").range(0.0, 2.0),
            Variable::real_input(vr::V, "v", "V", 4.0, "Fan voltage (measured disturbance)")
                .range(3.0, 5.0),
            Variable::real_output(vr::Y, "y", "V", "Temperature sensor voltage")
                .depends_on(&inputs),
            Variable::real_output(vr::T, "T", "degC", "Air temperature, 20 y").depends_on(&inputs),
        ];
        for i in 0..shape.models {
            let name = format!("w{}", i + 1);
            let description = format!("Normalised weight of local model {} (eq. 4.2; 0 where the parameter set has fewer models)", i + 1);
            variables.push(
                Variable::real_output(vr::FIRST_WEIGHT + i as u32, &name, "1", &description)
                    .depends_on(&inputs)
                    .element_of("w"),
            );
        }
        let mut values = Values {
            reals: vec![0.0; shape.model_start(shape.models) as usize],
            integers: vec![0; 2],
            ..Values::default()
        };
        shape.write(config, &mut values);
        for ((name, unit, description), vr) in
            shape.parameters().into_iter().zip(shape.y_offset()..)
        {
            let parameter =
                Variable::real_parameter(vr, &name, unit, values.real(vr), &description);
            variables.push(if name.starts_with("sigma") {
                parameter.min(0.0)
            } else {
                parameter
            });
        }
        variables.extend(operating_point_parameters(shape.u_start()));
        for (vr, axis) in [(vr::SCHEDULING_DELAY_U, "u"), (vr::SCHEDULING_DELAY_V, "v")] {
            let description = format!("The weights of sample k are taken at {axis}(k - scheduling_delay_{axis}), in samples (0: the same sample's, the paper's; at most {MAX_SCHEDULING_DELAY})");
            variables.push(Variable::integer_parameter(
                vr,
                &format!("scheduling_delay_{axis}"),
                values.integers[vr as usize],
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
            "Simulate even if a local model has a pole on or outside the unit circle",
        ));
        variables.push(Variable::string_parameter(vr::PARAMETER_FILE, "parameter_file", "", "Replace every model parameter at initialisation with this set: a file in resources/ (paper.json: the paper's section 3.3) or an absolute path; empty: the parameters as set"));
        variables
    }

    fn new(config: &NarmaxConfig, resources: &Path) -> ModelResult<Self> {
        if config.models.is_empty() {
            return Err(NarmaxError::NoModels.into());
        }
        let shape = Shape::of(config);
        let mut values = Values {
            reals: vec![0.0; shape.model_start(shape.models) as usize],
            integers: vec![0; 2],
            ..Values::default()
        };
        shape.write(config, &mut values);
        let (locals, validity) = shape.read(&values, shape.models);
        Ok(NarmaxPlant {
            shape,
            names: config.models.iter().map(|m| m.name.clone()).collect(),
            shipped_names: config.models.iter().map(|m| m.name.clone()).collect(),
            resources: resources.to_owned(),
            blend: ScheduledModel::at_rest(
                &locals,
                validity,
                SchedulingDelays::SAME_SAMPLE,
                0.0,
                [0.0, 0.0],
            ),
            clock: SampleClock::new(SAMPLE_TIME, 0.0),
        })
    }

    fn initialize(&mut self, start_time: f64, values: &mut Values) -> ModelResult<()> {
        self.names = self.shipped_names.clone();
        self.load_parameter_file(values)?;
        let names = self.shape.parameters();
        parameter_set::check(
            values,
            self.shape.y_offset(),
            names.iter().map(|(name, _, _)| name.as_str()),
        )
        .map_err(NarmaxError::from)?;
        let (locals, mut blend) = self.blend(values)?;
        if !values.boolean(vr::ALLOW_UNSTABLE) {
            for (index, (local, name)) in locals.iter().zip(&self.names).enumerate() {
                if let Some(pole) = local.unstable_pole() {
                    return Err(NarmaxError::Unstable {
                        index: index + 1,
                        name: name.clone(),
                        pole: pole_text(&pole),
                        modulus: pole.norm(),
                    }
                    .into());
                }
            }
        }
        let start = operating_point(values, self.shape.u_start());
        let mut weights = vec![0.0; locals.len()];
        blend.validity.validity_weights(&start, &mut weights);
        if weights.iter().any(|w| !w.is_finite()) {
            let [sigma_u, sigma_v] = blend.validity.sigma;
            return Err(NarmaxError::NoWeight {
                u: start[0],
                v: start[1],
                sigma_u,
                sigma_v,
            }
            .into());
        }
        if values.boolean(vr::START_IN_EQUILIBRIUM) {
            let rest =
                equilibrium(&locals, &blend.validity, start).ok_or(NarmaxError::NoEquilibrium {
                    u: start[0],
                    v: start[1],
                })?;
            blend.rest(rest, start);
        }
        self.blend = blend;
        self.clock = SampleClock::new(SAMPLE_TIME, start_time);
        Ok(())
    }

    fn calculate_outputs(&mut self, values: &mut Values) {
        let inputs = self.clock.inputs_in_force(Self::inputs(values));
        let y = values.real(self.shape.y_offset()) + self.blend.output(inputs);
        values.set_real(vr::Y, y);
        values.set_real(vr::T, DEGC_PER_VOLT * y);
        let weights = self
            .blend
            .weights(inputs)
            .iter()
            .copied()
            .chain(std::iter::repeat(0.0));
        for (vr, w) in (vr::FIRST_WEIGHT..vr::FIRST_WEIGHT + self.shape.models as u32).zip(weights)
        {
            values.set_real(vr, w);
        }
    }

    fn do_step(&mut self, time: f64, h: f64, values: &mut Values) -> ModelResult<StepOutcome> {
        let NarmaxPlant { blend, clock, .. } = self;
        clock.step(time + h, Self::inputs(values), |sampled| {
            let y = blend.output(*sampled);
            blend.advance(y, *sampled);
        });
        Ok(StepOutcome::Continue)
    }

    fn save_state(&self, writer: &mut StateWriter) {
        self.clock.save(writer);
        writer.put_f64s(&self.blend.state());
    }

    fn restore_state(
        &mut self,
        reader: &mut StateReader,
        values: &Values,
    ) -> Result<(), StateError> {
        self.clock.restore(reader)?;
        let (_, mut blend) = self
            .blend(values)
            .map_err(|_| StateError::Damaged("scheduling delays out of range"))?;
        let state = reader.get_f64s(blend.state_len())?;
        if !blend.set_state(&state) {
            return Err(StateError::Damaged(
                "the NARMAX history does not fit the model",
            ));
        }
        self.blend = blend;
        Ok(())
    }
}
