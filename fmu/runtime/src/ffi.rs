//! The C boundary: FMI 2.0 C types and one generic function per `fmi2*` entry point.
//!
//! This is the only module with `unsafe` code. Every entry point here
//! 1. looks the component up among the live instances (NULL, freed, foreign or garbage:
//!    `fmi2Error`, never a dereference): the component a master holds is a handle into
//!    the table of live instances, and an `fmi2FMUstate` one into the table of saved states,
//! 2. turns C pointers and lengths into slices and strings (NULL where data is needed: `fmi2Error`),
//! 3. runs the safe [`Instance`] method inside `catch_unwind`: a panic is logged,
//!    the instance becomes Fatal, its device is made safe, and `fmi2Fatal` is returned,
//!    so no unwind ever crosses into the host.
//!
//! [`export_fmi2!`](crate::export_fmi2) defines the unprefixed `extern "C"` symbols
//! that forward to these functions.

use std::collections::BTreeMap;
use std::ffi::{c_char, c_int, c_void, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, AtomicPtr, AtomicUsize, Ordering};
use std::sync::Mutex;

use crate::instance::{CallError, CallResult, Instance, InstantiateArgs};
use crate::resources::resource_path;
use crate::Model;

pub type Component = *mut c_void;
pub type FmuState = *mut c_void;
pub type ValueReference = u32;

/// `fmi2Status`. Only ever produced by us, so an enum is safe here.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    OK = 0,
    Warning = 1,
    Discard = 2,
    Error = 3,
    Fatal = 4,
    Pending = 5,
}

impl Status {
    pub(crate) fn from_code(code: u64) -> Option<Self> {
        use Status::*;
        [OK, Warning, Discard, Error, Fatal, Pending]
            .get(code as usize)
            .copied()
    }
}

/// `fmi2Type` value for co-simulation.
pub const CO_SIMULATION: c_int = 1;

/// `fmi2StatusKind` values.
pub const DO_STEP_STATUS: c_int = 0;
pub const PENDING_STATUS: c_int = 1;
pub const LAST_SUCCESSFUL_TIME: c_int = 2;
pub const TERMINATED: c_int = 3;

/// `fmi2CallbackLogger`: variadic, so it is always called with the format `"%s"`.
pub type LoggerCallback =
    unsafe extern "C" fn(*mut c_void, *const c_char, Status, *const c_char, *const c_char, ...);

/// `fmi2CallbackFunctions`.
#[repr(C)]
pub struct CallbackFunctions {
    pub logger: Option<LoggerCallback>,
    pub allocate_memory: Option<unsafe extern "C" fn(usize, usize) -> *mut c_void>,
    pub free_memory: Option<unsafe extern "C" fn(*mut c_void)>,
    pub step_finished: Option<unsafe extern "C" fn(*mut c_void, Status)>,
    pub component_environment: *mut c_void,
}

/// The master's logger, copied out of its callback structure (FMI 2.0) or the arguments of
/// instantiation (FMI 3.0).
#[derive(Clone, Copy)]
pub(crate) enum Logger {
    Fmi2 {
        callback: LoggerCallback,
        environment: *mut c_void,
    },
    Fmi3 {
        callback: crate::ffi3::LogMessageCallback,
        environment: *mut c_void,
    },
}

fn c_string(text: &str) -> CString {
    CString::new(text.replace('\0', " ")).expect("NUL bytes were replaced")
}

impl Logger {
    /// Logs `message`; an FMI 3.0 master reads it in FMI 3.0's terms.
    pub(crate) fn emit(&self, instance_name: &CStr, status: Status, category: &str, message: &str) {
        let category = c_string(category);
        // SAFETY: the callback was supplied by the master for exactly this use; every
        // pointer is a valid NUL-terminated string that outlives the call.
        unsafe {
            match *self {
                Logger::Fmi2 {
                    callback,
                    environment,
                } => {
                    let message = c_string(message);
                    callback(
                        environment,
                        instance_name.as_ptr(),
                        status,
                        category.as_ptr(),
                        c"%s".as_ptr(),
                        message.as_ptr(),
                    )
                }
                Logger::Fmi3 {
                    callback,
                    environment,
                } => {
                    let message = c_string(&crate::ffi3::in_fmi3_terms(message));
                    callback(environment, status, category.as_ptr(), message.as_ptr())
                }
            }
        }
    }
}

/// Set while an instance of a single-instance model exists in this process.
static SINGLE_INSTANCE_TAKEN: AtomicBool = AtomicBool::new(false);

// ---- the table of live instances -------------------------------------------------------------

