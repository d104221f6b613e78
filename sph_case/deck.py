"""The SPH settings a scene implies, the lattice of its channel and the deck's variable header.

Every SPH deck is an ordinary LAMMPS input (units micro) preceded by a header of `variable ...
index` lines computed here from the scene, so that a LAMMPS user can read or rerun it by hand.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from core import units
from core.scene import AUTO
from sph_case import kernels, plugin, walls

STOP_FILE = "xcheck.stop"       # the watched decks stop after the chunk in which this file appears
BLOWUP_DENSITY_SPREAD = 0.1     # (rho_max - rho_min)/rho0 far past weak compressibility (~Ma^2)
NEIGHBOUR_SKIN = 0.25           # fraction of h
VISCOUS_ACOUSTIC = 2.5          # dt <= this x nu/c0^2 (measured, h/dx = 3; see dt_limit)
SKIN_M = 0.5e-6                 # the neighbour skin the shortest periodic box must also hold
# a soft threshold: the shift moves a particle by the part of h |grad C| above this. Lattice planes sliding
# past one another in a curved shear have up to 0.0066 (their registry; a jitter of 0.01 dx gives 0.006 on
# average, 0.05 dx 0.03). Shifted by it, a sheared lattice pairs up and its Morris viscosity falls (a
# Kolmogorov flow's by 0.6% in 180 us and 4.8% in 480 us; a duct's flow speeds up by 1.3% in 244 us;
# docs/stability.md). The disorder a body leaves is larger and is evened out as before.
SHIFT_DEADBAND = 0.01
SHIFT_CAP = 0.1                 # the largest shift per call, in lattice spacings
# the particles whose densities a filter resets (the shift moves the fluid among them); other filters: the fluid
FILTERED_TYPES = {"shepard_walls": (kernels.FLUID_TYPE, kernels.WALL_TYPE),
                  "shepard_all": (kernels.FLUID_TYPE, kernels.WALL_TYPE, kernels.BODY_TYPE)}


# --- the SPH settings a scene implies ------------------------------------------------------------
def h(scene) -> float:
    return scene["sph.smoothing_length"]


def spacing(scene) -> float:
    return scene["sph.spacing"] if scene["sph.spacing"] != AUTO else h(scene) / 3


def sound_speed(scene) -> float:
    return scene["sph.sound_speed_factor"] * scene.u_max


def dt_limit(scene) -> float:
    """Largest stable time step.

    Morris et al. (1997) limits with smoothing length = cutoff/2 (LAMMPS Lucy kernel):
    acoustic 0.125 h/c0, viscous 0.031 h^2/nu, body force 0.18 sqrt(h/g); and a measured one,
    VISCOUS_ACOUSTIC nu/c0^2: once the kernel Reynolds number c0 h/nu passes about 20, fix sph
    grows a bulk density oscillation at the acoustic limit (docs/stability.md).
    """
    return stable_step(h(scene), sound_speed(scene), scene.nu, scene.body_force)


def stable_step(cutoff: float, c0: float, nu: float, body_force: float = 0.0) -> float:
    hs = cutoff / 2
    limits = [0.25 * hs / c0, VISCOUS_ACOUSTIC * nu / c0**2, 0.125 * hs**2 / nu]
    if body_force > 0:
        limits.append(0.25 * math.sqrt(hs / body_force))
    return min(limits)


def dt(scene) -> float:
    return scene["sph.dt"] if scene["sph.dt"] != AUTO else scene["sph.dt_factor"] * dt_limit(scene)


def deck_viscosity(scene) -> float:
    """The viscosity the deck is given [Pa s]: the fluid's, divided by the calibrated ratio of
    Morris' effective to nominal viscosity on this lattice (or as is, uncalibrated)."""
    if scene["sph.viscosity_treatment"] == "none":
        return scene["fluid.viscosity"]
    return scene["fluid.viscosity"] / walls.viscosity_ratio(h(scene), spacing(scene))


def periodic_length(scene) -> float:
    if scene["sph.periodic_length"] != AUTO:
        return scene["sph.periodic_length"]
    return scene["channel.length"] if scene.has_particle else min(scene["channel.length"], 3 * h(scene))


# --- the lattice ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Direction:
    """Lattice along one axis: n fluid layers of spacing d between walls of m layers."""
    spacing: float          # um
    fluid_layers: int
    wall_layers: int        # 0: periodic
    shift: float            # scene coordinate = LAMMPS coordinate - shift  [um]

    @property
    def box(self):
        return (self.fluid_layers + 2 * self.wall_layers) * self.spacing

    @property
    def fluid_bounds(self):
        if not self.wall_layers:
            return "INF", "INF"
        lo = self.wall_layers * self.spacing
        return f"{lo:.10g}", f"{lo + self.fluid_layers * self.spacing:.10g}"


def periodic_direction(length_um: float, spacing_um: float) -> Direction:
    n = max(1, round(length_um / spacing_um))
    return Direction(length_um / n, n, 0, 0.0)


