//! The C boundary of FMI 3.0 co-simulation: one generic function per `fmi3*` entry point
//! that differs from FMI 2.0's, over the same instances, handle tables, checks, panic
//! guard and FMU states (`ffi`). What FMI 3.0 writes differently is translated here:
//! - `fmi3InstantiateCoSimulation` takes a native path to `resources/`, not a URI, and the
//!   instantiation token in place of the GUID; its logger is not variadic;
//! - `fmi3EnterInitializationMode` carries `fmi2SetupExperiment`'s arguments;
//! - value references are one space (`model_description::fmi3`): a variable's is its
//!   1-based position in the table, translated to its type's FMI 2.0 reference before the
//!   instance sees it, 0 is the independent variable `time`, and an array variable (the
//!   validity weights `w`) after the table's names its elements' values;
//! - `fmi3Boolean` is a C `bool` of one byte;
//! - `fmi3DoStep` answers in out-arguments what FMI 2.0 asks with `fmi2Get*Status`.
//!
//! Messages the instance words in FMI 2.0's terms reach an FMI 3.0 master in FMI 3.0's
//! ([`in_fmi3_terms`]). Every entry point is exported by [`export_fmi3!`](crate::export_fmi3);
//! the functions of FMI 3.0 that this FMU does not provide return `fmi3Error` with a log
//! line that says why.

use std::ffi::{c_char, c_void};

use model_description::VariableKind;

use crate::ffi::{self, call, null_argument, slice, slice_mut, text, Component, Logger, Status};
use crate::instance::{CallError, CallResult, Instance};
use crate::Model;

/// `fmi3LogMessageCallback`.
pub type LogMessageCallback =
    unsafe extern "C" fn(*mut c_void, Status, *const c_char, *const c_char);

/// FMI 2.0's names of functions and states in the instance's messages, and FMI 3.0's.
const TERMS: &[(&str, &str)] = &[
    ("fmi2GetReal", "fmi3GetFloat64"),
    ("fmi2SetReal", "fmi3SetFloat64"),
    ("fmi2GetInteger", "fmi3GetInt32"),
    ("fmi2SetInteger", "fmi3SetInt32"),
    ("fmi2SetupExperiment", "fmi3EnterInitializationMode"),
    ("fmi2DeSerializeFMUstate", "fmi3DeserializeFMUState"),
    ("FMUstate", "FMUState"),
    ("GUID", "instantiationToken"),
    ("state StepComplete", "state StepMode"),
    ("state StepFailed", "state StepMode"),
    ("state StepCanceled", "state StepMode"),
];

/// A message worded in FMI 2.0's terms, in FMI 3.0's.
pub(crate) fn in_fmi3_terms(message: &str) -> String {
    let renamed = TERMS.iter().fold(message.to_owned(), |text, (fmi2, fmi3)| {
        text.replace(fmi2, fmi3)
    });
    model_description::fmi3::in_fmi3_terms(&renamed)
}

pub fn get_version() -> *const c_char {
    c"3.0".as_ptr()
}

/// `fmi3InstantiateCoSimulation`: NULL, with the reason logged when a logger exists, on
/// any failure. Event mode is not offered; early return is never taken.
///
/// # Safety
/// Arguments as the FMI 3.0 standard defines them.
#[allow(clippy::too_many_arguments)]
pub unsafe fn instantiate_co_simulation<M: Model>(
    instance_name: *const c_char,
    instantiation_token: *const c_char,
    resource_path: *const c_char,
    _visible: bool,
    logging_on: bool,
    event_mode_used: bool,
    _early_return_allowed: bool,
    instance_environment: *mut c_void,
    log_message: Option<LogMessageCallback>,
) -> Component {
    let Some(callback) = log_message else {
        return std::ptr::null_mut();
    };
    let logger = Logger::Fmi3 {
        callback,
        environment: instance_environment,
    };
    ffi::create::<M>(
        "fmi3InstantiateCoSimulation",
        logger,
        instance_name,
        logging_on,
        || {
            if event_mode_used {
                return Err(
                    "eventModeUsed is true, but this FMU has no event mode (hasEventMode is false)"
                        .to_owned(),
                );
            }
            let token = text(instantiation_token).ok_or("instantiationToken is NULL")?;
            let path = text(resource_path).ok_or("resourcePath is NULL")?;
            Ok((token.into_owned(), std::path::PathBuf::from(path.as_ref())))
        },
    )
}

