"""SPH observable "trajectory": a free body carried down the duct (`migration.lmp`).

The deck runs in chunks; after each, this module (watching the log) asks the scene whether its
focusing criterion holds on the samples so far and, if so, writes the stop file. The deck writes
a checkpoint (restart file) every migration.checkpoint_interval; `run(..., resume=True)` continues
a killed run from the newest complete one in the same folder, the earlier logs kept beside it.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from core import orientation, units
from core.record import outcome
from core.scene import InputError, particle_extents
from sph_case.bodies import body_centre, body_variables, record_body
from sph_case.deck import STOP_FILE, Layout, deck_header, dt, layout, remesh_chunks, remeshed_chunk, start_profile
from sph_case.lammps import LogParser, execute, new_record, parse_log

MIGRATION_DECK = Path(__file__).with_name("migration.lmp")
CHECKPOINT = re.compile(r"^checkpoint\.(\d+)\.restart$")
CHECKS_PER_WINDOW = 8           # focusing checks per focus window (the stop comes within 1/8 window)
KEPT_CHECKPOINTS = 2


def run_plan(scene) -> dict:
    """The deck's steps: between samples, between focusing checks (a chunk), between checkpoints, chunks."""
    step = dt(scene)
    sample = max(1, round(scene.sample_interval / step))
    check = remeshed_chunk(scene, sample * max(1, round(scene.focus_window / CHECKS_PER_WINDOW / step / sample)), sample)
    return {"check_every": check, "progress_every": sample,
            "restart_every": check * max(1, round(scene.checkpoint_interval / (check * step))),
            "max_chunks": max(2, math.ceil(scene.end_time / (check * step))), "remesh_chunks": remesh_chunks(scene, check)}


def write_deck(scene, run_dir: Path, restart_from: str = "none") -> tuple[Path, Layout, dict]:
    lay, plan = layout(scene), run_plan(scene)
    if scene["migration.release"] == "undisturbed":
        velocity, spin = scene.undisturbed(scene["particle.center"])
    else:
        velocity, spin = 0.0, np.zeros(3)
    extra = {**body_variables(scene, lay), "g": f"{scene.body_force * units.ACCELERATION:.10g}",
             "body_u": f"{velocity * units.VELOCITY:.10g}", "omega_y": f"{spin[1] / units.TIME:.10g}",
             "omega_z": f"{spin[2] / units.TIME:.10g}", "start_profile": start_profile(scene, lay, False),
             "stop_file": STOP_FILE, "restart_from": restart_from, "resuming": str(int(restart_from != "none"))}
    deck = run_dir / "in.migration.lmp"
    deck.write_text(deck_header(scene, lay, plan, extra) + MIGRATION_DECK.read_text())
    return deck, lay, plan


def checkpoints(run_dir: Path) -> list[tuple[int, Path]]:
    """(step, path) of the checkpoints in a run folder, oldest first."""
    if not Path(run_dir).is_dir():
        return []
    found = [(int(m[1]), p) for p in Path(run_dir).iterdir() if (m := CHECKPOINT.match(p.name))]
    return sorted(found)


def newest_checkpoint(run_dir: Path) -> tuple[int, Path] | None:
    """The newest complete checkpoint: one smaller than the one before it was cut off while written."""
    found = checkpoints(run_dir)
    if len(found) >= 2 and found[-1][1].stat().st_size < found[-2][1].stat().st_size:
        return found[-2]
    return found[-1] if found else None


