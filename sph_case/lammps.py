"""Running `lmp` from the PyPI wheel on a deck, and reading its log as it is written.

`execute` runs a deck in its run folder (with `lmp`, or through `sph_case.remesh` where the
deck is remeshed: `deck_command`) and feeds each new log line to a
`LogParser` and to the caller's watcher (which may write the deck's stop file); `classify` turns the
log into the record's diagnostics and status (a blow-up is Unstable, a failed command Failed).
"""
from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import numpy as np

from core import process, units
from core.record import Failed, RunRecord, Unstable
from sph_case.deck import (BLOWUP_DENSITY_SPREAD, Layout, deck_viscosity, dt, dt_limit, periodic_length,
                           sound_speed)
from sph_case.plugin import lmp_executable

# --- the log ---------------------------------------------------------------------------------------
CHECK = re.compile(r"^XCHECK check time (\S+) u_mean (\S+) previous (\S+)")
HALT = re.compile(r"Fix halt condition for fix-id blowup met on step \d+ with value (\S+)")
BODY = re.compile(r"^XCHECK body atoms (\S+) inertia (\S+) (\S+) (\S+)")
WALL = re.compile(r"Total wall time: (\d+):(\d+):(\d+)")
REGULARISE = re.compile(r"^XCHECK regularise calls (\S+) seconds (\S+) of (\S+)")
REMESHED = re.compile(r"^XCHECK remeshed fluid_vx (\S+) (\S+) seconds (\S+) body_atoms (\S+) centre_jump (\S+)")
REMESHED_DECK = re.compile(r"^variable\s+remesh_chunks\s+index\s+[1-9]", re.M)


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
        self.regularise: dict = {}
        self.remeshes: list[tuple] = []         # the fluid's mean velocity before and after, seconds taken, the
                                                # body's atoms after, its centre's move [um]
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
                elif m := REMESHED.match(line):
                    self.remeshes.append(tuple(float(v) for v in m.groups()))
                elif m := REGULARISE.match(line):
                    self.regularise = {"regularise_calls": int(float(m[1])), "regularise_seconds": float(m[2]),
                                       "regularise_share": float(m[2]) / max(float(m[3]), 1e-9)}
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

    def table(self) -> dict[str, np.ndarray]:
        """The thermo rows by column, each step once: a run's first row repeats the step the run
        before it ended on (a remesh's setup and `run 0` add two more), and counted again it would
        weigh a mean; the last row of a step is kept."""
        rows = np.array(self.rows) if self.rows else np.zeros((0, len(self.columns)))
        if len(rows):
            steps = rows[:, self.columns.index("Step")]
            rows = rows[np.r_[steps[1:] != steps[:-1], True]]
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
    record.diagnostics.update(parsed.regularise)
    if parsed.remeshes:
        record.diagnostics["remeshes"] = len(parsed.remeshes)
        record.diagnostics["remesh_fluid_velocity_change"] = max(abs(r[1] / r[0] - 1) for r in parsed.remeshes)
        record.diagnostics["remesh_body_atoms"] = [int(min(r[3] for r in parsed.remeshes)), int(max(r[3] for r in parsed.remeshes))]
        record.diagnostics["remesh_centre_jump_m"] = max(r[4] for r in parsed.remeshes) / units.LENGTH
        record.diagnostics["remesh_seconds"] = sum(r[2] for r in parsed.remeshes)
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
    return _on_ranks(np_ranks, [lmp_executable()])


def _on_ranks(np_ranks: int, command: list[str]) -> list[str]:
    if np_ranks == 1:
        return command
    bindir = Path(sys.executable).parent
    mpirun = str(bindir / "mpirun") if (bindir / "mpirun").exists() else "mpirun"
    return [mpirun, "-np", str(np_ranks), *command]


def deck_command(deck: Path, np_ranks: int, overrides: tuple[str, ...] = ()) -> list[str]:
    """The command that runs `deck` in its folder (with LAMMPS command-line `overrides`, e.g. -var):
    `lmp`, or the remesh driver for a remeshed deck (it puts the particles back on their lattice
    between the deck's runs)."""
    if REMESHED_DECK.search(deck.read_text()):
        # one thread per rank: numpy's thread pool left to its default slows the ranks by 15% (measured)
        return _on_ranks(np_ranks, ["env", "OMP_NUM_THREADS=1", "OPENBLAS_NUM_THREADS=1", sys.executable, "-m", "mpi4py",
                                    "-m", "sph_case.remesh", deck.name, *overrides])
    return lammps_command(np_ranks) + ["-in", deck.name, "-log", "log.lammps", "-nocite", *overrides]


def new_record(scene, lay: Layout, plan: dict, np_ranks: int, deck_name: str) -> RunRecord:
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


def execute(run_dir: Path, deck: Path, record: RunRecord, np_ranks: int, watch, say,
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
        returncode = process.run(deck_command(deck, np_ranks), run_dir, "screen.txt", watch=feed,
                                 watch_log="log.lammps")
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

