"""The paper's closed-loop experiment (Fig. 10, 11) with fmpy as the master: the heating
plant FMU in the loop with each controller FMU, the same scenarios and cases as the Rust
master (examples/closed_loop). Writes <scenario>_<case>.csv, <scenario>.png and table.md.

    .venv/bin/python examples/closed_loop.py [--dist dist] [--out dist/closed_loop_fmpy]
"""

import argparse
import pathlib

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

T = 0.1
FAN_NOMINAL = 4.0
U_START = 0.8
STEADY_STATE_SPAN = 5.0

SCENARIOS = {
    "fig10": dict(steps=3000, setpoints=[(0.0, 1.3), (15.0, 1.7), (120.0, 1.5), (160.0, 2.0)],
                  pulses=[(35.0, 20.0, 4.8), (140.0, 20.0, 4.8), (270.0, 20.0, 4.8)],
                  windows=[(15.0, 120.0), (120.0, 140.0), (160.0, 270.0)]),
    "settling": dict(steps=6150, setpoints=[(0.0, 1.3), (15.0, 1.7), (165.0, 1.5), (315.0, 2.0)],
                     pulses=[], windows=[(15.0, 165.0), (165.0, 315.0), (315.0, 615.0)]),
}

CASES = [
    ("single_pid", "PidController", None),
    ("multiple_model_tuned", "MultipleModelController", None),
    ("multiple_model_paper", "MultipleModelController", "paper.json"),
]


def setpoint(scenario, k):
    t = k * T + 1e-9
    return [r for start, r in scenario["setpoints"] if t >= start][-1]


def fan(scenario, k):
    t = k * T + 1e-9
    return next((v for start, length, v in scenario["pulses"] if start <= t < start + length), FAN_NOMINAL)


class Slave:
    def __init__(self, fmu_file, name):
        self.md = read_model_description(str(fmu_file))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(str(fmu_file)),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()

    def set(self, **values):
        self.fmu.setReal([self.vr[k] for k in values], list(values.values()))

    def get(self, name):
        return self.fmu.getReal([self.vr[name]])[0]

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def run(dist, controller_name, parameter_file, scenario):
    """One run; returns the columns t, r, v, y, u."""
    dist = pathlib.Path(dist)
    plant = Slave(dist / "HeatingPlant.fmu", "plant")
    plant.set(u_start=U_START, v_start=FAN_NOMINAL, u=U_START, v=FAN_NOMINAL)
    plant.fmu.exitInitializationMode()
    controller = Slave(dist / f"{controller_name}.fmu", "controller")
    scheduled = "v" in controller.vr
    controller.set(r=setpoint(scenario, 0), y=plant.get("y"), u_start=U_START)
    if scheduled:
        controller.set(v=FAN_NOMINAL)
    if parameter_file:
        controller.fmu.setString([controller.vr["parameter_file"]], [parameter_file])
    controller.fmu.exitInitializationMode()
    rows = []
    for k in range(scenario["steps"]):
        t, r, v = k * T, setpoint(scenario, k), fan(scenario, k)
        y = plant.get("y")
        controller.set(r=r, y=y, **({"v": v} if scheduled else {}))
        u = controller.get("u")
        plant.set(u=u, v=v)
        controller.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=T)
        plant.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=T)
        rows.append((t, r, v, y, u))
    controller.close()
    plant.close()
    return np.array(rows)


def measures(y, r0, r1, tail):
    """Overshoot %, rise time (10-90 %), settling time (2 %), steady-state error % (mean over
    `tail`), IAE, ISE of one setpoint step; the same definitions as fmu/design."""
    step = r1 - r0
    progress = (y - r0) / step
    above = lambda level: np.flatnonzero(progress >= level)
    rise = (above(0.9)[0] - above(0.1)[0]) * T if len(above(0.9)) and len(above(0.1)) else np.nan
    outside = np.flatnonzero(np.abs(progress - 1.0) > 0.02)
    settling = 0.0 if len(outside) == 0 else ((outside[-1] + 1) * T if outside[-1] + 1 < len(y) else np.nan)
    return dict(overshoot=100 * max(progress.max() - 1.0, 0.0), rise=rise, settling=settling,
                steady_state_error=100 * np.mean(r1 - tail) / abs(step),
                iae=np.sum(np.abs(r1 - y)) * T, ise=np.sum((r1 - y) ** 2) * T)


def step_table(scenario, columns):
    y = columns[:, 3]
    at = lambda time: int(round(time / T))
    rows = []
    for i, (start, end) in enumerate(scenario["windows"]):
        r0, r1 = scenario["setpoints"][i][1], scenario["setpoints"][i + 1][1]
        rows.append(((r0, r1, start, end), measures(y[at(start):at(end)], r0, r1, y[at(end - STEADY_STATE_SPAN):at(end)])))
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dist", default="dist")
    parser.add_argument("--out", default="dist/closed_loop_fmpy")
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    table = []
    for scenario_name, scenario in SCENARIOS.items():
        figure, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
        table.append(f"\n## Scenario {scenario_name}\n\n| controller | step (window) | overshoot % | rise time s | "
                     "settling time s | steady-state error % | IAE V s | ISE V^2 s |\n|---|---|---|---|---|---|---|---|")
        for case, controller, preset in CASES:
            columns = run(args.dist, controller, preset, scenario)
            np.savetxt(out / f"{scenario_name}_{case}.csv", columns, delimiter=",", header="time,r,v,y,u", comments="", fmt="%.17g")
            axes[0].plot(columns[:, 0], columns[:, 3], label=case)
            axes[1].plot(columns[:, 0], columns[:, 4], label=case)
            for (r0, r1, start, end), m in step_table(scenario, columns):
                table.append(f"| {case} | {r0} -> {r1} V ({start} to {end} s) | {m['overshoot']:.1f} | {m['rise']:.1f} | "
                             f"{m['settling']:.1f} | {m['steady_state_error']:.2f} | {m['iae']:.3f} | {m['ise']:.4f} |")
        axes[0].plot(columns[:, 0], columns[:, 1], "k--", label="setpoint r")
        axes[2].plot(columns[:, 0], columns[:, 2], label="v")
        for axis, label in zip(axes, ["y (V)", "u (V)", "v (V)"]):
            axis.set_ylabel(label)
            axis.legend(loc="best")
            axis.grid(True)
        axes[0].set_title(f"closed-loop responses on the heating plant, scenario {scenario_name} (fmpy)")
        axes[2].set_xlabel("time (s)")
        figure.tight_layout()
        figure.savefig(out / f"{scenario_name}.png", dpi=100)
        plt.close(figure)
    (out / "table.md").write_text("\n".join(table) + "\n")
    print("\n".join(table))
    print(f"written to {out}")


if __name__ == "__main__":
    main()
