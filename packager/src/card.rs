//! HwBridge run from this process as an FMI master runs the FMU, for the commissioning's
//! experiments and its acceptance on a card: how a run meets the card ([`CardRun`]: the
//! backend, its start values, each checked by its variable's type and range), the bridge
//! stepped one sample at a time that turns the heater off on every stop ([`Bridge`]), and
//! the operator who sets a fan knob by hand ([`Operator`]).

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use fmu_runtime::{Model, StepOutcome, Values, Variable};
use hw_bridge::emulator::Fault;
use hw_bridge::model::{vr, HwBridgeConfig};
use hw_bridge::HwBridge;
use identification::experiments::SAMPLE_TIME;
use model_description::VariableKind;
use serde_json::{json, Value};

use crate::identified::HEATING_PLANT;

/// How the experiments meet the card: HwBridge's backend (`emulated`, its card and the
/// rig file's physics in this process; or a card it reaches, `socket`, `port` or `comedi`,
/// whose fan the operator sets by hand), HwBridge's real-time pacing (a factor of rig time
/// over wall time; none: as fast as it computes, on the emulated card only), a fault for
/// its emulator to inject (`emulator_fault`, "none" for none), and further start values of
/// HwBridge's for the backend (`base_address`, `comedi_ao_channel`, ...).
#[derive(Debug, Clone)]
pub struct CardRun {
    pub backend: String,
    /// HwBridge's `device`: empty for the backend's usual one.
    pub device: String,
    pub real_time_factor: Option<f64>,
    pub fault: String,
    /// `NAME=VALUE` start values, each of its variable's type.
    pub bridge: Vec<String>,
    /// How near the operator must set the fan to the plan's (V, as the card reads it).
    pub fan_tolerance: f64,
    /// The plan for a fan knob set by hand (each fan voltage held
    /// [`HAND_HOLD`](crate::commission::HAND_HOLD) s at least) on the emulated card too, to
    /// rehearse it (a real card always has it).
    pub hand_plan: bool,
    /// The guardian of a real card that this command's own runs use, when `--bridge` names
    /// none: the one `cargo xtask package` built (not written into the plan, whose master
    /// has HwBridge's own, beside the FMU's library).
    pub guardian: Option<PathBuf>,
}

/// HwBridge's start values the command sets itself, not given by `--bridge`, each with
/// what sets it.
const SET_BY_THE_COMMAND: [(&str, &str); 13] = [
    ("backend", "--backend"),
    ("device", "--device"),
    ("real_time", "the backend"),
    ("real_time_factor", "--real-time-factor"),
    ("sample_time", "the plan (0.1 s)"),
    ("rig_file", "--rig"),
    ("emulator_fault", "--emulator-fault"),
    ("emulator_u_start", "the plan"),
    ("emulator_v_start", "the plan"),
    ("emulator_conversion_delay", "--real-time-factor"),
    (
        "trace_file",
        "nothing: each experiment is a new instance, and a trace file is made once",
    ),
    ("u", "the plan"),
    ("fan_setting", "the plan"),
];

impl CardRun {
    /// Whether the card is HwBridge's emulated one, whose fan knob the command turns.
    pub fn emulated(&self) -> bool {
        self.backend == "emulated"
    }

    /// Whether the plan is the one for a fan knob set by hand.
    pub fn fan_by_hand(&self) -> bool {
        !self.emulated() || self.hand_plan
    }

