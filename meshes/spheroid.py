"""Triangulated spheroid surface for snappyHexMesh, written as STL by meshio (micrometres).

snappyHexMesh's quality limits are absolute (minVol 1e-13), so the particle is meshed in
micrometres and the mesh scaled to metres afterwards. The surface is a latitude-longitude
triangulation of the exact spheroid: with 120 sectors its chord error is 3.4e-4 of the minor
semi-axis, some 300 times below the finest snapped cell of the shipped scenes, so the snapped
mesh, not this triangulation, sets the geometric error (a curvature-adapted gmsh surface would
change nothing measurable).
"""
from __future__ import annotations

from pathlib import Path

import meshio
import numpy as np


def surface(semi_axes, centre, axis, rings: int = 60, sectors: int = 120) -> tuple[np.ndarray, np.ndarray]:
    """(points (N, 3), triangles (M, 3) of point indices, outward) of a spheroid with semi-axes
    (a, b, b) and its major axis along `axis`."""
    a, b, _ = semi_axes
    e = np.asarray(axis, float) / np.linalg.norm(axis)
    helper = np.array([0.0, 1.0, 0.0]) if abs(e[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(e, helper)
    u /= np.linalg.norm(u)
    v = np.cross(e, u)
    theta = np.linspace(0, np.pi, rings)[1:-1, None]
    psi = np.linspace(0, 2 * np.pi, sectors, endpoint=False)[None, :]
    ring_points = ((a * np.cos(theta))[..., None] * e + (b * np.sin(theta) * np.cos(psi))[..., None] * u
                   + (b * np.sin(theta) * np.sin(psi))[..., None] * v).reshape(-1, 3)
    points = np.asarray(centre, float) + np.vstack([a * e, ring_points, -a * e])
    north, south = 0, len(points) - 1

    def at(i, j):                          # point index of ring i (0 .. rings-3), sector j
        return 1 + i * sectors + j % sectors

    triangles = [(north, at(0, j), at(0, j + 1)) for j in range(sectors)]
    for i in range(rings - 3):
        for j in range(sectors):
            triangles += [(at(i, j + 1), at(i, j), at(i + 1, j)), (at(i, j + 1), at(i + 1, j), at(i + 1, j + 1))]
    triangles += [(at(rings - 3, j + 1), at(rings - 3, j), south) for j in range(sectors)]
    return points, np.array(triangles)


def write_stl(path: Path, mesh: tuple[np.ndarray, np.ndarray]) -> None:
    points, triangles = mesh
    meshio.write_points_cells(str(path), points, [("triangle", triangles)], file_format="stl", binary=False)
