"""Tiny real runs of both engines: physics against the duct series and against each other."""
import csv
import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from comparison import bench, rotation
from core import analytic
from foam_cases import case as foam
from sph_case import bodies, case as sph, deck, field, lift
from sph_case import walls
from xcheck import studies
from xcheck.cli import main
from xcheck.studies import run_method
from tests.conftest import DUCT, SCENES, load

pytestmark = pytest.mark.engine
FAST_SPH = ["flow.reynolds=5"]          # the demo duct at a lower Re: same grid, a third of the steps


def summary(path):
    return json.loads((path / "summary.json").read_text())


# --- OpenFOAM ------------------------------------------------------------------------------
def test_foam_demo_resolution_within_one_percent(duct, tmp_path):
    record, _ = run_method(duct(), "foam", tmp_path)
    assert record.status == "ok" and record.diagnostics["steady"]
    assert record.errors["l2"] <= 0.01
    assert record.diagnostics["reynolds_reached"] == pytest.approx(10, rel=0.01)


def test_foam_second_order_convergence(duct, tmp_path):
    """Error at the cell centres themselves (no resampling) falls as the square of the cell size."""
    errors, lengths = [], []
    for cells in (5, 10, 20):
        scene = duct(f"foam.cells_across={cells}")
        record, samples = foam.run_field(scene, tmp_path / str(cells), say=lambda _: None)
        y, z = samples["points"].T
        exact = analytic.duct_velocity(y - scene["channel.width"] / 2, z - scene["channel.height"] / 2,
                                       scene["channel.width"], scene["channel.height"], scene.body_force, scene.nu)
        errors.append(np.sqrt(np.mean((samples["u"] - exact) ** 2) / np.mean(exact**2)))
        lengths.append(1 / cells)
    assert 1.8 <= bench.observed_order(lengths, errors) <= 2.2


def test_foam_parallel_matches_serial(duct, tmp_path):
    scene = duct("foam.cells_across=10")
    _, serial = run_method(scene, "foam", tmp_path / "serial", 1)
    record, parallel = run_method(scene, "foam", tmp_path / "parallel", 2)
    assert record.ranks == 2 and (tmp_path / "parallel/case/processor1").is_dir()
    np.testing.assert_allclose(parallel, serial, rtol=1e-6)


def test_foam_aspect_ratio_three_by_set_into_a_relative_folder(tmp_path, monkeypatch):
    """Through the CLI with a relative --out (as `make demo` runs): the case folder is found."""
    monkeypatch.chdir(tmp_path)
    code = main(["run", str(DUCT), "--method", "foam", "--out", "rel", "--set", "channel.width=30e-6",
                 "--set", "outputs.write=['foam_vtk']"])
    record = summary(tmp_path / "rel")["record"]
    assert code == 0 and record["counts"]["cells_y"] == 3 * record["counts"]["cells_z"]
    assert record["errors"]["l2"] <= 0.01
    assert list((tmp_path / "rel/case/VTK").glob("*.vtm")) and not (tmp_path / "rel/velocity.vtr").exists()


# --- SPH -------------------------------------------------------------------------------------
def test_stock_walls_act_wider_than_the_duct(duct, tmp_path):
    """The offset the calibration removes: stock walls give a centreline well above the series."""
    scene = duct(*FAST_SPH, "sph.wall_treatment=none", "outputs.write=['sph_particles']")
    record, _ = run_method(scene, "sph", tmp_path)
    assert record.status == "ok" and record.diagnostics["wall_offset_m"] == 0
    assert record.errors["centreline"] > 0.10
    # it wrote what it was asked for (the particles) and nothing else (no field, no raw dump)
    import pyvista
    assert pyvista.read(tmp_path / "particles.vtp").n_points == record.counts["fluid_atoms"]
    assert not (tmp_path / "velocity.vtr").exists() and not (tmp_path / "field.dump").exists()


def test_wall_calibration_reproduces_the_stored_table(tmp_path):
    """One calibration point rerun: the stored offset still describes this LAMMPS build."""
    scene = studies.calibration_scene(studies.CALIBRATION_H, 3.0)
    record, samples = field.run(scene, tmp_path, plates=True, say=lambda _: None)
    fit = studies.fit_offset(scene, samples)
    h = deck.h(scene)
    assert fit["offset_m"] == pytest.approx(walls.offset(h, deck.spacing(scene)), abs=0.01 * h)
    assert 0.15 < fit["offset_over_h"] < 0.3          # ~0.2 h, as seen in the probes


def test_body_calibration_reproduces_the_stored_table(tmp_path):
    """The smallest calibration sphere rerun (about 3 s): the drag balances the driving force, the
    effective radius lies inside the lattice body as the table says, and the table still holds."""
    h = studies.BODY_CALIBRATION_H
    radius = studies.BODY_SIZES[0] * h
    record, result = bodies.run_sphere_drag(tmp_path, h, h / 3, radius, say=lambda _: None)
    assert record.status == "ok", record.message
    assert result["drag_balance"] == pytest.approx(1.0, abs=5e-3)
    offset = result["effective_radius_m"] - result["lattice_radius_m"]
    assert -0.25 * h < offset < -0.1 * h                # the walls' offset is about 0.2 h
    assert offset == pytest.approx(walls.body_offset(h, h / 3, radius), abs=0.01 * h)


