"""The FMI 3.0 twins in dist/fmi3 (the same library, which exports both standards'
functions, with the FMI 3.0 modelDescription.xml), judged from outside: fmpy's
validate_fmu and the FMI 3.0.2 XSD schema of ../shared/tools; fmpy's FMI 3.0 master gives
every output of every FMU bit for bit as its FMI 2.0 twin on the same inputs; fmusim and
OMSimulator run each as FMI 3.0 co-simulation as fmpy does; the Fig. 10 loop with the FMI
3.0 plant and controllers is the FMI 2.0 loop; and the C ABI through ctypes refuses what
it must with fmi3Error and a reason in FMI 3.0's terms."""

import ctypes as C
import math
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from conftest import DIST, ROOT
from judges import OMSIMULATOR, error_lines, read_omsimulator_csv, tool
from test_judges import AGREEMENT, STARTS, STEP, STOP, fmusim, random_inputs, real_outputs

FMI3 = DIST / "fmi3"
TWINS = sorted(DIST.glob("*.fmu"))
SCHEMA = "reference-fmus/fmi3/schema/fmi3ModelDescription.xsd"


def twin(fmu):
    path = FMI3 / fmu.name
    assert path.is_file(), f"{path} is missing: cargo xtask package writes it"
    return path


def names(archive):
    with zipfile.ZipFile(archive) as z:
        return set(z.namelist())


@pytest.mark.parametrize("fmu", TWINS, ids=lambda f: f.name)
def test_each_twin_validates_and_holds_the_fmi2_fmus_library_in_fmi3s_folders(fmu):
    """validate_fmu finds nothing; the FMI 3.0.2 schema accepts the description; the
    libraries are the FMI 2.0 archive's, byte for byte, under x86_64-linux (and
    x86_64-windows where the FMI 2.0 one has win64), with the same resources."""
    import lxml.etree
    fmi3 = twin(fmu)
    assert validate_fmu(str(fmi3)) == []
    schema = lxml.etree.XMLSchema(file=str(tool(SCHEMA)))
    with zipfile.ZipFile(fmi3) as z:
        document = lxml.etree.fromstring(z.read("modelDescription.xml"))
    assert schema.validate(document), schema.error_log
    folders = {"linux64": "x86_64-linux", "win64": "x86_64-windows"}
    with zipfile.ZipFile(fmu) as two, zipfile.ZipFile(fmi3) as three:
        for name in two.namelist():
            if name.startswith("binaries/"):
                _, folder, file = name.split("/")
                assert three.read(f"binaries/{folders[folder]}/{file}") == two.read(name), name
            elif name != "modelDescription.xml":
                assert three.read(name) == two.read(name), name
        assert len(three.namelist()) == len(two.namelist())


@pytest.mark.parametrize("fmu", TWINS, ids=lambda f: f.name)
def test_the_descriptions_agree_on_every_variable(fmu):
    """Each FMI 2.0 variable is there in FMI 3.0 with its name, causality, variability,
    unit, range and start; its value reference is its 1-based FMI 2.0 index, and time (0)
    is the one independent variable."""
    two, three = read_model_description(str(fmu)), read_model_description(str(twin(fmu)))
    assert three.fmiVersion == "3.0" and three.guid == two.guid
    types = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
    time, *variables = three.modelVariables
    assert (time.name, time.valueReference, time.causality) == ("time", 0, "independent")
    variables, arrays = variables[:len(two.modelVariables)], variables[len(two.modelVariables):]
    for index, (a, b) in enumerate(zip(two.modelVariables, variables), start=1):
        assert b.valueReference == index and b.type == types[a.type] and not b.dimensions, (a.name, b.name)
        for attribute in ("name", "causality", "variability", "unit", "min", "max", "start"):
            assert getattr(a, attribute) == getattr(b, attribute), (a.name, attribute)
    # The validity weights w1..wn, and only they, are also the array w (value reference
    # after the table's), which depends on what they depend on.
    weights = [v.name for v in two.modelVariables if v.name[0] == "w" and v.name[1:].isdigit()]
    if weights:
        (w,) = arrays
        assert (w.name, w.type, w.causality, w.valueReference) == ("w", "Float64", "output", len(two.modelVariables) + 1)
        assert [int(d.start) for d in w.dimensions] == [len(weights)]
    else:
        assert arrays == []
    outputs = [(o.variable.name, sorted(d.name for d in o.dependencies or [])) for o in two.outputs]
    ours = [(o.variable.name, sorted(d.name for d in o.dependencies or [])) for o in three.outputs]
    assert ours == outputs + ([("w", outputs[-1][1])] if weights else [])


