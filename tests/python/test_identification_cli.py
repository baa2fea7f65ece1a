"""`cargo xtask identify` on logs that numpy generated from a known ARX system: the single
model it writes is the least-squares fit refined on the simulation (output) error, and
equals scipy's output-error fit from numpy's least-squares start on the same data; both
are close to the system that made the data."""

import json
import pathlib
import subprocess

import numpy as np
from scipy.optimize import least_squares

ROOT = pathlib.Path(__file__).resolve().parents[2]


def arx_log(path, n=3000, seed=5):
    rng = np.random.default_rng(seed)
    u, v = rng.uniform(0, 2, n), rng.uniform(3, 5, n)
    e = 0.01 * rng.standard_normal(n)
    y = np.full(n, 1.0)
    for t in range(3, n):
        y[t] = (1.5 * y[t - 1] - 0.7 * y[t - 2] + 0.5 * u[t - 1] + 0.3 * u[t - 2]
                - 0.2 * v[t - 2] - 0.1 * v[t - 3] + 0.1 + e[t])
    time = 0.1 * np.arange(n)
    np.savetxt(path, np.column_stack([time, u, v, y]), delimiter=",", header="time,u,v,y", comments="", fmt="%.17g")
    return u, v, y


def numpy_arx(u, v, y, y_offset=1.0):
    """Regressors [-y(t-1), -y(t-2), u(t-1), u(t-2), v(t-2), v(t-3), 1] for t >= 3."""
    d = y - y_offset
    t = np.arange(3, len(y))
    phi = np.column_stack([-d[t - 1], -d[t - 2], u[t - 1], u[t - 2], v[t - 2], v[t - 3], np.ones(len(t))])
    theta, *_ = np.linalg.lstsq(phi, d[t], rcond=None)
    return theta


def simulate(theta, u, v, y0, y_offset=1.0):
    """The model run free from rest at the first sample: past outputs y0 - y_offset, past
    inputs the first ones; theta = [a1, a2, bu1, bu2, bv2, bv3, c]."""
    a1, a2, bu1, bu2, bv2, bv3, c = theta
    at = lambda x, k: x[max(k, 0)]
    d = np.empty(len(u))
    past = [y0 - y_offset, y0 - y_offset]
    for k in range(len(u)):
        d[k] = (-a1 * past[0] - a2 * past[1] + bu1 * at(u, k - 1) + bu2 * at(u, k - 2)
                + bv2 * at(v, k - 2) + bv3 * at(v, k - 3) + c)
        past = [d[k], past[0]]
    return d + y_offset


def output_error_fit(start, experiments):
    residuals = lambda theta: np.concatenate([y - simulate(theta, u, v, y[0]) for u, v, y in experiments])
    return least_squares(residuals, start, method="lm", xtol=1e-14, ftol=1e-14, gtol=1e-14).x


