"""SPH observable "force": a body held at one cross-section position in duct flow (`lift.lmp`),
its lateral force averaged until this module has the standard error the scene asks for."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from core import statistics, units
from core.record import outcome
from sph_case.bodies import body_variables, record_body
from sph_case.deck import STOP_FILE, Layout, deck_header, dt, layout, remesh_chunks, remeshed_chunk, start_profile
from sph_case.lammps import execute, new_record

LIFT_DECK = Path(__file__).with_name("lift.lmp")
LIFT_SAMPLE_STEPS = 10          # a lift sample (thermo row) every this many steps
REMESH_PHASES = 5               # the remeshed lift's means over fifths of the cycle between two remeshes


def write_deck(scene, run_dir: Path) -> tuple[Path, Layout, dict]:
    lay = layout(scene)
    check = remeshed_chunk(scene, LIFT_SAMPLE_STEPS * max(1, math.ceil(scene.decay_time / dt(scene) / LIFT_SAMPLE_STEPS)),
                           LIFT_SAMPLE_STEPS)
    plan = {"check_every": check, "progress_every": LIFT_SAMPLE_STEPS,
            "max_chunks": max(2, math.ceil(scene.end_time / (check * dt(scene)))),
            "remesh_chunks": remesh_chunks(scene, check)}
    velocity, spin = scene.undisturbed(scene["particle.center"])
    extra = {**body_variables(scene, lay), "g": f"{scene.body_force * units.ACCELERATION:.10g}",
             "body_u": f"{velocity * units.VELOCITY:.10g}", "omega_y": f"{spin[1] / units.TIME:.10g}",
             "omega_z": f"{spin[2] / units.TIME:.10g}", "start_profile": start_profile(scene, lay, False),
             "stop_file": STOP_FILE}
    deck = run_dir / "in.lift.lmp"
    deck.write_text(deck_header(scene, lay, plan, extra) + LIFT_DECK.read_text())
    return deck, lay, plan


def running_drift(t, lift, span) -> dict:
    """statistics.running_mean_drift of C_L once the running mean spans `span` (the lift's own units)."""
    return statistics.running_mean_drift(lift, int(np.searchsorted(t, t[0] + span)) + 1 if len(t) else 0)


def run(scene, run_dir: Path, np_ranks: int = 1, say=print):
    """A body held at the scene's position in duct flow; (RunRecord, lift observable in SI or None).

    The lateral force is averaged after lift.transient decay times; the run stops once the
    block-averaged standard error of C_L is below lift.standard_error, with at least two decay
    times averaged and the blocked estimates levelled off (else it is a lower bound), or at
    run.end_time."""
    deck, lay, plan = write_deck(scene, run_dir)
    record = new_record(scene, lay, plan, np_ranks, deck.name)
    stop = run_dir / STOP_FILE
    transient = scene["lift.transient"] * scene.decay_time * units.TIME
    column = f"f_body_mean[{1 + scene.line_axis}]"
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
        parsed = execute(run_dir, deck, record, np_ranks, watch, say, stop)
        col = parsed.table()
        kept = col["Time"] >= transient
        stats = statistics.block_average(col[column][kept])
        force = np.array([np.mean(col[f"f_body_mean[{k}]"][kept]) for k in (1, 2, 3)]) / units.FORCE
        decay = scene.decay_time * units.TIME
        reached = "averaged" in parsed.markers
        record.message = "" if reached else "end_time reached before lift.standard_error"
        record_body(scene, lay, record, parsed.body)
        record.diagnostics.update({
            "averaging_time_s": float(col["Time"][kept][-1] - transient) / units.TIME if kept.any() else 0.0,
            "transient_s": transient / units.TIME, "standard_error_reached": reached,
            "lift_samples": stats["samples"], "correlation_factor": stats["correlation_factor"],
            "block_plateau": stats["plateau"],
            # a held lift that drifts (issue 15) strays from its final mean by many standard errors
            "running_mean_drift": running_drift(col["Time"][kept], col[column][kept] / (scene.lift_scale * units.FORCE),
                                                2 * decay),
            "body_velocity_m_s": float(np.mean(col["f_body[1][4]"][kept])) / units.VELOCITY,
            "body_spin_rad_s": [float(np.mean(col[f"f_body[1][{k}]"][kept])) * units.TIME for k in (14, 15, 16)],
            "undisturbed_velocity_m_s": scene.undisturbed(scene["particle.center"])[0],
            # the fluid's mean velocity over the first and the last decay time, against the series' (no particle)
            "fluid_mean_velocity_m_s": [float(np.mean(col["c_fluid_vx"][window])) / units.VELOCITY
                                        for window in (col["Time"] <= col["Time"][0] + decay,
                                                       col["Time"] >= col["Time"][-1] - decay)],
            "series_mean_velocity_m_s": scene.u_mean,
            # the body is free along x and in rotation: what is left of its mean force and torque
            "zero_drag_residual": float(np.mean(col["f_body_mean[1]"][kept])) / (scene.lift_scale * units.FORCE),
            "zero_torque_residual": float(np.mean(col[f"f_body_mean[{4 + scene.spin_axis}]"][kept]))
            / (scene.lift_scale * units.FORCE * scene.radius * units.LENGTH)})
        if plan["remesh_chunks"]:
            cycle = plan["check_every"] * plan["remesh_chunks"]
            steps, lift = col["Step"][kept], col[column][kept] / (scene.lift_scale * units.FORCE)
            record.diagnostics["lift_by_remesh_phase"] = statistics.phase_means(steps % cycle / cycle, lift,
                                                                                REMESH_PHASES)
        raw = {"force": force, "force_error": stats["standard_error"] / units.FORCE,
               "uncertainty": f"SPH: standard error over {record.diagnostics['averaging_time_s'] * 1e6:.0f} us"}
    return record, raw

