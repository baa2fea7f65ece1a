"""The commissioning's experiments with fmpy over HwBridge.fmu, for users who script their
rigs in Python. `cargo xtask commission --write-plan` writes the plan: each experiment's
inputs, its rig file and HwBridge's start values. This script drives every experiment
through HwBridge, one sample per fmi2DoStep. Each step it reads y and v, writes u and
fan_setting (the emulated card's fan knob), and logs what the card read, the heater voltage
the D/A held (`u_applied`) and the sample's lateness. It writes the logs that
`cargo xtask commission --from-logs` reads, and they give the same FMUs as the command's
own run. On a card whose fan is set by hand (a plan written with `--backend socket`, `port`
or `comedi`), it asks the operator for each experiment's first fan voltage on standard
input with the heater off and the card's reading shown, as the command does, and says
when the plan moves the fan:

    cargo xtask commission --rig rig.json --out OUT --write-plan
    .venv/bin/python examples/commission.py --plan OUT/plan --logs OUT/logs
    cargo xtask commission --rig rig.json --from-logs OUT/logs --out OUT/fmus

Each log is written whole when its experiment completes, or not at all. An experiment
whose log is already there with the planned number of samples is not run again, so the
same command resumes an interrupted run. When HwBridge stops an experiment (a fault, the
over-temperature limit, an implausible sensor), the script prints its message and whether
the heater is off, frees the instance (which turns the heater off), keeps every completed
log, and exits with 1. Ctrl-C ends the run and frees the instance too, says what HwBridge
then says of the heater, and exits with 130.
"""

import argparse
import json
import os
import pathlib
import queue
import sys
import tempfile
import threading
import time
from ctypes import byref

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.logging import addLoggerProxy

ROOT = pathlib.Path(__file__).resolve().parent.parent


def number(x):
    """As Rust formats an f64: the shortest digits that read back to it, never an exponent."""
    return np.format_float_positional(x, trim="-")


class Bridge:
    """One HwBridge instance, its log messages kept."""

    def __init__(self, description, folder):
        self.messages = []
        self.samples = 0
        self.vr = {v.name: v for v in description.modelVariables}
        self.fmu = FMU2Slave(guid=description.guid, unzipDirectory=folder,
                             modelIdentifier=description.coSimulation.modelIdentifier, instanceName="hw_bridge")
        # Kept on the instance: the FMU calls it until it is freed.
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(self.log)
        self.callbacks.allocateMemory = defaultCallbacks.allocateMemory
        self.callbacks.freeMemory = defaultCallbacks.freeMemory
        addLoggerProxy(byref(self.callbacks))
        self.fmu.instantiate(callbacks=self.callbacks, loggingOn=True)

    def start(self, starts):
        """Sets the start values and opens the card (initialisation)."""
        self.fmu.setDebugLogging(True, ["logStatusWarning", "logStatusError"])
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        for name, value in starts.items():
            self.set(name, value)
        self.fmu.exitInitializationMode()
        # A real card's fan is the operator's: its fan_setting is left alone.
        knob = ["fan_setting"] if starts.get("backend", "emulated") == "emulated" else []
        self.inputs = [self.vr[name].valueReference for name in ["u", *knob]]
        self.measured = [self.vr["y"].valueReference, self.vr["v"].valueReference]
        self.applied = [self.vr["u_applied"].valueReference, self.vr["lateness"].valueReference]

    def step(self, u, fan, sample_time):
        """One sample: writes u (and fan_setting on the emulated card), steps, and returns y
        and v read before it."""
        y, v = self.fmu.getReal(self.measured)
        self.fmu.setReal(self.inputs, [u, fan][:len(self.inputs)])
        self.fmu.doStep(currentCommunicationPoint=self.samples * sample_time, communicationStepSize=sample_time)
        self.samples += 1
        return y, v

    def log(self, _environment, _instance, status, _category, message):
        if status != 0:  # warnings and errors, not the calls
            self.messages.append(message.decode(errors="replace"))

    def set(self, name, value):
        variable = self.vr[name]
        setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean, "String": self.fmu.setString}[variable.type]
        setter([variable.valueReference], [value])

    def heater(self):
        """What HwBridge says of the heater."""
        try:
            on = self.fmu.getBoolean([self.vr["heater_on"].valueReference])[0]
        except FMICallException:
            return "the heater's state cannot be read (freeing the instance turns it off)"
        return "the heater may still be on" if on else "the heater is off"

    def free(self):
        """Ends the run and frees the instance, which turns the heater off (HwBridge's safe
        state); returns what HwBridge said of the heater once the run ended."""
        try:
            self.fmu.terminate()
        except FMICallException:
            pass  # terminate is refused after an error; freeing turns the heater off all the same
        heater = self.heater()
        self.fmu.freeInstance()
        return heater


class Operator:
    """The operator of a card whose fan is set by hand, who answers on standard input: each
    line read is an Enter pressed."""

    def __init__(self, tolerance):
        self.tolerance = tolerance
        self.answers = queue.Queue()
        threading.Thread(target=self.read, daemon=True).start()

    def read(self):
        for _ in sys.stdin:
            self.answers.put(True)
        self.answers.put(False)

    def set_fan(self, bridge, target, sample_time):
        """Asks for the fan at `target` with the heater off, shows what the card reads as it
        moves, and returns once the operator has answered with it within the tolerance."""
        # An Enter pressed before the question is not its answer (standard input closed is).
        while True:
            try:
                answered = self.answers.get_nowait()
            except queue.Empty:
                break
            if not answered:
                self.answers.put(False)
                break
        v = bridge.fmu.getReal(bridge.measured)[1]
        print(f"set the fan knob to {target:.2f} V, then press Enter (the heater is off until then); the card reads v = {v:.2f} V", flush=True)
        shown = (v, time.monotonic())
        while True:
            bridge.step(0.0, target, sample_time)
            v = bridge.fmu.getReal(bridge.measured)[1]
            if abs(v - shown[0]) >= 0.05 or time.monotonic() - shown[1] >= 10:
                print(f"  the card reads v = {v:.2f} V", flush=True)
                shown = (v, time.monotonic())
            try:
                answered = self.answers.get_nowait()
            except queue.Empty:
                continue
            if not answered:
                raise OperatorGone(f"standard input closed while the operator was to set the fan knob to {target:.2f} V (the card reads {v:.2f} V)")
            if abs(v - target) <= self.tolerance:
                return
            print(f"v = {v:.2f} V is not within {self.tolerance} V of {target:.2f} V: turn the knob, then press Enter again", flush=True)


