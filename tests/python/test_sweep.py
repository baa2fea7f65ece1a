"""examples/sweep.py, the robustness study on Dask: its bound against the Rust judge's and a
plain bisection, its fast loop against fmpy's own API, and the same rows from a serial run,
a LocalCluster, a scheduler with two worker processes, and that cluster with a worker
killed mid-study; a rig the plant refuses is a row with the plant's message."""

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from scipy.optimize import linprog

from conftest import DIST, ROOT

sys.path.insert(0, str(ROOT / "examples"))
import closed_loop  # noqa: E402
import sweep  # noqa: E402

SEED = 7
# The study the distributed runs are checked on: 12 rigs, 2 scenarios, tasks of 3 pairs.
# The PID and the multiple-model controller only: the MPC (six times their cost a step) runs
# in the command's test, and the rows do not depend on which controllers are in the study.
RIGS, SCENARIOS, CHUNK = 12, 2, 3


@pytest.fixture(scope="module")
def shipped():
    return sweep.plant_defaults(DIST / "HeatingPlant.fmu")


@pytest.fixture(scope="module")
def fmus():
    every = sweep.controller_fmus(DIST, None)
    return {name: every[name] for name in ("HeatingPlant", "PidController", "MultipleModelController")}


@pytest.fixture(scope="module")
def serial(fmus, shipped):
    rigs = sweep.draw_rigs(RIGS, SEED, shipped)
    rows, _ = sweep.study(fmus, rigs, SCENARIOS, SEED, chunk=CHUNK)
    return rigs, rows


def csv_text(rows, tmp_path, name):
    path = tmp_path / name
    sweep.write_results(rows, path)
    return path.read_text()


def test_the_bound_is_the_rust_judges_on_the_shipped_plant_and_a_plain_bisections_on_rigs(tmp_path, fmus, shipped):
    # The Rust judge's minimum-time bound (fmu/design/src/bound.rs, 30 s free after the
    # settling sample) of its four steps at 3.8 V over 150 s windows, against the study's
    # (10 s free): within a sample.
    subprocess.run(["cargo", "run", "--release", "--quiet", "-p", "closed-loop", "--bin", "judge", "--", "--dist", str(DIST),
                    "--out", str(tmp_path)], cwd=ROOT, check=True, capture_output=True, timeout=600)
    report = json.loads((tmp_path / "judge.json").read_text())
    plant = sweep.loaded("HeatingPlant", fmus["HeatingPlant"])

    alpha, beta, unit = sweep.rest_line_and_unit(plant, {}, report["fan"], 1500)
    for r0, r1, _, minimum, _ in report["bounds"]:
        assert abs(sweep.minimum_time(unit, alpha, beta, r0, r1, 1500) - minimum["settling_time"]) <= 1.0001 * sweep.T, (r0, r1)

    # On drawn rigs, the study's search (up from the full heater's entry, a relaxed program
    # first) against a plain bisection of the whole program over [0, the bang-then-hold's].
    def plain(unit, r0, r1, samples):
        p0, p1, p_max, band = (r0 - alpha) / beta, (r1 - alpha) / beta, sweep.U_MAX ** 2, sweep.BAND * abs(r1 - r0)
        pulse = np.diff(unit[:samples], prepend=0.0)

        def feasible(settle):
            n = settle + sweep.FREE
            k = np.arange(settle, samples)
            lags = k[:, None] - np.arange(n)[None, :]
            influence = np.where(lags >= 1, pulse[np.clip(lags, 0, samples - 1)], 0.0)
            level = r0 + np.where(k > n, unit[np.clip(k - n, 0, samples - 1)], 0.0) * (p1 - p0) - influence.sum(axis=1) * p0
            a, b = np.vstack([influence, -influence]), np.concatenate([r1 + band - level, band - r1 + level])
            return linprog(np.zeros(n), A_ub=a, b_ub=b, bounds=[(0.0, p_max)] * n, method="highs").status == 0

        low, high = 0, samples - sweep.FREE - 1
        assert feasible(high)
        while high - low > 1:
            middle = (low + high) // 2
            low, high = (low, middle) if feasible(middle) else (middle, high)
        return high * sweep.T

    for rig in sweep.draw_rigs(2, SEED, shipped):
        alpha, beta, unit = sweep.rest_line_and_unit(plant, rig, 4.0, 700)
        for f0, f1 in ((0.2, 0.8), (0.7, 0.4)):
            r0, r1 = (alpha + beta * (sweep.HEATER_SPAN[0] ** 2 + f * (sweep.HEATER_SPAN[1] ** 2 - sweep.HEATER_SPAN[0] ** 2)) for f in (f0, f1))
            assert sweep.minimum_time(unit, alpha, beta, r0, r1, 700) == pytest.approx(plain(unit, r0, r1, 700), abs=1e-9), (rig, r0, r1)


