"""SPH observable "field": steady duct (or plate) flow from `channel.lmp`, then the velocity samples."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from core import units
from core.record import Unstable, outcome
from sph_case.deck import Layout, deck_header, dt, h, layout, remesh_chunks, remeshed_chunk, spacing, start_profile, step_plan
from sph_case.lammps import execute, new_record, read_dump

CHANNEL_DECK = Path(__file__).with_name("channel.lmp")
SAMPLE_DECAYS = 0.5             # averaging window after steady state, in slowest decay times
SAMPLE_FRAMES = 5


def chunk_tolerance(scene, plan: dict) -> float:
    """run.steady_tolerance, a change over one decay time, asked of one chunk of the loop in proportion
    (a remeshed duct's chunks are shorter)."""
    return scene.steady_tolerance * plan["check_every"] / step_plan(scene, scene.decay_time)["check_every"]


def write_deck(scene, run_dir: Path, plates: bool = False) -> tuple[Path, Layout, dict]:
    lay = layout(scene, plates)
    plan = step_plan(scene, scene.decay_time)
    sample_every = max(1, round(SAMPLE_DECAYS * scene.decay_time / dt(scene) / (SAMPLE_FRAMES - 1)))
    plan.update(sample_every=sample_every, sample_steps=sample_every * (SAMPLE_FRAMES - 1))
    if scene["sph.remesh_every"] and not plates:
        # remeshed more often than a decay time, the loop's chunks are the remesh interval, in whole samples: the
        # sampling run starts on one and writes all its frames
        plan["check_every"] = remeshed_chunk(scene, plan["check_every"], sample_every)
        plan.update(max_chunks=max(2, math.ceil(scene.end_time / (plan["check_every"] * dt(scene)))),
                    remesh_chunks=remesh_chunks(scene, plan["check_every"]))
    deck = run_dir / "in.channel.lmp"
    extra = {"g": f"{scene.body_force * units.ACCELERATION:.10g}",
             "steady_tolerance": f"{chunk_tolerance(scene, plan):g}", "dump_file": "field.dump",
             "start_profile": start_profile(scene, lay, plates)}
    deck.write_text(deck_header(scene, lay, plan, extra) + CHANNEL_DECK.read_text())
    return deck, lay, plan


def run(scene, run_dir: Path, np_ranks: int = 1, say=print, plates: bool = False):
    """Steady channel flow; (RunRecord, field observable in scene coordinates, or None)."""
    deck, lay, plan = write_deck(scene, run_dir, plates)
    record = new_record(scene, lay, plan, np_ranks, deck.name)
    dump = run_dir / "field.dump"
    seen = [0]
    chunk_us = plan["check_every"] * dt(scene) * units.TIME          # a decay time, or a shorter remesh interval

    def watch(parsed):
        if len(parsed.checks) > seen[0]:
            seen[0] = len(parsed.checks)
            t, u, prev = parsed.checks[-1]
            change = abs(u - prev) / abs(u) if prev and u else math.nan
            say(f"sph: t = {t:8.2f} us ({t / (scene.end_time * units.TIME):4.0%} of end_time), "
                f"u_mean = {u:.4f} m/s, change over {chunk_us:.3g} us {change:.2e} "
                f"(steady below {chunk_tolerance(scene, plan):.3g})")

    samples = None
    with outcome(record):
        try:
            parsed = execute(run_dir, deck, record, np_ranks, watch, say)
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



def _write_particles_vtk(path: Path, frame: np.ndarray) -> str:
    """Last snapshot of the fluid particles (scene coordinates, m; velocity, m/s) for ParaView."""
    import pyvista

    cloud = pyvista.PolyData(frame[:, 1:4])
    cloud.point_data["id"] = frame[:, 0].astype(np.int64)
    cloud.point_data["u"] = frame[:, 4]
    cloud.save(str(path))
    return path.name

