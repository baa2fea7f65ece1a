//! The reference model of the two-degree-of-freedom controller: the trajectory a setpoint
//! step should follow, and the heater voltage that drives it, from a small model of the
//! heater that the controller runs beside the plant.
//!
//! The model is the heating plant's energy balance written in the units of the controller:
//! the heating input `p = u^2` against the steady-state map `p_ss(x, v)` of
//! [`SteadyStateMap`], `K_h dx/dt = p - p_ss(x, v)`, where `x` is the temperature (in V of
//! sensor output) the heater and air would show without the sensor, and `K_h` (V s, the
//! heat stored per volt of output, in units of heating input: `20 C / G` for the heating
//! plant) is the heat storage. The sensor follows `x` through `delay` samples of transport
//! delay and a first-order lag `sensor_time`; its output is the reference `y_m`.
//!
//! The model is driven towards the setpoint `r` by the law
//! `p = p_ss(x, v) + (K_h / T_r) (r - x)`, under which an unbounded heater would bring `x`
//! to `r` as a first-order lag of time constant `T_r` (`response_time`). The law's heating
//! input is bounded by the heater's, `[u_min^2, u_max^2]`, so a large step runs the model
//! at the heater's bound for as long as the real heater can be, then eases it in; the bounds
//! widen to `p_ss(r, v)` when the map puts the setpoint beyond the heater's reach, so that
//! `x` and `y_m` always reach `r`. The heater voltage of the bounded law, `u_ff = sqrt(p)`,
//! is the feedforward; the feedback acts on `y_m - y` only, the plant's departure from the
//! model.
//!
//! Each sample of `x` is exact for the held input: the balance is linear in `x`, so
//! `x(k+1) = x(k) + (p - p_ss(x(k), v)) (1 - exp(-T b / K_h)) / b` with `b = dp_ss/dx` at
//! `v`. The sensor takes the new temperature `delay` samples late, `x_d = x(k+1-delay)`,
//! held over the sample: `s(k+1) = x_d + (s(k) - x_d) exp(-T / sensor_time)` (a
//! zero-order hold of its input, so without lag or delay `y_m = x`). Held over a sample,
//! the law moves `x` by `(1 - exp(-T b / K_h)) K_h / (b T_r)` of its distance to `r`, at
//! most `T / T_r`: so with `T_r` at least a sample ([`MIN_RESPONSE_TIME`]) the model never
//! passes the setpoint.

use std::collections::VecDeque;

use crate::scheduling::SteadyStateMap;

/// The shortest response time a reference model takes, in samples: with a shorter one the
/// law held over a sample would carry the model past the setpoint.
pub const MIN_RESPONSE_TIME: f64 = 1.0;

/// The reference model's settings.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ReferenceModel {
    /// `T_r` (s): how fast the law asks `x` to reach the setpoint when the heater is not at a bound.
    pub response_time: f64,
    /// `K_h` (V s).
    pub heat_storage: f64,
    /// The sensor's time constant (s); 0 for none.
    pub sensor_time: f64,
    /// The transport delay (samples).
    pub delay: usize,
}

/// The reference model's state between samples.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferenceState {
    /// `x` (V).
    pub temperature: f64,
    /// `y_m` (V).
    pub sensor: f64,
    /// The last `delay` values of `x`, oldest first.
    pub delayed: VecDeque<f64>,
}

/// What the reference model gives at one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    /// The feedforward heater voltage (V).
    pub u: f64,
    /// The reference output `y_m` (V).
    pub y: f64,
    /// The heating input that drives the model over this sample (V^2).
    pub heating: f64,
}

impl ReferenceModel {
    /// At rest at output `y`.
    pub fn at_rest(&self, y: f64) -> ReferenceState {
        ReferenceState {
            temperature: y,
            sensor: y,
            delayed: VecDeque::from(vec![y; self.delay]),
        }
    }

    /// The feedforward and the reference at setpoint `r` and fan voltage `v`, with the
    /// heater's `limits` (V).
    pub fn sample(
        &self,
        state: &ReferenceState,
        map: &SteadyStateMap,
        r: f64,
        v: f64,
        [u_min, u_max]: [f64; 2],
    ) -> Reference {
        let x = state.temperature;
        let demand = map.heating(x, v) + self.heat_storage / self.response_time * (r - x);
        let (low, high) = (u_min.max(0.0).powi(2), u_max.max(0.0).powi(2));
        let at_setpoint = map.heating(r, v);
        let heating = demand.clamp(low.min(at_setpoint), high.max(at_setpoint));
        Reference {
            u: heating.clamp(low, high).sqrt(),
            y: state.sensor,
            heating,
        }
    }

    /// The heater voltage in `limits` that holds the model at rest at `y` (V).
    pub fn rest_voltage(map: &SteadyStateMap, y: f64, v: f64, [u_min, u_max]: [f64; 2]) -> f64 {
        map.heating(y, v)
            .clamp(u_min.max(0.0).powi(2), u_max.max(0.0).powi(2))
            .sqrt()
    }

