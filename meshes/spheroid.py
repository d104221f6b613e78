"""Triangulated spheroid surface (ASCII STL, micrometres) for snappyHexMesh.

snappyHexMesh's quality limits are absolute (minVol 1e-13), so the particle is meshed in
micrometres and the mesh scaled to metres afterwards.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np


def surface(semi_axes, centre, axis, rings: int = 60, sectors: int = 120) -> np.ndarray:
    """Triangles (N, 3, 3) of a spheroid with semi-axes (a, b, b), major axis along `axis`."""
    a, b, _ = semi_axes
    e = np.asarray(axis, float) / np.linalg.norm(axis)
    helper = np.array([0.0, 1.0, 0.0]) if abs(e[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(e, helper)
    u /= np.linalg.norm(u)
    v = np.cross(e, u)
    theta = np.linspace(0, np.pi, rings)[:, None]
    psi = np.linspace(0, 2 * np.pi, sectors, endpoint=False)[None, :]
    points = (np.asarray(centre, float)[None, None, :]
              + (a * np.cos(theta))[..., None] * e
              + (b * np.sin(theta) * np.cos(psi))[..., None] * u
              + (b * np.sin(theta) * np.sin(psi))[..., None] * v)
    triangles = []
    for i in range(rings - 1):
        for j in range(sectors):
            k = (j + 1) % sectors
            if i > 0:                      # the poles are single points: one triangle per sector there
                triangles.append((points[i, j], points[i + 1, j], points[i, k]))
            if i < rings - 2:
                triangles.append((points[i, k], points[i + 1, j], points[i + 1, k]))
    return np.array(triangles)


def write_stl(path: Path, triangles: np.ndarray, name: str = "particle") -> None:
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    lines = [f"solid {name}"]
    for n, tri in zip(normals, triangles):
        lines.append(f"facet normal {n[0]:.8g} {n[1]:.8g} {n[2]:.8g}\n outer loop")
        lines += [f"  vertex {p[0]:.8g} {p[1]:.8g} {p[2]:.8g}" for p in tri]
        lines.append(" endloop\nendfacet")
    lines.append(f"endsolid {name}")
    Path(path).write_text("\n".join(lines) + "\n")


def enclosed_volume(triangles: np.ndarray) -> float:
    """Volume inside a closed, consistently oriented triangulation (divergence theorem)."""
    return float(abs(np.einsum("ij,ij->i", triangles[:, 0], np.cross(triangles[:, 1], triangles[:, 2])).sum()) / 6)
