"""The NarmaxPlant FMU, driven by fmpy with random u, v, random sigma_u, sigma_v and random
scheduling delays, against an independent numpy implementation of eq. 2.7, 3.2, 4.1 and
4.2 with the weights of sample k taken at (u(k - d_u), v(k - d_v)), on the parameter sets
the FMU ships in its resources."""

import json
import zipfile

import numpy as np
import pytest
from fmpy import simulate_fmu

from slave import Slave

N_STEPS = 1500


def shipped_set(fmu_file, name):
    with zipfile.ZipFile(fmu_file) as archive:
        return json.loads(archive.read(f"resources/{name}"))


def oracle(params, u, v, sigma_u, sigma_v, delay_u=0, delay_v=0, interface_models=None):
    """Zero initial history (inputs and outputs 0 before the start); the shared past outputs
    are the blended ones (eq. 2.7); the weights of sample k at (u(k - delay_u), v(k - delay_v));
    weights 0 for the interface's models the set does not have."""
    models = params["models"]
    centres = np.array([[m["u_c"], m["v_c"]] for m in models])
    y_dev = np.zeros(len(u))
    weights = np.zeros((len(u), interface_models or len(models)))
    past = lambda x, k, lag: x[k - lag] if k - lag >= 0 else 0.0
    for k in range(len(u)):
        z = past(u, k, delay_u), past(v, k, delay_v)
        exponent = -0.5 * (((z[0] - centres[:, 0]) / sigma_u) ** 2 + ((z[1] - centres[:, 1]) / sigma_v) ** 2)
        rho = np.exp(exponent - exponent.max())
        w = rho / rho.sum()
        local = []
        for m in models:
            f = m.get("intercept", 0.0)
            f -= sum(a * past(y_dev, k, j + 1) for j, a in enumerate(m["a"]))
            f += sum(b * past(u, k, j) for j, b in enumerate(m["b_u"]))
            f += sum(b * past(v, k, j) for j, b in enumerate(m["b_v"]))
            local.append(f)
        y_dev[k] = w @ np.array(local)
        weights[k, :len(models)] = w
    return params["y_offset"] + y_dev, weights


def weight_names(slave):
    return sorted((n for n in slave.vr if n[0] == "w" and n[1:].isdigit()), key=lambda n: int(n[1:]))


def run(fmu_file, u, v, reals, booleans=None, strings=None, integers=None):
    slave = Slave(fmu_file, start_u=u[0], start_v=v[0], reals=reals,
                  booleans={"start_in_equilibrium": False, **(booleans or {})}, strings=strings, initialise=False)
    for name, value in (integers or {}).items():
        slave.fmu.setInteger([slave.vr[name]], [value])
    slave.fmu.exitInitializationMode()
    names = ["y"] + weight_names(slave)
    ys, ws = [], []
    for uk, vk in zip(u, v):
        slave.set(u=uk, v=vk)
        values = slave.get(*names)
        ys.append(values[0])
        ws.append(values[1:])
        slave.step(0.1)
    slave.close()
    return np.array(ys), np.array(ws)


def test_the_shipped_scheduling_delays_are_the_shipped_sets(narmax_fmu):
    from fmpy import read_model_description
    starts = {v.name: v.start for v in read_model_description(str(narmax_fmu)).modelVariables}
    params = shipped_set(narmax_fmu, "parameters.json")
    assert int(starts["scheduling_delay_u"]) == params.get("scheduling_delay_u", 0)
    assert int(starts["scheduling_delay_v"]) == params.get("scheduling_delay_v", 0)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_identified_set_matches_numpy(narmax_fmu, seed):
    rng = np.random.default_rng(seed)
    u, v = rng.uniform(0.0, 2.0, N_STEPS), rng.uniform(3.0, 5.0, N_STEPS)
    sigma_u, sigma_v = rng.uniform(0.1, 1.0, 2)
    params = shipped_set(narmax_fmu, "parameters.json")
    # Seed 1 keeps the shipped delays; the others set random ones as Integer parameters.
    delays = (params.get("scheduling_delay_u", 0), params.get("scheduling_delay_v", 0)) if seed == 1 else tuple(int(d) for d in rng.integers(0, 15, 2))
    integers = {} if seed == 1 else {"scheduling_delay_u": delays[0], "scheduling_delay_v": delays[1]}
    y, w = run(narmax_fmu, u, v, reals={"sigma_u": sigma_u, "sigma_v": sigma_v}, integers=integers)
    expected_y, expected_w = oracle(params, u, v, sigma_u, sigma_v, *delays)
    np.testing.assert_allclose(w, expected_w, rtol=0, atol=1e-12)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y, expected_y, rtol=0, atol=1e-9)


def test_paper_set_selected_by_parameter_file_matches_numpy(narmax_fmu):
    # The paper's H21 is unstable, so it runs only with allow_unstable, and only briefly.
    # paper.json has no scheduling delays (the paper's u(k), v(k)) and four models: where
    # the interface has more, their weights read 0.
    rng = np.random.default_rng(4)
    u, v = rng.uniform(0.0, 2.0, 200), rng.uniform(3.0, 5.0, 200)
    params = shipped_set(narmax_fmu, "paper.json")
    interface = len(shipped_set(narmax_fmu, "parameters.json")["models"])
    y, w = run(narmax_fmu, u, v, reals={}, booleans={"allow_unstable": True}, strings={"parameter_file": "paper.json"})
    expected_y, expected_w = oracle(params, u, v, params["sigma_u"], params["sigma_v"], interface_models=interface)
    assert w.shape == (200, interface)
    np.testing.assert_allclose(w, expected_w, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y, expected_y, rtol=1e-9, atol=1e-9)


