"""Quasi-static OpenFOAM reference for a spheroid in Couette flow: the cheap mesh reference.

At each orientation phi of the major axis (in the x-z plane) the particle is held fixed in a
body-fitted mesh (blockMesh box, cyclic in x and y, snappyHexMesh around meshes/spheroid.py's
surface) and two steady low-Re solves give its torque about the vorticity axis y:
  A: plates moving at -+U, particle at rest       -> T_A
  B: plates at rest, particle turning at omega_B  -> T_B  (a rigid rotation imposed face by face)
Stokes flow is linear, so the torque-free rotation rate is omega(phi) = -T_A omega_B / T_B.
By the symmetry of the centred particle omega(phi) = omega(pi - phi), so phi in [0, pi/2]
suffices; the period follows by integrating dphi / omega over a turn (comparison.rotation).
"""
from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
from foamlib import FoamFieldFile, FoamFile

from core import units
from core.record import Failed, RunRecord, outcome
from foam_cases.openfoam import clone, decompose, mesh_figures, stage
from meshes import spheroid

TEMPLATE = Path(__file__).with_name("couette")
MOMENT = re.compile(r"^\s*\S+\s+\(\s*\S+\s+(\S+)\s+\S+\s*\)")     # total torque, y component


def orientations(scene) -> np.ndarray:
    return np.linspace(0, np.pi / 2, scene["foam.orientations"])


def write_body_case(template: Path, scene, case_dir: Path, cell: float, axis, np_ranks: int,
                    centre=None) -> None:
    """Clone a body-fitted template (a blockMesh box of cubes of side `cell` [um], snappyHexMesh
    around the scene's particle, at `centre` [m] or the scene's, with its major axis along `axis`)
    and size it from the scene."""
    clone(template, case_dir)
    um = units.LENGTH
    length, width, height = (scene[f"channel.{k}"] * um for k in ("length", "width", "height"))
    mesh = FoamFile(case_dir / "system/blockMeshDict")
    mesh["L"], mesh["W"], mesh["H"] = length, width, height
    mesh["nx"], mesh["ny"], mesh["nz"] = (max(1, round(s / cell)) for s in (length, width, height))
    snappy = FoamFile(case_dir / "system/snappyHexMeshDict")
    level = scene["foam.surface_level"]
    snappy["castellatedMeshControls", "refinementSurfaces", "particle", "level"] = [level, level]
    snappy["castellatedMeshControls", "locationInMesh"] = [0.5013 * cell, 0.5017 * cell, 0.5019 * cell]
    centre = np.asarray(scene["particle.center"] if centre is None else centre, float)
    (case_dir / "constant/triSurface").mkdir(exist_ok=True)       # (git keeps no empty folder)
    spheroid.write_stl(case_dir / "constant/triSurface/particle.stl",
                       spheroid.surface([v * um for v in scene["particle.semi_axes"]], centre * um, axis))
    control = FoamFile(case_dir / "system/controlDict")
    control["functions", "forces", "CofR"] = centre.tolist()
    control["functions", "forces", "rhoInf"] = scene["fluid.density"]
    FoamFile(case_dir / "constant/transportProperties")["nu"] = scene.nu
    decompose(case_dir, np_ranks, [np_ranks, 1, 1])


def write_case(scene, case_dir: Path, phi: float, np_ranks: int) -> None:
    """The Couette cell with the particle's axis at angle phi in the x-z plane."""
    write_body_case(TEMPLATE, scene, case_dir, scene["channel.height"] * units.LENGTH / scene["foam.cells_across"],
                    [np.cos(phi), 0.0, np.sin(phi)], np_ranks)


def mesh(case_dir: Path) -> dict:
    """blockMesh, snappyHexMesh, scale to metres, checkMesh; returns the quality figures."""
    stage(["blockMesh"], case_dir)
    stage(["snappyHexMesh", "-overwrite"], case_dir)
    stage(["transformPoints", "-scale", "(1e-6 1e-6 1e-6)"], case_dir)
    stage(["checkMesh"], case_dir)
    text = (case_dir / "log.checkMesh").read_text()
    faces = re.search(r"particle\s+(\d+)\s+\d+", text)
    return {**mesh_figures(text), "particle_faces": int(faces[1]) if faces else 0}


def face_centres(case_dir: Path, patch: str = "particle") -> np.ndarray:
    """Face centres of a patch [m] (postProcess writeCellCentres at time 0)."""
    stage(["postProcess", "-func", "writeCellCentres", "-time", "0"], case_dir, "log.writeCellCentres")
    centres = FoamFieldFile(case_dir / "0/C")["boundaryField", patch, "value"]
    for name in ("C", "Cx", "Cy", "Cz"):
        (case_dir / "0" / name).unlink(missing_ok=True)     # not fields of the solve
    return np.asarray(centres)