@pytest.mark.parametrize("fmu", [f for f in TWINS if real_outputs(f)], ids=lambda f: f.name)
def test_fmpy_as_an_fmi3_master_gives_the_fmi2_outputs_bit_for_bit(fmu):
    inputs = random_inputs(fmu)
    outputs = real_outputs(fmu)
    starts = STARTS.get(fmu.name, {})
    two = simulate_fmu(str(fmu), stop_time=STOP, output_interval=STEP, input=inputs, output=outputs, start_values=starts)
    three = simulate_fmu(str(twin(fmu)), stop_time=STOP, output_interval=STEP, input=inputs, output=outputs, start_values=starts)
    assert len(two) == len(three) == round(STOP / STEP) + 1
    for name in ["time", *outputs]:
        assert np.array_equal(two[name], three[name]), name


@pytest.mark.parametrize("fmu", TWINS, ids=lambda f: f.name)
def test_fmusim_runs_each_twin_as_fmi3_as_fmpy_does(fmu, tmp_path):
    inputs = random_inputs(fmu)
    starts = STARTS.get(fmu.name, {})
    fmusim(twin(fmu), inputs, tmp_path, starts)
    from test_win64 import read_csv
    theirs = read_csv(tmp_path / "out.csv")
    ours = simulate_fmu(str(twin(fmu)), stop_time=STOP, output_interval=STEP, input=inputs, output=real_outputs(fmu), start_values=starts)
    for name in real_outputs(fmu):
        np.testing.assert_allclose(theirs[name], ours[name], rtol=0, atol=AGREEMENT.get(fmu.name, 1e-12), err_msg=name)
    if "w" in theirs:  # the array of the weights, as fmusim writes it
        weights = [n for n in real_outputs(fmu) if n[0] == "w" and n[1:].isdigit()]
        np.testing.assert_array_equal(theirs["w"], np.column_stack([theirs[n] for n in weights]))


# The twins with the array variable w, which OMSimulator here reads as a scalar.
ARRAY_TWINS = {"NarmaxPlant.fmu": 9, "MultipleModelController.fmu": 4}


@pytest.mark.parametrize("fmu", TWINS, ids=lambda f: f.name)
def test_omsimulator_runs_each_twin_as_fmi3_as_fmpy_does(fmu, tmp_path):
    """OMSimulator (--mode=cs) runs each twin alone as fmpy does, but those with the array
    w: it asks for one value of it, and the FMU refuses with fmi3Error, saying how many w
    names, and OMSimulator stops (docs/fmi3.md); their FMI 2.0 twins run there."""
    result = subprocess.run([tool(OMSIMULATOR), "--mode=cs", f"--stopTime={STOP}", f"--stepSize={STEP}", f"--tempDir={tmp_path}",
                             f"--resultFile={tmp_path / 'result.csv'}", twin(fmu)], capture_output=True, text=True, timeout=300)
    output = result.stdout + result.stderr
    assert "Loading FMI version 3" in output, output
    if fmu.name in ARRAY_TWINS:
        refusal = f"fmi3GetFloat64: nValues is 1, but the value references name {ARRAY_TWINS[fmu.name]} values"
        assert result.returncode != 0 and refusal in output and "failed to fetch variable w" in output, output
        return
    assert result.returncode == 0 and not error_lines(output), output
    theirs = read_omsimulator_csv(tmp_path / "result.csv")
    ours = simulate_fmu(str(twin(fmu)), stop_time=STOP, output_interval=STEP, output=real_outputs(fmu), start_values=STARTS.get(fmu.name, {}))
    for name in real_outputs(fmu):
        # OMSimulator writes 12 significant digits.
        np.testing.assert_allclose(theirs[name], ours[name], rtol=1e-11, atol=1e-12, err_msg=name)


