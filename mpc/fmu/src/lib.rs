//! The `MpcController` FMU's shared library: [`mpc::MpcController`] behind the FMI 2.0 C ABI.

fmu_runtime::export_fmi2!(mpc::MpcController);
