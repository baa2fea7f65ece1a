//! `cargo run --release -p closed-loop --bin judge`: the judge of control quality
//! ([`design::judge`]) on the packaged FMUs. HeatingPlant.fmu with the fan held at
//! `--fan`, setpoint steps across its range; each step's minimum-time bound (the best
//! bang-then-hold input, and the exact minimum by a linear program on the plant's sampled
//! heat balance, both applied to the FMU and measured there); a SIMC PI from one simulated
//! open-loop step test of the FMU, run as PidController.fmu with `use_gains`; and the
//! shipped single PID (as shipped, and with its `fan` set to the fan held), the
//! multiple-model controller and the MPC. Each controller runs nominal, with
//! the card's A/D resolution, and with the rig's sensor noise on top (seeded, added by
//! the master between plant and controller). Writes `table.md` and `judge.json` (the same
//! figures, for scripts), `steps.png` (each step's
//! response beside its bound), `inputs.png` and one CSV per run into `--out`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Parser;
use closed_loop::{Case, FmuPlant, Loop, Trace, SAMPLE_TIME};
use design::bound::{rest_output, voltage_at_rest, PowerLinear};
use design::judge::{self, Row, StepBound, SIMC};

/// The row of the single PID given the fan voltage the judge holds.
const SINGLE_TOLD_THE_FAN: &str = "single PID (fan set)";
use design::simc::{simc_pi, step_test};
use design::window_measures;
use figures::{register_font, stacked, Panel};
use master::{Library, Start};
use nalgebra::{DMatrix, DVector};
use thermal_physics::{GaussianNoise, PlantParameters, DEGC_PER_VOLT, QUANTITIES};

#[derive(Parser)]
#[command(
    about = "The judge of control quality: the packaged controllers against the minimum-time bound and a SIMC PI"
)]
struct Cli {
    /// Where the packaged FMUs are
    #[arg(long, default_value = "dist")]
    dist: PathBuf,
    /// Where to write the tables, figures and CSV files
    #[arg(long, default_value = "dist/judge")]
    out: PathBuf,
    /// The fan voltage, held (V)
    #[arg(long, default_value_t = judge::FAN)]
    fan: f64,
    /// The heater's upper bound (V)
    #[arg(long, default_value_t = 2.0)]
    u_max: f64,
    /// The open-loop step test of the SIMC fit: the heater from this voltage ...
    #[arg(long, default_value_t = 1.0)]
    test_from: f64,
    /// ... to this one (V)
    #[arg(long, default_value_t = 1.6)]
    test_to: f64,
    /// Standard deviation of the sensor noise of the noisy runs (V)
    #[arg(long, default_value_t = 0.005)]
    noise_std: f64,
    /// Seed of that noise
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The A/D converter's step (V): 10 V over 12 bits
    #[arg(long, default_value_t = 10.0 / 4096.0)]
    resolution: f64,
    /// Another rig: a parameter of HeatingPlant.fmu and its value, as C=75 (repeat for more);
    /// the bound, the step test and every loop run on that plant, the controllers as shipped
    #[arg(long = "rig", value_name = "NAME=VALUE", value_parser = parse_rig_parameter)]
    rig: Vec<(String, f64)>,
}

/// `NAME=VALUE` of a heating-plant parameter (a name of `thermal_physics::QUANTITIES`).
fn parse_rig_parameter(text: &str) -> Result<(String, f64), String> {
    let (name, value) = text
        .split_once('=')
        .ok_or_else(|| format!("{text:?} is not NAME=VALUE"))?;
    if !QUANTITIES.iter().any(|(known, _, _)| *known == name) {
        let names: Vec<&str> = QUANTITIES.iter().map(|(n, _, _)| *n).collect();
        return Err(format!(
            "{name:?} is not a heating-plant parameter ({})",
            names.join(", ")
        ));
    }
    Ok((
        name.to_owned(),
        value
            .parse()
            .map_err(|_| format!("{value:?} is not a number"))?,
    ))
}

/// The shipped plant with the rig's parameters.
fn rig_parameters(rig: &[(String, f64)]) -> Result<PlantParameters, String> {
    let shipped = PlantParameters::default();
    let mut values = shipped.to_values();
    for (name, value) in rig {
        let index = QUANTITIES
            .iter()
            .position(|(known, _, _)| known == name)
            .expect("checked when parsed");
        values[index] = *value;
    }
    let parameters = PlantParameters::from_values(values, shipped.seed);
    parameters.check().map_err(|e| format!("--rig: {e}"))?;
    Ok(parameters)
}