/// An instantiation of another interface type: NULL, the reason logged.
///
/// # Safety
/// Arguments as the FMI 3.0 standard defines them.
pub unsafe fn instantiate_other(
    function: &'static str,
    instance_name: *const c_char,
    instance_environment: *mut c_void,
    log_message: Option<LogMessageCallback>,
) -> Component {
    if let Some(callback) = log_message {
        let logger = Logger::Fmi3 {
            callback,
            environment: instance_environment,
        };
        let name = text(instance_name).unwrap_or_default();
        let name = std::ffi::CString::new(name.as_bytes()).unwrap_or_default();
        // No unwind crosses into the master, even from its own logger's reentry here.
        let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            logger.emit(
                &name,
                Status::Error,
                "logStatusError",
                &format!("{function}: this FMU implements co-simulation only"),
            )
        }));
    }
    std::ptr::null_mut()
}

/// # Safety
/// Arguments as the FMI 3.0 standard defines them.
pub unsafe fn enter_initialization_mode<M: Model>(
    c: Component,
    tolerance_defined: bool,
    tolerance: f64,
    start: f64,
    stop_defined: bool,
    stop: f64,
) -> Status {
    let stop_defined = i32::from(stop_defined);
    let tolerance_defined = i32::from(tolerance_defined);
    match ffi::setup_experiment::<M>(c, tolerance_defined, tolerance, start, stop_defined, stop) {
        Status::OK => ffi::enter_initialization_mode::<M>(c),
        refused => refused,
    }
}

/// The FMI 2.0 value references of the values `vrs` name, which must be variables of
/// `kind`'s type: a scalar gives its own, an array variable (after the table's, numbered as
/// [`crate::describe_fmi3`] does) those of its elements, `time` where it is allowed the
/// place holder `u32::MAX`. `n_values` must be the number of values they name.
fn references<M: Model>(
    instance: &Instance<M>,
    function: &'static str,
    kind: &'static str,
    vrs: &[u32],
    n_values: usize,
    time_allowed: bool,
) -> CallResult<Vec<u32>> {
    let variables = instance.variables();
    let unknown = |vr: u32| CallError::BadArgument {
        function,
        message: format!("unknown {kind} value reference {vr}"),
    };
    let of_kind = |position: usize| {
        let scalar = &variables[position].scalar;
        (type_name(&scalar.kind) == kind).then_some(scalar.value_reference)
    };
    let mut references = Vec::with_capacity(n_values);
    for &vr in vrs {
        let position = vr as usize;
        if vr == model_description::fmi3::TIME && time_allowed {
            references.push(u32::MAX);
        } else if (1..=variables.len()).contains(&position) {
            references.push(of_kind(position - 1).ok_or_else(|| unknown(vr))?);
        } else {
            let arrays = crate::variables::arrays(variables);
            let (_, elements) = position
                .checked_sub(variables.len() + 1)
                .and_then(|index| arrays.get(index))
                .ok_or_else(|| unknown(vr))?;
            for &element in elements {
                references.push(of_kind(element).ok_or_else(|| unknown(vr))?);
            }
        }
    }
    if references.len() != n_values {
        return Err(CallError::BadArgument {
            function,
            message: format!(
                "nValues is {n_values}, but the value references name {} value{}",
                references.len(),
                if references.len() == 1 { "" } else { "s" }
            ),
        });
    }
    Ok(references)
}

/// FMI 3.0's name of a variable's type.
fn type_name(kind: &VariableKind) -> &'static str {
    match kind {
        VariableKind::Real(_) => "Float64",
        VariableKind::Integer(_) | VariableKind::Enumeration(_) => "Int32",
        VariableKind::Boolean(_) => "Boolean",
        VariableKind::String(_) => "String",
    }
}