def face_areas(case_dir: Path, patch: str = "particle") -> np.ndarray:
    """Face area vectors of a patch [m^2] from constant/polyMesh (0.5 sum p_i x p_i+1: the vector
    area OpenFOAM's triangle decomposition gives too)."""
    mesh_dir = case_dir / "constant/polyMesh"
    entry = dict(FoamFile(mesh_dir / "boundary")[None])[patch]
    points = np.array(re.findall(r"^\(([-+0-9.eE]+) ([-+0-9.eE]+) ([-+0-9.eE]+)\)$",
                                 (mesh_dir / "points").read_text(), re.M), float)
    faces = re.findall(r"^\d+\(([\d ]+)\)$", (mesh_dir / "faces").read_text(), re.M)
    start, count = int(entry["startFace"]), int(entry["nFaces"])
    areas = []
    for face in faces[start:start + count]:
        p = points[[int(i) for i in face.split()]]
        areas.append(0.5 * np.cross(p, np.roll(p, -1, axis=0)).sum(axis=0))
    return np.array(areas)


def without_net_flux(velocity: np.ndarray, areas: np.ndarray) -> np.ndarray:
    """Remove the small net flux a rigid rotation has through a snapped, warped surface (a closed
    domain must conserve mass exactly): subtract a uniform normal velocity."""
    magnitude = np.linalg.norm(areas, axis=1)
    flux = np.einsum("ij,ij->", velocity, areas)
    return velocity - (flux / magnitude.sum()) * areas / magnitude[:, None]


def torque(case_dir: Path, plate_speed: float, wall_velocity: np.ndarray, np_ranks: int,
           tag: str) -> tuple[float, int]:
    """Steady solve with the given plate speed and particle surface velocity (per face, a rigid
    rotation: rotatingWallVelocity would drop its normal part, which a turning spheroid has);
    returns the y torque and the SIMPLE iterations."""
    for stale in [*case_dir.glob("processor*"), *case_dir.glob("postProcessing"),
                  *(p for p in case_dir.iterdir() if p.name.isdigit() and p.name != "0")]:
        shutil.rmtree(stale)    # the previous solve's results (foamlib's clean would take the mesh and logs too)
    velocity = FoamFile(case_dir / "0/U")
    velocity["boundaryField", "bottom", "value"] = [-plate_speed, 0.0, 0.0]
    velocity["boundaryField", "top", "value"] = [plate_speed, 0.0, 0.0]
    velocity["boundaryField", "particle"] = {"type": "fixedValue", "value": wall_velocity}
    if np_ranks > 1:
        stage(["decomposePar", "-force"], case_dir, f"log.decomposePar.{tag}")
    stage(["simpleFoam"], case_dir, f"log.simpleFoam.{tag}", np_ranks)
    rows = [m for m in map(MOMENT.match, (case_dir / "postProcessing/forces/0/moment.dat").read_text().splitlines())
            if m]
    log = (case_dir / f"log.simpleFoam.{tag}").read_text()
    converged = re.search(r"SIMPLE solution converged in (\d+) iterations", log)
    if not converged:
        raise Failed(f"simpleFoam ({tag}) did not converge within the iteration limit")
    return float(rows[-1][1]), int(converged[1])


def run_rotation(scene, run_dir: Path, np_ranks: int = 1, say=print):
    """omega(phi) at the scene's orientations; (RunRecord, {"phi", "rate"} or None)."""
    record = RunRecord(method="foam", ranks=np_ranks)
    spin = scene["flow.shear_rate"] / 2
    angles = orientations(scene)
    rates, qualities, iterations = [], [], []
    curve = None
    with outcome(record):
        for k, phi in enumerate(angles):
            case_dir = run_dir / f"phi{np.degrees(phi):05.1f}"
            write_case(scene, case_dir, phi, np_ranks)
            quality = mesh(case_dir)
            if not quality["mesh_ok"]:
                raise Failed(f"checkMesh failed at phi = {np.degrees(phi):.1f} deg (see {case_dir}/log.checkMesh)")
            arm = face_centres(case_dir) - np.asarray(scene["particle.center"])
            spinning = without_net_flux(np.cross([0.0, spin, 0.0], arm), face_areas(case_dir))
            driven, n_a = torque(case_dir, scene.wall_speed, np.zeros_like(arm), np_ranks, "shear")
            resisted, n_b = torque(case_dir, 0.0, spinning, np_ranks, "spin")
            omega = -driven * spin / resisted
            rates.append(-omega)                   # dphi/dt = -omega_y
            qualities.append(quality)
            iterations.append(n_a + n_b)
            say(f"foam: phi = {np.degrees(phi):5.1f} deg ({k + 1}/{len(angles)}): {quality['cells']} cells, "
                f"omega_y = {omega:.5g} rad/s ({omega / scene['flow.shear_rate']:.4f} x shear rate), "
                f"{n_a}+{n_b} SIMPLE iterations")
        record.counts = {"orientations": len(angles), "cells": max(q["cells"] for q in qualities)}
        record.diagnostics.update({"mesh_quality": qualities, "simple_iterations": iterations,
                                   "surface_level": scene["foam.surface_level"]})
        curve = {"phi": angles, "rate": np.array(rates)}
    return record, curve
