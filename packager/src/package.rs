//! `cargo xtask package`: build every FMU's library (profile `fmu`: release with LTO), generate and validate
//! its modelDescription.xml, and zip it with its resources and documentation into
//! `dist/<modelName>.fmu`; the same library (which exports both standards' functions)
//! with the FMI 3.0 description and FMI 3.0's platform folders into
//! `dist/fmi3/<modelName>.fmu`. The archives are reproducible: sorted entries, fixed
//! timestamps and permissions.

use std::collections::HashMap;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use model_description::ModelDescription;
use zip::write::SimpleFileOptions;
use zip::{CompressionMethod, DateTime, ZipWriter};

use crate::documentation::documentation;
use crate::fmus::{Fmu, Parameters, FMUS};
use crate::identified::{
    identify_heating_plant, read_plant, Design, FACTORY_ORIGIN, HEATING_PLANT,
};

#[derive(Debug, thiserror::Error)]
pub enum PackageError {
    #[error("cargo build of the FMU libraries failed ({0}); see the compiler messages above")]
    Build(String),
    #[error("cargo built no shared library or executable for {0}")]
    MissingLibrary(&'static str),
    #[error("no parameter file was generated for {0}")]
    MissingParameters(&'static str),
    #[error("{file}: {message}")]
    Description { file: String, message: String },
    #[error("the modelDescription of {name} is invalid:\n  {}", problems.join("\n  "))]
    Invalid { name: String, problems: Vec<String> },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Zip {
        path: PathBuf,
        source: zip::result::ZipError,
    },
    #[error("{path}: {source}")]
    File {
        path: PathBuf,
        source: files::FileError,
    },
    #[error("this platform ({0}) has no FMI 2.0 binaries folder")]
    Platform(String),
    #[error("identification on the heating plant failed: {0}")]
    Identification(String),
    #[error(transparent)]
    Vendor(#[from] crate::vendor::VendorError),
}

/// What one packaged FMU holds.
pub struct Packaged {
    pub name: String,
    pub path: PathBuf,
    pub description: ModelDescription,
    pub bytes: u64,
    /// The `binaries/` folders it holds a library in.
    pub platforms: Vec<&'static str>,
}

/// A platform the FMUs carry binaries for: its `binaries/` folder (FMI 2.0, section 2.3,
/// and FMI 3.0's platform tuple, section 2.5.1.1), the Rust target that builds them
/// (`None`: this machine's own), and its file names.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Platform {
    pub folder: &'static str,
    pub fmi3_folder: &'static str,
    target: Option<&'static str>,
    library_suffix: &'static str,
    executable_suffix: &'static str,
}

/// 64-bit Windows, cross-built with mingw-w64.
pub const WIN64: Platform = Platform {
    folder: "win64",
    fmi3_folder: "x86_64-windows",
    target: Some(crate::setup::WIN64_TARGET),
    library_suffix: ".dll",
    executable_suffix: ".exe",
};

impl Platform {
    /// This machine's platform.
    fn host() -> Result<Platform, PackageError> {
        let (folder, fmi3_folder) = match (std::env::consts::OS, std::env::consts::ARCH) {
            ("linux", "x86_64") => ("linux64", "x86_64-linux"),
            ("linux", "x86") => ("linux32", "x86-linux"),
            ("windows", "x86_64") => ("win64", "x86_64-windows"),
            ("macos", "x86_64") => ("darwin64", "x86_64-darwin"),
            (os, arch) => return Err(PackageError::Platform(format!("{os}/{arch}"))),
        };
        Ok(Platform {
            folder,
            fmi3_folder,
            target: None,
            library_suffix: std::env::consts::DLL_SUFFIX,
            executable_suffix: std::env::consts::EXE_SUFFIX,
        })
    }
}

/// Which platforms `cargo xtask package` builds for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Targets {
    /// This machine's only (`--host-only`: a quick local loop).
    HostOnly,
    /// This machine's and win64 (from Linux), in the same `.fmu`.
    HostAndWin64,
}

impl Targets {
    fn platforms(self) -> Result<Vec<Platform>, PackageError> {
        let host = Platform::host()?;
        Ok(match self {
            Targets::HostAndWin64 if host.folder != WIN64.folder => vec![host, WIN64],
            _ => vec![host],
        })
    }
}

/// The libraries and executables built for each platform, by name.
type Built = Vec<(Platform, HashMap<String, PathBuf>)>;

fn io_error(path: &Path) -> impl FnOnce(std::io::Error) -> PackageError + '_ {
    move |source| PackageError::Io {
        path: path.to_owned(),
        source,
    }
}