def test_a_density_filter_that_leaves_the_body_alone_keeps_its_calibration_and_resetting_it_shrinks_it(tmp_path):
    """The calibration's a = h sphere (h/dx = 3, about 4 s each) unfiltered, under `shepard_walls` (in the
    cube, which has no walls, the fluid's densities only: measured -0.16% on 2 ranks) and under
    `shepard_all` (the body's too: -1.3% and -1.6% in two runs): only a filter that leaves the body alone
    keeps the table. Under each the steady drag balances the fluid's drive to 0.2%, the drag averaged over
    every step (measured 1.0005, 1.0001, 1.0001; read at the rows alone, two phases of the filter's
    sawtooth, `shepard_all`'s was 1.0061)."""
    h = studies.BODY_CALIBRATION_H
    radius = {}
    for density_filter in ("none", "shepard_walls", "shepard_all"):
        (tmp_path / density_filter).mkdir()
        record, result = bodies.run_sphere_drag(tmp_path / density_filter, h, h / 3, h, say=lambda _: None,
                                                density_filter=density_filter)
        assert record.status == "ok", record.message
        assert result["drag_balance"] == pytest.approx(1.0, abs=2e-3), density_filter
        radius[density_filter] = result["effective_radius_m"]
    deck_text = (tmp_path / "shepard_walls/in.drag.lmp").read_text()
    assert deck_text.count("variable        density_filter index shepard_walls\n") == 1
    assert radius["shepard_walls"] == pytest.approx(radius["none"], rel=0.005)
    assert radius["shepard_all"] < 0.9925 * radius["none"]


def test_throughput_probe_counts_the_skin(duct, tmp_path):
    """A neighbour skin of 0.25 h lists pairs out to 1.25 h, so about (1/1.25)^3 = 51% of them are
    inside the kernel."""
    row = sph.throughput(duct(), tmp_path, 1, steps=50)
    assert row["steps"] == 50 and row["atoms"] == 7326 and row["atom_steps_per_s"] > 0
    assert 0.4 < row["inside_fraction"] < 0.65


def test_blow_up_is_detected_and_not_written(duct, tmp_path):
    scene = duct("flow.reynolds=50", "sph.stress_test=true", "sph.dt_factor=7.5")
    record, field = run_method(scene, "sph", tmp_path)
    assert record.status == "unstable" and field is None
    assert "density spread" in record.message or "lost atoms" in record.message
    assert not (tmp_path / "field.dump").exists() and not (tmp_path / "velocity.vtr").exists()
    assert summary(tmp_path)["status"] == "unstable" and (tmp_path / "log.lammps").exists()


def test_a_jittered_fluid_flows_slower_and_the_particle_shift_restores_it(duct, tmp_path):
    """The demo duct from its lattice, from the lattice jittered by +-0.1 dx, and jittered with the
    particle shift on: the disorder alone slows the flow (measured -2.2%, L2 1.0% -> 3.8%: the
    sums of Morris' term, calibrated on the lattice, act otherwise on disordered particles;
    docs/stability.md); the shift brings it back to the lattice's (-0.05%)."""
    runs = {}
    for label, extra in {"lattice": [], "jittered": ["sph.initial_disorder=0.1"],
                         "shifted": ["sph.initial_disorder=0.1", "sph.particle_shift=fickian"]}.items():
        record, _ = run_method(duct(*extra), "sph", tmp_path / label, np_ranks=2)
        assert record.status == "ok" and record.diagnostics["steady"], label
        runs[label] = record
    mean = {label: record.diagnostics["u_mean_m_s"] for label, record in runs.items()}
    assert mean["jittered"] < 0.985 * mean["lattice"]
    assert mean["shifted"] == pytest.approx(mean["lattice"], rel=0.005)
    assert runs["shifted"].errors["l2"] < 1.25 * runs["lattice"].errors["l2"] < runs["jittered"].errors["l2"]


def test_a_remeshed_duct_flows_as_the_unremeshed_one_on_the_series(duct, tmp_path):
    """sph.remesh_every = a third of a decay time: between the loop's parts every atom is put back on its
    own starting site, with the quadratic fit of the old velocities (exact on a parabola) and its
    density's excess over its kernel sum. Over three decay times the duct is remeshed after every chunk
    but the last, samples all its frames once at the end, and flows as it does unremeshed: mean
    velocity within 0.2%, L2 against the series within 0.1 percentage points (refitting the densities
    as they were lowered them at every remesh and slowed the flow by about 0.09% each). With the
    scene's steady tolerance, a change per decay time asked of each chunk in proportion, it stops
    steady in a part before the last."""
    decay = duct(*FAST_SPH).decay_time
    three_decays = [*FAST_SPH, f"run.end_time={3 * decay!r}", "run.steady_tolerance=1e-9"]
    every = f"sph.remesh_every={decay / 3!r}"
    runs = {}
    for label, extra in {"lattice": three_decays, "remeshed": [*three_decays, every], "steady": [*FAST_SPH, every]}.items():
        record, _ = run_method(duct(*extra), "sph", tmp_path / label, np_ranks=2)
        assert record.status == "ok" and record.diagnostics["steady"] == (label == "steady"), label
        runs[label] = record
    remeshed, lattice, steady = runs["remeshed"], runs["lattice"], runs["steady"]
    chunks = remeshed.diagnostics["steps_planned"]["max_chunks"]
    assert remeshed.diagnostics["remeshes"] == chunks - 1 >= 6 and remeshed.diagnostics["remesh_body_atoms"] == [0, 0]
    assert remeshed.counts["sample_frames"] == steady.counts["sample_frames"] == field.SAMPLE_FRAMES
    assert remeshed.diagnostics["u_mean_m_s"] == pytest.approx(lattice.diagnostics["u_mean_m_s"], rel=0.002)
    assert abs(remeshed.errors["l2"] - lattice.errors["l2"]) < 1e-3
    assert 1 <= steady.diagnostics["remeshes"] < steady.diagnostics["steps_planned"]["max_chunks"] - 1


