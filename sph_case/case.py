"""SPH engine: scene -> LAMMPS deck (units micro) -> `lmp` from the PyPI wheel -> record + observable.

Two decks, each an ordinary LAMMPS input with a header of LAMMPS variables computed here and
written into the run folder so that a LAMMPS user can read or rerun it:
- `channel.lmp` (observable "field": steady flow, also the wall calibration's plates): loops
  until the flow is steady (`run.steady_tolerance`), then samples the velocity field;
- `couette.lmp` (observable "rotation": a rigid spheroid between moving plates): turns until
  this module, watching the log, has seen the half orbits the scene asks for and writes the
  deck's stop file;
- `lift.lmp` (observable "force": a held body in duct flow): averages its lateral force until
  this module has the standard error the scene asks for (block averages) and stops it likewise.
Both halt on a blow-up; this module classifies the outcome from the log.
"""
from __future__ import annotations

import math
import re
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core import analytic, orientation, process, statistics, units
from core.engine import Engine
from core.record import Failed, RunRecord, Unstable, outcome
from core.scene import AUTO, MIN_ACROSS, SceneError, key, positive
from sph_case import walls

CHANNEL_DECK = Path(__file__).with_name("channel.lmp")
COUETTE_DECK = Path(__file__).with_name("couette.lmp")
LIFT_DECK = Path(__file__).with_name("lift.lmp")
DRAG_DECK = Path(__file__).with_name("sphere_drag.lmp")
STOP_FILE = "xcheck.stop"
ORBIT_SAMPLES = 400             # thermo rows per Jeffery period
BLOWUP_DENSITY_SPREAD = 0.1     # (rho_max - rho_min)/rho0 far past weak compressibility (~Ma^2)
NEIGHBOUR_SKIN = 0.25           # fraction of h
SAMPLE_DECAYS = 0.5             # averaging window after steady state, in slowest decay times
SAMPLE_FRAMES = 5
VISCOUS_ACOUSTIC = 2.5          # dt <= this x nu/c0^2 (measured, h/dx = 3; see dt_limit)
LIFT_SAMPLE_STEPS = 10          # a lift sample (thermo row) every this many steps
SKIN_M = 0.5e-6                 # the neighbour skin the shortest periodic box must also hold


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
    grows a bulk density oscillation at the acoustic limit (README, "SPH stability").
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


# --- the log ---------------------------------------------------------------------------------------
CHECK = re.compile(r"^XCHECK check time (\S+) u_mean (\S+) previous (\S+)")
HALT = re.compile(r"Fix halt condition for fix-id blowup met on step \d+ with value (\S+)")
BODY = re.compile(r"^XCHECK body atoms (\S+) inertia (\S+) (\S+) (\S+)")
WALL = re.compile(r"Total wall time: (\d+):(\d+):(\d+)")


class LogParser:
    """The thermo table and the deck's markers, fed the log's lines as they come.

    Markers are matched as whole lines: the log also echoes the `print` commands that make them.
    A thermo row is a numeric line as wide as the last `Step Time ...` header.
    """

    def __init__(self):
        self.columns: list[str] = []
        self.rows: list[list[float]] = []
        self.checks: list[tuple] = []
        self.body = None
        self.errors: list[str] = []
        self.markers: set[str] = set()
        self.halted = 0
        self.lost = False
        self.wall_time = math.nan

    def feed(self, lines) -> "LogParser":
        for raw in lines:
            line = raw.strip()
            fields = line.split()
            if fields[:2] == ["Step", "Time"]:
                self.columns = fields
            elif self.columns and len(fields) == len(self.columns) and fields[0][:1].isdigit():
                try:
                    self.rows.append([float(v) for v in fields])
                except ValueError:
                    pass
            elif line.startswith("XCHECK"):
                if m := CHECK.match(line):
                    self.checks.append(tuple(float(v) for v in m.groups()))
                elif m := BODY.match(line):
                    self.body = tuple(float(v) for v in m.groups())
                else:
                    self.markers.add(line.split()[1])
            elif line.startswith("ERROR"):
                self.errors.append(line)
            if m := HALT.search(line):
                self.halted = int(float(m[1]))
            if "Lost atoms" in line:
                self.lost = True
            if m := WALL.search(line):
                self.wall_time = int(m[1]) * 3600 + int(m[2]) * 60 + int(m[3])
        return self

    def column(self, name: str) -> np.ndarray:
        return np.array([r[self.columns.index(name)] for r in self.rows])

    def table(self) -> dict[str, np.ndarray]:
        rows = np.array(self.rows) if self.rows else np.zeros((0, len(self.columns)))
        return {name: rows[:, i] for i, name in enumerate(self.columns)}