def walled_direction(size_um: float, spacing_um: float, h_um: float, offset_um: float) -> Direction:
    """Particle walls moved in by `offset` so that walls acting `offset` outside them sit at 0 and size."""
    inner = size_um - 2 * offset_um
    n = max(1, round(inner / spacing_um))
    d = inner / n
    m = math.ceil(h_um / d - 1e-9)
    return Direction(d, n, m, m * d - offset_um)


@dataclass(frozen=True)
class Layout:
    x: Direction
    y: Direction
    z: Direction
    offset_um: float

    def deck_variables(self) -> dict[str, str]:
        return {"y_boundary": "f" if self.y.wall_layers else "p",
                "ax": f"{self.x.spacing:.10g}", "ay": f"{self.y.spacing:.10g}", "az": f"{self.z.spacing:.10g}",
                "box_x": f"{self.x.box:.10g}", "box_y": f"{self.y.box:.10g}", "box_z": f"{self.z.box:.10g}",
                "fluid_ylo": self.y.fluid_bounds[0], "fluid_yhi": self.y.fluid_bounds[1],
                "fluid_zlo": self.z.fluid_bounds[0], "fluid_zhi": self.z.fluid_bounds[1]}

    @property
    def shift(self) -> np.ndarray:
        return np.array([self.x.shift, self.y.shift, self.z.shift])

    @property
    def fluid_atoms(self):
        return self.x.fluid_layers * self.y.fluid_layers * self.z.fluid_layers

    @property
    def atoms(self):
        return (self.x.fluid_layers * (self.y.fluid_layers + 2 * self.y.wall_layers)
                * (self.z.fluid_layers + 2 * self.z.wall_layers))


def layout(scene, plates: bool = False) -> Layout:
    """Lattice of the scene's channel: walls where the scene has them, periodic elsewhere (x over
    the SPH box); `plates` makes y periodic over the short SPH box too (the wall calibration)."""
    um = units.LENGTH
    hu, dx = h(scene) * um, spacing(scene) * um
    offset = walls.offset(h(scene), spacing(scene)) * um if scene["sph.wall_treatment"] == "calibrated" else 0.0
    if plates:
        y = periodic_direction(periodic_length(scene) * um, dx)
    elif "y" in scene.walls:
        y = walled_direction(scene["channel.width"] * um, dx, hu, offset)
    else:
        y = periodic_direction(scene["channel.width"] * um, dx)
    return Layout(periodic_direction(periodic_length(scene) * um, dx), y,
                  walled_direction(scene["channel.height"] * um, dx, hu, offset), offset)


def particle_mass(scene, lay: Layout) -> float:
    """Mass of one SPH particle (fluid, wall or body: all neutrally buoyant) [pg]."""
    return scene["fluid.density"] * units.DENSITY * lay.x.spacing * lay.y.spacing * lay.z.spacing


def corrected(scene) -> bool:
    """Whether the deck has the plugin's fix sph/regularise (a density filter or a particle shift)."""
    return scene["sph.density_filter"] != "none" or scene["sph.particle_shift"] != "none"


def remeshed(scene) -> bool:
    """Whether the deck runs under sph_case/remesh.py's driver (sph.remesh_every)."""
    return scene["sph.remesh_every"] > 0


def regularise_variables(density_filter: str, particle_shift: str, shift_coefficient: float, h_um: float,
                         spacings_um, rho0: float, planes=()) -> dict[str, str]:
    """The deck variables of its fix sph/regularise (sph_case/plugins/fix_sph_regularise.cpp): `planes`,
    (axis, lo, hi) [um] of the walls bounding the fluid, along which alone the shift moves a particle
    within h of them (shifted across them, the fluid left the walls: a duct's flow sped up by 0.8% in
    232 us, 0.1% without, docs/stability.md)."""
    args = [f"cutoff {h_um:.10g}"]
    if density_filter == "summation":
        args.append(f"density summation {rho0:.10g} {kernels.lattice_sum(spacings_um, h_um):.12g}")
    elif density_filter != "none":
        args.append("density shepard")
    if particle_shift == "fickian":
        args.append(f"shift fickian fluid {shift_coefficient:g} {SHIFT_CAP * min(spacings_um):.10g} {SHIFT_DEADBAND:g}")
        args += [f"plane {axis} {lo:.10g} {hi:.10g}" for axis, lo, hi in planes]
    used = density_filter != "none" or particle_shift != "none"
    return {"regularise": "yes" if used else "no", "plugin": str(plugin.LIBRARY),
            # quoted: an index variable of several words would be several values, ${...} the first alone
            "filtered_types": '"' + " ".join(map(str, FILTERED_TYPES.get(density_filter, (kernels.FLUID_TYPE,)))) + '"',
            "regularise_args": '"' + " ".join(args) + '"'}


