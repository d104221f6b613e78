"""The lift scenario without engines: its refusals, scales, reference, equilibria and statistics."""
import json
import math
import re

import numpy as np
import pytest

from comparison import lift
from core import engine, scene as scenes, statistics
from sph_case import lift as sph_lift
from tests.conftest import load

SPHERE = "lift_sphere.toml"


def refusal(*overrides, methods=()):
    with pytest.raises(scenes.InputError) as caught:
        engine.check(load(SPHERE, *overrides), methods)
    error = caught.value
    return error.lines if isinstance(error, scenes.SceneError) else str(error).splitlines()


def test_positions_give_centres_on_the_line_and_one_case_each():
    scene = load(SPHERE)
    assert [label for label, _ in scene.cases()] == ["z+0.000", "z+0.100", "z+0.200", "z+0.300", "z+0.400", "z+0.520"]
    one = scene.with_values(scene.cases()[2][1])
    assert one.cases() == []                       # a single position is one run
    assert one["particle.center"] == pytest.approx([8e-6, 12e-6, 6e-6 + 0.2 * 6e-6])
    assert one.wall_gap(0.2) == pytest.approx(6e-6 * 0.8 - 1.8e-6)


def test_lift_scale_and_reynolds_numbers_follow_the_duct_series():
    scene = load(SPHERE)
    # U_max / U_mean of an aspect-ratio-2 duct is 1.99 (series); Re = 10 on U_mean and D_h = 16 um
    assert scene.u_max / scene.u_mean == pytest.approx(1.9918, rel=1e-3)
    assert scene.lift_scale == pytest.approx(1000 * scene.u_max**2 * 1.8e-6**4 / 12e-6**2)
    assert scene.particle_reynolds == pytest.approx(scene.u_max * 1.8e-6**2 / (1e-6 * 12e-6))


def test_the_first_guess_is_faxen_velocity_and_half_the_vorticity():
    scene = load(SPHERE)
    velocity, spin = scene.undisturbed([8e-6, 12e-6, 6e-6])
    assert velocity == pytest.approx(scene.u_max - 1.8e-6**2 / 6 * scene.body_force / scene.nu)
    assert np.abs(spin).max() < 1e-6 * scene.u_max / 12e-6    # no shear on the centreline
    velocity, spin = scene.undisturbed(scene.centre(0.5))
    assert spin[1] < 0 and abs(spin[2]) < 1e-6 * abs(spin[1])  # du/dz < 0 above the centre


def test_a_prolate_is_held_logrolling_or_tumbling_and_its_radius_is_the_equal_volume_one():
    scene = load(SPHERE, "particle.semi_axes=[3e-6, 1e-6, 1e-6]", "particle.axis=[0, 1, 0]",
                 "lift.positions=[0.0, 0.2]")
    assert scene.radius == pytest.approx((3e-6 * 1e-6 * 1e-6) ** (1 / 3))
    assert scene.reach() == pytest.approx(1e-6) and not scene.tumbles    # the major axis across the line
    tumbling = load(SPHERE, "particle.semi_axes=[3e-6, 1e-6, 1e-6]", "particle.axis=[1, 0, 0]", "lift.positions=[0.2]")
    assert tumbling.tumbles and tumbling.reach() == pytest.approx(3e-6)  # it turns through the line
    [line] = refusal("particle.semi_axes=[3e-6, 1e-6, 1e-6]", "particle.axis=[1, 1, 0]")
    assert line.startswith("particle.axis") and "kayaking" in line and "[0.0, 1.0, 0.0]" in line
    [line] = refusal("particle.semi_axes=[3e-6, 1e-6, 1e-6]", "particle.axis=[1, 0, 0]", "lift.positions=[0.2]",
                     methods=["sph"])
    assert line.startswith("particle.axis") and "SPH's held lift of a tumbling prolate" in line
    [line] = refusal("particle.semi_axes=[3e-6, 1e-6, 1e-6]", "particle.axis=[1, 0, 0]", "lift.positions=[0.6]")
    assert line.startswith("lift.positions") and "cut the wall" in line      # the semi-major axis reaches it


