//! Experiment logs: uniformly sampled time, heater voltage u, fan voltage v, output y,
//! as CSV with a header naming the columns `time`, `u`, `v`, `y` (any order, other
//! columns ignored).

use std::path::Path;

/// One experiment, sampled every `sample_time`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Experiment {
    pub time: Vec<f64>,
    pub u: Vec<f64>,
    pub v: Vec<f64>,
    pub y: Vec<f64>,
}

/// A log that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    #[error("{path}: {source}")]
    File {
        path: String,
        source: files::FileError,
    },
    #[error("{path}: the file is empty (it needs a header line: time,u,v,y)")]
    Empty { path: String },
    #[error(
        "{path}: its lines end in carriage returns alone; save it with line feeds (\\n or \\r\\n)"
    )]
    CarriageReturns { path: String },
    #[error("{path}: the header has no column {column:?} (it has {header:?})")]
    MissingColumn {
        path: String,
        column: &'static str,
        header: String,
    },
    #[error("{path}, line {line}: {found} fields, the header has {expected}")]
    FieldCount {
        path: String,
        line: usize,
        found: usize,
        expected: usize,
    },
    #[error("{path}, line {line}, column {column}: {text:?} is not a number")]
    NotANumber {
        path: String,
        line: usize,
        column: String,
        text: String,
    },
    #[error("{path}, line {line}, column {column}: the value is not finite")]
    NotFinite {
        path: String,
        line: usize,
        column: String,
    },
    #[error("{path}: time is not uniformly sampled: step {found} at line {line}, the first step was {expected}")]
    NonUniformTime {
        path: String,
        line: usize,
        found: f64,
        expected: f64,
    },
    #[error("{path}: a single sample (a log needs none or at least two)")]
    TooShort { path: String },
}

const COLUMNS: [&str; 4] = ["time", "u", "v", "y"];

/// The most characters of a log's text an error quotes.
pub const QUOTED: usize = 80;

/// `text` as an error quotes it: the first [`QUOTED`] characters, and how many more there were.
fn quoted(text: &str) -> String {
    match text.char_indices().nth(QUOTED) {
        Some((end, _)) => format!(
            "{}... ({} more characters)",
            &text[..end],
            text[end..].chars().count()
        ),
        None => text.to_owned(),
    }
}

/// The most bytes a log may have (256 MiB: about six million samples, a week of a rig at
/// 0.1 s).
pub const LOG_LIMIT: u64 = 256 << 20;

impl Experiment {
    pub fn len(&self) -> usize {
        self.y.len()
    }

    pub fn is_empty(&self) -> bool {
        self.y.is_empty()
    }

    /// Samples `range` of this experiment.
    pub fn slice(&self, range: std::ops::Range<usize>) -> Experiment {
        Experiment {
            time: self.time[range.clone()].to_vec(),
            u: self.u[range.clone()].to_vec(),
            v: self.v[range.clone()].to_vec(),
            y: self.y[range].to_vec(),
        }
    }

    /// Parses CSV text; `path` names it in errors, which quote at most [`QUOTED`] characters
    /// of the text (a file with carriage returns only is one line, and was quoted whole).
    pub fn parse_csv(text: &str, path: &str) -> Result<Experiment, DataError> {
        let path = path.to_owned();
        if text.contains('\r') && !text.contains('\n') {
            return Err(DataError::CarriageReturns { path });
        }
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let (_, header) = lines
            .next()
            .ok_or_else(|| DataError::Empty { path: path.clone() })?;
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        let mut positions = [0; 4];
        for (position, column) in positions.iter_mut().zip(COLUMNS) {
            *position = names.iter().position(|&n| n == column).ok_or_else(|| {
                DataError::MissingColumn {
                    path: path.clone(),
                    column,
                    header: quoted(header),
                }
            })?;
        }
        let mut columns: [Vec<f64>; 4] = Default::default();
        for (index, line) in lines {
            let line_number = index + 1;
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            if fields.len() != names.len() {
                return Err(DataError::FieldCount {
                    path,
                    line: line_number,
                    found: fields.len(),
                    expected: names.len(),
                });
            }
            for ((column, &position), name) in columns.iter_mut().zip(&positions).zip(COLUMNS) {
                let text = fields[position];
                let value: f64 = text.parse().map_err(|_| DataError::NotANumber {
                    path: path.clone(),
                    line: line_number,
                    column: name.to_owned(),
                    text: quoted(text),
                })?;
                if !value.is_finite() {
                    return Err(DataError::NotFinite {
                        path,
                        line: line_number,
                        column: name.to_owned(),
                    });
                }
                column.push(value);
            }
        }
        let [time, u, v, y] = columns;
        if time.is_empty() {
            return Ok(Experiment::default());
        }
        if time.len() < 2 {
            return Err(DataError::TooShort { path });
        }
        let first_step = time[1] - time[0];
        for (k, pair) in time.windows(2).enumerate() {
            let step = pair[1] - pair[0];
            if !(first_step > 0.0) || (step - first_step).abs() > 1e-6 * first_step.abs().max(1e-12)
            {
                return Err(DataError::NonUniformTime {
                    path,
                    line: k + 3,
                    found: step,
                    expected: first_step,
                });
            }
        }
        Ok(Experiment { time, u, v, y })
    }

