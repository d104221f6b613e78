"""OpenFOAM engine `foam`: steady mesh solves.

Observable "field": the duct (template `duct/` edited with foamlib) -> blockMesh -> pimpleFoam
(serial, or decomposePar + MPI) -> cell-centre samples of the steady velocity.
Observable "rotation": the quasi-static torque-free rates of a fixed spheroid (quasistatic.py).
Observable "force": a held particle's lift, free along the flow and in rotation (lift.py).
Observable "trajectory": a free particle's migration from a map of such held solves (liftmap.py).

OpenFOAM engine `overset`: a free particle in overPimpleDyMFoam, turning in Couette flow
("rotation", overset.py) or migrating down the periodic duct ("trajectory", oversetduct.py).
"""
from __future__ import annotations

import math
import re
import time
from pathlib import Path

import numpy as np
from foamlib import FoamCase, FoamFile

from core import process, units
from core.engine import Engine
from core.record import RunRecord, Unstable, outcome
from core.scene import AUTO, MIN_ACROSS, SceneError, key, positive
from foam_cases import lift, liftmap, overset, oversetduct, quasistatic
from foam_cases.openfoam import clone, decompose, stage

TEMPLATE = Path(__file__).with_name("duct")
STEP_IN_DECAYS = 100.0          # implicit step length in slowest decay times
# pimpleFoam's peak memory a cell, marginal: the demo duct at 20 000 and 80 000 cells peaked at 134 and 260 MB
# (snappyHexMesh, for a body, peaks higher: the refusal below is a floor)
BYTES_PER_CELL = 2.1e3
RESIDUAL = re.compile(r"Solving for Ux, Initial residual = ([-+0-9.eE]+)")


def cells(scene) -> tuple[int, int]:
    """Cells along y and z: foam.cells_across on the smaller side, same size on the other."""
    across = scene["foam.cells_across"]
    w, hgt = scene["channel.width"], scene["channel.height"]
    small = min(w, hgt)
    return max(across, round(across * w / small)), max(across, round(across * hgt / small))


def step_plan(scene) -> tuple[float, int]:
    """deltaT and the step count after which the slowest mode has decayed below the tolerance."""
    dt = STEP_IN_DECAYS * scene.decay_time
    steps = math.ceil(math.log(scene["foam.residual"]) / -math.log(1 + STEP_IN_DECAYS)) + 2
    return dt, min(steps, scene["foam.max_steps"])


def write_case(scene, case_dir: Path, np_ranks: int) -> tuple[int, int]:
    """Clone the template into case_dir and set every scene-dependent entry."""
    clone(TEMPLATE, case_dir)
    ny, nz = cells(scene)
    um = units.LENGTH
    mesh = FoamFile(case_dir / "system/blockMeshDict")
    mesh["L"] = scene["channel.height"] / nz * um          # one cube-ish cell along x
    mesh["W"] = scene["channel.width"] * um
    mesh["H"] = scene["channel.height"] * um
    mesh["ny"], mesh["nz"] = ny, nz
    dt, steps = step_plan(scene)
    control = FoamFile(case_dir / "system/controlDict")
    control["deltaT"] = dt
    control["endTime"] = dt * steps
    control["writeInterval"] = steps
    FoamFile(case_dir / "constant/transportProperties")["nu"] = scene.nu
    FoamFile(case_dir / "constant/fvOptions")["bodyForce", "injectionRateSuSp", "U"] = \
        [[scene.body_force, 0.0, 0.0], 0.0]
    decompose(case_dir, np_ranks, [1, np_ranks, 1])
    return ny, nz


def residuals(text: str) -> list[float]:
    return [float(r) for r in RESIDUAL.findall(text)]


