//! The mathematics of the multiple-model approach, free of any FFI:
//! discrete-time ARMAX models on a shared information vector ([`armax`]), the roots of
//! their characteristic polynomials ([`poles`]), Gaussian validity functions and their
//! interpolation weights ([`validity`]), local models blended by them ([`multiple`]), and
//! digital PID controllers, single or blended the same way ([`pid`]), and the multiple-model
//! controller's scheduling and feedforward ([`scheduling`]), and the reference model of its
//! two-degree-of-freedom form ([`reference`]); the named choices among their
//! forms, read by name ([`choice`]).

pub mod armax;
pub mod choice;
pub mod multiple;
pub mod pid;
pub mod poles;
pub mod reference;
pub mod scheduling;
pub mod validity;

pub use armax::{Armax, InformationVector, Lags, Regression};
pub use multiple::{
    blended_steady_state, equilibrium, Linearisation, MultipleModel, ScheduledModel,
};
pub use pid::{
    Blending, BlendingError, ControlOutput, FilterState, MultipleController, PidFilter, SharedState,
};
pub use poles::{pole_text, roots, Complex};
pub use reference::{Reference, ReferenceModel, ReferenceState, MIN_RESPONSE_TIME};
pub use scheduling::{Schedule, ScheduledController, Scheduling, SteadyStateMap};
pub use validity::{CachedWeights, PointHistory, SchedulingDelays, Validity};
