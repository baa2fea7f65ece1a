"""HwBridge.fmu from outside: fmpy validates it (fmuCheck, fmusim and OMSimulator run it in
test_judges.py, as every FMU); the C-ABI probes the other FMUs face give errors here too;
every safety path leaves the D/A at code 0 with nothing written after it (read from the
emulator's trace file); every backend's refusal
names the backend, the device and the reason; one card per process and per machine; the
emulated card gives the heating plant's numbers within the A/D quantisation; and the
closed loop in real time (fmpy, factor 10) tracks the setpoint as the loop with
HeatingPlant.fmu does, with wall time = simulated time / factor."""

import ctypes as C
import json
import os
import pathlib
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from conftest import DIST, ROOT
from emulator_process import Card, complete_rows
from fmi2_ctypes import DISCARD, ERROR, OK, WARNING, Fmu

sys.path.insert(0, str(ROOT / "examples"))
import closed_loop  # noqa: E402
import real_time_loop  # noqa: E402

# HwBridge keeps real time (conftest).
pytestmark = pytest.mark.wall_clock
T = 0.1
# One LSB of the sensor channel's 0..10 V range.
LSB = 10.0 / 4095


@pytest.fixture
def fmu(hw_bridge_fmu):
    """The FMU loaded afresh (its own copy of the library, so its one-instance flag is fresh)."""
    loaded = Fmu(hw_bridge_fmu)
    yield loaded
    loaded.close()


@pytest.fixture(params=["emulated", "socket"])
def card(request, tmp_path):
    """A card for the safety tests, as a function of its fault and the emulator's options:
    (HwBridge's string parameters, the trace file). `emulated`: the emulator inside the FMU,
    its trace_file. `socket`: hw-rig-emulator in a process of its own, its trace, and the
    FMU's guardian beside this test."""
    served = []

    def open_card(fault="none", *options):
        if request.param == "emulated":
            trace = tmp_path / "trace.csv"
            return {"trace_file": trace, "emulator_fault": fault}, trace
        served.append(Card(tmp_path, "--fault", fault, *options))
        return {"backend": "socket", "device": served[-1].device}, served[-1].trace

    open_card.backend = request.param
    yield open_card
    for process in served:
        process.close()


def start(fmu, reals=None, integers=None, booleans=None, strings=None):
    """Instantiates, sets the parameters, and returns (component, status of exitInitializationMode)."""
    c = fmu.instantiate(logging=True)
    assert c, fmu.log_text()
    assert fmu.lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == OK
    assert fmu.lib.fmi2EnterInitializationMode(c) == OK
    booleans = {"real_time": False, **(booleans or {})}
    for name, value in (reals or {}).items():
        assert fmu.set_real(c, name, value) == OK, fmu.log_text()
    for name, value in booleans.items():
        assert fmu.set_boolean(c, name, value) == OK, fmu.log_text()
    for name, value in (integers or {}).items():
        assert fmu.lib.fmi2SetInteger(c, C.byref(C.c_uint(fmu.vr[name])), 1, C.byref(C.c_int(value))) == OK, fmu.log_text()
    for name, value in (strings or {}).items():
        assert fmu.lib.fmi2SetString(c, C.byref(C.c_uint(fmu.vr[name])), 1, C.byref(C.c_char_p(str(value).encode()))) == OK
    return c, fmu.lib.fmi2ExitInitializationMode(c)


def get_integer(fmu, c, name):
    value = C.c_int()
    assert fmu.lib.fmi2GetInteger(c, C.byref(C.c_uint(fmu.vr[name])), 1, C.byref(value)) == OK
    return value.value


def get_boolean(fmu, c, name):
    value = C.c_int()
    assert fmu.lib.fmi2GetBoolean(c, C.byref(C.c_uint(fmu.vr[name])), 1, C.byref(value)) == OK
    return bool(value.value)


def writes(trace_file):
    """The (offset, byte) of every write in the emulator's trace file."""
    return [(int(row["offset"]), int(row["value"])) for row in complete_rows(trace_file) if row["direction"] == "W"]


def assert_left_safe(trace_file):
    """The last two writes set D/A 0 (low byte at 0x04, high byte at 0x05) to code 0, and
    nothing is written after them. On a real card the FMU and its guardian may both write
    the 0 at once, so their bytes may interleave ((4, 0), (4, 0), (5, 0), (5, 0)): the last
    byte each register got is 0 all the same."""
    w = writes(trace_file)
    assert set(w[-2:]) <= {(0x04, 0), (0x05, 0)} and w[-1] == (0x05, 0), w[-12:]
    assert [v for o, v in w if o == 0x04][-1] == 0, w[-12:]