@pytest.mark.parametrize("name", ["NarmaxPlant", "MultipleModelController"])
def test_fmpy_reads_the_weights_as_one_array(name):
    """w, FMI 3.0's array of the validity weights, as fmpy records it: one signal of n
    columns, each the scalar w1..wn at every sample."""
    fmu = DIST / f"{name}.fmu"
    weights = [v.name for v in read_model_description(str(fmu)).modelVariables if v.name[0] == "w" and v.name[1:].isdigit()]
    result = simulate_fmu(str(twin(fmu)), stop_time=STOP, output_interval=STEP, input=random_inputs(fmu), output=["w", *weights])
    assert result["w"].shape == (round(STOP / STEP) + 1, len(weights))
    for k, scalar in enumerate(weights):
        assert np.array_equal(result["w"][:, k], result[scalar]), scalar
    assert np.allclose(result["w"].sum(axis=1), 1.0) and result["w"].std() > 0


def test_the_fig10_loop_with_fmi3_fmus_is_the_fmi2_loop():
    """examples/closed_loop.py's Fig. 10 (HeatingPlant and each controller, the paper's
    setpoints and fan steps over 300 s) on dist/fmi3 gives the columns t, r, v, y, u of the
    loop on dist, bit for bit."""
    sys.path.insert(0, str(ROOT / "examples"))
    import closed_loop
    scenario = closed_loop.SCENARIOS["fig10"]
    for controller in ("PidController", "MultipleModelController", "MpcController"):
        two = closed_loop.run(DIST, controller, None, scenario)
        three = closed_loop.run(FMI3, controller, None, scenario)
        assert two.shape == (scenario["steps"], 5) and np.array_equal(two, three), controller


def test_the_scopes_recording_is_the_same_from_both_twins():
    """Scope fed the same 40 samples through FMI 2.0 and through FMI 3.0: a client of its
    event stream gets every sample kept, the same rows from both."""
    sys.path.insert(0, str(ROOT / "examples"))
    from closed_loop import Slave
    from test_scope import EventStream, free_port
    rows = []
    for folder in (DIST, FMI3):
        port = free_port()
        scope = Slave(folder / "Scope.fmu", "scope")
        scope.set_integers([scope.vr["port"]], [port])
        scope.fmu.exitInitializationMode()
        for k in range(40):
            scope.set(**{f"in{i}": k * i + 0.25 for i in range(1, 9)})
            scope.fmu.doStep(currentCommunicationPoint=k * 0.1, communicationStepSize=0.1)
        stream = EventStream(port)
        stream.wait_for(39)
        rows.append(stream.rows())
        stream.close()
        scope.close()
    assert len(rows[0]) == 40 and rows[0] == rows[1]


# ---- the C ABI through ctypes -------------------------------------------------------------

OK, DISCARD, ERROR = 0, 2, 3
LOG = C.CFUNCTYPE(None, C.c_void_p, C.c_int, C.c_char_p, C.c_char_p)


