"""Every FMU in dist/ before the outside judges of ../shared/tools: the FMU Compliance
Checker reports no warning and no error in co-simulation mode; fmusim, given an input CSV,
computes the same outputs as fmpy on the same inputs; OMSimulator runs it alone from its
command line without an error line, with the same results as fmpy."""

import re
import subprocess

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from conftest import DIST
from judges import FMU_CHECK, FMUSIM, OMSIMULATOR, WALL_CLOCK_OUTPUTS, error_lines, read_omsimulator_csv, tool

FMUS = sorted(DIST.glob("*.fmu"))
# HwBridge keeps real time by default: each run of it takes STOP seconds.
STOP, STEP = 10.0, 0.1
# Plausible ranges for the inputs that declare none (a controller's setpoint and measurement).
UNDECLARED_INPUT_RANGE = (1.0, 2.0)


def real_inputs(fmu):
    return [v for v in read_model_description(str(fmu)).modelVariables if v.causality == "input" and v.type == "Real"]


def real_outputs(fmu):
    """The Real outputs that are functions of the inputs."""
    return [v.name for v in read_model_description(str(fmu)).modelVariables
            if v.causality == "output" and v.type == "Real" and v.name not in WALL_CLOCK_OUTPUTS]


def random_inputs(fmu, seed=7):
    """A structured array time, <inputs> with a random value at every sample instant."""
    rng = np.random.default_rng(seed)
    time = np.round(np.arange(0.0, STOP + STEP / 2, STEP), 10)
    columns = [("time", time)]
    for variable in real_inputs(fmu):
        low = float(variable.min) if variable.min is not None else UNDECLARED_INPUT_RANGE[0]
        high = float(variable.max) if variable.max is not None else UNDECLARED_INPUT_RANGE[1]
        columns.append((variable.name, rng.uniform(low, high, time.size)))
    return np.rec.fromarrays([c for _, c in columns], names=[n for n, _ in columns])


def test_dist_holds_the_fmus():
    assert len(FMUS) >= 6, f"no FMUs in {DIST}: run `cargo xtask package`"


@pytest.mark.parametrize("fmu", FMUS, ids=lambda f: f.name)
def test_compliance_checker_reports_nothing(fmu, tmp_path):
    checker = tool(FMU_CHECK)
    result = subprocess.run([checker, "-k", "cs", "-h", str(STEP), "-s", str(STOP), "-t", tmp_path, "-o", tmp_path / "out.csv", fmu],
                            capture_output=True, text=True, timeout=300)
    log = result.stdout + result.stderr
    # fmuCheck exits 0 even when it reports errors: its summary is what counts.
    counts = {kind: int(n) for n, kind in re.findall(r"(\d+) (Warning|Error)\(s\)", log)}
    reported = re.search(r"FMU reported:\s*(\d+) warning\(s\) and error\(s\)", log)
    assert counts == {"Warning": 0, "Error": 0} and reported and reported.group(1) == "0", log[-3000:]
    assert "Simulation finished successfully" in log, log[-3000:]


# fmusim hands inputs over interpolated at its own communication times, which differ from
# the sample instants by a rounding (0.30000000000000004): the MPC's outputs come from an
# interior-point solver, whose answer moves within its tolerance under such a change of its
# data (6e-12 seen), where every other FMU is smooth in its inputs to 1e-12.
AGREEMENT = {"MpcController.fmu": 1e-9}
# HwBridge on its emulated card, paced at 100 times real time where a master can set it
# (its outputs but the wall-clock ones are those of any pace).
STARTS = {"HwBridge.fmu": {"real_time_factor": 100.0}}


def fmusim(archive, inputs, tmp_path, starts):
    """fmusim as co-simulation over `archive` on `inputs` with `starts`; writes out.csv."""
    names = inputs.dtype.names
    np.savetxt(tmp_path / "in.csv", np.column_stack([inputs[n] for n in names]), delimiter=",",
               header=",".join(f'"{n}"' for n in names), comments="", fmt="%.17g")
    options = [item for name, value in starts.items() for item in ("--start-value", name, str(value))]
    result = subprocess.run([tool(FMUSIM), "--interface-type", "cs", "--output-interval", str(STEP), "--stop-time", str(STOP), *options,
                             "--input-file", tmp_path / "in.csv", "--output-file", tmp_path / "out.csv", archive],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr


@pytest.mark.parametrize("fmu", [f for f in FMUS if real_inputs(f)], ids=lambda f: f.name)
def test_fmusim_and_fmpy_agree_on_the_same_inputs(fmu, tmp_path):
    inputs = random_inputs(fmu)
    starts = STARTS.get(fmu.name, {})
    fmusim(fmu, inputs, tmp_path, starts)
    with open(tmp_path / "out.csv") as f:
        header = [n.strip().strip('"') for n in f.readline().split(",")]
    theirs = np.loadtxt(tmp_path / "out.csv", delimiter=",", skiprows=1, ndmin=2)
    ours = simulate_fmu(str(fmu), stop_time=STOP, output_interval=STEP, input=inputs, output=real_outputs(fmu), start_values=starts)
    assert theirs.shape[0] == len(ours), (theirs.shape, len(ours))
    np.testing.assert_allclose(theirs[:, 0], ours["time"], atol=1e-9)
    for name in real_outputs(fmu):
        np.testing.assert_allclose(theirs[:, header.index(name)], ours[name], rtol=0, atol=AGREEMENT.get(fmu.name, 1e-12), err_msg=name)


@pytest.mark.parametrize("fmu", FMUS, ids=lambda f: f.name)
def test_omsimulator_runs_it_alone_as_fmpy_does(fmu, tmp_path):
    omsimulator = tool(OMSIMULATOR)
    result = subprocess.run([omsimulator, "--mode=cs", f"--stopTime={STOP}", f"--stepSize={STEP}", f"--tempDir={tmp_path}",
                             f"--resultFile={tmp_path / 'result.csv'}", fmu], capture_output=True, text=True, timeout=300)
    output = result.stdout + result.stderr
    assert result.returncode == 0 and not error_lines(output), output
    theirs = read_omsimulator_csv(tmp_path / "result.csv")
    ours = simulate_fmu(str(fmu), stop_time=STOP, output_interval=STEP, output=real_outputs(fmu), start_values=STARTS.get(fmu.name, {}))
    np.testing.assert_allclose(theirs["time"], ours["time"], atol=1e-9)
    for name in real_outputs(fmu):
        # OMSimulator writes 12 significant digits.
        np.testing.assert_allclose(theirs[name], ours[name], rtol=1e-11, atol=1e-12, err_msg=name)