    /// Parses a DaISy single-input file: whitespace-separated columns `u y`, one sample a
    /// line, sampled every `sample_time`; v is zero (the model then uses u alone).
    pub fn parse_daisy_siso(
        text: &str,
        path: &str,
        sample_time: f64,
    ) -> Result<Experiment, DataError> {
        let mut experiment = Experiment::default();
        for (index, line) in text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
        {
            let fields: Vec<&str> = line.split_whitespace().collect();
            if fields.len() != 2 {
                return Err(DataError::FieldCount {
                    path: path.to_owned(),
                    line: index + 1,
                    found: fields.len(),
                    expected: 2,
                });
            }
            let mut numbers = [0.0; 2];
            for ((number, text), column) in numbers.iter_mut().zip(&fields).zip(["u", "y"]) {
                *number = text
                    .parse()
                    .ok()
                    .filter(|x: &f64| x.is_finite())
                    .ok_or_else(|| DataError::NotANumber {
                        path: path.to_owned(),
                        line: index + 1,
                        column: column.to_owned(),
                        text: (*text).to_owned(),
                    })?;
            }
            experiment.time.push(experiment.len() as f64 * sample_time);
            experiment.u.push(numbers[0]);
            experiment.v.push(0.0);
            experiment.y.push(numbers[1]);
        }
        Ok(experiment)
    }

    /// The same experiment with each signal's mean removed.
    pub fn without_means(&self) -> Experiment {
        let centred = |x: &[f64]| {
            let mean = x.iter().sum::<f64>() / x.len().max(1) as f64;
            x.iter().map(|v| v - mean).collect()
        };
        Experiment {
            time: self.time.clone(),
            u: centred(&self.u),
            v: centred(&self.v),
            y: centred(&self.y),
        }
    }

    pub fn read_csv(path: &Path) -> Result<Experiment, DataError> {
        let name = path.display().to_string();
        let text = files::read_text(path, LOG_LIMIT).map_err(|source| DataError::File {
            path: name.clone(),
            source,
        })?;
        Self::parse_csv(&text, &name)
    }

    pub fn to_csv(&self) -> String {
        let mut text = String::from("time,u,v,y\n");
        for k in 0..self.len() {
            text.push_str(&format!(
                "{},{},{},{}\n",
                self.time[k], self.u[k], self.v[k], self.y[k]
            ));
        }
        text
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_error_quotes_at_most_80_characters_of_the_text() {
        // A header of 200 characters without the column y: 80 quoted, 120 counted.
        let header = format!("time,u,v,{}", "x".repeat(191));
        let error = Experiment::parse_csv(&format!("{header}\n0,1,4,1\n"), "log.csv")
            .unwrap_err()
            .to_string();
        assert!(
            error.ends_with(&format!(
                "(it has \"{}... (120 more characters)\")",
                &header[..80]
            )),
            "{error}"
        );
        assert_eq!(Experiment::parse_csv("time,u,v,y\r0,1,4,1\r", "mac.csv").unwrap_err().to_string(),
            "mac.csv: its lines end in carriage returns alone; save it with line feeds (\\n or \\r\\n)");
    }

    fn error_of(text: &str) -> String {
        Experiment::parse_csv(text, "log.csv")
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn reads_columns_in_any_order() {
        let e = Experiment::parse_csv("y,time,v,u,extra\n1,0,4,0.5,x\n2,0.1,4,0.6,x\n", "log.csv")
            .unwrap();
        assert_eq!(e.time, vec![0.0, 0.1]);
        assert_eq!(e.u, vec![0.5, 0.6]);
        assert_eq!(e.y, vec![1.0, 2.0]);
        assert_eq!(Experiment::parse_csv(&e.to_csv(), "again").unwrap(), e);
    }

    #[test]
    fn clear_errors() {
        assert!(error_of("").contains("empty"));
        assert!(error_of("time,u,y\n0,1,2\n").contains("no column \"v\""));
        assert!(error_of("time,u,v,y\n0,1,4,1\n0.1,x,4,1\n")
            .contains("line 3, column u: \"x\" is not a number"));
        assert!(error_of("time,u,v,y\n0,1,4,NaN\n")
            .contains("line 2, column y: the value is not finite"));
        assert!(error_of("time,u,v,y\n0,1,4,1\n0.1,1,4,1\n0.3,1,4,1\n")
            .contains("not uniformly sampled"));
        assert!(error_of("time,u,v,y\n0,1,4\n").contains("3 fields, the header has 4"));
        assert!(error_of("time,u,v,y\n0,1,4,1\n").contains("a single sample"));
        assert!(Experiment::parse_csv("time,u,v,y\n", "header only")
            .unwrap()
            .is_empty());
    }
}