def test_interrupted_run_keeps_logs_and_says_so(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "xcheck.cli", "run", str(DUCT), "--method", "sph",
                             "--out", str(out)], stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not (out / "log.lammps").exists() and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(1.0)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 130
    result = summary(out)
    assert result["status"] == "interrupted" and (out / "log.lammps").stat().st_size > 0


# --- both, through the command line ------------------------------------------------------------
def test_compare_sph_and_foam_against_series_and_each_other(tmp_path, capsys):
    out = tmp_path / "compare"
    code = main(["compare", str(DUCT), "--np", "2", "--out", str(out)] + sum((["--set", s] for s in FAST_SPH), []))
    err = capsys.readouterr().err
    assert code == 0 and "sph: t =" in err               # progress shown while SPH runs
    result = summary(out)
    c = result["comparison"]
    assert c["foam_vs_analytic"]["l2"] <= 0.01
    assert c["sph_vs_analytic"]["l2"] <= 0.02 and c["sph_vs_foam"]["l2"] <= 0.02
    # the calibrated Morris viscosity (measured on plane Poiseuille flow): uncalibrated, the SPH
    # centreline was 0.95% low and the L2 error 1.42%
    assert abs(c["sph_vs_analytic"]["centreline"]) < 0.005 and c["sph_vs_analytic"]["l2"] < 0.012
    assert result["pass"] is True
    sph_record = result["methods"]["sph"]
    assert sph_record["ranks"] == 2 and sph_record["diagnostics"]["lost_atoms"] == 0
    assert sph_record["diagnostics"]["density_spread"] < 0.01 and sph_record["diagnostics"]["steady"]
    # started on the analytic profile, steady after the two decay times the check needs (from rest: nine)
    plan = sph_record["diagnostics"]["steps_planned"]
    assert sph_record["diagnostics"]["steps"] <= 2 * plan["check_every"] + plan["sample_steps"]
    html = (out / "report.html").read_text()
    assert "profiles.png" in html and "error_maps.png" in html
    import pyvista
    mesh = pyvista.read(out / "fields.vtr")
    assert {"u_analytic", "u_sph", "u_foam"} <= set(mesh.point_data.keys())
    assert not (out / "sph/particles.vtp").exists() and not (out / "foam/case/VTK").exists()

    # a run folder is never overwritten: the same --out is refused and the results stay
    assert main(["compare", str(DUCT), "--out", str(out)]) == 2
    assert summary(out) == result


# --- a spheroid in shear -------------------------------------------------------------------------
SMALL_JEFFERY = ["channel.height=16e-6", "channel.width=8e-6", "channel.length=12e-6",
                 "particle.center=[6e-6, 4e-6, 8e-6]"]


def test_sph_spheroid_turns_half_a_jeffery_orbit_and_stops(tmp_path):
    scene = load("jeffery_l2.toml", *SMALL_JEFFERY)
    record, _ = run_method(scene, "sph", tmp_path, 2)
    d = record.diagnostics
    assert record.status == "ok" and d["lost_atoms"] == 0
    # a small periodic box (images 6 um apart, 2a/H = 0.375) and a coarse body: within 25% of Jeffery
    # (the shipped, larger scenes measure -14% to +7%, docs/couette.md); a body of the wrong size or axis is not
    assert abs(record.errors["period"]) < 0.25
    assert np.pi <= d["turned_rad"] < 1.1 * np.pi                    # stopped soon after half an orbit
    assert d["simulated_time_s"] < 0.6 * scene.jeffery_period
    assert d["aspect_ratio_effective"] == pytest.approx(2.0, rel=0.1)      # the calibrated body's size
    assert d["body_semi_axes_lattice_m"][1] > scene["particle.semi_axes"][1]  # grown by the body offset
    assert not list(tmp_path.glob("*.dump"))
    rows = np.loadtxt(tmp_path / "rotation.csv", delimiter=",", skiprows=1)
    assert np.all(np.diff(rows[:, 1]) <= 1e-3)                       # the axis turns one way: phi falls
    centres, rate = rotation.rate_curve(rows[:, 1], rows[:, 2])
    assert abs(np.degrees(centres[np.nanargmax(rate)]) - 90) < 20    # fastest across the flow,
    assert np.nanmax(rate) / np.nanmin(rate) > 2.5                    # slowest along it (Jeffery: 4)


@pytest.mark.parametrize("pairs, low, high", [("interacting", 0.9, 1.05), ("excluded", 1.25, 1.7)])
def test_sph_sphere_spins_at_half_the_shear_rate_with_its_own_pairs(tmp_path, pairs, low, high):
    """A sphere in shear turns at shear_rate / 2 (Stokes, any size). Morris' viscous force is not
    central: only with the body's own pairs does it vanish on each body particle in a rigid
    rotation; without them the body spins too fast. Measured at a = 0.75 h in jeffery_l2's box:
    0.93 and 1.38 x; at a = 1.2 h in the duct: 0.998 and 1.44 x."""
    scene = load("jeffery_l2.toml", *SMALL_JEFFERY, "particle.semi_axes=[1.5e-6, 1.5e-6, 1.5e-6]",
                 "run.end_time=2e-5", f"sph.body_pairs={pairs}")
    record, _ = run_method(scene, "sph", tmp_path, 2)
    assert record.status == "ok", record.message
    rows = np.loadtxt(tmp_path / "rotation.csv", delimiter=",", skiprows=1)
    spin = np.mean(np.abs(rows[rows[:, 0] > 1e-5, 2]))        # after 4 spin-up times b^2/nu
    assert low < spin / (scene["flow.shear_rate"] / 2) < high


