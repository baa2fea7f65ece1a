//! `cargo run --release -p closed-loop --bin forms -- --out DIR`: the comparison of blending
//! forms, scheduling points, feedforward and tuning costs. Identifies the heating plant as
//! `cargo xtask package` does, tunes the single PID and then, from it, the local
//! controllers of each variant in the loop with the multiple model (fmu/design); judges
//! each against the PID on the heating plant itself (the "real process") on selection
//! scenarios that neither the tuning nor the judgement of docs/control.md uses; and writes
//! each as a parameter file of the multiple-model controller FMU, for
//! `examples/closed_loop.py --compare DIR` to judge in fmpy.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::Parser;
use design::{
    blended, controller_validity, run_loop, single_pid, tune_pid, window_measures,
    AgainstReference, Build, LoopPlant, LoopSpec, PlantModel, Scenario, StepSpec, TuningCases,
    WindowMeasures, SETPOINT_RANGE,
};
use identification::pipeline::{identify, Experiments, Setting};
use multimodel::{Blending, PidFilter, Schedule, Scheduling};
use thermal_physics::{HeatingPlant, PlantParameters, DEGC_PER_VOLT};
use thermo_models::controller::{ControllerConfig, LocalControllerConfig};

#[derive(Parser)]
#[command(
    about = "Tune each blending form, scheduling point, feedforward choice and tuning cost in the loop; judge them on the heating plant; write them as parameter files"
)]
struct Cli {
    /// The heating plant's parameter file
    #[arg(long, default_value = "fmu/models/resources/heating_plant.json")]
    plant: PathBuf,
    /// Where to write the parameter files
    #[arg(long, default_value = "dist/forms")]
    out: PathBuf,
    /// Tune on the scenarios of seeds 1 to this (the shipped tuning: 4)
    #[arg(long, default_value_t = design::TUNING_SEEDS.len() as u64)]
    tuning_seeds: u64,
    /// Judge on this many selection scenarios, from seed 11
    #[arg(long, default_value_t = 40)]
    selection_seeds: u64,
    /// Nelder-Mead iterations of each pass (the shipped tuning: LoopSpec::HEATER's)
    #[arg(long, default_value_t = LoopSpec::HEATER.iterations)]
    iterations: usize,
    /// Apply the penalties against the single PID on the robustness perturbations too
    #[arg(long)]
    penalties_on_perturbations: bool,
    /// The fan feedforward's scale (the shipped one: packager's FEEDFORWARD_GAIN)
    #[arg(long, default_value_t = 0.5)]
    feedforward_gain: f64,
    /// The setpoint feedforward's scale, 0 for none (the shipped one: packager's SETPOINT_FEEDFORWARD_GAIN)
    #[arg(long, default_value_t = 0.2)]
    setpoint_feedforward_gain: f64,
    /// Print every selection window where the variant misses the target against the PID
    #[arg(long)]
    misses: bool,
    /// The step of the temperature measurement the controllers see, in the tuning and on
    /// the heating plant (V; 0: exact, as shipped; the card's A/D: 10 / 4095)
    #[arg(long, default_value_t = 0.0)]
    resolution: f64,
    /// The step of the measurement on the heating plant alone (default: --resolution)
    #[arg(long)]
    judge_resolution: Option<f64>,
    /// Tune the single PID also from each first design with Kd = Kp times 0.5, 1 and 2 s
    #[arg(long)]
    derivative_starts: bool,
    /// Only the variants whose name contains this
    #[arg(long, default_value = "")]
    only: String,
}

/// The first seed of the selection scenarios (the Rust generator's; the tuning uses 1 to 4,
/// the judgement numpy's 101 to 108 and 201 to 206).
const FIRST_SELECTION_SEED: u64 = 11;

/// A variant compared: (blending, scheduling, feedforward, tuned against the single PID's
/// runs). The first is the previous default (the cost on its own).
type Variant = (Blending, Scheduling, bool, bool);

const VARIANTS: [Variant; 7] = [
    (Blending::Gains, Scheduling::PreviousOutput, true, false),
    (Blending::Gains, Scheduling::PreviousOutput, true, true),
    (Blending::Gains, Scheduling::Setpoint, true, true),
    (Blending::Increments, Scheduling::Setpoint, true, true),
    (Blending::Outputs, Scheduling::PreviousOutput, true, true),
    (Blending::Outputs, Scheduling::Setpoint, true, true),
    (Blending::Outputs, Scheduling::Setpoint, false, true),
];

