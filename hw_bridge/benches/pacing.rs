//! Pacing and cost of the hardware bridge, printed (nothing asserted):
//!
//! - lateness (p50, p99, max) at 10 Hz and 1 kHz of HwBridge.fmu driven by a master loop
//!   over libloading (`fmi-master`), side by side with a bare absolute-deadline
//!   `clock_nanosleep` loop in the same run, under SCHED_OTHER and, where the kernel allows
//!   it, SCHED_FIFO (the bench thread, which is the master's stepping thread);
//! - the cost of one emulated A/D read and one D/A write, and of one `fmi2DoStep` with
//!   real time off.
//!
//! `cargo xtask package && cargo bench -p hw-bridge --bench pacing` (THERMO_DIST for another dist).

use std::hint::black_box;
use std::time::{Duration, Instant};

use hw_bridge::card::Card;
use hw_bridge::emulator::{EmulatedRig, EmulatorSettings};
use hw_bridge::pacing::{self, quantile, Pacer};
use hw_bridge::ranges::InputRange;
use master::{Instance, Library, Start};

/// (rate name, sample time in wall seconds, duration in s, lateness that counts as an overrun).
const RATES: [(&str, f64, f64, f64); 2] =
    [("10 Hz", 0.1, 10.0, 0.01), ("1 kHz", 0.001, 60.0, 0.0005)];

struct Lateness(Vec<f64>);

impl Lateness {
    fn row(&self, policy: &str, rate: &str, name: &str, limit: f64) {
        let l = &self.0;
        let max = l.iter().copied().fold(0.0, f64::max);
        let overruns = l.iter().filter(|&&x| x > limit).count();
        println!(
            "| {policy} | {rate} | {name} | {} | {:.1} | {:.1} | {:.1} | {overruns} (> {:.1} ms) |",
            l.len(),
            1e6 * quantile(l, 0.5),
            1e6 * quantile(l, 0.99),
            1e6 * max,
            1e3 * limit
        );
    }
}

fn bare_loop(period: f64, samples: usize) -> Lateness {
    let pacer = Pacer::starting_now(period);
    Lateness((1..=samples as u64).map(|n| pacer.wait_for(n)).collect())
}

/// The FMU in real time, T = 0.1 s at `0.1 / period` times the wall clock; each step sets u,
/// steps, and reads the lateness of its sample. Its own overrun limit is kept out of the way
/// (`max_lateness` 10 s: the master crate sets no Integers, so `overrun_limit` stays 10);
/// overruns are counted here from the lateness, with the same limit as the bare loop's.
fn fmu_loop(lib: &Library, period: f64, samples: usize) -> Lateness {
    let start = [
        ("real_time_factor", Start::Real(0.1 / period)),
        ("max_lateness", Start::Real(10.0)),
        ("u", Start::Real(1.0)),
    ];
    let mut bridge =
        Instance::with_parameters(lib, "bench", 0.0, &start).unwrap_or_else(|e| panic!("{e}"));
    let (u, lateness) = (
        lib.value_reference("Real", "u").unwrap(),
        lib.value_reference("Real", "lateness").unwrap(),
    );
    let mut late = [0.0];
    let mut all = Vec::with_capacity(samples);
    for k in 0..samples {
        bridge.set(&[u], &[1.0]).unwrap();
        assert_eq!(
            bridge.do_step(k as f64 * 0.1, 0.1),
            master::OK,
            "sample {k}"
        );
        bridge.get(&[lateness], &mut late).unwrap();
        all.push(late[0]);
    }
    Lateness(all)
}

/// Median over batches of the cost of one call (ns).
fn cost(batches: usize, per_batch: usize, mut call: impl FnMut()) -> (f64, f64) {
    let mut per_call: Vec<f64> = (0..batches)
        .map(|_| {
            let started = Instant::now();
            for _ in 0..per_batch {
                call();
            }
            started.elapsed().as_secs_f64() * 1e9 / per_batch as f64
        })
        .collect();
    per_call.sort_by(f64::total_cmp);
    (per_call[batches / 2], per_call[0])
}

fn emulated_card() -> Card<EmulatedRig> {
    Card::new(
        EmulatedRig::new(EmulatorSettings::shipped_rig(1.0, 4.0)),
        Duration::from_millis(1),
    )
}

fn main() {
    let lib = Library::load(&master::fmu_file("HwBridge")).unwrap_or_else(|e| panic!("{e}"));

    println!("## Cost (median of 101 batches, min in brackets)\n");
    let mut card = emulated_card();
    let (median, min) = cost(101, 20_000, || {
        black_box(card.read_ad(black_box(0), InputRange::Unipolar10).unwrap());
    });
    println!("one emulated A/D read (conversion delay 0): {median:.1} ns ({min:.1})");
    let (median, min) = cost(101, 20_000, || card.write_da(black_box(1638)).unwrap());
    println!("one emulated D/A write: {median:.1} ns ({min:.1})");
    let mut bridge = Instance::with_parameters(
        &lib,
        "cost",
        0.0,
        &[
            ("real_time", Start::Boolean(false)),
            ("emulator_conversion_delay", Start::Real(0.0)),
        ],
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let mut k = 0u64;
    let (median, min) = cost(101, 2_000, || {
        assert_eq!(bridge.do_step(k as f64 * 0.1, 0.1), master::OK);
        k += 1;
    });
    println!("one fmi2DoStep, real time off (D/A write, plant sample, two A/D reads, conversion delay 0): {median:.1} ns ({min:.1})");
    drop(bridge);

    println!("\n## Lateness (us)\n");
    println!("| policy | rate | loop | samples | p50 | p99 | max | overruns |\n|---|---|---|---|---|---|---|---|");
    let mut policies = vec![("SCHED_OTHER", None)];
    match pacing::raise_to_fifo(80) {
        Ok(guard) => {
            drop(guard);
            policies.push(("SCHED_FIFO 80", Some(80)));
        }
        Err(why) => println!("(SCHED_FIFO not measured: {why})"),
    }
    for (policy, priority) in policies {
        let _fifo = priority.map(|p| pacing::raise_to_fifo(p).unwrap());
        for (rate, period, seconds, limit) in RATES {
            let samples = (seconds / period) as usize;
            bare_loop(period, samples).row(policy, rate, "bare clock_nanosleep", limit);
            fmu_loop(&lib, period, samples).row(policy, rate, "HwBridge.fmu", limit);
        }
    }
}
