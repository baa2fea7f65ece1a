//! The `IdentifiedArmaxPlant` FMU's shared library: [`thermo_models::IdentifiedArmaxPlant`] behind the FMI 2.0 and FMI 3.0 C ABIs.

fmu_runtime::export_fmi2!(thermo_models::IdentifiedArmaxPlant);
fmu_runtime::export_fmi3!(thermo_models::IdentifiedArmaxPlant);
