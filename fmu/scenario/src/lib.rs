//! The `Scenario` FMU's shared library: [`thermo_models::Scenario`] behind the FMI 2.0 C ABI.

fmu_runtime::export_fmi2!(thermo_models::Scenario);
