"""An FMU driven step by step through fmpy's FMU2Slave: instantiate, set start values,
initialise, then set inputs, step and read outputs by variable name."""

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave


class Slave:
    def __init__(self, fmu_file, booleans=None, start_u=0.0, start_v=4.0, reals=None, strings=None,
                 set_inputs=True, initialise=True):
        """A plant's inputs u, v get start_u, start_v unless set_inputs is false, and so do
        its u_start, v_start (the plant starts at rest there); without initialise the slave
        stays in initialisation mode."""
        self.md = read_model_description(str(fmu_file))
        self.dir = extract(str(fmu_file))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName="oracle")
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        if set_inputs:
            self.set(u=start_u, v=start_v)
            if "u_start" in self.vr:
                self.set(u_start=start_u, v_start=start_v)
        for name, value in (reals or {}).items():
            self.fmu.setReal([self.vr[name]], [value])
        for name, value in (booleans or {}).items():
            self.fmu.setBoolean([self.vr[name]], [value])
        for name, value in (strings or {}).items():
            self.fmu.setString([self.vr[name]], [value])
        if initialise:
            self.fmu.exitInitializationMode()
        self.t = 0.0

    def set(self, **values):
        self.fmu.setReal([self.vr[k] for k in values], list(values.values()))

    def get(self, *names):
        return self.fmu.getReal([self.vr[k] for k in names])

    def step(self, h):
        self.fmu.doStep(currentCommunicationPoint=self.t, communicationStepSize=h)
        self.t += h

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
