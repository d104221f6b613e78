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

The map is mirrored by the duct's symmetry planes (the lift and spin odd, U_p and R's diagonal
even) and interpolated by cubic splines (a line: scipy's CubicSpline; the section: its
RegularGridInterpolator, cubic); the motion d(x, y, z)/dt = (U_p, R^-1 F_L) is integrated (RK45)
and sampled every migration.sample_interval until the scenario's focusing criterion holds, its end
time, or the particle leaves the map (said, never extrapolated). Two meshes, the coarse one's
COARSE x the background cells (as lift.py): the coarse map's trajectory gives the mesh uncertainty.
"""
from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline, RegularGridInterpolator

from core.record import Failed, RunRecord, outcome
from foam_cases import lift

MOBILITY_STEP = 0.01                # the lateral velocity of the resistance solves, x U_max
FOCUS_CHECKS = 200                  # the focusing criterion is tried at about this many sample counts
POINT_FILE = "point.json"           # a map point's result in its case folder (what --resume reads back)


# --- the map's geometry (fractions -> points, symmetry) --------------------------------------------
def layout(scene) -> dict:
    """Where the map lies: `line` (the axis the points move along: 1 = y, 2 = z) or None for the
    quadrant, `axes` (the lateral axes solved), `spin_axes`, and the release's side (+-1) per axis."""
    centre = np.asarray(scene["particle.center"], float)
    mid = np.array(scene.sizes) / 2
    off = centre - mid
    on = np.abs(off) <= 1e-6 * scene.short_side                 # on the symmetry plane of that axis
    side = np.where(off < 0, -1.0, 1.0)
    if on[1] and not on[2]:
        return {"line": 2, "axes": [2], "spin_axes": [1], "side": side}
    if on[2] and not on[1]:
        return {"line": 1, "axes": [1], "spin_axes": [2], "side": side}
    if on[1] and on[2]:             # on the centre: either line; the vertical one, where the wide duct lifts
        return {"line": 2, "axes": [2], "spin_axes": [1], "side": side}
    return {"line": None, "axes": [1, 2], "spin_axes": [1, 2], "side": side}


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


