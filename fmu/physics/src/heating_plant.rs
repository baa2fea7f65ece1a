//! The heating plant of eq. 3.1, a semi-physical energy balance of the air heater:
//!
//! `C dT/dt = rho c_p q(v(t - tau_v)) (T0 - T) + U (T1 - T) + G u(t - tau_u)^2 + Q`
//!
//! with a first-order sensor, `tau_s dTs/dt = T - Ts`, and the output `y = Ts / 20 + noise`.
//! `C` is the heat capacity of heater, wall and sensor, not of the air in the tube
//! (the air alone gives about a second; the paper's models show 10 to 50 s). The fan
//! drives the flow `q(v) = q_per_volt (v - v_stall)`. The nonlinearity that the multiple
//! model exists for is physical: heating power grows with u squared, and the flow both
//! carries heat away and shortens the time constant `C / (rho c_p q + U)`.
//!
//! The plant is sampled every `T` (0.1 s): inputs are held over a sample (zero-order
//! hold), the delays are whole samples (`round(tau / T)`), and each sample is exact: with
//! the inputs held, the balance and the sensor are a linear two-state system, stepped by
//! its matrix exponential ([`ExactStep`]).

use std::collections::VecDeque;

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use crate::noise::GaussianNoise;

/// Every quantity of Table 1 with its unit, plus the sensor and the noise.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantParameters {
    /// Heat capacity of heater, wall and sensor (J/K).
    pub heat_capacity: f64,
    /// Mass density of air (kg/m3, the same number as Table 1's g/l).
    pub rho: f64,
    /// Specific heat capacity of air (J/(kg K); Table 1 gives J/(g K)).
    pub c_p: f64,
    /// Volumetric air flow per volt of fan drive above the stall voltage (m3/(s V)).
    pub q_per_volt: f64,
    /// Fan voltage below which no air flows (V).
    pub v_stall: f64,
    /// Heater conductance referred to the control voltage: heating power G u^2 (1/Ohm = W/V^2).
    pub g: f64,
    /// Effective heat transfer coefficient to the equipment (J/(K s) = W/K).
    pub u_loss: f64,
    /// Heat added by the fan motor (W).
    pub q_fan: f64,
    /// Air temperature of the environment (degC).
    pub t0: f64,
    /// Temperature of the equipment (degC).
    pub t1: f64,
    /// Transport delay from heater voltage to temperature (s).
    pub tau_u: f64,
    /// Transport delay from fan voltage to temperature (s).
    pub tau_v: f64,
    /// Time constant of the temperature sensor (s).
    pub tau_sensor: f64,
    /// Standard deviation of the measurement noise on y (V); 0 for none.
    pub noise_std: f64,
    /// Seed of the measurement noise.
    pub seed: u64,
}

impl Default for PlantParameters {
    /// Physically plausible values for a tabletop air heater (see docs/heating_plant.md).
    fn default() -> Self {
        PlantParameters {
            heat_capacity: 50.0,
            rho: 1.2,
            c_p: 1005.0,
            q_per_volt: 0.00083,
            v_stall: 1.0,
            g: 25.0,
            u_loss: 0.5,
            q_fan: 1.0,
            t0: 20.0,
            t1: 25.0,
            tau_u: 0.3,
            tau_v: 0.5,
            tau_sensor: 2.0,
            noise_std: 0.0,
            seed: 1,
        }
    }
}

/// A parameter that makes the plant meaningless.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    #[error("{name} = {value}: {reason}")]
    Parameter {
        name: &'static str,
        value: f64,
        reason: &'static str,
    },
}

/// Degrees Celsius per volt of sensor output (1 V per 20 degC).
pub const DEGC_PER_VOLT: f64 = 20.0;