/// The heating plant in the loop.
struct Heater(HeatingPlant);

impl LoopPlant for Heater {
    fn output(&mut self, _v: f64) -> f64 {
        self.0.output()
    }

    fn advance(&mut self, _y: f64, u: f64, v: f64) {
        self.0.step(u, v)
    }
}

/// The heater voltage in [0, 2] V that holds `y` at fan `v` on the plant (bisection).
fn heater_at_rest(plant: &PlantParameters, y: f64, v: f64) -> f64 {
    let (mut low, mut high) = (0.0, 2.0);
    for _ in 0..60 {
        let mid = 0.5 * (low + high);
        if plant.steady_temperature(mid, v) / DEGC_PER_VOLT < y {
            low = mid;
        } else {
            high = mid;
        }
    }
    0.5 * (low + high)
}

/// The window measures of the controller `build` makes from `filters` on the heating plant,
/// per scenario, each from rest at its first setpoint.
fn on_heater(
    plant: &PlantParameters,
    scenarios: &[Scenario],
    filters: &[PidFilter],
    build: Build,
    resolution: f64,
) -> Result<Vec<Vec<WindowMeasures>>, String> {
    scenarios
        .iter()
        .map(|s| {
            let v0 = s.fan(0);
            let u0 = heater_at_rest(plant, s.setpoints[0].1, v0);
            let controller =
                build(filters.to_vec(), [u0, v0]).ok_or("the controller cannot be built")?;
            let mut heater = Heater(
                HeatingPlant::at_rest(plant.clone(), LoopSpec::HEATER.sample_time, u0, v0)
                    .map_err(|e| e.to_string())?,
            );
            let (y, u) = run_loop(&mut heater, controller, s, resolution);
            Ok(window_measures(
                s,
                &y,
                &u,
                LoopSpec::HEATER.sample_time,
                5.0,
            ))
        })
        .collect()
}

/// The target counted against the PID: windows with a lower IAE (ratio mean and
/// max), with a peak no higher (largest excess), the largest total-variation ratio.
fn summary(pid: &[Vec<WindowMeasures>], mm: &[Vec<WindowMeasures>]) -> String {
    let pairs: Vec<(&WindowMeasures, &WindowMeasures)> =
        pid.iter().flatten().zip(mm.iter().flatten()).collect();
    let ratios: Vec<f64> = pairs.iter().map(|(p, m)| m.step.iae / p.step.iae).collect();
    let excess = pairs
        .iter()
        .map(|(p, m)| m.step.overshoot_percent - p.step.overshoot_percent)
        .fold(f64::NEG_INFINITY, f64::max);
    let variation = |w: &[WindowMeasures]| w.iter().map(|m| m.variation).sum::<f64>();
    let tv = pid
        .iter()
        .zip(mm)
        .map(|(p, m)| variation(m) / variation(p))
        .fold(0.0, f64::max);
    format!(
        "IAE lower on {}/{} windows (ratio mean {:.3}, max {:.3}); peak no higher on {}/{} (largest excess {:.2} % of the step); TV ratio max {:.2}",
        ratios.iter().filter(|&&r| r < 1.0).count(),
        pairs.len(),
        ratios.iter().sum::<f64>() / ratios.len() as f64,
        ratios.iter().copied().fold(0.0, f64::max),
        pairs.iter().filter(|(p, m)| m.step.overshoot_percent <= p.step.overshoot_percent).count(),
        pairs.len(),
        excess,
        tv
    )
}

