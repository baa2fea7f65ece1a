//! Every `fmi2*` function of a packaged FMU, loaded with libloading and called with raw
//! arguments (NULL pointers, garbage handles, any length): the importer the random-call
//! tester needs, where a well-behaved master (`examples/master`) would refuse to go. The
//! log messages of all instances are collected, with their status.

use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::path::Path;
use std::sync::Mutex;

use model_description::ModelDescription;

pub type Component = *mut c_void;
pub type FmuState = *mut c_void;
pub type Vr = u32;

/// `fmi2CallbackFunctions`, with the logger declared with the message as a sixth fixed
/// argument (our FMUs always call it with the format "%s").
#[repr(C)]
pub struct Callbacks {
    logger: unsafe extern "C" fn(
        *mut c_void,
        *const c_char,
        c_int,
        *const c_char,
        *const c_char,
        *const c_char,
    ),
    allocate_memory: *const c_void,
    free_memory: *const c_void,
    step_finished: *const c_void,
    environment: *mut c_void,
}

/// What the FMU logged: `(status, message)`.
pub type Log = Mutex<Vec<(c_int, String)>>;

unsafe extern "C" fn collect(
    env: *mut c_void,
    _name: *const c_char,
    status: c_int,
    _category: *const c_char,
    format: *const c_char,
    message: *const c_char,
) {
    let log = &*(env as *const Log);
    let text = if CStr::from_ptr(format).to_bytes() == b"%s" {
        message
    } else {
        format
    };
    if let Ok(mut log) = log.lock() {
        log.push((status, CStr::from_ptr(text).to_string_lossy().into_owned()));
    }
}

macro_rules! functions {
    ($($field:ident: $symbol:literal => fn($($arg:ty),*) $(-> $ret:ty)?;)*) => {
        /// The functions of one FMU library.
        #[allow(clippy::type_complexity)]
        pub struct Functions {
            $(pub $field: unsafe extern "C" fn($($arg),*) $(-> $ret)?,)*
        }

        impl Functions {
            unsafe fn load(lib: &libloading::Library) -> Result<Self, libloading::Error> {
                Ok(Functions { $($field: *lib.get(concat!($symbol, "\0").as_bytes())?,)* })
            }
        }
    };
}

functions! {
    instantiate: "fmi2Instantiate" => fn(*const c_char, c_int, *const c_char, *const c_char, *const Callbacks, c_int, c_int) -> Component;
    free_instance: "fmi2FreeInstance" => fn(Component);
    set_debug_logging: "fmi2SetDebugLogging" => fn(Component, c_int, usize, *const *const c_char) -> c_int;
    setup_experiment: "fmi2SetupExperiment" => fn(Component, c_int, f64, f64, c_int, f64) -> c_int;
    enter_initialization_mode: "fmi2EnterInitializationMode" => fn(Component) -> c_int;
    exit_initialization_mode: "fmi2ExitInitializationMode" => fn(Component) -> c_int;
    terminate: "fmi2Terminate" => fn(Component) -> c_int;
    reset: "fmi2Reset" => fn(Component) -> c_int;
    get_real: "fmi2GetReal" => fn(Component, *const Vr, usize, *mut f64) -> c_int;
    get_integer: "fmi2GetInteger" => fn(Component, *const Vr, usize, *mut c_int) -> c_int;
    get_boolean: "fmi2GetBoolean" => fn(Component, *const Vr, usize, *mut c_int) -> c_int;
    get_string: "fmi2GetString" => fn(Component, *const Vr, usize, *mut *const c_char) -> c_int;
    set_real: "fmi2SetReal" => fn(Component, *const Vr, usize, *const f64) -> c_int;
    set_integer: "fmi2SetInteger" => fn(Component, *const Vr, usize, *const c_int) -> c_int;
    set_boolean: "fmi2SetBoolean" => fn(Component, *const Vr, usize, *const c_int) -> c_int;
    set_string: "fmi2SetString" => fn(Component, *const Vr, usize, *const *const c_char) -> c_int;
    get_fmu_state: "fmi2GetFMUstate" => fn(Component, *mut FmuState) -> c_int;
    set_fmu_state: "fmi2SetFMUstate" => fn(Component, FmuState) -> c_int;
    free_fmu_state: "fmi2FreeFMUstate" => fn(Component, *mut FmuState) -> c_int;
    serialized_fmu_state_size: "fmi2SerializedFMUstateSize" => fn(Component, FmuState, *mut usize) -> c_int;
    serialize_fmu_state: "fmi2SerializeFMUstate" => fn(Component, FmuState, *mut c_char, usize) -> c_int;
    deserialize_fmu_state: "fmi2DeSerializeFMUstate" => fn(Component, *const c_char, usize, *mut FmuState) -> c_int;
    get_directional_derivative: "fmi2GetDirectionalDerivative" => fn(Component, *const Vr, usize, *const Vr, usize, *const f64, *mut f64) -> c_int;
    enter_event_mode: "fmi2EnterEventMode" => fn(Component) -> c_int;
    set_time: "fmi2SetTime" => fn(Component, f64) -> c_int;
    do_step: "fmi2DoStep" => fn(Component, f64, f64, c_int) -> c_int;
    cancel_step: "fmi2CancelStep" => fn(Component) -> c_int;
    get_status: "fmi2GetStatus" => fn(Component, c_int, *mut c_int) -> c_int;
    get_real_status: "fmi2GetRealStatus" => fn(Component, c_int, *mut f64) -> c_int;
    get_integer_status: "fmi2GetIntegerStatus" => fn(Component, c_int, *mut c_int) -> c_int;
    get_boolean_status: "fmi2GetBooleanStatus" => fn(Component, c_int, *mut c_int) -> c_int;
    get_string_status: "fmi2GetStringStatus" => fn(Component, c_int, *mut *const c_char) -> c_int;
}

