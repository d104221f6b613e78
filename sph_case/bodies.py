"""Rigid bodies of lattice particles: the sites a deck makes the body, their effective geometry,
and the body calibration (Stokes drag of a held lattice sphere in a periodic cube)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from core import analytic, units
from core.record import Failed, RunRecord, outcome
from sph_case import plugin, walls
from sph_case.deck import (BLOWUP_DENSITY_SPREAD, NEIGHBOUR_SKIN, STOP_FILE, Layout, h, particle_mass,
                           regularise_variables, spacing, stable_step)
from sph_case.lammps import execute

DRAG_DECK = Path(__file__).with_name("sphere_drag.lmp")


def lattice_body(lay: Layout, centre: np.ndarray, axis: np.ndarray, a: float, b: float) -> np.ndarray:
    """The lattice sites the deck makes the body (inside the spheroid: centre in deck um, unit
    axis, semi-axes a, b in um), relative to the centre."""
    grids, reach = [], max(a, b)
    for d, c in zip((lay.x, lay.y, lay.z), centre):
        n = d.fluid_layers + 2 * d.wall_layers
        i = np.arange(max(0, int((c - reach) / d.spacing) - 1), min(n, int((c + reach) / d.spacing) + 2))
        grids.append((i + 0.5) * d.spacing - c)
    sites = np.stack(np.meshgrid(*grids, indexing="ij"), -1).reshape(-1, 3)
    along = sites @ axis
    return sites[(along / a) ** 2 + (np.sum(sites**2, axis=1) - along**2) / b**2 < 1.0]


def spheroid_semi_axes(moments) -> tuple[float, float]:
    """Semi-axes (a, b) of the uniform prolate spheroid with these principal moments of inertia
    per unit mass: 2 b^2 / 5 about its axis, (a^2 + b^2) / 5 across."""
    moments = np.sort(moments)
    b = math.sqrt(2.5 * moments[0])
    return math.sqrt(max(5 * np.mean(moments[1:]) - b * b, 0.0)), b


def inertia_semi_axes(sites: np.ndarray) -> tuple[float, float]:
    """Semi-axes (a, b) of the uniform spheroid with the sites' principal moments of inertia."""
    r = sites - sites.mean(axis=0)
    return spheroid_semi_axes(np.linalg.eigvalsh(np.eye(3) * np.sum(r**2) - r.T @ r) / len(r))


def carved_semi_axes(scene, lay: Layout) -> tuple[float, float]:
    """Semi-axes [um] of the surface the body's lattice sites are taken inside. `lattice`: the
    nominal ones. `calibrated`: grown so that the lattice body's semi-axes (from its inertia) plus
    the calibrated body offset are the nominal ones, i.e. its hydrodynamic size is the scene's
    (sph_case/walls.py), within what the lattice can resolve (the closest of a few corrections)."""
    um = units.LENGTH
    a, b, _ = (v * um for v in scene["particle.semi_axes"])
    if scene["sph.body_treatment"] == "lattice":
        return a, b
    offset = walls.body_offset(h(scene), spacing(scene), scene["particle.semi_axes"][1]) * um
    target = np.array([a - offset, b - offset])
    axis = np.asarray(scene["particle.axis"], float) / np.linalg.norm(scene["particle.axis"])
    centre = np.asarray(scene["particle.center"]) * um + lay.shift
    cell = lay.x.spacing * lay.y.spacing * lay.z.spacing
    cut, best = target.copy(), (math.inf, None)
    for _ in range(8):
        sites = lattice_body(lay, centre, axis, *cut)
        if a == b:      # a sphere: the volume radius, as the calibration measured it (no principal axis)
            reached = np.full(2, (3 * len(sites) * cell / (4 * np.pi)) ** (1 / 3))
        else:
            reached = np.array(inertia_semi_axes(sites))
        miss = np.max(np.abs(reached - target))
        if miss < best[0]:
            best = (miss, cut.copy())
        cut += target - reached
    return float(best[1][0]), float(best[1][1])


def body_variables(scene, lay: Layout) -> dict[str, str]:
    um = units.LENGTH
    a, b = carved_semi_axes(scene, lay)
    axis = np.asarray(scene["particle.axis"], float)
    axis /= np.linalg.norm(axis)
    centre = np.asarray(scene["particle.center"]) * um + lay.shift
    return {"body_x": f"{centre[0]:.10g}", "body_y": f"{centre[1]:.10g}", "body_z": f"{centre[2]:.10g}",
            "axis_x": f"{axis[0]:.10g}", "axis_y": f"{axis[1]:.10g}", "axis_z": f"{axis[2]:.10g}",
            "body_a": f"{a:.10g}", "body_b": f"{b:.10g}", "body_pairs": scene["sph.body_pairs"]}



