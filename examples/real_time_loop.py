"""The closed loop in real time with fmpy, which has no real-time mode: a controller FMU (the
multiple-model controller, or the MPC) and HwBridge.fmu (emulated PCL-818HG card with the
heating plant inside) on the paper's Fig. 10 scenario, the fan pulses played through the
bridge's `fan_setting`. HwBridge keeps the time: each fmi2DoStep sleeps to its sample's
absolute deadline.

    .venv/bin/python examples/real_time_loop.py [--dist dist] [--out dist/real_time_loop_fmpy]
        [--controller MultipleModelController|MpcController]
        [--real-time-factor 1] [--max-lateness 0.01] [--stop-time 300]

Writes loop.csv, loop.png (setpoint, temperature, heater and fan voltage, the controller's
watched outputs: the weights, or the MPC's prediction at the horizon's end) and
pacing.md (p50, p99, max lateness, overruns, wall time against simulated time / factor).
With --scope PORT, Scope.fmu shows the loop, its lateness and overruns live at
http://127.0.0.1:PORT/.
"""

import argparse
import pathlib
import sys
import time

import numpy as np
from fmpy.fmi1 import FMICallException

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import closed_loop  # noqa: E402
from closed_loop import FAN_NOMINAL, SCENARIOS, T, U_START, Slave, fan, scope_slave, setpoint  # noqa: E402

# The controllers the loop runs: the outputs recorded beside u, and their plot's title and unit.
CONTROLLERS = {
    "MultipleModelController": (["w1", "w2", "w3", "w4"], "validity weights", "weight"),
    "MpcController": (["y_predicted"], "predicted y at the horizon's end", "V"),
}


def columns_of(controller_name):
    return ["t", "r", "fan_setting", "v", "y", "u", *CONTROLLERS[controller_name][0], "lateness", "overruns"]


COLUMNS = columns_of("MultipleModelController")


# Scope.fmu's inputs with --scope: (label, unit, plot).
SCOPE_CHANNELS = [("r", "V", 1), ("y", "V", 1), ("u", "V", 2), ("v", "V", 2), ("lateness", "ms", 3), ("overruns", "", 4)]


def run(dist, factor, steps, bridge_parameters=None, progress=None, observe=None, controller_name="MultipleModelController"):
    """One run from rest at u = U_START; returns (columns, wall seconds of the stepping loop).
    `observe(row)` sees each sample's row (columns_of(controller_name)) after both FMUs stepped."""
    dist = pathlib.Path(dist)
    scenario = SCENARIOS["fig10"]
    bridge = Slave(dist / "HwBridge.fmu", "bridge")
    bridge.set(emulator_u_start=U_START, emulator_v_start=FAN_NOMINAL, u=U_START, fan_setting=FAN_NOMINAL,
               real_time_factor=factor, **(bridge_parameters or {}))
    # Log the bridge's warnings and errors (a limit that ends the run says why), not every call.
    bridge.fmu.setDebugLogging(False, [])
    bridge.fmu.setDebugLogging(True, ["logStatusWarning", "logStatusError"])
    bridge.fmu.exitInitializationMode()
    controller = Slave(dist / f"{controller_name}.fmu", "controller")
    controller.set(r=setpoint(scenario, 0), y=bridge.get("y"), v=bridge.get("v"), u_start=U_START)
    controller.fmu.exitInitializationMode()
    watched = [controller.vr[name] for name in CONTROLLERS[controller_name][0]]
    rows = []
    started = time.perf_counter()
    for k in range(steps):
        t = k * T
        r, fan_k = setpoint(scenario, k), fan(scenario, k)
        y, v = bridge.get("y"), bridge.get("v")
        controller.set(r=r, y=y, v=v)
        u = controller.get("u")
        w = controller.fmu.getReal(watched)
        controller.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=T)
        bridge.set(u=u, fan_setting=fan_k)
        try:
            bridge.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=T)
        except FMICallException as refused:
            print(f"\nHwBridge ended the run at t = {t:.1f} s ({refused}; its log above says why)")
            break
        overruns = bridge.fmu.getInteger([bridge.vr["overruns"]])[0]
        rows.append((t, r, fan_k, v, y, u, *w, bridge.get("lateness"), overruns))
        if observe:
            observe(rows[-1])
        if progress:
            progress(k + 1, steps)
    wall = time.perf_counter() - started
    controller.close()
    bridge.close()
    return np.array(rows), wall


