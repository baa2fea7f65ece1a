"""The paper's identification setting in numpy, for comparison with the Rust benchmark:
ARX (na = 2, nb = 2, delays 4 and 6, intercept) by least squares for the single model and
the four local models, then the 41 x 41 sigma grid, every grid point simulated at once as a
vector (the loop runs over the 10,000 samples, not over the grid); and global learning on
the full 41 x 41 grid: the normal equations of every grid point of a row of sigma_u at
once (batched matrix products), solved together, then every grid point simulated at once."""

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


def regressors(u, v, y):
    """[-d(t-1), -d(t-2), u(t-4), u(t-5), v(t-6), v(t-7), 1] and the targets d(t), with the
    points (u(t), v(t)) of the rows."""
    d = y - Y_OFFSET
    start = max(NA, NK[0] + NB - 1, NK[1] + NB - 1)
    t = np.arange(start, len(y))
    columns = [-d[t - j] for j in range(1, NA + 1)]
    columns += [u[t - NK[0] - k] for k in range(NB)] + [v[t - NK[1] - k] for k in range(NB)]
    return np.column_stack(columns + [np.ones(len(t))]), d[t], u[t], v[t]


def fit(u, v, y):
    phi, target, _, _ = regressors(u, v, y)
    theta, *_ = np.linalg.lstsq(phi, target, rcond=None)
    return theta


def grid_points():
    su, sv = np.meshgrid(SIGMAS, SIGMAS, indexing="ij")
    return su.ravel(), sv.ravel()


def weights(u, v, su, sv):
    """(samples, grid points, models)"""
    fu = np.exp(-0.5 * ((u[:, None, None] - CENTRES[None, None, :, 0]) / su[None, :, None]) ** 2)
    fv = np.exp(-0.5 * ((v[:, None, None] - CENTRES[None, None, :, 1]) / sv[None, :, None]) ** 2)
    rho = fu * fv
    return rho / rho.sum(axis=2, keepdims=True)


class GridWeights:
    """The weights of the whole 41 x 41 grid at one sample, from the separable factors of
    eq. 4.1: each factor computed once per width and sample, their products per sample."""

    def __init__(self, u, v):
        self.fu = np.exp(-0.5 * ((u[:, None, None] - CENTRES[None, None, :, 0]) / SIGMAS[None, :, None]) ** 2)
        self.fv = np.exp(-0.5 * ((v[:, None, None] - CENTRES[None, None, :, 1]) / SIGMAS[None, :, None]) ** 2)

    def at(self, k):
        rho = (self.fu[k][:, None, :] * self.fv[k][None, :, :]).reshape(-1, len(CENTRES))
        return rho / rho.sum(axis=1, keepdims=True)


def lagged_inputs(u, v):
    """[u(k-4), u(k-5), v(k-6), v(k-7), 1] for every k, the inputs before the first sample
    at their first value (the simulation starts at rest)."""
    index = lambda lag: np.maximum(np.arange(len(u)) - lag, 0)
    columns = [u[index(NK[0] + j)] for j in range(NB)] + [v[index(NK[1] + j)] for j in range(NB)]
    return np.column_stack(columns + [np.ones(len(u))])


def nrmse_of(out, y):
    return np.sqrt(((out - y[None, :]) ** 2).sum(axis=1) / (y ** 2).sum())


def simulate_shared(models, u, v, y, su, sv):
    """The NRMSE of every grid point for one set of local models (models, parameters): the
    input-driven part of every local model computed once for all samples, the loop over
    the samples carrying only the blended past outputs of all grid points."""
    w = GridWeights(u, v)
    driven = lagged_inputs(u, v) @ models[:, NA:].T  # (samples, models)
    a = models[:, :NA].T  # (NA, models)
    past = np.full((len(su), NA), y[0] - Y_OFFSET)
    out = np.empty((len(su), len(y)))
    for k in range(len(y)):
        yk = np.einsum("gi,gi->g", w.at(k), driven[k] - past @ a)
        past[:, 1:] = past[:, :-1]
        past[:, 0] = yk
        out[:, k] = yk
    return nrmse_of(out + Y_OFFSET, y)


def simulate(models, u, v, y, su, sv):
    """The NRMSE of every grid point for its own local models (grid points, models, parameters)."""
    w = GridWeights(u, v)
    x = lagged_inputs(u, v)
    a, b = models[:, :, :NA], models[:, :, NA:]
    past = np.full((len(su), NA), y[0] - Y_OFFSET)
    out = np.empty((len(su), len(y)))
    for k in range(len(y)):
        local = b @ x[k] - np.einsum("gil,gl->gi", a, past)
        yk = np.einsum("gi,gi->g", w.at(k), local)
        past[:, 1:] = past[:, :-1]
        past[:, 0] = yk
        out[:, k] = yk
    return nrmse_of(out + Y_OFFSET, y)


def best_of(nrmse, su, sv):
    best = int(np.argmin(nrmse))
    return su[best], sv[best], nrmse[best]


def local_grid(models, u, v, y):
    su, sv = grid_points()
    return best_of(simulate_shared(models, u, v, y, su, sv), su, sv)


def global_grid(estimation, validation):
    """Global learning at every grid point: rows [w_1 phi', ..., w_4 phi'], solved by the
    normal equations of a whole row of sigma_u at once."""
    phi, target, u, v = regressors(*estimation)
    su, sv = grid_points()
    models = np.empty((len(su), len(CENTRES), phi.shape[1]))
    for row in range(len(SIGMAS)):
        points = slice(row * len(SIGMAS), (row + 1) * len(SIGMAS))
        w = weights(u, v, su[points], sv[points])  # (rows, points, models)
        z = (w[:, :, :, None] * phi[:, None, None, :]).reshape(len(target), len(SIGMAS), -1).transpose(1, 0, 2)
        gram = z.transpose(0, 2, 1) @ z
        right = z.transpose(0, 2, 1) @ target
        models[points] = np.linalg.solve(gram, right[:, :, None])[:, :, 0].reshape(len(SIGMAS), len(CENTRES), -1)
    return best_of(simulate(models, *validation, su, sv), su, sv)


def main(folder):
    data = {name: load(folder, name) for name in ["estimation", "validation", "regime1", "regime2", "regime3", "regime4"]}
    start = time.perf_counter()
    fit(*data["estimation"])
    models = np.array([fit(*data[f"regime{i}"]) for i in range(1, 5)])
    best = local_grid(models, *data["validation"])
    elapsed = time.perf_counter() - start
    print(f"numpy: local learning (same computation, grid vectorised): {elapsed:.3f} s; "
          f"best sigma ({best[0]:.3f}, {best[1]:.3f}), NRMSE {best[2]:.6f}")
    start = time.perf_counter()
    best = global_grid(data["estimation"], data["validation"])
    elapsed = time.perf_counter() - start
    print(f"numpy: global learning (same computation, fits and grid vectorised): {elapsed:.3f} s; "
          f"best sigma ({best[0]:.3f}, {best[1]:.3f}), NRMSE {best[2]:.6f}")


if __name__ == "__main__":
    main(sys.argv[1])
