"""Particle regularisation of the SPH fluid, every N steps of an ordinary xcheck deck: a density
re-initialisation (Shepard or kernel summation) and a Fickian particle shift, from Python through
`fix external`; and a remesh onto the starting lattice between runs.

The stock SPH package integrates each particle's density by the continuity equation and moves each
particle with its velocity; nothing pulls either back to order. Two corrections, each optional:

- sph.density_filter = shepard (shepard_all): each fluid particle's density (each particle's) is
  replaced by its Shepard kernel average over all neighbours within h (fluid, wall and body alike),
  rho_i <- sum_j m_j W_ij / sum_j (m_j / rho_j) W_ij, which keeps a uniform density exactly and
  removes the particle-scale noise (Colagrossi & Landrini 2003);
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

Between runs, a third correction for a duct (its deck, no body: every atom back on its own site) and
for a sphere, held (a lift deck) or free (a migration deck):

- sph.remesh_every: every this many of the deck's stop-check chunks the particles are put back on
  the deck's starting places, all of them (the walls too) moved along x by less than a spacing so
  that the sphere has the offset from them that it started with, the body the sites
  inside the sphere about its current centre (a held sphere's own sites again; a free one's change
  as it crosses the section, and its groups and rigid fix are re-made from the deck's `fix body`),
  with its rigid motion, and the fluid the other sites, with velocities the quadratic
  moving-least-squares fit of the old fluid's (exact on a parabolic profile, which a Shepard average
  smooths by about 1% of the flow rate here), and densities the fit of what each old density carries
  beyond its kernel-summation density, on the new site's kernel sum (with a density filter, beyond
  and on the fluid's mean kernel sum); a sheared lattice sums 4-5e-4 less than the lattice, and
  refitted as they were, the densities ratcheted down by that at each remesh and the flow slowed
  with the Morris viscosity's 1 / (rho_i rho_j). The rigid fix sets the body up again from its
  particles at the next run. Put back on the lattice with the flow it had, a held sphere whose lift
  had fallen from about 1.7 to 0.0-0.8 has its first lift again (docs/lift.md): what SPH carries
  round the box and what lowers the lift is the particles' arrangement, not the flow they carry.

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

import ctypes
import re
import sys
import time
import traceback
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.spatial import cKDTree

FIX_ID = "regularise"
FLUID_TYPE, WALL_TYPE, BODY_TYPE = 1, 2, 3
IMAGE_MAX, IMAGE_BITS = 512, 10     # LAMMPS' packing of a 32-bit image flag (lmptype.h, not LAMMPS_BIGBIG)
IMAGE_MASK = (1 << IMAGE_BITS) - 1
LUCY_GRADIENT = 315 / (4 * np.pi)   # 3-D Lucy kernel: grad_i W_ij = -LUCY_GRADIENT (1 - q)^2 / h^5 (x_i - x_j)
# a soft threshold: the shift moves a particle by the part of h |grad C| above this. Lattice planes sliding
# past one another in a curved shear have up to 0.0066 (their registry; a jitter of 0.01 dx gives 0.006 on
# average, 0.05 dx 0.03). Shifted by it, a sheared lattice pairs up and its Morris viscosity falls (a
# Kolmogorov flow's by 0.6% in 180 us and 4.8% in 480 us; a duct's flow speeds up by 1.3% in 244 us;
# docs/stability.md). The disorder a body leaves is larger and is evened out as before.
SHIFT_DEADBAND = 0.01
SHIFT_CAP = 0.1                     # the largest shift per call, in lattice spacings


def lucy(q: np.ndarray) -> np.ndarray:
    """The Lucy kernel's shape (1 + 3q)(1 - q)^3 at q = r/h."""
    gap = 1 - q
    return (1 + 3 * q) * (gap * gap * gap)      # twice as quick as ** 3 on the driver's million pairs


def kd_tree(points: np.ndarray) -> cKDTree:
    return cKDTree(points, balanced_tree=False, compact_nodes=False)     # 2.6x quicker to build here (measured)