def run_field(scene, run_dir: Path, np_ranks: int = 1, say=print):
    """Mesh and solve the duct in run_dir/case; (RunRecord, cell-centre samples or None)."""
    case_dir = run_dir / "case"
    ny, nz = write_case(scene, case_dir, np_ranks)
    dt, steps = step_plan(scene)
    record = RunRecord(method="foam", ranks=np_ranks, counts={"cells": ny * nz, "cells_y": ny, "cells_z": nz},
                       files={"case": "case"})
    say(f"foam: {ny} x {nz} cells, {steps} implicit steps of {dt:.3g} s, {np_ranks} rank(s), case {case_dir}")
    stages = [(["blockMesh"], 1)]
    if np_ranks > 1:
        stages.append((["decomposePar", "-force"], 1))
    stages.append((["pimpleFoam"], np_ranks))
    if np_ranks > 1:
        stages.append((["reconstructPar", "-latestTime"], 1))
    stages.append((["postProcess", "-func", "writeCellCentres", "-latestTime"], 1))
    if "foam_vtk" in scene["outputs.write"]:
        stages.append((["foamToVTK", "-latestTime"], 1))
        record.files["foam_vtk"] = "case/VTK"
    samples = None
    with outcome(record):
        for args, ranks in stages:
            start = time.perf_counter()
            try:
                stage(args, case_dir, np_ranks=ranks)
            finally:
                record.diagnostics[f"{args[0]}_wall_time_s"] = time.perf_counter() - start
            if args[0] == "pimpleFoam":
                found = residuals((case_dir / "log.pimpleFoam").read_text())
                say(f"foam: {len(found)} steps, Ux initial residual {found[0]:.2e} -> {found[-1]:.2e}")
                record.diagnostics.update({"steps": len(found), "final_residual": found[-1],
                                           "steady": found[-1] <= scene["foam.residual"]})
                if not all(math.isfinite(r) for r in found):
                    raise Unstable("NaN residual: divergence detected")
        if not record.diagnostics["steady"]:
            record.message = f"Ux residual {record.diagnostics['final_residual']:.2e} above foam.residual"
        latest = FoamCase(case_dir)[-1]
        centres = np.asarray(latest["C"].internal_field)
        velocity = np.asarray(latest["U"].internal_field)
        if not np.all(np.isfinite(velocity)):
            raise Unstable("NaN in the velocity field")
        samples = {"samples": "cells", "points": centres[:, 1:3], "u": velocity[:, 0]}
    return record, samples


def background_cells(scene, cell: float) -> int:
    """The background mesh's cells at this size over the channel's section and its periodic length (a
    duct has one cell along x); a body's refinement adds to them."""
    along = 1 if scene.observable == "field" else max(1, round(scene["channel.length"] / cell))
    return max(1, round(scene["channel.width"] / cell)) * max(1, round(scene["channel.height"] / cell)) * along


def refuse_beyond_memory(scene, cell: float, resolution_key: str) -> None:
    """One line, before any engine starts, where the background mesh alone would need more than this machine's memory."""
    keys = ["channel.width", "channel.height"] + ([] if scene.observable == "field" else ["channel.length"])
    settings = ", ".join(f"{k} = {scene[k]!r}" for k in keys + [resolution_key])
    refusal = process.memory_refusal(settings, background_cells(scene, cell), "background cells", BYTES_PER_CELL,
                                     "OpenFOAM's peak, measured")
    if refusal:
        raise SceneError([refusal])


def coarsest_cells(scene) -> int:
    """The background cells across of the coarsest mesh a lift (two meshes) or a lift map (foam.map_meshes) solves."""
    return min(liftmap.meshes(scene)) if scene.observable == "trajectory" else lift.coarse_cells(scene)


