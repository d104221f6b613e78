"""OpenFOAM lift-map trajectory of a free particle (observable "trajectory", the quasi-steady route).

A neutrally buoyant particle crosses the duct slowly (mm/s against U_max ~ 1 m/s) with a tiny
Stokes number, so at each cross-section position it moves along the flow and turns as the held,
force- and torque-free particle of lift.py does, and across the flow at the velocity its lateral
resistance gives the lift: V = R^-1 F_L. Both are solved on the mesh at the points of a map
(`foam.map_positions`: fractions of each half-side from the centre): along the release's symmetry
line when it lies on one (the motion stays on it by symmetry), else on a grid over the release's
quadrant. R = -dF/dV comes from one more solve per lateral direction, the particle's surface moving
across at MOBILITY_STEP x U_max (the walls at rest: the instantaneous configuration's resistance;
the coupling of that motion to the streamwise force and torque is left out).

A prolate released on a line with its axis in the line's flow-gradient plane tumbles: each point
is held at `foam.orbit_orientations` orientations over a half turn (its quasi-steady orbit, the
torque-free rate at each), and the trajectory integrates the orientation with the position, so
each orientation counts by its dwell time (quasisteady.py; the orbit averages per point are in
the record). Two meshes unless `foam.map_meshes` = 1, the coarse one's COARSE x the background cells
(as lift.py): the coarse map's trajectory gives the mesh uncertainty.
"""
from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np

from core.record import Failed, RunRecord, outcome
from foam_cases import lift, quasisteady

MOBILITY_STEP = 0.01                # the lateral velocity of the resistance solves, x U_max
POINT_FILE = "point.json"           # a map point's result in its case folder (what --resume reads back)


# --- the map's geometry (fractions -> points, symmetry) --------------------------------------------
def layout(scene) -> dict:
    """Where the map lies: `line` (the axis the points move along: 1 = y, 2 = z) or None for the
    quadrant, `axes` (the lateral axes solved), `spin_axes`, the release's side (+-1) per axis, and
    whether the particle `tumbles` (a prolate on a line with its axis in the (x, line) plane)."""
    centre = np.asarray(scene["particle.center"], float)
    mid = np.array(scene.sizes) / 2
    off = centre - mid
    on = np.abs(off) <= 1e-6 * scene.short_side                 # on the symmetry plane of that axis
    side = np.where(off < 0, -1.0, 1.0)
    if on[1] and on[2]:             # on the centre: either line; the vertical one, where the wide duct lifts
        on[2] = False
    if on[1] != on[2]:
        line = 2 if on[1] else 1
        spin = 3 - line
        axis = np.abs(np.asarray(scene["particle.axis"], float))
        a, b, _ = scene["particle.semi_axes"]
        tumbles = a != b and axis[spin] <= 1e-9 * np.linalg.norm(axis)   # the axis in the (x, line) plane
        return {"line": line, "axes": [line], "spin_axes": [spin], "side": side, "tumbles": bool(tumbles)}
    return {"line": None, "axes": [1, 2], "spin_axes": [1, 2], "side": side, "tumbles": False}


def points(scene, where: dict) -> list[np.ndarray]:
    """The map's held centres [m], the release's side of the centre, in map order."""
    mid = half = np.array(scene.sizes) / 2           # the section's centre, and its half-sides
    fractions = scene["foam.map_positions"]
    if where["line"] is not None:
        grid = [(f,) for f in fractions]
    else:
        grid = [(fy, fz) for fy in fractions for fz in fractions]
    out = []
    for f in grid:
        c = mid.copy()
        for axis, value in zip(where["axes"], f):
            c[axis] += where["side"][axis] * value * half[axis]
        out.append(c)
    return out


