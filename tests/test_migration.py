"""The migration scenario without engines: Jeffery orbits of known orbit constant, focusing on
synthetic approaches, the recorded Couette histories of both free methods, refusals, the campaign."""
import json
import re

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from comparison import trajectory
from core import orientation, record as records
from core.engine import ENGINES
from core.scene import SceneError
from sph_case import lammps, migration as sph_migration
from tests.conftest import LOGS, SCENES, load
from xcheck.cli import main

SHEAR = 1000.0


def jeffery_orbit(aspect_ratio, p0, gradient_direction=(0.0, 1.0), periods=2.0, samples=4000):
    """Jeffery's equation in the duct-like simple shear u = SHEAR (g . r) e_x, g in the y-z plane."""
    g = np.array([0.0, *gradient_direction])
    g /= np.linalg.norm(g)
    grad = SHEAR * np.outer([1.0, 0, 0], g)                 # du_i/dx_j
    strain, spin = 0.5 * (grad + grad.T), 0.5 * (grad - grad.T)
    b = (aspect_ratio**2 - 1) / (aspect_ratio**2 + 1)

    def rhs(_, p):
        ep = strain @ p
        return spin @ p + b * (ep - (p @ ep) * p)

    period = 2 * np.pi / SHEAR * (aspect_ratio + 1 / aspect_ratio)
    t = np.linspace(0, periods * period, samples)
    p0 = np.asarray(p0, float) / np.linalg.norm(p0)
    axis = solve_ivp(rhs, (0, t[-1]), p0, t_eval=t, rtol=1e-10, atol=1e-12).y.T
    # the body's angular velocity: half the vorticity plus the strain's turning of the axis, B p x (E p)
    vorticity = np.array([0.0, grad[0, 2], -grad[0, 1]])
    omega = 0.5 * vorticity + b * np.cross(axis, axis @ strain.T)
    gradient = np.tile(SHEAR * g[1:], (len(t), 1))
    return t, axis, omega, gradient, period


def orbit_constant_of(aspect_ratio, p0, gradient_direction=(0.0, 1.0)):
    """C from its definition (theta from the vorticity axis, phi from the flow direction)."""
    g = np.array([0.0, *gradient_direction]) / np.linalg.norm(gradient_direction)
    e3 = np.cross([1.0, 0, 0], g)
    p = np.asarray(p0, float) / np.linalg.norm(p0)
    theta, phi = np.arccos(abs(p @ e3)), np.arctan2(p @ g, p[0])
    return np.tan(theta) * np.sqrt(aspect_ratio**2 * np.sin(phi) ** 2 + np.cos(phi) ** 2) / aspect_ratio


@pytest.mark.parametrize("direction", [(0.0, 1.0), (1.0, 0.0), (0.6, -0.8)])
@pytest.mark.parametrize("aspect_ratio", [2.0, 3.0])
def test_the_orbit_parameter_is_constant_along_jeffery_orbits_and_labels_them(aspect_ratio, direction):
    g = np.array([0.0, *direction]) / np.linalg.norm(direction)
    e3 = np.cross([1.0, 0, 0], g)
    cases = {"tumbling": [1.0, 0.0, 0.0] + 0.0 * e3, "logrolling": e3 + 0.01 * g,
             "kayaking": (np.array([1.0, 0, 0]) + 1.2 * e3).tolist()}
    for expected, p0 in cases.items():
        t, axis, _, gradient, _ = jeffery_orbit(aspect_ratio, p0, direction)
        frames, _ = trajectory.shear_frames(gradient)
        e = trajectory.orbit_parameter(axis, frames, aspect_ratio)
        c = orbit_constant_of(aspect_ratio, p0, direction)
        assert np.ptp(e) < 1e-6
        assert e[0] == pytest.approx(c / (1 + c), abs=1e-9)
        assert trajectory.mode_of(e) == expected


def test_kayaking_orbits_at_several_constants_map_monotonically_and_between_the_thresholds():
    values = []
    for tilt in (0.5, 0.8, 1.2, 2.0):                      # the axis starts at e1 + tilt x e3
        t, axis, _, gradient, _ = jeffery_orbit(3.0, [1.0, tilt, 0.0])     # gradient z, vorticity -y
        frames, _ = trajectory.shear_frames(gradient)
        e = trajectory.orbit_parameter(axis, frames, 3.0)
        values.append(np.median(e))
        assert trajectory.mode_of(e) == "kayaking"
    assert np.all(np.diff(values) < 0)                      # more tilt towards the vorticity axis, smaller e
    # a drifting orbit (e falls from tumbling to logrolling over the window) is transitional
    assert trajectory.mode_of(np.linspace(0.95, 0.05, 200)) == "transitional"