class Foam(Engine, method="foam"):
    labels = {"field": "OpenFOAM", "rotation": "OpenFOAM quasi-static", "force": "OpenFOAM (particle frame)",
              "trajectory": "OpenFOAM lift map"}
    keys = {
        "foam.cells_across": key("int", 20, "cells across the smaller channel side (couette: background cells "
                                 "across the gap)", (lambda v: v >= MIN_ACROSS, f">= {MIN_ACROSS}")),
        "foam.orientations": key("int", 7, "couette: orientations in [0, 90] deg of the quasi-static solves",
                                 (lambda v: v >= 3, ">= 3")),
        "foam.surface_level": key("int", 3, "couette, lift: snappyHexMesh refinement level at the particle (each level "
                                  "halves the background cell)", (lambda v: 0 <= v <= 6, "in 0..6")),
        "foam.residual": key("float", 1e-8, "steady when the Ux initial residual of a step is below this (sets the "
                             "number of implicit steps)", positive),
        "foam.max_steps": key("int", 50, "limit on the implicit time steps", positive),
        "foam.orbit_orientations": key("int", 6, "migration: orientations over a half turn at each lift-map point of "
                                       "a tumbling prolate", (lambda v: v >= 4, ">= 4")),
        "foam.map_positions": key("vector", [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6], "migration: the lift map's held "
                                  "positions, fractions of each half-side from the centre (along the release's "
                                  "symmetry line, or a grid over its quadrant)",
                                  (lambda v: len(v) >= 3 and v[0] == 0 and all(b > a for a, b in zip(v, v[1:]))
                                   and v[-1] < 1, "at least three increasing values in [0, 1), the first 0")),
        "foam.map_meshes": key("int", 2, "migration: the lift map on the scene's mesh only (1), or first on the "
                               "coarser one too (2), whose trajectory gives the mesh uncertainty",
                               (lambda v: v in (1, 2), "1 or 2")),
        "bench.foam_cells_across": key("vector", [10, 20, 40], "bench, duct and lift: OpenFOAM cells across",
                                       (lambda v: len(v) >= 3 and min(v) >= MIN_ACROSS,
                                        f"at least three values >= {MIN_ACROSS}")),
        "bench.foam_surface_levels": key("vector", [1, 2, 3], "bench, couette: quasi-static surface levels",
                                         (lambda v: len(v) >= 2 and min(v) >= 0, "at least two values >= 0")),
    }

    def check(self, scene) -> None:
        refuse_beyond_memory(scene, min(scene["channel.width"], scene["channel.height"]) / scene["foam.cells_across"],
                             "foam.cells_across")
        if scene.observable == "field" and min(cells(scene)) < MIN_ACROSS:
            raise SceneError([f"foam.cells_across = {scene['foam.cells_across']!r}: allowed: >= {MIN_ACROSS}"])
        if scene.observable in ("force", "trajectory"):
            # a particle inside one background cell may cut no cell edge: snappyHexMesh would not find it
            cell, diameter = scene.short_side / coarsest_cells(scene), 2 * scene["particle.semi_axes"][1]
            if cell > diameter:
                least = math.ceil(scene.short_side / diameter * scene["foam.cells_across"] / coarsest_cells(scene))
                raise SceneError([f"foam.cells_across = {scene['foam.cells_across']!r}: the coarsest mesh's background "
                                  f"cell ({cell * 1e6:.3g} um) is wider than the particle's minor diameter "
                                  f"({diameter * 1e6:.3g} um), allowed: >= {least}"])
        if scene.observable == "force":
            coarse = lift.coarse_surface_cell(scene)
            errors = scene.refuse_closer_than(2 * coarse, "two surface cells of the coarser mesh")
            if errors:
                raise SceneError(errors)
        if scene.observable == "trajectory":
            self._check_map(scene)

    def _check_map(self, scene) -> None:
        """The lift map's route: a sphere, or a prolate on a symmetry line logrolling (its axis along
        the line's vorticity) or tumbling (its axis in the plane of the flow and the line); the
        release inside the map, every map point clear of the walls by two coarse surface cells in
        every orientation it is held at."""
        where = liftmap.layout(scene)
        a, b, _ = scene["particle.semi_axes"]
        axis = np.abs(np.asarray(scene["particle.axis"], float)) / np.linalg.norm(scene["particle.axis"])
        logrolling = where["line"] is not None and axis[where["spin_axes"][0]] > 1 - 1e-9
        if a != b and not (logrolling or where["tumbles"]):
            raise SceneError([f"particle.axis = {scene['particle.axis']!r}: the lift map holds a spheroid "
                              "logrolling or tumbling on a symmetry line (a kayaking orbit, or one off the lines, "
                              "is not built), allowed: a release on a line with the axis along its vorticity or "
                              "in the plane of the flow and the line"])
        half = np.array(scene.sizes) / 2
        offset = np.abs(np.asarray(scene["particle.center"]) - half)[where["axes"]] / half[where["axes"]]
        reach = scene["foam.map_positions"][-1]
        if np.any(offset > reach + 1e-9):
            raise SceneError([f"foam.map_positions = {scene['foam.map_positions']!r}: the release lies at "
                              f"{offset.max():.3g} of the half-side, outside the map, allowed: a last position "
                              f">= {offset.max():.3g}"])
        coarse = scene.short_side / coarsest_cells(scene) / 2 ** scene["foam.surface_level"]
        reaches = [axis for _, axis in lift.orientations(scene, where)]
        for centre in liftmap.points(scene, where):
            gap = min(min(scene.wall_gaps(scene["particle.semi_axes"], centre, turned)) for turned in reaches)
            if gap < 2 * coarse:
                where_um = ", ".join(f"{v * 1e6:.4g}" for v in centre[1:])
                raise SceneError([f"foam.map_positions = {scene['foam.map_positions']!r}: at (y, z) = ({where_um}) um "
                                  f"the particle's gap to the wall ({max(gap, 0.0) * 1e6:.3g} um) is below two surface cells of "
                                  f"the coarsest mesh ({2 * coarse * 1e6:.3g} um), allowed: smaller fractions"])

    def plan(self, scene):
        """The lift map's size: points, meshes and the held solves it takes (4-5 per point and mesh,
        measured: docs/migration.md)."""
        if scene.observable != "trajectory":
            return None
        where = liftmap.layout(scene)
        n = len(liftmap.points(scene, where)) * len(lift.orientations(scene, where))
        return {"map": "line " + "xyz"[where["line"]] if where["line"] else "quadrant", "map_points": n,
                "meshes": " and ".join(f"{across}" for across in liftmap.meshes(scene)) + " cells across",
                "held_solves_about": len(liftmap.meshes(scene)) * n * (3 + len(where["axes"]))}

    def resumes(self, scene, run_dir):
        return scene.observable == "trajectory" and liftmap.resumes(run_dir)

    def run(self, scene, run_dir, np_ranks=1, say=print, resume=False):
        if scene.observable == "trajectory":
            return liftmap.run_trajectory(scene, run_dir, np_ranks, say, resume)
        runner = {"field": run_field, "rotation": quasistatic.run_rotation, "force": lift.run_lift}[scene.observable]
        return runner(scene, run_dir, np_ranks, say)

    def bench_levels(self, scene):
        if scene.observable in ("field", "force"):        # the background refined (the lift's dominant error)
            small = min(scene["channel.width"], scene["channel.height"])
            return [(f"n{int(n)}", {"foam.cells_across": int(n)}, small / n) for n in scene["bench.foam_cells_across"]]
        cell = scene["channel.height"] / scene["foam.cells_across"]
        return [(f"level{int(n)}", {"foam.surface_level": int(n)}, cell / 2 ** int(n))
                for n in scene["bench.foam_surface_levels"]]


