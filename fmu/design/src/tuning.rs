//! PID tuning on an identified local model: the gains `(Kp, Ki, Kd)` that minimise the
//! integrated absolute error of a setpoint step, simulated in closed loop on the model
//! around its operating point with the output saturated, under bounds on overshoot and
//! settling time (penalised beyond them). The search is Nelder-Mead on the logarithms of
//! the gains, from a fixed start and restarted once from its result, so the result is
//! reproducible.

use multimodel::{Armax, Blending, InformationVector, MultipleController, PidFilter};

use crate::step_response::{measure, total_variation, StepMeasures};

/// The step a design is judged on.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StepSpec {
    /// Setpoint step (V of sensor output).
    pub step: f64,
    /// Simulated time after the step (s).
    pub duration: f64,
    pub max_overshoot_percent: f64,
    pub max_settling_time: f64,
    /// Output limits of the controller (V).
    pub limits: [f64; 2],
    pub sample_time: f64,
    /// Weight of the control signal's total variation in the cost (s).
    pub effort_weight: f64,
    /// Perturbations the design must also survive: (extra input delay in samples, gain factor).
    pub robustness: &'static [(usize, f64)],
}

impl StepSpec {
    /// Our design rule for the heater: +0.2 V (4 degC), 5 % overshoot, 40 s to settle, also
    /// with 0.5 s more delay and with 1.5 times the gain.
    pub const HEATER: StepSpec = StepSpec {
        step: 0.2,
        duration: 100.0,
        max_overshoot_percent: 5.0,
        max_settling_time: 40.0,
        limits: [0.0, 2.0],
        sample_time: 0.1,
        effort_weight: 1.0,
        robustness: &[(5, 1.0), (0, 1.5)],
    };
}

/// A tuned controller and how its step looks on the model.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Tuned {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
    pub measures: StepMeasures,
}

/// The closed-loop step response on `model` at rest at `operating = (u0, v0)`: the
/// output (deviation units of the model) and the control signal from the step on. A direct
/// term `b_u0` of the model is applied with a one-sample computational delay (the
/// controller needs y(k)).
pub fn closed_loop_step(
    model: &Armax,
    operating: [f64; 2],
    filter: PidFilter,
    spec: &StepSpec,
) -> (Vec<f64>, Vec<f64>) {
    let [u0, v0] = operating;
    let regression = model.regression(&model.lags());
    let mut psi = InformationVector::zeros(&model.lags());
    let rest = model.steady_state(&[u0, v0]);
    psi.fill(rest, &[u0, v0]);
    let mut controller = MultipleController::new(vec![filter], spec.limits, u0, Blending::Outputs)
        .expect("the outputs form runs any filter");
    let target = rest + spec.step;
    let mut u = u0;
    let samples = (spec.duration / spec.sample_time).round() as usize;
    (0..samples)
        .map(|_| {
            let y = regression.output(&psi, &[u, v0]);
            let e = target - y;
            u = controller.output(e, &[1.0], 0.0).u;
            controller.advance(e, 0.0);
            psi.shift(y, &[u, v0]);
            (y, u)
        })
        .unzip()
}

/// The design cost: IAE per unit step, plus the control signal's total variation per unit
/// step weighted by `effort_weight` (which keeps the gains robust to the model's errors:
/// an oscillating u costs), plus penalties beyond the bounds; infinite for a response that
/// diverges or never settles.
fn cost(
    model: &Armax,
    operating: [f64; 2],
    gains: [f64; 3],
    spec: &StepSpec,
) -> (f64, StepMeasures) {
    let filter = PidFilter::from_gains(gains[0], gains[1], gains[2], spec.sample_time);
    let (y, u) = closed_loop_step(model, operating, filter, spec);
    let rest = model.steady_state(&operating);
    let m = measure(
        &y,
        rest,
        rest + spec.step,
        spec.sample_time,
        spec.duration / 10.0,
    );
    let mut j = m.iae / spec.step.abs()
        + spec.effort_weight * total_variation(operating[0], &u) / spec.step.abs();
    j += 2.0 * (m.overshoot_percent - spec.max_overshoot_percent).max(0.0);
    // A response that has not settled by the end counts as settling at the end: the
    // penalty stays graded, so the search can still tell better from worse.
    let settling = if m.settling_time.is_nan() {
        spec.duration
    } else {
        m.settling_time
    };
    j += 2.0 * (settling - spec.max_settling_time).max(0.0);
    (if j.is_finite() { j } else { f64::INFINITY }, m)
}

