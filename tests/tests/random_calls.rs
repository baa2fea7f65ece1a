//! The random-call tester on every FMU in `dist/`, with a fixed seed: about 100,000 calls
//! per FMU, each status checked against the standard's state machine. A finding is printed
//! as a shrunk, replayable sequence. The long run is `cargo run --release -p
//! integration-tests --bin random-calls`.

use integration_tests::random_calls::run;
use integration_tests::raw::RawFmu;

const SEED: u64 = 2026_12_13;
const CALLS: u64 = 100_000;

#[test]
fn random_call_sequences_follow_the_state_machine_on_every_fmu() {
    let dist = master::dist();
    let mut fmus: Vec<_> = std::fs::read_dir(&dist).expect("dist/ exists: run `cargo xtask package`").flatten().map(|e| e.path()).filter(|p| p.extension().is_some_and(|e| e == "fmu")).collect();
    fmus.sort();
    assert!(fmus.len() >= 6, "no FMUs in {}", dist.display());
    let mut failures = Vec::new();
    for path in &fmus {
        let fmu = RawFmu::load(path).unwrap();
        let report = run(&fmu, SEED, CALLS, 3);
        println!("{}: {} calls over {} instance lifetimes, {} findings", fmu.name, report.calls, report.lives, report.findings.len());
        failures.extend(report.findings.iter().map(ToString::to_string));
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}
