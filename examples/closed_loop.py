"""The paper's closed-loop experiment (Fig. 10, 11) with fmpy as the master: the heating
plant FMU in the loop with each controller FMU, the same scenarios and cases as the Rust
master (examples/closed_loop). Writes <scenario>_<case>.csv, <scenario>.png and table.md.

    .venv/bin/python examples/closed_loop.py [--dist dist] [--out dist/closed_loop_fmpy]
    .venv/bin/python examples/closed_loop.py --dist dist/fmi3   # the same with the FMI 3.0 twins

Also random scenarios (`random_scenario`, drawn here with numpy, independently of the Rust
generator the tuning uses) run in either master order, judged per step window:

    .venv/bin/python examples/closed_loop.py --random   # the shipped presets: random.md, random_<seed>.png
    .venv/bin/python examples/closed_loop.py --random --seeds 401:441 --out dist/fresh   # on other seeds
    .venv/bin/python examples/closed_loop.py --random --family broad --seeds 501:531 --out dist/broad   # a broader family
    .venv/bin/python examples/closed_loop.py --compare dist/forms   # parameter files of `--bin forms` on seeds of their own: compare.md

Watch the Fig. 10 loop live (Scope.fmu; open the address it prints in a browser):

    .venv/bin/python examples/closed_loop.py --scope 8080 [--scope-speed 10]
"""

import argparse
import functools
import json
import pathlib
import sys
import zipfile

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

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
    ("mpc", "MpcController", None),
]


def setpoint(scenario, k):
    t = k * T + 1e-9
    return [r for start, r in scenario["setpoints"] if t >= start][-1]


def fan(scenario, k):
    t = k * T + 1e-9
    return next((v for start, length, v in scenario["pulses"] if start <= t < start + length), FAN_NOMINAL)


def finish_figure(figure, axes, columns, title, path, dpi):
    """The setpoint and the fan voltage of the last run, labels, legends and grid; saved to path."""
    import matplotlib.pyplot as plt
    axes[0].plot(columns[:, 0], columns[:, 1], "k--", label="setpoint r")
    axes[2].plot(columns[:, 0], columns[:, 2], label="v")
    for axis, label in zip(axes, ["y (V)", "u (V)", "v (V)"]):
        axis.set_ylabel(label)
        axis.legend(loc="best")
        axis.grid(True)
    axes[0].set_title(title)
    axes[2].set_xlabel("time (s)")
    figure.tight_layout()
    figure.savefig(path, dpi=dpi)
    plt.close(figure)


