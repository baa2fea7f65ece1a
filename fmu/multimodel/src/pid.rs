//! Digital PID controllers (eq. 5.1 of the paper) and their blend over an operating point
//! (Fig. 9).
//!
//! One local controller is the filter `D(z) = (a0 + a1 z^-1 + a2 z^-2) / (1 + b1 z^-1 + b2 z^-2)`
//! from the error `e = r - y` to the unsaturated output `x`:
//! `x(k) = a0 e(k) + a1 e(k-1) + a2 e(k-2) - b1 x(k-1) - b2 x(k-2)`. The applied signal is
//! `u = clamp(x, u_min, u_max)`, and the filter keeps its own, unsaturated, past outputs: a
//! velocity form that clamped its state would lose a PD controller's offset.
//!
//! Anti-windup by conditional integration: a filter with a pole at z = 1 (`1 + b1 + b2 = 0`)
//! integrates, and in the paper's form (`b1 = -1`, `b2 = 0`) its increment
//! `x(k) - x(k-1)` holds the integral part `K_I T (e(k) + e(k-1)) / 2`, with
//! `K_I T = a0 + a1 + a2`. When the output is beyond a limit and that integral part pushes
//! it further out, the step is taken without it, so the integral holds while saturated.
//! With `K_I = 0` (the paper's four controllers) nothing changes.
//!
//! The multiple-model controller runs N local filters on the same error and blends their
//! unsaturated outputs with the validity weights, `x = sum_i w_i x_i`, then saturates.

/// The coefficients of eq. 5.1.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PidFilter {
    pub a: [f64; 3],
    pub b: [f64; 2],
}

impl PidFilter {
    /// The paper's mapping from gains: `a0 = Kp + Ki T/2 + Kd/T`, `a1 = -Kp + Ki T/2 - 2 Kd/T`,
    /// `a2 = Kd/T`, `b1 = -1`, `b2 = 0`.
    pub fn from_gains(kp: f64, ki: f64, kd: f64, sample_time: f64) -> Self {
        let t = sample_time;
        PidFilter { a: [kp + ki * t / 2.0 + kd / t, -kp + ki * t / 2.0 - 2.0 * kd / t, kd / t], b: [-1.0, 0.0] }
    }

    /// `K_I T = a0 + a1 + a2` of an integrating filter; zero for one without a pole at z = 1.
    pub fn integral_gain_times_t(&self) -> f64 {
        if (1.0 + self.b[0] + self.b[1]).abs() < 1e-12 {
            self.a.iter().sum()
        } else {
            0.0
        }
    }

    /// The unsaturated output for the error `e` of the current sample.
    #[inline]
    pub fn output(&self, state: &FilterState, e: f64) -> f64 {
        let [a0, a1, a2] = self.a;
        let [b1, b2] = self.b;
        a0 * e + a1 * state.e[0] + a2 * state.e[1] - b1 * state.x[0] - b2 * state.x[1]
    }

    /// The integral part of the current sample's increment.
    #[inline]
    fn integral_increment(&self, state: &FilterState, e: f64) -> f64 {
        self.integral_gain_times_t() * (e + state.e[0]) / 2.0
    }
}

/// The past errors and unsaturated outputs of one filter, most recent first.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FilterState {
    pub e: [f64; 2],
    pub x: [f64; 2],
}

impl FilterState {
    /// At rest with zero error and output `x`.
    pub fn at_rest(x: f64) -> Self {
        FilterState { e: [0.0; 2], x: [x; 2] }
    }

    fn push(&mut self, e: f64, x: f64) {
        self.e = [e, self.e[0]];
        self.x = [x, self.x[0]];
    }
}

/// What a controller gives at one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// The applied, saturated signal.
    pub u: f64,
    /// The blended filter output before saturation (after anti-windup).
    pub unsaturated: f64,
}

/// N local controllers blended by the weights the caller gives for each sample (the
/// validity functions at its scheduling point; N = 1 with weight 1: a single PID).
#[derive(Debug, Clone, PartialEq)]
pub struct MultipleController {
    pub locals: Vec<PidFilter>,
    pub limits: [f64; 2],
    pub states: Vec<FilterState>,
    /// The local outputs of the current sample, after anti-windup.
    outputs: Vec<f64>,
}

