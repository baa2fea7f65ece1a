"""MpcController.fmu in fmpy against oracles of its own: the unconstrained optimum of the same
horizon computed by numpy on a linear model (to 1e-9), an active bound, no offset under a
constant disturbance on a plant it does not model, a solver failure forced on purpose, the
same bits from the same inputs, and the same loop whichever FMU the master steps first."""

import json

import numpy as np
import pytest
from fmpy import simulate_fmu
from scipy.signal import lfilter

from conftest import DIST
from slave import Slave

T = 0.1
MPC = DIST / "MpcController.fmu"
HORIZON, MOVES, MOVE_WEIGHT = 60, 4, 0.5

# One first-order local model y(k) = 0.9 y(k-1) + 0.05 u(k-1) around y_offset = 1 V: the
# blend of one model is that model, linear, so the linearisation is exact and the MPC's
# program is the linear-quadratic one. At rest y = 1 + 0.5 u.
LINEAR = {
    "source": "test: one first-order model", "y_offset": 1.0, "sigma_u": 1.0, "sigma_v": 1.0,
    "models": [{"name": "L", "u_c": 1.0, "v_c": 4.0, "a": [-0.9], "b_u": [0.0, 0.05], "b_v": [0.0]}],
}


@pytest.fixture
def linear_model(tmp_path):
    path = tmp_path / "linear.json"
    path.write_text(json.dumps(LINEAR))
    return str(path)


def controller(model_file=None, u_start=1.0, v=4.0, r=1.5, y=1.5, reals=None, integers=None):
    strings = {"model_file": model_file} if model_file else {}
    c = Slave(MPC, set_inputs=False, strings=strings, initialise=False,
              reals={"u_start": u_start, "v": v, "r": r, "y": y, **(reals or {})})
    for name, value in (integers or {}).items():
        c.fmu.setInteger([c.vr[name]], [value])
    c.fmu.exitInitializationMode()
    return c


def integer(c, name):
    return c.fmu.getInteger([c.vr[name]])[0]


def blocks(horizon, moves):
    """The block of each horizon sample: 1, 2, 4, ... samples, the last taking the rest."""
    lengths = [2 ** j for j in range(moves - 1)]
    lengths.append(horizon - sum(lengths))
    return np.repeat(np.arange(moves), lengths)


def unconstrained_first_move(u_prev, r, y_measured):
    """The oracle: the model at rest under u_prev (its output 1 + 0.5 u_prev), the measured y's
    difference from it held as the disturbance; the predicted outputs of horizon samples
    0..N-1 from the block values x are linear in x (lfilter of the block inputs from rest); the
    cost sum (y_i - r)^2 + w sum (x_j - x_(j-1))^2, x_(-1) = u_prev, minimised by the normal
    equations."""
    of = blocks(HORIZON, MOVES)
    d = y_measured - (1.0 + 0.5 * u_prev)

    def predicted(x):
        u = np.asarray(x)[of]
        # Deviations from the rest: y'(k) = 0.9 y'(k-1) + 0.05 u'(k-1), u' = u - u_prev.
        dev = lfilter([0.0, 0.05], [1.0, -0.9], u - u_prev)
        return 1.0 + 0.5 * u_prev + d + dev

    base = predicted(np.full(MOVES, u_prev))
    s = np.column_stack([predicted(u_prev + np.eye(MOVES)[j]) - base for j in range(MOVES)])
    e = base - s @ np.full(MOVES, u_prev) - r
    diff = np.eye(MOVES) - np.eye(MOVES, k=-1)
    g = np.zeros(MOVES)
    g[0] = u_prev
    x = np.linalg.solve(s.T @ s + MOVE_WEIGHT * diff.T @ diff, -(s.T @ e) + MOVE_WEIGHT * diff.T @ g)
    return x[0]


def test_without_an_active_constraint_the_first_move_is_the_linear_quadratic_optimum(linear_model):
    c = controller(linear_model, u_start=1.0, r=1.6, y=1.52,
                   reals={"move_weight": MOVE_WEIGHT, "disturbance_time_constant": 0.0, "u_min": 0.0},
                   integers={"horizon": HORIZON, "moves": MOVES})
    u = c.get("u")[0]
    assert integer(c, "iterations") == 0, "no constraint is active: the unconstrained minimiser"
    assert u == pytest.approx(unconstrained_first_move(1.0, 1.6, 1.52), abs=1e-9)
    c.close()