/// How many instances may be alive at once in one process.
const INSTANCE_SLOTS: usize = 1024;
/// A handle is `generation << HALF | (slot + 1)`: never NULL, and a slot's generation
/// moves on (modulo `GENERATIONS`) when its instance is freed, so an old handle names nothing.
const HALF: u32 = usize::BITS / 2;
const GENERATIONS: usize = 1 << HALF;

struct Slot {
    instance: AtomicPtr<c_void>,
    generation: AtomicUsize,
}

static SLOTS: [Slot; INSTANCE_SLOTS] = [const {
    Slot {
        instance: AtomicPtr::new(std::ptr::null_mut()),
        generation: AtomicUsize::new(0),
    }
}; INSTANCE_SLOTS];

fn decode(c: Component) -> Option<(&'static Slot, usize)> {
    let handle = c as usize;
    let index = (handle % GENERATIONS).checked_sub(1)?;
    Some((SLOTS.get(index)?, handle >> HALF))
}

/// Files a new instance; `None` when every slot is taken.
fn register(instance: *mut c_void) -> Option<Component> {
    SLOTS.iter().enumerate().find_map(|(index, slot)| {
        slot.instance
            .compare_exchange(
                std::ptr::null_mut(),
                instance,
                Ordering::AcqRel,
                Ordering::Acquire,
            )
            .ok()?;
        let generation = slot.generation.load(Ordering::Acquire);
        Some(((generation << HALF) | (index + 1)) as Component)
    })
}

/// The live instance a component names.
fn lookup(c: Component) -> Option<*mut c_void> {
    let (slot, generation) = decode(c)?;
    let instance = slot.instance.load(Ordering::Acquire);
    (!instance.is_null() && slot.generation.load(Ordering::Acquire) == generation)
        .then_some(instance)
}

/// Takes an instance out of the table; its handle names nothing from now on.
fn unregister(c: Component) -> Option<*mut c_void> {
    let (slot, generation) = decode(c)?;
    lookup(c)?;
    slot.generation
        .compare_exchange(
            generation,
            (generation + 1) % GENERATIONS,
            Ordering::AcqRel,
            Ordering::Acquire,
        )
        .ok()?;
    Some(slot.instance.swap(std::ptr::null_mut(), Ordering::AcqRel))
}

/// SAFETY: a live instance of this library is always an `Instance<M>` (one model per
/// library), and the standard forbids concurrent calls on one instance.
unsafe fn instance_of<'a, M: Model>(c: Component) -> Option<&'a mut Instance<M>> {
    lookup(c).and_then(|p| (p as *mut Instance<M>).as_mut())
}

// ---- the table of saved FMU states --------------------------------------------------------------

/// The saved states alive in this process, by handle, with the instance that owns each
/// (freed with it, as the standard has `fmi2FreeInstance` free all it allocated).
struct States {
    next: usize,
    saved: BTreeMap<usize, (usize, Vec<u8>)>,
}

static STATES: Mutex<States> = Mutex::new(States {
    next: 1,
    saved: BTreeMap::new(),
});

fn states() -> std::sync::MutexGuard<'static, States> {
    STATES
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

impl States {
    /// Forgets states; an empty table gives its memory back (so that nothing of it is
    /// left when the library is unloaded).
    fn forget(&mut self, keep: impl FnMut(&usize, &mut (usize, Vec<u8>)) -> bool) {
        self.saved.retain(keep);
        if self.saved.is_empty() {
            self.saved = BTreeMap::new();
        }
    }
}

fn unknown_state(function: &'static str, state: FmuState) -> CallError {
    CallError::BadArgument {
        function,
        message: format!(
            "FMUstate {state:p} is not a state of this FMU (freed, or never returned by it)"
        ),
    }
}

/// A copy of a saved state's bytes.
fn saved_state(function: &'static str, state: FmuState) -> CallResult<Vec<u8>> {
    if state.is_null() {
        return Err(null_argument(function, "FMUstate"));
    }
    states()
        .saved
        .get(&(state as usize))
        .map(|(_, blob)| blob.clone())
        .ok_or_else(|| unknown_state(function, state))
}

/// Stores a state in `*slot`: a new one when it is NULL, else over the one it names.
fn store_state(
    function: &'static str,
    owner: Component,
    slot: &mut FmuState,
    blob: Vec<u8>,
) -> CallResult<()> {
    let mut table = states();
    if slot.is_null() {
        let handle = table.next;
        table.next += 1;
        table.saved.insert(handle, (owner as usize, blob));
        *slot = handle as FmuState;
        return Ok(());
    }
    let entry = table
        .saved
        .get_mut(&(*slot as usize))
        .ok_or_else(|| unknown_state(function, *slot))?;
    *entry = (owner as usize, blob);
    Ok(())
}

