//! `cargo xtask commission`: models and controllers for one rig rather than the factory's
//! plant. The paper's identification experiments run on the rig, the pipeline identifies
//! its multiple model, the controllers are designed on that model as `cargo xtask package`
//! designs the factory's, and `NarmaxPlant`, `PidController`, `MultipleModelController` and
//! `MpcController` are packaged with those sets into the out folder. An acceptance run of
//! the judge on the rig then measures the commissioned set and the factory set side by side
//! against the rig's own minimum-time bound and a SIMC PI from the rig's own step test, and
//! `report.md` says what was found and whether the targets were met.
//!
//! The rig is the emulated one (`--rig`, the physics of another heater in a rig file): its
//! experiments run through HwBridge, driven in this process as a master drives the FMU, on
//! its emulated card (the PCL-818HG's register map, its A/D and D/A steps) with the rig
//! behind it and the rig's sensor noise, every safety path of the FMU on; at real time
//! off, or paced by `--real-time-factor`. A fault stops the experiment with the heater off
//! and the completed logs kept. The plan is written first (`out/plan`), so that another
//! master runs the same experiments (`--write-plan` stops there; `examples/commission.py`
//! runs it with fmpy), and `--from-logs` identifies from their logs, or from the six that
//! `cargo xtask identify` reads. On a card whose fan is set by hand (`--backend socket`,
//! `port` or `comedi`, in real time) the plan is the one for a hand (each fan voltage held
//! a minute at least, [`held_for_a_hand`]), and the operator is asked for each experiment's
//! fan on standard input, with the heater off and the card's reading shown, and told when
//! the plan moves it; the judge's runs on the rig file's physics are then the prediction, and
//! the acceptance runs the commissioned controllers on the card ([`crate::card_acceptance`]).

use std::path::{Path, PathBuf};
use std::process::Command;

use hw_bridge::model::vr;
use identification::experiments::SAMPLE_TIME;
use identification::pipeline::{identify, Experiments, Identification, Planned, Setting};
use identification::Experiment;
use indicatif::{ProgressBar, ProgressStyle};
use serde_json::{json, Value};
use thermal_physics::PlantParameters;

use crate::card::{Bridge, CardRun, Operator};
use crate::card_acceptance;
use crate::identified::{read_plant, Design, HEATING_PLANT};
use crate::package::{package_these, Targets};

/// What commissioning packages: the rig's multiple model and the three controllers designed
/// on it, and the heating plant (the factory's; the acceptance run gives it the rig's physics).
pub const PACKAGES: [&str; 5] = [
    "heating-plant-fmu",
    "narmax-plant-fmu",
    "pid-controller-fmu",
    "multiple-model-controller-fmu",
    "mpc-controller-fmu",
];

/// The logs `--from-logs` reads where the whole plan's are not there (as `cargo xtask
/// identify` reads them), by file name: the full-range estimation and validation
/// experiments, and one per regime.
pub const LOGS: [&str; 6] = [
    "estimation.csv",
    "validation.csv",
    "regime1.csv",
    "regime2.csv",
    "regime3.csv",
    "regime4.csv",
];

/// The commissioned multiple model's validation NRMSE may be at most this share of the
/// commissioned single model's (issue 20).
pub const NRMSE_RATIO: f64 = 0.5;

/// One commissioning.
pub struct Commission {
    /// The rig file (its physics, for the emulated rig and the acceptance run).
    pub rig: PathBuf,
    pub out: PathBuf,
    /// The factory set, measured beside the commissioned one.
    pub factory: PathBuf,
    /// Identify from these logs instead of running the experiments.
    pub from_logs: Option<PathBuf>,
    /// Write the plan into `out/plan` for another master to run, and stop.
    pub write_plan: bool,
    /// Design on this multiple model (a NARMAX parameter file identified elsewhere) instead
    /// of identifying one.
    pub from_model: Option<PathBuf>,
    /// The platforms the FMUs are packaged for.
    pub targets: Targets,
    /// How the experiments meet HwBridge's card.
    pub card: CardRun,
    /// Samples of each experiment of the plan (the paper's 10,000; the shaped validations
    /// take [`SHAPED_SHARE`] of it).
    pub samples: usize,
}

/// The shaped validations' length, as a share of the other experiments' (the paper's
/// setting: 6,000 of 10,000).
pub const SHAPED_SHARE: f64 = 0.6;

/// A NARMAX parameter file, read within the runtime's bound and parsed as the FMU parses it.
fn read_narmax(path: &Path) -> Result<thermo_models::narmax_plant::NarmaxConfig, String> {
    let text = files::read_text(path, fmu_runtime::PARAMETER_FILE_LIMIT)
        .map_err(|e| format!("--from-model {}: {e}", path.display()))?;
    fmu_runtime::parse_config::<thermo_models::NarmaxPlant>(&text, &path.display().to_string())
        .map_err(|e| format!("--from-model {e}"))
}

fn read_log(folder: &Path, name: &str) -> Result<Experiment, String> {
    crate::identify::read_log(&folder.join(name)).map_err(|e| format!("--from-logs: {e}"))
}

