//! `cargo xtask identify` on bad input: each case exits non-zero with a message that
//! names the problem, and never panics.

use std::path::Path;
use std::process::Command;

fn identify(args: &[&str], dir: &Path) -> (bool, String) {
    let output = Command::new(env!("CARGO_BIN_EXE_xtask"))
        .arg("identify")
        .args(["--out", dir.join("out").to_str().unwrap()])
        .args(args)
        .output()
        .expect("the xtask binary runs");
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "a panic: {stderr}");
    (output.status.success(), stderr)
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_owned()
}

/// A log of `samples` samples of a known first-order system with changing inputs.
fn log(samples: usize) -> String {
    let mut text = String::from("time,u,v,y\n");
    let mut y: f64 = 1.0;
    for k in 0..samples {
        let (u, v) = (((k / 7) % 5) as f64 * 0.4, 3.0 + ((k / 11) % 3) as f64);
        text.push_str(&format!("{},{u},{v},{y}\n", k as f64 * 0.1));
        y = 0.9 * y + 0.05 * u - 0.01 * v + 0.13;
    }
    text
}

fn logs_args(estimation: &str, regimes: [&str; 4]) -> Vec<String> {
    let mut args = vec![
        "--estimation".to_owned(),
        estimation.to_owned(),
        "--validation".to_owned(),
        estimation.to_owned(),
    ];
    for regime in regimes {
        args.extend(["--regime".to_owned(), regime.to_owned()]);
    }
    args.extend(["--orders".to_owned(), "1,1,1,1,0".to_owned()]);
    args
}

fn run_logs(dir: &Path, estimation: &str, regimes: [&str; 4]) -> (bool, String) {
    let args = logs_args(estimation, regimes);
    identify(&args.iter().map(String::as_str).collect::<Vec<_>>(), dir)
}

#[test]
fn a_missing_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let good = write(dir.path(), "good.csv", &log(400));
    let (ok, stderr) = run_logs(
        dir.path(),
        "/nonexistent/estimation.csv",
        [&good, &good, &good, &good],
    );
    assert!(
        !ok && stderr.contains("/nonexistent/estimation.csv") && stderr.contains("No such file"),
        "{stderr}"
    );
}

#[test]
fn a_bad_csv_is_refused_with_its_line() {
    let dir = tempfile::tempdir().unwrap();
    let good = write(dir.path(), "good.csv", &log(400));
    let bad = write(dir.path(), "bad.csv", "time,u,v,y\n0,1,4,1\n0.1,1,four,1\n");
    let (ok, stderr) = run_logs(dir.path(), &good, [&good, &bad, &good, &good]);
    assert!(
        !ok && stderr.contains("bad.csv, line 3, column v: \"four\" is not a number"),
        "{stderr}"
    );
    let no_y = write(dir.path(), "no_y.csv", "time,u,v\n0,1,4\n");
    let (ok, stderr) = run_logs(dir.path(), &no_y, [&good, &good, &good, &good]);
    assert!(!ok && stderr.contains("no column \"y\""), "{stderr}");
}

#[test]
fn too_few_samples_for_the_orders() {
    let dir = tempfile::tempdir().unwrap();
    let good = write(dir.path(), "good.csv", &log(400));
    let short = write(dir.path(), "short.csv", &log(6));
    let (ok, stderr) = run_logs(dir.path(), &good, [&good, &good, &good, &short]);
    assert!(
        !ok && stderr.contains("local model 4") && stderr.contains("too few"),
        "{stderr}"
    );
}

#[test]
fn a_regime_with_no_data() {
    let dir = tempfile::tempdir().unwrap();
    let good = write(dir.path(), "good.csv", &log(400));
    let empty = write(dir.path(), "empty.csv", "time,u,v,y\n");
    let (ok, stderr) = run_logs(dir.path(), &good, [&good, &good, &empty, &good]);
    // Named as the file it is, before the run (the pipeline's own check, "regime 3 (u in
    // [1, 2], v in [3, 4]) has no data", is behind it).
    assert!(
        !ok && stderr.contains(&format!("{empty}: the log has its header and no samples")),
        "{stderr}"
    );
}

#[test]
fn bad_arguments_are_refused_by_the_parser() {
    let dir = tempfile::tempdir().unwrap();
    let (ok, stderr) = identify(&["--orders", "2,x,1,1,0"], dir.path());
    assert!(
        !ok && stderr.contains("\"x\" is not a whole number"),
        "{stderr}"
    );
    let (ok, stderr) = identify(&["--estimation", "a.csv"], dir.path());
    assert!(!ok && stderr.contains("--validation"), "{stderr}");
    let plant = write(
        dir.path(),
        "plant.json",
        r#"{"source": "x", "plant": {"heat_capacity": -5.0}}"#,
    );
    let (ok, stderr) = identify(&["--plant", &plant], dir.path());
    assert!(!ok && stderr.contains("plant.json"), "{stderr}");
}
