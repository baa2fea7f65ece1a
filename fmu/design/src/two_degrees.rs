//! The two-degree-of-freedom design on the identified multiple model
//! ([`multimodel::reference`]): the reference model's heat storage, sensor time and delay
//! fitted through the steady-state map, to the rig's own logged experiments
//! ([`fit_to_logs`]) or, where there are none, to the identified model's open-loop steps
//! ([`fit_reference`]); and each local feedback PI by SIMC ([`crate::simc`]) on a
//! first-order-plus-delay fit of the model's step at that local controller's centre; and
//! the fitted reference model as a plant ([`ReferencePlant`]), a second model of the rig
//! that other designs check themselves on. Nothing here is tuned in closed loop: the reference model carries the setpoint
//! response, the feedback only the plant's departure from it, so textbook rules on the
//! identified model suffice.

use multimodel::{ReferenceModel, ReferenceState, SteadyStateMap};

use crate::bound::response;
use crate::loop_tuning::{LoopPlant, PlantModel};
use crate::simc::{simc_pi, step_test, FirstOrderDelay, Pi};
use crate::tuning::nelder_mead;

/// The step tests the reference model is fitted to: fan voltages (V), and heater steps
/// `[from, to]` (V) at each, up and down across the heater's range.
pub const FIT_FANS: [f64; 3] = [3.5, 4.0, 4.5];
pub const FIT_STEPS: [[f64; 2]; 2] = [[0.8, 1.5], [1.5, 0.8]];
/// How long each fit step runs (samples): four time constants of the slowest regime.
pub const FIT_SAMPLES: usize = 800;
/// The longest delay the fit tries (samples).
pub const MAX_FIT_DELAY: usize = 20;

/// The fitted reference model (its response time is the caller's to choose).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ReferenceFit {
    /// `K_h` (V s).
    pub heat_storage: f64,
    /// s.
    pub sensor_time: f64,
    /// Samples.
    pub delay: usize,
    /// The root-mean-square error: over every fit step as a fraction of each step
    /// ([`fit_to_steps`]), or over the logs as a fraction of each log's standard deviation
    /// ([`fit_to_logs`]).
    pub rms_error: f64,
}

/// The reference model's response to the heating input of `[u0, u1]` at fan `v`, from rest
/// at `y0`: driven by the map's heating input at `y0` plus the step's change of `u^2`, so
/// that the map's own error at rest does not enter the fit of the dynamics.
fn reference_response(
    model: &ReferenceModel,
    map: &SteadyStateMap,
    y0: f64,
    [u0, u1]: [f64; 2],
    v: f64,
    samples: usize,
    sample_time: f64,
) -> Vec<f64> {
    let heating = map.heating(y0, v) + u1 * u1 - u0 * u0;
    let mut state = model.at_rest(y0);
    (0..samples)
        .map(|_| {
            let y = state.sensor;
            model.advance(&mut state, map, heating, v, sample_time);
            y
        })
        .collect()
}

/// One open-loop step test: the fan voltage, the heater step `[from, to]` and the response
/// (from rest, the step applied at the first sample).
pub type StepTest = (f64, [f64; 2], Vec<f64>);

/// The least-squares fit of `K_h`, the sensor time and the delay to the identified model's
/// responses to [`FIT_STEPS`] at [`FIT_FANS`] ([`fit_to_steps`]).
pub fn fit_reference(model: &PlantModel, map: &SteadyStateMap, sample_time: f64) -> ReferenceFit {
    let start = |u, v| model.plant(u, v);
    let tests: Vec<StepTest> = FIT_FANS
        .iter()
        .flat_map(|&v| FIT_STEPS.iter().map(move |&step| (v, step)))
        .map(|(v, step)| {
            (
                v,
                step,
                response(&start, step[0], v, &vec![step[1]; FIT_SAMPLES]),
            )
        })
        .collect();
    fit_to_steps(&tests, map, sample_time)
}

/// A step response as the fraction of its own final change (the mean of its last tenth):
/// its shape, whatever its gain.
fn normalised(y: &[f64]) -> Vec<f64> {
    let tail = (y.len() / 10).max(1);
    let change = y[y.len() - tail..].iter().sum::<f64>() / tail as f64 - y[0];
    y.iter().map(|value| (value - y[0]) / change).collect()
}