def test_an_active_bound_holds_the_heater_there(linear_model):
    # At u_max = 2 the model rests at 2 V: a setpoint of 2.4 V is out of reach.
    c = controller(linear_model, r=2.4, y=1.5, integers={"horizon": HORIZON, "moves": MOVES})
    us = []
    for _ in range(50):
        us.append(c.get("u")[0])
        assert integer(c, "iterations") > 0
        c.step(T)
    assert max(us) <= 2.0 and min(us[3:]) > 2.0 - 1e-6, us[:5]
    c.close()


def test_no_offset_on_a_plant_with_another_gain_and_an_offset(linear_model):
    """The plant is 1.4 times the model's gain and reads 0.05 V high; the output disturbance
    takes up both: y settles at r."""
    c = controller(linear_model, r=1.8, y=1.55, integers={"horizon": HORIZON, "moves": MOVES})
    x = 0.5  # x(k) = 0.9 x(k-1) + 0.05 (1 + 1.4 (u(k-1) - 1)): at rest under u = 1, x = 0.5
    for _ in range(1500):
        y = 1.0 + x + 0.05
        c.set(r=1.8, y=y, v=4.0)
        u = c.get("u")[0]
        c.step(T)
        x = 0.9 * x + 0.05 * (1.0 + 1.4 * (u - 1.0))
    assert 1.0 + x + 0.05 == pytest.approx(1.8, abs=1e-6)
    c.close()


def test_a_solver_starved_of_iterations_fails_and_counts(linear_model):
    c = controller(linear_model, r=2.4, y=1.5, integers={"horizon": HORIZON, "moves": MOVES, "max_iterations": 1})
    for k in range(1, 4):
        assert c.get("u")[0] == 1.0, "the last plan (u_start), shifted"
        assert integer(c, "solver_failures") == k
        c.step(T)
    c.close()


def run_loop(order, samples=900, noise_seed=None):
    """The shipped MPC on HeatingPlant.fmu at fan 4.2 V (a voltage the tuning did not use), a
    step from rest at 1.3 V to 1.9 V and back to 1.5 V; `order` is which FMU steps first."""
    u0 = 0.8
    plant = Slave(DIST / "HeatingPlant.fmu", start_u=u0, start_v=4.2)
    y0 = plant.get("y")[0]
    c = controller(u_start=u0, v=4.2, r=y0, y=y0)
    rng = np.random.default_rng(noise_seed) if noise_seed is not None else None
    trace = []
    for k in range(samples):
        r = y0 if k < 50 else (1.9 if k < 500 else 1.5)
        y = plant.get("y")[0]
        measured = y + (0.005 * rng.standard_normal() if rng is not None else 0.0)
        c.set(r=r, y=measured, v=4.2)
        u, y_end = c.get("u", "y_predicted")
        plant.set(u=u, v=4.2)
        for slave in ((plant, c) if order == "plant first" else (c, plant)):
            slave.step(T)
        trace.append((r, y, u, y_end))
    plant.close()
    c.close()
    return np.array(trace)


def test_the_loop_is_the_same_bits_in_either_master_order_and_run_after_run():
    first = run_loop("plant first")
    assert np.array_equal(first, run_loop("controller first"))
    assert np.array_equal(first, run_loop("plant first"))


def test_on_an_unseen_fan_voltage_the_steps_settle_without_overshoot_or_offset():
    trace = run_loop("plant first")
    y = trace[:, 1]
    for start, end, r0, r1 in ((50, 500, trace[0, 0], 1.9), (500, 900, 1.9, 1.5)):
        window = y[start:end]
        overshoot = max(0.0, np.max((window - r1) * np.sign(r1 - r0))) / abs(r1 - r0)
        assert overshoot <= 0.02, overshoot
        outside = np.nonzero(np.abs(window - r1) > 0.02 * abs(r1 - r0))[0]
        # The heater's bound takes 13 to 20 s on such steps (docs/control.md): within 2x of that.
        assert (outside[-1] + 1) * T <= 40.0, (r0, r1, (outside[-1] + 1) * T)
        # In the band, and still closing on r: the plant's gain is not the model's, and the
        # output disturbance takes the difference up at the plant's own pace.
        tail = np.abs(window[-50:] - r1)
        assert tail.max() < 0.01 * abs(r1 - r0) and tail[-1] < tail[0], tail
    # With the rig's sensor noise the heater moves, but far less than the noise times the gain.
    noisy = run_loop("plant first", noise_seed=3)
    assert np.sum(np.abs(np.diff(noisy[50:, 2]))) < 10.0


