"""The shipped NarmaxPlant.fmu against the shipped IdentifiedArmaxPlant.fmu as a new user
would judge them: fresh excitations of HeatingPlant.fmu generated here with numpy (seeds
the identification never used, 0.005 V sensor noise), of four shapes (the random
excitation of Fig. 3, heater steps held 1 to 5 s, fast steps held 0.2 to 1.2 s, slow
ramps), each at three fan settings (3.25 V, 4.75 V, random levels held 10 to 60 s); both
models run free on the same inputs through fmpy, NRMSE of eq. 3.3 against the plant's
output.

Issue 9's target: the multiple model's NRMSE at most half the single model's on every
shape, at most 0.36 of it on average. Measured 2026-12-14 (fourth pass: second-order
local models sharing their denominators along u): Fig. 3 0.13 to 0.15, held steps 0.16
to 0.25, fast steps 0.15 to 0.34, ramps 0.06 to 0.10; mean 0.17."""

import numpy as np
import pytest

from conftest import fmu_path
from slave import Slave

SAMPLES = 6000
T = 0.1
SHAPES = ["fig3", "held", "fast", "ramps"]
FANS = [3.25, 4.75, "random"]


def held_levels(rng, low, high, hold):
    """Random levels in [low, high], each held for a uniform random hold (s) in `hold`."""
    levels = []
    while len(levels) < SAMPLES:
        levels += [rng.uniform(low, high)] * max(1, int(rng.uniform(*hold) / T))
    return np.array(levels[:SAMPLES])


def ramps(rng):
    """Ramps of u between random levels in [0, 2] V, 30 to 120 s each."""
    signal = [rng.uniform(0, 2)]
    while len(signal) < SAMPLES:
        target, length = rng.uniform(0, 2), int(rng.uniform(30, 120) / T)
        signal += list(np.linspace(signal[-1], target, length + 1)[1:])
    return np.array(signal[:SAMPLES])


def excitation(shape, fan, seed):
    rng = np.random.default_rng(seed)
    v = held_levels(rng, 3, 5, (10, 60)) if fan == "random" else np.full(SAMPLES, fan)
    u = {
        "fig3": lambda: held_levels(rng, 0, 2, (2, 20)),
        "held": lambda: held_levels(rng, 0, 2, (1, 5)),
        "fast": lambda: held_levels(rng, 0, 2, (0.2, 1.2)),
        "ramps": lambda: ramps(rng),
    }[shape]()
    return u, v


def run(fmu_file, u, v, reals=None):
    """The FMU's y on the inputs, from rest at the first ones (u_start, v_start where the
    FMU has them)."""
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


@pytest.fixture(scope="module")
def ratios():
    """{(shape, fan): multiple NRMSE / single NRMSE}, each shape and fan with its own seed."""
    found = {}
    for i, shape in enumerate(SHAPES):
        for j, fan in enumerate(FANS):
            u, v = excitation(shape, fan, 7100 + 10 * i + j)
            measured = run(fmu_path("HeatingPlant"), u, v, reals={"noise_std": 0.005})
            single = nrmse(measured, run(fmu_path("IdentifiedArmaxPlant"), u, v))
            multiple = nrmse(measured, run(fmu_path("NarmaxPlant"), u, v))
            print(f"{shape}, fan {fan}: single {single:.4f}, multiple {multiple:.4f}, ratio {multiple / single:.2f}")
            found[shape, fan] = multiple / single
    return found


@pytest.mark.parametrize("shape", SHAPES)
def test_the_multiple_model_halves_the_error_at_every_fan_setting(ratios, shape):
    assert all(ratios[shape, fan] <= 0.5 for fan in FANS), {fan: ratios[shape, fan] for fan in FANS}


def test_the_mean_ratio_meets_the_target(ratios):
    assert np.mean(list(ratios.values())) <= 0.36, ratios
