"""dist/ClosedLoop.ssp and dist/ClosedLoopMpc.ssp, the closed loop of Fig. 10 under the
multiple-model controller and under the MPC, each one SSP 1.0 file: its SSD is valid
against the SSP schema; OMSimulator runs it from its command line and the fmpy runner
(examples/run_ssp.py) with one call each, and both give the Rust master's results
(examples/closed_loop, heating plant and the same controller); the Scenario FMU inside plays
the same schedule as the fmpy example's own definition of the scenario."""

import pathlib
import subprocess
import sys
import zipfile

import fmpy
import numpy as np
import pytest
from fmpy import simulate_fmu
from lxml import etree

from conftest import DIST, ROOT
from judges import OMSIMULATOR, error_lines, read_omsimulator_csv, tool

sys.path.insert(0, str(ROOT / "examples"))
import closed_loop  # noqa: E402
import run_ssp  # noqa: E402

SSP = DIST / "ClosedLoop.ssp"
COLUMNS = ["controller.r", "plant.v", "plant.y", "controller.u"]  # the Rust master's r, v, y, u
# (file, the controller FMU inside, the Rust master's case of the same loop)
VARIANTS = [("ClosedLoop.ssp", "MultipleModelController", "multiple_model_tuned"), ("ClosedLoopMpc.ssp", "MpcController", "mpc")]


@pytest.fixture(scope="module", params=VARIANTS, ids=[v[0] for v in VARIANTS])
def variant(request, rust_closed_loop):
    """(the SSP file, its controller, the Rust master's trace of the same loop)."""
    file, controller, case = request.param
    trace = np.loadtxt(rust_closed_loop("HeatingPlant") / f"fig10_{case}.csv", delimiter=",", skiprows=1)
    return DIST / file, controller, trace


def test_the_ssd_is_valid_against_the_ssp_schema(variant):
    ssp, controller, _ = variant
    # The SSP 1.0 schema as fmpy ships it.
    schema_file = pathlib.Path(fmpy.__file__).parent / "ssp" / "schema" / "SystemStructureDescription.xsd"
    schema = etree.XMLSchema(etree.parse(str(schema_file)))
    with zipfile.ZipFile(ssp) as archive:
        names = archive.namelist()
        ssd = etree.fromstring(archive.read("SystemStructure.ssd"))
    assert schema.validate(ssd), schema.error_log
    assert sorted(names) == sorted(["SystemStructure.ssd", "resources/HeatingPlant.fmu", f"resources/{controller}.fmu",
                                    "resources/Scenario.fmu"])


def test_omsimulator_runs_it_from_the_command_line(tmp_path, variant):
    ssp, _, rust_trace = variant
    omsimulator = tool(OMSIMULATOR)
    result = subprocess.run([omsimulator, "--stopTime=300", f"--tempDir={tmp_path}", f"--resultFile={tmp_path / 'r.csv'}", ssp],
                            capture_output=True, text=True, timeout=300, cwd=tmp_path)
    output = result.stdout + result.stderr
    assert result.returncode == 0 and not error_lines(output), output
    theirs = read_omsimulator_csv(tmp_path / "r.csv")
    columns = np.column_stack([theirs["time"]] + [theirs[f"ClosedLoop.ClosedLoop.{c}"] for c in COLUMNS])[:len(rust_trace)]
    np.testing.assert_allclose(columns, rust_trace, rtol=0, atol=1e-9)


def test_the_fmpy_runner_runs_it_with_one_call(variant):
    ssp, _, rust_trace = variant
    result = run_ssp.simulate_ssp(ssp)
    columns = np.column_stack([result["time"]] + [result[c] for c in COLUMNS])
    np.testing.assert_allclose(columns, rust_trace, rtol=0, atol=1e-9)


def test_fmpys_own_simulate_ssp_still_sets_inputs_to_zero_first():
    # Why examples/run_ssp.py exists: fmpy 0.3.32 starts every input at 0.0, and the plant
    # refuses a fan voltage of 0 V. When this starts to pass, fmpy's own runner may do.
    from fmpy.ssp.simulation import simulate_ssp
    with pytest.raises(Exception, match="fmi2SetReal"):
        simulate_ssp(str(SSP), stop_time=1.0, step_size=0.1)


def test_the_scenario_fmu_plays_the_fig10_schedule():
    scenario = closed_loop.SCENARIOS["fig10"]
    result = simulate_fmu(str(DIST / "Scenario.fmu"), stop_time=300.0, output_interval=0.1)
    k = np.arange(scenario["steps"])
    np.testing.assert_array_equal(result["r"][:-1], [closed_loop.setpoint(scenario, i) for i in k])
    np.testing.assert_array_equal(result["v"][:-1], [closed_loop.fan(scenario, i) for i in k])


def test_a_bad_table_is_refused_naming_the_row(capfd):
    with pytest.raises(Exception):
        simulate_fmu(str(DIST / "Scenario.fmu"), stop_time=1.0, start_values={"table": "0 1.3 4; 10 1.5"})
    assert 'table row 2 ("10 1.5") must be three finite numbers' in capfd.readouterr().out
