"""A random-call tester of the FMI 3.0 entry points: long random sequences of fmi3* calls on
one FMI 3.0 twin through ctypes, valid and invalid (unknown value references and ones of
another type, time, the array w, nValues that does not match, NULL arrays, NaN, infinite and
out-of-range values, steps of every size at the right and the wrong time, initialisation
with a stop before its start, saved, restored, freed and garbage FMU states, functions not
provided, freed and garbage instances), each status checked against FMI 3.0's
co-simulation state machine written here from the standard (section 4.2, without event
mode; section 2.2.3 for what is allowed after fmi3Error): an allowed call with valid
arguments returns fmi3OK, an illegal one fmi3Error with a logged reason of status
fmi3Error, and the model follows the FMU into the state its status says. A mismatch raises
with the seed and the last calls, which replay from a fresh start."""

import ctypes as C
import math
import pathlib
import random
import tempfile
import zipfile

from fmpy import read_model_description

OK, WARNING, DISCARD, ERROR = 0, 1, 2, 3
LOG = C.CFUNCTYPE(None, C.c_void_p, C.c_int, C.c_char_p, C.c_char_p)
VR = C.POINTER(C.c_uint32)

# The states of a co-simulation FMU without event mode (FMI 3.0, section 4.2); Discarded:
# step mode after a step that returned fmi3Discard with terminateSimulation.
INSTANTIATED, INITIALIZATION, STEP, DISCARDED, TERMINATED, ERROR_STATE = (
    "Instantiated", "InitializationMode", "StepMode", "Discarded", "Terminated", "Error")

# Where each call is allowed. Get: from initialisation on, and in Error for diagnosis;
# set: before initialisation, in it and in step mode (which variables, see `settable`).
ALLOWED = {
    "enter": {INSTANTIATED},
    "exit": {INITIALIZATION},
    "step": {STEP},
    "terminate": {STEP, DISCARDED},
    "get": {INITIALIZATION, STEP, DISCARDED, TERMINATED, ERROR_STATE},
    "set": {INSTANTIATED, INITIALIZATION, STEP},
    "reset": {INSTANTIATED, INITIALIZATION, STEP, DISCARDED, TERMINATED, ERROR_STATE},
    "get_state": {INSTANTIATED, INITIALIZATION, STEP, DISCARDED, TERMINATED},
    "set_state": {INSTANTIATED, INITIALIZATION, STEP, DISCARDED, TERMINATED, ERROR_STATE},
    "unsupported": set(),
}
UNSUPPORTED = ["fmi3EnterEventMode", "fmi3EnterStepMode", "fmi3EnterConfigurationMode", "fmi3EvaluateDiscreteStates",
               "fmi3EnterContinuousTimeMode"]
TYPES = {"Float64": C.c_double, "Int32": C.c_int32, "Boolean": C.c_bool}


class Mismatch(AssertionError):
    pass