def test_half_orbits_give_jefferys_period_and_angular_speed_extremes():
    lam = 3.0
    t, axis, omega, gradient, period = jeffery_orbit(lam, [1.0, 0.0, 0.0], periods=3.2, samples=20000)
    found = trajectory.analyse({"t": t, "centre": np.zeros((len(t), 3)), "axis": axis, "omega": omega},
                               gradient, lam, window=period, band=0.05, half_sides=(1.0, 1.0))
    assert len(found["half_orbits"]) == 6
    assert found["final_mode"] == "tumbling"
    ratio = found["final_orbit"]["ratio"]
    assert ratio["period_s"] == pytest.approx(1, abs=2e-3)
    assert ratio["omega_min"] == pytest.approx(1, abs=1e-2) and ratio["omega_max"] == pytest.approx(1, abs=1e-2)


def test_focusing_of_a_synthetic_approach_with_a_wobble():
    """y(t) = y_eq + (y0 - y_eq) exp(-t/tau) + a wobble: the stop, the focusing position and amplitude,
    and the time the smoothed position enters the band for good (tau ln(distance / band))."""
    tau, window, half = 100e-6, 40e-6, 6e-6
    t = np.linspace(0, 1.5e-3, 6001)
    wobble = 0.02e-6 * np.sin(2 * np.pi * t / 5e-6)
    y = 9e-6 + (6.9e-6 - 9e-6) * np.exp(-t / tau) + wobble
    centre = np.column_stack([1.0 * t, np.full_like(t, 12e-6), y])          # x at 1 m/s
    f = trajectory.focusing(t, centre, window, band=0.05, half_sides=(12e-6, half))
    assert f["position_m"][1] == pytest.approx(9e-6, abs=1e-9)
    assert f["amplitude_m"][1] == pytest.approx(0.02e-6, rel=0.02)
    expected = tau * np.log(2.1e-6 / (0.05 * half))
    assert f["time_s"] == pytest.approx(expected, abs=window / 4)
    assert f["length_m"] == pytest.approx(f["time_s"], rel=1e-3)             # downstream at 1 m/s
    assert f["max_lateral_speed_m_s"] == pytest.approx(2.1e-6 / tau, rel=0.15)    # the wobble's residue at t = 0
    section = centre[:, 1:]
    early = t <= 2.5 * window
    assert not trajectory.focused(t[early], section[early], window, 0.01, (12e-6, half))
    stop = next(k for k in range(100, len(t), 20) if trajectory.focused(t[:k], section[:k], window, 0.01, (12e-6, half)))
    # drift per window below 0.01 half-side: exp(-t/tau) (1 - exp(-W/tau)) 2.1 um < 0.06 um
    # the two windows' means differ by A (tau/W) (1 - exp(-W/tau))^2 exp(-(t - 2W)/tau), A = 2.1 um
    drift = 2.1e-6 * tau / window * (1 - np.exp(-window / tau)) ** 2
    assert t[stop] == pytest.approx(2 * window + tau * np.log(drift / (0.01 * half)), abs=window / 4)


def test_the_mode_classifier_on_recorded_couette_histories_of_sph_and_overset():
    """Both free methods' Couette runs (u = shear (z - H/2)): a spheroid turning in the flow-gradient plane."""
    parsed = lammps.parse_log((LOGS / "couette.log.lammps").read_text())
    col = parsed.table()
    q = np.column_stack([col[f"f_body[1][{k}]"] for k in (10, 11, 12, 13)])
    axes = {"sph": orientation.major_axis(q, parsed.body[1:])}
    text = (LOGS / "overset.log.overPimpleDyMFoam").read_text()
    matrices = [np.array(m.split(), float).reshape(3, 3) for m in re.findall(r"Orientation: \(([^)]*)\)", text)]
    axes["overset"] = np.array([r[:, 0] for r in matrices])
    for method, axis in axes.items():
        gradient = np.tile([0.0, 1.0], (len(axis), 1))
        frames, _ = trajectory.shear_frames(gradient)
        e = trajectory.orbit_parameter(axis, frames, 2.0)
        assert trajectory.mode_of(e) == "tumbling", method
        assert np.min(e) > 0.99, method