def test_a_smaller_set_fills_the_first_models_and_the_others_read_zero(narmax_fmu, tmp_path):
    # The shipped set without its last model, from a file with scheduling delays of its own.
    params = shipped_set(narmax_fmu, "parameters.json")
    smaller = dict(params, models=params["models"][:-1], scheduling_delay_u=4, scheduling_delay_v=2)
    path = tmp_path / "smaller.json"
    path.write_text(json.dumps(smaller))
    rng = np.random.default_rng(5)
    u, v = rng.uniform(0.0, 2.0, 300), rng.uniform(3.0, 5.0, 300)
    y, w = run(narmax_fmu, u, v, reals={}, strings={"parameter_file": str(path)})
    expected_y, expected_w = oracle(smaller, u, v, smaller["sigma_u"], smaller["sigma_v"], 4, 2, interface_models=len(params["models"]))
    assert (w[:, -1] == 0).all()
    np.testing.assert_allclose(w, expected_w, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y, expected_y, rtol=0, atol=1e-9)


def test_paper_set_is_refused_naming_h21_and_its_pole(narmax_fmu, capfd):
    # fmpy's default logger prints each message. (A custom `logger=` would go through fmpy's
    # logging proxy, which keeps the callback in a global: once that callback is collected,
    # the next FMU that logs crashes the interpreter, so these tests do not use one.)
    from fmpy import simulate_fmu
    with pytest.raises(Exception):
        simulate_fmu(str(narmax_fmu), stop_time=1.0, start_values={"parameter_file": "paper.json"})
    out = capfd.readouterr().out
    assert "H21" in out and "1.3238" in out, out


def test_a_parameter_file_with_more_models_than_the_interface_is_refused_with_its_name(narmax_fmu, tmp_path, capfd):
    from fmpy import simulate_fmu
    params = shipped_set(narmax_fmu, "parameters.json")
    count = len(params["models"]) + 1
    params["models"] = params["models"] + params["models"][:1]
    bad = tmp_path / "too many models.json"
    bad.write_text(json.dumps(params))
    with pytest.raises(Exception):
        simulate_fmu(str(narmax_fmu), stop_time=1.0, start_values={"parameter_file": str(bad)})
    out = capfd.readouterr().out
    assert "too many models.json" in out and f"{count} models" in out, out


@pytest.mark.parametrize("name,value", [("scheduling_delay_u", -1), ("scheduling_delay_v", 101)])
def test_a_scheduling_delay_out_of_range_is_refused_naming_it(narmax_fmu, capfd, name, value):
    from fmpy import simulate_fmu
    with pytest.raises(Exception):
        simulate_fmu(str(narmax_fmu), stop_time=1.0, start_values={name: value})
    out = capfd.readouterr().out
    assert f"{name} = {value}" in out, out


@pytest.mark.parametrize("parameter_file", ["", "paper.json"])
def test_at_rest_the_output_stays_at_the_blends_equilibrium(narmax_fmu, parameter_file):
    # Under constant inputs equal to u_start, v_start the FMU starts at the blend's rest and
    # stays there. numpy solves the rest by hand: with the weights w_i at (u_start, v_start)
    # (every past input is the start's), y_dev = sum_i w_i (-A_i(1) + 1) y_dev + sum_i w_i
    # (B_u,i(1) u + B_v,i(1) v + c_i), linear in y_dev.
    u_start, v_start = 1.3, 3.7
    params = shipped_set(narmax_fmu, parameter_file or "parameters.json")
    centres = np.array([[m["u_c"], m["v_c"]] for m in params["models"]])
    rho = np.exp(-0.5 * (((u_start - centres[:, 0]) / params["sigma_u"]) ** 2 + ((v_start - centres[:, 1]) / params["sigma_v"]) ** 2))
    w = rho / rho.sum()
    slope = 1 + sum(wi * sum(m["a"]) for wi, m in zip(w, params["models"]))
    driven = sum(wi * (sum(m["b_u"]) * u_start + sum(m["b_v"]) * v_start + m.get("intercept", 0.0)) for wi, m in zip(w, params["models"]))
    rest = params["y_offset"] + driven / slope
    slave = Slave(narmax_fmu, start_u=u_start, start_v=v_start, booleans={"allow_unstable": True},
                  strings={"parameter_file": parameter_file})
    ys = []
    # The paper's blend there is unstable (H21): a short run, before rounding errors grow.
    for _ in range(30 if parameter_file else 300):
        ys.append(slave.get("y")[0])
        slave.step(0.1)
    slave.close()
    np.testing.assert_allclose(ys, rest, rtol=0, atol=1e-9)


def test_widths_too_narrow_for_any_weight_are_named(narmax_fmu, capfd):
    # With sigma_u = 1e-200 every regime's exponent -((z - c) / sigma)^2 / 2 overflows to -inf
    # at the start point and the weights would be NaN; this used to be reported as "the blended
    # model has no equilibrium".
    with pytest.raises(Exception):
        simulate_fmu(str(narmax_fmu), stop_time=1.0, start_values={"sigma_u": 1e-200})
    out = capfd.readouterr().out
    assert "the validity functions give no weight at (u, v) = (0, 4)" in out and "sigma_u = 1e-200" in out, out
