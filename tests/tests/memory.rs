//! The C boundary under a memory checker and under load, on every FMU in `dist/`:
//! valgrind memcheck runs the random-call tester with zero errors and no definite leaks;
//! 10,000 instantiate/free cycles leave the process's memory flat; 8 instances stepped on
//! 8 threads give exactly what each gives alone.

use std::process::Command;

use integration_tests::raw::{packaged, Component, RawFmu};

fn fmus() -> Vec<RawFmu> {
    let dist = master::dist();
    let paths = packaged(&dist).expect("dist/ exists: run `cargo xtask package`");
    assert!(paths.len() >= 6, "no FMUs in {}", dist.display());
    paths.iter().map(|p| RawFmu::load(p).unwrap()).collect()
}

/// Resident memory of this process (bytes), from /proc/self/statm.
fn resident_bytes() -> u64 {
    let statm = std::fs::read_to_string("/proc/self/statm").unwrap();
    statm
        .split_whitespace()
        .nth(1)
        .unwrap()
        .parse::<u64>()
        .unwrap()
        * 4096
}

fn cycle(fmu: &RawFmu) {
    let c = fmu.instantiate(None);
    assert!(!c.is_null(), "{}: {:?}", fmu.name, fmu.take_log());
    unsafe {
        assert_eq!((fmu.f.setup_experiment)(c, 0, 0.0, 0.0, 0, 0.0), 0);
        (fmu.f.free_instance)(c);
    }
    fmu.take_log();
}

#[test]
fn ten_thousand_instantiate_free_cycles_leave_memory_flat() {
    for fmu in fmus() {
        (0..1000).for_each(|_| cycle(&fmu));
        let before = resident_bytes();
        (0..10_000).for_each(|_| cycle(&fmu));
        let grown = resident_bytes().saturating_sub(before);
        // A leak of 32 bytes a cycle would grow it by 320 kB.
        assert!(
            grown < 256 * 1024,
            "{}: resident memory grew by {grown} bytes over 10,000 cycles",
            fmu.name
        );
        println!(
            "{}: resident memory grew by {grown} bytes over 10,000 instantiate/free cycles",
            fmu.name
        );
    }
}

/// 200 steps with inputs that depend on the seed; every Real output after each step.
fn run(fmu: &RawFmu, seed: u64) -> Vec<f64> {
    let variables = &fmu.description.model_variables.variables;
    let reals = |causality| {
        variables
            .iter()
            .filter(move |v| v.causality == causality && v.kind.type_name() == "Real")
    };
    let inputs: Vec<_> = reals(model_description::Causality::Input).collect();
    let outputs: Vec<u32> = reals(model_description::Causality::Output)
        .filter(|v| !integration_tests::WALL_CLOCK_OUTPUTS.contains(&v.name.as_str()))
        .map(|v| v.value_reference)
        .collect();
    let c: Component = fmu.instantiate(None);
    assert!(!c.is_null());
    let mut trace = Vec::new();
    unsafe {
        assert_eq!((fmu.f.setup_experiment)(c, 0, 0.0, 0.0, 0, 0.0), 0);
        assert_eq!((fmu.f.enter_initialization_mode)(c), 0);
        assert_eq!(
            (fmu.f.exit_initialization_mode)(c),
            0,
            "{}: {:?}",
            fmu.name,
            fmu.take_log()
        );
        for k in 0..200u64 {
            for (i, v) in inputs.iter().enumerate() {
                let model_description::VariableKind::Real(r) = &v.kind else {
                    unreachable!()
                };
                let wave = 0.5 + 0.4 * ((k * (seed + 1) + i as u64) as f64 * 0.05).sin();
                let value = match (r.min, r.max) {
                    (Some(min), Some(max)) => min + wave * (max - min),
                    _ => r.start.unwrap_or(0.0) + wave - 0.5,
                };
                assert_eq!((fmu.f.set_real)(c, &v.value_reference, 1, &value), 0);
            }
            assert_eq!(
                (fmu.f.do_step)(c, k as f64 * 0.1, 0.1, 1),
                0,
                "{}: {:?}",
                fmu.name,
                fmu.take_log()
            );
            let mut values = vec![0.0; outputs.len()];
            assert_eq!(
                (fmu.f.get_real)(c, outputs.as_ptr(), outputs.len(), values.as_mut_ptr()),
                0
            );
            trace.extend(values);
        }
        (fmu.f.free_instance)(c);
    }
    trace
}

#[test]
fn eight_instances_on_eight_threads_give_what_each_gives_alone() {
    // Every FMU that allows several instances and has inputs and outputs to tell the runs
    // apart (the Scope has no outputs).
    let has = |f: &RawFmu, causality| {
        f.description
            .model_variables
            .variables
            .iter()
            .any(|v| v.causality == causality)
    };
    let told_apart = |f: &RawFmu| {
        has(f, model_description::Causality::Input) && has(f, model_description::Causality::Output)
    };
    for fmu in fmus().iter().filter(|f| {
        !f.description
            .co_simulation
            .can_be_instantiated_only_once_per_process
            && told_apart(f)
    }) {
        let alone: Vec<Vec<f64>> = (0..8).map(|seed| run(fmu, seed)).collect();
        assert_ne!(
            alone[0], alone[1],
            "{}: different inputs must give different outputs",
            fmu.name
        );
        let together: Vec<Vec<f64>> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..8)
                .map(|seed| scope.spawn(move || run(fmu, seed)))
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).collect()
        });
        assert_eq!(together, alone, "{}", fmu.name);
    }
}

#[test]
fn memcheck_finds_no_error_and_no_definite_leak() {
    if Command::new("valgrind").arg("--version").output().is_err() {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "valgrind is missing under CI=true (cargo xtask test installs Debian's valgrind)"
        );
        eprintln!("valgrind is not installed: skipped");
        return;
    }
    let output = Command::new("valgrind")
        .args([
            "--error-exitcode=97",
            "--leak-check=full",
            "--show-leak-kinds=definite",
            "--errors-for-leak-kinds=definite",
        ])
        .arg(env!("CARGO_BIN_EXE_random-calls"))
        .args(["--calls", "10000", "--seed", "7"])
        .env("THERMO_DIST", master::dist())
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&output.stdout),
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        output.status.success(),
        "valgrind or the tester failed ({}):\n{text}",
        output.status
    );
    let summary = text
        .lines()
        .find(|l| l.contains("ERROR SUMMARY"))
        .unwrap_or_default();
    assert!(
        summary.contains("ERROR SUMMARY: 0 errors"),
        "{summary}\n{text}"
    );
    println!("{summary}");
}
