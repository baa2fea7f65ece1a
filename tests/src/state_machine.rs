//! The FMI 2.0 co-simulation state machine, written from the standard: which functions
//! each state of a slave allows (section 4.2.4, the state diagram and its table of calling
//! sequences) and where a call leads. After `fmi2Error` the standard (section 2.1.3) allows
//! `fmi2Get*` for diagnosis, `fmi2Reset`, `fmi2FreeInstance`, and `fmi2SetFMUstate` to restart
//! from a state saved before; where its text and table leave a diagnostic call in the Error
//! state open (`fmi2GetStatus`, saving or serialising a state there), the model accepts
//! either answer. `StepCanceled` and `StepInProgress` need asynchronous steps, which these
//! FMUs do not have; `Fatal` follows only a panic, so reaching it is itself a finding.

/// The states of a live slave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum State {
    Instantiated,
    InitializationMode,
    StepComplete,
    StepFailed,
    Terminated,
    Error,
}

/// The functions, grouped where the standard treats them alike.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Function {
    SetDebugLogging,
    SetupExperiment,
    EnterInitializationMode,
    ExitInitializationMode,
    Terminate,
    Reset,
    /// `fmi2GetReal`, `...Integer`, `...Boolean`, `...String`.
    GetVariable,
    /// `fmi2SetReal`, `...Integer`, `...Boolean`, `...String`.
    SetVariable,
    DoStep,
    /// `fmi2GetStatus`, `fmi2GetRealStatus`, `fmi2GetBooleanStatus`, ...
    GetStatus,
    GetFmuState,
    SetFmuState,
    FreeFmuState,
    /// `fmi2SerializedFMUstateSize`, `fmi2SerializeFMUstate`, `fmi2DeSerializeFMUstate`.
    SerializeFmuState,
    /// Model exchange, directional derivatives, `fmi2CancelStep`: not provided here.
    Unsupported,
}

/// Whether a state allows a call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Allowed {
    Yes,
    No,
    /// The standard leaves it open: `fmi2OK` and `fmi2Error` are both right.
    Either,
}

pub fn allowed(function: Function, state: State) -> Allowed {
    use Function::*;
    use State::*;
    let yes = |states: &[State]| {
        if states.contains(&state) {
            Allowed::Yes
        } else {
            Allowed::No
        }
    };
    match function {
        SetDebugLogging | Reset | SetFmuState | FreeFmuState => Allowed::Yes,
        SetupExperiment | EnterInitializationMode => yes(&[Instantiated]),
        ExitInitializationMode => yes(&[InitializationMode]),
        Terminate => yes(&[StepComplete, StepFailed]),
        GetVariable => yes(&[
            InitializationMode,
            StepComplete,
            StepFailed,
            Terminated,
            Error,
        ]),
        SetVariable => yes(&[Instantiated, InitializationMode, StepComplete]),
        DoStep => yes(&[StepComplete]),
        GetStatus if state == Error => Allowed::Either,
        GetStatus => yes(&[StepComplete, StepFailed, Terminated]),
        GetFmuState | SerializeFmuState if state == Error => Allowed::Either,
        GetFmuState | SerializeFmuState => Allowed::Yes,
        Unsupported => Allowed::No,
    }
}

/// The state after a call that returned `fmi2OK` (a `fmi2Error` always leads to `Error`,
/// a `fmi2Discard` of a step to `StepFailed`; a restored state is the one it was saved in).
pub fn after(function: Function, state: State) -> State {
    use Function::*;
    match function {
        EnterInitializationMode => State::InitializationMode,
        ExitInitializationMode | DoStep => State::StepComplete,
        Terminate => State::Terminated,
        Reset => State::Instantiated,
        _ => state,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tables_of_the_standard() {
        // Section 4.2.4: outputs can be read from initialisation on, not before it.
        assert_eq!(
            allowed(Function::GetVariable, State::Instantiated),
            Allowed::No
        );
        assert_eq!(
            allowed(Function::GetVariable, State::InitializationMode),
            Allowed::Yes
        );
        // A step only from stepComplete; terminate not from initialisation mode.
        assert_eq!(allowed(Function::DoStep, State::StepFailed), Allowed::No);
        assert_eq!(
            allowed(Function::Terminate, State::InitializationMode),
            Allowed::No
        );
        // Section 2.1.3: after an error, diagnosis, reset, and a restart from a saved state.
        assert_eq!(allowed(Function::SetVariable, State::Error), Allowed::No);
        assert_eq!(allowed(Function::SetFmuState, State::Error), Allowed::Yes);
        assert_eq!(after(Function::Reset, State::Error), State::Instantiated);
    }
}
