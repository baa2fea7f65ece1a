//! `cargo xtask test`: sets up what the tests need on a fresh machine, then runs them all.
//!
//! 1. libclang for the `fmi` crate's bindgen (Debian's `libclang-dev`), valgrind for the
//!    memory check, libcomedi0 for the comedi backend, what packaging needs (npm, the win64
//!    cross build: `crate::setup`), Wine for the win64 binaries' tests and chromium (the
//!    Scope's page in a real browser), each installed when missing (`crate::setup`), and the
//!    compiler's include folder;
//! 2. a Python virtual environment `.venv` with the pinned `tests/python/requirements.txt`,
//!    made while 3. builds;
//! 3. `cargo xtask package`, so the tests load the FMUs that ship;
//! 4. `cargo test --workspace --release` (the fmi crate's package alone, after the others),
//!    then `pytest tests/python` (see [`pytest`]).

use std::path::{Path, PathBuf};
use std::process::Command;

use crate::package::{package, Targets};
use crate::setup::{ensure_debian_package, ensure_packaging_tools, run, runs, SetupError};

#[derive(Debug, thiserror::Error)]
pub enum TestError {
    #[error(transparent)]
    Setup(#[from] SetupError),
    #[error(transparent)]
    Package(#[from] crate::package::PackageError),
}

fn libclang_present() -> bool {
    if std::env::var_os("LIBCLANG_PATH").is_some() {
        return true;
    }
    let folders = std::fs::read_dir("/usr/lib")
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("llvm-"))
        .map(|e| e.path().join("lib"))
        .chain([
            PathBuf::from("/usr/lib/x86_64-linux-gnu"),
            PathBuf::from("/usr/lib64"),
        ]);
    folders.into_iter().any(|folder| {
        std::fs::read_dir(folder)
            .into_iter()
            .flatten()
            .flatten()
            .any(|e| is_libclang(&e.file_name().to_string_lossy()))
    })
}

/// The C library bindgen loads: `libclang.so`, `libclang-14.so.1`, `libclang.so.14`, but not
/// the C++ interface `libclang-cpp.so.14` that Debian installs on its own.
fn is_libclang(file_name: &str) -> bool {
    let Some(rest) = file_name.strip_prefix("libclang") else {
        return false;
    };
    rest.starts_with(".so")
        || rest
            .strip_prefix('-')
            .is_some_and(|version| version.starts_with(|c: char| c.is_ascii_digit()))
}

fn libcomedi_present() -> bool {
    ["/usr/lib/x86_64-linux-gnu", "/usr/lib64", "/usr/lib"]
        .iter()
        .any(|folder| Path::new(folder).join("libcomedi.so.0").exists())
}

/// libclang for the `fmi` crate's bindgen (or `LIBCLANG_PATH`), valgrind for the memory
/// check, libcomedi for the hardware bridge's comedi backend (tested to where a device
/// would be needed), what `cargo xtask package` needs (npm, the win64 cross build), Wine,
/// under which the win64 binaries are tested, and chromium, in which the Scope's page is
/// tested.
fn ensure_system_packages() -> Result<(), SetupError> {
    let mut updated = false;
    ensure_packaging_tools(true, false, &mut updated)?;
    ensure_debian_package(
        "wine",
        "the win64 binaries are tested under Wine",
        runs("wine"),
        &mut updated,
    )?;
    ensure_debian_package(
        "libclang-dev",
        "the fmi crate's bindgen needs libclang; or set LIBCLANG_PATH",
        libclang_present(),
        &mut updated,
    )?;
    ensure_debian_package(
        "valgrind",
        "the memory check of the C boundary runs under valgrind memcheck",
        runs("valgrind"),
        &mut updated,
    )?;
    ensure_debian_package(
        "libcomedi0",
        "the hardware bridge's comedi backend loads libcomedi.so.0",
        libcomedi_present(),
        &mut updated,
    )?;
    ensure_debian_package(
        "chromium",
        "the Scope's page is tested in headless chromium",
        runs("chromium"),
        &mut updated,
    )
}

/// The compiler's own include folder (where `stddef.h` lives), for bindgen.
fn bindgen_clang_args() -> Option<String> {
    let output = Command::new("gcc")
        .arg("-print-file-name=include")
        .output()
        .ok()?;
    let folder = String::from_utf8_lossy(&output.stdout).trim().to_owned();
    Path::new(&folder).is_dir().then(|| format!("-I{folder}"))
}

/// Creates `.venv` with the pinned requirements, unless it already has exactly them
/// (`cargo xtask venv` alone, for the examples); returns its Python.
pub fn ensure_venv(root: &Path) -> Result<PathBuf, SetupError> {
    let venv = root.join(".venv");
    let python = venv.join("bin/python");
    let requirements = root.join("tests/python/requirements.txt");
    let wanted = std::fs::read_to_string(&requirements)
        .map_err(|e| SetupError::Missing(format!("{}: {e}", requirements.display())))?;
    let stamp = venv.join("installed-requirements.txt");
    if python.exists() && std::fs::read_to_string(&stamp).is_ok_and(|installed| installed == wanted)
    {
        return Ok(python);
    }
    let system_python = std::env::var("PYTHON").unwrap_or_else(|_| "python3".to_owned());
    run(
        "create the Python virtual environment .venv",
        Command::new(&system_python)
            .args(["-m", "venv", "--clear"])
            .arg(&venv),
    )?;
    run(
        "install the pinned Python test requirements",
        Command::new(&python)
            .args([
                "-m",
                "pip",
                "install",
                "--quiet",
                "--disable-pip-version-check",
                "-r",
            ])
            .arg(&requirements),
    )?;
    std::fs::write(&stamp, wanted)
        .map_err(|e| SetupError::Missing(format!("{}: {e}", stamp.display())))?;
    Ok(python)
}

pub fn run_all(root: &Path, dist: &Path) -> Result<(), TestError> {
    ensure_system_packages()?;
    // The virtual environment is made while the FMUs build: pip mostly waits on the network.
    let python = std::thread::scope(|scope| {
        let venv = scope.spawn(|| ensure_venv(root));
        println!("==> cargo xtask package");
        package(root, dist, Targets::HostAndWin64, false)?;
        let python = venv
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic))?;
        Ok::<_, TestError>(python)
    })?;
    // The fmi crate's package alone: its dependencies' features would rebuild most of the
    // workspace's (tests/fmi_importer/src/lib.rs).
    let importer = "fmi-importer-tests";
    cargo_test(root, dist, &["--workspace", "--exclude", importer])?;
    cargo_test(root, dist, &["--package", importer])?;
    pytest(root, dist, &python)
}