class Tester:
    def __init__(self, fmu_file, seed):
        self.dir = tempfile.TemporaryDirectory()
        with zipfile.ZipFile(fmu_file) as z:
            z.extractall(self.dir.name)
        root = pathlib.Path(self.dir.name)
        self.md = read_model_description(str(fmu_file))
        identifier = self.md.coSimulation.modelIdentifier
        self.lib = C.CDLL(str(root / "binaries" / "x86_64-linux" / f"{identifier}.so"))
        self.resources = str(root / "resources") + "/"
        self.rng = random.Random(seed)
        self.seed = seed
        self.variables = [v for v in self.md.modelVariables if v.type in TYPES]
        self.sample = float(self.md.defaultExperiment.stepSize)
        self.log = []
        self.logger = LOG(lambda _env, status, _category, message: self.log.append((status, message.decode())))
        self.history = []
        lib = self.lib
        lib.fmi3InstantiateCoSimulation.restype = C.c_void_p
        lib.fmi3InstantiateCoSimulation.argtypes = [C.c_char_p, C.c_char_p, C.c_char_p, C.c_bool, C.c_bool, C.c_bool, C.c_bool,
                                                    C.c_void_p, C.c_size_t, C.c_void_p, LOG, C.c_void_p]
        for name in ["fmi3FreeInstance", "fmi3ExitInitializationMode", "fmi3Terminate", "fmi3Reset", *UNSUPPORTED]:
            getattr(lib, name).argtypes = [C.c_void_p]
        lib.fmi3EnterInitializationMode.argtypes = [C.c_void_p, C.c_bool, C.c_double, C.c_double, C.c_bool, C.c_double]
        lib.fmi3DoStep.argtypes = [C.c_void_p, C.c_double, C.c_double, C.c_bool] + [C.POINTER(C.c_bool)] * 3 + [C.POINTER(C.c_double)]
        for kind, ctype in TYPES.items():
            for verb in ("Get", "Set"):
                getattr(lib, f"fmi3{verb}{kind}").argtypes = [C.c_void_p, VR, C.c_size_t, C.POINTER(ctype), C.c_size_t]
        lib.fmi3GetFMUState.argtypes = [C.c_void_p, C.POINTER(C.c_void_p)]
        lib.fmi3SetFMUState.argtypes = [C.c_void_p, C.c_void_p]
        lib.fmi3FreeFMUState.argtypes = [C.c_void_p, C.POINTER(C.c_void_p)]
        self.fresh()

    def close(self):
        if self.c:
            self.lib.fmi3FreeInstance(self.c)
        self.dir.cleanup()

    def fresh(self):
        self.c = self.lib.fmi3InstantiateCoSimulation(b"random", self.md.guid.encode(), self.resources.encode(), False, False,
                                                      False, False, None, 0, None, self.logger, None)
        assert self.c, self.log
        self.state, self.time, self.stop, self.saved, self.set_parameters = INSTANTIATED, 0.0, None, [], {}

    # ---- checks -------------------------------------------------------------------------------

    def check(self, call, status, allowed, may_refuse=False, after=None):
        """`status` of `call` against the model: fmi3OK (or a warning) where allowed, or a
        refusal the model itself may make; fmi3Error with a logged reason where not. Every
        fmi3Error leads to Error; an allowed call to `after`."""
        self.history.append(call)
        if status == ERROR:
            if allowed and not may_refuse:
                self.fail(call, f"fmi3Error for a call the standard allows in state {self.state}")
            if not any(s == ERROR for s, _ in self.log):
                self.fail(call, "fmi3Error without a logged reason")
            self.state = ERROR_STATE
        elif allowed and status in (OK, WARNING):
            self.state = after or self.state
        else:
            self.fail(call, f"status {status} where fmi3Error is due in state {self.state}")
        self.log.clear()

    def fail(self, call, message):
        raise Mismatch(f"seed {self.seed}: {call}: {message}; the last calls:\n  " + "\n  ".join(map(str, self.history[-15:]))
                       + "\nlog: " + " | ".join(m for _, m in self.log))

    def parameters(self, set_parameters):
        """Every parameter's value, its start where the tester set none."""
        def start(v):
            if v.start is None:
                return None
            return v.start == "true" if v.type == "Boolean" else int(v.start) if v.type == "Int32" else float(v.start)
        return {v.valueReference: set_parameters.get(v.valueReference, start(v)) for v in self.variables if v.causality == "parameter"}

    # ---- calls --------------------------------------------------------------------------------

    def settable(self, v):
        if v.causality == "input" or (v.causality == "parameter" and v.variability == "tunable"):
            return self.state in ALLOWED["set"]
        if v.causality == "parameter":
            return self.state in (INSTANTIATED, INITIALIZATION)
        return False

    def value(self, v):
        """A value for `v` and whether it is one the FMU must take: outside a declared bound,
        or not finite, it must refuse it."""
        if v.type == "Boolean":
            return self.rng.random() < 0.5, True
        low = float(v.min) if v.min is not None else -10.0
        high = float(v.max) if v.max is not None else 10.0
        outside = [x for x in (low - 1.0, high + 1.0) if (x < low and v.min is not None) or (x > high and v.max is not None)]
        if v.type == "Int32":
            if outside and self.rng.random() < 0.2:
                return int(self.rng.choice(outside)), False
            return self.rng.randint(int(low), int(high)), True
        choice = self.rng.random()
        if choice < 0.1:
            return self.rng.choice([math.nan, math.inf, -math.inf]), False
        if choice < 0.2 and outside:
            return self.rng.choice(outside), False
        return self.rng.uniform(low, high), True

    # Where a call leads on: most calls go the way a master would from the state (so that
    # every state is reached and stays long enough to be probed), the rest are any call.
    LEADS = {INSTANTIATED: 0.03, INITIALIZATION: 0.09, STEP: 0.3, DISCARDED: 0.72, TERMINATED: 0.75, ERROR_STATE: 0.75}

    def one(self):
        rng, lib, c = self.rng, self.lib, self.c
        roll = self.LEADS[self.state] if rng.random() < 0.5 else rng.random()
        if roll < 0.06:
            start = rng.choice([0.0] * 6 + [1.5, math.nan])
            stop = rng.choice([None] * 4 + [start + 100.0, start + 100.0, start - 1.0])
            valid = math.isfinite(start) and (stop is None or stop >= start)
            status = lib.fmi3EnterInitializationMode(c, False, 0.0, start, stop is not None, stop or 0.0)
            allowed = self.state in ALLOWED["enter"] and valid
            if allowed and status == OK:
                self.time, self.stop = start, stop
            self.check(("enter", start, stop), status, allowed, after=INITIALIZATION)
        elif roll < 0.12:
            self.check(("exit",), lib.fmi3ExitInitializationMode(c), self.state in ALLOWED["exit"], may_refuse=True, after=STEP)
        elif roll < 0.45:
            h = rng.choice([self.sample] * 20 + [self.sample * rng.randint(2, 5), 0.0, -self.sample, math.nan, 1e300])
            t = self.time if rng.random() < 0.95 else self.time + 1.0
            flags = [C.c_bool() for _ in range(3)]
            last = C.c_double()
            status = lib.fmi3DoStep(c, t, h, False, *(C.byref(f) for f in flags), C.byref(last))
            valid = h > 0 and math.isfinite(h) and h <= 1e6 * self.sample and t == self.time \
                and (self.stop is None or self.time + h <= self.stop + 1e-9 * max(1.0, abs(self.stop)))
            allowed = self.state in ALLOWED["step"] and valid
            if allowed and status in (OK, DISCARD):
                self.time += h
                if not math.isclose(last.value, self.time) or flags[0].value or flags[2].value:
                    self.fail(("step", t, h), f"out-arguments {[f.value for f in flags]}, {last.value} at {self.time}")
                if status == DISCARD:
                    if not flags[1].value:
                        self.fail(("step", t, h), "fmi3Discard without terminateSimulation")
                    self.history.append(("step", t, h, "discard"))
                    self.state = DISCARDED
                    return
            self.check(("step", t, h), status, allowed, may_refuse=True)
        elif roll < 0.7:
            self.get_or_set(rng.random() < 0.5)
        elif roll < 0.74:
            self.check(("terminate",), lib.fmi3Terminate(c), self.state in ALLOWED["terminate"], after=TERMINATED)
        elif roll < 0.77:
            status = lib.fmi3Reset(c)
            self.check(("reset",), status, True, after=INSTANTIATED)
            self.time, self.stop, self.set_parameters = 0.0, None, {}
        elif roll < 0.83:
            state = C.c_void_p()
            status = lib.fmi3GetFMUState(c, C.byref(state))
            if status == OK:
                self.saved.append((state, self.state, self.time, self.stop, dict(self.set_parameters)))
            # In Error the standard leaves saving open.
            self.check(("get_state",), status, self.state in ALLOWED["get_state"] or (self.state == ERROR_STATE and status == OK))
        elif roll < 0.88 and self.saved:
            state, phase, time, stop, parameters = rng.choice(self.saved)
            status = lib.fmi3SetFMUState(c, state)
            # A state saved before initialisation is its values, parameters and all; one saved
            # after it is refused by an instance whose parameters differ.
            same = phase in (INSTANTIATED, INITIALIZATION) or self.parameters(parameters) == self.parameters(self.set_parameters)
            self.check(("set_state", phase, time, same), status, same, after=phase)
            if status == OK:
                self.time, self.stop, self.set_parameters = time, stop, parameters
        elif roll < 0.9:
            garbage = C.c_void_p(0xDEAD0000 + rng.randint(0, 1000))
            self.check(("set_garbage_state",), lib.fmi3SetFMUState(c, garbage), False)
        elif roll < 0.93:
            name = rng.choice(UNSUPPORTED)
            self.check(("unsupported", name), getattr(lib, name)(c), False)
        elif roll < 0.96:
            # Calls on no instance at all: refused, and this instance untouched.
            status = lib.fmi3ExitInitializationMode(C.c_void_p(0x12345))
            if status != ERROR:
                self.fail(("garbage instance",), f"status {status}")
            self.log.clear()
        else:
            for state, *_ in self.saved:
                lib.fmi3FreeFMUState(c, C.byref(state))
            lib.fmi3FreeInstance(c)
            if lib.fmi3Reset(self.c) != ERROR:
                self.fail(("freed instance",), "a freed instance was reset")
            self.history.append(("free and instantiate",))
            self.log.clear()
            self.fresh()

    def get_or_set(self, setting):
        rng, lib, c = self.rng, self.lib, self.c
        kind = rng.choice([k for k in TYPES if any(v.type == k for v in self.variables)])
        of_kind = [v for v in self.variables if v.type == kind]
        roll = rng.random()
        if roll < 0.1:
            # Another type's variable, or none at all.
            others = [v for v in self.variables if v.type != kind]
            vr, chosen, valid = (rng.choice(others).valueReference if others else 99999), None, False
        elif roll < 0.15:
            vr, chosen, valid = 99999, None, False
        else:
            chosen = rng.choice(of_kind)
            vr, valid = chosen.valueReference, True
        n_values = 1
        if chosen is not None and chosen.dimensions:
            n_values = int(chosen.dimensions[0].start)
        if rng.random() < 0.05:
            n_values += 1
            valid = False
        if chosen is not None and chosen.name == "time" and setting:
            valid = False
        values = (TYPES[kind] * n_values)()
        refs = (C.c_uint32 * 1)(vr)
        if setting:
            if chosen is not None:
                value, good = self.value(chosen)
                for i in range(n_values):
                    values[i] = value
                valid = valid and good and self.settable(chosen)
            status = getattr(lib, f"fmi3Set{kind}")(c, refs, 1, values, n_values)
            self.check(("set", kind, vr, n_values, values[0] if n_values else None), status, self.state in ALLOWED["set"] and valid)
            if status == OK and chosen.causality == "parameter":
                self.set_parameters[vr] = values[0]
        else:
            status = getattr(lib, f"fmi3Get{kind}")(c, refs, 1, values, n_values)
            # Reading in initialisation mode initialises the model, which may refuse its parameters.
            self.check(("get", kind, vr, n_values), status, self.state in ALLOWED["get"] and valid,
                       may_refuse=self.state == INITIALIZATION)
            if status == OK and kind == "Float64" and chosen is not None and chosen.name == "time" \
                    and self.state in (STEP, DISCARDED, TERMINATED) and not math.isclose(values[0], self.time):
                self.fail(("get time",), f"time {values[0]}, the model's {self.time}")


def run(fmu_file, seed, calls):
    tester = Tester(fmu_file, seed)
    try:
        for _ in range(calls):
            tester.one()
    finally:
        tester.close()
