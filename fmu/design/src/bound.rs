//! What the plant allows: the minimum-time bound of a setpoint step, the fastest input
//! under `0 <= u <= u_max` that brings the output into a band of 2 % of the step and keeps
//! it there (the measure's own [`settling_time`](crate::StepMeasures::settling_time)).
//!
//! Two inputs bound it, each simulated on the plant itself and measured as a controller's
//! response is:
//! - [`bang_then_hold`], for any plant: the heater at its bound for a whole number of
//!   samples, then at the new setpoint's steady-state voltage; the best of every bang
//!   length. An upper bound of the minimum time.
//! - [`minimum_time`], for a plant that is linear in the heating input `p = u^2` at a fixed
//!   fan voltage ([`PowerLinear`], the heating plant of eq. 3.1): the fewest samples for
//!   which a linear program on the sampled model finds an input in `[0, u_max^2]`, free for
//!   30 s after that sample and then held at the new setpoint's, that keeps the output in
//!   the band from that sample to the end of the window. On the model it is the minimum
//!   over every input that settles within 30 s of entering the band.
//!
//! And [`least_iae`]: the IAE no input can go below, from the responses to the input's two
//! bounds (the plant's output rises with its heating input). Each [`Bound`] carries its
//! input's total variation, counted as a controller's: what settling at the bound moves
//! the heater.
//!
//! A plant here is the closed loop's [`LoopPlant`], started at rest by the caller's
//! `start(u, v)`; the output of sample `k` is read before the input of sample `k` is applied.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector};

use crate::loop_tuning::LoopPlant;
use crate::step_response::{measure, total_variation, StepMeasures};

/// The half-width of the settling band, as a fraction of the step.
pub const BAND: f64 = 0.02;

/// Samples the linear program's input stays free after the settling sample it tries; then
/// it holds the new setpoint's heating input (30 s at 0.1 s).
const TAIL: usize = 300;

/// A setpoint step to bound: from rest at `r0` to `r1` at fan voltage `v`, over `samples`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct StepTask {
    pub r0: f64,
    pub r1: f64,
    pub v: f64,
    pub u_max: f64,
    pub samples: usize,
    pub sample_time: f64,
}

/// An input that bounds the minimum time, and what it gives on the plant.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Bound {
    /// The input of every sample from the step on (V).
    pub u: Vec<f64>,
    /// The plant's output under it (V), from the step's sample on.
    pub y: Vec<f64>,
    pub measures: StepMeasures,
    /// The input's total variation (V), counting the move from the voltage at rest at `r0`
    /// into the step, as the judge counts a controller's.
    pub variation: f64,
}

/// Why a bound could not be found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoundError {
    #[error("setpoint {r} V is not reachable at rest with 0 <= u <= {u_max} V at fan {v} V")]
    Unreachable { r: f64, v: f64, u_max: f64 },
    #[error("no input in the window of {samples} samples settles the step from {r0} V to {r1} V")]
    NotWithin { r0: f64, r1: f64, samples: usize },
    #[error("the linear program of {settling} samples ended with {status}")]
    Solver { settling: usize, status: String },
}

/// The response of the plant at rest under `(u0, v)` to the input `u`, one output per input.
pub fn response<P: LoopPlant>(
    start: &dyn Fn(f64, f64) -> P,
    u0: f64,
    v: f64,
    u: &[f64],
) -> Vec<f64> {
    let mut plant = start(u0, v);
    u.iter()
        .map(|&u| {
            let y = plant.output(v);
            plant.advance(y, u, v);
            y
        })
        .collect()
}

/// The output at rest under `(u, v)`.
pub fn rest_output<P: LoopPlant>(start: &dyn Fn(f64, f64) -> P, u: f64, v: f64) -> f64 {
    start(u, v).output(v)
}

/// The heater voltage in `[0, u_max]` that holds `y` at rest at fan `v` (bisection: the
/// output at rest rises with `u` on it), or why there is none.
pub fn voltage_at_rest<P: LoopPlant>(
    start: &dyn Fn(f64, f64) -> P,
    y: f64,
    v: f64,
    u_max: f64,
) -> Result<f64, BoundError> {
    let unreachable = BoundError::Unreachable { r: y, v, u_max };
    if !(rest_output(start, 0.0, v)..=rest_output(start, u_max, v)).contains(&y) {
        return Err(unreachable);
    }
    let [mut low, mut high] = [0.0, u_max];
    for _ in 0..60 {
        let mid = 0.5 * (low + high);
        if rest_output(start, mid, v) < y {
            low = mid
        } else {
            high = mid
        }
    }
    Ok(0.5 * (low + high))
}