/// Each window of `scenarios` where `mm` has an IAE no lower than `pid`'s, or a higher peak.
fn print_misses(scenarios: &[Scenario], pid: &[Vec<WindowMeasures>], mm: &[Vec<WindowMeasures>]) {
    for (seed, (s, (p, m))) in
        (FIRST_SELECTION_SEED..).zip(scenarios.iter().zip(pid.iter().zip(mm)))
    {
        for ((_, [r0, r1]), (p, m)) in s.windows().iter().zip(p.iter().zip(m)) {
            let (iae, peak) = (
                m.step.iae >= p.step.iae,
                m.step.overshoot_percent > p.step.overshoot_percent,
            );
            if iae || peak {
                println!(
                    "  miss ({}): seed {seed}, {r0:.3} -> {r1:.3} V, fan {:.2} V: IAE {:.3} against the PID's {:.3} V s, peak {:.2} against {:.2} %",
                    match (iae, peak) {
                        (true, true) => "IAE and peak",
                        (true, false) => "IAE",
                        _ => "peak",
                    },
                    s.fan_nominal,
                    m.step.iae,
                    p.step.iae,
                    m.step.overshoot_percent,
                    p.step.overshoot_percent
                );
            }
        }
    }
}

fn filters_of(gains: &[[f64; 3]]) -> Vec<PidFilter> {
    gains
        .iter()
        .map(|g| PidFilter::from_gains(g[0], g[1], g[2], LoopSpec::HEATER.sample_time))
        .collect()
}

