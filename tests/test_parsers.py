"""The parsers and classifiers of engine output, on short excerpts of real logs (tests/logs/),
and the process runner on ordinary commands: no engine needed."""
import json
import sys
import time

import numpy as np
import pytest

from core import process
from core.record import Failed, RunRecord, Unstable, outcome
from foam_cases import openfoam, overset
from sph_case import lammps as sph
from tests.conftest import LOGS


def text(name: str) -> str:
    return (LOGS / name).read_text()


# --- LAMMPS ----------------------------------------------------------------------------------------
def test_lammps_log_of_a_steady_channel_run():
    parsed = sph.parse_log(text("channel_steady.log.lammps"))
    assert parsed.columns == ["Step", "Time", "c_u_mean", "c_rho_min", "c_rho_max", "Atoms"]
    assert len(parsed.rows) == 17 and parsed.rows[-1][0] == 2280
    time_us, u_mean, previous = parsed.checks[-1]
    assert time_us == pytest.approx(72.2965) and abs(u_mean - previous) / u_mean < 1e-3     # steady
    assert parsed.markers == {"steady", "done"} and parsed.wall_time == 17
    record = RunRecord(method="sph")
    sph.classify(record, parsed, 0)
    assert record.status == "ok" and record.diagnostics["lost_atoms"] == 0
    assert record.diagnostics["density_spread"] == pytest.approx(0.00113, abs=1e-4)


def test_lammps_blow_up_is_classified_by_its_halt_value():
    parsed = sph.parse_log(text("channel_blowup.log.lammps"))
    assert parsed.halted == 1 and "done" not in parsed.markers
    record = RunRecord(method="sph")
    with pytest.raises(Unstable, match="after step 1446: density spread past 0.1"):
        sph.classify(record, parsed, 1)
    assert record.diagnostics["density_spread"] == pytest.approx((1.0375244 - 0.9742625) / 1.0, rel=1e-6)


def test_lammps_run_that_stopped_without_its_done_marker_failed():
    lines = [line for line in text("channel_steady.log.lammps").splitlines() if "XCHECK done" not in line]
    with pytest.raises(Failed, match="status 0"):
        sph.classify(RunRecord(method="sph"), sph.LogParser().feed(lines), 0)


def test_lammps_couette_log_gives_the_body_and_its_turning():
    parsed = sph.parse_log(text("couette.log.lammps"))
    n_body, *inertia = parsed.body
    assert n_body == 100 and np.argmin(inertia) == 0 and inertia[1] / inertia[0] == pytest.approx(2.214, rel=1e-3)
    assert parsed.markers == {"orbit", "done"}
    col = parsed.table()
    turning = col["f_body[1][12]"]                      # step 0 once, though run 0 and run 250 both log it
    assert np.all(np.diff(col["Step"]) > 0) and len(col["Step"]) == len(parsed.rows) - 1
    assert col["Step"][-1] == 250 and np.all(np.diff(turning) >= 0) and turning[-1] > 0.03


def test_lammps_log_read_in_pieces_equals_read_whole():
    lines = text("couette.log.lammps").splitlines()
    pieces = sph.LogParser()
    for start in range(0, len(lines), 7):
        pieces.feed(lines[start:start + 7])
    whole = sph.parse_log("\n".join(lines))
    assert pieces.rows == whole.rows and pieces.body == whole.body and pieces.markers == whole.markers


# --- OpenFOAM ----------------------------------------------------------------------------------------
def test_overset_motion_read_from_the_solver_log():
    t, phi, rate = overset.MotionReader().feed(text("overset.log.overPimpleDyMFoam").splitlines()).arrays()
    np.testing.assert_allclose(t, [6.00006e-07, 1.20001e-06])
    np.testing.assert_allclose(phi, -np.arctan2([0.007112128148, 0.02244109581], [0.9999747085, 0.9997481669]))
    np.testing.assert_allclose(rate, [-17040.45662, -34061.67133])           # dphi/dt = -omega_y
    assert overset.divergence(rate, 33333.0) is None