def resumable_checkpoint(scene, run_dir: Path) -> tuple[int, Path] | None:
    """newest_checkpoint, refused (before anything in the folder is touched) where this scene's deck
    cannot go on from it: at or beyond its last chunk, or off its chunks (a deck of other chunks)."""
    found = newest_checkpoint(run_dir)
    if found is None:
        return None
    plan, step = run_plan(scene), dt(scene)
    if found[0] % plan["check_every"]:
        raise InputError(f"--resume: {found[1].name} is not at the end of one of this scene's {plan['check_every']}-step "
                         "chunks (a run of another sph.remesh_every or migration.* interval): choose another --out")
    if found[0] >= plan["max_chunks"] * plan["check_every"]:
        raise InputError(f"run.end_time = {scene.end_time:g}: its checkpoint {found[1].name} is at "
                         f"{found[0] * step:.6g} s already; resume with a run.end_time beyond "
                         f"{(found[0] + plan['check_every']) * step:.6g} s")
    return found


def _series(parsed: LogParser, lay: Layout, rho0: float, before_step: float = math.inf) -> dict:
    """The trajectory in SI from a parsed log's rows (each step once; rows before `before_step` only)."""
    col = parsed.table()
    col = {k: v[col["Step"] < before_step] for k, v in col.items()}
    q = np.column_stack([col[f"f_body[1][{k}]"] for k in (10, 11, 12, 13)])
    return {"t": col["Time"] / units.TIME, "centre": body_centre(col, lay),
            "velocity": np.column_stack([col[f"f_body[1][{k}]"] for k in (4, 5, 6)]) / units.VELOCITY,
            "quaternion": q, "axis": orientation.major_axis(q, parsed.body[1:]) if len(q) else np.zeros((0, 3)),
            "omega": np.column_stack([col[f"f_body[1][{k}]"] for k in (14, 15, 16)]) * units.TIME,
            "density_spread": (col["c_rho_max"] - col["c_rho_min"]) / rho0,
            # (a log written before the column existed has none)
            "fluid_velocity": col.get("c_fluid_vx", np.full(len(col["Time"]), np.nan)) / units.VELOCITY}


def _joined(parts: list[dict]) -> dict:
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[-1]}


def _earlier_parts(run_dir: Path, lay: Layout, rho0: float, step0: int) -> list[dict]:
    """The trajectory of the earlier attempts' logs up to the checkpoint's step, oldest first; the
    current log and screen are moved aside (log.partK.lammps, screen.partK.txt) and kept."""
    for name, stem, suffix in (("log.lammps", "log", ".lammps"), ("screen.txt", "screen", ".txt")):
        if (run_dir / name).exists():
            k = 1 + len(list(run_dir.glob(f"{stem}.part*{suffix}")))
            (run_dir / name).rename(run_dir / f"{stem}.part{k}{suffix}")
    parts, start = [], None
    logs = sorted(run_dir.glob("log.part*.lammps"), key=lambda p: int(p.name[8:-7]))
    parsed = [parse_log(p.read_text(errors="replace")) for p in logs]
    # each attempt's log starts at its own checkpoint: keep every part up to where the next one began
    for k, p in enumerate(parsed):
        if p.body is None or not p.rows:
            continue
        end = step0 if k == len(parsed) - 1 else (parsed[k + 1].rows[0][0] if parsed[k + 1].rows else step0)
        series = _series(p, lay, rho0, min(end, step0))
        if start is not None:
            series = {key: v[series["t"] > start] for key, v in series.items()}
        if len(series["t"]):
            parts.append(series)
            start = series["t"][-1]
    return parts


