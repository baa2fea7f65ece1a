"""The C ABI called directly through ctypes: illegal sequences and bad arguments each
return fmi2Error with a logged reason, the process survives, and FMU states round-trip.
Every probe runs twice: on the linux64 library, and on the win64 DLL under Wine through
tests/win64/fmi2_shim.c (fmi2_ctypes.Win64Library), with the same ctypes arguments."""

import ctypes as C
import json
import math
import os
import pathlib
import struct
import zipfile

import pytest

from conftest import mingw_build
from fmi2_ctypes import DISCARD, ERROR, OK, Fmu

T = 0.1


@pytest.fixture(scope="module")
def shim(tmp_path_factory):
    """tests/win64/fmi2_shim.c built with mingw-w64."""
    return mingw_build(tmp_path_factory, "fmi2_shim.c", "fmi2_shim.exe")


@pytest.fixture(autouse=True, params=["linux64", "win64"])
def platform(request, monkeypatch):
    """Which binary of each FMU the probes call (fmi2_ctypes reads FMI2_CTYPES_PLATFORM)."""
    if request.param == "win64":
        wine = request.getfixturevalue("wine")
        for name in ("WINEPREFIX", "WINEARCH", "WINEDEBUG"):
            monkeypatch.setenv(name, wine[name])
        monkeypatch.setenv("FMI2_SHIM", str(request.getfixturevalue("shim")))
    monkeypatch.setenv("FMI2_CTYPES_PLATFORM", request.param)
    return request.param


@pytest.fixture
def fmu(armax_fmu, platform):
    f = Fmu(armax_fmu)
    yield f
    f.close()


def refused(fmu, status, *fragments):
    """The call returned fmi2Error and some logged message contains every fragment."""
    assert status == ERROR, f"status {status}, log: {fmu.log_text()}"
    assert any(all(f in text for f in fragments) for _, _, text in fmu.messages), fmu.log_text()


def test_get_real_before_initialisation(fmu):
    c = fmu.instantiate()
    status, _ = fmu.get_real(c, "y")
    refused(fmu, status, "illegal call sequence", "fmi2GetReal", "Instantiated")
    fmu.lib.fmi2FreeInstance(c)


def test_do_step_at_the_wrong_time(fmu):
    c = fmu.initialised()
    refused(fmu, fmu.lib.fmi2DoStep(c, 0.5, T, 1), "currentCommunicationPoint 0.5", "FMU's time 0")
    fmu.lib.fmi2FreeInstance(c)


@pytest.mark.parametrize("h", [0.0, -0.1, math.nan, math.inf])
def test_do_step_with_a_step_that_is_not_positive(fmu, h):
    c = fmu.initialised()
    refused(fmu, fmu.lib.fmi2DoStep(c, 0.0, h, 1), "communicationStepSize", "must be positive")
    fmu.lib.fmi2FreeInstance(c)


def test_do_step_past_the_stop_time(fmu):
    c = fmu.initialised(stop=0.15)
    assert fmu.lib.fmi2DoStep(c, 0.0, T, 1) == OK
    refused(fmu, fmu.lib.fmi2DoStep(c, T, T, 1), "past the stop time 0.15")
    fmu.lib.fmi2FreeInstance(c)


def test_null_component_everywhere(fmu):
    value = C.c_double()
    vr = C.c_uint(0)
    assert fmu.lib.fmi2GetReal(None, C.byref(vr), 1, C.byref(value)) == ERROR
    assert fmu.lib.fmi2SetReal(None, C.byref(vr), 1, C.byref(value)) == ERROR
    assert fmu.lib.fmi2DoStep(None, 0.0, T, 1) == ERROR
    assert fmu.lib.fmi2EnterInitializationMode(None) == ERROR
    assert fmu.lib.fmi2Reset(None) == ERROR
    fmu.lib.fmi2FreeInstance(None)


def test_null_arrays(fmu):
    c = fmu.initialised()
    refused(fmu, fmu.lib.fmi2GetReal(c, None, 1, None), "fmi2GetReal", "vr is NULL")
    fmu.lib.fmi2FreeInstance(c)


def test_unknown_value_reference(fmu):
    c = fmu.initialised()
    refused(fmu, fmu.set_real(c, 999, 1.0), "unknown Real value reference 999")
    fmu.lib.fmi2FreeInstance(c)