class LiftMap:
    """The mesh's held-particle results at map points, mirrored and interpolated over the section.

    `q` are the points' lateral offsets from the centre (M, n) along the map's axes; `force` the
    lateral forces (M, n), `resistance` (M, n, n), `u_p` (M,), `omega` (M, 3)."""

    def __init__(self, axes: list[int], q, force, resistance, u_p, omega):
        self.axes = axes
        q, force, resistance = np.asarray(q, float), np.asarray(force, float), np.asarray(resistance, float)
        u_p, omega = np.asarray(u_p, float), np.asarray(omega, float)
        self.reach = np.abs(q).max(axis=0)
        if len(axes) == 1:
            order = np.argsort(np.abs(q[:, 0]))
            s = np.sign(q[order[-1], 0]) or 1.0                  # the side the points lie on
            # parities under the mirror across the centre plane: the lift odd, R and U_p even; the spin
            # (a pseudovector) odd but for its component along the line
            parity = -np.ones(3)
            parity[axes[0]] = 1.0
            x = np.abs(q[order, 0])
            xs = np.concatenate([-x[:0:-1], x])

            def spline(values, sign, to_plus=1.0):
                v = np.asarray(values)[order] * to_plus
                return CubicSpline(xs, np.concatenate([sign * v[:0:-1], v]))
            self._f = spline(force[:, 0], -1.0, s)
            self._r = spline(resistance[:, 0, 0], 1.0)
            self._u = spline(u_p, 1.0)
            self._w = [spline(omega[:, k], parity[k], s if parity[k] < 0 else 1.0) for k in range(3)]
        else:
            self._build_section(q, force, resistance, u_p, omega)

    def _build_section(self, q, force, resistance, u_p, omega):
        """Mirror the quadrant's grid into the section: per field, its parity under y -> -y and z -> -z."""
        ys, zs = np.unique(np.abs(q[:, 0])), np.unique(np.abs(q[:, 1]))
        sy, sz = np.sign(q[np.argmax(np.abs(q[:, 0])), 0]) or 1.0, np.sign(q[np.argmax(np.abs(q[:, 1])), 1]) or 1.0
        index = {(round(abs(a) / ys.max(), 9), round(abs(b) / zs.max(), 9)): i for i, (a, b) in enumerate(q)}
        full_y, full_z = np.concatenate([-ys[:0:-1], ys]), np.concatenate([-zs[:0:-1], zs])

        def grid(values, parity_y, parity_z):
            """values per point, taken to the + quadrant, mirrored with the parities (+-1)."""
            out = np.empty((len(full_y), len(full_z)) + values.shape[1:])
            for i, y in enumerate(full_y):
                for j, z in enumerate(full_z):
                    v = values[index[(round(abs(y) / ys.max(), 9), round(abs(z) / zs.max(), 9))]]
                    out[i, j] = v * (parity_y if y < 0 else 1) * (parity_z if z < 0 else 1)
            # scaled to order one: the cubic fit's iterative solver has an absolute tolerance
            scale = float(np.max(np.abs(out))) or 1.0
            fit = RegularGridInterpolator((full_y / ys.max(), full_z / zs.max()), out / scale, method="cubic")
            return lambda p: scale * fit([p[0] / ys.max(), p[1] / zs.max()])[0]

        # to the + quadrant: a field odd in y changes sign with sy, one odd in z with sz
        plus = {"fy": force[:, 0] * sy, "fz": force[:, 1] * sz, "ryy": resistance[:, 0, 0], "rzz": resistance[:, 1, 1],
                "ryz": 0.5 * (resistance[:, 0, 1] + resistance[:, 1, 0]) * sy * sz, "u": u_p, "wx": omega[:, 0] * sy * sz,
                "wy": omega[:, 1] * sz, "wz": omega[:, 2] * sy}
        parity = {"fy": (-1, 1), "fz": (1, -1), "ryy": (1, 1), "rzz": (1, 1), "ryz": (-1, -1), "u": (1, 1),
                  "wx": (-1, -1), "wy": (1, -1), "wz": (-1, 1)}
        self._grid = {k: grid(v, *parity[k]) for k, v in plus.items()}

    def inside(self, p) -> bool:
        return bool(np.all(np.abs(p) <= self.reach * (1 + 1e-9)))

    def at(self, p) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
        """Lateral force (n,), resistance (n, n), U_p, omega (3,) at offsets p (n,) from the centre."""
        p = np.asarray(p, float)
        if len(self.axes) == 1:
            return (np.array([float(self._f(p[0]))]), np.array([[float(self._r(p[0]))]]), float(self._u(p[0])),
                    np.array([float(w(p[0])) for w in self._w]))
        g = {k: float(f(p)) for k, f in self._grid.items()}
        return (np.array([g["fy"], g["fz"]]), np.array([[g["ryy"], g["ryz"]], [g["ryz"], g["rzz"]]]), g["u"],
                np.array([g["wx"], g["wy"], g["wz"]]))

    def velocity(self, p) -> np.ndarray:
        """The lateral velocity R^-1 F_L at p."""
        force, resistance, _, _ = self.at(p)
        return np.linalg.solve(resistance, force)


