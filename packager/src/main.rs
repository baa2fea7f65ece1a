//! The workspace's task runner, invoked as `cargo xtask <task>`.

mod documentation;
mod fmus;
mod identified;
mod package;
mod test_suite;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "cargo xtask", about = "Build, package and test the thermal multiple-model FMUs")]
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
    },
    /// Set up the test tools (libclang, Python venv) and run the Rust and Python suites
    Test {
        #[arg(long, default_value = "dist")]
        dist: PathBuf,
    },
}

fn main() -> ExitCode {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().expect("packager/ is inside the workspace").to_owned();
    let absolute = |dist: PathBuf| if dist.is_absolute() { dist } else { root.join(dist) };
    let result = match Cli::parse().task {
        Task::Package { dist } => package::package(&root, &absolute(dist)).map(|_| ()).map_err(|e| e.to_string()),
        Task::Test { dist } => test_suite::run_all(&root, &absolute(dist)).map_err(|e| e.to_string()),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::FAILURE
        }
    }
}
