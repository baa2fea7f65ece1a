//! The `HwBridge` FMU's shared library: [`hw_bridge::HwBridge`] behind the FMI 2.0 C ABI.

fmu_runtime::export_fmi2!(hw_bridge::HwBridge);
