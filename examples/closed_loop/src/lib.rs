//! The paper's closed-loop experiment (section 5, Fig. 10 and 11), run on the packaged
//! FMUs: a plant (the heating plant by default) in the loop with the single PID or the
//! multiple-model controller.
//!
//! Scenario [`PAPER`] (300 s, T = 0.1 s): setpoint 1.3 V (26 degC), then 1.7 V at 15 s,
//! 1.5 V at 120 s and 2.0 V at 160 s; fan voltage 4.0 V with pulses to 4.8 V for 20 s at
//! 35, 140 and 270 s. [`SETTLING`] holds the same setpoints 150 s each, without
//! disturbance. Plant and controller start at rest with the heater at 0.8 V (the plant's
//! `u_start`, `v_start` and the controller's `u_start`).
//!
//! Each communication step: read the plant's y(t); give the controller r(t), y(t), v(t)
//! and read u(t) (the controller has direct feedthrough, the plant has none); give the
//! plant u(t), v(t); step both from t to t + T.

use std::path::Path;

use design::step_response::{measure, StepMeasures};
use master::{Instance, Library, MasterError, Start};

pub const SAMPLE_TIME: f64 = 0.1;
pub const FAN_NOMINAL: f64 = 4.0;
pub const U_START: f64 = 0.8;

/// A setpoint and disturbance schedule, and the windows its setpoint steps are measured over.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scenario {
    pub name: &'static str,
    pub steps: usize,
    /// `(time, setpoint)`: each holds until the next.
    pub setpoints: &'static [(f64, f64)],
    /// `(start, length, fan voltage)` of each disturbance pulse.
    pub pulses: &'static [(f64, f64, f64)],
    /// The window of the step to `setpoints[i + 1]` (s); the steady-state error is the
    /// mean error over its last [`STEADY_STATE_SPAN`].
    pub windows: &'static [(f64, f64)],
}

/// The steady-state error is the mean error over the last seconds of each window.
pub const STEADY_STATE_SPAN: f64 = 5.0;

/// Fig. 10: each step is measured until the next event other than the first disturbance
/// pulse, which the paper puts 20 s after the first step, so that window includes it.
/// The second step has only 20 s before the next pulse: not enough for the heater to cool.
pub const PAPER: Scenario = Scenario {
    name: "fig10",
    steps: 3000,
    setpoints: &[(0.0, 1.3), (15.0, 1.7), (120.0, 1.5), (160.0, 2.0)],
    pulses: &[(35.0, 20.0, 4.8), (140.0, 20.0, 4.8), (270.0, 20.0, 4.8)],
    windows: &[(15.0, 120.0), (120.0, 140.0), (160.0, 270.0)],
};

/// The same setpoints, each held 150 s without disturbance: where the steady state is read.
pub const SETTLING: Scenario = Scenario {
    name: "settling",
    steps: 6150,
    setpoints: &[(0.0, 1.3), (15.0, 1.7), (165.0, 1.5), (315.0, 2.0)],
    pulses: &[],
    windows: &[(15.0, 165.0), (165.0, 315.0), (315.0, 615.0)],
};

/// What a loop plays: the setpoint and the fan voltage of every sample.
pub trait Schedule {
    fn samples(&self) -> usize;
    fn setpoint(&self, k: usize) -> f64;
    fn fan(&self, k: usize) -> f64;
}

impl Schedule for Scenario {
    fn samples(&self) -> usize {
        self.steps
    }
    fn setpoint(&self, k: usize) -> f64 {
        Scenario::setpoint(self, k)
    }
    fn fan(&self, k: usize) -> f64 {
        Scenario::fan(self, k)
    }
}

impl Schedule for design::Scenario {
    fn samples(&self) -> usize {
        self.samples
    }
    fn setpoint(&self, k: usize) -> f64 {
        design::Scenario::setpoint(self, k)
    }
    fn fan(&self, k: usize) -> f64 {
        design::Scenario::fan(self, k)
    }
}