def test_nan_input(fmu):
    c = fmu.initialised()
    refused(fmu, fmu.set_real(c, "u", math.nan), '"u"', "NaN")
    fmu.lib.fmi2FreeInstance(c)


@pytest.mark.parametrize("name, value", [("u", 2.5), ("u", -0.1), ("v", 2.9), ("v", 5.1)])
def test_input_out_of_range(fmu, name, value):
    c = fmu.initialised()
    refused(fmu, fmu.set_real(c, name, value), f'"{name}" = {value}', "outside its range")
    fmu.lib.fmi2FreeInstance(c)


def test_outputs_and_fixed_parameters_cannot_be_set(fmu):
    c = fmu.initialised()
    refused(fmu, fmu.set_real(c, "a1", -1.0), '"a1"', "fixed parameter")
    fmu.lib.fmi2FreeInstance(c)
    c = fmu.initialised()
    refused(fmu, fmu.set_real(c, "y", 1.0), '"y"', "calculated by the FMU")
    fmu.lib.fmi2FreeInstance(c)


def test_after_an_error_only_get_reset_and_free(fmu):
    c = fmu.initialised()
    assert fmu.set_real(c, "u", math.nan) == ERROR
    refused(fmu, fmu.lib.fmi2DoStep(c, 0.0, T, 1), "illegal call sequence", "Error")
    assert fmu.get_real(c, "y")[0] == OK
    assert fmu.lib.fmi2Reset(c) == OK
    assert fmu.lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == OK
    assert fmu.lib.fmi2EnterInitializationMode(c) == OK
    assert fmu.lib.fmi2ExitInitializationMode(c) == OK
    assert fmu.lib.fmi2DoStep(c, 0.0, T, 1) == OK
    fmu.lib.fmi2FreeInstance(c)


def test_instantiate_refusals_are_logged(fmu, tmp_path):
    assert not fmu.instantiate(guid="{00000000-0000-0000-0000-000000000000}")
    assert "does not match this FMU's" in fmu.log_text()
    assert not fmu.instantiate(kind=0)
    assert "co-simulation (1) only" in fmu.log_text()
    assert not fmu.instantiate(resources=(tmp_path / "nowhere").as_uri())
    assert "cannot read" in fmu.log_text() and "parameters.json" in fmu.log_text()
    assert not fmu.instantiate(resources="/not/a/uri")
    assert "is not a file: URI" in fmu.log_text()
    (tmp_path / "parameters.json").write_text('{"source": "x", "y_offset": 1.0, "a": [0.5]}')
    assert not fmu.instantiate(resources=tmp_path.as_uri())
    assert "not a valid parameter file" in fmu.log_text() and "b_u" in fmu.log_text()


def test_percent_encoded_resource_location(fmu, tmp_path):
    spaced = tmp_path / "a folder with spaces"
    spaced.mkdir()
    shipped = pathlib.Path(fmu.dir.name) / "resources" / "parameters.json"
    (spaced / "parameters.json").write_bytes(shipped.read_bytes())
    uri = spaced.as_uri()
    assert "%20" in uri
    c = fmu.instantiate(resources=uri)
    assert c, fmu.log_text()
    fmu.lib.fmi2FreeInstance(c)


def test_unstable_model_is_refused_naming_the_pole(fmu):
    c = fmu.instantiate()
    assert fmu.lib.fmi2EnterInitializationMode(c) == OK
    # A(z) = z^2 - 2.5 z + 1 = (z - 2)(z - 0.5): pole at 2.
    assert fmu.set_real(c, "a1", -2.5) == OK and fmu.set_real(c, "a2", 1.0) == OK
    refused(fmu, fmu.lib.fmi2ExitInitializationMode(c), "unstable", "pole 2.0000", "allow_unstable")
    fmu.lib.fmi2FreeInstance(c)
    c = fmu.initialised(reals={"a1": -2.5, "a2": 1.0}, booleans={"allow_unstable": True})
    assert fmu.lib.fmi2DoStep(c, 0.0, T, 1) == OK
    fmu.lib.fmi2FreeInstance(c)


