//! The multiple-model controller around its blend: where the weights are taken
//! ([`Scheduling`]), the steady-state map that expresses a temperature as the heater
//! voltage holding it ([`SteadyStateMap`]), and the optional static feedforwards from the
//! measured fan voltage and from the setpoint through that map. [`ScheduledController`] is
//! what the controller FMU runs and what the closed-loop tuning simulates.
//!
//! Scheduling points along the heater axis (the validity functions' first coordinate):
//! - **previous output**, `u(k-1)` (the paper's): the controller's own last output, so a
//!   saturated heater moves the weights;
//! - **measurement**, `u_ss(y(k), v(k))`: the heater voltage that would hold the measured
//!   temperature at the measured fan voltage in steady state ([`SteadyStateMap`]);
//! - **setpoint**, `u_ss(r(k), v(k))`: the same for the setpoint.
//!
//! Along the fan axis it is always `v(k)`.
//!
//! Feedforward: the level `f` is a function of the setpoint and the fan voltage alone,
//! 0 where the loop started (the first sample's setpoint `r_0` and the fan's start value
//! `v_0`):
//! `f(r, v) = g_r (u_ss(r, v_0) - u_ss(r_0, v_0)) + g_ff (u_ss(r, v) - u_ss(r, v_0))`,
//! the change of the steady-state heater voltage that the setpoint calls for, scaled by the
//! setpoint feedforward gain `g_r` (0 for none), and the change that the fan calls for at
//! the current setpoint, scaled by the feedforward gain `g_ff` (when `feedforward` is on).
//! So it moves only when `r` or `v` moves, and returns to the same value whenever they do.
//! The feedback removes what the static map and the gains below 1 leave.
//!
//! Two degrees of freedom ([`Schedule::reference`], which then replaces both static
//! feedforwards): the setpoint drives a [`ReferenceModel`] on the same map, started at
//! rest at the first sample's measurement. Its heater voltage is the feedforward level
//! (less the map's heater voltage at rest at that first measurement, so that the feedback's
//! own level starts at `u_start`, where the plant rests), and the blended PIDs act on the
//! error `y_m - y` between the model's output
//! and the measurement instead of on `r - y`: a step that the model follows asks nothing of
//! the feedback, which corrects only the plant's departure from the model.

use crate::pid::{Blending, BlendingError, ControlOutput, MultipleController, PidFilter};
use crate::reference::{Reference, ReferenceModel, ReferenceState};
use crate::validity::{CachedWeights, Validity};

/// Where the weights of a sample are taken along the heater axis.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Scheduling {
    #[default]
    PreviousOutput,
    Measurement,
    Setpoint,
}

crate::choice::impl_choice!(Scheduling, "scheduling point");

impl Scheduling {
    /// Every choice, with its number as an FMU parameter (`scheduling`).
    pub const ALL: [Scheduling; 3] = [
        Scheduling::PreviousOutput,
        Scheduling::Measurement,
        Scheduling::Setpoint,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Scheduling::PreviousOutput => "previous_output",
            Scheduling::Measurement => "measurement",
            Scheduling::Setpoint => "setpoint",
        }
    }
}

/// The heater voltage that holds the output `y` at rest at fan voltage `v`, in the form of
/// the heating plant's energy balance at rest (heating power `g u^2` against losses that
/// grow with the flow, which grows with `v`): `u_ss(y, v)^2 = c . [1, v, v^2, y, y v]`.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SteadyStateMap {
    pub c: [f64; 5],
}

impl SteadyStateMap {
    /// The terms the coefficients multiply.
    pub fn terms(y: f64, v: f64) -> [f64; 5] {
        [1.0, v, v * v, y, y * v]
    }

    /// `u_ss(y, v)`, clamped into `limits` (at the lower limit where `u^2` would be negative).
    pub fn heater_voltage(&self, y: f64, v: f64, [low, high]: [f64; 2]) -> f64 {
        self.heating(y, v).max(0.0).sqrt().clamp(low, high)
    }

