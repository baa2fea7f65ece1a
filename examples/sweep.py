"""A robustness study on Dask: every shipped controller (and a commissioned set) in closed
loop with HeatingPlant.fmu over a population of rigs and scenarios, each step judged
against that rig's minimum-time bound. Writes results.csv, report.md and two figures.

    .venv/bin/python examples/sweep.py --rigs 200 --scenarios 2 --seed 1 --out dist/sweep
    .venv/bin/python examples/sweep.py --rigs 200 --controllers dist/commissioned/light --out dist/sweep-light
    .venv/bin/python examples/sweep.py --rigs 10000 --scenarios 1 --scheduler tcp://HOST:8786 --out dist/sweep-big
    .venv/bin/python examples/sweep.py --rigs 1 --spread 0 --scenarios 40 --skip PidController --set MpcController.move_weight=3

By default a LocalCluster of `--workers` processes (one per core) runs it; `--scheduler`
uses a cluster of your own (its workers need this environment's fmpy, numpy and scipy:
the FMUs and this code are sent to them); `--serial` runs it in this process, no Dask.

- Rigs: each physical parameter of the heating plant drawn uniformly within +-`--spread`
  of the shipped value, or of `--rig FILE`'s (delays rounded to whole samples), rig i from
  seed (S, 0, i).
- Scenarios: scenario j from seed (S, 1, j), by examples/closed_loop.py's generator: a fan
  voltage in [3.5, 4.5] V, then a first setpoint and `STEPS` steps, each held `HOLD` s, as
  fractions of the rig's own range at that fan (its outputs at rest under 0.3 to 1.9 V of
  heater), with one fan pulse late in each hold.
- Measures, per step, before the pulse: 2 % settling time, the rig's minimum-time bound
  (the linear program of fmu/design/src/bound.rs, on the rig's own step response), their
  ratio, overshoot, IAE, the heater's total variation; after it, the pulse's peak error.
- Controller settings: `--set NAME.PARAMETER=VALUE` (repeatable) starts every instance of
  controller NAME (as the results name it) with that parameter, read as its type in the
  FMU's modelDescription.xml: the same study on another tuning.
- Target per step (issue 19's robustness target, docs/control.md): settled, within
  `TARGET_RATIO` times the bound, overshoot at most `TARGET_OVERSHOOT` %. A run passes
  when every step does.

Each result is a function of the seed, the rig and the scenario alone: the same seed gives
the same results.csv, byte for byte, on any number of workers and in any order.
"""

import argparse
import csv
import ctypes
import functools
import hashlib
import io
import json
import os
import pathlib
import sys
import tempfile
import threading
import time

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, \
    fmi2CallbackFreeMemoryTYPE, fmi2Real, fmi2ValueReference
from fmpy import calloc, free

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import closed_loop  # noqa: E402  (the scenario generator and the step measures)

T = closed_loop.T
U_MAX = 2.0
BAND = 0.02
SPREAD = 0.3
# The heating plant's physical parameters a rig draws (rho and c_p, the air's, are not a
# rig's; q_per_volt carries the flow), and those that are whole samples.
PHYSICAL = ("C", "q_per_volt", "v_stall", "G", "U", "Q", "T0", "T1", "tau_u", "tau_v", "tau_sensor")
DELAYS = ("tau_u", "tau_v")
SHIPPED = ("PidController", "MultipleModelController", "MpcController")
STEPS = 3
HOLD = 150.0
PULSE_START = (110.0, 120.0)
HEATER_SPAN = (0.3, 1.9)
# Samples the bound's input stays free after the sample it tries to settle at (10 s), and
# the rows its linear program first keeps past them (15 s).
FREE = 100
RELAXED = 150
TARGET_RATIO = 3.0
TARGET_OVERSHOOT = 5.0
CHUNK = 4
MEASURES = ("bound", "settling", "ratio", "overshoot", "iae", "variation", "pulse_peak")


def draw_rigs(count, seed, shipped, spread=SPREAD, fixed=None):
    """`count` rigs: {parameter: value} for every name in PHYSICAL, each the `shipped` value
    times a factor uniform in [1 - spread, 1 + spread], rig i drawn from seed (seed, 0, i);
    and the `fixed` values of other parameters, the same for every rig."""
    rigs = []
    for i in range(count):
        rng = np.random.default_rng([seed, 0, i])
        rig = dict(fixed or {}, **{name: float(shipped[name] * rng.uniform(1.0 - spread, 1.0 + spread)) for name in PHYSICAL})
        for name in DELAYS:
            rig[name] = round(rig[name] / T) / round(1.0 / T)
        rigs.append(rig)
    return rigs


