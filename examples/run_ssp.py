"""Runs an SSP file (System Structure and Parameterization 1.0) of FMI 2.0 co-simulation
FMUs with fmpy, in one call:

    .venv/bin/python examples/run_ssp.py dist/ClosedLoop.ssp [--stop-time 300] [--step-size 0.1] [--out result.csv]

fmpy's own `fmpy.ssp.simulation.simulate_ssp` (0.3.32) cannot run dist/ClosedLoop.ssp: it sets
every input to 0.0 before the first step (the plant refuses a fan voltage of 0 V, outside its
range of 3 to 5 V) and it ignores the SSD's parameter bindings. This runner reads the SSD with
fmpy's parser (`fmpy.ssp.ssd.read_ssd`, which validates it against the SSP schema) and drives
fmpy's FMU2Slave:

- each component's inline parameter bindings are set before initialisation;
- at initialisation and at every communication point, outputs are passed to the connected
  inputs in the order of the FMUs' declared dependencies (ModelStructure): an output is read
  once every input it depends on is set, as OMSimulator and the Rust master of
  examples/closed_loop do; an algebraic loop is refused, naming its connections;
- then every FMU steps from t to t + h, with t = start + k h (not a sum of steps).

The result has a column per connected variable, `component.variable`, at each
communication point after the inputs are set.
"""

import argparse
import pathlib
import tempfile
import zipfile

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.ssp.ssd import find_components, get_connections, read_ssd
from lxml import etree

SSD_NAMESPACE = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription"}


class Unit:
    """One component: its FMU instantiated with fmpy, its variables and dependencies."""

    def __init__(self, component, ssp_dir, start_time):
        self.name = component.name
        fmu_file = str(pathlib.Path(ssp_dir) / component.source)
        self.description = read_model_description(fmu_file)
        self.variables = {v.name: v for v in self.description.modelVariables}
        self.fmu = FMU2Slave(guid=self.description.guid, unzipDirectory=extract(fmu_file),
                             modelIdentifier=self.description.coSimulation.modelIdentifier, instanceName=self.name)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=start_time)
        for binding in component.parameterBindings:
            for parameter_set in binding.parameterValues:
                for parameter in parameter_set.parameters:
                    self.set(parameter.name, parameter.value)
        self.fmu.enterInitializationMode()

    def dependencies(self, initial):
        """{output name: the names of the inputs it depends on}, at initialisation or in a step."""
        unknowns = self.description.initialUnknowns if initial else self.description.outputs
        return {u.variable.name: {d.name for d in u.dependencies if d.causality == "input"} for u in unknowns}

    def get(self, name):
        v = self.variables[name]
        if v.type == "Real":
            return self.fmu.getReal([v.valueReference])[0]
        if v.type == "Integer":
            return self.fmu.getInteger([v.valueReference])[0]
        return self.fmu.getBoolean([v.valueReference])[0]

    def set(self, name, value):
        v = self.variables[name]
        if v.type == "Real":
            self.fmu.setReal([v.valueReference], [float(value)])
        elif v.type == "Integer":
            self.fmu.setInteger([v.valueReference], [int(value)])
        elif v.type == "Boolean":
            self.fmu.setBoolean([v.valueReference], [str(value).lower() in ("true", "1")])
        else:
            self.fmu.setString([v.valueReference], [str(value)])


def propagate(units, connections, initial):
    """Passes every connection's output to its input, each output once the inputs it depends on are set."""
    dependencies = {name: unit.dependencies(initial) for name, unit in units.items()}
    pending = list(connections)
    while pending:
        waiting_inputs = {(end.parent.name, end.name) for _, end in pending}
        ready = [(start, end) for start, end in pending
                 if not any((start.parent.name, i) in waiting_inputs for i in dependencies[start.parent.name][start.name])]
        if not ready:
            loop = ", ".join(f"{s.parent.name}.{s.name} -> {e.parent.name}.{e.name}" for s, e in pending)
            raise RuntimeError(f"algebraic loop among the connections {loop}: this runner does not solve loops (OMSimulator does)")
        for start, end in ready:
            units[end.parent.name].set(end.name, units[start.parent.name].get(start.name))
            pending.remove((start, end))


def default_stop_time(ssp_file):
    with zipfile.ZipFile(ssp_file) as archive:
        root = etree.fromstring(archive.read("SystemStructure.ssd"))
    experiment = root.find("ssd:DefaultExperiment", namespaces=SSD_NAMESPACE)
    return float(experiment.get("stopTime")) if experiment is not None and experiment.get("stopTime") else None


def simulate_ssp(ssp_file, stop_time=None, step_size=None, start_time=0.0):
    """Runs the system; returns a structured array with a column per connected variable."""
    ssd = read_ssd(str(ssp_file))
    components = find_components(ssd.system)
    connections = get_connections(ssd.system)
    stop_time = stop_time if stop_time is not None else default_stop_time(ssp_file)
    with tempfile.TemporaryDirectory() as ssp_dir:
        with zipfile.ZipFile(ssp_file) as archive:
            archive.extractall(ssp_dir)
        units = {c.name: Unit(c, ssp_dir, start_time) for c in components}
        if step_size is None:
            step_size = min(float(u.description.defaultExperiment.stepSize) for u in units.values())
        columns = sorted({f"{c.parent.name}.{c.name}" for connection in connections for c in connection})
        propagate(units, connections, initial=True)
        for unit in units.values():
            unit.fmu.exitInitializationMode()
        rows = []
        for k in range(int(round((stop_time - start_time) / step_size))):
            time = start_time + k * step_size
            propagate(units, connections, initial=False)
            rows.append((time, *(units[c.split(".")[0]].get(c.split(".", 1)[1]) for c in columns)))
            for unit in units.values():
                unit.fmu.doStep(currentCommunicationPoint=time, communicationStepSize=step_size)
        for unit in units.values():
            unit.fmu.terminate()
            unit.fmu.freeInstance()
    return np.array(rows, dtype=[("time", float)] + [(c, float) for c in columns])


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("ssp")
    parser.add_argument("--stop-time", type=float, default=None, help="default: the SSD's DefaultExperiment")
    parser.add_argument("--step-size", type=float, default=None, help="default: the smallest of the FMUs' default step sizes")
    parser.add_argument("--out", default="ssp_result.csv")
    args = parser.parse_args()
    result = simulate_ssp(args.ssp, args.stop_time, args.step_size)
    np.savetxt(args.out, result.view((float, len(result.dtype.names))), delimiter=",", header=",".join(result.dtype.names),
               comments="", fmt="%.17g")
    print(f"{len(result)} communication points written to {args.out}")


if __name__ == "__main__":
    main()