fn judged(task: &StepTask, before: f64, u: Vec<f64>, y: Vec<f64>) -> Bound {
    let measures = measure(&y, task.r0, task.r1, task.sample_time, 5.0);
    let variation = total_variation(before, &u);
    Bound {
        u,
        y,
        measures,
        variation,
    }
}

/// The best bang-then-hold input: `u_max` (a step up) or 0 (down) for `n` samples, then the
/// new setpoint's steady-state voltage, for every `n` until the bang alone leaves the band
/// on the far side; the one that settles soonest (the shorter of equals).
pub fn bang_then_hold<P: LoopPlant>(
    start: &dyn Fn(f64, f64) -> P,
    task: &StepTask,
) -> Result<Bound, BoundError> {
    let u0 = voltage_at_rest(start, task.r0, task.v, task.u_max)?;
    let u1 = voltage_at_rest(start, task.r1, task.v, task.u_max)?;
    let bang = if task.r1 > task.r0 { task.u_max } else { 0.0 };
    let mut best: Option<Bound> = None;
    for n in 0..task.samples {
        let u: Vec<f64> = (0..task.samples)
            .map(|k| if k < n { bang } else { u1 })
            .collect();
        let y = response(start, u0, task.v, &u);
        let candidate = judged(task, u0, u, y);
        let settling = candidate.measures.settling_time;
        let beyond = candidate.measures.overshoot_percent > 100.0 * BAND;
        if settling.is_finite()
            && best
                .as_ref()
                .is_none_or(|b| settling < b.measures.settling_time)
        {
            best = Some(candidate);
        }
        if beyond {
            break;
        }
    }
    best.ok_or(BoundError::NotWithin {
        r0: task.r0,
        r1: task.r1,
        samples: task.samples,
    })
}

/// The least IAE any input in `[0, u_max]` allows over the step's window: the heating plant's
/// output rises with its heating input at every later sample (its response to a pulse of
/// heat is nowhere negative), so every input leaves `y` between the responses to `u = 0`
/// and to `u = u_max`, and the error is at least the distance from the setpoint of the
/// response to the input that drives toward it, wherever that one falls short.
pub fn least_iae<P: LoopPlant>(
    start: &dyn Fn(f64, f64) -> P,
    task: &StepTask,
) -> Result<f64, BoundError> {
    let u0 = voltage_at_rest(start, task.r0, task.v, task.u_max)?;
    voltage_at_rest(start, task.r1, task.v, task.u_max)?;
    let (extreme, sign) = if task.r1 > task.r0 {
        (task.u_max, 1.0)
    } else {
        (0.0, -1.0)
    };
    let y = response(start, u0, task.v, &vec![extreme; task.samples]);
    Ok(y.iter()
        .map(|y| (sign * (task.r1 - y)).max(0.0))
        .sum::<f64>()
        * task.sample_time)
}

/// A sampled model linear in the heating input `p = u^2` held over a sample:
/// `x(k+1) = a x(k) + b p(k - delay) + c`, `y(k) = output . x(k)`.
#[derive(Debug, Clone, PartialEq)]
pub struct PowerLinear {
    pub a: DMatrix<f64>,
    pub b: DVector<f64>,
    pub c: DVector<f64>,
    pub output: DVector<f64>,
    pub delay: usize,
}

impl PowerLinear {
    /// The state at rest under `p`.
    pub fn rest(&self, p: f64) -> DVector<f64> {
        let n = self.a.nrows();
        (DMatrix::identity(n, n) - &self.a)
            .lu()
            .solve(&(&self.b * p + &self.c))
            .expect("a stable model has a rest state")
    }

    /// The heating input that holds the output at `y`.
    pub fn power_at_rest(&self, y: f64) -> f64 {
        let (at_zero, slope) = (
            self.output.dot(&self.rest(0.0)),
            self.output.dot(&(self.rest(1.0) - self.rest(0.0))),
        );
        (y - at_zero) / slope
    }

    /// The outputs under the heating inputs `p` from rest under `p0`, one per input.
    pub fn response(&self, p0: f64, p: &[f64]) -> Vec<f64> {
        let mut x = self.rest(p0);
        (0..p.len())
            .map(|k| {
                let y = self.output.dot(&x);
                let felt = if k >= self.delay {
                    p[k - self.delay]
                } else {
                    p0
                };
                x = &self.a * &x + &self.b * felt + &self.c;
                y
            })
            .collect()
    }

