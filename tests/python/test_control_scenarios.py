"""The multiple-model controller's second pass, judged in fmpy on the heating plant:
the default preset against the single PID on random scenarios the tuning never saw (numpy's
generator, seeds 200 and up; the tuning uses the Rust generator's seeds 1 to 4), in both
master orders; bumpless transfer of the blend; the paper's presets unchanged; bad choices
refused."""

import json
import sys
import zipfile

import numpy as np
import pytest

from conftest import DIST, ROOT
from slave import Slave

sys.path.insert(0, str(ROOT / "examples"))
import closed_loop  # noqa: E402

SEEDS = [201, 202, 203, 204, 205, 206]
ORDERS = ["before", "after"]


@pytest.fixture(scope="module")
def judged():
    """Per (order, seed): the PID's and the multiple model's per-window measures."""
    return {(order, seed): (closed_loop.run_random(DIST, "PidController", seed, order=order)[1],
                            closed_loop.run_random(DIST, "MultipleModelController", seed, order=order)[1])
            for order in ORDERS for seed in SEEDS}


@pytest.mark.parametrize("order", ORDERS)
@pytest.mark.parametrize("seed", SEEDS)
def test_the_default_preset_beats_the_single_pid_on_unseen_scenarios(judged, order, seed):
    # A looser form of the issue's target, with margins, per scenario (docs/control_history.md has
    # the tables; the tests below check the target itself on every window): a lower IAE
    # over each scenario, no window's IAE more than 5 % above the PID's, no peak past the
    # setpoint more than 2 % of the step above the PID's, and a total variation of u at
    # most 1.2 times the PID's.
    pid, mm = judged[order, seed]
    assert sum(w["iae"] for w in mm) < sum(w["iae"] for w in pid)
    for p, m in zip(pid, mm):
        assert m["iae"] < 1.05 * p["iae"], (p, m)
        assert m["overshoot"] <= p["overshoot"] + 2.0, (p, m)
    assert sum(w["variation"] for w in mm) <= 1.2 * sum(w["variation"] for w in pid)


def test_the_judge_counts_the_move_into_a_window_by_hand():
    # One window from sample 2 to 6, a step from 1.0 to 2.0 V; u = 0, 1, 0.5, 2, 2, 1 V.
    # Its total variation starts at the sample before the step: |0.5 - 1| + |2 - 0.5| +
    # 0 + |1 - 2| = 3.0 V (the proportional kick or feedforward that answers the step is
    # the move into the window's first sample). y = 1, 1.5, 2.5, 2 in the window: IAE =
    # (1 + 0.5 + 0.5 + 0) * 0.1 s = 0.2 V s, peak 50 % of the step.
    columns = np.zeros((6, 5))
    columns[:, 3] = [1.0, 1.0, 1.0, 1.5, 2.5, 2.0]
    columns[:, 4] = [0.0, 1.0, 0.5, 2.0, 2.0, 1.0]
    [window] = closed_loop.judge(columns, [(2, 6, 1.0, 2.0)])
    assert window["variation"] == pytest.approx(3.0, abs=1e-12)
    assert window["iae"] == pytest.approx(0.2, abs=1e-12)
    assert window["overshoot"] == pytest.approx(50.0, abs=1e-9)


def every_window_meets_the_target(judgement):
    return all(m["iae"] < p["iae"] and m["overshoot"] <= p["overshoot"] for pid, mm in judgement.values() for p, m in zip(pid, mm))


def test_the_issues_target_on_every_window_of_these_seeds(judged):
    assert every_window_meets_the_target(judged)


def test_the_issues_target_on_every_window_of_the_judge_seeds():
    # The judge seeds of docs/control_history.md (101 to 108, both orders), which no tuning used.
    judgement = {(order, seed): (closed_loop.run_random(DIST, "PidController", seed, order=order)[1],
                                 closed_loop.run_random(DIST, "MultipleModelController", seed, order=order)[1])
                 for order in ORDERS for seed in closed_loop.JUDGE_SEEDS}
    assert every_window_meets_the_target(judgement)


def controller(reals=None, integers=None, booleans=None, initialise=True):
    """The multiple-model controller in fmpy with start values (Integers too), with one
    degree of freedom (its reference model off: the static feedforwards and the blending
    forms these tests check act on r - y) unless `reals` sets reference_time."""
    reals = {"reference_time": 0.0, **(reals or {})}
    slave = Slave(DIST / "MultipleModelController.fmu", reals=reals, booleans=booleans, set_inputs=False, initialise=False)
    for name, value in (integers or {}).items():
        slave.fmu.setInteger([slave.vr[name]], [value])
    if initialise:
        slave.fmu.exitInitializationMode()
    return slave


