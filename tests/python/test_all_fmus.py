"""Every FMU in dist/ passes fmpy's validation and simulates its default experiment in fmpy."""

import numpy as np
import pytest
from fmpy import simulate_fmu
from fmpy.validation import validate_fmu

from conftest import DIST

FMUS = sorted(DIST.glob("*.fmu"))


def test_dist_holds_the_fmus():
    assert "ArmaxPlant.fmu" in [f.name for f in FMUS], f"no FMUs in {DIST}: run `cargo xtask package`"


@pytest.mark.parametrize("fmu", FMUS, ids=lambda f: f.name)
def test_fmpy_validates(fmu):
    assert validate_fmu(str(fmu)) == []


@pytest.mark.parametrize("fmu", FMUS, ids=lambda f: f.name)
def test_fmpy_simulates(fmu):
    # HwBridge keeps real time unless told not to: 20 s of its emulated rig as fast as it goes.
    start = {"real_time": False} if fmu.name == "HwBridge.fmu" else {}
    result = simulate_fmu(str(fmu), stop_time=20.0, output_interval=0.1, start_values=start)
    assert len(result) >= 200
    for name in result.dtype.names:
        assert np.all(np.isfinite(result[name])), name
