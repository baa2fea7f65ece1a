//! The packaged FMUs loaded by an importer that is not ours, the `fmi` crate (rust-fmi).
//!
//! A package of its own: the features the `fmi` crate's dependencies turn on (libc's
//! `align`, typenum's `const-generics`, syn's `visit`, every compression of zip) would
//! otherwise rebuild most of the workspace's dependencies for `cargo test --workspace`.
//! `cargo xtask test` runs it alone after the workspace's tests.

#[cfg(test)]
mod armax_plant;
