//! `hw-rig-emulator`: the PCL-818HG's register-level emulator with the heating plant inside,
//! as a process of its own, served to the `socket` backend (and its guardian) on a Unix
//! socket or loopback TCP. The rig runs in real time (or at `--factor`) whatever its clients
//! do, and `--trace` records every access with the accessing process's pid. With
//! `--knob-stdin` each line of standard input turns the fan knob, as an operator turns it.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use hw_bridge::backends::socket::Address;
use hw_bridge::emulator::{read_rig, EmulatedRig, EmulatorSettings, Fault, Wiring};
use hw_bridge::emulator_server::{serve, Knob, Listener, ServerSettings};
use hw_bridge::ranges::OutputRange;
use thermal_physics::{HeatingPlant, PlantParameters};

#[derive(Parser)]
#[command(
    name = "hw-rig-emulator",
    about = "The PCL-818HG card and the air heater rig, emulated in a process of their own"
)]
struct Cli {
    /// Where to serve the card: unix:PATH (a new socket file) or tcp:127.0.0.1:PORT (port 0: any free one).
    #[arg(long)]
    listen: String,
    /// Write every port access to this new CSV file (time on CLOCK_MONOTONIC, pid, direction, offset, value).
    #[arg(long)]
    trace: Option<PathBuf>,
    /// The rig's physics: a JSON object of the HeatingPlant FMU's parameter names and values
    /// ({"C": 62, "G": 21, "noise_std": 0.004}); a name left out keeps the shipped plant's value.
    #[arg(long)]
    rig: Option<PathBuf>,
    /// Simulated seconds per plant sample.
    #[arg(long, default_value_t = 0.1)]
    sample_time: f64,
    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0)]
    factor: f64,
    /// The fan knob (V), 3 to 5.
    #[arg(long, default_value_t = 4.0)]
    fan: f64,
    /// Turn the fan knob to each voltage read from standard input, one a line (3 to 5 V),
    /// as an operator turns it while the rig runs.
    #[arg(long)]
    knob_stdin: bool,
    /// The heater voltage the rig rests under before the start (V).
    #[arg(long, default_value_t = 0.0)]
    u_start: f64,
    /// INT comes this long after a conversion's trigger (s).
    #[arg(long, default_value_t = 1e-5)]
    conversion_delay: f64,
    /// A fault to inject: none, int_stuck_low, wrong_channel, stuck_bit, sensor_unplugged, overheating.
    #[arg(long, default_value = "none")]
    fault: String,
    /// The data word's bit that reads 1 under the fault stuck_bit.
    #[arg(long, default_value_t = 15)]
    stuck_bit: i64,
    /// D/A range code: 0 for 0 to 5 V, 1 for 0 to 10 V.
    #[arg(long, default_value_t = 0)]
    da_range: i64,
}

/// The fan voltage a line of standard input asks for, or why it cannot be.
fn knob_volts(line: &str) -> Result<f64, String> {
    match line.trim().parse::<f64>() {
        Ok(volts) if (3.0..=5.0).contains(&volts) => Ok(volts),
        _ => Err(format!(
            "the fan knob turns from 3 to 5 V: {:?} is not such a voltage",
            line.trim()
        )),
    }
}

/// Turns `knob` to each voltage read from standard input, until it closes.
fn turn_from_stdin(knob: Knob) {
    for line in std::io::stdin().lines().map_while(Result::ok) {
        match knob_volts(&line) {
            Ok(volts) => {
                knob.turn(volts);
                println!("hw-rig-emulator: fan knob at {volts} V");
            }
            Err(e) => eprintln!("hw-rig-emulator: {e}"),
        }
    }
}

fn run(cli: Cli) -> Result<(), String> {
    if !(cli.sample_time > 0.0
        && cli.factor > 0.0
        && cli.sample_time.is_finite()
        && cli.factor.is_finite())
    {
        return Err(format!(
            "--sample-time {} and --factor {} must both be positive",
            cli.sample_time, cli.factor
        ));
    }
    if !(3.0..=5.0).contains(&cli.fan) {
        return Err(format!("--fan {} V is outside the fan's 3 to 5 V", cli.fan));
    }
    let parameters = match &cli.rig {
        Some(path) => read_rig(path, &PlantParameters::default())?,
        None => PlantParameters::default(),
    };
    let output_range = OutputRange::from_code(cli.da_range).map_err(|e| e.to_string())?;
    let plant = HeatingPlant::at_rest(parameters, cli.sample_time, cli.u_start, cli.fan)
        .map_err(|e| e.to_string())?;
    let rig = EmulatedRig::new(EmulatorSettings {
        plant,
        wiring: Wiring {
            sensor_channel: 0,
            fan_channel: 1,
        },
        output_range,
        conversion_delay: Duration::try_from_secs_f64(cli.conversion_delay)
            .map_err(|e| format!("--conversion-delay {}: {e}", cli.conversion_delay))?,
        fault: Fault::parse(&cli.fault, cli.stuck_bit)?,
        fan_setting: cli.fan,
        trace_file: None,
    });
    let trace = match &cli.trace {
        Some(path) => Some(
            files::create_new(path, false)
                .map_err(|e| format!("cannot create --trace {}: {e}", path.display()))?,
        ),
        None => None,
    };
    let (listener, serving) = match Address::parse(&cli.listen)? {
        Address::Unix(path) => {
            let listener = std::os::unix::net::UnixListener::bind(&path)
                .map_err(|e| format!("cannot listen on unix:{path}: {e}"))?;
            (Listener::Unix(listener), format!("unix:{path}"))
        }
        Address::Tcp(address) => {
            let listener = std::net::TcpListener::bind(address)
                .map_err(|e| format!("cannot listen on tcp:{address}: {e}"))?;
            let bound = listener.local_addr().map_err(|e| e.to_string())?;
            (Listener::Tcp(listener), format!("tcp:{bound}"))
        }
    };
    println!("hw-rig-emulator: serving {serving}");
    let knob = Knob::at(cli.fan);
    if cli.knob_stdin {
        let turned = knob.clone();
        std::thread::Builder::new()
            .name("hw-rig-emulator knob".to_owned())
            .spawn(move || turn_from_stdin(turned))
            .map_err(|e| format!("cannot start the knob's thread: {e}"))?;
    }
    serve(
        listener,
        rig,
        ServerSettings {
            sample_time: cli.sample_time,
            factor: cli.factor,
            fan: knob,
            trace,
        },
    )
    .map_err(|e| format!("serving stopped: {e}"))
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("hw-rig-emulator: {message}");
            ExitCode::FAILURE
        }
    }
}
