"""An oracle of the MPC's move-weight choice (mpc::weight), written from its definition: the
judge's steps, the MpcController FMU run by fmpy in closed loop with the reference model of a
MultipleModelController's parameter file as the rig (numpy), and the weights the MPC's
source text says were tried, with their worst overshoots."""

import json
import zipfile

import numpy as np

from slave import Slave

# The judge's scenario (design::judge): the fan held at 3.8 V, at rest at 0.3 of the range
# for 10 s, then steps to 0.7, 0.45, 0.85 and 0.2 of it, each held 150 s; 0.1 s samples.
JUDGE_FAN, JUDGE_FRACTIONS, JUDGE_LEAD_IN, JUDGE_HOLD = 3.8, [0.3, 0.7, 0.45, 0.85, 0.2], 10.0, 150.0


def blend_rest(narmax, u, v):
    """The identified blend's output at rest under constant (u, v), solved by hand: with the
    weights w_i at (u, v), y = sum_i w_i (-(A_i(1) - 1) y + B_u,i(1) u + B_v,i(1) v + c_i)."""
    models = narmax["models"]
    rho = np.array([np.exp(-0.5 * (((u - m["u_c"]) / narmax["sigma_u"]) ** 2 + ((v - m["v_c"]) / narmax["sigma_v"]) ** 2)) for m in models])
    w = rho / rho.sum()
    slope = 1 + sum(wi * sum(m["a"]) for wi, m in zip(w, models))
    driven = sum(wi * (sum(m["b_u"]) * u + sum(m["b_v"]) * v + m.get("intercept", 0.0)) for wi, m in zip(w, models))
    return narmax["y_offset"] + driven / slope


class ReferenceRig:
    """The reference model of a MultipleModelController's parameter file as a plant, written
    from its definition (docs/control.md): K_h dx/dt = u^2 + bias - p_ss(x, v), exact over a
    held sample; x reaches the sensor `delay` samples late, through a first-order lag. The
    bias holds it at rest at y under u."""

    def __init__(self, controller, y, u, v):
        reference, self.c = controller["reference"], controller["steady_state"]["c"]
        self.k_h, self.sensor_time = reference["heat_storage"], reference["sensor_time"]
        self.x = self.sensor = y
        self.delayed = [y] * round(reference["delay"] / 0.1)
        self.bias = self.p_ss(y, v) - u * u

    def p_ss(self, x, v):
        return self.c[0] + self.c[1] * v + self.c[2] * v * v + self.c[3] * x + self.c[4] * x * v

    def advance(self, u, v):
        slope = self.c[3] + self.c[4] * v
        self.x += (u * u + self.bias - self.p_ss(self.x, v)) * -np.expm1(-0.1 * slope / self.k_h) / slope
        self.delayed.append(self.x)
        x_delayed = self.delayed.pop(0)
        self.sensor = x_delayed + (self.sensor - x_delayed) * np.exp(-0.1 / self.sensor_time)


def rest_range(narmax, u_max, fan):
    """The lowest and highest rest output of the blend under a heater of 0 to u_max, every 0.05 V."""
    rests = [blend_rest(narmax, u, fan) for u in np.linspace(0.0, u_max, round(u_max / 0.05) + 1)]
    return min(rests), max(rests)


def overshoot_on_the_reference_rig(folder, move_weight):
    """The worst overshoot (% of each step) of folder's MpcController.fmu, run by fmpy with
    `move_weight`, on the judge's steps over its prediction model's range at rest (`rest_range`), in closed
    loop with folder's reference model as the rig; the loop at rest at the first setpoint."""
    mpc = parameters(folder / "MpcController.fmu")
    narmax, fan = mpc["model"], JUDGE_FAN
    low, high = rest_range(narmax, mpc["u_max"], fan)
    setpoints = [low + f * (high - low) for f in JUDGE_FRACTIONS]
    a, b = 0.0, mpc["u_max"]
    for _ in range(50):
        a, b = ((a + b) / 2, b) if blend_rest(narmax, (a + b) / 2, fan) < setpoints[0] else (a, (a + b) / 2)
    u_start = (a + b) / 2
    rig = ReferenceRig(parameters(folder / "MultipleModelController.fmu"), setpoints[0], u_start, fan)
    controller = Slave(folder / "MpcController.fmu", set_inputs=False, reals={"u_start": u_start, "v": fan, "move_weight": move_weight})
    starts = [0] + [round((JUDGE_LEAD_IN + i * JUDGE_HOLD) / 0.1) for i in range(4)] + [round((JUDGE_LEAD_IN + 4 * JUDGE_HOLD) / 0.1)]
    y = np.zeros(starts[-1])
    for k in range(starts[-1]):
        r = setpoints[sum(k >= s for s in starts[1:-1])]
        y[k] = rig.sensor
        controller.set(r=r, y=y[k], v=fan)
        u = controller.get("u")[0]
        controller.step(0.1)
        rig.advance(u, fan)
    controller.close()
    return max(max(0.0, np.max((y[starts[i]:starts[i + 1]] - setpoints[i]) * np.sign(setpoints[i] - setpoints[i - 1]))) / abs(setpoints[i] - setpoints[i - 1]) * 100
               for i in range(1, 5))


def parameters(fmu):
    with zipfile.ZipFile(fmu) as archive:
        return json.loads(archive.read("resources/parameters.json"))


def tried_weights(mpc_fmu):
    """The (move weight, worst overshoot %) pairs the MPC's source text lists, in order."""
    text = parameters(mpc_fmu)["source"].split("(worst overshoot, weight: ")[1].split(")")[0]
    return [tuple(float(x) for x in pair.rstrip(" %").split(": ")) for pair in text.split(", ")]
