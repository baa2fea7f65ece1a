"""The controllers' two-degree-of-freedom form (the shipped one) against a numpy oracle
written from its documentation (fmu/multimodel/src/reference.rs, scheduling.rs, pid.rs):
the reference model on the steady-state map, the feedforward of its heater voltage, and
the PI on y_reference - y, for the single PID (outputs form, the fan it assumes) and the
multiple-model controller (gains blended at u_ss(r, v), the measured fan), driven by fmpy
with a setpoint step, a measurement that is not the model's and a moving fan."""

import numpy as np
import pytest
from fmpy import read_model_description

from slave import Slave

T = 0.1
N = 1500


def starts(fmu_file):
    md = read_model_description(str(fmu_file))
    return {v.name: float(v.start) for v in md.modelVariables if v.causality == "parameter" and v.type == "Real"}


def p_ss(c, y, v):
    return c[0] + c[1] * v + c[2] * v * v + c[3] * y + c[4] * y * v


class Reference:
    """The reference model: K_h dx/dt = u^2 - p_ss(x, v), then delay and sensor lag."""

    def __init__(self, p, y0):
        self.c = [p[f"ss_{t}"] for t in ("1", "v", "v2", "y", "yv")]
        self.tr, self.kh, self.ts = p["reference_time"], p["heat_storage"], p["sensor_time"]
        self.low, self.high = max(p["u_min"], 0.0) ** 2, max(p["u_max"], 0.0) ** 2
        self.x = self.s = y0
        self.delayed = [y0] * int(round(p["model_delay"] / T))

    def at_rest(self, y, v):
        """The heater voltage that holds the model at rest at y: the feedforward's zero."""
        return np.sqrt(min(max(p_ss(self.c, y, v), self.low), self.high))

    def sample(self, r, v):
        demand = p_ss(self.c, self.x, v) + self.kh / self.tr * (r - self.x)
        at_r = p_ss(self.c, r, v)
        heating = min(max(demand, min(self.low, at_r)), max(self.high, at_r))
        return np.sqrt(min(max(heating, self.low), self.high)), self.s, heating

    def advance(self, heating, v):
        slope = self.c[3] + self.c[4] * v
        held = (heating - p_ss(self.c, 0.0, v)) / slope
        self.x = held + (self.x - held) * np.exp(-T * slope / self.kh)
        self.delayed.append(self.x)
        x_d = self.delayed.pop(0)
        lag = np.exp(-T / self.ts) if self.ts > 0 else 0.0
        self.s = x_d + (self.s - x_d) * lag


def inputs():
    """A start 0.05 V below the setpoint, a setpoint step at 2 s, a measurement that lags it
    by its own rule with a ripple, and a fan from 4 to 3.6 V and back."""
    k = np.arange(N)
    r = np.where(k < 20, 1.65, 2.1)
    y = 1.6 + 0.5 * (1 - np.exp(-np.maximum(k - 40, 0) / 120.0)) + 0.01 * np.sin(k / 7.0)
    v = np.where((k > 500) & (k < 900), 3.6, 4.0)
    return r, y, v


def fmu_run(fmu_file, r, y, v, u_start):
    slave = Slave(fmu_file, reals={"r": r[0], "y": y[0], "u_start": u_start, **({"v": v[0]} if v is not None else {})}, set_inputs=False)
    us, refs = [], []
    for k in range(N):
        slave.set(r=r[k], y=y[k], **({"v": v[k]} if v is not None else {}))
        u, y_ref = slave.get("u", "y_reference")
        us.append(u)
        refs.append(y_ref)
        slave.step(T)
    slave.close()
    return np.array(us), np.array(refs)