/// The real parameters in a fixed order, with their units and meaning: the FMU's
/// parameter table. [`PlantParameters::to_values`] and [`PlantParameters::from_values`]
/// use this order; the noise seed is an integer and not among them.
pub const QUANTITIES: [(&str, &str, &str); 14] = [
    (
        "C",
        "J/K",
        "Heat capacity of heater, wall and sensor (not of the air in the tube)",
    ),
    ("rho", "kg/m3", "Mass density of air"),
    ("c_p", "J/(kg.K)", "Specific heat capacity of air"),
    (
        "q_per_volt",
        "m3/(s.V)",
        "Air flow per volt of fan drive above the stall voltage: q(v) = q_per_volt (v - v_stall)",
    ),
    ("v_stall", "V", "Fan voltage below which no air flows"),
    (
        "G",
        "W/V2",
        "Heater conductance referred to the control voltage: heating power G u^2",
    ),
    (
        "U",
        "W/K",
        "Effective heat transfer coefficient to the equipment",
    ),
    ("Q", "W", "Heat added through the fan"),
    ("T0", "degC", "Air temperature of the environment"),
    ("T1", "degC", "Temperature of the equipment"),
    (
        "tau_u",
        "s",
        "Transport delay from heater voltage to temperature (whole samples)",
    ),
    (
        "tau_v",
        "s",
        "Transport delay from fan voltage to temperature (whole samples)",
    ),
    ("tau_sensor", "s", "Time constant of the temperature sensor"),
    (
        "noise_std",
        "V",
        "Standard deviation of the measurement noise on y (0: none)",
    ),
];

/// The longest transport delay a plant accepts (s): its buffers hold one value per sample.
pub const MAX_DELAY: f64 = 3600.0;
/// The quantities that must be positive, and those that must not be negative.
pub const POSITIVE: [&str; 5] = ["C", "rho", "c_p", "q_per_volt", "tau_sensor"];
pub const NON_NEGATIVE: [&str; 5] = ["G", "U", "tau_u", "tau_v", "noise_std"];
/// The transport delays, at most [`MAX_DELAY`].
pub const DELAYS: [&str; 2] = ["tau_u", "tau_v"];

impl PlantParameters {
    /// Checks every parameter; the first bad one is named as in [`QUANTITIES`].
    pub fn check(&self) -> Result<(), PlantError> {
        for ((name, _, _), value) in QUANTITIES.iter().zip(self.to_values()) {
            let reason = if !value.is_finite() {
                Some("must be finite")
            } else if POSITIVE.contains(name) && value <= 0.0 {
                Some("must be positive")
            } else if NON_NEGATIVE.contains(name) && value < 0.0 {
                Some("must not be negative")
            } else if DELAYS.contains(name) && value > MAX_DELAY {
                Some("must be at most 3600 s (one buffer entry per sample)")
            } else {
                None
            };
            if let Some(reason) = reason {
                return Err(PlantError::Parameter {
                    name,
                    value,
                    reason,
                });
            }
        }
        Ok(())
    }

    /// These parameters with some changed, each named as the HeatingPlant FMU names it (a
    /// name of [`QUANTITIES`], or `seed`), then checked: the physics of another rig.
    pub fn with_changes<'a>(
        &self,
        changes: impl IntoIterator<Item = (&'a str, f64)>,
    ) -> Result<PlantParameters, String> {
        let (mut values, mut seed) = (self.to_values(), self.seed);
        for (name, value) in changes {
            if name == "seed" {
                if !(value >= 0.0 && value.fract() == 0.0 && value < u64::MAX as f64) {
                    return Err(format!("seed = {value} is not a whole number from 0 on"));
                }
                seed = value as u64;
                continue;
            }
            let Some(index) = QUANTITIES.iter().position(|(known, _, _)| *known == name) else {
                let names: Vec<&str> = QUANTITIES
                    .iter()
                    .map(|(known, _, _)| *known)
                    .chain(["seed"])
                    .collect();
                return Err(format!(
                    "{name:?} is not a parameter of the heating plant (they are {})",
                    names.join(", ")
                ));
            };
            values[index] = value;
        }
        let changed = PlantParameters::from_values(values, seed);
        changed.check().map_err(|e| e.to_string())?;
        Ok(changed)
    }

