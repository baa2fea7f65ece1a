//! One co-simulation cycle through the C ABI of the packaged plant FMUs (ArmaxPlant, and
//! NarmaxPlant with four local models): set two Real inputs,
//! fmi2DoStep, get two Real outputs, called through function pointers from the loaded
//! library exactly as a master does. Prints the median and spread over many batches.
//!
//! Run: `cargo bench -p integration-tests --bench cycle` (after `cargo xtask package`).

use std::hint::black_box;
use std::time::Instant;

use master::{fmu_file, Instance, Library};

const BATCHES: usize = 201;
const CYCLES_PER_BATCH: usize = 20_000;

fn main() {
    for name in ["ArmaxPlant", "NarmaxPlant"] {
        measure(name);
    }
}

/// Every plant FMU has `u`, `v` at Real value references 0, 1 and `y`, `T` at 2, 3.
fn measure(name: &str) {
    let lib = Library::load(&fmu_file(name)).unwrap();
    let mut instance = Instance::initialised(&lib);
    let (inputs, outputs) = ([0u32, 1], [2u32, 3]);
    let mut values = [0.0; 2];
    let mut t = 0.0;
    let mut cycle = |k: usize| {
        let u = [1.0 + 0.5 * ((k & 7) as f64 / 7.0), 4.0];
        instance.set_reals(&inputs, black_box(&u));
        instance.do_step(t, 0.1);
        t += 0.1;
        instance.get_reals(&outputs, &mut values);
        black_box(values);
    };
    for k in 0..100_000 {
        cycle(k);
    }
    let mut per_cycle_ns: Vec<f64> = (0..BATCHES)
        .map(|_| {
            let start = Instant::now();
            for k in 0..CYCLES_PER_BATCH {
                cycle(k);
            }
            start.elapsed().as_nanos() as f64 / CYCLES_PER_BATCH as f64
        })
        .collect();
    per_cycle_ns.sort_by(f64::total_cmp);
    let at = |q: f64| per_cycle_ns[((BATCHES - 1) as f64 * q).round() as usize];
    println!(
        "{name} cycle (fmi2SetReal x2, fmi2DoStep, fmi2GetReal x2) through the C ABI: median {:.1} ns, min {:.1} ns, p90 {:.1} ns ({BATCHES} batches of {CYCLES_PER_BATCH})",
        at(0.5),
        at(0.0),
        at(0.9)
    );
}