def parse_log(text: str) -> LogParser:
    return LogParser().feed(text.splitlines())


def classify(record: RunRecord, parsed: LogParser, returncode: int) -> None:
    """Diagnostics from the log into the record; a blow-up raises Unstable, a failure Failed."""
    col = parsed.table()
    if parsed.rows:
        rho_min, rho_max = col["c_rho_min"], col["c_rho_max"]
        record.diagnostics.update({
            "steps": int(col["Step"][-1]), "simulated_time_s": col["Time"][-1] / units.TIME,
            "density_min": float(rho_min.min()), "density_max": float(rho_max.max()),
            "density_spread": float(np.max(rho_max - rho_min) / rho_max[0]),
            "lost_atoms": int(col["Atoms"][0] - col["Atoms"][-1])})
    record.diagnostics["lammps_wall_time_s"] = parsed.wall_time
    nan = bool(parsed.rows) and not np.all(np.isfinite(np.array(parsed.rows)))
    if parsed.halted or parsed.lost or nan:
        symptoms = []
        if parsed.halted & 1:
            symptoms.append(f"density spread past {BLOWUP_DENSITY_SPREAD:g}")
        if parsed.halted & 2 or parsed.lost:
            symptoms.append("lost atoms")
        if nan:
            symptoms.append("NaN in thermo output")
        raise Unstable(f"blow-up detected after step {record.diagnostics.get('steps', 0)}: "
                       f"{', '.join(symptoms)}; no field written")
    if returncode != 0 or "done" not in parsed.markers:
        raise Failed(parsed.errors[-1] if parsed.errors else f"lmp exited with status {returncode}")


# --- running ---------------------------------------------------------------------------------------
def lammps_command(np_ranks: int) -> list[str]:
    bindir = Path(sys.executable).parent
    lmp = str(bindir / "lmp") if (bindir / "lmp").exists() else shutil.which("lmp")
    if lmp is None:
        raise FileNotFoundError("lmp not found: install the PyPI lammps wheel (make setup)")
    if np_ranks == 1:
        return [lmp]
    mpirun = str(bindir / "mpirun") if (bindir / "mpirun").exists() else "mpirun"
    return [mpirun, "-np", str(np_ranks), lmp]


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
    })
    values.update({k: str(v) for k, v in steps.items()})
    lines = [f"# scene {scene.name}: written by xcheck; SI values converted to units micro",
             f"# wall offset {lay.offset_um:.4f} um ({scene['sph.wall_treatment']} walls); viscosity "
             f"{scene['fluid.viscosity']:g} Pa s / {scene['fluid.viscosity'] / deck_viscosity(scene):.4f} "
             f"({scene['sph.viscosity_treatment']})"]
    lines += [f"variable        {k} index {v}" for k, v in values.items()]
    return "\n".join(lines) + "\n\n"


