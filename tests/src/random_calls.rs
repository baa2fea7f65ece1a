//! A random-call tester of the C boundary: long random sequences of `fmi2*` calls on one
//! packaged FMU, valid and invalid (NULL pointers, unknown value references, NaN, infinite,
//! huge, tiny and negative step sizes, wrong time points, freed and garbage instances,
//! garbage, truncated and freed FMU states), each returned status checked against the
//! standard's state machine ([`crate::state_machine`]): an allowed call with valid arguments
//! succeeds, an illegal one returns `fmi2Error` and logs why, and after an error only what
//! the standard allows still works. A mismatch is shrunk to a short sequence, printed one
//! call per line, that replays from a fresh start.

use std::ffi::{c_char, c_int, CString};

use model_description::{Causality, Variability, VariableKind};

use crate::raw::{Component, FmuState, RawFmu, Vr};
use crate::state_machine::{after, allowed, Allowed, Function, State};

const OK: c_int = 0;
const DISCARD: c_int = 2;
const ERROR: c_int = 3;

/// SplitMix64: the same seed gives the same sequence of calls.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Rng(seed)
    }

    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }

    fn unit(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }

    fn chance(&mut self, p: f64) -> bool {
        self.unit() < p
    }
}

/// Where `fmi2GetFMUstate` stores: a new state, over a saved one, or through garbage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Slot {
    New,
    Saved(usize),
    Garbage,
}

/// The state a call names: one saved before (by its index), one freed, NULL, or garbage.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StateRef {
    Saved(usize),
    Freed,
    Null,
    Garbage,
}

/// One call with concrete arguments; instances and states are named symbolically, so
/// that a sequence replays.
#[derive(Debug, Clone, PartialEq)]
pub enum Call {
    Instantiate {
        good_guid: bool,
    },
    FreeInstance,
    /// `fmi2SetupExperiment` on the instance freed last.
    UseFreedInstance,
    /// `fmi2DoStep` on a component value that no instantiation returned.
    UseGarbageInstance(usize),
    SetDebugLogging {
        on: bool,
        category: Option<&'static str>,
    },
    SetupExperiment {
        start: f64,
        stop: Option<f64>,
    },
    EnterInitializationMode,
    ExitInitializationMode,
    Terminate,
    Reset,
    SetReal {
        vr: Vr,
        value: f64,
    },
    GetReal {
        vr: Vr,
    },
    /// NULL value references and values for one element.
    SetRealNull,
    GetRealNull,
    SetInteger {
        vr: Vr,
        value: i32,
    },
    GetInteger {
        vr: Vr,
    },
    SetBoolean {
        vr: Vr,
        value: bool,
    },
    GetBoolean {
        vr: Vr,
    },
    SetString {
        vr: Vr,
        value: String,
    },
    GetString {
        vr: Vr,
    },
    /// At the FMU's time plus `t_offset`.
    DoStep {
        t_offset: f64,
        h: f64,
    },
    GetStatus {
        kind: c_int,
    },
    GetRealStatus {
        kind: c_int,
    },
    GetBooleanStatus {
        kind: c_int,
    },
    GetIntegerStatus,
    GetStringStatus,
    GetFmuState(Slot),
    SetFmuState(StateRef),
    FreeFmuState(StateRef),
    /// Serialise a state, then deserialise it (cut to `truncate_to` bytes when given, or
    /// with one 8-byte field set to a value and the checksum resealed: `mutate`).
    SerializeRoundTrip {
        state: StateRef,
        truncate_to: Option<usize>,
        mutate: Option<(usize, f64)>,
    },
    DeserializeGarbage {
        len: usize,
    },
    /// 0: directional derivative, 1: event mode, 2: set time, 3: cancel step.
    Unsupported(u8),
}

/// What the tester knows of one variable.
#[derive(Debug, Clone)]
struct VariableInfo {
    name: String,
    vr: Vr,
    kind: &'static str,
    causality: Causality,
    variability: Variability,
    min: f64,
    max: f64,
    start: Start,
}

#[derive(Debug, Clone)]
enum Start {
    Real(f64),
    Integer(i32),
    Boolean(bool),
    String(String),
    None,
}

