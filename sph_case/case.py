"""SPH path: scene -> LAMMPS deck (units micro) -> `lmp` from the PyPI wheel -> particle samples.

The deck is `channel.lmp` with a header of LAMMPS variables computed here, written into the
run folder so that a LAMMPS user can read or rerun it. The deck itself loops until the flow is
steady (see `run.steady_tolerance`) and halts on a blow-up; this module watches its log to show
progress and to classify the outcome.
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

DECK = Path(__file__).with_name("channel.lmp")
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
    """Lattice of the scene's channel; `plates` drops the side walls (y periodic), for calibration."""
    um = units.LENGTH
    h, dx = scene.h * um, scene.spacing * um
    offset = walls.offset(scene.h, scene.spacing) * um if scene["sph.wall_treatment"] == "calibrated" else 0.0
    y = periodic_direction(scene.sph_periodic_length * um, dx) if plates else \
        walled_direction(scene["channel.width"] * um, dx, h, offset)
    return Layout(periodic_direction(scene.sph_periodic_length * um, dx), y,
                  walled_direction(scene["channel.height"] * um, dx, h, offset), offset)


def deck_header(scene, lay: Layout, steps: dict[str, int]) -> str:
    rho0 = scene["fluid.density"] * units.DENSITY
    values = dict(lay.deck_variables())
    values.update({
        "particle_mass": f"{rho0 * lay.x.spacing * lay.y.spacing * lay.z.spacing:.10g}",
        "rho0": f"{rho0:.10g}",
        "c0": f"{scene.sound_speed * units.VELOCITY:.10g}",
        "mu": f"{scene['fluid.viscosity'] * units.VISCOSITY:.10g}",
        "h": f"{scene.h * units.LENGTH:.10g}",
        "skin": f"{NEIGHBOUR_SKIN * scene.h * units.LENGTH:.10g}",
        "g": f"{scene.body_force * units.ACCELERATION:.10g}",
        "dt": f"{scene.dt * units.TIME:.10g}",
        "max_spread": f"{BLOWUP_DENSITY_SPREAD:g}",
        "steady_tolerance": f"{scene['run.steady_tolerance']:g}",
        "dump_file": "field.dump",
    })
    values.update({k: str(v) for k, v in steps.items()})
    lines = [f"# scene {scene.name}: written by xcheck; SI values converted to units micro",
             f"# wall offset {lay.offset_um:.4f} um ({scene['sph.wall_treatment']} walls)"]
    lines += [f"variable        {k} index {v}" for k, v in values.items()]
    return "\n".join(lines) + "\n\n"


