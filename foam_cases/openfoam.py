"""Running Debian's OpenFOAM v1912 from xcheck: environment, one stage, fatal lines, checkMesh.

Debian's OpenFOAM needs WM_PROJECT_DIR set (its etc/bashrc is broken) and OpenMPI's root
permission variables; `foam_env()` supplies both, so nothing is set up by hand. Every utility
and solver goes through the one process runner (core.process) with its log in the case.
Templates are cloned with foamlib; foamlib's own runner is not used, since it neither sets this
environment nor lets a watcher read the log while a solver runs.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

from foamlib import FoamCase, FoamFile

from core import process
from core.record import Failed

FOAM_MPIRUN = "/usr/bin/mpirun"  # OpenMPI, which Debian's OpenFOAM is built against


def foam_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("WM_PROJECT_DIR", "/usr/share/openfoam")
    env.update(OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1")
    return env


def command(args: list[str], case_dir: Path, np_ranks: int = 1) -> list[str]:
    parallel = [FOAM_MPIRUN, "-np", str(np_ranks)] + args + ["-parallel"] if np_ranks > 1 else list(args)
    return parallel + ["-case", str(Path(case_dir).resolve())]


def fatal_line(text: str) -> str:
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    for i, line in enumerate(lines):
        if "FOAM FATAL" in line:
            return " ".join(lines[i:i + 3])
    return lines[-1] if lines else "no output"


def stage(args: list[str], case_dir: Path, log: str | None = None, np_ranks: int = 1, watch=None) -> None:
    """One utility or solver in case_dir, output to case_dir/log (default log.<utility>); a non-zero
    exit raises Failed with its fatal line."""
    log = log or f"log.{args[0]}"
    if process.run(command(args, case_dir, np_ranks), case_dir, log, env=foam_env(), watch=watch) != 0:
        raise Failed(f"{args[0]} failed: {fatal_line((Path(case_dir) / log).read_text(errors='replace'))}")


def clone(template: Path, case_dir: Path) -> FoamCase:
    """A copy of a template case (foamlib)."""
    return FoamCase(template).copy(case_dir)


def decompose(case_dir: Path, np_ranks: int, split: list[int]) -> None:
    """decomposeParDict: `simple` over np_ranks subdomains split as given (e.g. [1, n, 1])."""
    dictionary = FoamFile(Path(case_dir) / "system/decomposeParDict")
    dictionary["numberOfSubdomains"] = np_ranks
    dictionary["coeffs", "n"] = split


def mesh_figures(text: str) -> dict:
    """checkMesh's cell count, worst non-orthogonality and skewness, and its verdicts: `mesh_ok`
    (all checks passed) and `geometry_ok` (no geometry check failed; an overset mesh of two
    unconnected regions fails a topology check by design)."""
    def number(pattern):
        m = re.search(pattern, text)
        return float(m[1]) if m else float("nan")

    geometry = text.split("Checking geometry")[-1] if "Checking geometry" in text else ""
    return {"cells": int(number(r"cells:\s+(\d+)")), "max_non_orthogonality": number(r"Max: ([\d.]+) average"),
            "max_skewness": number(r"Max skewness = ([\d.eE+-]+)"), "mesh_ok": "Mesh OK." in text,
            "geometry_ok": bool(geometry) and "Failed" not in geometry}
