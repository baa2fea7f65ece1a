//! `--scope PORT`: Scope.fmu beside the real-time loop, fed after each sample with the
//! setpoint, temperature, heater and fan voltage, the bridge's lateness and the overruns so
//! far, to watch at `http://127.0.0.1:PORT/`.

use hw_bridge::pacing::is_overrun;
use master::{Instance, Library, MasterError};
use real_time_loop::Record;

/// The scope's inputs `in1` .. `in6`: label, unit, plot (`in7`, `in8` are hidden).
const CHANNELS: [(&str, &str, i32); 6] = [
    ("r", "V", 1),
    ("y", "V", 1),
    ("u", "V", 2),
    ("v", "V", 2),
    ("lateness", "ms", 3),
    ("overruns", "", 4),
];

/// A running scope.
pub struct Watch<'a> {
    scope: Instance<'a>,
    inputs: Vec<u32>,
    max_lateness: f64,
    overruns: usize,
}

impl<'a> Watch<'a> {
    pub fn start(lib: &'a Library, port: u16, max_lateness: f64) -> Result<Watch<'a>, MasterError> {
        let (scope, inputs) = closed_loop::live_scope(
            lib,
            port,
            "Real-time loop: HwBridge (emulated card) and the multiple-model controller",
            &CHANNELS,
        )?;
        println!("watch the loop at http://127.0.0.1:{port}/");
        Ok(Watch {
            scope,
            inputs,
            max_lateness,
            overruns: 0,
        })
    }

    /// Records the record's last sample.
    pub fn record(&mut self, record: &Record) -> Result<(), MasterError> {
        let k = record.t.len() - 1;
        let lateness = record.lateness[k];
        self.overruns += usize::from(is_overrun(lateness, self.max_lateness));
        self.scope.set(
            &self.inputs,
            &[
                record.r[k],
                record.y[k],
                record.u[k],
                record.v[k],
                1e3 * lateness,
                self.overruns as f64,
            ],
        )?;
        self.scope.step(record.t[k], closed_loop::SAMPLE_TIME)
    }
}