    /// The heating input `u_ss(y, v)^2` itself, unclamped (V^2): `p_ss(y, v)`.
    pub fn heating(&self, y: f64, v: f64) -> f64 {
        self.c
            .iter()
            .zip(Self::terms(y, v))
            .map(|(c, x)| c * x)
            .sum()
    }

    /// `dp_ss/dy` at fan voltage `v`: `c_y + c_yv v` (V).
    pub fn slope(&self, v: f64) -> f64 {
        self.c[3] + self.c[4] * v
    }

    /// Whether `u_ss` rises with `y` at fan voltage `v` (`c_y + c_yv v > 0`).
    pub fn rises_at(&self, v: f64) -> bool {
        self.slope(v) > 0.0
    }
}

/// How a multiple-model controller is scheduled and fed forward.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    pub scheduling: Scheduling,
    pub map: SteadyStateMap,
    pub feedforward: bool,
    /// The fan feedforward's scale `g_ff`.
    pub feedforward_gain: f64,
    /// The setpoint feedforward's scale `g_r` (0: none), whether or not `feedforward` is on.
    pub setpoint_feedforward_gain: f64,
    /// The two-degree-of-freedom form's reference model (None: the error is `r - y`).
    pub reference: Option<ReferenceModel>,
}

impl Schedule {
    /// Weights at the previous output and no feedforward: how a single PID, or the paper's
    /// controllers, run (`map` is then used by nothing).
    pub fn unscheduled(map: SteadyStateMap) -> Schedule {
        Schedule {
            scheduling: Scheduling::PreviousOutput,
            map,
            feedforward: false,
            feedforward_gain: 1.0,
            setpoint_feedforward_gain: 0.0,
            reference: None,
        }
    }
}

/// The blended controller with its validity functions, scheduling and feedforward.
#[derive(Debug, Clone, PartialEq)]
pub struct ScheduledController {
    pub controller: MultipleController,
    pub validity: Validity,
    pub schedule: Schedule,
    weights: CachedWeights,
    /// The output applied over the last sample.
    pub u_previous: f64,
    /// Where the feedforward level is 0: the fan voltage at rest at the start, `v_0`, and
    /// the steady-state heater voltage at the first sample's setpoint there, `u_ss(r_0,
    /// v_0)`; with the reference model, the map's heater voltage at rest at the first
    /// sample's measurement and fan voltage (`None` before the first sample).
    pub v_reference: f64,
    pub u_reference: Option<f64>,
    /// The reference model's state (two degrees of freedom; `None` before the first sample).
    pub reference: Option<ReferenceState>,
    /// The sample time (s).
    pub sample_time: f64,
}

impl ScheduledController {
    /// At rest with output `u_start` and fan voltage `v_start`.
    pub fn new(
        locals: Vec<PidFilter>,
        limits: [f64; 2],
        blending: Blending,
        validity: Validity,
        schedule: Schedule,
        [u_start, v_start]: [f64; 2],
        sample_time: f64,
    ) -> Result<Self, BlendingError> {
        Ok(ScheduledController {
            weights: CachedWeights::new(locals.len()),
            controller: MultipleController::new(locals, limits, u_start, blending)?,
            validity,
            schedule,
            u_previous: u_start,
            v_reference: v_start,
            u_reference: None,
            reference: None,
            sample_time,
        })
    }

    /// The scheduling point `(along u, v)` at the inputs `[r, y, v]` of the current sample.
    #[inline]
    fn point(&self, [r, y, v]: [f64; 3]) -> [f64; 2] {
        let limits = self.controller.limits;
        let along_u = match self.schedule.scheduling {
            Scheduling::PreviousOutput => self.u_previous,
            Scheduling::Measurement => self.schedule.map.heater_voltage(y, v, limits),
            Scheduling::Setpoint => self.schedule.map.heater_voltage(r, v, limits),
        };
        [along_u, v]
    }

