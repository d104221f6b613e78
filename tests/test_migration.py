"""The migration scenario without engines: Jeffery orbits of known orbit constant, focusing on
synthetic approaches, the recorded Couette histories of both free methods, refusals, the campaign."""
import json
import re

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from comparison import trajectory
from core import orientation, record as records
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


@pytest.mark.parametrize("scene, setting", [("duct.toml", "fluid.viscosity=1e9"), ("lift_sphere.toml", "fluid.density=1.0"),
                                            ("jeffery_l2.toml", "flow.shear_rate=1e12"),
                                            ("migration_sphere.toml", "fluid.viscosity=1e9")])
def test_a_flow_faster_than_any_liquid_flow_is_refused_in_every_kind_naming_its_key(scene, setting):
    """The typo of a new user (1e9 for 1e-3 Pa s) gave a duct flow of 6e11 m/s: refused, the key named."""
    with pytest.raises(SceneError) as error:
        load(scene, setting)
    [line] = error.value.lines
    assert line.startswith(setting.split("=")[0] + " = ") and "allowed: <= 150 m/s" in line


def test_every_case_of_the_reference_campaign_validates_with_a_cost(capsys):
    scene = SCENES / "migration_reference.toml"
    cases = load("migration_reference.toml").cases()
    assert len(cases) == 18 and len({label for label, _ in cases}) == 18
    for k in range(18):
        assert main(["run", str(scene), "--method", "sph", "--case", str(k), "--plan"]) == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if "valid;" in line]
    assert len(lines) == 18 and all("core_hours_to_end_time" in line for line in lines)
    confinement = sorted({round(load("migration_reference.toml", *[f"{k}={v}" for k, v in o.items()]).derived()
                                ["confinement"], 2) for _, o in cases})
    assert confinement == [0.28, 0.36, 0.42, 0.55, 0.58, 0.77]


def test_the_lift_line_check_sets_held_lift_over_drag_against_the_migration_velocity(tmp_path):
    """A lift line of the same duct and particle (its summary.json, here written by hand): a synthetic
    migration moving at exactly the predicted velocity crosses each position at ratio 1; a line of
    another particle is refused."""
    lift = load("lift_sphere.toml")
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
    other = load("lift_sphere.toml", "particle.semi_axes=[1.5e-6,1.5e-6,1.5e-6]")
    path.write_text(json.dumps(records.clean({"scene": other.summary(), "curves": summary["curves"]})))
    with pytest.raises(SceneError) as error:
        load("migration_sphere.toml", f"compare.lift_line='{path}'")
    assert error.value.lines[0].startswith("compare.lift_line") and "particle.semi_axes differs" in error.value.lines[0]


def test_judge_and_report_of_a_synthetic_migration(tmp_path):
    """What a run writes (table, ParaView path, figure, result) and what compare writes (report with
    the derived quantities and the lift line check), on a synthetic outward approach to 0.4."""
    lift = load("lift_sphere.toml")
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


# --- the lift-map route (foam_cases/quasisteady.py) on synthetic maps with a known trajectory ----------
# dq/dt = F(q) / R with F = c q (q*^2 - q^2), R constant: an odd cubic (the interpolating splines carry
# it exactly), stable at +-q*; q^2 = q*^2 / (1 + (q*^2 / q0^2 - 1) exp(-2 c q*^2 t / R)).
C, R, Q_STAR, U_P = 2e6, 3e-8, 2e-6, 0.9           # N/m^3, N s/m, m, m/s


def cubic_force(q):
    return C * q * (Q_STAR**2 - q**2)


def logistic(q0, t):
    return np.sign(q0) * Q_STAR / np.sqrt(1 + (Q_STAR**2 / q0**2 - 1) * np.exp(-2 * C * Q_STAR**2 * t / R))