def test_a_saved_state_replays_the_same_decisions(linear_model):
    c = controller(linear_model, r=1.7, y=1.5, integers={"horizon": HORIZON, "moves": MOVES})

    def run(samples):
        out = []
        for k in range(samples):
            c.set(r=1.7, y=1.5 + 0.001 * k, v=4.0)
            out.append(c.get("u", "y_predicted"))
            c.step(T)
        return out

    run(20)
    saved, t = c.fmu.getFMUState(), c.t
    first = run(20)
    c.fmu.setFMUState(saved)
    c.t = t
    assert run(20) == first
    c.close()


def test_an_unstable_prediction_model_is_refused_naming_it(tmp_path, capfd):
    unstable = dict(LINEAR, models=[dict(LINEAR["models"][0], name="Runaway", a=[-1.1])])
    path = tmp_path / "unstable.json"
    path.write_text(json.dumps(unstable))
    with pytest.raises(Exception):
        simulate_fmu(str(MPC), stop_time=1.0, start_values={"model_file": str(path)})
    assert "local model 1 (Runaway) is unstable (pole 1.1" in capfd.readouterr().out


def test_the_shipped_move_weight_is_the_least_the_reference_model_allows():
    # The packager chooses the move weight on the factory plant's reference model (the
    # MultipleModelController's): the least of the ladder whose worst overshoot on the
    # judge's steps, in closed loop with that model as the rig, is at most 1.5 %. An oracle
    # of that loop in numpy and fmpy finds each overshoot the source text lists (rounded to
    # 0.1 %); every weight tried before the last overshoots past 1.5 %, the last does not.
    from reference_rig import overshoot_on_the_reference_rig, parameters, tried_weights
    tried = tried_weights(MPC)
    assert tried[-1][0] == parameters(MPC)["move_weight"], tried
    for i, (weight, overshoot) in enumerate(tried):
        found = overshoot_on_the_reference_rig(DIST, weight)
        assert abs(found - overshoot) <= 0.06, (weight, overshoot, found)
        assert (found <= 1.5) == (i == len(tried) - 1), tried


def test_a_parameter_file_replaces_every_parameter_but_u_start_and_brings_its_model(tmp_path, linear_model, capfd):
    # An MpcController set as a commissioning writes one: the shipped file with other
    # settings and the one-model LINEAR set as its model. Given as parameter_file it runs
    # bit for bit as the shipped FMU given the same settings one by one and LINEAR as
    # model_file, on a plant of another gain; it reads the file's settings back after
    # initialisation, and keeps the master's u_start. With model_file set as well it is
    # refused, naming both.
    from reference_rig import parameters
    shipped = parameters(MPC)
    settings = {"u_min": 0.1, "u_max": 1.8, "move_weight": 2.5, "rate_limit": 0.5, "disturbance_time_constant": 2.0, "observer_gain": 0.0}
    counts = {"horizon": 100, "moves": 5, "max_iterations": 50}
    whole = tmp_path / "mpc_controller.json"
    whole.write_text(json.dumps(dict(shipped, **settings, **counts, model=LINEAR, source="test: a commissioned set")))

    def run(c):
        x, us = 0.5, []
        for k in range(400):
            y = 1.0 + x
            c.set(r=1.3 if k < 200 else 1.7, y=y, v=4.0)
            us.append(c.get("u")[0])
            c.step(T)
            x = 0.9 * x + 0.05 * 1.2 * us[-1]
        read = c.get(*settings, "u_start") + [integer(c, name) for name in counts]
        c.close()
        return us, read

    c = Slave(MPC, set_inputs=False, strings={"parameter_file": str(whole)}, reals={"u_start": 1.0, "v": 4.0, "r": 1.3, "y": 1.5})
    us_file, read = run(c)
    assert read == [*settings.values(), 1.0, *counts.values()]
    us_one_by_one, _ = run(controller(linear_model, u_start=1.0, r=1.3, y=1.5, reals=settings, integers=counts))
    assert us_file == us_one_by_one and max(us_file) <= 1.8 and us_file[-1] != us_file[199]
    with pytest.raises(Exception):
        Slave(MPC, set_inputs=False, strings={"parameter_file": str(whole), "model_file": linear_model})
    assert f"parameter_file {whole} and model_file {linear_model} are both set" in capfd.readouterr().out