def run(scene, run_dir: Path, np_ranks: int = 1, say=print, resume: bool = False):
    """A free body released in the duct; (RunRecord, trajectory in SI or None): t, centre (x
    unwrapped), velocity, quaternion, major axis, angular velocity, fluid density spread."""
    run_dir = Path(run_dir)
    restart_from, earlier, step0 = "none", [], None
    if resume and (found := resumable_checkpoint(scene, run_dir)):
        step0, path = found
        restart_from = path.name
    lay, rho0 = layout(scene), scene["fluid.density"] * units.DENSITY
    if restart_from != "none":
        earlier = _earlier_parts(run_dir, lay, rho0, step0)
        say(f"sph: resuming from {restart_from} (step {step0}), {sum(len(p['t']) for p in earlier)} earlier samples kept")
    deck, lay, plan = write_deck(scene, run_dir, restart_from)
    record = new_record(scene, lay, plan, np_ranks, deck.name)
    stop = run_dir / STOP_FILE
    stop.unlink(missing_ok=True)            # one a killed run left behind would stop this one at once
    semi_axes = scene["particle.semi_axes"]
    state = {"checks": 0, "touched": None, "stopped_for": None}

    def gap_to_walls(centre, axis) -> float:
        ext = particle_extents(semi_axes, axis)
        y, z = centre[1], centre[2]
        return min(y - ext[1], scene["channel.width"] - y - ext[1], z - ext[2], scene["channel.height"] - z - ext[2])

    def watch(parsed):
        if parsed.body is None or not parsed.rows:
            return
        chunks = int(parsed.rows[-1][0] // plan["check_every"])
        if chunks <= state["checks"]:
            return
        state["checks"] = chunks
        for _, old in checkpoints(run_dir)[:-KEPT_CHECKPOINTS]:
            old.unlink(missing_ok=True)
        now = _joined(earlier + [_series(parsed, lay, rho0)])
        t, centre = now["t"], now["centre"]
        gap = gap_to_walls(centre[-1], now["axis"][-1])
        if gap < 0 and state["touched"] is None:
            state["touched"] = t[-1]
        if (scene.focused(t, centre) or state["touched"] is not None) and not stop.exists():
            state["stopped_for"] = "focused" if state["touched"] is None else "touched a wall"
            stop.write_text(state["stopped_for"] + "\n")
        window = t >= t[-1] - scene.focus_window / CHECKS_PER_WINDOW
        lateral = (centre[-1, 1:] - centre[window][0, 1:]) / max(t[-1] - t[window][0], 1e-300)
        say(f"sph: t = {t[-1] * 1e6:8.2f} us ({t[-1] / scene.end_time:4.0%} of end_time), (y, z) = "
            f"({centre[-1, 1] * 1e6:.3f}, {centre[-1, 2] * 1e6:.3f}) um, lateral velocity ({lateral[0] * 1e3:+.3f}, "
            f"{lateral[1] * 1e3:+.3f}) mm/s, downstream {(centre[-1, 0] - centre[0, 0]) * 1e6:.1f} um, wall gap "
            f"{gap * 1e6:.2f} um, density spread {now['density_spread'][-1]:.2%}")

    raw = None
    with outcome(record):
        parsed = execute(run_dir, deck, record, np_ranks, watch, say, stop)
        record_body(scene, lay, record, parsed.body)
        raw = _joined(earlier + [_series(parsed, lay, rho0)])
        record.diagnostics.update({
            "resumed_from_step": step0, "parts": len(earlier) + 1, "samples": len(raw["t"]),
            "simulated_time_s": float(raw["t"][-1]), "density_spread_final": float(raw["density_spread"][-1]),
            "density_spread": float(raw["density_spread"].max()), "touched_wall_at_s": state["touched"],
            "fluid_mean_velocity_m_s": [float(raw["fluid_velocity"][0]), float(raw["fluid_velocity"][-1])],
            "series_mean_velocity_m_s": scene.u_mean,
            "checkpoint_every_steps": plan["restart_every"],
            "checkpoints": [p.name for _, p in checkpoints(run_dir)]})
        if state["touched"] is not None:
            record.message = f"stopped: the particle reached a wall at t = {state['touched'] * 1e6:.1f} us"
        elif "stopped" in parsed.markers and state["stopped_for"] is None:
            record.message = f"stopped by hand (its stop file) at t = {raw['t'][-1] * 1e6:.1f} us, not focused"
        elif "stopped" not in parsed.markers and scene["migration.stop"] == "focused":
            record.message = "end_time reached before the focusing criterion"
    return record, raw
