//! One co-simulation cycle through the C ABI of the packaged plant FMUs (ArmaxPlant, and
//! NarmaxPlant with its shipped local models), beside the C Reference FMU Feedthrough of
//! the same shape (two Float64 inputs, two outputs, nothing computed) from the outside
//! judges' folder: set two Real inputs, fmi2DoStep, get two Real outputs, called through
//! function pointers from the loaded library exactly as a master does. The three are
//! measured batch by batch in turn, so that the host's noise falls on each alike; prints
//! the median and spread of each and the ratio of its median to Feedthrough's.
//!
//! Run: `taskset -c 1 cargo bench -p integration-tests --bench cycle` (after `cargo xtask
//! package`; `THERMO_TOOLS_DIR` if the judges are not in ../shared/tools).

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use master::{fmu_file, Instance, Library};

const BATCHES: usize = 201;
const CYCLES_PER_BATCH: usize = 20_000;

/// An FMU under measurement, and its input and output value references.
struct Subject {
    name: &'static str,
    file: PathBuf,
    inputs: [u32; 2],
    outputs: [u32; 2],
}

fn feedthrough() -> PathBuf {
    let tools = std::env::var_os("THERMO_TOOLS_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/tools"))
        });
    tools.join("reference-fmus/Feedthrough.fmu")
}

fn main() {
    // Every plant FMU has `u`, `v` at Real value references 0, 1 and `y`, `T` at 2, 3;
    // Feedthrough passes Float64_continuous_input (7) to its output (8), and the discrete
    // input (9) to its output (10).
    let subjects = [
        Subject {
            name: "ArmaxPlant",
            file: fmu_file("ArmaxPlant"),
            inputs: [0, 1],
            outputs: [2, 3],
        },
        Subject {
            name: "NarmaxPlant",
            file: fmu_file("NarmaxPlant"),
            inputs: [0, 1],
            outputs: [2, 3],
        },
        Subject {
            name: "Feedthrough (C Reference FMU)",
            file: feedthrough(),
            inputs: [7, 9],
            outputs: [8, 10],
        },
    ];
    let libraries: Vec<Library> = subjects
        .iter()
        .map(|s| Library::load(&s.file).unwrap_or_else(|e| panic!("{}: {e}", s.file.display())))
        .collect();
    let mut instances: Vec<Instance> = libraries.iter().map(Instance::initialised).collect();
    let mut times = vec![0.0; subjects.len()];
    let mut values = [0.0; 2];
    let mut batch = |i: usize, subject: &Subject, instance: &mut Instance, cycles: usize| {
        let start = Instant::now();
        for k in 0..cycles {
            let u = [1.0 + 0.5 * ((k & 7) as f64 / 7.0), 4.0];
            instance.set_reals(&subject.inputs, black_box(&u));
            instance.do_step(times[i], 0.1);
            times[i] += 0.1;
            instance.get_reals(&subject.outputs, &mut values);
            black_box(values);
        }
        start.elapsed().as_nanos() as f64 / cycles as f64
    };
    for (i, (subject, instance)) in subjects.iter().zip(&mut instances).enumerate() {
        batch(i, subject, instance, 100_000);
    }
    let mut per_cycle_ns = vec![Vec::with_capacity(BATCHES); subjects.len()];
    for _ in 0..BATCHES {
        for (i, (subject, instance)) in subjects.iter().zip(&mut instances).enumerate() {
            per_cycle_ns[i].push(batch(i, subject, instance, CYCLES_PER_BATCH));
        }
    }
    for list in &mut per_cycle_ns {
        list.sort_by(f64::total_cmp);
    }
    let at = |list: &[f64], q: f64| list[((BATCHES - 1) as f64 * q).round() as usize];
    let reference = at(&per_cycle_ns[subjects.len() - 1], 0.5);
    for (subject, list) in subjects.iter().zip(&per_cycle_ns) {
        println!(
            "{} cycle (fmi2SetReal x2, fmi2DoStep, fmi2GetReal x2) through the C ABI: median {:.1} ns, min {:.1} ns, p90 {:.1} ns, {:.2}x Feedthrough's median ({BATCHES} batches of {CYCLES_PER_BATCH}, in turn)",
            subject.name,
            at(list, 0.5),
            at(list, 0.0),
            at(list, 0.9),
            at(list, 0.5) / reference
        );
    }
}
