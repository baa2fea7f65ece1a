//! The `MpcController` FMU's shared library: [`mpc::MpcController`] behind the FMI 2.0 and FMI 3.0 C ABIs.

fmu_runtime::export_fmi2!(mpc::MpcController);
fmu_runtime::export_fmi3!(mpc::MpcController);