    /// The weights at the inputs `[r, y, v]` of the current sample.
    #[inline]
    pub fn weights(&mut self, inputs: [f64; 3]) -> &[f64] {
        let point = self.point(inputs);
        self.weights.at(&self.validity, &point)
    }

    /// The reference model's feedforward and output at the inputs `[r, y, v]` of the
    /// current sample (before the first, from rest at `y`).
    fn reference_at(&self, model: &ReferenceModel, [r, y, v]: [f64; 3]) -> Reference {
        let (map, limits) = (&self.schedule.map, self.controller.limits);
        match &self.reference {
            Some(state) => model.sample(state, map, r, v, limits),
            None => model.sample(&model.at_rest(y), map, r, v, limits),
        }
    }

    /// The map's heater voltage at rest at the measurement `y` and fan `v`: the reference
    /// model's feedforward level is 0 there at the first sample.
    fn rest_voltage(&self, [_, y, v]: [f64; 3]) -> f64 {
        ReferenceModel::rest_voltage(&self.schedule.map, y, v, self.controller.limits)
    }

    /// The static feedforward level `f(r, v)` at the inputs of the current sample.
    #[inline]
    fn feedforward_level(&self, [r, _, v]: [f64; 3]) -> f64 {
        let (schedule, limits) = (&self.schedule, self.controller.limits);
        if !schedule.feedforward && schedule.setpoint_feedforward_gain == 0.0 {
            return 0.0;
        }
        let u_ss = |r, v| schedule.map.heater_voltage(r, v, limits);
        let v0 = self.v_reference;
        let at_start_fan = u_ss(r, v0);
        let mut level = 0.0;
        if schedule.setpoint_feedforward_gain != 0.0 {
            level += schedule.setpoint_feedforward_gain
                * (at_start_fan - self.u_reference.unwrap_or(at_start_fan));
        }
        if schedule.feedforward {
            level += schedule.feedforward_gain * (u_ss(r, v) - at_start_fan);
        }
        level
    }

    /// The feedback's error, the output, the feedforward level and, with two degrees of
    /// freedom, the heating input that drives the reference model over this sample, at the
    /// inputs `[r, y, v]` of the current sample.
    #[inline]
    fn sample(&mut self, inputs: [f64; 3]) -> (f64, ControlOutput, f64, Option<f64>) {
        let (e, feedforward, heating) = match self.schedule.reference {
            Some(model) => {
                let reference = self.reference_at(&model, inputs);
                let level = reference.u
                    - self
                        .u_reference
                        .unwrap_or_else(|| self.rest_voltage(inputs));
                (reference.y - inputs[1], level, Some(reference.heating))
            }
            None => (inputs[0] - inputs[1], self.feedforward_level(inputs), None),
        };
        let point = self.point(inputs);
        let ScheduledController {
            controller,
            weights,
            validity,
            ..
        } = self;
        (
            e,
            controller.output(e, weights.at(validity, &point), feedforward),
            feedforward,
            heating,
        )
    }

    /// The reference output `y_m` of the current sample (two degrees of freedom; else `r`).
    pub fn reference_output(&self, inputs: [f64; 3]) -> f64 {
        match self.schedule.reference {
            Some(model) => self.reference_at(&model, inputs).y,
            None => inputs[0],
        }
    }

    /// The error and the output at the inputs `[r, y, v]` of the current sample.
    #[inline]
    pub fn output(&mut self, inputs: [f64; 3]) -> (f64, ControlOutput) {
        let (e, out, _, _) = self.sample(inputs);
        (e, out)
    }