def test_undeclared_feedthrough_is_refused(fmu):
    c = fmu.instantiate()
    assert fmu.lib.fmi2EnterInitializationMode(c) == OK
    assert fmu.set_real(c, "bu0", 0.01) == OK
    refused(fmu, fmu.lib.fmi2ExitInitializationMode(c), "bu0", "independent of u")
    fmu.lib.fmi2FreeInstance(c)


def test_unsupported_functions_log_why(fmu):
    c = fmu.initialised()
    refused(fmu, fmu.lib.fmi2EnterEventMode(c), "fmi2EnterEventMode", "co-simulation only")
    fmu.lib.fmi2FreeInstance(c)
    c = fmu.initialised()
    refused(fmu, fmu.lib.fmi2GetDirectionalDerivative(c, None, 0, None, 0, None, None), "providesDirectionalDerivative")
    fmu.lib.fmi2FreeInstance(c)


def test_status_queries_answer_truthfully(fmu):
    c = fmu.initialised()
    for k in range(3):
        assert fmu.lib.fmi2DoStep(c, k * T, T, 1) == OK
    status, time, terminated = C.c_int(-1), C.c_double(), C.c_int(-1)
    assert fmu.lib.fmi2GetStatus(c, 0, C.byref(status)) == OK and status.value == OK
    assert fmu.lib.fmi2GetRealStatus(c, 2, C.byref(time)) == OK and abs(time.value - 0.3) < 1e-12
    assert fmu.lib.fmi2GetBooleanStatus(c, 3, C.byref(terminated)) == OK and terminated.value == 0
    assert fmu.lib.fmi2GetStatus(c, 1, C.byref(status)) == DISCARD
    fmu.lib.fmi2FreeInstance(c)


def test_debug_logging_categories(fmu):
    c = fmu.instantiate()
    names = (C.c_char_p * 1)(b"logEvents")
    assert fmu.lib.fmi2SetDebugLogging(c, 1, 1, names) == OK
    assert fmu.lib.fmi2EnterInitializationMode(c) == OK
    assert fmu.lib.fmi2ExitInitializationMode(c) == OK
    assert any(cat == "logEvents" and "initialised" in text for _, cat, text in fmu.messages)
    refused(fmu, fmu.lib.fmi2SetDebugLogging(c, 1, 1, (C.c_char_p * 1)(b"logNoSuchThing")), "unknown log category")
    fmu.lib.fmi2FreeInstance(c)


def outputs_after(fmu, c, start_step, steps):
    ys = []
    for k in range(start_step, start_step + steps):
        assert fmu.set_real(c, "u", 1.0 + 0.5 * math.sin(k)) == OK
        assert fmu.lib.fmi2DoStep(c, k * T, T, 1) == OK
        ys.append(fmu.get_real(c, "y")[1])
    return ys


def test_fmu_state_round_trips_in_memory_and_serialized(fmu):
    c = fmu.initialised(booleans={"start_in_equilibrium": False})
    outputs_after(fmu, c, 0, 50)
    state = C.c_void_p()
    assert fmu.lib.fmi2GetFMUstate(c, C.byref(state)) == OK
    first = outputs_after(fmu, c, 50, 50)
    assert fmu.lib.fmi2SetFMUstate(c, state) == OK
    assert outputs_after(fmu, c, 50, 50) == first

    size = C.c_size_t()
    assert fmu.lib.fmi2SerializedFMUstateSize(c, state, C.byref(size)) == OK
    buffer = C.create_string_buffer(size.value)
    assert fmu.lib.fmi2SerializeFMUstate(c, state, buffer, size) == OK
    assert fmu.lib.fmi2FreeFMUstate(c, C.byref(state)) == OK and state.value is None

    # Another instance with the same parameters takes the state; one with other parameters
    # refuses it, naming the first that differs and both its values.
    other = fmu.initialised(booleans={"start_in_equilibrium": False})
    restored = C.c_void_p()
    assert fmu.lib.fmi2DeSerializeFMUstate(other, buffer.raw, size, C.byref(restored)) == OK
    assert fmu.lib.fmi2SetFMUstate(other, restored) == OK
    assert outputs_after(fmu, other, 50, 50) == first
    differing = fmu.initialised()
    refused(fmu, fmu.lib.fmi2SetFMUstate(differing, restored), "saved under other parameters", "start_in_equilibrium is false there and true here")
    assert fmu.lib.fmi2FreeFMUstate(other, C.byref(restored)) == OK
    for instance in (c, other, differing):
        fmu.lib.fmi2FreeInstance(instance)


