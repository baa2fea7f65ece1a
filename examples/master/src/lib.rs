//! A small FMI 2.0 co-simulation master over libloading, independent of the export
//! runtime: it unzips a packaged `.fmu`, reads its modelDescription.xml, loads its
//! library, and calls the C functions with its own C types. The examples run the paper's
//! experiments with it; the tests and benchmarks drive the FMUs with it as a master does.

use std::collections::HashMap;
use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use model_description::ModelDescription;

/// What goes wrong when loading or driving an FMU; the messages name the FMU or variable.
#[derive(Debug, thiserror::Error)]
pub enum MasterError {
    #[error("{path}: {reason}")]
    Load { path: String, reason: String },
    #[error("{fmu} has no {kind} variable {name:?}")]
    NoVariable {
        fmu: String,
        kind: &'static str,
        name: String,
    },
    #[error("{fmu}: {function} returned status {status}; the FMU logged: {log}")]
    Call {
        fmu: String,
        function: &'static str,
        status: c_int,
        log: String,
    },
}

/// `dist/` of the workspace, or `$THERMO_DIST`.
pub fn dist() -> PathBuf {
    std::env::var_os("THERMO_DIST")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../dist"))
}

/// The path of a packaged FMU; panics with advice when it has not been built.
pub fn fmu_file(name: &str) -> PathBuf {
    let path = dist().join(format!("{name}.fmu"));
    assert!(
        path.exists(),
        "{} is missing: run `cargo xtask package` first",
        path.display()
    );
    path
}

pub const OK: c_int = 0;
pub const ERROR: c_int = 3;

/// The logger as our FMUs call it: format "%s", then the message. Declared with the
/// message as a sixth fixed argument, which the x86-64 and AArch64 Linux calling
/// conventions, and Windows x64's (a pointer past the fourth on the stack either way),
/// pass exactly as the variadic one.
type Logger = unsafe extern "C" fn(
    *mut c_void,
    *const c_char,
    c_int,
    *const c_char,
    *const c_char,
    *const c_char,
);

#[repr(C)]
struct CallbackFunctions {
    logger: Logger,
    allocate_memory: *const c_void,
    free_memory: *const c_void,
    step_finished: *const c_void,
    environment: *mut c_void,
}

unsafe extern "C" fn collect(
    env: *mut c_void,
    _name: *const c_char,
    status: c_int,
    category: *const c_char,
    format: *const c_char,
    message: *const c_char,
) {
    let log = &*(env as *const Mutex<Vec<String>>);
    let text = if CStr::from_ptr(format).to_bytes() == b"%s" {
        message
    } else {
        format
    };
    let line = format!(
        "[{status}] {}: {}",
        CStr::from_ptr(category).to_string_lossy(),
        CStr::from_ptr(text).to_string_lossy()
    );
    log.lock().unwrap().push(line);
}

type Component = *mut c_void;

/// The FMU's library for the platform this master runs on, in its unzipped folder (FMI
/// 2.0, section 2.3).
pub fn library_path(unzipped: &Path, identifier: &str) -> PathBuf {
    if cfg!(windows) {
        unzipped
            .join("binaries")
            .join("win64")
            .join(format!("{identifier}.dll"))
    } else {
        unzipped
            .join("binaries")
            .join("linux64")
            .join(format!("{identifier}.so"))
    }
}

/// The `file:` URI of an absolute local folder (RFC 8089), as fmpy gives it:
/// `file:///tmp/a%20b` on Unix, `file:///C:/Users/a%20b` on Windows (a drive path, its
/// separators as `/`); every byte of the path outside the unreserved characters, `/` and
/// `:` percent-encoded.
pub fn file_uri(folder: &Path) -> String {
    let text = folder.to_string_lossy();
    let text = if text.starts_with('/') {
        text.into_owned()
    } else {
        format!("/{}", text.replace('\\', "/"))
    };
    let mut uri = String::from("file://");
    for byte in text.bytes() {
        if byte.is_ascii_alphanumeric() || b"-._~/:".contains(&byte) {
            uri.push(char::from(byte));
        } else {
            uri.push_str(&format!("%{byte:02X}"));
        }
    }
    uri
}