def trajectory(field: LiftMap, start, t_end: float, dt: float, focused, axis) -> tuple[dict, str]:
    """The particle carried from `start` (3,) [m, offsets from the section's centre in y, z], sampled
    every dt until focused(t, centre) holds, t_end, or it leaves the map; (raw trajectory, why it ended)."""
    start = np.asarray(start, float)
    axes = field.axes

    def rate(_, state):
        return [field.at(state[1:])[2], *field.velocity(state[1:])]

    def leaves(_, state):
        return float(np.min(field.reach * (1 + 1e-9) - np.abs(state[1:])))
    leaves.terminal = True

    times = np.arange(0.0, t_end + 0.5 * dt, dt)
    times = times[times <= t_end]
    solution = solve_ivp(rate, (0.0, t_end), [start[0], *start[axes]], t_eval=times, events=leaves,
                         rtol=1e-8, atol=1e-6 * float(np.max(field.reach)), max_step=100 * dt)
    t, states = solution.t, solution.y.T
    centre = np.tile(start, (len(t), 1))
    centre[:, 0] = states[:, 0]
    centre[:, axes] = states[:, 1:]
    why = "left the map" if solution.status == 1 else "run.end_time"
    stride = max(1, len(t) // FOCUS_CHECKS)
    for n in range(stride, len(t) + 1, stride):
        if focused(t[:n], centre[:n]):
            t, centre, why = t[:n], centre[:n], "focused"
            break
    velocity, omega = np.zeros((len(t), 3)), np.zeros((len(t), 3))
    for i, c in enumerate(centre):
        _, _, velocity[i, 0], omega[i] = field.at(c[axes])
        velocity[i, axes] = field.velocity(c[axes])
    return {"t": t, "centre": centre, "velocity": velocity, "axis": np.tile(axis, (len(t), 1)), "omega": omega}, why


# --- the mesh runs --------------------------------------------------------------------------------
def solve_map(scene, run_dir: Path, across: int, where: dict, np_ranks: int, found: dict, say,
              resume: bool = False) -> list[dict]:
    """Each map point held on a mesh of `across` background cells: its free motion and lateral
    resistance. `found` carries each point's last (state, Jacobian): a point of the coarse mesh
    starts from the undisturbed motion less the previous point's lag and from its Jacobian, one of
    the fine mesh from the coarse mesh's solution there. Each point's result is kept in its case
    folder (point.json); with `resume`, a point that has one is read back, not solved again."""
    rows, step, lag = [], MOBILITY_STEP * scene.u_max, 0.0
    mid = np.array(scene.sizes) / 2
    held = points(scene, where)
    for n, centre in enumerate(held):
        velocity, spin = scene.undisturbed(centre)
        undisturbed = np.array([velocity, *spin[where["spin_axes"]]])
        if n in found:
            guess, jacobian = found[n]
        else:               # the undisturbed motion less the previous point's lag behind it
            guess, jacobian = undisturbed + lag, found.get(n - 1, (None, None))[1]
        label = "-".join(f"{'xyz'[a]}{(centre[a] - mid[a]) / mid[a]:+.3f}" for a in where["axes"])
        kept = run_dir / f"n{across}" / label / POINT_FILE
        if resume and kept.exists():
            row = json.loads(kept.read_text())
            found[n] = (np.array(row.pop("state")), np.array(row.pop("jacobian")))
            lag = found[n][0] - undisturbed
            rows.append(row)
            say(f"foam: map point {n + 1} ({label}), {across} cells across: read back from {kept}")
            continue
        say(f"foam: map point {n + 1}/{len(held)} ({label}), {across} cells across")
        start = time.perf_counter()
        result, solve = lift.hold(scene, run_dir / f"n{across}" / label, across, centre, where["spin_axes"],
                                  np_ranks, guess, jacobian, say)
        state = result.pop("state")
        found[n], lag = (state, result.pop("jacobian")), state - undisturbed
        lateral = result["force_N"][where["axes"]]
        resistance = np.empty((len(where["axes"]), len(where["axes"])))
        for j, a in enumerate(where["axes"]):
            push = np.zeros(3)
            push[a] = step
            moved, _ = solve(state[0], result["omega_rad_s"], push)
            resistance[:, j] = -(moved[where["axes"]] - lateral) / step
        if np.any(np.linalg.eigvals(resistance).real <= 0):
            raise Failed(f"the lateral resistance at {label} is not positive ({resistance.tolist()} N s/m)")
        rows.append({"point": label, "centre_m": centre.tolist(), "lateral_force_N": lateral.tolist(),
                     "resistance_N_s_m": resistance.tolist(), "u_p_m_s": float(state[0]),
                     "omega_rad_s": result["omega_rad_s"].tolist(), "residual": result["residual"].tolist(),
                     "solves": solve.solves, "cells": result["cells"], "wall_time_s": time.perf_counter() - start})
        kept.write_text(json.dumps({**rows[-1], "state": state.tolist(), "jacobian": found[n][1].tolist()}))
        say(f"foam:   lateral force {', '.join(f'{f * 1e9:+.5f}' for f in lateral)} nN, resistance "
            f"{np.diag(resistance)[0] / (6 * np.pi * scene['fluid.viscosity'] * scene.radius):.4f} x 6 pi mu a, "
            f"{solve.solves} solves")
    return rows


def field_of(rows: list[dict], where: dict, mid) -> LiftMap:
    axes = where["axes"]
    q = [np.asarray(r["centre_m"])[axes] - np.asarray(mid)[axes] for r in rows]
    return LiftMap(axes, q, [r["lateral_force_N"] for r in rows], [r["resistance_N_s_m"] for r in rows],
                   [r["u_p_m_s"] for r in rows], [r["omega_rad_s"] for r in rows])


def write_table(path: Path, maps: dict[str, list[dict]]) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["mesh", "point", "x_m", "y_m", "z_m", "lateral_force_N", "resistance_N_s_m", "u_p_m_s",
                         "omega_x", "omega_y", "omega_z", "solves"])
        for mesh, rows in maps.items():
            for r in rows:
                writer.writerow([mesh, r["point"], *r["centre_m"], " ".join(f"{v:.6e}" for v in r["lateral_force_N"]),
                                 " ".join(f"{v:.6e}" for row in r["resistance_N_s_m"] for v in row), r["u_p_m_s"],
                                 *r["omega_rad_s"], r["solves"]])


