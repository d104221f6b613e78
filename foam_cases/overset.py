"""Overset OpenFOAM path for a spheroid in Couette flow: the particle turns freely.

A background Couette box (../couette's blockMeshDict: cyclic in x and y, plates at z = 0 and H)
and a particle component (a box about the particle, its outer faces an overset patch, the
spheroid carved out by snappyHexMesh with ../couette's snappyHexMeshDict) are merged into one
mesh; overPimpleDyMFoam moves the component as a six-DoF body held at its centre and free to
turn about the vorticity axis y. The body's orientation is read from the log as the run goes,
and the run is told to stop (stopAt noWriteNow, or writeNow when foam_vtk output is asked) once
the scene's half orbits are turned.

A neutrally buoyant body at low Re is the hard case for the explicit fluid-body coupling: its
spin relaxes to the flow within tau ~ (rho_p / rho) Re_p / (15 shear rate), and both that
viscous torque and the added-mass torque answer at once to the body's acceleration. xcheck
therefore runs the overset body at `overset.density_ratio` (stated in the record, with its
measured effect in the README) and relaxes the acceleration from step to step (v1912's
overPimpleDyMFoam moves the body once per time step: the coupling is explicit).
"""
from __future__ import annotations

import math
import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
from foamlib import FoamFieldFile, FoamFile

from foam_cases.case import FOAM_MPIRUN, fatal_line, foam_env, run_utility
from foam_cases.quasistatic import TEMPLATE as COUETTE, FoamFailure, stage
from meshes import spheroid
from xcheck import units
from xcheck.record import RunRecord
from xcheck.scene import InputError

TEMPLATE = Path(__file__).with_name("overset")
SHARED = ["constant/transportProperties", "constant/turbulenceProperties", "system/blockMeshDict",
          "system/decomposeParDict"]
COMPONENT_SHARED = ["system/controlDict", "system/fvSchemes", "system/fvSolution", "system/snappyHexMeshDict"]
TIME = re.compile(r"^Time = ([-+0-9.eE]+)$", re.M)
ORIENTATION = re.compile(r"^\s*Orientation: \(([^)]*)\)", re.M)
SPIN = re.compile(r"^\s*Angular velocity: \(([^)]*)\)", re.M)
MARGIN_CELLS = 3           # component cells beyond the particle: overlap for a two-way overset coupling
CLEARANCE_CELLS = 1         # background cells kept between the swept component and any boundary


def component_box(scene) -> tuple[np.ndarray, float]:
    """Half-extents [m] of the component box (major axis along x at phi = 0) and the radius its
    corners sweep in the x-z plane as it turns about y."""
    a, b, _ = scene["particle.semi_axes"]
    margin = scene["overset.margin"] if scene["overset.margin"] != "auto" else MARGIN_CELLS * background_cell(scene)
    half = np.array([a + margin, b + margin, b + margin])
    return half, float(math.hypot(half[0], half[2]))


def background_cell(scene) -> float:
    return scene["channel.height"] / scene["overset.cells_across"]


def check(scene) -> None:
    """Refuse, before any engine starts, a component that would reach a cyclic patch or a plate:
    overset silently turns every cell of a component that crosses a cyclic patch into a hole."""
    axis = np.asarray(scene["particle.axis"], float)
    if abs(axis[0]) < (1 - 1e-9) * np.linalg.norm(axis):
        raise InputError(f"particle.axis = {scene['particle.axis']!r}: the overset path starts the particle "
                         "along the flow, allowed: [1, 0, 0]")
    half, swept = component_box(scene)
    room = CLEARANCE_CELLS * background_cell(scene)
    centre = scene["particle.center"]
    sizes = {"x": scene["channel.length"], "y": scene["channel.width"], "z": scene["channel.height"]}
    reach = {"x": swept, "y": half[1], "z": swept}
    patch = {"x": "the cyclic patches xlo/xhi", "y": "the cyclic patches ylo/yhi", "z": "the plates"}
    key = {"x": "channel.length", "y": "channel.width", "z": "channel.height"}
    for i, axis in enumerate("xyz"):
        gap = min(centre[i], sizes[axis] - centre[i]) - reach[axis]
        if gap < room:
            need = 2 * (reach[axis] + room)
            raise InputError(f"{key[axis]} = {sizes[axis]!r}: the overset component (reaching "
                             f"{reach[axis] * 1e6:.3g} um along {axis} from the particle centre, as it turns) "
                             f"comes within {CLEARANCE_CELLS} background cell of {patch[axis]}; allowed: a "
                             f"centred particle needs {key[axis]} >= {need:.3g} (or a finer overset.cells_across, "
                             "which narrows the automatic overset.margin)")


