"""The closed loop of Fig. 10 in OpenModelica's OMSimulator (examples/omsimulator_loop.py,
through its Python API): each plant with each controller. Where OMSimulator takes the same
step order as the Rust master (examples/closed_loop), plants without direct feedthrough
(HeatingPlant, ArmaxPlant), the results are the same to 1e-9. The NARMAX plant's output
depends on u within a step, so OMSimulator solves the loop each step (KINSOL), where the
Rust master reads the plant before the controller; the two reach the same steady-state
errors."""

import numpy as np
import pytest

from conftest import DIST, ROOT
from judges import error_lines, run_omsimulator_script

PLANTS = ["HeatingPlant", "ArmaxPlant", "NarmaxPlant"]
CONTROLLERS = [("PidController", "single_pid"), ("MultipleModelController", "multiple_model_tuned")]
WINDOWS = [(15.0, 120.0), (120.0, 140.0), (160.0, 270.0)]
T = 0.1


def steady_state_errors(columns):
    """The mean error r - y over the last 5 s of each step window."""
    return [np.mean(columns[int(end / T) - 50:int(end / T), 1] - columns[int(end / T) - 50:int(end / T), 3]) for _, end in WINDOWS]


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
        np.testing.assert_allclose(steady_state_errors(theirs), steady_state_errors(ours), rtol=0, atol=5e-5)
    else:
        np.testing.assert_allclose(theirs, ours, rtol=0, atol=1e-9)