def deck_header(scene, lay: Layout, steps: dict[str, int], extra: dict[str, str]) -> str:
    values = dict(lay.deck_variables())
    values.update(extra)
    values.update({
        "particle_mass": f"{particle_mass(scene, lay):.10g}",
        "rho0": f"{scene['fluid.density'] * units.DENSITY:.10g}",
        "c0": f"{sound_speed(scene) * units.VELOCITY:.10g}",
        "mu": f"{deck_viscosity(scene) * units.VISCOSITY:.10g}",
        "h": f"{h(scene) * units.LENGTH:.10g}",
        "skin": f"{NEIGHBOUR_SKIN * h(scene) * units.LENGTH:.10g}",
        "dt": f"{dt(scene) * units.TIME:.10g}",
        "max_spread": f"{BLOWUP_DENSITY_SPREAD:g}",
        "density_filter": scene["sph.density_filter"],
        "filter_every": str(scene["sph.filter_every"]),
        "disorder": f"{scene['sph.initial_disorder']:g}",
        "remesh_chunks": "0",           # a remeshed deck's plan sets it (remesh_chunks)
    })
    planes = [(axis, *map(float, direction.fluid_bounds)) for axis, direction in (("z", lay.z), ("y", lay.y))
              if direction.wall_layers]
    values.update(regularise_variables(scene["sph.density_filter"], scene["sph.particle_shift"],
                                       scene["sph.shift_coefficient"], h(scene) * units.LENGTH,
                                       [lay.x.spacing, lay.y.spacing, lay.z.spacing],
                                       scene["fluid.density"] * units.DENSITY, planes))
    values.update({k: str(v) for k, v in steps.items()})
    lines = [f"# scene {scene.name}: written by xcheck; SI values converted to units micro",
             f"# wall offset {lay.offset_um:.4f} um ({scene['sph.wall_treatment']} walls); viscosity "
             f"{scene['fluid.viscosity']:g} Pa s / {scene['fluid.viscosity'] / deck_viscosity(scene):.4f} "
             f"({scene['sph.viscosity_treatment']})"]
    if corrected(scene):
        lines.append(f"# every {scene['sph.filter_every']} steps density filter {scene['sph.density_filter']}, particle "
                     f"shift {scene['sph.particle_shift']}: xcheck's LAMMPS plugin (make setup builds it)")
    if remeshed(scene):
        lines.append("# remeshed: run it with mpirun -np 2 env OMP_NUM_THREADS=1 python -m mpi4py -m sph_case.remesh <this deck>")
    lines += [f"variable        {k} index {v}" for k, v in values.items()]
    return "\n".join(lines) + "\n\n"


def remeshed_chunk(scene, check_every: int, sample_steps: int) -> int:
    """A remeshed deck's stop-check chunk [steps], no longer than sph.remesh_every in whole samples: the
    remeshes fall between chunks."""
    every = scene["sph.remesh_every"]
    if not every:
        return check_every
    return min(check_every, sample_steps * max(1, round(every / (sample_steps * dt(scene)))))


def remesh_chunks(scene, check_every: int) -> int:
    """sph.remesh_every in whole stop-check chunks of a remeshed deck (0: never remeshed)."""
    return max(1, round(scene["sph.remesh_every"] / (check_every * dt(scene)))) if scene["sph.remesh_every"] else 0


def step_plan(scene, interval: float) -> dict[str, int]:
    """A stop check every `interval` [s] of simulated time, a progress row ten times as often."""
    progress = max(1, math.ceil(interval / dt(scene)) // 10)
    check = progress * 10
    return {"check_every": check, "progress_every": progress,
            "max_chunks": max(2, math.ceil(scene.end_time / (check * dt(scene))))}



START_TERMS = 9                 # odd terms of the duct series in the starting profile


def start_profile(scene, lay: Layout, plates: bool) -> str:
    """The duct series, truncated, as a LAMMPS atom-style formula of x, y, z [um] -> u [m/s].

    Summed with its cosines across the shorter side (core.analytic's convention); the plates of
    the wall calibration take the profile through the duct's centre plane (y periodic)."""
    um = units.LENGTH
    width, height = scene["channel.width"], scene["channel.height"]
    centre = {"y": f"(y-{width / 2 * um + lay.y.shift:.10g})", "z": f"(z-{height / 2 * um + lay.z.shift:.10g})"}
    if plates:
        centre["y"] = "0"
    across, along = ("y", "z") if width <= height else ("z", "y")
    a, b = min(width, height) / 2 * um, max(width, height) / 2 * um
    scale = 16 * scene.body_force * (a / um) ** 2 / (scene.nu * math.pi**3)
    terms = []
    for n in range(1, 2 * START_TERMS, 2):
        k = n * math.pi / (2 * a)
        c = scale * (-1) ** ((n - 1) // 2) / n**3
        far = f"abs({centre[along]})"
        terms.append(f"{c:.10g}*(1-exp({k:.10g}*({far}-{b:.10g}))*(1+exp(-{2 * k:.10g}*{far}))"
                     f"/(1+exp(-{2 * k * b:.10g})))*cos({k:.10g}*{centre[across]})")
    return '"' + "+".join(terms) + '"'

