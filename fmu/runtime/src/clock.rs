//! The sample clock of a discrete-time model inside co-simulation steps.
//!
//! Rule for communication steps (the same for every discrete-time FMU here): the
//! model is sampled at the instants `t_k = t_start + k T`, and its inputs are
//! sampled and held (zero-order hold) at those instants: the value in force at
//! `t_k` is the one the master set for the communication step that starts at or
//! contains `t_k`. `fmi2DoStep(t, h)` executes every instant in `(t, t + h]`;
//! between instants the outputs hold. So `h = T` advances one sample, `h = n T`
//! advances n with the inputs held, and any other `h` advances as many samples as
//! fall inside the step: the FMU takes any step size, and a master that steps on
//! the sample grid sees exactly the discrete-time model.

use crate::state::{StateError, StateReader, StateWriter};

/// The rule above in a few sentences, for the FMUs' documentation.
pub const STEP_RULE: &str = "The model is sampled every T seconds from the start time, and its inputs are \
sampled and held at those instants (zero-order hold): the value in force at an instant is the one set for the \
communication step that starts at or contains it. A call fmi2DoStep(t, h) executes every sample instant in \
(t, t + h]; between instants the outputs hold. Any step size is accepted, and steps of T reproduce the \
discrete-time model exactly.";

/// Instants are matched to step ends within this fraction of T, so that `0.1 + 0.2`
/// reaches the instant `0.3`.
const INSTANT_TOLERANCE: f64 = 1e-6;

/// The clock of a model with `N` inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleClock<const N: usize> {
    period: f64,
    start: f64,
    /// Instants executed after `start`.
    executed: u64,
    /// The inputs sampled at the last instant.
    sampled: [f64; N],
    /// The last instant is the current time, so the inputs in force now are still
    /// to be sampled (the master sets them after the step that reached the instant).
    sample_pending: bool,
}

impl<const N: usize> SampleClock<N> {
    pub fn new(period: f64, start: f64) -> Self {
        SampleClock {
            period,
            start,
            executed: 0,
            sampled: [0.0; N],
            sample_pending: true,
        }
    }

    /// The inputs the outputs see now: the current ones at an instant, the sampled ones between.
    #[inline]
    pub fn inputs_in_force(&self, current: [f64; N]) -> [f64; N] {
        if self.sample_pending {
            current
        } else {
            self.sampled
        }
    }

    /// Executes the instants in `(now, end]`, calling `transition` with the inputs sampled
    /// at the instant before each; `current` are the inputs set for this step.
    #[inline]
    pub fn step(&mut self, end: f64, current: [f64; N], mut transition: impl FnMut(&[f64; N])) {
        let tolerance = INSTANT_TOLERANCE * self.period;
        if self.sample_pending {
            self.sampled = current;
            self.sample_pending = false;
        }
        loop {
            let instant = self.start + (self.executed + 1) as f64 * self.period;
            if instant > end + tolerance {
                break;
            }
            transition(&self.sampled);
            self.executed += 1;
            if instant < end - tolerance {
                self.sampled = current;
            } else {
                self.sample_pending = true;
            }
        }
    }

    pub fn save(&self, w: &mut StateWriter) {
        w.put_f64(self.start);
        w.put_u64(self.executed);
        w.put_f64s(&self.sampled);
        w.put_bool(self.sample_pending);
    }

    /// Restores what [`SampleClock::save`] wrote, after checking it against the time of the
    /// state (`r.time()`): the last instant executed lies in `(time - T, time]`, within the
    /// instants' tolerance, as every step leaves it. Otherwise (a start that is not finite,
    /// a count of instants far from the time) the next step would run without end.
    pub fn restore(&mut self, r: &mut StateReader) -> Result<(), StateError> {
        let start = r.get_f64()?;
        let executed = r.get_u64()?;
        let sampled = r.get_f64s(N)?;
        let sample_pending = r.get_bool()?;
        let (time, tolerance) = (r.time(), INSTANT_TOLERANCE * self.period);
        let last = start + executed as f64 * self.period;
        if !(last <= time + tolerance && last > time - self.period - tolerance) {
            return Err(StateError::Inconsistent(format!(
                "its sample clock (start {start} s, {executed} instants of {} s, the last at {last} s) does not match its time {time} s",
                self.period
            )));
        }
        self.start = start;
        self.executed = executed;
        self.sampled.copy_from_slice(&sampled);
        self.sample_pending = sample_pending;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Steps a clock with inputs `u` per communication step; returns the inputs each instant used.
    fn run(steps: &[(f64, f64)]) -> Vec<f64> {
        let mut clock = SampleClock::<1>::new(0.1, 0.0);
        let mut used = Vec::new();
        let mut t = 0.0;
        for &(h, u) in steps {
            t += h;
            clock.step(t, [u], |sampled| used.push(sampled[0]));
        }
        used
    }

    #[test]
    fn steps_of_t_use_the_inputs_of_each_step() {
        assert_eq!(
            run(&[(0.1, 1.0), (0.1, 2.0), (0.1, 3.0)]),
            vec![1.0, 2.0, 3.0]
        );
    }

    #[test]
    fn longer_steps_hold_the_inputs() {
        // 0.1 + 0.2 = 0.30000000000000004 still reaches the instant 0.3.
        assert_eq!(
            run(&[(0.1, 1.0), (0.2, 2.0), (0.3, 3.0)]),
            vec![1.0, 2.0, 2.0, 3.0, 3.0, 3.0]
        );
    }

    #[test]
    fn off_grid_steps_sample_at_the_instants() {
        // Steps end at 0.25, 0.5, 0.75. Instants 0.1, 0.2 lie in the first step (u = 1 at 0 and 0.1 and 0.2),
        // 0.3, 0.4, 0.5 in the second (u = 2 in force at 0.3 and 0.4; the instant 0.2 was sampled as 1),
        // 0.6, 0.7 in the third (u = 3 in force at 0.5 itself, set at the step start 0.5).
        // The instant k uses the input sampled at instant k-1:
        // 0.1 <- u(0) = 1, 0.2 <- u(0.1) = 1, 0.3 <- u(0.2) = 1, 0.4 <- u(0.3) = 2, 0.5 <- u(0.4) = 2,
        // 0.6 <- u(0.5) = 3, 0.7 <- u(0.6) = 3.
        assert_eq!(
            run(&[(0.25, 1.0), (0.25, 2.0), (0.25, 3.0)]),
            vec![1.0, 1.0, 1.0, 2.0, 2.0, 3.0, 3.0]
        );
    }

    #[test]
    fn short_steps_execute_an_instant_only_when_they_reach_it() {
        assert_eq!(
            run(&[(0.05, 1.0), (0.05, 2.0), (0.05, 3.0), (0.05, 4.0)]),
            vec![1.0, 3.0]
        );
    }

    #[test]
    fn ten_thousand_accumulated_steps_stay_on_the_grid() {
        let mut clock = SampleClock::<0>::new(0.1, 2.0);
        let (mut t, mut instants) = (2.0, 0);
        for _ in 0..10_000 {
            t += 0.1;
            clock.step(t, [], |_| instants += 1);
        }
        assert_eq!(instants, 10_000);
    }
}
