//! The move weight chosen for a rig. The MPC predicts with the identified blend, and where
//! the blend's slow mode differs from the rig's, the output disturbance corrects it only as
//! the error shows, and a step overshoots (docs/commissioning.md). How much, the
//! identification alone does not say. So the law is run, as the FMU runs it, in closed loop
//! with a second model of the rig of another structure fitted to the same logs (the
//! reference model, [`design::two_degrees::ReferencePlant`]), on the judge's scenario,
//! and the least weight of [`WEIGHTS`] whose worst overshoot there is at most
//! [`OVERSHOOT_LIMIT`] is taken: the heavier the weight, the slower the steps.

use design::judge::{self, FAN};
use design::{window_measures, LoopPlant};
use fmu_runtime::{Model, Values};
use thermo_models::SAMPLE_TIME;

use crate::model::{MpcConfig, MpcController};

/// The weights tried, lightest first.
pub const WEIGHTS: [f64; 7] = [1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0];

/// The largest overshoot taken on the second model (% of the step): the control issue's 2 %
/// less a margin for the second model's own error (on the factory plant and on 12
/// commissionings of three rigs it came 0.0 to 0.3 points under the rig's, 17 pairs:
/// docs/commissioning.md).
pub const OVERSHOOT_LIMIT: f64 = 1.5;

/// The weight taken, with the worst overshoot (%) on the second model of each weight tried.
#[derive(Debug, Clone, PartialEq)]
pub struct WeightChoice {
    pub move_weight: f64,
    pub tried: Vec<(f64, f64)>,
}

impl WeightChoice {
    /// What was tried and taken, for a parameter file's source text.
    pub fn describe(&self) -> String {
        let tried: Vec<String> = self
            .tried
            .iter()
            .map(|(w, overshoot)| format!("{w}: {overshoot:.1} %"))
            .collect();
        let within = self
            .tried
            .last()
            .is_some_and(|&(_, overshoot)| overshoot <= OVERSHOOT_LIMIT);
        format!(
            "move weight {} {} on the judge's steps at fan {FAN} V in closed loop with the reference model as the rig (worst overshoot, weight: {})",
            self.move_weight,
            if within {
                format!("the least of {WEIGHTS:?} with an overshoot of at most {OVERSHOOT_LIMIT} %")
            } else {
                format!("the heaviest of {WEIGHTS:?}, none overshooting at most {OVERSHOOT_LIMIT} %")
            },
            tried.join(", ")
        )
    }
}

/// The worst overshoot (%) of `config`'s law on the judge's steps over `range` (V) at
/// [`FAN`], in closed loop with the plant `start` gives at rest at `[y, u, v]`; the loop
/// starts at rest at the first setpoint, the heater at `u_rest` of it.
pub fn worst_overshoot<P: LoopPlant>(
    config: &MpcConfig,
    range: [f64; 2],
    u_rest: impl Fn(f64) -> f64,
    start: &impl Fn([f64; 3]) -> P,
) -> Result<f64, String> {
    let scenario = judge::scenario(range, FAN, SAMPLE_TIME);
    let r0 = scenario.setpoint(0);
    let u_start = u_rest(r0);
    let mut plant = start([r0, u_start, FAN]);
    let variables = MpcController::variables(config);
    let index = |name: &str| {
        variables
            .iter()
            .find(|v| v.scalar.name == name)
            .map(|v| v.scalar.value_reference as usize)
            .expect("the MPC's own variable")
    };
    let (r, y, v, u, u_start_index) = (
        index("r"),
        index("y"),
        index("v"),
        index("u"),
        index("u_start"),
    );
    let mut values = Values::from_starts(&variables);
    (values.reals[u_start_index], values.reals[v]) = (u_start, FAN);
    let mut law = MpcController::new(config, std::path::Path::new(""))
        .and_then(|mut law| law.initialize(0.0, &mut values).map(|()| law))
        .map_err(|e| format!("the MPC on its own settings: {e}"))?;
    let (mut ys, mut us) = (
        Vec::with_capacity(scenario.samples),
        Vec::with_capacity(scenario.samples),
    );
    for k in 0..scenario.samples {
        let measured = plant.output(FAN);
        (values.reals[r], values.reals[y], values.reals[v]) = (scenario.setpoint(k), measured, FAN);
        law.calculate_outputs(&mut values);
        let heater = values.reals[u];
        law.do_step(k as f64 * SAMPLE_TIME, SAMPLE_TIME, &mut values)
            .map_err(|e| format!("the MPC's step {k}: {e}"))?;
        plant.advance(measured, heater, FAN);
        ys.push(measured);
        us.push(heater);
    }
    Ok(window_measures(&scenario, &ys, &us, SAMPLE_TIME, 5.0)
        .iter()
        .map(|w| w.step.overshoot_percent)
        .fold(0.0, f64::max))
}