def shipped(name="parameters.json"):
    with zipfile.ZipFile(DIST / "MultipleModelController.fmu") as archive:
        return json.loads(archive.read(f"resources/{name}"))


@pytest.mark.parametrize("blending, bumpless", [(0, False), (1, True), (2, True)])
def test_a_step_in_v_at_rest_moves_u_only_in_the_blend_of_outputs(blending, bumpless):
    # An error pulse makes the local controllers integrate differently; then zero error for
    # 5 s (at rest), and a step of the fan from 3.5 to 4.5 V moves the weights from D1, D3
    # (the fan's lower regimes) to D2, D4. The velocity and gains forms share one past, so
    # u moves by less than 1 mV in that sample; the blend of outputs jumps (which shows the
    # test can fail). So that it does whatever gains the tuning ships, D1 and D3 run at
    # twice the shipped gains (their coefficients a0..a2 doubled; eq. 5.1 is linear in
    # Kp, Ki, Kd), in every form alike. Feedforward off.
    y = 1.5
    doubled = {f"d{i}_a{j}": 2.0 * shipped()["controllers"][i - 1]["a"][j] for i in (1, 3) for j in range(3)}
    slave = controller(reals={"r": y, "y": y, "v": 3.5, "u_start": 1.0, **doubled}, integers={"blending": blending}, booleans={"feedforward": False})
    e = np.concatenate([np.full(50, 0.05), np.zeros(50)])
    for ek in e:
        slave.set(r=y + ek, y=y, v=3.5)
        slave.step(0.1)
    slave.set(r=y, y=y, v=3.5)
    u_before, *w_before = slave.get("u", "w1", "w2", "w3", "w4")
    slave.step(0.1)
    slave.set(r=y, y=y, v=4.5)
    u_after, *w_after = slave.get("u", "w1", "w2", "w3", "w4")
    slave.close()
    assert np.abs(np.subtract(w_after, w_before)).max() > 0.3, (w_before, w_after)
    if bumpless:
        assert abs(u_after - u_before) < 1e-3, (u_before, u_after)
    else:
        assert abs(u_after - u_before) > 1e-3, (u_before, u_after)


@pytest.mark.parametrize("gain", [0.6, 1.0])
def test_the_feedforward_moves_u_by_its_gain_times_the_maps_change(gain):
    # At rest at zero error (every local filter at u_start, so no blend can move u), a step
    # of the fan from 3.8 to 4.6 V moves u in that sample by gain * (u_ss(r, 4.6) -
    # u_ss(r, 3.8)), u_ss from the shipped map's coefficients with numpy, clamped into
    # [u_min, u_max]; and it stays there while the fan does.
    params = shipped()
    c = np.array(params["steady_state"]["c"])
    u_ss = lambda y, v: float(np.clip(np.sqrt(max(np.dot(c, [1.0, v, v * v, y, y * v]), 0.0)), params["u_min"], params["u_max"]))
    r = 1.5
    slave = controller(reals={"r": r, "y": r, "v": 3.8, "u_start": 1.0, "feedforward_gain": gain}, booleans={"feedforward": True})
    us = []
    for v in [3.8] * 20 + [4.6] * 5:
        slave.set(r=r, y=r, v=v)
        us.append(slave.get("u")[0])
        slave.step(0.1)
    slave.close()
    expected = gain * (u_ss(r, 4.6) - u_ss(r, 3.8))
    assert abs(expected) > 0.05
    np.testing.assert_allclose(us[:20], 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.subtract(us[20:], 1.0), expected, rtol=0, atol=1e-9)


