"""The remesh (sph.remesh_every), between the deck's runs: this module's driver runs a remeshed deck
through the wheel's `lammps` module (its LAMMPS has no PYTHON package, so a deck cannot call Python
itself), the deck's runs a part at a time, the remesh on all particles gathered on every rank between:

    mpirun -np 2 env OMP_NUM_THREADS=1 python -m mpi4py -m sph_case.remesh in.lift.lmp [lmp options]

Between runs, for a duct (its deck, no body: every atom back on its own site) and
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
"""
from __future__ import annotations

import ctypes
import re
import sys
import time
from pathlib import Path

import numpy as np

from sph_case.kernels import BODY_TYPE, FLUID_TYPE, WALL_TYPE, lattice_sum, quadratic_fit, summation

IMAGE_MAX, IMAGE_BITS = 512, 10     # LAMMPS' packing of a 32-bit image flag (lmptype.h, not LAMMPS_BIGBIG)
IMAGE_MASK = (1 << IMAGE_BITS) - 1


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


def nearest_body_sites(sites: np.ndarray, centre: np.ndarray, miss: np.ndarray, shape_centre: np.ndarray,
                       lattice_offset: np.ndarray, radius: float, box_x: float, ax: float, reach: int = 80):
    """remade_lattice about the sphere whose sites' centre of mass comes nearest the body's, `centre`
    (unwrapped), less what the earlier remeshes' centres have missed, `miss` (the Remesher's
    docstring). Along x the lattice follows the sphere, so that any miss there is taken out exactly;
    across the flow the sites stay and the centres of mass the site sets can have lie 10-26 nm apart
    here: the sphere's centre is scanned over a grid of (2 reach + 1)^2 points within a spacing of
    `centre` + `lattice_offset` (6 nm apart here) and the set nearest among them kept: across 200
    random places a miss of 5 nm median, 22 nm at most, in 0.05 s (corrected by the miss six times
    instead, 8 nm median but up to 63 nm). Returns the sites, which are the body's, their x images
    and the body's new centre of mass, and the miss carried on."""
    centre = centre - miss
    shape = centre + lattice_offset
    moved, _, image = remade_lattice(sites, shape, shape_centre, radius, box_x, ax)
    unwrapped = moved + np.outer(image, [box_x, 0.0, 0.0])
    near = np.flatnonzero(np.linalg.norm(unwrapped - shape, axis=1) < radius + 2 * ax)
    steps = np.linspace(-ax, ax, 2 * reach + 1)
    relative, position = unwrapped[near] - shape, unwrapped[near]
    room = radius**2 - relative[:, 0] ** 2 - (relative[None, :, 2] - steps[:, None]) ** 2      # per z step, per site
    best = (np.inf, 0.0, 0.0, 0.0)
    for dy in steps:        # a row of z steps at a time: the whole grid at once would hold 10^7 numbers here
        inside = (relative[:, 1] - dy) ** 2 < room
        count = inside.sum(axis=1)
        com = inside @ position / np.maximum(count, 1)[:, None]
        off = np.where(count > 0, np.hypot(com[:, 1] - centre[1], com[:, 2] - centre[2]), np.inf)
        k = int(np.argmin(off))
        if off[k] < best[0]:
            best = (off[k], centre[0] - com[k, 0], dy, steps[k])
    if not np.isfinite(best[0]):
        raise ValueError(f"no lattice site lies inside the sphere (radius {radius:g}) near {centre.tolist()}")
    shape = shape + best[1:]
    moved, inside, image = remade_lattice(sites, shape, shape_centre, radius, box_x, ax)
    com = (moved[inside] + np.outer(image[inside], [box_x, 0.0, 0.0])).mean(axis=0)
    return moved, inside, image, com, com - centre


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
    its own site). The starting lattice is kept in the run folder, for a resumed run.

    The site sets the body can be re-made on have centres of mass about 10-26 nm apart across the
    flow (nearest_body_sites). Re-made on the set nearest its centre each time, a body moving less
    than half that between two remeshes would be put back on the same sites every time, held where
    it was. So the miss is carried on: each remesh aims at the centre less what the remade centres
    have missed so far, which keeps that sum within the sets' spacing and the body on its path."""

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
        # what the body's remade centres of mass have missed, in all: aimed at next time (the Remesher's docstring)
        self.miss = np.zeros(3)
        if resuming:
            kept = np.load(self.SITES)
            self.sites, self.shape_centre, self.lattice_offset = (kept[k] for k in ("lattice", "shape_centre", "lattice_offset"))
            self.miss = kept["miss"] if "miss" in kept else self.miss
        else:
            # every atom's starting place: the walls move along x with the lattice, so that the fluid next to
            # them sits as it started (uniform along x and at rest, they are otherwise the same walls)
            self.sites, self.shape_centre, self.lattice_offset = x, np.zeros(3), np.zeros(3)
            if body_fix is not None:
                self.shape_centre = np.array([number(f"body_{k}") for k in "xyz"])
                # the body's centre of mass sits off the sphere's centre by the lattice's asymmetry about it
                self.lattice_offset = self.shape_centre - x[types == BODY_TYPE].mean(axis=0)
            self.keep()

    def keep(self) -> None:
        """The starting lattice and the miss, for a resumed run (one the last remesh wrote: a run resumed from an
        older checkpoint aims at a miss a little later than its own, within the site sets' spacing)."""
        if self.world.rank == 0:
            np.savez(self.SITES, lattice=self.sites, shape_centre=self.shape_centre, lattice_offset=self.lattice_offset,
                     miss=self.miss)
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
            sites, inside, site_image, new_centre, self.miss = nearest_body_sites(
                self.sites, centre, self.miss, self.shape_centre, self.lattice_offset, self.radius, self.box_x, self.ax)
            self.keep()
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
            commands = ["unfix body", "group body clear", f"group body type {BODY_TYPE}", "group fluid clear",
                        f"group fluid type {FLUID_TYPE}", self.body_fix]
            if self.lmp.has_id("group", "filtered"):     # the density filter's particles, chosen by type
                commands += ["group filtered clear", f"group filtered type {self.lmp.extract_variable('filtered_types')}"]
            for command in commands:
                self.lmp.command(command)
        self.seconds += time.perf_counter() - start
        self.lmp.command(f'print "XCHECK remeshed fluid_vx {v[fluid, 0].mean():.8g} {new_v[new_fluid, 0].mean():.8g} '
                         f'seconds {time.perf_counter() - start:.3f} body_atoms {n_body} '
                         f'centre_jump {np.linalg.norm(new_centre - centre):.6g}"')


