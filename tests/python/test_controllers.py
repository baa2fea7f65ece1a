"""The controller FMUs through fmpy: the single PID against scipy.signal.lfilter of eq. 5.1,
saturation and the unsaturated state, the multiple-model controller's weights against numpy's
eq. 4.1/4.2 at (u(k-1), v(k)) (scheduling = 0), equal local controllers against the single
PID, and bad parameters refused at initialisation with a logged reason."""

import json
import zipfile

import numpy as np
import pytest
from fmpy import simulate_fmu
from scipy import signal

from slave import Slave

N = 1000


def run(fmu_file, e, v=None, reals=None, strings=None, booleans=None, integers=None):
    """Drives r = e, y = 0 (so the error is e, with the reference model off unless `reals`
    sets reference_time); returns u, u_unsaturated and any weights."""
    reals = {"r": e[0], "y": 0.0, "reference_time": 0.0, **(reals or {})}
    slave = Slave(fmu_file, reals=reals, strings=strings, booleans=booleans, set_inputs=False, initialise=False)
    for name, value in (integers or {}).items():
        slave.fmu.setInteger([slave.vr[name]], [value])
    slave.fmu.exitInitializationMode()
    weights = sorted((n for n in slave.vr if n.startswith("w") and n[1:].isdigit()), key=lambda n: int(n[1:]))
    us, xs, ws = [], [], []
    for k, ek in enumerate(e):
        slave.set(r=ek, y=0.0, **({"v": v[k]} if v is not None else {}))
        u, x, *w = slave.get("u", "u_unsaturated", *weights)
        us.append(u)
        xs.append(x)
        ws.append(w)
        slave.step(0.1)
    slave.close()
    return np.array(us), np.array(xs), np.array(ws)


A, B = [2.0, -3.1, 1.2], [-1.0, 0.0]   # an integrating filter (b1 = -1) with K_I T = sum(a) = 0.1


