//! The workspace's cross-crate tests and benchmarks (in `tests/` and `benches/`): the
//! packaged FMUs loaded by a real importer, the libloading master of `examples/master`
//! (the `fmi` crate's tests are in `fmi_importer/`), and the random-call tester of the C
//! boundary, whose parts live here: [`raw`] (every `fmi2*` function, called with raw
//! arguments), [`state_machine`] (the standard's states and what each allows) and
//! [`random_calls`] (sequences, checks, shrinking), with [`state_blob`] (crafting
//! serialised states). The Python (fmpy) suite is in `python/`.

pub mod random_calls;
pub mod raw;
pub mod state_blob;
pub mod state_machine;

/// Outputs that measure the wall clock (HwBridge's pacing, the MPC's solve time), not a
/// function of the inputs: two runs never give the same values.
pub const WALL_CLOCK_OUTPUTS: [&str; 3] = ["lateness", "lateness_max", "solve_time"];