/// Nelder-Mead minimisation of `f` from `start` with initial steps `scale`.
pub fn nelder_mead(
    f: &dyn Fn(&[f64]) -> f64,
    start: &[f64],
    scale: f64,
    iterations: usize,
) -> Vec<f64> {
    let n = start.len();
    let mut simplex: Vec<(Vec<f64>, f64)> = (0..=n)
        .map(|i| {
            let mut x = start.to_vec();
            if i > 0 {
                x[i - 1] += scale;
            }
            let fx = f(&x);
            (x, fx)
        })
        .collect();
    let along = |a: &[f64], b: &[f64], t: f64| -> Vec<f64> {
        a.iter().zip(b).map(|(a, b)| a + t * (b - a)).collect()
    };
    for _ in 0..iterations {
        simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
        let centroid: Vec<f64> = (0..n)
            .map(|k| simplex[..n].iter().map(|(x, _)| x[k]).sum::<f64>() / n as f64)
            .collect();
        let worst = simplex[n].clone();
        let reflected = along(&centroid, &worst.0, -1.0);
        let fr = f(&reflected);
        if fr < simplex[0].1 {
            let expanded = along(&centroid, &worst.0, -2.0);
            let fe = f(&expanded);
            simplex[n] = if fe < fr {
                (expanded, fe)
            } else {
                (reflected, fr)
            };
        } else if fr < simplex[n - 1].1 {
            simplex[n] = (reflected, fr);
        } else {
            let contracted = along(&centroid, &worst.0, 0.5);
            let fc = f(&contracted);
            if fc < worst.1 {
                simplex[n] = (contracted, fc);
            } else {
                let best = simplex[0].0.clone();
                for vertex in simplex.iter_mut().skip(1) {
                    vertex.0 = along(&best, &vertex.0, 0.5);
                    vertex.1 = f(&vertex.0);
                }
            }
        }
    }
    simplex.sort_by(|a, b| a.1.total_cmp(&b.1));
    simplex.swap_remove(0).0
}

/// The model with its heater path delayed by `samples` more and its gain scaled by `gain`:
/// the errors an identified model of a delayed, nonlinear plant is likely to have.
fn perturbed(model: &Armax, samples: usize, gain: f64) -> Armax {
    let mut b = model.b.clone();
    b[0] = std::iter::repeat_n(0.0, samples)
        .chain(b[0].iter().map(|x| x * gain))
        .collect();
    Armax { b, ..model.clone() }
}

/// Tunes a PID with integral action on `model` at `operating` for `spec`. The cost is the
/// worst over the model and [`StepSpec::robustness`] perturbations of it, so that the
/// gains hold up on the real plant, whose delays and gains the model only approximates.
pub fn tune_pid(model: &Armax, operating: [f64; 2], spec: &StepSpec) -> Tuned {
    let gains = |x: &[f64]| [x[0].exp(), x[1].exp(), x[2].exp()];
    let models: Vec<Armax> = std::iter::once(model.clone())
        .chain(
            spec.robustness
                .iter()
                .map(|&(samples, gain)| perturbed(model, samples, gain)),
        )
        .collect();
    let objective = |x: &[f64]| {
        models
            .iter()
            .map(|m| cost(m, operating, gains(x), spec).0)
            .fold(0.0, f64::max)
    };
    // Start: Kp = 1, Ki = 0.05 1/s, Kd = 0.1 s; then a restart from the result, with a fresh
    // simplex, so that one collapsed early does not end the search.
    let first = nelder_mead(&objective, &[0.0, 0.05f64.ln(), 0.1f64.ln()], 1.0, 300);
    let best = gains(&nelder_mead(&objective, &first, 0.5, 300));
    let (_, measures) = cost(model, operating, best, spec);
    Tuned {
        kp: best[0],
        ki: best[1],
        kd: best[2],
        measures,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nelder_mead_finds_a_quadratic_minimum() {
        let f =
            |x: &[f64]| (x[0] - 1.0).powi(2) + 2.0 * (x[1] + 2.0).powi(2) + (x[2] - 0.5).powi(2);
        let x = nelder_mead(&f, &[0.0, 0.0, 0.0], 1.0, 300);
        assert!(
            (x[0] - 1.0).abs() < 1e-4 && (x[1] + 2.0).abs() < 1e-4 && (x[2] - 0.5).abs() < 1e-4,
            "{x:?}"
        );
    }

    #[test]
    fn a_tuned_loop_on_a_first_order_lag_meets_its_bounds() {
        // y(k) = 0.98 y(k-1) + 0.02 u(k-1): gain 1, time constant about 5 s.
        let model = Armax {
            a: vec![-0.98],
            b: vec![vec![0.0, 0.02], vec![0.0]],
            intercept: 0.0,
        };
        let spec = StepSpec {
            limits: [0.0, 5.0],
            ..StepSpec::HEATER
        };
        let tuned = tune_pid(&model, [1.0, 4.0], &spec);
        let m = tuned.measures;
        assert!(
            m.overshoot_percent <= 5.0 + 0.5 && m.settling_time <= 40.0,
            "{tuned:?}"
        );
        assert!(m.steady_state_error_percent.abs() < 1.0, "{tuned:?}");
        assert!(tuned.ki > 0.0);
    }
}
