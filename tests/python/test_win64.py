"""The win64 binaries in the same .fmu as the linux64 ones, run under Wine by the Reference
FMUs' fmusim built for Windows (../shared/tools/win64): on the same input CSV as the Linux
fmusim, every output equals the linux64 binary's; a resource location with a space in it
(the FMU unzipped under such a folder) is read; HwBridge keeps real time there, drives a
card through an inpoutx64 DLL (a stand-in built here, tests/win64/inpout_card.c) and
refuses what Windows lacks. Skipped with a message where Wine or the win64 tools are
missing, failures under CI=true (as every outside judge)."""

import os
import shutil
import subprocess
import time
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description

from conftest import DIST, ROOT, fresh_prefix, mingw_build, missing
from judges import FMUSIM, WALL_CLOCK_OUTPUTS, tool
from test_judges import AGREEMENT, STEP, real_inputs, random_inputs

FMUSIM_EXE = "win64/bin/fmusim.exe"
STOP = 5.0

FMUS = sorted(DIST.glob("*.fmu"))


@pytest.fixture(scope="module")
def scratch_wine(tmp_path_factory):
    """A prefix of its own for the tests that move %TMP%, so that no other test runs with it moved."""
    env = fresh_prefix(tmp_path_factory, "scratch-wineprefix")
    yield env
    subprocess.run(["wineserver", "-k"], env=env, timeout=60)


def binaries(fmu):
    with zipfile.ZipFile(fmu) as archive:
        return {name for name in archive.namelist() if name.startswith("binaries/")}


def outputs(fmu):
    return [v.name for v in read_model_description(str(fmu)).modelVariables
            if v.causality == "output" and v.type == "Real" and v.name not in WALL_CLOCK_OUTPUTS]


def read_csv(path):
    """An fmusim or example output CSV (CRLF under Wine) as {name: column}; an FMI 3.0
    array variable, which fmusim writes as its values apart by spaces in one field, as
    {name: rows x elements}."""
    import csv
    with open(path, newline="") as f:
        header, *rows = list(csv.reader(f))
    columns = zip(*rows)
    return {name.strip().strip('"'): np.array([[float(x) for x in cell.split()] for cell in column]).squeeze(axis=1)
            if all(len(cell.split()) == 1 for cell in column) else np.array([[float(x) for x in cell.split()] for cell in column])
            for name, column in zip(header, columns)}


def simulate(command, fmu, tmp_path, label, env=None):
    """Runs an fmusim over the FMU on tmp_path/in.csv (if any); the output as {name: column}."""
    out = tmp_path / f"{label}.csv"
    inputs = ["--input-file", str(tmp_path / "in.csv")] if (tmp_path / "in.csv").exists() else []
    result = subprocess.run([*command, "--interface-type", "cs", "--output-interval", str(STEP), "--stop-time", str(STOP),
                             *inputs, "--output-file", str(out), str(fmu)], capture_output=True, text=True, timeout=300, env=env)
    assert result.returncode == 0, f"{label}: {result.stdout}{result.stderr}"
    return read_csv(out)


def test_each_fmu_carries_its_linux64_and_win64_binaries():
    assert FMUS, f"no FMUs in {DIST}"
    for fmu in FMUS:
        identifier = read_model_description(str(fmu)).coSimulation.modelIdentifier
        found = binaries(fmu)
        assert f"binaries/linux64/{identifier}.so" in found, (fmu.name, found)
        assert f"binaries/win64/{identifier}.dll" in found, (fmu.name, found)


def linux_and_windows_agree(fmu, archive, tmp_path, wine, *options):
    """fmusim on `archive`'s Linux binary and fmusim.exe on its Windows one, on the random
    inputs of `fmu` (its FMI 2.0 twin), give the same outputs."""
    if real_inputs(fmu):
        inputs = random_inputs(fmu)
        names = inputs.dtype.names
        np.savetxt(tmp_path / "in.csv", np.column_stack([inputs[n] for n in names]), delimiter=",",
                   header=",".join(f'"{n}"' for n in names), comments="", fmt="%.17g")
    linux = simulate([tool(FMUSIM), *options], archive, tmp_path, "linux64")
    windows = simulate(["wine", tool(FMUSIM_EXE), *options], archive, tmp_path, "win64", env=wine)
    np.testing.assert_array_equal(windows["time"], linux["time"])
    for name in outputs(fmu):
        np.testing.assert_allclose(windows[name], linux[name], rtol=0, atol=AGREEMENT.get(fmu.name, 1e-12), err_msg=name)