    /// The real parameters in the order of [`QUANTITIES`].
    pub fn to_values(&self) -> [f64; 14] {
        [
            self.heat_capacity,
            self.rho,
            self.c_p,
            self.q_per_volt,
            self.v_stall,
            self.g,
            self.u_loss,
            self.q_fan,
            self.t0,
            self.t1,
            self.tau_u,
            self.tau_v,
            self.tau_sensor,
            self.noise_std,
        ]
    }

    /// The inverse of [`PlantParameters::to_values`].
    pub fn from_values(values: [f64; 14], seed: u64) -> Self {
        let [heat_capacity, rho, c_p, q_per_volt, v_stall, g, u_loss, q_fan, t0, t1, tau_u, tau_v, tau_sensor, noise_std] =
            values;
        PlantParameters {
            heat_capacity,
            rho,
            c_p,
            q_per_volt,
            v_stall,
            g,
            u_loss,
            q_fan,
            t0,
            t1,
            tau_u,
            tau_v,
            tau_sensor,
            noise_std,
            seed,
        }
    }

    /// The air flow `q(v)` (m3/s), zero below the stall voltage.
    pub fn flow(&self, v: f64) -> f64 {
        self.q_per_volt * (v - self.v_stall).max(0.0)
    }

    /// `dT/dt` of eq. 3.1 is `f - T / tau(v)`: the forcing `f` under the (delayed) inputs
    /// (K/s), `(rho c_p q(v) T0 + U T1 + G u^2 + Q) / C`.
    fn forcing(&self, u: f64, v: f64) -> f64 {
        (self.rho * self.c_p * self.flow(v) * self.t0
            + self.u_loss * self.t1
            + self.g * u * u
            + self.q_fan)
            / self.heat_capacity
    }

    /// `1 / tau(v)` (1/s): how fast the balance forgets its temperature at fan voltage `v`.
    fn decay(&self, v: f64) -> f64 {
        (self.rho * self.c_p * self.flow(v) + self.u_loss) / self.heat_capacity
    }

    /// The temperature at rest under constant inputs (degC).
    pub fn steady_temperature(&self, u: f64, v: f64) -> f64 {
        let conductance = self.rho * self.c_p * self.flow(v);
        (conductance * self.t0 + self.u_loss * self.t1 + self.g * u * u + self.q_fan)
            / (conductance + self.u_loss)
    }

    /// The thermal time constant at fan voltage `v` (s).
    pub fn time_constant(&self, v: f64) -> f64 {
        self.heat_capacity / (self.rho * self.c_p * self.flow(v) + self.u_loss)
    }
}

/// The heat balance over one sample at a fixed fan voltage, as [`HeatingPlant::step`]
/// integrates it: affine in the state `x = (T, Ts)` (degC) and in the heating input
/// `p = u^2` (V^2) held over the sample, `x(k+1) = a x(k) + b p + c`, the heater input
/// reaching the balance `delay` samples after it is applied. The output is `y = Ts / 20`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleMap {
    pub a: [[f64; 2]; 2],
    pub b: [f64; 2],
    pub c: [f64; 2],
    pub delay: usize,
}

impl PlantParameters {
    /// The [`SampleMap`] at fan voltage `v`, found by stepping the plant itself from the
    /// unit states (its step is affine): exact for the plant up to rounding.
    pub fn sample_map(&self, v: f64, sample_time: f64) -> Result<SampleMap, PlantError> {
        let instant = PlantParameters {
            tau_u: 0.0,
            tau_v: 0.0,
            noise_std: 0.0,
            ..self.clone()
        };
        let mut plant = HeatingPlant::at_rest(instant, sample_time, 0.0, v)?;
        let mut after = |x: [f64; 2], p: f64| {
            [plant.temperature, plant.sensor_temperature] = x;
            plant.step(p.sqrt(), v);
            [plant.temperature, plant.sensor_temperature]
        };
        let c = after([0.0, 0.0], 0.0);
        let column = |x: [f64; 2]| [x[0] - c[0], x[1] - c[1]];
        let (t, ts, b) = (
            column(after([1.0, 0.0], 0.0)),
            column(after([0.0, 1.0], 0.0)),
            column(after([0.0, 0.0], 1.0)),
        );
        let delay = (self.tau_u / sample_time).round() as usize;
        Ok(SampleMap {
            a: [[t[0], ts[0]], [t[1], ts[1]]],
            b,
            c,
            delay,
        })
    }
}

