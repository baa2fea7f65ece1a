"""The closed-loop experiment of Fig. 10/11 in two masters: the fmpy script
(examples/closed_loop.py) and the Rust master (examples/closed_loop) agree to 1e-9; with the
tuned presets every setpoint is reached with a steady-state error under 1 % of the step;
every shipped preset gives a stable loop."""

import subprocess
import sys

import numpy as np
import pytest

from conftest import DIST, ROOT

sys.path.insert(0, str(ROOT / "examples"))
import closed_loop  # noqa: E402


@pytest.fixture(scope="module")
def rust_results(tmp_path_factory):
    out = tmp_path_factory.mktemp("closed_loop_rust")
    subprocess.run(["cargo", "run", "--release", "--quiet", "-p", "closed-loop", "--", "--dist", str(DIST), "--out", str(out)],
                   cwd=ROOT, check=True)
    return out


@pytest.mark.parametrize("scenario", sorted(closed_loop.SCENARIOS))
@pytest.mark.parametrize("case, controller, preset", closed_loop.CASES)
def test_fmpy_and_the_rust_master_agree(rust_results, scenario, case, controller, preset):
    fmpy_columns = closed_loop.run(DIST, controller, preset, closed_loop.SCENARIOS[scenario])
    rust_columns = np.loadtxt(rust_results / f"{scenario}_{case}.csv", delimiter=",", skiprows=1)
    assert rust_columns.shape == fmpy_columns.shape
    np.testing.assert_allclose(rust_columns, fmpy_columns, rtol=0, atol=1e-9)


@pytest.mark.parametrize("case, controller, preset", [c for c in closed_loop.CASES if c[2] is None])
def test_tuned_presets_reach_every_setpoint(case, controller, preset):
    scenario = closed_loop.SCENARIOS["settling"]
    for (r0, r1, start, end), m in closed_loop.step_table(scenario, closed_loop.run(DIST, controller, preset, scenario)):
        assert abs(m["steady_state_error"]) < 1.0, (case, r0, r1, m)


@pytest.mark.parametrize("case, controller, preset", closed_loop.CASES)
def test_every_shipped_preset_gives_a_stable_loop(case, controller, preset):
    # Stable: at the end of each 150 s hold the output and the control signal have come to
    # rest (peak to peak over the last 20 s below 1 mV, 0.02 degC, and 10 mV), or are still
    # coming to rest, each moving less than 0.8 times as much as in the 20 s before (decaying
    # with a time constant under 90 s: a slow integral tail decays so; a loop that rings or
    # drifts away does not).
    scenario = closed_loop.SCENARIOS["settling"]
    columns = closed_loop.run(DIST, controller, preset, scenario)
    for _, end in scenario["windows"]:
        last, before = (columns[int(round((end - a) / closed_loop.T)):int(round((end - b) / closed_loop.T))] for a, b in ((20.0, 0.0), (40.0, 20.0)))
        for column, at_rest in ((3, 1e-3), (4, 1e-2)):
            moved, moved_before = np.ptp(last[:, column]), np.ptp(before[:, column])
            assert moved < at_rest or moved < 0.8 * moved_before, (case, end, column, moved, moved_before)


def test_the_readmes_fmpy_loop_runs_as_written_and_reaches_its_setpoint():
    # The README's closed loop in plain fmpy (the python block of "Running the FMUs
    # elsewhere"), run from the checkout as a user pastes it: it starts at rest, steps the
    # setpoint 0.3 V up at 10 s, and prints y within 0.5 % of the step of r after 140 s.
    import re
    section = (ROOT / "README.md").read_text().split("## Running the FMUs elsewhere")[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    code = "\n".join(line[2:] if line.startswith("  ") else line for line in code.splitlines())
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    r, y, _ = (float(x.split(" = ")[1].split(" ")[0]) for x in run.stdout.strip().split(", "))
    assert abs(y - r) < 0.005 * 0.3, run.stdout
