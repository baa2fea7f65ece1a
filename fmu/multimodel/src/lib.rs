//! The mathematics of the multiple-model approach, free of any FFI:
//! discrete-time ARMAX models on a shared information vector ([`armax`]) and
//! the roots of their characteristic polynomials ([`poles`]).

pub mod armax;
pub mod poles;

pub use armax::{Armax, InformationVector, Lags, Regression};
pub use poles::{roots, Complex};
