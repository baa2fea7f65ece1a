//! Controller design on identified models, free of any FFI: the measures of a setpoint
//! step ([`step_response`]) and the tuning of PID gains on a local model under overshoot
//! and settling bounds ([`tuning`]), the modern equivalent of the paper's NCD blockset, and
//! the closed-loop poles of a controller on a local model ([`stability`]); scenarios that
//! cross the regimes ([`scenario`]) and the tuning of all local controllers together in
//! closed loop with the identified multiple model ([`loop_tuning`]); and the judge of
//! control quality ([`judge`]) against what the plant allows ([`bound`]: the minimum-time
//! bound of a setpoint step) and the textbook first tuning ([`simc`]); the
//! two-degree-of-freedom design on the identified model ([`two_degrees`]).

pub mod bound;
pub mod judge;
pub mod loop_tuning;
pub mod scenario;
pub mod simc;
pub mod stability;
pub mod step_response;
pub mod tuning;
pub mod two_degrees;

pub use loop_tuning::{
    blended, controller_validity, run_loop, simulate, single_pid, AgainstReference, Build,
    LoopPlant, LoopSpec, Measures, Perturbation, PlantModel, TuningCases,
};
pub use scenario::{
    tuning_scenarios, window_measures, Scenario, WindowMeasures, SETPOINT_RANGE, TUNING_SEEDS,
};
pub use stability::closed_loop_poles;
pub use step_response::StepMeasures;
pub use tuning::{tune_pid, StepSpec, Tuned};
