//! `--scope PORT`: Scope.fmu beside the real-time loop, fed after each sample with the
//! setpoint, temperature, heater and fan voltage, the bridge's lateness and the overruns so
//! far, to watch at `http://127.0.0.1:PORT/`.

use master::{Instance, Library, MasterError, Start};
use real_time_loop::Record;

/// The scope's inputs `in1` .. `in6`: label, unit, plot (`in7`, `in8` are hidden).
const CHANNELS: [(&str, &str, i32); 6] = [("r", "V", 1), ("y", "V", 1), ("u", "V", 2), ("v", "V", 2), ("lateness", "ms", 3), ("overruns", "", 4)];

/// A running scope.
pub struct Watch<'a> {
    scope: Instance<'a>,
    inputs: Vec<u32>,
    max_lateness: f64,
    overruns: usize,
}

impl<'a> Watch<'a> {
    pub fn start(lib: &'a Library, port: u16, max_lateness: f64) -> Result<Watch<'a>, MasterError> {
        let mut start = vec![("port".to_owned(), Start::Integer(i32::from(port))), ("title".to_owned(), Start::String("Real-time loop: HwBridge (emulated card) and the multiple-model controller".to_owned()))];
        for k in 1..=8 {
            let (label, unit, plot) = CHANNELS.get(k - 1).copied().unwrap_or(("", "", 0));
            start.extend([(format!("label{k}"), Start::String(label.to_owned())), (format!("unit{k}"), Start::String(unit.to_owned())), (format!("plot{k}"), Start::Integer(plot))]);
        }
        let start: Vec<(&str, Start)> = start.iter().map(|(name, value)| (name.as_str(), value.clone())).collect();
        let scope = Instance::with_parameters(lib, "scope", 0.0, &start)?;
        let inputs = (1..=CHANNELS.len()).map(|k| lib.value_reference("Real", &format!("in{k}"))).collect::<Result<_, _>>()?;
        println!("watch the loop at http://127.0.0.1:{port}/");
        Ok(Watch { scope, inputs, max_lateness, overruns: 0 })
    }

    /// Records the record's last sample.
    pub fn record(&mut self, record: &Record) -> Result<(), MasterError> {
        let k = record.t.len() - 1;
        let lateness = record.lateness[k];
        self.overruns += usize::from(lateness > self.max_lateness);
        self.scope.set(&self.inputs, &[record.r[k], record.y[k], record.u[k], record.v[k], 1e3 * lateness, self.overruns as f64])?;
        self.scope.step(record.t[k], closed_loop::SAMPLE_TIME)
    }
}