def step_plan(scene, interval: float) -> dict[str, int]:
    """A stop check every `interval` [s] of simulated time, a progress row ten times as often."""
    progress = max(1, math.ceil(interval / dt(scene)) // 10)
    check = progress * 10
    return {"check_every": check, "progress_every": progress,
            "max_chunks": max(2, math.ceil(scene.end_time / (check * dt(scene))))}


def _new_record(scene, lay: Layout, plan: dict, np_ranks: int, deck_name: str) -> RunRecord:
    record = RunRecord(method="sph", ranks=np_ranks,
                       counts={"atoms": lay.atoms, "fluid_atoms": lay.fluid_atoms},
                       files={"deck": deck_name, "log": "log.lammps", "screen": "screen.txt"})
    record.diagnostics.update({"wall_offset_m": lay.offset_um / units.LENGTH, "steps_planned": plan,
                               "viscosity_ratio_corrected": scene["fluid.viscosity"] / deck_viscosity(scene),
                               "dt_s": dt(scene), "dt_limit_s": dt_limit(scene), "sound_speed_m_s": sound_speed(scene),
                               "periodic_length_m": periodic_length(scene),
                               "spacing_m": [lay.x.spacing / units.LENGTH, lay.y.spacing / units.LENGTH,
                                             lay.z.spacing / units.LENGTH]})
    return record


def _execute(run_dir: Path, deck: Path, record: RunRecord, np_ranks: int, watch, say,
             stop: Path | None = None) -> LogParser:
    """Run `deck` in run_dir, feeding the log's new lines to a parser and `watch(parser)`; classify.
    The deck's stop file (which the watcher writes), if any, is removed however the run ends."""
    say(f"sph: {record.counts['atoms']} atoms ({record.counts['fluid_atoms']} fluid), "
        f"dt = {record.diagnostics['dt_s'] * units.TIME:.4g} us, {np_ranks} rank(s), log {run_dir / 'log.lammps'}")
    parsed = LogParser()

    def feed(lines):
        if lines:
            watch(parsed.feed(lines))

    try:
        returncode = process.run(lammps_command(np_ranks) + ["-in", deck.name, "-log", "log.lammps", "-nocite"],
                                 run_dir, "screen.txt", watch=feed, watch_log="log.lammps")
    finally:
        if stop is not None:
            stop.unlink(missing_ok=True)
    classify(record, parsed, returncode)
    return parsed


def read_dump(path: Path) -> list[np.ndarray]:
    """Frames of a `dump custom` text file with columns id x y z vx (um, m/s)."""
    frames, lines = [], path.read_text().splitlines()
    i = 0
    while i < len(lines):
        if lines[i].startswith("ITEM: NUMBER OF ATOMS"):
            n = int(lines[i + 1])
            start = i + 2
            while not lines[start].startswith("ITEM: ATOMS"):
                start += 1
            frames.append(np.loadtxt(lines[start + 1:start + 1 + n], ndmin=2))
            i = start + 1 + n
        else:
            i += 1
    return frames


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


def write_field_deck(scene, run_dir: Path, plates: bool = False) -> tuple[Path, Layout, dict]:
    lay = layout(scene, plates)
    plan = step_plan(scene, scene.decay_time)
    sample_every = max(1, round(SAMPLE_DECAYS * scene.decay_time / dt(scene) / (SAMPLE_FRAMES - 1)))
    plan.update(sample_every=sample_every, sample_steps=sample_every * (SAMPLE_FRAMES - 1))
    deck = run_dir / "in.channel.lmp"
    extra = {"g": f"{scene.body_force * units.ACCELERATION:.10g}",
             "steady_tolerance": f"{scene.steady_tolerance:g}", "dump_file": "field.dump",
             "start_profile": start_profile(scene, lay, plates)}
    deck.write_text(deck_header(scene, lay, plan, extra) + CHANNEL_DECK.read_text())
    return deck, lay, plan


def run_field(scene, run_dir: Path, np_ranks: int = 1, say=print, plates: bool = False):
    """Steady channel flow; (RunRecord, field observable in scene coordinates, or None)."""
    deck, lay, plan = write_field_deck(scene, run_dir, plates)
    record = _new_record(scene, lay, plan, np_ranks, deck.name)
    dump = run_dir / "field.dump"
    seen = [0]

    def watch(parsed):
        if len(parsed.checks) > seen[0]:
            seen[0] = len(parsed.checks)
            t, u, prev = parsed.checks[-1]
            change = abs(u - prev) / abs(u) if prev and u else math.nan
            say(f"sph: t = {t:8.2f} us ({t / (scene.end_time * units.TIME):4.0%} of end_time), "
                f"u_mean = {u:.4f} m/s, change over one decay time {change:.2e} "
                f"(steady below {scene.steady_tolerance:g})")

    samples = None
    with outcome(record):
        try:
            parsed = _execute(run_dir, deck, record, np_ranks, watch, say)
        except Unstable:
            dump.unlink(missing_ok=True)            # a blow-up is reported, never written out as data
            raise
        record.diagnostics["steady"] = "steady" in parsed.markers
        if not record.diagnostics["steady"]:
            record.message = "end_time reached before steady state"
        frames = read_dump(dump)
        data = np.vstack(frames)
        data[:, 1:4] = (data[:, 1:4] - lay.shift) / units.LENGTH
        data[:, 4] /= units.VELOCITY
        record.counts["sample_frames"] = len(frames)
        if "sph_particles" in scene["outputs.write"]:
            record.files["sph_particles"] = _write_particles_vtk(run_dir / "particles.vtp", data[-len(frames[-1]):])
        dump.unlink()           # an intermediate: the scene asked only for what is written above
        samples = {"samples": "particles", "points": data[:, 2:4], "u": data[:, 4],
                   "kernel": h(scene), "spacing": spacing(scene)}
    return record, samples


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


def _body_variables(scene, lay: Layout) -> dict[str, str]:
    um = units.LENGTH
    a, b = carved_semi_axes(scene, lay)
    axis = np.asarray(scene["particle.axis"], float)
    axis /= np.linalg.norm(axis)
    centre = np.asarray(scene["particle.center"]) * um + lay.shift
    return {"body_x": f"{centre[0]:.10g}", "body_y": f"{centre[1]:.10g}", "body_z": f"{centre[2]:.10g}",
            "axis_x": f"{axis[0]:.10g}", "axis_y": f"{axis[1]:.10g}", "axis_z": f"{axis[2]:.10g}",
            "body_a": f"{a:.10g}", "body_b": f"{b:.10g}", "body_pairs": scene["sph.body_pairs"]}


def write_rotation_deck(scene, run_dir: Path) -> tuple[Path, Layout, dict]:
    lay = layout(scene)
    plan = step_plan(scene, scene.jeffery_period / ORBIT_SAMPLES * 10)
    um = units.LENGTH
    extra = {**_body_variables(scene, lay),
             "shear_rate": f"{scene['flow.shear_rate'] / units.TIME:.10g}",
             "z_mid": f"{scene['channel.height'] / 2 * um + lay.z.shift:.10g}",
             "plate_speed": f"{scene.wall_speed * units.VELOCITY:.10g}", "stop_file": STOP_FILE}
    deck = run_dir / "in.couette.lmp"
    deck.write_text(deck_header(scene, lay, plan, extra) + COUETTE_DECK.read_text())
    return deck, lay, plan


def run_rotation(scene, run_dir: Path, np_ranks: int = 1, say=print):
    """A spheroid turning in the shear of moving plates; (RunRecord, rotation in SI or None):
    t, phi (major-axis angle in the x-z plane, unwrapped), rate (dphi/dt from the body's angular
    velocity), centre (unwrapped centre of mass)."""
    deck, lay, plan = write_rotation_deck(scene, run_dir)
    record = _new_record(scene, lay, plan, np_ranks, deck.name)
    um = units.LENGTH
    turn = scene.half_orbits * np.pi
    stop = run_dir / STOP_FILE
    quaternion = [f"f_body[1][{k}]" for k in (10, 11, 12, 13)]
    angles, state = [], {"used": 0, "shown": 0.0}

    def watch(parsed):
        """Orientation of the rows added since the last look, unwrapped onto the earlier ones."""
        if parsed.body is None or len(parsed.rows) <= state["used"]:
            return
        index = [parsed.columns.index(name) for name in quaternion]
        new = np.array(parsed.rows[state["used"]:])[:, index]
        state["used"] = len(parsed.rows)
        angles.extend(orientation.flow_gradient_angle(orientation.major_axis(new, parsed.body[1:]),
                                                      angles[-1] if angles else None))
        turned = angles[0] - angles[-1]
        if turned >= turn and not stop.exists():
            stop.write_text("half orbits done\n")    # the deck checks for it after each chunk
        t = parsed.rows[-1][1]
        if t - state["shown"] >= 0.1 * scene.jeffery_period * units.TIME or turned >= turn:
            state["shown"] = t
            say(f"sph: t = {t:9.2f} us, axis turned {np.degrees(turned):6.1f} of {np.degrees(turn):.0f} deg "
                f"(Jeffery: {scene.half_orbits * scene.jeffery_period / 2 * units.TIME:.1f} us)")

    turning = None
    with outcome(record):
        parsed = _execute(run_dir, deck, record, np_ranks, watch, say, stop)
        if "orbit" not in parsed.markers:
            record.message = "end_time reached before the half orbits"
        n_body, *inertia = parsed.body
        mass = n_body * particle_mass(scene, lay)
        a_lat, b_lat = spheroid_semi_axes(np.array(inertia) / mass)
        record.counts["body_atoms"] = int(n_body)
        record.counts["fluid_atoms"] -= int(n_body)          # the body was carved out of the fluid lattice
        record.diagnostics.update({"aspect_ratio_lattice": a_lat / b_lat,
                                   "body_semi_axes_lattice_m": [a_lat / um, b_lat / um]})
        offset = walls.body_offset(h(scene), spacing(scene), scene["particle.semi_axes"][1])
        if offset is not None:              # the calibrated hydrodynamic surface (sph_case/walls.py)
            a_eff, b_eff = a_lat / um + offset, b_lat / um + offset
            record.diagnostics.update({"body_semi_axes_effective_m": [a_eff, b_eff],
                                       "aspect_ratio_effective": a_eff / b_eff,
                                       "body_semi_axes_carved_m": [v / um for v in carved_semi_axes(scene, lay)]})
        col = parsed.table()
        image = np.column_stack([col[f"f_body[1][{k}]"] for k in (26, 27, 28)])
        box = np.array([lay.x.box, lay.y.box, lay.z.box])
        com = np.column_stack([col[f"f_body[1][{k}]"] for k in (1, 2, 3)]) + image * box
        turning = {"t": col["Time"] / units.TIME, "phi": np.array(angles), "rate": -col["f_body[1][15]"] * units.TIME,
                   "centre": (com - lay.shift) / um}
    return record, turning


def write_lift_deck(scene, run_dir: Path) -> tuple[Path, Layout, dict]:
    lay = layout(scene)
    check = LIFT_SAMPLE_STEPS * max(1, math.ceil(scene.decay_time / dt(scene) / LIFT_SAMPLE_STEPS))
    plan = {"check_every": check, "progress_every": LIFT_SAMPLE_STEPS,
            "max_chunks": max(2, math.ceil(scene.end_time / (check * dt(scene))))}
    velocity, spin = scene.undisturbed(scene["particle.center"])
    extra = {**_body_variables(scene, lay), "g": f"{scene.body_force * units.ACCELERATION:.10g}",
             "body_u": f"{velocity * units.VELOCITY:.10g}", "omega_y": f"{spin[1] / units.TIME:.10g}",
             "omega_z": f"{spin[2] / units.TIME:.10g}", "start_profile": start_profile(scene, lay, False),
             "stop_file": STOP_FILE}
    deck = run_dir / "in.lift.lmp"
    deck.write_text(deck_header(scene, lay, plan, extra) + LIFT_DECK.read_text())
    return deck, lay, plan


def run_lift(scene, run_dir: Path, np_ranks: int = 1, say=print):
    """A body held at the scene's position in duct flow; (RunRecord, lift observable in SI or None).

    The lateral force is averaged after lift.transient decay times; the run stops once the
    block-averaged standard error of C_L is below lift.standard_error, with at least two decay
    times averaged and the blocked estimates levelled off (else it is a lower bound), or at
    run.end_time."""
    deck, lay, plan = write_lift_deck(scene, run_dir)
    record = _new_record(scene, lay, plan, np_ranks, deck.name)
    stop = run_dir / STOP_FILE
    transient = scene["lift.transient"] * scene.decay_time * units.TIME
    column = f"f_body[1][{7 + scene.line_axis}]"
    target = scene["lift.standard_error"] * scene.lift_scale * units.FORCE
    state = {"checks": 0}

    def watch(parsed):
        if parsed.body is None or not parsed.rows:
            return
        t = parsed.rows[-1][1]
        chunks = int(t // (plan["check_every"] * dt(scene) * units.TIME))
        if chunks <= state["checks"]:
            return
        state["checks"] = chunks
        col = parsed.table()
        kept = col["Time"] >= transient
        stats = statistics.block_average(col[column][kept])
        done = kept.sum() and (col["Time"][kept][-1] - transient) >= 2 * scene.decay_time * units.TIME
        if done and stats["plateau"] and stats["standard_error"] <= target and not stop.exists():
            stop.write_text("standard error reached\n")
        if kept.any():
            say(f"sph: t = {t:8.2f} us, averaging {col['Time'][kept][-1] - transient:7.2f} us: C_L = "
                f"{stats['mean'] / (scene.lift_scale * units.FORCE):+.4f} +- "
                f"{stats['standard_error'] / (scene.lift_scale * units.FORCE):.4f} "
                f"(stops below {scene['lift.standard_error']:g})")
        else:
            say(f"sph: t = {t:8.2f} us, transient until {transient:.2f} us")

    raw = None
    with outcome(record):
        parsed = _execute(run_dir, deck, record, np_ranks, watch, say, stop)
        col = parsed.table()
        kept = col["Time"] >= transient
        stats = statistics.block_average(col[column][kept])
        force = np.array([np.mean(col[f"f_body[1][{k}]"][kept]) for k in (7, 8, 9)]) / units.FORCE
        reached = "averaged" in parsed.markers
        record.message = "" if reached else "end_time reached before lift.standard_error"
        record.counts["body_atoms"] = int(parsed.body[0])
        record.counts["fluid_atoms"] -= int(parsed.body[0])
        record.diagnostics.update({
            "averaging_time_s": float(col["Time"][kept][-1] - transient) / units.TIME if kept.any() else 0.0,
            "transient_s": transient / units.TIME, "standard_error_reached": reached,
            "lift_samples": stats["samples"], "correlation_factor": stats["correlation_factor"],
            "block_plateau": stats["plateau"],
            "body_velocity_m_s": float(np.mean(col["f_body[1][4]"][kept])) / units.VELOCITY,
            "body_spin_rad_s": [float(np.mean(col[f"f_body[1][{k}]"][kept])) * units.TIME for k in (14, 15, 16)],
            "undisturbed_velocity_m_s": scene.undisturbed(scene["particle.center"])[0],
            # the body is free along x and in rotation: what is left of its mean force and torque
            "zero_drag_residual": float(np.mean(col["f_body[1][7]"][kept])) / (scene.lift_scale * units.FORCE),
            "zero_torque_residual": float(np.mean(col[f"f_body[1][{17 + scene.spin_axis}]"][kept]))
            / (scene.lift_scale * units.FORCE * scene.radius * units.LENGTH)})
        raw = {"force": force, "force_error": stats["standard_error"] / units.FORCE,
               "uncertainty": f"SPH: standard error over {record.diagnostics['averaging_time_s'] * 1e6:.0f} us"}
    return record, raw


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
                    density: float = 1000.0, viscosity: float = 1e-3):
    """A held sphere of lattice particles (sites within `radius` of the cube's centre) in a periodic
    cube, fluid driven by a body force until the superficial velocity is steady; (RunRecord, result).

    The cube is one cell of a simple cubic array, so the exact drag is known (core.analytic); the
    result is the radius of the array whose drag matches, next to the nominal and lattice radii.
    The deck's viscosity is calibrated as the scenes' is (Morris' effective viscosity = nominal)."""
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
              "check_every": check, "progress_every": check // 10, "max_chunks": DRAG_MAX_DECAYS, "stop_file": STOP_FILE}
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
        parsed = _execute(run_dir, deck, record, np_ranks, watch, say, stop)
        if "steady" not in parsed.markers:
            raise Failed("sphere drag: the superficial velocity did not settle within the planned steps")
        col = parsed.table()
        last = col["Step"] > col["Step"][-1] - check
        u = float(np.mean(col["c_momentum"][last])) * velocity_scale
        drag = float(np.mean(col["c_drag"][last])) / units.FORCE
        effective = analytic.cubic_array_radius(density * g * cell**3, viscosity, u, cell)
        result = {"radius_m": radius, "effective_radius_m": effective,
                  "lattice_radius_m": (3 * body_atoms / (4 * np.pi)) ** (1 / 3) * dx,
                  "superficial_velocity_m_s": u, "cell_m": cell, "volume_fraction": fraction,
                  # the fluid's body force is all the sphere can balance: a check of steadiness
                  "drag_balance": drag / (record.counts["fluid_atoms"] * mass * g)}
    return record, result


PROBE = """
# xcheck throughput probe: pairs inside the kernel against the pairs the neighbour list holds
compute         inside all coord/atom cutoff ${h}
compute         inside_sum all reduce sum c_inside
run             0
print           "XCHECK pairs inside $(c_inside_sum/2)"
"""
LOOP = re.compile(r"Loop time of (\S+) on \d+ procs for (\d+) steps with (\d+) atoms")
LISTED = re.compile(r"Total # of neighbors = (\d+)")
INSIDE = re.compile(r"^XCHECK pairs inside (\S+)", re.M)


def throughput(scene, run_dir: Path, np_ranks: int = 1, steps: int = 500) -> dict:
    """Atom-steps per second of the scene's own deck over `steps` steps, and the fraction of the
    neighbour list's pairs that fall inside the kernel (the rest is the skin's cost)."""
    writer = {"field": write_field_deck, "rotation": write_rotation_deck, "force": write_lift_deck}[scene.observable]
    deck, lay, _ = writer(scene, run_dir)
    deck.write_text(deck.read_text() + PROBE)
    overrides = ["-var", "check_every", str(steps), "-var", "max_chunks", "1", "-var", "sample_steps", "0"]
    rc = process.run(lammps_command(np_ranks) + ["-in", deck.name, "-log", "log.lammps", "-nocite", *overrides],
                     run_dir, "screen.txt")
    text = (run_dir / "log.lammps").read_text(errors="replace")
    if rc != 0 or not INSIDE.search(text):
        raise Failed(f"throughput probe of {scene.name} failed (see {run_dir / 'log.lammps'})")
    seconds, n_steps, atoms = max(((float(t), int(n), int(a)) for t, n, a in LOOP.findall(text)), key=lambda r: r[1])
    listed, inside = int(LISTED.findall(text)[-1]), float(INSIDE.search(text)[1])
    (run_dir / "field.dump").unlink(missing_ok=True)
    return {"scene": scene.name, "ranks": np_ranks, "atoms": atoms, "steps": n_steps, "seconds": seconds,
            "atom_steps_per_s": n_steps * atoms / seconds, "pairs_listed": listed, "pairs_inside": inside,
            "inside_fraction": inside / listed, "skin_m": NEIGHBOUR_SKIN * h(scene)}


def _write_particles_vtk(path: Path, frame: np.ndarray) -> str:
    """Last snapshot of the fluid particles (scene coordinates, m; velocity, m/s) for ParaView."""
    import pyvista

    cloud = pyvista.PolyData(frame[:, 1:4])
    cloud.point_data["id"] = frame[:, 0].astype(np.int64)
    cloud.point_data["u"] = frame[:, 4]
    cloud.save(str(path))
    return path.name


class Sph(Engine, method="sph"):
    labels = {"field": "SPH (LAMMPS)", "rotation": "SPH (LAMMPS)", "force": "SPH (LAMMPS)"}
    keys = {
        "sph.smoothing_length": key("float", 2e-6, "Lucy kernel cutoff h [m]", positive),
        "sph.spacing": key("float", AUTO, "lattice spacing dx [m] (auto: h/3)", positive),
        "sph.sound_speed_factor": key("float", 10.0, "c0 = factor x the scene's largest velocity",
                                      (lambda v: v >= 1, ">= 1")),
        "sph.dt_factor": key("float", 1.0, "time step as a fraction of the stability limit (up to 10 with "
                             "sph.stress_test)", (lambda v: 0 < v <= 10, "in (0, 1], or (0, 10] with sph.stress_test = true")),
        "sph.stress_test": key("bool", False, "allow time steps above the stability limit, to see the blow-up "
                               "detected (stability sweeps)"),
        "sph.dt": key("float", AUTO, "time step [s] (auto: dt_factor x stability limit)", positive),
        "sph.wall_treatment": key("str", "calibrated", "calibrated: walls moved in by the measured offset; none: "
                                  "stock walls", choices=("calibrated", "none")),
        "sph.viscosity_treatment": key("str", "calibrated", "calibrated: the deck's viscosity divided by the "
                                       "measured effective/nominal ratio of Morris' term at this h/dx; none: as is",
                                       choices=("calibrated", "none")),
        "sph.body_treatment": key("str", "lattice", "lattice: the body is the lattice sites inside the nominal "
                                  "surface; calibrated: inside a surface grown so that the lattice body plus the "
                                  "calibrated body offset (sph_case/body_offset.json) has the nominal size",
                                  choices=("calibrated", "lattice")),
        "sph.body_pairs": key("str", "excluded", "interacting: the pair forces between particles of the rigid body "
                              "are computed (Morris' viscous term then vanishes on each body particle in a rigid "
                              "rotation); excluded: left out (the pressure forces cancel inside a rigid body)",
                              choices=("interacting", "excluded")),
        "sph.periodic_length": key("float", AUTO, "x-length of the SPH box [m] (auto: channel.length with a "
                                   "particle, else 3 h, enough for x-invariant flow)", positive),
        "bench.sph_refinements": key("vector", [1.5, 1.0, 0.75], "bench: SPH spacing and h scaled by these "
                                     "factors (h/dx kept)", (lambda v: len(v) >= 3 and min(v) > 0, "at least three values > 0")),
        "stability.dt_factors": key("vector", [0.5, 1.0, 2.0, 4.0, 8.0], "stability sweep: SPH time steps, as "
                                    "fractions of the stability limit",
                                    (lambda v: len(v) >= 1 and 0 < min(v) and max(v) <= 10, "values in (0, 10]")),
        "stability.sound_speed_factors": key("vector", [5.0, 10.0, 20.0], "stability sweep: c0 / the scene's "
                                             "largest velocity", (lambda v: len(v) >= 1 and min(v) >= 1, "values >= 1")),
        "stability.decay_times": key("float", 3.0, "stability sweep: simulated time of each SPH run, in slowest "
                                     "viscous decay times", positive),
    }

    def check(self, scene) -> None:
        """The SPH path's limits, before it starts: resolution of the smallest gap, the time step,
        the wall calibration's range, and neutral buoyancy (every SPH particle carries the
        fluid's mass)."""
        v, given, errors = scene.values, scene.given, []
        gap, where = scene.smallest_gap
        dx = spacing(scene)
        if scene.observable == "force":
            # body particles sit dx/2 inside the surface, wall particles dx/2 outside the wall plane:
            # beyond a gap of h - dx they are out of each other's kernel (the limit for the wall gap)
            errors += scene.refuse_closer_than(h(scene) - dx, f"the SPH kernel's reach h - dx for sph.smoothing_length = "
                                               f"{h(scene):g} m, sph.spacing = {dx:.4g} m (a body particle would "
                                               "interact with wall particles)")
            gap, where = min((scene.sizes[i], f"channel.{('width', 'height')[i - 1]}") for i in (1, 2))
        if gap / dx < MIN_ACROSS:
            name = "sph.spacing" if "sph.spacing" in given else "sph.smoothing_length"
            errors.append(f"{name} = {v[name]!r}: leaves {gap / dx:.2f} particles across the smallest gap "
                          f"({where}, {gap:.3g} m), allowed: at least {MIN_ACROSS}")
        if dx > h(scene):
            errors.append(f"sph.spacing = {dx!r}: allowed: <= sph.smoothing_length ({h(scene)!r}) so that each "
                          "particle has neighbours")
        if not v["sph.stress_test"] and v["sph.dt_factor"] > 1:
            errors.append(f"sph.dt_factor = {v['sph.dt_factor']!r}: above the stability limit, allowed: in (0, 1] "
                          "(or set sph.stress_test = true to see the blow-up detected)")
        if "sph.dt" in given and v["sph.dt"] > dt_limit(scene) and not v["sph.stress_test"]:
            errors.append(f"sph.dt = {v['sph.dt']!r}: above the stability limit, allowed: <= {dt_limit(scene):.4g} s "
                          f"(min of 0.125 h/c0, {VISCOUS_ACOUSTIC:g} nu/c0^2, 0.031 h^2/nu, 0.18 sqrt(h/g)); "
                          "sph.stress_test = true allows it")
        if periodic_length(scene) < 2 * h(scene) + 2 * SKIN_M:
            errors.append(f"sph.periodic_length = {periodic_length(scene)!r}: allowed: >= 2 h + 1 um "
                          "(kernel and neighbour skin)")
        if (scene.has_particle and v["sph.body_treatment"] == "calibrated"
                and walls.body_offset(h(scene), dx, scene["particle.semi_axes"][1]) is None):
            errors.append(f"sph.body_treatment = 'calibrated': h/dx = {h(scene) / dx:.3g} has no body calibration "
                          f"({walls.BODY_TABLE.name}; `xcheck calibrate-bodies`), allowed: set sph.body_treatment=lattice")
        density = v.get("particle.density", AUTO)
        if scene.has_particle and density != AUTO and density != v["fluid.density"]:
            errors.append(f"particle.density = {density!r}: the SPH path models neutrally buoyant particles only, "
                          f"allowed: auto or {v['fluid.density']!r} (fluid.density)")
        if errors:
            raise SceneError(errors)
        layout(scene)                   # the wall calibration's range

    def run(self, scene, run_dir, np_ranks=1, say=print):
        runner = {"field": run_field, "rotation": run_rotation, "force": run_lift}[scene.observable]
        return runner(scene, run_dir, np_ranks, say)

    def bench_levels(self, scene):
        return [(f"dx{spacing(scene) * f * 1e6:.3g}um",
                 {"sph.spacing": spacing(scene) * f, "sph.smoothing_length": h(scene) * f}, spacing(scene) * f)
                for f in scene["bench.sph_refinements"]]

    def stability_sweep(self, scene):
        return {"column": ("sph.dt_factor", scene["stability.dt_factors"]),
                "row": ("sph.sound_speed_factor", scene["stability.sound_speed_factors"]),
                "fixed": {"sph.stress_test": True, "run.end_time": scene["stability.decay_times"] * scene.decay_time},
                "note": f"Each run: {scene['stability.decay_times']:g} slowest decay times; a blow-up is detected by "
                        "the deck's fix halt (fluid density spread past 10% or a lost atom) or NaN in the thermo "
                        "output. The time step is a multiple of the stability limit min(0.125 h/c0, 2.5 nu/c0^2, "
                        "0.031 h^2/nu, 0.18 sqrt(h/g)); the sound speed a multiple of the scene's largest velocity."}