def paced_fast(fmu):
    """fmusim's options for `fmu`: HwBridge paced at 100 times real time (its outputs but
    the wall-clock ones are those of any pace)."""
    return ["--start-value", "real_time_factor", "100"] if fmu.name == "HwBridge.fmu" else []


@pytest.mark.parametrize("fmu", FMUS, ids=lambda f: f.name)
def test_fmusim_exe_on_the_win64_binary_equals_fmusim_on_the_linux64_one(fmu, tmp_path, wine):
    linux_and_windows_agree(fmu, fmu, tmp_path, wine, *paced_fast(fmu))


@pytest.mark.parametrize("fmu", FMUS, ids=lambda f: f.name)
def test_the_fmi3_twins_x86_64_windows_binary_equals_its_x86_64_linux_one(fmu, tmp_path, wine):
    """The same as FMI 3.0 co-simulation (dist/fmi3): fmusim.exe loads x86_64-windows."""
    linux_and_windows_agree(fmu, DIST / "fmi3" / fmu.name, tmp_path, wine, *paced_fast(fmu))


def set_temp_folder(wine, folder):
    """Wine takes %TMP% from the prefix's registry, not from the Unix environment."""
    for name in ("TMP", "TEMP"):
        subprocess.run(["wine", "reg", "add", r"HKCU\Environment", "/v", name, "/d", folder, "/f"], env=wine, capture_output=True, timeout=120, check=True)


def test_a_resource_folder_whose_name_has_a_space_is_read(heating_fmu, tmp_path, scratch_wine):
    """fmusim.exe unzips into %TMP% and passes file:///Z:/.../tmp%20dir/.../resources/: the
    heating plant reads its parameters there. Its inlet and surroundings are set 5 degC
    warmer in that file: the heat balance is linear in the temperatures, so every
    temperature at rest moves by 5 degC and y by 5 / 20 = 0.25 V (1 V per 20 degC) from
    the shipped file's run. A non-ASCII letter breaks fmusim.exe itself (its libxml2 and
    its URI encoder; ../shared/tools/win64/README.md), so that case is the URI decoder's
    unit tests'."""
    exe = tool(FMUSIM_EXE)
    folder = tmp_path / "tmp dir"
    folder.mkdir()
    warmer = tmp_path / "HeatingPlant.fmu"
    with zipfile.ZipFile(heating_fmu) as source, zipfile.ZipFile(warmer, "w") as target:
        for item in source.infolist():
            data = source.read(item)
            if item.filename == "resources/parameters.json":
                assert b'"t0": 20.0' in data and b'"t1": 25.0' in data
                data = data.replace(b'"t0": 20.0', b'"t0": 25.0').replace(b'"t1": 25.0', b'"t1": 30.0')
            target.writestr(item, data)
    (tmp_path / "in.csv").write_text('"time","u","v"\n0,0,4\n5,0,4\n')
    shipped = simulate([tool(FMUSIM)], heating_fmu, tmp_path, "shipped")
    set_temp_folder(scratch_wine, windows_path(scratch_wine, folder))
    result = subprocess.run(["wine", exe, "--interface-type", "cs", "--output-interval", str(STEP), "--stop-time", str(STOP),
                             "--log-fmi-calls", "--input-file", str(tmp_path / "in.csv"), "--output-file", str(tmp_path / "out.csv"),
                             str(warmer)], capture_output=True, text=True, timeout=300, env=scratch_wine)
    log = result.stdout + result.stderr
    assert result.returncode == 0, log
    assert "/tmp%20dir/" in log and "/resources/" in log, log[:2000]
    y = read_csv(tmp_path / "out.csv")["y"]
    np.testing.assert_allclose(y, shipped["y"] + 0.25, atol=1e-9)