fn variables(fmu: &RawFmu) -> Vec<VariableInfo> {
    fmu.description
        .model_variables
        .variables
        .iter()
        .map(|v| {
            let (min, max, start) = match &v.kind {
                VariableKind::Real(r) => (
                    r.min.unwrap_or(f64::NEG_INFINITY),
                    r.max.unwrap_or(f64::INFINITY),
                    r.start.map_or(Start::None, Start::Real),
                ),
                VariableKind::Integer(i) => (
                    f64::NEG_INFINITY,
                    f64::INFINITY,
                    i.start.map_or(Start::None, Start::Integer),
                ),
                VariableKind::Enumeration(e) => (
                    f64::NEG_INFINITY,
                    f64::INFINITY,
                    e.start.map_or(Start::None, Start::Integer),
                ),
                VariableKind::Boolean(b) => (0.0, 0.0, b.start.map_or(Start::None, Start::Boolean)),
                VariableKind::String(s) => {
                    (0.0, 0.0, s.start.clone().map_or(Start::None, Start::String))
                }
            };
            VariableInfo {
                name: v.name.clone(),
                vr: v.value_reference,
                kind: v.kind.type_name(),
                causality: v.causality,
                variability: v.variability,
                min,
                max,
                start,
            }
        })
        .collect()
}

/// A saved state as the model knows it: where it was saved, and under which parameters
/// (an instance with other parameters may refuse a state saved after initialisation).
#[derive(Debug, Clone, Copy)]
struct Saved {
    handle: FmuState,
    state: State,
    time: f64,
    stop: Option<f64>,
    parameters: u64,
    /// Deserialised from a blob with a field changed: restoring it may be refused, and the
    /// instance it was restored into may refuse what follows.
    mutated: bool,
}

/// The values a mutated state's field is set to.
const EXTREMES: [f64; 7] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    1e300,
    -1e300,
    0.0,
    -1.0,
];

/// A status the model did not expect, or a crash of an invariant.
#[derive(Debug, Clone)]
pub struct Mismatch {
    pub message: String,
}

/// The tester of one FMU: the instance it drives, and the model's view of it.
pub struct Tester<'a> {
    fmu: &'a RawFmu,
    variables: Vec<VariableInfo>,
    single_instance: bool,
    current: Option<Component>,
    freed: Option<Component>,
    state: State,
    time: f64,
    stop: Option<f64>,
    saved: Vec<Option<Saved>>,
    freed_state: Option<FmuState>,
    /// The instance's parameters: 0 for their start values, else a number that names the
    /// set after a write of a Real parameter (never reused).
    parameters: u64,
    parameter_sets: u64,
    /// A mutated state was restored into the instance: any call may now fail (and must
    /// return), until the instance is reset, or a state of its own is restored.
    tainted: bool,
    mutated_restores: u64,
    pub calls: u64,
    pub lives: u64,
}

impl<'a> Tester<'a> {
    pub fn new(fmu: &'a RawFmu) -> Self {
        Tester {
            fmu,
            variables: variables(fmu),
            single_instance: fmu
                .description
                .co_simulation
                .can_be_instantiated_only_once_per_process,
            current: None,
            freed: None,
            state: State::Instantiated,
            time: 0.0,
            stop: None,
            saved: Vec::new(),
            freed_state: None,
            parameters: 0,
            parameter_sets: 0,
            tainted: false,
            mutated_restores: 0,
            calls: 0,
            lives: 0,
        }
    }

    /// Frees the instance the tester holds, if any.
    pub fn finish(&mut self) {
        if let Some(c) = self.current.take() {
            unsafe { (self.fmu.f.free_instance)(c) };
        }
        self.saved.clear();
        self.fmu.take_log();
    }