impl Scenario {
    fn time(k: usize) -> f64 {
        k as f64 * SAMPLE_TIME + 1e-9
    }

    /// The setpoint at sample k.
    pub fn setpoint(&self, k: usize) -> f64 {
        let t = Self::time(k);
        self.setpoints
            .iter()
            .rev()
            .find(|(start, _)| t >= *start)
            .map_or(self.setpoints[0].1, |&(_, r)| r)
    }

    /// The fan voltage at sample k.
    pub fn fan(&self, k: usize) -> f64 {
        let t = Self::time(k);
        self.pulses
            .iter()
            .find(|&&(start, length, _)| t >= start && t < start + length)
            .map_or(FAN_NOMINAL, |&(_, _, v)| v)
    }
}

/// One controller configuration to run.
#[derive(Debug, Clone, Copy)]
pub struct Case {
    pub name: &'static str,
    /// `PidController` or `MultipleModelController`.
    pub controller: &'static str,
    /// A preset in the controller's resources, if not its default.
    pub parameter_file: Option<&'static str>,
}

/// The cases of the experiment. The paper gives no coefficients for its single PID, so
/// our tuned single PID is the baseline for both multiple-model presets; the MPC on the
/// identified multiple model is the controller that ships for control near the limit.
pub const CASES: [Case; 4] = [
    Case {
        name: "single_pid",
        controller: "PidController",
        parameter_file: None,
    },
    Case {
        name: "multiple_model_tuned",
        controller: "MultipleModelController",
        parameter_file: None,
    },
    Case {
        name: "multiple_model_paper",
        controller: "MultipleModelController",
        parameter_file: Some("paper.json"),
    },
    Case {
        name: "mpc",
        controller: "MpcController",
        parameter_file: None,
    },
];

/// What one run recorded at every sample.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trace {
    pub t: Vec<f64>,
    pub r: Vec<f64>,
    pub v: Vec<f64>,
    pub y: Vec<f64>,
    pub u: Vec<f64>,
}

impl Trace {
    pub fn to_csv(&self) -> String {
        let mut text = String::from("time,r,v,y,u\n");
        for k in 0..self.t.len() {
            text.push_str(&format!(
                "{:.1},{},{},{},{}\n",
                self.t[k], self.r[k], self.v[k], self.y[k], self.u[k]
            ));
        }
        text
    }

    /// The measures of the scenario's setpoint steps over its windows.
    pub fn step_measures(&self, scenario: &Scenario) -> Vec<StepMeasures> {
        let at = |time: f64| (time / SAMPLE_TIME).round() as usize;
        scenario
            .windows
            .iter()
            .enumerate()
            .map(|(i, &(from, to))| {
                let (r0, r1) = (scenario.setpoints[i].1, scenario.setpoints[i + 1].1);
                measure(
                    &self.y[at(from)..at(to)],
                    r0,
                    r1,
                    SAMPLE_TIME,
                    STEADY_STATE_SPAN,
                )
            })
            .collect()
    }
}

/// The loaded FMUs of one case.
pub struct Loop {
    plant: Library,
    controller: Library,
    parameter_file: Option<&'static str>,
    /// The heater voltage plant and controller start at rest under ([`U_START`] unless set).
    pub u_start: f64,
    /// Controller parameters set at instantiation, beside the case's parameter file.
    pub controller_parameters: Vec<(String, Start)>,
    /// Plant parameters set at instantiation (another rig's physics, say).
    pub plant_parameters: Vec<(String, Start)>,
}

impl Loop {
    /// `plant` names the plant FMU in `dist` (`HeatingPlant`, `NarmaxPlant`, `ArmaxPlant`, ...).
    pub fn load(dist: &Path, plant: &str, case: &Case) -> Result<Loop, MasterError> {
        Ok(Loop {
            plant: Library::load(&dist.join(format!("{plant}.fmu")))?,
            controller: Library::load(&dist.join(format!("{}.fmu", case.controller)))?,
            parameter_file: case.parameter_file,
            u_start: U_START,
            controller_parameters: Vec::new(),
            plant_parameters: Vec::new(),
        })
    }