class Fmi3:
    """ArmaxPlant's FMI 3.0 twin loaded with ctypes, and every message it logs."""

    def __init__(self, tmp_path):
        with zipfile.ZipFile(twin(DIST / "ArmaxPlant.fmu")) as z:
            z.extractall(tmp_path)
        self.root = tmp_path
        self.description = read_model_description(str(twin(DIST / "ArmaxPlant.fmu")))
        self.vr = {v.name: v.valueReference for v in self.description.modelVariables}
        self.lib = C.CDLL(str(tmp_path / "binaries/x86_64-linux/armax_plant.so"))
        self.lib.fmi3InstantiateCoSimulation.restype = C.c_void_p
        self.lib.fmi3InstantiateCoSimulation.argtypes = [C.c_char_p, C.c_char_p, C.c_char_p, C.c_bool, C.c_bool, C.c_bool, C.c_bool,
                                                         C.c_void_p, C.c_size_t, C.c_void_p, LOG, C.c_void_p]
        for name in ("fmi3FreeInstance", "fmi3ExitInitializationMode", "fmi3Terminate", "fmi3Reset", "fmi3EnterStepMode"):
            getattr(self.lib, name).argtypes = [C.c_void_p]
        self.lib.fmi3EnterInitializationMode.argtypes = [C.c_void_p, C.c_bool, C.c_double, C.c_double, C.c_bool, C.c_double]
        self.lib.fmi3DoStep.argtypes = [C.c_void_p, C.c_double, C.c_double, C.c_bool, C.POINTER(C.c_bool), C.POINTER(C.c_bool),
                                        C.POINTER(C.c_bool), C.POINTER(C.c_double)]
        for name, kind in (("Float64", C.c_double), ("Boolean", C.c_bool), ("Int32", C.c_int32)):
            for verb in ("Get", "Set"):
                getattr(self.lib, f"fmi3{verb}{name}").argtypes = [C.c_void_p, C.POINTER(C.c_uint32), C.c_size_t, C.POINTER(kind), C.c_size_t]
        self.lib.fmi3GetFMUState.argtypes = [C.c_void_p, C.POINTER(C.c_void_p)]
        self.lib.fmi3DeserializeFMUState.argtypes = [C.c_void_p, C.c_char_p, C.c_size_t, C.POINTER(C.c_void_p)]
        self.lib.fmi3GetFloat32.argtypes = [C.c_void_p, C.POINTER(C.c_uint32), C.c_size_t, C.POINTER(C.c_float), C.c_size_t]
        self.messages = []
        self.logger = LOG(lambda _env, status, category, message: self.messages.append((status, message.decode())))

    def log(self):
        return "\n".join(text for _, text in self.messages)

    def instantiate(self, token=None, event_mode=False):
        token = (token or self.description.guid).encode()
        return self.lib.fmi3InstantiateCoSimulation(b"probe", token, str(self.root / "resources").encode() + b"/", False, False,
                                                    event_mode, False, None, 0, None, self.logger, None)

    def initialised(self):
        c = self.instantiate()
        assert c, self.log()
        assert self.lib.fmi3EnterInitializationMode(c, False, 0.0, 0.0, False, 0.0) == OK, self.log()
        assert self.lib.fmi3ExitInitializationMode(c) == OK, self.log()
        return c

    def get(self, c, vrs):
        values = (C.c_double * len(vrs))()
        status = self.lib.fmi3GetFloat64(c, (C.c_uint32 * len(vrs))(*vrs), len(vrs), values, len(vrs))
        return status, list(values)

    def step(self, c, t, h):
        flags = [C.c_bool(True) for _ in range(3)]
        last = C.c_double(-1.0)
        status = self.lib.fmi3DoStep(c, t, h, False, *(C.byref(f) for f in flags), C.byref(last))
        return status, [f.value for f in flags], last.value


@pytest.fixture
def fmi3(tmp_path):
    return Fmi3(tmp_path)


def refused(fmi3, status, *fragments):
    assert status == ERROR, (status, fmi3.log())
    assert any(all(f in text for f in fragments) for _, text in fmi3.messages), fmi3.log()


def test_the_c_abi_steps_and_answers_in_fmi3s_terms(fmi3):
    # time (value reference 0) reads the FMU's time; a step answers no event, no early
    # return, no end, and the time it reached.
    c = fmi3.initialised()
    status, flags, last = fmi3.step(c, 0.0, 0.1)
    assert status == OK and flags == [False, False, False] and math.isclose(last, 0.1), fmi3.log()
    status, (t, y) = fmi3.get(c, [0, fmi3.vr["y"]])
    assert status == OK and math.isclose(t, 0.1) and 0.5 < y < 2.0
    fmi3.lib.fmi3FreeInstance(c)