/// One sample of the balance and the sensor, exact for inputs held over it, at one fan
/// voltage. With `x = (T, Ts)`, `dx/dt = A x + (f, 0)`, where `A = [[-1/tau, 0], [1/tau_s,
/// -1/tau_s]]` depends on the fan voltage the balance sees and the forcing `f` on both
/// inputs ([`PlantParameters::forcing`]). Over a sample `T`, `x(k+1) = Phi x(k) + gamma f`,
/// with `[[Phi, gamma], [0, 1]] = exp([[A, e_1], [0, 0]] T)` (the exponential of the
/// augmented matrix: `gamma` is `int_0^T exp(A s) ds e_1`).
#[derive(Debug, Clone, Copy, PartialEq)]
struct ExactStep {
    /// The fan voltage it is for (V).
    v: f64,
    phi: [[f64; 2]; 2],
    gamma: [f64; 2],
}

impl ExactStep {
    fn at(parameters: &PlantParameters, v: f64, sample_time: f64) -> Self {
        let (decay, lag) = (parameters.decay(v), 1.0 / parameters.tau_sensor);
        #[rustfmt::skip]
        let augmented = Matrix3::new(
            -decay, 0.0, 1.0,
            lag, -lag, 0.0,
            0.0, 0.0, 0.0,
        ) * sample_time;
        let e = augmented.exp();
        ExactStep {
            v,
            phi: [[e[(0, 0)], e[(0, 1)]], [e[(1, 0)], e[(1, 1)]]],
            gamma: [e[(0, 2)], e[(1, 2)]],
        }
    }
}

/// The plant's state between samples.
#[derive(Debug, Clone, PartialEq)]
pub struct HeatingPlant {
    parameters: PlantParameters,
    sample_time: f64,
    /// Heater-and-air temperature (degC).
    pub temperature: f64,
    /// Sensor temperature (degC).
    pub sensor_temperature: f64,
    /// The inputs of the last `round(tau / T)` samples, oldest first (empty without delay).
    delayed_u: VecDeque<f64>,
    delayed_v: VecDeque<f64>,
    noise: GaussianNoise,
    /// The noise on the current output sample.
    noise_now: f64,
    /// The step at the last fan voltage the balance saw (a cache: the same numbers
    /// whenever it is computed again).
    exact: Option<ExactStep>,
}

impl HeatingPlant {
    /// A plant at rest under constant inputs `(u, v)`.
    pub fn at_rest(
        parameters: PlantParameters,
        sample_time: f64,
        u: f64,
        v: f64,
    ) -> Result<Self, PlantError> {
        parameters.check()?;
        let temperature = parameters.steady_temperature(u, v);
        let samples = |tau: f64| (tau / sample_time).round() as usize;
        let mut plant = HeatingPlant {
            delayed_u: VecDeque::from(vec![u; samples(parameters.tau_u)]),
            delayed_v: VecDeque::from(vec![v; samples(parameters.tau_v)]),
            noise: GaussianNoise::new(parameters.seed),
            noise_now: 0.0,
            exact: None,
            parameters,
            sample_time,
            temperature,
            sensor_temperature: temperature,
        };
        plant.noise_now = plant.draw_noise();
        Ok(plant)
    }

    pub fn parameters(&self) -> &PlantParameters {
        &self.parameters
    }

    fn draw_noise(&mut self) -> f64 {
        if self.parameters.noise_std > 0.0 {
            self.parameters.noise_std * self.noise.standard_normal()
        } else {
            0.0
        }
    }

    /// The measured sensor voltage at the current sample (V).
    pub fn output(&self) -> f64 {
        self.sensor_temperature / DEGC_PER_VOLT + self.noise_now
    }