/// The executables built with the FMU libraries: HwBridge's guardian, which ships in its
/// FMU, and the card's emulator as a process, which the tests and the examples start.
pub const EXECUTABLES: [(&str, &str); 2] = [
    ("hw-bridge", hw_bridge::guardian::EXECUTABLE),
    ("hw-bridge", "hw-rig-emulator"),
];

/// Builds the FMU libraries for each platform of `targets` with the `fmu` profile, and
/// [`EXECUTABLES`] for this machine (the guardian for every platform).
fn build_all<'a>(
    root: &Path,
    fmus: impl IntoIterator<Item = &'a Fmu> + Clone,
    targets: Targets,
) -> Result<Built, PackageError> {
    let vendoring = fmus.clone().into_iter().any(|fmu| fmu.vendored.is_some());
    crate::setup::ensure_packaging_tools(vendoring, targets == Targets::HostOnly, &mut false)
        .map_err(|e| PackageError::Build(e.to_string()))?;
    targets
        .platforms()?
        .into_iter()
        .map(|platform| Ok((platform, build_libraries(root, fmus.clone(), platform)?)))
        .collect()
}

/// Builds the FMU libraries with the `fmu` profile for `platform`, and [`EXECUTABLES`] on
/// this machine's (the guardian alone on another); returns the path of each by library or
/// executable name.
fn build_libraries<'a>(
    root: &Path,
    fmus: impl IntoIterator<Item = &'a Fmu>,
    platform: Platform,
) -> Result<HashMap<String, PathBuf>, PackageError> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
    let mut command = Command::new(cargo);
    command.current_dir(root).args([
        "build",
        "--profile",
        "fmu",
        "--message-format=json-render-diagnostics",
        "--lib",
    ]);
    for fmu in fmus {
        command.args(["--package", fmu.package]);
    }
    match platform.target {
        // Cross-built for Windows: the guardian, which ships in its FMU; the card's
        // emulator process is Unix code.
        Some(target) => {
            command.args(["--target", target]);
            let (package, guardian) = EXECUTABLES[0];
            command.args(["--package", package, "--bin", guardian]);
        }
        None if cfg!(unix) => {
            for (package, executable) in EXECUTABLES {
                command.args(["--package", package, "--bin", executable]);
            }
        }
        None => {}
    }
    let mut child = command
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .map_err(|e| PackageError::Build(format!("cannot run cargo: {e}")))?;
    let mut libraries = HashMap::new();
    for line in BufReader::new(child.stdout.take().expect("stdout is piped")).lines() {
        let line = line.map_err(|e| PackageError::Build(e.to_string()))?;
        let Ok(message) = serde_json::from_str::<serde_json::Value>(&line) else {
            continue;
        };
        if message["reason"] != "compiler-artifact" {
            continue;
        }
        let name = message["target"]["name"]
            .as_str()
            .unwrap_or_default()
            .to_owned();
        if let Some(executable) = message["executable"].as_str() {
            libraries.insert(name, PathBuf::from(executable));
            continue;
        }
        if !message["target"]["crate_types"]
            .to_string()
            .contains("cdylib")
        {
            continue;
        }
        let library = message["filenames"]
            .as_array()
            .into_iter()
            .flatten()
            .filter_map(|f| f.as_str())
            .find(|f| f.ends_with(platform.library_suffix));
        if let Some(library) = library {
            libraries.insert(name, PathBuf::from(library));
        }
    }
    let status = child
        .wait()
        .map_err(|e| PackageError::Build(e.to_string()))?;
    if !status.success() {
        return Err(PackageError::Build(status.to_string()));
    }
    Ok(libraries)
}

/// The archive's entries, as (path inside the zip, bytes, executable).
type Entries = Vec<(String, Vec<u8>, bool)>;

