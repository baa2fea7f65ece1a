"""An fmpy master in a process of its own, for the guardian's tests: HwBridge.fmu on a card
served by hw-rig-emulator (backend socket), the heater at --u, stepped in real time. It
prints one flushed line per event, which the test reads: `ready`, `heating` (after a few
steps), `step K STATUS MONOTONIC`, every log message as `log: ...`, and `done`.
With --segfault-after N it writes to address 0 after its N-th step."""

import argparse
import ctypes
import shutil
import sys
import time

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

from fmi2_ctypes import LOGGER

T = 0.1


def log(_env, _name, status, _category, fmt, message):
    """Our FMUs log with the format "%s" and the message as its one argument."""
    text = message if fmt == b"%s" else fmt
    print(f"log: {status} {(text or b'').decode(errors='replace')}", flush=True)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("fmu")
    parser.add_argument("device")
    parser.add_argument("--steps", type=int, default=10**6)
    parser.add_argument("--u", type=float, default=1.5)
    parser.add_argument("--watchdog-timeout", type=float, default=1.0)
    parser.add_argument("--segfault-after", type=int)
    args = parser.parse_args()

    description = read_model_description(args.fmu)
    folder = extract(args.fmu)
    vr = {v.name: v.valueReference for v in description.modelVariables}
    slave = FMU2Slave(guid=description.guid, unzipDirectory=folder, modelIdentifier=description.coSimulation.modelIdentifier, instanceName="bridge")
    logger = LOGGER(log)
    callbacks = fmi2CallbackFunctions()
    callbacks.logger = ctypes.cast(logger, fmi2CallbackLoggerTYPE)
    callbacks.allocateMemory = defaultCallbacks.allocateMemory
    callbacks.freeMemory = defaultCallbacks.freeMemory
    slave.instantiate(callbacks=callbacks, loggingOn=True)
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.setString([vr["backend"], vr["device"]], ["socket", args.device])
    slave.setReal([vr["watchdog_timeout"], vr["u"]], [args.watchdog_timeout, args.u])
    try:
        slave.exitInitializationMode()
    except Exception as error:  # fmpy raises on a status above Warning
        print(f"init failed: {error}", flush=True)
        return 3
    print("ready", flush=True)
    status = 0
    for k in range(args.steps):
        try:
            slave.doStep(currentCommunicationPoint=k * T, communicationStepSize=T)
            status = 0
        except Exception as error:
            status = getattr(error, "status", 3)
        print(f"step {k} {status} {time.monotonic():.6f}", flush=True)
        if status != 0:
            break
        if k == 5:
            print("heating", flush=True)
        if args.segfault_after is not None and k + 1 >= args.segfault_after:
            ctypes.string_at(0)
    slave.terminate()
    slave.freeInstance()
    shutil.rmtree(folder, ignore_errors=True)
    print("done", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
