//! The workspace's cross-crate tests and benchmarks (in `tests/` and `benches/`): the
//! packaged FMUs loaded by real importers, the `fmi` crate and the libloading master of
//! `examples/master`. This library itself is empty; the Python (fmpy) suite is in `python/`.