    /// Heating inputs over `window` samples, free for [`TAIL`] samples past `settling` and
    /// then held at `r1`'s, that keep the output in the band around `r1` from sample
    /// `settling` to the end of the window, from rest under `p0`, if any (None: infeasible);
    /// `p_max` bounds them. The same input and window as the plant is then judged on.
    fn settle_by(
        &self,
        p0: f64,
        r1: f64,
        band: f64,
        p_max: f64,
        settling: usize,
        window: usize,
    ) -> Result<Option<Vec<f64>>, BoundError> {
        let n = self.a.nrows();
        let free = (settling + TAIL).min(window);
        let p1 = self.power_at_rest(r1);
        let state = |k: usize| free + (k - 1) * n; // column of x(k), k = 1..window
        let x0 = self.rest(p0);
        let (mut rows, mut cols, mut vals, mut rhs) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut entry = |r: usize, c: usize, v: f64| {
            rows.push(r);
            cols.push(c);
            vals.push(v);
        };
        // Dynamics, x(k+1) - a x(k) - b p(k - delay) = c, the known terms on the right: x(0),
        // the input before the step (p0) and the hold after the free inputs (p1).
        for k in 0..window - 1 {
            for i in 0..n {
                let row = k * n + i;
                entry(row, state(k + 1) + i, 1.0);
                let mut known = self.c[i];
                for j in 0..n {
                    if k == 0 {
                        known += self.a[(i, j)] * x0[j]
                    } else {
                        entry(row, state(k) + j, -self.a[(i, j)])
                    }
                }
                match k.checked_sub(self.delay) {
                    Some(felt) if felt < free => entry(row, felt, -self.b[i]),
                    Some(_) => known += self.b[i] * p1,
                    None => known += self.b[i] * p0,
                }
                rhs.push(known);
            }
        }
        let equalities = rhs.len();
        // The band, |output . x(k) - r1| <= band for k = settling..window, then 0 <= p <= p_max.
        for k in settling.max(1)..window {
            for sign in [1.0, -1.0] {
                let row = rhs.len();
                for j in 0..n {
                    entry(row, state(k) + j, sign * self.output[j]);
                }
                rhs.push(band + sign * r1);
            }
        }
        for k in 0..free {
            let row = rhs.len();
            entry(row, k, 1.0);
            rhs.push(p_max);
            entry(row + 1, k, -1.0);
            rhs.push(0.0);
        }
        let variables = free + (window - 1) * n;
        let constraints = CscMatrix::new_from_triplets(rhs.len(), variables, rows, cols, vals);
        let cones = [
            SupportedConeT::ZeroConeT(equalities),
            SupportedConeT::NonnegativeConeT(rhs.len() - equalities),
        ];
        let settings = DefaultSettingsBuilder::default()
            .verbose(false)
            .max_iter(1000)
            .build()
            .expect("valid settings");
        let solver_error = |status: String| BoundError::Solver { settling, status };
        let mut solver = DefaultSolver::new(
            &CscMatrix::zeros((variables, variables)),
            &vec![0.0; variables],
            &constraints,
            &rhs,
            &cones,
            settings,
        )
        .map_err(|e| solver_error(e.to_string()))?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let mut p: Vec<f64> = solver.solution.x[..free]
                    .iter()
                    .map(|p| p.clamp(0.0, p_max))
                    .collect();
                p.resize(window, p1);
                Ok(Some(p))
            }
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => Ok(None),
            status => Err(solver_error(format!("{status:?}"))),
        }
    }
}