    /// A random call for the present state of the tester.
    pub fn random_call(&self, rng: &mut Rng) -> Call {
        if self.current.is_none() {
            return match rng.below(20) {
                0 if self.freed.is_some() => Call::UseFreedInstance,
                1 => Call::UseGarbageInstance(rng.next() as usize | 1),
                2 => Call::Instantiate { good_guid: false },
                _ => Call::Instantiate { good_guid: true },
            };
        }
        let pick_var = |rng: &mut Rng, kind: &str| -> Option<VariableInfo> {
            let of_kind: Vec<&VariableInfo> =
                self.variables.iter().filter(|v| v.kind == kind).collect();
            (!of_kind.is_empty()).then(|| of_kind[rng.below(of_kind.len())].clone())
        };
        let unknown = |rng: &mut Rng| 1000 + rng.below(1000) as Vr;
        let state_ref = |rng: &mut Rng| match rng.below(10) {
            0 => StateRef::Freed,
            1 => StateRef::Null,
            2 => StateRef::Garbage,
            _ if !self.saved.is_empty() => StateRef::Saved(rng.below(self.saved.len())),
            _ => StateRef::Null,
        };
        match rng.below(100) {
            0..=1 => Call::FreeInstance,
            2 => Call::UseFreedInstance,
            3 => Call::UseGarbageInstance(rng.next() as usize | 1),
            4 => Call::SetDebugLogging {
                on: rng.chance(0.5),
                category: [None, Some("logEvents"), Some("noSuchCategory")][rng.below(3)],
            },
            5..=7 => Call::SetupExperiment {
                start: if rng.chance(0.1) { f64::NAN } else { 0.0 },
                stop: [None, None, Some(1000.0), Some(-1.0), Some(0.3)][rng.below(5)],
            },
            8..=10 => Call::EnterInitializationMode,
            11..=13 => Call::ExitInitializationMode,
            14 => Call::Terminate,
            15..=16 => Call::Reset,
            17..=26 => match pick_var(rng, "Real") {
                Some(v) if !rng.chance(0.05) => Call::SetReal {
                    vr: v.vr,
                    value: self.real_value(rng, &v),
                },
                _ => Call::SetReal {
                    vr: unknown(rng),
                    value: 1.0,
                },
            },
            27..=34 => Call::GetReal {
                vr: if rng.chance(0.05) {
                    unknown(rng)
                } else {
                    pick_var(rng, "Real").map_or(0, |v| v.vr)
                },
            },
            35 => Call::SetRealNull,
            36 => Call::GetRealNull,
            37..=38 => match pick_var(rng, "Integer") {
                Some(v) => Call::SetInteger {
                    vr: v.vr,
                    value: if let Start::Integer(s) = v.start {
                        s
                    } else {
                        0
                    },
                },
                None => Call::SetInteger {
                    vr: unknown(rng),
                    value: 0,
                },
            },
            39 => Call::GetInteger {
                vr: pick_var(rng, "Integer").map_or_else(|| unknown(rng), |v| v.vr),
            },
            40..=41 => match pick_var(rng, "Boolean").filter(|v| v.name != "real_time") {
                Some(v) => Call::SetBoolean {
                    vr: v.vr,
                    value: if let Start::Boolean(s) = v.start {
                        s
                    } else {
                        false
                    },
                },
                None => Call::SetBoolean {
                    vr: unknown(rng),
                    value: true,
                },
            },
            42 => Call::GetBoolean {
                vr: pick_var(rng, "Boolean").map_or_else(|| unknown(rng), |v| v.vr),
            },
            43 => match pick_var(rng, "String") {
                Some(v) => Call::SetString {
                    vr: v.vr,
                    value: if let Start::String(s) = v.start {
                        s
                    } else {
                        String::new()
                    },
                },
                None => Call::SetString {
                    vr: unknown(rng),
                    value: String::new(),
                },
            },
            44 => Call::GetString {
                vr: pick_var(rng, "String").map_or_else(|| unknown(rng), |v| v.vr),
            },
            45..=74 => {
                let h = match rng.below(40) {
                    0 => 0.0,
                    1 => -0.1,
                    2 => f64::NAN,
                    3 => 1e300,
                    4 => f64::INFINITY,
                    5 => 1e-300,
                    6 => 0.05 + rng.unit(),
                    _ => 0.1,
                };
                let t_offset = match rng.below(40) {
                    0 => 1.0,
                    1 => f64::NAN,
                    _ => 0.0,
                };
                Call::DoStep { t_offset, h }
            }
            75..=76 => Call::GetStatus {
                kind: [0, 0, 1, 7][rng.below(4)],
            },
            77 => Call::GetRealStatus {
                kind: [2, 2, 0][rng.below(3)],
            },
            78 => Call::GetBooleanStatus {
                kind: [3, 3, 1][rng.below(3)],
            },
            79 => Call::GetIntegerStatus,
            80 => Call::GetStringStatus,
            81..=84 => Call::GetFmuState(match rng.below(8) {
                0 => Slot::Garbage,
                1 | 2 if !self.saved.is_empty() => Slot::Saved(rng.below(self.saved.len())),
                _ => Slot::New,
            }),
            85..=88 => Call::SetFmuState(state_ref(rng)),
            89..=90 => Call::FreeFmuState(state_ref(rng)),
            91..=94 => {
                let truncate_to = rng.chance(0.3).then(|| rng.below(300));
                let mutate = (truncate_to.is_none() && rng.chance(0.4))
                    .then(|| (rng.below(64), EXTREMES[rng.below(EXTREMES.len())]));
                Call::SerializeRoundTrip {
                    state: state_ref(rng),
                    truncate_to,
                    mutate,
                }
            }
            95 => Call::DeserializeGarbage {
                len: rng.below(200),
            },
            _ => Call::Unsupported(rng.below(4) as u8),
        }
    }