def record_body(scene, lay: Layout, record: RunRecord, body: tuple) -> None:
    """The body's size into the record, from the deck's `XCHECK body` line (atoms, principal
    moments): its atoms (carved out of the fluid lattice), the lattice semi-axes from its inertia
    and, where the body calibration covers it, the effective (hydrodynamic) ones."""
    um = units.LENGTH
    n_body, *inertia = body
    a_lat, b_lat = spheroid_semi_axes(np.array(inertia) / (n_body * particle_mass(scene, lay)))
    record.counts["body_atoms"] = int(n_body)
    record.counts["fluid_atoms"] -= int(n_body)
    record.diagnostics.update({"aspect_ratio_lattice": a_lat / b_lat,
                               "body_semi_axes_lattice_m": [a_lat / um, b_lat / um]})
    offset = walls.body_offset(h(scene), spacing(scene), scene["particle.semi_axes"][1])
    if offset is not None:              # the calibrated hydrodynamic surface (sph_case/walls.py)
        a_eff, b_eff = a_lat / um + offset, b_lat / um + offset
        record.diagnostics.update({"body_semi_axes_effective_m": [a_eff, b_eff],
                                   "aspect_ratio_effective": a_eff / b_eff,
                                   "body_semi_axes_carved_m": [v / um for v in carved_semi_axes(scene, lay)]})


def body_centre(col: dict, lay: Layout) -> np.ndarray:
    """The body's centre of mass in scene coordinates [m], unwrapped across the periodic box by
    its image flags (fix rigid/meso columns 1-3 and 26-28)."""
    image = np.column_stack([col[f"f_body[1][{k}]"] for k in (26, 27, 28)])
    box = np.array([lay.x.box, lay.y.box, lay.z.box])
    com = np.column_stack([col[f"f_body[1][{k}]"] for k in (1, 2, 3)]) + image * box
    return (com - lay.shift) / units.LENGTH


DRAG_VELOCITY = 0.01            # m/s: superficial velocity of the drag calibration (Re_a ~ 0.01)
DRAG_COMPRESSION = 1e-3         # Stokes pressure scale mu U K / a as a fraction of rho c0^2
DRAG_SETTLED = 1e-3             # steady: mean superficial velocity changed less than this from one decay time to the next
DRAG_MAX_DECAYS = 40            # decay times before the drag run gives up


def drag_cell(cutoff: float, dx: float, radius: float) -> int:
    """Lattice spacings along the periodic cube's side: at least 4 radii and 3 h, an even number
    (the sphere's centre on a lattice vertex)."""
    n = math.ceil(max(4 * radius, 3 * cutoff) / dx - 1e-9)
    return n + n % 2


