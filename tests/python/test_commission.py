"""`cargo xtask commission` end to end on an emulated rig the factory set was not made for
(0.6 times the heat capacity, a 1.2 s sensor, the rig's sensor noise): the rig's FMUs,
logs and report are written, every parameter file names the rig, the multiple model
validates at under half the single model's error, the commissioned controllers beat the
factory's on that rig step by step, the exit code agrees with the report's verdict, the
Python driver (examples/commission.py) writes the same logs from the written plan and the
same command from them designs the same files, and from the six logs of `cargo xtask
identify` it designs a set."""

import contextlib
import json
import os
import subprocess
import sys
import threading
import time
import zipfile

import numpy as np
import pytest

from conftest import DIST, ROOT
from reference_rig import JUDGE_FAN, JUDGE_FRACTIONS, overshoot_on_the_reference_rig, parameters, rest_range, tried_weights

RIG = {"C": 30.0, "tau_sensor": 1.2, "noise_std": 0.005}
FMUS = ["HeatingPlant", "NarmaxPlant", "PidController", "MultipleModelController", "MpcController"]
LOGS = ["estimation.csv", "validation.csv"] + [f"regime{i}.csv" for i in range(1, 5)]


# Commissioning refuses root unless told; the suite may run as root (CI does).
ROOT_ALLOWED = ["--allow-root"] if os.geteuid() == 0 else []


def commission(tmp_path, out, *extra):
    rig = tmp_path / "rig.json"
    rig.write_text(json.dumps(RIG))
    return subprocess.run(["cargo", "xtask", "commission", "--rig", str(rig), "--out", str(out), "--factory", str(DIST), *ROOT_ALLOWED, *extra],
                          cwd=ROOT, capture_output=True, text=True, timeout=900)


# The light rig's experiments are a quarter of the paper's plan (2,500 samples; the shaped
# validations 1,500): 16 x 2500 + 12 x 1500 = 58,000 samples. docs/commissioning.md measures
# this rig there: every target met, the multiple model's validation NRMSE 0.0098 against
# the single model's 0.0696. The whole plan's length is the command's default, checked by
# the plan it writes (test_the_plan_has_the_experiments_length_asked_for).
PLAN = ("--samples", "2500")