def run_steps(fmu, c, n, first=0):
    for k in range(first, first + n):
        status = fmu.lib.fmi2DoStep(c, k * T, T, 1)
        if status != OK:
            return status, k
    return OK, first + n


# ---- outside judges ------------------------------------------------------------------------

def test_fmpy_validates_it(hw_bridge_fmu):
    assert validate_fmu(str(hw_bridge_fmu)) == []


# ---- the C-ABI probes ----------------------------------------------------------------------

def test_null_component_and_null_arrays_are_errors(fmu):
    lib = fmu.lib
    value = C.c_double()
    assert lib.fmi2DoStep(None, 0.0, T, 1) == ERROR
    assert lib.fmi2Terminate(None) == ERROR
    assert lib.fmi2GetReal(None, C.byref(C.c_uint(0)), 1, C.byref(value)) == ERROR
    lib.fmi2FreeInstance(None)
    c, status = start(fmu)
    assert status == OK
    assert lib.fmi2GetReal(c, None, 1, C.byref(value)) == ERROR
    lib.fmi2FreeInstance(c)


def test_wrong_order_unknown_references_nan_and_garbage_state_are_errors(fmu, tmp_path):
    lib = fmu.lib
    c = fmu.instantiate()
    status, _ = fmu.get_real(c, "y")
    assert status == ERROR and "illegal call sequence" in fmu.log_text()
    lib.fmi2FreeInstance(c)
    trace = tmp_path / "trace.csv"
    c, status = start(fmu, reals={"u": 1.5}, strings={"trace_file": trace})
    assert status == OK
    assert run_steps(fmu, c, 3) == (OK, 3)
    assert get_boolean(fmu, c, "heater_on")
    value = C.c_double()
    assert lib.fmi2GetReal(c, C.byref(C.c_uint(999)), 1, C.byref(value)) == ERROR
    assert "unknown Real value reference 999" in fmu.log_text()
    assert_left_safe(trace)
    lib.fmi2FreeInstance(c)
    # The trace of the first run is kept: this one replaces it only as asked.
    c, status = start(fmu, reals={"u": 1.5}, strings={"trace_file": trace})
    assert status == ERROR and f"cannot create trace_file {trace}: it exists already, and it is kept" in fmu.log_text()
    lib.fmi2FreeInstance(c)
    c, status = start(fmu, reals={"u": 1.5}, booleans={"trace_overwrite": True}, strings={"trace_file": trace})
    assert run_steps(fmu, c, 2) == (OK, 2)
    assert fmu.set_real(c, "u", float("nan")) == ERROR
    assert 'variable "u" = NaN is not a finite number' in fmu.log_text()
    assert_left_safe(trace)
    garbage = (C.c_char * 64)(*b"\x07" * 64)
    state = C.c_void_p()
    assert lib.fmi2DeSerializeFMUstate(c, garbage, 64, C.byref(state)) == ERROR
    lib.fmi2FreeInstance(c)


@pytest.mark.parametrize("ending", ["error", "terminate"])
def test_heater_on_reads_false_once_the_heater_is_off(fmu, ending):
    c, status = start(fmu, reals={"u": 1.5})
    assert run_steps(fmu, c, 3) == (OK, 3)
    assert get_boolean(fmu, c, "heater_on")
    if ending == "error":
        assert fmu.set_real(c, "u", float("nan")) == ERROR
    else:
        assert fmu.lib.fmi2Terminate(c) == OK
    try:
        assert not get_boolean(fmu, c, "heater_on")
    finally:
        fmu.lib.fmi2FreeInstance(c)


def test_an_fmu_state_returns_the_emulated_rig_to_where_it_was(fmu):
    lib = fmu.lib
    c, status = start(fmu, reals={"u": 0.5})
    assert status == OK
    assert fmu.set_real(c, "u", 1.8) == OK
    assert run_steps(fmu, c, 20) == (OK, 20)
    state = C.c_void_p()
    assert lib.fmi2GetFMUstate(c, C.byref(state)) == OK
    ys = []
    for attempt in range(2):
        assert run_steps(fmu, c, 30, first=20) == (OK, 50)
        ys.append(fmu.get_real(c, "y")[1])
        assert lib.fmi2SetFMUstate(c, state) == OK, fmu.log_text()
    # The tube warmed in between (u = 1.8 V from rest at 0.5 V), and the second run repeats the first.
    assert ys[0] == ys[1] and ys[0] > fmu.get_real(c, "y")[1]
    assert lib.fmi2FreeFMUstate(c, C.byref(state)) == OK
    lib.fmi2FreeInstance(c)