fn run(cli: &Cli) -> Result<(), String> {
    if let Some(negative) = [Some(cli.resolution), cli.judge_resolution]
        .into_iter()
        .flatten()
        .find(|&r| !(r >= 0.0))
    {
        return Err(format!(
            "a measurement resolution must be 0 (exact) or positive, not {negative} V"
        ));
    }
    let text =
        std::fs::read_to_string(&cli.plant).map_err(|e| format!("{}: {e}", cli.plant.display()))?;
    let plant = fmu_runtime::parse_config::<thermo_models::HeatingPlant>(
        &text,
        &cli.plant.display().to_string(),
    )?
    .plant;
    let clock = Instant::now();
    let setting = Setting::paper(plant.clone());
    let experiments = Experiments::generate(&setting).map_err(|e| e.to_string())?;
    let identification = identify(&setting, &experiments).map_err(|e| e.to_string())?;
    println!("identification: {:.1} s", clock.elapsed().as_secs_f64());
    let shipped = identification.shipped_model().map_err(|e| e.to_string())?;
    let model = PlantModel {
        locals: shipped.locals,
        validity: shipped.validity,
        delays: shipped.delays,
        y_offset: identification.y_offset,
    };
    let validity = controller_validity();
    let against = AgainstReference {
        on_perturbations: cli.penalties_on_perturbations,
        ..AgainstReference::HEATER
    };
    let (step, spec) = (
        StepSpec::HEATER,
        LoopSpec {
            iterations: cli.iterations,
            against,
            resolution: cli.resolution,
            ..LoopSpec::HEATER
        },
    );
    let scenarios = |seeds: std::ops::Range<u64>| -> Vec<Scenario> {
        seeds
            .map(|seed| Scenario::generate(seed, 4, SETPOINT_RANGE, step.sample_time))
            .collect()
    };
    let cases = TuningCases::new(&model, &scenarios(1..1 + cli.tuning_seeds), &spec);
    let selection = scenarios(FIRST_SELECTION_SEED..FIRST_SELECTION_SEED + cli.selection_seeds);
    let (map, _) = model.fit_steady_state_map(step.limits)?;
    let clock = Instant::now();
    let mut starts: Vec<[f64; 3]> = [&identification.refined_single, &identification.single.model]
        .iter()
        .map(|single| {
            let first = tune_pid(single, [1.0, 4.0], &step);
            [first.kp, first.ki, first.kd]
        })
        .collect();
    if cli.derivative_starts {
        let with_derivative: Vec<[f64; 3]> = starts
            .iter()
            .flat_map(|&[kp, ki, _]| [0.5, 1.0, 2.0].map(|td| [kp, ki, kp * td]))
            .collect();
        starts.extend(with_derivative);
    }
    let pid = single_pid(step.limits);
    let (single, single_cost) = cases.tune_single(&starts, step.limits);
    let single = [single];
    println!(
        "single PID: {:.1} s, nominal cost {single_cost:.2}, gains {:?}",
        clock.elapsed().as_secs_f64(),
        single[0]
    );
    let reference = cases
        .measures(&filters_of(&single), &pid)
        .ok_or("the single PID cannot be built")?;
    let judge_resolution = cli.judge_resolution.unwrap_or(cli.resolution);
    let pid_on_heater = on_heater(
        &plant,
        &selection,
        &filters_of(&single),
        &pid,
        judge_resolution,
    )?;
    let windows: Vec<&WindowMeasures> = pid_on_heater.iter().flatten().collect();
    println!(
        "single PID on the heating plant (selection scenarios): IAE {:.1} V s, total variation {:.1} V, largest peak {:.2} % of the step",
        windows.iter().map(|m| m.step.iae).sum::<f64>(),
        windows.iter().map(|m| m.variation).sum::<f64>(),
        windows.iter().map(|m| m.step.overshoot_percent).fold(0.0, f64::max)
    );
    std::fs::create_dir_all(&cli.out).map_err(|e| format!("{}: {e}", cli.out.display()))?;
    let mut table = vec![
        "| variant | judged | against the single PID |".to_owned(),
        "|---|---|---|".to_owned(),
    ];
    for (blending, scheduling, feedforward, against) in VARIANTS {
        let name = format!(
            "{}_{}_{}{}",
            blending.name(),
            scheduling.name(),
            if feedforward {
                "feedforward"
            } else {
                "feedback"
            },
            if against { "_against_pid" } else { "" }
        );
        if !name.contains(&cli.only) {
            continue;
        }
        let clock = Instant::now();
        // A feedback variant has neither feedforward.
        let setpoint_feedforward_gain = if feedforward {
            cli.setpoint_feedforward_gain
        } else {
            0.0
        };
        let schedule = Schedule {
            scheduling,
            map,
            feedforward,
            feedforward_gain: cli.feedforward_gain,
            setpoint_feedforward_gain,
            reference: None,
        };
        let build = blended(step.limits, validity.clone(), blending, schedule);
        let (gains, cost) = cases.tune(
            &vec![single[0]; validity.len()],
            &build,
            against.then_some(&reference),
        );
        let judged = on_heater(
            &plant,
            &selection,
            &filters_of(&gains),
            &build,
            judge_resolution,
        )?;
        let on_model = cases
            .measures(&filters_of(&gains), &build)
            .ok_or("the tuned controller cannot be built")?;
        println!(
            "{name}: tuned in {:.1} s, nominal cost {cost:.2}",
            clock.elapsed().as_secs_f64()
        );
        if cli.misses {
            print_misses(&selection, &pid_on_heater, &judged);
        }
        table.push(format!(
            "| {name} | on the model (tuning scenarios) | {} |",
            summary(&reference[0], &on_model[0])
        ));
        table.push(format!(
            "| {name} | on the heating plant (selection scenarios) | {} |",
            summary(&pid_on_heater, &judged)
        ));
        println!("{}\n{}", table[table.len() - 2], table[table.len() - 1]);
        let controllers = filters_of(&gains)
            .iter()
            .zip(&validity.centres)
            .enumerate()
            .map(|(i, (f, c))| LocalControllerConfig {
                name: format!("D{}", i + 1),
                u_c: c[0],
                v_c: c[1],
                a: f.a,
                b: f.b,
            })
            .collect();
        let config = ControllerConfig {
            source: format!("examples/closed_loop forms: {name}, nominal tuning cost {cost:.2}"),
            u_min: step.limits[0],
            u_max: step.limits[1],
            u_start: 0.0,
            sigma_u: validity.sigma[0],
            sigma_v: validity.sigma[1],
            blending,
            scheduling,
            feedforward,
            feedforward_gain: cli.feedforward_gain,
            setpoint_feedforward_gain,
            steady_state: map,
            fan: 4.0,
            reference: None,
            controllers,
        };
        let path = cli.out.join(format!("{name}.json"));
        std::fs::write(
            &path,
            serde_json::to_string_pretty(&config).map_err(|e| e.to_string())?,
        )
        .map_err(|e| format!("{}: {e}", path.display()))?;
    }
    let path = cli.out.join("selection.md");
    std::fs::write(&path, table.join("\n") + "\n")
        .map_err(|e| format!("{}: {e}", path.display()))?;
    println!("written to {}", cli.out.display());
    Ok(())
}

fn main() -> ExitCode {
    closed_loop::exit_code(run(&Cli::parse()))
}
