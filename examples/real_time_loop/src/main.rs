//! `cargo run --release -p real-time-loop`: the multiple-model controller (or the MPC, with
//! `--controller MpcController`) and HwBridge.fmu (emulated card) in real time on Fig. 10's
//! scenario, with a progress bar; writes
//! `loop.csv`, `loop.png` and `pacing.md` into `--out`; with `--scope PORT`, Scope.fmu
//! shows the loop, its lateness and overruns live in a browser.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use closed_loop::{Scenario, PAPER, SAMPLE_TIME};
use figures::{register_font, stacked, Panel};
use indicatif::{ProgressBar, ProgressStyle};
use master::Library;
use real_time_loop::{Card, Controller, Pacing, RealTimeLoop, Record, CONTROLLERS};

mod watch;

#[derive(Parser)]
#[command(
    about = "The closed loop in real time: a controller FMU and HwBridge.fmu (emulated card), Fig. 10"
)]
struct Cli {
    /// The controller FMU: MultipleModelController or MpcController
    #[arg(long, default_value = "MultipleModelController", value_parser = parse_controller)]
    controller: Controller,
    /// Where the packaged FMUs are
    #[arg(long, default_value = "dist")]
    dist: PathBuf,
    /// Where to write loop.csv, loop.png and pacing.md
    #[arg(long, default_value = "dist/real_time_loop")]
    out: PathBuf,
    /// Simulated seconds per wall-clock second (1: wall clock)
    #[arg(long, default_value_t = 1.0)]
    real_time_factor: f64,
    /// The bridge's max_lateness (wall-clock s): a later sample is an overrun, and more
    /// than its overrun_limit (10) end the run with the heater off
    #[arg(long, default_value_t = 0.01)]
    max_lateness: f64,
    /// How much of the 300 s scenario to run (s)
    #[arg(long, default_value_t = 300.0)]
    stop_time: f64,
    /// HwBridge's backend: emulated (the card inside the FMU), socket (a card served by
    /// hw-rig-emulator), port or comedi (a real PCL-818HG)
    #[arg(long, default_value = "emulated")]
    backend: String,
    /// HwBridge's device: empty for the backend's usual one; unix:PATH or tcp:127.0.0.1:PORT for socket
    #[arg(long, default_value = "")]
    device: String,
    /// Run even as root (refused otherwise: no rig needs the whole machine's rights)
    #[arg(long)]
    allow_root: bool,
    /// Attach Scope.fmu on this port: watch the loop at http://127.0.0.1:PORT/
    #[arg(long, value_name = "PORT", value_parser = clap::value_parser!(u16).range(1..))]
    scope: Option<u16>,
}

fn parse_controller(name: &str) -> Result<Controller, String> {
    CONTROLLERS
        .iter()
        .find(|c| c.name == name)
        .copied()
        .ok_or_else(|| {
            let names: Vec<&str> = CONTROLLERS.iter().map(|c| c.name).collect();
            format!(
                "{name:?} is not a controller this loop runs ({})",
                names.join(", ")
            )
        })
}

fn pacing_table(p: &Pacing) -> String {
    format!(
        "| p50 lateness (ms) | p99 lateness (ms) | max lateness (ms) | overruns | wall time (s) | simulated / factor (s) |\n|---|---|---|---|---|---|\n| {:.3} | {:.3} | {:.3} | {} | {:.2} | {:.2} |\n",
        1e3 * p.p50, 1e3 * p.p99, 1e3 * p.max, p.overruns, p.wall, p.expected_wall
    )
}

fn plot(cli: &Cli, record: &Record) -> Result<(), String> {
    register_font()?;
    let degc = |v: &[f64]| v.iter().map(|x| 20.0 * x).collect::<Vec<_>>();
    let (setpoint, temperature) = (degc(&record.r), degc(&record.y));
    let lateness: Vec<f64> = record.lateness.iter().map(|l| 1e3 * l).collect();
    let c = &cli.controller;
    let watched: Vec<(&str, &[f64])> = c
        .watched
        .iter()
        .zip(&record.watched)
        .map(|(name, column)| (*name, column.as_slice()))
        .collect();
    let title = format!(
        "setpoint and temperature ({}, HwBridge, {} card)",
        c.name, cli.backend
    );
    stacked(
        &cli.out.join("loop.png"),
        &record.t,
        "time (s)",
        &[
            Panel {
                title: &title,
                y_label: "degC",
                curves: vec![("setpoint", &setpoint), ("temperature", &temperature)],
            },
            Panel {
                title: "heater and fan voltage",
                y_label: "V",
                curves: vec![("heater u", &record.u), ("fan v (measured)", &record.v)],
            },
            Panel {
                title: c.title,
                y_label: c.unit,
                curves: watched,
            },
            Panel {
                title: "lateness of each sample",
                y_label: "ms",
                curves: vec![("lateness", &lateness)],
            },
        ],
    )
}

fn run(cli: &Cli) -> Result<(), String> {
    if hw_bridge::privilege::running_as_root() && !cli.allow_root {
        return Err(hw_bridge::privilege::ROOT_REFUSAL.to_owned());
    }
    std::fs::create_dir_all(&cli.out).map_err(|e| format!("{}: {e}", cli.out.display()))?;
    let steps = (cli.stop_time / SAMPLE_TIME).round() as usize;
    let scenario = Scenario {
        steps: steps.min(PAPER.steps),
        ..PAPER
    };
    let bar = ProgressBar::new(scenario.steps as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} samples, {elapsed} of ~{duration}")
            .map_err(|e| e.to_string())?,
    );
    let scope_library = cli
        .scope
        .map(|_| Library::load(&cli.dist.join("Scope.fmu")))
        .transpose()
        .map_err(|e| e.to_string())?;
    let mut scope = match (&scope_library, cli.scope) {
        (Some(library), Some(port)) => {
            Some(watch::Watch::start(library, port, cli.max_lateness).map_err(|e| e.to_string())?)
        }
        _ => None,
    };
    let record = RealTimeLoop::load(&cli.dist, &cli.controller)
        .and_then(|l| {
            l.run(
                &scenario,
                cli.real_time_factor,
                cli.max_lateness,
                &Card {
                    backend: cli.backend.clone(),
                    device: cli.device.clone(),
                },
                |record| {
                    bar.set_position(record.t.len() as u64);
                    scope.as_mut().map_or(Ok(()), |scope| scope.record(record))
                },
            )
        })
        .map_err(|e| e.to_string())?;
    bar.finish();
    std::fs::write(cli.out.join("loop.csv"), record.to_csv(&cli.controller))
        .map_err(|e| e.to_string())?;
    let table = pacing_table(&record.pacing(cli.real_time_factor, cli.max_lateness));
    std::fs::write(cli.out.join("pacing.md"), &table).map_err(|e| e.to_string())?;
    plot(cli, &record)?;
    print!("{table}");
    println!("written to {}", cli.out.display());
    Ok(())
}

fn main() -> ExitCode {
    closed_loop::exit_code(run(&Cli::parse()))
}