def _copy(names, source: Path, target: Path) -> None:
    for name in names:
        (target / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(source / name, target / name)


def write_case(scene, case_dir: Path, np_ranks: int) -> dict:
    """The background case in case_dir and the component mesh case in case_dir/particle."""
    shutil.copytree(TEMPLATE, case_dir)
    _copy(SHARED, COUETTE, case_dir)
    component = case_dir / "particle"
    _copy(COMPONENT_SHARED, COUETTE, component)
    um = units.LENGTH
    cell = background_cell(scene)
    sizes = [scene[f"channel.{k}"] for k in ("length", "width", "height")]
    background = FoamFile(case_dir / "system/blockMeshDict")
    background["L"], background["W"], background["H"] = (s * um for s in sizes)
    background["nx"], background["ny"], background["nz"] = (max(1, round(s / cell)) for s in sizes)
    centre = np.asarray(scene["particle.center"], float)
    half, _ = component_box(scene)
    counts = [max(2, round(2 * h / cell)) for h in half]
    box = FoamFile(component / "system/blockMeshDict")
    for axis, c, h, n in zip("xyz", centre, half, counts):
        box[f"{axis}0"], box[f"{axis}1"], box[f"n{axis}"] = (c - h) * um, (c + h) * um, n
    snappy = FoamFile(component / "system/snappyHexMeshDict")
    level = scene["overset.surface_level"]
    snappy["castellatedMeshControls", "refinementSurfaces", "particle", "level"] = [level, level]
    corner = (centre - half) * um + np.array([0.5013, 0.5017, 0.5019]) * (2 * half * um / counts)
    snappy["castellatedMeshControls", "locationInMesh"] = corner.tolist()
    (component / "constant/triSurface").mkdir(parents=True, exist_ok=True)
    spheroid.write_stl(component / "constant/triSurface/particle.stl",
                       spheroid.surface([v * um for v in scene["particle.semi_axes"]], centre * um, [1.0, 0.0, 0.0]))

    gamma = scene["flow.shear_rate"]
    u_plate = scene.u_max
    velocity = FoamFile(case_dir / "0/U")
    velocity["boundaryField", "bottom", "value"] = [-u_plate, 0.0, 0.0]
    velocity["boundaryField", "top", "value"] = [u_plate, 0.0, 0.0]
    a, b, _ = scene["particle.semi_axes"]
    density = scene["overset.density_ratio"] * scene["fluid.density"]
    mass = density * 4 / 3 * math.pi * a * b * b
    motion = FoamFile(case_dir / "constant/dynamicMeshDict")
    coeffs = "sixDoFRigidBodyMotionCoeffs"
    motion[coeffs, "centreOfMass"] = centre.tolist()
    motion[coeffs, "mass"] = mass
    spin_inertia = 0.2 * mass * (a * a + b * b)
    motion[coeffs, "momentOfInertia"] = [0.4 * mass * b * b, spin_inertia, spin_inertia]
    # start turning at Jeffery's rate for phi = 0 (a body at rest in the shear overshoots and
    # carries a phase error of several degrees through the orbit)
    motion[coeffs, "angularMomentum"] = [0.0, spin_inertia * gamma / (scene.aspect_ratio ** 2 + 1), 0.0]
    motion[coeffs, "rhoInf"] = scene["fluid.density"]
    motion[coeffs, "accelerationRelaxation"] = scene["overset.relaxation"]
    motion[coeffs, "constraints", "centre", "centreOfRotation"] = centre.tolist()
    FoamFile(case_dir / "constant/transportProperties")["nu"] = scene.nu
    dt = scene["overset.step"] / gamma
    control = FoamFile(case_dir / "system/controlDict")
    control["deltaT"] = dt
    control["endTime"] = scene.end_time
    steps = math.ceil(scene.end_time / dt)
    control["writeInterval"] = max(1, steps // 10) if "foam_vtk" in scene["outputs.write"] else 10 * steps
    FoamFile(case_dir / "system/fvSolution")["PIMPLE", "nOuterCorrectors"] = scene["overset.outer_correctors"]
    decompose = FoamFile(case_dir / "system/decomposeParDict")
    decompose["numberOfSubdomains"] = np_ranks
    decompose["coeffs", "n"] = [np_ranks, 1, 1]
    return {"dt_s": dt, "component_cells": int(np.prod(counts)), "density_ratio": scene["overset.density_ratio"],
            "mass_kg": mass}


def mesh(case_dir: Path) -> dict:
    """Background and component meshes, merged, scaled to metres, zoned; checkMesh figures."""
    component = case_dir / "particle"
    stage(["blockMesh"], case_dir, "log.blockMesh")
    stage(["blockMesh"], component, "log.blockMesh")
    stage(["snappyHexMesh", "-overwrite"], component, "log.snappyHexMesh")
    stage(["mergeMeshes", str(case_dir), str(component), "-overwrite"], case_dir, "log.mergeMeshes")
    stage(["transformPoints", "-scale", "(1e-6 1e-6 1e-6)"], case_dir, "log.transformPoints")
    stage(["topoSet"], case_dir, "log.topoSet")
    stage(["setFields"], case_dir, "log.setFields")
    stage(["checkMesh"], case_dir, "log.checkMesh")
    text = (case_dir / "log.checkMesh").read_text()
    cells = re.search(r"cells:\s+(\d+)", text)
    component_cells = re.findall(r"cellSet component now size (\d+)", (case_dir / "log.topoSet").read_text())
    return {"cells": int(cells[1]) if cells else 0,
            "component_cells": int(component_cells[-1]) if component_cells else 0,
            "max_non_orthogonality": float(re.search(r"Max: ([\d.]+) average", text)[1]),
            "mesh_ok": "Failed" not in text.split("Checking geometry")[-1]}


def start_in_couette_flow(scene, case_dir: Path) -> None:
    """Start from the plates' linear profile (the viscous start-up across the gap takes H^2 / nu,
    longer than a half orbit), so the body feels the shear from the first step."""
    stage(["postProcess", "-func", "writeCellCentres", "-time", "0"], case_dir, "log.writeCellCentres")
    z = np.asarray(FoamFieldFile(case_dir / "0/C").internal_field)[:, 2]
    for name in ("C", "Cx", "Cy", "Cz"):
        (case_dir / "0" / name).unlink(missing_ok=True)     # not fields of the solve
    u = scene["flow.shear_rate"] * (z - scene["channel.height"] / 2)
    FoamFieldFile(case_dir / "0/U").internal_field = np.column_stack([u, 0 * u, 0 * u])


def read_motion(log: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, phi, dphi/dt) of the body, one row per completed time step (the last outer corrector's
    motion report): phi of the body x axis (the major axis) in the x-z plane, unwrapped."""
    text = log.read_text(errors="replace") if log.exists() else ""
    rows = []
    steps = list(TIME.finditer(text))
    for this, following in zip(steps, steps[1:]):
        block = text[this.end():following.start()]
        orientation, spin = ORIENTATION.findall(block), SPIN.findall(block)
        if orientation and spin:
            r = np.array(orientation[-1].split(), float).reshape(3, 3)
            rows.append((float(this[1]), math.atan2(r[2, 0], r[0, 0]), -float(spin[-1].split()[1])))
    if not rows:
        return np.empty(0), np.empty(0), np.empty(0)
    t, phi, rate = map(np.array, zip(*rows))
    return t, np.unwrap(2 * phi) / 2, rate


def run_couette(scene, run_dir: Path, np_ranks: int = 1, say=print):
    """Free rotation to the scene's half orbits; returns (RunRecord, {"t", "phi", "rate"})."""
    check(scene)
    case_dir = run_dir / "case"
    plan = write_case(scene, case_dir, np_ranks)
    record = RunRecord(method="overset", ranks=np_ranks, files={"case": "case"})
    record.diagnostics.update(plan, relaxation=scene["overset.relaxation"],
                              outer_correctors=scene["overset.outer_correctors"])
    gamma = scene["flow.shear_rate"]
    settle = math.radians(scene["overset.settle_angle"])
    turn = settle + scene["run.half_orbits"] * math.pi
    start = time.perf_counter()
    log = case_dir / "log.overPimpleDyMFoam"
    solver, stopping = None, False
    try:
        quality = mesh(case_dir)
        record.counts = {"cells": quality["cells"], "component_cells": quality["component_cells"]}
        record.diagnostics["mesh_quality"] = quality
        start_in_couette_flow(scene, case_dir)
        if np_ranks > 1:
            stage(["decomposePar", "-force"], case_dir, "log.decomposePar")
        say(f"overset: {quality['cells']} cells ({quality['component_cells']} in the particle component), "
            f"dt = {plan['dt_s']:.3g} s ({scene['overset.step']:g} / shear rate), density ratio "
            f"{plan['density_ratio']:g}, {np_ranks} rank(s), case {case_dir}")
        command = ["overPimpleDyMFoam", "-case", str(case_dir)]
        if np_ranks > 1:
            command = [FOAM_MPIRUN, "-np", str(np_ranks), *command, "-parallel"]
        with open(log, "w") as out:
            solver = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, env=foam_env())
        reported = 0.0
        while solver.poll() is None:
            time.sleep(2)
            t, phi, rate = read_motion(log)
            if not len(t):
                continue
            turned = phi[0] - phi[-1]
            if not np.all(np.isfinite(rate)) or np.abs(rate).max() > 10 * gamma:
                solver.terminate()
                solver.wait()
                record.status = "unstable"
                record.message = (f"body spin {np.nanmax(np.abs(rate)) / gamma:.3g} x shear rate at t = {t[-1]:.3g} s: "
                                  "divergence of the fluid-body coupling detected")
                break
            if turned >= turn and not stopping:
                FoamFile(case_dir / "system/controlDict")["stopAt"] = \
                    "writeNow" if "foam_vtk" in scene["outputs.write"] else "noWriteNow"
                stopping = True
            if turned / turn >= reported + 0.1:
                reported = math.floor(10 * turned / turn) / 10
                say(f"overset: t = {t[-1] * 1e6:.1f} us, turned {np.degrees(turned):.0f} of "
                    f"{np.degrees(turn):.0f} deg, {time.perf_counter() - start:.0f} s")
        if record.status == "ok" and solver.returncode == 0 and "foam_vtk" in scene["outputs.write"]:
            if np_ranks > 1:
                stage(["reconstructPar"], case_dir, "log.reconstructPar")
            stage(["foamToVTK"], case_dir, "log.foamToVTK")
            record.files["foam_vtk"] = "case/VTK"
        if record.status == "ok" and solver.returncode != 0:
            if "sigFpe" in log.read_text(errors="replace"):
                record.status = "unstable"
                record.message = "floating-point exception in overPimpleDyMFoam: divergence detected"
            else:
                record.status, record.message = "failed", f"overPimpleDyMFoam failed: {fatal_line(log)}"
    except FoamFailure as failure:
        record.status, record.message = "failed", str(failure)
    except KeyboardInterrupt:
        record.status, record.message = "interrupted", "interrupted by the user; logs kept"
    finally:
        if solver is not None and solver.poll() is None:
            solver.terminate()
            solver.wait()
    record.wall_time_s = time.perf_counter() - start
    t, phi, rate = read_motion(log)
    record.counts["steps"] = len(t)
    if record.status != "ok":
        return record, None
    if not stopping:
        record.message = "run.end_time reached before the half orbits"
    late = rate[len(rate) // 2:]
    # white-noise estimate of the step-to-step scatter of the spin (second differences)
    record.diagnostics["spin_noise"] = float(np.sqrt(np.mean(np.diff(late, 2) ** 2) / 6) / gamma) if len(late) > 2 else None
    return record, {"t": t, "phi": phi, "rate": rate, "settle": settle}
