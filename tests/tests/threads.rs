//! Several instances of one FMU in one process, each stepped on its own thread,
//! do not interfere: each gives bit for bit what it gives alone.

use master::{fmu_file, Instance, Library, OK};

const U: u32 = 0;
const V: u32 = 1;
const Y: u32 = 2;

/// A run of 2000 steps with inputs that depend on the seed; returns y after every step.
fn run(lib: &Library, seed: u64) -> Vec<f64> {
    let mut instance = Instance::initialised(lib);
    let mut ys = Vec::with_capacity(2000);
    for k in 0..2000u64 {
        let phase = (k * (seed + 1)) as f64 * 0.01;
        let inputs = [1.0 + 0.9 * phase.sin(), 4.0 + 0.9 * (phase * 0.7).cos()];
        assert_eq!(instance.set_reals(&[U, V], &inputs), OK);
        assert_eq!(
            instance.do_step(k as f64 * 0.1, 0.1),
            OK,
            "{:?}",
            instance.messages()
        );
        let mut y = [0.0];
        assert_eq!(instance.get_reals(&[Y], &mut y), OK);
        ys.push(y[0]);
    }
    ys
}

#[test]
fn instances_on_threads_do_not_interfere() {
    let lib = Library::load(&fmu_file("ArmaxPlant")).unwrap();
    let alone: Vec<Vec<f64>> = (0..4).map(|seed| run(&lib, seed)).collect();
    assert_ne!(
        alone[0], alone[1],
        "different inputs must give different outputs"
    );
    let together: Vec<Vec<f64>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..4)
            .map(|seed| {
                scope.spawn({
                    let lib = &lib;
                    move || run(lib, seed)
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert_eq!(together, alone);
}
