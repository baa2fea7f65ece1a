//! The heating-plant FMU: the semi-physical air heater of eq. 3.1 (see
//! [`thermal_physics::heating_plant`]), the "real process" of every simulated experiment.
//!
//! Inputs `u`, `v`, outputs `y` (sensor voltage with optional noise) and `T = 20 y`.
//! Every quantity of Table 1 is a parameter with its unit, defaults from
//! `resources/parameters.json`; `seed` seeds the measurement noise. The plant starts at
//! rest under `u_start`, `v_start` and is sampled every 0.1 s by the runtime's clock rule;
//! its outputs lag the heater and fan by whole samples, so they depend on no input, at
//! initialisation or within a step.

use std::path::Path;

use fmu_runtime::{
    Model, ModelInfo, ModelResult, SampleClock, StateError, StateReader, StateWriter, StepOutcome,
    Values, Variable,
};
use serde::Deserialize;
use thermal_physics::{
    HeatingPlant as Plant, PlantParameters, DELAYS, MAX_DELAY, NON_NEGATIVE, POSITIVE, QUANTITIES,
};

use crate::{operating_point, operating_point_parameters, DEGC_PER_VOLT, SAMPLE_TIME};

/// `resources/parameters.json` of the heating plant.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HeatingPlantConfig {
    /// Where the parameter values come from (shown in the FMU's documentation).
    pub source: String,
    pub plant: PlantParameters,
}

/// Value references.
pub mod vr {
    pub const U: u32 = 0;
    pub const V: u32 = 1;
    pub const Y: u32 = 2;
    pub const T: u32 = 3;
    /// The parameters of `thermal_physics::QUANTITIES` follow, in that order.
    pub const FIRST_PARAMETER: u32 = 4;
    /// Then `u_start` and `v_start`.
    pub const U_START: u32 = FIRST_PARAMETER + thermal_physics::QUANTITIES.len() as u32;
    /// Integer value reference of the noise seed.
    pub const SEED: u32 = 0;
}

#[derive(Debug)]
pub struct HeatingPlant {
    plant: Plant,
    clock: SampleClock<2>,
}

fn parameters(values: &Values) -> PlantParameters {
    let reals = std::array::from_fn(|i| values.real(vr::FIRST_PARAMETER + i as u32));
    PlantParameters::from_values(reals, values.integer(vr::SEED) as u32 as u64)
}

impl Model for HeatingPlant {
    const INFO: ModelInfo = ModelInfo {
        model_name: "HeatingPlant",
        model_identifier: "heating_plant",
        description: "Semi-physical air heater (seed paper, eq. 3.1): energy balance with transport delays, first-order sensor, optional seeded measurement noise; T = 20 y, sample time 0.1 s",
        sample_time: SAMPLE_TIME,
        default_stop_time: 300.0,
        can_handle_variable_communication_step_size: true,
        single_instance: false,
    };

    type Config = HeatingPlantConfig;

    fn variables(config: &HeatingPlantConfig) -> Vec<Variable> {
        let mut variables = vec![
            Variable::real_input(vr::U, "u", "V", 0.0, "Heater voltage").range(0.0, 2.0),
            Variable::real_input(vr::V, "v", "V", 4.0, "Fan voltage (measured disturbance)")
                .range(3.0, 5.0),
            Variable::real_output(
                vr::Y,
                "y",
                "V",
                "Temperature sensor voltage (1 V per 20 degC), with measurement noise",
            ),
            Variable::real_output(vr::T, "T", "degC", "Measured air temperature, 20 y"),
        ];
        for (((name, unit, description), start), vr) in QUANTITIES
            .iter()
            .zip(config.plant.to_values())
            .zip(vr::FIRST_PARAMETER..)
        {
            // The declared ranges refuse a bad value when it is set; initialisation checks the
            // rest (a positive quantity set to 0).
            let parameter = Variable::real_parameter(vr, name, unit, start, description);
            variables.push(if DELAYS.contains(name) {
                parameter.range(0.0, MAX_DELAY)
            } else if POSITIVE.contains(name) || NON_NEGATIVE.contains(name) {
                parameter.min(0.0)
            } else {
                parameter
            });
        }
        variables.extend(operating_point_parameters(vr::U_START));
        let seed = i32::try_from(config.plant.seed).unwrap_or(i32::MAX);
        variables.push(Variable::integer_parameter(
            vr::SEED,
            "seed",
            seed,
            "Seed of the measurement noise",
        ));
        variables
    }

    fn new(config: &HeatingPlantConfig, _resources: &Path) -> ModelResult<Self> {
        Ok(HeatingPlant {
            plant: Plant::at_rest(config.plant.clone(), SAMPLE_TIME, 0.0, 4.0)?,
            clock: SampleClock::new(SAMPLE_TIME, 0.0),
        })
    }

    fn initialize(&mut self, start_time: f64, values: &mut Values) -> ModelResult<()> {
        let [u, v] = operating_point(values, vr::U_START);
        self.plant = Plant::at_rest(parameters(values), SAMPLE_TIME, u, v)?;
        self.clock = SampleClock::new(SAMPLE_TIME, start_time);
        Ok(())
    }

    fn calculate_outputs(&mut self, values: &mut Values) {
        let y = self.plant.output();
        values.set_real(vr::Y, y);
        values.set_real(vr::T, DEGC_PER_VOLT * y);
    }

    fn do_step(&mut self, time: f64, h: f64, values: &mut Values) -> ModelResult<StepOutcome> {
        let plant = &mut self.plant;
        self.clock.step(
            time + h,
            [values.real(vr::U), values.real(vr::V)],
            |&[u, v]| plant.step(u, v),
        );
        Ok(StepOutcome::Continue)
    }

    fn save_state(&self, writer: &mut StateWriter) {
        self.clock.save(writer);
        writer.put_f64s(&self.plant.state());
    }

    fn restore_state(
        &mut self,
        reader: &mut StateReader,
        values: &Values,
    ) -> Result<(), StateError> {
        self.clock.restore(reader)?;
        self.plant = Plant::at_rest(parameters(values), SAMPLE_TIME, 0.0, 4.0)
            .map_err(|_| StateError::Damaged("its parameters are not a valid plant"))?;
        let state = reader.get_f64s(self.plant.state().len())?;
        self.plant
            .set_state(&state)
            .map_err(|_| StateError::Damaged("the plant state has the wrong length"))?;
        Ok(())
    }
}