/// A get call: the value references translated, then `read` on the instance.
///
/// # Safety
/// `vr` and `values` NULL or arrays of `n` elements.
#[allow(clippy::too_many_arguments)]
unsafe fn get<M: Model, T>(
    c: Component,
    function: &'static str,
    kind: &'static str,
    vr: *const u32,
    n: usize,
    values: *mut T,
    n_values: usize,
    read: impl FnOnce(&mut Instance<M>, &[u32], &mut [T]) -> CallResult,
) -> Status {
    call::<M>(c, function, |instance| {
        let vrs = slice(vr, n).ok_or_else(|| null_argument(function, "valueReferences"))?;
        let fmi2 = references(instance, function, kind, vrs, n_values, kind == "Float64")?;
        let out = slice_mut(values, n_values).ok_or_else(|| null_argument(function, "values"))?;
        read(instance, &fmi2, out)
    })
}

/// A set call: the value references translated (time is never set), then `write`.
///
/// # Safety
/// `vr` and `values` NULL or arrays of `n` elements.
#[allow(clippy::too_many_arguments)]
unsafe fn set<M: Model, T>(
    c: Component,
    function: &'static str,
    kind: &'static str,
    vr: *const u32,
    n: usize,
    values: *const T,
    n_values: usize,
    write: impl FnOnce(&mut Instance<M>, &[u32], &[T]) -> CallResult,
) -> Status {
    call::<M>(c, function, |instance| {
        let vrs = slice(vr, n).ok_or_else(|| null_argument(function, "valueReferences"))?;
        if kind == "Float64" && vrs.contains(&model_description::fmi3::TIME) {
            return Err(CallError::BadArgument {
                function,
                message: "time (value reference 0) is the independent variable: it cannot be set"
                    .to_owned(),
            });
        }
        let fmi2 = references(instance, function, kind, vrs, n_values, false)?;
        let values = slice(values, n_values).ok_or_else(|| null_argument(function, "values"))?;
        write(instance, &fmi2, values)
    })
}

/// # Safety
/// Arguments as the FMI 3.0 standard defines them.
pub unsafe fn get_float64<M: Model>(
    c: Component,
    vr: *const u32,
    n: usize,
    values: *mut f64,
    n_values: usize,
) -> Status {
    get::<M, f64>(
        c,
        "fmi3GetFloat64",
        "Float64",
        vr,
        n,
        values,
        n_values,
        |instance, fmi2, out| {
            // A master's usual call names no `time`: read straight into its array.
            if !fmi2.contains(&u32::MAX) {
                return instance.get_real(fmi2, out);
            }
            let variables: Vec<u32> = fmi2.iter().copied().filter(|&r| r != u32::MAX).collect();
            let mut read = vec![0.0; variables.len()];
            let status = instance.get_real(&variables, &mut read)?;
            let mut read = read.into_iter();
            for (slot, &reference) in out.iter_mut().zip(fmi2) {
                *slot = if reference == u32::MAX {
                    instance.time()
                } else {
                    read.next().expect("one value per variable")
                };
            }
            Ok(status)
        },
    )
}

/// # Safety
/// Arguments as the FMI 3.0 standard defines them.
pub unsafe fn set_float64<M: Model>(
    c: Component,
    vr: *const u32,
    n: usize,
    values: *const f64,
    n_values: usize,
) -> Status {
    set::<M, f64>(
        c,
        "fmi3SetFloat64",
        "Float64",
        vr,
        n,
        values,
        n_values,
        |instance, fmi2, values| instance.set_real(fmi2, values),
    )
}

/// # Safety
/// Arguments as the FMI 3.0 standard defines them.
pub unsafe fn get_int32<M: Model>(
    c: Component,
    vr: *const u32,
    n: usize,
    values: *mut i32,
    n_values: usize,
) -> Status {
    get::<M, i32>(
        c,
        "fmi3GetInt32",
        "Int32",
        vr,
        n,
        values,
        n_values,
        |instance, fmi2, out| instance.get_integer(fmi2, out),
    )
}

/// # Safety
/// Arguments as the FMI 3.0 standard defines them.
pub unsafe fn set_int32<M: Model>(
    c: Component,
    vr: *const u32,
    n: usize,
    values: *const i32,
    n_values: usize,
) -> Status {
    set::<M, i32>(
        c,
        "fmi3SetInt32",
        "Int32",
        vr,
        n,
        values,
        n_values,
        |instance, fmi2, values| instance.set_integer(fmi2, values),
    )
}