def test_the_c_abi_refuses_with_a_reason_in_fmi3s_terms(fmi3):
    # NULL and freed instances: fmi3Error, nothing dereferenced.
    assert fmi3.get(None, [1])[0] == ERROR
    c = fmi3.initialised()
    fmi3.lib.fmi3FreeInstance(c)
    assert fmi3.get(c, [1])[0] == ERROR
    fmi3.lib.fmi3FreeInstance(c)
    # A wrong token, and event mode, are refused at instantiation.
    assert not fmi3.instantiate(token="{00000000-0000-0000-0000-000000000000}")
    assert "fmi3InstantiateCoSimulation: instantiationToken" in fmi3.log() and "does not match" in fmi3.log()
    assert not fmi3.instantiate(event_mode=True)
    assert "hasEventMode is false" in fmi3.log()
    # The wrong order, in FMI 3.0's names and states.
    c = fmi3.instantiate()
    refused(fmi3, fmi3.step(c, 0.0, 0.1)[0], "fmi3DoStep is not allowed in state Instantiated")
    fmi3.lib.fmi3FreeInstance(c)
    c = fmi3.initialised()
    assert fmi3.lib.fmi3ExitInitializationMode(c) == ERROR
    assert "illegal call sequence: fmi3ExitInitializationMode is not allowed in state StepMode" in fmi3.log(), fmi3.log()
    fmi3.lib.fmi3FreeInstance(c)
    # An unknown value reference, one of another type, NaN and Inf, nValues of an array, time set.
    c = fmi3.initialised()
    refused(fmi3, fmi3.get(c, [999])[0], "fmi3GetFloat64: unknown Float64 value reference 999")
    flag = (C.c_bool * 1)()
    refused(fmi3, fmi3.lib.fmi3GetBoolean(c, (C.c_uint32 * 1)(fmi3.vr["u"]), 1, flag, 1), "unknown Boolean value reference")
    fmi3.lib.fmi3Reset(c)
    c2 = fmi3.initialised()
    nan = (C.c_double * 1)(math.nan)
    refused(fmi3, fmi3.lib.fmi3SetFloat64(c2, (C.c_uint32 * 1)(fmi3.vr["u"]), 1, nan, 1), "fmi3SetFloat64", '"u"', "NaN")
    fmi3.lib.fmi3FreeInstance(c2)
    c2 = fmi3.initialised()
    inf = (C.c_double * 1)(math.inf)
    refused(fmi3, fmi3.lib.fmi3SetFloat64(c2, (C.c_uint32 * 1)(fmi3.vr["v"]), 1, inf, 1), "fmi3SetFloat64", '"v"', "inf")
    c3 = fmi3.initialised()
    two = (C.c_double * 2)()
    refused(fmi3, fmi3.lib.fmi3GetFloat64(c3, (C.c_uint32 * 1)(fmi3.vr["y"]), 1, two, 2), "nValues is 2, but the value references name 1 value")
    c4 = fmi3.initialised()
    refused(fmi3, fmi3.lib.fmi3SetFloat64(c4, (C.c_uint32 * 1)(0), 1, (C.c_double * 1)(1.0), 1), "time (value reference 0)", "cannot be set")
    # A huge step, and functions not provided.
    c5 = fmi3.initialised()
    refused(fmi3, fmi3.step(c5, 0.0, 1e300)[0], "fmi3DoStep: communicationStepSize", "spans more than 1000000 sample periods")
    c6 = fmi3.initialised()
    refused(fmi3, fmi3.lib.fmi3EnterStepMode(c6), "fmi3EnterStepMode", "hasEventMode is false")
    c7 = fmi3.initialised()
    refused(fmi3, fmi3.lib.fmi3GetFloat32(c7, (C.c_uint32 * 1)(1), 1, (C.c_float * 1)(), 1), "fmi3GetFloat32", "only Float64, Int32, Boolean and String")
    # A garbage state.
    c8 = fmi3.initialised()
    state = C.c_void_p()
    refused(fmi3, fmi3.lib.fmi3DeserializeFMUState(c8, b"garbage" * 10, 70, C.byref(state)), "fmi3DeserializeFMUState", "not one of ours")
    assert state.value is None
    for instance in (c, c2, c3, c4, c5, c6, c7, c8):
        fmi3.lib.fmi3FreeInstance(instance)
    assert "fmi2" not in fmi3.log(), fmi3.log()


@pytest.mark.parametrize("fmu", [f for f in TWINS if f.name != "HwBridge.fmu"], ids=lambda f: f.name)
def test_random_call_sequences_follow_fmi3s_state_machine(fmu):
    """tests/python/fmi3_random_calls.py: 20,000 random calls on each twin (HwBridge, whose
    steps keep real time, is the same code behind the same entry points), every status as
    FMI 3.0's state machine has it; each state is reached (3 seeds of 4000 calls reached
    every one on every twin)."""
    from fmi3_random_calls import run
    for seed in range(1, 5):
        run(twin(fmu), seed, 5000)