/// Writes a reproducible zip (an FMU, an SSP); returns its size in bytes.
pub fn write_zip(path: &Path, mut entries: Entries) -> Result<u64, PackageError> {
    entries.sort_by(|a, b| a.0.cmp(&b.0));
    // Written beside the target, then renamed: a failure never leaves a damaged archive.
    let mut partial = path.as_os_str().to_owned();
    partial.push(".partial");
    let partial = PathBuf::from(partial);
    let file = files::create_new(&partial, true).map_err(|source| PackageError::File {
        path: partial.clone(),
        source,
    })?;
    let mut zip = ZipWriter::new(file);
    let zip_error = |source| PackageError::Zip {
        path: path.to_owned(),
        source,
    };
    for (name, bytes, executable) in &entries {
        let options = SimpleFileOptions::default()
            .compression_method(CompressionMethod::Deflated)
            .last_modified_time(DateTime::default())
            .unix_permissions(if *executable { 0o755 } else { 0o644 });
        zip.start_file(name.as_str(), options).map_err(zip_error)?;
        zip.write_all(bytes).map_err(io_error(path))?;
    }
    zip.finish().map_err(zip_error)?;
    std::fs::rename(&partial, path).map_err(io_error(path))?;
    Ok(std::fs::metadata(path).map_err(io_error(path))?.len())
}

/// The generated parameter files, by cargo package.
pub type Generated = HashMap<&'static str, String>;

/// The parameter files of those of `fmus` whose files are generated, from `design`.
pub fn generate<'a>(
    root: &Path,
    fmus: impl IntoIterator<Item = &'a Fmu>,
    design: &Design,
) -> Result<Generated, PackageError> {
    fmus.into_iter()
        .filter_map(|fmu| match fmu.parameters {
            Parameters::Generated(generate) => Some(
                generate(design, root)
                    .map(|text| (fmu.package, text))
                    .map_err(PackageError::Identification),
            ),
            Parameters::File(_) => None,
        })
        .collect()
}

/// The parameter file of an FMU: read, or one of the generated ones.
fn parameter_text(
    root: &Path,
    fmu: &Fmu,
    generated: &Generated,
) -> Result<(String, String), PackageError> {
    match fmu.parameters {
        Parameters::File(file) => {
            let path = root.join(file);
            Ok((
                std::fs::read_to_string(&path).map_err(io_error(&path))?,
                file.to_owned(),
            ))
        }
        Parameters::Generated(_) => {
            let text = generated
                .get(fmu.package)
                .ok_or(PackageError::MissingParameters(fmu.package))?;
            Ok((
                text.clone(),
                format!("the parameters identified for {}", fmu.package),
            ))
        }
    }
}

fn package_one(
    root: &Path,
    dist: &Path,
    fmu: &Fmu,
    built: &Built,
    generated: &Generated,
) -> Result<Packaged, PackageError> {
    let (parameters, origin) = parameter_text(root, fmu, generated)?;
    let (description, fmi3) =
        (fmu.describe)(&parameters, &origin).map_err(|message| PackageError::Description {
            file: origin.clone(),
            message,
        })?;
    let name = description.model_name.clone();
    let problems: Vec<String> = description
        .validate()
        .iter()
        .map(ToString::to_string)
        .collect();
    if !problems.is_empty() {
        return Err(PackageError::Invalid { name, problems });
    }
    let xml = description
        .to_xml()
        .map_err(|e| PackageError::Description {
            file: origin,
            message: e.to_string(),
        })?;
    let identifier = &description.co_simulation.model_identifier;
    // What both standards' archives hold: the resources, the documentation and, by
    // platform, the library and the executables beside it.
    let mut shared = vec![
        (
            format!("resources/{}", fmu_runtime::PARAMETER_FILE),
            parameters.clone().into_bytes(),
            false,
        ),
        (
            "documentation/index.html".to_owned(),
            documentation(&description, &parameters).into_bytes(),
            false,
        ),
    ];
    let mut binaries = Vec::new();
    let mut platforms = Vec::new();
    for (platform, libraries) in built {
        platforms.push(platform.folder);
        let library = libraries
            .get(fmu.lib_name)
            .ok_or(PackageError::MissingLibrary(fmu.package))?;
        binaries.push((
            *platform,
            format!("{identifier}{}", platform.library_suffix),
            std::fs::read(library).map_err(io_error(library))?,
        ));
        for executable in fmu.executables {
            let path = libraries
                .get(*executable)
                .ok_or(PackageError::MissingLibrary(executable))?;
            binaries.push((
                *platform,
                format!("{executable}{}", platform.executable_suffix),
                std::fs::read(path).map_err(io_error(path))?,
            ));
        }
    }
    for (name, file) in fmu.extra_resources {
        let path = root.join(file);
        shared.push((
            format!("resources/{name}"),
            std::fs::read(&path).map_err(io_error(&path))?,
            false,
        ));
    }
    if let Some(package) = &fmu.vendored {
        for (name, bytes) in package.vendor(&crate::vendor::cache_folder(root))? {
            shared.push((format!("resources/{name}"), bytes, false));
        }
    }
    let archive = |description: String, folder: fn(&Platform) -> &'static str| {
        let mut entries = vec![(
            "modelDescription.xml".to_owned(),
            description.into_bytes(),
            false,
        )];
        entries.extend(shared.iter().cloned());
        entries.extend(binaries.iter().map(|(platform, file, bytes)| {
            (
                format!("binaries/{}/{file}", folder(platform)),
                bytes.clone(),
                true,
            )
        }));
        entries
    };
    let fmi3_dist = dist.join("fmi3");
    std::fs::create_dir_all(&fmi3_dist).map_err(io_error(&fmi3_dist))?;
    write_zip(
        &fmi3_dist.join(format!("{name}.fmu")),
        archive(fmi3.to_xml(), |p| p.fmi3_folder),
    )?;
    let entries = archive(xml, |p| p.folder);
    let path = dist.join(format!("{name}.fmu"));
    let bytes = write_zip(&path, entries)?;
    Ok(Packaged {
        name,
        path,
        description,
        bytes,
        platforms,
    })
}