/// The functions of one loaded FMU library, and its variables by name.
pub struct Library {
    pub name: String,
    variables: HashMap<String, (&'static str, u32)>,
    _dir: tempfile::TempDir,
    _lib: libloading::Library,
    resources: CString,
    pub guid: CString,
    instantiate: unsafe extern "C" fn(
        *const c_char,
        c_int,
        *const c_char,
        *const c_char,
        *const CallbackFunctions,
        c_int,
        c_int,
    ) -> Component,
    free_instance: unsafe extern "C" fn(Component),
    setup_experiment: unsafe extern "C" fn(Component, c_int, f64, f64, c_int, f64) -> c_int,
    enter_initialization_mode: unsafe extern "C" fn(Component) -> c_int,
    exit_initialization_mode: unsafe extern "C" fn(Component) -> c_int,
    pub set_real: unsafe extern "C" fn(Component, *const u32, usize, *const f64) -> c_int,
    pub get_real: unsafe extern "C" fn(Component, *const u32, usize, *mut f64) -> c_int,
    set_integer: unsafe extern "C" fn(Component, *const u32, usize, *const c_int) -> c_int,
    set_boolean: unsafe extern "C" fn(Component, *const u32, usize, *const c_int) -> c_int,
    set_string: unsafe extern "C" fn(Component, *const u32, usize, *const *const c_char) -> c_int,
    pub do_step: unsafe extern "C" fn(Component, f64, f64, c_int) -> c_int,
}

impl Library {
    /// Unzips and loads a packaged FMU.
    pub fn load(fmu: &Path) -> Result<Library, MasterError> {
        let fail = |reason: String| MasterError::Load {
            path: fmu.display().to_string(),
            reason,
        };
        let dir = tempfile::tempdir().map_err(|e| fail(e.to_string()))?;
        let file = std::fs::File::open(fmu).map_err(|e| fail(e.to_string()))?;
        zip::ZipArchive::new(file)
            .and_then(|mut a| a.extract(dir.path()))
            .map_err(|e| fail(e.to_string()))?;
        let xml = std::fs::read_to_string(dir.path().join("modelDescription.xml"))
            .map_err(|e| fail(e.to_string()))?;
        let description = ModelDescription::from_xml(&xml).map_err(|e| fail(e.to_string()))?;
        let identifier = &description.co_simulation.model_identifier;
        let library = library_path(dir.path(), identifier);
        let resources = CString::new(file_uri(&dir.path().join("resources")))
            .map_err(|e| fail(e.to_string()))?;
        let variables = description
            .model_variables
            .variables
            .iter()
            .map(|v| (v.name.clone(), (v.kind.type_name(), v.value_reference)))
            .collect();
        unsafe {
            let lib = libloading::Library::new(&library)
                .map_err(|e| fail(format!("{}: {e}", library.display())))?;
            macro_rules! symbol {
                ($name:literal) => {
                    *lib.get(concat!($name, "\0").as_bytes())
                        .map_err(|e| fail(e.to_string()))?
                };
            }
            Ok(Library {
                instantiate: symbol!("fmi2Instantiate"),
                free_instance: symbol!("fmi2FreeInstance"),
                setup_experiment: symbol!("fmi2SetupExperiment"),
                enter_initialization_mode: symbol!("fmi2EnterInitializationMode"),
                exit_initialization_mode: symbol!("fmi2ExitInitializationMode"),
                set_real: symbol!("fmi2SetReal"),
                get_real: symbol!("fmi2GetReal"),
                set_integer: symbol!("fmi2SetInteger"),
                set_boolean: symbol!("fmi2SetBoolean"),
                set_string: symbol!("fmi2SetString"),
                do_step: symbol!("fmi2DoStep"),
                guid: CString::new(description.guid.clone()).map_err(|e| fail(e.to_string()))?,
                name: description.model_name.clone(),
                variables,
                resources,
                _lib: lib,
                _dir: dir,
            })
        }
    }

    /// The value reference of a variable of the given type (`Real`, `Integer`, `Boolean`, `String`).
    pub fn value_reference(&self, kind: &'static str, name: &str) -> Result<u32, MasterError> {
        match self.variables.get(name) {
            Some(&(found, vr)) if found == kind => Ok(vr),
            _ => Err(MasterError::NoVariable {
                fmu: self.name.clone(),
                kind,
                name: name.to_owned(),
            }),
        }
    }
}

/// A start value for [`Instance::with_parameters`].
#[derive(Debug, Clone, PartialEq)]
pub enum Start {
    Real(f64),
    Integer(i32),
    Boolean(bool),
    String(String),
}

/// One instance, freed on drop; its log messages are collected.
pub struct Instance<'a> {
    lib: &'a Library,
    pub c: Component,
    log: Box<Mutex<Vec<String>>>,
    _callbacks: Box<CallbackFunctions>,
}