impl MultipleController {
    /// Every local filter at rest with output `x0` (the signal held before the start).
    pub fn new(locals: Vec<PidFilter>, limits: [f64; 2], x0: f64) -> Self {
        let n = locals.len();
        MultipleController { states: vec![FilterState::at_rest(x0); n], outputs: vec![0.0; n], locals, limits }
    }

    /// The output for error `e` with the weights `weights` (of the scheduling point);
    /// leaves the local outputs ready for [`MultipleController::advance`].
    #[inline]
    pub fn output(&mut self, e: f64, weights: &[f64]) -> ControlOutput {
        let [low, high] = self.limits;
        let mut blended = 0.0;
        let mut integral = 0.0;
        for (((local, state), out), w) in self.locals.iter().zip(&self.states).zip(&mut self.outputs).zip(weights) {
            *out = local.output(state, e);
            blended += w * *out;
            integral += w * local.integral_increment(state, e);
        }
        let winding_up = (blended > high && integral > 0.0) || (blended < low && integral < 0.0);
        if winding_up {
            blended = 0.0;
            for (((local, state), out), w) in self.locals.iter().zip(&self.states).zip(&mut self.outputs).zip(weights) {
                *out -= local.integral_increment(state, e);
                blended += w * *out;
            }
        }
        ControlOutput { u: blended.clamp(low, high), unsaturated: blended }
    }

    /// Commits the sample: each filter remembers `e` and its own output.
    #[inline]
    pub fn advance(&mut self, e: f64) {
        for (state, &x) in self.states.iter_mut().zip(&self.outputs) {
            state.push(e, x);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn single(filter: PidFilter, limits: [f64; 2]) -> MultipleController {
        MultipleController::new(vec![filter], limits, 0.0)
    }

    fn run(controller: &mut MultipleController, errors: &[f64]) -> Vec<ControlOutput> {
        errors
            .iter()
            .map(|&e| {
                let out = controller.output(e, &[1.0]);
                controller.advance(e);
                out
            })
            .collect()
    }

    #[test]
    fn the_papers_mapping_of_d11() {
        // D11 = (195.5 - 385.5 z^-1 + 190 z^-2) / (1 - z^-1) is Kp = 5.5, Ki = 0, Kd = 19 at T = 0.1:
        // a0 = 5.5 + 190 = 195.5, a1 = -5.5 - 380 = -385.5, a2 = 190.
        let d = PidFilter::from_gains(5.5, 0.0, 19.0, 0.1);
        for (x, y) in d.a.iter().zip([195.5, -385.5, 190.0]) {
            assert!((x - y).abs() < 1e-12, "{:?}", d.a);
        }
        assert!(d.integral_gain_times_t().abs() < 1e-12);
    }

    #[test]
    fn a_pd_controller_keeps_its_offset_through_saturation() {
        // K_I = 0: a unit error step gives x = a0 at once, then Kp = 5.5 for ever (the
        // derivative dies out after two samples), however long the output is clamped.
        let mut c = single(PidFilter::from_gains(5.5, 0.0, 19.0, 0.1), [0.0, 2.0]);
        let out = run(&mut c, &[1.0; 50]);
        assert!((out[0].unsaturated - 195.5).abs() < 1e-9 && out[0].u == 2.0);
        assert!((out[49].unsaturated - 5.5).abs() < 1e-9, "{:?}", out[49]);
        // Back to zero error: the output returns to exactly zero, the offset was never lost.
        let back = run(&mut c, &[0.0; 5]);
        assert!(back[4].unsaturated.abs() < 1e-9, "{:?}", back[4]);
    }

    #[test]
    fn conditional_integration_holds_the_integral_while_saturated() {
        // Kp = 1, Ki = 1 on a constant error of 1 with u_max = 2: the integral stops at the
        // value that saturates the output instead of growing by K_I T = 0.1 each sample.
        let mut c = single(PidFilter::from_gains(1.0, 1.0, 0.0, 0.1), [0.0, 2.0]);
        let out = run(&mut c, &[1.0; 200]);
        assert!(out.iter().all(|o| o.u <= 2.0));
        assert!(out[199].unsaturated < 2.0 + 0.1 + 1e-9, "wound up to {:?}", out[199]);
        // Without anti-windup it would be 1 + 0.1 * 199.5 = 20.95.
    }
}
