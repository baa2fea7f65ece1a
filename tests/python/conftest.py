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


@pytest.fixture(scope="session")
def armax_fmu():
    return fmu_path("ArmaxPlant")


@pytest.fixture(scope="session")
def narmax_fmu():
    return fmu_path("NarmaxPlant")


@pytest.fixture(scope="session")
def heating_fmu():
    return fmu_path("HeatingPlant")


@pytest.fixture(scope="session")
def pid_fmu():
    return fmu_path("PidController")


@pytest.fixture(scope="session")
def mm_controller_fmu():
    return fmu_path("MultipleModelController")
