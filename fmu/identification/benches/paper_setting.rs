//! Times the identification of the paper's setting: a single ARX model and four local
//! ARX models fitted by QR least squares on 10,000-sample experiments, then the 41 x 41
//! sigma grid, each point a 10,000-sample simulation of the blended model. Single-threaded.
//!
//! It then runs the same computation in numpy (`benches/paper_setting.py`, with the same
//! data written to CSV) if `.venv/bin/python` exists, and prints both times and both answers.
//!
//! Run: `cargo bench -p identification --bench paper_setting` (after `cargo xtask test` made the venv).

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use identification::multiple::{sigma_grid, PAPER_REGIMES};
use identification::pipeline::{default_sigmas, Experiments, Setting};
use identification::{fit_arx, Orders};
use thermal_physics::PlantParameters;

const ORDERS: Orders = Orders { na: 2, nb: [2, 2], nk: [4, 6], nc: 0 };
const RUNS: usize = 5;

fn main() {
    let setting = Setting::paper(PlantParameters::default());
    let data = Experiments::generate(&setting).expect("the default plant is valid");
    let centres: Vec<[f64; 2]> = PAPER_REGIMES.iter().map(|r| r.centre()).collect();
    let sigmas = default_sigmas();
    let mut times = Vec::new();
    let mut answer = (0.0, 0.0, 0.0);
    for _ in 0..RUNS {
        let start = Instant::now();
        let single = fit_arx(&[&data.estimation], ORDERS, 1.0, "single").unwrap();
        let locals: Vec<_> = data.regimes.iter().map(|r| fit_arx(&[r], ORDERS, 1.0, "local").unwrap().model).collect();
        let grid = sigma_grid(&locals, &centres, &data.validation, 1.0, &sigmas, &sigmas);
        times.push(start.elapsed().as_secs_f64());
        std::hint::black_box(&single);
        answer = grid.best;
    }
    times.sort_by(f64::total_cmp);
    println!(
        "Rust:  paper setting (1 + 4 ARX fits, 41 x 41 sigma grid, 10,000 samples): median {:.3} s, min {:.3} s over {RUNS} runs; best sigma ({:.3}, {:.3}), NRMSE {:.6}",
        times[RUNS / 2], times[0], answer.0, answer.1, answer.2
    );

    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let python = root.join(".venv/bin/python");
    if !python.exists() {
        println!("numpy: skipped ({} is missing; `cargo xtask test` creates it)", python.display());
        return;
    }
    let folder = tempfile::tempdir().expect("a temporary folder");
    let files = [("estimation", &data.estimation), ("validation", &data.validation)]
        .into_iter()
        .chain(data.regimes.iter().enumerate().map(|(i, r)| (["regime1", "regime2", "regime3", "regime4"][i], r)));
    for (name, experiment) in files {
        std::fs::write(folder.path().join(format!("{name}.csv")), experiment.to_csv()).unwrap();
    }
    let status = Command::new(python)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/paper_setting.py"))
        .arg(folder.path())
        .status()
        .expect("python runs");
    assert!(status.success(), "the numpy implementation failed");
}
