//! The closed loop in real time in a Rust master: a controller FMU ([`CONTROLLERS`]: the
//! multiple-model controller or the MPC) and HwBridge.fmu (the emulated PCL-818HG card with
//! the heating plant inside) on the paper's Fig. 10 scenario ([`closed_loop::PAPER`]), the
//! fan pulses played through the bridge's `fan_setting`. The bridge keeps the time: each
//! `fmi2DoStep` sleeps to its sample's absolute deadline, `real_time_factor` times faster
//! than the wall clock.
//!
//! Each communication step: read the bridge's y(t) and measured v(t); give the controller
//! r(t), y(t), v(t) and read u(t) and the outputs it is watched by; give the bridge u(t) and
//! the fan knob; step both from t to t + T.

use std::path::Path;
use std::time::Instant;

use closed_loop::{Scenario, FAN_NOMINAL, SAMPLE_TIME, U_START};
use hw_bridge::pacing::{is_overrun, quantile};
use master::{Instance, Library, MasterError, Start};

/// A controller the loop can run: its FMU's `modelName`, the outputs recorded beside `u`,
/// and what they are (the title and unit of their plot).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Controller {
    pub name: &'static str,
    pub watched: &'static [&'static str],
    pub title: &'static str,
    pub unit: &'static str,
}

pub const CONTROLLERS: [Controller; 2] = [
    Controller {
        name: "MultipleModelController",
        watched: &["w1", "w2", "w3", "w4"],
        title: "validity weights",
        unit: "weight",
    },
    Controller {
        name: "MpcController",
        watched: &["y_predicted"],
        title: "predicted y at the horizon's end",
        unit: "V",
    },
];

/// What one run recorded at every sample.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Record {
    pub t: Vec<f64>,
    pub r: Vec<f64>,
    pub fan_setting: Vec<f64>,
    /// The fan voltage measured by the bridge.
    pub v: Vec<f64>,
    pub y: Vec<f64>,
    pub u: Vec<f64>,
    /// The controller's watched outputs, in the order of [`Controller::watched`].
    pub watched: Vec<Vec<f64>>,
    /// The bridge's lateness of the sample the step ended on (s).
    pub lateness: Vec<f64>,
    /// Wall-clock seconds of the stepping loop.
    pub wall: f64,
}

/// The pacing statistics of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pacing {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
    /// Samples later than the `max_lateness` of the run (counted from the lateness
    /// output: the master crate reads Reals only).
    pub overruns: usize,
    pub wall: f64,
    /// Simulated time divided by the real-time factor.
    pub expected_wall: f64,
}

impl Record {
    /// The record as CSV: `time,r,fan_setting,v,y,u`, the controller's watched outputs, `lateness`.
    pub fn to_csv(&self, controller: &Controller) -> String {
        let mut text = format!(
            "time,r,fan_setting,v,y,u,{},lateness\n",
            controller.watched.join(",")
        );
        for k in 0..self.t.len() {
            text.push_str(&format!(
                "{:.1},{},{},{},{},{},",
                self.t[k], self.r[k], self.fan_setting[k], self.v[k], self.y[k], self.u[k]
            ));
            for column in &self.watched {
                text.push_str(&format!("{},", column[k]));
            }
            text.push_str(&format!("{}\n", self.lateness[k]));
        }
        text
    }

    pub fn pacing(&self, factor: f64, max_lateness: f64) -> Pacing {
        Pacing {
            p50: quantile(&self.lateness, 0.5),
            p99: quantile(&self.lateness, 0.99),
            max: self.lateness.iter().copied().fold(0.0, f64::max),
            overruns: self
                .lateness
                .iter()
                .filter(|&&l| is_overrun(l, max_lateness))
                .count(),
            wall: self.wall,
            expected_wall: self.t.len() as f64 * SAMPLE_TIME / factor,
        }
    }

    /// Integral of the absolute tracking error (V s).
    pub fn iae(&self) -> f64 {
        self.r
            .iter()
            .zip(&self.y)
            .map(|(r, y)| (r - y).abs())
            .sum::<f64>()
            * SAMPLE_TIME
    }
}

/// The card HwBridge drives: its `backend` and `device` parameters (`emulated` and empty:
/// the emulator inside the FMU).
#[derive(Debug, Clone)]
pub struct Card {
    pub backend: String,
    pub device: String,
}

