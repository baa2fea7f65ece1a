//! Times the full 300 s closed loop (3000 steps, two FMUs through their C ABI) in the Rust
//! master, for each controller; prints the median and the cost per step.
//!
//! Run: `cargo bench -p closed-loop --bench closed_loop` (after `cargo xtask package`).

use std::time::Instant;

use closed_loop::{Loop, CASES, PAPER};

const RUNS: usize = 51;

fn main() {
    let dist = master::dist();
    for case in &CASES {
        let l = Loop::load(&dist, "HeatingPlant", case).expect("the FMUs load");
        let mut times: Vec<f64> = (0..RUNS)
            .map(|_| {
                let start = Instant::now();
                std::hint::black_box(l.run(&PAPER).expect("the loop runs"));
                start.elapsed().as_secs_f64()
            })
            .collect();
        times.sort_by(f64::total_cmp);
        let median = times[RUNS / 2];
        println!(
            "{}: 300 s closed loop ({} steps, plant + controller FMUs): median {:.3} ms, min {:.3} ms, {:.0} ns per step",
            case.name,
            PAPER.steps,
            median * 1e3,
            times[0] * 1e3,
            median * 1e9 / PAPER.steps as f64
        );
    }
}