    /// Refuses, before anything runs, what HwBridge would refuse (a factor outside its
    /// `real_time_factor` range, a fault it does not know, a start value it has not or of
    /// another type) and what a real card cannot do (real time off, an emulator's fault).
    /// On a real card, the guardian is the one `cargo xtask package` built, unless
    /// `--bridge guardian=...` names another.
    pub fn ready(&self, root: &Path) -> Result<CardRun, String> {
        Fault::parse(&self.fault, 15).map_err(|e| format!("--emulator-fault: {e}"))?;
        if let Some(factor) = self.real_time_factor {
            in_range(&bridge_variables(), "real_time_factor", factor)
                .map_err(|e| format!("--real-time-factor: {e}"))?;
        }
        let mut card = self.clone();
        for option in &self.bridge {
            let (name, _) = bridge_start(option)?;
            if let Some((_, by)) = SET_BY_THE_COMMAND.iter().find(|(n, _)| *n == name) {
                return Err(format!(
                    "--bridge {option}: the command sets {name} itself, from {by}"
                ));
            }
        }
        if !(self.fan_tolerance > 0.0 && self.fan_tolerance <= 1.0) {
            return Err(format!(
                "--fan-tolerance {}: the fan's tolerance is more than 0 and at most 1 V",
                self.fan_tolerance
            ));
        }
        if self.emulated() {
            if !self.device.is_empty() {
                return Err(format!("--device {}: the emulated card has no device; --backend socket, port or comedi names one", self.device));
            }
        } else {
            if self.fault != "none" {
                return Err(format!("--emulator-fault {}: only the emulated backend injects faults; a real card has its own", self.fault));
            }
            match self.real_time_factor {
                Some(factor) if factor != 1.0 && self.backend != "socket" => {
                    return Err(format!("--real-time-factor {factor}: a rig on the {} backend runs in its own time (1); only hw-rig-emulator's, on socket, may run faster", self.backend))
                }
                _ => card.real_time_factor = Some(self.real_time_factor.unwrap_or(1.0)),
            }
            if !self.bridge.iter().any(|o| o.starts_with("guardian=")) {
                let guardian = root
                    .join("target/fmu")
                    .join(hw_bridge::guardian::EXECUTABLE);
                if !guardian.is_file() {
                    return Err(format!("the guardian {} is not built: `cargo xtask package` builds it (or name one with --bridge guardian=PATH)", guardian.display()));
                }
                card.guardian = Some(guardian);
            }
        }
        let variables = bridge_variables();
        let mut values = Values::from_starts(&variables);
        set_starts(&variables, &mut values, &card.extra_starts()?)?;
        Ok(card)
    }

    /// HwBridge's start values on a real card: its backend and device in real time (the
    /// factor [`CardRun::ready`] set), the heater off, then `--bridge`'s.
    pub fn card_starts(&self) -> Result<serde_json::Map<String, Value>, String> {
        let mut starts = serde_json::Map::new();
        starts.insert("backend".into(), self.backend.clone().into());
        starts.insert("real_time".into(), true.into());
        starts.insert(
            "real_time_factor".into(),
            self.real_time_factor.unwrap_or(1.0).into(),
        );
        starts.insert("u".into(), 0.0.into());
        if !self.device.is_empty() {
            starts.insert("device".into(), self.device.clone().into());
        }
        if let Some(guardian) = &self.guardian {
            starts.insert("guardian".into(), guardian.display().to_string().into());
        }
        starts.extend(self.extra_starts()?);
        Ok(starts)
    }

    /// The `--bridge` start values, as JSON of each variable's type.
    pub fn extra_starts(&self) -> Result<serde_json::Map<String, Value>, String> {
        let variables = bridge_variables();
        self.bridge
            .iter()
            .map(|option| {
                let (name, text) = bridge_start(option)?;
                let wrong = |kind: &str| {
                    format!(
                        "--bridge {option}: HwBridge's {name} is {kind}, and {text:?} is not one"
                    )
                };
                let value = match &variable(&variables, name)?.scalar.kind {
                    VariableKind::Real(_) => {
                        json!(text.parse::<f64>().map_err(|_| wrong("a Real"))?)
                    }
                    VariableKind::Integer(_) => {
                        json!(parse_integer(text).ok_or_else(|| wrong("an Integer"))?)
                    }
                    VariableKind::Boolean(_) => json!(text
                        .parse::<bool>()
                        .map_err(|_| wrong("a Boolean (true or false)"))?),
                    _ => json!(text),
                };
                Ok((name.to_owned(), value))
            })
            .collect()
    }
}

/// `NAME=VALUE` split.
fn bridge_start(option: &str) -> Result<(&str, &str), String> {
    option
        .split_once('=')
        .ok_or_else(|| format!("--bridge {option}: NAME=VALUE, a start value of HwBridge's"))
}

/// A whole number, decimal or `0x` hexadecimal (a card's base address).
fn parse_integer(text: &str) -> Option<i32> {
    match text.strip_prefix("0x") {
        Some(hex) => i32::from_str_radix(hex, 16).ok(),
        None => text.parse().ok(),
    }
}

fn bridge_config() -> HwBridgeConfig {
    HwBridgeConfig {
        source: String::new(),
        emulated_plant: "heating_plant.json".into(),
    }
}

fn bridge_variables() -> Vec<Variable> {
    HwBridge::variables(&bridge_config())
}