def test_only_one_instance_per_process(fmu):
    first = fmu.instantiate()
    assert first
    assert not fmu.instantiate()
    assert "HwBridge allows only one instance per process, and one exists" in fmu.log_text()
    fmu.lib.fmi2FreeInstance(first)
    second = fmu.instantiate()
    assert second
    fmu.lib.fmi2FreeInstance(second)


# ---- safety paths on the trace -------------------------------------------------------------

def threads():
    """The Linux thread ids of this process."""
    return {int(t.name) for t in pathlib.Path("/proc/self/task").iterdir()}


def threads_ended(before):
    """Whether every thread started since `before` is gone. A joined thread can stay listed in
    /proc/self/task for a moment after the join returns (the kernel wakes the joiner before it
    reaps the task), so this looks again for up to 0.5 s."""
    for _ in range(50):
        if not threads() - before:
            return True
        time.sleep(0.01)
    return False


def test_reads_after_writes_in_initialisation_mode_keep_the_card_open(fmu):
    # The runtime initialises the model again on each read in initialisation mode after a
    # write (as OMSimulator's initial solve does). With the same parameters the card stays
    # open: the same watchdog thread, the one thread the card's opening started, seen by
    # the kernel's thread id. A changed parameter opens it again, with a new one.
    c = fmu.instantiate(logging=True)
    assert fmu.lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == OK
    assert fmu.lib.fmi2EnterInitializationMode(c) == OK
    assert fmu.set_boolean(c, "real_time", False) == OK
    before = threads()
    assert fmu.get_real(c, "y")[0] == OK
    watchdog = threads() - before
    assert len(watchdog) == 1, watchdog
    for u in (0.5, 1.0, 1.5):
        assert fmu.set_real(c, "u", u) == OK
        assert fmu.get_real(c, "y")[0] == OK
        assert threads() - before == watchdog
    assert fmu.set_real(c, "sensor_max", 7.0) == OK
    assert fmu.get_real(c, "y")[0] == OK
    reopened = threads() - before
    assert len(reopened) == 1 and reopened != watchdog, (watchdog, reopened)
    assert fmu.lib.fmi2ExitInitializationMode(c) == OK, fmu.log_text()
    assert threads() - before == reopened
    assert run_steps(fmu, c, 3) == (OK, 3)
    fmu.lib.fmi2FreeInstance(c)
    assert threads_ended(before)


def test_a_state_restored_into_initialisation_mode_after_steps_opens_the_card_again(fmu):
    # A state taken in initialisation mode, restored after 50 steps at u = 2 V: the card
    # the steps warmed, with its armed watchdog, is not kept. The next read opens it again
    # (a new watchdog thread), with the heater off and the rig back at its first reading.
    lib = fmu.lib
    c = fmu.instantiate(logging=True)
    assert lib.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0) == OK
    assert lib.fmi2EnterInitializationMode(c) == OK
    assert fmu.set_boolean(c, "real_time", False) == OK
    before = threads()
    status, y_first = fmu.get_real(c, "y")
    assert status == OK
    opened = threads() - before
    state = C.c_void_p()
    assert lib.fmi2GetFMUstate(c, C.byref(state)) == OK, fmu.log_text()
    assert lib.fmi2ExitInitializationMode(c) == OK
    assert fmu.set_real(c, "u", 2.0) == OK
    assert run_steps(fmu, c, 50) == (OK, 50)
    assert get_boolean(fmu, c, "heater_on") and fmu.get_real(c, "y")[1] > y_first
    assert lib.fmi2SetFMUstate(c, state) == OK, fmu.log_text()
    # Safe at once, before any read: the heater off and the watchdog thread gone.
    assert threads_ended(before)
    assert fmu.get_real(c, "y") == (OK, y_first)
    reopened = threads() - before
    assert len(reopened) == 1 and reopened != opened, (opened, reopened)
    assert not get_boolean(fmu, c, "heater_on")
    assert lib.fmi2ExitInitializationMode(c) == OK, fmu.log_text()
    assert run_steps(fmu, c, 3) == (OK, 3), fmu.log_text()
    assert lib.fmi2FreeFMUstate(c, C.byref(state)) == OK
    lib.fmi2FreeInstance(c)


