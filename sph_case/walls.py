"""Calibrations of the SPH path: the stored offset of stock fixed-particle walls, and the
effective size of a body made of lattice particles.

Stock LAMMPS walls (fixed SPH particles, v = 0, `fix sph/stationary`) act as if the no-slip
plane lay a distance delta outside the plane midway between the last fluid and first wall
layer. With `sph.wall_treatment = "calibrated"` the particle walls are moved in by delta, so
SPH solves the scene's channel and not a wider one.

delta is measured once, on plane Poiseuille flow between stock walls (`xcheck calibrate-walls`,
`make calibrate`, a study of its own with an exact answer), as delta = h f(dx/h); this module
reads and writes the table (`wall_offset.json`). It is never fitted to the run being judged.

The same parabola fit gives the effective viscosity of Morris' term on the lattice, a function
of h/dx alone (1.031, 1.012, 1.010 at h/dx = 2, 3, 4; 1.012 at h/dx = 3 for a second h). With
`sph.viscosity_treatment = "calibrated"` the deck's viscosity is divided by it.

Bodies (`xcheck calibrate-bodies`, `body_offset.json`): a held sphere of lattice sites within
radius a, in Stokes flow through a periodic cube (one cell of a simple cubic array, whose drag
is known exactly), has the drag of a sphere of radius a_lattice + delta, a_lattice the radius of
the sphere with the lattice body's volume; delta = h f(h/dx, a/h) came out -0.17 to -0.18 h at
every size and at h/dx = 3 and 4 (the walls' offset is 0.20-0.21 h), so the hydrodynamic surface
lies that far inside the particles' own. A spheroid's effective semi-axes are its lattice
semi-axes (from its inertia) plus the delta of a sphere of its minor semi-axis. Stated next to
the nominal geometry in the records; with `sph.body_treatment = "calibrated"` the body is built
inside a surface grown until that effective size is the nominal one (sph_case/case.py).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from core.scene import InputError

TABLE = Path(__file__).with_name("wall_offset.json")
BODY_TABLE = Path(__file__).with_name("body_offset.json")


class CalibrationError(InputError):
    pass


def _table() -> dict:
    if not TABLE.exists():
        raise CalibrationError(f"sph.wall_treatment = 'calibrated': no calibration table {TABLE}; "
                               "run `make calibrate` or set sph.wall_treatment=none")
    return json.loads(TABLE.read_text())


def offset(h: float, spacing: float) -> float:
    """Calibrated wall offset [m] for kernel cutoff h and lattice spacing [m]."""
    return h * _interpolate("offset_over_h", h, spacing)


def viscosity_ratio(h: float, spacing: float) -> float:
    """Effective / nominal viscosity of the Morris term on the lattice (from the same plates)."""
    return _interpolate("viscosity_ratio", h, spacing)


def _interpolate(quantity: str, h: float, spacing: float) -> float:
    """A calibrated quantity interpolated in dx/h among the points measured at the table's main h."""
    table = _table()
    main_h = table["points"][0]["h_m"]
    points = sorted((p for p in table["points"] if p["h_m"] == main_h), key=lambda p: p["dx_over_h"])
    ratios = [p["dx_over_h"] for p in points]
    ratio = spacing / h
    if not min(ratios) - 1e-9 <= ratio <= max(ratios) + 1e-9:
        raise CalibrationError(
            f"sph.spacing = {spacing!r}: h/dx = {h / spacing:.3g} is outside the calibrated range "
            f"{1 / max(ratios):.3g}..{1 / min(ratios):.3g} of sph.wall_treatment = 'calibrated'")
    return float(np.interp(ratio, ratios, [p[quantity] for p in points]))


def body_offset(h: float, spacing: float, size: float) -> float | None:
    """Effective minus lattice radius [m] of a lattice sphere of nominal radius `size`, interpolated
    in a/h and dx/h among the measured points, held at the end values beyond the measured sizes
    (it varies by 0.01 h over them); None outside the measured h/dx (or with no table)."""
    if not BODY_TABLE.exists():
        return None
    points = json.loads(BODY_TABLE.read_text())["points"]
    rows = {}
    for p in points:
        rows.setdefault(p["h_over_dx"], []).append((p["radius_over_h"], p["lattice_offset_over_h"]))
    ratios = sorted(rows)
    h_over_dx = h / spacing
    if not ratios[0] * (1 - 1e-3) <= h_over_dx <= ratios[-1] * (1 + 1e-3):    # spacings given to 4 digits
        return None
    per_ratio = []
    for ratio in ratios:
        sizes, offsets = zip(*sorted(rows[ratio]))
        per_ratio.append(np.interp(size / h, sizes, offsets))
    return h * float(np.interp(1 / h_over_dx, [1 / r for r in reversed(ratios)], list(reversed(per_ratio))))


def write_table(table: dict, copy_to: Path | None = None, path: Path = TABLE) -> None:
    text = json.dumps(table, indent=2) + "\n"
    path.write_text(text)
    if copy_to is not None:
        Path(copy_to).write_text(text)