def test_regularised_fluid_holds_its_density_and_keeps_the_sphere_spinning_at_half_the_shear_rate(tmp_path):
    """sph.density_filter = shepard and sph.particle_shift = fickian (the plugin's fix sph/regularise,
    in plain lmp): over the same 20 us the sphere test above spreads the fluid
    density by 0.68% uncorrected, 0.25% filtered (measured); the spin stays at half the shear rate."""
    scene = load("jeffery_l2.toml", *SMALL_JEFFERY, "particle.semi_axes=[1.5e-6, 1.5e-6, 1.5e-6]",
                 "run.end_time=2e-5", "sph.body_pairs=interacting", "sph.density_filter=shepard",
                 "sph.particle_shift=fickian")
    record, _ = run_method(scene, "sph", tmp_path, 2)
    d = record.diagnostics
    assert record.status == "ok", record.message
    assert d["regularise_calls"] == d["steps"] // scene["sph.filter_every"] + 1     # and once at the start
    assert d["density_spread"] < 0.0045
    rows = np.loadtxt(tmp_path / "rotation.csv", delimiter=",", skiprows=1)
    spin = np.mean(np.abs(rows[rows[:, 0] > 1e-5, 2]))
    assert 0.9 < spin / (scene["flow.shear_rate"] / 2) < 1.05


def test_stability_sweep_marks_each_run_by_its_symptom(tmp_path):
    out = tmp_path / "sweep"
    code = main(["stability", str(DUCT), "--out", str(out),
                 "--set", "stability.dt_factors=[1.0, 7.5]", "--set", "stability.sound_speed_factors=[10.0]",
                 "--set", "stability.decay_times=1.0"])
    assert code == 0
    rows = {r["x"]: r for r in summary(out)["rows"]}
    assert rows[1.0]["status"] == "ok" and rows[1.0]["density_spread"] < 0.01
    assert rows[7.5]["status"] == "unstable" and "density spread" in rows[7.5]["symptom"]
    html = (out / "stability.html").read_text()
    assert "stable (spread" in html and "unstable: blow-up detected" in html


def test_quasi_static_sphere_turns_at_half_the_shear_rate(tmp_path):
    """A sphere (lambda = 1) at the centre of the cell: torque-free rotation at shear_rate / 2."""
    scene = load("jeffery_l2.toml", *SMALL_JEFFERY, "particle.semi_axes=[1.5e-6, 1.5e-6, 1.5e-6]",
                 "foam.orientations=3", "foam.surface_level=2", "foam.cells_across=16")
    record, curve = run_method(scene, "foam", tmp_path)
    assert record.status == "ok" and all(q["mesh_ok"] for q in record.diagnostics["mesh_quality"])
    np.testing.assert_allclose(curve["rate"], scene["flow.shear_rate"] / 2, rtol=0.01)
    assert record.errors["period"] == pytest.approx(0, abs=0.01)       # Jeffery at lambda = 1: 4 pi / shear


def test_overset_component_that_would_reach_a_cyclic_patch_is_refused(capsys):
    """Coarse background cells widen the automatic margin until the turning component would
    cross the x-cyclic patches (where overset silently makes every cell a hole): refused first."""
    code = main(["run", str(DUCT.parent / "jeffery_l2.toml"), "--method", "overset",
                 "--set", "overset.cells_across=16"])
    err = capsys.readouterr().err
    assert code == 2 and "channel.length = 1.6e-05" in err and "cyclic patches xlo/xhi" in err
    assert main(["run", str(DUCT), "--method", "overset"]) == 2
    assert "method 'overset': not for flow.kind = 'duct', allowed: foam, sph" in capsys.readouterr().err


def test_overset_free_spheroid_turns_at_jeffery_rate(tmp_path):
    """A tiny real overset run, 0.08 of an orbit from Jeffery's spin at phi = 0: past its start-up
    kick the free body's spin follows Jeffery's rate at its orientation, which rises as it turns,
    well above the start spin that a body no fluid torque acted on would keep (with a component
    margin of 1.5 cells instead of 3 it turned at half Jeffery's rate)."""
    scene = load("jeffery_l2.toml", "run.end_time=3.6e-5")
    record, _ = run_method(scene, "overset", tmp_path, 2)
    assert record.status == "ok" and record.diagnostics["mesh_quality"]["geometry_ok"]
    rows = np.loadtxt(tmp_path / "rotation.csv", delimiter=",", skiprows=1)
    t, phi, rate = rows.T
    late = t > 15e-6
    jeffery = np.abs(analytic.jeffery_rate(phi[late], scene.aspect_ratio, scene["flow.shear_rate"]))
    coasting = scene["flow.shear_rate"] / (scene.aspect_ratio**2 + 1)
    measured = np.mean(np.abs(rate[late]))
    assert measured / np.mean(jeffery) == pytest.approx(1, abs=0.1)
    assert measured > 1.3 * coasting
    assert np.all(np.diff(phi) < 0)                               # it turns with the shear
    folders = [tmp_path / "case", *(tmp_path / "case").glob("processor*")]
    written = {p.name for folder in folders for p in folder.iterdir() if p.name[0].isdigit()}
    assert written == {"0"}                                       # no field output unless asked


