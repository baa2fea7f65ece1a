//! The models behind the FMUs, one plain file each. Every model implements
//! [`fmu_runtime::Model`]; its `cdylib` crate only exports it. The packager and the
//! tests use this library to read the models' variable tables and configurations.

pub mod armax_plant;
pub mod controller;
pub mod heating_plant;
pub mod narmax_plant;
mod parameter_set;

pub use armax_plant::{ArmaxPlant, IdentifiedArmaxPlant};
pub use controller::{MultipleModelController, PidController};
pub use heating_plant::HeatingPlant;
pub use narmax_plant::NarmaxPlant;

/// The sensor gives 1 V per 20 degC (seed paper, section 2.1): T = 20 y.
pub const DEGC_PER_VOLT: f64 = 20.0;

/// Sample time of every discrete-time model of the paper (s).
pub const SAMPLE_TIME: f64 = 0.1;
