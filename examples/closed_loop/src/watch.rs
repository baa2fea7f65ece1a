//! `--scope PORT`: the Fig. 10 loop of the tuned multiple-model controller with Scope.fmu
//! attached (setpoint, temperature, heater and fan voltage, the controller's weights),
//! paced at `speed` times the wall clock so that a browser at `http://127.0.0.1:PORT/`
//! watches it run. Each step is the experiment's ([`closed_loop::Loop::run`]); the scope
//! gets what the master set and read, and steps last.

use std::path::Path;
use std::time::{Duration, Instant};

use closed_loop::{FAN_NOMINAL, PAPER, SAMPLE_TIME, U_START};
use master::{Instance, Library, MasterError, Start};

/// The scope's inputs `in1` .. `in8`: label, unit, plot.
const CHANNELS: [(&str, &str, i32); 8] =
    [("r", "V", 1), ("y", "V", 1), ("u", "V", 2), ("v", "V", 2), ("w1", "", 3), ("w2", "", 3), ("w3", "", 3), ("w4", "", 3)];

/// The scope's start values for `port`.
fn scope_start(port: u16, title: &str) -> Vec<(String, Start)> {
    let mut start = vec![("port".to_owned(), Start::Integer(i32::from(port))), ("title".to_owned(), Start::String(title.to_owned()))];
    for (k, (label, unit, plot)) in CHANNELS.iter().enumerate().map(|(i, c)| (i + 1, c)) {
        start.push((format!("label{k}"), Start::String((*label).to_owned())));
        start.push((format!("unit{k}"), Start::String((*unit).to_owned())));
        start.push((format!("plot{k}"), Start::Integer(*plot)));
    }
    start
}

/// Runs the loop once with the scope on `port`; `speed` 0 runs it as fast as it goes.
pub fn watch(dist: &Path, plant_name: &str, port: u16, speed: f64) -> Result<(), MasterError> {
    let p = Library::load(&dist.join(format!("{plant_name}.fmu")))?;
    let c = Library::load(&dist.join("MultipleModelController.fmu"))?;
    let s = Library::load(&dist.join("Scope.fmu"))?;
    let rest = [("u_start", U_START), ("v_start", FAN_NOMINAL), ("u", U_START), ("v", FAN_NOMINAL)];
    let mut plant = Instance::with_parameters(&p, "plant", 0.0, &rest.map(|(name, value)| (name, Start::Real(value))))?;
    let y_vr = [p.value_reference("Real", "y")?];
    let plant_inputs = [p.value_reference("Real", "u")?, p.value_reference("Real", "v")?];
    let mut y = [0.0];
    plant.get(&y_vr, &mut y)?;
    let start = [("r", PAPER.setpoint(0)), ("y", y[0]), ("v", FAN_NOMINAL), ("u_start", U_START)];
    let mut controller = Instance::with_parameters(&c, "controller", 0.0, &start.map(|(name, value)| (name, Start::Real(value))))?;
    let controller_inputs = [c.value_reference("Real", "r")?, c.value_reference("Real", "y")?, c.value_reference("Real", "v")?];
    let controller_outputs = ["u", "w1", "w2", "w3", "w4"].map(|name| c.value_reference("Real", name)).into_iter().collect::<Result<Vec<_>, _>>()?;
    let scope_values = scope_start(port, &format!("Fig. 10 closed loop, {plant_name} (Rust master)"));
    let scope_values: Vec<(&str, Start)> = scope_values.iter().map(|(name, value)| (name.as_str(), value.clone())).collect();
    let mut scope = Instance::with_parameters(&s, "scope", 0.0, &scope_values)?;
    let scope_inputs = (1..=8).map(|k| s.value_reference("Real", &format!("in{k}"))).collect::<Result<Vec<_>, _>>()?;
    println!("watch the loop at http://127.0.0.1:{port}/ ({} s of the scenario at {speed} times the wall clock)", PAPER.steps as f64 * SAMPLE_TIME);
    let mut out = [0.0; 5];
    let started = Instant::now();
    for k in 0..PAPER.steps {
        let t = k as f64 * SAMPLE_TIME;
        let (r, v) = (PAPER.setpoint(k), PAPER.fan(k));
        plant.get(&y_vr, &mut y)?;
        controller.set(&controller_inputs, &[r, y[0], v])?;
        controller.get(&controller_outputs, &mut out)?;
        plant.set(&plant_inputs, &[out[0], v])?;
        controller.step(t, SAMPLE_TIME)?;
        plant.step(t, SAMPLE_TIME)?;
        scope.set(&scope_inputs, &[r, y[0], out[0], v, out[1], out[2], out[3], out[4]])?;
        scope.step(t, SAMPLE_TIME)?;
        if speed > 0.0 {
            let deadline = started + Duration::from_secs_f64((k + 1) as f64 * SAMPLE_TIME / speed);
            std::thread::sleep(deadline.saturating_duration_since(Instant::now()));
        }
    }
    println!("done in {:.1} s; the page keeps what it shows", started.elapsed().as_secs_f64());
    Ok(())
}