    fn real_value(&self, rng: &mut Rng, v: &VariableInfo) -> f64 {
        match rng.below(40) {
            0 => return f64::NAN,
            1 => return f64::INFINITY,
            2 => return -1e308,
            3 if v.max.is_finite() => return v.max * (1.0 + 1.5e-8),
            // Huge but finite: within the range of a parameter that declares none.
            4 => return 1e12,
            _ => {}
        }
        let start = if let Start::Real(s) = v.start { s } else { 0.0 };
        if v.causality == Causality::Input {
            if v.min.is_finite() && v.max.is_finite() {
                v.min + rng.unit() * (v.max - v.min)
            } else {
                start + rng.unit() - 0.5
            }
        } else {
            start
        }
    }

    fn variable(&self, kind: &str, vr: Vr) -> Option<&VariableInfo> {
        self.variables.iter().find(|v| v.kind == kind && v.vr == vr)
    }

    /// Whether the present state lets the master set this variable.
    fn settable(&self, v: &VariableInfo) -> bool {
        match v.causality {
            Causality::Input => true,
            Causality::Parameter => {
                v.variability == Variability::Tunable
                    || matches!(self.state, State::Instantiated | State::InitializationMode)
            }
            _ => false,
        }
    }

    fn valid_set(&self, kind: &str, vr: Vr, real: Option<f64>) -> bool {
        let Some(v) = self.variable(kind, vr) else {
            return false;
        };
        if !self.settable(v) {
            return false;
        }
        match real {
            Some(x) if !x.is_finite() => false,
            Some(x) if v.causality == Causality::Input => {
                let tolerance = 1e-6
                    * [1.0, v.min.abs(), v.max.abs()]
                        .into_iter()
                        .filter(|b| b.is_finite())
                        .fold(1.0, f64::max);
                x >= v.min - tolerance && x <= v.max + tolerance
            }
            Some(x) => x >= v.min && x <= v.max,
            None => true,
        }
    }

    fn state_handle(&self, reference: StateRef) -> FmuState {
        // Stand-ins for a state that is no more: values no saved state ever has.
        match reference {
            StateRef::Saved(i) => self
                .saved
                .get(i)
                .copied()
                .flatten()
                .map_or((usize::MAX - 0x51) as FmuState, |s| s.handle),
            StateRef::Freed => self.freed_state.unwrap_or((usize::MAX - 0x53) as FmuState),
            StateRef::Null => std::ptr::null_mut(),
            StateRef::Garbage => 0xdead_beef_usize as FmuState,
        }
    }

    fn known_state(&self, reference: StateRef) -> Option<Saved> {
        match reference {
            StateRef::Saved(i) => self.saved.get(i).copied().flatten(),
            _ => None,
        }
    }

    /// The time the runtime accepts as the FMU's own.
    fn on_time(&self, t: f64) -> bool {
        t.is_finite() && (t - self.time).abs() <= 1e-9 * self.time.abs().max(1.0)
    }

