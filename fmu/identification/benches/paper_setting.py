"""The paper's identification setting in numpy, for comparison with the Rust benchmark:
ARX (na = 2, nb = 2, delays 4 and 6, intercept) by least squares for the single model and
the four local models, then the 41 x 41 sigma grid, every grid point simulated at once as a
vector (the loop runs over the 10,000 samples, not over the grid)."""

import sys
import time

import numpy as np

NA, NB, NK = 2, 2, (4, 6)
Y_OFFSET = 1.0
CENTRES = np.array([[0.5, 3.5], [0.5, 4.5], [1.5, 3.5], [1.5, 4.5]])
SIGMAS = 0.1 + 0.025 * np.arange(41)


def load(folder, name):
    data = np.loadtxt(f"{folder}/{name}.csv", delimiter=",", skiprows=1)
    return data[:, 1], data[:, 2], data[:, 3]


def fit(u, v, y):
    d = y - Y_OFFSET
    start = max(NA, NK[0] + NB - 1, NK[1] + NB - 1)
    t = np.arange(start, len(y))
    columns = [-d[t - j] for j in range(1, NA + 1)]
    columns += [u[t - NK[0] - k] for k in range(NB)] + [v[t - NK[1] - k] for k in range(NB)]
    phi = np.column_stack(columns + [np.ones(len(t))])
    theta, *_ = np.linalg.lstsq(phi, d[t], rcond=None)
    return theta


def grid(models, u, v, y):
    n = len(y)
    su, sv = np.meshgrid(SIGMAS, SIGMAS, indexing="ij")
    su, sv = su.ravel(), sv.ravel()
    # weights[k]: (grid points, models) at sample k
    fu = np.exp(-0.5 * ((u[:, None, None] - CENTRES[None, None, :, 0]) / su[None, :, None]) ** 2)
    fv = np.exp(-0.5 * ((v[:, None, None] - CENTRES[None, None, :, 1]) / sv[None, :, None]) ** 2)
    rho = fu * fv
    weights = rho / rho.sum(axis=2, keepdims=True)
    a = models[:, :NA]
    bu, bv, c = models[:, NA:NA + NB], models[:, NA + NB:NA + 2 * NB], models[:, -1]
    # Past inputs as at rest at the first sample, past outputs the first measured one.
    pad = max(NK) + NB
    up, vp = np.concatenate([np.full(pad, u[0]), u]), np.concatenate([np.full(pad, v[0]), v])
    past = np.full((len(su), NA), y[0] - Y_OFFSET)
    out = np.empty((len(su), n))
    for k in range(n):
        inputs = bu @ up[pad + k - NK[0] - np.arange(NB)] + bv @ vp[pad + k - NK[1] - np.arange(NB)] + c
        local = inputs[None, :] - past @ a.T
        yk = (weights[k] * local).sum(axis=1)
        past = np.column_stack([yk, past[:, :-1]])
        out[:, k] = yk + Y_OFFSET
    nrmse = np.sqrt(((out - y[None, :]) ** 2).sum(axis=1) / (y ** 2).sum())
    best = int(np.argmin(nrmse))
    return su[best], sv[best], nrmse[best]


def main(folder):
    data = {name: load(folder, name) for name in ["estimation", "validation", "regime1", "regime2", "regime3", "regime4"]}
    start = time.perf_counter()
    fit(*data["estimation"])
    models = np.array([fit(*data[f"regime{i}"]) for i in range(1, 5)])
    best = grid(models, *data["validation"])
    elapsed = time.perf_counter() - start
    print(f"numpy: paper setting (same computation, grid vectorised): {elapsed:.3f} s; "
          f"best sigma ({best[0]:.3f}, {best[1]:.3f}), NRMSE {best[2]:.6f}")


if __name__ == "__main__":
    main(sys.argv[1])
