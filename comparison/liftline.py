"""The migration's lift-line check (compare.lift_line): a held line's C_L over the wall-corrected Stokes
drag, the lateral velocity it predicts, against the migration's own. Its functions take the migration
scene (comparison/migration.py)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from core.scene import AUTO

PASSAGE = 0.05              # lift line check: the band around a position, in half-sides
SPH_BODY = ("sph.spacing", "sph.smoothing_length", "sph.body_treatment", "sph.body_pairs")   # what an SPH line's body is


def _resolved(values: dict, name: str):
    """A scene's value of an SPH_BODY key, sph.spacing's auto as the SPH path takes it (h / 3, sph_case/deck.py)."""
    if name == "sph.spacing" and values.get(name) == AUTO:
        return values["sph.smoothing_length"] / 3
    return values.get(name)


def _same_setting(a, b) -> bool:
    return math.isclose(a, b, rel_tol=1e-9) if isinstance(a, float) and isinstance(b, float) else a == b


def rules(scene, path: str, written: dict) -> list[str]:
    """compare.lift_line's rules past its kind (the migration's own check): the summary `written` at `path`
    holds a lift line of the same duct, flow and particle, and of the same SPH body where its first curve
    is SPH's."""
    stored = written["scene"]
    values = stored["values"]
    line = values.get("lift.line", "z")
    off = scene["particle.center"][3 - "xyz".index(line)] - scene.sizes[3 - "xyz".index(line)] / 2
    if abs(off) > 1e-3 * scene.short_side:
        return [f"compare.lift_line = {path!r}: the line is {line}, through the centre of the other side, but "
                f"particle.center is {off * 1e6:.3g} um off it, allowed: a release on the line"]
    same = ("channel.width", "channel.height", "fluid.density", "fluid.viscosity", "particle.semi_axes")
    differ = [k for k in same if not np.allclose(values.get(k), scene[k], rtol=1e-9)]
    if differ or not math.isclose(stored["derived"]["body_force"], scene.body_force, rel_tol=1e-6):
        name = differ[0] if differ else "flow.body_force"
        return [f"compare.lift_line = {path!r}: its {name} differs from this scene's, allowed: a lift line "
                "of the same duct, flow and particle"]
    # the SPH body's make-up sets its hydrodynamic size: the lattice body of a lift scene's default is about
    # 12% smaller than the calibrated one a migration's default builds (sph_case/body_offset.json). Only the
    # curve the check uses (the first) is held to it; a line's treatment (filter, shift, remesh) may differ
    if next(iter(written["curves"]), None) == "sph":
        body = [k for k in SPH_BODY if not _same_setting(_resolved(values, k), _resolved(scene.values, k))]
        if body:
            there = "; ".join(f"{k} = {values.get(k, 'absent')!r} there, {scene[k]!r} here" for k in body)
            sets = " ".join(f"--set {k}={_resolved(scene.values, k)}" for k in body)
            return [f"compare.lift_line = {path!r}: its SPH body differs from this scene's ({there}), allowed: a "
                    f"line run with {sets}"]
    return []


def velocity(scene) -> dict | None:
    """The lateral velocity the lift line predicts along its line: v = F_L / (6 pi mu a K), F_L =
    C_L rho U_max^2 a^4 / H^2 (a the equal-volume radius), K = 1 + 9/8 a/d1 + 9/8 a/d2 + 2 x 9/16 a/D
    the first-order wall corrections (method of reflections, summed): the two walls of the line,
    approached (Brenner; centre distances d1, d2), and the two it moves along (Faxen; D, at the
    centre of the other side); positive away from the centre."""
    if "compare.lift_line" not in scene.values:
        return None
    stored = json.loads(Path(scene["compare.lift_line"]).read_text())
    line = stored["scene"]["values"]["lift.line"]
    method, curve = next(iter(stored["curves"].items()))
    axis = "xyz".index(line)
    half = scene.sizes[axis] / 2
    p, c_l, err = (np.asarray(curve[k], float) for k in ("position", "c_l", "error"))
    a = scene.radius
    across = scene.sizes[3 - axis] / 2           # the other two walls, which the particle moves along
    correction = (1 + 9 / 8 * a / (half * (1 + p)) + 9 / 8 * a / (half * (1 - p)) + 2 * 9 / 16 * a / across)
    drag = 6 * math.pi * scene["fluid.viscosity"] * a * correction / scene.lift_scale    # per unit C_L
    outward = np.where(p < 0, -1.0, 1.0)           # C_L is stored along +axis; away from the centre here
    return {"line": line, "method": method, "position": p, "velocity": outward * c_l / drag,
            "velocity_error": err / drag, "half_side": half}


def check(scene, t, centre) -> list[dict]:
    """The migration's mean lateral velocity away from the centre over its first passage through
    each position of the lift line +- PASSAGE (in half-sides; one crossing is buried in the
    acoustic noise), against the line's prediction there."""
    pred = velocity(scene)
    if pred is None:
        return []
    axis = "xyz".index(pred["line"])
    half, t = pred["half_side"], np.asarray(t)
    away = np.abs(np.asarray(centre)[:, axis] - scene.sizes[axis] / 2) / half
    rows = []
    for p, v, e in zip(pred["position"], pred["velocity"], pred["velocity_error"]):
        entered = np.flatnonzero(away >= abs(p) - PASSAGE)
        if p == 0 or not entered.size or entered[0] == 0:
            continue                            # released inside the band: no whole passage
        left = np.flatnonzero(away[entered[0]:] >= abs(p) + PASSAGE)
        if left.size:
            i, j = entered[0], entered[0] + left[0]
            measured = float((away[j] - away[i]) * half / (t[j] - t[i]))
            rows.append({"position": float(p), "measured_m_s": measured, "predicted_m_s": float(v),
                         "predicted_error_m_s": float(e), "ratio": measured / v if v else None,
                         "passage_s": [float(t[i]), float(t[j])]})
    return rows
