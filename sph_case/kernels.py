"""Lucy-kernel sums and fits over sets of SPH particles for the remesh (sph_case/remesh.py), and the
decks' atom types. The per-step corrections are the plugin's, in C++ (sph_case/plugins/)."""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.spatial import cKDTree

FLUID_TYPE, WALL_TYPE, BODY_TYPE = 1, 2, 3


def lucy(q: np.ndarray) -> np.ndarray:
    """The Lucy kernel's shape (1 + 3q)(1 - q)^3 at q = r/h."""
    gap = 1 - q
    return (1 + 3 * q) * (gap * gap * gap)      # twice as quick as ** 3 on the driver's million pairs


def kd_tree(points: np.ndarray) -> cKDTree:
    return cKDTree(points, balanced_tree=False, compact_nodes=False)     # 2.6x quicker to build here (measured)


def pairs_within(x: np.ndarray, targets: np.ndarray, h: float) -> coo_matrix:
    """Each target's neighbours within h among all of x, itself included (row: index into targets,
    col: index into x, data: distance, stored even where it is zero)."""
    found = kd_tree(x[targets]).sparse_distance_matrix(kd_tree(x), h, output_type="ndarray")
    return coo_matrix((found["v"], (found["i"], found["j"])), shape=(len(targets), len(x)))


def kernel_sums(pairs: coo_matrix, weights: np.ndarray, values: np.ndarray) -> np.ndarray:
    """sum_j weight_ij values_j for each target i, the weights given per stored pair."""
    return coo_matrix((weights, (pairs.row, pairs.col)), shape=pairs.shape) @ values


def lattice_sum(spacings, h: float) -> float:
    """The Lucy kernel shape summed over a lattice of these spacings about one of its sites, itself included."""
    axes = [np.arange(-np.floor(h / d), np.floor(h / d) + 1) * d for d in spacings]
    r = np.linalg.norm(np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1), axis=-1)
    return float(lucy(r[r < h] / h).sum())


def summation(x: np.ndarray, targets: np.ndarray, h: float, rho0: float, reference: float,
              pairs: coo_matrix | None = None) -> np.ndarray:
    """Kernel-summation densities of the particles `targets` from all particles x (equal masses):
    rho0 x their kernel sum over `reference`, the perfect lattice's (lattice_sum)."""
    pairs = pairs_within(x, targets, h) if pairs is None else pairs
    return rho0 * kernel_sums(pairs, lucy(pairs.data / h), np.ones(len(x))) / reference


def quadratic_fit(sources: np.ndarray, values: np.ndarray, targets: np.ndarray, h: float) -> np.ndarray:
    """Moving-least-squares values (n_targets, k) at the points `targets` from particles at `sources`
    carrying `values` (n_sources, k): at each target the quadratic that fits its neighbours within h
    best in Lucy-weighted least squares, taken at the target. Exact on any quadratic field."""
    found = kd_tree(targets).sparse_distance_matrix(kd_tree(sources), h, output_type="ndarray")
    rows, cols = found["i"], found["j"]
    d = (sources[cols] - targets[rows]) / h
    w = lucy(found["v"] / h)
    basis = np.column_stack([np.ones(len(d)), d, d**2, d[:, 0] * d[:, 1], d[:, 1] * d[:, 2], d[:, 0] * d[:, 2]])
    n, m = len(targets), basis.shape[1]
    normal = np.empty((n, m, m))
    for a in range(m):
        for b in range(a, m):
            normal[:, a, b] = normal[:, b, a] = np.bincount(rows, w * basis[:, a] * basis[:, b], n)
    right = np.stack([np.stack([np.bincount(rows, w * basis[:, a] * values[cols, k], n) for k in range(values.shape[1])], -1)
                      for a in range(m)], 1)
    return np.linalg.solve(normal, right)[:, 0, :]
