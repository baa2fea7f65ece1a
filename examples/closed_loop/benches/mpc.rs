//! The MPC's cost per sample, printed (nothing asserted): MpcController.fmu on
//! HeatingPlant.fmu over the judge's scenario at fan 3.8 V (four setpoint steps, 610 s),
//! nominal and with the rig's sensor noise; each sample's `solve_time` output (the decision:
//! the linearised prediction over the horizon and the quadratic program) as p50, p99 and
//! max, for all samples and for those whose program had an active constraint; and, side by
//! side in the same run, the wall time of a whole loop sample (two FMUs through their C ABI)
//! with the MPC and with the multiple-model controller, the cheapest reference there is.
//!
//! Run: `cargo bench -p closed-loop --bench mpc` (after `cargo xtask package`).

use std::time::Instant;

use closed_loop::{Case, FmuPlant, Loop, SAMPLE_TIME};
use design::bound::{rest_output, voltage_at_rest};
use master::Library;
use thermal_physics::GaussianNoise;

const FAN: f64 = 3.8;

fn quantile(sorted: &[f64], p: f64) -> f64 {
    sorted[((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
}

fn row(name: &str, mut seconds: Vec<f64>) {
    seconds.sort_by(f64::total_cmp);
    let ms = |x: f64| x * 1e3;
    println!(
        "| {name} | {} | {:.3} | {:.3} | {:.3} |",
        seconds.len(),
        ms(quantile(&seconds, 0.5)),
        ms(quantile(&seconds, 0.99)),
        ms(seconds[seconds.len() - 1])
    );
}

fn main() {
    let dist = master::dist();
    let plant = Library::load(&dist.join("HeatingPlant.fmu")).expect("HeatingPlant.fmu loads");
    let start = |u: f64, v: f64| {
        FmuPlant::at_rest(&plant, &[], u, v).expect("HeatingPlant.fmu starts at rest")
    };
    let range = [rest_output(&start, 0.0, FAN), rest_output(&start, 2.0, FAN)];
    let scenario = design::judge::scenario(range, FAN, SAMPLE_TIME);
    let u0 = voltage_at_rest(&start, scenario.setpoints[0].1, FAN, 2.0).expect("a rest voltage");
    println!("| run | samples | p50 (ms) | p99 (ms) | max (ms) |\n|---|---|---|---|---|");
    let mut loops = Vec::new();
    for (name, controller) in [
        ("MPC", "MpcController"),
        ("multiple model", "MultipleModelController"),
    ] {
        let mut l = Loop::load(
            &dist,
            "HeatingPlant",
            &Case {
                name,
                controller,
                parameter_file: None,
            },
        )
        .expect("the FMUs load");
        l.u_start = u0;
        let also: &[&str] = if controller == "MpcController" {
            &["solve_time"]
        } else {
            &[]
        };
        for noise in [0.0, 0.005] {
            let mut gauss = GaussianNoise::new(1);
            let mut measured = |y: f64| y + noise * gauss.standard_normal();
            let (mut solve, mut per_sample) = (Vec::new(), Vec::new());
            let mut last = Instant::now();
            l.run_measured(&scenario, &mut measured, also, |_, (_, read)| {
                per_sample.push(last.elapsed().as_secs_f64());
                last = Instant::now();
                solve.extend(read.first().copied());
                Ok(())
            })
            .expect("the loop runs");
            let label = if noise > 0.0 {
                "with sensor noise 0.005 V"
            } else {
                "nominal"
            };
            if !solve.is_empty() {
                row(&format!("MPC solve_time, {label}"), solve);
            }
            loops.push((format!("whole loop sample, {name}, {label}"), per_sample));
        }
    }
    for (name, seconds) in loops {
        row(&name, seconds);
    }
}