fn panic_text(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_owned())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "unknown panic".to_owned())
}

/// Runs one call on an instance: checks, panic guard, error logging.
pub(crate) unsafe fn call<M: Model>(
    c: Component,
    function: &'static str,
    body: impl FnOnce(&mut Instance<M>) -> CallResult,
) -> Status {
    let Some(instance) = instance_of::<M>(c) else {
        return Status::Error;
    };
    let outcome = catch_unwind(AssertUnwindSafe(|| {
        instance.log_call(|| function.to_owned());
        match body(instance) {
            Ok(status) => status,
            Err(error) => instance.fail(&error),
        }
    }));
    match outcome {
        Ok(status) => status,
        Err(payload) => {
            let text = panic_text(payload.as_ref());
            let _ = catch_unwind(AssertUnwindSafe(|| {
                instance.fail_fatally(function, &text);
                instance.model.enter_safe_state();
            }));
            Status::Fatal
        }
    }
}

/// A slice from a C array; `None` when the pointer is NULL but elements were promised.
pub(crate) unsafe fn slice<'a, T>(ptr: *const T, n: usize) -> Option<&'a [T]> {
    if n == 0 {
        Some(&[])
    } else if ptr.is_null() {
        None
    } else {
        Some(std::slice::from_raw_parts(ptr, n))
    }
}

pub(crate) unsafe fn slice_mut<'a, T>(ptr: *mut T, n: usize) -> Option<&'a mut [T]> {
    if n == 0 {
        Some(&mut [])
    } else if ptr.is_null() {
        None
    } else {
        Some(std::slice::from_raw_parts_mut(ptr, n))
    }
}

pub(crate) fn null_argument(function: &'static str, what: &str) -> CallError {
    CallError::BadArgument {
        function,
        message: format!("{what} is NULL"),
    }
}

/// A C string argument, or `None` for NULL.
pub(crate) unsafe fn text<'a>(ptr: *const c_char) -> Option<std::borrow::Cow<'a, str>> {
    (!ptr.is_null()).then(|| CStr::from_ptr(ptr).to_string_lossy())
}

// ---- functions without an instance ---------------------------------------------------------

pub fn get_types_platform() -> *const c_char {
    c"default".as_ptr()
}

pub fn get_version() -> *const c_char {
    c"2.0".as_ptr()
}

/// `fmi2Instantiate`: NULL, with the reason logged when a logger exists, on any failure.
///
/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn instantiate<M: Model>(
    instance_name: *const c_char,
    fmu_type: c_int,
    guid: *const c_char,
    resource_location: *const c_char,
    functions: *const CallbackFunctions,
    _visible: c_int,
    logging_on: c_int,
) -> Component {
    let Some(logger) = functions.as_ref().and_then(|f| {
        f.logger.map(|callback| Logger::Fmi2 {
            callback,
            environment: f.component_environment,
        })
    }) else {
        return std::ptr::null_mut();
    };
    create::<M>(
        "fmi2Instantiate",
        logger,
        instance_name,
        logging_on != 0,
        || {
            if fmu_type != CO_SIMULATION {
                return Err(format!(
                    "fmuType {fmu_type} requested: this FMU supports co-simulation (1) only"
                ));
            }
            let guid = text(guid).ok_or("fmuGUID is NULL")?.into_owned();
            let location = text(resource_location).ok_or("fmuResourceLocation is NULL")?;
            let resources = resource_path(&location).map_err(|e| e.to_string())?;
            Ok((guid, resources))
        },
    )
}

