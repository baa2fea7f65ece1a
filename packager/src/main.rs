//! The workspace's task runner, invoked as `cargo xtask <task>`.

mod card;
mod card_acceptance;
mod commission;
mod design_cache;
mod documentation;
mod fmus;
mod identified;
mod identify;
mod package;
mod setup;
mod ssp;
mod test_suite;
mod vendor;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "cargo xtask",
    about = "Build, package and test the thermal multiple-model FMUs"
)]
struct Cli {
    #[command(subcommand)]
    task: Task,
}

#[derive(Subcommand)]
enum Task {
    /// Build every FMU in release and write dist/<Name>.fmu
    Package {
        /// Where to write the .fmu files
        #[arg(long, default_value = "dist")]
        dist: PathBuf,
        /// Build for this machine only, not also for win64 (a quick local loop)
        #[arg(long)]
        host_only: bool,
        /// Identify and design again even if the cache holds today's results
        #[arg(long)]
        fresh: bool,
    },
    /// Make the Python virtual environment .venv with the pinned requirements (fmpy, numpy,
    /// scipy, matplotlib, tqdm, dask ...) that the Python examples and tests run in, unless
    /// it has exactly them already
    Venv,
    /// Set up the test tools (libclang, Python venv) and run the Rust and Python suites
    Test {
        #[arg(long, default_value = "dist")]
        dist: PathBuf,
    },
    /// Identify single and multiple models (the paper's sections 3.2 to 4): from
    /// experiments generated on the heating plant, or from logs (CSV: time,u,v,y)
    Identify {
        /// Where to write the parameter files, the experiments, the report and its figures
        #[arg(long, default_value = "dist/identification")]
        out: PathBuf,
        /// Heating-plant parameter file (JSON as in the HeatingPlant FMU's resources) to generate the experiments on
        #[arg(long, conflicts_with = "estimation")]
        plant: Option<PathBuf>,
        /// Full-range estimation log (instead of generated experiments)
        #[arg(long, requires_all = ["validation", "regime"])]
        estimation: Option<PathBuf>,
        /// Full-range validation log
        #[arg(long, requires = "estimation")]
        validation: Option<PathBuf>,
        /// One log per regime, in the order of regimes 1 to 4 (give --regime four times)
        #[arg(long, requires = "estimation")]
        regime: Vec<PathBuf>,
        /// Orders instead of the AIC choice: na,nb,nk_u,nk_v,nc
        #[arg(long, value_parser = parse_orders)]
        orders: Option<identification::Orders>,
    },
    /// Commission a rig: run the identification's experiments on it, identify its multiple
    /// model, design every controller on that model, package them into --out, and measure
    /// them and the factory set on the rig with the judge (report.md); exit non-zero when a
    /// target is missed
    Commission {
        /// The rig's physics: a JSON object of HeatingPlant parameter names and numbers
        /// ({"C": 62, "G": 21, "noise_std": 0.004}); missing keys keep the shipped values.
        /// On a real card, what is known of its rig: the acceptance runs on it in simulation
        #[arg(long)]
        rig: PathBuf,
        /// Where to write the FMUs, the logs, the acceptance runs and report.md
        #[arg(long, default_value = "dist/commissioned/rig")]
        out: PathBuf,
        /// The factory set measured beside the commissioned one
        #[arg(long, default_value = "dist")]
        factory: PathBuf,
        /// Identify from the logs in this folder instead of running the experiments: the whole
        /// plan's (as this command or examples/commission.py writes them; the same files as
        /// running it here), else estimation.csv, validation.csv and regime1.csv ..
        /// regime4.csv (CSV time,u,v,y)
        #[arg(long)]
        from_logs: Option<PathBuf>,
        /// Design on this multiple model instead of identifying one: a NARMAX parameter file
        /// (as NarmaxPlant.fmu's resources/parameters.json), identified elsewhere
        #[arg(long, conflicts_with = "from_logs")]
        from_model: Option<PathBuf>,
        /// Write the plan (each experiment's inputs, rig file and HwBridge start values) into
        /// --out/plan for another master to run (examples/commission.py), and stop
        #[arg(long, conflicts_with_all = ["from_logs", "from_model"])]
        write_plan: bool,
        /// Package the commissioned FMUs for this machine only, not also for win64
        #[arg(long)]
        host_only: bool,
        /// Run as root all the same (refused otherwise: a rig needs only its device node)
        #[arg(long)]
        allow_root: bool,
        /// HwBridge's backend: emulated (its card in this process, the rig file's physics
        /// behind it), or a card whose fan the operator sets by hand when asked (standard
        /// input: Enter once the card reads the fan asked for), on which the experiments and
        /// the acceptance run (with --from-logs or --from-model, the acceptance alone): socket
        /// (a card served by hw-rig-emulator), port or comedi (a PCL-818HG)
        #[arg(long, default_value = "emulated", value_parser = ["emulated", "socket", "port", "comedi"])]
        backend: String,
        /// HwBridge's device: empty for the backend's usual one (/dev/port, /dev/comedi0);
        /// unix:PATH or tcp:127.0.0.1:PORT for socket
        #[arg(long, default_value = "")]
        device: String,
        /// Another start value of HwBridge's for the card, NAME=VALUE (base_address=0x300,
        /// comedi_ao_channel=1, over_temperature=70, guardian=PATH ...); repeatable
        #[arg(long, value_name = "NAME=VALUE")]
        bridge: Vec<String>,
        /// The plan for a fan knob set by hand, each fan voltage held at least 60 s (the
        /// heater's excitation as planned), on the emulated card too, to rehearse it; a card
        /// whose fan is set by hand always has it
        #[arg(long)]
        hand_plan: bool,
        /// How near the fan the card reads must be to the plan's before an experiment starts
        /// on a card whose fan is set by hand (V)
        #[arg(long, default_value_t = 0.1)]
        fan_tolerance: f64,
        /// Pace the experiments in real time through HwBridge, this many rig seconds per
        /// wall-clock second, within HwBridge's real_time_factor range (default: real time
        /// off on the emulated card, as fast as it computes; 1 on a real one)
        #[arg(long)]
        real_time_factor: Option<f64>,
        /// A fault for HwBridge's emulated card to inject into every experiment run
        /// (its emulator_fault: int_stuck_low, wrong_channel, stuck_bit, sensor_unplugged or overheating)
        #[arg(long, default_value = "none", conflicts_with_all = ["from_logs", "from_model"])]
        emulator_fault: String,
        /// Samples of each experiment, 1000 to 50000 (the paper's 10000 at 0.1 s: 17 min
        /// each, 6.4 h of rig time for the plan; the shaped validations take 0.6 of it). A
        /// shorter plan identifies less well: docs/commissioning.md says how much
        #[arg(long, default_value_t = 10_000, value_parser = clap::value_parser!(u32).range(1000..=50_000), conflicts_with = "from_model")]
        samples: u32,
    },
    /// ARX identification on DaISy's dryer.dat (a real PT326 air heater): estimated on the
    /// first half, validated on the second; prints orders, delay, parameters, poles and fit
    Dryer {
        /// The folder holding dryer.dat (default: $THERMO_DATA_DIR, else ../shared/data beside the checkout)
        #[arg(long)]
        data: Option<PathBuf>,
    },
}