def watch(scope, row):
    """Feeds one row to the scope: r, y, u, v, lateness (ms), overruns."""
    c = dict(zip(COLUMNS[:6], row[:6]), lateness=row[-2], overruns=row[-1])
    scope.fmu.setReal([scope.vr[f"in{k}"] for k in range(1, 7)], [c["r"], c["y"], c["u"], c["v"], 1e3 * c["lateness"], c["overruns"]])
    scope.fmu.doStep(currentCommunicationPoint=c["t"], communicationStepSize=T)


def pacing(columns, wall, factor):
    """The pacing statistics of a run (lateness in s)."""
    lateness = columns[:, -2]  # every controller's columns end with lateness, overruns
    simulated = len(columns) * T
    return dict(p50=float(np.percentile(lateness, 50, method="inverted_cdf")),
                p99=float(np.percentile(lateness, 99, method="inverted_cdf")),
                max=float(lateness.max()), overruns=int(columns[-1, -1]),
                wall=wall, expected_wall=simulated / factor)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dist", default="dist")
    parser.add_argument("--out", default="dist/real_time_loop_fmpy")
    parser.add_argument("--controller", choices=sorted(CONTROLLERS), default="MultipleModelController")
    parser.add_argument("--real-time-factor", type=float, default=1.0, help="simulated seconds per wall-clock second")
    parser.add_argument("--max-lateness", type=float, default=0.01,
                        help="the bridge's max_lateness (wall-clock s): more than overrun_limit (10) later samples end the run")
    parser.add_argument("--stop-time", type=float, default=SCENARIOS["fig10"]["steps"] * T)
    parser.add_argument("--scope", type=int, metavar="PORT", help="attach Scope.fmu: watch the loop at http://127.0.0.1:PORT/")
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    steps = int(round(args.stop_time / T))
    scope = scope_slave(args.dist, args.scope, "Real-time loop: HwBridge (emulated card), fmpy", SCOPE_CHANNELS) if args.scope else None
    with closed_loop.progress_bar(steps, "sample", "real-time loop") as bar:
        columns, wall = run(args.dist, args.real_time_factor, steps, bridge_parameters={"max_lateness": args.max_lateness},
                            progress=lambda done, total: bar.update(), observe=scope and (lambda row: watch(scope, row)),
                            controller_name=args.controller)
    if scope:
        scope.close()
    np.savetxt(out / "loop.csv", columns, delimiter=",", header=",".join(columns_of(args.controller)), comments="")
    stats = pacing(columns, wall, args.real_time_factor)
    (out / "pacing.md").write_text(
        "| p50 lateness (ms) | p99 lateness (ms) | max lateness (ms) | overruns | wall time (s) | simulated / factor (s) |\n"
        "|---|---|---|---|---|---|\n"
        f"| {1e3 * stats['p50']:.3f} | {1e3 * stats['p99']:.3f} | {1e3 * stats['max']:.3f} | {stats['overruns']} | {stats['wall']:.2f} | {stats['expected_wall']:.2f} |\n")
    plot(out / "loop.png", columns, stats, args.controller)
    print((out / "pacing.md").read_text())


def plot(path, columns, stats, controller_name):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    watched, title, unit = CONTROLLERS[controller_name]
    c = {name: columns[:, i] for i, name in enumerate(columns_of(controller_name))}
    figure, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    axes[0].plot(c["t"], 20 * c["r"], label="setpoint")
    axes[0].plot(c["t"], 20 * c["y"], label="temperature")
    axes[0].set_ylabel("degC")
    axes[1].plot(c["t"], c["u"], label="heater u")
    axes[1].plot(c["t"], c["v"], label="fan v (measured)")
    axes[1].set_ylabel("V")
    for name in watched:
        axes[2].plot(c["t"], c[name], label=name)
    axes[2].set_ylabel(unit)
    axes[2].set_title(title, fontsize=9)
    axes[3].plot(c["t"], 1e3 * c["lateness"], label="lateness")
    axes[3].set_ylabel("ms")
    axes[3].set_xlabel("t (s)")
    axes[3].set_title(f"p50 {1e3 * stats['p50']:.3f} ms, p99 {1e3 * stats['p99']:.3f} ms, max {1e3 * stats['max']:.3f} ms, "
                      f"{stats['overruns']} overruns", fontsize=9)
    for axis in axes:
        axis.legend(loc="upper right", fontsize=8)
        axis.grid(True)
    figure.suptitle(f"{controller_name} and HwBridge (emulated card) in real time, fmpy master")
    figure.tight_layout()
    figure.savefig(path, dpi=100)


if __name__ == "__main__":
    main()