impl<'a> Instance<'a> {
    /// Instantiates, sets the start values given by name, and initialises at `start`.
    pub fn with_parameters(
        lib: &'a Library,
        name: &str,
        start: f64,
        values: &[(&str, Start)],
    ) -> Result<Instance<'a>, MasterError> {
        let instance = Self::instantiate(lib, name)?;
        let check = |function, status: c_int| {
            if status == OK {
                Ok(())
            } else {
                Err(MasterError::Call {
                    fmu: lib.name.clone(),
                    function,
                    status,
                    log: instance.messages().join(" | "),
                })
            }
        };
        unsafe {
            check(
                "fmi2SetupExperiment",
                (lib.setup_experiment)(instance.c, 0, 0.0, start, 0, 0.0),
            )?;
            check(
                "fmi2EnterInitializationMode",
                (lib.enter_initialization_mode)(instance.c),
            )?;
            for (variable, value) in values {
                let status = match value {
                    Start::Real(x) => {
                        (lib.set_real)(instance.c, &lib.value_reference("Real", variable)?, 1, x)
                    }
                    Start::Integer(i) => (lib.set_integer)(
                        instance.c,
                        &lib.value_reference("Integer", variable)?,
                        1,
                        i,
                    ),
                    Start::Boolean(b) => (lib.set_boolean)(
                        instance.c,
                        &lib.value_reference("Boolean", variable)?,
                        1,
                        &c_int::from(*b),
                    ),
                    Start::String(s) => {
                        let text = CString::new(s.as_str()).map_err(|e| MasterError::Load {
                            path: lib.name.clone(),
                            reason: e.to_string(),
                        })?;
                        (lib.set_string)(
                            instance.c,
                            &lib.value_reference("String", variable)?,
                            1,
                            &text.as_ptr(),
                        )
                    }
                };
                check("fmi2Set*", status)?;
            }
            check(
                "fmi2ExitInitializationMode",
                (lib.exit_initialization_mode)(instance.c),
            )?;
        }
        Ok(instance)
    }

    fn instantiate(lib: &'a Library, name: &str) -> Result<Instance<'a>, MasterError> {
        let log = Box::new(Mutex::new(Vec::new()));
        let callbacks = Box::new(CallbackFunctions {
            logger: collect,
            allocate_memory: std::ptr::null(),
            free_memory: std::ptr::null(),
            step_finished: std::ptr::null(),
            environment: &*log as *const Mutex<Vec<String>> as *mut c_void,
        });
        let name = CString::new(name).unwrap_or_default();
        let c = unsafe {
            (lib.instantiate)(
                name.as_ptr(),
                1,
                lib.guid.as_ptr(),
                lib.resources.as_ptr(),
                &*callbacks,
                0,
                0,
            )
        };
        if c.is_null() {
            let log = log.lock().map(|l| l.join(" | ")).unwrap_or_default();
            return Err(MasterError::Call {
                fmu: lib.name.clone(),
                function: "fmi2Instantiate",
                status: ERROR,
                log,
            });
        }
        Ok(Instance {
            lib,
            c,
            log,
            _callbacks: callbacks,
        })
    }

    /// Instantiates and initialises at t = 0 with the start values; panics on failure
    /// (for tests and benchmarks).
    pub fn initialised(lib: &'a Library) -> Instance<'a> {
        Self::with_parameters(lib, "test", 0.0, &[]).unwrap_or_else(|e| panic!("{e}"))
    }

    /// Sets Real variables.
    pub fn set(&mut self, vrs: &[u32], values: &[f64]) -> Result<(), MasterError> {
        let status = self.set_reals(vrs, values);
        self.check("fmi2SetReal", status)
    }

    /// Reads Real variables.
    pub fn get(&mut self, vrs: &[u32], values: &mut [f64]) -> Result<(), MasterError> {
        let status = self.get_reals(vrs, values);
        self.check("fmi2GetReal", status)
    }

    /// One communication step.
    pub fn step(&mut self, t: f64, h: f64) -> Result<(), MasterError> {
        let status = self.do_step(t, h);
        self.check("fmi2DoStep", status)
    }

    fn check(&self, function: &'static str, status: c_int) -> Result<(), MasterError> {
        if status == OK {
            Ok(())
        } else {
            Err(MasterError::Call {
                fmu: self.lib.name.clone(),
                function,
                status,
                log: self.messages().join(" | "),
            })
        }
    }

    pub fn messages(&self) -> Vec<String> {
        self.log.lock().unwrap().clone()
    }

    pub fn set_reals(&mut self, vrs: &[u32], values: &[f64]) -> c_int {
        unsafe { (self.lib.set_real)(self.c, vrs.as_ptr(), vrs.len(), values.as_ptr()) }
    }

    pub fn get_reals(&mut self, vrs: &[u32], values: &mut [f64]) -> c_int {
        unsafe { (self.lib.get_real)(self.c, vrs.as_ptr(), vrs.len(), values.as_mut_ptr()) }
    }

    pub fn do_step(&mut self, t: f64, h: f64) -> c_int {
        unsafe { (self.lib.do_step)(self.c, t, h, 1) }
    }
}

impl Drop for Instance<'_> {
    fn drop(&mut self) {
        unsafe { (self.lib.free_instance)(self.c) }
    }
}

#[cfg(test)]
mod tests {
    use super::file_uri;
    use std::path::Path;

    #[test]
    fn a_folder_becomes_a_file_uri_as_fmpy_writes_it() {
        // Python's pathlib.Path("/tmp/a b/été").as_uri() gives file:///tmp/a%20b/%C3%A9t%C3%A9.
        assert_eq!(
            file_uri(Path::new("/tmp/a b/été")),
            "file:///tmp/a%20b/%C3%A9t%C3%A9"
        );
        // PureWindowsPath(r"C:\Users\a b").as_uri() gives file:///C:/Users/a%20b.
        assert_eq!(
            file_uri(Path::new(r"C:\Users\a b")),
            "file:///C:/Users/a%20b"
        );
    }
}