def test_the_studys_loop_setpoints_and_measures_are_fmpys_and_closed_loops(fmus, shipped):
    # On the shipped plant (spread 0):
    rig = sweep.draw_rigs(1, SEED, shipped, spread=0.0)[0]
    assert rig == {name: shipped[name] for name in sweep.PHYSICAL}
    fraction, v, windows = sweep.draw_scenario(SEED, 0)
    fan = v[0]
    # - its setpoints are fractions of the range the plant holds at rest with 0.3 to 1.9 V
    #   of heater: y is affine in p = u^2 there, so fraction f of it is held by
    #   u^2 = 0.3^2 + f (1.9^2 - 0.3^2), by closed_loop's formula from the plant's parameters;
    rows = sweep.run_pair(fmus, 0, rig, 0, (fraction, v, windows))
    for row, (_, _, f0, f1) in zip(rows, windows):
        for r, f in ((row["r0"], f0), (row["r1"], f1)):
            assert closed_loop.heater_voltage_at_rest(DIST, r, fan) == pytest.approx(np.sqrt(0.09 + f * (3.61 - 0.09)), abs=1e-9)
    # - its raw-ctypes loop gives the y and u of closed_loop.run_signals (fmpy's FMU2Slave
    #   API) bit for bit;
    low = rows[0]["r0"] - windows[0][2] * (rows[0]["r1"] - rows[0]["r0"]) / (windows[0][3] - windows[0][2])
    span = (rows[0]["r1"] - rows[0]["r0"]) / (windows[0][3] - windows[0][2])
    r = low + fraction * span
    volts = [(first, end, low + f0 * span, low + f1 * span) for first, end, f0, f1 in windows]
    u_start = closed_loop.heater_voltage_at_rest(DIST, r[0], fan)
    plant = sweep.loaded("HeatingPlant", fmus["HeatingPlant"])
    for name in ("PidController", "MultipleModelController"):
        columns = closed_loop.run_signals(DIST, name, r, v, u_start, fan)
        y, u = sweep.closed_loop_run(plant, sweep.loaded(name, fmus[name]), rig, r, v, u_start)
        assert np.array_equal(y, columns[:, 3]) and np.array_equal(u, columns[:, 4]), name
        # - and its step measures are closed_loop.measures' on each step's part before the
        #   fan pulse, its total variation closed_loop.judge's there.
        for measured, (first, end, r0, r1) in zip(sweep.judge_steps(y, u, v, volts, [10.0] * len(volts)), volts):
            pulse = first + int(np.flatnonzero(v[first:end] != fan)[0])
            m = closed_loop.measures(y[first:pulse], r0, r1, y[pulse - 50:pulse])
            assert measured["settling"] == pytest.approx(m["settling"], abs=1e-9) and measured["ratio"] == pytest.approx(m["settling"] / 10.0)
            assert measured["overshoot"] == pytest.approx(m["overshoot"], abs=1e-9)
            assert measured["iae"] == pytest.approx(m["iae"], rel=1e-12)
            expected = closed_loop.judge(columns[:pulse], [(first, pulse, r0, r1)])[0]["variation"]
            assert measured["variation"] == pytest.approx(expected, rel=1e-12)
            assert measured["pulse_peak"] == pytest.approx(np.max(np.abs(y[pulse:end] - r1)))
    # - a controller's settings (--set) start it as fmpy's API sets them: a Real and an
    #   Integer parameter, bit for bit; and they reach it (the run differs from the shipped one).
    name, reals, integers = "MultipleModelController", {"reference_time": 3.0}, {"scheduling": 1}
    columns = closed_loop.run_signals(DIST, name, r, v, u_start, fan, reals=reals, integers=integers)
    y, u = sweep.closed_loop_run(plant, sweep.loaded(name, fmus[name]), rig, r, v, u_start, dict(reals, **integers))
    assert np.array_equal(y, columns[:, 3]) and np.array_equal(u, columns[:, 4])
    assert not np.array_equal(u, closed_loop.run_signals(DIST, name, r, v, u_start, fan)[:, 4])