/// `fmi3Boolean` is a C `bool`: read as a byte, any non-zero byte is true.
///
/// # Safety
/// Arguments as the FMI 3.0 standard defines them.
pub unsafe fn get_boolean<M: Model>(
    c: Component,
    vr: *const u32,
    n: usize,
    values: *mut u8,
    n_values: usize,
) -> Status {
    get::<M, u8>(
        c,
        "fmi3GetBoolean",
        "Boolean",
        vr,
        n,
        values,
        n_values,
        |instance, fmi2, out| {
            let mut flags = vec![false; fmi2.len()];
            let status = instance.get_boolean(fmi2, &mut flags)?;
            out.iter_mut()
                .zip(flags)
                .for_each(|(slot, flag)| *slot = u8::from(flag));
            Ok(status)
        },
    )
}

/// # Safety
/// Arguments as the FMI 3.0 standard defines them.
pub unsafe fn set_boolean<M: Model>(
    c: Component,
    vr: *const u32,
    n: usize,
    values: *const u8,
    n_values: usize,
) -> Status {
    set::<M, u8>(
        c,
        "fmi3SetBoolean",
        "Boolean",
        vr,
        n,
        values,
        n_values,
        |instance, fmi2, values| {
            let flags: Vec<bool> = values.iter().map(|&v| v != 0).collect();
            instance.set_boolean(fmi2, &flags)
        },
    )
}

/// # Safety
/// Arguments as the FMI 3.0 standard defines them.
pub unsafe fn get_string<M: Model>(
    c: Component,
    vr: *const u32,
    n: usize,
    values: *mut *const c_char,
    n_values: usize,
) -> Status {
    get::<M, *const c_char>(
        c,
        "fmi3GetString",
        "String",
        vr,
        n,
        values,
        n_values,
        |instance, fmi2, out| {
            let strings = instance.get_string(fmi2)?;
            out.iter_mut()
                .zip(strings)
                .for_each(|(slot, s)| *slot = s.as_ptr());
            Ok(Status::OK)
        },
    )
}

/// # Safety
/// Arguments as the FMI 3.0 standard defines them.
pub unsafe fn set_string<M: Model>(
    c: Component,
    vr: *const u32,
    n: usize,
    values: *const *const c_char,
    n_values: usize,
) -> Status {
    const F: &str = "fmi3SetString";
    set::<M, *const c_char>(
        c,
        F,
        "String",
        vr,
        n,
        values,
        n_values,
        |instance, fmi2, pointers| {
            // The bytes as they are: text that is not UTF-8 is refused by the instance.
            let strings = pointers
                .iter()
                .map(|&p| {
                    (!p.is_null())
                        .then(|| std::ffi::CStr::from_ptr(p).to_bytes())
                        .ok_or_else(|| null_argument(F, "a string value"))
                })
                .collect::<Result<Vec<_>, _>>()?;
            instance.set_string(fmi2, &strings)
        },
    )
}

/// `fmi3DoStep`: no event ever needs handling and no step returns early; a model that
/// asks to end (a safety limit of a device) gives `fmi3Discard` with `terminateSimulation`.
///
/// # Safety
/// Arguments as the FMI 3.0 standard defines them.
#[allow(clippy::too_many_arguments)]
pub unsafe fn do_step<M: Model>(
    c: Component,
    t: f64,
    h: f64,
    _no_set_fmu_state_prior: bool,
    event_handling_needed: *mut u8,
    terminate_simulation: *mut u8,
    early_return: *mut u8,
    last_successful_time: *mut f64,
) -> Status {
    const F: &str = "fmi3DoStep";
    call::<M>(c, F, |instance| {
        let event = event_handling_needed
            .as_mut()
            .ok_or_else(|| null_argument(F, "eventHandlingNeeded"))?;
        let terminate = terminate_simulation
            .as_mut()
            .ok_or_else(|| null_argument(F, "terminateSimulation"))?;
        let early = early_return
            .as_mut()
            .ok_or_else(|| null_argument(F, "earlyReturn"))?;
        let last = last_successful_time
            .as_mut()
            .ok_or_else(|| null_argument(F, "lastSuccessfulTime"))?;
        let stepped = instance.do_step(t, h);
        *event = 0;
        *early = 0;
        *terminate = u8::from(instance.terminated().unwrap_or(false));
        *last = instance.time();
        stepped
    })
}