/// The heating plant's sampled heat balance at fan `v`, in the heating input `u^2`, with
/// the parameters HeatingPlant.fmu runs with.
fn power_linear(parameters: &PlantParameters, v: f64) -> Result<PowerLinear, String> {
    let map = parameters
        .sample_map(v, SAMPLE_TIME)
        .map_err(|e| e.to_string())?;
    Ok(PowerLinear {
        a: DMatrix::from_fn(2, 2, |i, j| map.a[i][j]),
        b: DVector::from_row_slice(&map.b),
        c: DVector::from_row_slice(&map.c),
        output: DVector::from_row_slice(&[0.0, 1.0 / DEGC_PER_VOLT]),
        delay: map.delay,
    })
}

/// The conditions each controller runs under: the controller's measurement of the plant's `y`.
fn conditions(cli: &Cli) -> Vec<(String, Box<dyn FnMut(f64) -> f64>)> {
    let q = cli.resolution;
    let (std, seed) = (cli.noise_std, cli.seed);
    let mut noise = GaussianNoise::new(seed);
    vec![
        ("nominal".to_owned(), Box::new(|y| y)),
        (
            format!("A/D steps of {:.2} mV", q * 1e3),
            Box::new(move |y: f64| (y / q).round() * q),
        ),
        (
            format!("sensor noise {std} V and A/D steps of {:.2} mV", q * 1e3),
            Box::new(move |y: f64| ((y + std * noise.standard_normal()) / q).round() * q),
        ),
    ]
}

fn run(cli: &Cli) -> Result<(), String> {
    std::fs::create_dir_all(&cli.out).map_err(|e| format!("{}: {e}", cli.out.display()))?;
    register_font()?;
    let dist = |name: &str| cli.dist.join(format!("{name}.fmu"));
    let plant = Library::load(&dist("HeatingPlant")).map_err(|e| e.to_string())?;
    let parameters = rig_parameters(&cli.rig)?;
    let rig: Vec<(String, Start)> = cli
        .rig
        .iter()
        .map(|(name, value)| (name.clone(), Start::Real(*value)))
        .collect();
    FmuPlant::at_rest(&plant, &rig, 0.0, cli.fan)
        .map_err(|e| format!("HeatingPlant.fmu at rest: {e}"))?;
    let start = |u: f64, v: f64| {
        FmuPlant::at_rest(&plant, &rig, u, v)
            .expect("HeatingPlant.fmu started at rest once, so it does again")
    };
    let range = [
        rest_output(&start, 0.0, cli.fan),
        rest_output(&start, cli.u_max, cli.fan),
    ];
    let scenario = judge::scenario(range, cli.fan, SAMPLE_TIME);
    let model = power_linear(&parameters, cli.fan)?;
    let bounds = judge::bounds(&start, &scenario, cli.u_max, Some(&model), SAMPLE_TIME)
        .map_err(|e| e.to_string())?;
    let samples = (200.0 / SAMPLE_TIME) as usize;
    let fit = step_test(
        &start,
        [cli.test_from, cli.test_to],
        cli.fan,
        samples,
        SAMPLE_TIME,
    );
    let pi = simc_pi(&fit, fit.delay);
    let (kp, ki, kd) = pi.gains();
    let u0 = voltage_at_rest(&start, scenario.setpoints[0].1, cli.fan, cli.u_max)
        .map_err(|e| e.to_string())?;

    let single = Case {
        name: "single_pid",
        controller: "PidController",
        parameter_file: None,
    };
    let multiple = Case {
        name: "multiple_model",
        controller: "MultipleModelController",
        parameter_file: None,
    };
    let mpc = Case {
        name: "mpc",
        controller: "MpcController",
        parameter_file: None,
    };
    // SIMC is the textbook PI alone: one degree of freedom, the reference model off.
    let simc_parameters = vec![
        ("use_gains".to_owned(), Start::Boolean(true)),
        ("Kp".to_owned(), Start::Real(kp)),
        ("Ki".to_owned(), Start::Real(ki)),
        ("Kd".to_owned(), Start::Real(kd)),
        ("reference_time".to_owned(), Start::Real(0.0)),
    ];
    // The single PID has no fan input: shipped, its reference model assumes 4 V; a user of
    // a rig whose fan is held sets `fan` to it, as this row does with the judge's.
    let told_the_fan = vec![("fan".to_owned(), Start::Real(cli.fan))];
    let controllers = [
        (SIMC, &single, simc_parameters),
        ("single PID (shipped)", &single, vec![]),
        (SINGLE_TOLD_THE_FAN, &single, told_the_fan),
        ("multiple model (shipped)", &multiple, vec![]),
        ("MPC (shipped)", &mpc, vec![]),
    ];
    let mut rows = Vec::new();
    let mut nominal: Vec<(&str, Trace)> = Vec::new();
    for (name, case, parameters) in &controllers {
        let mut l =
            Loop::load(&cli.dist, "HeatingPlant", case).map_err(|e| format!("{name}: {e}"))?;
        l.u_start = u0;
        l.controller_parameters = parameters.clone();
        l.plant_parameters = rig.clone();
        for (i, (condition, mut measured)) in conditions(cli).into_iter().enumerate() {
            let trace = l
                .run_measured(&scenario, &mut *measured, &[], |_, _| Ok(()))
                .map_err(|e| format!("{name}, {condition}: {e}"))?;
            let file = cli.out.join(format!(
                "{}_{i}.csv",
                name.split(' ').next().unwrap_or(name).to_lowercase()
            ));
            std::fs::write(&file, trace.to_csv())
                .map_err(|e| format!("{}: {e}", file.display()))?;
            let windows = window_measures(&scenario, &trace.y, &trace.u, SAMPLE_TIME, 5.0);
            rows.push(Row {
                controller: name.to_string(),
                condition,
                windows,
            });
            if i == 0 {
                nominal.push((name, trace));
            }
        }
    }
    let mut md = format!(
        "# The judge on HeatingPlant.fmu at fan {} V{}\n\nSetpoints {} V (fractions {:?} of the range {:.3} to {:.3} V at rest), {} s each. SIMC from a step test of the heater from {} to {} V: K = {:.3}, tau = {:.2} s, theta = {:.2} s; with tau_c = theta, Kc = {:.3}, Ti = {:.2} s.\n\n",
        cli.fan,
        if cli.rig.is_empty() { String::new() } else { format!(", rig {}", cli.rig.iter().map(|(n, x)| format!("{n} = {x}")).collect::<Vec<_>>().join(", ")) },
        scenario.setpoints.iter().map(|(_, r)| format!("{r:.3}")).collect::<Vec<_>>().join(", "),
        judge::FRACTIONS,
        range[0],
        range[1],
        judge::HOLD,
        cli.test_from,
        cli.test_to,
        fit.gain,
        fit.time_constant,
        fit.delay,
        pi.kc,
        pi.ti
    );
    md.push_str(&judge::markdown(&bounds, &rows));
    std::fs::write(cli.out.join("table.md"), &md).map_err(|e| e.to_string())?;
    let summary: Vec<_> = bounds
        .iter()
        .map(|b| {
            (
                b.r0,
                b.r1,
                b.bang_then_hold.measures,
                b.minimum.as_ref().map(|m| m.measures),
                b.least_iae,
            )
        })
        .collect();
    // Each step's bang-then-hold input's total variation (V), counted as a controller's.
    let bang_variations: Vec<f64> = bounds.iter().map(|b| b.bang_then_hold.variation).collect();
    let report = serde_json::json!({
        "fan": cli.fan, "u_max": cli.u_max, "range": range, "test": [cli.test_from, cli.test_to],
        "fit": fit, "pi": pi, "bounds": summary, "bang_variations": bang_variations, "rows": rows,
    });
    std::fs::write(
        cli.out.join("judge.json"),
        serde_json::to_string_pretty(&report).map_err(|e| e.to_string())?,
    )
    .map_err(|e| e.to_string())?;
    plots(&cli.out, &scenario, &bounds, &nominal)?;
    print!("{md}");
    println!("\nwritten to {}", cli.out.display());
    Ok(())
}