/// One unzipped, loaded FMU, its description and the log of its instances.
pub struct RawFmu {
    pub name: String,
    pub description: ModelDescription,
    pub guid: CString,
    pub resources: CString,
    pub f: Functions,
    pub log: Box<Log>,
    callbacks: Box<Callbacks>,
    _lib: libloading::Library,
    _dir: tempfile::TempDir,
}

// SAFETY: after loading, the functions, the callbacks and the strings are only read; the
// log is behind a mutex. Distinct instances of an FMU may be driven from distinct threads
// (the FMUs declare nothing else), which is what the tests do.
unsafe impl Send for RawFmu {}
unsafe impl Sync for RawFmu {}

/// The packaged FMUs in `dist`, by file name.
pub fn packaged(dist: &Path) -> std::io::Result<Vec<std::path::PathBuf>> {
    let mut paths: Vec<_> = std::fs::read_dir(dist)?
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "fmu"))
        .collect();
    paths.sort();
    Ok(paths)
}

impl RawFmu {
    pub fn load(fmu: &Path) -> Result<RawFmu, String> {
        let fail = |e: &dyn std::fmt::Display| format!("{}: {e}", fmu.display());
        let dir = tempfile::tempdir().map_err(|e| fail(&e))?;
        let file = std::fs::File::open(fmu).map_err(|e| fail(&e))?;
        zip::ZipArchive::new(file)
            .and_then(|mut a| a.extract(dir.path()))
            .map_err(|e| fail(&e))?;
        let xml = std::fs::read_to_string(dir.path().join("modelDescription.xml"))
            .map_err(|e| fail(&e))?;
        let description = ModelDescription::from_xml(&xml).map_err(|e| fail(&e))?;
        let so = master::library_path(dir.path(), &description.co_simulation.model_identifier);
        let resources =
            CString::new(master::file_uri(&dir.path().join("resources"))).map_err(|e| fail(&e))?;
        let log: Box<Log> = Box::default();
        let callbacks = Box::new(Callbacks {
            logger: collect,
            allocate_memory: std::ptr::null(),
            free_memory: std::ptr::null(),
            step_finished: std::ptr::null(),
            environment: &*log as *const Log as *mut c_void,
        });
        // SAFETY: loading a library runs its initialisers; ours have none that matter.
        let lib = unsafe { libloading::Library::new(&so) }.map_err(|e| fail(&e))?;
        // SAFETY: the symbols are the FMI 2.0 functions with these signatures.
        let f = unsafe { Functions::load(&lib) }.map_err(|e| fail(&e))?;
        Ok(RawFmu {
            name: description.model_name.clone(),
            guid: CString::new(description.guid.clone()).map_err(|e| fail(&e))?,
            description,
            resources,
            f,
            log,
            callbacks,
            _lib: lib,
            _dir: dir,
        })
    }

    /// `fmi2Instantiate` for co-simulation with this FMU's GUID and resources, or another GUID.
    pub fn instantiate(&self, guid: Option<&CStr>) -> Component {
        let guid = guid.unwrap_or(&self.guid);
        // SAFETY: every pointer is a valid NUL-terminated string or the callbacks, which outlive the instance.
        unsafe {
            (self.f.instantiate)(
                c"random".as_ptr(),
                1,
                guid.as_ptr(),
                self.resources.as_ptr(),
                &*self.callbacks,
                0,
                0,
            )
        }
    }

    /// The messages logged since the last call, emptied.
    pub fn take_log(&self) -> Vec<(c_int, String)> {
        std::mem::take(
            &mut *self
                .log
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner),
        )
    }
}
