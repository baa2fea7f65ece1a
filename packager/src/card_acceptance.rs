//! The acceptance run on a card (`cargo xtask commission --backend socket|port|comedi`):
//! the commissioned multiple-model controller and MPC, each in closed loop with the card
//! through HwBridge in real time, on the judge's setpoint steps over the identified
//! model's range at rest (the rig file's physics may be far from the card's), the fan held
//! by the operator at the judge's fan voltage. Each step is measured as the judge measures a simulated one
//! ([`design::window_measures`]), beside the judge's prediction.
//!
//! The controllers run in this process as a master drives their FMUs: the model of each,
//! with the parameter file its packaged FMU holds; per sample its inputs set (`r`, `y`,
//! `v`), its output `u` read and written to the card, then both stepped.

use std::path::Path;

use design::{window_measures, Scenario, WindowMeasures};
use fmu_runtime::{Model, StepOutcome, Values, Variable};
use hw_bridge::model::vr;
use identification::experiments::SAMPLE_TIME;
use serde_json::Value;

use crate::card::{Bridge, CardRun, Operator};

/// Before the judge's scenario the loop holds its first setpoint this long, unmeasured (s),
/// so that the card's rig starts near rest there, as the judge's simulation starts at rest.
pub const SETTLE: f64 = 150.0;

/// The steady state of a step is read over its last this many seconds, as the judge does.
const STEADY_SPAN: f64 = 5.0;

/// One controller's closed loop on the card ([`closed_loop`] of its model).
type Loop = fn(
    &Path,
    &CardRun,
    &Path,
    &Scenario,
    &Operator,
    &dyn Fn(String),
) -> Result<Vec<[f64; 5]>, String>;

/// The controllers run on the card: the judge's row name, the FMU, and its loop.
pub const CONTROLLERS: [(&str, &str, Loop); 2] = [
    (
        "multiple model (shipped)",
        "MultipleModelController",
        closed_loop::<thermo_models::MultipleModelController>,
    ),
    (
        "MPC (shipped)",
        "MpcController",
        closed_loop::<mpc::MpcController>,
    ),
];

/// One controller's run on the card.
pub struct CardLoop {
    pub row: &'static str,
    pub windows: Vec<WindowMeasures>,
}

/// Runs each of [`CONTROLLERS`] from `out` on the card; writes each trace as
/// `out/card/<FMU>.csv` (`time,r,v,y,u,lateness`).
pub fn on_the_card(
    root: &Path,
    card: &CardRun,
    out: &Path,
    scenario: &Scenario,
    operator: &Operator,
    say: &dyn Fn(String),
) -> Result<Vec<CardLoop>, String> {
    let folder = out.join("card");
    std::fs::create_dir_all(&folder).map_err(|e| format!("{}: {e}", folder.display()))?;
    let mut runs = Vec::new();
    for (row, fmu, closed_loop) in CONTROLLERS {
        say(format!(
            "acceptance on the card: {fmu}, {:.0} s of rig time",
            SETTLE + scenario.samples as f64 * SAMPLE_TIME
        ));
        let path = out.join(format!("{fmu}.fmu"));
        let trace = closed_loop(root, card, &path, scenario, operator, say)
            .map_err(|e| format!("acceptance on the card, {fmu}: {e}"))?;
        let text: String = std::iter::once("time,r,v,y,u,lateness\n".to_owned())
            .chain(trace.iter().enumerate().map(|(k, [r, v, y, u, late])| {
                format!("{},{r},{v},{y},{u},{late}\n", k as f64 * SAMPLE_TIME)
            }))
            .collect();
        let file = folder.join(format!("{fmu}.csv"));
        files::replace_atomically(&file, text.as_bytes())
            .map_err(|e| format!("{}: {e}", file.display()))?;
        let (y, u): (Vec<f64>, Vec<f64>) = trace.iter().map(|s| (s[2], s[3])).unzip();
        runs.push(CardLoop {
            row,
            windows: window_measures(scenario, &y, &u, SAMPLE_TIME, STEADY_SPAN),
        });
    }
    Ok(runs)
}