def test_a_state_of_one_parameter_set_is_refused_by_an_instance_of_another(narmax_fmu):
    """A NarmaxPlant state saved under the shipped set (nine local models) restored into an
    instance that loaded paper.json (four) used to return OK, and its next step gave y = 1.1615
    instead of 1.1663: the state belongs to the parameters it was saved under."""
    fmu = Fmu(narmax_fmu)
    try:
        shipped = fmu.initialised()
        for k in range(5):
            assert fmu.lib.fmi2DoStep(shipped, k * T, T, 1) == OK
        blob = bytes(serialized(fmu, shipped))
        paper = fmu.instantiate()
        assert fmu.lib.fmi2SetupExperiment(paper, 0, 0.0, 0.0, 0, 0.0) == OK
        assert fmu.lib.fmi2EnterInitializationMode(paper) == OK
        vr = C.c_uint(fmu.vr["parameter_file"])
        assert fmu.lib.fmi2SetString(paper, C.byref(vr), 1, C.byref(C.c_char_p(b"paper.json"))) == OK
        assert fmu.set_boolean(paper, "allow_unstable", True) == OK
        assert fmu.lib.fmi2ExitInitializationMode(paper) == OK, fmu.log_text()
        restored = C.c_void_p()
        assert fmu.lib.fmi2DeSerializeFMUstate(paper, blob, len(blob), C.byref(restored)) == OK
        refused(fmu, fmu.lib.fmi2SetFMUstate(paper, restored), "saved under other parameters", "sigma_u is ")
        for instance in (shipped, paper):
            fmu.lib.fmi2FreeInstance(instance)
    finally:
        fmu.close()


def test_truncated_and_foreign_state_blobs_are_refused(fmu):
    c = fmu.initialised()
    state = C.c_void_p()
    assert fmu.lib.fmi2GetFMUstate(c, C.byref(state)) == OK
    size = C.c_size_t()
    fmu.lib.fmi2SerializedFMUstateSize(c, state, C.byref(size))
    buffer = C.create_string_buffer(size.value)
    fmu.lib.fmi2SerializeFMUstate(c, state, buffer, size)
    fmu.lib.fmi2FreeFMUstate(c, C.byref(state))

    restored = C.c_void_p()
    refused(fmu, fmu.lib.fmi2DeSerializeFMUstate(c, buffer.raw, size.value - 1, C.byref(restored)), "truncated")
    assert restored.value is None
    fmu.lib.fmi2Reset(c)
    refused(fmu, fmu.lib.fmi2DeSerializeFMUstate(c, b"garbage" * 10, 70, C.byref(restored)), "not one of ours")
    fmu.lib.fmi2FreeInstance(c)


BAD_PARAMETER_FILES = {
    # FMU: (parameter file text, fragments the logged reason must contain)
    "HeatingPlant": ('{"source": "x", "plant": {"heat_capacity": -5, "rho": 1.2, "c_p": 1005, "q_per_volt": 0.00083,'
                     ' "v_stall": 1, "g": 25, "u_loss": 0.5, "q_fan": 1, "t0": 20, "t1": 25, "tau_u": 0.3,'
                     ' "tau_v": 0.5, "tau_sensor": 2, "noise_std": 0, "seed": 1}}', ["C = -5", "must be positive"]),
    "NarmaxPlant": ('{"source": "x", "y_offset": 1.0, "sigma_u": 0.4, "models": []}', ["missing field `sigma_v`"]),
    "IdentifiedArmaxPlant": ('{"source": "x", "y_offset": 1.0, "a": [0.5], "b_u": [0.1], "b_v": [0.0], "extra": 1}',
                             ["not a valid parameter file", "extra"]),
}


