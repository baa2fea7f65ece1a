//! `cargo run --release -p integration-tests --bin random-calls -- [--calls N] [--seed S] [--fmu NAME]`:
//! the long run of the random-call tester (10 million calls per FMU by default) on every FMU
//! in `dist/` (or `$THERMO_DIST`), printing calls per second and each finding, shrunk.
//! Exits with status 1 when anything was found.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use clap::Parser;
use integration_tests::random_calls::run;
use integration_tests::raw::{packaged, RawFmu};

#[derive(Parser)]
#[command(
    about = "Random fmi2 call sequences on the packaged FMUs, checked against the FMI 2.0 state machine"
)]
struct Cli {
    /// Calls per FMU
    #[arg(long, default_value_t = 10_000_000)]
    calls: u64,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Only this FMU (its model name)
    #[arg(long)]
    fmu: Option<String>,
    /// Where the packaged FMUs are (default: $THERMO_DIST or dist/)
    #[arg(long)]
    dist: Option<PathBuf>,
    /// Stop an FMU's run after this many findings
    #[arg(long, default_value_t = 5)]
    max_findings: usize,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let dist = cli.dist.unwrap_or_else(master::dist);
    let Ok(paths) = packaged(&dist) else {
        eprintln!(
            "error: cannot read {}: run `cargo xtask package` first",
            dist.display()
        );
        return ExitCode::from(2);
    };
    let mut found = 0;
    for path in paths {
        let fmu = match RawFmu::load(&path) {
            Ok(fmu) => fmu,
            Err(message) => {
                eprintln!("error: {message}");
                return ExitCode::from(2);
            }
        };
        if cli.fmu.as_ref().is_some_and(|name| *name != fmu.name) {
            continue;
        }
        let start = Instant::now();
        let report = run(&fmu, cli.seed, cli.calls, cli.max_findings);
        let seconds = start.elapsed().as_secs_f64();
        println!(
            "{:<26} {:>10} calls {:>8} instance lifetimes {:>8.1} s {:>10.0} calls/s {} findings",
            fmu.name,
            report.calls,
            report.lives,
            seconds,
            report.calls as f64 / seconds,
            report.findings.len()
        );
        for finding in &report.findings {
            println!("{finding}");
        }
        found += report.findings.len();
    }
    if found == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}