/// The controller of `fmu` (its packaged parameter file) in closed loop with the card:
/// the operator sets the fan first, with the heater off; the loop holds the first setpoint
/// for [`SETTLE`] s, then runs the scenario. Returns `(r, v, y, u)` of each sample of the
/// scenario, and HwBridge's lateness of it (s).
fn closed_loop<M: Model>(
    root: &Path,
    card: &CardRun,
    fmu: &Path,
    scenario: &Scenario,
    operator: &Operator,
    say: &dyn Fn(String),
) -> Result<Vec<[f64; 5]>, String> {
    let name = fmu
        .file_stem()
        .and_then(|stem| stem.to_str())
        .unwrap_or("the controller");
    let text = parameter_file(fmu)?;
    let config = fmu_runtime::parse_config::<M>(&text, &fmu.display().to_string())?;
    let variables = M::variables(&config);
    let real = |name: &str| -> Result<usize, String> {
        variables
            .iter()
            .find(|v: &&Variable| v.scalar.name == name)
            .map(|v| v.scalar.value_reference as usize)
            .ok_or_else(|| format!("{} has no variable {name}", fmu.display()))
    };
    let (r, y, v, u) = (real("r")?, real("y")?, real("v")?, real("u")?);
    let mut values = Values::from_starts(&variables);
    // The heater is off when the loop starts (the operator has just set the fan).
    if let Ok(start) = real("u_start") {
        values.reals[start] = 0.0;
    }
    let mut controller =
        M::new(&config, fmu.parent().unwrap_or(root)).map_err(|e| e.to_string())?;
    let fan = scenario.fan_nominal;
    let mut bridge = Bridge::start(root, "the acceptance run", &card.card_starts()?)?;
    operator.set_fan(&mut bridge, fan, say)?;
    bridge.begin();
    let settle = (SETTLE / SAMPLE_TIME).round() as usize;
    let mut trace = Vec::with_capacity(scenario.samples);
    for k in 0..settle + scenario.samples {
        let setpoint = scenario.setpoint(k.saturating_sub(settle));
        let (measured, fan_read) = (bridge.real(vr::Y), bridge.real(vr::V));
        values.reals[r] = setpoint;
        values.reals[y] = measured;
        values.reals[v] = fan_read;
        if k == 0 {
            if let Err(e) = controller.initialize(0.0, &mut values) {
                return Err(bridge.stopped(name, e.to_string()));
            }
        }
        controller.calculate_outputs(&mut values);
        let heater = values.reals[u];
        let time = k as f64 * SAMPLE_TIME;
        match controller.do_step(time, SAMPLE_TIME, &mut values) {
            Ok(StepOutcome::Continue) => {}
            Ok(StepOutcome::Terminate(reason)) => return Err(bridge.stopped(name, reason)),
            Err(e) => return Err(bridge.stopped(name, e.to_string())),
        }
        bridge.step(heater, fan)?;
        if k >= settle {
            trace.push([
                setpoint,
                fan_read,
                measured,
                heater,
                bridge.real(vr::LATENESS),
            ]);
        }
    }
    bridge.finish()?;
    Ok(trace)
}

/// `resources/parameters.json` of a packaged FMU.
fn parameter_file(fmu: &Path) -> Result<String, String> {
    let file = std::fs::File::open(fmu).map_err(|e| format!("{}: {e}", fmu.display()))?;
    let mut archive = zip::ZipArchive::new(file).map_err(|e| format!("{}: {e}", fmu.display()))?;
    let mut entry = archive
        .by_name("resources/parameters.json")
        .map_err(|e| format!("{}: {e}", fmu.display()))?;
    let mut text = String::new();
    std::io::Read::read_to_string(&mut entry, &mut text)
        .map_err(|e| format!("{}: {e}", fmu.display()))?;
    Ok(text)
}

