//! The hardware bridge: the Advantech PCL-818HG card as an FMU, with its register-level
//! emulator, comedi and port-I/O backends (DESIGN.md section 6).
//!
//! Not built yet. The runtime already provides what it will need: the
//! `Model::enter_safe_state` hook (terminate, reset, free, errors, panics),
//! blocking inside `do_step`, `StepOutcome::Terminate` for safety trips, and
//! `ModelInfo::single_instance`.