def progress_bar(total, unit, description):
    """tqdm's bar on standard error: redrawn on a terminal; elsewhere (a log file, CI) about
    ten updates in all, not one a sample."""
    from tqdm import tqdm
    if sys.stderr.isatty():
        return tqdm(total=total, unit=unit, desc=description)
    # (maxinterval: tqdm's monitor thread would otherwise drop miniters to 1 after 10 s)
    return tqdm(total=total, unit=unit, desc=description, mininterval=0.0, miniters=max(1, total // 10), maxinterval=float("inf"))


class Slave:
    """One FMU in initialisation mode, FMI 2.0 or FMI 3.0 as its modelDescription says."""

    def __init__(self, fmu_file, name):
        self.md = read_model_description(str(fmu_file))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        fmi3 = self.md.fmiVersion == "3.0"
        kind = FMU3Slave if fmi3 else FMU2Slave
        self.fmu = kind(guid=self.md.guid, unzipDirectory=extract(str(fmu_file)),
                        modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate()
        if fmi3:
            self.fmu.enterInitializationMode(startTime=0.0)
            self.set_reals, self.get_reals, self.set_integers = self.fmu.setFloat64, self.fmu.getFloat64, self.fmu.setInt32
        else:
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
            self.set_reals, self.get_reals, self.set_integers = self.fmu.setReal, self.fmu.getReal, self.fmu.setInteger

    def set(self, **values):
        self.set_reals([self.vr[k] for k in values], list(values.values()))

    def get(self, name):
        return self.get_reals([self.vr[name]])[0]

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()


def run(dist, controller_name, parameter_file, scenario):
    """One run of a named scenario; returns the columns t, r, v, y, u."""
    steps = range(scenario["steps"])
    r = np.array([setpoint(scenario, k) for k in steps])
    v = np.array([fan(scenario, k) for k in steps])
    return run_signals(dist, controller_name, r, v, U_START, FAN_NOMINAL, parameter_file=parameter_file)


def run_signals(dist, controller_name, r, v, u_start, v_start, order="before", parameter_file=None, integers=None, booleans=None,
                observe=None, reals=None):
    """The loop on setpoint and fan signals, from rest at (u_start, v_start). Order "before":
    each step the controller's u is read before the controller steps (u(k) from y(k));
    "after": the controller steps first and u is read after (u(k + 1) from y(k), one sample
    later). `observe(t, r, v, y, controller)` sees each step once the controller has its
    inputs, before anything steps.
    Returns the columns t, r, v, y, u."""
    dist = pathlib.Path(dist)
    plant = Slave(dist / "HeatingPlant.fmu", "plant")
    plant.set(u_start=u_start, v_start=v_start, u=u_start, v=v_start)
    plant.fmu.exitInitializationMode()
    controller = Slave(dist / f"{controller_name}.fmu", "controller")
    scheduled = "v" in controller.vr
    controller.set(r=r[0], y=plant.get("y"), u_start=u_start)
    if scheduled:
        controller.set(v=v_start)
    if parameter_file:
        controller.fmu.setString([controller.vr["parameter_file"]], [parameter_file])
    for name, value in (reals or {}).items():
        controller.set(**{name: value})
    for name, value in (integers or {}).items():
        controller.set_integers([controller.vr[name]], [value])
    for name, value in (booleans or {}).items():
        controller.fmu.setBoolean([controller.vr[name]], [value])
    controller.fmu.exitInitializationMode()
    rows = []
    for k, (rk, vk) in enumerate(zip(r, v)):
        t = k * T
        y = plant.get("y")
        controller.set(r=rk, y=y, **({"v": vk} if scheduled else {}))
        if observe:
            observe(t, rk, vk, y, controller)
        if order == "before":
            u = controller.get("u")
            controller.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=T)
        else:
            controller.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=T)
            u = controller.get("u")
        plant.set(u=u, v=vk)
        plant.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=T)
        rows.append((t, rk, vk, y, u))
    controller.close()
    plant.close()
    return np.array(rows)


# The live scope: Scope.fmu's inputs in1..in8 as (label, unit, plot).
SCOPE_CHANNELS = [("r", "V", 1), ("y", "V", 1), ("u", "V", 2), ("v", "V", 2), ("w1", "", 3), ("w2", "", 3), ("w3", "", 3), ("w4", "", 3)]


def scope_slave(dist, port, title, channels):
    """Scope.fmu initialised on `port` with `channels` (label, unit, plot) for its first inputs,
    the others hidden; prints the page's address. If the scope refuses (a port in use, say),
    exits with status 1 after the scope's own message, which fmpy's logger has printed."""
    scope = Slave(pathlib.Path(dist) / "Scope.fmu", "scope")
    scope.set_integers([scope.vr["port"]], [port])
    scope.fmu.setString([scope.vr["title"]], [title])
    for k in range(1, 9):
        label, unit, plot = channels[k - 1] if k <= len(channels) else ("", "", 0)
        scope.fmu.setString([scope.vr[f"label{k}"], scope.vr[f"unit{k}"]], [label, unit])
        scope.set_integers([scope.vr[f"plot{k}"]], [plot])
    try:
        scope.fmu.exitInitializationMode()
    except FMICallException:
        scope.fmu.freeInstance()
        raise SystemExit(f"error: Scope.fmu did not start on port {port} (its message is above)")
    print(f"watch the loop at http://127.0.0.1:{port}/")
    return scope