def test_overset_divergence_is_detected_from_the_spin():
    """A body 1e4 times too light (a real run): its spin reaches 1.7e8 rad/s in one step."""
    _, _, rate = overset.MotionReader().feed(text("overset_diverging.log.overPimpleDyMFoam").splitlines()).arrays()
    assert "5.08e+03 x shear rate" in overset.divergence(rate[:1], 33333.0)
    assert "divergence" in overset.divergence([1.0, float("nan")], 33333.0)


def test_overset_log_reader_flags_a_floating_point_trap():
    """How a solver killed by its floating-point trap is told apart from another failure (a
    stand-in line: no real sigFpe log could be provoked here)."""
    reader = overset.MotionReader().feed(["#1  Foam::sigFpe::sigHandler(int) at ??:?"])
    assert reader.fpe and not overset.MotionReader().feed(text("overset.log.overPimpleDyMFoam").splitlines()).fpe


@pytest.mark.parametrize("name, cells, non_orthogonality, skewness", [
    ("quasistatic.log.checkMesh", 5230, 26.54243479, 0.5010094094),
    ("overset.log.checkMesh", 19108, 35.25512787, 0.8094522544)])
def test_checkmesh_figures(name, cells, non_orthogonality, skewness):
    figures = openfoam.mesh_figures(text(name))
    assert figures["cells"] == cells and figures["mesh_ok"] and figures["geometry_ok"]
    assert figures["max_non_orthogonality"] == non_orthogonality and figures["max_skewness"] == skewness
    broken = text(name).replace("Max skewness = ", "***High skewness Failed 1 faces. Max skewness = ")
    assert not openfoam.mesh_figures(broken.replace("Mesh OK.", "Failed 1 mesh checks."))["geometry_ok"]


def test_fatal_line_of_an_openfoam_error():
    log = "Create time\n\n--> FOAM FATAL ERROR: \ncannot find file \"0/U\"\n\n    From function x\n"
    assert openfoam.fatal_line(log) == '--> FOAM FATAL ERROR: cannot find file "0/U" From function x'


# --- the process runner ---------------------------------------------------------------------------------
def test_log_tail_returns_only_new_complete_lines(tmp_path):
    log = tmp_path / "log"
    tail = process.LogTail(log)
    assert tail.lines() == []
    log.write_text("one\ntw")
    assert tail.lines() == ["one"]
    with open(log, "a") as f:
        f.write("o\nthree")
    assert tail.lines() == ["two"] and tail.lines(final=True) == ["three"]


def test_runner_logs_and_hands_the_watcher_every_line(tmp_path):
    script = "import time\nfor i in range(5):\n    print(i, flush=True); time.sleep(0.05)\n"
    seen = []
    rc = process.run([sys.executable, "-c", script], tmp_path, "log.out", watch=seen.extend, poll_s=0.02)
    assert rc == 0 and seen == ["0", "1", "2", "3", "4"] and (tmp_path / "log.out").read_text() == "0\n1\n2\n3\n4\n"


def test_runner_terminates_the_child_when_the_watcher_raises(tmp_path):
    """An exception while watching (here an Unstable verdict) never leaves the engine running."""
    script = f"import time\nopen({str(tmp_path / 'pid')!r}, 'w').write('x')\nprint('start', flush=True)\ntime.sleep(60)\n"

    def watch(lines):
        if "start" in lines:
            raise Unstable("diverged")

    record, start = RunRecord(method="stub"), time.perf_counter()
    with outcome(record):
        process.run([sys.executable, "-c", script], tmp_path, "log", watch=watch, poll_s=0.05)
    assert record.status == "unstable" and record.message == "diverged"
    assert time.perf_counter() - start < 15                 # the 60 s child did not run on


@pytest.mark.parametrize("error, status", [(Unstable("x"), "unstable"), (Failed("x"), "failed"),
                                           (FileNotFoundError("lmp"), "failed"), (KeyboardInterrupt(), "interrupted")])
