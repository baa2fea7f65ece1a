"""The closed loop of Fig. 10 in OpenModelica's OMSimulator (examples/omsimulator_loop.py,
through its Python API): each plant with each controller. Where OMSimulator takes the same
step order as the Rust master (examples/closed_loop), plants without direct feedthrough
(HeatingPlant, ArmaxPlant), the results are the same to 1e-9. The NARMAX plant's output
depends on u within a step, so OMSimulator solves the loop each step (KINSOL), where the
Rust master reads the plant before the controller; the two reach the same steady-state
errors."""

import sys

import numpy as np
import pytest

from conftest import DIST, ROOT
from judges import error_lines, run_omsimulator_script

sys.path.insert(0, str(ROOT / "examples"))
import closed_loop  # noqa: E402

PLANTS = ["HeatingPlant", "ArmaxPlant", "NarmaxPlant"]
CONTROLLERS = [("PidController", "single_pid"), ("MultipleModelController", "multiple_model_tuned")]


def steady_state_errors(columns):
    """The steady-state error of each step window of Fig. 10, in % of the step (the fmpy
    example's measure: the mean error over the last 5 s of the window)."""
    return [m["steady_state_error"] for _, m in closed_loop.step_table(closed_loop.SCENARIOS["fig10"], columns)]


@pytest.mark.parametrize("controller, case", CONTROLLERS, ids=[c for c, _ in CONTROLLERS])
@pytest.mark.parametrize("plant", PLANTS)
def test_omsimulator_closes_the_loop_as_the_rust_master(rust_closed_loop, tmp_path, plant, controller, case):
    out = tmp_path / "omsimulator.csv"
    output = run_omsimulator_script([ROOT / "examples" / "omsimulator_loop.py", "--dist", DIST, "--plant", plant,
                                     "--controller", controller, "--out", out], cwd=tmp_path)
    assert not error_lines(output), output
    theirs = np.loadtxt(out, delimiter=",", skiprows=1)
    ours = np.loadtxt(rust_closed_loop(plant) / f"fig10_{case}.csv", delimiter=",", skiprows=1)
    assert theirs.shape == ours.shape
    if plant == "NarmaxPlant":
        assert "Alg. loop" in output
        # 5e-5 V on the smallest step of Fig. 10 (0.2 V) is 0.025 % of it.
        np.testing.assert_allclose(steady_state_errors(theirs), steady_state_errors(ours), rtol=0, atol=0.025)
    else:
        np.testing.assert_allclose(theirs, ours, rtol=0, atol=1e-9)


def test_without_pythonpath_it_finds_the_api_or_says_what_to_set(tmp_path):
    # --help needs no OMSimulator; a run finds the API in the outside judges' folder, or,
    # where that has none either, exits non-zero naming PYTHONPATH and where it looked.
    import os
    import subprocess
    script = ROOT / "examples" / "omsimulator_loop.py"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    helped = subprocess.run([sys.executable, str(script), "--help"], env=env, capture_output=True, text=True, timeout=60)
    assert helped.returncode == 0 and "--controller" in helped.stdout, helped.stderr
    missing = tmp_path / "no-tools"
    refused = subprocess.run([sys.executable, str(script), "--dist", str(DIST), "--out", str(tmp_path / "out.csv")],
                             env=dict(env, THERMO_TOOLS_DIR=str(missing)), capture_output=True, text=True, timeout=60)
    assert refused.returncode == 1 and "set PYTHONPATH" in refused.stderr and str(missing / "omsimulator") in refused.stderr, refused.stderr
    assert not (tmp_path / "out.csv").exists()