def resumes(run_dir: Path) -> bool:
    """A killed map run continues from the points it finished."""
    return any(Path(run_dir).glob(f"n*/*/{POINT_FILE}"))


def run_trajectory(scene, run_dir: Path, np_ranks: int = 1, say=print, resume: bool = False):
    """The map on two meshes and the trajectory each gives; (RunRecord, the fine mesh's trajectory)."""
    record = RunRecord(method="foam", ranks=np_ranks)
    where = layout(scene)
    mid = np.array(scene.sizes) / 2
    start = np.asarray(scene["particle.center"], float) - np.array([0.0, *mid[1:]])
    axis = np.asarray(scene["particle.axis"], float) / np.linalg.norm(scene["particle.axis"])
    raw, found, maps, ends = None, {}, {}, {}
    with outcome(record):
        for across in (lift.coarse_cells(scene), scene["foam.cells_across"]):
            maps[f"n{across}"] = solve_map(scene, run_dir, across, where, np_ranks, found, say, resume)
        write_table(run_dir / "lift_map.csv", maps)
        record.files["lift_map"] = "lift_map.csv"

        def focused(t, centre):
            return scene.focused(t, centre + np.array([0.0, *mid[1:]]))
        for mesh, rows in maps.items():
            path, why = trajectory(field_of(rows, where, mid), start, scene.end_time, scene.sample_interval,
                                   focused, axis)
            path["centre"] = path["centre"] + np.array([0.0, *mid[1:]])
            ends[mesh] = {"final_m": path["centre"][-1].tolist(), "ended": why, "simulated_time_s": float(path["t"][-1])}
            raw = path                                # the scene's mesh comes last
            say(f"foam: {mesh} map: {why} at t = {path['t'][-1] * 1e6:.1f} us, (y, z) = "
                f"({path['centre'][-1, 1] * 1e6:.4f}, {path['centre'][-1, 2] * 1e6:.4f}) um")
        coarse, fine = (ends[f"n{n}"] for n in (lift.coarse_cells(scene), scene["foam.cells_across"]))
        shift = np.abs(np.subtract(fine["final_m"], coarse["final_m"]))[1:]
        record.counts = {"map_points": len(maps[f"n{scene['foam.cells_across']}"]),
                         "solves": sum(r["solves"] for rows in maps.values() for r in rows),
                         "cells": max(r["cells"] for rows in maps.values() for r in rows)}
        record.diagnostics.update({"map": "line " + "xyz"[where["line"]] if where["line"] else "quadrant",
                                   "map_positions": scene["foam.map_positions"], "ends": ends,
                                   "ended": fine["ended"], "final_mesh_change_m": shift.tolist(),
                                   "mobility_step_m_s": MOBILITY_STEP * scene.u_max,
                                   # the points' own wall times, those of earlier attempts a resume read back too
                                   "map_wall_time_s": sum(r.get("wall_time_s", 0.0) for rows in maps.values()
                                                          for r in rows)})
        if fine["ended"] == "left the map":
            record.message = ("the particle left the map (foam.map_positions) before focusing; its trajectory "
                              "ends there")
    return record, raw
