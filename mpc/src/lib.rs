//! Model-predictive control of the air heater on the identified multiple model.
//!
//! - [`blocking`]: the horizon's samples grouped into blocks of held heater voltage;
//! - [`floor`]: the lowest heater voltage at which the prediction model can be trusted;
//! - [`qp`]: one sample's quadratic program and its solver;
//! - [`law`]: the control law around them (prediction by the blend, linearised along the
//!   last plan; output disturbance; the fallback when the program fails);
//! - [`model`]: the `MpcController` FMU's model (its variables, parameter file, state);
//! - [`weight`]: the move weight chosen for a rig, on a second model of it, the law run as
//!   the FMU runs it.
//!
//! Everything but [`model`] and [`weight`] is mathematics, free of the FMI.

pub mod blocking;
pub mod floor;
pub mod law;
pub mod model;
pub mod qp;
pub mod weight;

pub use model::MpcController;