/// The least of [`WEIGHTS`] under which `config`'s law overshoots at most
/// [`OVERSHOOT_LIMIT`] on the plant `start` gives ([`worst_overshoot`]); the heaviest if
/// none does.
pub fn choose<P: LoopPlant>(
    config: &MpcConfig,
    range: [f64; 2],
    u_rest: impl Fn(f64) -> f64,
    start: &impl Fn([f64; 3]) -> P,
) -> Result<WeightChoice, String> {
    let mut tried = Vec::new();
    for move_weight in WEIGHTS {
        let config = MpcConfig {
            move_weight,
            ..config.clone()
        };
        let overshoot = worst_overshoot(&config, range, &u_rest, start)?;
        tried.push((move_weight, overshoot));
        if overshoot <= OVERSHOOT_LIMIT {
            break;
        }
    }
    let move_weight = tried.last().map_or(WEIGHTS[0], |&(w, _)| w);
    Ok(WeightChoice { move_weight, tried })
}

#[cfg(test)]
mod tests {
    use super::*;
    use thermo_models::narmax_plant::{LocalModelConfig, NarmaxConfig};

    /// The MPC on one first-order local model, `y(k) = 0.99 y(k-1) + 0.01 u(k-1)`: a time
    /// constant of about 10 s and a gain of 1, so that at rest `y = u` and the judge's
    /// range over `[0, 2]` V of heater is `[0, 2]` V.
    fn config() -> MpcConfig {
        MpcConfig {
            source: String::new(),
            u_min: 0.0,
            u_max: 2.0,
            horizon: 200,
            moves: 6,
            move_weight: 1.0,
            rate_limit: 0.0,
            disturbance_time_constant: 1.0,
            observer_gain: 0.0,
            max_iterations: 100,
            model: NarmaxConfig {
                source: String::new(),
                y_offset: 0.0,
                sigma_u: 1.0,
                sigma_v: 1.0,
                scheduling_delay_u: 0,
                scheduling_delay_v: 0,
                models: vec![LocalModelConfig {
                    name: "M".into(),
                    u_c: 1.0,
                    v_c: 4.0,
                    a: vec![-0.99],
                    b_u: vec![0.0, 0.01],
                    b_v: vec![0.0],
                    intercept: 0.0,
                }],
            },
        }
    }

    /// The model's own first-order response, then a first-order sensor of `lag` s.
    struct Lagged {
        x: f64,
        sensor: f64,
        lag: f64,
    }

    impl LoopPlant for Lagged {
        fn output(&mut self, _v: f64) -> f64 {
            self.sensor
        }

        fn advance(&mut self, _y: f64, u: f64, _v: f64) {
            self.x = 0.99 * self.x + 0.01 * u;
            let share = if self.lag > 0.0 {
                (-SAMPLE_TIME / self.lag).exp()
            } else {
                0.0
            };
            self.sensor = self.x + (self.sensor - self.x) * share;
        }
    }

    fn lagged(lag: f64) -> impl Fn([f64; 3]) -> Lagged {
        move |[y, _, _]| Lagged {
            x: y,
            sensor: y,
            lag,
        }
    }

    #[test]
    fn on_its_own_model_the_lightest_weight_is_taken_after_one_run() {
        let choice = choose(&config(), [0.0, 2.0], |y| y, &lagged(0.0)).unwrap();
        assert_eq!(choice.tried.len(), 1, "{choice:?}");
        assert_eq!(choice.move_weight, WEIGHTS[0]);
        assert!(choice.tried[0].1 < 0.1, "{choice:?}");
        assert!(choice.describe().contains("move weight 1 the least of"));
    }

    #[test]
    fn a_sensor_the_model_lacks_overshoots_and_a_heavier_weight_holds_it() {
        // A 0.5 s sensor lag the model does not have: the law, on a model that leads the
        // plant, overshoots past the limit at the lightest weight (2.6 %); each heavier
        // weight overshoots less, and the choice is the first within the limit.
        let choice = choose(&config(), [0.0, 2.0], |y| y, &lagged(0.5)).unwrap();
        let overshoots: Vec<f64> = choice.tried.iter().map(|&(_, o)| o).collect();
        assert!(choice.tried.len() > 1, "{choice:?}");
        assert!(overshoots.windows(2).all(|p| p[1] < p[0]), "{choice:?}");
        let (&last, before) = overshoots.split_last().unwrap();
        assert!(
            last <= OVERSHOOT_LIMIT && before.iter().all(|&o| o > OVERSHOOT_LIMIT),
            "{choice:?}"
        );
        assert_eq!(choice.move_weight, WEIGHTS[choice.tried.len() - 1]);
    }

    #[test]
    fn when_no_weight_holds_the_overshoot_the_heaviest_is_taken_and_said() {
        // A 1 s lag: 9 % at the lightest weight, still 5 % at the heaviest.
        let choice = choose(&config(), [0.0, 2.0], |y| y, &lagged(1.0)).unwrap();
        assert_eq!(choice.tried.len(), WEIGHTS.len(), "{choice:?}");
        assert_eq!(choice.move_weight, WEIGHTS[WEIGHTS.len() - 1]);
        assert!(
            choice
                .describe()
                .contains("none overshooting at most 1.5 %"),
            "{}",
            choice.describe()
        );
    }
}