def pairs_within(x: np.ndarray, targets: np.ndarray, h: float) -> coo_matrix:
    """Each target's neighbours within h among all of x, itself included (row: index into targets,
    col: index into x, data: distance, stored even where it is zero)."""
    found = kd_tree(x[targets]).sparse_distance_matrix(kd_tree(x), h, output_type="ndarray")
    return coo_matrix((found["v"], (found["i"], found["j"])), shape=(len(targets), len(x)))


def kernel_sums(pairs: coo_matrix, weights: np.ndarray, values: np.ndarray) -> np.ndarray:
    """sum_j weight_ij values_j for each target i, the weights given per stored pair."""
    return coo_matrix((weights, (pairs.row, pairs.col)), shape=pairs.shape) @ values


def shepard(x: np.ndarray, rho: np.ndarray, targets: np.ndarray, h: float, pairs: coo_matrix | None = None) -> np.ndarray:
    """Shepard densities of the particles `targets` (indices into x) from all particles x with
    densities rho, equal masses, kernel cutoff h."""
    pairs = pairs_within(x, targets, h) if pairs is None else pairs
    sums = kernel_sums(pairs, lucy(pairs.data / h), np.stack([np.ones(len(x)), 1 / rho], axis=1))
    return sums[:, 0] / sums[:, 1]


def lattice_sum(spacings, h: float) -> float:
    """The Lucy kernel shape summed over a lattice of these spacings about one of its sites, itself included."""
    axes = [np.arange(-np.floor(h / d), np.floor(h / d) + 1) * d for d in spacings]
    r = np.linalg.norm(np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1), axis=-1)
    return float(lucy(r[r < h] / h).sum())


def summation(x: np.ndarray, targets: np.ndarray, h: float, rho0: float, reference: float,
              pairs: coo_matrix | None = None) -> np.ndarray:
    """Kernel-summation densities of the particles `targets` from all particles x (equal masses):
    rho0 x their kernel sum over `reference`, the perfect lattice's (lattice_sum)."""
    pairs = pairs_within(x, targets, h) if pairs is None else pairs
    return rho0 * kernel_sums(pairs, lucy(pairs.data / h), np.ones(len(x))) / reference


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


def quadratic_fit(sources: np.ndarray, values: np.ndarray, targets: np.ndarray, h: float) -> np.ndarray:
    """Moving-least-squares values (n_targets, k) at the points `targets` from particles at `sources`
    carrying `values` (n_sources, k): at each target the quadratic that fits its neighbours within h
    best in Lucy-weighted least squares, taken at the target. Exact on any quadratic field."""
    found = kd_tree(targets).sparse_distance_matrix(kd_tree(sources), h, output_type="ndarray")
    rows, cols = found["i"], found["j"]
    d = (sources[cols] - targets[rows]) / h
    w = lucy(found["v"] / h)
    basis = np.column_stack([np.ones(len(d)), d, d**2, d[:, 0] * d[:, 1], d[:, 1] * d[:, 2], d[:, 0] * d[:, 2]])
    n, m = len(targets), basis.shape[1]
    normal = np.empty((n, m, m))
    for a in range(m):
        for b in range(a, m):
            normal[:, a, b] = normal[:, b, a] = np.bincount(rows, w * basis[:, a] * basis[:, b], n)
    right = np.stack([np.stack([np.bincount(rows, w * basis[:, a] * values[cols, k], n) for k in range(values.shape[1])], -1)
                      for a in range(m)], 1)
    return np.linalg.solve(normal, right)[:, 0, :]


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
        self.walls = [(2, number("fluid_zlo"), number("fluid_zhi"))]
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
            fluid = np.flatnonzero(types[:nlocal] == FLUID_TYPE)
            targets = np.arange(nlocal) if self.density == "shepard_all" else fluid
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


