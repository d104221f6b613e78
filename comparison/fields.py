"""Common cross-section grid, resampling of each method onto it, errors, and VTK output.

Both methods are compared on one grid of points over the duct cross-section, corner
coordinates in metres: y in (0, W), z in (0, H), at the centres of a uniform partition (so no
point lies on a wall, where both references are zero by construction). How far a method's
field extrapolates away from zero at the walls is reported separately (`wall_slip`).
- SPH particles are resampled by kernel-weighted quadratic least squares (Lucy weights of the
  run's own cutoff h, all particles of all snapshots, the flow being x-invariant): exact for
  linear and quadratic fields, so values next to a wall are not pulled towards the interior as
  Shepard's are, nor is the peak of a profile flattened.
- OpenFOAM cells are interpolated by tensor cubic splines through the cell centres and the
  no-slip wall values: their error is O(cell^4), so the comparison sees the solver's own
  second-order error (bilinear interpolation, also O(cell^2), partly cancelled it and made the
  error versus resolution non-monotone).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import RegularGridInterpolator
from scipy.spatial import cKDTree

from core import analytic


MIN_LAYERS = 4          # particle layers along each direction for a quadratic particle fit
MAX_SUPPORT = 2.0       # widest particle-fit support, in kernel cutoffs


@dataclass(frozen=True)
class Grid:
    y: np.ndarray
    z: np.ndarray

    @property
    def shape(self):
        return (self.y.size, self.z.size)

    def mesh(self):
        return np.meshgrid(self.y, self.z, indexing="ij")


def common_grid(scene) -> Grid:
    """Points at the centres of a uniform partition of the section (none on a wall)."""
    w, h = scene["channel.width"], scene["channel.height"]
    step = min(w, h) / scene["compare.points_across"]
    ny, nz = round(w / step), round(h / step)
    return Grid((np.arange(ny) + 0.5) * w / ny, (np.arange(nz) + 0.5) * h / nz)


def analytic_field(scene, grid: Grid) -> np.ndarray:
    y, z = grid.mesh()
    w, h = scene["channel.width"], scene["channel.height"]
    return analytic.duct_velocity(y - w / 2, z - h / 2, w, h, scene.body_force, scene.nu)


def lucy(q: np.ndarray) -> np.ndarray:
    q = np.clip(q, 0.0, 1.0)
    return (1 + 3 * q) * (1 - q) ** 3


def resample_particles(points: np.ndarray, values: np.ndarray, h: float, spacing: float,
                       grid: Grid) -> np.ndarray:
    """Kernel-weighted quadratic least squares at each grid point from nearby particles.

    A quadratic basis makes the fit exact for a parabolic profile; a linear one would bias the
    peak of a Poiseuille profile by the curvature times the kernel's second moment (2.5% here).
    The support is the kernel cutoff h, widened (up to 2 h) where it holds fewer than four
    particle layers along y or z: next to a wall a quadratic through three lattice planes
    would amplify the particle noise instead of averaging it.
    """
    tree = cKDTree(points)
    gy, gz = grid.mesh()
    targets = np.column_stack([gy.ravel(), gz.ravel()])
    out = np.full(len(targets), np.nan)
    for i, target in enumerate(targets):
        radius = h
        while True:
            neighbours = tree.query_ball_point(target, radius)
            layers = [1 + np.count_nonzero(np.diff(np.sort(points[neighbours, k])) > spacing / 2) for k in (0, 1)]
            if min(layers) >= MIN_LAYERS or radius >= MAX_SUPPORT * h:
                break
            radius *= 1.25
        if neighbours:
            d = (points[neighbours] - target) / radius
            out[i] = _weighted_fit(d, lucy(np.hypot(d[:, 0], d[:, 1])), values[neighbours])
    return out.reshape(grid.shape)


def _weighted_fit(d: np.ndarray, w: np.ndarray, values: np.ndarray) -> float:
    """Value at d = 0 of the richest well-conditioned fit: quadratic, then linear, then Shepard."""
    one = np.ones(len(d))
    for basis in (np.column_stack([one, d, d**2, d[:, 0] * d[:, 1]]), np.column_stack([one, d])):
        if len(d) < 2 * basis.shape[1]:
            continue
        normal = basis.T @ (basis * w[:, None])
        if np.linalg.cond(normal) < 1e8:
            return float(np.linalg.solve(normal, basis.T @ (w * values))[0])
    return float(np.sum(w * values) / np.sum(w))


def resample_cells(centres: np.ndarray, values: np.ndarray, width: float, height: float,
                   grid: Grid) -> np.ndarray:
    """Cubic-spline interpolation on a structured cross-section of cell centres, walls at zero."""
    ys, zs = np.unique(centres[:, 0].round(12)), np.unique(centres[:, 1].round(12))
    if ys.size * zs.size != len(values):
        raise ValueError("cell centres do not form a structured cross-section")
    table = np.zeros((ys.size + 2, zs.size + 2))
    iy = np.searchsorted(ys, centres[:, 0].round(12))
    iz = np.searchsorted(zs, centres[:, 1].round(12))
    table[iy + 1, iz + 1] = values
    interp = RegularGridInterpolator((np.r_[0.0, ys, width], np.r_[0.0, zs, height]), table, method="cubic")
    gy, gz = grid.mesh()
    return interp(np.column_stack([gy.ravel(), gz.ravel()])).reshape(grid.shape)


def errors(field: np.ndarray, reference: np.ndarray) -> dict[str, float]:
    """Relative L2 (discrete, uniform grid), max and centreline errors of a common-grid field."""
    diff = field - reference
    return {"l2": float(np.sqrt(np.mean(diff**2) / np.mean(reference**2))),
            "max": float(np.max(np.abs(diff)) / np.max(np.abs(reference))),
            "centreline": float(centre_value(field) / centre_value(reference) - 1)}


def centre_value(field: np.ndarray) -> float:
    ny, nz = field.shape
    return float(field[(ny - 1) // 2:ny // 2 + 1, (nz - 1) // 2:nz // 2 + 1].mean())


def section_mean(field: np.ndarray) -> float:
    """Cross-section mean: the grid points are centres of equal cells."""
    return float(np.mean(field))


def wall_slip(points: np.ndarray, values: np.ndarray, h: float, width: float, height: float,
              u_scale: float, samples_per_wall: int = 9) -> float:
    """Mean |u| extrapolated onto the four wall mid-lines by the particle fit, over u_scale."""
    s = (np.arange(samples_per_wall) + 0.5) / samples_per_wall
    walls = np.vstack([np.column_stack([s * width, np.zeros_like(s)]),
                       np.column_stack([s * width, np.full_like(s, height)]),
                       np.column_stack([np.zeros_like(s), s * height]),
                       np.column_stack([np.full_like(s, width), s * height])])
    tree = cKDTree(points)
    slip = []
    for target, neighbours in zip(walls, tree.query_ball_point(walls, h)):
        if neighbours:
            d = (points[neighbours] - target) / h
            slip.append(abs(_weighted_fit(d, lucy(np.hypot(d[:, 0], d[:, 1])), values[neighbours])))
    return float(np.mean(slip) / u_scale) if slip else float("nan")


def write_vtk(path, grid: Grid, fields: dict[str, np.ndarray]) -> None:
    """Cross-section fields as a rectilinear grid (.vtr) at x = 0 that ParaView opens."""
    import pyvista

    mesh = pyvista.RectilinearGrid(np.array([0.0]), grid.y, grid.z)
    for name, values in fields.items():
        mesh.point_data[name] = np.asarray(values)[None, :, :].ravel(order="F")
    mesh.save(str(path))


def plane_poiseuille_fit(z: np.ndarray, u: np.ndarray, gap: float, body_force: float, nu: float) -> dict:
    """Effective half-gap and viscosity of plates at z = 0 and gap from a parabola through the
    velocities: u = c0 + c2 (z - gap/2)^2, half-gap sqrt(-c0/c2), viscosity -g / (2 c2)."""
    zc = z - gap / 2
    c0, c2 = np.linalg.lstsq(np.column_stack([np.ones_like(zc), zc**2]), u, rcond=None)[0]
    half_gap = float(np.sqrt(-c0 / c2))
    return {"offset_m": half_gap - gap / 2, "viscosity_ratio": float(-body_force / (2 * c2) / nu)}
