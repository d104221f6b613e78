"""Particle regularisation of the SPH fluid, every N steps of an ordinary xcheck deck: a density
re-initialisation (Shepard or kernel summation) and a Fickian particle shift, from Python through
`fix external`; and a remesh onto the starting lattice between runs.

The stock SPH package integrates each particle's density by the continuity equation and moves each
particle with its velocity; nothing pulls either back to order. Two corrections, each optional:

- sph.density_filter = shepard (shepard_walls, shepard_all): each fluid particle's density (each fluid
  and wall particle's; each particle's) is replaced by its Shepard kernel average over all neighbours
  within h (fluid, wall and body alike), rho_i <- sum_j m_j W_ij / sum_j (m_j / rho_j) W_ij, which keeps
  a uniform density exactly and removes the particle-scale noise (Colagrossi & Landrini 2003). The
  walls' densities left alone drift a long run's flow (docs/stability.md); the body's reset shrinks
  its effective size (`xcheck calibrate-bodies --density-filter`, docs/couette.md);
- sph.density_filter = summation: each fluid particle's density is set to its kernel sum over all
  neighbours, rho_i <- rho0 sum_j W_ij / sum_lattice W (the perfect lattice's sum, so a lattice keeps
  rho0 exactly). Unlike Shepard's average, which only smooths the densities the particles carry, it
  sees the arrangement: where particles have spread apart the density and the pressure drop, and the
  fluid closes the gap (the continuity equation alone never notices a gap it did not make);
- sph.particle_shift = fickian: each fluid particle is moved down the gradient of the particles'
  kernel concentration C_i = sum_j (m_j / rho_j) W_ij, dr_i = -D grad C_i (Lind et al. 2012), with
  D = sph.shift_coefficient x h^2 per call, each shift at most SHIFT_CAP lattice spacings, and within
  h of a wall only along it; only the part of h |grad C| above SHIFT_DEADBAND moves a particle (the
  planes of a sheared lattice, sliding past one another, have less, and shifted by it they pair up).
  Wall and body particles count in C, so the fluid next to them is evened out too; they never move.
  On a regular lattice grad C = 0. Fluid that passes a body is left depleted and layered next to its
  surface and, without the shift, brings that back round the periodic box (docs/lift.md).

Between runs, a third correction, the remesh (sph.remesh_every), is sph_case/remesh.py's: every
atom put back on the deck's starting lattice.

The wheel's LAMMPS has no PYTHON package, so a deck cannot call Python itself: a deck with either
correction declares `fix regularise all external pf/callback N 1` (plain `lmp` then stops with
"callback function not set", never runs uncorrected), and this driver runs the deck through the
wheel's `lammps` module with the callback set:

    mpirun -np 2 env OMP_NUM_THREADS=1 python -m mpi4py -m sph_case.regularise in.lift.lmp [lmp options]

The remesh instead runs between the deck's runs, on all particles gathered on every rank. Each rank
corrects its own fluid particles with its ghosts (LAMMPS' ghosts reach the cutoff plus
the skin), one pair search for both corrections, no communication added: the ghosts' densities and
positions are half a step old, and a moved particle's ghosts follow at the next step's exchange.
"""
from __future__ import annotations

import re
import sys
import time
import traceback
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix

from sph_case.kernels import BODY_TYPE, FLUID_TYPE, WALL_TYPE, kernel_sums, lattice_sum, pairs_within, shepard, summation
from sph_case.remesh import Remesher

FIX_ID = "regularise"
LUCY_GRADIENT = 315 / (4 * np.pi)   # 3-D Lucy kernel: grad_i W_ij = -LUCY_GRADIENT (1 - q)^2 / h^5 (x_i - x_j)
# a soft threshold: the shift moves a particle by the part of h |grad C| above this. Lattice planes sliding
# past one another in a curved shear have up to 0.0066 (their registry; a jitter of 0.01 dx gives 0.006 on
# average, 0.05 dx 0.03). Shifted by it, a sheared lattice pairs up and its Morris viscosity falls (a
# Kolmogorov flow's by 0.6% in 180 us and 4.8% in 480 us; a duct's flow speeds up by 1.3% in 244 us;
# docs/stability.md). The disorder a body leaves is larger and is evened out as before.
SHIFT_DEADBAND = 0.01
SHIFT_CAP = 0.1                     # the largest shift per call, in lattice spacings
# the particles whose densities a filter resets (the shift moves the fluid among them); other filters: the fluid
FILTERED_TYPES = {"shepard_walls": (FLUID_TYPE, WALL_TYPE), "shepard_all": (FLUID_TYPE, WALL_TYPE, BODY_TYPE)}


