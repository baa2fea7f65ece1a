//! The Scope's cost on the master's thread, printed (nothing asserted), in one run:
//!
//! - one `fmi2DoStep` of Scope.fmu through its C ABI (libloading, `fmi-master`): off
//!   (port 0), on with no client, with one and with four browsers-like clients reading the
//!   event stream; beside it, the same call of Scenario.fmu, the smallest model shipped
//!   (the cost of the FMI layer itself);
//! - the 300 s closed loop of Fig. 10 (HeatingPlant, MultipleModelController; 3000 steps)
//!   without the scope, with it and no client, and with one client, runs interleaved.
//!
//! `cargo xtask package && cargo bench -p scope --bench step` (THERMO_DIST for another dist).

use std::io::{Read, Write};
use std::net::TcpStream;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Instant;

use closed_loop::{Loop, CASES, PAPER, SAMPLE_TIME};
use master::{fmu_file, Instance, Library, Start};

/// Batches of steps are timed for at least this long (and at least 101 of them), so
/// that the clients receive frames all through.
const MEASURE_SECONDS: f64 = 3.0;
const MIN_BATCHES: usize = 101;
const STEPS_PER_BATCH: usize = 10_000;
const LOOP_RUNS: usize = 21;
const PORT: u16 = 18931;

/// A client that reads the event stream as fast as it comes, until told to stop.
struct Reader {
    stop: Arc<AtomicBool>,
    thread: JoinHandle<usize>,
}

impl Reader {
    fn connect(port: u16) -> Reader {
        let mut socket = TcpStream::connect(("127.0.0.1", port)).expect("the scope listens");
        socket
            .write_all(format!("GET /events HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n").as_bytes())
            .unwrap();
        socket
            .set_read_timeout(Some(std::time::Duration::from_millis(200)))
            .unwrap();
        let mut first = [0u8; 1];
        socket.read_exact(&mut first).expect("the stream starts");
        let stop = Arc::new(AtomicBool::new(false));
        let thread = std::thread::spawn({
            let stop = stop.clone();
            move || {
                let (mut buffer, mut total) = ([0u8; 65536], 0);
                while !stop.load(Ordering::Relaxed) {
                    match socket.read(&mut buffer) {
                        Ok(0) => break,
                        Ok(n) => total += n,
                        Err(_) => continue,
                    }
                }
                total
            }
        });
        Reader { stop, thread }
    }

    /// Bytes read.
    fn finish(self) -> usize {
        self.stop.store(true, Ordering::Relaxed);
        self.thread.join().unwrap()
    }
}

fn scope<'a>(lib: &'a Library, port: u16) -> Instance<'a> {
    Instance::with_parameters(
        lib,
        "scope",
        0.0,
        &[("port", Start::Integer(i32::from(port)))],
    )
    .unwrap_or_else(|e| panic!("{e}"))
}

/// ns per `fmi2DoStep`: median, min and p90 over the batches.
fn time_steps(instance: &mut Instance) -> (f64, f64, f64) {
    let mut t = 0.0;
    let mut per_step = Vec::new();
    let started = Instant::now();
    while per_step.len() < MIN_BATCHES || started.elapsed().as_secs_f64() < MEASURE_SECONDS {
        let start = Instant::now();
        for _ in 0..STEPS_PER_BATCH {
            assert_eq!(instance.do_step(t, SAMPLE_TIME), 0);
            t += SAMPLE_TIME;
        }
        per_step.push(start.elapsed().as_secs_f64() * 1e9 / STEPS_PER_BATCH as f64);
    }
    per_step.sort_by(f64::total_cmp);
    let n = per_step.len();
    (per_step[n / 2], per_step[0], per_step[n * 9 / 10])
}

fn step_costs(scope_lib: &Library, reference: &Library) {
    println!("| fmi2DoStep of | median ns | min ns | p90 ns |\n|---|---|---|---|");
    let row = |name: &str, (median, min, p90): (f64, f64, f64)| {
        println!("| {name} | {median:.1} | {min:.1} | {p90:.1} |")
    };
    row(
        "Scenario.fmu (reference: the FMI layer)",
        time_steps(&mut Instance::initialised(reference)),
    );
    row(
        "Scope.fmu, port 0 (off)",
        time_steps(&mut scope(scope_lib, 0)),
    );
    for clients in [0, 1, 4] {
        let mut instance = scope(scope_lib, PORT);
        let readers: Vec<Reader> = (0..clients).map(|_| Reader::connect(PORT)).collect();
        let cost = time_steps(&mut instance);
        let bytes: usize = readers.into_iter().map(Reader::finish).sum();
        row(
            &format!(
                "Scope.fmu, on, {clients} client(s) ({} kB streamed to them)",
                bytes / 1000
            ),
            cost,
        );
    }
}

/// One Fig. 10 loop, the closed-loop example's own ([`Loop::run_observed`]); with a scope,
/// it gets r, y, u, v and the weights each step.
fn closed_loop(fig10: &Loop, scope: Option<(&mut Instance, &[u32])>) {
    let mut scope = scope;
    fig10
        .run_observed(
            &PAPER,
            &["w1", "w2", "w3", "w4"],
            |_, (&[t, r, y, u, v], w)| {
                if let Some((scope, inputs)) = scope.as_mut() {
                    scope.set(inputs, &[r, y, u, v, w[0], w[1], w[2], w[3]])?;
                    scope.step(t, SAMPLE_TIME)?;
                }
                Ok(())
            },
        )
        .unwrap();
}

fn loop_costs(scope_lib: &Library) {
    let tuned = CASES
        .iter()
        .find(|case| case.name == "multiple_model_tuned")
        .expect("a shipped case");
    let dist = fmu_file("HeatingPlant")
        .parent()
        .expect("a dist folder")
        .to_owned();
    let fig10 = Loop::load(&dist, "HeatingPlant", tuned).unwrap();
    let scope_inputs: Vec<u32> = (1..=8)
        .map(|k| {
            scope_lib
                .value_reference("Real", &format!("in{k}"))
                .unwrap()
        })
        .collect();
    let mut times = [(); 3].map(|_| Vec::new());
    for _ in 0..LOOP_RUNS {
        for (variant, times) in times.iter_mut().enumerate() {
            let mut instance = (variant > 0).then(|| scope(scope_lib, PORT));
            let reader = (variant == 2).then(|| Reader::connect(PORT));
            let start = Instant::now();
            closed_loop(
                &fig10,
                instance
                    .as_mut()
                    .map(|scope| (scope, scope_inputs.as_slice())),
            );
            times.push(start.elapsed().as_secs_f64());
            drop(instance);
            reader.map(Reader::finish);
        }
    }
    println!("\n| 300 s closed loop (3000 steps; plant and controller instantiated in each run, the scope before it) | median ms | min ms | per step ns |\n|---|---|---|---|");
    for (name, times) in [
        "without the scope",
        "with the scope, no client",
        "with the scope, one client",
    ]
    .iter()
    .zip(&mut times)
    {
        times.sort_by(f64::total_cmp);
        let median = times[LOOP_RUNS / 2];
        println!(
            "| {name} | {:.3} | {:.3} | {:.0} |",
            1e3 * median,
            1e3 * times[0],
            1e9 * median / PAPER.steps as f64
        );
    }
}

fn main() {
    let scope_lib = Library::load(&fmu_file("Scope")).unwrap();
    let reference = Library::load(&fmu_file("Scenario")).unwrap();
    step_costs(&scope_lib, &reference);
    loop_costs(&scope_lib);
}