    /// Makes one call, checks its status against the model and follows the FMU's state.
    pub fn execute(&mut self, call: &Call) -> Result<(), Mismatch> {
        self.calls += 1;
        let f = &self.fmu.f;
        let Some(c) = self.current else {
            return self.execute_without_instance(call);
        };
        // (function, arguments valid, the model itself may refuse a valid call)
        let (function, valid, may_refuse): (Function, bool, bool);
        let status: c_int;
        let mut restored: Option<Saved> = None;
        let mut step_end = self.time;
        unsafe {
            match call {
                Call::Instantiate { .. } => {
                    // A second instance: refused by a single-instance FMU, else freed at once.
                    let second = self.fmu.instantiate(None);
                    if self.single_instance && !second.is_null() {
                        (f.free_instance)(second);
                        return Err(self.mismatch(
                            call,
                            "a second instance of a single-instance FMU was created".into(),
                        ));
                    }
                    if !second.is_null() {
                        (f.free_instance)(second);
                    }
                    self.fmu.take_log();
                    return Ok(());
                }
                Call::FreeInstance => {
                    (f.free_instance)(c);
                    self.freed = Some(c);
                    self.current = None;
                    self.freed_state = self.saved.iter().flatten().next().map(|s| s.handle);
                    self.saved.clear();
                    self.fmu.take_log();
                    return Ok(());
                }
                Call::UseFreedInstance | Call::UseGarbageInstance(_) => {
                    return self.execute_without_instance(call)
                }
                Call::SetDebugLogging { on, category } => {
                    function = Function::SetDebugLogging;
                    valid = *category != Some("noSuchCategory");
                    may_refuse = false;
                    let name = category.map(|c| CString::new(c).unwrap());
                    let pointers: Vec<*const c_char> = name.iter().map(|n| n.as_ptr()).collect();
                    status = (f.set_debug_logging)(
                        c,
                        c_int::from(*on),
                        pointers.len(),
                        pointers.as_ptr(),
                    );
                }
                Call::SetupExperiment { start, stop } => {
                    function = Function::SetupExperiment;
                    valid = start.is_finite() && stop.is_none_or(|s| s >= *start);
                    may_refuse = false;
                    status = (f.setup_experiment)(
                        c,
                        0,
                        0.0,
                        *start,
                        c_int::from(stop.is_some()),
                        stop.unwrap_or(0.0),
                    );
                }
                Call::EnterInitializationMode => {
                    (function, valid, may_refuse) =
                        (Function::EnterInitializationMode, true, false);
                    status = (f.enter_initialization_mode)(c);
                }
                Call::ExitInitializationMode => {
                    (function, valid, may_refuse) = (Function::ExitInitializationMode, true, true);
                    status = (f.exit_initialization_mode)(c);
                }
                Call::Terminate => {
                    (function, valid, may_refuse) = (Function::Terminate, true, false);
                    status = (f.terminate)(c);
                }
                Call::Reset => {
                    (function, valid, may_refuse) = (Function::Reset, true, false);
                    status = (f.reset)(c);
                }
                Call::SetReal { vr, value } => {
                    (function, valid, may_refuse) = (
                        Function::SetVariable,
                        self.valid_set("Real", *vr, Some(*value)),
                        false,
                    );
                    status = (f.set_real)(c, vr, 1, value);
                    if status == OK
                        && self
                            .variable("Real", *vr)
                            .is_some_and(|v| v.causality == Causality::Parameter)
                    {
                        self.parameter_sets += 1;
                        self.parameters = self.parameter_sets;
                    }
                }
                Call::GetReal { vr } => {
                    (function, valid, may_refuse) = (
                        Function::GetVariable,
                        self.variable("Real", *vr).is_some(),
                        self.state == State::InitializationMode,
                    );
                    let mut value = 0.0;
                    status = (f.get_real)(c, vr, 1, &mut value);
                    if status == OK && !value.is_finite() {
                        return Err(self.mismatch(call, format!("fmi2GetReal returned {value}")));
                    }
                }
                Call::SetRealNull => {
                    (function, valid, may_refuse) = (Function::SetVariable, false, false);
                    status = (f.set_real)(c, std::ptr::null(), 1, std::ptr::null());
                }
                Call::GetRealNull => {
                    (function, valid, may_refuse) = (Function::GetVariable, false, false);
                    status = (f.get_real)(c, std::ptr::null(), 1, std::ptr::null_mut());
                }
                Call::SetInteger { vr, value } => {
                    (function, valid, may_refuse) = (
                        Function::SetVariable,
                        self.valid_set("Integer", *vr, None),
                        false,
                    );
                    status = (f.set_integer)(c, vr, 1, value);
                }
                Call::GetInteger { vr } => {
                    (function, valid, may_refuse) = (
                        Function::GetVariable,
                        self.variable("Integer", *vr).is_some(),
                        self.state == State::InitializationMode,
                    );
                    let mut value = 0;
                    status = (f.get_integer)(c, vr, 1, &mut value);
                }
                Call::SetBoolean { vr, value } => {
                    (function, valid, may_refuse) = (
                        Function::SetVariable,
                        self.valid_set("Boolean", *vr, None),
                        false,
                    );
                    status = (f.set_boolean)(c, vr, 1, &c_int::from(*value));
                }
                Call::GetBoolean { vr } => {
                    (function, valid, may_refuse) = (
                        Function::GetVariable,
                        self.variable("Boolean", *vr).is_some(),
                        self.state == State::InitializationMode,
                    );
                    let mut value = 0;
                    status = (f.get_boolean)(c, vr, 1, &mut value);
                }
                Call::SetString { vr, value } => {
                    (function, valid, may_refuse) = (
                        Function::SetVariable,
                        self.valid_set("String", *vr, None),
                        false,
                    );
                    let text = CString::new(value.as_str()).unwrap();
                    status = (f.set_string)(c, vr, 1, &text.as_ptr());
                }
                Call::GetString { vr } => {
                    (function, valid, may_refuse) = (
                        Function::GetVariable,
                        self.variable("String", *vr).is_some(),
                        self.state == State::InitializationMode,
                    );
                    let mut value: *const c_char = std::ptr::null();
                    status = (f.get_string)(c, vr, 1, &mut value);
                    if status == OK && value.is_null() {
                        return Err(self.mismatch(call, "fmi2GetString returned NULL".into()));
                    }
                }
                Call::DoStep { t_offset, h } => {
                    let t = self.time + t_offset;
                    let within_stop = self
                        .stop
                        .is_none_or(|stop| t + h <= stop + 1e-9 * stop.abs().max(1.0));
                    let bounded = *h
                        <= 1e6
                            * self
                                .fmu
                                .description
                                .default_experiment
                                .as_ref()
                                .and_then(|e| e.step_size)
                                .unwrap_or(0.1);
                    valid = *h > 0.0 && h.is_finite() && self.on_time(t) && within_stop && bounded;
                    (function, may_refuse) = (Function::DoStep, true);
                    step_end = t + h;
                    status = (f.do_step)(c, t, *h, 1);
                }
                Call::GetStatus { kind } => {
                    (function, valid, may_refuse) = (Function::GetStatus, true, false);
                    let mut value = 0;
                    status = (f.get_status)(c, *kind, &mut value);
                    if status == OK && *kind != 0 {
                        return Err(self
                            .mismatch(call, format!("status kind {kind} reported as available")));
                    }
                }
                Call::GetRealStatus { kind } => {
                    (function, valid, may_refuse) = (Function::GetStatus, true, false);
                    let mut value = 0.0;
                    status = (f.get_real_status)(c, *kind, &mut value);
                }
                Call::GetBooleanStatus { kind } => {
                    (function, valid, may_refuse) = (Function::GetStatus, true, false);
                    let mut value = 0;
                    status = (f.get_boolean_status)(c, *kind, &mut value);
                }
                Call::GetIntegerStatus => {
                    (function, valid, may_refuse) = (Function::GetStatus, true, false);
                    let mut value = 0;
                    status = (f.get_integer_status)(c, 0, &mut value);
                }
                Call::GetStringStatus => {
                    (function, valid, may_refuse) = (Function::GetStatus, true, false);
                    let mut value: *const c_char = std::ptr::null();
                    status = (f.get_string_status)(c, 1, &mut value);
                }
                Call::GetFmuState(slot) => {
                    let mut handle: FmuState = match slot {
                        Slot::New => std::ptr::null_mut(),
                        Slot::Saved(i) => self.state_handle(StateRef::Saved(*i)),
                        Slot::Garbage => 0xbad_5_7a7e_usize as FmuState,
                    };
                    let overwrites_known = matches!(slot, Slot::Saved(i) if self.saved.get(*i).copied().flatten().is_some());
                    (function, valid, may_refuse) = (
                        Function::GetFmuState,
                        *slot == Slot::New || overwrites_known,
                        false,
                    );
                    status = (f.get_fmu_state)(c, &mut handle);
                    if status == OK {
                        let saved = Saved {
                            handle,
                            state: self.state,
                            time: self.time,
                            stop: self.stop,
                            parameters: self.parameters,
                            mutated: self.tainted,
                        };
                        match slot {
                            Slot::Saved(i) => self.saved[*i] = Some(saved),
                            _ => self.saved.push(Some(saved)),
                        }
                    }
                }
                Call::SetFmuState(reference) => {
                    restored = self.known_state(*reference);
                    let stepped = |s: &Saved| {
                        matches!(
                            s.state,
                            State::StepComplete | State::StepFailed | State::Terminated
                        )
                    };
                    let other_parameters =
                        restored.is_some_and(|s| stepped(&s) && s.parameters != self.parameters);
                    let mutated = restored.is_some_and(|s| s.mutated);
                    (function, valid, may_refuse) = (
                        Function::SetFmuState,
                        restored.is_some(),
                        other_parameters || mutated,
                    );
                    status = (f.set_fmu_state)(c, self.state_handle(*reference));
                }
                Call::FreeFmuState(reference) => {
                    let known = self.known_state(*reference).is_some();
                    (function, valid, may_refuse) = (
                        Function::FreeFmuState,
                        known || *reference == StateRef::Null,
                        false,
                    );
                    let mut handle = self.state_handle(*reference);
                    status = (f.free_fmu_state)(c, &mut handle);
                    if status == OK {
                        if let StateRef::Saved(i) = reference {
                            self.freed_state = self.saved[*i].map(|s| s.handle);
                            self.saved[*i] = None;
                        }
                    }
                }
                Call::SerializeRoundTrip {
                    state,
                    truncate_to,
                    mutate,
                } => {
                    let handle = self.state_handle(*state);
                    let mut size = 0usize;
                    let known = self.known_state(*state).is_some();
                    // A mutated blob may be refused as data, or accepted: both are the FMU's to choose.
                    (function, may_refuse) = (Function::SerializeFmuState, mutate.is_some());
                    let first = (f.serialized_fmu_state_size)(c, handle, &mut size);
                    if first != OK || !known {
                        valid = known;
                        status = first;
                    } else {
                        let mut bytes = vec![0 as c_char; size];
                        let second = (f.serialize_fmu_state)(c, handle, bytes.as_mut_ptr(), size);
                        if second != OK {
                            return Err(self.mismatch(call, format!("fmi2SerializeFMUstate returned {second} after fmi2SerializedFMUstateSize succeeded")));
                        }
                        let length = truncate_to.map_or(size, |n| n.min(size));
                        if let Some((field, value)) = mutate {
                            // SAFETY: c_char and u8 have one layout.
                            crate::state_blob::set_field(
                                std::slice::from_raw_parts_mut(bytes.as_mut_ptr().cast(), size),
                                *field,
                                *value,
                            );
                        }
                        let mut copy: FmuState = std::ptr::null_mut();
                        valid = length == size;
                        status = (f.deserialize_fmu_state)(c, bytes.as_ptr(), length, &mut copy);
                        if status == OK {
                            let original = self.known_state(*state).expect("known");
                            self.saved.push(Some(Saved {
                                handle: copy,
                                mutated: original.mutated || mutate.is_some(),
                                ..original
                            }));
                        }
                    }
                }
                Call::DeserializeGarbage { len } => {
                    (function, valid, may_refuse) = (Function::SerializeFmuState, false, false);
                    let bytes: Vec<c_char> = (0..*len).map(|i| (i * 37 % 251) as c_char).collect();
                    let mut copy: FmuState = std::ptr::null_mut();
                    status = (f.deserialize_fmu_state)(c, bytes.as_ptr(), bytes.len(), &mut copy);
                }
                Call::Unsupported(which) => {
                    (function, valid, may_refuse) = (Function::Unsupported, false, false);
                    status = match which {
                        0 => {
                            let mut out = 0.0;
                            (f.get_directional_derivative)(c, &0, 1, &0, 1, &1.0, &mut out)
                        }
                        1 => (f.enter_event_mode)(c),
                        2 => (f.set_time)(c, 0.0),
                        _ => (f.cancel_step)(c),
                    };
                }
            }
        }
        let log = self.fmu.take_log();
        let expected: &[c_int] = match (allowed(function, self.state), valid) {
            (Allowed::No, _) => &[ERROR],
            // A restored mutated state may hold another time than the tester's: a step the
            // tester thinks is off time may be on the FMU's.
            (_, false) if self.tainted && function == Function::DoStep => &[OK, DISCARD, ERROR],
            (_, false) => &[ERROR],
            (Allowed::Either, true) => &[OK, DISCARD, ERROR],
            (Allowed::Yes, true) if function == Function::GetStatus => &[OK, DISCARD],
            (Allowed::Yes, true) if may_refuse || self.tainted => &[OK, DISCARD, ERROR],
            (Allowed::Yes, true) => &[OK],
        };
        if !expected.contains(&status) {
            return Err(self.mismatch(
                call,
                format!(
                    "status {status} in state {:?}, expected one of {expected:?}; log: {log:?}",
                    self.state
                ),
            ));
        }
        if status == ERROR && !log.iter().any(|(s, _)| *s == ERROR) {
            return Err(self.mismatch(
                call,
                format!(
                    "fmi2Error without a logged reason, in state {:?}",
                    self.state
                ),
            ));
        }
        self.follow(function, status, restored, step_end, call);
        Ok(())
    }