# --- the mesh runs --------------------------------------------------------------------------------
def solve_map(scene, run_dir: Path, across: int, where: dict, np_ranks: int, found: dict, say,
              resume: bool = False) -> list[dict]:
    """Each map point (and orientation) held on a mesh of `across` background cells: its free motion
    and lateral resistance. `found` carries each (point, orientation)'s last (state, Jacobian): on
    the coarse mesh a solve starts from the undisturbed motion less the previous solve's lag behind
    it and from its Jacobian, on the fine mesh after a coarse one from the coarse mesh's solution there. Each result is
    kept in its case folder (point.json); with `resume`, one that has it is read back, not solved."""
    rows, step, lags = [], MOBILITY_STEP * scene.u_max, {}
    mid = np.array(scene.sizes) / 2
    held, turns = points(scene, where), lift.orientations(scene, where)
    for n, centre in enumerate(held):
        velocity, spin = scene.undisturbed(centre)
        for j, (phi, axis) in enumerate(turns):
            undisturbed = np.array([velocity, *lift.jeffery_spin(scene, where, spin, phi)])
            before = (n, j - 1) if j else (n - 1, 0)       # the previous orientation, or point
            if (n, j) in found:
                guess, jacobian = found[(n, j)]
            else:
                guess, jacobian = undisturbed + lags.get(before, 0.0), found.get(before, (None, None))[1]
            label = "-".join(f"{'xyz'[a]}{(centre[a] - mid[a]) / mid[a]:+.3f}" for a in where["axes"])
            if phi is not None:
                label += f"-phi{np.degrees(phi):05.1f}"
            kept = run_dir / f"n{across}" / label / POINT_FILE
            if resume and kept.exists():
                row = json.loads(kept.read_text())
                found[(n, j)] = (np.array(row.pop("state")), np.array(row.pop("jacobian")))
                lags[(n, j)] = found[(n, j)][0] - undisturbed
                rows.append(row)
                say(f"foam: map point {label}, {across} cells across: read back from {kept}")
                continue
            say(f"foam: map point {n + 1}/{len(held)} ({label}), {across} cells across")
            start = time.perf_counter()
            result, solve = lift.hold(scene, run_dir / f"n{across}" / label, across, centre, where["spin_axes"],
                                      np_ranks, guess, jacobian, say, axis)
            state = result.pop("state")
            found[(n, j)], lags[(n, j)] = (state, result.pop("jacobian")), state - undisturbed
            lateral = result["force_N"][where["axes"]]
            resistance = np.empty((len(where["axes"]), len(where["axes"])))
            for i, a in enumerate(where["axes"]):
                push = np.zeros(3)
                push[a] = step
                moved, _ = solve(state[0], result["omega_rad_s"], push)
                resistance[:, i] = -(moved[where["axes"]] - lateral) / step
            if np.any(np.linalg.eigvals(resistance).real <= 0):
                raise Failed(f"the lateral resistance at {label} is not positive ({resistance.tolist()} N s/m)")
            rows.append({"point": label, "centre_m": centre.tolist(), "phi_rad": phi, "lateral_force_N": lateral.tolist(),
                         "resistance_N_s_m": resistance.tolist(), "u_p_m_s": float(state[0]),
                         "omega_rad_s": result["omega_rad_s"].tolist(), "residual": result["residual"].tolist(),
                         "solves": solve.solves, "cells": result["cells"], "wall_time_s": time.perf_counter() - start})
            kept.write_text(json.dumps({**rows[-1], "state": state.tolist(), "jacobian": found[(n, j)][1].tolist()}))
            say(f"foam:   lateral force {', '.join(f'{f * 1e9:+.5f}' for f in lateral)} nN, resistance "
                f"{np.diag(resistance)[0] / (6 * np.pi * scene['fluid.viscosity'] * scene.radius):.4f} x 6 pi mu a, "
                f"{solve.solves} solves")
    return rows


def field_of(rows: list[dict], where: dict, mid):
    """The interpolated map: an OrbitLine for a tumbling particle, else a LiftMap."""
    axes = where["axes"]
    if where["tumbles"]:
        n_phi = len({r["phi_rad"] for r in rows})
        table = {k: np.array([r[k] for r in rows], dtype=object) for k in ("centre_m", "phi_rad")}
        q = np.array([c[axes[0]] - mid[axes[0]] for c in table["centre_m"][::n_phi]])
        if np.any(table["phi_rad"].reshape(len(q), n_phi) != table["phi_rad"][:n_phi]):
            raise Failed("the tumbling map's rows are not point by point, orientation by orientation")

        def grid(values):
            return np.asarray(values, float).reshape(len(q), n_phi)
        return quasisteady.OrbitLine(axes[0], where["spin_axes"][0], q, np.array(table["phi_rad"][:n_phi], float),
                                     grid([r["lateral_force_N"][0] for r in rows]),
                                     grid([r["resistance_N_s_m"][0][0] for r in rows]),
                                     grid([r["u_p_m_s"] for r in rows]),
                                     grid([r["omega_rad_s"][where["spin_axes"][0]] for r in rows]))
    q = [np.asarray(r["centre_m"])[axes] - np.asarray(mid)[axes] for r in rows]
    return quasisteady.LiftMap(axes, q, [r["lateral_force_N"] for r in rows], [r["resistance_N_s_m"] for r in rows],
                               [r["u_p_m_s"] for r in rows], [r["omega_rad_s"] for r in rows])


def orbit_averages(rows: list[dict], where: dict) -> list[dict]:
    """Per point of a tumbling map: the lateral force, U_p and lateral velocity averaged over the
    quasi-steady orbit (each orientation by its dwell time) and the half-turn time; None where the
    particle would stop turning."""
    n_phi = len({r["phi_rad"] for r in rows})
    spin = where["spin_axes"][0]
    out = []
    for k in range(0, len(rows), n_phi):
        group = rows[k:k + n_phi]
        rate = [r["omega_rad_s"][spin] for r in group]
        entry = {"centre_m": group[0]["centre_m"], "half_turn_s": None}
        for name, values in (("lateral_force_N", [r["lateral_force_N"][0] for r in group]),
                             ("u_p_m_s", [r["u_p_m_s"] for r in group]),
                             ("lateral_velocity_m_s", [r["lateral_force_N"][0] / r["resistance_N_s_m"][0][0]
                                                       for r in group])):
            average = quasisteady.orbit_average(values, rate)
            entry[name] = None if average is None else average[0]
            if average is not None:
                entry["half_turn_s"] = average[1]
        out.append(entry)
    return out