def watch(dist, port, speed):
    """Fig. 10 with the tuned multiple-model controller and Scope.fmu on `port` (r, y, u, v
    and the weights), paced at `speed` times the wall clock (0: as fast as it goes)."""
    import time

    scope = scope_slave(dist, port, "Fig. 10 closed loop (fmpy)", SCOPE_CHANNELS)
    inputs = [scope.vr[f"in{k}"] for k in range(1, 9)]
    started = time.monotonic()

    def observe(t, r, v, y, controller):
        u, *weights = controller.get_reals([controller.vr[name] for name in ("u", "w1", "w2", "w3", "w4")])
        scope.set_reals(inputs, [r, y, u, v, *weights])
        scope.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=T)
        if speed > 0:
            time.sleep(max(0.0, started + (t + T) / speed - time.monotonic()))

    scenario = SCENARIOS["fig10"]
    steps = range(scenario["steps"])
    run_signals(dist, "MultipleModelController", np.array([setpoint(scenario, k) for k in steps]),
                np.array([fan(scenario, k) for k in steps]), U_START, FAN_NOMINAL, observe=observe)
    scope.close()
    print(f"done in {time.monotonic() - started:.1f} s; the page keeps what it shows")


# Random scenarios: the rules of fmu/design/src/scenario.rs, drawn with numpy's generator.
SETPOINT_RANGE = (1.2, 1.85)
LEAD_IN = 40.0
MIN_STEP = 0.1


def random_scenario(seed, steps=4):
    """Setpoints uniform in SETPOINT_RANGE, each at least MIN_STEP from the last, held 60 to
    90 s after a LEAD_IN at the first; fan nominal uniform in [3.5, 4.5] V; one pulse per
    hold, 20 to 40 s after the step, 10 to 20 s long, up or down by 0.4 to 0.8 V (kept in
    [3, 5] V). Returns r, v per sample and the windows (first, end, r0, r1) in samples."""
    return draw_scenario(seed, steps, nominal=(3.5, 4.5), setpoint=lambda rng, nominal: rng.uniform(*SETPOINT_RANGE), min_step=MIN_STEP,
                         hold=(60.0, 90.0), pulse_start=lambda rng, hold: 20.0 + rng.uniform(0.0, 20.0), pulse_length=(10.0, 20.0),
                         pulse_change=(0.4, 0.8))


def broad_scenario(seed, dist, steps=4):
    """A broader family than `random_scenario`, of which the tuning and the choice of the
    default saw nothing alike: fan nominal uniform in [3, 5] V; setpoints uniform in [1.1,
    2.0] V, kept where the plant holds them at rest with 0.3 to 1.9 V of heater voltage at
    that fan voltage (the reachable range, with room to act), each at least 0.08 V from the
    last, held 50 to 100 s; one pulse per hold, starting at any time from 5 s after the step
    to 15 s before the next (so a long one can run into the next hold), 5 to 25 s long, up
    or down by 0.2 to 1.0 V (kept in [3, 5] V)."""
    def reachable(rng, nominal):
        while True:
            y = rng.uniform(1.1, 2.0)
            if 0.3 <= heater_voltage_at_rest(dist, y, nominal) <= 1.9:
                return y

    return draw_scenario(seed, steps, nominal=(3.0, 5.0), setpoint=reachable, min_step=0.08, hold=(50.0, 100.0),
                         pulse_start=lambda rng, hold: rng.uniform(5.0, hold - 15.0), pulse_length=(5.0, 25.0), pulse_change=(0.2, 1.0))


