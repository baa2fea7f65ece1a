//! The mathematics of the multiple-model approach, free of any FFI:
//! discrete-time ARMAX models on a shared information vector ([`armax`]), the roots of
//! their characteristic polynomials ([`poles`]), Gaussian validity functions and their
//! interpolation weights ([`validity`]), local models blended by them ([`multiple`]), and
//! digital PID controllers, single or blended the same way ([`pid`]).

pub mod armax;
pub mod multiple;
pub mod pid;
pub mod poles;
pub mod validity;

pub use armax::{Armax, InformationVector, Lags, Regression};
pub use multiple::{blended_steady_state, MultipleModel};
pub use pid::{ControlOutput, FilterState, MultipleController, PidFilter};
pub use poles::{pole_text, roots, Complex};
pub use validity::{CachedWeights, Validity};
