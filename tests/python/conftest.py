"""Shared fixtures: where the packaged FMUs are, and a ctypes view of their C ABI."""

import os
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
DIST = pathlib.Path(os.environ.get("THERMO_DIST", ROOT / "dist"))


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