/// `value` for the Real variable `name`, within its declared range (as the FMU's
/// `fmi2SetReal` refuses a parameter outside it); its value reference.
fn in_range(variables: &[Variable], name: &str, value: f64) -> Result<u32, String> {
    let variable = variable(variables, name)?;
    let VariableKind::Real(attributes) = &variable.scalar.kind else {
        return Err(format!("HwBridge's {name} is not a Real"));
    };
    let (min, max) = (
        attributes.min.unwrap_or(f64::NEG_INFINITY),
        attributes.max.unwrap_or(f64::INFINITY),
    );
    if !(value.is_finite() && (min..=max).contains(&value)) {
        return Err(format!(
            "{name} = {value} is outside HwBridge's range [{min}, {max}]"
        ));
    }
    Ok(variable.scalar.value_reference)
}

fn variable<'a>(variables: &'a [Variable], name: &str) -> Result<&'a Variable, String> {
    variables
        .iter()
        .find(|v| v.scalar.name == name)
        .ok_or_else(|| format!("HwBridge has no variable {name}"))
}

/// Sets start values on HwBridge's variables as a master's `fmi2Set*` would, each of its
/// variable's type and a Real within its declared range.
fn set_starts(
    variables: &[Variable],
    values: &mut Values,
    starts: &serde_json::Map<String, Value>,
) -> Result<(), String> {
    for (name, value) in starts {
        let scalar = &variable(variables, name)?.scalar;
        let reference = scalar.value_reference as usize;
        let wrong = || format!("HwBridge's {name} cannot be {value}");
        match (&scalar.kind, value) {
            (VariableKind::Real(_), Value::Number(x)) => {
                let x = x.as_f64().ok_or_else(wrong)?;
                values.reals[in_range(variables, name, x)? as usize] = x;
            }
            (VariableKind::Integer(_), Value::Number(x)) => {
                values.integers[reference] = x
                    .as_i64()
                    .and_then(|x| i32::try_from(x).ok())
                    .ok_or_else(wrong)?
            }
            (VariableKind::Boolean(_), Value::Bool(b)) => values.booleans[reference] = *b,
            (VariableKind::String(_), Value::String(text)) => {
                values.strings[reference] = text.clone()
            }
            _ => return Err(wrong()),
        }
    }
    Ok(())
}

/// Turns the heater off (HwBridge's safe state, as on terminate) and says whether it is:
/// the `heater_on` output afterwards, and any warning the shutdown gave.
fn shut_down(bridge: &mut HwBridge, values: &mut Values) -> Result<(), String> {
    bridge.enter_safe_state();
    bridge.calculate_outputs(values);
    let warnings = bridge.take_warnings();
    if values.boolean(vr::HEATER_ON) || !warnings.is_empty() {
        return Err(format!(
            "the heater may still be on (heater_on = {}): {}",
            values.boolean(vr::HEATER_ON),
            warnings.join("; ")
        ));
    }
    Ok(())
}

/// HwBridge driven in this process as an FMI master drives the FMU: one sample a step.
pub struct Bridge {
    hw_bridge: HwBridge,
    /// Whether the card is HwBridge's emulated one, whose fan knob is `fan_setting`.
    emulated: bool,
    values: Values,
    /// What it runs, for messages: "the experiment", "the acceptance run".
    run: &'static str,
    /// Samples stepped, the operator's waits among them.
    samples: usize,
    /// The sample the run proper began at, after the operator's wait ([`Bridge::begin`]).
    first: usize,
}

impl Bridge {
    /// Sets `starts` (each within its declared range) and initialises: the card opened.
    pub fn start(
        root: &Path,
        run: &'static str,
        starts: &serde_json::Map<String, Value>,
    ) -> Result<Bridge, String> {
        let variables = bridge_variables();
        let mut values = Values::from_starts(&variables);
        set_starts(&variables, &mut values, starts)?;
        let resources = root
            .join(HEATING_PLANT)
            .parent()
            .expect("the plant file is in a folder")
            .to_owned();
        let hw_bridge =
            HwBridge::new(&bridge_config(), &resources).map_err(|e| format!("HwBridge: {e}"))?;
        let mut bridge = Bridge {
            hw_bridge,
            emulated: values.string(vr::BACKEND) == "emulated",
            values,
            run,
            samples: 0,
            first: 0,
        };
        if let Err(e) = bridge.hw_bridge.initialize(0.0, &mut bridge.values) {
            return Err(bridge.stopped("HwBridge", e.to_string()));
        }
        bridge.hw_bridge.calculate_outputs(&mut bridge.values);
        Ok(bridge)
    }