/// The fit to `tests`, of the shapes alone ([`normalised`]: the gain is the map's, and
/// the map's error at rest must not bend the dynamics): for each delay up to
/// [`MAX_FIT_DELAY`], Nelder-Mead on the logarithms of `K_h` and the sensor time from
/// 40 V s and 2 s; the best delay. The error is in fractions of each step.
pub fn fit_to_steps(tests: &[StepTest], map: &SteadyStateMap, sample_time: f64) -> ReferenceFit {
    let count = tests.iter().map(|t| t.2.len()).sum::<usize>() as f64;
    let error = |x: &[f64], delay: usize| {
        let candidate = ReferenceModel {
            response_time: 1.0,
            heat_storage: x[0].exp(),
            sensor_time: x[1].exp(),
            delay,
        };
        tests
            .iter()
            .map(|(v, step, y)| {
                let y_m =
                    reference_response(&candidate, map, y[0], *step, *v, y.len(), sample_time);
                let (shape, shape_m) = (normalised(y), normalised(&y_m));
                shape
                    .iter()
                    .zip(&shape_m)
                    .map(|(a, b)| (a - b).powi(2))
                    .sum::<f64>()
            })
            .sum::<f64>()
    };
    (0..=MAX_FIT_DELAY)
        .map(|delay| {
            let objective = |x: &[f64]| error(x, delay);
            let x = nelder_mead(
                &objective,
                &nelder_mead(&objective, &[40f64.ln(), 2f64.ln()], 0.3, 300),
                0.05,
                300,
            );
            ReferenceFit {
                heat_storage: x[0].exp(),
                sensor_time: x[1].exp(),
                delay,
                rms_error: (error(&x, delay) / count).sqrt(),
            }
        })
        .min_by(|a, b| a.rms_error.total_cmp(&b.rms_error))
        .expect("at least one delay")
}

/// A logged experiment: the heater and fan voltages (V) and the sensor's output (V), sample
/// by sample.
#[derive(Debug, Clone, Copy)]
pub struct Log<'a> {
    pub u: &'a [f64],
    pub v: &'a [f64],
    pub y: &'a [f64],
}

/// The reference model's output on `log`'s inputs, from rest at its first output, under
/// the heating input `u^2 + bias`. (The experiments start at rest; a log that does not
/// adds its first transient to the error.)
fn log_response(
    model: &ReferenceModel,
    map: &SteadyStateMap,
    log: &Log,
    bias: f64,
    sample_time: f64,
) -> Vec<f64> {
    let mut state = model.at_rest(log.y[0]);
    log.u
        .iter()
        .zip(log.v)
        .map(|(&u, &v)| {
            let y = state.sensor;
            model.advance(&mut state, map, u * u + bias, v, sample_time);
            y
        })
        .collect()
}