@pytest.mark.parametrize("blending", [0, 1, 2])
@pytest.mark.parametrize("gain", [0.2, 0.5])
def test_the_setpoint_feedforward_moves_u_by_its_gain_times_the_maps_change(gain, blending):
    # The shipped preset in open loop (y held at 1.5 V, fan at 4.2 V), in each blending
    # form, a setpoint step from 1.5 to 1.6 V, run with the setpoint feedforward at `gain`
    # and at 0, fan feedforward off: everything else (the weights at the setpoint, the
    # filters' or the shared past, the proportional part) is the same in both while neither
    # run saturates, so from the step on u differs by exactly
    # gain * (u_ss(1.6, 4.2) - u_ss(1.5, 4.2)), u_ss from the shipped map with numpy.
    params = shipped()
    c = np.array(params["steady_state"]["c"])
    u_ss = lambda y, v: float(np.clip(np.sqrt(max(np.dot(c, [1.0, v, v * v, y, y * v]), 0.0)), params["u_min"], params["u_max"]))

    def run(g):
        slave = controller(reals={"r": 1.5, "y": 1.5, "v": 4.2, "u_start": 1.0, "setpoint_feedforward_gain": g}, integers={"blending": blending},
                           booleans={"feedforward": False})
        us = []
        for r in [1.5] * 10 + [1.6] * 5:
            slave.set(r=r, y=1.5, v=4.2)
            us.append(slave.get("u")[0])
            slave.step(0.1)
        slave.close()
        return np.array(us)

    with_feedforward, without = run(gain), run(0.0)
    expected = gain * (u_ss(1.6, 4.2) - u_ss(1.5, 4.2))
    assert expected > 0.01
    # Neither run saturates (the one with feedforward is at most `expected` above), so the
    # difference is the level alone.
    assert without.max() + expected < params["u_max"] and without.min() > params["u_min"]
    np.testing.assert_allclose(with_feedforward[:10], without[:10], rtol=0, atol=1e-12)
    np.testing.assert_allclose(with_feedforward[10:] - without[10:], expected, rtol=0, atol=1e-9)


def test_an_fmu_state_keeps_the_level_the_setpoint_feedforward_moves_from():
    # The shipped preset in open loop; its state is taken just before a setpoint step, the
    # step is run, the state restored, and the step run again: u is the same to the bit,
    # and so in a second instance the serialized state is restored into. Had the state
    # lost the feedforward's reference (u_ss at the first sample's setpoint), the restored
    # run would take the step's setpoint as its reference and miss the setpoint
    # feedforward's share of the step, 0.2 * (u_ss(1.6, 4.2) - u_ss(1.5, 4.2)), 24 mV here.
    def steps(slave, setpoints):
        us = []
        for r in setpoints:
            slave.set(r=r, y=1.5, v=4.2)
            us.append(slave.get("u")[0])
            slave.step(0.1)
        return us

    slave = controller(reals={"r": 1.5, "y": 1.5, "v": 4.2, "u_start": 1.0})
    steps(slave, [1.5] * 10)
    state, t = slave.fmu.getFMUstate(), slave.t
    first = steps(slave, [1.6] * 5)
    slave.fmu.setFMUstate(state)
    slave.t = t
    assert steps(slave, [1.6] * 5) == first
    blob = slave.fmu.serializeFMUstate(state)
    slave.fmu.freeFMUstate(state)
    other = controller(reals={"r": 1.5, "y": 1.5, "v": 4.2, "u_start": 1.0})
    restored = other.fmu.deSerializeFMUstate(blob)
    other.fmu.setFMUstate(restored)
    other.t = t
    assert steps(other, [1.6] * 5) == first
    other.fmu.freeFMUstate(restored)
    slave.close()
    other.close()


@pytest.mark.parametrize("scheduling", [1, 2])
def test_the_weights_follow_the_measurement_or_the_setpoint_through_the_steady_state_map(scheduling):
    # scheduling = 1 (2): w_i of eq. 4.1/4.2 at (u_ss(y, v), v) ((u_ss(r, v), v)), with
    # u_ss(y, v)^2 = c . [1, v, v^2, y, y v] clamped into [u_min, u_max], computed with numpy.
    params = shipped()
    rng = np.random.default_rng(7)
    n = 300
    y, v, r = rng.uniform(0.9, 2.3, n), rng.uniform(3.0, 5.0, n), rng.uniform(0.9, 2.3, n)
    slave = controller(reals={"r": 1.5, "y": 1.5}, integers={"scheduling": scheduling})
    ws = []
    for yk, vk, rk in zip(y, v, r):
        slave.set(r=rk, y=yk, v=vk)
        ws.append(slave.get("w1", "w2", "w3", "w4"))
        slave.step(0.1)
    slave.close()
    y = y if scheduling == 1 else r
    c = np.array(params["steady_state"]["c"])
    u_ss = np.sqrt(np.maximum(np.stack([np.ones(n), v, v * v, y, y * v], axis=1) @ c, 0.0)).clip(params["u_min"], params["u_max"])
    centres = np.array([[k["u_c"], k["v_c"]] for k in params["controllers"]])
    rho = np.exp(-0.5 * (((u_ss[:, None] - centres[None, :, 0]) / params["sigma_u"]) ** 2
                         + ((v[:, None] - centres[None, :, 1]) / params["sigma_v"]) ** 2))
    np.testing.assert_allclose(ws, rho / rho.sum(axis=1, keepdims=True), rtol=0, atol=1e-12)