def draw_scenario(seed, steps, nominal, setpoint, min_step, hold, pulse_start, pulse_length, pulse_change):
    """A random scenario from numpy's generator seeded with `seed`: the fan's nominal
    voltage uniform in `nominal`; the setpoints from `setpoint(rng, nominal)`, each at least
    `min_step` from the last, the first held for LEAD_IN, the others for uniform `hold`
    seconds; one pulse per hold, `pulse_start(rng, hold seconds)` after the step, uniform
    `pulse_length` seconds long, up or down by uniform `pulse_change` (kept in [3, 5] V)."""
    rng = np.random.default_rng(seed)
    at = lambda seconds: int(round(seconds / T))
    fan = rng.uniform(*nominal)
    levels = [setpoint(rng, fan)]
    starts, pulses, start = [0], [], at(LEAD_IN)
    for _ in range(steps):
        candidate = setpoint(rng, fan)
        while abs(candidate - levels[-1]) < min_step:
            candidate = setpoint(rng, fan)
        levels.append(candidate)
        starts.append(start)
        held = at(rng.uniform(*hold))
        pulse = start + at(pulse_start(rng, held * T))
        pulses.append((pulse, at(rng.uniform(*pulse_length)), float(np.clip(fan + rng.choice([-1, 1]) * rng.uniform(*pulse_change), 3.0, 5.0))))
        start += held
    return signals(levels, starts, pulses, start, fan)


def signals(levels, starts, pulses, samples, nominal):
    """r and v per sample and the step windows (first, end, r0, r1), from the setpoint
    `levels` from the samples `starts`, the pulses (first, samples, fan voltage) and the
    nominal fan voltage."""
    r, v = np.empty(samples), np.full(samples, nominal)
    for (first, level), end in zip(zip(starts, levels), starts[1:] + [samples]):
        r[first:end] = level
    for first, length, level in pulses:
        v[first:first + length] = level
    windows = [(first, end, levels[i], levels[i + 1]) for i, (first, end) in enumerate(zip(starts[1:], starts[2:] + [samples]))]
    return r, v, windows


# The families of random scenarios, by name: each draws (r, v, windows) for (seed, dist).
FAMILIES = {"judge": lambda seed, dist: random_scenario(seed), "broad": broad_scenario}


@functools.lru_cache
def plant_parameters(dist):
    """The heating plant's parameters, from the FMU in `dist`."""
    with zipfile.ZipFile(pathlib.Path(dist) / "HeatingPlant.fmu") as archive:
        return json.loads(archive.read("resources/parameters.json"))["plant"]


def heater_voltage_at_rest(dist, y, v):
    """The heater voltage that holds y at fan v on the heating plant, from its parameters
    (eq. 3.1 at rest: T = (G T0 + u_loss T1 + g u^2 + q_fan) / (G + u_loss), G = rho c_p q(v),
    q(v) = q_per_volt (v - v_stall); 1 V of y per 20 degC)."""
    p = plant_parameters(str(dist))
    conductance = p["rho"] * p["c_p"] * p["q_per_volt"] * max(v - p["v_stall"], 0.0)
    heat = 20.0 * y * (conductance + p["u_loss"]) - conductance * p["t0"] - p["u_loss"] * p["t1"] - p["q_fan"]
    return float(np.clip(np.sqrt(max(heat, 0.0) / p["g"]), 0.0, 2.0))


def judge(columns, windows):
    """Per step window: IAE (V s), peak past the new setpoint (% of the step), total
    variation of u (V) from the sample before the step (the move into the window's first
    sample is the controller's answer to the step); and the scenario's total variation of
    u over all windows."""
    y, u = columns[:, 3], columns[:, 4]
    rows = []
    for first, end, r0, r1 in windows:
        progress = (y[first:end] - r0) / (r1 - r0)
        rows.append(dict(r0=r0, r1=r1, iae=np.sum(np.abs(r1 - y[first:end])) * T,
                         overshoot=100 * max(progress.max() - 1.0, 0.0), variation=np.sum(np.abs(np.diff(u[max(first - 1, 0):end])))))
    return rows


