//! The random-call tester on every FMU in `dist/`, with a fixed seed: about 100,000 calls
//! per FMU, each status checked against the standard's state machine. A finding is printed
//! as a shrunk, replayable sequence. The long run is `cargo run --release -p
//! integration-tests --bin random-calls`.

use integration_tests::random_calls::run;
use integration_tests::raw::{packaged, RawFmu};

const SEED: u64 = 2026_12_13;
const CALLS: u64 = 100_000;

#[test]
fn random_call_sequences_follow_the_state_machine_on_every_fmu() {
    let dist = master::dist();
    let fmus = packaged(&dist).expect("dist/ exists: run `cargo xtask package`");
    assert!(fmus.len() >= 6, "no FMUs in {}", dist.display());
    let mut failures = Vec::new();
    for path in &fmus {
        let fmu = RawFmu::load(path).unwrap();
        let report = run(&fmu, SEED, CALLS, 3);
        println!(
            "{}: {} calls over {} instance lifetimes, {} mutated states restored, {} findings",
            fmu.name,
            report.calls,
            report.lives,
            report.mutated_restores,
            report.findings.len()
        );
        failures.extend(report.findings.iter().map(ToString::to_string));
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// Each call that could loop or allocate without end, on an initialised instance of every
/// FMU, under a watchdog: it must return (with any status) within 10 s.
#[test]
fn risky_calls_return_within_a_bound() {
    use std::sync::mpsc;
    use std::time::Duration;
    type Risky = (
        &'static str,
        fn(&RawFmu, integration_tests::raw::Component) -> i32,
    );
    const RISKY: [Risky; 6] = [
        ("fmi2DoStep(0, 1e300)", |f, c| unsafe {
            (f.f.do_step)(c, 0.0, 1e300, 1)
        }),
        (
            "fmi2DoStep(0, 1e7) on a 0.1 s sample clock",
            |f, c| unsafe { (f.f.do_step)(c, 0.0, 1e7, 1) },
        ),
        ("10,000 x fmi2DoStep(t, 1e-300)", |f, c| unsafe {
            (0..10_000)
                .map(|_| (f.f.do_step)(c, 0.0, 1e-300, 1))
                .max()
                .unwrap_or(0)
        }),
        ("fmi2DoStep(NaN, NaN)", |f, c| unsafe {
            (f.f.do_step)(c, f64::NAN, f64::NAN, 1)
        }),
        ("fmi2DoStep(1e300, 0.1)", |f, c| unsafe {
            (f.f.do_step)(c, 1e300, 0.1, 1)
        }),
        ("fmi2SetReal of every Real to 1e308", |f, c| unsafe {
            let vrs: Vec<u32> = f
                .description
                .model_variables
                .variables
                .iter()
                .filter(|v| v.kind.type_name() == "Real")
                .map(|v| v.value_reference)
                .collect();
            vrs.iter()
                .map(|vr| (f.f.set_real)(c, vr, 1, &1e308))
                .max()
                .unwrap_or(0)
        }),
    ];
    let dist = master::dist();
    for path in packaged(&dist).unwrap() {
        let fmu: &'static RawFmu = Box::leak(Box::new(RawFmu::load(&path).unwrap()));
        for (name, risky) in RISKY {
            let c = fmu.instantiate(None) as usize;
            assert_ne!(c, 0, "{}: {:?}", fmu.name, fmu.take_log());
            let (done, finished) = mpsc::channel();
            std::thread::spawn(move || unsafe {
                let c = c as integration_tests::raw::Component;
                if let Some(v) = fmu
                    .description
                    .model_variables
                    .variables
                    .iter()
                    .find(|v| v.name == "real_time")
                {
                    (fmu.f.set_boolean)(c, &v.value_reference, 1, &0);
                }
                (fmu.f.setup_experiment)(c, 0, 0.0, 0.0, 0, 0.0);
                (fmu.f.enter_initialization_mode)(c);
                (fmu.f.exit_initialization_mode)(c);
                let status = risky(fmu, c);
                (fmu.f.free_instance)(c);
                let _ = done.send(status);
            });
            let status = finished.recv_timeout(Duration::from_secs(10));
            assert!(
                status.is_ok(),
                "{}: {name} did not return within 10 s",
                fmu.name
            );
            fmu.take_log();
        }
    }
}