def test_lift_map_trajectory_along_a_line_follows_the_exact_one_and_mirrors_the_other_side():
    """Held points on the lower side only (q <= 0): the mirrored spline gives the upper side too."""
    from foam_cases import quasisteady
    q = -np.linspace(0, 4e-6, 6)[:, None]
    omega = np.column_stack([np.zeros(6), -1e4 * q[:, 0] / 1e-6, np.zeros(6)])
    field = quasisteady.LiftMap([2], q, cubic_force(q), np.full((6, 1, 1), R), np.full(6, U_P), omega)
    assert field.at([-1e-6])[0][0] == pytest.approx(cubic_force(-1e-6), rel=1e-9)
    assert field.at([1e-6])[0][0] == pytest.approx(cubic_force(1e-6), rel=1e-9)        # the mirror
    assert field.at([1e-6])[3][1] == pytest.approx(-1e4, rel=1e-9)                      # the spin odd
    tau = R / (2 * C * Q_STAR**2)
    for q0 in (0.5e-6, -0.5e-6):        # (an end time that is no whole number of samples)
        path, why = quasisteady.trajectory(field, [1e-5, 0.0, q0], 12.01 * tau, tau / 50, lambda t, c: False, [1, 0, 0])
        assert why == "run.end_time"
        np.testing.assert_allclose(path["centre"][:, 2], logistic(q0, path["t"]), atol=1e-4 * Q_STAR)
        np.testing.assert_allclose(path["centre"][:, 0], 1e-5 + U_P * path["t"], rtol=1e-9)
        assert path["centre"][-1, 2] == pytest.approx(np.sign(q0) * Q_STAR, rel=1e-3)
    # the criterion stops it; outward of an unstable map it leaves the map, said, not extrapolated
    path, why = quasisteady.trajectory(field, [0, 0, 0.5e-6], 12 * tau, tau / 50, lambda t, c: t[-1] > 3 * tau, [1, 0, 0])
    assert why == "focused" and 3 * tau < path["t"][-1] < 3.1 * tau
    away = quasisteady.LiftMap([2], q, -cubic_force(q), np.full((6, 1, 1), R), np.full(6, U_P), omega)
    path, why = quasisteady.trajectory(away, [0, 0, 2.5e-6], 12 * tau, tau / 50, lambda t, c: False, [1, 0, 0])
    assert why == "left the map" and abs(path["centre"][-1, 2]) <= 4e-6


def test_lift_map_over_a_quadrant_mirrors_by_parity_and_integrates_both_directions():
    """A quadrant grid (y < 0, z > 0) of decoupled cubic lifts and a diagonal resistance: the
    particle goes to (-q*, q*/2) along the exact curves of each direction."""
    from foam_cases import quasisteady
    fractions = np.linspace(0, 1, 6)
    q = np.array([(-6e-6 * fy, 3e-6 * fz) for fy in fractions for fz in fractions])
    force = np.column_stack([cubic_force(q[:, 0]), 8 * C * q[:, 1] * ((Q_STAR / 2)**2 - q[:, 1]**2)])
    resistance = np.tile(np.diag([R, 2 * R]), (len(q), 1, 1))
    omega = np.column_stack([np.zeros(len(q)), 1e9 * q[:, 1], -1e9 * q[:, 0]])
    field = quasisteady.LiftMap([1, 2], q, force, resistance, np.full(len(q), U_P), omega)
    f, r, u, w = field.at([1e-6, -0.5e-6])                # the opposite quadrant, by parity
    assert f == pytest.approx([cubic_force(1e-6), 8 * C * -0.5e-6 * ((Q_STAR / 2)**2 - 0.25e-12)], rel=1e-6)
    assert w == pytest.approx([0.0, -500.0, -1e3], rel=1e-6) and u == pytest.approx(U_P)
    assert r == pytest.approx(np.diag([R, 2 * R]), rel=1e-6)
    tau = R / (2 * C * Q_STAR**2)
    path, why = quasisteady.trajectory(field, [0, -0.5e-6, 0.2e-6], 12 * tau, tau / 50, lambda t, c: False, [1, 0, 0])
    np.testing.assert_allclose(path["centre"][:, 1], logistic(-0.5e-6, path["t"]), atol=1e-3 * Q_STAR)
    assert path["centre"][-1, 1:] == pytest.approx([-Q_STAR, Q_STAR / 2], rel=1e-3)