/// `cargo test --release` of `packages`, against the FMUs in `dist`.
fn cargo_test(root: &Path, dist: &Path, packages: &[&str]) -> Result<(), SetupError> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
    let mut command = Command::new(cargo);
    command
        .current_dir(root)
        .args(["test", "--release"])
        .args(packages)
        .env("THERMO_DIST", dist);
    if std::env::var_os("BINDGEN_EXTRA_CLANG_ARGS").is_none() {
        if let Some(args) = bindgen_clang_args() {
            command.env("BINDGEN_EXTRA_CLANG_ARGS", args);
        }
    }
    run(
        &format!("cargo test --release {}", packages.join(" ")),
        &mut command,
    )
}

/// `pytest tests/python` in two runs at once: the tests marked `wall_clock` (their verdict
/// follows the wall clock: HwBridge's pacing, the guardian's latency, a live scope) one after
/// another at normal priority, and all the others on one worker per core (pytest-xdist, a
/// module to a worker, so that a module's fixtures are made once) under `SCHED_IDLE`, so
/// that they take only the time the first run leaves. The second run's output is kept in
/// `target/pytest-on-workers.log` and printed when both have ended. Then the tests marked
/// `alone` (they watch the whole machine), with nothing beside them.
fn pytest(root: &Path, dist: &Path, python: &Path) -> Result<(), TestError> {
    let workers = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .to_string();
    let log_path = root.join("target/pytest-on-workers.log");
    let log = std::fs::File::create(&log_path).map_err(|e| io_error(&log_path, e))?;
    let what = format!(
        "pytest tests/python -m 'not wall_clock and not alone' -n {workers}, under SCHED_IDLE"
    );
    println!(
        "==> {what} (its output: {}, printed at its end)",
        log_path.display()
    );
    let mut on_workers = Command::new("chrt")
        .args(["--idle", "0"])
        .arg(python)
        .args(["-m", "pytest", "-q", "-n", &workers, "--dist", "loadscope"])
        .arg("--no-loadscope-reorder") // conftest's LONGEST modules first
        .args(["-m", "not wall_clock and not alone", "tests/python"])
        .current_dir(root)
        .env("THERMO_DIST", dist)
        .stdout(log.try_clone().map_err(|e| io_error(&log_path, e))?)
        .stderr(log)
        .spawn()
        .map_err(|e| SetupError::Missing(format!("cannot start {what}: {e}")))?;
    let pytest = |marks: &str| {
        run(
            &format!("pytest tests/python -m '{marks}', one test at a time"),
            Command::new(python)
                .current_dir(root)
                .args(["-m", "pytest", "-q", "-m", marks, "tests/python"])
                .env("THERMO_DIST", dist),
        )
    };
    let on_the_wall_clock = pytest("wall_clock and not alone");
    let status = on_workers
        .wait()
        .map_err(|e| SetupError::Missing(format!("{what}: {e}")))?;
    println!("==> the output of {what}");
    let output = std::fs::read_to_string(&log_path).map_err(|e| io_error(&log_path, e))?;
    print!("{output}");
    on_the_wall_clock?;
    if !status.success() {
        return Err(SetupError::Failed {
            what,
            status: status.to_string(),
        }
        .into());
    }
    Ok(pytest("alone")?)
}

fn io_error(path: &Path, error: std::io::Error) -> SetupError {
    SetupError::Missing(format!("{}: {error}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::is_libclang;

    #[test]
    fn recognises_the_c_library_but_not_the_cpp_interface() {
        assert!(is_libclang("libclang.so"));
        assert!(is_libclang("libclang.so.14"));
        assert!(is_libclang("libclang-14.so.1"));
        assert!(!is_libclang("libclang-cpp.so.14"));
        assert!(!is_libclang("libclangBasic.a"));
    }
}
