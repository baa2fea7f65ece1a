//! What the tasks need on a fresh machine, installed when missing: Debian's packages with
//! apt-get (as root; otherwise the error says what to install), and the Rust target of the
//! win64 binaries with rustup. `cargo xtask package` sets up what packaging needs
//! ([`ensure_packaging_tools`]), `cargo xtask test` that and what the tests need.

use std::process::Command;

#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    #[error("{0}")]
    Missing(String),
    #[error("{what} failed ({status})")]
    Failed { what: String, status: String },
}

/// Runs a command of the set-up (or of the tests), printing what it is.
pub fn run(what: &str, command: &mut Command) -> Result<(), SetupError> {
    println!("==> {what}");
    let status = command
        .status()
        .map_err(|e| SetupError::Missing(format!("cannot start {what}: {e}")))?;
    if status.success() {
        Ok(())
    } else {
        Err(SetupError::Failed {
            what: what.to_owned(),
            status: status.to_string(),
        })
    }
}

/// Installs a Debian package with apt-get when `present` says it is missing (as root; else
/// the error says what to install). `apt-get update` runs once, before the first install.
pub fn ensure_debian_package(
    package: &str,
    what_for: &str,
    present: bool,
    updated: &mut bool,
) -> Result<(), SetupError> {
    if present {
        return Ok(());
    }
    if !hw_bridge::privilege::running_as_root() {
        return Err(SetupError::Missing(format!(
            "{package} is missing ({what_for}): install Debian's {package}"
        )));
    }
    if !*updated {
        run(
            "apt-get update",
            Command::new("apt-get").args(["update", "-qq"]),
        )?;
        *updated = true;
    }
    run(
        &format!("apt-get install {package}"),
        Command::new("apt-get")
            .args(["install", "-y", "-qq", package])
            .env("DEBIAN_FRONTEND", "noninteractive"),
    )
}

/// Whether `program --version` runs.
pub fn runs(program: &str) -> bool {
    Command::new(program)
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// The Rust target the win64 binaries are built for, and the linker it needs (Debian's
/// mingw-w64, named in `.cargo/config.toml`).
pub const WIN64_TARGET: &str = "x86_64-pc-windows-gnu";
const WIN64_LINKER: &str = "x86_64-w64-mingw32-gcc";

fn rust_target_installed(target: &str) -> bool {
    Command::new("rustup")
        .args(["target", "list", "--installed"])
        .output()
        .is_ok_and(|o| {
            String::from_utf8_lossy(&o.stdout)
                .lines()
                .any(|l| l.trim() == target)
        })
}

/// npm when `vendoring` (it fetches the Scope's plotting library, once), and unless
/// `host_only`, what the win64 build needs: rustup's `x86_64-pc-windows-gnu` standard
/// library and Debian's mingw-w64.
pub fn ensure_packaging_tools(
    vendoring: bool,
    host_only: bool,
    updated: &mut bool,
) -> Result<(), SetupError> {
    if vendoring {
        ensure_debian_package(
            "npm",
            "cargo xtask package vendors the Scope's plotting library with npm pack",
            runs("npm"),
            updated,
        )?;
    }
    if host_only {
        return Ok(());
    }
    ensure_debian_package(
        "gcc-mingw-w64-x86-64",
        "the win64 binaries are linked with mingw-w64's gcc; or pass --host-only",
        runs(WIN64_LINKER),
        updated,
    )?;
    if !rust_target_installed(WIN64_TARGET) {
        run(
            &format!("rustup target add {WIN64_TARGET} (the win64 binaries; or pass --host-only)"),
            Command::new("rustup").args(["target", "add", WIN64_TARGET]),
        )?;
    }
    Ok(())
}