# --- lift on a held sphere ----------------------------------------------------------------------
# the shipped sphere check, coarsened: meshes of 8 (and 6) cells across H; SPH at the shipped
# resolution in a box half as long, averaging two decay times (at h = 2 um the lift at 0.3 was
# 0.6 +- 0.4: too coarse a body, a = 2.7 dx, to resolve it)
LIFT_MESH = ["foam.cells_across=8", "foam.surface_level=3"]
LIFT_SPH = ["channel.length=8e-6", "lift.transient=0.5", "run.end_time=3e-5", "lift.standard_error=0.02"]


def test_foam_lift_on_a_sphere_vanishes_on_the_centre_and_turns_inward_near_the_wall(tmp_path):
    """Free along the flow and in rotation to lift.force_tolerance; outward at 0.3, inward at 0.6
    of the half-side (Hood et al.'s pattern; the lift-map test below checks the centre)."""
    scene = load("lift_sphere.toml", *LIFT_MESH, "lift.positions=[0.3, 0.6]", "compare.methods=['foam']")
    record, results = run_method(scene, "foam", tmp_path)
    assert record.status == "ok"
    c_l = {r["position"]: r["c_l"] for r in results}
    assert c_l[0.3] > 0.5 and c_l[0.6] < -0.5
    for label, _ in scene.cases():
        d = summary(tmp_path / label)["record"]["diagnostics"]
        assert max(abs(d["zero_drag_residual"]), abs(d["zero_torque_residual"])) <= scene["lift.force_tolerance"]
    # the free sphere lags the undisturbed flow near the wall and spins with half its vorticity
    d = summary(tmp_path / scene.cases()[0][0])["record"]["diagnostics"]["meshes"]["n8"]
    velocity, spin = scene.with_values({"lift.positions": [0.3]}).undisturbed(scene.centre(0.3))
    assert d["u_p_m_s"] == pytest.approx(velocity, rel=0.02) and d["omega_rad_s"] == pytest.approx(spin[1], rel=0.05)


def test_foam_lift_near_the_wall_is_inertial_the_same_coefficient_at_re_1_as_at_10(tmp_path):
    """Stokes flow is reversible, so a sphere in a duct feels no lateral force as Re -> 0: the lift is
    rho U^2 a^4 / H^2 times a C_L that hardly moves from Re = 10 to 1 (at 0.4: 2.779, 2.815 on these
    8 cells; 1.568, 1.566 on 21). A viscous-order lateral error (an asymmetric mesh, a slip in the
    particle's frame) of 0.1 in C_L at Re = 10 would be 1.0 at Re = 1: docs/lift.md, "The Stokes limit"."""
    c_l = {}
    for reynolds in (10.0, 1.0):
        scene = load("lift_sphere.toml", *LIFT_MESH, "lift.positions=[0.4]", f"flow.reynolds={reynolds}")
        record, result = run_method(scene, "foam", tmp_path / f"re{reynolds:g}")
        assert record.status == "ok", record.message
        c_l[reynolds] = result["c_l"]
    assert c_l[10.0] > 0.5 and c_l[1.0] == pytest.approx(c_l[10.0], rel=0.05)


def test_sph_lift_on_a_sphere_points_outward_between_the_centre_and_the_wall(tmp_path):
    """The held body's lateral force at 0.3 of the half-side, averaged with a block standard error:
    outward beyond three standard errors. (On the centre the mirror-symmetric lattice gives exactly
    zero: the mesh's lift-map test checks the centre.)"""
    scene = load("lift_sphere.toml", *LIFT_SPH, "lift.positions=[0.3]", "compare.methods=['sph']")
    record, between = run_method(scene, "sph", tmp_path, np_ranks=2)
    assert record.status == "ok"
    assert between["c_l"] > 3 * between["error"]
    d = summary(tmp_path)["record"]["diagnostics"]
    assert d["averaging_time_s"] >= 2 * scene.decay_time and d["density_spread"] < 0.1
    assert abs(d["zero_torque_residual"]) < 0.1           # free rotation: no mean torque (x lift scale x a)
    assert not d["standard_error_reached"]          # 0.02 is out of reach in 30 us: it says so
    assert "end_time reached before lift.standard_error" in summary(tmp_path)["record"]["message"]


def test_sph_remeshed_lift_keeps_the_flow_rate_and_still_points_outward(tmp_path):
    """sph.remesh_every = one decay time: the held sphere at 0.3 and its fluid put back on the lattice
    twice. The quadratic fit keeps the fluid's mean velocity across each remesh within 0.1% (a kernel
    average would lower it by about 1%, the parabola's curvature), the lift stays outward beyond three
    standard errors and the body moves with the flow (within 3% of the undisturbed velocity)."""
    held = load("lift_sphere.toml", *LIFT_SPH, "lift.positions=[0.3]", "compare.methods=['sph']")
    scene = held.with_values({"sph.remesh_every": 1.01 * held.decay_time})
    record, between = run_method(scene, "sph", tmp_path, np_ranks=2)
    assert record.status == "ok", record.message
    d = summary(tmp_path)["record"]["diagnostics"]
    assert d["remeshes"] == 2 and d["remesh_fluid_velocity_change"] < 1e-3
    assert np.all(np.isfinite(np.array(d["lift_by_remesh_phase"], dtype=float)))     # every fifth of the cycle sampled
    assert between["c_l"] > 3 * between["error"] and d["density_spread"] < 0.1
    assert d["body_velocity_m_s"] == pytest.approx(d["undisturbed_velocity_m_s"], rel=0.03)