def fmusim_exe(wine, fmu, tmp_path, *options, stop=2.0, env=None):
    """fmusim.exe over the FMU with these options: (exit status, its messages, the output)."""
    out = tmp_path / "out.csv"
    result = subprocess.run(["wine", tool(FMUSIM_EXE), "--interface-type", "cs", "--output-interval", str(STEP), "--stop-time", str(stop),
                             *options, "--output-file", str(out), str(fmu)], capture_output=True, text=True, timeout=300, env=env or wine)
    data = read_csv(out) if result.returncode == 0 else {}
    return result.returncode, result.stdout + result.stderr, data


def test_hw_bridge_keeps_real_time_under_wine(hw_bridge_fmu, tmp_path, wine):
    """20 s of rig time at real_time_factor 10 take at least 2 s of wall clock (the waitable
    timer waits to each deadline), and not much more (Wine's start-up is under a second)."""
    fmusim_exe(wine, hw_bridge_fmu, tmp_path, stop=0.1)  # Wine warm
    started = time.monotonic()
    status, log, data = fmusim_exe(wine, hw_bridge_fmu, tmp_path, "--start-value", "real_time_factor", "10", "--start-value", "max_lateness", "0.1", stop=20.0)
    wall = time.monotonic() - started
    assert status == 0, log
    assert 2.0 <= wall < 6.0, wall
    assert data["lateness_max"][-1] < 0.1 and data["overruns"][-1] == 0, (data["lateness_max"][-1], data["overruns"][-1])


@pytest.fixture(scope="module")
def inpout_card(tmp_path_factory):
    """The stand-in for inpoutx64.dll, built with mingw-w64."""
    return mingw_build(tmp_path_factory, "inpout_card.c", "inpout_card.dll", "-shared")


def windows_path(wine, path):
    return subprocess.run(["winepath", "-w", str(path)], env=wine, capture_output=True, text=True, check=True).stdout.strip()


def da_writes(log_file):
    """The stand-in card's D/A writes (base + 4, base + 5): (port, value, Windows process id).
    A line still being written (no newline yet) is not read."""
    rows = [line.split() for line in log_file.read_text().split("\n")[:-1]] if log_file.exists() else []
    return [(int(port, 16), int(value, 16), int(pid)) for port, value, pid in rows if int(port, 16) in (0x304, 0x305)]


def test_hw_bridge_drives_a_card_through_an_inpout_dll_and_leaves_the_heater_off(hw_bridge_fmu, tmp_path, wine, inpout_card):
    """The port backend on Windows: the DLL's Inp32 and Out32 carry the register protocol.
    The stand-in's sensor reads code 410, 410 / 4095 * 10 V = 1.0012 V, its fan 1638 (4.0 V);
    u = 1 V is D/A code round(1 / 5 * 4095) = 819 = 0x333, written as low nibble 0x30 to
    base + 4 and high byte 0x33 to base + 5; the last D/A write, at the end, is code 0."""
    log_file = tmp_path / "ports.log"
    (tmp_path / "in.csv").write_text('"time","u"\n0,1.0\n2,1.0\n')
    env = dict(wine, INPOUT_CARD_LOG=str(log_file))
    status, log, data = fmusim_exe(wine, hw_bridge_fmu, tmp_path, "--start-value", "backend", "port", "--start-value", "device", windows_path(wine, inpout_card),
                                   "--start-value", "real_time_factor", "10", "--start-value", "max_lateness", "0.1", "--input-file", str(tmp_path / "in.csv"), env=env)
    assert status == 0, log
    assert "guardian" not in log, log
    np.testing.assert_allclose(data["y"], 410 / 4095 * 10, atol=1e-12)
    np.testing.assert_allclose(data["v"], 1638 / 4095 * 10, atol=1e-12)
    da = [(port, value) for port, value, _ in da_writes(log_file)]
    assert (0x304, 0x30) in da and (0x305, 0x33) in da, da[:10]
    assert da[-2:] == [(0x304, 0), (0x305, 0)], da[-6:]