def test_pid_equals_lfilter_when_the_limits_are_out_of_reach(pid_fmu):
    e = np.random.default_rng(1).normal(0.0, 1.0, N)
    reals = {"a0": A[0], "a1": A[1], "a2": A[2], "b1": B[0], "b2": B[1], "u_min": -1e9, "u_max": 1e9}
    u, x, _ = run(pid_fmu, e, reals=reals)
    expected = signal.lfilter(A, [1.0, *B], e)
    np.testing.assert_allclose(u, expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(x, expected, rtol=0, atol=1e-9)


def test_gains_are_mapped_by_the_papers_formulas(pid_fmu):
    kp, ki, kd, t = 0.7, 0.3, 0.05, 0.1
    a = [kp + ki * t / 2 + kd / t, -kp + ki * t / 2 - 2 * kd / t, kd / t]
    e = np.random.default_rng(2).normal(0.0, 1.0, 300)
    u, _, _ = run(pid_fmu, e, reals={"Kp": kp, "Ki": ki, "Kd": kd, "u_min": -1e9, "u_max": 1e9}, booleans={"use_gains": True})
    np.testing.assert_allclose(u, signal.lfilter(a, [1.0, -1.0, 0.0], e), rtol=0, atol=1e-9)


def test_saturation_keeps_u_in_its_limits_and_a_pd_state_unsaturated(pid_fmu):
    # The paper's D11 is a PD controller (a0 + a1 + a2 = 0): its unsaturated output must be the
    # plain filter output, whatever the saturation did.
    d11 = [195.5, -385.5, 190.0]
    e = np.random.default_rng(3).normal(0.0, 0.02, N)
    u, x, _ = run(pid_fmu, e, reals={"a0": d11[0], "a1": d11[1], "a2": d11[2], "b1": -1.0, "b2": 0.0, "u_min": 0.0, "u_max": 2.0})
    assert u.min() >= 0.0 and u.max() <= 2.0
    assert (u == 0.0).any() and (u == 2.0).any(), "the test must saturate on both sides"
    np.testing.assert_allclose(x, signal.lfilter(d11, [1.0, -1.0, 0.0], e), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(u, np.clip(x, 0.0, 2.0))


def test_integral_action_does_not_wind_up(pid_fmu):
    e = np.ones(600)   # a constant error the output cannot remove
    u, x, _ = run(pid_fmu, e, reals={"Kp": 1.0, "Ki": 1.0, "Kd": 0.0, "u_min": 0.0, "u_max": 2.0}, booleans={"use_gains": True})
    assert u.max() <= 2.0 and x.max() < 2.2, x.max()   # without anti-windup x would reach 1 + 0.1 * 599.5 = 61


def shipped(fmu_file, name="parameters.json"):
    with zipfile.ZipFile(fmu_file) as archive:
        return json.loads(archive.read(f"resources/{name}"))


def test_multiple_model_weights_are_eq_4_1_at_the_previous_output_and_the_fan(mm_controller_fmu):
    # scheduling = 0: the paper's scheduling point (u(k-1), v(k)).
    rng = np.random.default_rng(4)
    e, v = rng.normal(0.0, 0.05, N), rng.uniform(3.0, 5.0, N)
    sigma_u, sigma_v = rng.uniform(0.2, 1.0, 2)
    u, _, w = run(mm_controller_fmu, e, v=v, reals={"sigma_u": sigma_u, "sigma_v": sigma_v}, integers={"scheduling": 0})
    params = shipped(mm_controller_fmu)
    centres = np.array([[c["u_c"], c["v_c"]] for c in params["controllers"]])
    u_previous = np.concatenate([[params["u_start"]], u[:-1]])
    rho = np.exp(-0.5 * (((u_previous[:, None] - centres[None, :, 0]) / sigma_u) ** 2
                         + ((v[:, None] - centres[None, :, 1]) / sigma_v) ** 2))
    np.testing.assert_allclose(w, rho / rho.sum(axis=1, keepdims=True), rtol=0, atol=1e-12)


@pytest.mark.parametrize("blending", ["outputs", "gains"])
def test_equal_local_controllers_equal_the_single_pid(mm_controller_fmu, pid_fmu, tmp_path, blending):
    # Without feedforward, the blend of equal controllers is that controller, in the paper's
    # form and in the gains form (one shared integral, the same conditional integration).
    rng = np.random.default_rng(5)
    e, v = rng.normal(0.0, 0.05, N), rng.uniform(3.0, 5.0, N)
    params = shipped(mm_controller_fmu)
    params["blending"], params["feedforward"], params["reference"] = blending, False, None
    for c in params["controllers"]:
        c["a"], c["b"] = A, B
    preset = tmp_path / "equal.json"
    preset.write_text(json.dumps(params))
    u_multiple, _, _ = run(mm_controller_fmu, e, v=v, strings={"parameter_file": str(preset)})
    single = {"a0": A[0], "a1": A[1], "a2": A[2], "b1": B[0], "b2": B[1], "u_min": params["u_min"], "u_max": params["u_max"]}
    u_single, _, _ = run(pid_fmu, e, reals=single)
    np.testing.assert_allclose(u_multiple, u_single, rtol=0, atol=1e-12)


def refused(fmu_file, capfd, fragments, **start_values):
    with pytest.raises(Exception):
        simulate_fmu(str(fmu_file), stop_time=1.0, start_values=start_values)
    out = capfd.readouterr().out
    assert all(f in out for f in fragments), out


def test_bad_limits_are_refused(pid_fmu, capfd):
    refused(pid_fmu, capfd, ["u_min = 2", "below u_max = 1"], u_min=2.0, u_max=1.0)


def test_an_unstable_local_controller_is_refused_naming_its_pole(pid_fmu, mm_controller_fmu, capfd):
    # 1 - 3 z^-1 + 0 z^-2 = (z - 3) / z: a pole at 3 (the integrator's pole moved out).
    refused(pid_fmu, capfd, ["local controller 1 is unstable", "[b1, b2] = [-3.0, 0.0]", "pole 3", "modulus 3.0000"], b1=-3.0, b2=0.0, use_gains=False)
    # (z - 1)^2 = z^2 - 2 z + 1: a double integrator, the second pole on the circle at 1.
    refused(mm_controller_fmu, capfd, ["local controller 2 is unstable", "[b1, b2] = [-2.0, 1.0]", "modulus 1.0000"], d2_b1=-2.0, d2_b2=1.0)


def test_bad_sigma_is_refused(mm_controller_fmu, capfd):
    refused(mm_controller_fmu, capfd, ["sigma_v = 0", "must be positive"], sigma_v=0.0)


def test_a_preset_with_another_number_of_controllers_is_refused(mm_controller_fmu, capfd, tmp_path):
    params = shipped(mm_controller_fmu)
    params["controllers"] = params["controllers"][:3]
    preset = tmp_path / "three.json"
    preset.write_text(json.dumps(params))
    refused(mm_controller_fmu, capfd, ["three.json", "has 3 local controllers", "interface has 4"], parameter_file=str(preset))


def test_nan_and_infinite_parameters_are_refused(pid_fmu, capfd):
    refused(pid_fmu, capfd, ['"a1" = inf is not a finite number'], a1=float("inf"))
    slave = Slave(pid_fmu, set_inputs=False, initialise=False)
    with pytest.raises(Exception):
        slave.fmu.setReal([slave.vr["a0"]], [float("nan")])
    assert "NaN" in capfd.readouterr().out


def test_the_single_pid_takes_a_parameter_file_by_path(pid_fmu, tmp_path, capfd):
    # A commissioned set drops into the single PID as into the multiple model: the file's
    # filter replaces the shipped one (eq. 5.1 against lfilter, limits out of reach, one
    # degree of freedom), and a file for four local controllers is refused, naming it.
    params = shipped(pid_fmu)
    params.update(u_min=-1e9, u_max=1e9, reference=None)
    params["controllers"][0]["a"], params["controllers"][0]["b"] = A, B
    preset = tmp_path / "commissioned_pid.json"
    preset.write_text(json.dumps(params))
    e = np.random.default_rng(7).normal(0.0, 0.05, N)
    u, _, _ = run(pid_fmu, e, strings={"parameter_file": str(preset)})
    np.testing.assert_allclose(u, signal.lfilter(A, [1.0, *B], e), rtol=0, atol=1e-9)
    params["controllers"] = params["controllers"] * 4
    preset.write_text(json.dumps(params))
    refused(pid_fmu, capfd, [str(preset), "has 4 local controllers, this FMU's interface has 1"], parameter_file=str(preset))
