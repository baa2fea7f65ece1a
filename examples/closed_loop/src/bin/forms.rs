//! `cargo run --release -p closed-loop --bin forms -- --out DIR`: the comparison of blending
//! forms, scheduling points and feedforward. Identifies the heating plant as `cargo xtask
//! package` does, tunes the single PID and then, from it, the local controllers of each
//! variant in the loop with the multiple model (fmu/design), and writes each as a parameter
//! file of the multiple-model controller FMU, for `examples/closed_loop.py --compare DIR` to
//! judge on the heating plant against the PID FMU.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use design::{controller_validity, tune_blend, tune_pid, tune_single, tuning_scenarios, LoopSpec, PlantModel, StepSpec};
use identification::pipeline::{identify, Experiments, Setting};
use multimodel::{Blending, PidFilter, Schedule, Scheduling};
use thermo_models::controller::{ControllerConfig, LocalControllerConfig};

#[derive(Parser)]
#[command(about = "Tune each blending form, scheduling point and feedforward choice in the loop; write them as parameter files")]
struct Cli {
    /// The heating plant's parameter file
    #[arg(long, default_value = "fmu/models/resources/heating_plant.json")]
    plant: PathBuf,
    /// Where to write the parameter files
    #[arg(long, default_value = "dist/forms")]
    out: PathBuf,
}

/// The variants compared: (blending, scheduling, feedforward).
const VARIANTS: [(Blending, Scheduling, bool); 7] = [
    (Blending::Outputs, Scheduling::PreviousOutput, true),
    (Blending::Increments, Scheduling::PreviousOutput, true),
    (Blending::Gains, Scheduling::PreviousOutput, true),
    (Blending::Gains, Scheduling::Measurement, true),
    (Blending::Gains, Scheduling::Setpoint, true),
    (Blending::Gains, Scheduling::PreviousOutput, false),
    (Blending::Outputs, Scheduling::PreviousOutput, false),
];

fn run(cli: &Cli) -> Result<(), String> {
    let text = std::fs::read_to_string(&cli.plant).map_err(|e| format!("{}: {e}", cli.plant.display()))?;
    let plant = fmu_runtime::parse_config::<thermo_models::HeatingPlant>(&text, &cli.plant.display().to_string())?.plant;
    let setting = Setting::paper(plant);
    let experiments = Experiments::generate(&setting).map_err(|e| e.to_string())?;
    let identification = identify(&setting, &experiments).map_err(|e| e.to_string())?;
    let shipped = identification.shipped_model().map_err(|e| e.to_string())?;
    let model = PlantModel { locals: shipped.locals, validity: shipped.validity, delays: shipped.delays, y_offset: identification.y_offset };
    let validity = controller_validity();
    let (step, spec, scenarios) = (StepSpec::HEATER, LoopSpec::HEATER, tuning_scenarios(StepSpec::HEATER.sample_time));
    let (map, _) = model.fit_steady_state_map(step.limits)?;
    let first = tune_pid(&identification.single.model, [1.0, 4.0], &step);
    let (single, single_cost) = tune_single(&model, &scenarios, &spec, [first.kp, first.ki, first.kd], step.limits);
    std::fs::create_dir_all(&cli.out).map_err(|e| format!("{}: {e}", cli.out.display()))?;
    let write = |name: &str, gains: &[[f64; 3]], blending: Blending, schedule: Schedule, cost: f64| -> Result<(), String> {
        let controllers = gains
            .iter()
            .zip(&validity.centres)
            .enumerate()
            .map(|(i, (g, c))| {
                let f = PidFilter::from_gains(g[0], g[1], g[2], step.sample_time);
                LocalControllerConfig { name: format!("D{}", i + 1), u_c: c[0], v_c: c[1], a: f.a, b: f.b }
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
            scheduling: schedule.scheduling,
            feedforward: schedule.feedforward,
            steady_state: schedule.map,
            controllers,
        };
        let path = cli.out.join(format!("{name}.json"));
        std::fs::write(&path, serde_json::to_string_pretty(&config).map_err(|e| e.to_string())?).map_err(|e| format!("{}: {e}", path.display()))?;
        println!("{name}: nominal cost {cost:.2}");
        Ok(())
    };
    println!("single PID: nominal cost {single_cost:.2}");
    for (blending, scheduling, feedforward) in VARIANTS {
        let schedule = Schedule { scheduling, map, feedforward };
        let (gains, cost) = tune_blend(&model, &scenarios, &spec, single, step.limits, &validity, blending, schedule);
        let name = format!("{}_{}_{}", blending.name(), scheduling.name(), if feedforward { "feedforward" } else { "feedback" });
        write(&name, &gains, blending, schedule, cost)?;
    }
    Ok(())
}

fn main() -> ExitCode {
    match run(&Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::FAILURE
        }
    }
}
