"""Orientation of a rigid spheroid from its body quaternion: the major axis in space and its
angle phi in the flow-gradient plane x-z (atan2(e_z, e_x)), unwrapped modulo pi (the axis has
no head). In u = shear_rate z the axis turns from +x towards -z: phi decreases."""
from __future__ import annotations

import numpy as np


def quaternion_matrices(q: np.ndarray) -> np.ndarray:
    """Body-to-space rotation matrices (N, 3, 3) from quaternions (N, 4) as (w, i, j, k)."""
    q = np.asarray(q, float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)


def major_axis(q: np.ndarray, inertia) -> np.ndarray:
    """Unit major axis in space (N, 3): the principal body axis of smallest moment of inertia.
    (The roll of the quaternion about that axis is arbitrary for a spheroid and drops out.)"""
    return quaternion_matrices(q)[:, :, int(np.argmin(inertia))]


def flow_gradient_angle(axes: np.ndarray, previous: float | None = None) -> np.ndarray:
    """Unwrapped phi of headless axes (N, 3): continuing from `previous` (the angle of the row
    before), or starting in (-pi/2, pi/2]."""
    phi = np.arctan2(axes[:, 2], axes[:, 0])
    if previous is None:
        phi = np.unwrap(2 * phi) / 2
        return phi - np.pi * np.round(phi[0] / np.pi)
    joined = np.unwrap(2 * np.r_[previous, phi]) / 2
    return (joined - (joined[0] - previous))[1:]
