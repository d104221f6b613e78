"""OpenFOAM lift on a held particle (observable "force"): steady solves in the particle's frame.

The particle is fixed in a body-fitted mesh of the periodic duct (blockMesh, snappyHexMesh around
meshes/spheroid.py's surface, as the quasi-static path does); the duct walls translate at -U_p,
the particle surface turns rigidly at omega about the vorticity axis of its line (the other
components vanish by the line's symmetry), and the scene's body force drives the fluid. The
particle is free along the flow and in rotation when the streamwise force on it, plus the body
force on its own mass, and its torque vanish: U_p and omega are found by Newton steps on the
two residuals (a finite-difference Jacobian at the undisturbed-flow guess, then Broyden updates),
until both are below lift.force_tolerance x rho U_max^2 a^4 / H^2 (torque / a). The lift is the
cross-stream force left. Each solve restarts from the last one's field.

The mesh's uncertainty is the change of the lift between two resolutions, the scene's and one with
COARSE x its background cells at the same surface level (a uniform refinement ratio of 4/3; the
coarse mesh also supplies the fine one's first Jacobian). The background, not the surface level,
dominates that change (measured: docs/lift.md).
"""
from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
from foamlib import FoamFile

from core import units
from core.record import Failed, RunRecord, outcome
from foam_cases import quasistatic, quasisteady
from foam_cases.openfoam import stage

TEMPLATE = Path(__file__).with_name("lift")
ITERATION_LIMIT = 3000              # SIMPLE iterations of one solve
MAX_NEWTON = 6                      # solves after the Jacobian's
COARSE = 0.75                       # background cells of the uncertainty's coarser mesh
STEP = 0.02                         # finite-difference steps: this x U_max, this x U_max / H
VECTOR = re.compile(r"^\s*(\S+)\s+\(\s*(\S+)\s+(\S+)\s+(\S+)\s*\)")


def coarse_cells(scene) -> int:
    return round(COARSE * scene["foam.cells_across"])


def coarse_surface_cell(scene) -> float:
    """The coarser mesh's cell at the particle's surface [m]: the wall gap a held particle needs is two."""
    return scene.short_side / coarse_cells(scene) / 2 ** scene["foam.surface_level"]


def write_case(scene, case_dir: Path, across: int, np_ranks: int, centre, axis=None) -> None:
    """The duct with `across` background cells across its short side and the particle at `centre`
    with its major axis along `axis` (the scene's if None), restarting each solve from the last,
    and the scene's body force."""
    quasistatic.write_body_case(TEMPLATE, scene, case_dir, scene.short_side * units.LENGTH / across,
                                scene["particle.axis"] if axis is None else axis, np_ranks, centre)
    FoamFile(case_dir / "system/controlDict")["startFrom"] = "latestTime"
    FoamFile(case_dir / "constant/fvOptions")["bodyForce", "injectionRateSuSp", "U"] = \
        [[scene.body_force, 0.0, 0.0], 0.0]


def orientations(scene, where: dict) -> list[tuple[float | None, np.ndarray]]:
    """The held orientations at each point: (phi, major axis); the scene's axis alone (phi None)
    unless the particle tumbles, then phi_j = j pi / N from x towards the line's axis."""
    if not where["tumbles"]:
        axis = np.asarray(scene["particle.axis"], float)
        return [(None, axis / np.linalg.norm(axis))]
    out = []
    for j in range(scene["foam.orbit_orientations"]):
        phi, axis = j * np.pi / scene["foam.orbit_orientations"], np.zeros(3)
        axis[0], axis[where["line"]] = np.cos(phi), np.sin(phi)
        out.append((phi, axis))
    return out


