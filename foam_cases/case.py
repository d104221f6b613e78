"""OpenFOAM path: scene -> case (template `duct/` edited with foamlib) -> blockMesh -> pimpleFoam
(serial, or decomposePar + MPI) -> cell-centre samples of the steady velocity.

Debian's OpenFOAM v1912 needs WM_PROJECT_DIR set (its etc/bashrc is broken) and OpenMPI's
root permission variables; `foam_env()` supplies both, so nothing is set up by hand.
"""
from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
from foamlib import FoamCase, FoamFile

from xcheck import units
from xcheck.record import RunRecord

TEMPLATE = Path(__file__).with_name("duct")
STEP_IN_DECAYS = 100.0          # implicit step length in slowest decay times
FOAM_MPIRUN = "/usr/bin/mpirun"  # OpenMPI, which Debian's OpenFOAM is built against
RESIDUAL = re.compile(r"Solving for Ux, Initial residual = ([-+0-9.eE]+)")


def foam_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("WM_PROJECT_DIR", "/usr/share/openfoam")
    env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    return env


def step_plan(scene) -> tuple[float, int]:
    """deltaT and the step count after which the slowest mode has decayed below the tolerance."""
    dt = STEP_IN_DECAYS * scene.decay_time
    steps = math.ceil(math.log(scene["foam.residual"]) / -math.log(1 + STEP_IN_DECAYS)) + 2
    return dt, min(steps, scene["foam.max_steps"])


def write_case(scene, case_dir: Path, np_ranks: int) -> tuple[int, int]:
    """Copy the template into case_dir and set every scene-dependent entry."""
    shutil.copytree(TEMPLATE, case_dir)
    ny, nz = scene.foam_cells()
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
    decompose = FoamFile(case_dir / "system/decomposeParDict")
    decompose["numberOfSubdomains"] = np_ranks
    decompose["coeffs", "n"] = [1, np_ranks, 1]
    return ny, nz


def run_utility(args: list[str], case_dir: Path, log_name: str, np_ranks: int = 1) -> int:
    command = ([FOAM_MPIRUN, "-np", str(np_ranks)] + args + ["-parallel"]) if np_ranks > 1 else args
    with open(case_dir / log_name, "w") as log:
        return subprocess.call(command + ["-case", str(case_dir)], stdout=log, stderr=subprocess.STDOUT,
                               env=foam_env())


def fatal_line(log: Path) -> str:
    text = log.read_text(errors="replace") if log.exists() else ""
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    for i, line in enumerate(lines):
        if "FOAM FATAL" in line:
            return " ".join(lines[i:i + 3])
    return lines[-1] if lines else "no output"


def run(scene, run_dir: Path, np_ranks: int = 1, say=print):
    """Mesh and solve the duct in run_dir/case; return (RunRecord, samples)."""
    case_dir = run_dir / "case"
    ny, nz = write_case(scene, case_dir, np_ranks)
    dt, steps = step_plan(scene)
    record = RunRecord(method="foam", ranks=np_ranks, counts={"cells": ny * nz, "cells_y": ny, "cells_z": nz},
                       files={"case": "case"})
    say(f"foam: {ny} x {nz} cells, {steps} implicit steps of {dt:.3g} s, {np_ranks} rank(s), case {case_dir}")
    stages = [(["blockMesh"], "log.blockMesh", 1)]
    if np_ranks > 1:
        stages.append((["decomposePar", "-force"], "log.decomposePar", 1))
    stages.append((["pimpleFoam"], "log.pimpleFoam", np_ranks))
    if np_ranks > 1:
        stages.append((["reconstructPar", "-latestTime"], "log.reconstructPar", 1))
    stages.append((["postProcess", "-func", "writeCellCentres", "-latestTime"], "log.postProcess", 1))
    if "foam_vtk" in scene["outputs.write"]:
        stages.append((["foamToVTK", "-latestTime"], "log.foamToVTK", 1))
        record.files["foam_vtk"] = "case/VTK"
    start = time.perf_counter()
    try:
        for args, log_name, ranks in stages:
            t0 = time.perf_counter()
            rc = run_utility(args, case_dir, log_name, ranks)
            record.diagnostics[f"{args[0]}_wall_time_s"] = time.perf_counter() - t0
            if rc != 0:
                record.status = "failed"
                record.message = f"{args[0]} failed: {fatal_line(case_dir / log_name)}"
                break
            if args[0] == "pimpleFoam":
                residuals = [float(r) for r in RESIDUAL.findall((case_dir / log_name).read_text())]
                say(f"foam: {len(residuals)} steps, Ux initial residual {residuals[0]:.2e} -> {residuals[-1]:.2e}")
                record.diagnostics.update({"steps": len(residuals), "final_residual": residuals[-1],
                                           "steady": residuals[-1] <= scene["foam.residual"]})
                if not all(math.isfinite(r) for r in residuals):
                    record.status, record.message = "unstable", "NaN residual: divergence detected"
                    break
    except KeyboardInterrupt:
        record.status, record.message = "interrupted", "interrupted by the user; logs kept"
    record.wall_time_s = time.perf_counter() - start
    if record.status != "ok":
        return record, None
    if not record.diagnostics["steady"]:
        record.message = f"Ux residual {record.diagnostics['final_residual']:.2e} above foam.residual"
    latest = FoamCase(case_dir)[-1]
    centres = np.asarray(latest["C"].internal_field)
    velocity = np.asarray(latest["U"].internal_field)
    if not np.all(np.isfinite(velocity)):
        record.status, record.message = "unstable", "NaN in the velocity field"
        return record, None
    return record, {"points": centres[:, 1:3], "u": velocity[:, 0]}
