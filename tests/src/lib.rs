//! A small FMI 2.0 co-simulation importer over libloading, independent of the export
//! runtime: it unzips a packaged `.fmu`, loads its library, and calls the C functions
//! with its own C types. The tests and benchmarks use it to drive the FMUs as a master does.

use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// `dist/` of the workspace, or `$THERMO_DIST`.
pub fn dist() -> PathBuf {
    std::env::var_os("THERMO_DIST")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../dist"))
}

/// The path of a packaged FMU; panics with advice when it has not been built.
pub fn fmu_file(name: &str) -> PathBuf {
    let path = dist().join(format!("{name}.fmu"));
    assert!(path.exists(), "{} is missing: run `cargo xtask package` first", path.display());
    path
}

pub const OK: c_int = 0;
pub const ERROR: c_int = 3;

/// The logger as our FMUs call it: format "%s", then the message. Declared with the
/// message as a sixth fixed argument, which the x86-64 and AArch64 Linux calling
/// conventions pass exactly as the variadic one.
type Logger = unsafe extern "C" fn(*mut c_void, *const c_char, c_int, *const c_char, *const c_char, *const c_char);

#[repr(C)]
struct CallbackFunctions {
    logger: Logger,
    allocate_memory: *const c_void,
    free_memory: *const c_void,
    step_finished: *const c_void,
    environment: *mut c_void,
}

unsafe extern "C" fn collect(env: *mut c_void, _name: *const c_char, status: c_int, category: *const c_char, format: *const c_char, message: *const c_char) {
    let log = &*(env as *const Mutex<Vec<String>>);
    let text = if CStr::from_ptr(format).to_bytes() == b"%s" { message } else { format };
    let line = format!(
        "[{status}] {}: {}",
        CStr::from_ptr(category).to_string_lossy(),
        CStr::from_ptr(text).to_string_lossy()
    );
    log.lock().unwrap().push(line);
}

type Component = *mut c_void;

/// The functions of one loaded FMU library.
pub struct Library {
    _dir: tempfile::TempDir,
    _lib: libloading::Library,
    resources: CString,
    pub guid: CString,
    instantiate: unsafe extern "C" fn(*const c_char, c_int, *const c_char, *const c_char, *const CallbackFunctions, c_int, c_int) -> Component,
    free_instance: unsafe extern "C" fn(Component),
    setup_experiment: unsafe extern "C" fn(Component, c_int, f64, f64, c_int, f64) -> c_int,
    enter_initialization_mode: unsafe extern "C" fn(Component) -> c_int,
    exit_initialization_mode: unsafe extern "C" fn(Component) -> c_int,
    pub set_real: unsafe extern "C" fn(Component, *const u32, usize, *const f64) -> c_int,
    pub get_real: unsafe extern "C" fn(Component, *const u32, usize, *mut f64) -> c_int,
    pub set_boolean: unsafe extern "C" fn(Component, *const u32, usize, *const c_int) -> c_int,
    pub do_step: unsafe extern "C" fn(Component, f64, f64, c_int) -> c_int,
}

fn guid_of(model_description: &str) -> String {
    let start = model_description.find("guid=\"").expect("modelDescription.xml has a guid") + 6;
    let end = start + model_description[start..].find('"').expect("guid attribute is closed");
    model_description[start..end].to_owned()
}

fn identifier_of(model_description: &str) -> String {
    let start = model_description.find("modelIdentifier=\"").expect("CoSimulation has a modelIdentifier") + 17;
    let end = start + model_description[start..].find('"').expect("attribute is closed");
    model_description[start..end].to_owned()
}

impl Library {
    /// Unzips and loads a packaged FMU.
    pub fn load(fmu: &Path) -> Library {
        let dir = tempfile::tempdir().unwrap();
        zip::ZipArchive::new(std::fs::File::open(fmu).unwrap()).unwrap().extract(dir.path()).unwrap();
        let description = std::fs::read_to_string(dir.path().join("modelDescription.xml")).unwrap();
        let so = dir.path().join("binaries/linux64").join(format!("{}.so", identifier_of(&description)));
        let resources = CString::new(format!("file://{}", dir.path().join("resources").display())).unwrap();
        unsafe {
            let lib = libloading::Library::new(&so).unwrap();
            macro_rules! symbol {
                ($name:literal) => {
                    *lib.get(concat!($name, "\0").as_bytes()).unwrap()
                };
            }
            Library {
                instantiate: symbol!("fmi2Instantiate"),
                free_instance: symbol!("fmi2FreeInstance"),
                setup_experiment: symbol!("fmi2SetupExperiment"),
                enter_initialization_mode: symbol!("fmi2EnterInitializationMode"),
                exit_initialization_mode: symbol!("fmi2ExitInitializationMode"),
                set_real: symbol!("fmi2SetReal"),
                get_real: symbol!("fmi2GetReal"),
                set_boolean: symbol!("fmi2SetBoolean"),
                do_step: symbol!("fmi2DoStep"),
                guid: CString::new(guid_of(&description)).unwrap(),
                resources,
                _lib: lib,
                _dir: dir,
            }
        }
    }
}

/// One instance, freed on drop; its log messages are collected.
pub struct Instance<'a> {
    lib: &'a Library,
    pub c: Component,
    log: Box<Mutex<Vec<String>>>,
    _callbacks: Box<CallbackFunctions>,
}

impl<'a> Instance<'a> {
    /// Instantiates, sets the Booleans given, and initialises at t = 0.
    pub fn initialised(lib: &'a Library, booleans: &[(u32, bool)]) -> Instance<'a> {
        let log = Box::new(Mutex::new(Vec::new()));
        let callbacks = Box::new(CallbackFunctions {
            logger: collect,
            allocate_memory: std::ptr::null(),
            free_memory: std::ptr::null(),
            step_finished: std::ptr::null(),
            environment: &*log as *const Mutex<Vec<String>> as *mut c_void,
        });
        unsafe {
            let c = (lib.instantiate)(c"bench".as_ptr(), 1, lib.guid.as_ptr(), lib.resources.as_ptr(), &*callbacks, 0, 0);
            let instance = Instance { lib, c, log, _callbacks: callbacks };
            assert!(!c.is_null(), "fmi2Instantiate failed: {:?}", instance.messages());
            assert_eq!((lib.setup_experiment)(c, 0, 0.0, 0.0, 0, 0.0), OK);
            assert_eq!((lib.enter_initialization_mode)(c), OK);
            for &(vr, value) in booleans {
                assert_eq!((lib.set_boolean)(c, &vr, 1, &c_int::from(value)), OK);
            }
            assert_eq!((lib.exit_initialization_mode)(c), OK, "{:?}", instance.messages());
            instance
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