/// HwBridge's start values for one experiment, by name, as this command sets them and the
/// written plan gives them to another master (but `rig_file`, the experiment's own file):
/// on the emulated card, the rig at rest under the first inputs and the fan knob at the
/// first fan voltage, paced as `card` says (nothing that waits for the wall clock, real
/// time off, needs the conversions to either); on a real card, its backend and device in
/// real time, the heater off until the operator has set the fan. Then `--bridge`'s.
fn start_values(
    card: &CardRun,
    planned: &Planned,
) -> Result<serde_json::Map<String, Value>, String> {
    if !card.emulated() {
        return card.card_starts();
    }
    let (u, v) = (planned.inputs.0[0], planned.inputs.1[0]);
    let mut starts = json!({"backend": "emulated", "emulator_fault": card.fault, "real_time": card.real_time_factor.is_some(),
                            "emulator_u_start": u, "emulator_v_start": v, "u": u, "fan_setting": v});
    match card.real_time_factor {
        Some(factor) => starts["real_time_factor"] = factor.into(),
        None => starts["emulator_conversion_delay"] = 0.0.into(),
    }
    let Value::Object(mut starts) = starts else {
        unreachable!("a JSON object")
    };
    starts.extend(card.extra_starts()?);
    Ok(starts)
}

/// The rig file of one experiment's physics, with its noise seed: the keys HwBridge's
/// `rig_file` reads.
fn rig_file(plant: &PlantParameters) -> String {
    let mut keys: serde_json::Map<String, serde_json::Value> = thermal_physics::QUANTITIES
        .iter()
        .zip(plant.to_values())
        .map(|((name, _, _), value)| ((*name).to_owned(), value.into()))
        .collect();
    keys.insert("seed".to_owned(), plant.seed.into());
    serde_json::Value::Object(keys).to_string()
}

/// One experiment through HwBridge (each start value within its declared range, one sample
/// a step) with every safety path of the FMU on: over-temperature, an implausible sensor,
/// the watchdog, the overrun limit with real time on. On the emulated card (the
/// PCL-818HG's register map, its A/D and D/A steps) the rig (`rig_file`, the experiment's
/// physics and noise seed) is at rest under the first inputs and the fan knob follows each
/// sample's `v` (`fan_setting`). On a real card the operator first sets the fan to the
/// first `v` with the heater off, and is told each time the plan moves it; the log holds
/// the fan the card read. The log holds what the card read, the heater voltage the D/A
/// held (`u_applied`, the code written, in volts: the identification sees the card's
/// steps), and each sample's lateness. On any stop the heater is turned off, and the error
/// names the sample, HwBridge's reason, and whether the heater is off.
fn through_hw_bridge(
    root: &Path,
    card: &CardRun,
    planned: &Planned,
    rig_file: &Path,
    operator: Option<&Operator>,
    say: &dyn Fn(String),
) -> Result<(Experiment, Vec<f64>), String> {
    let mut starts = start_values(card, planned)?;
    if card.emulated() {
        starts.insert("rig_file".to_owned(), rig_file.display().to_string().into());
    }
    let mut bridge = Bridge::start(root, "the experiment", &starts)?;
    let (u, v) = &planned.inputs;
    if let Some(operator) = operator {
        operator.set_fan(&mut bridge, v[0], say)?;
        bridge.begin();
    }
    let n = u.len();
    let (mut ys, mut vs, mut us, mut lateness) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for (k, (&heater, &fan)) in u.iter().zip(v).enumerate() {
        if operator.is_some() && k > 0 && fan != v[k - 1] {
            say(format!("turn the fan knob to {fan:.2} V now"));
        }
        ys.push(bridge.real(vr::Y));
        vs.push(bridge.real(vr::V));
        bridge.step(heater, fan)?;
        us.push(bridge.real(vr::U_APPLIED));
        lateness.push(bridge.real(vr::LATENESS));
    }
    bridge.finish()?;
    let time = (0..n).map(|k| k as f64 * SAMPLE_TIME).collect();
    let data = Experiment {
        time,
        u: us,
        v: vs,
        y: ys,
    };
    Ok((data, lateness))
}

/// A log: the experiment's `time,u,v,y` and each sample's `lateness` (s, wall clock).
fn log_text(data: &Experiment, lateness: &[f64]) -> String {
    let late = std::iter::once("lateness".to_owned()).chain(lateness.iter().map(f64::to_string));
    data.to_csv()
        .lines()
        .zip(late)
        .map(|(row, late)| format!("{row},{late}\n"))
        .collect()
}

/// The file names of a planned experiment: its inputs, its rig file and its log.
fn inputs_file(planned: &Planned) -> String {
    format!("{}.inputs.csv", planned.role.name())
}

fn rig_file_name(planned: &Planned) -> String {
    format!("{}.rig.json", planned.role.name())
}

fn log_file(planned: &Planned) -> String {
    format!("{}.csv", planned.role.name())
}

/// A fan knob set by hand moves at most once in this long (s).
pub const HAND_HOLD: f64 = 60.0;

/// The plan's fan for a knob set by hand: each level held at least `hold` samples. A move
/// the plan makes sooner waits until then, and goes straight to the level the plan has
/// reached by that time; the heater's excitation is the plan's.
fn held_for_a_hand(v: &[f64], hold: usize) -> Vec<f64> {
    let mut held = Vec::with_capacity(v.len());
    let (mut level, mut since) = (v.first().copied().unwrap_or_default(), 0);
    for &planned in v {
        if planned != level && since >= hold {
            (level, since) = (planned, 0);
        }
        held.push(level);
        since += 1;
    }
    held
}