def run_random(dist, controller_name, seed, order="before", family="judge", **options):
    """One random scenario of `family` (FAMILIES) in the loop: the columns and the
    per-window measures."""
    r, v, windows = FAMILIES[family](seed, dist)
    columns = run_signals(dist, controller_name, r, v, heater_voltage_at_rest(dist, r[0], v[0]), v[0], order=order, **options)
    return columns, judge(columns, windows)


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


JUDGE_SEEDS = list(range(101, 109))
# The seeds `--compare` judges variants on: neither the judgement of the shipped presets
# (JUDGE_SEEDS, the tests' 201 to 206) nor the tuning (the Rust generator's 1 to 4).
COMPARE_SEEDS = list(range(301, 309))
ORDERS = ["before", "after"]


def against_pid(dist, options, seeds=JUDGE_SEEDS, orders=ORDERS, family="judge"):
    """The multiple-model controller with `options` against the PID FMU on scenarios of
    `family`: per (order, seed) the per-window measures of both."""
    return {(order, seed): (run_random(dist, "PidController", seed, order=order, family=family)[1],
                            run_random(dist, "MultipleModelController", seed, order=order, family=family, **options)[1])
            for order in orders for seed in seeds}


def summary(results):
    """The issue's target, counted: windows with a lower IAE, with a peak no higher, the
    largest IAE ratio and peak excess, the largest ratio of a scenario's total variation."""
    pairs = [(p, m) for pid, mm in results.values() for p, m in zip(pid, mm)]
    tv = [sum(m["variation"] for m in mm) / sum(p["variation"] for p in pid) for pid, mm in results.values()]
    return dict(windows=len(pairs), iae_lower=sum(m["iae"] < p["iae"] for p, m in pairs),
                iae_ratio_max=max(m["iae"] / p["iae"] for p, m in pairs),
                iae_ratio_mean=float(np.mean([m["iae"] / p["iae"] for p, m in pairs])),
                peak_no_higher=sum(m["overshoot"] <= p["overshoot"] for p, m in pairs),
                peak_excess_max=max(m["overshoot"] - p["overshoot"] for p, m in pairs), tv_ratio_max=max(tv))