/// The largest order or delay `--orders` takes: each regressor column is a pass over the
/// data, and an order of 100,000 ran for minutes without a word.
const MAX_ORDER: usize = 20;

fn parse_orders(text: &str) -> Result<identification::Orders, String> {
    let numbers: Vec<usize> = text
        .split(',')
        .map(|n| {
            n.trim()
                .parse()
                .map_err(|_| format!("{n:?} is not a whole number"))
        })
        .collect::<Result<_, _>>()?;
    match numbers[..] {
        _ if numbers.iter().any(|&n| n > MAX_ORDER) => {
            Err(format!("each order and delay is at most {MAX_ORDER} samples (the models of a heater need 1 to 3 and delays under 10); got {text}"))
        }
        [na, nb, nk_u, nk_v, nc] if nb > 0 => Ok(identification::Orders { na, nb: [nb, nb], nk: [nk_u, nk_v], nc }),
        _ => Err("expected na,nb,nk_u,nk_v,nc with nb >= 1, say 2,2,4,6,2".to_owned()),
    }
}

fn targets(host_only: bool) -> package::Targets {
    if host_only {
        package::Targets::HostOnly
    } else {
        package::Targets::HostAndWin64
    }
}

fn main() -> ExitCode {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("packager/ is inside the workspace")
        .to_owned();
    let absolute = |dist: PathBuf| {
        if dist.is_absolute() {
            dist
        } else {
            root.join(dist)
        }
    };
    let result = match Cli::parse().task {
        Task::Package {
            dist,
            host_only,
            fresh,
        } => package::package(&root, &absolute(dist), targets(host_only), fresh)
            .map(|_| ())
            .map_err(|e| e.to_string()),
        Task::Venv => test_suite::ensure_venv(&root)
            .map(|python| println!("{}", python.display()))
            .map_err(|e| e.to_string()),
        Task::Test { dist } => {
            test_suite::run_all(&root, &absolute(dist)).map_err(|e| e.to_string())
        }
        Task::Identify {
            out,
            plant,
            estimation,
            validation,
            regime,
            orders,
        } => {
            let source = match (estimation, validation) {
                (Some(estimation), Some(validation)) => Ok(identify::Source::Logs {
                    estimation,
                    validation,
                    regimes: regime,
                }),
                _ => {
                    let file = plant.unwrap_or_else(|| root.join(identified::HEATING_PLANT));
                    identified::read_plant(&file).map(identify::Source::Plant)
                }
            };
            source.and_then(|source| identify::run(&root, source, orders, &absolute(out)))
        }
        Task::Commission {
            allow_root: false, ..
        } if hw_bridge::privilege::running_as_root() => {
            Err(hw_bridge::privilege::ROOT_REFUSAL.to_owned())
        }
        Task::Commission {
            rig,
            out,
            factory,
            from_logs,
            write_plan,
            from_model,
            host_only,
            allow_root: _,
            backend,
            device,
            bridge,
            fan_tolerance,
            hand_plan,
            real_time_factor,
            emulator_fault,
            samples,
        } => {
            let job = commission::Commission {
                card: card::CardRun {
                    backend,
                    device,
                    real_time_factor,
                    fault: emulator_fault,
                    bridge,
                    fan_tolerance,
                    guardian: None,
                    hand_plan,
                },
                rig: absolute(rig),
                out: absolute(out),
                factory: absolute(factory),
                from_logs: from_logs.map(absolute),
                write_plan,
                from_model: from_model.map(absolute),
                targets: targets(host_only),
                samples: samples as usize,
            };
            commission::run(&root, &job)
        }
        Task::Dryer { data } => {
            let folder = data
                .or_else(|| std::env::var_os("THERMO_DATA_DIR").map(PathBuf::from))
                .unwrap_or_else(|| root.join("../shared/data"));
            identify::dryer(&folder.join("dryer.dat"))
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::FAILURE
        }
    }
}