def test_a_second_process_is_refused_the_card_while_the_first_holds_it(hw_bridge_fmu, tmp_path, wine, inpout_card):
    """One process drives a card at a time (the named mutex of its base address). While a
    first fmusim.exe holds the stand-in card at 0x300 (6 s of rig time at real time), a
    second on the same card fails at initialisation naming the card and the reason, and
    writes nothing to the card; once the first has ended, a third opens it."""
    card = ["--start-value", "backend", "port", "--start-value", "device", windows_path(wine, inpout_card)]
    fmusim_exe(wine, hw_bridge_fmu, tmp_path, stop=0.1)  # Wine warm
    (tmp_path / "first").mkdir()
    (tmp_path / "second").mkdir()
    (tmp_path / "third").mkdir()
    first_log, second_log = tmp_path / "first.log", tmp_path / "second.log"
    first = subprocess.Popen(["wine", tool(FMUSIM_EXE), "--interface-type", "cs", "--output-interval", str(STEP), "--stop-time", "6", *card,
                              "--output-file", str(tmp_path / "first" / "out.csv"), str(hw_bridge_fmu)],
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=dict(wine, INPOUT_CARD_LOG=str(first_log)))
    try:
        # The first has the card once it has written its D/A (its first sample).
        until = time.monotonic() + 30
        while not (first_log.exists() and first_log.read_text()) and time.monotonic() < until:
            time.sleep(0.05)
        assert first_log.exists(), "the first process never wrote to the card"
        status, log, _ = fmusim_exe(wine, hw_bridge_fmu, tmp_path / "second", *card, stop=0.2, env=dict(wine, INPOUT_CARD_LOG=str(second_log)))
        assert first.poll() is None, "the first process ended before the second tried the card"
    finally:
        out, _ = first.communicate(timeout=60)
    assert first.returncode == 0, out
    assert status == 3 and "another process has the card at base 0x300 open" in log, log
    assert not second_log.exists(), second_log.read_text()
    status, log, _ = fmusim_exe(wine, hw_bridge_fmu, tmp_path / "third", *card, stop=0.2)
    assert status == 0, log


class HeatedCard:
    """fmusim.exe driving HwBridge on the stand-in card in real time with u = 1 V (D/A code
    0x333: high byte 0x33 at base + 5), started and waited for until the heater is on."""

    def __init__(self, wine, fmu, tmp_path, inpout_card):
        self.log_file = tmp_path / "ports.log"
        (tmp_path / "in.csv").write_text('"time","u"\n0,1.0\n60,1.0\n')
        self.process = subprocess.Popen(["wine", tool(FMUSIM_EXE), "--interface-type", "cs", "--output-interval", str(STEP), "--stop-time", "60",
                                         "--start-value", "backend", "port", "--start-value", "device", windows_path(wine, inpout_card),
                                         "--input-file", str(tmp_path / "in.csv"), "--output-file", str(tmp_path / "out.csv"), str(fmu)],
                                        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=dict(wine, INPOUT_CARD_LOG=str(self.log_file)))
        until = time.monotonic() + 30
        while time.monotonic() < until and not any(value == 0x33 for _, value, _ in da_writes(self.log_file)):
            time.sleep(0.05)
        on = [pid for _, value, pid in da_writes(self.log_file) if value == 0x33]
        assert on, "the heater was never turned on"
        self.master = on[0]

    def guardians_writes(self, within):
        """The D/A writes of another process than the master, once two have come or
        `within` s have passed."""
        until = time.monotonic() + within
        while time.monotonic() < until and len(self.others()) < 2:
            time.sleep(0.01)
        return self.others()

    def others(self):
        return [write for write in da_writes(self.log_file) if write[2] != self.master]

    def end(self):
        if self.process.poll() is None:
            self.process.kill()
        return self.process.communicate(timeout=60)[0]