def test_lift_map_resume_reads_back_the_points_a_killed_run_finished(tmp_path):
    """Each held point keeps its result in its case folder; --resume reads those back instead of
    meshing and solving them again (here every point: nothing runs)."""
    from foam_cases import liftmap
    scene = load("migration_sphere.toml", "foam.map_positions=[0.0, 0.3, 0.6]")
    where = liftmap.layout(scene)
    assert where["line"] == 2 and where["spin_axes"] == [1]
    for k, centre in enumerate(liftmap.points(scene, where)):
        folder = tmp_path / "n16" / f"z{(centre[2] - 6e-6) / 6e-6:+.3f}"
        folder.mkdir(parents=True)
        (folder / liftmap.POINT_FILE).write_text(json.dumps({
            "point": folder.name, "centre_m": centre.tolist(), "lateral_force_N": [k * 1e-10],
            "resistance_N_s_m": [[6e-8]], "u_p_m_s": 1.0, "omega_rad_s": [0.0, -1e4 * k, 0.0], "residual": [0, 0],
            "solves": 4, "cells": 100, "state": [1.0, -1e4 * k], "jacobian": [[1.0, 0.0], [0.0, 1.0]]}))
    assert liftmap.resumes(tmp_path)
    found = {}
    rows = liftmap.solve_map(scene, tmp_path, 16, where, 1, found, lambda line: None, resume=True)
    assert [r["lateral_force_N"][0] for r in rows] == pytest.approx([0.0, 1e-10, 2e-10]) and sorted(found) == [(0, 0), (1, 0), (2, 0)]


# A prolate tumbling on the z line: Jeffery's rate at the local shear G q (lambda = 3) and a lift odd in q
# that changes over the orbit (the cubic above x (1 + cos 2 phi / 2 + cos 6 phi / 4), the last the six
# samples' Nyquist term), each with a part even in q and odd in phi (sin 2 phi: imaginary Fourier
# coefficients, which the mirror conjugates). Every coefficient is a cubic in q, so the map interpolates
# them exactly from six orientations on one side of the centre.
LAMBDA, G = 3.0, 4e10                              # aspect ratio, shear rate per metre from the centre [1/(m s)]


def jeffery_rate(q, phi):
    """omega_y of the tumbling prolate: half the vorticity (-G q / 2) x Jeffery's factor, and a
    tilt term even in q (it stays below Jeffery's rate beyond 0.2 um from the centre)."""
    jeffery = -0.5 * G * q * 2 * (LAMBDA**2 * np.sin(phi) ** 2 + np.cos(phi) ** 2) / (LAMBDA**2 + 1)
    return jeffery + 500 * (1 + (q / 1e-6) ** 2) * np.sin(2 * phi)


def orbit_force(q, phi):
    return (cubic_force(q) * (1 + 0.5 * np.cos(2 * phi) + 0.25 * np.cos(6 * phi))
            + 0.1 * C * Q_STAR**3 * (1 + (q / Q_STAR) ** 2) * np.sin(2 * phi))


