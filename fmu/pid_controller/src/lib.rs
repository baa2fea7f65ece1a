//! The `PidController` FMU's shared library: [`thermo_models::PidController`] behind the FMI 2.0 C ABI.

fmu_runtime::export_fmi2!(thermo_models::PidController);
