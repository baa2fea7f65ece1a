//! The `HwBridge` FMU's shared library: [`hw_bridge::HwBridge`] behind the FMI 2.0 and FMI 3.0 C ABIs.

fmu_runtime::export_fmi2!(hw_bridge::HwBridge);
fmu_runtime::export_fmi3!(hw_bridge::HwBridge);