class OperatorGone(Exception):
    """Standard input closed at a question."""


def run(description, folder, plan_folder, experiment, sample_time, operator):
    """One experiment through HwBridge; returns the log's text. With an operator (a card
    whose fan is set by hand), the fan is asked for first and each move announced."""
    # Python's float reads back the very double the plan wrote.
    lines = (plan_folder / experiment["inputs"]).read_text().splitlines()[1:]
    inputs = [tuple(map(float, line.split(","))) for line in lines if line.strip()]
    if len(inputs) != experiment["samples"]:
        raise SystemExit(f"{plan_folder / experiment['inputs']}: {len(inputs)} samples, the plan says {experiment['samples']}")
    starts = dict(experiment["start_values"], rig_file=str((plan_folder / experiment["rig_file"]).resolve()))
    bridge = Bridge(description, folder)
    rows = ["time,u,v,y,lateness"]
    k = 0
    try:
        bridge.start(starts)
        if operator:
            operator.set_fan(bridge, inputs[0][2], sample_time)
        for k, (_, u, v) in enumerate(inputs):
            if operator and k > 0 and v != inputs[k - 1][2]:
                print(f"turn the fan knob to {v:.2f} V now", flush=True)
            y, measured_v = bridge.step(u, v, sample_time)
            applied, late = bridge.fmu.getReal(bridge.applied)
            rows.append(f"{number(k * sample_time)},{number(applied)},{number(measured_v)},{number(y)},{number(late)}")
    except FMICallException as error:
        heater = bridge.heater()
        reason = "; ".join(bridge.messages) or str(error)
        bridge.free()
        raise Stopped(f"HwBridge stopped the experiment at sample {bridge.samples} ({bridge.samples * sample_time:.1f} s), {heater}: {reason}") from None
    except OperatorGone as gone:
        heater = bridge.free()
        raise Stopped(f"stopped at sample {bridge.samples} ({bridge.samples * sample_time:.1f} s), {heater}: {gone}") from None
    except KeyboardInterrupt:
        heater = bridge.free()
        raise Interrupted(f"interrupted at sample {bridge.samples} ({bridge.samples * sample_time:.1f} s), {heater}") from None
    except BaseException:
        bridge.free()
        raise
    bridge.free()
    return "\n".join(rows) + "\n"


class Stopped(Exception):
    """HwBridge stopped the experiment."""


class Interrupted(Stopped):
    """Ctrl-C stopped it."""


def completed(path, samples):
    """Whether a log with the planned number of samples is already there."""
    try:
        with open(path) as log:
            return sum(1 for line in log if line.strip()) == samples + 1
    except OSError:
        return False


def write_whole(path, text):
    """Writes the file whole or not at all: a new file of its own name beside it, renamed."""
    with tempfile.NamedTemporaryFile("w", dir=path.parent, prefix=f".{path.name}.", delete=False) as partial:
        partial.write(text)
    os.replace(partial.name, path)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--plan", type=pathlib.Path, required=True, help="the folder `cargo xtask commission --write-plan` wrote (OUT/plan)")
    parser.add_argument("--fmu", type=pathlib.Path, default=ROOT / "dist" / "HwBridge.fmu", help="HwBridge.fmu (default: dist/HwBridge.fmu)")
    parser.add_argument("--logs", type=pathlib.Path, help="where to write the logs (default: logs beside the plan folder)")
    parser.add_argument("--fan-tolerance", type=float, default=0.1, help="on a card whose fan is set by hand: how near the plan's the fan the card reads must be before an experiment starts (V; default 0.1)")
    args = parser.parse_args()
    plan = json.loads((args.plan / "plan.json").read_text())
    logs = args.logs or args.plan.parent / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    description = read_model_description(str(args.fmu))
    folder = extract(str(args.fmu))
    experiments = plan["experiments"]
    by_hand = any(e["start_values"]["backend"] != "emulated" for e in experiments)
    operator = Operator(args.fan_tolerance) if by_hand else None
    for i, experiment in enumerate(experiments, 1):
        path = logs / experiment["log"]
        head = f"experiment {i} of {len(experiments)} ({experiment['name']}, {experiment['samples']} samples)"
        if completed(path, experiment["samples"]):
            print(f"{head}: its log is there", flush=True)
            continue
        if operator:
            print(head, flush=True)
        try:
            text = run(description, folder, args.plan, experiment, plan["sample_time"], operator)
        except Stopped as stop:
            print(f"{head}: {stop}\nThe logs of the experiments completed are kept in {logs}: the same command again resumes at this one.", file=sys.stderr)
            return 130 if isinstance(stop, Interrupted) else 1
        write_whole(path, text)
        print(f"{head}: done", flush=True)
    print(f"every log is in {logs}: `cargo xtask commission --from-logs {logs}` identifies the rig from them")
    return 0


if __name__ == "__main__":
    sys.exit(main())