@pytest.mark.parametrize("overrides, methods, starts, says", [
    (["lift.positions=[0.0, 0.8]"], [], "lift.positions", "would cut the wall), allowed: |position| < 0.700"),
    (["lift.positions=[0.0, 0.6]"], ["sph"], "lift.positions", "allowed: |position| <= 0.533"),
    (["lift.positions=[0.1, 0.1]"], [], "lift.positions", "distinct"),
    (["particle.center=[8e-6, 12e-6, 6e-6]"], [], "particle.center", "set by lift.positions"),
    (["lift.line='x'"], [], "lift.line", "z, y"),
    (["foam.surface_level=0", "lift.positions=[0.6]"], ["foam"], "lift.positions", "two surface cells"),
    (["foam.cells_across=4"], ["foam"], "foam.cells_across", "wider than the particle's minor diameter"),
])
def test_bad_positions_and_keys_are_refused_with_one_line(overrides, methods, starts, says):
    [line] = refusal(*overrides, methods=methods)
    assert line.startswith(starts) and says in line


def test_a_lift_scene_without_a_particle_is_refused():
    with pytest.raises(scenes.SceneError) as caught:
        scenes.build({"channel.width": 24e-6, "channel.height": 12e-6, "channel.length": 16e-6,
                      "flow.kind": "lift", "flow.reynolds": 10.0})
    assert caught.value.lines[0].startswith("particle.semi_axes")


def test_the_hood_reference_applies_to_a_sphere_in_an_aspect_ratio_2_duct_only():
    scene = load(SPHERE)
    p, c4, two_term = scene.reference()
    assert c4[0] == 0 and np.all(c4[1:6] > 0) and c4[-1] < 0   # outward near the centre, inward at the wall
    # the sphere's a/H = 0.15 moves the zero crossing of c4 + (a/H) c5 well inside that of c4
    assert lift.equilibria_of({"position": p, "c_l": two_term, "error": 0 * p})[0]["position"] < \
        lift.equilibria_of({"position": p, "c_l": c4, "error": 0 * p})[0]["position"]
    assert load(SPHERE, "channel.width=36e-6").reference() is None
    assert load(SPHERE, "particle.semi_axes=[3e-6, 1e-6, 1e-6]", "particle.axis=[0, 1, 0]").reference() is None


def test_equilibria_are_zero_crossings_stable_where_the_lift_falls_outward():
    curve = {"position": np.array([0.0, 0.2, 0.4, 0.6]), "c_l": np.array([0.0, 1.0, -1.0, 2.0]),
             "error": np.array([0.1, 0.1, 0.1, 0.1])}
    found = lift.equilibria_of(curve)
    assert [round(e["position"], 6) for e in found] == [0.3, round(0.4 + 0.2 / 3, 6)]
    assert [e["stable"] for e in found] == [True, False]
    # two points of slope 10 per unit position, each +-0.1: the crossing is known to +-0.1 * sqrt(2) / 2 / 10
    assert found[0]["error"] == pytest.approx(0.1 * math.sqrt(0.5) / 10)


def test_block_averaging_recovers_the_standard_error_of_correlated_samples():
    rng = np.random.default_rng(7)
    white = rng.normal(size=2**14)
    stats = statistics.block_average(white)
    assert stats["standard_error"] == pytest.approx(1 / math.sqrt(white.size), rel=0.25)
    phi = 0.9                                  # AR(1): SE grows by sqrt((1 + phi)/(1 - phi)) = 4.36
    x = np.zeros(2**16)
    noise = rng.normal(size=x.size)
    for i in range(1, x.size):
        x[i] = phi * x[i - 1] + noise[i]
    stats = statistics.block_average(x)
    exact = math.sqrt((1 + phi) / (1 - phi)) * x.std() / math.sqrt(x.size)
    assert stats["standard_error"] == pytest.approx(exact, rel=0.3) and stats["correlation_factor"] > 3
    assert statistics.block_average(white[:10])["standard_error"] == math.inf