@pytest.fixture(scope="module")
def commissioned(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("commission")
    out = tmp / "light"
    return commission(tmp, out, *PLAN), out, tmp


def nominal(report, controller):
    return next(r for r in report["rows"] if r["controller"] == controller and r["condition"] == "nominal")["windows"]


def test_the_rigs_fmus_logs_and_report_are_written_naming_the_rig(commissioned):
    run, out, _ = commissioned
    assert run.returncode in (0, 1), run.stderr
    for name in FMUS:
        assert (out / f"{name}.fmu").is_file(), name
    for name in LOGS:
        header = (out / "logs" / name).read_text().splitlines()[0]
        assert header.startswith("time,u,v,y"), (name, header)
    for name in FMUS[1:]:
        source = parameters(out / f"{name}.fmu")["source"]
        assert "by `cargo xtask commission` (C=30 tau_sensor=1.2, sensor noise 0.005 V)" in source, (name, source)
    report = (out / "report.md").read_text()
    assert "Rig parameters that differ from the factory plant: C=30, tau_sensor=1.2" in report
    for figure in ("fig3_identification_data.png", "fig8_validation.png", "fig5_validity_functions.png"):
        assert f"](identification/{figure})" in report and (out / "identification" / figure).stat().st_size > 10_000, figure
    for figure in ("acceptance/steps.png", "factory/steps.png"):
        assert f"]({figure})" in report and (out / figure).stat().st_size > 10_000, figure
    # On this rig the commissioned set meets every target (issue 20), and the exit code
    # is the report's verdict.
    assert "Every target is met." in report and run.returncode == 0, (report, run.stderr)


OTHER_RIGS = {
    # The heater 0.6 times the shipped plant's, the loss 0.7 times, and twice its delay.
    "weak": {"G": 15.0, "U": 0.7, "tau_u": 0.6, "noise_std": 0.005},
    # Issue 20's: 1.9 times the heat capacity, a 3 s sensor (2.5 times) and twice the delay.
    "issue 20's": {"C": 75.0, "G": 19.0, "U": 0.8, "tau_sensor": 3.0, "tau_u": 0.6, "noise_std": 0.004},
}


@pytest.mark.parametrize("name", OTHER_RIGS)
def test_on_rigs_of_other_physics_the_commissioned_controllers_meet_every_target(tmp_path, name):
    # End to end at real time off, each rig 30 to 90 % off the shipped plant in other
    # parameters, with its own sensor noise: the multiple model validates at under half the
    # single model's error, and the commissioned controllers meet every nominal target on
    # the rig (the judge on the rig's physics); the exit code is the verdict. On issue 20's
    # rig the MPC at the factory's move weight overshot step 2 by 2.6 %: the weight is now
    # chosen on the rig's reference model, and an oracle in numpy and fmpy finds the
    # overshoots the command says it found for each weight it tried.
    rig = tmp_path / "rig.json"
    rig.write_text(json.dumps(OTHER_RIGS[name]))
    out = tmp_path / "out"
    # Half the paper's plan (5,000 samples an experiment), where docs/commissioning.md
    # measured both rigs meeting every target, in half the time.
    run = subprocess.run(["cargo", "xtask", "commission", "--rig", str(rig), "--out", str(out), "--factory", str(DIST), "--host-only", "--samples", "5000", *ROOT_ALLOWED],
                         cwd=ROOT, capture_output=True, text=True, timeout=900)
    report = (out / "report.md").read_text()
    verdict = report.split("## Verdict")[1]
    assert "Every target is met." in verdict and run.returncode == 0, (run.returncode, verdict)
    source = parameters(out / "NarmaxPlant.fmu")["source"]
    multiple = float(source.split("validation NRMSE ")[1].split(" ")[0])
    single = float(source.split("(single ARMAX: ")[1].split(")")[0])
    assert multiple <= 0.5 * single, source
    tried = tried_weights(out / "MpcController.fmu")
    assert tried[-1][0] == parameters(out / "MpcController.fmu")["move_weight"], tried
    for weight, overshoot in tried:
        # The source text rounds to 0.1 %.
        assert abs(overshoot_on_the_reference_rig(out, weight) - overshoot) <= 0.06, (weight, overshoot)


def test_the_commissioned_multiple_model_validates_at_under_half_the_single_models_error(commissioned):
    _, out, _ = commissioned
    source = parameters(out / "NarmaxPlant.fmu")["source"]
    # "... validation NRMSE 0.0043 (single ARMAX: 0.0545)."
    multiple = float(source.split("validation NRMSE ")[1].split(" ")[0])
    single = float(source.split("(single ARMAX: ")[1].split(")")[0])
    assert multiple <= 0.5 * single, source


def test_the_commissioned_controllers_beat_the_factory_set_on_the_rig(commissioned):
    _, out, _ = commissioned
    mine = json.loads((out / "acceptance" / "judge.json").read_text())
    factory = json.loads((out / "factory" / "judge.json").read_text())
    # The same rig, bounds and SIMC in both runs.
    assert mine["bounds"] == factory["bounds"]
    for controller in ("multiple model (shipped)", "MPC (shipped)"):
        for m, f in zip(nominal(mine, controller), nominal(factory, controller)):
            assert m["step"]["settling_time"] < f["step"]["settling_time"], (controller, m, f)
            assert m["step"]["overshoot_percent"] <= 2.0, (controller, m)
            assert abs(m["step"]["steady_state_error_percent"]) < 0.5, (controller, m)


def test_the_factory_mpc_given_the_commissioned_parameter_file_is_the_commissioned_mpc(commissioned):
    # A lab that keeps the factory's MpcController.fmu points its parameter_file at the
    # commissioned set (the commissioned FMU's resources/parameters.json, its rig's move
    # weight and prediction model in it): on the same inputs it decides, bit for bit, as
    # the commissioned FMU does, and not as the factory's own set does.
    from slave import Slave
    _, out, tmp = commissioned
    commissioned_set = tmp / "commissioned_mpc.json"
    commissioned_set.write_text(json.dumps(parameters(out / "MpcController.fmu")))

    def decisions(fmu, strings):
        c = Slave(fmu, set_inputs=False, strings=strings, reals={"u_start": 0.8, "v": 3.8})
        us = []
        for k in range(300):
            c.set(r=1.6 if k < 150 else 1.4, y=1.3 + 0.001 * k, v=3.8)
            us.append(c.get("u")[0])
            c.step(0.1)
        c.close()
        return us

    ours = decisions(out / "MpcController.fmu", {})
    assert decisions(DIST / "MpcController.fmu", {"parameter_file": str(commissioned_set)}) == ours
    assert decisions(DIST / "MpcController.fmu", {}) != ours


def python_driver(plan, logs):
    return subprocess.run([sys.executable, str(ROOT / "examples" / "commission.py"), "--plan", str(plan), "--logs", str(logs), "--fmu", str(DIST / "HwBridge.fmu")],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)


def test_the_python_driver_writes_the_same_logs_from_which_the_command_makes_the_same_fmus(commissioned):
    # The plan written for another master, run by examples/commission.py with fmpy over
    # HwBridge.fmu, gives every log byte for byte as the command's own run through HwBridge
    # in its process; from those logs `--from-logs` designs the same parameter files.
    _, out, tmp = commissioned
    python = tmp / "python"
    run = commission(tmp, python, "--write-plan", *PLAN)
    assert run.returncode == 0 and "the plan of 28 experiments, 58000 samples" in run.stdout, run.stdout + run.stderr
    assert not list(python.glob("*.fmu")) and not (python / "logs").exists()
    driven = python_driver(python / "plan", python / "logs")
    assert driven.returncode == 0, driven.stdout + driven.stderr
    ours = sorted(log.name for log in (out / "logs").glob("*.csv"))
    assert len(ours) == 28 and sorted(log.name for log in (python / "logs").glob("*.csv")) == ours
    for name in ours:
        assert (python / "logs" / name).read_bytes() == (out / "logs" / name).read_bytes(), name
    # The logged heater voltage is the plan's, rounded to the D/A's 12-bit code of its
    # 0 to 5 V range (1.221 mV steps): what the card held, not what was asked.
    planned = np.loadtxt(python / "plan" / "estimation.inputs.csv", delimiter=",", skiprows=1)[:, 1]
    logged = np.loadtxt(python / "logs" / "estimation.csv", delimiter=",", skiprows=1)[:, 1]
    lsb = 5.0 / 4095
    np.testing.assert_allclose(logged, np.round(planned / lsb) * lsb, rtol=0, atol=1e-12)
    assert np.abs(logged - planned).max() > 1e-5
    again = commission(tmp, python / "fmus", "--from-logs", str(python / "logs"), *PLAN)
    assert again.returncode == 0 and "the whole plan's 28 logs" in again.stdout, again.stdout + again.stderr
    for name in FMUS[1:]:
        with zipfile.ZipFile(out / f"{name}.fmu") as a, zipfile.ZipFile(python / "fmus" / f"{name}.fmu") as b:
            assert a.read("resources/parameters.json") == b.read("resources/parameters.json"), name


def plan_missing_the_last_two_logs(commissioned, name, *options):
    """A plan written with `options`, and the commissioned run's logs of all its experiments
    but the last two: (plan folder, logs folder, its experiments, the logs' bytes by name)."""
    import shutil
    _, out, tmp = commissioned
    folder = tmp / name
    run = commission(tmp, folder, "--write-plan", *PLAN, *options)
    assert run.returncode == 0, run.stdout + run.stderr
    plan = json.loads((folder / "plan" / "plan.json").read_text())["experiments"]
    (folder / "logs").mkdir()
    for experiment in plan[:-2]:
        shutil.copy(out / "logs" / experiment["log"], folder / "logs")
    kept = {log.name: log.read_bytes() for log in (folder / "logs").iterdir()}
    return folder / "plan", folder / "logs", plan, kept


def test_a_fault_stops_the_python_driver_with_the_heater_off_and_the_logs_kept(commissioned):
    # A plan whose emulated card unplugs the sensor; the logs of all but the last two
    # experiments already there: the driver runs the first missing one, HwBridge stops it,
    # and the driver says so, says the heater is off, keeps every log and exits with 1.
    plan_folder, logs, plan, kept = plan_missing_the_last_two_logs(commissioned, "faulty", "--emulator-fault", "sensor_unplugged")
    driven = python_driver(plan_folder, logs)
    assert driven.returncode == 1, driven.stdout + driven.stderr
    assert f"experiment 27 of 28 ({plan[-2]['name']}" in driven.stderr, driven.stderr
    assert "HwBridge stopped the experiment at sample" in driven.stderr and "the heater is off" in driven.stderr, driven.stderr
    assert "implausible sensor reading" in driven.stderr and "resumes at this one" in driven.stderr, driven.stderr
    assert {log.name: log.read_bytes() for log in logs.iterdir()} == kept


def test_the_plan_has_the_experiments_length_asked_for(tmp_path):
    # --samples 2000: the 16 experiments of 10,000 samples and the 12 shaped validations of
    # 6,000 become 2000 and 1200: 16 x 2000 + 12 x 1200 = 46,400 samples, 1.3 h of rig time
    # at 0.1 s; outside 1000 to 50,000 the command refuses before its plan.
    run = commission(tmp_path, tmp_path / "short", "--write-plan", "--samples", "2000")
    assert run.returncode == 0 and "the plan of 28 experiments, 46400 samples" in run.stdout, run.stdout + run.stderr
    plan = json.loads((tmp_path / "short" / "plan" / "plan.json").read_text())["experiments"]
    assert sorted({e["samples"] for e in plan}) == [1200, 2000]
    rows = (tmp_path / "short" / "plan" / "estimation.inputs.csv").read_text().splitlines()
    assert rows[0] == "time,u,v" and len(rows) == 2001
    for samples in ("999", "50001"):
        run = commission(tmp_path, tmp_path / "refused", "--write-plan", "--samples", samples)
        assert run.returncode != 0 and "--samples" in run.stderr and "1000..=50000" in run.stderr, run.stderr
        assert not (tmp_path / "refused").exists()


@pytest.mark.wall_clock
def test_ctrl_c_stops_the_python_driver_with_the_heater_off_and_no_partial_log(commissioned):
    # A plan paced at the rig's own time (10 samples a second), all logs there but the last
    # two: Ctrl-C during the first missing experiment ends HwBridge's run, which turns the
    # heater off, and the driver says so, writes no log of that experiment and exits with 130.
    import signal
    plan_folder, logs, plan, kept = plan_missing_the_last_two_logs(commissioned, "paced", "--real-time-factor", "1")
    driver = subprocess.Popen([sys.executable, str(ROOT / "examples" / "commission.py"), "--plan", str(plan_folder), "--logs", str(logs),
                               "--fmu", str(DIST / "HwBridge.fmu")], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    # The last log already there is announced just before the paced experiment starts.
    for line in driver.stdout:
        if line.startswith(f"experiment 26 of 28 ({plan[-3]['name']}"):
            break
    time.sleep(1.5)
    driver.send_signal(signal.SIGINT)
    _, stderr = driver.communicate(timeout=60)
    assert driver.returncode == 130, stderr
    assert f"experiment 27 of 28 ({plan[-2]['name']}" in stderr and "interrupted at sample" in stderr and "the heater is off" in stderr, stderr
    assert {log.name: log.read_bytes() for log in logs.iterdir()} == kept


def test_from_the_six_logs_cargo_xtask_identify_reads_the_command_designs_a_set(commissioned):
    # Logs other than the whole plan's: the estimation, validation and regime logs alone.
    import shutil
    _, out, tmp = commissioned
    six = tmp / "six"
    six.mkdir()
    for name in LOGS:
        shutil.copy(out / "logs" / name, six)
    again = tmp / "again"
    run = commission(tmp, again, "--from-logs", str(six), *PLAN)
    assert run.returncode in (0, 1), run.stderr
    assert "22 of the plan's 28 logs are not there" in run.stdout, run.stdout
    for name in FMUS:
        assert (again / f"{name}.fmu").is_file(), name
    assert not (again / "logs").exists()
    assert parameters(again / "MultipleModelController.fmu")["reference"]["heat_storage"] > 0


def test_from_the_factory_model_it_designs_the_factory_controllers(tmp_path):
    # `--from-model` with the NARMAX file the factory ships designs, on the factory plant,
    # the factory's controllers: every number the same but the PIDs' reference model, and
    # the source text names where the model came from. Without the rig's logs the reference
    # model is fitted to the model's own heater steps, where the factory's is fitted to its
    # regime experiments' logs; both find 0.4 s of delay (the plant's 0.3 s of input delay
    # is 4 samples where the sensor reads what the sample's input has just made), and the
    # heat storage within 10 % of the plant's 40 V s.
    model = tmp_path / "narmax_plant.json"
    model.write_text(json.dumps(parameters(DIST / "NarmaxPlant.fmu")))
    rig = tmp_path / "factory.json"
    rig.write_text("{}")
    out = tmp_path / "from_model"
    run = subprocess.run(["cargo", "xtask", "commission", "--rig", str(rig), "--from-model", str(model), "--out", str(out), "--factory", str(DIST), *ROOT_ALLOWED],
                         cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert run.returncode in (0, 1), run.stderr
    for name in ("PidController", "MultipleModelController", "MpcController"):
        mine, factory = parameters(out / f"{name}.fmu"), parameters(DIST / f"{name}.fmu")
        assert str(model) in mine.pop("source")
        factory.pop("source")
        if name == "MpcController":
            mine["model"].pop("source"), factory["model"].pop("source")
        else:
            ours, theirs = mine.pop("reference"), factory.pop("reference")
            assert ours["delay"] == theirs["delay"] == 0.4, (ours, theirs)
            for reference in (ours, theirs):
                assert abs(reference["heat_storage"] - 40.0) < 4.0, reference
        assert mine == factory, name
    assert "None here: the multiple model is" in (out / "report.md").read_text()


@pytest.mark.wall_clock
def test_a_fault_stops_an_experiment_and_the_same_command_resumes_to_the_same_files(commissioned):
    # Each experiment's log is kept as it completes. A commissioning stopped after some of
    # them (here: two logs gone, as if it had been stopped before them, and no FMU yet)
    # meets a fault of HwBridge's emulated card in the first experiment it runs: HwBridge
    # stops it with the heater off, the command says why and exits non-zero, and every
    # completed log is kept as it was. The same command again, paced in real time at
    # 100 times (1 ms a sample), runs only the missing ones and designs the same
    # parameter files, byte for byte.
    import shutil
    _, out, tmp = commissioned
    resumed = tmp / "resumed"
    shutil.copytree(out / "logs", resumed / "logs")
    # The two shortest experiments go (1500 samples each), so that the resumed run in real
    # time takes 3 s.
    runs = sorted((resumed / "logs").glob("*.csv"), key=lambda log: (log.stat().st_size, log.name))
    assert len(runs) > 20, runs
    for log in runs[:2]:
        log.unlink()
    kept = {log.name: log.read_bytes() for log in runs if log.exists()}
    for fault, reason in [("sensor_unplugged", "implausible sensor reading"), ("overheating", "over-temperature")]:
        run = commission(tmp, resumed, "--emulator-fault", fault, *PLAN)
        assert run.returncode == 1, (fault, run.stdout, run.stderr)
        assert "HwBridge stopped the experiment at sample" in run.stderr and "with the heater turned off" in run.stderr and reason in run.stderr, (fault, run.stderr)
        assert "the same command again resumes at this one" in run.stderr, run.stderr
        assert {log.name: log.read_bytes() for log in (resumed / "logs").glob("*.csv")} == kept, fault
        assert not list(resumed.glob("*.fmu")), fault
    run = commission(tmp, resumed, "--real-time-factor", "100", *PLAN)
    assert "here at 100 times real time" in run.stdout, run.stdout
    assert run.returncode == 0, run.stderr
    assert "plan: " in run.stdout and "h of rig time" in run.stdout, run.stdout
    for name in FMUS[1:]:
        with zipfile.ZipFile(out / f"{name}.fmu") as a, zipfile.ZipFile(resumed / f"{name}.fmu") as b:
            assert a.read("resources/parameters.json") == b.read("resources/parameters.json"), name


def test_what_hwbridge_would_refuse_is_refused_before_anything_runs(tmp_path):
    # HwBridge's real_time_factor range (0.01 to 1000) and its fault names, before the plan.
    for option, value, reason in [("--real-time-factor", "0", "real_time_factor = 0 is outside HwBridge's range [0.01, 1000]"),
                                  ("--real-time-factor", "2000", "real_time_factor = 2000 is outside HwBridge's range [0.01, 1000]"),
                                  ("--emulator-fault", "melted", "melted")]:
        run = commission(tmp_path, tmp_path / "out", option, value)
        assert run.returncode == 1 and f"{option}: " in run.stderr and reason in run.stderr, run.stderr
        assert "plan: " not in run.stdout and not (tmp_path / "out").exists(), run.stdout


@pytest.mark.skipif(os.geteuid() != 0, reason="only root is refused")
def test_commissioning_refuses_root_unless_told(tmp_path):
    rig = tmp_path / "rig.json"
    rig.write_text("{}")
    run = subprocess.run(["cargo", "xtask", "commission", "--rig", str(rig), "--out", str(tmp_path / "out"), "--factory", str(DIST)],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 1, run.stdout + run.stderr
    assert "refusing to run as root" in run.stderr and "--allow-root" in run.stderr, run.stderr
    assert not (tmp_path / "out").exists()


def on_a_hand_fan_card(tmp_path, driver):
    """hw-rig-emulator serving a card with the light rig behind it at 20 times real time,
    its fan knob at 3 V and turned through its standard input; and the command (HwBridge's
    socket backend, plans of 1,000 samples), or the Python driver on the plan the command
    wrote, started on it in a session of its own, its questions on standard output."""
    from emulator_process import Card
    rig = tmp_path / "rig.json"
    rig.write_text(json.dumps(RIG))
    card = Card(tmp_path, "--factor", "20", "--knob-stdin", "--fan", "3", "--rig", str(rig))
    out = tmp_path / "out"
    command = ["cargo", "xtask", "commission", "--backend", "socket", "--device", card.device, "--real-time-factor", "20", "--samples", "1000", "--bridge", "max_lateness=1",
               "--rig", str(rig), "--out", str(out), "--factory", str(DIST), "--host-only", *ROOT_ALLOWED]
    if driver == "python":
        written = subprocess.run([*command, "--write-plan"], cwd=ROOT, capture_output=True, text=True, timeout=600)
        assert written.returncode == 0, written.stderr
        command = [sys.executable, str(ROOT / "examples" / "commission.py"), "--plan", str(out / "plan"), "--fmu", str(DIST / "HwBridge.fmu")]
    errors = open(tmp_path / "stderr.txt", "w+")
    process = subprocess.Popen(command, cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=errors, text=True, start_new_session=True)
    return card, out, process, errors


@contextlib.contextmanager
def operated(process, card, seconds):
    """The scripted operator of `process` on `card` ([`Operator`]). A run that waits for an
    answer the script does not give is killed after `seconds`, failing here, not in CI's
    hour; the process and the card end with the block."""
    deadline = threading.Timer(seconds, process.kill)
    deadline.start()
    try:
        yield Operator(process, card)
    finally:
        deadline.cancel()
        process.kill()
        card.close()


class Operator:
    """Plays the operator of a hand-set fan: turns the knob as each question asks, and
    presses Enter once the card is seen to read it."""

    def __init__(self, process, card):
        self.process, self.card = process, card
        self.said, self.turned, self.reading = [], [], None

    def answer(self):
        self.process.stdin.write("\n")
        self.process.stdin.flush()

    def turn(self, target, then_enter=False):
        """Turns the knob; with then_enter, Enter once the card reads it."""
        self.card.turn_knob(target)
        self.turned.append(float(target))
        if then_enter:
            self.reading = f"  the card reads v = {target} V\n"

    def hear(self, line):
        """Acts on one line; returns the knob setting a question asks for, for the caller."""
        self.said.append(line)
        if line.startswith("set the fan knob to "):
            return line.split("set the fan knob to ")[1].split(" V")[0]
        if line == self.reading:
            self.answer()
            self.reading = None
        elif line.startswith("turn the fan knob to "):
            self.turn(line.split("turn the fan knob to ")[1].split(" V")[0])
        return None


@pytest.mark.wall_clock
@pytest.mark.parametrize("driver", ["command", "python"])
def test_on_a_card_whose_fan_is_set_by_hand_the_operator_is_asked_for_it_and_the_log_follows_the_knob(tmp_path, driver):
    # hw-rig-emulator serves the card with the light rig behind it, at 20 times real time,
    # its fan knob turned through its standard input as an operator turns it. The command
    # (HwBridge's socket backend), or the Python driver on the plan it wrote, asks on its
    # standard output; the scripted operator answers on its standard input: Enter before
    # turning the knob is refused with what the card reads, Enter after it starts the
    # experiment, and each "turn the fan knob" is followed. At the second experiment's
    # question the operator leaves (standard input closed): the run stops with the heater
    # off, the first log kept.
    card, out, process, errors = on_a_hand_fan_card(tmp_path, driver)
    with operated(process, card, 180) as operator:
        for line in process.stdout:
            target = operator.hear(line)
            if target and "experiment 2 of 28" in "".join(operator.said):
                process.stdin.close()
            elif target:
                assert "the card reads v = 3.00 V" in line, line
                # Enter before the knob is turned: refused with what the card reads.
                operator.answer()
                refusal = next(process.stdout)
                operator.said.append(refusal)
                assert refusal == f"v = 3.00 V is not within 0.1 V of {target} V: turn the knob, then press Enter again\n", refusal
                operator.turn(target, then_enter=True)
        assert process.wait(timeout=60) == 1
    errors.seek(0)
    stderr = errors.read()
    heater_off = "with the heater turned off" if driver == "command" else "the heater is off"
    assert "experiment 2 of 28 (regime1" in stderr and "standard input closed while the operator was to set the fan knob" in stderr and heater_off in stderr, stderr
    # The fan is the operator's: neither driver moves HwBridge's fan_setting on the card, so
    # HwBridge has nothing to say of it.
    assert "fan_setting" not in stderr + "".join(operator.said), stderr
    # The heater's last word on the card is 0 V.
    assert card.da_writes()[-1][2] == 0, card.da_writes()[-3:]
    # The first experiment's log: what the card read, the fan following the knob as turned
    # (one sample late at most after each turn), and each sample's lateness.
    log = np.genfromtxt(out / "logs" / "estimation.csv", delimiter=",", names=True)
    assert log.dtype.names == ("time", "u", "v", "y", "lateness") and len(log) == 1000
    plan = np.genfromtxt(out / "plan" / "estimation.inputs.csv", delimiter=",", names=True)
    # The plan for a hand: its moves at least 60 s apart, each one asked for and followed.
    moves = int(np.count_nonzero(np.diff(plan["v"])))
    assert moves >= 1 and len(operator.turned) == moves + 1 and np.round(plan["v"][0], 2) == operator.turned[0], (operator.turned, plan["v"][:3])
    assert np.mean(np.abs(log["v"] - np.round(plan["v"], 2)) < 0.01) > 0.95
    assert np.all(log["lateness"] >= 0) and np.median(log["lateness"]) < 0.005, log["lateness"].max()
    assert not (out / "logs" / "regime1.csv").exists()


@pytest.mark.wall_clock
@pytest.mark.parametrize("driver", ["command", "python"])
def test_a_driver_stopped_mid_experiment_has_the_guardian_turn_the_heater_off(tmp_path, driver):
    # The master that stops calling: 1.5 s into the first experiment on the card, the
    # driver's process group is stopped as a debugger or a terminal's Ctrl-Z stops it
    # (SIGSTOP: the kernel discards SIGTSTP for a group without a terminal, as here), and
    # HwBridge's watchdog thread with it. HwBridge's guardian runs in a process group of its
    # own, hears no heartbeat, and writes 0 V to the card (1.5 s after the last beat here).
    # Continued, the driver hears that HwBridge stopped the experiment, says the heater is
    # off and why, keeps no partial log, and exits 1.
    import signal
    card, out, process, errors = on_a_hand_fan_card(tmp_path, driver)
    with operated(process, card, 120) as operator:
        for line in process.stdout:
            target = operator.hear(line)
            if target:
                operator.turn(target, then_enter=True)
            elif operator.reading is None and operator.turned:
                break
        time.sleep(1.5)
        os.killpg(process.pid, signal.SIGSTOP)
        stopped = time.monotonic()
        assert card.wait_for_note(3.0), "the guardian wrote no note"
        writes = card.da_writes()
        os.killpg(process.pid, signal.SIGCONT)
        process.stdin.close()
        assert process.wait(timeout=60) == 1
    # The experiment's writes (time, pid, code) come from the driver's HwBridge; after the
    # stop the last word is 0 V, from another process: the guardian.
    master_pid = [w for w in writes if w[0] <= stopped][-1][1]
    after = [w for w in writes if w[0] > stopped]
    assert after and after[-1][2] == 0 and after[-1][1] != master_pid, (master_pid, after)
    errors.seek(0)
    stderr = errors.read()
    heater_off = "with the heater turned off" if driver == "command" else "the heater is off"
    assert "experiment 1 of 28 (estimation" in stderr and "HwBridge stopped the experiment at sample" in stderr and heater_off in stderr, stderr
    assert "the guardian took over" in stderr, stderr
    assert not (out / "logs" / "estimation.csv").exists()


@pytest.mark.wall_clock
def test_on_a_card_the_commissioned_controllers_are_accepted_on_the_card_as_the_judge_predicted(tmp_path):
    # The factory's model given (--from-model) and a card served by hw-rig-emulator with the
    # factory plant behind it, at 25 times real time: after the design and the judge's
    # runs in simulation on the rig file (the factory plant too), each of the multiple-model
    # controller and the MPC runs in closed loop with the card through HwBridge's socket
    # backend on the judge's steps, once the scripted operator has set the fan to the
    # judge's 3.8 V. The rig file's physics are the card's, so the card's measures are the
    # prediction's but for what a card adds: the A/D's 2.44 mV steps, and the rig's own
    # clock, which takes the heater voltage up to a sample later than the simulation
    # does. Three runs at 25 times gave the same measures: settling within 3.3 % of the
    # prediction (15.6 s for 15.1), overshoot within 0.3 points, IAE within 3.8 %. At 50
    # times, where the MPC's program and the socket leave less of each 2 ms sample, one run
    # in three was 36 % slower on a step. Held to 15 %, 1 point and 8 %. The card's
    # setpoints are fractions of the given model's range at rest, the prediction's of the
    # rig file's: 1.052 to 2.559 V against 1.053 to 2.567 V here, the steps 0.5 % apart.
    from emulator_process import Card
    model = tmp_path / "narmax_plant.json"
    model.write_text(json.dumps(parameters(DIST / "NarmaxPlant.fmu")))
    rig = tmp_path / "factory.json"
    rig.write_text("{}")
    card = Card(tmp_path, "--factor", "25", "--knob-stdin", "--fan", "3")
    out = tmp_path / "out"
    process = subprocess.Popen(["cargo", "xtask", "commission", "--backend", "socket", "--device", card.device, "--real-time-factor", "25", "--bridge", "max_lateness=1",
                                "--rig", str(rig), "--from-model", str(model), "--out", str(out), "--factory", str(DIST), "--host-only", *ROOT_ALLOWED],
                               cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=open(tmp_path / "stderr.txt", "w"), text=True)
    deadline = threading.Timer(400, process.kill)
    deadline.start()
    asked = 0
    try:
        for line in process.stdout:
            if line.startswith("set the fan knob to 3.80 V"):
                asked += 1
                if asked == 1:
                    # Turned, then Enter once the card is seen to read it; later, at 3.80 V already.
                    card.turn_knob("3.8")
                    continue
            elif line != "  the card reads v = 3.80 V\n":
                continue
            process.stdin.write("\n")
            process.stdin.flush()
        returncode = process.wait(timeout=300)
    finally:
        deadline.cancel()
        process.kill()
        card.close()
    report = (out / "report.md").read_text()
    verdict = report.split("## Verdict")[1]
    assert asked == 2 and returncode == (0 if "Every target is met." in verdict else 1), (asked, returncode, verdict)
    rows = [line.split("|")[1:-1] for line in report.split("## Acceptance on the card")[1].split("## Verdict")[0].splitlines() if line.startswith("| ") and "/" in line and "controller" not in line]
    assert [(r[0].strip(), int(r[1])) for r in rows] == [(c, s) for c in ("multiple model (shipped)", "MPC (shipped)") for s in (1, 2, 3, 4)], rows
    for row in rows:
        (settling, predicted_settling), (overshoot, predicted_overshoot), (iae, predicted_iae) = ([float(x) for x in cell.split("/")] for cell in row[2:5])
        assert abs(settling - predicted_settling) <= 0.15 * predicted_settling, row
        assert abs(overshoot - predicted_overshoot) <= 1.0 and abs(iae - predicted_iae) <= 0.08 * predicted_iae, row
    # The card's setpoints are the judge's fractions of the given model's range at rest at
    # 3.8 V (numpy solves its rest), not of the rig file's, which may be far from the card.
    low, high = rest_range(json.loads(model.read_text()), 2.0, JUDGE_FAN)
    for name in ("MultipleModelController", "MpcController"):
        trace = np.genfromtxt(out / "card" / f"{name}.csv", delimiter=",", names=True)
        assert trace.dtype.names == ("time", "r", "v", "y", "u", "lateness") and len(trace) == 6100 and np.all(np.abs(trace["v"] - 3.8) < 0.01), name
        np.testing.assert_allclose(trace["r"][[0, 100, 1600, 3100, 4600]], [low + f * (high - low) for f in JUDGE_FRACTIONS], rtol=0, atol=1e-9)
    assert card.da_writes()[-1][2] == 0, card.da_writes()[-3:]


def test_the_logs_of_one_card_are_not_resumed_on_another(commissioned, tmp_path):
    # The light rig's logs, made on the emulated card (logs/card.json says so), copied into
    # a run on a card served by hw-rig-emulator: refused before any experiment, naming both
    # cards, and the logs are kept as they were.
    import shutil
    _, out, _ = commissioned
    assert json.loads((out / "logs" / "card.json").read_text()) == {"backend": "emulated", "device": ""}
    other = tmp_path / "other"
    shutil.copytree(out / "logs", other / "logs")
    kept = {log.name: log.read_bytes() for log in (other / "logs").iterdir()}
    run = commission(tmp_path, other, "--backend", "socket", "--device", f"unix:{tmp_path / 'card.sock'}", *PLAN)
    assert run.returncode == 1, run.stdout + run.stderr
    assert f"{other / 'logs'}: the logs there came from the card " in run.stderr and '"backend":"emulated"' in run.stderr and '"backend":"socket"' in run.stderr, run.stderr
    assert {log.name: log.read_bytes() for log in (other / "logs").iterdir()} == kept


def test_the_plan_for_a_fan_set_by_hand_moves_it_once_a_minute_at_most_and_keeps_the_heaters(tmp_path):
    # --hand-plan (a card whose fan is set by hand always has it): every fan voltage of every
    # experiment held at least 60 s (600 samples), each move to a level of the paper's plan,
    # and the heater's excitation the paper's plan's, sample for sample.
    def plan(*options):
        out = tmp_path / "_".join(("plan",) + options).replace("-", "")
        run = commission(tmp_path, out, "--write-plan", "--samples", "2000", *options)
        assert run.returncode == 0, run.stderr
        return {f.name: np.genfromtxt(f, delimiter=",", names=True) for f in sorted((out / "plan").glob("*.inputs.csv"))}
    paper, hand = plan(), plan("--hand-plan")
    assert paper.keys() == hand.keys() and len(hand) == 28
    moves = 0
    for name, inputs in hand.items():
        assert np.array_equal(inputs["u"], paper[name]["u"]), name
        assert set(np.unique(inputs["v"])) <= set(np.unique(paper[name]["v"])), name
        starts = np.concatenate([[0], np.nonzero(np.diff(inputs["v"]))[0] + 1])
        assert np.all(np.diff(starts) >= 600), (name, np.diff(starts).min())
        moves += len(starts) - 1
    paper_moves = sum(int(np.count_nonzero(np.diff(inputs["v"]))) for inputs in paper.values())
    assert 0 < moves < paper_moves / 3, (moves, paper_moves)