/// The squared error of `model` on `log` under the heating bias that fits it best, as a
/// fraction of the log's variance. The model is linear in its temperature at each fan
/// voltage, so its output is affine in the bias, `y_0 + bias g`: the least-squares bias is
/// `<g, y - y_0> / <g, g>`. The bias takes up the steady-state map's error over the log's
/// range, which must not bend the fit of the dynamics.
fn log_error(model: &ReferenceModel, map: &SteadyStateMap, log: &Log, sample_time: f64) -> f64 {
    let at_zero = log_response(model, map, log, 0.0, sample_time);
    let gain: Vec<f64> = log_response(model, map, log, 1.0, sample_time)
        .iter()
        .zip(&at_zero)
        .map(|(one, zero)| one - zero)
        .collect();
    let misfit: Vec<f64> = log
        .y
        .iter()
        .zip(&at_zero)
        .map(|(y, zero)| y - zero)
        .collect();
    let bias = dot(&gain, &misfit) / dot(&gain, &gain).max(f64::MIN_POSITIVE);
    let mean = log.y.iter().sum::<f64>() / log.y.len() as f64;
    let spread: f64 = log.y.iter().map(|y| (y - mean).powi(2)).sum();
    let error = misfit
        .iter()
        .zip(&gain)
        .map(|(m, g)| (m - bias * g).powi(2))
        .sum::<f64>()
        / spread.max(f64::MIN_POSITIVE);
    // A model the map cannot run (a slope of 0 at some fan voltage) is no fit.
    if error.is_finite() {
        error
    } else {
        f64::INFINITY
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The fit of `K_h`, the sensor time and the delay to logged experiments on the rig itself
/// ([`log_error`], each log weighted by its own variance): for each delay up to
/// [`MAX_FIT_DELAY`], Nelder-Mead on the logarithms of `K_h` and the sensor time from
/// `start`'s; the best delay. The reference model has the plant's own structure (one heat
/// balance, a sensor lag, a transport delay), so fitted to the rig's data it holds the
/// rig's lag as lag where a black-box model of another structure may have taken it as
/// delay. The error is the root mean square over the logs, as a fraction of each log's
/// standard deviation.
///
/// Logs of unequal columns are cut to their shortest column, and empty ones are left out;
/// with none left, `start` is the fit.
pub fn fit_to_logs(
    logs: &[Log],
    map: &SteadyStateMap,
    sample_time: f64,
    start: &ReferenceFit,
) -> ReferenceFit {
    let logs: Vec<Log> = logs
        .iter()
        .map(|log| {
            let n = log.u.len().min(log.v.len()).min(log.y.len());
            Log {
                u: &log.u[..n],
                v: &log.v[..n],
                y: &log.y[..n],
            }
        })
        .filter(|log| !log.y.is_empty())
        .collect();
    if logs.is_empty() {
        return *start;
    }
    let error = |x: &[f64], delay: usize| {
        let candidate = ReferenceModel {
            response_time: 1.0,
            heat_storage: x[0].exp(),
            sensor_time: x[1].exp(),
            delay,
        };
        logs.iter()
            .map(|log| log_error(&candidate, map, log, sample_time))
            .sum::<f64>()
            / logs.len() as f64
    };
    let from = [
        start.heat_storage.ln(),
        start.sensor_time.max(sample_time).ln(),
    ];
    (0..=MAX_FIT_DELAY)
        .map(|delay| {
            let objective = |x: &[f64]| error(x, delay);
            let x = nelder_mead(&objective, &from, 0.2, 120);
            ReferenceFit {
                heat_storage: x[0].exp(),
                sensor_time: x[1].exp(),
                delay,
                rms_error: error(&x, delay).sqrt(),
            }
        })
        .min_by(|a, b| a.rms_error.total_cmp(&b.rms_error))
        .expect("at least one delay")
}

/// The fitted reference model as a plant in a loop: a second model of the rig, of the
/// rig's own structure, beside the identified blend. Driven, as in the fits, by the heating
/// input `u^2 + bias`, the bias the one that holds it at rest where it starts, so that the
/// steady-state map's own error does not enter its dynamics.
#[derive(Debug, Clone)]
pub struct ReferencePlant {
    model: ReferenceModel,
    map: SteadyStateMap,
    state: ReferenceState,
    bias: f64,
    sample_time: f64,
}

impl ReferencePlant {
    /// At rest at output `y` under the heater voltage `u` at fan voltage `v`.
    pub fn at_rest(
        fit: &ReferenceFit,
        map: &SteadyStateMap,
        [y, u, v]: [f64; 3],
        sample_time: f64,
    ) -> Self {
        let model = ReferenceModel {
            // The law's response time plays no part in a plant.
            response_time: 1.0,
            heat_storage: fit.heat_storage,
            sensor_time: fit.sensor_time,
            delay: fit.delay,
        };
        ReferencePlant {
            state: model.at_rest(y),
            model,
            map: *map,
            bias: map.heating(y, v) - u * u,
            sample_time,
        }
    }
}

impl LoopPlant for ReferencePlant {
    fn output(&mut self, _v: f64) -> f64 {
        self.state.sensor
    }

    fn advance(&mut self, _y: f64, u: f64, v: f64) {
        let heating = u * u + self.bias;
        self.model
            .advance(&mut self.state, &self.map, heating, v, self.sample_time);
    }
}

/// How far each local step test moves the heater around its centre (V), and how long it runs (samples).
pub const LOCAL_STEP: f64 = 0.25;
pub const LOCAL_STEP_SAMPLES: usize = 2000;

/// The feedback PI of a local controller at `centre = (u, v)`: SIMC with the closed-loop
/// time constant `tau_c` on the first-order-plus-delay fit of the model's step from
/// `u - LOCAL_STEP` to `u + LOCAL_STEP` (the lower end kept above 0.05 V) at `v`; with the fit.
pub fn local_feedback(
    model: &PlantModel,
    [u, v]: [f64; 2],
    tau_c: f64,
    sample_time: f64,
) -> (Pi, FirstOrderDelay) {
    let start = |u, v| model.plant(u, v);
    let fit = step_test(
        &start,
        [(u - LOCAL_STEP).max(0.05), u + LOCAL_STEP],
        v,
        LOCAL_STEP_SAMPLES,
        sample_time,
    );
    (simc_pi(&fit, tau_c), fit)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The map p_ss(y, v) = (y - 1)(0.5 + 0.5 v): slope b = 2.5 at v = 4.
    const MAP: SteadyStateMap = SteadyStateMap {
        c: [-0.5, -0.5, 0.0, 0.5, 0.5],
    };

    #[test]
    fn the_reference_plant_rests_where_it_starts_and_steps_as_the_heat_balance_says() {
        // MAP (b = 2.5 at v = 4), K_h = 10 V s, no sensor lag or delay. At rest at y = 1.2 under u = 1 the bias is
        // p_ss(1.2, 4) - 1 = -0.5, so u = 1 holds it. Under u = 1.2 the heating input is
        // 1.44 - 0.5 = 0.94: one sample moves y by (0.94 - 0.5)(1 - exp(-0.1 * 2.5 / 10)) / 2.5,
        // and y comes to rest at 1 + 0.94 / 2.5 = 1.376.
        let map = MAP;
        let fit = ReferenceFit {
            heat_storage: 10.0,
            sensor_time: 0.0,
            delay: 0,
            rms_error: 0.0,
        };
        let mut plant = ReferencePlant::at_rest(&fit, &map, [1.2, 1.0, 4.0], 0.1);
        for _ in 0..50 {
            plant.advance(1.2, 1.0, 4.0);
        }
        assert!((plant.output(4.0) - 1.2).abs() < 1e-12);
        plant.advance(1.2, 1.2, 4.0);
        let one = 1.2 + 0.44 * (1.0 - (-0.025f64).exp()) / 2.5;
        assert!(
            (plant.output(4.0) - one).abs() < 1e-12,
            "{}",
            plant.output(4.0)
        );
        for _ in 0..5000 {
            plant.advance(0.0, 1.2, 4.0);
        }
        assert!(
            (plant.output(4.0) - 1.376).abs() < 1e-9,
            "{}",
            plant.output(4.0)
        );
    }

    #[test]
    fn the_fit_recovers_a_reference_model_from_its_own_steps() {
        // Steps made by a reference model of K_h = 33 V s, a 1.7 s sensor and 4 samples of
        // delay on the map p_ss(y, v) = (y - 1)(0.5 + 0.5 v) (b = 2.5 at v = 4): the fit
        // finds the same three.
        let map = MAP;
        let truth = ReferenceModel {
            response_time: 1.0,
            heat_storage: 33.0,
            sensor_time: 1.7,
            delay: 4,
        };
        let tests: Vec<StepTest> = [4.5]
            .iter()
            .flat_map(|&v| FIT_STEPS.iter().map(move |&step| (v, step)))
            .map(|(v, step)| {
                let y0 = 1.0 + step[0] * step[0] / map.slope(v);
                (
                    v,
                    step,
                    reference_response(&truth, &map, y0, step, v, 400, 0.1),
                )
            })
            .collect();
        let fit = fit_to_steps(&tests, &map, 0.1);
        assert_eq!(fit.delay, 4, "{fit:?}");
        assert!(
            (fit.heat_storage - 33.0).abs() < 1e-3
                && (fit.sensor_time - 1.7).abs() < 1e-3
                && fit.rms_error < 1e-6,
            "{fit:?}"
        );
    }

    #[test]
    fn the_fit_recovers_a_reference_model_from_logs_with_a_biased_map() {
        // Logs made by a reference model of K_h = 33 V s, a 1.7 s sensor and 4 samples of
        // delay on random heater and fan levels, with heating inputs 0.04 and -0.03 V^2 off
        // the map the fit is given (the map's error over each log's range): the fit finds
        // the three from a start well away, and its error vanishes.
        let map = MAP;
        let truth = ReferenceModel {
            response_time: 1.0,
            heat_storage: 33.0,
            sensor_time: 1.7,
            delay: 4,
        };
        // Levels held for 3 to 15 s from a linear congruential sequence: u in [0.5, 1.8] V, v in [3.5, 4.5] V.
        let mut state = 12345u64;
        let mut uniform = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let logs: Vec<(Vec<f64>, Vec<f64>, Vec<f64>)> = [0.04, -0.03]
            .iter()
            .map(|&bias| {
                let (mut u, mut v) = (Vec::new(), Vec::new());
                while u.len() < 3000 {
                    let (level, fan, held) = (
                        0.5 + 1.3 * uniform(),
                        3.5 + uniform(),
                        30 + (120.0 * uniform()) as usize,
                    );
                    u.extend(std::iter::repeat_n(level, held));
                    v.extend(std::iter::repeat_n(fan, held));
                }
                let y0 = 1.0 + u[0] * u[0] / map.slope(v[0]);
                let y = log_response(
                    &truth,
                    &map,
                    &Log {
                        u: &u,
                        v: &v,
                        y: &[y0],
                    },
                    bias,
                    0.1,
                );
                (u, v, y)
            })
            .collect();
        let logs: Vec<Log> = logs.iter().map(|(u, v, y)| Log { u, v, y }).collect();
        let start = ReferenceFit {
            heat_storage: 45.0,
            sensor_time: 0.8,
            delay: 0,
            rms_error: 0.0,
        };
        let fit = fit_to_logs(&logs, &map, 0.1, &start);
        assert_eq!(fit.delay, 4, "{fit:?}");
        assert!(
            (fit.heat_storage - 33.0).abs() < 1e-2
                && (fit.sensor_time - 1.7).abs() < 1e-2
                && fit.rms_error < 1e-3,
            "{fit:?}"
        );
    }
}