def step_plan(scene) -> dict[str, int]:
    """Check steadiness once per slowest decay time; show progress ten times as often."""
    check = max(10, math.ceil(scene.decay_time / scene.dt))
    progress = max(1, check // 10)
    check = progress * 10
    sample_every = max(1, round(SAMPLE_DECAYS * scene.decay_time / scene.dt / (SAMPLE_FRAMES - 1)))
    return {"check_every": check, "progress_every": progress,
            "max_chunks": max(2, math.ceil(scene.end_time / (check * scene.dt))),
            "sample_every": sample_every, "sample_steps": sample_every * (SAMPLE_FRAMES - 1)}


def lammps_command(np_ranks: int) -> list[str]:
    bindir = Path(sys.executable).parent
    lmp = str(bindir / "lmp") if (bindir / "lmp").exists() else shutil.which("lmp")
    if lmp is None:
        raise FileNotFoundError("lmp not found: install the PyPI lammps wheel (make setup)")
    if np_ranks == 1:
        return [lmp]
    mpirun = str(bindir / "mpirun") if (bindir / "mpirun").exists() else "mpirun"
    return [mpirun, "-np", str(np_ranks), lmp]


THERMO = re.compile(r"^\s*(\d+)\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)\s+(\d+)\s*$")
CHECK = re.compile(r"^XCHECK check time (\S+) u_mean (\S+) previous (\S+)")
HALT = re.compile(r"Fix halt condition for fix-id blowup met on step \d+ with value (\S+)")


def parse_log(text: str) -> dict:
    """Thermo rows (step, time, u_mean, rho_min, rho_max, atoms) and the deck's own markers.

    Markers are matched as whole lines: the log also echoes the `print` commands that make them.
    """
    lines = [line.strip() for line in text.splitlines()]
    rows = [tuple(float(v) for v in m.groups()) for m in map(THERMO.match, lines) if m]
    checks = [tuple(float(v) for v in m.groups()) for m in map(CHECK.match, lines) if m]
    return {"rows": rows, "checks": checks, "errors": [line for line in lines if line.startswith("ERROR")],
            "steady": "XCHECK steady" in lines, "done": "XCHECK done" in lines,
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
    if not parsed["checks"]:
        return
    t, u, prev = parsed["checks"][-1]
    change = abs(u - prev) / abs(u) if prev and u else math.nan
    say(f"sph: t = {t:8.2f} us ({t / (scene.end_time * units.TIME):4.0%} of end_time), "
        f"u_mean = {u:.4f} m/s, change over one decay time {change:.2e} "
        f"(steady below {scene['run.steady_tolerance']:g})")


def run(scene, run_dir: Path, np_ranks: int = 1, plates: bool = False, say=print):
    """Run the deck in `run_dir`; return (RunRecord, samples) with samples in scene coordinates."""
    lay = layout(scene, plates)
    plan = step_plan(scene)
    deck = run_dir / "in.channel.lmp"
    deck.write_text(deck_header(scene, lay, plan) + DECK.read_text())
    record = RunRecord(method="sph", ranks=np_ranks,
                       counts={"atoms": lay.atoms, "fluid_atoms": lay.fluid_atoms},
                       files={"deck": deck.name, "log": "log.lammps", "screen": "screen.txt"})
    record.diagnostics.update({"wall_offset_m": lay.offset_um / units.LENGTH, "steps_planned": plan,
                               "dt_s": scene.dt, "sound_speed_m_s": scene.sound_speed,
                               "spacing_m": [lay.x.spacing / units.LENGTH, lay.y.spacing / units.LENGTH,
                                             lay.z.spacing / units.LENGTH]})
    log = run_dir / "log.lammps"
    say(f"sph: {lay.atoms} atoms ({lay.fluid_atoms} fluid), dt = {scene.dt * units.TIME:.4g} us, "
        f"{np_ranks} rank(s), log {log}")
    start = time.perf_counter()
    seen = 0
    with open(run_dir / "screen.txt", "w") as screen:
        proc = subprocess.Popen(lammps_command(np_ranks) + ["-in", deck.name, "-log", log.name, "-nocite"],
                                cwd=run_dir, stdout=screen, stderr=subprocess.STDOUT)
        try:
            while proc.poll() is None:
                time.sleep(0.5)
                if log.exists():
                    parsed = parse_log(log.read_text(errors="replace"))
                    if len(parsed["checks"]) > seen:
                        seen = len(parsed["checks"])
                        _progress(parsed, scene, say)
        except KeyboardInterrupt:
            proc.terminate()
            proc.wait()
            record.status, record.message = "interrupted", "interrupted by the user; logs kept"
            record.wall_time_s = time.perf_counter() - start
            return record, None
    record.wall_time_s = time.perf_counter() - start
    parsed = parse_log(log.read_text(errors="replace") if log.exists() else "")
    _classify(record, parsed, proc.returncode, run_dir)
    if record.status != "ok":
        return record, None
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


def _write_particles_vtk(path: Path, frame: np.ndarray) -> str:
    """Last snapshot of the fluid particles (scene coordinates, m; velocity, m/s) for ParaView."""
    import pyvista

    cloud = pyvista.PolyData(frame[:, 1:4])
    cloud.point_data["id"] = frame[:, 0].astype(np.int64)
    cloud.point_data["u"] = frame[:, 4]
    cloud.save(str(path))
    return path.name


def _classify(record: RunRecord, parsed: dict, returncode: int, run_dir: Path) -> None:
    rows = np.array(parsed["rows"]) if parsed["rows"] else np.zeros((0, 6))
    if len(rows):
        record.diagnostics.update({
            "steps": int(rows[-1, 0]), "simulated_time_s": rows[-1, 1] / units.TIME,
            "density_min": float(rows[:, 3].min()), "density_max": float(rows[:, 4].max()),
            "density_spread": float(np.max((rows[:, 4] - rows[:, 3]))) / max(rows[0, 3], 1e-30),
            "lost_atoms": int(rows[0, 5] - rows[-1, 5])})
    record.diagnostics["steady"] = parsed["steady"]
    record.diagnostics["lammps_wall_time_s"] = parsed["wall_time"]
    nan = len(rows) and not np.all(np.isfinite(rows[:, 1:]))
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
    elif not parsed["steady"]:
        record.message = "end_time reached before steady state"
