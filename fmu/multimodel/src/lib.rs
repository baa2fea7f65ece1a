//! The mathematics of the multiple-model approach, free of any FFI:
//! discrete-time ARMAX models on a shared information vector ([`armax`]), the roots of
//! their characteristic polynomials ([`poles`]), Gaussian validity functions and their
//! interpolation weights ([`validity`]), and local models blended by them ([`multiple`]).

pub mod armax;
pub mod multiple;
pub mod poles;
pub mod validity;

pub use armax::{Armax, InformationVector, Lags, Regression};
pub use multiple::MultipleModel;
pub use poles::{roots, Complex};
pub use validity::{CachedWeights, Validity};