/// What the card's runs miss of the targets a run on a card can be held to without the
/// rig's physics: overshoot at most 2 % and a steady state within 0.5 % of each step.
pub fn misses(runs: &[CardLoop]) -> Vec<String> {
    let mut missed = Vec::new();
    for run in runs {
        for (i, w) in run.windows.iter().enumerate() {
            let overshoot = w.step.overshoot_percent;
            if overshoot.is_nan() || overshoot > 2.0 {
                missed.push(format!(
                    "on the card, {}, step {}: overshoot {overshoot:.1} % (target at most 2 %)",
                    run.row,
                    i + 1,
                ));
            }
            let error = w.step.steady_state_error_percent;
            if error.is_nan() || error.abs() >= 0.5 {
                missed.push(format!(
                    "on the card, {}, step {}: steady-state error {error:.2} % (target under 0.5 %)",
                    run.row,
                    i + 1,
                ));
            }
        }
    }
    missed
}

/// The card's runs beside the judge's prediction on the rig file (its nominal rows), step
/// by step: settling, overshoot, IAE and total variation.
pub fn markdown(runs: &[CardLoop], predicted: &Value, range: [f64; 2]) -> String {
    let judged = |end: usize| predicted["range"][end].as_f64().unwrap_or(f64::NAN);
    let mut md = format!(
        "Each controller in closed loop with the card, the judge's steps after {SETTLE:.0} s at the first setpoint, \
         its fractions of the identified model's range at rest ({:.3} to {:.3} V); \
         the prediction is the judge's nominal run on the rig file, on the same fractions of that file's range ({:.3} to {:.3} V). Traces in `card/`.\n\n\
         | controller | step | 2 % settling (s): card / predicted | overshoot %: card / predicted | IAE (V s): card / predicted | total variation of u (V): card / predicted |\n|---|---|---|---|---|---|\n",
        range[0],
        range[1],
        judged(0),
        judged(1)
    );
    for run in runs {
        let predictions =
            crate::commission::nominal(predicted, run.row).map_or(&[][..], |rows| rows.as_slice());
        for (i, w) in run.windows.iter().enumerate() {
            let p = predictions.get(i);
            let of = |field: &str| {
                p.and_then(|p| p["step"][field].as_f64())
                    .map_or("-".to_owned(), |x| format!("{x:.1}"))
            };
            let variation = p
                .and_then(|p| p["variation"].as_f64())
                .map_or("-".to_owned(), |x| format!("{x:.2}"));
            md.push_str(&format!(
                "| {} | {} | {:.1} / {} | {:.1} / {} | {:.2} / {} | {:.2} / {variation} |\n",
                run.row,
                i + 1,
                w.step.settling_time,
                of("settling_time"),
                w.step.overshoot_percent,
                of("overshoot_percent"),
                w.step.iae,
                p.and_then(|p| p["step"]["iae"].as_f64())
                    .map_or("-".to_owned(), |x| format!("{x:.2}")),
                w.variation,
            ));
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use design::StepMeasures;

    fn window(overshoot_percent: f64, steady_state_error_percent: f64) -> WindowMeasures {
        WindowMeasures {
            step: StepMeasures {
                overshoot_percent,
                steady_state_error_percent,
                rise_time: 5.0,
                settling_time: 20.0,
                iae: 3.0,
                ise: 1.0,
            },
            variation: 1.0,
        }
    }

    #[test]
    fn a_card_run_misses_by_its_overshoot_and_its_steady_state_each_named() {
        let runs = [CardLoop {
            row: "MPC (shipped)",
            windows: vec![window(1.9, 0.49), window(2.5, -0.6), window(0.0, f64::NAN)],
        }];
        assert_eq!(
            misses(&runs),
            [
                "on the card, MPC (shipped), step 2: overshoot 2.5 % (target at most 2 %)",
                "on the card, MPC (shipped), step 2: steady-state error -0.60 % (target under 0.5 %)",
                "on the card, MPC (shipped), step 3: steady-state error NaN % (target under 0.5 %)",
            ]
        );
    }
}