@pytest.mark.parametrize("name", sorted(BAD_PARAMETER_FILES))
def test_bad_parameter_files_make_instantiate_fail_with_a_reason(name, tmp_path):
    from conftest import fmu_path
    text, fragments = BAD_PARAMETER_FILES[name]
    fmu = Fmu(fmu_path(name))
    try:
        (tmp_path / "parameters.json").write_text(text)
        assert not fmu.instantiate(resources=tmp_path.as_uri())
        assert all(f in fmu.log_text() for f in fragments), fmu.log_text()
        (tmp_path / "parameters.json").write_text("{ not json")
        assert not fmu.instantiate(resources=tmp_path.as_uri())
        assert "not a valid parameter file" in fmu.log_text(), fmu.log_text()
    finally:
        fmu.close()


def test_a_parameter_file_that_changes_the_interface_is_named_in_the_guid_refusal(narmax_fmu, tmp_path):
    fmu = Fmu(narmax_fmu)
    try:
        (tmp_path / "parameters.json").write_text('{"source": "x", "y_offset": 1.0, "sigma_u": 0.4, "sigma_v": 0.4, "models": []}')
        assert not fmu.instantiate(resources=tmp_path.as_uri())
        assert "does not match" in fmu.log_text() and "parameters.json" in fmu.log_text(), fmu.log_text()
    finally:
        fmu.close()


def fnv1a(data):
    h = 0xcbf29ce484222325
    for byte in data:
        h = ((h ^ byte) * 0x100000001b3) & 0xFFFFFFFFFFFFFFFF
    return h


def serialized(fmu, c):
    state = C.c_void_p()
    assert fmu.lib.fmi2GetFMUstate(c, C.byref(state)) == OK
    size = C.c_size_t()
    assert fmu.lib.fmi2SerializedFMUstateSize(c, state, C.byref(size)) == OK
    buffer = C.create_string_buffer(size.value)
    assert fmu.lib.fmi2SerializeFMUstate(c, state, buffer, size) == OK
    fmu.lib.fmi2FreeFMUstate(c, C.byref(state))
    return bytearray(buffer.raw)


def resealed(blob):
    """The blob with its FNV-1a checksum recomputed: a checksum is no guard against a crafted state."""
    blob[-8:] = struct.pack("<Q", fnv1a(bytes(blob[:-8])))
    return bytes(blob)


STEPPED_FMUS = ["ArmaxPlant", "HeatingPlant", "IdentifiedArmaxPlant", "PidController", "NarmaxPlant", "MultipleModelController"]


@pytest.mark.parametrize("name", STEPPED_FMUS)
def test_crafted_states_with_a_valid_checksum_are_refused_and_never_hang(name):
    # The runtime's time at payload offset 8; the sample clock's start, the first value after
    # the runtime's part equal to the start time (a start of 0.123456789 s marks it). Each
    # mutation used to be accepted, and the next fmi2DoStep never returned.
    from conftest import fmu_path
    fmu = Fmu(fmu_path(name))
    start = 0.123456789
    c = fmu.initialised(start=start)
    for k in range(5):
        assert fmu.lib.fmi2DoStep(c, start + k * T, T, 1) == OK
    blob = serialized(fmu, c)
    guid_length = struct.unpack_from("<H", blob, 10)[0]
    payload = 12 + guid_length + 8
    marker = struct.pack("<d", start)
    clock_start = blob.index(marker, payload + 24)
    time = payload + 8
    assert struct.unpack_from("<d", blob, time)[0] == pytest.approx(start + 5 * T)
    cases = [(time, v, "its time") for v in (math.nan, -math.inf, math.inf)]
    cases += [(clock_start, v, "sample clock") for v in (math.nan, -math.inf, 1e300, -1e6, start + 1000.0)]
    for offset, value, fragment in cases:
        crafted = bytearray(blob)
        struct.pack_into("<d", crafted, offset, value)
        crafted = resealed(crafted)
        restored = C.c_void_p()
        status = fmu.lib.fmi2DeSerializeFMUstate(c, crafted, len(crafted), C.byref(restored))
        if status == OK:
            status = fmu.lib.fmi2SetFMUstate(c, restored)
            fmu.lib.fmi2FreeFMUstate(c, C.byref(restored))
        refused(fmu, status, "not one this FMU can be in", fragment)
        # The instance keeps its own state and steps on at once.
        assert fmu.lib.fmi2DoStep(c, start + 5 * T, T, 1) in (OK, ERROR)
        fmu.lib.fmi2FreeInstance(c)
        c = fmu.initialised(start=start)
        for k in range(5):
            assert fmu.lib.fmi2DoStep(c, start + k * T, T, 1) == OK
    # The unmodified blob, resealed, still restores.
    restored = C.c_void_p()
    assert fmu.lib.fmi2DeSerializeFMUstate(c, resealed(bytearray(blob)), len(blob), C.byref(restored)) == OK
    assert fmu.lib.fmi2SetFMUstate(c, restored) == OK
    fmu.lib.fmi2FreeFMUstate(c, C.byref(restored))
    fmu.lib.fmi2FreeInstance(c)
    fmu.close()


