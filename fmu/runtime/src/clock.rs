//! The sample clock of a discrete-time model inside a co-simulation step.
//!
//! Rule for communication steps (the same for every discrete-time FMU here):
//! the model is sampled at `t_k = t_start + k T`. `fmi2DoStep(t, h)` executes
//! every sample instant in `(t, t + h]`, with the inputs held at the values set
//! before the call; between instants the outputs hold. So `h = T` advances one
//! sample, `h = n T` advances n, and any other `h` advances as many samples as
//! fall inside the step: the FMU can take any step size, and a master that
//! steps on the sample grid sees exactly the discrete-time model.

/// The rule above in one sentence, for the FMUs' documentation.
pub const STEP_RULE: &str = "The model is sampled every T seconds from the start time. A call fmi2DoStep(t, h) \
executes every sample instant in (t, t + h] with the inputs held at the values set before the call, and the \
outputs hold between instants: any step size is accepted, and steps of T reproduce the discrete-time model exactly.";

/// Sample instants are matched to step ends within this fraction of T,
/// so that `0.1 + 0.2` reaches the instant `0.3`.
const INSTANT_TOLERANCE: f64 = 1e-6;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SampleClock {
    pub period: f64,
    pub start: f64,
    /// Sample instants executed since `start`.
    pub executed: u64,
}

impl SampleClock {
    pub fn new(period: f64, start: f64) -> Self {
        SampleClock { period, start, executed: 0 }
    }

    /// How many sample instants lie in `(last executed, end]`; marks them executed.
    pub fn advance_to(&mut self, end: f64) -> u64 {
        let reached = ((end - self.start) / self.period + INSTANT_TOLERANCE).floor();
        let reached = if reached > 0.0 { reached as u64 } else { 0 };
        let due = reached.saturating_sub(self.executed);
        self.executed += due;
        due
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_on_and_off_the_grid() {
        let mut clock = SampleClock::new(0.1, 0.0);
        assert_eq!(clock.advance_to(0.1), 1);
        assert_eq!(clock.advance_to(0.1 + 0.2), 2); // 0.30000000000000004 reaches instant 3
        assert_eq!(clock.advance_to(0.35), 0);
        assert_eq!(clock.advance_to(0.45), 1);
        assert_eq!(clock.advance_to(1.0), 6);
        assert_eq!(clock.executed, 10);
    }

    #[test]
    fn accumulated_steps_stay_on_the_grid() {
        let mut clock = SampleClock::new(0.1, 2.0);
        let mut t = 2.0;
        let mut total = 0;
        for _ in 0..10_000 {
            t += 0.1;
            total += clock.advance_to(t);
        }
        assert_eq!(total, 10_000);
    }
}