def plant_defaults(fmu):
    """The start values of the heating plant's parameters, from its model description."""
    return {v.name: float(v.start) for v in read_model_description(str(fmu)).modelVariables
            if v.causality == "parameter" and v.start is not None}


def draw_scenario(seed, j):
    """Scenario j: the generator's fan, setpoints as fractions of the range, pulses; r is
    in fractions until `on_rig` maps it. Returns r, v, windows."""
    return closed_loop.draw_scenario([seed, 1, j], STEPS, nominal=(3.5, 4.5), setpoint=lambda rng, fan: rng.uniform(0.0, 1.0),
                                     min_step=0.15, hold=(HOLD, HOLD), pulse_start=lambda rng, hold: rng.uniform(*PULSE_START),
                                     pulse_length=(10.0, 20.0), pulse_change=(0.4, 0.8))


# --- On a worker: the FMUs, loaded once per worker process ----------------------------------

# Per thread (a worker may run tasks on several): the loaded FMUs, and what the FMU being
# called logged since its last instance started.
_LOADED = {}
# Loading is one thread at a time: the first call of _private_folder would make two folders
# and lose one (its FMUs' files gone), and fmpy validates each model description with lxml,
# whose schema parsing is not known to be safe from two threads at once (a Dask worker of two
# threads once failed there with "XMLSchemaParseError: Document is not valid XML Schema").
_LOADING = threading.Lock()
_THREAD = threading.local()


def _messages():
    if not hasattr(_THREAD, "messages"):
        _THREAD.messages = []
    return _THREAD.messages


def _log(environment, instance, status, category, message, argument):
    # This project's FMUs log as printf("%s", text). A ctypes callback cannot take a variadic
    # argument, but on x86-64 (System V and Windows alike) the first one is passed where a
    # sixth ordinary argument would be, so the callback declares it, untyped, and reads it
    # only under that format; any other format is kept as it is.
    text = ctypes.string_at(argument) if message == b"%s" and argument else message
    _messages().append(text.decode("utf-8", "replace") if text else "")


# Not fmpy's addLoggerProxy: it formats through one logger for the whole process, and
# would take every other fmpy instance's messages here.
_LOGGER = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p,
                           ctypes.c_void_p)(_log)
_CALLBACKS = fmi2CallbackFunctions()
_CALLBACKS.logger = ctypes.cast(_LOGGER, fmi2CallbackLoggerTYPE)
_CALLBACKS.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
_CALLBACKS.freeMemory = fmi2CallbackFreeMemoryTYPE(free)


class RunFailed(Exception):
    """An FMU refused a call; the message is what it logged."""