SETUP_POSITIONS = """
import sys
import numpy as np
from mpi4py import MPI          # first: it loads the MPICH wheel's library that LAMMPS links to
from lammps import lammps
from sph_case.remesh import split_deck
head, _ = split_deck(open(sys.argv[1]).read())
lmp = lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
lmp.commands_string(head)
n = lmp.get_natoms()
np.savez(sys.argv[2], id=lmp.numpy.extract_atom("id", nelem=n).copy(), type=lmp.numpy.extract_atom("type", nelem=n).copy(),
         x=lmp.numpy.extract_atom("x", nelem=n, dim=3).copy(), box=lmp.extract_box()[1])
"""


def test_initial_disorder_jitters_the_fluid_off_its_lattice_and_leaves_walls_and_body(tmp_path):
    """sph.initial_disorder = 0.1 on the held sphere's deck, set up (no step run) beside the lattice
    one: each fluid particle moved by at most 0.1 spacing along each axis and by about that spread
    (uniform in +-0.1: rms 0.058), every wall and body particle where it was."""
    frames = {}
    for disorder in (0.0, 0.1):
        scene = load("lift_sphere.toml", "lift.positions=[0.2]", f"sph.initial_disorder={disorder}")
        (tmp_path / str(disorder)).mkdir()
        deck, lay, _ = lift.write_deck(scene, tmp_path / str(disorder))
        subprocess.run([sys.executable, "-c", SETUP_POSITIONS, str(deck), str(tmp_path / f"{disorder}.npz")],
                       cwd=deck.parent, check=True, timeout=300)
        frame = np.load(tmp_path / f"{disorder}.npz")
        order = np.argsort(frame["id"])
        frames[disorder] = {k: frame[k][order] for k in ("type", "x")}
    lattice, jittered = frames[0.0], frames[0.1]
    assert np.array_equal(lattice["type"], jittered["type"])
    spacing = np.array([lay.x.spacing, lay.y.spacing, lay.z.spacing])
    moved = jittered["x"] - lattice["x"]
    moved[:, 0] -= lay.x.box * np.round(moved[:, 0] / lay.x.box)         # periodic in x
    moved /= spacing
    fluid = lattice["type"] == 1
    assert np.abs(moved[fluid]).max() <= 0.1 + 1e-9
    assert np.sqrt(np.mean(moved[fluid] ** 2)) == pytest.approx(0.1 / np.sqrt(3), rel=0.05)
    assert np.abs(moved[~fluid]).max() == 0.0


def test_foam_lift_map_carries_the_sphere_outward_to_the_map_equilibrium(tmp_path):
    """The lift-map route on the lift test's coarse mesh, three held points on the z line: the
    sphere's resistance exceeds Stokes' 6 pi mu a and grows towards the wall, it moves along the flow
    at Faxen's velocity and spins at half the vorticity, and the integrated trajectory from 0.15 of
    the half-side goes outward, never back, to where the map's lift vanishes, between 0.3 and 0.6."""
    scene = load("migration_sphere.toml", *LIFT_MESH, "foam.map_positions=[0.0, 0.3, 0.6]",
                 "compare.methods=['foam']")
    record, result = run_method(scene, "foam", tmp_path, 2)
    assert record.status == "ok", record.message
    rows = [r for r in csv.DictReader(open(tmp_path / "lift_map.csv")) if r["mesh"] == "n8"]
    stokes = 6 * np.pi * scene["fluid.viscosity"] * scene.radius
    resistance = [float(r["resistance_N_s_m"]) / stokes for r in rows]
    # on the centre within 10% of the first-order wall reflections (Faxen, Brenner: 4 walls), steeply
    # up towards the wall (lubrication)
    a, half_z, half_y = scene.radius, 6e-6, 12e-6
    assert resistance[0] == pytest.approx(1 + 2 * 9 / 8 * a / half_z + 2 * 9 / 16 * a / half_y, rel=0.1)
    assert resistance[0] < resistance[1] < resistance[2] and resistance[2] > 2 * resistance[0]
    assert float(rows[0]["u_p_m_s"]) == pytest.approx(scene.undisturbed([8e-6, 12e-6, 6e-6])[0], rel=0.02)
    assert abs(float(rows[0]["lateral_force_N"])) < 1e-3 * scene.lift_scale
    assert float(rows[1]["omega_y"]) == pytest.approx(scene.undisturbed([8e-6, 12e-6, 7.8e-6])[1][1], rel=0.05)
    path = np.loadtxt(tmp_path / "trajectory.csv", delimiter=",", skiprows=1)
    z = (path[:, 3] - 6e-6) / 6e-6
    assert np.all(np.diff(z) >= 0) and 0.3 < z[-1] < 0.6
    assert record.diagnostics["ended"] == "focused" and result["focused_by_criterion"]
    assert abs(record.diagnostics["final_mesh_change_m"][1]) < 0.1 * 6e-6      # the two meshes' ends