    /// Runs a scenario once.
    pub fn run(&self, scenario: &dyn Schedule) -> Result<Trace, MasterError> {
        self.run_observed(scenario, &[], |_, _| Ok(()))
    }

    /// Runs a scenario once, and after each step hands `observe` the sample just taken
    /// (`k`, then `t, r, y, u, v` as in the trace) and the controller's outputs named in
    /// `also`, read with `u`.
    pub fn run_observed(
        &self,
        scenario: &dyn Schedule,
        also: &[&str],
        observe: impl FnMut(usize, (&[f64; 5], &[f64])) -> Result<(), MasterError>,
    ) -> Result<Trace, MasterError> {
        self.run_measured(scenario, &mut |y| y, also, observe)
    }

    /// [`Loop::run_observed`] with the controller given `measured(y)` for the plant's `y`
    /// (a sensor's noise, an A/D converter's steps); the trace keeps the plant's `y`.
    pub fn run_measured(
        &self,
        scenario: &dyn Schedule,
        measured: &mut dyn FnMut(f64) -> f64,
        also: &[&str],
        mut observe: impl FnMut(usize, (&[f64; 5], &[f64])) -> Result<(), MasterError>,
    ) -> Result<Trace, MasterError> {
        let (p, c) = (&self.plant, &self.controller);
        let (u0, v0) = (self.u_start, scenario.fan(0));
        let mut plant = plant_at_rest(p, u0, v0, &self.plant_parameters)?;
        let y_vr = [p.value_reference("Real", "y")?];
        let plant_inputs = [
            p.value_reference("Real", "u")?,
            p.value_reference("Real", "v")?,
        ];
        let mut y = [0.0];
        plant.get(&y_vr, &mut y)?;
        let scheduled = c.value_reference("Real", "v").is_ok();
        let mut start = vec![
            ("r", Start::Real(scenario.setpoint(0))),
            ("y", Start::Real(y[0])),
            ("u_start", Start::Real(u0)),
        ];
        if scheduled {
            start.push(("v", Start::Real(v0)));
        }
        if let Some(file) = self.parameter_file {
            start.push(("parameter_file", Start::String(file.to_owned())));
        }
        start.extend(
            self.controller_parameters
                .iter()
                .map(|(name, value)| (name.as_str(), value.clone())),
        );
        let mut controller = Instance::with_parameters(c, "controller", 0.0, &start)?;
        let mut controller_inputs = vec![
            c.value_reference("Real", "r")?,
            c.value_reference("Real", "y")?,
        ];
        if scheduled {
            controller_inputs.push(c.value_reference("Real", "v")?);
        }
        let outputs = std::iter::once("u")
            .chain(also.iter().copied())
            .map(|name| c.value_reference("Real", name))
            .collect::<Result<Vec<_>, _>>()?;
        let mut trace = Trace::default();
        let mut read = vec![0.0; outputs.len()];
        for k in 0..scenario.samples() {
            let t = k as f64 * SAMPLE_TIME;
            let (r, v) = (scenario.setpoint(k), scenario.fan(k));
            plant.get(&y_vr, &mut y)?;
            controller.set(
                &controller_inputs,
                &[r, measured(y[0]), v][..controller_inputs.len()],
            )?;
            controller.get(&outputs, &mut read)?;
            let u = read[0];
            plant.set(&plant_inputs, &[u, v])?;
            controller.step(t, SAMPLE_TIME)?;
            plant.step(t, SAMPLE_TIME)?;
            trace.t.push(t);
            trace.r.push(r);
            trace.v.push(v);
            trace.y.push(y[0]);
            trace.u.push(u);
            observe(k, (&[t, r, y[0], u, v], &read[1..]))?;
        }
        Ok(trace)
    }
}

