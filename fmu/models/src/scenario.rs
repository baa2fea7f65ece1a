//! The scenario FMU: plays a schedule of the setpoint `r` and the fan voltage `v` from a
//! table, so that a closed loop of plant and controller runs from one file (the SSP of
//! `cargo xtask package`) in any master, without the master scripting the events.
//!
//! The String parameter `table` holds rows `time r v` separated by `;`, times strictly
//! increasing; each row is in force from its time until the next, and the first also
//! before it. The outputs at a communication point are those of the row in force there
//! (times are matched within a microsecond, so a master's accumulated clock, 14.99999... for
//! 15, still meets a row at 15). The default table is the paper's Fig. 10 scenario.

use std::path::Path;

use fmu_runtime::{
    Model, ModelInfo, ModelResult, StateError, StateReader, StateWriter, StepOutcome, Values,
    Variable,
};
use serde::Deserialize;

use crate::SAMPLE_TIME;

/// `resources/parameters.json` of the scenario.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioConfig {
    /// Where the schedule comes from (shown in the FMU's documentation).
    pub source: String,
    /// The default of the parameter `table`.
    pub table: String,
}

/// Value references.
mod vr {
    pub const R: u32 = 0;
    pub const V: u32 = 1;
    /// String value reference.
    pub const TABLE: u32 = 0;
}

/// A row's time is met by a communication point this close to it (s).
const TIME_TOLERANCE: f64 = 1e-6;

/// Why a table is refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TableError {
    #[error("table is empty: give rows \"time r v\" separated by ';'")]
    Empty,
    #[error("table row {row} ({text:?}) must be three finite numbers: time r v")]
    BadRow { row: usize, text: String },
    #[error("table row {row} starts at {time} s, not after the row before it ({previous} s)")]
    NotIncreasing {
        row: usize,
        time: f64,
        previous: f64,
    },
    #[error("table row {row}: {name} = {value} V is outside [0, 10] V, the card's range (sensor 0 to 200 degC, fan drive 0 to 10 V)")]
    OutOfRange {
        row: usize,
        name: &'static str,
        value: f64,
    },
}

/// The range of a setpoint and of a fan voltage (V): what the card measures and drives.
pub const SIGNAL_RANGE: [f64; 2] = [0.0, 10.0];

/// One row of the schedule: from `time` on, the setpoint `r` and the fan voltage `v`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub time: f64,
    pub r: f64,
    pub v: f64,
}

/// Parses a table of rows `time r v` separated by `;`.
pub fn parse_table(text: &str) -> Result<Vec<Row>, TableError> {
    let mut rows: Vec<Row> = Vec::new();
    for (index, row_text) in text
        .split(';')
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .enumerate()
    {
        let row = index + 1;
        let bad = || TableError::BadRow {
            row,
            text: row_text.to_owned(),
        };
        let numbers: Vec<f64> = row_text
            .split_whitespace()
            .map(|n| n.parse::<f64>().ok().filter(|x| x.is_finite()))
            .collect::<Option<_>>()
            .ok_or_else(bad)?;
        let [time, r, v] = numbers[..] else {
            return Err(bad());
        };
        for (name, value) in [("r", r), ("v", v)] {
            if !(SIGNAL_RANGE[0]..=SIGNAL_RANGE[1]).contains(&value) {
                return Err(TableError::OutOfRange { row, name, value });
            }
        }
        if let Some(previous) = rows.last() {
            if time <= previous.time {
                return Err(TableError::NotIncreasing {
                    row,
                    time,
                    previous: previous.time,
                });
            }
        }
        rows.push(Row { time, r, v });
    }
    if rows.is_empty() {
        return Err(TableError::Empty);
    }
    Ok(rows)
}

#[derive(Debug)]
pub struct Scenario {
    rows: Vec<Row>,
    time: f64,
}

impl Scenario {
    /// The row in force at `time`.
    fn row_at(&self, time: f64) -> Row {
        let later = self
            .rows
            .partition_point(|row| row.time <= time + TIME_TOLERANCE);
        self.rows[later.saturating_sub(1)]
    }
}

