"""Shared fixtures: where the packaged FMUs are, the Rust master's closed loops, and a
Wine prefix for the win64 binaries; and the `wall_clock` mark."""

import os
import pathlib
import shutil
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
DIST = pathlib.Path(os.environ.get("THERMO_DIST", ROOT / "dist"))


def pytest_configure(config):
    config.addinivalue_line("markers", "wall_clock: its verdict follows the wall clock (HwBridge's pacing, a card "
                            "emulator's, the guardian's latency, a live scope); `cargo xtask test` runs these one at a "
                            "time at normal priority, beside the others on one worker per core under SCHED_IDLE")
    config.addinivalue_line("markers", "alone: it watches the whole machine (every entry of /tmp), so nothing may run "
                            "beside it; `cargo xtask test` runs these last, after the others")


# The modules that take longest, longest first: on pytest-xdist's workers (`cargo xtask test`,
# with --no-loadscope-reorder) they start first, so that the workers end together.
# test_win64.py builds its masters for win64 (3 to 4 min under SCHED_IDLE).
LONGEST = ("test_win64.py", "test_commission.py", "test_sweep.py", "test_packaging.py")


def pytest_collection_modifyitems(items):
    """Every test that runs HwBridge is on the wall clock: its steps keep real time. On a
    pytest-xdist worker, the LONGEST modules first."""
    for item in items:
        if "hw_bridge_fmu" in item.fixturenames or "HwBridge" in item.nodeid:
            item.add_marker(pytest.mark.wall_clock)
    if os.environ.get("PYTEST_XDIST_WORKER"):
        rank = {name: k for k, name in enumerate(LONGEST)}
        items.sort(key=lambda item: rank.get(item.path.name, len(LONGEST)))


def fmu_path(name):
    path = DIST / f"{name}.fmu"
    if not path.exists():
        pytest.fail(f"{path} is missing: run `cargo xtask package` first")
    return path


# One session fixture per packaged FMU, giving the path of dist/<Name>.fmu.
FMU_FIXTURES = {
    "armax_fmu": "ArmaxPlant",
    "narmax_fmu": "NarmaxPlant",
    "heating_fmu": "HeatingPlant",
    "pid_fmu": "PidController",
    "mm_controller_fmu": "MultipleModelController",
    "hw_bridge_fmu": "HwBridge",
}
for _fixture, _fmu in FMU_FIXTURES.items():
    globals()[_fixture] = pytest.fixture(scope="session", name=_fixture)(lambda fmu=_fmu: fmu_path(fmu))


@pytest.fixture(scope="session")
def rust_closed_loop(tmp_path_factory):
    """A function of a plant name giving the folder where the Rust master (examples/closed_loop)
    wrote its closed-loop results with that plant, run once per plant."""
    import subprocess

    folders = {}

    def run(plant):
        if plant not in folders:
            out = tmp_path_factory.mktemp(f"rust_closed_loop_{plant}")
            subprocess.run(["cargo", "run", "--release", "--quiet", "-p", "closed-loop", "--", "--dist", str(DIST),
                            "--plant", plant, "--out", str(out)], cwd=ROOT, check=True, capture_output=True)
            folders[plant] = out
        return folders[plant]

    return run


def missing(message):
    """Skips for what this machine lacks; under CI=true, where everything is installed, fails."""
    if os.environ.get("CI") == "true":
        pytest.fail(message + " under CI=true")
    pytest.skip(message)


def fresh_prefix(tmp_path_factory, name):
    """The environment of a fresh 64-bit Wine prefix, with the ProcessPrng stub Rust's std
    needs and Wine 8.0 lacks (../shared/tools/win64/stubs/README.md) in its system32."""
    from judges import tool
    if shutil.which("wine") is None:
        missing("wine is not installed (cargo xtask test installs Debian's wine)")
    stub = tool("win64/stubs/bcryptprimitives.dll")
    prefix = tmp_path_factory.mktemp(name)
    env = dict(os.environ, WINEPREFIX=str(prefix), WINEARCH="win64", WINEDEBUG="-all")
    subprocess.run(["wineboot", "-i"], env=env, capture_output=True, timeout=300, check=True)
    subprocess.run(["wineserver", "-w"], env=env, timeout=300, check=True)
    shutil.copy(stub, prefix / "drive_c/windows/system32/")
    return env


@pytest.fixture(scope="session")
def wine(tmp_path_factory):
    env = fresh_prefix(tmp_path_factory, "wineprefix")
    yield env
    subprocess.run(["wineserver", "-k"], env=env, timeout=60)


def mingw_build(tmp_path_factory, source, output, *flags):
    """tests/win64/<source> built with mingw-w64 into a new folder as <output>."""
    compiler = shutil.which("x86_64-w64-mingw32-gcc")
    if compiler is None:
        missing("x86_64-w64-mingw32-gcc is not installed (cargo xtask package installs Debian's gcc-mingw-w64-x86-64)")
    path = tmp_path_factory.mktemp(pathlib.Path(output).stem) / output
    subprocess.run([compiler, "-O2", *flags, "-o", str(path), str(ROOT / "tests/win64" / source)], check=True, timeout=120)
    return path
