"""SPH path: scene -> LAMMPS deck (units micro) -> `lmp` from the PyPI wheel -> results.

Two decks, each an ordinary LAMMPS input with a header of LAMMPS variables computed here and
written into the run folder so that a LAMMPS user can read or rerun it:
- `channel.lmp` (duct, and the wall calibration's plates): loops until the flow is steady
  (`run.steady_tolerance`), then samples the velocity field;
- `couette.lmp` (a rigid spheroid between moving plates): turns until this module, watching
  the log, has seen the half orbits the scene asks for and writes the deck's stop file.
Both halt on a blow-up; this module classifies the outcome from the log.
"""
from __future__ import annotations

import math
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sph_case import walls
from xcheck import units
from xcheck.record import RunRecord
from xcheck.scene import AUTO, InputError

CHANNEL_DECK = Path(__file__).with_name("channel.lmp")
COUETTE_DECK = Path(__file__).with_name("couette.lmp")
STOP_FILE = "xcheck.stop"
ORBIT_SAMPLES = 400             # thermo rows per Jeffery period
BLOWUP_DENSITY_SPREAD = 0.1     # (rho_max - rho_min)/rho0 far past weak compressibility (~Ma^2)
NEIGHBOUR_SKIN = 0.25           # fraction of h
SAMPLE_DECAYS = 0.5             # averaging window after steady state, in slowest decay times
SAMPLE_FRAMES = 5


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
    def fluid_atoms(self):
        return self.x.fluid_layers * self.y.fluid_layers * self.z.fluid_layers

    @property
    def atoms(self):
        return (self.x.fluid_layers * (self.y.fluid_layers + 2 * self.y.wall_layers)
                * (self.z.fluid_layers + 2 * self.z.wall_layers))


def layout(scene, plates: bool = False) -> Layout:
    """Lattice of the scene's channel; `plates` drops the side walls (y periodic over the short
    SPH box), for the calibration; a Couette cell is periodic over the scene's width."""
    um = units.LENGTH
    h, dx = scene.h * um, scene.spacing * um
    offset = walls.offset(scene.h, scene.spacing) * um if scene["sph.wall_treatment"] == "calibrated" else 0.0
    if plates:
        y = periodic_direction(scene.sph_periodic_length * um, dx)
    elif scene.couette:
        y = periodic_direction(scene["channel.width"] * um, dx)
    else:
        y = walled_direction(scene["channel.width"] * um, dx, h, offset)
    return Layout(periodic_direction(scene.sph_periodic_length * um, dx), y,
                  walled_direction(scene["channel.height"] * um, dx, h, offset), offset)


def check(scene) -> None:
    """What only the SPH path can judge, before it starts: the wall calibration's range, and the
    particle's density (every SPH particle here carries the fluid's mass)."""
    layout(scene)
    density = scene.get("particle.density", AUTO)
    if scene.has_particle and density != AUTO and density != scene["fluid.density"]:
        raise InputError(f"particle.density = {density!r}: the SPH path models neutrally buoyant "
                         f"particles only, allowed: auto or {scene['fluid.density']!r} (fluid.density)")


def particle_mass(scene, lay: Layout) -> float:
    """Mass of one SPH particle (fluid, wall or body: all neutrally buoyant) [pg]."""
    return scene["fluid.density"] * units.DENSITY * lay.x.spacing * lay.y.spacing * lay.z.spacing


def deck_header(scene, lay: Layout, steps: dict[str, int], extra: dict[str, str]) -> str:
    rho0 = scene["fluid.density"] * units.DENSITY
    values = dict(lay.deck_variables())
    values.update(extra)
    values.update({
        "particle_mass": f"{particle_mass(scene, lay):.10g}",
        "rho0": f"{rho0:.10g}",
        "c0": f"{scene.sound_speed * units.VELOCITY:.10g}",
        "mu": f"{scene['fluid.viscosity'] * units.VISCOSITY:.10g}",
        "h": f"{scene.h * units.LENGTH:.10g}",
        "skin": f"{NEIGHBOUR_SKIN * scene.h * units.LENGTH:.10g}",
        "dt": f"{scene.dt * units.TIME:.10g}",
        "max_spread": f"{BLOWUP_DENSITY_SPREAD:g}",
    })
    values.update({k: str(v) for k, v in steps.items()})
    lines = [f"# scene {scene.name}: written by xcheck; SI values converted to units micro",
             f"# wall offset {lay.offset_um:.4f} um ({scene['sph.wall_treatment']} walls)"]
    lines += [f"variable        {k} index {v}" for k, v in values.items()]
    return "\n".join(lines) + "\n\n"