/// Writes the plan into `folder` for any master to run, each file whole or not at all:
/// `plan.json` (each experiment's name, samples, inputs file, rig file and HwBridge start
/// values, and the log it is to write), `<name>.inputs.csv` (`time,u,v`) and
/// `<name>.rig.json` (the rig's physics with the experiment's noise seed, HwBridge's
/// `rig_file`). Returns the plan.
fn write_plan(card: &CardRun, setting: &Setting, folder: &Path) -> Result<Vec<Planned>, String> {
    let card = &CardRun {
        guardian: None,
        ..card.clone()
    };
    std::fs::create_dir_all(folder).map_err(|e| format!("{}: {e}", folder.display()))?;
    let write = |name: &str, text: &str| {
        files::replace_atomically(&folder.join(name), text.as_bytes())
            .map_err(|e| format!("{}: {e}", folder.join(name).display()))
    };
    let mut plan = Experiments::plan(setting);
    if card.fan_by_hand() {
        let hold = (HAND_HOLD / SAMPLE_TIME).round() as usize;
        for planned in &mut plan {
            planned.inputs.1 = held_for_a_hand(&planned.inputs.1, hold);
        }
    }
    let mut entries = Vec::new();
    for planned in &plan {
        let (u, v) = &planned.inputs;
        let rows: String = u
            .iter()
            .zip(v)
            .enumerate()
            .map(|(k, (u, v))| format!("{},{u},{v}\n", k as f64 * SAMPLE_TIME))
            .collect();
        write(&inputs_file(planned), &format!("time,u,v\n{rows}"))?;
        write(&rig_file_name(planned), &rig_file(&planned.plant))?;
        entries.push(json!({"name": planned.role.name(), "samples": u.len(), "inputs": inputs_file(planned), "rig_file": rig_file_name(planned),
                            "log": log_file(planned), "start_values": start_values(card, planned)?}));
    }
    let text =
        serde_json::to_string_pretty(&json!({"sample_time": SAMPLE_TIME, "experiments": entries}))
            .map_err(|e| e.to_string())?;
    write("plan.json", &text)?;
    Ok(plan)
}

/// Runs the plan through HwBridge: writes it into `out/plan` and prints it and its rig time
/// first, shows the progress, and keeps each experiment's log in `logs` as it completes
/// (written whole or not at all). A log already there with the experiment's length is read
/// instead of run again, so an interrupted commissioning resumes at the first experiment
/// not completed, and gives the same files.
fn run_the_plan(
    root: &Path,
    card: &CardRun,
    operator: Option<&Operator>,
    setting: &Setting,
    out: &Path,
    logs: &Path,
) -> Result<Experiments, String> {
    let folder = out.join("plan");
    let plan = write_plan(card, setting, &folder)?;
    std::fs::create_dir_all(logs).map_err(|e| format!("{}: {e}", logs.display()))?;
    logs_of_this_card(card, logs)?;
    let (count, samples) = (
        plan.len(),
        plan.iter().map(|p| p.inputs.0.len()).sum::<usize>(),
    );
    let hours = samples as f64 * SAMPLE_TIME / 3600.0;
    let pace = match card.real_time_factor {
        Some(factor) => format!("here at {factor} times real time"),
        None => "here at real time off".to_owned(),
    };
    println!("plan: {count} experiments, {samples} samples: {hours:.1} h of rig time on a real rig ({pace}, HwBridge's {} backend); logs in {}", card.backend, logs.display());
    let bar = ProgressBar::new(samples as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} samples, {msg}")
            .map_err(|e| e.to_string())?,
    );
    let left = |done: u64| {
        format!(
            "{:.1} h of rig time left",
            (samples as u64 - done) as f64 * SAMPLE_TIME / 3600.0
        )
    };
    let say = |text: String| bar.suspend(|| println!("{text}"));
    let mut started = 0;
    let experiments = Experiments::run_plan(&plan, |planned| {
        let path = logs.join(log_file(planned));
        let length = planned.inputs.0.len();
        started += 1;
        let data = match Experiment::read_csv(&path) {
            Ok(done) if done.len() == length => done,
            _ => {
                if operator.is_some() {
                    say(format!(
                        "experiment {started} of {count} ({}, {length} samples)",
                        planned.role.name()
                    ));
                }
                let run = through_hw_bridge(
                    root,
                    card,
                    planned,
                    &folder.join(rig_file_name(planned)),
                    operator,
                    &say,
                );
                let (data, lateness) = run.map_err(|e| {
                    format!("experiment {started} of {count} ({}): {e}\nThe logs of the experiments completed are kept in {}: the same command again resumes at this one.", planned.role.name(), logs.display())
                })?;
                files::replace_atomically(&path, log_text(&data, &lateness).as_bytes())
                    .map_err(|e| format!("{}: {e}", path.display()))?;
                data
            }
        };
        bar.inc(length as u64);
        bar.set_message(left(bar.position()));
        Ok::<_, String>(data)
    });
    bar.finish_and_clear();
    experiments
}

/// Refuses to resume, on one card, logs made on another (a rehearsal's on the emulator are
/// not the rig's): `logs/card.json` names the backend and the device the logs there came
/// from, written when the first run into the folder starts.
fn logs_of_this_card(card: &CardRun, logs: &Path) -> Result<(), String> {
    let manifest = logs.join("card.json");
    let this = json!({"backend": card.backend, "device": card.device});
    match std::fs::read_to_string(&manifest) {
        Ok(text) if serde_json::from_str::<Value>(&text).ok().as_ref() == Some(&this) => Ok(()),
        Ok(text) => Err(format!(
            "{}: the logs there came from the card {}, and this run is on {this}: they are not this rig's (another --out keeps both)",
            logs.display(),
            text.trim()
        )),
        Err(_) => files::replace_atomically(&manifest, this.to_string().as_bytes())
            .map_err(|e| format!("{}: {e}", manifest.display())),
    }
}

