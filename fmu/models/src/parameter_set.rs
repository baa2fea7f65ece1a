//! What the multiple-model FMUs (the NARMAX plant, the multiple-model controller) share
//! about their parameter sets: reading the set that `parameter_file` names, and the checks
//! of the values a master set.

use std::path::{Path, PathBuf};

use fmu_runtime::Values;
use serde::de::DeserializeOwned;

/// A parameter set or value that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ParameterError {
    #[error("parameter_file {path}: {reason}")]
    File { path: String, reason: String },
    #[error("{name} = {value} is not a finite number")]
    NotFinite { name: String, value: f64 },
    #[error("{name} = {value}: the width of the validity functions must be positive")]
    Sigma { name: String, value: f64 },
    #[error("{name} = {value}: a feedforward's scale must not be negative")]
    NegativeGain { name: String, value: f64 },
}

/// The set `name` names, if any: a file in `resources` or an absolute path; with the
/// path it came from, for messages.
pub fn read<C: DeserializeOwned>(
    resources: &Path,
    name: &str,
) -> Result<Option<(C, String)>, ParameterError> {
    if name.is_empty() {
        return Ok(None);
    }
    let path = if Path::new(name).is_absolute() {
        PathBuf::from(name)
    } else {
        resources.join(name)
    };
    let shown = path.display().to_string();
    let fail = |reason: String| ParameterError::File {
        path: shown.clone(),
        reason,
    };
    let text = files::read_text(&path, fmu_runtime::PARAMETER_FILE_LIMIT)
        .map_err(|e| fail(e.to_string()))?;
    let set = serde_json::from_str(&text).map_err(|e| fail(e.to_string()))?;
    Ok(Some((set, shown)))
}

/// Checks the Real parameters from value reference `first` on, named in order by
/// `names`: every one finite, those named `sigma...` positive and those named
/// `...feedforward_gain` not negative.
pub fn check<'a>(
    values: &Values,
    first: u32,
    names: impl IntoIterator<Item = &'a str>,
) -> Result<(), ParameterError> {
    for (name, vr) in names.into_iter().zip(first..) {
        let value = values.real(vr);
        if !value.is_finite() {
            return Err(ParameterError::NotFinite {
                name: name.to_owned(),
                value,
            });
        }
        if name.starts_with("sigma") && value <= 0.0 {
            return Err(ParameterError::Sigma {
                name: name.to_owned(),
                value,
            });
        }
        if name.ends_with("feedforward_gain") && value < 0.0 {
            return Err(ParameterError::NegativeGain {
                name: name.to_owned(),
                value,
            });
        }
    }
    Ok(())
}