def remade_lattice(sites: np.ndarray, centre: np.ndarray, shape_centre: np.ndarray, radius: float,
                   box_x: float, ax: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The deck's starting places of its atoms, `sites` (the body made about a sphere of this radius at
    `shape_centre`; the walls, which the sphere never reaches, included), re-made about the sphere
    at `centre` (its x unwrapped, any number of periodic lengths on): all moved along x by less than
    a spacing, so that the sphere has the offset from them that it started with, and the body the
    sites inside the sphere there (across y and z the body moves over the lattice: its sites change
    as it does). Returns the moved sites in the box, which are the body's, and each site's x image
    about the sphere's (the body in one piece)."""
    shift = centre[0] - shape_centre[0]
    translation = shift - ax * np.round(shift / ax)
    moved = sites.copy()
    moved[:, 0] = (moved[:, 0] + translation) % box_x
    relative = moved - centre
    relative[:, 0] = (relative[:, 0] + box_x / 2) % box_x - box_x / 2
    inside = np.einsum("ij,ij->i", relative, relative) < radius**2
    image = np.floor((centre[0] + relative[:, 0]) / box_x).astype(np.int64)
    return moved, inside, image


def chunk_passes(done: int, chunks: int, total: int) -> tuple[bool, list[tuple[int, int]]]:
    """The deck's chunk loop from chunk `done` + 1 to `total` in passes of `chunks`, a remesh after each,
    counted from the run's start: a resumed run remeshes where the unbroken run did. A checkpoint on a
    remesh point was written before that remesh, so the resumed run makes it first. Returns whether
    to remesh first and the passes' (first, last) chunks."""
    ends = list(range((done // chunks + 1) * chunks, total, chunks)) + [total] if done < total else []
    starts = [done + 1] + [end + 1 for end in ends[:-1]]
    return 0 < done < total and done % chunks == 0, list(zip(starts, ends))


class Remesher:
    """sph.remesh_every: the deck's chunk loop run `chunks` chunks at a time, the particles put back on
    the deck's starting lattice in between (module docstring). The deck is periodic along x and holds
    one rigid sphere, held or free, fix `body` (re-made from the deck's own `fix body` command,
    `body_fix`, where the body's sites change), or none (a duct: `body_fix` None, every atom back on
    its own site). The starting lattice is kept in the run folder, for a resumed run."""

    SITES = Path("remesh_sites.npz")

    def __init__(self, lmp, chunks: int, body_fix: str | None, resuming: bool):
        from mpi4py import MPI          # loaded by main() already: only the driver remeshes
        self.lmp, self.chunks, self.body_fix, self.seconds, self.world = lmp, chunks, body_fix, 0.0, MPI.COMM_WORLD
        self.n = lmp.get_natoms()
        number = lambda name: float(lmp.extract_variable(name))
        self.h, self.box_x, self.ax = number("h"), number("box_x"), number("ax")
        self.radius = number("body_a") if body_fix is not None else 0.0
        self.rho0, self.reference = number("rho0"), lattice_sum([number("ax"), number("ay"), number("az")], self.h)
        self.filtered = lmp.extract_variable("density_filter") != "none"
        x, _, _, types, _ = self.gather()
        if body_fix is None and np.any(types == BODY_TYPE):
            raise ValueError("the deck has body atoms but no `fix body body rigid/meso` line to re-make it from")
        self.mobile = np.flatnonzero(types != WALL_TYPE)       # the fluid and the body: never the walls
        self.walls = np.flatnonzero(types == WALL_TYPE)
        if resuming:
            kept = np.load(self.SITES)
            self.sites, self.shape_centre, self.lattice_offset = (kept[k] for k in ("lattice", "shape_centre", "lattice_offset"))
        else:
            # every atom's starting place: the walls move along x with the lattice, so that the fluid next to
            # them sits as it started (uniform along x and at rest, they are otherwise the same walls)
            self.sites, self.shape_centre, self.lattice_offset = x, np.zeros(3), np.zeros(3)
            if body_fix is not None:
                self.shape_centre = np.array([number(f"body_{k}") for k in "xyz"])
                # the body's centre of mass sits off the sphere's centre by the lattice's asymmetry about it
                self.lattice_offset = self.shape_centre - x[types == BODY_TYPE].mean(axis=0)
            if self.world.rank == 0:
                np.savez(self.SITES, lattice=self.sites, shape_centre=self.shape_centre, lattice_offset=self.lattice_offset)
            self.world.Barrier()

    def gather(self):
        get = lambda name, kind, k: np.ctypeslib.as_array(self.lmp.gather_atoms(name, kind, k)).copy()
        return (get("x", 1, 3).reshape(self.n, 3), get("v", 1, 3).reshape(self.n, 3), get("rho", 1, 1),
                get("type", 0, 1), get("image", 0, 1))

    def scatter(self, name: str, values: np.ndarray) -> None:
        if values.dtype.kind == "i":
            data = np.ascontiguousarray(values, dtype=np.int32)
            self.lmp.scatter_atoms(name, 0, 1, data.ctypes.data_as(ctypes.POINTER(ctypes.c_int)))
            return
        data = np.ascontiguousarray(values, dtype=np.float64)
        self.lmp.scatter_atoms(name, 1, 1 if data.ndim == 1 else 3, data.ravel().ctypes.data_as(ctypes.POINTER(ctypes.c_double)))

    def run(self, runs_file: Path) -> None:
        total, every = int(self.lmp.extract_variable("max_chunks")), int(self.lmp.extract_variable("check_every"))
        # a duct's deck has no stop file, it ends when steady (`finished`); a body deck on its stop file
        has = lambda name: self.lmp.has_id("variable", name)
        stop = Path(self.lmp.extract_variable("stop_file")) if has("stop_file") else None
        remesh_first, passes = chunk_passes(int(self.lmp.extract_global("ntimestep")) // every, self.chunks, total)
        if remesh_first:
            self.remesh()
        for first, last in passes:
            for name, value in (("first_chunk", first), ("max_chunks", last)):
                self.lmp.command(f"variable {name} delete")
                self.lmp.command(f"variable {name} index {value}")
            self.lmp.file(str(runs_file))
            if last >= total or (has("finished") and self.lmp.extract_variable("finished") == "yes"):
                return
            # one rank's answer for all: the stop file may appear between two ranks' looks
            if stop is not None and self.world.bcast(stop.exists(), root=0):
                return
            self.remesh()

    def kernel_density(self, x: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """The kernel-summation densities (summation) of the atoms `targets` among all atoms at x, periodic along x."""
        ends = np.flatnonzero((x[:, 0] < self.h) | (x[:, 0] > self.box_x - self.h))
        images = x[ends] + np.outer(np.where(x[ends, 0] < self.h, self.box_x, -self.box_x), [1.0, 0.0, 0.0])
        return summation(np.vstack([x, images]), targets, self.h, self.rho0, self.reference)

    def body_sites(self, centre: np.ndarray, tries: int = 6):
        """remade_lattice about the sphere whose sites' centre of mass comes nearest `centre` (unwrapped):
        each site gained or lost moves it by about 7 nm here, so the sphere's centre is corrected by the
        miss a few times and the best kept (a jump of 32 nm median, 75 nm at most across random places,
        becomes 8 nm median, 53 nm at most). Returns the sites, which are the body's, their x images and
        the body's new centre of mass."""
        best, shape = None, centre + self.lattice_offset
        for _ in range(tries):
            sites, inside, image = remade_lattice(self.sites, shape, self.shape_centre, self.radius, self.box_x, self.ax)
            com = (sites[inside] + np.outer(image[inside], [self.box_x, 0, 0])).mean(axis=0)
            if best is None or np.linalg.norm(com - centre) < np.linalg.norm(best[3] - centre):
                best = sites, inside, image, com
            shape = shape - (com - centre)
        return best

    def remesh(self) -> None:
        start = time.perf_counter()
        x, v, rho, types, image = self.gather()
        body = self.mobile[types[self.mobile] == BODY_TYPE]
        fluid = self.mobile[types[self.mobile] == FLUID_TYPE]
        if self.body_fix is None:           # a duct: every atom back on its own site
            sites, inside, site_image = self.sites, np.zeros(self.n, bool), np.zeros(self.n, np.int64)
            centre = new_centre = np.zeros(3)
        else:
            # the body unwrapped along x by its particles' image flags (kept by the rigid fix), and its rigid motion
            unwrapped = x[body] + np.outer((image[body] & IMAGE_MASK) - IMAGE_MAX, [self.box_x, 0, 0])
            centre = unwrapped.mean(axis=0)
            r = unwrapped - centre
            u = v[body].mean(axis=0)
            omega = np.linalg.solve(np.sum(r**2) * np.eye(3) - r.T @ r, np.cross(r, v[body] - u).sum(axis=0))
            sites, inside, site_image, new_centre = self.body_sites(centre)
        new_x = x.copy()
        new_x[self.walls] = sites[self.walls]
        sites, inside, site_image = sites[self.mobile], inside[self.mobile], site_image[self.mobile]
        # the atoms onto the sites: the body's first (each back on its own site while the body's sites stay), then the fluid's
        order = np.concatenate([body, fluid])
        n_body = int(inside.sum())
        new_body, new_fluid = order[:n_body], order[n_body:]
        new_v, new_rho, new_types = v.copy(), rho.copy(), types.copy()
        new_x[new_body], new_x[new_fluid] = sites[inside], sites[~inside]
        new_types[new_body], new_types[new_fluid] = BODY_TYPE, FLUID_TYPE
        body_image = site_image[inside]
        if n_body:
            new_v[new_body] = u + np.cross(omega, sites[inside] + np.outer(body_image, [self.box_x, 0, 0]) - new_centre)
            new_rho[new_body[types[new_body] != BODY_TYPE]] = rho[body].mean()    # fluid become body: the body's density
        # the density fitted is what the continuity equation carries beyond the particles' kernel sum: it changes
        # with the sum as they move, and a lattice sums more than a sheared one (by 4-5e-4 here). Refitted as it is,
        # the density would drop by that after each remesh, as the lattice shears again, and the Morris viscosity,
        # which goes as 1 / (rho_i rho_j), would slow the flow with it (docs/stability.md). Unfiltered, each
        # particle's excess is what continuity keeps; a density filter smooths the density but not the kernel sum,
        # so there the excess would carry the disordered fluid's sums next to a body (new densities of 0.92-1.13):
        # only the fluid's mean sum is taken out and put back
        old_sum, excess = self.kernel_density(x, fluid), rho.copy()
        excess[fluid] -= old_sum.mean() if self.filtered else old_sum
        ends = [(fluid[x[fluid, 0] < self.h], self.box_x), (fluid[x[fluid, 0] > self.box_x - self.h], -self.box_x)]
        sources = np.vstack([x[fluid]] + [x[i] + [shift, 0, 0] for i, shift in ends])
        carried = np.column_stack([v, excess])
        carried = np.vstack([carried[fluid]] + [carried[i] for i, _ in ends])
        fitted = quadratic_fit(sources, carried, sites[~inside], self.h)
        new_v[new_fluid] = fitted[:, :3]
        new_sum = self.kernel_density(new_x, new_fluid)
        new_rho[new_fluid] = fitted[:, 3] + (new_sum.mean() if self.filtered else new_sum)
        # image flags packed: the body in one piece about its unwrapped centre, the rest in the box (`set ... image`
        # segfaults here after a run)
        new_image = np.full(self.n, (IMAGE_MAX << 2 * IMAGE_BITS) | (IMAGE_MAX << IMAGE_BITS) | IMAGE_MAX, dtype=np.int64)
        new_image[new_body] += (body_image + IMAGE_MAX) % (1 << IMAGE_BITS) - IMAGE_MAX    # wrapped as LAMMPS wraps it
        self.scatter("x", new_x)
        self.scatter("v", new_v)
        self.scatter("vest", new_v)     # the pair style's viscous term reads vest, else the old particles' at set-up
        self.scatter("rho", new_rho)
        self.scatter("image", new_image)
        # every atom to the rank that owns its new place (an exchange at the next run moves atoms by one rank only)
        self.lmp.command("displace_atoms all move 0 0 0 units box")
        if not np.array_equal(new_types, types):       # the body's sites changed: its groups and rigid fix re-made
            self.scatter("type", new_types)
            for command in ("unfix body", "group body clear", f"group body type {BODY_TYPE}", "group fluid clear",
                            f"group fluid type {FLUID_TYPE}", self.body_fix):
                self.lmp.command(command)
        self.seconds += time.perf_counter() - start
        self.lmp.command(f'print "XCHECK remeshed fluid_vx {v[fluid, 0].mean():.8g} {new_v[new_fluid, 0].mean():.8g} '
                         f'seconds {time.perf_counter() - start:.3f} body_atoms {n_body} '
                         f'centre_jump {np.linalg.norm(new_centre - centre):.6g}"')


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