    pub fn real(&self, reference: u32) -> f64 {
        self.values.real(reference)
    }

    /// The run proper begins here: samples are counted from this one in messages.
    pub fn begin(&mut self) {
        self.first = self.samples;
    }

    /// Turns the heater off and says so: who stopped the run, at which of its samples, why,
    /// and whether the heater is off.
    pub fn stopped(&mut self, who: &str, reason: String) -> String {
        let heater = match shut_down(&mut self.hw_bridge, &mut self.values) {
            Ok(()) => "with the heater turned off".to_owned(),
            Err(e) => format!("and {e}"),
        };
        let k = self.samples - self.first;
        format!(
            "{who} stopped {} at sample {k} ({:.1} s), {heater}: {reason}",
            self.run,
            k as f64 * SAMPLE_TIME
        )
    }

    /// One sample with the heater at `heater` and the emulated fan knob at `fan` (a real
    /// card's fan is the operator's, and its `fan_setting` is left alone).
    pub fn step(&mut self, heater: f64, fan: f64) -> Result<(), String> {
        self.values.reals[vr::U as usize] = heater;
        if self.emulated {
            self.values.reals[vr::FAN_SETTING as usize] = fan;
        }
        let time = self.samples as f64 * SAMPLE_TIME;
        let outcome = self.hw_bridge.do_step(time, SAMPLE_TIME, &mut self.values);
        for warning in self.hw_bridge.take_warnings() {
            eprintln!("HwBridge: {warning}");
        }
        match outcome {
            Ok(StepOutcome::Continue) => {
                self.hw_bridge.calculate_outputs(&mut self.values);
                self.samples += 1;
                Ok(())
            }
            Ok(StepOutcome::Terminate(reason)) => Err(self.stopped("HwBridge", reason)),
            Err(e) => Err(self.stopped("HwBridge", e.to_string())),
        }
    }

    /// Turns the heater off at the experiment's end.
    pub fn finish(mut self) -> Result<(), String> {
        shut_down(&mut self.hw_bridge, &mut self.values)
            .map_err(|e| format!("HwBridge, at the experiment's end: {e}"))
    }
}

/// The operator of a real rig, who sets the fan knob by hand (as in the paper) and answers
/// on standard input: each line read is an Enter pressed.
pub struct Operator {
    answers: mpsc::Receiver<()>,
    tolerance: f64,
}

impl Operator {
    pub fn on_standard_input(tolerance: f64) -> Result<Operator, String> {
        let (answer, answers) = mpsc::channel();
        std::thread::Builder::new()
            .name("the operator's answers".to_owned())
            .spawn(move || {
                for line in std::io::stdin().lines() {
                    if line.is_err() || answer.send(()).is_err() {
                        break;
                    }
                }
            })
            .map_err(|e| format!("cannot read standard input: {e}"))?;
        Ok(Operator { answers, tolerance })
    }

    /// Asks for the fan at `target` with the heater off, showing the fan voltage the card
    /// reads as it moves, and returns once the operator has answered with it within the
    /// tolerance. Standard input closed ends the experiment with the heater off.
    pub fn set_fan(
        &self,
        bridge: &mut Bridge,
        target: f64,
        say: &dyn Fn(String),
    ) -> Result<(), String> {
        let tolerance = self.tolerance;
        // An Enter pressed before the question is not its answer.
        while self.answers.try_recv().is_ok() {}
        say(format!("set the fan knob to {target:.2} V, then press Enter (the heater is off until then); the card reads v = {:.2} V", bridge.real(vr::V)));
        let mut shown = (bridge.real(vr::V), Instant::now());
        loop {
            bridge.step(0.0, target)?;
            let v = bridge.real(vr::V);
            if (v - shown.0).abs() >= 0.05 || shown.1.elapsed() >= Duration::from_secs(10) {
                say(format!("  the card reads v = {v:.2} V"));
                shown = (v, Instant::now());
            }
            match self.answers.try_recv() {
                Ok(()) if (v - target).abs() <= tolerance => return Ok(()),
                Ok(()) => say(format!("v = {v:.2} V is not within {tolerance} V of {target:.2} V: turn the knob, then press Enter again")),
                Err(mpsc::TryRecvError::Empty) => {}
                Err(mpsc::TryRecvError::Disconnected) => {
                    return Err(bridge.stopped("the command", format!("standard input closed while the operator was to set the fan knob to {target:.2} V (the card reads {v:.2} V)")))
                }
            }
        }
    }
}