def test_the_single_pid_is_its_reference_model_plus_eq_5_1_on_the_models_error(pid_fmu):
    p = starts(pid_fmu)
    assert p["reference_time"] > 0, "the shipped single PID has two degrees of freedom"
    r, y, _ = inputs()
    u_start = 1.2
    a, b = [p["a0"], p["a1"], p["a2"]], [p["b1"], p["b2"]]
    ki_t = sum(a) if abs(1 + b[0] + b[1]) < 1e-12 else 0.0
    ref = Reference(p, y[0])
    e_past, x_past = [0.0, 0.0], [u_start, u_start]
    first = None
    expected_u, expected_ref = [], []
    for k in range(N):
        u_ff, y_m, heating = ref.sample(r[k], p["fan"])
        first = ref.at_rest(y[0], p["fan"]) if first is None else first
        f = u_ff - first
        e = y_m - y[k]
        out = a[0] * e + a[1] * e_past[0] + a[2] * e_past[1] - b[0] * x_past[0] - b[1] * x_past[1]
        integral = ki_t * (e + e_past[0]) / 2
        x = out + f
        if (x > p["u_max"] and integral > 0) or (x < p["u_min"] and integral < 0):
            out -= integral
            x = out + f
        expected_u.append(min(max(x, p["u_min"]), p["u_max"]))
        expected_ref.append(y_m)
        e_past, x_past = [e, e_past[0]], [out, x_past[0]]
        ref.advance(heating, p["fan"])
    u, y_ref = fmu_run(pid_fmu, r, y, None, u_start)
    np.testing.assert_allclose(y_ref, expected_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(u, expected_u, rtol=0, atol=1e-9)
    # The step drove the feedforward to the heater's bound, and the PI worked too.
    assert u.max() == p["u_max"] and np.ptp(u[1000:]) > 0


def test_the_multiple_model_blends_its_gains_at_the_setpoint_on_the_models_error(mm_controller_fmu):
    p = starts(mm_controller_fmu)
    assert p["reference_time"] > 0, "the shipped multiple-model controller has two degrees of freedom"
    r, y, v = inputs()
    u_start = 1.2
    n = sum(1 for name in p if name.startswith("u_c"))
    gains = []
    for i in range(1, n + 1):
        a = [p[f"d{i}_a0"], p[f"d{i}_a1"], p[f"d{i}_a2"]]
        ki_t = sum(a)
        gains.append([a[0] - ki_t / 2 - a[2], ki_t, a[2]])
    gains = np.array(gains)
    centres = np.array([[p[f"u_c{i}"], p[f"v_c{i}"]] for i in range(1, n + 1)])
    c = [p[f"ss_{t}"] for t in ("1", "v", "v2", "y", "yv")]
    ref = Reference(p, y[0])
    integral, e1, first = u_start, 0.0, None
    expected = []
    for k in range(N):
        u_ss = min(max(np.sqrt(max(p_ss(c, r[k], v[k]), 0.0)), p["u_min"]), p["u_max"])
        rho = np.exp(-0.5 * ((u_ss - centres[:, 0]) / p["sigma_u"]) ** 2 - 0.5 * ((v[k] - centres[:, 1]) / p["sigma_v"]) ** 2)
        kp, ki_t, kd_t = (rho / rho.sum()) @ gains
        u_ff, y_m, heating = ref.sample(r[k], v[k])
        first = ref.at_rest(y[0], v[0]) if first is None else first
        e = y_m - y[k]
        step = ki_t * (e + e1) / 2
        pd = kp * e + kd_t * (e - e1) + (u_ff - first)
        x = pd + integral + step
        if (x > p["u_max"] and step > 0) or (x < p["u_min"] and step < 0):
            x = pd + integral
        else:
            integral += step
        expected.append(min(max(x, p["u_min"]), p["u_max"]))
        e1 = e
        ref.advance(heating, v[k])
    u, _ = fmu_run(mm_controller_fmu, r, y, v, u_start)
    np.testing.assert_allclose(u, expected, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name, value, fragment", [
    ("heat_storage", 0.0, "heat_storage = 0: must be positive when reference_time > 0"),
    ("model_delay", 100.0, "model_delay = 100: must be in [0, 60] s"),
    # Held over a sample, a law faster than one sample would carry the model past r.
    ("reference_time", 0.05, "reference_time = 0.05: must be at least one sample, 0.1 s"),
    # A negative one is refused at fmi2SetReal by the declared range.
    ("reference_time", -1.0, 'variable "reference_time" = -1 is outside its range [0, inf]'),
    ("sensor_time", -0.5, 'variable "sensor_time" = -0.5 is outside its range [0, inf]'),
])
def test_a_bad_reference_model_is_refused_naming_it(pid_fmu, capfd, name, value, fragment):
    from test_controllers import refused
    refused(pid_fmu, capfd, [fragment], **{name: value})
