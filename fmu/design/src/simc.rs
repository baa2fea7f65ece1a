//! The textbook first tuning: a first-order-plus-delay model fitted to one open-loop step
//! test, and Skogestad's SIMC rule for a PI controller on it (S. Skogestad, "Simple
//! analytic rules for model reduction and PID controller tuning", J. Process Control 13
//! (2003) 291-309): `Kc = tau / (K (tau_c + theta))`, `Ti = min(tau, 4 (tau_c + theta))`,
//! with `tau_c = theta` for tight control.

use crate::bound::response;
use crate::loop_tuning::LoopPlant;
use crate::tuning::nelder_mead;

/// `K e^(-theta s) / (tau s + 1)`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct FirstOrderDelay {
    /// Steady-state gain (output per input).
    pub gain: f64,
    /// Time constant (s).
    pub time_constant: f64,
    /// Dead time (s).
    pub delay: f64,
}

impl FirstOrderDelay {
    /// The response to a unit input step at t = 0, at `t` (s).
    pub fn unit_step(&self, t: f64) -> f64 {
        if t <= self.delay {
            0.0
        } else {
            self.gain * (1.0 - (-(t - self.delay) / self.time_constant).exp())
        }
    }
}

/// A PI controller in the parallel form of [`multimodel::PidFilter::from_gains`]:
/// `Kp = Kc`, `Ki = Kc / Ti`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Pi {
    pub kc: f64,
    /// Integral time (s).
    pub ti: f64,
}

impl Pi {
    /// `(Kp, Ki, Kd)`.
    pub fn gains(&self) -> (f64, f64, f64) {
        (self.kc, self.kc / self.ti, 0.0)
    }
}

/// SIMC's PI for `model` with closed-loop time constant `tau_c` (s).
pub fn simc_pi(model: &FirstOrderDelay, tau_c: f64) -> Pi {
    let FirstOrderDelay {
        gain,
        time_constant,
        delay,
    } = *model;
    Pi {
        kc: time_constant / (gain * (tau_c + delay)),
        ti: time_constant.min(4.0 * (tau_c + delay)),
    }
}

/// The least-squares fit of a [`FirstOrderDelay`] to the response `dy` (output minus its
/// value at rest, sampled every `sample_time` from the step on) to an input step `du`.
/// The gain is read from the end of the response (its last tenth); time constant and
/// delay are fitted by Nelder-Mead on their logarithms, from the 63 % and 5 % times.
pub fn fit_step(dy: &[f64], du: f64, sample_time: f64) -> FirstOrderDelay {
    let tail = (dy.len() / 10).max(1);
    let gain = dy[dy.len() - tail..].iter().sum::<f64>() / tail as f64 / du;
    let first = |fraction: f64| {
        dy.iter()
            .position(|&d| d / du >= fraction * gain)
            .unwrap_or(dy.len()) as f64
            * sample_time
    };
    let (t5, t63) = (first(0.05), first(0.632));
    let model = |x: &[f64]| FirstOrderDelay {
        gain,
        time_constant: x[0].exp(),
        delay: x[1].exp(),
    };
    let error = |x: &[f64]| {
        let m = model(x);
        dy.iter()
            .enumerate()
            .map(|(k, d)| (d - du * m.unit_step(k as f64 * sample_time)).powi(2))
            .sum::<f64>()
    };
    let start = [(t63 - t5).max(sample_time).ln(), t5.max(sample_time).ln()];
    let first_pass = nelder_mead(&error, &start, 0.3, 300);
    model(&nelder_mead(&error, &first_pass, 0.05, 300))
}

/// A simulated open-loop step test of the plant: at rest under `(u0, v)`, the heater
/// stepped to `u1` for `samples`; the fitted model.
pub fn step_test<P: LoopPlant>(
    start: &dyn Fn(f64, f64) -> P,
    [u0, u1]: [f64; 2],
    v: f64,
    samples: usize,
    sample_time: f64,
) -> FirstOrderDelay {
    let y = response(start, u0, v, &vec![u1; samples]);
    let dy: Vec<f64> = y.iter().map(|value| value - y[0]).collect();
    fit_step(&dy, u1 - u0, sample_time)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_simc_rule_by_hand() {
        // K = 2, tau = 10 s, theta = 1 s, tau_c = theta: Kc = 10 / (2 (1 + 1)) = 2.5, and
        // Ti = min(10, 4 (1 + 1)) = 8 s (the rule's cut for a slow plant).
        let pi = simc_pi(
            &FirstOrderDelay {
                gain: 2.0,
                time_constant: 10.0,
                delay: 1.0,
            },
            1.0,
        );
        assert!(
            (pi.kc - 2.5).abs() < 1e-12 && (pi.ti - 8.0).abs() < 1e-12,
            "{pi:?}"
        );
        // A fast plant keeps Ti = tau: K = 0.98, tau = 15.4 s, theta = 2.1 s (the fit):
        // Kc = 15.4 / (0.98 * 4.2) = 3.7415, Ti = min(15.4, 16.8) = 15.4 s.
        let pi = simc_pi(
            &FirstOrderDelay {
                gain: 0.98,
                time_constant: 15.4,
                delay: 2.1,
            },
            2.1,
        );
        assert!(
            (pi.kc - 3.7415).abs() < 1e-4 && (pi.ti - 15.4).abs() < 1e-12,
            "{pi:?}"
        );
        assert_eq!(pi.gains(), (pi.kc, pi.kc / 15.4, 0.0));
    }

    #[test]
    fn a_first_order_delay_is_recovered_from_its_own_step() {
        let truth = FirstOrderDelay {
            gain: 0.8,
            time_constant: 12.0,
            delay: 2.3,
        };
        let dy: Vec<f64> = (0..2000)
            .map(|k| 0.5 * truth.unit_step(k as f64 * 0.1))
            .collect();
        let fit = fit_step(&dy, 0.5, 0.1);
        assert!((fit.gain - 0.8).abs() < 1e-3, "{fit:?}");
        assert!(
            (fit.time_constant - 12.0).abs() < 0.05 && (fit.delay - 2.3).abs() < 0.05,
            "{fit:?}"
        );
    }
}