    /// Moves the model to the state the call's status says the FMU is in.
    fn follow(
        &mut self,
        function: Function,
        status: c_int,
        restored: Option<Saved>,
        step_end: f64,
        call: &Call,
    ) {
        if status == ERROR {
            self.state = State::Error;
            return;
        }
        match (function, status) {
            (Function::DoStep, DISCARD) => {
                self.state = State::StepFailed;
                self.time = step_end;
            }
            (Function::DoStep, _) => self.time = step_end,
            (Function::SetFmuState, _) => {
                let saved = restored.expect("only a known state restores");
                (self.state, self.time, self.stop, self.parameters) =
                    (saved.state, saved.time, saved.stop, saved.parameters);
                self.tainted = saved.mutated;
                self.mutated_restores += u64::from(saved.mutated);
                return;
            }
            (Function::SetupExperiment, _) => {
                if let Call::SetupExperiment { start, stop } = call {
                    (self.time, self.stop) = (*start, *stop);
                }
            }
            (Function::Reset, _) => {
                (self.time, self.stop) = (0.0, None);
                self.after_creation();
            }
            _ => {}
        }
        self.state = after(function, self.state);
    }

    /// What the tester sets on a new or reset instance: real time off where the FMU keeps it,
    /// so that a million steps do not take a million tenths of a second.
    fn after_creation(&mut self) {
        self.parameters = 0;
        self.tainted = false;
        if let (Some(c), Some(v)) = (
            self.current,
            self.variables
                .iter()
                .find(|v| v.name == "real_time" && v.kind == "Boolean"),
        ) {
            unsafe { (self.fmu.f.set_boolean)(c, &v.vr, 1, &0) };
        }
        self.fmu.take_log();
    }