    /// One sample on: `(u, v)` are the inputs applied at the current sample, held for
    /// `sample_time`; the energy balance sees them `tau_u`, `tau_v` later.
    pub fn step(&mut self, u: f64, v: f64) {
        self.delayed_u.push_back(u);
        self.delayed_v.push_back(v);
        let (u, v) = (
            self.delayed_u.pop_front().unwrap_or(u),
            self.delayed_v.pop_front().unwrap_or(v),
        );
        let exact = match self.exact {
            Some(exact) if exact.v == v => exact,
            _ => *self
                .exact
                .insert(ExactStep::at(&self.parameters, v, self.sample_time)),
        };
        let (ExactStep { phi, gamma, .. }, f) = (exact, self.parameters.forcing(u, v));
        let (t, ts) = (self.temperature, self.sensor_temperature);
        let x = [
            phi[0][0] * t + phi[0][1] * ts + gamma[0] * f,
            phi[1][0] * t + phi[1][1] * ts + gamma[1] * f,
        ];
        [self.temperature, self.sensor_temperature] = x;
        self.noise_now = self.draw_noise();
    }

    /// Everything that changes between samples, as numbers (for an FMU state).
    pub fn state(&self) -> Vec<f64> {
        let (noise_state, spare) = self.noise.state();
        let mut state = vec![
            self.temperature,
            self.sensor_temperature,
            self.noise_now,
            f64::from_bits(noise_state),
            spare,
        ];
        state.extend(&self.delayed_u);
        state.extend(&self.delayed_v);
        state
    }

