"""Wall treatment of the SPH path: the calibrated offset of stock fixed-particle walls.

Stock LAMMPS walls (fixed SPH particles, v = 0, `fix sph/stationary`) act as if the no-slip
plane lay a distance delta outside the plane midway between the last fluid and first wall
layer. With `sph.wall_treatment = "calibrated"` the particle walls are moved in by delta, so
SPH solves the scene's channel and not a wider one.

delta is measured once, by `calibrate()` (`xcheck calibrate-walls`, `make calibrate`), on plane
Poiseuille flow between stock walls: a parabola fitted to the steady particle velocities gives
the effective half-gap B_eff = sqrt(-c0/c2); delta = B_eff - H/2. By dimensional analysis
delta = h f(dx/h) once the gap is many kernels wide; the calibration measures f at several dx/h
and checks the scaling with h at a second h. The table is stored in `wall_offset.json` and
applied to every scene; it is never fitted to the run being judged.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from xcheck.scene import InputError

TABLE = Path(__file__).with_name("wall_offset.json")
CALIBRATION_RATIOS = (2.0, 3.0, 4.0)    # h/dx
CALIBRATION_H = 2e-6
SCALING_CHECK_H = 1.5e-6                # second h at h/dx = 3
GAP_IN_H = 5.0                          # plate gap in kernel cutoffs
CENTRE_VELOCITY = 1.0                   # m/s of the calibration flow


class CalibrationError(InputError):
    pass


def _table() -> dict:
    if not TABLE.exists():
        raise CalibrationError(f"sph.wall_treatment = 'calibrated': no calibration table {TABLE}; "
                               "run `make calibrate` or set sph.wall_treatment=none")
    return json.loads(TABLE.read_text())


def offset(h: float, spacing: float) -> float:
    """Calibrated wall offset [m] for kernel cutoff h and lattice spacing [m]."""
    points = sorted(_table()["points"], key=lambda p: p["dx_over_h"])
    ratios = [p["dx_over_h"] for p in points if p["h_m"] == CALIBRATION_H]
    offsets = [p["offset_over_h"] for p in points if p["h_m"] == CALIBRATION_H]
    ratio = spacing / h
    if not min(ratios) - 1e-9 <= ratio <= max(ratios) + 1e-9:
        raise CalibrationError(
            f"sph.spacing = {spacing!r}: h/dx = {h / spacing:.3g} is outside the calibrated range "
            f"{1 / max(ratios):.3g}..{1 / min(ratios):.3g} of sph.wall_treatment = 'calibrated'")
    return h * float(np.interp(ratio, ratios, offsets))


def calibration_scene(h: float, h_over_dx: float):
    from xcheck import scene as scenes

    gap = GAP_IN_H * h
    nu = 1e-6
    return scenes.build({
        "channel.width": 100 * gap,       # the analytic duct of aspect 100 is plane Poiseuille here
        "channel.height": gap, "channel.length": 3 * h,
        "flow.body_force": 8 * nu * CENTRE_VELOCITY / gap**2,
        "sph.smoothing_length": h, "sph.spacing": h / h_over_dx,
        "sph.wall_treatment": "none", "run.steady_tolerance": 2e-4,
    }, f"plates-h{h * 1e6:g}-r{h_over_dx:g}")


def fit_offset(scene, samples) -> dict:
    """Effective half-gap and viscosity from a parabola through the particle velocities."""
    gap = scene["channel.height"]
    z = samples["points"][:, 1] - gap / 2
    c0, c2 = np.linalg.lstsq(np.column_stack([np.ones_like(z), z**2]), samples["u"], rcond=None)[0]
    half_gap = float(np.sqrt(-c0 / c2))
    return {"offset_m": half_gap - gap / 2, "offset_over_h": (half_gap - gap / 2) / scene.h,
            "viscosity_ratio": float(-scene.body_force / (2 * c2) / scene.nu)}


def calibrate(out_dir: Path, np_ranks: int = 1, say=print) -> dict:
    """Run the plate calibration at every ratio (and the h-scaling check); write the table."""
    from sph_case import case

    cases = [(CALIBRATION_H, r) for r in CALIBRATION_RATIOS] + [(SCALING_CHECK_H, 3.0)]
    points = []
    for h, ratio in cases:
        scene = calibration_scene(h, ratio)
        run_dir = out_dir / scene.name
        run_dir.mkdir(parents=True)
        record, samples = case.run(scene, run_dir, np_ranks, plates=True, say=say)
        if record.status != "ok":
            raise CalibrationError(f"calibration run {scene.name} {record.status}: {record.message}")
        fit = fit_offset(scene, samples)
        points.append({"h_m": h, "dx_over_h": 1 / ratio, "h_over_dx": ratio, **fit,
                       "wall_time_s": record.wall_time_s, "atoms": record.counts["atoms"],
                       "steps": record.diagnostics["steps"]})
        say(f"calibration h = {h * 1e6:g} um, h/dx = {ratio:g}: offset {fit['offset_m'] * 1e6:.4f} um "
            f"= {fit['offset_over_h']:.4f} h, viscosity ratio {fit['viscosity_ratio']:.4f}")
    table = {"what": "effective no-slip plane of stock LAMMPS fixed-particle walls, outside the "
                     "mid-plane between fluid and wall layers (plane Poiseuille, parabola fit)",
             "command": "make calibrate  (xcheck calibrate-walls)",
             "date": time.strftime("%Y-%m-%d"), "gap_in_h": GAP_IN_H,
             "centre_velocity_m_s": CENTRE_VELOCITY, "points": points}
    TABLE.write_text(json.dumps(table, indent=2) + "\n")
    (out_dir / "wall_offset.json").write_text(json.dumps(table, indent=2) + "\n")
    return table