def run_sphere_drag(run_dir: Path, cutoff: float, dx: float, radius: float, np_ranks: int = 1, say=print,
                    density: float = 1000.0, viscosity: float = 1e-3, density_filter: str = "none",
                    filter_every: int = 20):
    """A held sphere of lattice particles (sites within `radius` of the cube's centre) in a periodic
    cube, fluid driven by a body force until the superficial velocity is steady; (RunRecord, result).

    The cube is one cell of a simple cubic array, so the exact drag is known (core.analytic); the
    result is the radius of the array whose drag matches, next to the nominal and lattice radii.
    The deck's viscosity is calibrated as the scenes' is (Morris' effective viscosity = nominal).
    `density_filter` (an sph.density_filter choice, every `filter_every` steps) shows what a filter
    does to the body's effective size; the shipped calibration is unfiltered."""
    if density_filter != "none":
        plugin.check()              # the deck's fix sph/regularise: built, current, loadable
    um, nu = units.LENGTH, viscosity / density
    n = drag_cell(cutoff, dx, radius)
    cell = n * dx
    sites = (np.arange(n) + 0.5) * dx - cell / 2
    r2 = sites[:, None, None] ** 2 + sites[None, :, None] ** 2 + sites[None, None, :] ** 2
    body_atoms = int(np.count_nonzero(r2 < radius**2))
    fraction = 4 / 3 * np.pi * (radius / cell) ** 3
    drag_factor = analytic.cubic_array_drag_factor(fraction)
    force = 6 * np.pi * viscosity * radius * DRAG_VELOCITY * drag_factor     # aimed at, per sphere
    g = force / (density * cell**3)                   # mean pressure gradient = rho g on the fluid
    c0 = math.sqrt(nu * DRAG_VELOCITY * drag_factor / (radius * DRAG_COMPRESSION))
    step = stable_step(cutoff, c0, nu, g)
    # the slower of the box's viscous decay and the fluid's braking by the sphere's drag
    decay = max(cell**2 / (4 * np.pi**2 * nu), density * cell**3 / (6 * np.pi * viscosity * radius * drag_factor))
    check = max(10, math.ceil(decay / step / 10) * 10)
    mu_deck = viscosity / walls.viscosity_ratio(cutoff, dx)
    mass = density * dx**3
    values = {"dx": dx * um, "cell": cell * um, "centre": cell / 2 * um, "radius": radius * um,
              "particle_mass": mass * units.KG, "rho0": density * units.DENSITY, "c0": c0 * units.VELOCITY,
              "mu": mu_deck * units.VISCOSITY, "h": cutoff * um, "skin": NEIGHBOUR_SKIN * cutoff * um,
              "g": g * units.ACCELERATION, "dt": step * units.TIME, "max_spread": BLOWUP_DENSITY_SPREAD,
              "check_every": check, "progress_every": check // 10, "max_chunks": DRAG_MAX_DECAYS, "stop_file": STOP_FILE,
              "density_filter": density_filter, "filter_every": filter_every, "remesh_chunks": 0,
              **regularise_variables(density_filter, "none", 0.0, cutoff * um, [dx * um] * 3, density * units.DENSITY)}
    deck = run_dir / "in.drag.lmp"
    deck.write_text(f"# sphere drag calibration: h = {cutoff * um:g} um, dx = {dx * um:.4g} um, "
                    f"radius {radius * um:g} um, written by xcheck (units micro)\n"
                    + "".join(f"variable        {k} index {v:.10g}\n" if not isinstance(v, str) else
                              f"variable        {k} index {v}\n" for k, v in values.items())
                    + "\n" + DRAG_DECK.read_text())
    record = RunRecord(method="sph", ranks=np_ranks, counts={"atoms": n**3, "fluid_atoms": n**3 - body_atoms,
                                                              "body_atoms": body_atoms},
                       files={"deck": deck.name, "log": "log.lammps", "screen": "screen.txt"})
    record.diagnostics.update({"dt_s": step, "sound_speed_m_s": c0, "cell_m": cell})
    stop = run_dir / STOP_FILE
    velocity_scale = mass * units.KG / (density * units.DENSITY * (cell * um) ** 3)   # sum vx -> superficial
    state = {"checks": 0, "last": None}

    def chunk_mean(parsed, chunk):
        """Superficial velocity averaged over the rows of one decay time (the flow keeps a little noise)."""
        col = parsed.table()
        rows = (col["Step"] > (chunk - 1) * check) & (col["Step"] <= chunk * check)
        return float(np.mean(col["c_momentum"][rows])) * velocity_scale

    def watch(parsed):
        if not parsed.rows:
            return
        chunks = int(parsed.rows[-1][0] // check)
        if chunks <= state["checks"]:
            return
        state["checks"] = chunks
        u = chunk_mean(parsed, chunks)
        if state["last"] is not None and abs(u - state["last"]) < DRAG_SETTLED * abs(u) and not stop.exists():
            stop.write_text("steady\n")
        say(f"sph drag: t = {parsed.rows[-1][1]:7.2f} us, superficial velocity {u:.6g} m/s"
            + ("" if state["last"] is None else f" (changed {abs(u / state['last'] - 1):.2e})"))
        state["last"] = u

    result = None
    with outcome(record):
        parsed = execute(run_dir, deck, record, np_ranks, watch, say, stop)
        if "steady" not in parsed.markers:
            raise Failed("sphere drag: the superficial velocity did not settle within the planned steps")
        col = parsed.table()
        last = col["Step"] > col["Step"][-1] - check
        u = float(np.mean(col["c_momentum"][last])) * velocity_scale
        drag = float(np.mean(col["f_drag_mean"][last])) / units.FORCE
        effective = analytic.cubic_array_radius(density * g * cell**3, viscosity, u, cell)
        result = {"radius_m": radius, "effective_radius_m": effective,
                  "lattice_radius_m": (3 * body_atoms / (4 * np.pi)) ** (1 / 3) * dx,
                  "superficial_velocity_m_s": u, "cell_m": cell, "volume_fraction": fraction,
                  # the fluid's body force is all the sphere can balance: a check of steadiness
                  "drag_balance": drag / (record.counts["fluid_atoms"] * mass * g)}
    return record, result