class Overset(Engine, method="overset"):
    labels = {"rotation": "OpenFOAM overset (free)", "trajectory": "OpenFOAM overset (free)"}
    keys = {
        "overset.cells_across": key("int", 32, "overset: background cells across channel.height (the Couette gap, the duct's z side)",
                                    (lambda v: v >= MIN_ACROSS, f">= {MIN_ACROSS}")),
        "overset.surface_level": key("int", 2, "overset: snappyHexMesh level at the particle in the "
                                     "component (each level halves the background cell)", (lambda v: 0 <= v <= 5, "in 0..5")),
        "overset.step": key("float", 0.02, "overset: time step x the shear rate (migration: x U_max / (H/2))", (lambda v: 0 < v <= 0.1, "in (0, 0.1]")),
        "overset.min_density_ratio": key("float", 10.0, "overset: the free body is run at least this many "
                                         "times as dense as the fluid (v1912's explicit coupling diverges for lighter "
                                         "bodies; a numerical floor under particle.density, stated in each record)", positive),
        "overset.relaxation": key("float", 0.3, "overset: six-DoF accelerationRelaxation",
                                  (lambda v: 0 < v <= 1, "in (0, 1]")),
        "overset.outer_correctors": key("int", 3, "overset: PIMPLE outer correctors per step (they "
                                        "converge the fluid; v1912 moves the body once per step)", (lambda v: v >= 1, ">= 1")),
        "overset.settle_angle": key("float", 20.0, "couette, overset: the period is timed from when the body has "
                                    "turned this far [deg] (its start-up kick in the suddenly imposed shear left "
                                    "behind)", (lambda v: 0 <= v < 180, "in [0, 180)")),
        "overset.margin": key("float", AUTO, "overset: component box beyond the particle [m] (auto: 3 "
                              "background cells; with 1.5 cells a lambda = 2 body turned at half Jeffery's rate)", positive),
        "bench.overset_surface_levels": key("vector", [1, 2], "bench, couette: overset surface levels",
                                            (lambda v: len(v) >= 2 and min(v) >= 0, "at least two values >= 0")),
        "stability.overset_relaxations": key("vector", [0.3, 1.0], "stability sweep: overset accelerationRelaxation "
                                             "values", (lambda v: len(v) >= 1 and 0 < min(v) and max(v) <= 1, "values in (0, 1]")),
        "stability.overset_density_ratios": key("vector", [1.0, 3.0, 10.0], "stability sweep: overset body / fluid "
                                                "density ratios (overset.min_density_ratio)",
                                                (lambda v: len(v) >= 1 and min(v) > 0, "values > 0")),
        "stability.overset_orbit_fraction": key("float", 0.1, "stability sweep: simulated time of each overset run, "
                                                "in Jeffery periods", (lambda v: 0 < v <= 1, "in (0, 1]")),
    }

    def check(self, scene) -> None:
        refuse_beyond_memory(scene, overset.background_cell(scene), "overset.cells_across")
        if scene.observable == "trajectory":
            oversetduct.check_room(scene)
        else:
            overset.check_room(scene)

    def run(self, scene, run_dir, np_ranks=1, say=print, resume=False):
        if scene.observable == "trajectory":
            return oversetduct.run_trajectory(scene, run_dir, np_ranks, say)
        return overset.run_rotation(scene, run_dir, np_ranks, say)

    def bench_levels(self, scene):
        cell = overset.background_cell(scene)
        return [(f"level{int(n)}", {"overset.surface_level": int(n)}, cell / 2 ** int(n))
                for n in scene["bench.overset_surface_levels"]]

    def stability_sweep(self, scene):
        return {"column": ("overset.relaxation", scene["stability.overset_relaxations"]),
                "row": ("overset.min_density_ratio", scene["stability.overset_density_ratios"]),
                "fixed": {"run.end_time": scene["stability.overset_orbit_fraction"] * scene.jeffery_period},
                "note": f"Each run: {scene['stability.overset_orbit_fraction']:g} Jeffery periods of a free body; "
                        f"divergence is detected as a body spin above {overset.SPIN_LIMIT} x the shear rate, NaN, or a "
                        "floating-point exception of the solver. Spin noise: rms step-to-step scatter of the body's "
                        "spin (white-noise estimate from second differences)."}
