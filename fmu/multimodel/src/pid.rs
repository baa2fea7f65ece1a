//! Digital PID controllers (eq. 5.1 of the paper) and their blend over an operating point
//! (Fig. 9), in three forms.
//!
//! One local controller is the filter `D(z) = (a0 + a1 z^-1 + a2 z^-2) / (1 + b1 z^-1 + b2 z^-2)`
//! from the error `e = r - y` to the unsaturated output `x`:
//! `x(k) = a0 e(k) + a1 e(k-1) + a2 e(k-2) - b1 x(k-1) - b2 x(k-2)`. The applied signal is
//! `u = clamp(x, u_min, u_max)`.
//!
//! How N local controllers are blended with the weights `w_i` of a sample ([`Blending`]):
//! - **outputs** (the paper's Fig. 9): every local filter keeps its own unsaturated past
//!   outputs, `x = sum_i w_i x_i`. A PD controller keeps its offset through saturation; but
//!   the local outputs of integrating filters drift apart, so a move of the weights moves
//!   `x` even at zero error.
//! - **increments** (velocity form): one shared past, the applied `u(k-1)`, and the blend of
//!   the local increments, `x = u(k-1) + sum_i w_i (a0_i e(k) + a1_i e(k-1) + a2_i e(k-2))`.
//!   At rest (zero error) a move of the weights moves nothing, and a saturated output is
//!   the past the next increment starts from: bumpless and anti-windup by construction.
//!   A PD controller (`K_I = 0`) loses its offset in this form.
//! - **gains**: the blended gains `Kp = sum_i w_i Kp_i` (and `Ki`, `Kd`) on one shared
//!   integral, `x = Kp e + I + Kd (e(k) - e(k-1)) / T`, `I += Ki T (e(k) + e(k-1)) / 2`.
//!   The latter two need every filter in the paper's form `b = [-1, 0]`.
//!
//! Anti-windup by conditional integration (outputs and gains forms): a filter with a pole at
//! z = 1 (`1 + b1 + b2 = 0`) integrates, and in the paper's form its increment holds the
//! integral part `K_I T (e(k) + e(k-1)) / 2`, with `K_I T = a0 + a1 + a2`. When the output
//! is beyond a limit and that integral part pushes it further out, the step is taken
//! without it. With `K_I = 0` (the paper's four controllers) nothing changes.
//!
//! Every form adds a feedforward level `f` the caller gives (zero without feedforward):
//! the outputs and gains forms add it to `x`, the increments form adds its change.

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
        PidFilter {
            a: [
                kp + ki * t / 2.0 + kd / t,
                -kp + ki * t / 2.0 - 2.0 * kd / t,
                kd / t,
            ],
            b: [-1.0, 0.0],
        }
    }

    /// A pole of the filter's own dynamics that lets its output grow without bound while
    /// its error stays bounded: one outside the unit circle, or on it other than the one
    /// integrator's z = 1 (the largest such, by modulus). The paper's form has poles 1 and 0.
    pub fn unstable_pole(&self) -> Option<crate::Complex<f64>> {
        let mut poles = crate::poles::roots(&self.b);
        if let Some(integrator) = poles.iter().position(|p| (p - 1.0).norm() < 1e-9) {
            poles.swap_remove(integrator);
        }
        poles
            .into_iter()
            .filter(|p| p.norm() >= 1.0 - 1e-12)
            .max_by(|p, q| p.norm().total_cmp(&q.norm()))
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

    /// The integral part of the current sample's increment, after the error `e1` of the last.
    #[inline]
    fn integral_increment(&self, e1: f64, e: f64) -> f64 {
        self.integral_gain_times_t() * (e + e1) / 2.0
    }

    /// `(Kp, Ki, Kd)` of the paper's form (`b = [-1, 0]`), the inverse of
    /// [`PidFilter::from_gains`]: `Kd = a2 T`, `Ki T = a0 + a1 + a2`, `Kp = a0 - Ki T / 2 - Kd / T`.
    pub fn gains(&self, sample_time: f64) -> (f64, f64, f64) {
        let [kp, ki_t, kd_t] = self.gains_in_samples();
        (kp, ki_t / sample_time, kd_t * sample_time)
    }

    /// `[Kp, Ki T, Kd / T]`.
    fn gains_in_samples(&self) -> [f64; 3] {
        let ki_t: f64 = self.a.iter().sum();
        [self.a[0] - ki_t / 2.0 - self.a[2], ki_t, self.a[2]]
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
        FilterState {
            e: [0.0; 2],
            x: [x; 2],
        }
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

/// How the local controllers are blended (see the module documentation).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Blending {
    /// The paper's: each local filter with its own past outputs, outputs blended.
    #[default]
    Outputs,
    /// Velocity form: local increments blended onto the shared applied output.
    Increments,
    /// The gains blended, on one shared integral.
    Gains,
}

crate::choice::impl_choice!(Blending, "blending form");

impl Blending {
    /// Every form, with its number as an FMU parameter (`blending`).
    pub const ALL: [Blending; 3] = [Blending::Outputs, Blending::Increments, Blending::Gains];

    pub fn name(self) -> &'static str {
        match self {
            Blending::Outputs => "outputs",
            Blending::Increments => "increments",
            Blending::Gains => "gains",
        }
    }
}