    /// One sample on under the heating input `heating` at fan voltage `v`.
    pub fn advance(
        &self,
        state: &mut ReferenceState,
        map: &SteadyStateMap,
        heating: f64,
        v: f64,
        sample_time: f64,
    ) {
        let slope = map.slope(v);
        let share = -(-sample_time * slope / self.heat_storage).exp_m1() / slope;
        let x = state.temperature + (heating - map.heating(state.temperature, v)) * share;
        state.temperature = x;
        state.delayed.push_back(x);
        let x_delayed = state.delayed.pop_front().unwrap_or(x);
        let lag = if self.sensor_time > 0.0 {
            (-sample_time / self.sensor_time).exp()
        } else {
            0.0
        };
        state.sensor = x_delayed + (state.sensor - x_delayed) * lag;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `p_ss(y, v) = 2 (y - 1)` at every v: b = 2, rest at y = 1 with the heater off.
    const MAP: SteadyStateMap = SteadyStateMap {
        c: [-2.0, 0.0, 0.0, 2.0, 0.0],
    };
    const T: f64 = 0.1;

    fn model(sensor_time: f64, delay: usize) -> ReferenceModel {
        ReferenceModel {
            response_time: 2.0,
            heat_storage: 20.0,
            sensor_time,
            delay,
        }
    }

    fn run(model: &ReferenceModel, r: f64, limits: [f64; 2], samples: usize) -> Vec<Reference> {
        let mut state = model.at_rest(1.5);
        (0..samples)
            .map(|_| {
                let reference = model.sample(&state, &MAP, r, 4.0, limits);
                model.advance(&mut state, &MAP, reference.heating, 4.0, T);
                reference
            })
            .collect()
    }

    #[test]
    fn at_rest_at_the_setpoint_it_gives_the_maps_heater_voltage() {
        // p_ss(1.5) = 1, so u = 1 and nothing moves.
        for reference in run(&model(2.0, 3), 1.5, [0.0, 2.0], 50) {
            assert!(
                (reference.u - 1.0).abs() < 1e-12 && (reference.y - 1.5).abs() < 1e-12,
                "{reference:?}"
            );
        }
    }

    #[test]
    fn without_bounds_or_sensor_the_model_follows_a_first_order_lag_of_the_response_time() {
        // Unbounded, the law holds the input whose rest temperature is x + K_h (r - x) /
        // (b T_r) over each sample, and the exact step under it is the recursion
        // x(k+1) = x(k) + (1 - exp(-T b / K_h)) K_h / (b T_r) (r - x(k)), with b = 2,
        // K_h = 20, T_r = 2: a factor 0.04975 where a lag of T_r sampled would have
        // 1 - exp(-T / T_r) = 0.04877. With r = 1.6 from 1.5: p(0) = 1 + 10 * 0.1 = 2,
        // inside [0, 4].
        let m = ReferenceModel {
            sensor_time: 0.0,
            delay: 0,
            ..model(0.0, 0)
        };
        let out = run(&m, 1.6, [0.0, 2.0], 60);
        let step = (1.0 - (-T * 2.0 / 20.0f64).exp()) * 20.0 / (2.0 * 2.0);
        let mut x: f64 = 1.5;
        for (k, reference) in out.iter().enumerate().skip(1) {
            x += step * (1.6 - x);
            assert!(
                (reference.y - x).abs() < 1e-12,
                "sample {k}: {} against {x}",
                reference.y
            );
        }
        // So after 2 s (20 samples) about 1 - 1/e of the step: 0.1 (1 - 0.04975)^20 = 0.0360 left.
        assert!(
            (out[20].y - (1.6 - 0.1 * (1.0f64 - step).powi(20))).abs() < 1e-12
                && (1.6 - out[20].y - 0.0360).abs() < 1e-4,
            "{:?}",
            out[20]
        );
    }

    #[test]
    fn a_large_step_runs_the_heater_at_its_bound_then_reaches_the_setpoint() {
        // r = 2.5 asks p_ss = 3 at rest, inside u_max^2 = 4; the law asks 1 + 10 = 11 first.
        let out = run(&model(2.0, 3), 2.5, [0.0, 2.0], 1200);
        assert_eq!(out[0].u, 2.0);
        assert!(out.iter().all(|r| r.u <= 2.0 && r.u >= 0.0));
        // At the bound the model heats at (4 - p_ss(x)) / K_h: from x = 1.5, 0.15 V/s, and
        // the sensor sees nothing for the delay of 3 samples.
        assert!((out[3].y - 1.5).abs() < 1e-12 && out[4].y > 1.5);
        let last = out.last().unwrap();
        assert!(
            (last.y - 2.5).abs() < 1e-6 && (last.u - 3f64.sqrt()).abs() < 1e-6,
            "{last:?}"
        );
        // The reference never passes the setpoint.
        assert!(out.iter().all(|r| r.y <= 2.5 + 1e-9));
    }

    #[test]
    fn a_setpoint_beyond_the_heaters_reach_is_still_reached_by_the_reference() {
        // r = 3.5 needs p = 5 > u_max^2 = 4: the feedforward stays at u_max and the
        // reference reaches r, so the feedback on y_m - y can ask for more.
        let out = run(&model(2.0, 0), 3.5, [0.0, 2.0], 3000);
        let last = out.last().unwrap();
        assert!((last.y - 3.5).abs() < 1e-6 && last.u == 2.0, "{last:?}");
    }
}