def step_plan(scene) -> dict[str, int]:
    """Duct: check steadiness once per slowest decay time, progress ten times as often.
    Couette: a thermo row every 1/ORBIT_SAMPLES of the Jeffery period, a stop check every ten."""
    interval = scene.jeffery_period / ORBIT_SAMPLES * 10 if scene.couette else scene.decay_time
    progress = max(1, math.ceil(interval / scene.dt) // 10)
    check = progress * 10
    plan = {"check_every": check, "progress_every": progress,
            "max_chunks": max(2, math.ceil(scene.end_time / (check * scene.dt)))}
    if not scene.couette:
        sample_every = max(1, round(SAMPLE_DECAYS * scene.decay_time / scene.dt / (SAMPLE_FRAMES - 1)))
        plan.update(sample_every=sample_every, sample_steps=sample_every * (SAMPLE_FRAMES - 1))
    return plan


def lammps_command(np_ranks: int) -> list[str]:
    bindir = Path(sys.executable).parent
    lmp = str(bindir / "lmp") if (bindir / "lmp").exists() else shutil.which("lmp")
    if lmp is None:
        raise FileNotFoundError("lmp not found: install the PyPI lammps wheel (make setup)")
    if np_ranks == 1:
        return [lmp]
    mpirun = str(bindir / "mpirun") if (bindir / "mpirun").exists() else "mpirun"
    return [mpirun, "-np", str(np_ranks), lmp]


CHECK = re.compile(r"^XCHECK check time (\S+) u_mean (\S+) previous (\S+)")
HALT = re.compile(r"Fix halt condition for fix-id blowup met on step \d+ with value (\S+)")
BODY = re.compile(r"^XCHECK body atoms (\S+) inertia (\S+) (\S+) (\S+)")


def _thermo(lines: list[str]) -> tuple[list[str], np.ndarray]:
    """Thermo columns (from the last header) and every numeric row under a header of that width."""
    columns, rows = [], []
    for line in lines:
        fields = line.split()
        if fields[:2] == ["Step", "Time"]:
            columns = fields
        elif columns and len(fields) == len(columns):
            try:
                rows.append([float(v) for v in fields])
            except ValueError:
                pass
    return columns, np.array(rows) if rows else np.zeros((0, max(len(columns), 1)))


def parse_log(text: str) -> dict:
    """Thermo table and the deck's own markers.

    Markers are matched as whole lines: the log also echoes the `print` commands that make them.
    """
    lines = [line.strip() for line in text.splitlines()]
    columns, rows = _thermo(lines)
    checks = [tuple(float(v) for v in m.groups()) for m in map(CHECK.match, lines) if m]
    body = next((tuple(float(v) for v in m.groups()) for m in map(BODY.match, lines) if m), None)
    return {"columns": columns, "rows": rows, "checks": checks, "body": body,
            "errors": [line for line in lines if line.startswith("ERROR")],
            "steady": "XCHECK steady" in lines, "orbit": "XCHECK orbit" in lines, "done": "XCHECK done" in lines,
            "halted": next((int(float(m[1])) for m in map(HALT.search, lines) if m), 0),
            "lost": any("Lost atoms" in line for line in lines), "wall_time": _total_wall_time(text)}


def _total_wall_time(text: str) -> float:
    m = re.search(r"Total wall time: (\d+):(\d+):(\d+)", text)
    return int(m[1]) * 3600 + int(m[2]) * 60 + int(m[3]) if m else math.nan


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


def _progress(parsed: dict, scene, say) -> None:
    t, u, prev = parsed["checks"][-1]
    change = abs(u - prev) / abs(u) if prev and u else math.nan
    say(f"sph: t = {t:8.2f} us ({t / (scene.end_time * units.TIME):4.0%} of end_time), "
        f"u_mean = {u:.4f} m/s, change over one decay time {change:.2e} "
        f"(steady below {scene['run.steady_tolerance']:g})")


def _new_record(scene, lay: Layout, plan: dict, np_ranks: int, deck_name: str) -> RunRecord:
    record = RunRecord(method="sph", ranks=np_ranks,
                       counts={"atoms": lay.atoms, "fluid_atoms": lay.fluid_atoms},
                       files={"deck": deck_name, "log": "log.lammps", "screen": "screen.txt"})
    record.diagnostics.update({"wall_offset_m": lay.offset_um / units.LENGTH, "steps_planned": plan,
                               "dt_s": scene.dt, "sound_speed_m_s": scene.sound_speed,
                               "spacing_m": [lay.x.spacing / units.LENGTH, lay.y.spacing / units.LENGTH,
                                             lay.z.spacing / units.LENGTH]})
    return record


def _execute(scene, run_dir: Path, deck: Path, record: RunRecord, np_ranks: int, watch, say) -> dict | None:
    """Run `deck` in run_dir, calling watch(parsed log) as it grows; classify the outcome.

    Returns the parsed log, or None if the run was interrupted (record says so).
    """
    log = run_dir / "log.lammps"
    say(f"sph: {record.counts['atoms']} atoms ({record.counts['fluid_atoms']} fluid), "
        f"dt = {scene.dt * units.TIME:.4g} us, {np_ranks} rank(s), log {log}")
    start = time.perf_counter()
    with open(run_dir / "screen.txt", "w") as screen:
        proc = subprocess.Popen(lammps_command(np_ranks) + ["-in", deck.name, "-log", log.name, "-nocite"],
                                cwd=run_dir, stdout=screen, stderr=subprocess.STDOUT)
        try:
            while proc.poll() is None:
                time.sleep(0.5)
                if log.exists():
                    watch(parse_log(log.read_text(errors="replace")))
        except KeyboardInterrupt:
            proc.terminate()
            proc.wait()
            record.status, record.message = "interrupted", "interrupted by the user; logs kept"
            record.wall_time_s = time.perf_counter() - start
            return None
    record.wall_time_s = time.perf_counter() - start
    parsed = parse_log(log.read_text(errors="replace") if log.exists() else "")
    _classify(record, parsed, proc.returncode, run_dir)
    return parsed


def run(scene, run_dir: Path, np_ranks: int = 1, plates: bool = False, say=print):
    """Steady channel flow; return (RunRecord, samples) with samples in scene coordinates."""
    lay = layout(scene, plates)
    plan = step_plan(scene)
    deck = run_dir / "in.channel.lmp"
    extra = {"g": f"{scene.body_force * units.ACCELERATION:.10g}",
             "steady_tolerance": f"{scene['run.steady_tolerance']:g}", "dump_file": "field.dump"}
    deck.write_text(deck_header(scene, lay, plan, extra) + CHANNEL_DECK.read_text())
    record = _new_record(scene, lay, plan, np_ranks, deck.name)
    seen = [0]

    def watch(parsed):
        if len(parsed["checks"]) > seen[0]:
            seen[0] = len(parsed["checks"])
            _progress(parsed, scene, say)

    parsed = _execute(scene, run_dir, deck, record, np_ranks, watch, say)
    if parsed is None or record.status != "ok":
        return record, None
    record.diagnostics["steady"] = parsed["steady"]
    if not parsed["steady"]:
        record.message = "end_time reached before steady state"
    dump = run_dir / "field.dump"
    frames = read_dump(dump)
    samples = np.vstack(frames)
    samples[:, 1:4] = (samples[:, 1:4] - [lay.x.shift, lay.y.shift, lay.z.shift]) / units.LENGTH
    samples[:, 4] /= units.VELOCITY
    record.counts["sample_frames"] = len(frames)
    if "sph_particles" in scene["outputs.write"]:
        record.files["sph_particles"] = _write_particles_vtk(run_dir / "particles.vtp", samples[-len(frames[-1]):])
    dump.unlink()           # an intermediate: the scene asked only for what is written above
    return record, {"points": samples[:, 2:4], "u": samples[:, 4]}


def run_couette(scene, run_dir: Path, np_ranks: int = 1, say=print):
    """A spheroid turning in Couette flow; return (RunRecord, rotation) with rotation in SI:
    t, phi (major-axis angle in the x-z plane, unwrapped), rate (dphi/dt from the body's
    angular velocity), centre (unwrapped centre of mass)."""
    from comparison import rotation as rot

    lay = layout(scene)
    plan = step_plan(scene)
    um = units.LENGTH
    a, b, _ = (v * um for v in scene["particle.semi_axes"])
    axis = np.asarray(scene["particle.axis"], float)
    axis /= np.linalg.norm(axis)
    centre = np.asarray(scene["particle.center"]) * um + [lay.x.shift, lay.y.shift, lay.z.shift]
    extra = {"body_x": f"{centre[0]:.10g}", "body_y": f"{centre[1]:.10g}", "body_z": f"{centre[2]:.10g}",
             "axis_x": f"{axis[0]:.10g}", "axis_y": f"{axis[1]:.10g}", "axis_z": f"{axis[2]:.10g}",
             "body_a": f"{a:.10g}", "body_b": f"{b:.10g}",
             "shear_rate": f"{scene['flow.shear_rate'] / units.TIME:.10g}",
             "z_mid": f"{scene['channel.height'] / 2 * um + lay.z.shift:.10g}",
             "plate_speed": f"{scene.u_max * units.VELOCITY:.10g}", "stop_file": STOP_FILE}
    deck = run_dir / "in.couette.lmp"
    deck.write_text(deck_header(scene, lay, plan, extra) + COUETTE_DECK.read_text())
    record = _new_record(scene, lay, plan, np_ranks, deck.name)
    turn = scene["run.half_orbits"] * np.pi
    stop = run_dir / STOP_FILE
    shown = [0.0]

    def orientation(parsed):
        col = {name: parsed["rows"][:, i] for i, name in enumerate(parsed["columns"])}
        quats = np.column_stack([col[f"f_body[1][{k}]"] for k in (10, 11, 12, 13)])
        return col, rot.flow_gradient_angle(rot.major_axis(quats, parsed["body"][1:]))

    def watch(parsed):
        if parsed["body"] is None or len(parsed["rows"]) < 2 or stop.exists():
            return
        col, phi = orientation(parsed)
        turned = phi[0] - phi[-1]
        if turned >= turn:
            stop.write_text("half orbits done\n")    # the deck checks for it after each chunk
        t = col["Time"][-1]
        if t - shown[0] >= 0.1 * scene.jeffery_period * units.TIME or turned >= turn:
            shown[0] = t
            say(f"sph: t = {t:9.2f} us, axis turned {np.degrees(turned):6.1f} of {np.degrees(turn):.0f} deg "
                f"(Jeffery: {scene['run.half_orbits'] * scene.jeffery_period / 2 * units.TIME:.1f} us)")

    parsed = _execute(scene, run_dir, deck, record, np_ranks, watch, say)
    stop.unlink(missing_ok=True)
    if parsed is None or record.status != "ok":
        return record, None
    if not parsed["orbit"]:
        record.message = "end_time reached before the half orbits"
    col, phi = orientation(parsed)
    n_body, *inertia = parsed["body"]
    mass = n_body * particle_mass(scene, lay)
    b_lat = math.sqrt(2.5 * min(inertia) / mass)
    a_lat = math.sqrt(5 * np.mean(sorted(inertia)[1:]) / mass - b_lat**2)
    record.counts["body_atoms"] = int(n_body)
    record.counts["fluid_atoms"] -= int(n_body)          # the body was carved out of the fluid lattice
    record.diagnostics.update({"aspect_ratio_lattice": a_lat / b_lat,
                               "body_semi_axes_lattice_m": [a_lat / um, b_lat / um]})
    image = np.column_stack([col[f"f_body[1][{k}]"] for k in (26, 27, 28)])
    box = np.array([lay.x.box, lay.y.box, lay.z.box])
    com = np.column_stack([col[f"f_body[1][{k}]"] for k in (1, 2, 3)]) + image * box
    return record, {"t": col["Time"] / units.TIME, "phi": phi, "rate": -col["f_body[1][15]"] * units.TIME,
                    "centre": (com - [lay.x.shift, lay.y.shift, lay.z.shift]) / um}


def _write_particles_vtk(path: Path, frame: np.ndarray) -> str:
    """Last snapshot of the fluid particles (scene coordinates, m; velocity, m/s) for ParaView."""
    import pyvista

    cloud = pyvista.PolyData(frame[:, 1:4])
    cloud.point_data["id"] = frame[:, 0].astype(np.int64)
    cloud.point_data["u"] = frame[:, 4]
    cloud.save(str(path))
    return path.name


def _classify(record: RunRecord, parsed: dict, returncode: int, run_dir: Path) -> None:
    rows, columns = parsed["rows"], parsed["columns"]
    if len(rows):
        col = {name: rows[:, i] for i, name in enumerate(columns)}
        rho_min, rho_max = col["c_rho_min"], col["c_rho_max"]
        record.diagnostics.update({
            "steps": int(col["Step"][-1]), "simulated_time_s": col["Time"][-1] / units.TIME,
            "density_min": float(rho_min.min()), "density_max": float(rho_max.max()),
            "density_spread": float(np.max(rho_max - rho_min) / rho_max[0]),
            "lost_atoms": int(col["Atoms"][0] - col["Atoms"][-1])})
    record.diagnostics["lammps_wall_time_s"] = parsed["wall_time"]
    nan = bool(len(rows)) and not np.all(np.isfinite(rows))
    if parsed["halted"] or parsed["lost"] or nan:
        symptoms = []
        if parsed["halted"] & 1:
            symptoms.append(f"density spread past {BLOWUP_DENSITY_SPREAD:g}")
        if parsed["halted"] & 2 or parsed["lost"]:
            symptoms.append("lost atoms")
        if nan:
            symptoms.append("NaN in thermo output")
        step = record.diagnostics.get("steps", 0)
        record.status = "unstable"
        record.message = f"blow-up detected after step {step}: {', '.join(symptoms)}; no field written"
        (run_dir / "field.dump").unlink(missing_ok=True)
    elif returncode != 0 or not parsed["done"]:
        last = parsed["errors"][-1] if parsed["errors"] else f"lmp exited with status {returncode}"
        record.status, record.message = "failed", last