@pytest.mark.parametrize("ending", ["terminate", "free", "reset"])
def test_terminate_free_and_reset_leave_the_heater_off(fmu, card, ending):
    strings, trace = card()
    c, status = start(fmu, reals={"u": 2.0}, strings=strings)
    assert status == OK
    assert run_steps(fmu, c, 5) == (OK, 5)
    assert get_boolean(fmu, c, "heater_on")
    # 2 V of 5: code 2 / 5 * 4095 = 1638 = 0x666, low nibble in bits 7..4 of 0x04, the rest in 0x05.
    assert [w for w in writes(trace) if w[0] in (0x04, 0x05)][-2:] == [(0x04, 0x60), (0x05, 0x66)]
    if ending == "terminate":
        assert fmu.lib.fmi2Terminate(c) == OK
    elif ending == "reset":
        assert fmu.lib.fmi2Reset(c) == OK
    else:
        fmu.lib.fmi2FreeInstance(c)
    assert_left_safe(trace)
    if ending != "free":
        fmu.lib.fmi2FreeInstance(c)
        assert_left_safe(trace)


def test_the_overrun_limit_turns_the_heater_off_with_the_reason(fmu, card):
    strings, trace = card()
    c, status = start(fmu, reals={"u": 1.5, "real_time_factor": 10.0, "max_lateness": 0.015},
                      integers={"overrun_limit": 1}, booleans={"real_time": True}, strings=strings)
    assert status == OK
    statuses = []
    for k in range(3):
        statuses.append(fmu.lib.fmi2DoStep(c, k * T, T, 1))
        time.sleep(0.04)  # a master that stalls 40 ms per 10 ms sample
    assert statuses == [OK, OK, DISCARD], fmu.log_text()
    assert "2 overruns (samples more than max_lateness = 0.015 s late) exceed overrun_limit = 1" in fmu.log_text()
    assert get_integer(fmu, c, "overruns") == 2
    terminated = C.c_int()
    assert fmu.lib.fmi2GetBooleanStatus(c, 3, C.byref(terminated)) == OK and terminated.value
    assert_left_safe(trace)
    fmu.lib.fmi2FreeInstance(c)
    assert_left_safe(trace)


def test_over_temperature_turns_the_heater_off(fmu, card):
    # The emulator in a process of its own keeps the wall clock whatever the master does:
    # at 3 times that, the stuck triac (12.5 K/s at first, G u^2 / C = 25 * 5^2 / 50) takes the
    # sensor past 40 degC about a second after the start, well after the initialisation's
    # reading, while the master steps as fast as it can.
    strings, trace = card("overheating", "--factor", "3")
    c, status = start(fmu, reals={"over_temperature": 40.0}, strings=strings)
    assert status == OK, fmu.log_text()
    status, k = run_steps(fmu, c, 100_000)
    assert status == DISCARD
    assert "over-temperature: T = " in fmu.log_text() and "exceeds over_temperature = 40 degC" in fmu.log_text()
    assert fmu.get_real(c, "T")[1] > 40.0
    assert_left_safe(trace)
    fmu.lib.fmi2FreeInstance(c)


@pytest.mark.parametrize("fault, message", [
    ("sensor_unplugged", "implausible sensor reading y = 10 V on A/D channel 0"),
    ("stuck_bit", "implausible sensor reading y = "),
    ("int_stuck_low", "A/D channel 0: INT (bit 4 of the status register, base + 0x08) was not set within"),
    ("wrong_channel", "A/D channel 0: the A/D low register (base + 0x00) names channel 1 in bits 3..0"),
])
def test_every_fault_gives_its_named_error_and_the_safe_state(fmu, card, fault, message):
    strings, trace = card(fault)
    c, status = start(fmu, strings=strings)
    assert status == ERROR
    assert message in fmu.log_text()
    assert_left_safe(trace)
    fmu.lib.fmi2FreeInstance(c)
    assert_left_safe(trace)


def test_the_watchdog_turns_the_heater_off_when_the_master_stops_calling(fmu, card):
    strings, trace = card()
    c, status = start(fmu, reals={"u": 1.5, "watchdog_timeout": 0.1}, strings=strings)
    assert status == OK
    assert run_steps(fmu, c, 5) == (OK, 5)
    assert writes(trace)[-2:] != [(0x04, 0), (0x05, 0)]
    time.sleep(0.4)  # the master is away
    assert_left_safe(trace)
    assert fmu.lib.fmi2DoStep(c, 5 * T, T, 1) == DISCARD
    # On a real card the guardian watches too, from its process, with the same timeout:
    # whichever sees the silence first turns the heater off, and the other stands down.
    assert ("watchdog: no fmi2DoStep within 0.1 s of the last one" in fmu.log_text()
            or card.backend == "socket" and "the guardian took over: heater off" in fmu.log_text()), fmu.log_text()
    assert_left_safe(trace)
    fmu.lib.fmi2FreeInstance(c)