def test_a_tumbling_map_interpolates_mirrors_and_carries_the_orbit_with_the_position():
    from scipy.integrate import solve_ivp

    from foam_cases import quasisteady
    q = -np.linspace(0, 4e-6, 6)                    # the lower side only
    phi = np.arange(6) * np.pi / 6
    qq, pp = np.meshgrid(q, phi, indexing="ij")
    field = quasisteady.OrbitLine(2, 1, q, phi, orbit_force(qq, pp), np.full(qq.shape, R), np.full(qq.shape, U_P),
                                  jeffery_rate(qq, pp))
    for q0, phi0 in ((-1.3e-6, 0.4), (2.1e-6, 2.0), (3.3e-6, -0.7)):      # the upper side by the mirror
        force, resistance, u_p, rate = field.at([q0], phi0)
        assert force == pytest.approx(orbit_force(q0, phi0), rel=1e-9)
        assert rate == pytest.approx(jeffery_rate(q0, phi0), rel=1e-9)
        assert resistance == pytest.approx(R) and u_p == pytest.approx(U_P)
    # the dwell-weighted average over the orbit and the half-turn time, against quadrature of the exact fields
    from scipy.integrate import quad
    dwell = quad(lambda p: 1 / abs(jeffery_rate(1.5e-6, p)), 0, np.pi, epsabs=0, epsrel=1e-12)[0]
    weighted = quad(lambda p: orbit_force(1.5e-6, p) / abs(jeffery_rate(1.5e-6, p)), 0, np.pi, epsabs=0,
                    epsrel=1e-12)[0]
    average, half_turn = quasisteady.orbit_average(orbit_force(1.5e-6, phi), jeffery_rate(1.5e-6, phi))
    assert half_turn == pytest.approx(dwell, rel=1e-6) and average == pytest.approx(weighted / dwell, rel=1e-6)
    # Jeffery's orbit alone: the half turn pi (lambda + 1 / lambda) / shear
    lam2 = LAMBDA**2
    jeffery = -0.5 * G * 1.5e-6 * 2 * (lam2 * np.sin(phi) ** 2 + np.cos(phi) ** 2) / (lam2 + 1)
    assert quasisteady.orbit_average(np.ones(6), jeffery)[1] == pytest.approx(np.pi * (LAMBDA + 1 / LAMBDA) / (G * 1.5e-6),
                                                                               rel=1e-9)
    assert quasisteady.orbit_average(np.ones(6), np.cos(phi)) is None           # it would stop turning

    tau = R / (2 * C * Q_STAR**2)

    def exact(_, s):
        return [U_P, orbit_force(s[1], s[2]) / R, -jeffery_rate(s[1], s[2])]   # dphi/dt = -omega_y
    path, why = quasisteady.trajectory(field, [0.0, 0.0, 0.5e-6], 4 * tau, tau / 200, lambda t, c: False, [1, 0, 0])
    reference = solve_ivp(exact, (0, 4 * tau), [0.0, 0.5e-6, 0.0], t_eval=path["t"], rtol=1e-10, atol=1e-14)
    assert why == "run.end_time"
    np.testing.assert_allclose(path["centre"][:, 2], reference.y[1], atol=1e-4 * Q_STAR)
    angle = np.arctan2(path["axis"][:, 2], path["axis"][:, 0])
    np.testing.assert_allclose(np.cos(2 * angle), np.cos(2 * reference.y[2]), atol=2e-3)     # ~60 half turns
    assert path["omega"][:, 1] == pytest.approx(jeffery_rate(reference.y[1], reference.y[2]), rel=2e-3, abs=1e-3)
    assert reference.y[2][-1] > 4 * np.pi          # it turned at least twice (phi grows above the centre, where du/dz < 0)


def test_a_tumbling_maps_rows_become_its_orbit_line_and_disordered_rows_are_refused():
    """liftmap.field_of reads the solved rows (point by point, orientation by orientation) into the
    OrbitLine the trajectory uses, and its orbit averages per point; rows out of that order fail."""
    from core.record import Failed
    from foam_cases import liftmap
    q, phi, mid = -np.linspace(0, 4e-6, 6), np.arange(6) * np.pi / 6, np.array([8e-6, 12e-6, 6e-6])
    rows = [{"centre_m": [8e-6, 12e-6, 6e-6 + z], "phi_rad": p, "lateral_force_N": [orbit_force(z, p)],
             "resistance_N_s_m": [[R]], "u_p_m_s": U_P, "omega_rad_s": [0.0, jeffery_rate(z, p), 0.0]}
            for z in q for p in phi]
    where = {"axes": [2], "spin_axes": [1], "tumbles": True, "line": 2}
    assert liftmap.field_of(rows, where, mid).at([1.5e-6], 0.3)[0] == pytest.approx(orbit_force(1.5e-6, 0.3), rel=1e-9)
    averages = liftmap.orbit_averages(rows, where)
    assert averages[0]["half_turn_s"] is None                  # on the centre it would not turn
    assert averages[2]["u_p_m_s"] == pytest.approx(U_P) and averages[2]["lateral_velocity_m_s"] == pytest.approx(
        averages[2]["lateral_force_N"] / R)
    rows[0], rows[1] = rows[1], rows[0]
    with pytest.raises(Failed):
        liftmap.field_of(rows, where, mid)
