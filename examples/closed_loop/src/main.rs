//! `cargo run --release -p closed-loop`: the closed-loop experiment of Fig. 10 and 11 (and
//! the settling scenario) for every case, writing `<scenario>_<case>.csv`,
//! `<scenario>.png` (Fig. 11) and `table.md` into `--out`. With `--scope PORT`, instead,
//! the Fig. 10 loop with Scope.fmu attached, to watch live in a browser.

use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use closed_loop::{Loop, Scenario, Trace, CASES, PAPER, SETTLING};
use figures::{register_font, stacked, Panel};

mod watch;

#[derive(Parser)]
#[command(about = "The paper's closed-loop experiment (Fig. 10, 11) on the packaged FMUs")]
struct Cli {
    /// Where the packaged FMUs are
    #[arg(long, default_value = "dist")]
    dist: PathBuf,
    /// Where to write the CSV files, the figure and the table
    #[arg(long, default_value = "dist/closed_loop")]
    out: PathBuf,
    /// The plant FMU in the loop
    #[arg(long, default_value = "HeatingPlant")]
    plant: String,
    /// Instead of the experiment: time the Fig. 10 loop of each case this many times
    /// (instantiation and 3000 steps) and print the median wall time of each
    #[arg(long, value_name = "RUNS")]
    time: Option<usize>,
    /// Instead of the experiment: the Fig. 10 loop of the tuned multiple-model controller
    /// with Scope.fmu on this port, to watch at http://127.0.0.1:PORT/
    #[arg(long, value_name = "PORT", value_parser = clap::value_parser!(u16).range(1..))]
    scope: Option<u16>,
    /// With --scope: simulated seconds per wall-clock second (0: as fast as it goes)
    #[arg(long, default_value_t = 10.0)]
    scope_speed: f64,
}

/// The median wall time of `runs` runs of the Fig. 10 loop, per case.
fn time_loops(cli: &Cli, runs: usize) -> Result<(), String> {
    for case in &CASES {
        let l =
            Loop::load(&cli.dist, &cli.plant, case).map_err(|e| format!("{}: {e}", case.name))?;
        let mut seconds: Vec<f64> = (0..runs.max(1))
            .map(|_| {
                let start = std::time::Instant::now();
                l.run(&PAPER).map(|_| start.elapsed().as_secs_f64())
            })
            .collect::<Result<_, _>>()
            .map_err(|e| format!("{}: {e}", case.name))?;
        seconds.sort_by(f64::total_cmp);
        println!(
            "{} {} median {:.6} s over {} runs",
            cli.plant,
            case.name,
            seconds[seconds.len() / 2],
            seconds.len()
        );
    }
    Ok(())
}

fn table(scenario: &Scenario, traces: &[(&str, Trace)]) -> String {
    let mut md = String::from("| controller | step (window) | overshoot % | rise time s | settling time s | steady-state error % | IAE V s | ISE V^2 s |\n|---|---|---|---|---|---|---|---|\n");
    for (name, trace) in traces {
        for (i, m) in trace.step_measures(scenario).iter().enumerate() {
            let (from, to, window) = (
                scenario.setpoints[i].1,
                scenario.setpoints[i + 1].1,
                scenario.windows[i],
            );
            let _ = writeln!(
                md,
                "| {name} | {from} -> {to} V ({} to {} s) | {:.1} | {:.1} | {:.1} | {:.2} | {:.3} | {:.4} |",
                window.0, window.1, m.overshoot_percent, m.rise_time, m.settling_time, m.steady_state_error_percent, m.iae, m.ise
            );
        }
    }
    md
}

fn run(cli: &Cli) -> Result<(), String> {
    if let Some(runs) = cli.time {
        return time_loops(cli, runs);
    }
    if let Some(port) = cli.scope {
        return watch::watch(&cli.dist, &cli.plant, port, cli.scope_speed)
            .map_err(|e| e.to_string());
    }
    std::fs::create_dir_all(&cli.out).map_err(|e| format!("{}: {e}", cli.out.display()))?;
    register_font()?;
    let mut tables = String::new();
    for scenario in [&PAPER, &SETTLING] {
        let mut traces = Vec::new();
        for case in &CASES {
            let trace = Loop::load(&cli.dist, &cli.plant, case)
                .and_then(|l| l.run(scenario))
                .map_err(|e| format!("{}: {e}", case.name))?;
            let path = cli.out.join(format!("{}_{}.csv", scenario.name, case.name));
            std::fs::write(&path, trace.to_csv())
                .map_err(|e| format!("{}: {e}", path.display()))?;
            traces.push((case.name, trace));
        }
        let t = traces[0].1.t.clone();
        let mut outputs: Vec<(&str, &[f64])> =
            traces.iter().map(|(n, tr)| (*n, tr.y.as_slice())).collect();
        outputs.push(("setpoint r", &traces[0].1.r));
        let inputs: Vec<(&str, &[f64])> =
            traces.iter().map(|(n, tr)| (*n, tr.u.as_slice())).collect();
        let title = format!(
            "closed-loop responses on {}, scenario {}",
            cli.plant, scenario.name
        );
        stacked(
            &cli.out.join(format!("{}.png", scenario.name)),
            &t,
            "time (s)",
            &[
                Panel {
                    title: &title,
                    y_label: "y (V)",
                    curves: outputs,
                },
                Panel {
                    title: "control signal",
                    y_label: "u (V)",
                    curves: inputs,
                },
                Panel {
                    title: "fan voltage (disturbance)",
                    y_label: "v (V)",
                    curves: vec![("v", &traces[0].1.v)],
                },
            ],
        )?;
        tables.push_str(&format!(
            "\n## Scenario {}\n\n{}",
            scenario.name,
            table(scenario, &traces)
        ));
    }
    std::fs::write(cli.out.join("table.md"), &tables).map_err(|e| e.to_string())?;
    print!("{tables}");
    println!("written to {}", cli.out.display());
    Ok(())
}

fn main() -> ExitCode {
    closed_loop::exit_code(run(&Cli::parse()))
}