# ---- backends and the lock on the device node -----------------------------------------------------------------

def test_a_rig_file_that_names_no_parameter_or_a_bad_value_is_refused(fmu, tmp_path):
    rig = tmp_path / "rig.json"
    for text, reason in [('{"heat_capacity": 75}', '"heat_capacity" is not a parameter of the heating plant (they are C, rho, c_p,'),
                         ('{"C": 0}', "C = 0"),
                         ('{"C": "big"}', "is not an object of parameter names and numbers: invalid type: string"),
                         ("[75]", "is not an object of parameter names and numbers")]:
        rig.write_text(text)
        c, status = start(fmu, strings={"rig_file": rig})
        assert status == ERROR and f"the rig file {rig}" in fmu.log_text() and reason in fmu.log_text(), fmu.log_text()
        fmu.lib.fmi2FreeInstance(c)
        fmu.messages.clear()


def test_each_backend_that_cannot_open_says_which_device_and_why(fmu):
    cases = [
        ({"backend": "port", "device": "/nonexistent/port"}, "backend port: cannot open /nonexistent/port: no such file (ENOENT)"),
        ({"backend": "comedi", "comedi_library": "/nonexistent/libcomedi.so.0"},
         "backend comedi: cannot open /dev/comedi0: cannot load /nonexistent/libcomedi.so.0: "),
        ({"backend": "usb"}, 'backend "usb" is not one of emulated, port, comedi, socket'),
        # dlopen("") would be the host program itself.
        ({"backend": "comedi", "comedi_library": ""}, "comedi_library is empty: name the library, libcomedi.so.0 by default"),
    ]
    for strings, message in cases:
        c, status = start(fmu, strings=strings)
        assert status == ERROR and message in fmu.log_text(), (strings, fmu.log_text())
        fmu.lib.fmi2FreeInstance(c)


def test_the_models_warnings_reach_the_masters_logger(fmu, tmp_path):
    # The port backend opens an ordinary file as its device (allowed for tests only). A real
    # rig's fan is set by hand, so a fan_setting the master moves from its start (4 V) means
    # nothing, which the master hears as an fmi2Warning, whatever the card then answers; a
    # master that leaves it hears nothing.
    device = tmp_path / "port"
    device.write_bytes(bytes(0x400))
    ignored = lambda: [m for s, _, m in fmu.messages if s == WARNING and "fan_setting" in m and "is ignored" in m]
    for reals, expected in (({}, []), ({"fan_setting": 3.5}, ["the input fan_setting = 3.5 is ignored by the port backend"])):
        fmu.messages.clear()
        c, _ = start(fmu, reals=reals, strings={"backend": "port", "device": str(device)}, booleans={"device_may_be_file": True})
        assert [m.split(":")[0] for m in ignored()] == expected, fmu.messages
        fmu.lib.fmi2FreeInstance(c)


def test_a_fan_setting_moved_while_a_real_card_runs_is_said_to_be_ignored_once(fmu, tmp_path):
    # A card served by hw-rig-emulator: stepping with fan_setting at its start says nothing;
    # moved twice, it is said once, naming the value and the fan's channel.
    card = Card(tmp_path)
    try:
        c, status = start(fmu, strings={"backend": "socket", "device": card.device})
        assert status == OK, fmu.log_text()
        assert run_steps(fmu, c, 5) == (OK, 5)
        for k, volts in ((5, 3.5), (10, 4.5)):
            assert fmu.set_real(c, "fan_setting", volts) == OK
            assert run_steps(fmu, c, 5, first=k) == (OK, k + 5)
        said = [m for s, _, m in fmu.messages if s == WARNING and "fan_setting" in m]
        assert said == ["the input fan_setting = 3.5 is ignored by the socket backend: the rig's fan is set by hand and read on A/D channel 1"], fmu.messages
        fmu.lib.fmi2FreeInstance(c)
    finally:
        card.close()


def test_an_ordinary_file_is_no_card_and_is_left_as_it_was(fmu, tmp_path):
    # A user's file named as the port device: refused before any byte is written, saying what it is.
    thesis = tmp_path / "thesis.tex"
    thesis.write_bytes(b"\\documentclass{article}" * 100)
    before = thesis.read_bytes()
    c, status = start(fmu, strings={"backend": "port", "device": str(thesis)})
    assert status == ERROR
    assert f"backend port: cannot open {thesis}: {thesis} is an ordinary file, not the character device of a card" in fmu.log_text()
    assert thesis.read_bytes() == before
    fmu.lib.fmi2FreeInstance(c)