def compare(dist, directory, out):
    """Every parameter file in `directory` against the PID on COMPARE_SEEDS, both orders: compare.md."""
    lines = ["| variant | order | IAE lower (windows) | IAE ratio mean, max | peak no higher (windows) | peak excess max (% of step) | TV ratio max |",
             "|---|---|---|---|---|---|---|"]
    for preset in sorted(pathlib.Path(directory).glob("*.json")):
        for order in ORDERS:
            s = summary(against_pid(dist, dict(parameter_file=str(preset.resolve())), seeds=COMPARE_SEEDS, orders=[order]))
            lines.append(f"| {preset.stem} | {order} | {s['iae_lower']}/{s['windows']} | {s['iae_ratio_mean']:.2f}, {s['iae_ratio_max']:.2f} | "
                         f"{s['peak_no_higher']}/{s['windows']} | {s['peak_excess_max']:.1f} | {s['tv_ratio_max']:.2f} |")
    (out / "compare.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


def random_report(dist, out, plt, seeds=JUDGE_SEEDS, family="judge"):
    """The shipped presets on `seeds` of `family`, both orders: random.md (per step, per
    scenario, the target counted) and random_<seed>.png for the first two seeds and every
    seed where the target is missed on a window."""
    results = against_pid(dist, {}, seeds=seeds, family=family)
    steps = ["| order | seed | step | IAE PID | IAE MM | peak PID % | peak MM % | TV PID | TV MM |", "|---|---|---|---|---|---|---|---|---|"]
    scenarios = ["| order | seed | IAE PID | IAE MM | TV PID | TV MM | TV ratio |", "|---|---|---|---|---|---|---|"]
    for (order, seed), (pid, mm) in results.items():
        for p, m in zip(pid, mm):
            steps.append(f"| {order} | {seed} | {p['r0']:.3f} -> {p['r1']:.3f} V | {p['iae']:.3f} | {m['iae']:.3f} | {p['overshoot']:.1f} | "
                         f"{m['overshoot']:.1f} | {p['variation']:.2f} | {m['variation']:.2f} |")
        tv = [sum(w["variation"] for w in x) for x in (pid, mm)]
        scenarios.append(f"| {order} | {seed} | {sum(w['iae'] for w in pid):.3f} | {sum(w['iae'] for w in mm):.3f} | {tv[0]:.2f} | {tv[1]:.2f} | {tv[1] / tv[0]:.2f} |")
    s = summary(results)
    target = (f"IAE lower on {s['iae_lower']}/{s['windows']} windows (ratio mean {s['iae_ratio_mean']:.2f}, max {s['iae_ratio_max']:.2f}); "
              f"peak no higher on {s['peak_no_higher']}/{s['windows']} (largest excess {s['peak_excess_max']:.1f} % of the step); "
              f"total variation at most {s['tv_ratio_max']:.2f} times the PID's")
    (out / "random.md").write_text("\n".join(["## Per scenario", "", *scenarios, "", "## Per step", "", *steps, "", target, ""]))
    print(target)
    missed = [seed for (order, seed), (pid, mm) in results.items() if order == "before"
              and any(m["iae"] >= p["iae"] or m["overshoot"] > p["overshoot"] for p, m in zip(pid, mm))]
    for seed in sorted(set(seeds[:2] + missed)):
        figure, axes = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
        for name, controller in [("single PID", "PidController"), ("multiple model", "MultipleModelController")]:
            columns, _ = run_random(dist, controller, seed, family=family)
            axes[0].plot(columns[:, 0], columns[:, 3], label=name)
            axes[1].plot(columns[:, 0], columns[:, 4], label=name)
        finish_figure(figure, axes, columns, f"random scenario {seed} on the heating plant (fmpy, u read before the controller steps)",
                      out / f"random_{seed}.png", dpi=90)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dist", default="dist")
    parser.add_argument("--out", default="dist/closed_loop_fmpy")
    parser.add_argument("--random", action="store_true", help="judge the shipped presets on random scenarios")
    parser.add_argument("--seeds", metavar="FIRST:END", help="with --random: the seeds FIRST to END - 1 instead of the judge seeds 101 to 108")
    parser.add_argument("--family", choices=sorted(FAMILIES), default="judge", help="with --random: the judge seeds' generator or the broader one")
    parser.add_argument("--compare", metavar="DIR", help="judge every parameter file in DIR against the PID")
    parser.add_argument("--scope", type=int, metavar="PORT", help="instead: watch Fig. 10 live on Scope.fmu at http://127.0.0.1:PORT/")
    parser.add_argument("--scope-speed", type=float, default=10.0, help="with --scope: simulated seconds per wall-clock second (0: unpaced)")
    args = parser.parse_args()
    if (args.seeds or args.family != "judge") and not args.random:
        parser.error("--seeds and --family go with --random")
    if args.scope:
        return watch(args.dist, args.scope, args.scope_speed)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    if args.compare:
        return compare(args.dist, args.compare, out)
    if args.random:
        seeds = list(range(*map(int, args.seeds.split(":")))) if args.seeds else JUDGE_SEEDS
        return random_report(args.dist, out, plt, seeds, args.family)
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
        finish_figure(figure, axes, columns, f"closed-loop responses on the heating plant, scenario {scenario_name} (fmpy)",
                      out / f"{scenario_name}.png", dpi=100)
    (out / "table.md").write_text("\n".join(table) + "\n")
    print("\n".join(table))
    print(f"written to {out}")


if __name__ == "__main__":
    main()