def test_foam_lift_map_of_a_tumbling_prolate_turns_it_at_jefferys_rate_and_keeps_the_mirror_symmetry(tmp_path):
    """A lambda = 2 prolate released along the flow on the z line tumbles: each map point held at four
    orientations over a half turn on the lift test's coarse mesh (only: foam.map_meshes = 1), in a box 12 um
    long (this test took 223 s; the scene's 16 um, 246 s by hand the same day). On the centre, where the shear
    vanishes, the lift and the rate are small against those off it, and the mirror the interpolation
    relies on holds (the tilted orientations' rates opposite); off it the rate across the flow is about lambda^2 x the
    rate along it (Jeffery), U_p is within 6% of the undisturbed velocity, slowest across the flow;
    the integrated orbit tumbles with a period within 10% of Jeffery's at the local shear."""
    scene = load("migration_sphere.toml", *LIFT_MESH, "particle.semi_axes=[2.4e-6, 1.2e-6, 1.2e-6]",
                 "channel.length=12e-6", "particle.center=[6e-6, 12e-6, 6.9e-6]", "foam.map_positions=[0.0, 0.2, 0.4]",
                 "foam.orbit_orientations=4", "foam.map_meshes=1",
                 "compare.methods=['foam']")
    record, result = run_method(scene, "foam", tmp_path, 2)
    assert record.status == "ok", record.message
    rows = [r for r in csv.DictReader(open(tmp_path / "lift_map.csv")) if r["mesh"] == "n8"]
    assert [float(r["phi_deg"]) for r in rows[:4]] == [0, 45, 90, 135] and len(rows) == 12
    force = np.array([float(r["lateral_force_N"]) for r in rows]).reshape(3, 4)
    rate = np.array([float(r["omega_y"]) for r in rows]).reshape(3, 4)
    assert np.abs(force[0]).max() < 0.02 * np.abs(force[1]).max()
    assert abs(rate[0, 1] + rate[0, 3]) < 0.01 * abs(rate[1, 0]) and np.abs(rate[0]).max() < 0.1 * abs(rate[1, 0])
    assert rate[1:, 2] / rate[1:, 0] == pytest.approx([4, 4], rel=0.15)
    for r in rows:
        expected = scene.undisturbed([6e-6, float(r["y_m"]), float(r["z_m"])])[0]
        assert float(r["u_p_m_s"]) == pytest.approx(expected, rel=0.06)
    u_p = np.array([float(r["u_p_m_s"]) for r in rows]).reshape(3, 4)
    assert np.all(u_p[:, 2] < u_p[:, 0])
    assert result["final_mode"] == "tumbling" and result["half_orbits"] >= 4
    assert result["final_orbit"]["ratio"]["period_s"] == pytest.approx(1.0, abs=0.1)
    averages = record.diagnostics["orbit_averages"]["n8"]
    assert averages[1]["half_turn_s"] > averages[2]["half_turn_s"] > 0


# --- a free sphere released in the duct ---------------------------------------------------------
# the sphere of scenes/migration_sphere.toml at 0.15 of the half-side, released at rest, in a box half as
# long (27 280 atoms) for 0.7 of a decay time
MIGRATION_SHORT = ["channel.length=8e-6", "particle.center=[4e-6,12e-6,6.9e-6]", "migration.release=rest",
                   "migration.stop=end_time", "run.end_time=8e-6", "migration.focus_window=3e-6",
                   "migration.sample_interval=2e-7", "migration.checkpoint_interval=2e-6"]


@pytest.fixture(scope="module")
def released_at_rest(tmp_path_factory):
    out = tmp_path_factory.mktemp("released")
    scene = load("migration_sphere.toml", *MIGRATION_SHORT)
    record, result = run_method(scene, "sph", out, 2)
    return scene, record, result, out


def test_sph_free_sphere_released_at_rest_takes_up_the_flow_and_half_its_vorticity(released_at_rest):
    """Its velocity relaxes in ~ 2 a^2 / (9 nu) = 0.7 us and its spin faster: after a decay time it
    moves with the undisturbed flow (less Faxen's a^2/6 term, 2%) and spins at half its vorticity."""
    scene, record, result, out = released_at_rest
    assert record.status == "ok", record.message
    rows = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    t, vx, u = rows[:, 0], rows[:, 4], rows[:, 13]
    assert abs(vx[0]) < 1e-3 * u[0]                                  # released at rest
    late = t > 5e-6
    assert 0.88 < np.mean(vx[late] / u[late]) < 1.02
    assert 0.85 < result["spin_over_half_vorticity_final"] < 1.15
    assert abs(rows[-1, 2] - rows[0, 2]) < 0.05e-6 and abs(rows[-1, 3] - rows[0, 3]) < 0.1e-6   # barely migrates yet
    # the release at rest in moving fluid sends a pressure pulse (spread up to 8.5%), which dies away
    assert result["final_mode"] == "sphere" and record.diagnostics["density_spread_final"] < 0.02
    assert (out / "trajectory.vtp").exists() and (out / "migration.png").exists()
    assert len(record.diagnostics["checkpoints"]) <= 2                # older checkpoints pruned