def test_newest_complete_checkpoint(tmp_path):
    (tmp_path / "checkpoint.100.restart").write_bytes(b"x" * 10)
    (tmp_path / "checkpoint.200.restart").write_bytes(b"x" * 10)
    assert sph_migration.newest_checkpoint(tmp_path)[0] == 200
    (tmp_path / "checkpoint.300.restart").write_bytes(b"x" * 4)             # cut off while written
    assert sph_migration.newest_checkpoint(tmp_path)[0] == 200
    for path in tmp_path.iterdir():
        path.unlink()
    assert sph_migration.newest_checkpoint(tmp_path) is None


@pytest.mark.parametrize("end_time", ["1e-3", "1.0001e-3"])      # the same end, or one in its last chunk
def test_a_run_resumed_at_its_own_end_is_refused_in_one_line_and_left_as_it_was(tmp_path, capsys, end_time):
    """An interrupted run whose newest checkpoint is at its last chunk: `run --resume` names
    run.end_time and the end it needs, before any engine starts or anything in the folder moves."""
    scene = load("migration_sphere.toml", "run.end_time=1e-3")
    plan = sph_migration.run_plan(scene)
    end = plan["max_chunks"] * plan["check_every"]
    records.write_summary(tmp_path, {"command": "run", "method": "sph", "status": "interrupted", "scene": scene.summary()})
    (tmp_path / f"checkpoint.{end}.restart").write_bytes(b"x")
    (tmp_path / "log.lammps").write_text("kept\n")
    before = sorted(p.name for p in tmp_path.iterdir())
    code = main(["run", str(SCENES / "migration_sphere.toml"), "--method", "sph", "--out", str(tmp_path), "--resume",
                 "--set", f"run.end_time={end_time}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and f"run.end_time = {float(end_time):g}: its checkpoint" in err[0]
    assert "resume with a run.end_time beyond" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == before and (tmp_path / "log.lammps").read_text() == "kept\n"


BAD_MIGRATION = [
    ("particle.center=[8e-6,12e-6,1.0e-6]", "particle.center", "cut the wall"),
    ("particle.center=[8e-6,12e-6,2.5e-6]", "particle.center", "SPH kernel's reach"),
    ("particle.semi_axes=[7e-6,2e-6,2e-6]", "particle.semi_axes", "longer than the short side"),
    ("particle.semi_axes=[1e-6,2e-6,2e-6]", "particle.semi_axes", "prolate"),
    ("particle.density=1100.0", "particle.density", "neutrally buoyant"),
    ("migration.release=spinning", "migration.release", "expected one of"),
    ("migration.focus_band=0.005", "migration.focus_band", "migration.focus_tolerance"),
    ("migration.sample_interval=1e-4", "migration.sample_interval", "a tenth of the focus window"),
    ("run.end_time=1e-4", "run.end_time", "two focus windows"),
    ("migration.releases=[[10e-6,6e-6]]", "migration.releases", "needs migration.particles"),
    ("migration.particles=[[3e-6]]", "migration.particles", "rows of 2 numbers"),
    ("fluid.viscosity=1e9", "fluid.viscosity", "largest flow velocity"),
    ("migration.focus_tolerance=2", "migration.focus_tolerance", "in (0, 1]"),
]


@pytest.mark.parametrize("setting, name, why", BAD_MIGRATION)
def test_bad_migration_scenes_are_refused_in_one_line_before_any_engine(setting, name, why, capsys):
    assert main(["run", str(SCENES / "migration_sphere.toml"), "--method", "sph", "--plan", "--set", setting]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and lines[0].startswith(f"error: {name}") and why in lines[0], lines


@pytest.mark.parametrize("settings, name, why", [
    (["particle.center=[8e-6,12e-6,9.0e-6]"], "particle.center", "within 1 background cell of a wall along channel.height"),
    (["particle.axis=[0,1,0]"], "particle.axis", "along the flow"),
    (["channel.length=6e-6", "particle.center=[3e-6,12e-6,6.9e-6]"], "channel.length", "needs a periodic length"),
])
def test_an_overset_duct_component_that_would_reach_a_wall_or_itself_is_refused(settings, name, why, capsys):
    """The overset component (a spheroidal shell 3 background cells about the particle) must stay a
    cell clear of the walls and fit the periodic length: refused in one line before any engine."""
    sets = [arg for setting in settings for arg in ("--set", setting)]
    assert main(["run", str(SCENES / "migration_sphere.toml"), "--method", "overset", "--plan", *sets]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and lines[0].startswith(f"error: {name}") and why in lines[0], lines


PROLATE = "particle.semi_axes=[2.4e-6,1.2e-6,1.2e-6]"


@pytest.mark.parametrize("settings, name, why", [
    ([PROLATE, "particle.axis=[1,1,0]"], "particle.axis", "a kayaking orbit"),
    ([PROLATE, "particle.center=[8e-6,10e-6,6.9e-6]"], "particle.axis", "off the lines"),
    ([PROLATE, "foam.map_positions=[0.0,0.2,0.6]"], "foam.map_positions", "(12, 9.6) um"),   # tumbling: a along z
    (["foam.map_positions=[0.0,0.05,0.1]"], "foam.map_positions", "outside the map"),
])
def test_a_lift_map_it_cannot_hold_is_refused_in_one_line(settings, name, why, capsys):
    """The lift map holds a sphere, or a prolate logrolling or tumbling on a symmetry line, at points
    clear of the walls in every orientation it takes there, and covers the release."""
    sets = [arg for setting in settings for arg in ("--set", setting)]
    assert main(["run", str(SCENES / "migration_sphere.toml"), "--method", "foam", "--plan", *sets]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and lines[0].startswith(f"error: {name}") and why in lines[0], lines


def test_a_lift_map_on_one_mesh_is_held_as_near_the_wall_as_that_mesh_allows(capsys):
    """A gap of 0.22 um at the map's last point: below two surface cells of the coarser mesh (12 cells
    across, 0.25 um), above two of the scene's (16, 0.19 um), which foam.map_meshes = 1 solves alone."""
    near = ["--set", "foam.map_positions=[0.0,0.3,0.663]"]
    assert main(["run", str(SCENES / "migration_sphere.toml"), "--method", "foam", "--plan", *near]) == 2
    assert "two surface cells of the coarsest mesh (0.25 um)" in capsys.readouterr().err
    assert main(["run", str(SCENES / "migration_sphere.toml"), "--method", "foam", "--plan", *near,
                 "--set", "foam.map_meshes=1"]) == 0
    assert "meshes 16 cells across" in capsys.readouterr().err


@pytest.mark.parametrize("scene, setting", [("duct.toml", "fluid.viscosity=1e9"), ("lift_sphere.toml", "fluid.density=1.0"),
                                            ("jeffery_l2.toml", "flow.shear_rate=1e12"),
                                            ("migration_sphere.toml", "fluid.viscosity=1e9")])
def test_a_flow_faster_than_any_liquid_flow_is_refused_in_every_kind_naming_its_key(scene, setting):
    """The typo of a new user (1e9 for 1e-3 Pa s) gave a duct flow of 6e11 m/s: refused, the key named."""
    with pytest.raises(SceneError) as error:
        load(scene, setting)
    [line] = error.value.lines
    assert line.startswith(setting.split("=")[0] + " = ") and "allowed: <= 150 m/s" in line


def test_the_plan_of_a_filtered_deck_is_the_unfiltered_deck_s():
    """The migration scenes filter their densities: in C++, at a few per cent of the step (docs/stability.md),
    so the plan's core-hours are the unfiltered deck's."""
    filtered, stock = (ENGINES["sph"].plan(load("migration_sphere.toml", *s)) for s in ((), ("sph.density_filter=none",)))
    assert load("migration_sphere.toml")["sph.density_filter"] == "shepard_all"
    assert filtered["core_hours_per_simulated_ms"] == stock["core_hours_per_simulated_ms"]


def test_the_plan_says_whether_a_turn_in_place_leaves_the_kernel_s_reach_to_the_walls():
    """A tumbling particle sweeps the sphere of its semi-major axis: the scaled campaign's 12.8 um prolate
    released 6.667 um above the wall leaves 0.267 um (it passed the wall at 0.22 um, docs/migration.md),
    below h - dx = 1 um; the 6.0 um one 3.667 um."""
    campaign = load("migration_scaled.toml")
    cases = dict(campaign.cases())
    tight, roomy = (ENGINES["sph"].plan(campaign.with_values(cases[label]))
                    for label in ("L12.8um-ar3-y16.67-z6.667", "L6um-ar3-y16.67-z6.667"))
    assert tight["sweep_wall_gap_m"] == pytest.approx(6.667e-6 - 6.4e-6) and tight["sweep_resolved"] == "no"
    assert roomy["sweep_wall_gap_m"] == pytest.approx(6.667e-6 - 3.0e-6) and roomy["sweep_resolved"] == "yes"
    assert tight["kernel_reach_m"] == pytest.approx(1.0e-6)


@pytest.mark.parametrize("name", ["migration_reference.toml", "migration_scaled.toml"])   # H = 25 / 16.67 um
def test_every_case_of_a_campaign_validates_with_a_cost(capsys, name):
    cases = load(name).cases()
    assert len(cases) == 18 and len({label for label, _ in cases}) == 18
    for k in range(18):
        assert main(["run", str(SCENES / name), "--method", "sph", "--case", str(k), "--plan"]) == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if "valid;" in line]
    assert len(lines) == 18 and all("core_hours_to_end_time" in line for line in lines)
    assert sorted({round(load(name, *[f"{k}={v}" for k, v in o.items()]).derived()["confinement"], 2)
                   for _, o in cases}) == [0.28, 0.36, 0.42, 0.55, 0.58, 0.77]     # the study's 2a / H


# the SPH body migration scenes build (their flow kind's defaults), which a lift line must hold to be compared
SAME_BODY = ["sph.body_treatment=calibrated", "sph.body_pairs=interacting"]


def test_the_lift_line_check_sets_held_lift_over_drag_against_the_migration_velocity(tmp_path):
    """A lift line of the same duct and particle (its summary.json, here written by hand): a synthetic
    migration moving at exactly the predicted velocity crosses each position at ratio 1; a line of
    another particle, or of another SPH body (a lift scene's default lattice body), is refused."""
    lift = load("lift_sphere.toml", *SAME_BODY)
    # a plateau of C_L past 0.1: the mean velocity over a passage is then the prediction at its centre
    summary = {"scene": lift.summary(), "curves": {"sph": {"position": [0.0, 0.1, 0.2, 0.3, 0.4],
                                                           "c_l": [0.0, 1.9, 1.9, 1.9, 1.9],
                                                           "error": [0.0, 0.1, 0.1, 0.2, 0.2]}}}
    path = tmp_path / "summary.json"
    path.write_text(json.dumps(records.clean(summary)))
    scene = load("migration_sphere.toml", f"compare.lift_line='{path}'")
    pred = scene.lift_line_velocity()
    # C_L 1.9 at 0.2: F = 1.9 x 1.1e-10 N over 6 pi mu a K (K = 1.87 there: the line's two walls approached,
    # the two lateral walls passed): about 3 mm/s
    assert pred["velocity"][2] == pytest.approx(1.9 * scene.derived()["u_max"] ** 2 * 1000 * (1.8e-6) ** 4 / (12e-6) ** 2
                                                / (6 * np.pi * 1e-3 * 1.8e-6 * (1 + 9 / 8 * 1.8 / 7.2 + 9 / 8 * 1.8 / 4.8
                                                                                  + 2 * 9 / 16 * 1.8 / 12)))
    t = np.linspace(0, 1.2e-3, 12001)
    z = np.empty_like(t)
    z[0] = 6e-6 + 0.12 * 6e-6
    for k in range(1, len(t)):                        # dz/dt = the predicted velocity at z (interpolated)
        p = (z[k - 1] - 6e-6) / 6e-6
        z[k] = z[k - 1] + np.interp(p, pred["position"], pred["velocity"]) * (t[k] - t[k - 1])
    centre = np.column_stack([t, np.full_like(t, 12e-6), z])
    rows = scene.lift_line_check(t, centre)
    assert [r["position"] for r in rows] == [0.2, 0.3, 0.4]     # 0.1's passage began before the release
    for r in rows:
        assert r["ratio"] == pytest.approx(1, abs=0.05)
    other = load("lift_sphere.toml", *SAME_BODY, "particle.semi_axes=[1.5e-6,1.5e-6,1.5e-6]")
    path.write_text(json.dumps(records.clean({"scene": other.summary(), "curves": summary["curves"]})))
    with pytest.raises(SceneError) as error:
        load("migration_sphere.toml", f"compare.lift_line='{path}'")
    assert error.value.lines[0].startswith("compare.lift_line") and "particle.semi_axes differs" in error.value.lines[0]
    # the lift scene's default body: both keys named at once, with the --set that makes the line again
    lattice = load("lift_sphere.toml").summary()
    path.write_text(json.dumps(records.clean({"scene": lattice, "curves": summary["curves"]})))
    with pytest.raises(SceneError) as error:
        load("migration_sphere.toml", f"compare.lift_line='{path}'")
    assert len(error.value.lines) == 1 and "sph.body_treatment = 'lattice' there, 'calibrated' here" in error.value.lines[0]
    assert error.value.lines[0].endswith("--set sph.body_treatment=calibrated --set sph.body_pairs=interacting")
    # a line whose first curve, the one the check uses, is the mesh's: its SPH body does not matter
    mesh_first = {"foam": summary["curves"]["sph"], "sph": summary["curves"]["sph"]}
    path.write_text(json.dumps(records.clean({"scene": lattice, "curves": mesh_first})))
    assert load("migration_sphere.toml", f"compare.lift_line='{path}'").lift_line_velocity()["method"] == "foam"
    # sph.spacing auto is h / 3: the same body as the migration's explicit 0.5 um at h = 1.5 um
    auto = load("lift_sphere.toml", *SAME_BODY).summary()
    auto["values"]["sph.spacing"] = "auto"          # as a scene without the key writes it
    path.write_text(json.dumps(records.clean({"scene": auto, "curves": summary["curves"]})))
    load("migration_sphere.toml", f"compare.lift_line='{path}'")


def test_judge_and_report_of_a_synthetic_migration(tmp_path):
    """What a run writes (table, ParaView path, figure, result) and what compare writes (report with
    the derived quantities and the lift line check), on a synthetic outward approach to 0.4."""
    lift = load("lift_sphere.toml", *SAME_BODY)
    path = tmp_path / "lift.json"
    path.write_text(json.dumps(records.clean({"scene": lift.summary(), "curves": {"sph": {
        "position": [0.0, 0.2, 0.4], "c_l": [0.0, 1.9, 0.0], "error": [0.0, 0.1, 0.1]}}})))
    scene = load("migration_sphere.toml", f"compare.lift_line='{path}'")
    t = np.linspace(0, 1.5e-3, 3001)
    z = 6e-6 + 6e-6 * (0.4 - 0.25 * np.exp(-t / 2e-4))
    centre = np.column_stack([0.6 * t, np.full_like(t, 12e-6), z])
    _, gradient = scene.flow_at(centre)
    omega = np.column_stack([np.zeros_like(t), 0.5 * gradient[:, 1], -0.5 * gradient[:, 0]])
    raw = {"t": t, "centre": centre, "velocity": np.gradient(centre, t, axis=0), "axis": np.tile([1.0, 0, 0], (len(t), 1)),
           "omega": omega}
    (tmp_path / "sph").mkdir()
    record = records.RunRecord(method="sph")
    result, line = scene.judge(record, raw, tmp_path / "sph", "SPH")
    assert result["focused_by_criterion"] and result["final_mode"] == "sphere"
    assert result["focusing_position_m"][1] == pytest.approx(8.4e-6, abs=0.01e-6)
    assert result["spin_over_half_vorticity_final"] == pytest.approx(1, abs=1e-6)
    assert result["focusing_time_s"] == pytest.approx(2e-4 * np.log(0.25 / 0.05), abs=1e-4)
    assert {"trajectory_csv", "trajectory_vtk", "plot"} <= set(record.files) and "focused at" in line
    summary = scene.report({"sph": (record, result)}, {"sph": "SPH"}, tmp_path)
    html = (tmp_path / "report.html").read_text()
    assert summary["status"] == "ok" and "lift line check" in html and (tmp_path / "migration.png").exists()
    written = json.loads((tmp_path / "summary.json").read_text())["lift_line_check"]["SPH"]
    assert [row["position"] for row in written] == [0.2] and written[0]["ratio"] > 0



def test_the_smallest_wall_gap_follows_the_particles_orientation(tmp_path):
    """A prolate (semi-axes 3 x 1 x 1 um) held 4 um below the top wall while it turns from along the flow
    to across it: its gap is 3 um at the release, 1 um once its major axis points at the wall."""
    scene = load("migration_prolate.toml")
    t = np.linspace(0, 4e-4, 801)
    phi = np.pi / 2 * t / t[-1]
    centre = np.column_stack([0.8 * t, np.full_like(t, 16.65e-6), np.full_like(t, 16.7e-6 - 4e-6)])
    axis = np.column_stack([np.cos(phi), np.zeros_like(t), np.sin(phi)])
    raw = {"t": t, "centre": centre, "velocity": np.gradient(centre, t, axis=0), "axis": axis,
           "omega": np.column_stack([np.zeros_like(t), np.gradient(phi, t), np.zeros_like(t)])}
    (tmp_path / "sph").mkdir()
    result, _ = scene.judge(records.RunRecord(method="sph"), raw, tmp_path / "sph", "SPH")
    assert result["min_wall_gap_m"] == pytest.approx(1e-6, rel=1e-6)