def test_when_the_master_is_killed_the_guardian_turns_the_heater_off(hw_bridge_fmu, tmp_path, wine, inpout_card):
    """The guardian on Windows (hw-bridge-guardian.exe beside the DLL): fmusim.exe killed
    (SIGKILL under Wine, TerminateProcess's equal) while the heater is at 1 V; within a
    second another process, the guardian, writes D/A code 0 (0x00 to base + 4 and base + 5)."""
    fmusim_exe(wine, hw_bridge_fmu, tmp_path, stop=0.1)  # Wine warm
    card = HeatedCard(wine, hw_bridge_fmu, tmp_path, inpout_card)
    try:
        card.process.kill()
        card.process.wait(timeout=30)
        guardian = card.guardians_writes(within=5)
    finally:
        card.end()
    assert guardian and guardian[:2] == [(0x304, 0, guardian[0][2]), (0x305, 0, guardian[0][2])], guardian
    assert da_writes(card.log_file)[-2:] == guardian[-2:] and {value for _, value, _ in guardian} == {0}, da_writes(card.log_file)[-6:]


def test_when_the_master_freezes_the_guardian_turns_the_heater_off_and_its_next_step_is_discarded(hw_bridge_fmu, tmp_path, wine, inpout_card):
    """fmusim.exe stopped (SIGSTOP) with the heater at 1 V: no heartbeat comes, and the
    guardian writes code 0 once the allowance (the watchdog's 1 s) has passed. Let go on
    (SIGCONT), the master's next step hears that the guardian took over, writes its own 0
    and is discarded, and the heater is never on again."""
    import signal
    fmusim_exe(wine, hw_bridge_fmu, tmp_path, stop=0.1)  # Wine warm
    card = HeatedCard(wine, hw_bridge_fmu, tmp_path, inpout_card)
    try:
        card.process.send_signal(signal.SIGSTOP)
        stopped = time.monotonic()
        guardian = card.guardians_writes(within=10)
        acted = time.monotonic() - stopped
        card.process.send_signal(signal.SIGCONT)
        status = card.process.wait(timeout=30)
    finally:
        log = card.end()
    assert guardian and guardian[:2] == [(0x304, 0, guardian[0][2]), (0x305, 0, guardian[0][2])], guardian
    assert 0.9 < acted < 5, acted
    # fmusim.exe ends the run at the step's fmi2Discard (its exit status 0).
    assert status == 0 and "[Discard] fmi2DoStep: the FMU asks to terminate: the guardian took over" in log and "no heartbeat" in log, log
    # After the guardian's first 0 nothing but 0, the master's own among them (the
    # guardian holds the heater off until the master, having heard, stands it down), but
    # for the one D/A write (two registers) a master stopped in the middle of it finishes.
    writes = da_writes(card.log_file)
    later = writes[writes.index(guardian[0]):]
    on = [write for write in later if write[1] != 0]
    assert len(on) <= 2 and all(pid == card.master for _, _, pid in on), writes[-12:]
    assert (0x305, 0, card.master) in later and [value for _, value, _ in writes[-2:]] == [0, 0], writes[-12:]


def test_without_its_guardian_hw_bridge_drives_no_card_on_windows(hw_bridge_fmu, tmp_path, wine, inpout_card):
    """A guardian that is not there (the `guardian` parameter names a missing file): the
    initialisation fails naming it, and the card got nothing but the 0 V written on opening."""
    log_file = tmp_path / "ports.log"
    status, log, _ = fmusim_exe(wine, hw_bridge_fmu, tmp_path, "--start-value", "backend", "port", "--start-value", "device", windows_path(wine, inpout_card),
                                "--start-value", "guardian", "C:\\absent\\hw-bridge-guardian.exe", stop=0.2, env=dict(wine, INPOUT_CARD_LOG=str(log_file)))
    assert status == 3 and "backend port: the guardian C:\\absent\\hw-bridge-guardian.exe cannot be found" in log, log
    assert {value for _, value, _ in da_writes(log_file)} == {0}, da_writes(log_file)


