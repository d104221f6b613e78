"""Analytic references: rectangular-duct Poiseuille series, plane Poiseuille, Jeffery orbits,
Stokes drag on a simple cubic array of spheres.

Duct: body force g along x, half-widths A (y) and B (z), origin at the centre,
  u(y,z) = 16 g A^2/(nu pi^3) sum_{n odd} (-1)^((n-1)/2)/n^3
           [1 - cosh(n pi z/2A)/cosh(n pi B/2A)] cos(n pi y/2A).
Integrating term by term gives the mean velocity used to turn a Reynolds number into g.
"""
import numpy as np

DEFAULT_TERMS = 401          # odd n up to this; the tail is below 2e-6 of the centreline value


def _odd(n_max: int) -> np.ndarray:
    return np.arange(1, n_max + 1, 2, dtype=float)


def _cosh_ratio(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """cosh(a)/cosh(b) for 0 <= |a| <= b without overflow."""
    a = np.abs(a)
    return np.exp(a - b) * (1 + np.exp(-2 * a)) / (1 + np.exp(-2 * b))


def duct_velocity(y, z, width, height, body_force, nu, n_max=DEFAULT_TERMS):
    """Streamwise velocity at (y, z) measured from the duct centre (SI or any consistent units).

    The series is symmetric in (y, W) <-> (z, H); it is summed with its cosines across the
    shorter side, where it converges fastest (the other way a wide duct needs ~W/H more terms).
    """
    y, z = np.broadcast_arrays(np.asarray(y, float), np.asarray(z, float))
    if width > height:
        return duct_velocity(z, y, height, width, body_force, nu, n_max)
    A, B = width / 2, height / 2
    n = _odd(n_max).reshape((-1,) + (1,) * y.ndim)
    k = n * np.pi / (2 * A)
    terms = ((-1) ** ((n - 1) / 2) / n**3
             * (1 - _cosh_ratio(k * z, k * B)) * np.cos(k * y))
    return 16 * body_force * A**2 / (nu * np.pi**3) * terms.sum(axis=0)


def duct_mean_velocity(width, height, body_force, nu, n_max=DEFAULT_TERMS):
    A, B = min(width, height) / 2, max(width, height) / 2
    n = _odd(n_max)
    terms = 2 / (n**4 * np.pi) - 4 * A * np.tanh(n * np.pi * B / (2 * A)) / (n**5 * np.pi**2 * B)
    return 16 * body_force * A**2 / (nu * np.pi**3) * terms.sum()


def hydraulic_diameter(width, height):
    return 2 * width * height / (width + height)


def body_force_for_reynolds(reynolds, width, height, nu):
    """Body force (acceleration) that gives Re = U_mean D_h / nu in the duct."""
    u_mean = reynolds * nu / hydraulic_diameter(width, height)
    return u_mean / duct_mean_velocity(width, height, 1.0, nu)


def reynolds(u_mean, width, height, nu):
    return u_mean * hydraulic_diameter(width, height) / nu


def slowest_decay_time(width, height, nu):
    """e-folding time of the slowest viscous mode of the duct: start-up and steady-state clock."""
    return 1.0 / (nu * np.pi**2 * (1 / width**2 + 1 / height**2))


def plane_poiseuille(z, gap, body_force, nu):
    """Plates at z = +-gap/2."""
    return body_force / (2 * nu) * ((gap / 2) ** 2 - np.asarray(z, float) ** 2)


def jeffery_period(aspect_ratio, shear_rate):
    """Jeffery (1922) period of a prolate spheroid in unbounded simple shear, Stokes limit."""
    return 2 * np.pi / shear_rate * (aspect_ratio + 1 / aspect_ratio)


def jeffery_rate(phi, aspect_ratio, shear_rate):
    """dphi/dt of the major axis in the flow-gradient plane (phi from the flow direction).

    Negative for u = shear_rate * z along x: the axis turns from +x towards -z.
    """
    lam2 = aspect_ratio**2
    return -shear_rate / (lam2 + 1) * (lam2 * np.sin(phi) ** 2 + np.cos(phi) ** 2)


def jeffery_aspect_ratio(period, shear_rate):
    """The aspect ratio (> 1) whose unbounded Jeffery period is `period`: lambda + 1/lambda = T gamma / 2 pi."""
    s = period * shear_rate / (2 * np.pi)
    return (s + np.sqrt(max(s * s - 4, 0.0))) / 2


# Simple cubic array of spheres, volume fraction c, in Stokes flow (Hasimoto 1959; the series of
# Sangani & Acrivos 1982, Int. J. Multiphase Flow 8, 343): drag F = 6 pi mu a U K(c), U the
# superficial velocity (flux per unit area), F the total force per sphere (mean pressure gradient
# times the cell volume). Terms as (power of c, coefficient) in 1/K; within 0.1% of Zick & Homsy's
# (1982) exact values up to c = 0.125 (2.008, 2.810, 4.292 at c = 0.027, 0.064, 0.125).
CUBIC_ARRAY_TERMS = ((0.0, 1.0), (1 / 3, -1.7601), (1.0, 1.0), (2.0, -1.5593), (8 / 3, 3.9799), (10 / 3, -3.0734))


def cubic_array_drag_factor(volume_fraction):
    """K(c) = F / (6 pi mu a U) for a simple cubic array of spheres."""
    return 1 / sum(k * volume_fraction**p for p, k in CUBIC_ARRAY_TERMS)


def cubic_array_radius(force, viscosity, velocity, cell):
    """The sphere radius whose simple cubic array (period `cell`) has drag `force` per sphere at
    superficial velocity `velocity`: a K(c(a)) = F / (6 pi mu U), solved by bisection (a K rises with a)."""
    target = force / (6 * np.pi * viscosity * velocity)
    lo, hi = 0.0, 0.37 * cell                   # c = 0.2 at a = 0.363 cell
    for _ in range(100):
        a = (lo + hi) / 2
        if a * cubic_array_drag_factor(4 / 3 * np.pi * (a / cell) ** 3) < target:
            lo = a
        else:
            hi = a
    return (lo + hi) / 2