    /// Commits the current sample.
    #[inline]
    pub fn advance(&mut self, inputs: [f64; 3]) {
        let (e, out, feedforward, heating) = self.sample(inputs);
        self.controller.advance(e, feedforward);
        self.u_previous = out.u;
        match (self.schedule.reference, heating) {
            (Some(model), Some(heating)) => {
                if self.reference.is_none() {
                    self.u_reference = Some(self.rest_voltage(inputs));
                }
                let state = self
                    .reference
                    .get_or_insert_with(|| model.at_rest(inputs[1]));
                model.advance(
                    state,
                    &self.schedule.map,
                    heating,
                    inputs[2],
                    self.sample_time,
                );
            }
            _ if self.u_reference.is_none() => {
                self.u_reference = Some(self.schedule.map.heater_voltage(
                    inputs[0],
                    self.v_reference,
                    self.controller.limits,
                ));
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::reference::ReferenceModel;

    #[test]
    fn the_map_by_hand() {
        // u^2 = (y - 1)(2 + 0.5 v) = -2 - 0.5 v + 2 y + 0.5 y v: at y = 1.5, v = 4,
        // u^2 = 0.5 * 4 = 2, u = sqrt 2.
        let map = SteadyStateMap {
            c: [-2.0, -0.5, 0.0, 2.0, 0.5],
        };
        assert!((map.heater_voltage(1.5, 4.0, [0.0, 2.0]) - 2f64.sqrt()).abs() < 1e-12);
        // Below ambient: u^2 < 0, the lower limit; far above: the upper one.
        assert_eq!(map.heater_voltage(0.9, 4.0, [0.0, 2.0]), 0.0);
        assert_eq!(map.heater_voltage(3.0, 4.0, [0.0, 2.0]), 2.0);
        assert!(
            map.rises_at(3.0)
                && !SteadyStateMap {
                    c: [0.0, 0.0, 0.0, 1.0, -0.5]
                }
                .rises_at(3.0)
        );
    }

    fn at_rest(
        blending: Blending,
        scheduling: Scheduling,
        feedforward: bool,
    ) -> ScheduledController {
        // Two local PIs on the map u^2 = (y - 1)(2 + 0.5 v), centres at u = 0.5 and 1.5.
        let map = SteadyStateMap {
            c: [-2.0, -0.5, 0.0, 2.0, 0.5],
        };
        let locals = vec![
            PidFilter::from_gains(1.0, 0.5, 0.0, 0.1),
            PidFilter::from_gains(3.0, 0.1, 0.0, 0.1),
        ];
        let validity = Validity {
            centres: vec![[0.5, 4.0], [1.5, 4.0]],
            sigma: [0.5, 1.0],
        };
        ScheduledController::new(
            locals,
            [0.0, 2.0],
            blending,
            validity,
            Schedule {
                scheduling,
                map,
                feedforward,
                feedforward_gain: 1.0,
                setpoint_feedforward_gain: 0.0,
                reference: None,
            },
            [1.0, 4.0],
            0.1,
        )
        .unwrap()
    }

    fn step(c: &mut ScheduledController, inputs: [f64; 3]) -> f64 {
        let (_, out) = c.output(inputs);
        c.advance(inputs);
        out.u
    }

    #[test]
    fn the_feedforward_moves_u_by_the_maps_change_when_v_moves() {
        // At zero error (r = y = 1.5) the feedback rests at u_start = 1; the fan from 4 to
        // 5 V adds u_ss(1.5, 5) - u_ss(1.5, 4) = sqrt(0.5 * 4.5) - sqrt(0.5 * 4) = 1.5 -
        // sqrt 2, and back at 4 V it is gone again. Without feedforward nothing moves.
        for blending in Blending::ALL {
            let mut c = at_rest(blending, Scheduling::PreviousOutput, true);
            assert!((step(&mut c, [1.5, 1.5, 4.0]) - 1.0).abs() < 1e-12);
            let up = step(&mut c, [1.5, 1.5, 5.0]);
            assert!(
                (up - (1.0 + 1.5 - 2f64.sqrt())).abs() < 1e-12,
                "{blending:?}: {up}"
            );
            assert!((step(&mut c, [1.5, 1.5, 5.0]) - up).abs() < 1e-12);
            assert!(
                (step(&mut c, [1.5, 1.5, 4.0]) - 1.0).abs() < 1e-12,
                "{blending:?}"
            );
            let mut off = at_rest(blending, Scheduling::PreviousOutput, false);
            assert!((step(&mut off, [1.5, 1.5, 5.0]) - 1.0).abs() < 1e-12);
            // With a feedforward gain of 0.6, 0.6 times the same change.
            let mut scaled = at_rest(blending, Scheduling::PreviousOutput, true);
            scaled.schedule.feedforward_gain = 0.6;
            step(&mut scaled, [1.5, 1.5, 4.0]);
            assert!(
                (step(&mut scaled, [1.5, 1.5, 5.0]) - (1.0 + 0.6 * (1.5 - 2f64.sqrt()))).abs()
                    < 1e-12,
                "{blending:?}"
            );
        }
    }

    #[test]
    fn the_setpoint_feedforward_moves_u_by_its_gain_times_the_maps_change_when_r_moves() {
        // Two equal local controllers with Kp = 0 (pure integrators, Ki = 0.3 1/s), so the
        // weights do not matter and a setpoint step shows the feedforward plus the
        // integral's trapezoid step, Ki T (e(k) + e(k-1)) / 2.
        // At v = 4, u_ss(1.5, 4) = sqrt 2 and u_ss(1.7, 4) = sqrt(0.7 * 4) = sqrt 2.8, so the
        // level adds 0.25 (sqrt 2.8 - sqrt 2) at g_r = 0.25.
        let map = SteadyStateMap {
            c: [-2.0, -0.5, 0.0, 2.0, 0.5],
        };
        let locals = vec![PidFilter::from_gains(0.0, 0.3, 0.0, 0.1); 2];
        let validity = Validity {
            centres: vec![[0.5, 4.0], [1.5, 4.0]],
            sigma: [0.5, 1.0],
        };
        let schedule = Schedule {
            scheduling: Scheduling::PreviousOutput,
            map,
            feedforward: false,
            feedforward_gain: 1.0,
            setpoint_feedforward_gain: 0.25,
            reference: None,
        };
        let mut c = ScheduledController::new(
            locals,
            [0.0, 2.0],
            Blending::Gains,
            validity,
            schedule,
            [1.0, 4.0],
            0.1,
        )
        .unwrap();
        // At rest, r = y = 1.5: u stays at u_start = 1 (the first sample has no previous r).
        assert!((step(&mut c, [1.5, 1.5, 4.0]) - 1.0).abs() < 1e-12);
        assert!((step(&mut c, [1.5, 1.5, 4.0]) - 1.0).abs() < 1e-12);
        // e = 0.2 after e = 0: the integral's step is 0.3 * 0.1 * 0.2 / 2 = 0.003.
        let feedforward = 0.25 * (2.8f64.sqrt() - 2f64.sqrt());
        let up = step(&mut c, [1.7, 1.5, 4.0]);
        assert!((up - (1.0 + feedforward + 0.003)).abs() < 1e-12, "{up}");
        // Back to r = y = 1.5 the level returns: u = 1 + the integral's two steps (0.003,
        // then 0.3 * 0.1 * (0 + 0.2) / 2 = 0.003) and nothing of the feedforward.
        let back = step(&mut c, [1.5, 1.5, 4.0]);
        assert!((back - 1.006).abs() < 1e-9, "{back}");
    }

    #[test]
    fn the_feedforward_level_is_a_function_of_r_and_v_whatever_the_path() {
        // Local controllers without gains, so u = u_start + f. On the map
        // u_ss(y, v) = sqrt((y - 1)(2 + 0.5 v)), from (r_0, v_0) = (1.5, 4), with g_r = 0.25
        // and g_ff = 0.6: f(r, v) = 0.25 (u_ss(r, 4) - sqrt 2) + 0.6 (u_ss(r, v) - u_ss(r, 4)).
        // Setpoint and fan move apart and in the same sample, in every form; the level at
        // each point is that function of the point alone, and back at (1.5, 4) it is 0.
        let u_ss = |y: f64, v: f64| ((y - 1.0) * (2.0 + 0.5 * v)).sqrt();
        let f = |r: f64, v: f64| {
            0.25 * (u_ss(r, 4.0) - 2f64.sqrt()) + 0.6 * (u_ss(r, v) - u_ss(r, 4.0))
        };
        let path = [
            [1.5, 4.0],
            [1.7, 4.0],
            [1.7, 4.6],
            [1.4, 4.6],
            [1.6, 3.5],
            [1.6, 4.0],
            [1.7, 4.6],
            [1.5, 4.0],
        ];
        for blending in Blending::ALL {
            let map = SteadyStateMap {
                c: [-2.0, -0.5, 0.0, 2.0, 0.5],
            };
            let schedule = Schedule {
                scheduling: Scheduling::PreviousOutput,
                map,
                feedforward: true,
                feedforward_gain: 0.6,
                setpoint_feedforward_gain: 0.25,
                reference: None,
            };
            let validity = Validity {
                centres: vec![[0.5, 4.0], [1.5, 4.0]],
                sigma: [0.5, 1.0],
            };
            let mut c = ScheduledController::new(
                vec![PidFilter::from_gains(0.0, 0.0, 0.0, 0.1); 2],
                [0.0, 2.0],
                blending,
                validity,
                schedule,
                [1.0, 4.0],
                0.1,
            )
            .unwrap();
            for [r, v] in path {
                // r = y: no error, only the level moves u.
                let u = step(&mut c, [r, r, v]);
                assert!(
                    (u - (1.0 + f(r, v))).abs() < 1e-12,
                    "{blending:?} at ({r}, {v}): {u}"
                );
            }
            assert!(
                (step(&mut c, [1.5, 1.5, 4.0]) - 1.0).abs() < 1e-12,
                "{blending:?}"
            );
        }
    }

    /// A PI at rest on the map `u^2 = (y - 1)(2 + 0.5 v)` with the reference model of
    /// `K_h` = 20 V s, a 1 s sensor and 2 samples of delay, `T_r` = 2 s, at y = r = 1.5,
    /// v = 4 (u_start = sqrt 2).
    fn two_degrees() -> ScheduledController {
        let map = SteadyStateMap {
            c: [-2.0, -0.5, 0.0, 2.0, 0.5],
        };
        let reference = ReferenceModel {
            response_time: 2.0,
            heat_storage: 20.0,
            sensor_time: 1.0,
            delay: 2,
        };
        let schedule = Schedule {
            reference: Some(reference),
            ..Schedule::unscheduled(map)
        };
        let validity = Validity {
            centres: vec![[1.0, 4.0]],
            sigma: [1.0, 1.0],
        };
        ScheduledController::new(
            vec![PidFilter::from_gains(2.0, 0.2, 0.0, 0.1)],
            [0.0, 2.0],
            Blending::Gains,
            validity,
            schedule,
            [2f64.sqrt(), 4.0],
            0.1,
        )
        .unwrap()
    }

    /// Runs `c` against a plant that is a reference model on `map` with `plant`'s settings,
    /// from rest at 1.5 V, through the setpoints `r` (one per sample); `(y, u, y_m)` per sample.
    fn against(
        c: &mut ScheduledController,
        plant: ReferenceModel,
        map: SteadyStateMap,
        r: &[f64],
    ) -> Vec<(f64, f64, f64)> {
        let mut state = plant.at_rest(1.5);
        r.iter()
            .map(|&r| {
                let inputs = [r, state.sensor, 4.0];
                let y_m = c.reference_output(inputs);
                let (_, out) = c.output(inputs);
                c.advance(inputs);
                let y = state.sensor;
                plant.advance(&mut state, &map, out.u * out.u, 4.0, 0.1);
                (y, out.u, y_m)
            })
            .collect()
    }

    #[test]
    fn on_a_plant_that_is_its_model_the_feedback_stays_silent() {
        // The plant is the controller's own reference model: y = y_m at every sample, so the
        // PI's error y_m - y is 0 and u is the feedforward alone. A step from 1.5 to 1.9 V
        // starts at the heater's bound (the law asks p = 2 + 10 * 0.4 = 6 > 4) and ends at
        // u_ss(1.9, 4) = sqrt(0.9 * 4) = sqrt 3.6, without passing the setpoint.
        let mut c = two_degrees();
        let model = c.schedule.reference.unwrap();
        let map = c.schedule.map;
        let r: Vec<f64> = (0..1500).map(|k| if k < 10 { 1.5 } else { 1.9 }).collect();
        let run = against(&mut c, model, map, &r);
        for (k, &(y, _, y_m)) in run.iter().enumerate() {
            assert!((y - y_m).abs() < 1e-12, "sample {k}: y {y}, y_m {y_m}");
        }
        assert_eq!(run[10].1, 2.0);
        let (y, u, _) = *run.last().unwrap();
        assert!(
            (y - 1.9).abs() < 1e-6 && (u - 3.6f64.sqrt()).abs() < 1e-6,
            "{y} {u}"
        );
        assert!(run.iter().all(|&(y, _, _)| y <= 1.9 + 1e-9));
    }

    #[test]
    fn a_loop_that_starts_off_its_setpoint_gets_the_laws_first_push_at_once() {
        // At rest at y = 1.5 (u_start = sqrt 2, the map's heater voltage there) with r = 1.6
        // from the first sample: the PI's error is 0 (the model starts at y), and the
        // feedforward is the law's p = 2 + (20 / 2) * 0.1 = 3 less the rest's 2, so
        // u = sqrt 2 + (sqrt 3 - sqrt 2) = sqrt 3.
        let mut c = two_degrees();
        let (_, out) = c.output([1.6, 1.5, 4.0]);
        assert!((out.u - 3f64.sqrt()).abs() < 1e-12, "{out:?}");
    }

    #[test]
    fn on_a_plant_unlike_its_model_the_feedback_removes_the_offset() {
        // A plant that stores half as much heat again and needs 0.3 V^2 more to hold any
        // temperature: the reference model's feedforward alone would settle 0.15 V low;
        // the PI on y_m - y brings y to the setpoint.
        let mut c = two_degrees();
        let plant = ReferenceModel {
            heat_storage: 30.0,
            sensor_time: 1.5,
            delay: 3,
            ..c.schedule.reference.unwrap()
        };
        let map = SteadyStateMap {
            c: [-1.7, -0.5, 0.0, 2.0, 0.5],
        };
        let r: Vec<f64> = (0..4000).map(|k| if k < 10 { 1.5 } else { 1.8 }).collect();
        let run = against(&mut c, plant, map, &r);
        let (y, _, y_m) = *run.last().unwrap();
        assert!(
            (y - 1.8).abs() < 1e-4 && (y_m - 1.8).abs() < 1e-6,
            "y {y}, y_m {y_m}"
        );
    }

    #[test]
    fn the_scheduling_point_follows_its_variable() {
        // At y = 1.5, v = 4: u_ss = sqrt 2 = 1.414, near the second centre; at r = 1.1,
        // u_ss = sqrt(0.4) = 0.632, near the first; u(k-1) = u_start = 1, halfway.
        let inputs = [1.1, 1.5, 4.0];
        let w = |scheduling| {
            at_rest(Blending::Gains, scheduling, false)
                .weights(inputs)
                .to_vec()
        };
        let by_hand = |u: f64| {
            let rho = [
                (-0.5 * ((u - 0.5) / 0.5f64).powi(2)).exp(),
                (-0.5 * ((u - 1.5) / 0.5f64).powi(2)).exp(),
            ];
            rho[1] / (rho[0] + rho[1])
        };
        assert!((w(Scheduling::Measurement)[1] - by_hand(2f64.sqrt())).abs() < 1e-12);
        assert!((w(Scheduling::Setpoint)[1] - by_hand(0.4f64.sqrt())).abs() < 1e-12);
        assert!((w(Scheduling::PreviousOutput)[1] - 0.5).abs() < 1e-12);
    }
}