def test_one_mapping_of_outcomes_to_statuses(error, status):
    record = RunRecord(method="stub")
    with outcome(record):
        raise error
    assert record.status == status and record.wall_time_s >= 0


def test_body_offset_is_read_inside_the_calibrated_range_only():
    from sph_case import walls
    h = 2e-6
    inside = walls.body_offset(h, h / 3, 1.5e-6)
    assert inside is not None and -0.25 * h < inside < -0.1 * h
    assert walls.body_offset(h, h / 3, 0.2e-6) == walls.body_offset(h, h / 3, 1.5e-6)   # held below 0.75 h
    assert walls.body_offset(h, h / 2, 1.5e-6) is None          # h/dx = 2: not calibrated


def test_a_filtered_body_calibration_writes_its_own_table_beside_the_shipped_one(tmp_path, monkeypatch):
    """`xcheck calibrate-bodies --density-filter F`: each point against the shipped (unfiltered) table's,
    a point that did not settle kept with its status, the shipped table left as it was."""
    from sph_case import bodies, walls
    from xcheck import studies
    shipped_text = walls.BODY_TABLE.read_text()
    shipped = {(p["h_over_dx"], p["radius_over_h"]): p for p in json.loads(shipped_text)["points"]}

    def drag(folder, h, dx, radius, np_ranks, say, density_filter):
        assert density_filter == "shepard"
        point = shipped[(round(h / dx, 6), round(radius / h, 6))]
        if radius == studies.BODY_SIZES[0] * h:
            return RunRecord(method="sph", status="failed", message="did not settle"), None
        result = {k: point[k] for k in ("radius_m", "lattice_radius_m", "drag_balance")}
        result["effective_radius_m"] = 0.99 * point["effective_radius_m"]
        record = RunRecord(method="sph", wall_time_s=1.0, counts={"atoms": 1, "body_atoms": 1}, diagnostics={"steps": 1})
        return record, result
    monkeypatch.setattr(bodies, "run_sphere_drag", drag)
    table = studies.calibrate_bodies(tmp_path, density_filter="shepard")
    assert walls.BODY_TABLE.read_text() == shipped_text
    stored = json.loads((tmp_path / "body_offset.shepard.json").read_text())
    assert stored == table and stored["density_filter"] == "shepard" and "--density-filter shepard" in stored["command"]
    failed = [p for p in stored["points"] if p.get("status")]
    assert len(failed) == len(studies.BODY_RATIOS) and failed[0]["message"] == "did not settle"
    changes = [p["effective_radius_change"] for p in stored["points"] if not p.get("status")]
    assert changes == pytest.approx([-0.01] * len(changes))


def test_a_step_logged_again_by_the_next_run_or_a_remesh_counts_once():
    """Each `run` logs the step the one before ended on again, and a remesh's setup and `run 0` add
    two more rows there: counted each time, the step just before each remesh weighed three times in
    the remeshed held lift's mean (at 0.4 of lift_stokes, remeshed every 11.7 us: C_L 4.01 against
    4.54 counting each step once, the force being lowest just before a remesh)."""
    header = "   Step          Time      f_body_mean[3]       c_rho_min      Atoms"
    rows = [(s, s * 0.047, 1.0, 0.999) for s in range(0, 250, 10)]
    remesh = [(250, 11.75, -2.0, 0.997), (250, 11.75, -2.0, 0.9991), (250, 11.75, -2.0, 0.9993)]
    after = [(s, s * 0.047, 1.0, 0.999) for s in range(260, 510, 10)]
    log = [header] + [f"{s} {t} {f} {r} 54560" for s, t, f, r in rows + remesh + after]
    col = sph.parse_log("\n".join(log)).table()
    assert np.array_equal(col["Step"], np.arange(0, 510, 10))
    assert col["c_rho_min"][25] == 0.9993                           # the remeshed state's row is the one kept
    assert np.mean(col["f_body_mean[3]"]) == pytest.approx((50 * 1.0 - 2.0) / 51)
    assert sph.parse_log(header).table()["Step"].shape == (0,)      # a log with no rows yet
