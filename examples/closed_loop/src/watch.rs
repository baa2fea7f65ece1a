//! `--scope PORT`: the Fig. 10 loop of the tuned multiple-model controller with Scope.fmu
//! attached (setpoint, temperature, heater and fan voltage, the controller's weights),
//! paced at `speed` times the wall clock so that a browser at `http://127.0.0.1:PORT/`
//! watches it run. Each step is the experiment's ([`closed_loop::Loop::run_observed`]); the
//! scope gets what the master set and read, and steps last.

use std::path::Path;
use std::time::{Duration, Instant};

use closed_loop::{live_scope, Loop, CASES, PAPER, SAMPLE_TIME};
use master::{Library, MasterError};

/// The scope's inputs `in1` .. `in8`: label, unit, plot.
const CHANNELS: [(&str, &str, i32); 8] = [
    ("r", "V", 1),
    ("y", "V", 1),
    ("u", "V", 2),
    ("v", "V", 2),
    ("w1", "", 3),
    ("w2", "", 3),
    ("w3", "", 3),
    ("w4", "", 3),
];

/// Runs the loop once with the scope on `port`; `speed` 0 runs it as fast as it goes.
pub fn watch(dist: &Path, plant_name: &str, port: u16, speed: f64) -> Result<(), MasterError> {
    let tuned = CASES
        .iter()
        .find(|case| case.name == "multiple_model_tuned")
        .expect("a shipped case");
    let closed_loop = Loop::load(dist, plant_name, tuned)?;
    let s = Library::load(&dist.join("Scope.fmu"))?;
    let (mut scope, scope_inputs) = live_scope(
        &s,
        port,
        &format!("Fig. 10 closed loop, {plant_name} (Rust master)"),
        &CHANNELS,
    )?;
    println!("watch the loop at http://127.0.0.1:{port}/ ({} s of the scenario at {speed} times the wall clock)", PAPER.steps as f64 * SAMPLE_TIME);
    let started = Instant::now();
    closed_loop.run_observed(
        &PAPER,
        &["w1", "w2", "w3", "w4"],
        |k, (&[t, r, y, u, v], weights)| {
            scope.set(
                &scope_inputs,
                &[r, y, u, v, weights[0], weights[1], weights[2], weights[3]],
            )?;
            scope.step(t, SAMPLE_TIME)?;
            if speed > 0.0 {
                let deadline =
                    started + Duration::from_secs_f64((k + 1) as f64 * SAMPLE_TIME / speed);
                std::thread::sleep(deadline.saturating_duration_since(Instant::now()));
            }
            Ok(())
        },
    )?;
    println!(
        "done in {:.1} s; the page keeps what it shows",
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