/// The exact minimum time on `model` (a [`PowerLinear`] model of the plant at `task.v`):
/// the fewest samples to settle, by bisection between an infeasible count and the samples
/// `upper` settles in (a bang-then-hold bound of the same step); its input, applied to the
/// plant (held at the new setpoint's voltage after the program's horizon) and measured there.
pub fn minimum_time<P: LoopPlant>(
    start: &dyn Fn(f64, f64) -> P,
    model: &PowerLinear,
    task: &StepTask,
    upper: &Bound,
) -> Result<Bound, BoundError> {
    let (p0, p1) = (model.power_at_rest(task.r0), model.power_at_rest(task.r1));
    let p_max = task.u_max * task.u_max;
    for (r, p) in [(task.r0, p0), (task.r1, p1)] {
        if !(0.0..=p_max).contains(&p) {
            return Err(BoundError::Unreachable {
                r,
                v: task.v,
                u_max: task.u_max,
            });
        }
    }
    let band = BAND * (task.r1 - task.r0).abs();
    let steps = |seconds: f64| (seconds / task.sample_time).round() as usize;
    let (mut low, mut high) = (0, steps(upper.measures.settling_time).max(1));
    let mut best = loop {
        match model.settle_by(p0, task.r1, band, p_max, high, task.samples)? {
            Some(p) => break p,
            None if high < task.samples => high = (2 * high).min(task.samples),
            None => {
                return Err(BoundError::NotWithin {
                    r0: task.r0,
                    r1: task.r1,
                    samples: task.samples,
                })
            }
        }
    };
    while high - low > 1 {
        let mid = (low + high) / 2;
        match model.settle_by(p0, task.r1, band, p_max, mid, task.samples)? {
            Some(p) => (high, best) = (mid, p),
            None => low = mid,
        }
    }
    let u: Vec<f64> = best.iter().map(|p| p.sqrt()).collect();
    let y = response(start, p0.sqrt(), task.v, &u);
    Ok(judged(task, p0.sqrt(), u, y))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A first-order plant in `p = u^2`, sampled exactly: `y(k+1) = a y(k) + (1 - a) gain p(k)`.
    struct FirstOrder {
        a: f64,
        gain: f64,
        y: f64,
    }

    impl LoopPlant for FirstOrder {
        fn output(&mut self, _v: f64) -> f64 {
            self.y
        }
        fn advance(&mut self, _y: f64, u: f64, _v: f64) {
            self.y = self.a * self.y + (1.0 - self.a) * self.gain * u * u;
        }
    }

    const TAU: f64 = 15.0;
    const GAIN: f64 = 0.5;

    fn first_order(u: f64, _v: f64) -> FirstOrder {
        FirstOrder {
            a: (-0.1 / TAU).exp(),
            gain: GAIN,
            y: GAIN * u * u,
        }
    }

    fn first_order_model() -> PowerLinear {
        let a = (-0.1 / TAU).exp();
        PowerLinear {
            a: DMatrix::from_element(1, 1, a),
            b: DVector::from_element(1, (1.0 - a) * GAIN),
            c: DVector::zeros(1),
            output: DVector::from_element(1, 1.0),
            delay: 0,
        }
    }

    #[test]
    fn a_first_order_step_by_hand() {
        // Up from 0.5 to 1.5 with u_max = 2 (y at full heat 0.5 * 4 = 2): at full heat
        // y(t) = 2 - 1.5 exp(-t / tau), in the band from 1.5 - 0.02 = 1.48 on, reached at
        // t = tau ln(1.5 / 0.52) = 15.89 s, so on the 159th sample; then the hold keeps it
        // there. Both bounds find it, to the sample.
        let task = StepTask {
            r0: 0.5,
            r1: 1.5,
            v: 4.0,
            u_max: 2.0,
            samples: 1500,
            sample_time: 0.1,
        };
        let exact = TAU * (1.5f64 / 0.52).ln();
        let expected = (exact / 0.1).ceil() * 0.1;
        let bang = bang_then_hold(&first_order, &task).unwrap();
        assert!(
            (bang.measures.settling_time - expected).abs() < 1e-9,
            "{} against {expected}",
            bang.measures.settling_time
        );
        let minimum = minimum_time(&first_order, &first_order_model(), &task, &bang).unwrap();
        assert!(
            (minimum.measures.settling_time - expected).abs() < 1e-9,
            "{} against {expected}",
            minimum.measures.settling_time
        );
        assert!(minimum.u.iter().all(|&u| (0.0..=2.0).contains(&u)));
        // Down, with the heater off: y = 1.5 exp(-t / tau) into 0.5 + 0.02 at tau ln(1.5 / 0.52).
        let down = StepTask {
            r0: 1.5,
            r1: 0.5,
            ..task
        };
        let bang_down = bang_then_hold(&first_order, &down).unwrap();
        assert!((bang_down.measures.settling_time - expected).abs() < 1e-9);
        // The inputs' total variation from rest (y = 0.5 u^2): up, from u = 1 to the bang's 2
        // and back to sqrt(3) at 1.5 V, 1 + 2 - sqrt(3); down, from sqrt(3) to 0 and up to 1.
        assert!(
            (bang.variation - (3.0 - 3f64.sqrt())).abs() < 1e-12,
            "{}",
            bang.variation
        );
        assert!(
            (bang_down.variation - (3f64.sqrt() + 1.0)).abs() < 1e-12,
            "{}",
            bang_down.variation
        );
        // The least IAE of the step up: at full heat the error is 1.5 a^k - 0.5 while positive,
        // for k = 0..=164 (1.5 a^k > 0.5 while k < tau ln 3 / T = 164.8), so
        // T (1.5 (1 - a^165) / (1 - a) - 0.5 * 165); no input does better, the bound's neither.
        let a = (-0.1 / TAU).exp();
        let floor = 0.1 * (1.5 * (1.0 - a.powi(165)) / (1.0 - a) - 0.5 * 165.0);
        let least = least_iae(&first_order, &task).unwrap();
        assert!((least - floor).abs() < 1e-9, "{least} against {floor}");
        assert!(minimum.measures.iae >= least - 1e-12 && bang.measures.iae >= least - 1e-12);
    }

    /// The heater balance with a 2 s sensor and a 0.3 s delay, in `p = u^2`: a second-order
    /// plant on which holding after the bang is not the fastest.
    fn lagged_model() -> PowerLinear {
        let (t, tau, sensor) = (0.1, 15.0, 2.0);
        // Euler is enough here: the plant below steps this very model.
        PowerLinear {
            a: DMatrix::from_row_slice(2, 2, &[1.0 - t / tau, 0.0, t / sensor, 1.0 - t / sensor]),
            b: DVector::from_row_slice(&[t / tau * GAIN, 0.0]),
            c: DVector::zeros(2),
            output: DVector::from_row_slice(&[0.0, 1.0]),
            delay: 3,
        }
    }

    struct Lagged {
        model: PowerLinear,
        x: DVector<f64>,
        felt: std::collections::VecDeque<f64>,
    }

    impl LoopPlant for Lagged {
        fn output(&mut self, _v: f64) -> f64 {
            self.model.output.dot(&self.x)
        }
        fn advance(&mut self, _y: f64, u: f64, _v: f64) {
            self.felt.push_back(u * u);
            let p = self.felt.pop_front().unwrap();
            self.x = &self.model.a * &self.x + &self.model.b * p + &self.model.c;
        }
    }

    fn lagged(u: f64, _v: f64) -> Lagged {
        let model = lagged_model();
        Lagged {
            x: model.rest(u * u),
            felt: std::iter::repeat_n(u * u, model.delay).collect(),
            model,
        }
    }

    #[test]
    fn the_linear_program_is_no_slower_than_the_bang_and_one_sample_less_is_infeasible() {
        let model = lagged_model();
        for (r0, r1) in [(0.6, 1.5), (1.5, 0.9), (0.3, 0.5)] {
            let task = StepTask {
                r0,
                r1,
                v: 4.0,
                u_max: 2.0,
                samples: 1500,
                sample_time: 0.1,
            };
            let bang = bang_then_hold(&lagged, &task).unwrap();
            let minimum = minimum_time(&lagged, &model, &task, &bang).unwrap();
            let (fast, slow) = (minimum.measures.settling_time, bang.measures.settling_time);
            assert!(
                fast <= slow + 1e-9 && fast > 0.0,
                "{r0} -> {r1}: {fast} against {slow}"
            );
            // The same response on the plant as on the model, and no sooner possible.
            let samples = (fast / 0.1).round() as usize;
            let p0 = model.power_at_rest(r0);
            let band = BAND * (r1 - r0).abs();
            assert!(
                model
                    .settle_by(p0, r1, band, 4.0, samples - 1, 1500)
                    .unwrap()
                    .is_none(),
                "{r0} -> {r1}"
            );
            assert!(model
                .settle_by(p0, r1, band, 4.0, samples, 1500)
                .unwrap()
                .is_some());
        }
    }

    #[test]
    fn an_unreachable_setpoint_is_named() {
        // At full heat the first-order plant holds 0.5 * 4 = 2 V.
        let task = StepTask {
            r0: 0.5,
            r1: 2.5,
            v: 4.0,
            u_max: 2.0,
            samples: 100,
            sample_time: 0.1,
        };
        let error = bang_then_hold(&first_order, &task).unwrap_err().to_string();
        assert!(error.contains("setpoint 2.5 V is not reachable"), "{error}");
    }
}