impl Default for Card {
    fn default() -> Card {
        Card {
            backend: "emulated".to_owned(),
            device: String::new(),
        }
    }
}

/// The two loaded FMUs.
pub struct RealTimeLoop {
    bridge: Library,
    controller: Library,
    watched: &'static [&'static str],
}

impl RealTimeLoop {
    pub fn load(dist: &Path, controller: &Controller) -> Result<RealTimeLoop, MasterError> {
        Ok(RealTimeLoop {
            bridge: Library::load(&dist.join("HwBridge.fmu"))?,
            controller: Library::load(&dist.join(format!("{}.fmu", controller.name)))?,
            watched: controller.watched,
        })
    }

    /// Runs the scenario's first `scenario.steps` samples at `factor` times the wall clock,
    /// with the bridge's `max_lateness` (s); `progress` sees the record after each sample
    /// (a progress bar, a scope), and an error it returns ends the run.
    pub fn run(
        &self,
        scenario: &Scenario,
        factor: f64,
        max_lateness: f64,
        card: &Card,
        mut progress: impl FnMut(&Record) -> Result<(), MasterError>,
    ) -> Result<Record, MasterError> {
        let (b, c) = (&self.bridge, &self.controller);
        let start = [
            ("emulator_u_start", Start::Real(U_START)),
            ("emulator_v_start", Start::Real(FAN_NOMINAL)),
            ("u", Start::Real(U_START)),
            ("fan_setting", Start::Real(FAN_NOMINAL)),
            ("real_time_factor", Start::Real(factor)),
            ("max_lateness", Start::Real(max_lateness)),
            ("backend", Start::String(card.backend.clone())),
            ("device", Start::String(card.device.clone())),
        ];
        let mut bridge = Instance::with_parameters(b, "bridge", 0.0, &start)?;
        let measured = [
            b.value_reference("Real", "y")?,
            b.value_reference("Real", "v")?,
        ];
        let lateness_vr = [b.value_reference("Real", "lateness")?];
        let bridge_inputs = [
            b.value_reference("Real", "u")?,
            b.value_reference("Real", "fan_setting")?,
        ];
        let mut yv = [0.0; 2];
        bridge.get(&measured, &mut yv)?;
        let controller_start = [
            ("r", Start::Real(scenario.setpoint(0))),
            ("y", Start::Real(yv[0])),
            ("v", Start::Real(yv[1])),
            ("u_start", Start::Real(U_START)),
        ];
        let mut controller = Instance::with_parameters(c, "controller", 0.0, &controller_start)?;
        let controller_inputs = [
            c.value_reference("Real", "r")?,
            c.value_reference("Real", "y")?,
            c.value_reference("Real", "v")?,
        ];
        let controller_outputs: Vec<u32> = std::iter::once("u")
            .chain(self.watched.iter().copied())
            .map(|name| c.value_reference("Real", name))
            .collect::<Result<_, _>>()?;
        let mut out = vec![0.0; controller_outputs.len()];
        let mut lateness = [0.0];
        let mut record = Record {
            watched: vec![Vec::new(); self.watched.len()],
            ..Record::default()
        };
        let started = Instant::now();
        for k in 0..scenario.steps {
            let t = k as f64 * SAMPLE_TIME;
            let (r, fan) = (scenario.setpoint(k), scenario.fan(k));
            bridge.get(&measured, &mut yv)?;
            controller.set(&controller_inputs, &[r, yv[0], yv[1]])?;
            controller.get(&controller_outputs, &mut out)?;
            bridge.set(&bridge_inputs, &[out[0], fan])?;
            controller.step(t, SAMPLE_TIME)?;
            bridge.step(t, SAMPLE_TIME)?;
            bridge.get(&lateness_vr, &mut lateness)?;
            record.t.push(t);
            record.r.push(r);
            record.fan_setting.push(fan);
            record.v.push(yv[1]);
            record.y.push(yv[0]);
            record.u.push(out[0]);
            for (column, &x) in record.watched.iter_mut().zip(&out[1..]) {
                column.push(x);
            }
            record.lateness.push(lateness[0]);
            progress(&record)?;
        }
        record.wall = started.elapsed().as_secs_f64();
        Ok(record)
    }
}
