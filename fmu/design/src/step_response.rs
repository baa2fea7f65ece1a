//! The measures of a response to a setpoint step from `r0` to `r1` at `t_step`, over the
//! samples until the next step: overshoot, rise time (10 to 90 %), settling time (into
//! and staying within 2 % of the step), steady-state error (mean error over a final span
//! the caller chooses), IAE and ISE; and the total variation of the control signal that
//! answers it.

/// Measures of one setpoint step.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StepMeasures {
    /// Peak beyond the new setpoint, in % of the step.
    pub overshoot_percent: f64,
    /// From 10 % to 90 % of the step (s); NaN if never reached.
    pub rise_time: f64,
    /// From the step until the output stays within 2 % of the step (s); NaN if never.
    pub settling_time: f64,
    /// Mean of `r1 - y` over the final span of the window, in % of the step.
    pub steady_state_error_percent: f64,
    /// Integral of |e| and of e^2 over the window (V s, V^2 s).
    pub iae: f64,
    pub ise: f64,
}

/// The total variation of the control signal `u` from `before`, the value it held in the
/// sample before: `|u[0] - before| + sum |u[k] - u[k-1]|`. The first move is the
/// controller's answer to the step (a proportional kick, a feedforward) and counts.
pub fn total_variation(before: f64, u: &[f64]) -> f64 {
    std::iter::once(&before)
        .chain(u)
        .zip(u)
        .map(|(a, b)| (b - a).abs())
        .sum()
}

/// Measures the response `y` (sampled every `sample_time` from the step on) to a step
/// from `r0` to `r1`; the steady state is read over its last `steady_span` seconds.
pub fn measure(y: &[f64], r0: f64, r1: f64, sample_time: f64, steady_span: f64) -> StepMeasures {
    let step = r1 - r0;
    let progress: Vec<f64> = y.iter().map(|y| (y - r0) / step).collect();
    let first = |level: f64| progress.iter().position(|&p| p >= level);
    let rise_time = match (first(0.1), first(0.9)) {
        (Some(a), Some(b)) => (b - a) as f64 * sample_time,
        _ => f64::NAN,
    };
    let peak = progress.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let outside = progress.iter().rposition(|p| (p - 1.0).abs() > 0.02);
    let settling_time = match outside {
        None => 0.0,
        Some(k) if k + 1 < progress.len() => (k + 1) as f64 * sample_time,
        Some(_) => f64::NAN,
    };
    let span = ((steady_span / sample_time).round() as usize).clamp(1, y.len());
    let tail = &y[y.len() - span..];
    let tail_error = tail.iter().map(|y| r1 - y).sum::<f64>() / tail.len() as f64;
    StepMeasures {
        overshoot_percent: 100.0 * (peak - 1.0).max(0.0),
        rise_time,
        settling_time,
        steady_state_error_percent: 100.0 * tail_error / step.abs(),
        iae: y.iter().map(|y| (r1 - y).abs()).sum::<f64>() * sample_time,
        ise: y.iter().map(|y| (r1 - y).powi(2)).sum::<f64>() * sample_time,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_total_variation_counts_the_move_from_rest() {
        // From rest at 1: |2 - 1| + |1.5 - 2| + |1.5 - 1.5| = 1.5; no move at all is 0.
        assert!((total_variation(1.0, &[2.0, 1.5, 1.5]) - 1.5).abs() < 1e-12);
        assert_eq!(total_variation(1.0, &[1.0, 1.0]), 0.0);
        assert_eq!(total_variation(1.0, &[]), 0.0);
    }

    #[test]
    fn a_first_order_response_by_hand() {
        // y = 1 - exp(-t / tau), tau = 1 s, T = 0.01 s, 10 s: no overshoot; rise time
        // tau ln 9 = 2.197 s; settling into 2 %: tau ln 50 = 3.912 s; IAE = tau (1 - e^-10).
        let y: Vec<f64> = (0..1000)
            .map(|k| 1.0 - (-(k as f64) * 0.01).exp())
            .collect();
        let m = measure(&y, 0.0, 1.0, 0.01, 1.0);
        assert_eq!(m.overshoot_percent, 0.0);
        assert!((m.rise_time - 9f64.ln()).abs() < 0.011, "{m:?}");
        assert!((m.settling_time - 50f64.ln()).abs() < 0.011, "{m:?}");
        assert!((m.iae - (1.0 - (-10f64).exp())).abs() < 0.006, "{m:?}");
        assert!(m.steady_state_error_percent.abs() < 0.01);
    }

    #[test]
    fn overshoot_of_a_downward_step() {
        // From 2 to 1, dipping to 0.8: 20 % overshoot.
        let m = measure(&[1.5, 0.8, 1.0, 1.0, 1.0], 2.0, 1.0, 0.1, 0.1);
        assert!((m.overshoot_percent - 20.0).abs() < 1e-9, "{m:?}");
    }
}
