"""Shepard density re-initialisation of the SPH fluid, every N steps of an ordinary xcheck deck.

The stock SPH package integrates each particle's density by the continuity equation and nothing
pulls it back: errors accumulate (docs/lift.md: a held sphere's lift falls as the density spread
grows). Every `filter_every` steps each fluid particle's density (with shepard_all: each
particle's) is replaced by its Shepard kernel average over all neighbours within h (fluid, wall
and body particles alike):

    rho_i <- sum_j m_j W_ij / sum_j (m_j / rho_j) W_ij

which keeps a uniform density exactly and removes the particle-scale noise (Colagrossi & Landrini
2003). The wheel's LAMMPS has no PYTHON package, so a deck cannot call Python itself: a deck with
sph.density_filter = shepard declares `fix density_filter all external pf/callback N 1` (plain
`lmp` then stops with "callback function not set", never runs unfiltered), and this driver runs
the deck through the wheel's `lammps` module with the callback set:

    mpirun -np 2 env OMP_NUM_THREADS=1 python -m mpi4py -m sph_case.shepard in.lift.lmp [lmp options]

Each rank filters its own fluid particles with its ghosts (LAMMPS' ghosts reach the cutoff plus
the skin), so no communication is added; the ghosts' densities are half a step old.
"""
from __future__ import annotations

import re
import sys
import time
import traceback
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

FIX_ID = "density_filter"
FLUID_TYPE = 1


def lucy(q: np.ndarray) -> np.ndarray:
    """The Lucy kernel's shape (1 + 3q)(1 - q)^3 at q = r/h (its normalisation cancels here)."""
    return (1 + 3 * q) * (1 - q) ** 3


def shepard(x: np.ndarray, rho: np.ndarray, targets: np.ndarray, h: float) -> np.ndarray:
    """Shepard densities of the particles `targets` (indices into x) from all particles x with
    densities rho, equal masses, kernel cutoff h (the pairs include each target with itself)."""
    pairs = cKDTree(x[targets]).sparse_distance_matrix(cKDTree(x), h, output_type="coo_matrix")
    w = lucy(pairs.data / h)
    return np.bincount(pairs.row, w, len(targets)) / np.bincount(pairs.row, w / rho[pairs.col], len(targets))


def split_deck(text: str) -> tuple[str, str]:
    """The deck up to its first `run` (set-up: the callback is set after it) and the rest (the runs,
    whose `jump SELF` loops need a file)."""
    first = re.search(r"^run\s", text, re.M)
    if first is None:
        raise ValueError("deck has no run command")
    return text[:first.start()], text[first.start():]


class Filter:
    """The fix's callback: filter the rank's fluid (or all its particles) every call, once per step."""

    def __init__(self, lmp):
        self.lmp, self.calls, self.seconds, self.last_step = lmp, 0, 0.0, None
        self.h = float(lmp.extract_variable("h"))
        self.every_type = lmp.extract_variable("density_filter") == "shepard_all"

    def __call__(self, caller, step, nlocal, tag, x, f):
        if step == self.last_step:      # a run's set-up repeats the previous run's last step
            return
        try:
            start = time.perf_counter()
            nall = nlocal + self.lmp.extract_global("nghost")
            positions = self.lmp.numpy.extract_atom("x", nelem=nall, dim=3)
            rho = self.lmp.numpy.extract_atom("rho", nelem=nall)
            types = self.lmp.numpy.extract_atom("type", nelem=nall)
            targets = np.arange(nlocal) if self.every_type else np.flatnonzero(types[:nlocal] == FLUID_TYPE)
            rho[targets] = shepard(positions, rho, targets, self.h)
            self.last_step, self.calls = step, self.calls + 1
            self.seconds += time.perf_counter() - start
        except Exception:               # an exception cannot cross LAMMPS' C callback: abort all ranks
            traceback.print_exc()
            sys.stdout.flush()
            from mpi4py import MPI
            MPI.COMM_WORLD.Abort(1)


def main(argv: list[str]) -> int:
    from mpi4py import MPI          # first: LAMMPS then runs on MPI_COMM_WORLD
    from lammps import lammps
    deck = Path(argv[0])
    head, rest = split_deck(deck.read_text())
    rest_file = deck.with_name(deck.stem + ".runs.lmp")
    rest_file.write_text(rest)
    lmp = lammps(cmdargs=["-log", "log.lammps", "-nocite", *argv[1:]])
    lmp.commands_string(head)
    callback = Filter(lmp)
    lmp.set_fix_external_callback(FIX_ID, callback)
    start = time.perf_counter()
    lmp.file(str(rest_file))
    seconds = MPI.COMM_WORLD.allreduce(callback.seconds, op=MPI.MAX)
    elapsed = MPI.COMM_WORLD.allreduce(time.perf_counter() - start, op=MPI.MAX)
    lmp.command(f'print "XCHECK shepard calls {callback.calls} seconds {seconds:.3f} of {elapsed:.3f}"')
    lmp.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