impl Model for Scenario {
    const INFO: ModelInfo = ModelInfo {
        model_name: "Scenario",
        model_identifier: "scenario",
        description: "A schedule of the setpoint r and the fan voltage v played from a table of rows \"time r v\" (each in force until the next); by default the paper's Fig. 10 scenario",
        sample_time: SAMPLE_TIME,
        default_stop_time: 300.0,
        can_handle_variable_communication_step_size: true,
        single_instance: false,
    };

    type Config = ScenarioConfig;

    fn variables(config: &ScenarioConfig) -> Vec<Variable> {
        vec![
            Variable::real_output(vr::R, "r", "V", "Setpoint of the sensor voltage (1 V per 20 degC)"),
            Variable::real_output(vr::V, "v", "V", "Fan voltage (the measured disturbance)"),
            Variable::string_parameter(vr::TABLE, "table", &config.table, "Rows \"time r v\" (s, V, V) separated by ';', times increasing; each row holds until the next"),
        ]
    }

    fn new(config: &ScenarioConfig, _resources: &Path) -> ModelResult<Self> {
        Ok(Scenario {
            rows: parse_table(&config.table)?,
            time: 0.0,
        })
    }

    fn initialize(&mut self, start_time: f64, values: &mut Values) -> ModelResult<()> {
        self.rows = parse_table(values.string(vr::TABLE))?;
        self.time = start_time;
        Ok(())
    }

    fn calculate_outputs(&mut self, values: &mut Values) {
        let row = self.row_at(self.time);
        values.set_real(vr::R, row.r);
        values.set_real(vr::V, row.v);
    }

    fn do_step(&mut self, time: f64, h: f64, _values: &mut Values) -> ModelResult<StepOutcome> {
        self.time = time + h;
        Ok(StepOutcome::Continue)
    }

    fn save_state(&self, writer: &mut StateWriter) {
        writer.put_f64(self.time);
    }

    fn restore_state(
        &mut self,
        reader: &mut StateReader,
        values: &Values,
    ) -> Result<(), StateError> {
        self.time = reader.get_f64()?;
        self.rows = parse_table(values.string(vr::TABLE))
            .map_err(|_| StateError::Damaged("its table is not a valid schedule"))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_table_is_read_row_by_row() {
        let rows = parse_table(" 0 1.3 4 ; 15 1.7 4.8;").unwrap();
        assert_eq!(
            rows,
            vec![
                Row {
                    time: 0.0,
                    r: 1.3,
                    v: 4.0
                },
                Row {
                    time: 15.0,
                    r: 1.7,
                    v: 4.8
                }
            ]
        );
    }

    #[test]
    fn bad_tables_are_refused_naming_the_row() {
        assert_eq!(parse_table(" ; "), Err(TableError::Empty));
        assert_eq!(
            parse_table("0 1 4; 5 1"),
            Err(TableError::BadRow {
                row: 2,
                text: "5 1".into()
            })
        );
        assert_eq!(
            parse_table("0 1 x"),
            Err(TableError::BadRow {
                row: 1,
                text: "0 1 x".into()
            })
        );
        assert_eq!(
            parse_table("0 1 inf"),
            Err(TableError::BadRow {
                row: 1,
                text: "0 1 inf".into()
            })
        );
        assert_eq!(
            parse_table("0 1 4; 0 2 4"),
            Err(TableError::NotIncreasing {
                row: 2,
                time: 0.0,
                previous: 0.0
            })
        );
    }

    #[test]
    fn each_row_holds_from_its_time_until_the_next() {
        let scenario = Scenario {
            rows: parse_table("10 1 4; 20 2 5").unwrap(),
            time: 0.0,
        };
        // Before the first row, the first; a clock a hair short of a row's time meets it.
        assert_eq!(scenario.row_at(0.0).r, 1.0);
        assert_eq!(scenario.row_at(19.99).r, 1.0);
        assert_eq!(scenario.row_at(19.999_999_999_999_96).r, 2.0);
        assert_eq!(scenario.row_at(1e9).v, 5.0);
    }
}
