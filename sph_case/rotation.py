"""SPH observable "rotation": a rigid spheroid turning between moving plates (`couette.lmp`),
stopped once this module, watching the log, has seen the half orbits the scene asks for."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from core import orientation, units
from core.record import outcome
from sph_case.bodies import body_centre, body_variables, record_body
from sph_case.deck import STOP_FILE, Layout, deck_header, layout, step_plan
from sph_case.lammps import execute, new_record

COUETTE_DECK = Path(__file__).with_name("couette.lmp")
ORBIT_SAMPLES = 400             # thermo rows per Jeffery period


def write_deck(scene, run_dir: Path) -> tuple[Path, Layout, dict]:
    lay = layout(scene)
    plan = step_plan(scene, scene.jeffery_period / ORBIT_SAMPLES * 10)
    um = units.LENGTH
    extra = {**body_variables(scene, lay),
             "shear_rate": f"{scene['flow.shear_rate'] / units.TIME:.10g}",
             "z_mid": f"{scene['channel.height'] / 2 * um + lay.z.shift:.10g}",
             "plate_speed": f"{scene.wall_speed * units.VELOCITY:.10g}", "stop_file": STOP_FILE}
    deck = run_dir / "in.couette.lmp"
    deck.write_text(deck_header(scene, lay, plan, extra) + COUETTE_DECK.read_text())
    return deck, lay, plan


def run(scene, run_dir: Path, np_ranks: int = 1, say=print):
    """A spheroid turning in the shear of moving plates; (RunRecord, rotation in SI or None):
    t, phi (major-axis angle in the x-z plane, unwrapped), rate (dphi/dt from the body's angular
    velocity), centre (unwrapped centre of mass)."""
    deck, lay, plan = write_deck(scene, run_dir)
    record = new_record(scene, lay, plan, np_ranks, deck.name)
    turn = scene.half_orbits * np.pi
    stop = run_dir / STOP_FILE
    quaternion = [f"f_body[1][{k}]" for k in (10, 11, 12, 13)]
    angles, state = [], {"used": 0, "shown": 0.0}

    def watch(parsed):
        """Orientation of the rows added since the last look, unwrapped onto the earlier ones (for the
        stop; the record's phi is the whole table's, each step once)."""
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
        parsed = execute(run_dir, deck, record, np_ranks, watch, say, stop)
        if "orbit" not in parsed.markers:
            record.message = "end_time reached before the half orbits"
        record_body(scene, lay, record, parsed.body)
        col = parsed.table()
        axes = orientation.major_axis(np.column_stack([col[name] for name in quaternion]), parsed.body[1:])
        turning = {"t": col["Time"] / units.TIME, "phi": orientation.flow_gradient_angle(axes),
                   "rate": -col["f_body[1][15]"] * units.TIME, "centre": body_centre(col, lay)}
    return record, turning