/// A set of local controllers that a blending form cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("blending = {} needs every local controller in the form b = [-1, 0], local controller {local} has b = {b:?}", blending.name())]
pub struct BlendingError {
    pub blending: Blending,
    /// 1-based.
    pub local: usize,
    pub b: [f64; 2],
}

/// The past that all local controllers share (increments and gains forms).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SharedState {
    /// `e(k-1)`, `e(k-2)`.
    pub e: [f64; 2],
    /// The applied output of the last sample (increments form).
    pub u: f64,
    /// The integral (gains form).
    pub integral: f64,
    /// The feedforward level of the last sample.
    pub feedforward: f64,
}

/// N local controllers blended by the weights the caller gives for each sample (the
/// validity functions at its scheduling point; N = 1 with weight 1: a single PID).
#[derive(Debug, Clone, PartialEq)]
pub struct MultipleController {
    pub locals: Vec<PidFilter>,
    pub limits: [f64; 2],
    pub blending: Blending,
    /// Each filter's own past (outputs form).
    pub states: Vec<FilterState>,
    pub shared: SharedState,
    /// The local outputs of the current sample, after anti-windup (outputs form).
    outputs: Vec<f64>,
    /// The current sample's applied output and integral, for [`MultipleController::advance`].
    current: (f64, f64),
}

impl MultipleController {
    /// Every local filter at rest with output `x0` (the signal held before the start); an
    /// error if the form needs the paper's `b = [-1, 0]` and a filter has other poles.
    pub fn new(
        locals: Vec<PidFilter>,
        limits: [f64; 2],
        x0: f64,
        blending: Blending,
    ) -> Result<Self, BlendingError> {
        if blending != Blending::Outputs {
            if let Some(i) = locals.iter().position(|l| l.b != [-1.0, 0.0]) {
                return Err(BlendingError {
                    blending,
                    local: i + 1,
                    b: locals[i].b,
                });
            }
        }
        let n = locals.len();
        Ok(MultipleController {
            states: vec![FilterState::at_rest(x0); n],
            outputs: vec![0.0; n],
            shared: SharedState {
                e: [0.0; 2],
                u: x0,
                integral: x0,
                feedforward: 0.0,
            },
            current: (x0, x0),
            locals,
            limits,
            blending,
        })
    }

    /// The output for error `e` with the weights `weights` (of the scheduling point) and
    /// the feedforward level `feedforward`; leaves the sample ready for
    /// [`MultipleController::advance`].
    #[inline]
    pub fn output(&mut self, e: f64, weights: &[f64], feedforward: f64) -> ControlOutput {
        let unsaturated = match self.blending {
            Blending::Outputs => self.blend_outputs(e, weights, feedforward),
            Blending::Increments => {
                self.blend_increments(e, weights) + feedforward - self.shared.feedforward
            }
            Blending::Gains => self.blend_gains(e, weights, feedforward),
        };
        let u = unsaturated.clamp(self.limits[0], self.limits[1]);
        self.current.0 = u;
        ControlOutput { u, unsaturated }
    }

    fn winding_up(&self, x: f64, integral: f64) -> bool {
        (x > self.limits[1] && integral > 0.0) || (x < self.limits[0] && integral < 0.0)
    }

    fn blend_outputs(&mut self, e: f64, weights: &[f64], feedforward: f64) -> f64 {
        let mut blended = 0.0;
        let mut integral = 0.0;
        for (((local, state), out), w) in self
            .locals
            .iter()
            .zip(&self.states)
            .zip(&mut self.outputs)
            .zip(weights)
        {
            *out = local.output(state, e);
            blended += w * *out;
            integral += w * local.integral_increment(state.e[0], e);
        }
        if self.winding_up(blended + feedforward, integral) {
            blended = 0.0;
            for (((local, state), out), w) in self
                .locals
                .iter()
                .zip(&self.states)
                .zip(&mut self.outputs)
                .zip(weights)
            {
                *out -= local.integral_increment(state.e[0], e);
                blended += w * *out;
            }
        }
        blended + feedforward
    }