def test_single_model_is_the_output_error_fit_from_numpy_least_squares(tmp_path):
    log = tmp_path / "arx.csv"
    u, v, y = arx_log(log)
    out = tmp_path / "out"
    regimes = sum([["--regime", str(log)] for _ in range(4)], [])
    subprocess.run(["cargo", "xtask", "identify", "--out", str(out), "--estimation", str(log), "--validation", str(log),
                    *regimes, "--orders", "2,2,1,2,0"], cwd=ROOT, check=True)
    model = json.loads((out / "identified_armax_plant.json").read_text())
    # The estimation data: the estimation log and each regime log's first half.
    half = len(y) // 2
    experiments = [(u, v, y)] + [(u[:half], v[:half], y[:half])] * 4
    theta = output_error_fit(numpy_arx(u, v, y), experiments)
    found = np.array(model["a"] + model["b_u"][1:] + model["b_v"][2:])
    np.testing.assert_allclose(found, theta[:6], rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(found, [-1.5, 0.7, 0.5, 0.3, -0.2, -0.1], atol=0.03)
    # The intercept is folded into the offset: y_offset' = 1 + c / A(1).
    assert abs(model["y_offset"] - (1.0 + theta[6] / (1.0 + theta[0] + theta[1]))) < 1e-6
    assert (out / "report.md").exists() and (out / "fig8_validation.png").stat().st_size > 1000


def test_bad_inputs_and_outputs_are_named_before_the_run(tmp_path):
    # A FIFO as a log (it used to wait for a writer), bytes that are no text, an --out under
    # an ordinary file or through a symbolic link: each a non-zero exit naming the file and
    # why, at once, with nothing written through the link.
    import os
    log = tmp_path / "arx.csv"
    arx_log(log, n=200)
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    latin = tmp_path / "latin1.csv"
    latin.write_bytes(b"time,u,v,y\n0,1,4,1.5\xe9\n")
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    victim = tmp_path / "victim"
    victim.mkdir()
    link = tmp_path / "link"
    link.symlink_to(victim)

    def identify(estimation, out):
        regimes = sum([["--regime", str(log)] for _ in range(4)], [])
        return subprocess.run(["cargo", "xtask", "identify", "--out", str(out), "--estimation", str(estimation),
                               "--validation", str(log), *regimes, "--orders", "2,2,1,2,0"],
                              cwd=ROOT, capture_output=True, text=True, timeout=120)

    cases = [(fifo, tmp_path / "o1", f"{fifo}: it is a named pipe (FIFO), not an ordinary file"),
             (latin, tmp_path / "o2", f"{latin}: it is not UTF-8 text (the bytes from 20 on)"),  # 11 of header, 9 of row
             (log, blocker / "out", f"--out {blocker / 'out'}: cannot create it"),
             (log, link, f"--out {link}: it is a symbolic link; name the folder itself")]
    for estimation, out, message in cases:
        run = identify(estimation, out)
        assert run.returncode != 0 and message in run.stderr, (message, run.stderr[-2000:])
    assert list(victim.iterdir()) == []


def test_logs_the_models_cannot_use_are_named_with_their_reason(tmp_path):
    # A log sampled every 100 s (once identified as if every 0.1 s), one with its header
    # only, an order of 100000 (it ran for minutes), a file of carriage returns only (one
    # line of 100 kB, once quoted whole in the error; any quote is now 80 characters), and a
    # log longer than an identification takes (10 million rows ran past 300 s and 4.7 GB).
    log = tmp_path / "arx.csv"
    arx_log(log, n=200)
    slow = tmp_path / "slow.csv"
    slow.write_text("time,u,v,y\n" + "".join(f"{100 * k},1,4,1.5\n" for k in range(50)))
    header = tmp_path / "header.csv"
    header.write_text("time,u,v,y\n")
    carriage = tmp_path / "cr.csv"
    carriage.write_text("time,u,v,y\r" + "0,1,4,1.5\r" * 10_000)
    # 50,001 samples, one more than an identification takes (at 50,000 it needs 2 minutes and 0.8 GB).
    long = tmp_path / "long.csv"
    long.write_text("time,u,v,y\n" + "".join(f"{k / 10},1,4,1.5\n" for k in range(50_001)))

    def identify(estimation, orders="2,2,1,2,0"):
        regimes = sum([["--regime", str(log)] for _ in range(4)], [])
        return subprocess.run(["cargo", "xtask", "identify", "--out", str(tmp_path / "out"), "--estimation", str(estimation),
                               "--validation", str(log), *regimes, "--orders", orders],
                              cwd=ROOT, capture_output=True, text=True, timeout=120)

    cases = [(slow, "2,2,1,2,0", f"{slow}: its time steps by 100 s (lines 2 and 3), and the models are sampled every 0.1 s"),
             (header, "2,2,1,2,0", f"{header}: the log has its header and no samples"),
             (log, "100000,2,1,2,0", "each order and delay is at most 20 samples"),
             (carriage, "2,2,1,2,0", f"{carriage}: its lines end in carriage returns alone; save it with line feeds"),
             (long, "2,2,1,2,0", f"{long}: the log has 50001 samples, more than the 50000 (83 min at 0.1 s) one identification takes")]
    for estimation, orders, message in cases:
        run = identify(estimation, orders)
        assert run.returncode != 0 and message in run.stderr, (message, run.stderr[-2000:])
        assert len(run.stderr) < 2000, len(run.stderr)