def test_sph_migration_killed_part_way_resumes_from_its_checkpoint_to_the_same_result(released_at_rest, tmp_path):
    """SIGTERM (a batch system's wall-time limit) after the first checkpoint: the run is marked
    interrupted with its logs; `run --resume` continues from the checkpoint, not from the start, and
    ends where the uninterrupted run ended."""
    scene, _, _, whole = released_at_rest
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "xcheck.cli", "run", str(SCENES / "migration_sphere.toml"), "--method", "sph",
               "--np", "2", "--out", str(out), *(f"--set={s}" for s in MIGRATION_SHORT)]
    proc = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not list(out.glob("checkpoint.*.restart")):
        time.sleep(0.5)
    time.sleep(2)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(60) == 130
    assert summary(out)["status"] == "interrupted" and (out / "log.lammps").exists()
    assert main(["run", str(SCENES / "migration_sphere.toml"), "--method", "sph", "--np", "2", "--out", str(out),
                 "--resume", *(f"--set={s}" for s in MIGRATION_SHORT)]) == 0
    d = summary(out)["record"]["diagnostics"]
    assert d["resumed_from_step"] > 0 and d["parts"] == 2 and (out / "log.part1.lammps").exists()
    resumed = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    reference = np.loadtxt(whole / "trajectory.csv", delimiter=",", skiprows=1)
    assert resumed.shape == reference.shape and np.all(np.diff(resumed[:, 0]) > 0)
    # not bit for bit (the restart reorders the atoms, so sums round differently): within the acoustic
    # noise of the lateral position (about 3 mm/s x 6 us = 20 nm), the streamwise velocity within 2%
    np.testing.assert_allclose(resumed[-1, 1:4], reference[-1, 1:4], atol=0.02e-6)
    np.testing.assert_allclose(resumed[-1, 4], reference[-1, 4], rtol=0.02)


def test_sph_free_sphere_remeshed_on_its_way_follows_the_unremeshed_run(released_at_rest, tmp_path):
    """sph.remesh_every = 2 us: the sphere released at rest put back on the lattice four times as it
    takes up the flow (8 um down the 8-um box: the lattice follows it along x, and its sites change
    across the section as it moves). Each remesh keeps the fluid's mean velocity within 0.1% and moves
    the body's centre by under a hundredth of a spacing; the path ends where the unremeshed run's
    does, within the acoustic noise of the lateral position (20 nm, as a resumed run), the
    streamwise velocity within 2%."""
    scene, _, _, whole = released_at_rest
    record, _ = run_method(scene.with_values({"sph.remesh_every": 2e-6}), "sph", tmp_path, 2)
    assert record.status == "ok", record.message
    d = record.diagnostics
    assert d["remeshes"] == 4 and d["remesh_fluid_velocity_change"] < 1e-3
    assert d["remesh_centre_jump_m"] < 0.01 * scene["sph.spacing"]
    remeshed = np.loadtxt(tmp_path / "trajectory.csv", delimiter=",", skiprows=1)
    reference = np.loadtxt(whole / "trajectory.csv", delimiter=",", skiprows=1)
    assert remeshed.shape == reference.shape and np.all(np.diff(remeshed[:, 1]) > -1e-9)    # x unwrapped, no jump back
    np.testing.assert_allclose(remeshed[-1, 2:4], reference[-1, 2:4], atol=0.02e-6)
    np.testing.assert_allclose(remeshed[-1, 4], reference[-1, 4], rtol=0.02)


# the migration sphere released at rest on the duct's centre at Re = 1 (ten times the viscosity, the
# same flow speed): its velocity relaxes in (rho_p / rho + 1/2) 2 a^2 / (9 nu K) ~ 0.5 us at the
# overset density floor of 10, so the run needs only 6 us, and it drifts ~ V tau ~ 0.5 um in the frame
OVERSET_DUCT = ["particle.center=[8e-6,12e-6,6e-6]", "migration.release=rest", "flow.reynolds=1",
                "fluid.viscosity=1e-2", "overset.cells_across=16", "overset.margin=1.5e-6",
                "migration.stop=end_time", "run.end_time=6e-6", "migration.focus_window=3e-6",
                "migration.sample_interval=2e-7", "compare.methods=['overset']"]


def test_overset_sphere_released_at_rest_in_the_duct_takes_up_faxens_velocity(tmp_path):
    """A tiny real overset duct run (frame moving at Faxen's velocity V, all six degrees of freedom
    free), the frame changed at 3 us (past the start-up overshoot): the sphere starts at rest, accelerates to within 1% of
    Faxen's velocity (the mesh's held sphere there moves at 1.0012 x it, docs/migration.md) through
    the frame changes, stays on the centre (no lift, no spin by symmetry) and its x in the channel's
    frame is its velocity's integral."""
    scene = load("migration_sphere.toml", *OVERSET_DUCT, "migration.checkpoint_interval=3e-6")
    record, result = run_method(scene, "overset", tmp_path, 2)
    assert len(record.diagnostics["frames_m_s"]) >= 2
    assert record.status == "ok", record.message
    rows = np.loadtxt(tmp_path / "trajectory.csv", delimiter=",", skiprows=1)
    t, centre, vx = rows[:, 0], rows[:, 1:4], rows[:, 4]
    faxen = scene.undisturbed(scene["particle.center"])[0]
    assert abs(vx[0]) < 0.01 * faxen                        # released at rest (the first sample is after one step)
    late = t > 4e-6          # past the start's overshoot (1.35 x at 0.7 us: the explicit coupling)
    assert np.mean(vx[late]) == pytest.approx(faxen, rel=0.01)          # without the body force on it: -2.6%
    assert np.all(np.abs(centre[:, 1:] - centre[0, 1:]) < 0.02e-6)     # no lateral motion on the centre
    assert np.all(np.abs(rows[late, 10:13]) < 1e-3 * scene.mean_shear_rate)  # no spin
    assert (centre[-1, 0] - centre[0, 0]) == pytest.approx(np.trapezoid(vx, t), rel=0.02)
    assert record.diagnostics["density_ratio"] == 10 and result["final_mode"] == "sphere"