    fn blend_increments(&self, e: f64, weights: &[f64]) -> f64 {
        let [e1, e2] = self.shared.e;
        let increment: f64 = self
            .locals
            .iter()
            .zip(weights)
            .map(|(l, w)| w * (l.a[0] * e + l.a[1] * e1 + l.a[2] * e2))
            .sum();
        self.shared.u + increment
    }

    fn blend_gains(&mut self, e: f64, weights: &[f64], feedforward: f64) -> f64 {
        let (mut kp, mut ki_t, mut kd_t) = (0.0, 0.0, 0.0);
        for (local, w) in self.locals.iter().zip(weights) {
            let [p, i, d] = local.gains_in_samples();
            kp += w * p;
            ki_t += w * i;
            kd_t += w * d;
        }
        let e1 = self.shared.e[0];
        let step = ki_t * (e + e1) / 2.0;
        let proportional_derivative = kp * e + kd_t * (e - e1) + feedforward;
        let mut integral = self.shared.integral + step;
        if self.winding_up(proportional_derivative + integral, step) {
            integral = self.shared.integral;
        }
        self.current.1 = integral;
        proportional_derivative + integral
    }

    /// Commits the sample of the last [`MultipleController::output`] call: `e`, the outputs,
    /// the integral and the feedforward level `feedforward` become the past.
    #[inline]
    pub fn advance(&mut self, e: f64, feedforward: f64) {
        if self.blending == Blending::Outputs {
            for (state, &x) in self.states.iter_mut().zip(&self.outputs) {
                state.push(e, x);
            }
        }
        let (u, integral) = self.current;
        self.shared = SharedState {
            e: [e, self.shared.e[0]],
            u,
            integral,
            feedforward,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_filter_is_unstable_with_a_pole_outside_the_circle_or_a_second_on_it() {
        // z^2 + b1 z + b2 by hand: [-1, 0] is z (z - 1), the integrator and 0; [-2, 1] is
        // (z - 1)^2, a double integrator; [-3, 0] is z (z - 3); [0, 1] is z^2 + 1, poles +-i;
        // [-0.5, 0] is z (z - 0.5), a low pass.
        assert_eq!(
            PidFilter::from_gains(3.0, 0.1, 0.01, 0.1).unstable_pole(),
            None
        );
        let pole = |b: [f64; 2]| {
            PidFilter {
                a: [1.0, 0.0, 0.0],
                b,
            }
            .unstable_pole()
            .map(|p| (p.re, p.im.abs()))
        };
        assert_eq!(pole([-0.5, 0.0]), None);
        let (re, im) = pole([-2.0, 1.0]).unwrap();
        assert!((re - 1.0).abs() < 1e-6 && im < 1e-6);
        assert_eq!(pole([-3.0, 0.0]), Some((3.0, 0.0)));
        let (re, im) = pole([0.0, 1.0]).unwrap();
        assert!(re.abs() < 1e-12 && (im - 1.0).abs() < 1e-12);
    }

    fn single(filter: PidFilter, limits: [f64; 2]) -> MultipleController {
        MultipleController::new(vec![filter], limits, 0.0, Blending::Outputs).unwrap()
    }

    fn run(controller: &mut MultipleController, errors: &[f64]) -> Vec<ControlOutput> {
        run_weighted(controller, errors, &[1.0])
    }

    fn run_weighted(
        controller: &mut MultipleController,
        errors: &[f64],
        weights: &[f64],
    ) -> Vec<ControlOutput> {
        errors
            .iter()
            .map(|&e| {
                let out = controller.output(e, weights, 0.0);
                controller.advance(e, 0.0);
                out
            })
            .collect()
    }

    /// A deterministic error sequence in [-0.5, 0.5] (a linear congruential generator).
    fn errors(n: usize) -> Vec<f64> {
        let mut x: u64 = 12345;
        (0..n)
            .map(|_| {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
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
        assert!(
            out[199].unsaturated < 2.0 + 0.1 + 1e-9,
            "wound up to {:?}",
            out[199]
        );
        // Without anti-windup it would be 1 + 0.1 * 199.5 = 20.95.
    }

    #[test]
    fn the_three_forms_are_one_pid_when_nothing_saturates() {
        // One local controller: every form is eq. 5.1, which the test writes out itself:
        // x(k) = x(k-1) + a0 e(k) + a1 e(k-1) + a2 e(k-2).
        let filter = PidFilter::from_gains(1.3, 0.7, 0.2, 0.1);
        let e = errors(300);
        let mut by_hand = Vec::new();
        let (mut x, mut e1, mut e2) = (0.0, 0.0, 0.0);
        for &ek in &e {
            x += filter.a[0] * ek + filter.a[1] * e1 + filter.a[2] * e2;
            by_hand.push(x);
            (e2, e1) = (e1, ek);
        }
        for blending in Blending::ALL {
            let mut c = MultipleController::new(vec![filter], [-1e9, 1e9], 0.0, blending).unwrap();
            for (out, x) in run(&mut c, &e).iter().zip(&by_hand) {
                assert!(
                    (out.u - x).abs() < 1e-9,
                    "{blending:?}: {} against {x}",
                    out.u
                );
            }
        }
    }

    #[test]
    fn gains_round_trip_through_the_papers_mapping() {
        let (kp, ki, kd) = PidFilter::from_gains(6.3, 0.59, 0.12, 0.1).gains(0.1);
        assert!((kp - 6.3).abs() < 1e-12 && (ki - 0.59).abs() < 1e-12 && (kd - 0.12).abs() < 1e-12);
    }

    #[test]
    fn only_the_blend_of_outputs_jumps_when_the_weights_move_at_rest() {
        // Two PI controllers with different integral gains integrate the same error pulse to
        // different local outputs; back at zero error each is at rest. Moving the weights
        // from (1, 0) to (0, 1) then jumps the blend of outputs from x_1 to x_2, by
        // (Ki_1 - Ki_2) * (integral of e) = (1.0 - 0.2) * 0.1 * 10 * 0.5 = 0.4; the other
        // forms stay where they are.
        let locals = vec![
            PidFilter::from_gains(2.0, 1.0, 0.0, 0.1),
            PidFilter::from_gains(5.0, 0.2, 0.0, 0.1),
        ];
        let pulse: Vec<f64> = (0..20).map(|k| if k < 10 { 0.5 } else { 0.0 }).collect();
        for blending in Blending::ALL {
            let mut c =
                MultipleController::new(locals.clone(), [-1e9, 1e9], 0.0, blending).unwrap();
            let before = run_weighted(&mut c, &pulse, &[1.0, 0.0]).last().unwrap().u;
            let after = run_weighted(&mut c, &[0.0], &[0.0, 1.0])[0].u;
            let jump = after - before;
            match blending {
                Blending::Outputs => assert!((jump + 0.4).abs() < 1e-9, "{jump}"),
                _ => assert!(jump.abs() < 1e-12, "{blending:?}: {jump}"),
            }
        }
    }

    #[test]
    fn the_velocity_form_loses_a_proportional_offset_the_outputs_form_keeps() {
        // A P controller (Kp = 1, K_I = 0) with u_max = 2: error 3 clamps the output at 2,
        // then error 1 should give u = 1. The outputs form does; the velocity form starts
        // from the clamped 2 and adds Kp (1 - 3) = -2, so it gives 0 and keeps it.
        let filter = PidFilter::from_gains(1.0, 0.0, 0.0, 0.1);
        let mut pattern = vec![3.0; 10];
        pattern.extend([1.0; 10]);
        let mut outputs =
            MultipleController::new(vec![filter], [0.0, 2.0], 0.0, Blending::Outputs).unwrap();
        let mut increments =
            MultipleController::new(vec![filter], [0.0, 2.0], 0.0, Blending::Increments).unwrap();
        assert!((run(&mut outputs, &pattern)[19].u - 1.0).abs() < 1e-12);
        assert!(run(&mut increments, &pattern)[19].u.abs() < 1e-12);
    }

    #[test]
    fn the_velocity_form_does_not_wind_up() {
        // Kp = 1, Ki = 1 on error 1 for 200 samples, u_max = 2: the output is 2 all along, and
        // one sample of error -1 after it brings it below the limit at once (by 2 Kp).
        let mut c = MultipleController::new(
            vec![PidFilter::from_gains(1.0, 1.0, 0.0, 0.1)],
            [0.0, 2.0],
            0.0,
            Blending::Increments,
        )
        .unwrap();
        assert!(run(&mut c, &[1.0; 200]).iter().all(|o| o.u <= 2.0));
        let back = run(&mut c, &[-1.0])[0];
        assert!(back.u < 2.0 && back.u > -1e-12, "{back:?}");
    }

    #[test]
    fn forms_with_a_shared_past_refuse_other_denominators() {
        let other = PidFilter {
            a: [1.0, 0.0, 0.0],
            b: [-0.5, 0.0],
        };
        let paper = PidFilter::from_gains(1.0, 0.1, 0.0, 0.1);
        assert!(
            MultipleController::new(vec![paper, other], [0.0, 2.0], 0.0, Blending::Outputs).is_ok()
        );
        let error = MultipleController::new(vec![paper, other], [0.0, 2.0], 0.0, Blending::Gains)
            .unwrap_err();
        assert_eq!(error.to_string(), "blending = gains needs every local controller in the form b = [-1, 0], local controller 2 has b = [-0.5, 0.0]");
    }
}
