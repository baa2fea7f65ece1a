//! Identification of single and multiple models from experiment logs, free of any FFI:
//!
//! - [`data`]: experiment logs (time, u, v, y) read from and written to CSV;
//! - [`experiments`]: the paper's experiments generated on the heating plant, broadband
//!   estimation data and validation experiments of other shapes;
//! - [`arx`]: ARX by least squares (QR) and ARMAX by extended least squares, orders and
//!   delays given or chosen by Akaike's criterion;
//! - [`multiple`]: local models fitted per regime ("local learning") or jointly under fixed
//!   validity functions ("global learning"), and simulation;
//! - [`sigma_search`]: the grid of widths (Fig. 7) for local and for global learning,
//!   several grid points per SIMD lane, rows on all cores;
//! - [`refine`]: the output-error refinement of a blended model by Levenberg-Marquardt;
//! - [`pipeline`]: the whole identification, the choice of the shipped models on
//!   selection data and their errors on validation data;
//! - [`metrics`]: the paper's NRMSE (eq. 3.3) and the usual fit percent.

pub mod arx;
pub mod data;
pub mod experiments;
pub mod metrics;
pub mod multiple;
pub mod pipeline;
pub mod refine;
pub mod sigma_search;

pub use arx::{fit_armax, fit_arx, select_orders, Orders, Search};
pub use data::{DataError, Experiment};
pub use metrics::{fit_percent, paper_nrmse};

/// An identification that cannot be done on the data given.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IdentificationError {
    #[error("{what}: {samples} samples are too few for {parameters} parameters (need more than {needed})")]
    TooFewSamples {
        what: String,
        samples: usize,
        parameters: usize,
        needed: usize,
    },
    #[error("{what}: the regressors are linearly dependent (the data do not excite the model)")]
    RankDeficient { what: String },
    #[error("neither local nor global learning gave four stable local models with a finite validation error")]
    NoStableMultipleModel,
    #[error("regime {regime} ({description}) has no data")]
    EmptyRegime { regime: usize, description: String },
}
