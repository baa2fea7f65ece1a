//! The `Scope` FMU's shared library: [`scope::Scope`] behind the FMI 2.0 and FMI 3.0 C ABIs.

fmu_runtime::export_fmi2!(scope::Scope);
fmu_runtime::export_fmi3!(scope::Scope);