@pytest.mark.parametrize("backend, device, reason", [
    ("port", "", "cannot open inpoutx64.dll: cannot load the port-I/O DLL"),
    ("comedi", "", "comedi is Linux's"),
    ("socket", "unix:/tmp/card", "is not built for Windows yet"),
])
def test_hw_bridge_on_windows_refuses_what_it_cannot_open_saying_why(hw_bridge_fmu, tmp_path, wine, backend, device, reason):
    options = ["--start-value", "backend", backend] + (["--start-value", "device", device] if device else [])
    status, log, _ = fmusim_exe(wine, hw_bridge_fmu, tmp_path, *options, stop=0.2)
    assert status == 3, log
    assert f"backend {backend}" in log and reason in log, log


@pytest.fixture(scope="module")
def win64_masters():
    """The Rust masters built for win64: the closed loop, the real-time loop and the
    random-call tester of the C ABI. Built in a target folder of their own, so that cargo's
    lock on target/ is not held while they build: the tests on the wall clock, which
    `cargo xtask test` runs beside this module, start cargo too. Built unoptimised (cargo's
    dev profile: 67 s cold here alone, where the release build took 106 to 115 s in the
    suite); the FMUs they load are the shipped release DLLs either way (Rust's floating point is the same in both: no fast-math, no
    contraction, so the loops' numbers are too)."""
    if shutil.which("x86_64-w64-mingw32-gcc") is None:
        missing("x86_64-w64-mingw32-gcc is not installed (cargo xtask package installs Debian's gcc-mingw-w64-x86-64)")
    target = ROOT / "target" / "win64-masters"
    subprocess.run(["cargo", "build", "--quiet", "--target", "x86_64-pc-windows-gnu", "--target-dir", str(target),
                    "-p", "closed-loop", "-p", "real-time-loop", "-p", "integration-tests",
                    "--bin", "closed-loop", "--bin", "real-time-loop", "--bin", "random-calls"], cwd=ROOT, check=True, timeout=1800)
    return target / "x86_64-pc-windows-gnu" / "debug"


def font(wine):
    """The plots' font (examples/figures: THERMO_FONT, else Debian's DejaVu Sans), as a
    Windows path (Wine's drive Z: is /)."""
    return windows_path(wine, os.environ.get("THERMO_FONT", "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf"))


def test_the_rust_master_built_for_win64_closes_the_loops_as_on_linux(rust_closed_loop, win64_masters, tmp_path, wine):
    """examples/closed_loop built for win64, under Wine, loading the FMUs' win64 DLLs: every
    case of both scenarios gives the Linux master's CSV to 1e-12 (the MPC's to 1e-9)."""
    linux = rust_closed_loop("HeatingPlant")
    env = dict(wine, THERMO_FONT=font(wine))
    result = subprocess.run(["wine", str(win64_masters / "closed-loop.exe"), "--dist", windows_path(wine, DIST), "--plant", "HeatingPlant",
                             "--out", windows_path(wine, tmp_path)], capture_output=True, text=True, timeout=900, env=env)
    assert result.returncode == 0, result.stdout + result.stderr
    csvs = sorted(linux.glob("*.csv"))
    assert csvs, linux
    for path in csvs:
        ours, theirs = read_csv(tmp_path / path.name), read_csv(path)
        assert ours.keys() == theirs.keys(), path.name
        for name in theirs:
            np.testing.assert_allclose(ours[name], theirs[name], rtol=0, atol=1e-9 if "mpc" in path.name.lower() else 1e-12, err_msg=f"{path.name}: {name}")