    /// Restores what [`HeatingPlant::state`] gave, for a plant with the same parameters.
    pub fn set_state(&mut self, state: &[f64]) -> Result<(), String> {
        let (nu, nv) = (self.delayed_u.len(), self.delayed_v.len());
        if state.len() != 5 + nu + nv {
            return Err(format!(
                "a heating-plant state has {} numbers, not {}",
                5 + nu + nv,
                state.len()
            ));
        }
        self.temperature = state[0];
        self.sensor_temperature = state[1];
        self.noise_now = state[2];
        self.noise = GaussianNoise::from_state(state[3].to_bits(), state[4]);
        self.delayed_u = state[5..5 + nu].iter().copied().collect();
        self.delayed_v = state[5 + nu..].iter().copied().collect();
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn another_rig_changes_the_named_parameters_and_keeps_the_rest() {
        let shipped = PlantParameters::default();
        let rig = shipped
            .with_changes([
                ("C", 75.0),
                ("G", 19.0),
                ("tau_u", 0.6),
                ("noise_std", 0.004),
                ("seed", 7.0),
            ])
            .unwrap();
        assert_eq!(
            (rig.heat_capacity, rig.g, rig.tau_u, rig.noise_std, rig.seed),
            (75.0, 19.0, 0.6, 0.004, 7)
        );
        assert_eq!(
            (rig.rho, rig.u_loss, rig.tau_sensor),
            (shipped.rho, shipped.u_loss, shipped.tau_sensor)
        );
        let unknown = shipped.with_changes([("heat_capacity", 75.0)]).unwrap_err();
        assert!(
            unknown.starts_with(
                "\"heat_capacity\" is not a parameter of the heating plant (they are C, rho, c_p,"
            ) && unknown.ends_with("noise_std, seed)"),
            "{unknown}"
        );
        assert_eq!(
            shipped.with_changes([("C", 0.0)]).unwrap_err(),
            "C = 0: must be positive"
        );
        assert_eq!(
            shipped.with_changes([("seed", -1.0)]).unwrap_err(),
            "seed = -1 is not a whole number from 0 on"
        );
    }

    #[test]
    fn rest_is_an_equilibrium() {
        let p = PlantParameters::default();
        let mut plant = HeatingPlant::at_rest(p.clone(), 0.1, 1.3, 3.7).unwrap();
        let y0 = plant.output();
        for _ in 0..100 {
            plant.step(1.3, 3.7);
        }
        assert!((plant.output() - y0).abs() < 1e-12);
        // By hand: rho c_p q = 1.2 * 1005 * 0.00083 * 2.7 = 2.70265 W/K; T = (2.70265 * 20 + 0.5 * 25
        // + 25 * 1.69 + 1) / (2.70265 + 0.5) = 109.8030 / 3.20265 = 34.2851 degC.
        assert!((p.steady_temperature(1.3, 3.7) - 34.2851).abs() < 1e-3);
    }

    #[test]
    fn a_step_follows_the_exact_first_order_response_with_its_delay() {
        // Without the sensor lag (tau_s tiny) a heater step is first order: after the delay of
        // 3 samples, T(t) = T_inf + (T_start - T_inf) exp(-t / tau) with tau = C / (rho c_p q + U).
        let p = PlantParameters {
            tau_sensor: 1e-4,
            ..PlantParameters::default()
        };
        let mut plant = HeatingPlant::at_rest(p.clone(), 0.1, 0.0, 4.0).unwrap();
        let (start, end, tau) = (
            p.steady_temperature(0.0, 4.0),
            p.steady_temperature(1.5, 4.0),
            p.time_constant(4.0),
        );
        for k in 1..=200 {
            plant.step(1.5, 4.0);
            let heating_time = (k as f64 - 3.0).max(0.0) * 0.1;
            let exact = end + (start - end) * (-heating_time / tau).exp();
            assert!(
                (plant.temperature - exact).abs() < 1e-6,
                "sample {k}: {} against {exact}",
                plant.temperature
            );
        }
    }

    /// One sample of eq. 3.1 and the sensor by classical Runge-Kutta in `substeps` steps,
    /// written out from the equations, from `(T, Ts)` under `(u, v)` held (no delays).
    fn runge_kutta(
        p: &PlantParameters,
        [t, ts]: [f64; 2],
        u: f64,
        v: f64,
        substeps: usize,
    ) -> [f64; 2] {
        let q = p.q_per_volt * (v - p.v_stall).max(0.0);
        let rate = |[t, ts]: [f64; 2]| {
            [
                (p.rho * p.c_p * q * (p.t0 - t) + p.u_loss * (p.t1 - t) + p.g * u * u + p.q_fan)
                    / p.heat_capacity,
                (t - ts) / p.tau_sensor,
            ]
        };
        let h = 0.1 / substeps as f64;
        let mut x = [t, ts];
        for _ in 0..substeps {
            let along = |k: [f64; 2], f: f64| [x[0] + f * h * k[0], x[1] + f * h * k[1]];
            let k1 = rate(x);
            let k2 = rate(along(k1, 0.5));
            let k3 = rate(along(k2, 0.5));
            let k4 = rate(along(k3, 1.0));
            x = [
                x[0] + h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
                x[1] + h / 6.0 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
            ];
        }
        x
    }

    #[test]
    fn each_sample_is_the_exact_solution_a_fine_runge_kutta_approaches() {
        // Every sample from the plant's own state, against Runge-Kutta in 200 substeps
        // (local error of order (5e-4 s / 2 s)^5 = 1e-18 degC, far below rounding; more
        // substeps add rounding of their own: 8000 gave 1.2e-11 degC): the shipped plant,
        // one whose sensor is as fast as its balance (a double eigenvalue of A), and one
        // with no loss whose fan stalls (A singular), under inputs that move every sample.
        let shipped = PlantParameters {
            tau_u: 0.0,
            tau_v: 0.0,
            ..PlantParameters::default()
        };
        let double = PlantParameters {
            tau_sensor: shipped.time_constant(4.0),
            ..shipped.clone()
        };
        let singular = PlantParameters {
            u_loss: 0.0,
            ..shipped.clone()
        };
        for (parameters, fans) in [
            (shipped, [3.0, 4.0, 5.0]),
            (double, [4.0; 3]),
            (singular, [0.5, 0.8, 1.0]),
        ] {
            // At rest under a running fan (without loss and flow the plant has no rest), then
            // started away from it: the sensor 3 degC behind.
            let mut plant = HeatingPlant::at_rest(parameters.clone(), 0.1, 0.9, 4.0).unwrap();
            plant.sensor_temperature -= 3.0;
            for k in 0..300 {
                let (u, v) = (0.3 + 1.7 * ((k * 37) % 100) as f64 / 100.0, fans[k % 3]);
                let reference = runge_kutta(
                    &parameters,
                    [plant.temperature, plant.sensor_temperature],
                    u,
                    v,
                    200,
                );
                plant.step(u, v);
                let error = (plant.temperature - reference[0])
                    .abs()
                    .max((plant.sensor_temperature - reference[1]).abs());
                // NaN fails this too.
                assert!(error <= 1e-12, "{parameters:?}, sample {k}: {error} degC");
            }
            assert!(
                plant.temperature.is_finite() && plant.temperature > parameters.t0,
                "{}",
                plant.temperature
            );
        }
    }

    #[test]
    fn the_gain_differs_strongly_between_regimes() {
        // The steady-state gain dT/du = 2 G u / (rho c_p q + U) grows with u and falls with v.
        let p = PlantParameters::default();
        let gain = |u: f64, v: f64| {
            (p.steady_temperature(u + 0.01, v) - p.steady_temperature(u - 0.01, v)) / 0.02
        };
        let (low, high) = (gain(0.5, 4.5), gain(1.5, 3.5));
        assert!(high > 4.0 * low, "{low} {high}");
    }

    #[test]
    fn the_sample_map_steps_as_the_plant_does() {
        // The map against the plant with its delay (3 samples at tau_u = 0.3 s), from rest at
        // u = 0.8 V under heater moves: x(k+1) = a x(k) + b u(k-3)^2 + c.
        let p = PlantParameters::default();
        let map = p.sample_map(3.8, 0.1).unwrap();
        assert_eq!(map.delay, 3);
        // Without flow or loss changes, a by hand: dT/dt = -(rho c_p q + U) / C T, so
        // a[0][0] = exp(-T (rho c_p q + U) / C) = exp(-0.1 * 3.30265 / 50) to RK4's accuracy.
        assert!(
            (map.a[0][0] - (-0.1 * (1.2 * 1005.0 * 0.00083 * 2.8 + 0.5) / 50.0_f64).exp()).abs()
                < 1e-9,
            "{map:?}"
        );
        let mut plant = HeatingPlant::at_rest(p, 0.1, 0.8, 3.8).unwrap();
        let mut x = [plant.temperature, plant.sensor_temperature];
        let inputs: Vec<f64> = (0..60)
            .map(|k| if k % 20 < 7 { 1.9 } else { 0.3 })
            .collect();
        for k in 0..inputs.len() {
            let felt = if k >= 3 { inputs[k - 3] } else { 0.8 };
            plant.step(inputs[k], 3.8);
            let p = felt * felt;
            x = [0, 1].map(|i| map.a[i][0] * x[0] + map.a[i][1] * x[1] + map.b[i] * p + map.c[i]);
            assert!(
                (plant.temperature - x[0]).abs() < 1e-9
                    && (plant.sensor_temperature - x[1]).abs() < 1e-9,
                "sample {k}"
            );
        }
    }

    #[test]
    fn bad_parameters_are_named() {
        let p = PlantParameters {
            heat_capacity: -1.0,
            ..PlantParameters::default()
        };
        let error = HeatingPlant::at_rest(p, 0.1, 0.0, 4.0)
            .unwrap_err()
            .to_string();
        assert!(error.contains("C = -1: must be positive"), "{error}");
    }

    #[test]
    fn state_round_trip() {
        let p = PlantParameters {
            noise_std: 0.01,
            ..PlantParameters::default()
        };
        let mut plant = HeatingPlant::at_rest(p, 0.1, 1.0, 4.0).unwrap();
        plant.step(2.0, 3.0);
        let saved = plant.state();
        let mut copy = plant.clone();
        let ahead: Vec<f64> = (0..20)
            .map(|_| {
                plant.step(0.5, 4.5);
                plant.output()
            })
            .collect();
        copy.step(1.0, 1.0);
        copy.set_state(&saved).unwrap();
        let again: Vec<f64> = (0..20)
            .map(|_| {
                copy.step(0.5, 4.5);
                copy.output()
            })
            .collect();
        assert_eq!(ahead, again);
    }
}