@pytest.mark.parametrize("name, prefix", [("IdentifiedArmaxPlant", ""), ("NarmaxPlant", "m1_")])
@pytest.mark.parametrize("denominator", [[0.0, 0.0, 0.0], [0.0, 1e-20, 0.0]])
def test_a_fir_denominator_initialises_at_once(name, prefix, denominator):
    # A third-order denominator of zeros (a FIR model: every pole at 0, a nilpotent companion
    # matrix) used to make fmi2ExitInitializationMode run for ever; run in a child process
    # with a time bound, so that a regression fails instead of hanging the suite.
    import subprocess
    import sys
    from conftest import fmu_path
    script = (
        "import sys; sys.path.insert(0, %r)\n"
        "from fmi2_ctypes import Fmu, OK\n"
        "fmu = Fmu(%r)\n"
        "c = fmu.initialised(reals={%s})\n"
        "assert fmu.lib.fmi2DoStep(c, 0.0, 0.1, 1) == OK\n"
        "print('initialised')\n"
    ) % (str(pathlib.Path(__file__).parent), str(fmu_path(name)),
         ", ".join(f"'{prefix}a{i + 1}': {a!r}" for i, a in enumerate(denominator)))
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and "initialised" in run.stdout, run.stderr


PARAMETER_FILE_SCRIPT = """
import ctypes as C, os, sys
sys.path.insert(0, {tests!r})
from fmi2_ctypes import Fmu, OK, ERROR
fmu = Fmu({fmu!r})
for path in sys.argv[1:]:
    c = fmu.instantiate()
    assert fmu.lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == OK
    assert fmu.lib.fmi2EnterInitializationMode(c) == OK
    vr = C.c_uint(fmu.vr["parameter_file"])
    assert fmu.lib.fmi2SetString(c, C.byref(vr), 1, C.byref(C.c_char_p(path.encode()))) == OK
    status = fmu.lib.fmi2ExitInitializationMode(c)
    print(status, fmu.log_text().replace(chr(10), " | "), flush=True)
    fmu.lib.fmi2FreeInstance(c)
"""


def test_a_parameter_file_that_is_no_file_of_text_is_refused_at_once(tmp_path, platform):
    # A FIFO (opening it used to wait for a writer for ever), a device that never ends
    # (/dev/zero grew the process by 170 MB/s), a directory, a sparse file of 1 GiB and bytes
    # that are not UTF-8: each refused with its reason, in a child process under a time bound.
    # A FIFO and /dev/zero are no Windows files: the win64 DLL under Wine refuses them all
    # the same, with Wine's reason ("Invalid parameter").
    import subprocess
    import sys
    from conftest import fmu_path
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    sparse = tmp_path / "huge.json"
    with open(sparse, "wb") as f:
        f.truncate(1 << 30)
    latin = tmp_path / "latin1.json"
    latin.write_bytes(b'{"source": "caf\xe9"}')
    cases = [(fifo, "it is a named pipe (FIFO), not an ordinary file"),
             ("/dev/zero", "it is a character device, not an ordinary file"),
             (tmp_path, "it is a directory, not an ordinary file"),
             (sparse, "it has more than 16777216 bytes, the most it may have"),
             (latin, "it is not UTF-8 text (the bytes from 15 on)")]
    script = PARAMETER_FILE_SCRIPT.format(tests=str(pathlib.Path(__file__).parent), fmu=str(fmu_path("NarmaxPlant")))
    run = subprocess.run([sys.executable, "-c", script] + [str(p) for p, _ in cases], capture_output=True, text=True, timeout=60)
    lines = run.stdout.splitlines()
    assert run.returncode == 0 and len(lines) == len(cases), run.stderr
    for line, (path, reason) in zip(lines, cases):
        unix_only = platform == "win64" and path in (fifo, "/dev/zero")
        assert line.startswith(f"{ERROR} ") and str(path) in line and (reason in line or unix_only), line