def test_a_study_on_a_local_cluster_equals_the_serial_run(serial, fmus, tmp_path):
    rigs, rows = serial
    assert len(rows) == RIGS * SCENARIOS * 2 * sweep.STEPS and not any(row["error"] for row in rows)
    client = sweep.connect(None, 2, tmp_path / "scratch")
    try:
        distributed, timing = sweep.study(fmus, rigs, SCENARIOS, SEED, client=client, chunk=CHUNK)
    finally:
        client.close()
    assert timing["tasks"] == RIGS * SCENARIOS // CHUNK
    assert csv_text(distributed, tmp_path, "cluster.csv") == csv_text(rows, tmp_path, "serial.csv")


# The cluster's workers and their threads: the second runs two tasks at once.
WORKERS = {"worker1": 1, "worker2": 2}


@pytest.fixture
def cluster(tmp_path):
    """A `dask scheduler` and two `dask worker` processes (WORKERS) on loopback, each started
    here and stopped at the end: (address, {name: process})."""
    dask = pathlib.Path(sys.executable).parent / "dask"
    scheduler_file = tmp_path / "scheduler.json"
    # Each process's scratch space in the test's folder, not Dask's default /tmp/dask-scratch-space.
    env = dict(os.environ, DASK_TEMPORARY_DIRECTORY=str(tmp_path / "scratch"))
    processes = {"scheduler": subprocess.Popen([str(dask), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                                "--scheduler-file", str(scheduler_file)], cwd=tmp_path, env=env,
                                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)}
    deadline = time.monotonic() + 60
    while not scheduler_file.exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert scheduler_file.exists(), "the scheduler did not start"
    for name, threads in WORKERS.items():
        folder = tmp_path / name
        folder.mkdir()
        processes[name] = subprocess.Popen([str(dask), "worker", "--scheduler-file", str(scheduler_file), "--nthreads", str(threads),
                                            "--no-nanny", "--no-dashboard", "--host", "127.0.0.1", "--local-directory", str(folder),
                                            "--name", name], cwd=tmp_path, env=env,
                                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    address = json.loads(scheduler_file.read_text())["address"]
    from distributed import Client
    with Client(address) as probe:
        probe.wait_for_workers(2, timeout=60)
    yield address, processes
    for name in ("worker1", "worker2", "scheduler"):  # the workers first: without a scheduler they wait for one
        process = processes[name]
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGTERM)
            try:
                process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait(timeout=20)


def test_a_study_through_a_scheduler_and_two_worker_processes_equals_it(serial, fmus, cluster, tmp_path):
    rigs, rows = serial
    address, _ = cluster
    client = sweep.connect(address, None, None)
    try:
        assert len(client.scheduler_info()["workers"]) == 2
        distributed, _ = sweep.study(fmus, rigs, SCENARIOS, SEED, client=client, chunk=CHUNK)
        # Each worker unpacked each FMU once a thread (from the scattered bytes), not once a task.
        unpacked = client.run(lambda: [key[0] for key in sweep._LOADED])
        threads = {info["name"]: info["nthreads"] for info in client.scheduler_info()["workers"].values()}
    finally:
        client.close()
    assert csv_text(distributed, tmp_path, "cluster.csv") == csv_text(rows, tmp_path, "serial.csv")
    assert sorted(threads.values()) == [1, 2]
    for names in unpacked.values():
        assert set(names) == set(fmus) and all(names.count(name) <= 2 for name in fmus), unpacked


def test_a_worker_killed_mid_study_loses_no_result(serial, fmus, cluster, tmp_path):
    rigs, rows = serial
    address, processes = cluster
    killed = []

    def kill_once(done, total):
        if done == 1 and not killed:
            os.killpg(processes["worker1"].pid, signal.SIGKILL)
            killed.append(done)

    client = sweep.connect(address, None, None)
    try:
        distributed, _ = sweep.study(fmus, rigs, SCENARIOS, SEED, client=client, chunk=CHUNK, on_result=kill_once)
        left = len(client.scheduler_info()["workers"])
    finally:
        client.close()
    assert killed and processes["worker1"].wait(timeout=30) == -signal.SIGKILL and left == 1
    assert csv_text(distributed, tmp_path, "cluster.csv") == csv_text(rows, tmp_path, "serial.csv")