def test_a_stationary_lift_keeps_its_running_mean_near_the_end_and_a_falling_one_does_not():
    """The drift check of issue 15: white noise about 1.5, the running mean watched over the second
    half (where its own scatter is one final standard error), strays under 3; the same noise on a
    lift falling from 1.9 to 0.5 over the run (the held SPH sphere's, docs/lift.md) strays by many."""
    rng = np.random.default_rng(3)
    noise = rng.normal(scale=0.4, size=4000)
    steady = statistics.running_mean_drift(1.5 + noise, 2000)
    assert steady["largest_in_standard_errors"] < 3 and 1.45 < steady["lowest"] < steady["highest"] < 1.55
    falling = statistics.running_mean_drift(np.linspace(1.9, 0.5, noise.size) + noise, 400)
    assert falling["largest_in_standard_errors"] > 5 and falling["highest"] > 1.6
    assert math.isnan(statistics.running_mean_drift(noise[:10], 400)["largest_in_standard_errors"])


def test_the_lift_by_remesh_phase_shows_a_fall_across_the_cycle():
    """A lift held at 2 for the first half of each cycle and falling to 0.5 by its end (as the 35-us
    remesh's did, docs/lift.md): the fifths' means fall; a steady one's are equal."""
    phase = np.arange(5000) % 250 / 250
    falling = np.where(phase < 0.5, 2.0, 2.0 - 3.0 * (phase - 0.5))
    means = statistics.phase_means(phase, falling, 5)
    assert means[:2] == pytest.approx([2.0, 2.0]) and means[4] == pytest.approx(0.806, abs=0.01)
    assert statistics.phase_means(phase, np.full(phase.size, 1.5), 5) == pytest.approx([1.5] * 5)
    assert math.isnan(statistics.phase_means([0.1, 0.3], [1.0, 2.0], 5)[4])


def test_the_bench_of_a_bracket_gives_the_grid_convergence_of_the_equilibrium_itself():
    """Three levels h, 3h/4, 9h/16 whose C_L line crosses zero at 0.6 + 2 h^2 (a second-order
    equilibrium): each level's crossing, the observed order 2 and the extrapolated 0.6; the bench
    runs one per level and position, and the stability sweep takes the first position alone."""
    from xcheck import studies

    scene = load("lift_prolate.toml", "bench.lift_positions=[0.65,0.55,0.6]", "compare.methods=['foam']",
                 "bench.foam_cells_across=[12,16,21]")           # (any order)
    runs = studies.bench_runs(scene)
    assert len(runs) == 9 and {r[2]["lift.positions"][0] for r in runs} == {0.55, 0.6, 0.65}
    assert len({r[1] for r in runs}) == 9                                  # each its own folder
    swept = studies.stability_runs(load("lift_prolate.toml", "bench.lift_positions=[0.65,0.55,0.6]"))
    assert swept and all(run[4]["lift.positions"] == [0.65] for run in swept)
    rows = []
    for h in (0.1, 0.075, 0.05625):
        crossing = 0.6 + 2 * h**2
        rows += [{"method": "foam", "resolution_m": h, "position": p, "c_l": 10 * (crossing - p)} for p in (0.65, 0.55, 0.6)]
    rows.append({"method": "foam", "resolution_m": 0.1, "position": 0.5, "c_l": 1.0})     # one level only: not used
    found = scene.bench_convergence(rows)["equilibrium_convergence"]["foam"]
    assert found["positions"] == pytest.approx([0.6 + 2 * h**2 for h in (0.05625, 0.075, 0.1)])
    assert found["order"] == pytest.approx(2.0, rel=1e-6) and found["extrapolated"] == pytest.approx(0.6, rel=1e-9)
    assert "stable equilibrium" in scene.bench_text(scene.bench_convergence(rows), {"foam": "OpenFOAM"})