def start_with_strings(fmu, strings):
    """Instantiates and initialises with String parameters; returns the component and the
    status of fmi2ExitInitializationMode."""
    c = fmu.instantiate()
    assert fmu.lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == OK
    assert fmu.lib.fmi2EnterInitializationMode(c) == OK
    for name, value in strings.items():
        vr = C.c_uint(fmu.vr[name])
        assert fmu.lib.fmi2SetString(c, C.byref(vr), 1, C.byref(C.c_char_p(value.encode()))) == OK
    return c, fmu.lib.fmi2ExitInitializationMode(c)


@pytest.mark.parametrize("name, strings, fragments", [
    ("Scenario", {"table": "0 1.3 4; 10 1.7 100"}, ["table row 2: v = 100 V is outside [0, 10] V"]),
    ("Scenario", {"table": "0 1e308 4"}, ["table row 1: r = 1000000000", "V is outside [0, 10] V"]),
    # (The win64 DLL names the path on the drive its resources are on: Z:/nonexistent/...)
    ("NarmaxPlant", {"parameter_file": "/nonexistent/\x1b[31mred\x1b[0m.json"},
     ["parameter_file ", "/nonexistent/\\u{1b}[31mred\\u{1b}[0m.json: cannot open it"]),
])
def test_values_no_plant_can_have_are_refused_and_control_characters_reach_the_log_escaped(name, strings, fragments):
    # A setpoint or fan voltage outside the card's range is refused naming the row; a value a
    # user typed with control characters (an ANSI colour here) reaches the log escaped.
    from conftest import fmu_path
    fmu = Fmu(fmu_path(name))
    c, status = start_with_strings(fmu, strings)
    assert status == ERROR
    assert all(f in fmu.log_text() for f in fragments), fmu.log_text()
    assert "\x1b" not in fmu.log_text()
    fmu.lib.fmi2FreeInstance(c)
    fmu.close()


def test_a_string_that_is_not_utf8_is_refused_naming_the_parameter(narmax_fmu, tmp_path):
    # b"caf\xe9.json" is Latin-1 for "café.json"; read lossily it used to become "caf\ufffd.json",
    # another file. 0xe9 opens a three-byte UTF-8 sequence that "." does not continue, so the
    # text is valid up to the offset of that byte, 3 after the folder.
    fmu = Fmu(narmax_fmu)
    c = fmu.instantiate(logging=True)
    assert fmu.lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == OK
    assert fmu.lib.fmi2EnterInitializationMode(c) == OK
    name = str(tmp_path).encode() + b"/caf\xe9.json"
    vr = C.c_uint(fmu.vr["parameter_file"])
    assert fmu.lib.fmi2SetString(c, C.byref(vr), 1, C.byref(C.c_char_p(name))) == ERROR
    offset = len(str(tmp_path).encode()) + 4
    assert f"fmi2SetString: the value of parameter_file is not UTF-8 text (byte 0xe9 at offset {offset}); it is refused rather than read as other text" in fmu.log_text(), fmu.log_text()
    fmu.lib.fmi2FreeInstance(c)
    fmu.close()


def test_a_scheduling_delay_past_every_integer_is_named_as_the_file_gives_it(narmax_fmu, tmp_path):
    # 2^64 - 1 in the file was reported as 2147483647, the Integer it was clamped to.
    with zipfile.ZipFile(narmax_fmu) as archive:
        params = json.loads(archive.read("resources/parameters.json"))
    params["scheduling_delay_u"] = 2**64 - 1
    preset = tmp_path / "delays.json"
    preset.write_text(json.dumps(params))
    fmu = Fmu(narmax_fmu)
    c, status = start_with_strings(fmu, {"parameter_file": str(preset)})
    assert status == ERROR
    assert "scheduling_delay_u = 18446744073709551615: a scheduling delay is a whole number of samples from 0 to 100" in fmu.log_text(), fmu.log_text()
    fmu.lib.fmi2FreeInstance(c)
    fmu.close()
