"""The outside judges in ../shared/tools beside the checkout (or where THERMO_TOOLS_DIR
points): the FMU Compliance Checker, fmusim and OMSimulator. A test that needs one skips
with a message where it is absent, and fails under CI=true, as with the shared data."""

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT

TOOLS = pathlib.Path(os.environ.get("THERMO_TOOLS_DIR", ROOT.parent / "shared" / "tools"))
FMU_CHECK = "bin/fmuCheck.linux64"
FMUSIM = "bin/fmusim"
OMSIMULATOR = "omsimulator/bin/OMSimulator"
OMSIMULATOR_PYTHON = "omsimulator/lib/x86_64-linux-gnu"
# Outputs that measure the wall clock (the hardware bridge's pacing), not a function of the
# inputs: two runs, or two masters, never give the same values.
WALL_CLOCK_OUTPUTS = {"lateness", "lateness_max", "solve_time"}


def tool(relative):
    """The path of a judge, or a skip (a failure under CI=true) naming where it was looked for."""
    path = TOOLS / relative
    if not path.exists():
        message = f"{path} is missing (set THERMO_TOOLS_DIR to the folder of the outside judges)"
        if os.environ.get("CI") == "true":
            pytest.fail(message + " under CI=true")
        pytest.skip(message)
    return path


def omsimulator_env():
    """The environment for a Python process that imports OMSimulator's Python API."""
    api = tool(OMSIMULATOR_PYTHON)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(api), str(ROOT / "examples")] + [p for p in [env.get("PYTHONPATH")] if p])
    return env


def run_omsimulator_script(args, cwd):
    """Runs a Python script with OMSimulator's API importable; returns its output."""
    result = subprocess.run([sys.executable, *map(str, args)], cwd=cwd, env=omsimulator_env(),
                            capture_output=True, text=True, timeout=600)
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    return output


def error_lines(output):
    """OMSimulator's lines that start with `error:`."""
    return [line for line in output.splitlines() if line.startswith("error:")]


def read_omsimulator_csv(path):
    """OMSimulator's result file as {name: column}, keeping the last row of each time point
    (it writes every time point twice: as a step ends and after the next inputs are set)."""
    with open(path) as f:
        names = [name.strip().strip('"') for name in f.readline().split(",")]
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    keep = np.append(data[1:, 0] != data[:-1, 0], True)
    return {name: data[keep, i] for i, name in enumerate(names)}
