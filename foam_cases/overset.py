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
measured effect in docs/couette.md) and relaxes the acceleration from step to step (v1912's
overPimpleDyMFoam moves the body once per time step: the coupling is explicit). The scene's
particle.density is the physical quantity; `overset.min_density_ratio` is this solver's floor
under it (a numerical stand-in, stated in every record).
"""
from __future__ import annotations

import math
import re
import shutil
import time
from pathlib import Path

import numpy as np
from foamlib import FoamFieldFile, FoamFile

from core import units
from core.record import Failed, RunRecord, Unstable, outcome
from core.scene import AUTO, InputError
from foam_cases.openfoam import clone, decompose, mesh_figures, stage
from foam_cases.quasistatic import TEMPLATE as COUETTE
from meshes import spheroid

TEMPLATE = Path(__file__).with_name("overset")
SHARED = ["constant/transportProperties", "constant/turbulenceProperties", "system/decomposeParDict"]
COMPONENT_SHARED = ["system/controlDict", "system/fvSchemes", "system/fvSolution", "system/snappyHexMeshDict"]
TIME = re.compile(r"^Time = ([-+0-9.eE]+)$", re.M)
ORIENTATION = re.compile(r"^\s*Orientation: \(([^)]*)\)", re.M)
SPIN = re.compile(r"^\s*Angular velocity: \(([^)]*)\)", re.M)
CENTRE = re.compile(r"^\s*Centre of mass: \(([^)]*)\)", re.M)
VELOCITY = re.compile(r"^\s*Linear velocity: \(([^)]*)\)", re.M)
MARGIN_CELLS = 3           # component cells beyond the particle: overlap for a two-way overset coupling
SPIN_LIMIT = 10             # a body spinning faster than this x the shear rate has diverged
CLEARANCE_CELLS = 1         # background cells kept between the swept component and any boundary


def component_box(scene) -> tuple[np.ndarray, float]:
    """Half-extents [m] of the component box (major axis along x at phi = 0) and the radius its
    corners sweep in the x-z plane as it turns about y."""
    a, b, _ = scene["particle.semi_axes"]
    margin = scene["overset.margin"] if scene["overset.margin"] != AUTO else MARGIN_CELLS * background_cell(scene)
    half = np.array([a + margin, b + margin, b + margin])
    return half, float(math.hypot(half[0], half[2]))


def body_density(scene) -> float:
    """The scene's particle density (auto: the fluid's), raised to the solver's floor."""
    given = scene["particle.density"] if scene["particle.density"] != AUTO else scene["fluid.density"]
    return max(given, scene["overset.min_density_ratio"] * scene["fluid.density"])


def background_cell(scene) -> float:
    return scene["channel.height"] / scene["overset.cells_across"]


def check_room(scene) -> None:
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
    name = {"x": "channel.length", "y": "channel.width", "z": "channel.height"}
    for i, axis in enumerate("xyz"):
        gap = min(centre[i], sizes[axis] - centre[i]) - reach[axis]
        if gap < room:
            need = 2 * (reach[axis] + room)
            raise InputError(f"{name[axis]} = {sizes[axis]!r}: the overset component (reaching "
                             f"{reach[axis] * 1e6:.3g} um along {axis} from the particle centre, as it turns) "
                             f"comes within {CLEARANCE_CELLS} background cell of {patch[axis]}; allowed: a "
                             f"centred particle needs {name[axis]} >= {need:.3g} (or a finer overset.cells_across, "
                             "which narrows the automatic overset.margin)")


