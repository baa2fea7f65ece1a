"""The paper's closed loop (Fig. 10) in OpenModelica's OMSimulator, through its Python API:
a plant FMU and a controller FMU of dist/ connected (plant.y -> controller.y,
controller.u -> plant.u), the setpoint and the fan voltage set between `stepUntil` calls at
the scenario's events, fixed step 0.1 s. The same scenarios and starting point as the Rust
master (examples/closed_loop) and the fmpy one (examples/closed_loop.py); writes the Rust
master's columns time,r,v,y,u as CSV.

    PYTHONPATH=../shared/tools/omsimulator/lib/x86_64-linux-gnu \\
    .venv/bin/python examples/omsimulator_loop.py --plant HeatingPlant --controller MultipleModelController

OMSimulator's result file holds every time point twice: once as the step ends, once after
the inputs of the next step are set. The row kept here is the second, where the
controller's output is the one it gives for that sample, as in the other masters' traces.

Without PYTHONPATH the script looks for OMSimulator's Python API in the outside judges'
folder (THERMO_TOOLS_DIR, else ../shared/tools beside the checkout), and says what to set
when it is not there either.
"""

import argparse
import csv
import importlib
import os
import pathlib
import sys
import tempfile

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from closed_loop import FAN_NOMINAL, SCENARIOS, T, U_START, fan, setpoint  # noqa: E402

# Where OMSimulator's Python API lies within the outside judges' folder.
OMSIMULATOR_PYTHON = "omsimulator/lib/x86_64-linux-gnu"


# OMSimulator counts time by adding the step size, so after 150 steps of 0.1 s its clock
# reads 14.999999999999963, short of 15; asked to stop at 15 it takes one more step. Asking
# for a stop a hair before the sample keeps it on the grid.
STOP_MARGIN = 1e-6


def events(scenario):
    """The samples at which the setpoint or the fan voltage changes."""
    steps = scenario["steps"]
    return [k for k in range(1, steps) if (setpoint(scenario, k), fan(scenario, k)) != (setpoint(scenario, k - 1), fan(scenario, k - 1))]


def omsimulator_api():
    """OMSimulator's Python module: as PYTHONPATH has it, else from the outside judges'
    folder; exits, saying what to set, where neither has it."""
    try:
        return importlib.import_module("OMSimulator")
    except ImportError:
        pass
    tools = pathlib.Path(os.environ.get("THERMO_TOOLS_DIR", pathlib.Path(__file__).resolve().parents[2] / "shared" / "tools"))
    folder = tools / OMSIMULATOR_PYTHON
    if (folder / "OMSimulator").is_dir():
        sys.path.insert(0, str(folder))
        return importlib.import_module("OMSimulator")
    sys.exit(f"OMSimulator's Python API is not importable and not in {folder}: set PYTHONPATH to the folder "
             f"that holds its OMSimulator package (in an OpenModelica installation, .../lib/x86_64-linux-gnu), "
             f"or THERMO_TOOLS_DIR to the outside judges' folder")


def run(dist, plant, controller, preset, scenario, workdir):
    """One run of `scenario`; returns the columns t, r, v, y, u."""
    api = omsimulator_api()
    CRef, SSP = api.CRef, api.SSP
    dist, workdir = pathlib.Path(dist), pathlib.Path(workdir)
    ssp = SSP(temp_dir=str(workdir / "ssp"))
    ssp.addResource(str(dist / f"{plant}.fmu"), new_name="resources/plant.fmu")
    ssp.addResource(str(dist / f"{controller}.fmu"), new_name="resources/controller.fmu")
    ssp.addComponent(CRef("default", "plant"), "resources/plant.fmu")
    ssp.addComponent(CRef("default", "controller"), "resources/controller.fmu")
    ssp.addConnection(CRef("default", "plant", "y"), CRef("default", "controller", "y"))
    ssp.addConnection(CRef("default", "controller", "u"), CRef("default", "plant", "u"))
    scheduled = controller == "MultipleModelController"
    start = {("plant", "u_start"): U_START, ("plant", "v_start"): FAN_NOMINAL, ("plant", "v"): FAN_NOMINAL,
             ("controller", "u_start"): U_START, ("controller", "r"): setpoint(scenario, 0)}
    if scheduled:
        start[("controller", "v")] = FAN_NOMINAL
    for (component, name), value in start.items():
        ssp.setValue(CRef("default", component, name), value)
    if preset:
        ssp.setValue(CRef("default", "controller", "parameter_file"), preset)
    model = ssp.instantiate()
    result = workdir / "result.csv"
    model.setResultFile(str(result))
    model.setStopTime(scenario["steps"] * T)
    model.setFixedStepSize(T)
    model.initialize()
    for k in events(scenario) + [scenario["steps"]]:
        model.stepUntil(k * T - STOP_MARGIN)
        if k < scenario["steps"]:
            model.setValue(CRef("default", "controller", "r"), setpoint(scenario, k))
            model.setValue(CRef("default", "plant", "v"), fan(scenario, k))
            if scheduled:
                model.setValue(CRef("default", "controller", "v"), fan(scenario, k))
    model.terminate()
    model.delete()
    return read_result(result, scenario["steps"])


def read_result(path, steps):
    """The last row of each of the first `steps` time points, as columns t, r, v, y, u."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f, skipinitialspace=True))
    header = rows[0]
    column = {name: header.index(f"default.{name}") for name in ("controller.r", "plant.v", "plant.y", "controller.u")}
    by_time = {}
    for row in rows[1:]:
        by_time[round(float(row[0]) / T)] = row
    return np.array([[k * T] + [float(by_time[k][column[name]]) for name in column] for k in range(steps)])


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dist", default="dist")
    parser.add_argument("--plant", default="HeatingPlant")
    parser.add_argument("--controller", default="MultipleModelController")
    parser.add_argument("--preset", default=None, help="a controller preset in its resources, e.g. paper.json")
    parser.add_argument("--scenario", default="fig10", choices=sorted(SCENARIOS))
    parser.add_argument("--out", default="dist/omsimulator_loop.csv")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as workdir:
        columns = run(args.dist, args.plant, args.controller, args.preset, SCENARIOS[args.scenario], workdir)
    np.savetxt(args.out, columns, delimiter=",", header="time,r,v,y,u", comments="", fmt="%.12g")
    print(f"written to {args.out}")


if __name__ == "__main__":
    main()