def pd_rest_error(r, u_start, v, paper):
    """The error at which the paper's PD blend is at rest on the heating plant: in the
    outputs form each local output is u_start + Kp_i e (the derivative has died out, and the
    filters started at rest at u_start with zero error), blended at (u, v) where u is the
    output itself: solve r - e = y_ss(u_start + sum_i w_i(u, v) Kp_i e), the plant at rest
    from its parameters (closed_loop.heater_voltage_at_rest inverted: eq. 3.1 at rest)."""
    from scipy.optimize import brentq
    with zipfile.ZipFile(DIST / "HeatingPlant.fmu") as archive:
        p = json.loads(archive.read("resources/parameters.json"))["plant"]
    conductance = p["rho"] * p["c_p"] * p["q_per_volt"] * max(v - p["v_stall"], 0.0)
    y_ss = lambda u: (conductance * p["t0"] + p["u_loss"] * p["t1"] + p["g"] * u * u + p["q_fan"]) / (conductance + p["u_loss"]) / 20.0
    centres = np.array([[c["u_c"], c["v_c"]] for c in paper["controllers"]])
    kp = np.array([c["a"][0] - c["a"][2] for c in paper["controllers"]])   # Kp = a0 - Kd/T when K_I = 0

    def output(e):
        # u = u_start + Kp(u) e is itself a fixed point in u (the weights are taken at u(k-1)).
        u = u_start
        for _ in range(200):
            rho = np.exp(-0.5 * (((u - centres[:, 0]) / paper["sigma_u"]) ** 2 + ((v - centres[:, 1]) / paper["sigma_v"]) ** 2))
            u = float(np.clip(u_start + (rho / rho.sum()) @ kp * e, paper["u_min"], paper["u_max"]))
        return u

    return brentq(lambda e: r - e - y_ss(output(e)), -1.0, 1.0, xtol=1e-12)


def test_the_paper_preset_keeps_its_positional_form_and_its_pd_offsets():
    # paper.json is the paper's: outputs blended, scheduled at u(k-1), no feedforward. Its PD
    # controllers come to rest with the error pd_rest_error computes independently.
    paper = shipped("paper.json")
    assert paper.get("blending", "outputs") == "outputs" and paper.get("scheduling", "previous_output") == "previous_output"
    assert not paper.get("feedforward", False)
    scenario = closed_loop.SCENARIOS["settling"]
    columns = closed_loop.run(DIST, "MultipleModelController", "paper.json", scenario)
    for (r0, r1, _, _), m in closed_loop.step_table(scenario, columns):
        expected = 100 * pd_rest_error(r1, closed_loop.U_START, closed_loop.FAN_NOMINAL, paper) / abs(r1 - r0)
        assert abs(m["steady_state_error"] - expected) < 0.5, (r0, r1, m["steady_state_error"], expected)


def refused(capfd, fragments, integers=None, reals=None):
    slave = controller(reals=reals, integers=integers, initialise=False)
    with pytest.raises(Exception):
        slave.fmu.exitInitializationMode()
    out = capfd.readouterr().out
    assert all(f in out for f in fragments), out


def test_a_blending_out_of_range_is_refused(capfd):
    refused(capfd, ["blending = 7 is not one of 0 (outputs), 1 (increments), 2 (gains)"], integers={"blending": 7})


def test_scheduling_on_the_measurement_needs_a_rising_map(capfd):
    refused(capfd, ["scheduling = measurement", "rises with y", "at v = 3 V"], integers={"scheduling": 1}, reals={"ss_y": 0.0, "ss_yv": 0.0})


@pytest.mark.parametrize("name", ["feedforward_gain", "setpoint_feedforward_gain"])
def test_a_negative_feedforward_gain_is_refused(capfd, name, tmp_path):
    # Set by the master: refused by fmi2SetReal against the declared range.
    with pytest.raises(Exception):
        controller(reals={name: -0.5})
    out = capfd.readouterr().out
    assert f'variable "{name}" = -0.5 is outside its range [0, inf]' in out, out
    # From a parameter file, which no range guards: refused at initialisation.
    preset = tmp_path / "negative.json"
    preset.write_text(json.dumps({**shipped(), name: -0.5}))
    slave = controller(initialise=False)
    slave.fmu.setString([slave.vr["parameter_file"]], [str(preset)])
    with pytest.raises(Exception):
        slave.fmu.exitInitializationMode()
    out = capfd.readouterr().out
    assert f"{name} = -0.5: a feedforward's scale must not be negative" in out, out