def test_comedi_without_a_device_says_so(fmu):
    if not any(pathlib.Path(d, "libcomedi.so.0").exists() for d in ["/usr/lib", "/usr/lib/x86_64-linux-gnu", "/usr/local/lib"]):
        assert os.environ.get("CI") != "true", "libcomedi.so.0 is missing: apt-get install libcomedi0"
        pytest.skip("libcomedi.so.0 is missing: apt-get install libcomedi0")
    c, status = start(fmu, strings={"backend": "comedi", "device": "/nonexistent/comedi0"})
    assert status == ERROR
    assert "backend comedi: cannot open /nonexistent/comedi0: No such file or directory" in fmu.log_text()
    fmu.lib.fmi2FreeInstance(c)


def test_a_second_process_on_the_same_card_is_refused_naming_the_holder(fmu, tmp_path):
    # The lock is the device node's own: another process holding flock on it keeps the card.
    device = tmp_path / "port"
    device.write_bytes(b"")
    holder = subprocess.Popen([sys.executable, "-c", (
        "import fcntl, time\n"
        f"f = open({str(device)!r}, 'rb')\n"
        "fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)\n"
        "print('locked', flush=True)\n"
        "time.sleep(30)\n")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        c, status = start(fmu, strings={"backend": "port", "device": device}, booleans={"device_may_be_file": True})
        assert status == ERROR
        assert f"backend port: cannot open {device}: the card is in use: {device} is locked by process {holder.pid}" in fmu.log_text()
        fmu.lib.fmi2FreeInstance(c)
    finally:
        holder.kill()
        holder.wait()


@pytest.mark.alone
def test_a_root_master_writes_nothing_through_a_planted_symlink(fmu, tmp_path):
    # The attack of issue 27: an unprivileged user plants symbolic links in /tmp at the lock
    # paths the bridge once used, pointing at a root-owned victim; a master then opens a real
    # backend. Nothing is created in /tmp, and the victim keeps its bytes.
    victim = tmp_path / "precious"
    victim.write_bytes(b"precious data\n")
    device = tmp_path / "port"
    device.write_bytes(bytes(0x400))
    planted = [pathlib.Path("/tmp") / f"hw_bridge-port-{str(device).replace('/', '_')}-0x300.lock",
               pathlib.Path("/tmp") / "hw_bridge-port-_dev_port-0x300.lock"]
    nobody = os.geteuid() == 0 and shutil.which("runuser")
    for link in planted:
        link.unlink(missing_ok=True)
        command = ["ln", "-s", str(victim), str(link)]
        subprocess.run((["runuser", "-u", "nobody", "--"] + command) if nobody else command, check=True)
    before = set(pathlib.Path("/tmp").iterdir())
    try:
        # (Only the ordinary file is opened: a test never touches the real /dev/port.)
        c, _ = start(fmu, strings={"backend": "port", "device": str(device)}, booleans={"device_may_be_file": True})
        fmu.lib.fmi2FreeInstance(c)
        assert victim.read_bytes() == b"precious data\n"
        assert set(pathlib.Path("/tmp").iterdir()) == before
    finally:
        for link in planted:
            link.unlink(missing_ok=True)


# ---- the emulated rig is the heating plant -------------------------------------------------

# Issue 20's rig: another heat capacity, heater, loss, a 3 s sensor and a 0.6 s delay.
OTHER_RIG = {"C": 75.0, "G": 19.0, "U": 0.8, "tau_sensor": 3.0, "tau_u": 0.6}


@pytest.mark.parametrize("rig", [None, OTHER_RIG], ids=["shipped", "other rig"])
def test_the_emulated_card_gives_the_heating_plants_numbers_within_the_quantisation(hw_bridge_fmu, heating_fmu, tmp_path, rig):
    # The other rig through HwBridge's rig_file, and HeatingPlant.fmu with the same
    # parameters set by name: the same numbers, within half an LSB.
    bridge_start, plant_start = {"real_time": False}, {}
    if rig:
        rig_file = tmp_path / "rig.json"
        rig_file.write_text(json.dumps(rig))
        bridge_start["rig_file"], plant_start = str(rig_file), dict(rig)
    rng = np.random.default_rng(7)
    steps = 1500
    u = np.repeat(rng.uniform(0.2, 2.0, steps // 50), 50)
    v = np.repeat(rng.uniform(3.0, 5.0, steps // 100), 100)
    # The D/A holds u as the code nearest u / 5 * 4095; the plant is fed that voltage.
    u_da = np.round(u / 5 * 4095) * 5 / 4095
    t = np.arange(steps) * T
    signals = lambda names, *columns: np.array(list(zip(t, *columns)), dtype=[("time", float)] + [(n, float) for n in names])
    bridge = simulate_fmu(str(hw_bridge_fmu), stop_time=(steps - 1) * T, output_interval=T, start_values=bridge_start,
                          input=signals(["u", "fan_setting"], u, v), output=["y", "v"])
    plant = simulate_fmu(str(heating_fmu), stop_time=(steps - 1) * T, output_interval=T, start_values=plant_start,
                         input=signals(["u", "v"], u_da, v), output=["y"])
    difference = np.abs(bridge["y"] - plant["y"])
    assert difference.max() <= 0.5 * LSB + 1e-12, difference.max()
    assert difference.max() > 0  # the A/D does quantise
    assert np.max(np.abs(bridge["v"][1:] - v[:-1])) <= 0.5 * LSB + 1e-12


# ---- the loop in real time -----------------------------------------------------------------

def test_the_real_time_loop_tracks_like_the_heating_plant_loop_and_keeps_time():
    factor, steps = 10.0, 600  # 60 s of Fig. 10 (the first step and the first fan pulse) in 6 s
    # Overruns are not what this test is about: a loaded machine must not end the run.
    columns, wall = real_time_loop.run(DIST, factor, steps, bridge_parameters={"max_lateness": 1.0})
    stats = real_time_loop.pacing(columns, wall, factor)
    assert abs(wall - steps * T / factor) / (steps * T / factor) < 0.03, stats
    scenario = closed_loop.SCENARIOS["fig10"]
    r = np.array([closed_loop.setpoint(scenario, k) for k in range(steps)])
    v = np.array([closed_loop.fan(scenario, k) for k in range(steps)])
    reference = closed_loop.run_signals(DIST, "MultipleModelController", r, v, closed_loop.U_START, closed_loop.FAN_NOMINAL)
    y, y_reference = columns[:, real_time_loop.COLUMNS.index("y")], reference[:, 3]
    # The bridge quantises y and u (12 bits) and measures v one sample late at the pulse edge.
    assert np.max(np.abs(y - y_reference)) < 4 * LSB, np.max(np.abs(y - y_reference))
    iae, iae_reference = np.sum(np.abs(r - y)) * T, np.sum(np.abs(r - y_reference)) * T
    assert abs(iae - iae_reference) < 0.02 * iae_reference, (iae, iae_reference)


# The Rust real-time example refuses root unless told; the suite may run as root (CI does).
ROOT_ALLOWED = ["--allow-root"] if os.geteuid() == 0 else []


@pytest.mark.skipif(os.geteuid() != 0, reason="only root is refused")
def test_the_rust_real_time_example_refuses_root_unless_told(tmp_path):
    result = subprocess.run(["cargo", "run", "--release", "--quiet", "-p", "real-time-loop", "--", "--dist", str(DIST), "--out", str(tmp_path),
                             "--stop-time", "1"], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 1, result.stdout + result.stderr
    assert "refusing to run as root" in result.stderr and "--allow-root" in result.stderr, result.stderr
    assert not (tmp_path / "loop.csv").exists()


@pytest.mark.parametrize("controller", sorted(real_time_loop.CONTROLLERS))
def test_fmpy_and_the_rust_master_close_the_same_loop(tmp_path, controller):
    """The emulated rig advances by simulated time, so the two masters' loops agree exactly
    whatever the wall clock did (3 s of wall clock each at factor 10), under either controller."""
    factor, stop = 10.0, 30.0
    subprocess.run(["cargo", "run", "--release", "--quiet", "-p", "real-time-loop", "--", "--dist", str(DIST), "--out", str(tmp_path),
                    "--controller", controller, "--real-time-factor", str(factor), "--stop-time", str(stop), "--max-lateness", "1",
                    *ROOT_ALLOWED], cwd=ROOT, check=True)
    rust = np.loadtxt(tmp_path / "loop.csv", delimiter=",", skiprows=1)
    columns, _ = real_time_loop.run(DIST, factor, int(stop / T), bridge_parameters={"max_lateness": 1.0}, controller_name=controller)
    assert rust.shape[0] == columns.shape[0] == 300
    # Columns t, r, fan_setting, v, y, u and the watched outputs in both, then the lateness
    # (wall clock); the Rust CSV writes t with one decimal.
    last = 6 + len(real_time_loop.CONTROLLERS[controller][0])
    np.testing.assert_allclose(rust[:, 1:last], columns[:, 1:last], rtol=0, atol=1e-12)


# ---- the trace file: only where asked, never lost silently ---------------------------------

def test_a_trace_file_follows_no_link_replaces_nothing_and_refuses_devices(fmu, tmp_path):
    thesis = tmp_path / "thesis.tex"
    thesis.write_text("precious")
    link = tmp_path / "trace.csv"
    link.symlink_to(thesis)
    cases = [(thesis, f"cannot create trace_file {thesis}: it exists already, and it is kept"),
             (link, f"cannot create trace_file {link}: it is a symbolic link, not an ordinary file"),
             ("/dev/full", "cannot create trace_file /dev/full: it is a character device, not an ordinary file")]
    for path, message in cases:
        for overwrite in (False, True):
            if overwrite and path == thesis:
                continue
            c, status = start(fmu, booleans={"trace_overwrite": overwrite}, strings={"trace_file": path})
            assert status == ERROR and message in fmu.log_text(), (path, fmu.log_text())
            fmu.lib.fmi2FreeInstance(c)
    assert thesis.read_text() == "precious"
    # Asked, an ordinary file is replaced by the trace.
    c, status = start(fmu, booleans={"trace_overwrite": True}, strings={"trace_file": thesis})
    assert status == OK and run_steps(fmu, c, 2) == (OK, 2)
    fmu.lib.fmi2FreeInstance(c)
    assert thesis.read_text().startswith("time,sample,direction,offset,value")


def test_a_trace_that_cannot_be_written_fails_the_step_and_leaves_the_heater_off(hw_bridge_fmu, tmp_path):
    # A file size limit (RLIMIT_FSIZE, SIGXFSZ ignored) makes the trace's writes fail after
    # 4 kB, as a full disk would; the step that meets it is an error, and the heater goes off.
    import subprocess
    trace = tmp_path / "trace.csv"
    script = (
        "import ctypes as C, resource, signal, sys\n"
        f"sys.path.insert(0, {str(pathlib.Path(__file__).parent)!r})\n"
        "from test_hw_bridge import get_boolean, start, run_steps\n"
        "from fmi2_ctypes import Fmu\n"
        f"fmu = Fmu({str(hw_bridge_fmu)!r})\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))\n"
        f"c, status = start(fmu, reals={{'u': 1.5}}, strings={{'trace_file': {str(trace)!r}}})\n"
        "print(status, run_steps(fmu, c, 100), flush=True)\n"
        "print(fmu.log_text().replace(chr(10), ' | '))\n"
        "print(get_boolean(fmu, c, 'heater_on'))\n")
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    status_line, log, heater_on = run.stdout.splitlines()[:3]
    status, (step_status, steps) = status_line.split(" ", 1)[0], eval(status_line.split(" ", 1)[1])
    assert int(status) == OK and step_status == ERROR and steps < 100, run.stdout
    assert "writing trace_file failed: File too large" in log, log
    assert heater_on == "False"
    assert trace.stat().st_size <= 4096


def test_a_step_that_runs_past_its_bound_has_the_heater_turned_off_by_the_watchdog(fmu, tmp_path):
    # Each A/D conversion takes 0.3 s (a stalling driver), so one sample's two reads take
    # 0.6 s, past the step's bound of 0.1 s x 2 + max_lateness 0.01 s + watchdog_timeout
    # 0.05 s = 0.26 s. The step itself ends with the watchdog's reason, and the heater is
    # off; before, the watchdog slept during a step and the heater stayed at 1.5 V.
    trace = tmp_path / "trace.csv"
    c, status = start(fmu, reals={"u": 1.5, "watchdog_timeout": 0.05, "emulator_conversion_delay": 0.3, "conversion_timeout": 0.5},
                      strings={"trace_file": trace})
    assert status == OK, fmu.log_text()
    assert fmu.lib.fmi2DoStep(c, 0.0, T, 1) == DISCARD
    assert "watchdog: fmi2DoStep has not returned within 0.26 s" in fmu.log_text(), fmu.log_text()
    assert not get_boolean(fmu, c, "heater_on")
    w = writes(trace)
    heater_on = max(i for i, (offset, value) in enumerate(w) if offset == 0x05 and value != 0)
    assert (0x05, 0) in w[heater_on:], w[-12:]
    assert_left_safe(trace)
    fmu.lib.fmi2FreeInstance(c)
