//! Times the identification of the paper's setting on 10,000-sample experiments, Rust
//! against numpy in the same run:
//!
//! - local learning: a single ARX model and four local ARX models fitted by least
//!   squares, then the 41 x 41 sigma grid, each point a simulation of the blended model;
//! - global learning on the full 41 x 41 grid: at every point the four local models
//!   fitted together under those widths, then simulated.
//!
//! Rust runs on all cores (rayon) and on one; numpy (`benches/paper_setting.py`, on the
//! same data written to CSV) runs if `.venv/bin/python` exists. Both print their answers.
//!
//! Run: `cargo bench -p identification --bench paper_setting` (after `cargo xtask test` made the venv).

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use identification::multiple::PAPER_REGIMES;
use identification::pipeline::{default_sigmas, Experiments, Setting};
use identification::sigma_search::{global_sigma_grid, sigma_grid, SigmaGrid};
use identification::{fit_arx, Orders};
use thermal_physics::PlantParameters;

const ORDERS: Orders = Orders {
    na: 2,
    nb: [2, 2],
    nk: [4, 6],
    nc: 0,
};
const RUNS: usize = 5;

/// Median and minimum of `RUNS` runs of `run`, and its last answer.
fn time(run: &dyn Fn() -> SigmaGrid) -> (f64, f64, SigmaGrid) {
    let mut times = Vec::new();
    let mut answer = None;
    for _ in 0..RUNS {
        let start = Instant::now();
        answer = Some(run());
        times.push(start.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    (times[RUNS / 2], times[0], answer.expect("RUNS > 0"))
}

fn main() {
    let setting = Setting {
        broadband: 0,
        ..Setting::paper(PlantParameters::default())
    };
    let data = Experiments::generate(&setting).expect("the default plant is valid");
    let centres: Vec<[f64; 2]> = PAPER_REGIMES.iter().map(|r| r.centre()).collect();
    let sigmas = default_sigmas();
    let local = || {
        let single = fit_arx(&[&data.estimation], ORDERS, 1.0, "single").unwrap();
        std::hint::black_box(&single);
        let locals: Vec<_> = data
            .regimes
            .iter()
            .map(|r| fit_arx(&[r], ORDERS, 1.0, "local").unwrap().model)
            .collect();
        sigma_grid(&locals, &centres, &data.validation, 1.0, &sigmas, &sigmas)
    };
    let global = || {
        global_sigma_grid(
            &[&data.estimation],
            ORDERS,
            &centres,
            &data.validation,
            1.0,
            &sigmas,
            &sigmas,
        )
    };
    let one_thread = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a thread pool");
    let threads = rayon::current_num_threads();
    for (name, run) in [
        (
            "local learning (1 + 4 ARX fits, 41 x 41 sigma grid)",
            &local as &(dyn Fn() -> SigmaGrid + Sync),
        ),
        (
            "global learning (41 x 41 grid, a fit and a simulation per point)",
            &global,
        ),
    ] {
        let (median, min, grid) = time(run);
        let (median_1, min_1, _) = one_thread.install(|| time(run));
        println!(
            "Rust:  {name}: median {median:.3} s, min {min:.3} s on {threads} threads; median {median_1:.3} s, min {min_1:.3} s on 1 thread ({RUNS} runs); best sigma ({:.3}, {:.3}), NRMSE {:.6}",
            grid.best.0, grid.best.1, grid.best.2
        );
    }

    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let python = root.join(".venv/bin/python");
    if !python.exists() {
        println!(
            "numpy: skipped ({} is missing; `cargo xtask test` creates it)",
            python.display()
        );
        return;
    }
    let folder = tempfile::tempdir().expect("a temporary folder");
    let files = [
        ("estimation", &data.estimation),
        ("validation", &data.validation),
    ]
    .into_iter()
    .chain(
        data.regimes
            .iter()
            .enumerate()
            .map(|(i, r)| (["regime1", "regime2", "regime3", "regime4"][i], r)),
    );
    for (name, experiment) in files {
        std::fs::write(
            folder.path().join(format!("{name}.csv")),
            experiment.to_csv(),
        )
        .unwrap();
    }
    let status = Command::new(python)
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/paper_setting.py"))
        .arg(folder.path())
        .status()
        .expect("python runs");
    assert!(status.success(), "the numpy implementation failed");
}
