"""The NarmaxPlant FMU, driven by fmpy with random u, v and random sigma_u, sigma_v,
against an independent numpy implementation of eq. 2.7, 3.2, 4.1 and 4.2 on the
parameter sets the FMU ships in its resources."""

import json
import zipfile

import numpy as np
import pytest

from slave import Slave

N_STEPS = 1500


def shipped_set(fmu_file, name):
    with zipfile.ZipFile(fmu_file) as archive:
        return json.loads(archive.read(f"resources/{name}"))


def oracle(params, u, v, sigma_u, sigma_v):
    """Zero initial history; the shared past outputs are the blended ones (eq. 2.7)."""
    models = params["models"]
    centres = np.array([[m["u_c"], m["v_c"]] for m in models])
    y_dev = np.zeros(len(u))
    weights = np.zeros((len(u), len(models)))
    past = lambda x, k, lag: x[k - lag] if k - lag >= 0 else 0.0
    for k in range(len(u)):
        rho = np.exp(-0.5 * (((u[k] - centres[:, 0]) / sigma_u) ** 2 + ((v[k] - centres[:, 1]) / sigma_v) ** 2))
        w = rho / rho.sum()
        local = []
        for m in models:
            f = m.get("intercept", 0.0)
            f -= sum(a * past(y_dev, k, j + 1) for j, a in enumerate(m["a"]))
            f += sum(b * past(u, k, j) for j, b in enumerate(m["b_u"]))
            f += sum(b * past(v, k, j) for j, b in enumerate(m["b_v"]))
            local.append(f)
        y_dev[k] = w @ np.array(local)
        weights[k] = w
    return params["y_offset"] + y_dev, weights


def run(fmu_file, u, v, reals, booleans=None, strings=None):
    slave = Slave(fmu_file, start_u=u[0], start_v=v[0], reals=reals,
                  booleans={"start_in_equilibrium": False, **(booleans or {})}, strings=strings)
    names = ["y"] + sorted((n for n in slave.vr if n[0] == "w" and n[1:].isdigit()), key=lambda n: int(n[1:]))
    ys, ws = [], []
    for uk, vk in zip(u, v):
        slave.set(u=uk, v=vk)
        values = slave.get(*names)
        ys.append(values[0])
        ws.append(values[1:])
        slave.step(0.1)
    slave.close()
    return np.array(ys), np.array(ws)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_identified_set_matches_numpy(narmax_fmu, seed):
    rng = np.random.default_rng(seed)
    u, v = rng.uniform(0.0, 2.0, N_STEPS), rng.uniform(3.0, 5.0, N_STEPS)
    sigma_u, sigma_v = rng.uniform(0.1, 1.0, 2)
    y, w = run(narmax_fmu, u, v, reals={"sigma_u": sigma_u, "sigma_v": sigma_v})
    expected_y, expected_w = oracle(shipped_set(narmax_fmu, "parameters.json"), u, v, sigma_u, sigma_v)
    np.testing.assert_allclose(w, expected_w, rtol=0, atol=1e-12)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y, expected_y, rtol=0, atol=1e-9)


def test_paper_set_selected_by_parameter_file_matches_numpy(narmax_fmu):
    # The paper's H21 is unstable, so it runs only with allow_unstable, and only briefly.
    rng = np.random.default_rng(4)
    u, v = rng.uniform(0.0, 2.0, 200), rng.uniform(3.0, 5.0, 200)
    params = shipped_set(narmax_fmu, "paper.json")
    y, w = run(narmax_fmu, u, v, reals={}, booleans={"allow_unstable": True}, strings={"parameter_file": "paper.json"})
    expected_y, expected_w = oracle(params, u, v, params["sigma_u"], params["sigma_v"])
    np.testing.assert_allclose(w, expected_w, rtol=0, atol=1e-12)
    np.testing.assert_allclose(y, expected_y, rtol=1e-9, atol=1e-9)


def test_paper_set_is_refused_naming_h21_and_its_pole(narmax_fmu, capfd):
    # fmpy's default logger prints each message. (A custom `logger=` would go through fmpy's
    # logging proxy, which keeps the callback in a global: once that callback is collected,
    # the next FMU that logs crashes the interpreter, so these tests do not use one.)
    from fmpy import simulate_fmu
    with pytest.raises(Exception):
        simulate_fmu(str(narmax_fmu), stop_time=1.0, start_values={"parameter_file": "paper.json"})
    out = capfd.readouterr().out
    assert "H21" in out and "1.3238" in out, out


def test_a_bad_parameter_file_is_refused_with_its_name(narmax_fmu, tmp_path, capfd):
    from fmpy import simulate_fmu
    bad = tmp_path / "three models.json"
    params = shipped_set(narmax_fmu, "paper.json")
    params["models"] = params["models"][:3]
    bad.write_text(json.dumps(params))
    with pytest.raises(Exception):
        simulate_fmu(str(narmax_fmu), stop_time=1.0, start_values={"parameter_file": str(bad)})
    out = capfd.readouterr().out
    assert "three models.json" in out and "3 models" in out, out