class Fmu:
    """One FMU unpacked into a private folder and its library loaded, for instances one
    after another: `start` instantiates and initialises, `free` frees (the library stays)."""

    def __init__(self, name, data):
        stem = name.replace("/", "-")  # commissioned/<Name>
        folder = tempfile.mkdtemp(prefix=f"{stem}-", dir=_scratch())
        archive = pathlib.Path(folder) / f"{stem}.fmu"
        archive.write_bytes(data)
        self.md = read_model_description(str(archive))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.type = {v.name: v.type for v in self.md.modelVariables}
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=extract(str(archive), unzipdir=str(pathlib.Path(folder) / "unzipped")),
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.raw = {f: self.fmu._functions[f] for f in ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep", "fmi2FreeInstance")}
        self.component = None

    def start(self, values):
        """A new instance with the given start values and inputs, each set as its variable's
        type (Real, Integer or Boolean), initialised."""
        del _messages()[:]
        try:
            self.fmu.instantiate(callbacks=_CALLBACKS)
            self.component = self.fmu.component
            self.fmu.setupExperiment(startTime=0.0)
            self.fmu.enterInitializationMode()
            for kind, setter in (("Real", self.fmu.setReal), ("Integer", self.fmu.setInteger), ("Boolean", self.fmu.setBoolean)):
                names = [name for name in values if self.type[name] == kind]
                if names:
                    setter([self.vr[name] for name in names], [values[name] for name in names])
            self.fmu.exitInitializationMode()
        except Exception as error:
            self.free()
            raise RunFailed(f"{self.md.modelName}: {'; '.join(_messages()) or error}") from None

    def port(self, *names):
        """A (value references, values) pair of ctypes arrays for `names`."""
        return (fmi2ValueReference * len(names))(*(self.vr[n] for n in names)), (fmi2Real * len(names))()

    def call(self, function, *args):
        status = self.raw[function](self.component, *args)
        if status > 1:
            raise RunFailed(f"{self.md.modelName}: {function} returned {status}: {'; '.join(_messages())}")

    def free(self):
        if self.component is not None:
            self.raw["fmi2FreeInstance"](self.component)
            self.component = None


def _scratch():
    """Where this process unpacks FMUs: its Dask worker's own folder (which Dask removes),
    or, outside a worker, a private one removed when the process exits."""
    try:
        from distributed import get_worker
        return get_worker().local_directory
    except (ImportError, ValueError):
        return _private_folder().name


@functools.cache
def _private_folder():
    return tempfile.TemporaryDirectory(prefix="thermo-sweep-")


def loaded(name, data):
    """This thread's Fmu for these bytes, unpacked the first time they are seen."""
    key = (name, hashlib.sha256(data).hexdigest(), threading.get_ident())
    if key not in _LOADED:
        with _LOADING:
            _LOADED[key] = Fmu(name, data)
    return _LOADED[key]


def plant_response(plant, rig, fan, u_start, u, samples):
    """y of the rig from rest under (u_start, fan) with the heater at u, `samples` long,
    each read before the sample's input is applied."""
    plant.start(dict(rig, u_start=u_start, v_start=fan, u=u, v=fan))
    try:
        y_port, inputs = plant.port("y"), plant.port("u", "v")
        inputs[1][0], inputs[1][1] = u, fan
        y = np.empty(samples)
        for k in range(samples):
            plant.call("fmi2GetReal", y_port[0], 1, y_port[1])
            y[k] = y_port[1][0]
            plant.call("fmi2SetReal", inputs[0], 2, inputs[1])
            plant.call("fmi2DoStep", fmi2Real(k * T), fmi2Real(T), 1)
    finally:
        plant.free()
    return y


def rest_line_and_unit(plant, rig, fan, samples):
    """The rig at fan `fan`: its rest output `alpha + beta p` in the heating input p = u^2,
    and its response to a unit step of p at sample 0, `samples` long (the plant is affine
    in p at a fixed fan)."""
    rest = [plant_response(plant, rig, fan, u, u, 1)[0] for u in (0.0, U_MAX)]
    alpha, beta = rest[0], (rest[1] - rest[0]) / U_MAX ** 2
    return alpha, beta, (plant_response(plant, rig, fan, 0.0, U_MAX, samples) - alpha) / U_MAX ** 2


def closed_loop_run(plant, controller, rig, r, v, u_start, setting=None):
    """The loop as closed_loop.run_signals runs it (u read before the controller steps), on
    the rig, from rest at (u_start, v[0]), the controller started with the parameters of
    `setting` too. Returns y, u."""
    plant.start(dict(rig, u_start=u_start, v_start=v[0], u=u_start, v=v[0]))
    try:
        y_port, plant_in = plant.port("y"), plant.port("u", "v")
        plant.call("fmi2GetReal", y_port[0], 1, y_port[1])
        scheduled = "v" in controller.vr
        names = ("r", "y", "v") if scheduled else ("r", "y")
        start = dict(setting or {}, r=r[0], y=y_port[1][0], u_start=u_start, **({"v": v[0]} if scheduled else {}))
        controller.start(start)
        try:
            ctrl_in, u_port = controller.port(*names), controller.port("u")
            y, u = np.empty(len(r)), np.empty(len(r))
            for k in range(len(r)):
                plant.call("fmi2GetReal", y_port[0], 1, y_port[1])
                ctrl_in[1][0], ctrl_in[1][1] = r[k], y_port[1][0]
                if scheduled:
                    ctrl_in[1][2] = v[k]
                controller.call("fmi2SetReal", ctrl_in[0], len(names), ctrl_in[1])
                controller.call("fmi2GetReal", u_port[0], 1, u_port[1])
                controller.call("fmi2DoStep", fmi2Real(k * T), fmi2Real(T), 1)
                plant_in[1][0], plant_in[1][1] = u_port[1][0], v[k]
                plant.call("fmi2SetReal", plant_in[0], 2, plant_in[1])
                plant.call("fmi2DoStep", fmi2Real(k * T), fmi2Real(T), 1)
                y[k], u[k] = y_port[1][0], u_port[1][0]
        finally:
            controller.free()
    finally:
        plant.free()
    return y, u


def minimum_time(unit, alpha, beta, r0, r1, samples):
    """The minimum-time bound (s) of the step r0 -> r1 over `samples`, on a plant whose rest
    output is alpha + beta p and whose response to a unit step of the heating input p = u^2
    applied at sample 0 is `unit` (read before each sample's input, so unit[0] = 0).

    Between two inputs: no input enters the band before the heater held at its bound does
    (the plant's output rises with p), and the heater at its bound then held at the new
    setpoint's level (bang-then-hold, the best bang length) settles; in between, the fewest
    samples for which a linear program (scipy's HiGHS) finds p in [0, u_max^2], free for
    FREE samples after that sample and then held, that keeps y in the band from that sample
    to the end. The same program as fmu/design/src/bound.rs (which frees the input for 30 s;
    the two agree to a sample, test_sweep.py)."""
    from scipy.optimize import linprog

    p_max = U_MAX ** 2
    p0, p1 = (r0 - alpha) / beta, (r1 - alpha) / beta
    band = BAND * abs(r1 - r0)
    unit = unit[:samples]
    pulse = np.diff(unit, prepend=0.0)
    extreme = p_max if r1 > r0 else 0.0
    flat = r0 + unit * (extreme - p0)
    entered = np.flatnonzero(np.abs(flat - r1) <= band)
    if len(entered) == 0:
        return np.nan
    low = entered[0] - 1
    lengths = np.arange(0, samples)
    shifted = np.where(np.arange(samples)[None, :] >= lengths[:, None], unit[np.clip(np.arange(samples)[None, :] - lengths[:, None], 0, None)], 0.0)
    bangs = r0 + unit[None, :] * (extreme - p0) + shifted * (p1 - extreme)
    outside = np.abs(bangs - r1) > band
    last = np.where(outside.any(axis=1), samples - 1 - np.argmax(outside[:, ::-1], axis=1), -1) + 1
    high = int(last.min())
    if high >= samples:  # the step does not settle within the window, whatever the bang
        return np.nan

    def band_rows(settle, n, end):
        # y(k) = level(k) + influence(k) . p for k in [settle, end): p(j) free for j < n, p1 after.
        k = np.arange(settle, end)
        lags = k[:, None] - np.arange(n)[None, :]
        influence = np.where(lags >= 1, pulse[np.clip(lags, 0, samples - 1)], 0.0)
        held = np.where(k > n, unit[np.clip(k - n, 0, samples - 1)], 0.0) * (p1 - p0)
        level = r0 + held - influence.sum(axis=1) * p0
        return np.vstack([influence, -influence]), np.concatenate([r1 + band - level, band - r1 + level])

    def feasible(settle):
        # First on the rows up to RELAXED samples past the free span: infeasible there is
        # infeasible on all; a solution is checked on every row, and only if it leaves the
        # band later is the whole program solved.
        n = min(settle + FREE, samples)
        a, b = band_rows(settle, n, min(n + RELAXED, samples))
        relaxed = linprog(np.zeros(n), A_ub=a, b_ub=b, bounds=[(0.0, p_max)] * n, method="highs-ds")
        if relaxed.status != 0:
            return False
        a, b = band_rows(settle, n, samples)
        if np.all(a @ relaxed.x <= b + 1e-9):
            return True
        return linprog(np.zeros(n), A_ub=a, b_ub=b, bounds=[(0.0, p_max)] * n, method="highs-ds").status == 0

    # The bound is mostly a sample or two past the full heater's entry: search up from it,
    # doubling the stride, then halve what is left.
    stride = 1
    while low + stride < high and not feasible(low + stride):
        low, stride = low + stride, 2 * stride
    high = min(high, low + stride)
    while high - low > 1:
        middle = (low + high) // 2
        low, high = (low, middle) if feasible(middle) else (middle, high)
    return high * T


def pulse_start(v, first, end):
    """The first sample of the window [first, end) whose fan voltage is not its first's (end if none)."""
    moved = np.flatnonzero(v[first:end] != v[first])
    return first + int(moved[0]) if len(moved) else end


def judge_steps(y, u, v, windows, bounds):
    """Per step window (first, end, r0, r1): the measures before the window's fan pulse and
    the pulse's peak error after it."""
    rows = []
    for (first, end, r0, r1), bound in zip(windows, bounds):
        pulse = pulse_start(v, first, end)
        m = closed_loop.measures(y[first:pulse], r0, r1, tail=y[first:pulse])  # settling nan where it ends outside the band
        ratio = m["settling"] / bound
        rows.append(dict(r0=r0, r1=r1, bound=bound, settling=m["settling"], ratio=ratio, overshoot=m["overshoot"],
                         iae=float(m["iae"]), variation=float(np.sum(np.abs(np.diff(u[max(first - 1, 0):pulse])))),
                         pulse_peak=float(np.max(np.abs(y[pulse:end] - r1))) if pulse < end else 0.0,
                         passed=bool(np.isfinite(ratio) and ratio <= TARGET_RATIO and m["overshoot"] <= TARGET_OVERSHOOT)))
    return rows


def run_pair(fmus, rig_index, rig, scenario_index, scenario, settings=None):
    """Every controller on one rig and one scenario, each with its parameters in `settings`
    ({name: {parameter: value}}): one row per controller and step (one per controller, with
    the message, where the plant or the controller refuses)."""
    plant = loaded("HeatingPlant", fmus["HeatingPlant"])
    key = dict(rig=rig_index, scenario=scenario_index)
    fraction, v, windows = scenario
    fan = float(v[0])
    controllers = [name for name in fmus if name != "HeatingPlant"]
    try:
        alpha, beta, unit = rest_line_and_unit(plant, rig, fan, max(end - first for first, end, _, _ in windows))
        low, high = (alpha + beta * u ** 2 for u in HEATER_SPAN)
        on_rig = lambda f: low + f * (high - low)
        r = on_rig(fraction)
        windows = [(first, end, on_rig(f0), on_rig(f1)) for first, end, f0, f1 in windows]
        bounds = [minimum_time(unit, alpha, beta, r0, r1, pulse_start(v, first, end) - first) for first, end, r0, r1 in windows]
        u_start = float(np.sqrt(max(r[0] - alpha, 0.0) / beta))
    except RunFailed as error:
        return [dict(key, controller=name, step="", error=str(error)) for name in controllers]
    rows = []
    for name in controllers:
        try:
            y, u = closed_loop_run(plant, loaded(name, fmus[name]), rig, r, v, u_start, (settings or {}).get(name))
        except RunFailed as error:
            rows.append(dict(key, controller=name, step="", error=str(error)))
            continue
        for step, measures in enumerate(judge_steps(y, u, v, windows, bounds)):
            rows.append(dict(key, controller=name, step=step, fan=fan, error="", **measures))
    return rows


def run_chunk(fmus, pairs, rigs, seed, settings=None):
    """The rows of the (rig, scenario) pairs of one task, and its compute time (s)."""
    started = time.perf_counter()
    rows = []
    for i, j in pairs:
        rows.extend(dict(row, **rigs[i]) for row in run_pair(fmus, i, rigs[i], j, draw_scenario(seed, j), settings))
    return rows, time.perf_counter() - started


# --- The study ---------------------------------------------------------------------------

def controller_fmus(dist, controllers, skip=()):
    """{name: bytes}: the heating plant, the shipped controllers but those in `skip`, and
    those of a commissioned folder, named commissioned/<Name>."""
    dist = pathlib.Path(dist)
    chosen = [name for name in SHIPPED if name not in skip]
    missing = [str(dist / f"{name}.fmu") for name in ["HeatingPlant", *chosen] if not (dist / f"{name}.fmu").is_file()]
    if missing:
        raise SystemExit(f"error: {', '.join(missing)} missing: run `cargo xtask package` first, or give --dist")
    fmus = {name: (dist / f"{name}.fmu").read_bytes() for name in ["HeatingPlant", *chosen]}
    if controllers:
        found = [name for name in chosen if (pathlib.Path(controllers) / f"{name}.fmu").exists()]
        if not found:
            raise SystemExit(f"error: {controllers} holds none of {', '.join(f'{n}.fmu' for n in SHIPPED)}")
        fmus.update({f"commissioned/{name}": (pathlib.Path(controllers) / f"{name}.fmu").read_bytes() for name in found})
    return fmus


def study(fmus, rigs, scenarios, seed, client=None, chunk=CHUNK, on_result=None, settings=None):
    """Every (rig, scenario) pair in tasks of `chunk` pairs, on the Dask `client` (serially
    here without one), the controllers started with `settings` (as `run_pair`). Returns the
    rows sorted by rig, scenario, controller order and step, and the timing: wall time,
    tasks, the sum of the tasks' own compute time. `on_result(done, total)` is called as
    each task's result arrives."""
    pairs = [(i, j) for i in range(len(rigs)) for j in range(scenarios)]
    chunks = [pairs[k:k + chunk] for k in range(0, len(pairs), chunk)]
    started = time.perf_counter()
    if client is None:
        arriving = (run_chunk(fmus, pairs_of_task, rigs, seed, settings) for pairs_of_task in chunks)
    else:
        from distributed import as_completed
        shipped = client.scatter(fmus, broadcast=True)
        futures = [client.submit(run_chunk, shipped, pairs_of_task, {i: rigs[i] for i, _ in pairs_of_task}, seed, settings, pure=False)
                   for pairs_of_task in chunks]
        arriving = (future.result() for future in as_completed(futures))
    results = []
    with closed_loop.progress_bar(len(chunks), "task", "sweep") as progress:
        for result in arriving:
            results.append(result)
            progress.update()
            if on_result:
                on_result(len(results), len(chunks))
    order = {name: k for k, name in enumerate(fmus)}
    rows = sorted((row for rows, _ in results for row in rows),
                  key=lambda row: (row["rig"], row["scenario"], order[row["controller"]], -1 if row["step"] == "" else row["step"]))
    return rows, dict(wall=time.perf_counter() - started, tasks=len(chunks), compute=sum(t for _, t in results))


def connect(scheduler, workers, scratch):
    """A client of the cluster at `scheduler`, or of a new LocalCluster of `workers`
    single-threaded processes whose scratch space is `scratch`; this code sent to each
    worker, which imports it as it unpickles the first task."""
    import dask
    from distributed import Client
    if scheduler:
        client = Client(scheduler)
    else:  # the client owns the LocalCluster it starts, and closes it with itself
        with dask.config.set({"temporary-directory": str(scratch)}):  # not Dask's default, /tmp/dask-scratch-space
            client = Client(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0",
                            local_directory=str(scratch))
    # Not imported on upload (load=False): a LocalCluster's scheduler runs in this process,
    # and an import there would reload this module from the scheduler's folder.
    here = pathlib.Path(__file__).resolve().parent
    for module in ("closed_loop.py", "sweep.py"):
        client.upload_file(str(here / module), load=False)
    return client


COLUMNS = ("rig", "scenario", "controller", "step", "fan", "r0", "r1", *MEASURES, "passed", "error", *PHYSICAL)


def write_results(rows, path):
    """The rows as CSV, floats in full (repr), missing measures empty."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(COLUMNS)
        for row in rows:
            writer.writerow([_cell(row.get(c, "")) for c in COLUMNS])


def _cell(value):
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, float):
        return "" if np.isnan(value) else repr(float(value))
    return value


def runs_of(rows):
    """{(controller, rig, scenario): [rows]}."""
    runs = {}
    for row in rows:
        runs.setdefault((row["controller"], row["rig"], row["scenario"]), []).append(row)
    return runs


def summarise(rows, rigs, shipped, timing, args_text):
    """report.md's text: per controller the pass rate, quantiles, the worst rigs."""
    runs = runs_of(rows)
    controllers = list(dict.fromkeys(row["controller"] for row in rows))
    lines = [f"# Robustness study: {len(rigs)} rigs, {args_text}", "",
             f"Target per step: settled before the pulse, within {TARGET_RATIO:g} times the rig's minimum-time bound, "
             f"overshoot at most {TARGET_OVERSHOOT:g} %; a run passes when all {STEPS} steps do. "
             f"Wall time {timing['wall']:.1f} s for {timing['tasks']} tasks ({timing['compute']:.1f} s of compute in them).", "",
             "| controller | runs | refused | runs passed | steps passed | settling / bound p50, p90, p99, max | overshoot % p50, p90, max | total variation V p50, p90 |",
             "|---|---|---|---|---|---|---|---|"]
    for name in controllers:
        mine = [r for (c, _, _), r in runs.items() if c == name]
        refused = sum(1 for r in mine if r[0]["error"])
        steps = [s for r in mine for s in r if not s["error"]]
        ratio = np.array([s["ratio"] for s in steps], dtype=float)
        ratio = np.where(np.isnan(ratio), np.inf, ratio)
        overshoot = np.array([s["overshoot"] for s in steps])
        variation = np.array([s["variation"] for s in steps])
        passed = sum(1 for r in mine if all(s.get("passed") for s in r))
        q = lambda a, p: np.percentile(a, p, method="inverted_cdf") if len(a) else np.nan  # a value of a, inf included
        lines.append(f"| {name} | {len(mine)} | {refused} | {passed} ({100 * passed / len(mine):.1f} %) | "
                     f"{sum(s['passed'] for s in steps)}/{len(steps)} | "
                     + ", ".join(f"{q(ratio, p):.2f}" for p in (50, 90, 99, 100)) + " | "
                     + ", ".join(f"{q(overshoot, p):.1f}" for p in (50, 90, 100)) + " | "
                     + ", ".join(f"{q(variation, p):.2f}" for p in (50, 90)) + " |")
    lines += ["", "A step that does not settle before its pulse counts as an infinite ratio.", "",
              "## The worst rigs", "", "Per controller, the five runs with the largest settling ratio (parameters as factors of the population's centre):", ""]
    for name in controllers:
        worst = sorted(((max((np.inf if np.isnan(s["ratio"]) else s["ratio"]) for s in r), key) for key, r in runs.items()
                        if key[0] == name and not r[0]["error"]), reverse=True)[:5]
        lines += [f"### {name}", "", "| rig | scenario | worst ratio | " + " | ".join(PHYSICAL) + " |", "|---" * (3 + len(PHYSICAL)) + "|"]
        for ratio, (_, i, j) in worst:
            lines.append(f"| {i} | {j} | {ratio:.2f} | " + " | ".join(f"{rigs[i][p] / shipped[p]:.2f}" for p in PHYSICAL) + " |")
        lines.append("")
    refusals = [(key, r[0]["error"]) for key, r in runs.items() if r[0]["error"]]
    if refusals:
        lines += ["## Refused", "", *[f"- rig {i}, scenario {j}, {c}: {e}" for (c, i, j), e in refusals[:20]], ""]
    lines += ["![settling over the bound](ratios.png)", "", "![pass rate over each parameter](pass_by_parameter.png)", ""]
    return "\n".join(lines)


def figures(rows, rigs, shipped, out):
    """ratios.png (distribution of each step's settling over its bound, per controller) and
    pass_by_parameter.png (the share of runs passed over each parameter's factor)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    runs = runs_of(rows)
    controllers = list(dict.fromkeys(row["controller"] for row in rows))
    figure, axis = plt.subplots(figsize=(9, 5))
    bins = np.logspace(0, np.log10(20.0), 40)
    for name in controllers:
        ratio = np.array([r["ratio"] for r in rows if r["controller"] == name and not r["error"]], dtype=float)
        axis.hist(np.clip(np.nan_to_num(ratio, nan=20.0), 1.0, 20.0), bins=bins, histtype="step", label=name, linewidth=1.5)
    axis.axvline(TARGET_RATIO, color="k", linestyle="--", label=f"target {TARGET_RATIO:g}x")
    axis.set_xscale("log")
    axis.set_xlabel("settling time / the rig's minimum-time bound (unsettled at 20)")
    axis.set_ylabel("steps")
    axis.legend()
    axis.grid(True, which="both", alpha=0.3)
    figure.tight_layout()
    figure.savefig(out / "ratios.png", dpi=90)
    plt.close(figure)
    figure, axes = plt.subplots(3, 4, figsize=(13, 8), sharey=True)
    edges = np.linspace(1.0 - SPREAD, 1.0 + SPREAD, 7)
    for axis, parameter in zip(axes.flat, PHYSICAL):
        for name in controllers:
            factor, passed = [], []
            for (c, i, _), r in runs.items():
                if c == name:
                    factor.append(rigs[i][parameter] / shipped[parameter])
                    passed.append(all(s.get("passed") for s in r))
            which = np.clip(np.digitize(factor, edges) - 1, 0, len(edges) - 2)
            rate = [np.mean(np.array(passed)[which == b]) if np.any(which == b) else np.nan for b in range(len(edges) - 1)]
            axis.plot(0.5 * (edges[1:] + edges[:-1]), rate, marker="o", label=name)
        axis.set_title(parameter)
        axis.grid(True, alpha=0.3)
    axes.flat[-1].axis("off")
    axes.flat[0].legend(fontsize=7)
    figure.supxlabel("the parameter as a factor of the centre's value")
    figure.supylabel("runs passed")
    figure.tight_layout()
    figure.savefig(out / "pass_by_parameter.png", dpi=90)
    plt.close(figure)


def controller_settings(texts, fmus, parser):
    """{name: {parameter: value}} from `--set NAME.PARAMETER=VALUE` texts: NAME a controller
    of the study, PARAMETER one of its parameters (not u_start, the study's), VALUE read as
    the parameter's type; anything else is refused, naming what is wrong."""
    settings = {}
    for text in texts:
        target, equals, value = text.partition("=")
        name, dot, parameter = target.rpartition(".")
        if not (equals and dot and name and parameter):
            parser.error(f"--set {text}: not NAME.PARAMETER=VALUE")
        if name not in fmus or name == "HeatingPlant":
            parser.error(f"--set {text}: {name!r} is not a controller of this study ({', '.join(n for n in fmus if n != 'HeatingPlant')})")
        settable = {v.name: v for v in read_model_description(io.BytesIO(fmus[name])).modelVariables
                    if v.causality == "parameter" and v.type in ("Real", "Integer", "Boolean") and v.name != "u_start"}
        if parameter == "u_start":
            parser.error(f"--set {text}: u_start is the study's: each loop starts at rest at its first setpoint")
        if parameter not in settable:
            numeric = sorted(settable)
            parser.error(f"--set {text}: {parameter!r} is not a Real, Integer or Boolean parameter of {name} ({', '.join(numeric)})")
        kind = settable[parameter].type
        try:
            if kind == "Boolean":
                if value not in ("true", "false"):
                    raise ValueError("not true or false")
                parsed = value == "true"
            else:
                parsed = int(value) if kind == "Integer" else float(value)
                if not np.isfinite(parsed):
                    raise ValueError("not finite")
        except ValueError as error:
            parser.error(f"--set {text}: {value!r} is not a value of the {kind} parameter {parameter} ({error})")
        settings.setdefault(name, {})[parameter] = parsed
    return settings


def centre(shipped, path, parser):
    """The shipped values with those of the rig file at `path`, and the file's values of
    parameters not drawn (say `noise_std`); a file that is not a JSON object of the plant's
    parameter names and finite numbers is refused, naming what is wrong."""
    try:
        rig = json.loads(pathlib.Path(path).read_text())
    except (OSError, ValueError) as error:
        parser.error(f"--rig {path}: {error}")
    if not isinstance(rig, dict):
        parser.error(f"--rig {path}: not a JSON object")
    for name, value in rig.items():
        if name not in shipped:
            parser.error(f"--rig {path}: {name!r} is not a parameter of HeatingPlant.fmu ({', '.join(sorted(shipped))})")
        if name in ("u_start", "v_start"):
            parser.error(f"--rig {path}: {name} is the study's: each loop starts at rest at its first setpoint")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            parser.error(f"--rig {path}: {name} = {value!r} is not a finite number")
    values = {name: value if isinstance(value, int) and name == "seed" else float(value) for name, value in rig.items()}
    if "seed" in values and not isinstance(values["seed"], int):
        parser.error(f"--rig {path}: seed = {rig['seed']!r} is not a whole number")
    if values.pop("noise_std", 0.0):
        print(f"note: --rig {path}'s noise_std is left out: the study judges the loop without sensor noise (the judge's nominal "
              "condition), as a 2 % band on a noisy output would measure the noise", file=sys.stderr)
    return dict(shipped, **values), {name: value for name, value in values.items() if name not in PHYSICAL}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rigs", type=int, default=100)
    parser.add_argument("--scenarios", type=int, default=2)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", default="dist/sweep")
    parser.add_argument("--dist", default="dist", help="where HeatingPlant.fmu and the shipped controllers are")
    parser.add_argument("--controllers", metavar="DIR", help="also the controllers of a commissioned folder")
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="an existing Dask scheduler instead of a LocalCluster")
    parser.add_argument("--workers", type=int, default=os.cpu_count(), help="the LocalCluster's worker processes")
    parser.add_argument("--chunk", type=int, default=CHUNK, help="(rig, scenario) pairs per task")
    parser.add_argument("--spread", type=float, default=SPREAD, help="each parameter within +- this share of the centre's value")
    parser.add_argument("--rig", metavar="FILE", help="the population's centre: a JSON object of the heating plant's parameters "
                        "(commission's --rig file; missing keys keep the shipped values)")
    parser.add_argument("--skip", action="append", default=[], choices=SHIPPED, metavar="NAME",
                        help="leave out this controller (repeatable; the MPC costs six times the others a step)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME.PARAMETER=VALUE", dest="settings",
                        help="start controller NAME with this parameter (repeatable): MpcController.move_weight=3")
    parser.add_argument("--serial", action="store_true", help="in this process, without Dask")
    args = parser.parse_args()
    for name in ("rigs", "scenarios", "chunk", "workers"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be at least 1")
    if not 0.0 <= args.spread < 1.0:
        parser.error("--spread must be in [0, 1)")
    if len(set(args.skip)) == len(SHIPPED):
        parser.error("--skip leaves no controller")
    fmus = controller_fmus(args.dist, args.controllers, args.skip)
    settings = controller_settings(args.settings, fmus, parser)
    shipped, fixed = plant_defaults(pathlib.Path(args.dist) / "HeatingPlant.fmu"), {}
    if args.rig:
        shipped, fixed = centre(shipped, args.rig, parser)
    rigs = draw_rigs(args.rigs, args.seed, shipped, args.spread, fixed)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="thermo-sweep-dask-") as scratch:
        client = None if args.serial else connect(args.scheduler, args.workers, scratch)
        try:
            workers = 1 if client is None else len(client.scheduler_info()["workers"])
            rows, timing = study(fmus, rigs, args.scenarios, args.seed, client=client, chunk=args.chunk, settings=settings)
        finally:
            if client is not None:
                client.close()
    write_results(rows, out / "results.csv")
    where = "serially" if args.serial else (f"on {args.scheduler}" if args.scheduler else f"on a LocalCluster of {args.workers} workers")
    tuned = "".join(f", {name}.{p}={v}" for name, values in settings.items() for p, v in values.items())
    report = summarise(rows, rigs, shipped, timing, f"{args.scenarios} scenario(s) each, seed {args.seed}, spread {args.spread:g} around {args.rig or 'the shipped plant'}{tuned}, {where}")
    figures(rows, rigs, shipped, out)
    (out / "report.md").write_text(report)
    print(report.split("\n## ")[0])
    overhead = (timing["wall"] * workers - timing["compute"]) / timing["tasks"]
    print(f"{timing['tasks']} tasks, {timing['wall']:.1f} s wall, {timing['compute']:.1f} s compute; overhead {overhead * 1000:.0f} ms a task")
    print(f"written to {out}")


if __name__ == "__main__":
    import sweep  # the tasks as sweep.<name>, as the workers import them
    sweep.main()