def _copy(names, source: Path, target: Path) -> None:
    for name in names:
        (target / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(source / name, target / name)


def assemble(scene, case_dir: Path, background: Path, rate: float) -> dict:
    """An overset case in case_dir: the background box of `background`'s blockMeshDict, and the
    component mesh case in case_dir/particle about the particle (its major axis along x); the body's
    mass and inertia, the time step overset.step / rate. The caller sets the walls, the motion's
    constraints and start, and any body force."""
    clone(TEMPLATE, case_dir)
    _copy(SHARED, COUETTE, case_dir)
    shutil.copy(background / "system/blockMeshDict", case_dir / "system/blockMeshDict")
    component = case_dir / "particle"
    _copy(COMPONENT_SHARED, COUETTE, component)
    um = units.LENGTH
    cell = background_cell(scene)
    sizes = [scene[f"channel.{k}"] for k in ("length", "width", "height")]
    blocks = FoamFile(case_dir / "system/blockMeshDict")
    blocks["L"], blocks["W"], blocks["H"] = (s * um for s in sizes)
    blocks["nx"], blocks["ny"], blocks["nz"] = (max(1, round(s / cell)) for s in sizes)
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

    a, b, _ = scene["particle.semi_axes"]
    density = body_density(scene)
    mass = density * 4 / 3 * math.pi * a * b * b
    motion = FoamFile(case_dir / "constant/dynamicMeshDict")
    coeffs = "sixDoFRigidBodyMotionCoeffs"
    motion[coeffs, "centreOfMass"] = centre.tolist()
    motion[coeffs, "mass"] = mass
    spin_inertia = 0.2 * mass * (a * a + b * b)
    motion[coeffs, "momentOfInertia"] = [0.4 * mass * b * b, spin_inertia, spin_inertia]
    motion[coeffs, "rhoInf"] = scene["fluid.density"]
    motion[coeffs, "accelerationRelaxation"] = scene["overset.relaxation"]
    motion[coeffs, "constraints", "centre", "centreOfRotation"] = centre.tolist()
    FoamFile(case_dir / "constant/transportProperties")["nu"] = scene.nu
    dt = scene["overset.step"] / rate
    control = FoamFile(case_dir / "system/controlDict")
    control["deltaT"] = dt
    control["endTime"] = scene.end_time
    steps = math.ceil(scene.end_time / dt)
    control["writeInterval"] = max(1, steps // 10) if "foam_vtk" in scene["outputs.write"] else 10 * steps
    FoamFile(case_dir / "system/fvSolution")["PIMPLE", "nOuterCorrectors"] = scene["overset.outer_correctors"]
    return {"dt_s": dt, "component_cells": int(np.prod(counts)), "mass_kg": mass, "spin_inertia": spin_inertia,
            "density_ratio": density / scene["fluid.density"]}


def write_case(scene, case_dir: Path, np_ranks: int) -> dict:
    """The Couette case: plates at +-U, the body held at its centre and free to turn about y."""
    gamma = scene["flow.shear_rate"]
    plan = assemble(scene, case_dir, COUETTE, gamma)
    u_plate = scene.wall_speed
    velocity = FoamFile(case_dir / "0/U")
    velocity["boundaryField", "bottom", "value"] = [-u_plate, 0.0, 0.0]
    velocity["boundaryField", "top", "value"] = [u_plate, 0.0, 0.0]
    # start turning at Jeffery's rate for phi = 0 (a body at rest in the shear overshoots and
    # carries a phase error of several degrees through the orbit)
    FoamFile(case_dir / "constant/dynamicMeshDict")["sixDoFRigidBodyMotionCoeffs", "angularMomentum"] = \
        [0.0, plan["spin_inertia"] * gamma / (scene.aspect_ratio ** 2 + 1), 0.0]
    decompose(case_dir, np_ranks, [np_ranks, 1, 1])
    return plan


def mesh(case_dir: Path) -> dict:
    """Background and component meshes, merged, scaled to metres, zoned; checkMesh figures."""
    component = case_dir / "particle"
    stage(["blockMesh"], case_dir)
    stage(["blockMesh"], component)
    stage(["snappyHexMesh", "-overwrite"], component)
    stage(["mergeMeshes", str(case_dir.resolve()), str(component.resolve()), "-overwrite"], case_dir)
    stage(["transformPoints", "-scale", "(1e-6 1e-6 1e-6)"], case_dir)
    stage(["topoSet"], case_dir)
    stage(["setFields"], case_dir)
    stage(["checkMesh"], case_dir)
    figures = mesh_figures((case_dir / "log.checkMesh").read_text())
    component_cells = re.findall(r"cellSet component now size (\d+)", (case_dir / "log.topoSet").read_text())
    return {**figures, "component_cells": int(component_cells[-1]) if component_cells else 0}


def start_in_couette_flow(scene, case_dir: Path) -> None:
    """Start from the plates' linear profile (the viscous start-up across the gap takes H^2 / nu,
    longer than a half orbit), so the body feels the shear from the first step."""
    stage(["postProcess", "-func", "writeCellCentres", "-time", "0"], case_dir, "log.writeCellCentres")
    z = np.asarray(FoamFieldFile(case_dir / "0/C").internal_field)[:, 2]
    for name in ("C", "Cx", "Cy", "Cz"):
        (case_dir / "0" / name).unlink(missing_ok=True)     # not fields of the solve
    u = scene["flow.shear_rate"] * (z - scene["channel.height"] / 2)
    FoamFieldFile(case_dir / "0/U").internal_field = np.column_stack([u, 0 * u, 0 * u])


class MotionReader:
    """The body's motion, one row per completed time step, fed the solver log's lines as they come:
    the last outer corrector's motion report before the next `Time =` line. `t`, `phi` (the body x
    axis, the major axis, in the x-z plane, unwrapped) and `rate` (dphi/dt) for a body turning about
    y; `centre`, `velocity`, `axis` (the major axis) and `omega` (3-vectors) for a free one."""

    def __init__(self):
        self.t, self.phi, self.rate = [], [], []
        self.centre, self.velocity, self.axis, self.omega = [], [], [], []
        self.time = None
        self.report = {}
        self.fpe = False

    def feed(self, lines) -> "MotionReader":
        for line in lines:
            if m := TIME.match(line):
                self._close()
                self.time = float(m[1])
            elif "sigFpe" in line:
                self.fpe = True
            else:
                for name, pattern in (("orientation", ORIENTATION), ("spin", SPIN), ("centre", CENTRE),
                                      ("velocity", VELOCITY)):
                    if m := pattern.match(line):
                        self.report[name] = np.array(m[1].split(), float)
        return self

    def flush(self) -> None:
        """Close the last step's report (a solver's log ends without a next `Time =` line)."""
        self._close()

    def _close(self) -> None:
        report, self.report = self.report, {}
        if self.time is None or "orientation" not in report or "spin" not in report:
            return
        r = report["orientation"].reshape(3, 3)
        phi = math.atan2(r[2, 0], r[0, 0])
        if self.phi:                        # headless axis: continue modulo pi
            phi += math.pi * round((self.phi[-1] - phi) / math.pi)
        self.t.append(self.time)
        self.phi.append(phi)
        self.rate.append(-report["spin"][1])
        self.axis.append(r[:, 0])
        self.omega.append(report["spin"])
        self.centre.append(report.get("centre", np.full(3, np.nan)))
        self.velocity.append(report.get("velocity", np.full(3, np.nan)))

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return np.array(self.t), np.array(self.phi), np.array(self.rate)


def read_motion(log: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, phi, dphi/dt) of every completed time step of a solver log (a run by hand, say)."""
    text = log.read_text(errors="replace") if log.exists() else ""
    return MotionReader().feed(text.splitlines()).arrays()


def divergence(rates, shear_rate: float) -> str | None:
    """The symptom of a diverging coupling in the spins so far, or None."""
    rates = np.asarray(rates)
    if len(rates) and (not np.all(np.isfinite(rates)) or np.abs(rates).max() > SPIN_LIMIT * shear_rate):
        return (f"body spin {np.nanmax(np.abs(rates)) / shear_rate:.3g} x shear rate: divergence of the "
                "fluid-body coupling detected")
    return None


def solve(case_dir: Path, np_ranks: int, watch, motion: MotionReader, log: str = "log.overPimpleDyMFoam") -> None:
    """overPimpleDyMFoam, its log fed to watch; a floating-point exception is a detected divergence."""
    try:
        stage(["overPimpleDyMFoam"], case_dir, log, np_ranks=np_ranks, watch=watch)
    except Failed:
        if motion.fpe:
            raise Unstable("floating-point exception in overPimpleDyMFoam: divergence detected") from None
        raise


def export_vtk(scene, case_dir: Path, np_ranks: int, record: RunRecord) -> None:
    """The written fields as VTK (ParaView), where outputs.write asks for foam_vtk."""
    if "foam_vtk" in scene["outputs.write"]:
        if np_ranks > 1:
            stage(["reconstructPar"], case_dir)
        stage(["foamToVTK"], case_dir)
        record.files["foam_vtk"] = "case/VTK"


def run_rotation(scene, run_dir: Path, np_ranks: int = 1, say=print):
    """Free rotation to the scene's half orbits; (RunRecord, {"t", "phi", "rate", "settle"} or None)."""
    case_dir = run_dir / "case"
    plan = write_case(scene, case_dir, np_ranks)
    record = RunRecord(method="overset", ranks=np_ranks, files={"case": "case"})
    record.diagnostics.update(plan, relaxation=scene["overset.relaxation"],
                              outer_correctors=scene["overset.outer_correctors"])
    gamma = scene["flow.shear_rate"]
    settle = math.radians(scene["overset.settle_angle"])
    turn = settle + scene.half_orbits * math.pi
    motion = MotionReader()
    state = {"stopping": False, "reported": 0.0}
    start = time.perf_counter()

    def watch(lines):
        motion.feed(lines)
        if not motion.t:
            return
        symptom = divergence(motion.rate, gamma)
        if symptom:
            raise Unstable(f"{symptom} at t = {motion.t[-1]:.3g} s")
        turned = motion.phi[0] - motion.phi[-1]
        if turned >= turn and not state["stopping"]:
            FoamFile(case_dir / "system/controlDict")["stopAt"] = \
                "writeNow" if "foam_vtk" in scene["outputs.write"] else "noWriteNow"
            state["stopping"] = True
        if turned / turn >= state["reported"] + 0.1:
            state["reported"] = math.floor(10 * turned / turn) / 10
            say(f"overset: t = {motion.t[-1] * 1e6:.1f} us, turned {np.degrees(turned):.0f} of "
                f"{np.degrees(turn):.0f} deg, {time.perf_counter() - start:.0f} s")

    turning = None
    with outcome(record):
        quality = mesh(case_dir)
        record.counts = {"cells": quality["cells"], "component_cells": quality["component_cells"]}
        record.diagnostics["mesh_quality"] = quality
        start_in_couette_flow(scene, case_dir)
        if np_ranks > 1:
            stage(["decomposePar", "-force"], case_dir)
        say(f"overset: {quality['cells']} cells ({quality['component_cells']} in the particle component), "
            f"dt = {plan['dt_s']:.3g} s ({scene['overset.step']:g} / shear rate), density ratio "
            f"{plan['density_ratio']:g}, {np_ranks} rank(s), case {case_dir}")
        try:
            solve(case_dir, np_ranks, watch, motion)
        finally:
            record.counts["steps"] = len(motion.t)
        export_vtk(scene, case_dir, np_ranks, record)
        if not state["stopping"]:
            record.message = "run.end_time reached before the half orbits"
        t, phi, rate = motion.arrays()
        late = rate[len(rate) // 2:]
        # white-noise estimate of the step-to-step scatter of the spin (second differences)
        record.diagnostics["spin_noise"] = float(np.sqrt(np.mean(np.diff(late, 2) ** 2) / 6) / gamma) \
            if len(late) > 2 else None
        turning = {"t": t, "phi": phi, "rate": rate, "settle": settle}
    return record, turning