/// The experiments from logs: the whole plan's, as this command or `examples/commission.py`
/// writes them (`<name>.csv`, each of its experiment's length), which give what running
/// the plan here gives; else the six of [`LOGS`].
fn from_logs(setting: &Setting, folder: &Path) -> Result<Experiments, String> {
    let plan = Experiments::plan(setting);
    let missing: Vec<String> = plan
        .iter()
        .map(log_file)
        .filter(|name| !folder.join(name).is_file())
        .collect();
    if missing.is_empty() {
        println!(
            "--from-logs {}: the whole plan's {} logs",
            folder.display(),
            plan.len()
        );
        return Experiments::run_plan(&plan, |planned| {
            let log = read_log(folder, &log_file(planned))?;
            match log.len() == planned.inputs.0.len() {
                true => Ok(log),
                false => Err(format!(
                    "--from-logs: {}: {} samples, where the plan's experiment has {}",
                    folder.join(log_file(planned)).display(),
                    log.len(),
                    planned.inputs.0.len()
                )),
            }
        });
    }
    println!(
        "--from-logs {}: {} of the plan's {} logs are not there ({}...): identifying from {} alone",
        folder.display(),
        missing.len(),
        plan.len(),
        missing
            .iter()
            .take(3)
            .cloned()
            .collect::<Vec<_>>()
            .join(", "),
        LOGS.join(", ")
    );
    let logs = LOGS
        .iter()
        .map(|name| read_log(folder, name))
        .collect::<Result<Vec<_>, _>>()?;
    let mut logs = logs.into_iter();
    let (estimation, validation) = (
        logs.next().expect("six logs"),
        logs.next().expect("six logs"),
    );
    Ok(Experiments::from_logs(
        estimation,
        validation,
        logs.collect(),
    ))
}

/// The rig's parameters as the judge's `--rig NAME=VALUE` arguments: each that differs
/// from the factory plant's, but the sensor noise, which the judge adds itself to its noisy
/// condition (on the plant's output its nominal condition would settle nowhere).
fn rig_arguments(rig: &PlantParameters, factory: &PlantParameters) -> Vec<String> {
    thermal_physics::QUANTITIES
        .iter()
        .zip(rig.to_values().into_iter().zip(factory.to_values()))
        .filter(|((name, _, _), (a, b))| a != b && *name != "noise_std")
        .flat_map(|((name, _, _), (value, _))| ["--rig".to_owned(), format!("{name}={value}")])
        .collect()
}

/// Runs the judge (`examples/closed_loop`) on the rig with the FMUs of `dist`, into `out`.
fn judge(
    root: &Path,
    dist: &Path,
    out: &Path,
    rig: &[String],
) -> Result<serde_json::Value, String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
    let status = Command::new(cargo)
        .current_dir(root)
        .args([
            "run",
            "--release",
            "--quiet",
            "-p",
            "closed-loop",
            "--bin",
            "judge",
            "--",
        ])
        .arg("--dist")
        .arg(dist)
        .arg("--out")
        .arg(out)
        .args(rig)
        .status()
        .map_err(|e| format!("cannot run the judge: {e}"))?;
    if !status.success() {
        return Err(format!("the judge on {} failed ({status})", dist.display()));
    }
    let path = out.join("judge.json");
    let text = std::fs::read_to_string(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
}

/// The nominal rows of a judge's report, by controller.
pub fn nominal<'a>(
    report: &'a serde_json::Value,
    controller: &str,
) -> Option<&'a Vec<serde_json::Value>> {
    report["rows"]
        .as_array()?
        .iter()
        .find(|r| r["controller"] == controller && r["condition"] == "nominal")?["windows"]
        .as_array()
}