/// Exports the functions of FMI 3.0 that `export_fmi3!` lists as not provided, each with
/// its signature of `fmi3FunctionTypes.h`, logging `reason` and returning `fmi3Error`.
#[doc(hidden)]
#[macro_export]
macro_rules! __fmi3_unsupported {
    ($model:ty, $reason:expr; $( $name:ident ( $( $arg:ident : $ty:ty ),* ) ; )*) => { $(
        #[no_mangle]
        pub unsafe extern "C" fn $name(instance: $crate::ffi::Component $(, $arg: $ty)*) -> $crate::ffi::Status {
            $( let _ = $arg; )*
            $crate::ffi::unsupported::<$model>(instance, stringify!($name), $reason)
        }
    )* };
}

/// Exports every function of `fmi3Functions.h`, unprefixed, for one [`Model`] type:
/// co-simulation, and the rest refused. Invoke it once, in the model's `cdylib` crate,
/// beside [`export_fmi2!`](crate::export_fmi2): one library serves both standards.
#[macro_export]
macro_rules! export_fmi3 {
    ($model:ty) => {
        const _: () = {
            use std::ffi::{c_char, c_void};
            use $crate::ffi::{self, Component, FmuState, Status};
            use $crate::ffi3::{self, LogMessageCallback};
            type M = $model;
            type Vr = *const u32;

            #[no_mangle]
            pub extern "C" fn fmi3GetVersion() -> *const c_char {
                ffi3::get_version()
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SetDebugLogging(
                c: Component,
                on: bool,
                n: usize,
                categories: *const *const c_char,
            ) -> Status {
                ffi::set_debug_logging::<M>(c, i32::from(on), n, categories)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3InstantiateCoSimulation(
                name: *const c_char,
                token: *const c_char,
                resources: *const c_char,
                visible: bool,
                logging_on: bool,
                event_mode_used: bool,
                early_return_allowed: bool,
                _required_intermediate: Vr,
                _n_required_intermediate: usize,
                environment: *mut c_void,
                log_message: Option<LogMessageCallback>,
                _intermediate_update: *mut c_void,
            ) -> Component {
                ffi3::instantiate_co_simulation::<M>(
                    name, token, resources, visible, logging_on, event_mode_used,
                    early_return_allowed, environment, log_message,
                )
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3InstantiateModelExchange(
                name: *const c_char,
                _token: *const c_char,
                _resources: *const c_char,
                _visible: bool,
                _logging_on: bool,
                environment: *mut c_void,
                log_message: Option<LogMessageCallback>,
            ) -> Component {
                ffi3::instantiate_other("fmi3InstantiateModelExchange", name, environment, log_message)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3InstantiateScheduledExecution(
                name: *const c_char,
                _token: *const c_char,
                _resources: *const c_char,
                _visible: bool,
                _logging_on: bool,
                environment: *mut c_void,
                log_message: Option<LogMessageCallback>,
                _clock_update: *mut c_void,
                _lock_preemption: *mut c_void,
                _unlock_preemption: *mut c_void,
            ) -> Component {
                ffi3::instantiate_other("fmi3InstantiateScheduledExecution", name, environment, log_message)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3FreeInstance(c: Component) {
                ffi::free_instance::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3EnterInitializationMode(
                c: Component,
                tolerance_defined: bool,
                tolerance: f64,
                start: f64,
                stop_defined: bool,
                stop: f64,
            ) -> Status {
                ffi3::enter_initialization_mode::<M>(c, tolerance_defined, tolerance, start, stop_defined, stop)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3ExitInitializationMode(c: Component) -> Status {
                ffi::exit_initialization_mode::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3Terminate(c: Component) -> Status {
                ffi::terminate::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3Reset(c: Component) -> Status {
                ffi::reset::<M>(c)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3GetFloat64(c: Component, vr: Vr, n: usize, v: *mut f64, nv: usize) -> Status {
                ffi3::get_float64::<M>(c, vr, n, v, nv)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SetFloat64(c: Component, vr: Vr, n: usize, v: *const f64, nv: usize) -> Status {
                ffi3::set_float64::<M>(c, vr, n, v, nv)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3GetInt32(c: Component, vr: Vr, n: usize, v: *mut i32, nv: usize) -> Status {
                ffi3::get_int32::<M>(c, vr, n, v, nv)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SetInt32(c: Component, vr: Vr, n: usize, v: *const i32, nv: usize) -> Status {
                ffi3::set_int32::<M>(c, vr, n, v, nv)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3GetBoolean(c: Component, vr: Vr, n: usize, v: *mut u8, nv: usize) -> Status {
                ffi3::get_boolean::<M>(c, vr, n, v, nv)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SetBoolean(c: Component, vr: Vr, n: usize, v: *const u8, nv: usize) -> Status {
                ffi3::set_boolean::<M>(c, vr, n, v, nv)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3GetString(c: Component, vr: Vr, n: usize, v: *mut *const c_char, nv: usize) -> Status {
                ffi3::get_string::<M>(c, vr, n, v, nv)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SetString(c: Component, vr: Vr, n: usize, v: *const *const c_char, nv: usize) -> Status {
                ffi3::set_string::<M>(c, vr, n, v, nv)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3DoStep(
                c: Component,
                t: f64,
                h: f64,
                no_set_prior: bool,
                event_handling_needed: *mut u8,
                terminate_simulation: *mut u8,
                early_return: *mut u8,
                last_successful_time: *mut f64,
            ) -> Status {
                ffi3::do_step::<M>(c, t, h, no_set_prior, event_handling_needed, terminate_simulation, early_return, last_successful_time)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3GetFMUState(c: Component, s: *mut FmuState) -> Status {
                ffi::get_fmu_state::<M>(c, s)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SetFMUState(c: Component, s: FmuState) -> Status {
                ffi::set_fmu_state::<M>(c, s)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3FreeFMUState(c: Component, s: *mut FmuState) -> Status {
                ffi::free_fmu_state::<M>(c, s)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SerializedFMUStateSize(c: Component, s: FmuState, size: *mut usize) -> Status {
                ffi::serialized_fmu_state_size::<M>(c, s, size)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3SerializeFMUState(c: Component, s: FmuState, bytes: *mut u8, size: usize) -> Status {
                ffi::serialize_fmu_state::<M>(c, s, bytes.cast(), size)
            }
            #[no_mangle]
            pub unsafe extern "C" fn fmi3DeserializeFMUState(c: Component, bytes: *const u8, size: usize, s: *mut FmuState) -> Status {
                ffi::deserialize_fmu_state::<M>(c, bytes.cast(), size, s)
            }

            $crate::__fmi3_unsupported! { M, "this FMU has only Float64, Int32, Boolean and String variables";
                fmi3GetFloat32(vr: Vr, n: usize, v: *mut f32, nv: usize);
                fmi3SetFloat32(vr: Vr, n: usize, v: *const f32, nv: usize);
                fmi3GetInt8(vr: Vr, n: usize, v: *mut i8, nv: usize);
                fmi3SetInt8(vr: Vr, n: usize, v: *const i8, nv: usize);
                fmi3GetUInt8(vr: Vr, n: usize, v: *mut u8, nv: usize);
                fmi3SetUInt8(vr: Vr, n: usize, v: *const u8, nv: usize);
                fmi3GetInt16(vr: Vr, n: usize, v: *mut i16, nv: usize);
                fmi3SetInt16(vr: Vr, n: usize, v: *const i16, nv: usize);
                fmi3GetUInt16(vr: Vr, n: usize, v: *mut u16, nv: usize);
                fmi3SetUInt16(vr: Vr, n: usize, v: *const u16, nv: usize);
                fmi3GetUInt32(vr: Vr, n: usize, v: *mut u32, nv: usize);
                fmi3SetUInt32(vr: Vr, n: usize, v: *const u32, nv: usize);
                fmi3GetInt64(vr: Vr, n: usize, v: *mut i64, nv: usize);
                fmi3SetInt64(vr: Vr, n: usize, v: *const i64, nv: usize);
                fmi3GetUInt64(vr: Vr, n: usize, v: *mut u64, nv: usize);
                fmi3SetUInt64(vr: Vr, n: usize, v: *const u64, nv: usize);
                fmi3GetBinary(vr: Vr, n: usize, sizes: *mut usize, v: *mut *const u8, nv: usize);
                fmi3SetBinary(vr: Vr, n: usize, sizes: *const usize, v: *const *const u8, nv: usize);
            }
            $crate::__fmi3_unsupported! { M, "this FMU has no clocks";
                fmi3GetClock(vr: Vr, n: usize, v: *mut bool);
                fmi3SetClock(vr: Vr, n: usize, v: *const bool);
                fmi3GetIntervalDecimal(vr: Vr, n: usize, intervals: *mut f64, qualifiers: *mut i32);
                fmi3GetIntervalFraction(vr: Vr, n: usize, counters: *mut u64, resolutions: *mut u64, qualifiers: *mut i32);
                fmi3GetShiftDecimal(vr: Vr, n: usize, shifts: *mut f64);
                fmi3GetShiftFraction(vr: Vr, n: usize, counters: *mut u64, resolutions: *mut u64);
                fmi3SetIntervalDecimal(vr: Vr, n: usize, intervals: *const f64);
                fmi3SetIntervalFraction(vr: Vr, n: usize, counters: *const u64, resolutions: *const u64);
                fmi3SetShiftDecimal(vr: Vr, n: usize, shifts: *const f64);
                fmi3SetShiftFraction(vr: Vr, n: usize, counters: *const u64, resolutions: *const u64);
                fmi3ActivateModelPartition(clock: u32, time: f64);
            }
            $crate::__fmi3_unsupported! { M, "this FMU has no event mode (hasEventMode is false)";
                fmi3EnterEventMode();
                fmi3EnterStepMode();
                fmi3EvaluateDiscreteStates();
                fmi3UpdateDiscreteStates(update: *mut bool, terminate: *mut bool, nominals: *mut bool, values: *mut bool, defined: *mut bool, next: *mut f64);
            }
            $crate::__fmi3_unsupported! { M, "this FMU has no structural parameters";
                fmi3EnterConfigurationMode();
                fmi3ExitConfigurationMode();
            }
            $crate::__fmi3_unsupported! { M, "this FMU implements co-simulation only";
                fmi3EnterContinuousTimeMode();
                fmi3CompletedIntegratorStep(no_set_prior: bool, enter_event_mode: *mut bool, terminate: *mut bool);
                fmi3SetTime(time: f64);
                fmi3SetContinuousStates(x: *const f64, n: usize);
                fmi3GetContinuousStateDerivatives(dx: *mut f64, n: usize);
                fmi3GetEventIndicators(z: *mut f64, n: usize);
                fmi3GetContinuousStates(x: *mut f64, n: usize);
                fmi3GetNominalsOfContinuousStates(nominals: *mut f64, n: usize);
                fmi3GetNumberOfEventIndicators(n: *mut usize);
                fmi3GetNumberOfContinuousStates(n: *mut usize);
            }
            $crate::__fmi3_unsupported! { M, "providesDirectionalDerivative and providesAdjointDerivative are false";
                fmi3GetDirectionalDerivative(unknowns: Vr, n_unknowns: usize, knowns: Vr, n_knowns: usize, seed: *const f64, n_seed: usize, sensitivity: *mut f64, n_sensitivity: usize);
                fmi3GetAdjointDerivative(unknowns: Vr, n_unknowns: usize, knowns: Vr, n_knowns: usize, seed: *const f64, n_seed: usize, sensitivity: *mut f64, n_sensitivity: usize);
            }
            $crate::__fmi3_unsupported! { M, "maxOutputDerivativeOrder is 0";
                fmi3GetOutputDerivatives(vr: Vr, n: usize, orders: *const i32, v: *mut f64, nv: usize);
            }
            $crate::__fmi3_unsupported! { M, "the variables' dependencies are in modelDescription.xml";
                fmi3GetNumberOfVariableDependencies(vr: u32, n: *mut usize);
                fmi3GetVariableDependencies(dependent: u32, element_indices: *mut usize, independents: *mut u32, independent_indices: *mut usize, kinds: *mut i32, n: usize);
            }
        };
    };
}