/// Packages `fmus` (their libraries built) into `dist` with the `generated` parameter
/// files, printing a table of what it wrote.
fn package_built<'a>(
    root: &Path,
    dist: &Path,
    fmus: impl IntoIterator<Item = &'a Fmu>,
    libraries: &Built,
    generated: &Generated,
) -> Result<Vec<Packaged>, PackageError> {
    std::fs::create_dir_all(dist).map_err(io_error(dist))?;
    let packaged = fmus
        .into_iter()
        .map(|fmu| package_one(root, dist, fmu, libraries, generated))
        .collect::<Result<Vec<_>, _>>()?;
    println!(
        "{:<28} {:>9} {:>10}  {:<15} validation",
        "FMU", "variables", "bytes", "binaries"
    );
    for p in &packaged {
        let variables = p.description.model_variables.variables.len();
        println!(
            "{:<28} {:>9} {:>10}  {:<15} ok ({})",
            format!("{}.fmu", p.name),
            variables,
            p.bytes,
            p.platforms.join(" "),
            p.path.display()
        );
    }
    println!(
        "and each one's FMI 3.0 twin, the same library, in {}",
        dist.join("fmi3").display()
    );
    Ok(packaged)
}

/// Builds and packages the FMUs of the cargo packages `packages` into `dist` with
/// `design`'s parameter sets (commissioning packages a rig's set this way).
pub fn package_these(
    root: &Path,
    dist: &Path,
    packages: &[&str],
    design: &Design,
    targets: Targets,
) -> Result<Vec<Packaged>, PackageError> {
    let chosen: Vec<&Fmu> = FMUS
        .iter()
        .filter(|fmu| packages.contains(&fmu.package))
        .collect();
    let libraries = build_all(root, chosen.iter().copied(), targets)?;
    let generated = generate(root, chosen.iter().copied(), design)?;
    package_built(root, dist, chosen, &libraries, &generated)
}

/// Packages every FMU into `dist` for the platforms of `targets`, printing a table of what
/// it built. The identification and the design run only when their inputs changed or
/// `fresh` asks ([`crate::design_cache`]).
pub fn package(
    root: &Path,
    dist: &Path,
    targets: Targets,
    fresh: bool,
) -> Result<Vec<Packaged>, PackageError> {
    let libraries = build_all(root, FMUS, targets)?;
    let generated = crate::design_cache::cached_or_computed(root, fresh, || {
        let plant =
            read_plant(&root.join(HEATING_PLANT)).map_err(|message| PackageError::Description {
                file: HEATING_PLANT.to_owned(),
                message,
            })?;
        let (identification, experiments) =
            identify_heating_plant(plant).map_err(PackageError::Identification)?;
        let design =
            Design::identified(&identification, &experiments.regimes, FACTORY_ORIGIN, root)
                .map_err(PackageError::Identification)?;
        generate(root, FMUS, &design)
    })?;
    let packaged = package_built(root, dist, FMUS, &libraries, &generated)?;
    for variant in &crate::ssp::VARIANTS {
        let ssp = crate::ssp::write_closed_loop(variant, dist, &packaged)?;
        println!(
            "{:<28} {:>9} {:>10}  connectors checked ({})",
            variant.file,
            "",
            std::fs::metadata(&ssp).map_or(0, |m| m.len()),
            ssp.display()
        );
    }
    Ok(packaged)
}
