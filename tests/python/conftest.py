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
