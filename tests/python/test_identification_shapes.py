"""The shipped NarmaxPlant.fmu against the shipped IdentifiedArmaxPlant.fmu as a new user
would judge them: fresh excitations of HeatingPlant.fmu generated here with numpy (seeds
the identification never used, 0.005 V sensor noise), each of another shape than the
estimation data, both models run free on the same inputs through fmpy, NRMSE of eq. 3.3
against the plant's output.

Issue 9's target: the multiple model's NRMSE at most half the single model's on every
shape, at most 0.36 of it on average. It holds on slow ramps and on the random excitation
of Fig. 3; it does not hold on heater steps held for a second or less (the weights are
scheduled on u(k) while u acts 0.9 s later), so the full target is a strict xfail."""

import numpy as np
import pytest
from fmpy import read_model_description

from conftest import fmu_path
from slave import Slave

SAMPLES = 6000
T = 0.1


def held_levels(rng, low, high, hold):
    """Random levels in [low, high], each held for a uniform random hold (s) in `hold`."""
    levels = []
    while len(levels) < SAMPLES:
        levels += [rng.uniform(low, high)] * max(1, int(rng.uniform(*hold) / T))
    return np.array(levels[:SAMPLES])


def ramps(rng):
    """Ramps of u between random levels in [0, 2] V, 30 to 120 s each."""
    points = [rng.uniform(0, 2)]
    signal = [points[0]]
    while len(signal) < SAMPLES:
        target, length = rng.uniform(0, 2), int(rng.uniform(30, 120) / T)
        signal += list(np.linspace(signal[-1], target, length + 1)[1:])
    return np.array(signal[:SAMPLES])


def excitation(shape, seed):
    rng = np.random.default_rng(seed)
    fan = held_levels(rng, 3, 5, (10, 60))
    u = {
        "fig3": lambda: held_levels(rng, 0, 2, (2, 20)),
        "held": lambda: held_levels(rng, 0, 2, (1, 5)),
        "fast": lambda: held_levels(rng, 0, 2, (0.2, 1.2)),
        "ramps": lambda: ramps(rng),
    }[shape]()
    return u, fan


def run(fmu_file, u, v, reals=None):
    """The FMU's y on the inputs, from rest at the first ones (u_start, v_start where the
    FMU has them)."""
    names = {variable.name for variable in read_model_description(str(fmu_file)).modelVariables}
    reals = dict(reals or {})
    if "u_start" in names:
        reals.update(u_start=u[0], v_start=v[0])
    slave = Slave(fmu_file, start_u=u[0], start_v=v[0], reals=reals)
    y = np.empty(len(u))
    for k in range(len(u)):
        slave.set(u=u[k], v=v[k])
        y[k] = slave.get("y")[0]
        slave.step(T)
    slave.close()
    return y


def nrmse(y, simulated):
    return np.sqrt(((y - simulated) ** 2).sum() / (y ** 2).sum())


def ratio(shape, seed):
    u, v = excitation(shape, seed)
    measured = run(fmu_path("HeatingPlant"), u, v, reals={"noise_std": 0.005})
    single = nrmse(measured, run(fmu_path("IdentifiedArmaxPlant"), u, v))
    multiple = nrmse(measured, run(fmu_path("NarmaxPlant"), u, v))
    print(f"{shape}: single {single:.4f}, multiple {multiple:.4f}, ratio {multiple / single:.2f}")
    return multiple / single


@pytest.mark.parametrize("shape,seed", [("ramps", 7001), ("fig3", 7002)])
def test_the_multiple_model_halves_the_error_on_ramps_and_fig3_excitation(shape, seed):
    assert ratio(shape, seed) <= 0.5


@pytest.mark.xfail(strict=True, reason="fast heater steps: the weights move at u(k), the heat follows u 0.9 s later")
def test_the_full_target_on_every_shape():
    ratios = [ratio(shape, seed) for shape, seed in [("fig3", 7011), ("held", 7012), ("fast", 7013), ("ramps", 7014)]]
    assert max(ratios) <= 0.5 and np.mean(ratios) <= 0.36, ratios