def write_table(path: Path, maps: dict[str, list[dict]]) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["mesh", "point", "x_m", "y_m", "z_m", "phi_deg", "lateral_force_N", "resistance_N_s_m",
                         "u_p_m_s", "omega_x", "omega_y", "omega_z", "solves"])
        for mesh, rows in maps.items():
            for r in rows:
                phi = r.get("phi_rad")
                writer.writerow([mesh, r["point"], *r["centre_m"], "" if phi is None else f"{np.degrees(phi):.2f}",
                                 " ".join(f"{v:.6e}" for v in r["lateral_force_N"]),
                                 " ".join(f"{v:.6e}" for row in r["resistance_N_s_m"] for v in row), r["u_p_m_s"],
                                 *r["omega_rad_s"], r["solves"]])


def resumes(run_dir: Path) -> bool:
    """A killed map run continues from the points it finished."""
    return any(Path(run_dir).glob(f"n*/*/{POINT_FILE}"))


def meshes(scene) -> list[int]:
    """The maps' background cells across, the scene's mesh last: with foam.map_meshes = 2 the coarser one first."""
    fine = scene["foam.cells_across"]
    return [lift.coarse_cells(scene), fine] if scene["foam.map_meshes"] == 2 else [fine]


def run_trajectory(scene, run_dir: Path, np_ranks: int = 1, say=print, resume: bool = False):
    """The map on its meshes and the trajectory each gives; (RunRecord, the fine mesh's trajectory)."""
    record = RunRecord(method="foam", ranks=np_ranks)
    where = layout(scene)
    mid = np.array(scene.sizes) / 2
    start = np.asarray(scene["particle.center"], float) - np.array([0.0, *mid[1:]])
    axis = np.asarray(scene["particle.axis"], float) / np.linalg.norm(scene["particle.axis"])
    raw, found, maps, ends = None, {}, {}, {}
    with outcome(record):
        for across in meshes(scene):
            maps[f"n{across}"] = solve_map(scene, run_dir, across, where, np_ranks, found, say, resume)
        write_table(run_dir / "lift_map.csv", maps)
        record.files["lift_map"] = "lift_map.csv"

        def focused(t, centre):
            return scene.focused(t, centre + np.array([0.0, *mid[1:]]))
        for mesh, rows in maps.items():
            path, why = quasisteady.trajectory(field_of(rows, where, mid), start, scene.end_time, scene.sample_interval,
                                   focused, axis)
            path["centre"] = path["centre"] + np.array([0.0, *mid[1:]])
            ends[mesh] = {"final_m": path["centre"][-1].tolist(), "ended": why, "simulated_time_s": float(path["t"][-1])}
            raw = path                                # the scene's mesh comes last
            say(f"foam: {mesh} map: {why} at t = {path['t'][-1] * 1e6:.1f} us, (y, z) = "
                f"({path['centre'][-1, 1] * 1e6:.4f}, {path['centre'][-1, 2] * 1e6:.4f}) um")
        fine, shift = ends[f"n{scene['foam.cells_across']}"], None
        if scene["foam.map_meshes"] == 2:
            shift = np.abs(np.subtract(fine["final_m"], ends[f"n{lift.coarse_cells(scene)}"]["final_m"]))[1:].tolist()
        record.counts = {"map_points": len(maps[f"n{scene['foam.cells_across']}"]),
                         "solves": sum(r["solves"] for rows in maps.values() for r in rows),
                         "cells": max(r["cells"] for rows in maps.values() for r in rows)}
        record.diagnostics.update({"map": "line " + "xyz"[where["line"]] if where["line"] else "quadrant",
                                   "map_positions": scene["foam.map_positions"], "ends": ends,
                                   "ended": fine["ended"], "final_mesh_change_m": shift,
                                   "mobility_step_m_s": MOBILITY_STEP * scene.u_max,
                                   # the points' own wall times, those of earlier attempts a resume read back too
                                   "map_wall_time_s": sum(r.get("wall_time_s", 0.0) for rows in maps.values()
                                                          for r in rows)})
        if where["tumbles"]:
            record.diagnostics["orbit_averages"] = {mesh: orbit_averages(rows, where) for mesh, rows in maps.items()}
        if fine["ended"] == "left the map":
            record.message = ("the particle left the map (foam.map_positions) before focusing; its trajectory "
                              "ends there")
    return record, raw
