//! The `Scope` FMU's shared library: [`scope::Scope`] behind the FMI 2.0 C ABI.

fmu_runtime::export_fmi2!(scope::Scope);