/// Each step's output and input beside its bound, over the step's window.
fn plots(
    out: &Path,
    scenario: &design::Scenario,
    bounds: &[StepBound],
    traces: &[(&str, Trace)],
) -> Result<(), String> {
    let windows = scenario.windows();
    let samples = windows[0].0[1] - windows[0].0[0];
    let t: Vec<f64> = (0..samples).map(|k| k as f64 * SAMPLE_TIME).collect();
    let mut titles = Vec::new();
    for (([from, _], [r0, r1]), bound) in windows.iter().zip(bounds) {
        let mut title = String::new();
        write!(
            title,
            "step {r0:.3} -> {r1:.3} V at {:.0} s: bound {:.1} s",
            *from as f64 * SAMPLE_TIME,
            bound.settling_time()
        )
        .unwrap();
        titles.push(title);
    }
    for (file, signal) in [("steps.png", "y (V)"), ("inputs.png", "u (V)")] {
        let panels: Vec<Panel> = windows
            .iter()
            .zip(bounds)
            .zip(&titles)
            .map(|((([from, to], _), bound), title)| {
                let mut curves: Vec<(&str, &[f64])> = vec![(
                    "minimum-time bound",
                    if signal == "u (V)" {
                        &bound.best().u
                    } else {
                        &bound.best().y
                    },
                )];
                curves.extend(traces.iter().map(|(name, trace)| {
                    (
                        *name,
                        if signal == "u (V)" {
                            &trace.u[*from..*to]
                        } else {
                            &trace.y[*from..*to]
                        },
                    )
                }));
                Panel {
                    title,
                    y_label: signal,
                    curves,
                }
            })
            .collect();
        stacked(&out.join(file), &t, "time after the step (s)", &panels)?;
    }
    Ok(())
}

fn main() -> ExitCode {
    closed_loop::exit_code(run(&Cli::parse()))
}
