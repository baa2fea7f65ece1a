//! The models behind the FMUs, one plain file each. Every model implements
//! [`fmu_runtime::Model`]; its `cdylib` crate only exports it. The packager and the
//! tests use this library to read the models' variable tables and configurations.

pub mod armax_plant;
pub mod controller;
pub mod heating_plant;
pub mod narmax_plant;
pub mod parameter_set;
pub mod scenario;

pub use armax_plant::{ArmaxPlant, IdentifiedArmaxPlant};
pub use controller::{MultipleModelController, PidController};
pub use heating_plant::HeatingPlant;
pub use narmax_plant::NarmaxPlant;
pub use scenario::Scenario;

/// The sensor gives 1 V per 20 degC (seed paper, section 2.1): T = 20 y.
pub const DEGC_PER_VOLT: f64 = 20.0;

/// Sample time of every discrete-time model of the paper (s).
pub const SAMPLE_TIME: f64 = 0.1;

/// The parameters `u_start`, `v_start` of a plant, at value references `first` and
/// `first + 1`: the heater and fan voltages held before the start, under which the plant
/// starts at rest. The initial state comes from parameters, not from the initial inputs,
/// so a plant without direct feedthrough has initial outputs that depend on no input,
/// and a closed loop has no algebraic loop at initialisation.
fn operating_point_parameters(first: u32) -> [fmu_runtime::Variable; 2] {
    use fmu_runtime::Variable;
    [
        Variable::real_parameter(first, "u_start", "V", 0.0, "Heater voltage held before the start: the plant starts at rest under u_start and v_start").range(0.0, 2.0),
        Variable::real_parameter(first + 1, "v_start", "V", 4.0, "Fan voltage held before the start").range(3.0, 5.0),
    ]
}

/// The values of the parameters of [`operating_point_parameters`].
fn operating_point(values: &fmu_runtime::Values, first: u32) -> [f64; 2] {
    [values.real(first), values.real(first + 1)]
}
