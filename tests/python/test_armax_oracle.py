"""The ArmaxPlant FMU, driven by fmpy with random u and v, against scipy.signal.dlsim
of the paper's H(z) and G(z) (section 3.2), transcribed here independently, in powers of z."""

import numpy as np
import pytest
from scipy import signal

from slave import Slave

T = 0.1
DEN = [1.0, -1.7722, 0.77269]
H = ([-0.000616, 0.001445], DEN, T)
G = ([-0.0048629, 0.004855], DEN, T)
Y_OFFSET = 1.0  # 20 degC room temperature at 1 V per 20 degC


def oracle(u, v, u0=0.0, v0=0.0, y0=0.0):
    """y = y0 + H (u - u0) + G (v - v0), zero initial state."""
    _, yu = signal.dlsim(H, np.asarray(u) - u0)
    _, yv = signal.dlsim(G, np.asarray(v) - v0)
    return y0 + yu[:, 0] + yv[:, 0]


@pytest.fixture
def inputs():
    rng = np.random.default_rng(20261212)
    n = 2000
    return rng.uniform(0.0, 2.0, n), rng.uniform(3.0, 5.0, n)


def run_on_grid(slave, u, v):
    ys, temps = [], []
    for uk, vk in zip(u, v):
        slave.set(u=uk, v=vk)
        y, temp = slave.get("y", "T")
        ys.append(y)
        temps.append(temp)
        slave.step(T)
    return np.array(ys), np.array(temps)


def test_zero_history_matches_dlsim(armax_fmu, inputs):
    u, v = inputs
    slave = Slave(armax_fmu, booleans={"start_in_equilibrium": False})
    y, temp = run_on_grid(slave, u, v)
    slave.close()
    expected = Y_OFFSET + oracle(u, v)
    assert np.max(np.abs(y - expected)) < 1e-9
    assert np.max(np.abs(temp - 20.0 * expected)) < 20e-9


def test_equilibrium_start_matches_dlsim_of_deviations(armax_fmu, inputs):
    u, v = inputs
    u0, v0 = 1.2, 3.7
    # Rest under (u0, v0): y = y_offset + H(1) u0 + G(1) v0.
    h_gain = sum(H[0]) / sum(DEN)
    g_gain = sum(G[0]) / sum(DEN)
    y_rest = Y_OFFSET + h_gain * u0 + g_gain * v0
    slave = Slave(armax_fmu, start_u=u0, start_v=v0)
    assert abs(slave.get("y")[0] - y_rest) < 1e-9
    y, _ = run_on_grid(slave, u, v)
    slave.close()
    assert np.max(np.abs(y - oracle(u, v, u0, v0, y_rest))) < 1e-9


def test_steps_of_three_samples_hold_the_inputs(armax_fmu, inputs):
    u, v = inputs[0][:300], inputs[1][:300]
    slave = Slave(armax_fmu, booleans={"start_in_equilibrium": False})
    ys = []
    for uk, vk in zip(u, v):
        slave.set(u=uk, v=vk)
        ys.append(slave.get("y")[0])
        slave.step(3 * T)
    slave.close()
    # Each communication step holds its input for three samples; outputs are seen every third sample.
    expected = Y_OFFSET + oracle(np.repeat(u, 3), np.repeat(v, 3))[::3]
    assert np.max(np.abs(np.array(ys) - expected)) < 1e-9


def test_parameters_set_by_the_master_are_used(armax_fmu, inputs):
    u, v = inputs[0][:500], inputs[1][:500]
    # A first-order model y(k) = 0.9 y(k-1) + 0.1 u(k-1), set through the parameters.
    reals = {"a1": -0.9, "a2": 0.0, "bu0": 0.0, "bu1": 0.1, "bu2": 0.0, "bv0": 0.0, "bv1": 0.0, "bv2": 0.0, "y_offset": 0.5}
    slave = Slave(armax_fmu, booleans={"start_in_equilibrium": False}, reals=reals)
    y, _ = run_on_grid(slave, u, v)
    slave.close()
    _, expected = signal.dlsim(([0.1], [1.0, -0.9], T), u)
    assert np.max(np.abs(y - 0.5 - expected[:, 0])) < 1e-9