def jeffery_spin(scene, where: dict, spin: np.ndarray, phi: float | None) -> np.ndarray:
    """The undisturbed spin along spin_axes of the particle at phi: half the vorticity for a fixed
    orientation, Jeffery's rate 2 (lambda^2 sin^2 phi + cos^2 phi) / (lambda^2 + 1) x that when it tumbles."""
    spin = spin[where["spin_axes"]]
    if phi is None:
        return spin
    lam2 = scene.aspect_ratio ** 2
    return spin * 2 * (lam2 * np.sin(phi) ** 2 + np.cos(phi) ** 2) / (lam2 + 1)


def latest_time(case_dir: Path) -> str:
    return max((p.name for p in case_dir.iterdir() if re.fullmatch(r"\d+", p.name)), key=int)


def last_row(path: Path) -> np.ndarray:
    rows = [m for m in map(VECTOR.match, path.read_text().splitlines()) if m]
    return np.array([float(v) for v in rows[-1].groups()[1:]])


class Solver:
    """Steady solves of one mesh: force and torque on the particle moving along the flow at U_p
    (the walls at -U_p in its frame), turning at omega and, for a resistance, moving across the
    flow at a small `lateral` velocity (imposed on its surface: the quasi-steady resistance of the
    instantaneous configuration)."""

    def __init__(self, case_dir: Path, centre, np_ranks: int):
        self.case_dir, self.np_ranks = case_dir, np_ranks
        self.arm = quasistatic.face_centres(case_dir) - np.asarray(centre)
        self.areas = quasistatic.face_areas(case_dir)
        self.solves, self.iterations = 0, []

    def __call__(self, u_p: float, omega, lateral=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
        case, start = self.case_dir, latest_time(self.case_dir)
        velocity = FoamFile(case / start / "U")
        velocity["boundaryField", "walls"] = {"type": "fixedValue", "value": [-u_p, 0.0, 0.0]}
        surface = quasistatic.without_net_flux(np.cross(omega, self.arm) + np.asarray(lateral), self.areas)
        velocity["boundaryField", "particle"] = {"type": "fixedValue", "value": surface}
        FoamFile(case / "system/controlDict")["endTime"] = int(start) + ITERATION_LIMIT
        tag = f"{self.solves}"
        if self.np_ranks > 1:
            for stale in case.glob("processor*"):
                shutil.rmtree(stale)
            stage(["decomposePar", "-latestTime"], case, f"log.decomposePar.{tag}")
        stage(["simpleFoam"], case, f"log.simpleFoam.{tag}", self.np_ranks)
        if self.np_ranks > 1:
            stage(["reconstructPar", "-latestTime"], case, f"log.reconstructPar.{tag}")
        log = (case / f"log.simpleFoam.{tag}").read_text()
        if not re.search(r"SIMPLE solution converged in \d+ iterations", log):
            raise Failed(f"simpleFoam ({case.name}, solve {tag}) did not converge in {ITERATION_LIMIT} iterations")
        self.solves += 1
        self.iterations.append(int(latest_time(case)) - int(start))
        out = case / "postProcessing/forces" / start
        return last_row(out / "force.dat"), last_row(out / "moment.dat")


def free_motion(scene, solve: Solver, spin_axes: list[int], guess: np.ndarray, jacobian: np.ndarray | None, say):
    """Newton steps on (streamwise force + body force on the particle, torque components about
    spin_axes / a), scaled by the lift scale; the state is (U_p, omega along spin_axes). A given
    Jacobian (another mesh's or position's) that does not converge in MAX_NEWTON steps is replaced
    once by a finite-difference one at the guess (where it went may be far off: measured near a
    wall, docs/migration.md). Returns the state, force, torque, residual and Jacobian."""
    scale, a = scene.lift_scale, scene.radius
    a_, b_, _ = scene["particle.semi_axes"]
    weight = scene["particle.density"] if scene["particle.density"] != "auto" else scene["fluid.density"]
    weight *= 4 / 3 * np.pi * a_ * b_ * b_ * scene.body_force

    def residual(state):
        omega = np.zeros(3)
        omega[spin_axes] = state[1:]
        force, moment = solve(state[0], omega)
        return np.array([(force[0] + weight) / scale, *(moment[spin_axes] / (scale * a))]), force, moment

    state = np.array(guess, float)
    r, force, moment = residual(state)
    tolerance = scene["lift.force_tolerance"]
    reused = jacobian is not None
    while True:
        if jacobian is None:
            steps = np.array([STEP * scene.u_max] + [STEP * scene.u_max / scene.short_side] * len(spin_axes))
            columns = []
            for i in range(len(state)):
                probe = state.copy()
                probe[i] += steps[i]
                columns.append((residual(probe)[0] - r) / steps[i])
            jacobian = np.column_stack(columns)
        for _ in range(MAX_NEWTON):
            if np.max(np.abs(r)) <= tolerance:
                return state, force, moment, r, jacobian
            step = -np.linalg.solve(jacobian, r)
            state = state + step
            r_new, force, moment = residual(state)
            jacobian = jacobian + np.outer(r_new - r - jacobian @ step, step) / (step @ step)     # Broyden
            r = r_new
            say(f"foam:   U_p = {state[0]:.6g} m/s, omega = {', '.join(f'{w:.6g}' for w in state[1:])} rad/s: "
                f"residuals {', '.join(f'{v:+.2e}' for v in r)} (x lift scale)")
        if np.max(np.abs(r)) <= tolerance:
            return state, force, moment, r, jacobian
        if not reused:
            raise Failed(f"streamwise force and torque not below lift.force_tolerance = {tolerance:g} after "
                         f"{MAX_NEWTON} Newton steps (residuals {', '.join(f'{v:+.2e}' for v in r)})")
        # a Jacobian from another mesh or position can be too far off near a wall: once more, from the
        # guess with a fresh one
        say("foam:   the Jacobian it started from did not converge: from the guess again with a finite-difference one")
        state = np.array(guess, float)
        r, force, moment = residual(state)
        jacobian, reused = None, False


def hold(scene, case_dir: Path, across: int, centre, spin_axes: list[int], np_ranks: int,
         guess: np.ndarray, jacobian: np.ndarray | None, say, axis=None) -> tuple[dict, Solver]:
    """Mesh the duct with the particle held at `centre` (its axis along `axis`, the scene's if None)
    and find its free motion: the mesh's result (force, torque, U_p, spin, residual, Jacobian,
    cost) and its solver, for further solves."""
    write_case(scene, case_dir, across, np_ranks, centre, axis)
    quality = quasistatic.mesh(case_dir)
    if not quality["geometry_ok"]:
        raise Failed(f"checkMesh failed with {across} cells across (see {case_dir}/log.checkMesh)")
    if not quality["particle_faces"]:
        raise Failed(f"snappyHexMesh left no particle surface with {across} cells across (see "
                     f"{case_dir}/log.snappyHexMesh)")
    solve = Solver(case_dir, centre, np_ranks)
    say(f"foam: {across} cells across: {quality['cells']} cells, {quality['particle_faces']} particle faces")
    state, force, moment, r, jacobian = free_motion(scene, solve, spin_axes, guess, jacobian, say)
    omega = np.zeros(3)
    omega[spin_axes] = state[1:]
    return {"force_N": force, "torque_Nm": moment, "u_p_m_s": state[0], "omega_rad_s": omega, "state": state,
            "residual": r, "jacobian": jacobian, "solves": solve.solves, "simple_iterations": solve.iterations,
            "cells": quality["cells"], "mesh_quality": quality}, solve


def run_lift(scene, run_dir: Path, np_ranks: int = 1, say=print):
    """The lift at the scene's one position on two meshes; (RunRecord, lift observable). A tumbling
    prolate is held at foam.orbit_orientations orientations over a half turn, each free along the
    flow and in its spin; its lift is their average over the quasi-steady orbit, each orientation
    weighted by its dwell time (quasisteady.orbit_average), or the lift at its release
    orientation where it would not turn (on the centre, no shear)."""
    record = RunRecord(method="foam", ranks=np_ranks)
    centre, k = scene["particle.center"], scene.spin_axis
    where = {"tumbles": scene.tumbles, "line": scene.line_axis, "spin_axes": [k]}
    velocity, spin = scene.undisturbed(centre)
    turns = orientations(scene, where)
    found, lags, meshes, raw = {}, {}, {}, None
    with outcome(record):
        for across in (coarse_cells(scene), scene["foam.cells_across"]):
            held = []
            for j, (phi, axis) in enumerate(turns):
                undisturbed = np.array([velocity, *jeffery_spin(scene, where, spin, phi)])
                if across != coarse_cells(scene):          # the fine mesh: from the coarse mesh's solution
                    guess, jacobian = found[(coarse_cells(scene), j)]
                elif j == 0:
                    guess, jacobian = undisturbed, None
                else:                                     # the previous orientation's lag and Jacobian
                    guess, jacobian = undisturbed + lags[j - 1], found[(across, j - 1)][1]
                folder = run_dir / (f"n{across}" + ("" if phi is None else f"-phi{np.degrees(phi):05.1f}"))
                result, solve = hold(scene, folder, across, centre, [k], np_ranks, guess, jacobian, say, axis)
                found[(across, j)] = (result["state"], result.pop("jacobian"))
                lags[j] = result.pop("state") - undisturbed
                result.update(omega_rad_s=result["omega_rad_s"][k], phi_rad=phi)
                held.append(result)
                say(f"foam: {across} cells across{'' if phi is None else f', phi {np.degrees(phi):.1f} deg'}: lift "
                    f"{result['force_N'][scene.line_axis] * 1e9:+.5f} nN, U_p = {result['u_p_m_s']:.5g} m/s (undisturbed "
                    f"{velocity:.5g}), omega = {result['omega_rad_s']:.5g} rad/s, {solve.solves} solves")
            meshes[across], found[across] = held, orbit(held, scene["particle.axis"], scene.line_axis)
        coarse, best = found[coarse_cells(scene)], found[scene["foam.cells_across"]]
        fine = meshes[scene["foam.cells_across"]]
        record.counts = {"cells": max(h["cells"] for h in fine),
                         "solves": sum(h["solves"] for held in meshes.values() for h in held)}
        record.diagnostics.update({"meshes": {f"n{n}": found[n] for n in meshes},
                                   "surface_level": scene["foam.surface_level"],
                                   "zero_drag_residual": max((h["residual"][0] for h in fine), key=abs),
                                   "zero_torque_residual": max((h["residual"][1] for h in fine), key=abs)})
        raw = {"force": best["force_N"], "force_error": abs(best["force_N"] - coarse["force_N"])[scene.line_axis],
               "uncertainty": f"mesh: change from {coarse_cells(scene)} cells across"}
    return record, raw


def orbit(held: list[dict], release, line: int) -> dict:
    """One mesh's lift of the particle held at its orientations: the one orientation's, or the
    average over the quasi-steady orbit (each by its dwell time) with the half-turn time; where it
    would not turn, the held orientation nearest its release axis."""
    if len(held) == 1:
        return held[0]
    rates = [h["omega_rad_s"] for h in held]
    averages = [quasisteady.orbit_average([h["force_N"][i] for h in held], rates) for i in range(3)]
    if averages[0] is None:
        angle = np.arctan2(release[line], release[0]) % np.pi
        nearest = min(held, key=lambda h: min(abs(h["phi_rad"] - angle), np.pi - abs(h["phi_rad"] - angle)))
        return {**nearest, "held": held, "orbit": "does not turn: the lift at the orientation nearest the release"}
    return {"force_N": np.array([v for v, _ in averages]), "half_turn_s": averages[0][1],
            "u_p_m_s": quasisteady.orbit_average([h["u_p_m_s"] for h in held], rates)[0],
            "omega_rad_s": float(np.sign(rates[0]) * np.pi / averages[0][1]),        # the mean rate
            "orbit": "average over the quasi-steady orbit", "held": held}