def test_a_tumbling_prolates_held_lift_is_its_dwell_weighted_orbit_average():
    """Six held orientations with Jeffery's rate and a lift F (1 + cos 2 phi + sin 2 phi + cos 6 phi):
    the average weighs each by 1/|rate|, <cos 2n phi> = rho^n with rho = (lambda - 1) / (lambda + 1)
    (it dwells along the flow), <sin 2 phi> = 0 (the orbit's symmetry); the 6-phi term is the
    samples' Nyquist term. Without a turn (no shear) the held orientation nearest the release is kept."""
    from foam_cases import lift as foam_lift

    lam, shear, force = 3.0, 1e5, 1e-10
    phi = np.arange(6) * np.pi / 6
    rate = -shear * (lam**2 * np.sin(phi) ** 2 + np.cos(phi) ** 2) / (lam**2 + 1)
    held = [{"phi_rad": p, "omega_rad_s": w, "force_N": np.array([0.0, 0.0, force * (1 + np.cos(2 * p) + np.sin(2 * p) + np.cos(6 * p))]),
             "u_p_m_s": 1.0} for p, w in zip(phi, rate)]
    found = foam_lift.orbit(held, [1.0, 0.0, 0.0], 2)
    rho = (lam - 1) / (lam + 1)
    assert found["force_N"][2] == pytest.approx(force * (1 + rho + rho**3), rel=1e-9)
    assert found["half_turn_s"] == pytest.approx(np.pi * (lam + 1 / lam) / shear, rel=1e-9)
    assert found["omega_rad_s"] < 0 and found["u_p_m_s"] == pytest.approx(1.0)
    still = [{**h, "omega_rad_s": 1e-3 * np.sin(2 * h["phi_rad"])} for h in held]      # turns neither way
    kept = foam_lift.orbit(still, [0.0, 0.0, 1.0], 2)
    assert kept["phi_rad"] == pytest.approx(np.pi / 2) and "does not turn" in kept["orbit"]


def test_the_report_shows_each_sph_positions_drift_next_to_its_lift(tmp_path):
    """A line's report: the SPH cells carry the running mean's drift (standard errors), the mesh's
    none; a result read back from before the drift was recorded shows none either."""
    from core.record import RunRecord
    scene = load(SPHERE, "lift.positions=[0.2,0.4]")
    sph = [{"position": 0.2, "c_l": 1.79, "error": 0.07, "running_mean_drift": 1.34},
           {"position": 0.4, "c_l": 1.05, "error": 0.11}]
    foam = [{"position": p, "c_l": c, "error": 0.2, "running_mean_drift": None} for p, c in ((0.2, 1.95), (0.4, 1.81))]
    results = {"foam": (RunRecord(method="foam"), foam), "sph": (RunRecord(method="sph"), sph)}
    scene.report(results, {"foam": "OpenFOAM", "sph": "SPH"}, tmp_path)
    page, summary = (tmp_path / "report.html").read_text(), json.loads((tmp_path / "summary.json").read_text())
    assert "+1.790 +- 0.070 (drift 1.3)" in page and "+1.050 +- 0.110<" in page and page.count("(drift") == 1
    assert summary["curves"]["sph"]["drift"][0] == 1.34 and summary["curves"]["foam"]["drift"] == [None, None]


def test_the_sph_held_force_is_averaged_over_every_step_not_sampled_in_phase_with_the_filter(tmp_path):
    """A density filter every 20 steps makes the held force a sawtooth of that period (at 0.4 of
    lift_stokes: C_L +1.6 right after a filter, +9.6 before the next; docs/lift.md). Rows every 10
    steps taking the force as it stands would read only two phases of it (+7.6 against the all-step
    mean +5.9): the deck's force and torque columns are means over every step since the last row."""
    scene = load("lift_stokes.toml")
    one = scene.with_values(scene.cases()[0][1])
    deck, _, plan = sph_lift.write_deck(one, tmp_path)
    text = deck.read_text()
    assert one["sph.filter_every"] % plan["progress_every"] == 0          # the phase-locked case
    mean = re.search(r"^fix\s+body_mean\s+all\s+ave/time\s+1\s+\$\{progress_every\}\s+\$\{progress_every\}\s+&\n\s+"
                     r"(.*)$", text, re.M)
    assert mean is not None
    averaged = mean[1].split()
    for k, name in enumerate(("force_x", "force_y", "force_z", "torque_x", "torque_y", "torque_z")):
        assert averaged[k] == f"v_{name}"
        assert re.search(rf"^variable\s+{name}\s+equal\s+f_body\[1\]\[{(7, 8, 9, 17, 18, 19)[k]}\]\s*$", text, re.M)
    thermo = re.search(r"^thermo_style\s+custom\s+((?:.*&\n)*.*)$", text, re.M)[1].replace("&\n", " ").split()
    assert thermo[2:5] == ["f_body_mean[1]", "f_body_mean[2]", "f_body_mean[3]"]
    assert not {f"f_body[1][{k}]" for k in (7, 8, 9, 17, 18, 19)} & set(thermo)