def split_deck(text: str) -> tuple[str, str]:
    """The deck up to its first `run` (set-up) and the rest (the runs, run a part at a time).
    Each part is run as a file, so `jump SELF label` works within it, never across."""
    first = re.search(r"^run\s", text, re.M)
    if first is None:
        raise ValueError("deck has no run command")
    head, rest = text[:first.start()], text[first.start():]
    for part in (head, rest):
        labels = set(re.findall(r"^label\s+(\S+)", part, re.M))
        for target in re.findall(r"jump\s+SELF\s+(\w+)", part):
            if target not in labels:
                raise ValueError(f"jump SELF {target} crosses the deck's first run (the remesh driver splits it there)")
    return head, rest


def main(argv: list[str]) -> int:
    from mpi4py import MPI  # noqa: F401  first: LAMMPS then runs on MPI_COMM_WORLD
    from lammps import lammps
    deck = Path(argv[0])
    head, rest = split_deck(deck.read_text())
    setup_file, runs_file = deck.with_name(deck.stem + ".setup.lmp"), deck.with_name(deck.stem + ".runs.lmp")
    setup_file.write_text(head)
    runs_file.write_text(rest)
    lmp = lammps(cmdargs=["-log", "log.lammps", "-nocite", *argv[1:]])
    lmp.file(str(setup_file))
    body_fix = re.search(r"^fix\s+body\s+body\s+rigid/meso\b.*$", head, re.M)
    resuming = re.search(r"^variable\s+resuming\s+index\s+1\s*$", head, re.M) is not None
    remesher = Remesher(lmp, int(lmp.extract_variable("remesh_chunks")), body_fix[0] if body_fix else None, resuming)
    remesher.run(runs_file)
    lmp.close()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