def shift(x: np.ndarray, rho: np.ndarray, targets: np.ndarray, h: float, mass: float, coefficient: float,
          cap: float, pairs: coo_matrix | None = None, walls: tuple = (),
          deadband: float = SHIFT_DEADBAND) -> np.ndarray:
    """The Fickian shifts [length] of the particles `targets`: -coefficient h^2 grad C, C the kernel sum of
    the neighbours' volumes mass / rho, each shift's length at most `cap`. `walls`: (axis, lo, hi) of the
    planes bounding the fluid; within h of one only the components along it are kept (shifted across
    it, the fluid left the walls: a duct's flow sped up by 0.8% in 232 us, 0.1% without, stability.md).
    Only the part of grad C above `deadband` / h moves a particle (a sheared lattice is not shifted).
    Next to a body the whole shift is kept: kept along its surface only, the held lift fell (docs/lift.md)."""
    pairs = pairs_within(x, targets, h) if pairs is None else pairs
    # grad C_i = -LUCY_GRADIENT / h^5 sum_j (1 - q_ij)^2 V_j (x_i - x_j) = -LUCY_GRADIENT / h^5 (x_i S_i - M_i),
    # S_i = sum_j (1 - q_ij)^2 V_j and M_i = sum_j (1 - q_ij)^2 V_j x_j: one sparse product, no per-pair x_i - x_j
    volume = mass / rho
    sums = kernel_sums(pairs, (1 - pairs.data / h) ** 2, np.column_stack([volume, volume[:, None] * x]))
    gradient = LUCY_GRADIENT / h**5 * (x[targets] * sums[:, :1] - sums[:, 1:])
    size = np.linalg.norm(gradient, axis=1)
    kept = np.maximum(size - deadband / h, 0.0) / np.maximum(size, 1e-300)
    moves = coefficient * h**2 * gradient * kept[:, None]
    for axis, lo, hi in walls:
        moves[(x[targets, axis] - lo < h) | (hi - x[targets, axis] < h), axis] = 0.0
    length = np.linalg.norm(moves, axis=1)
    return moves * np.minimum(1.0, cap / np.maximum(length, 1e-300))[:, None]


def split_deck(text: str) -> tuple[str, str]:
    """The deck up to its first `run` (set-up: the callback is set after it) and the rest (the runs).
    Each part is run as a file, so `jump SELF label` works within it, never across."""
    first = re.search(r"^run\s", text, re.M)
    if first is None:
        raise ValueError("deck has no run command")
    head, rest = text[:first.start()], text[first.start():]
    for part in (head, rest):
        labels = set(re.findall(r"^label\s+(\S+)", part, re.M))
        for target in re.findall(r"jump\s+SELF\s+(\w+)", part):
            if target not in labels:
                raise ValueError(f"jump SELF {target} crosses the deck's first run (the callback is set there)")
    return head, rest


class Regulariser:
    """The fix's callback: the deck's corrections on the rank's particles every call, once per step."""

    def __init__(self, lmp):
        self.lmp, self.calls, self.seconds, self.last_step = lmp, 0, 0.0, None
        number = lambda name: float(lmp.extract_variable(name))
        self.h, self.mass = number("h"), number("particle_mass")
        self.density = lmp.extract_variable("density_filter")
        self.shift = lmp.extract_variable("particle_shift") == "fickian"
        self.coefficient = number("shift_coefficient")
        spacings = [number("ax"), number("ay"), number("az")]
        self.cap = SHIFT_CAP * min(spacings)
        self.rho0, self.reference = number("rho0"), lattice_sum(spacings, self.h)
        self.walls = []                 # the planes bounding the fluid, for the shift (a deck without walls has none)
        if self.shift:
            self.walls.append((2, number("fluid_zlo"), number("fluid_zhi")))
            if lmp.extract_variable("y_boundary") == "f":
                self.walls.append((1, number("fluid_ylo"), number("fluid_yhi")))

    def __call__(self, caller, step, nlocal, tag, x, f):
        # a run's set-up repeats the previous run's last step; a deck that only remeshes has nothing to do here
        if step == self.last_step or (self.density == "none" and not self.shift):
            return
        try:
            start = time.perf_counter()
            nall = nlocal + self.lmp.extract_global("nghost")
            positions = self.lmp.numpy.extract_atom("x", nelem=nall, dim=3)
            rho = self.lmp.numpy.extract_atom("rho", nelem=nall)
            types = self.lmp.numpy.extract_atom("type", nelem=nall)
            targets = np.flatnonzero(np.isin(types[:nlocal], FILTERED_TYPES.get(self.density, (FLUID_TYPE,))))
            pairs = pairs_within(positions, targets, self.h)
            if self.shift:      # from the densities before the filter: the volumes the pair forces saw
                moves = shift(positions, rho, targets, self.h, self.mass, self.coefficient, self.cap, pairs, self.walls)
            if self.density == "summation":
                rho[targets] = summation(positions, targets, self.h, self.rho0, self.reference, pairs)
            elif self.density != "none":
                rho[targets] = shepard(positions, rho, targets, self.h, pairs)
            if self.shift:
                moving = types[targets] == FLUID_TYPE
                positions[targets[moving]] += moves[moving]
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
    setup_file, runs_file = deck.with_name(deck.stem + ".setup.lmp"), deck.with_name(deck.stem + ".runs.lmp")
    setup_file.write_text(head)
    runs_file.write_text(rest)
    lmp = lammps(cmdargs=["-log", "log.lammps", "-nocite", *argv[1:]])
    lmp.file(str(setup_file))
    callback = Regulariser(lmp)
    lmp.set_fix_external_callback(FIX_ID, callback)
    remesh_chunks = int(lmp.extract_variable("remesh_chunks"))
    remesher = None
    if remesh_chunks > 0:
        body_fix = re.search(r"^fix\s+body\s+body\s+rigid/meso\b.*$", head, re.M)
        resuming = re.search(r"^variable\s+resuming\s+index\s+1\s*$", head, re.M) is not None
        remesher = Remesher(lmp, remesh_chunks, body_fix[0] if body_fix else None, resuming)
    start = time.perf_counter()
    if remesher is None:
        lmp.file(str(runs_file))
    else:
        remesher.run(runs_file)
    seconds = callback.seconds + (remesher.seconds if remesher else 0.0)
    seconds = MPI.COMM_WORLD.allreduce(seconds, op=MPI.MAX)
    elapsed = MPI.COMM_WORLD.allreduce(time.perf_counter() - start, op=MPI.MAX)
    lmp.command(f'print "XCHECK regularise calls {callback.calls} seconds {seconds:.3f} of {elapsed:.3f}"')
    lmp.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