LOADED_BY_THREADS = """
import pathlib, sys, threading
sys.path.insert(0, sys.argv[1])
import sweep
names = ("HeatingPlant", "PidController", "MultipleModelController", "NarmaxPlant")
data = {name: pathlib.Path(sys.argv[2], f"{name}.fmu").read_bytes() for name in names}
start, loaded, failed = threading.Barrier(4), [], []
def load():
    start.wait()
    for name in names:
        try:
            loaded.append(sweep.loaded(name, data[name]).md.modelName)
        except Exception as error:
            failed.append(repr(error))
threads = [threading.Thread(target=load) for _ in range(4)]
[thread.start() for thread in threads]
[thread.join() for thread in threads]
print(len(loaded), "loaded", failed)
"""


def test_fmus_loaded_by_several_threads_of_a_fresh_process_at_once_all_load():
    # A Dask worker runs tasks on several threads, each loading its own instances of the
    # FMUs (sweep.loaded); in a fresh worker the first loads come at once. Each of 4 threads
    # loads 4 FMUs: all 16 load. (Before loading was made one thread at a time, 3 of the 16
    # failed with FileNotFoundError, in each of two runs: the threads' first calls had made
    # two private folders and let one go, with the FMUs unpacked in it.)
    run = subprocess.run([sys.executable, "-c", LOADED_BY_THREADS, str(ROOT / "examples"), str(DIST)], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and run.stdout == "16 loaded []\n", run.stdout + run.stderr


def test_a_rig_the_plant_refuses_is_a_failure_with_its_message_and_the_study_goes_on(fmus, shipped):
    rigs = sweep.draw_rigs(3, SEED, shipped)
    rigs[1] = dict(rigs[1], C=0.0)
    rows, _ = sweep.study(fmus, rigs, 1, SEED, chunk=1)
    refused = [row for row in rows if row["rig"] == 1]
    assert [row["controller"] for row in refused] == ["PidController", "MultipleModelController"]
    assert all(row["error"] == "HeatingPlant: fmi2ExitInitializationMode: C = 0: must be positive" for row in refused), refused
    assert [row["rig"] for row in rows if not row["error"]] == [0] * 2 * sweep.STEPS + [2] * 2 * sweep.STEPS


def test_the_command_writes_the_same_results_on_one_worker_and_two_and_a_report_that_counts_them(tmp_path):
    outputs = []
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        result = subprocess.run([sys.executable, str(ROOT / "examples" / "sweep.py"), "--rigs", "3", "--scenarios", "1", "--seed", "3",
                                 "--workers", str(workers), "--chunk", "1", "--dist", str(DIST), "--out", str(out)],
                                cwd=tmp_path, capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, result.stdout + result.stderr
        outputs.append(out)
    first, second = ((out / "results.csv").read_text() for out in outputs)
    assert first == second
    import csv
    rows = list(csv.DictReader(open(outputs[0] / "results.csv")))
    assert {row["controller"] for row in rows} == set(sweep.SHIPPED) and len(rows) == 3 * 3 * sweep.STEPS
    report = (outputs[0] / "report.md").read_text()
    for name in sweep.SHIPPED:
        runs = {}
        for row in rows:
            if row["controller"] == name:
                ratio = float(row["ratio"]) if row["ratio"] else np.inf
                ok = ratio <= sweep.TARGET_RATIO and float(row["overshoot"]) <= sweep.TARGET_OVERSHOOT
                assert ok == (row["passed"] == "1"), row
                runs.setdefault(row["rig"], []).append(ok)
        passed = sum(all(steps) for steps in runs.values())
        assert f"| {name} | 3 | 0 | {passed} ({100 * passed / 3:.1f} %) |" in report, report
    for figure in ("ratios.png", "pass_by_parameter.png"):
        assert (outputs[0] / figure).stat().st_size > 10_000
    assert not list(tmp_path.glob("**/dask-scratch*"))


def test_a_commissioned_folder_adds_its_controllers_by_name_and_a_folder_without_any_is_refused(tmp_path, fmus, shipped):
    import shutil

    folder = tmp_path / "commissioned"
    folder.mkdir()
    shutil.copy(DIST / "PidController.fmu", folder)
    chosen = sweep.controller_fmus(DIST, folder, skip=("MpcController",))
    assert list(chosen) == ["HeatingPlant", "PidController", "MultipleModelController", "commissioned/PidController"]
    # The same FMU under two names gives the same rows.
    rows, _ = sweep.study({name: chosen[name] for name in ("HeatingPlant", "PidController", "commissioned/PidController")},
                          sweep.draw_rigs(1, SEED, shipped), 1, SEED)
    strip = lambda name: [{k: v for k, v in row.items() if k != "controller"} for row in rows if row["controller"] == name]
    assert strip("PidController") == strip("commissioned/PidController") and len(strip("PidController")) == sweep.STEPS
    with pytest.raises(SystemExit, match="holds none of PidController.fmu, MultipleModelController.fmu, MpcController.fmu"):
        sweep.controller_fmus(DIST, tmp_path / "empty")


def test_a_rig_file_centres_the_population_and_a_bad_one_is_refused_by_name(tmp_path):
    # Rig i is the same draw around any centre: its factor of the centre's C is the same.
    (tmp_path / "light.json").write_text('{"C": 30, "noise_std": 0.004}')
    outputs = {}
    for name, extra in (("shipped", []), ("light", ["--rig", str(tmp_path / "light.json")])):
        out = tmp_path / name
        result = subprocess.run([sys.executable, str(ROOT / "examples" / "sweep.py"), "--rigs", "2", "--scenarios", "1", "--serial",
                                 "--skip", "MpcController", "--skip", "MultipleModelController", "--dist", str(DIST), "--out", str(out), *extra],
                                capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, result.stderr
        # The noise is left out, said so: the study judges the noise-free loop.
        assert ("noise_std is left out" in result.stderr) == (name == "light"), result.stderr
        import csv
        outputs[name] = list(csv.DictReader(open(out / "results.csv")))
    shipped = sweep.plant_defaults(DIST / "HeatingPlant.fmu")
    for a, b in zip(outputs["shipped"], outputs["light"]):
        assert float(b["C"]) / 30 == pytest.approx(float(a["C"]) / shipped["C"], rel=1e-12)
        assert b["G"] == a["G"]
    assert "around" in (tmp_path / "light" / "report.md").read_text().splitlines()[0]
    for text, message in (('{"C": 30, "Cx": 1}', "'Cx' is not a parameter of HeatingPlant.fmu"), ('{"C": "30"}', "C = '30' is not a finite number"),
                          ('{"u_start": 1}', "u_start is the study's"), ("[30]", "not a JSON object"),
                          ('{"seed": 1.5}', "seed = 1.5 is not a whole number")):
        (tmp_path / "bad.json").write_text(text)
        result = subprocess.run([sys.executable, str(ROOT / "examples" / "sweep.py"), "--rig", str(tmp_path / "bad.json"), "--dist", str(DIST),
                                 "--out", str(tmp_path / "bad")], capture_output=True, text=True, timeout=60)
        assert result.returncode == 2 and message in result.stderr, (text, result.stderr)
        assert not (tmp_path / "bad").exists()
    # A controller's setting that is not one is refused the same way, naming it.
    for setting, message in (("MpcController.nope=1", "'nope' is not a Real, Integer or Boolean parameter of MpcController (disturbance_time_constant, "),
                             ("MpcController.horizon=2.5", "'2.5' is not a value of the Integer parameter horizon"),
                             ("PidController.move_weight=1", "'PidController' is not a controller of this study (MultipleModelController, MpcController)"),
                             ("MpcController.u_start=1", "u_start is the study's")):
        result = subprocess.run([sys.executable, str(ROOT / "examples" / "sweep.py"), "--skip", "PidController", "--set", setting, "--dist", str(DIST),
                                 "--out", str(tmp_path / "bad")], capture_output=True, text=True, timeout=60)
        assert result.returncode == 2 and message in result.stderr, (setting, result.stderr)
        assert not (tmp_path / "bad").exists()


def test_on_the_shipped_plant_the_multiple_model_controller_settles_random_steps_near_the_bound(fmus, shipped):
    # Off the judge's four steps, on scenarios no design saw (seed 5: fans 3.5 to 4.5 V,
    # setpoints across the range): every step of ten scenarios within 2 times the bound, at
    # most 0.5 % overshoot, and at 1.3 times at the median (docs/control.md measured 1.16 at
    # p50 and 1.90 at worst over forty; the MPC there went past 2 % overshoot on 24 steps of
    # 120, which this test does not hold it to).
    rig = sweep.draw_rigs(1, 5, shipped, spread=0.0)
    mine = {name: fmus[name] for name in ("HeatingPlant", "MultipleModelController")}
    rows, _ = sweep.study(mine, rig, 10, 5, chunk=10)
    assert len(rows) == 10 * sweep.STEPS and not any(row["error"] for row in rows)
    ratios = np.array([row["ratio"] for row in rows])
    assert np.all(ratios <= 2.0) and np.median(ratios) <= 1.3, ratios
    assert max(row["overshoot"] for row in rows) <= 0.5, rows
