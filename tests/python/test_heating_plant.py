"""The HeatingPlant FMU through fmpy: rest is an equilibrium at the analytic steady state of
eq. 3.1, a heater step follows the delayed first-order-plus-sensor response integrated here
by scipy, and the noise is reproducible by seed."""

import json
import zipfile

import numpy as np
from scipy.integrate import solve_ivp

from slave import Slave


def plant(fmu_file):
    with zipfile.ZipFile(fmu_file) as archive:
        return json.loads(archive.read("resources/parameters.json"))["plant"]


def steady_temperature(p, u, v):
    k = p["rho"] * p["c_p"] * p["q_per_volt"] * max(v - p["v_stall"], 0.0)
    return (k * p["t0"] + p["u_loss"] * p["t1"] + p["g"] * u * u + p["q_fan"]) / (k + p["u_loss"])


def test_rest_is_the_analytic_steady_state(heating_fmu):
    p = plant(heating_fmu)
    slave = Slave(heating_fmu, start_u=1.2, start_v=3.6)
    for _ in range(50):
        slave.step(0.1)
    y, temperature = slave.get("y", "T")
    slave.close()
    assert abs(temperature - steady_temperature(p, 1.2, 3.6)) < 1e-9
    assert abs(y - temperature / 20.0) < 1e-12


def test_heater_step_against_scipy(heating_fmu):
    p = plant(heating_fmu)
    u0, u1, v = 0.5, 1.8, 4.2
    slave = Slave(heating_fmu, start_u=u0, start_v=v)
    measured = []
    for _ in range(600):
        slave.set(u=u1, v=v)
        slave.step(0.1)
        measured.append(slave.get("T")[0])
    slave.close()
    delay = round(p["tau_u"] / 0.1) * 0.1
    k = p["rho"] * p["c_p"] * p["q_per_volt"] * (v - p["v_stall"])

    def rhs(t, x):
        u = u1 if t >= delay else u0
        heat = k * (p["t0"] - x[0]) + p["u_loss"] * (p["t1"] - x[0]) + p["g"] * u * u + p["q_fan"]
        return [heat / p["heat_capacity"], (x[0] - x[1]) / p["tau_sensor"]]

    start = steady_temperature(p, u0, v)
    times = 0.1 * np.arange(1, 601)
    exact = solve_ivp(rhs, (0, 60.0), [start, start], t_eval=times, rtol=1e-11, atol=1e-11, max_step=0.05).y[1]
    np.testing.assert_allclose(measured, exact, atol=1e-6)


def test_noise_is_reproducible_by_seed(heating_fmu):
    def run(seed):
        slave = Slave(heating_fmu, start_u=1.0, start_v=4.0)
        slave.fmu.terminate()
        slave.fmu.freeInstance()
        slave = Slave(heating_fmu, start_u=1.0, start_v=4.0, reals={"noise_std": 0.01})
        ys = []
        for _ in range(100):
            slave.step(0.1)
            ys.append(slave.get("y")[0])
        slave.close()
        return np.array(ys)

    first, second = run(1), run(1)
    np.testing.assert_array_equal(first, second)
    assert 0.005 < np.std(np.diff(first)) < 0.03