/// Creates an instance, for `function` (the standard's instantiation function): the
/// instance name, and from `arguments` the GUID (or instantiation token) and the resources
/// folder. NULL, with the reason logged, on any failure.
///
/// # Safety
/// `instance_name` NULL or a NUL-terminated string.
pub(crate) unsafe fn create<M: Model>(
    function: &'static str,
    logger: Logger,
    instance_name: *const c_char,
    logging_on: bool,
    arguments: impl FnOnce() -> Result<(String, std::path::PathBuf), String>,
) -> Component {
    let name = text(instance_name).unwrap_or_default().into_owned();
    let refuse = |message: &str| {
        logger.emit(
            &c_string(&name),
            Status::Error,
            "logStatusError",
            &crate::instance::printable(&format!("{function}: {message}")),
        );
        std::ptr::null_mut()
    };
    let outcome = catch_unwind(AssertUnwindSafe(|| -> Result<Component, String> {
        if name.is_empty() {
            return Err("instanceName is NULL or empty".to_owned());
        }
        let (guid, resources) = arguments()?;
        if M::INFO.single_instance && SINGLE_INSTANCE_TAKEN.swap(true, Ordering::SeqCst) {
            return Err(format!(
                "{} allows only one instance per process, and one exists",
                M::INFO.model_name
            ));
        }
        let args = InstantiateArgs {
            name: &name,
            guid: &guid,
            resources: &resources,
            logging_on,
        };
        // A panic while the model is created must release the single-instance flag too.
        let created = catch_unwind(AssertUnwindSafe(|| Instance::<M>::new(args, logger)))
            .unwrap_or_else(|payload| {
                Err(format!(
                    "internal error (panic): {}",
                    panic_text(payload.as_ref())
                ))
            });
        match created {
            Ok(instance) => {
                instance.log(
                    Status::OK,
                    "logEvents",
                    &format!("instantiated from {}", resources.display()),
                );
                let pointer = Box::into_raw(Box::new(instance));
                register(pointer as *mut c_void).ok_or_else(|| {
                    drop(Box::from_raw(pointer));
                    release_single_instance::<M>();
                    format!("{INSTANCE_SLOTS} instances of this FMU are alive in this process: free one first")
                })
            }
            Err(message) => {
                release_single_instance::<M>();
                Err(message)
            }
        }
    }));
    match outcome {
        Ok(Ok(component)) => component,
        Ok(Err(message)) => refuse(&message),
        Err(payload) => refuse(&format!(
            "internal error (panic): {}",
            panic_text(payload.as_ref())
        )),
    }
}

fn release_single_instance<M: Model>() {
    if M::INFO.single_instance {
        SINGLE_INSTANCE_TAKEN.store(false, Ordering::SeqCst);
    }
}

/// Frees an instance and the states it saved; a component that names no live instance
/// (NULL, freed already, foreign) is ignored.
///
/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn free_instance<M: Model>(c: Component) {
    let Some(pointer) = unregister(c) else { return };
    let mut boxed = Box::from_raw(pointer as *mut Instance<M>);
    let _ = catch_unwind(AssertUnwindSafe(|| {
        boxed.model.enter_safe_state();
        drop(boxed);
    }));
    states().forget(|_, (owner, _)| *owner != c as usize);
    release_single_instance::<M>();
}