/// A plant FMU (HeatingPlant.fmu) as a [`design::LoopPlant`] of the judge's bounds and
/// step tests, started at rest.
pub struct FmuPlant<'a> {
    instance: Instance<'a>,
    y: u32,
    inputs: [u32; 2],
    t: f64,
}

impl<'a> FmuPlant<'a> {
    pub fn at_rest(
        lib: &'a Library,
        rig: &[(String, Start)],
        u: f64,
        v: f64,
    ) -> Result<Self, MasterError> {
        let instance = plant_at_rest(lib, u, v, rig)?;
        Ok(FmuPlant {
            instance,
            y: lib.value_reference("Real", "y")?,
            inputs: [
                lib.value_reference("Real", "u")?,
                lib.value_reference("Real", "v")?,
            ],
            t: 0.0,
        })
    }
}

impl design::LoopPlant for FmuPlant<'_> {
    fn output(&mut self, _v: f64) -> f64 {
        let mut y = [0.0];
        self.instance
            .get(&[self.y], &mut y)
            .expect("the plant FMU gave y at rest, so it gives it here");
        y[0]
    }

    fn advance(&mut self, _y: f64, u: f64, v: f64) {
        self.instance
            .set(&self.inputs, &[u, v])
            .expect("the plant FMU takes u and v");
        self.instance
            .step(self.t, SAMPLE_TIME)
            .expect("the plant FMU steps");
        self.t += SAMPLE_TIME;
    }
}

/// A plant FMU instantiated and initialised at rest under `(u, v)` (its `u_start`,
/// `v_start` and inputs), with `parameters` set beside them (another rig's physics, say).
pub fn plant_at_rest<'a>(
    lib: &'a Library,
    u: f64,
    v: f64,
    parameters: &[(String, Start)],
) -> Result<Instance<'a>, MasterError> {
    let mut start: Vec<(&str, Start)> = [("u_start", u), ("v_start", v), ("u", u), ("v", v)]
        .map(|(name, value)| (name, Start::Real(value)))
        .into();
    start.extend(
        parameters
            .iter()
            .map(|(name, value)| (name.as_str(), value.clone())),
    );
    Instance::with_parameters(lib, "plant", 0.0, &start)
}

/// Scope.fmu (docs/scope.md) instantiated and initialised on `port`, with `channels`
/// (label, unit, plot) on its first inputs and the others hidden; with the value
/// references of those inputs.
pub fn live_scope<'a>(
    lib: &'a Library,
    port: u16,
    title: &str,
    channels: &[(&str, &str, i32)],
) -> Result<(Instance<'a>, Vec<u32>), MasterError> {
    let mut start = vec![
        ("port".to_owned(), Start::Integer(i32::from(port))),
        ("title".to_owned(), Start::String(title.to_owned())),
    ];
    for k in 1..=8 {
        let (label, unit, plot) = channels.get(k - 1).copied().unwrap_or(("", "", 0));
        start.extend([
            (format!("label{k}"), Start::String(label.to_owned())),
            (format!("unit{k}"), Start::String(unit.to_owned())),
            (format!("plot{k}"), Start::Integer(plot)),
        ]);
    }
    let start: Vec<(&str, Start)> = start
        .iter()
        .map(|(name, value)| (name.as_str(), value.clone()))
        .collect();
    let scope = Instance::with_parameters(lib, "scope", 0.0, &start)?;
    let inputs = (1..=channels.len())
        .map(|k| lib.value_reference("Real", &format!("in{k}")))
        .collect::<Result<_, _>>()?;
    Ok((scope, inputs))
}

/// An example's exit: 0, or 1 after `error: <message>` on standard error.
pub fn exit_code(result: Result<(), String>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            std::process::ExitCode::FAILURE
        }
    }
}