/// The control issue's nominal targets for the multiple model and the MPC on the judge's
/// report: each miss, named.
pub fn misses(report: &serde_json::Value) -> Vec<String> {
    let Some(bounds) = report["bounds"].as_array() else {
        return vec!["the judge's report has no bounds".to_owned()];
    };
    // The tighter of bang-then-hold and the linear program's minimum, as the judge's table.
    let settling: Vec<f64> = bounds
        .iter()
        .map(|b| {
            [&b[2], &b[3]]
                .iter()
                .filter_map(|m| m["settling_time"].as_f64())
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    let least: Vec<f64> = bounds
        .iter()
        .map(|b| b[4].as_f64().unwrap_or(f64::NAN))
        .collect();
    // A step settled near the bound moves the heater to its limit and back as the
    // bang-then-hold input does: where SIMC moves it less, that is the floor, with the 3 %
    // the IAE's floor allows.
    let Some(bang_variations) = report["bang_variations"].as_array() else {
        return vec!["the judge's report has no bang_variations".to_owned()];
    };
    let bang_variation: Vec<f64> = bang_variations
        .iter()
        .map(|b| b.as_f64().unwrap_or(f64::NAN))
        .collect();
    let (Some(simc), Some(multiple), Some(mpc)) = (
        nominal(report, "SIMC PI"),
        nominal(report, "multiple model (shipped)"),
        nominal(report, "MPC (shipped)"),
    ) else {
        return vec!["the judge's report lacks a controller".to_owned()];
    };
    if [simc, multiple, mpc]
        .iter()
        .any(|rows| rows.len() != bounds.len())
        || bang_variation.len() != bounds.len()
    {
        return vec![format!("the judge's report has not one window and one bang-then-hold variation per step ({} steps)", bounds.len())];
    }
    // A measure the judge could not take (a step that never settled is NaN, null in JSON)
    // fails every comparison below, as infinity.
    let measured = |x: Option<f64>| x.filter(|x| x.is_finite()).unwrap_or(f64::INFINITY);
    let number = |w: &serde_json::Value, key: &str| measured(w["step"][key].as_f64());
    let variation = |w: &serde_json::Value| measured(w["variation"].as_f64());
    let mut missed = Vec::new();
    let ratios = |windows: &[serde_json::Value]| -> Vec<f64> {
        windows
            .iter()
            .zip(&settling)
            .map(|(w, b)| number(w, "settling_time") / b)
            .collect()
    };
    for (k, (((m, s), floor), bang)) in multiple
        .iter()
        .zip(simc)
        .zip(&least)
        .zip(&bang_variation)
        .enumerate()
    {
        let step = k + 1;
        if number(m, "overshoot_percent") > 2.0 {
            missed.push(format!(
                "multiple model, step {step}: overshoot {:.1} % (target at most 2 %)",
                number(m, "overshoot_percent")
            ));
        }
        let allowed = (0.85 * number(s, "iae")).max(1.03 * floor);
        if number(m, "iae") > allowed {
            missed.push(format!("multiple model, step {step}: IAE {:.3} V s (target at most {allowed:.3}: 0.85 of SIMC's, or 1.03 of the least any input allows)", number(m, "iae")));
        }
        let allowed = (1.2 * variation(s)).max(1.03 * bang);
        if variation(m) > allowed {
            missed.push(format!("multiple model, step {step}: total variation {:.2} V (target at most {allowed:.2}: 1.2 of SIMC's {:.2}, or 1.03 of the bang-then-hold input's {bang:.2})", variation(m), variation(s)));
        }
    }
    let mean = |x: &[f64]| x.iter().sum::<f64>() / x.len() as f64;
    let multiple_ratios = ratios(multiple);
    if mean(&multiple_ratios) > 1.25 {
        missed.push(format!(
            "multiple model: settling {:.2} times the bound on average (target at most 1.25)",
            mean(&multiple_ratios)
        ));
    }
    let mpc_ratios = ratios(mpc);
    let worst = mpc_ratios.iter().copied().fold(0.0, f64::max);
    if mean(&mpc_ratios) > 1.5 || worst > 2.0 {
        missed.push(format!("MPC: settling {:.2} times the bound on average, {worst:.2} at worst (targets 1.5 and 2)", mean(&mpc_ratios)));
    }
    for (k, ((m, s), bang)) in mpc.iter().zip(simc).zip(&bang_variation).enumerate() {
        if number(m, "overshoot_percent") > 2.0
            || variation(m) > (1.5 * variation(s)).max(1.03 * bang)
        {
            missed.push(format!(
                "MPC, step {}: overshoot {:.1} %, total variation {:.2} V (targets 2 % and 1.5 of SIMC's {:.2}, or 1.03 of the bang-then-hold input's {bang:.2})",
                k + 1,
                number(m, "overshoot_percent"),
                variation(m),
                variation(s)
            ));
        }
    }
    missed
}

fn identification_summary(found: &Identification) -> String {
    format!(
        "| model | validation NRMSE |\n|---|---|\n| single ARMAX (least squares) | {:.4} |\n| single ARMAX (refined) | {:.4} |\n| multiple model (local learning) | {:.4} |\n| multiple model (shipped in NarmaxPlant.fmu) | {:.4} |\n",
        found.single_errors.nrmse, found.refined_single_errors.nrmse, found.local_learning_errors.nrmse, found.multiple_errors.nrmse
    )
}

/// Runs the commissioning; `Err` says what failed or what was missed and what to try.
pub fn run(root: &Path, job: &Commission) -> Result<(), String> {
    let card = job.card.ready(root)?;
    // The operator of a card whose fan is set by hand, asked before each experiment and
    // before each controller's run on the card.
    let operator = match card.emulated() || job.write_plan {
        true => None,
        false => Some(Operator::on_standard_input(card.fan_tolerance)?),
    };
    crate::identify::output_folder(&job.out)?;
    let factory = read_plant(&root.join(HEATING_PLANT))?;
    let rig = hw_bridge::emulator::read_rig(&job.rig, &factory)?;
    let mut setting = Setting::paper(rig.clone());
    if rig.noise_std > 0.0 {
        setting.plant.noise_std = rig.noise_std;
    }
    setting.samples = job.samples;
    setting.shape_samples = (SHAPED_SHARE * job.samples as f64).round() as usize;
    println!(
        "commissioning the rig of {} into {}",
        job.rig.display(),
        job.out.display()
    );
    let arguments = rig_arguments(&rig, &factory);
    let changes: Vec<&str> = arguments
        .iter()
        .skip(1)
        .step_by(2)
        .map(String::as_str)
        .collect();
    let described = changes.join(" ");
    if job.write_plan {
        let plan = write_plan(&card, &setting, &job.out.join("plan"))?;
        println!(
            "the plan of {} experiments, {} samples, is in {}: run it with examples/commission.py --plan {2}, then this command with --from-logs on its logs",
            plan.len(),
            plan.iter().map(|p| p.inputs.0.len()).sum::<usize>(),
            job.out.join("plan").display()
        );
        return Ok(());
    }
    let (design, found) = match &job.from_model {
        Some(path) => (
            Design::from_model(
                read_narmax(path)?,
                &format!(
                    "{} (given to `cargo xtask commission` for the rig of {})",
                    path.display(),
                    job.rig.display()
                ),
            )?,
            None,
        ),
        None => {
            let data = match &job.from_logs {
                Some(folder) => from_logs(&setting, folder)?,
                None => run_the_plan(
                    root,
                    &card,
                    operator.as_ref(),
                    &setting,
                    &job.out,
                    &job.out.join("logs"),
                )?,
            };
            println!(
                "identifying ({} estimation samples, {} validation samples, {} regimes)",
                data.estimation.len(),
                data.validation.len(),
                data.regimes.len()
            );
            let found =
                identify(&setting, &data).map_err(|e| format!("the identification failed: {e}"))?;
            let folder = job.out.join("identification");
            std::fs::create_dir_all(&folder).map_err(|e| format!("{}: {e}", folder.display()))?;
            crate::identify::write_report(&folder, &data, &found, None)?;
            let origin = format!(
                "the rig of {} by `cargo xtask commission` ({described}, sensor noise {} V)",
                job.rig.display(),
                setting.plant.noise_std
            );
            (
                Design::identified(&found, &data.regimes, &origin, root)?,
                Some(found),
            )
        }
    };
    package_these(root, &job.out, &PACKAGES, &design, job.targets).map_err(|e| e.to_string())?;
    let on_the_card = match card.emulated() {
        true => String::new(),
        false => format!(
            "The card is HwBridge's {} backend's. The judge's runs below are in simulation on the physics of {}: the prediction, \
             set beside the acceptance on the card itself (the last section).\n\n",
            card.backend,
            job.rig.display(),
        ),
    };
    print!("{on_the_card}");
    println!(
        "acceptance: the judge on the rig, the commissioned set, then the factory set of {}",
        job.factory.display()
    );
    let commissioned = judge(root, &job.out, &job.out.join("acceptance"), &arguments)?;
    judge(root, &job.factory, &job.out.join("factory"), &arguments)?;
    let mut missed = misses(&commissioned);
    let card_section = match &operator {
        None => String::new(),
        Some(operator) => {
            // On a card the simulation on the rig file is the prediction: its misses are
            // reported, and the card's own measures are judged.
            let predicted: String = missed.drain(..).map(|m| format!("- {m}\n")).collect();
            let predicted = match predicted.is_empty() {
                true => String::new(),
                false => format!("Predicted in simulation on the rig file, not counted on a card:\n\n{predicted}\n"),
            };
            // The card's setpoints from the identified model: a rig file far from the card
            // could put the judge's highest beyond the card's heater.
            let range = design.rest_range(design::judge::FAN)?;
            let scenario = design::judge::scenario(range, design::judge::FAN, SAMPLE_TIME);
            let say = |text: String| println!("{text}");
            let measured = match card_acceptance::on_the_card(
                root, &card, &job.out, &scenario, operator, &say,
            ) {
                Ok(runs) => {
                    missed.extend(card_acceptance::misses(&runs));
                    card_acceptance::markdown(&runs, &commissioned, range)
                }
                Err(e) => {
                    missed.push(format!("the acceptance on the card did not complete: {e}"));
                    format!("It did not complete: {e}\n")
                }
            };
            format!("## Acceptance on the card\n\n{predicted}{measured}\n")
        }
    };
    let identification = match &found {
        Some(found) => {
            let ratio = found.multiple_errors.nrmse / found.refined_single_errors.nrmse;
            if ratio > NRMSE_RATIO {
                missed.insert(0, format!("validation NRMSE of the multiple model {ratio:.2} times the single model's (target at most {NRMSE_RATIO})"));
            }
            format!(
                "{}\nThe multiple model's NRMSE is {ratio:.2} times the refined single model's. The identification's own report, with every candidate, is \
                 [identification/report.md](identification/report.md).\n\n\
                 ![the estimation experiment](identification/fig3_identification_data.png)\n\n\
                 ![validation: the models run free on the validation experiment's inputs](identification/fig8_validation.png)\n\n\
                 ![the validity functions of local learning](identification/fig5_validity_functions.png)\n",
                identification_summary(found)
            )
        }
        None => format!("None here: the multiple model is {}.\n", design.origin),
    };
    let table = |folder: &str| {
        std::fs::read_to_string(job.out.join(folder).join("table.md")).unwrap_or_default()
    };
    let verdict = if missed.is_empty() {
        "Every target is met.".to_owned()
    } else {
        format!(
            "Missed:\n\n{}",
            missed
                .iter()
                .map(|m| format!("- {m}\n"))
                .collect::<String>()
        )
    };
    let report = format!(
        "# Commissioning of the rig of {}\n\nRig parameters that differ from the factory plant: {}.\n\n{on_the_card}## Identification\n\n{identification}\n## Acceptance on the rig: the commissioned set\n\nThe judge's rows say \"shipped\" for the FMUs of the folder it judges: here this folder's.\n\n![steps](acceptance/steps.png)\n\n{}\n## The factory set on the same rig\n\n![steps](factory/steps.png)\n\n{}\n{card_section}## Verdict\n\n{verdict}\n",
        job.rig.display(),
        changes.join(", "),
        table("acceptance"),
        table("factory"),
    );
    files::replace_atomically(&job.out.join("report.md"), report.as_bytes())
        .map_err(|e| format!("report.md: {e}"))?;
    println!("written to {}", job.out.join("report.md").display());
    if missed.is_empty() {
        Ok(())
    } else {
        Err(format!(
            "{verdict}\nWhat to try: longer experiments (more data for the identification), or a rig file closer to the rig; the report is {}",
            job.out.join("report.md").display()
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn window(settling: f64, overshoot: f64, iae: f64, variation: f64) -> serde_json::Value {
        json!({"step": {"settling_time": settling, "overshoot_percent": overshoot, "iae": iae}, "variation": variation})
    }

    fn report_with(
        multiple: Vec<serde_json::Value>,
        mpc: Vec<serde_json::Value>,
        bang_variations: [f64; 2],
    ) -> serde_json::Value {
        // Two steps, each with a bound of 10 s (bang-then-hold 11 s) and a least IAE of 5 V s;
        // SIMC's IAE 10 V s and total variation 2 V on both.
        let bound = json!([1.0, 2.0, {"settling_time": 11.0}, {"settling_time": 10.0}, 5.0]);
        let simc = vec![window(40.0, 0.0, 10.0, 2.0); 2];
        let row = |controller: &str, windows| json!({"controller": controller, "condition": "nominal", "windows": windows});
        json!({"bounds": [bound.clone(), bound], "bang_variations": bang_variations, "rows": [row("SIMC PI", simc), row("multiple model (shipped)", multiple), row("MPC (shipped)", mpc)]})
    }

    /// Bang-then-hold inputs that move the heater less than 1.2 of SIMC's 2 V.
    fn report(multiple: Vec<serde_json::Value>, mpc: Vec<serde_json::Value>) -> serde_json::Value {
        report_with(multiple, mpc, [1.5, 2.3])
    }

    #[test]
    fn the_targets_by_hand() {
        // Within every target: settling 12 s (1.2 times), IAE 8 (0.8 of SIMC's), 2 V.
        let good = window(12.0, 1.0, 8.0, 2.0);
        assert!(misses(&report(vec![good.clone(); 2], vec![good.clone(); 2])).is_empty());
        // The multiple model's second step: 3 % overshoot, IAE 9 > max(8.5, 5.15), and 2.5 V
        // > 2.4 V; the mean settling (12 + 14) / 2 / 10 = 1.3 > 1.25. The MPC at 25 s on one
        // step (2.5 > 2 at worst).
        let bad = window(14.0, 3.0, 9.0, 2.5);
        let missed = misses(&report(
            vec![good.clone(), bad],
            vec![good, window(25.0, 0.0, 8.0, 2.0)],
        ));
        assert_eq!(missed.len(), 5, "{missed:#?}");
        for fragment in [
            "step 2: overshoot 3.0 %",
            "step 2: IAE 9.000",
            "step 2: total variation 2.50 V",
            "1.30 times the bound on average",
            "MPC: settling 1.85 times the bound on average, 2.50 at worst",
        ] {
            assert!(
                missed.iter().any(|m| m.contains(fragment)),
                "{fragment}: {missed:#?}"
            );
        }
    }

    #[test]
    fn where_the_bang_moves_the_heater_more_than_simc_that_is_the_floor() {
        // 2.5 V on step 2: above 1.2 of SIMC's 2 V and 1.03 of the bang's 2.4 V (2.472 V),
        // within 1.03 of the bang's 2.45 V (2.5235 V).
        let (good, heavy) = (window(12.0, 1.0, 8.0, 2.0), window(12.0, 1.0, 8.0, 2.5));
        let over = misses(&report_with(
            vec![good.clone(), heavy.clone()],
            vec![good.clone(); 2],
            [1.5, 2.4],
        ));
        assert_eq!(over, ["multiple model, step 2: total variation 2.50 V (target at most 2.47: 1.2 of SIMC's 2.00, or 1.03 of the bang-then-hold input's 2.40)"]);
        assert!(misses(&report_with(
            vec![good.clone(), heavy],
            vec![good; 2],
            [1.5, 2.45]
        ))
        .is_empty());
    }

    #[test]
    fn a_measure_the_judge_could_not_take_is_a_miss() {
        // A step that never settled is NaN in the judge, null in its JSON; a row with a
        // window missing is no pass either.
        let good = window(12.0, 1.0, 8.0, 2.0);
        let never = json!({"step": {"settling_time": null, "overshoot_percent": 0.0, "iae": 8.0}, "variation": 2.0});
        let missed = misses(&report(vec![good.clone(), never], vec![good.clone(); 2]));
        assert!(
            missed
                .iter()
                .any(|m| m.contains("settling inf times the bound on average")),
            "{missed:#?}"
        );
        let refused = ["the judge's report has not one window and one bang-then-hold variation per step (2 steps)"];
        assert_eq!(
            misses(&report(vec![good.clone()], vec![good.clone(); 2])),
            refused
        );
        let mut short = report(vec![good.clone(); 2], vec![good; 2]);
        short["bang_variations"] = json!([1.5]);
        assert_eq!(misses(&short), refused);
    }

    #[test]
    fn the_rig_reaches_the_judge_as_its_differences_without_the_noise() {
        let factory = PlantParameters::default();
        let rig = factory
            .with_changes([("C", 75.0), ("tau_sensor", 3.0), ("noise_std", 0.004)])
            .unwrap();
        assert_eq!(
            rig_arguments(&rig, &factory),
            ["--rig", "C=75", "--rig", "tau_sensor=3"]
        );
    }

    fn card(backend: &str, fault: &str, bridge: &[&str]) -> CardRun {
        CardRun {
            backend: backend.to_owned(),
            device: String::new(),
            real_time_factor: None,
            fault: fault.to_owned(),
            bridge: bridge.iter().map(|b| (*b).to_owned()).collect(),
            fan_tolerance: 0.1,
            guardian: None,
            hand_plan: false,
        }
    }

    #[test]
    fn a_fan_set_by_hand_holds_each_level_and_then_takes_the_plans_latest() {
        // Held at least 3 samples: the move to 2 at sample 2 waits until sample 3; the
        // move to 3 at sample 5 waits until 6, when the plan is at 3 still; its move to 4
        // at sample 7 and back to 3 at 8 are passed over (the hold has not ended); its move
        // to 5 at sample 10 is taken.
        let v = [1.0, 1.0, 2.0, 2.0, 2.0, 3.0, 3.0, 4.0, 3.0, 3.0, 5.0];
        assert_eq!(
            held_for_a_hand(&v, 3),
            [1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 3.0, 3.0, 3.0, 3.0, 5.0]
        );
        assert_eq!(held_for_a_hand(&[], 3), Vec::<f64>::new());
    }

    #[test]
    fn bridge_start_values_are_typed_by_hw_bridges_variables_and_refused_by_name_and_reason() {
        let root = Path::new("/nonexistent");
        let ready = card(
            "emulated",
            "none",
            &[
                "base_address=0x2a0",
                "over_temperature=70",
                "lock_memory=true",
            ],
        )
        .ready(root)
        .unwrap();
        // 0x2a0 = 2 * 256 + 10 * 16 = 672.
        assert_eq!(
            Value::Object(ready.extra_starts().unwrap()),
            json!({"base_address": 672, "over_temperature": 70.0, "lock_memory": true})
        );
        let refused = |bridge: &[&str]| card("emulated", "none", bridge).ready(root).unwrap_err();
        assert_eq!(
            refused(&["backend=port"]),
            "--bridge backend=port: the command sets backend itself, from --backend"
        );
        assert_eq!(
            refused(&["sample_time=0.01"]),
            "--bridge sample_time=0.01: the command sets sample_time itself, from the plan (0.1 s)"
        );
        assert_eq!(
            refused(&["over_temperature"]),
            "--bridge over_temperature: NAME=VALUE, a start value of HwBridge's"
        );
        assert_eq!(refused(&["over_temperature=hot"]), "--bridge over_temperature=hot: HwBridge's over_temperature is a Real, and \"hot\" is not one");
        assert_eq!(refused(&["base_address=0xZZ"]), "--bridge base_address=0xZZ: HwBridge's base_address is an Integer, and \"0xZZ\" is not one");
        assert_eq!(refused(&["heater=1"]), "HwBridge has no variable heater");
        // HwBridge's own range: over_temperature has none, max_lateness 0 to 10 s.
        assert_eq!(
            refused(&["max_lateness=11"]),
            "max_lateness = 11 is outside HwBridge's range [0, 10]"
        );
    }

    #[test]
    fn a_real_card_takes_no_emulated_fault_and_needs_the_built_guardian() {
        let root = Path::new("/nonexistent");
        assert_eq!(
            card("socket", "overheating", &[]).ready(root).unwrap_err(),
            "--emulator-fault overheating: only the emulated backend injects faults; a real card has its own"
        );
        assert!(card("port", "none", &[]).ready(root).unwrap_err().starts_with(
            "the guardian /nonexistent/target/fmu/hw-bridge-guardian is not built: `cargo xtask package` builds it"
        ));
        // Named, it is taken as given; real time on at the rig's own pace.
        let ready = card("comedi", "none", &["guardian=/opt/guardian"])
            .ready(root)
            .unwrap();
        assert_eq!(ready.real_time_factor, Some(1.0));
        assert_eq!(ready.bridge, ["guardian=/opt/guardian"]);
        assert_eq!(ready.guardian, None);
        // A PCL-818HG's rig runs in its own time; hw-rig-emulator's may run faster.
        let faster = |backend: &str| CardRun {
            real_time_factor: Some(10.0),
            ..card(backend, "none", &["guardian=/opt/guardian"])
        };
        assert_eq!(
            faster("port").ready(root).unwrap_err(),
            "--real-time-factor 10: a rig on the port backend runs in its own time (1); only hw-rig-emulator's, on socket, may run faster"
        );
        assert_eq!(
            faster("socket").ready(root).unwrap().real_time_factor,
            Some(10.0)
        );
    }

    #[test]
    fn the_fan_tolerance_and_the_device_are_refused_where_they_cannot_be() {
        let root = Path::new("/nonexistent");
        for tolerance in [0.0, -0.1, f64::NAN, 1.5] {
            let card = CardRun {
                fan_tolerance: tolerance,
                ..card("emulated", "none", &[])
            };
            assert!(card
                .ready(root)
                .unwrap_err()
                .starts_with(&format!("--fan-tolerance {tolerance}: ")));
        }
        let card = CardRun {
            device: "/dev/port".into(),
            ..card("emulated", "none", &[])
        };
        assert_eq!(card.ready(root).unwrap_err(), "--device /dev/port: the emulated card has no device; --backend socket, port or comedi names one");
    }
}