// ---- life cycle -------------------------------------------------------------------------------

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn set_debug_logging<M: Model>(
    c: Component,
    logging_on: c_int,
    n: usize,
    categories: *const *const c_char,
) -> Status {
    call::<M>(c, "fmi2SetDebugLogging", |instance| {
        const F: &str = "fmi2SetDebugLogging";
        let pointers = slice(categories, n).ok_or_else(|| null_argument(F, "categories"))?;
        let names = pointers
            .iter()
            .map(|&p| text(p).ok_or_else(|| null_argument(F, "a category")))
            .collect::<Result<Vec<_>, _>>()?;
        let names: Vec<&str> = names.iter().map(|name| name.as_ref()).collect();
        instance.set_debug_logging(logging_on != 0, &names)
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn setup_experiment<M: Model>(
    c: Component,
    _tolerance_defined: c_int,
    _tolerance: f64,
    start: f64,
    stop_defined: c_int,
    stop: f64,
) -> Status {
    call::<M>(c, "fmi2SetupExperiment", |instance| {
        instance.setup_experiment(start, (stop_defined != 0).then_some(stop))
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn enter_initialization_mode<M: Model>(c: Component) -> Status {
    call::<M>(
        c,
        "fmi2EnterInitializationMode",
        Instance::enter_initialization_mode,
    )
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn exit_initialization_mode<M: Model>(c: Component) -> Status {
    call::<M>(
        c,
        "fmi2ExitInitializationMode",
        Instance::exit_initialization_mode,
    )
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn terminate<M: Model>(c: Component) -> Status {
    call::<M>(c, "fmi2Terminate", Instance::terminate)
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn reset<M: Model>(c: Component) -> Status {
    call::<M>(c, "fmi2Reset", Instance::reset)
}

// ---- get and set --------------------------------------------------------------------------

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn get_real<M: Model>(
    c: Component,
    vr: *const ValueReference,
    n: usize,
    value: *mut f64,
) -> Status {
    call::<M>(c, "fmi2GetReal", |instance| {
        let vrs = slice(vr, n).ok_or_else(|| null_argument("fmi2GetReal", "vr"))?;
        let out = slice_mut(value, n).ok_or_else(|| null_argument("fmi2GetReal", "value"))?;
        instance.get_real(vrs, out)
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn set_real<M: Model>(
    c: Component,
    vr: *const ValueReference,
    n: usize,
    value: *const f64,
) -> Status {
    call::<M>(c, "fmi2SetReal", |instance| {
        let vrs = slice(vr, n).ok_or_else(|| null_argument("fmi2SetReal", "vr"))?;
        let values = slice(value, n).ok_or_else(|| null_argument("fmi2SetReal", "value"))?;
        instance.set_real(vrs, values)
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn get_integer<M: Model>(
    c: Component,
    vr: *const ValueReference,
    n: usize,
    value: *mut c_int,
) -> Status {
    call::<M>(c, "fmi2GetInteger", |instance| {
        let vrs = slice(vr, n).ok_or_else(|| null_argument("fmi2GetInteger", "vr"))?;
        let out = slice_mut(value, n).ok_or_else(|| null_argument("fmi2GetInteger", "value"))?;
        instance.get_integer(vrs, out)
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn set_integer<M: Model>(
    c: Component,
    vr: *const ValueReference,
    n: usize,
    value: *const c_int,
) -> Status {
    call::<M>(c, "fmi2SetInteger", |instance| {
        let vrs = slice(vr, n).ok_or_else(|| null_argument("fmi2SetInteger", "vr"))?;
        let values = slice(value, n).ok_or_else(|| null_argument("fmi2SetInteger", "value"))?;
        instance.set_integer(vrs, values)
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn get_boolean<M: Model>(
    c: Component,
    vr: *const ValueReference,
    n: usize,
    value: *mut c_int,
) -> Status {
    call::<M>(c, "fmi2GetBoolean", |instance| {
        let vrs = slice(vr, n).ok_or_else(|| null_argument("fmi2GetBoolean", "vr"))?;
        let out = slice_mut(value, n).ok_or_else(|| null_argument("fmi2GetBoolean", "value"))?;
        let mut flags = vec![false; n];
        let status = instance.get_boolean(vrs, &mut flags)?;
        out.iter_mut()
            .zip(flags)
            .for_each(|(slot, flag)| *slot = c_int::from(flag));
        Ok(status)
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn set_boolean<M: Model>(
    c: Component,
    vr: *const ValueReference,
    n: usize,
    value: *const c_int,
) -> Status {
    call::<M>(c, "fmi2SetBoolean", |instance| {
        let vrs = slice(vr, n).ok_or_else(|| null_argument("fmi2SetBoolean", "vr"))?;
        let values = slice(value, n).ok_or_else(|| null_argument("fmi2SetBoolean", "value"))?;
        let flags: Vec<bool> = values.iter().map(|&v| v != 0).collect();
        instance.set_boolean(vrs, &flags)
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn get_string<M: Model>(
    c: Component,
    vr: *const ValueReference,
    n: usize,
    value: *mut *const c_char,
) -> Status {
    call::<M>(c, "fmi2GetString", |instance| {
        let vrs = slice(vr, n).ok_or_else(|| null_argument("fmi2GetString", "vr"))?;
        let out = slice_mut(value, n).ok_or_else(|| null_argument("fmi2GetString", "value"))?;
        let strings = instance.get_string(vrs)?;
        out.iter_mut()
            .zip(strings)
            .for_each(|(slot, s)| *slot = s.as_ptr());
        Ok(Status::OK)
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn set_string<M: Model>(
    c: Component,
    vr: *const ValueReference,
    n: usize,
    value: *const *const c_char,
) -> Status {
    call::<M>(c, "fmi2SetString", |instance| {
        const F: &str = "fmi2SetString";
        let vrs = slice(vr, n).ok_or_else(|| null_argument(F, "vr"))?;
        let pointers = slice(value, n).ok_or_else(|| null_argument(F, "value"))?;
        // The bytes as they are: text that is not UTF-8 is refused by the instance, never
        // read as another name (a lossy decoding would open a different file).
        let strings = pointers
            .iter()
            .map(|&p| {
                (!p.is_null())
                    .then(|| CStr::from_ptr(p).to_bytes())
                    .ok_or_else(|| null_argument(F, "a string value"))
            })
            .collect::<Result<Vec<_>, _>>()?;
        instance.set_string(vrs, &strings)
    })
}

// ---- co-simulation ------------------------------------------------------------------------

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn do_step<M: Model>(
    c: Component,
    t: f64,
    h: f64,
    _no_set_fmu_state_prior: c_int,
) -> Status {
    call::<M>(c, "fmi2DoStep", |instance| instance.do_step(t, h))
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn get_status<M: Model>(c: Component, kind: c_int, value: *mut Status) -> Status {
    call::<M>(c, "fmi2GetStatus", |instance| {
        let slot = value
            .as_mut()
            .ok_or_else(|| null_argument("fmi2GetStatus", "value"))?;
        match kind {
            DO_STEP_STATUS => {
                *slot = instance.do_step_status()?;
                Ok(Status::OK)
            }
            _ => instance.status_not_available("fmi2GetStatus", kind),
        }
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn get_real_status<M: Model>(c: Component, kind: c_int, value: *mut f64) -> Status {
    call::<M>(c, "fmi2GetRealStatus", |instance| {
        let slot = value
            .as_mut()
            .ok_or_else(|| null_argument("fmi2GetRealStatus", "value"))?;
        match kind {
            LAST_SUCCESSFUL_TIME => {
                *slot = instance.last_successful_time()?;
                Ok(Status::OK)
            }
            _ => instance.status_not_available("fmi2GetRealStatus", kind),
        }
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn get_boolean_status<M: Model>(c: Component, kind: c_int, value: *mut c_int) -> Status {
    call::<M>(c, "fmi2GetBooleanStatus", |instance| {
        let slot = value
            .as_mut()
            .ok_or_else(|| null_argument("fmi2GetBooleanStatus", "value"))?;
        match kind {
            TERMINATED => {
                *slot = c_int::from(instance.terminated()?);
                Ok(Status::OK)
            }
            _ => instance.status_not_available("fmi2GetBooleanStatus", kind),
        }
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn get_integer_status<M: Model>(c: Component, kind: c_int) -> Status {
    call::<M>(c, "fmi2GetIntegerStatus", |instance| {
        instance.status_not_available("fmi2GetIntegerStatus", kind)
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn get_string_status<M: Model>(c: Component, kind: c_int) -> Status {
    call::<M>(c, "fmi2GetStringStatus", |instance| {
        instance.status_not_available("fmi2GetStringStatus", kind)
    })
}

/// An optional function this FMU does not provide: logged, `fmi2Error`.
///
/// # Safety
/// `c` as for every entry point.
pub unsafe fn unsupported<M: Model>(
    c: Component,
    function: &'static str,
    reason: &'static str,
) -> Status {
    call::<M>(c, function, |_| {
        Err(CallError::BadArgument {
            function,
            message: format!("not supported: {reason}"),
        })
    })
}

// ---- FMU state ---------------------------------------------------------------------------------

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn get_fmu_state<M: Model>(c: Component, state: *mut FmuState) -> Status {
    call::<M>(c, "fmi2GetFMUstate", |instance| {
        const F: &str = "fmi2GetFMUstate";
        let slot = state.as_mut().ok_or_else(|| null_argument(F, "FMUstate"))?;
        store_state(F, c, slot, instance.save_state()?)?;
        Ok(Status::OK)
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn set_fmu_state<M: Model>(c: Component, state: FmuState) -> Status {
    call::<M>(c, "fmi2SetFMUstate", |instance| {
        instance.restore_state(&saved_state("fmi2SetFMUstate", state)?)
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn free_fmu_state<M: Model>(c: Component, state: *mut FmuState) -> Status {
    call::<M>(c, "fmi2FreeFMUstate", |_| {
        if let Some(slot) = state.as_mut().filter(|slot| !slot.is_null()) {
            let handle = *slot as usize;
            let mut table = states();
            if !table.saved.contains_key(&handle) {
                return Err(unknown_state("fmi2FreeFMUstate", *slot));
            }
            table.forget(|&h, _| h != handle);
            *slot = std::ptr::null_mut();
        }
        Ok(Status::OK)
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn serialized_fmu_state_size<M: Model>(
    c: Component,
    state: FmuState,
    size: *mut usize,
) -> Status {
    call::<M>(c, "fmi2SerializedFMUstateSize", |_| {
        const F: &str = "fmi2SerializedFMUstateSize";
        let blob = saved_state(F, state)?;
        *size.as_mut().ok_or_else(|| null_argument(F, "size"))? = blob.len();
        Ok(Status::OK)
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn serialize_fmu_state<M: Model>(
    c: Component,
    state: FmuState,
    bytes: *mut c_char,
    size: usize,
) -> Status {
    call::<M>(c, "fmi2SerializeFMUstate", |_| {
        const F: &str = "fmi2SerializeFMUstate";
        let blob = saved_state(F, state)?;
        if size < blob.len() {
            return Err(CallError::BadArgument {
                function: F,
                message: format!(
                    "buffer of {size} bytes is smaller than the state ({} bytes)",
                    blob.len()
                ),
            });
        }
        let out = slice_mut(bytes as *mut u8, blob.len())
            .ok_or_else(|| null_argument(F, "serializedState"))?;
        out.copy_from_slice(&blob);
        Ok(Status::OK)
    })
}

/// # Safety
/// Arguments as the FMI 2.0 standard defines them.
pub unsafe fn deserialize_fmu_state<M: Model>(
    c: Component,
    bytes: *const c_char,
    size: usize,
    state: *mut FmuState,
) -> Status {
    call::<M>(c, "fmi2DeSerializeFMUstate", |instance| {
        const F: &str = "fmi2DeSerializeFMUstate";
        let blob =
            slice(bytes as *const u8, size).ok_or_else(|| null_argument(F, "serializedState"))?;
        let slot = state.as_mut().ok_or_else(|| null_argument(F, "FMUstate"))?;
        instance
            .check_state(blob)
            .map_err(|source| CallError::State {
                function: F,
                source,
            })?;
        store_state(F, c, slot, blob.to_vec())?;
        Ok(Status::OK)
    })
}

/// Exports every function of `fmi2Functions.h`, unprefixed, for one [`Model`] type.
/// Invoke it once, in the model's `cdylib` crate.
#[macro_export]
macro_rules! export_fmi2 {
    ($model:ty) => {
        const _: () = {
            use std::ffi::{c_char, c_int, c_void};
            use $crate::ffi::{
                self, CallbackFunctions, Component, FmuState, Status, ValueReference,
            };
            type M = $model;
            const CS_ONLY: &str = "this FMU implements co-simulation only";

            #[no_mangle]
            pub extern "C" fn fmi2GetTypesPlatform() -> *const c_char {
                ffi::get_types_platform()
            }
            #[no_mangle]
            pub extern "C" fn fmi2GetVersion() -> *const c_char {
                ffi::get_version()
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetDebugLogging(
                c: Component,
                on: c_int,
                n: usize,
                categories: *const *const c_char,
            ) -> Status {
                ffi::set_debug_logging::<M>(c, on, n, categories)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2Instantiate(
                name: *const c_char,
                kind: c_int,
                guid: *const c_char,
                resources: *const c_char,
                functions: *const CallbackFunctions,
                visible: c_int,
                logging_on: c_int,
            ) -> Component {
                ffi::instantiate::<M>(name, kind, guid, resources, functions, visible, logging_on)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2FreeInstance(c: Component) {
                ffi::free_instance::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetupExperiment(
                c: Component,
                tol_defined: c_int,
                tol: f64,
                start: f64,
                stop_defined: c_int,
                stop: f64,
            ) -> Status {
                ffi::setup_experiment::<M>(c, tol_defined, tol, start, stop_defined, stop)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2EnterInitializationMode(c: Component) -> Status {
                ffi::enter_initialization_mode::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2ExitInitializationMode(c: Component) -> Status {
                ffi::exit_initialization_mode::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2Terminate(c: Component) -> Status {
                ffi::terminate::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2Reset(c: Component) -> Status {
                ffi::reset::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetReal(
                c: Component,
                vr: *const ValueReference,
                n: usize,
                v: *mut f64,
            ) -> Status {
                ffi::get_real::<M>(c, vr, n, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetInteger(
                c: Component,
                vr: *const ValueReference,
                n: usize,
                v: *mut c_int,
            ) -> Status {
                ffi::get_integer::<M>(c, vr, n, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetBoolean(
                c: Component,
                vr: *const ValueReference,
                n: usize,
                v: *mut c_int,
            ) -> Status {
                ffi::get_boolean::<M>(c, vr, n, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetString(
                c: Component,
                vr: *const ValueReference,
                n: usize,
                v: *mut *const c_char,
            ) -> Status {
                ffi::get_string::<M>(c, vr, n, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetReal(
                c: Component,
                vr: *const ValueReference,
                n: usize,
                v: *const f64,
            ) -> Status {
                ffi::set_real::<M>(c, vr, n, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetInteger(
                c: Component,
                vr: *const ValueReference,
                n: usize,
                v: *const c_int,
            ) -> Status {
                ffi::set_integer::<M>(c, vr, n, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetBoolean(
                c: Component,
                vr: *const ValueReference,
                n: usize,
                v: *const c_int,
            ) -> Status {
                ffi::set_boolean::<M>(c, vr, n, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetString(
                c: Component,
                vr: *const ValueReference,
                n: usize,
                v: *const *const c_char,
            ) -> Status {
                ffi::set_string::<M>(c, vr, n, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetFMUstate(c: Component, s: *mut FmuState) -> Status {
                ffi::get_fmu_state::<M>(c, s)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetFMUstate(c: Component, s: FmuState) -> Status {
                ffi::set_fmu_state::<M>(c, s)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2FreeFMUstate(c: Component, s: *mut FmuState) -> Status {
                ffi::free_fmu_state::<M>(c, s)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SerializedFMUstateSize(
                c: Component,
                s: FmuState,
                size: *mut usize,
            ) -> Status {
                ffi::serialized_fmu_state_size::<M>(c, s, size)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SerializeFMUstate(
                c: Component,
                s: FmuState,
                bytes: *mut c_char,
                size: usize,
            ) -> Status {
                ffi::serialize_fmu_state::<M>(c, s, bytes, size)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2DeSerializeFMUstate(
                c: Component,
                bytes: *const c_char,
                size: usize,
                s: *mut FmuState,
            ) -> Status {
                ffi::deserialize_fmu_state::<M>(c, bytes, size, s)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetDirectionalDerivative(
                c: Component,
                _u: *const ValueReference,
                _nu: usize,
                _k: *const ValueReference,
                _nk: usize,
                _dk: *const f64,
                _du: *mut f64,
            ) -> Status {
                ffi::unsupported::<M>(
                    c,
                    "fmi2GetDirectionalDerivative",
                    "providesDirectionalDerivative is false",
                )
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2EnterEventMode(c: Component) -> Status {
                ffi::unsupported::<M>(c, "fmi2EnterEventMode", CS_ONLY)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2NewDiscreteStates(
                c: Component,
                _info: *mut c_void,
            ) -> Status {
                ffi::unsupported::<M>(c, "fmi2NewDiscreteStates", CS_ONLY)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2EnterContinuousTimeMode(c: Component) -> Status {
                ffi::unsupported::<M>(c, "fmi2EnterContinuousTimeMode", CS_ONLY)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2CompletedIntegratorStep(
                c: Component,
                _no_set: c_int,
                _event: *mut c_int,
                _terminate: *mut c_int,
            ) -> Status {
                ffi::unsupported::<M>(c, "fmi2CompletedIntegratorStep", CS_ONLY)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetTime(c: Component, _t: f64) -> Status {
                ffi::unsupported::<M>(c, "fmi2SetTime", CS_ONLY)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetContinuousStates(
                c: Component,
                _x: *const f64,
                _n: usize,
            ) -> Status {
                ffi::unsupported::<M>(c, "fmi2SetContinuousStates", CS_ONLY)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetDerivatives(
                c: Component,
                _dx: *mut f64,
                _n: usize,
            ) -> Status {
                ffi::unsupported::<M>(c, "fmi2GetDerivatives", CS_ONLY)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetEventIndicators(
                c: Component,
                _z: *mut f64,
                _n: usize,
            ) -> Status {
                ffi::unsupported::<M>(c, "fmi2GetEventIndicators", CS_ONLY)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetContinuousStates(
                c: Component,
                _x: *mut f64,
                _n: usize,
            ) -> Status {
                ffi::unsupported::<M>(c, "fmi2GetContinuousStates", CS_ONLY)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetNominalsOfContinuousStates(
                c: Component,
                _x: *mut f64,
                _n: usize,
            ) -> Status {
                ffi::unsupported::<M>(c, "fmi2GetNominalsOfContinuousStates", CS_ONLY)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2SetRealInputDerivatives(
                c: Component,
                _vr: *const ValueReference,
                _n: usize,
                _order: *const c_int,
                _v: *const f64,
            ) -> Status {
                ffi::unsupported::<M>(
                    c,
                    "fmi2SetRealInputDerivatives",
                    "canInterpolateInputs is false",
                )
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetRealOutputDerivatives(
                c: Component,
                _vr: *const ValueReference,
                _n: usize,
                _order: *const c_int,
                _v: *mut f64,
            ) -> Status {
                ffi::unsupported::<M>(
                    c,
                    "fmi2GetRealOutputDerivatives",
                    "maxOutputDerivativeOrder is 0",
                )
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2DoStep(
                c: Component,
                t: f64,
                h: f64,
                no_set_prior: c_int,
            ) -> Status {
                ffi::do_step::<M>(c, t, h, no_set_prior)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2CancelStep(c: Component) -> Status {
                ffi::unsupported::<M>(c, "fmi2CancelStep", "steps are never asynchronous here")
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetStatus(
                c: Component,
                kind: c_int,
                v: *mut Status,
            ) -> Status {
                ffi::get_status::<M>(c, kind, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetRealStatus(
                c: Component,
                kind: c_int,
                v: *mut f64,
            ) -> Status {
                ffi::get_real_status::<M>(c, kind, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetIntegerStatus(
                c: Component,
                kind: c_int,
                _v: *mut c_int,
            ) -> Status {
                ffi::get_integer_status::<M>(c, kind)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetBooleanStatus(
                c: Component,
                kind: c_int,
                v: *mut c_int,
            ) -> Status {
                ffi::get_boolean_status::<M>(c, kind, v)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi2GetStringStatus(
                c: Component,
                kind: c_int,
                _v: *mut *const c_char,
            ) -> Status {
                ffi::get_string_status::<M>(c, kind)
            }
        };
    };
}