@pytest.mark.wall_clock
def test_the_real_time_loop_built_for_win64_keeps_time_with_hw_bridge(win64_masters, tmp_path, wine):
    """examples/real_time_loop built for win64, under Wine: the multiple-model controller and
    HwBridge (emulated card, its win64 DLL paced by the waitable timer) over 60 s of the
    scenario at real_time_factor 10, so 6 s of wall clock; it writes its pacing table, and
    its loop equals the same run of the Linux build sample for sample (the card's readings,
    the controller's u), the wall-clock columns aside."""
    runs = {}
    for platform, command, env in [
        ("win64", ["wine", str(win64_masters / "real-time-loop.exe")], dict(wine, THERMO_FONT=font(wine))),
        ("linux64", ["cargo", "run", "--release", "--quiet", "-p", "real-time-loop", "--"], None),
    ]:
        out = tmp_path / platform
        out.mkdir()
        where = (lambda p: windows_path(wine, p)) if platform == "win64" else str
        arguments = ["--dist", where(DIST), "--out", where(out), "--real-time-factor", "10", "--max-lateness", "0.1", "--stop-time", "60"]
        if platform == "linux64" and os.geteuid() == 0:
            arguments.append("--allow-root")
        started = time.monotonic()
        result = subprocess.run([*command, *arguments], cwd=ROOT, capture_output=True, text=True, timeout=900, env=env)
        wall = time.monotonic() - started
        assert result.returncode == 0, f"{platform}: {result.stdout}{result.stderr}"
        assert "lateness" in (out / "pacing.md").read_text(), platform
        runs[platform] = read_csv(out / "loop.csv")
        if platform == "win64":
            assert wall >= 6.0, wall
    win, lin = runs["win64"], runs["linux64"]
    assert win.keys() == lin.keys()
    for name in lin:
        if "lateness" in name or "overrun" in name:
            continue
        np.testing.assert_allclose(win[name], lin[name], rtol=0, atol=1e-12, err_msg=name)


def test_random_call_sequences_on_every_win64_binary_follow_the_state_machine(win64_masters, wine):
    """The random-call tester of the C ABI (tests/src/random_calls.rs: fmi2 calls in any
    order, null and bad arguments, each answer checked against FMI 2.0's state machine,
    the process surviving) built for win64, on every FMU's DLL under Wine."""
    result = subprocess.run(["wine", str(win64_masters / "random-calls.exe"), "--calls", "3000", "--dist", windows_path(wine, DIST)],
                            capture_output=True, text=True, timeout=900, env=wine)
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    for fmu in FMUS:
        assert read_model_description(str(fmu)).modelName in output, output


@pytest.mark.wall_clock
def test_the_scope_serves_its_page_and_events_from_a_win64_master(win64_masters, wine):
    """Scope.fmu's win64 DLL in the Fig. 10 loop of the win64 closed-loop example (`--scope`):
    from Linux, over loopback, its page and its event stream answer while the loop runs."""
    import socket
    import urllib.request

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    env = dict(wine, THERMO_FONT=font(wine))
    loop = subprocess.Popen(["wine", str(win64_masters / "closed-loop.exe"), "--dist", windows_path(wine, DIST), "--scope", str(port), "--scope-speed", "10"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2) as page:
                    assert page.status == 200 and b"<html" in page.read().lower()
                break
            except OSError:
                assert loop.poll() is None and time.monotonic() < deadline, "the scope never answered"
                time.sleep(0.2)
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/events", timeout=5) as events:
            assert events.headers["Content-Type"].startswith("text/event-stream")
            lines = [events.readline() for _ in range(20)]
            assert any(line.startswith(b"data:") for line in lines), lines
    finally:
        loop.kill()
        loop.wait(timeout=30)


def test_a_win64_master_loads_the_fmus_from_a_folder_named_with_a_space_and_a_non_ascii_letter(win64_masters, tmp_path, scratch_wine):
    """The Rust master unzips each FMU under %TMP%, here `dossier é`, and passes its resource
    folder as file:///Z:/.../dossier%20%C3%A9/...: every FMU of the closed loop finds its
    parameter file there (a failure ends the run with the FMU's message)."""
    folder = tmp_path / "dossier é"
    folder.mkdir()
    set_temp_folder(scratch_wine, windows_path(scratch_wine, folder))
    result = subprocess.run(["wine", str(win64_masters / "closed-loop.exe"), "--dist", windows_path(scratch_wine, DIST), "--time", "1"],
                            capture_output=True, text=True, timeout=900, env=scratch_wine)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "median" in result.stdout, result.stdout