    fn execute_without_instance(&mut self, call: &Call) -> Result<(), Mismatch> {
        let f = &self.fmu.f;
        unsafe {
            match call {
                Call::Instantiate { good_guid } => {
                    let guid = (!good_guid).then_some(c"{not-this-fmu}");
                    let c = self.fmu.instantiate(guid);
                    let log = self.fmu.take_log();
                    if *good_guid {
                        if c.is_null() {
                            return Err(self.mismatch(
                                call,
                                format!("fmi2Instantiate returned NULL: {log:?}"),
                            ));
                        }
                        self.current = Some(c);
                        (self.state, self.time, self.stop) = (State::Instantiated, 0.0, None);
                        self.lives += 1;
                        self.after_creation();
                    } else if !c.is_null() {
                        (f.free_instance)(c);
                        return Err(self.mismatch(call, "a wrong GUID was accepted".into()));
                    } else if !log.iter().any(|(s, m)| *s == ERROR && m.contains("GUID")) {
                        return Err(self.mismatch(
                            call,
                            format!("a wrong GUID was refused without naming it: {log:?}"),
                        ));
                    }
                }
                Call::UseFreedInstance => {
                    if let Some(c) = self.freed {
                        let status = (f.setup_experiment)(c, 0, 0.0, 0.0, 0, 0.0);
                        if status != ERROR {
                            return Err(
                                self.mismatch(call, format!("a freed instance answered {status}"))
                            );
                        }
                    }
                }
                Call::UseGarbageInstance(value) => {
                    let status = (f.do_step)(*value as Component, 0.0, 0.1, 1);
                    if status != ERROR {
                        return Err(
                            self.mismatch(call, format!("a garbage component answered {status}"))
                        );
                    }
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn mismatch(&self, call: &Call, message: String) -> Mismatch {
        Mismatch {
            message: format!("{}: {call:?}: {message}", self.fmu.name),
        }
    }
}

/// A failing sequence, shrunk.
#[derive(Debug, Clone)]
pub struct Finding {
    pub message: String,
    pub calls: Vec<Call>,
}

impl std::fmt::Display for Finding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "{}", self.message)?;
        writeln!(f, "replay (from a fresh start, one call a line):")?;
        for call in &self.calls {
            writeln!(f, "  {call:?}")?;
        }
        Ok(())
    }
}

/// Runs a sequence from a fresh start; the first mismatch, if any.
pub fn replay(fmu: &RawFmu, calls: &[Call]) -> Option<Mismatch> {
    let mut tester = Tester::new(fmu);
    let outcome = calls.iter().find_map(|call| tester.execute(call).err());
    tester.finish();
    outcome
}

/// Removes calls one at a time while the sequence still fails.
pub fn shrink(fmu: &RawFmu, mut calls: Vec<Call>, original: Mismatch) -> Finding {
    let Some(first) = replay(fmu, &calls) else {
        let message = format!(
            "{} (it does not replay from a fresh start: an earlier instance's calls matter)",
            original.message
        );
        return Finding { message, calls };
    };
    let mut message = first.message;
    let mut i = calls.len();
    while i > 0 {
        i -= 1;
        let mut shorter = calls.clone();
        shorter.remove(i);
        if let Some(m) = replay(fmu, &shorter) {
            calls = shorter;
            message = m.message;
            i = i.min(calls.len());
        }
    }
    Finding { message, calls }
}

/// What a run found, and how many calls and instance lifetimes it made.
pub struct Report {
    pub calls: u64,
    pub lives: u64,
    /// Mutated states the FMU accepted and then restored into an instance.
    pub mutated_restores: u64,
    pub findings: Vec<Finding>,
}

/// `calls` random calls from `seed`; each failing instance lifetime is shrunk and reported,
/// and the run goes on with a fresh instance (up to `max_findings`).
pub fn run(fmu: &RawFmu, seed: u64, calls: u64, max_findings: usize) -> Report {
    let mut rng = Rng::new(seed);
    let mut tester = Tester::new(fmu);
    let mut life: Vec<Call> = Vec::new();
    let mut findings = Vec::new();
    while tester.calls < calls && findings.len() < max_findings {
        let call = tester.random_call(&mut rng);
        if matches!(call, Call::Instantiate { good_guid: true }) && tester.current.is_none() {
            life.clear();
        }
        life.push(call.clone());
        if let Err(mismatch) = tester.execute(&call) {
            tester.finish();
            findings.push(shrink(fmu, std::mem::take(&mut life), mismatch));
        }
    }
    tester.finish();
    Report {
        calls: tester.calls,
        lives: tester.lives,
        mutated_restores: tester.mutated_restores,
        findings,
    }
}
