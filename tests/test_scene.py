"""Scene validation: every bad value gives one line naming the key, the value and what is allowed."""
import re

import pytest

import xcheck
from core import engine, scene as scenes
from xcheck.cli import main
from tests.conftest import DUCT, ROOT, SCENES, load


def errors_of(*overrides, methods=()):
    """The lines of a scene's refusal: at load, or from the named engines' checks."""
    with pytest.raises(scenes.InputError) as caught:
        engine.check(xcheck.load(DUCT, list(overrides)), methods)
    error = caught.value
    return error.lines if isinstance(error, scenes.SceneError) else str(error).splitlines()


@pytest.mark.parametrize("override, key, value, allowed", [
    ("channel.width=-20e-6", "channel.width", "-2e-05", "> 0"),
    ("channel.height=0", "channel.height", "0", "> 0"),
    ("flow.reynolds=5000", "flow.reynolds", "5000", "laminar"),
    ("flow.reynolds=0", "flow.reynolds", "0", "laminar"),
    ("sph.dt_factor=20", "sph.dt_factor", "20", "(0, 1]"),
    ("sph.stress_test=1", "sph.stress_test", "1", "true or false"),
    ("foam.cells_across=2", "foam.cells_across", "2", ">= 3"),
    ("foam.orientations=2", "foam.orientations", "2", ">= 3"),
    ("foam.surface_level=9", "foam.surface_level", "9", "in 0..6"),
    ("sph.wall_treatment=adami", "sph.wall_treatment", "adami", "calibrated, none"),
    ("outputs.write=['movie']", "outputs.write", "movie", "velocity_vtk"),
    ("run.steady_tolerance=0.5", "run.steady_tolerance", "0.5", "(0, 0.1]"),
    ("channel.width='wide'", "channel.width", "wide", "number"),
    ("overset.relaxation=1.5", "overset.relaxation", "1.5", "(0, 1]"),
    ("overset.step=0.5", "overset.step", "0.5", "(0, 0.1]"),
    ("compare.methods=['foam', 'lbm']", "compare.methods", "lbm", "overset"),
    ("compare.methods=['overset']", "compare.methods", "overset", "allowed: foam, sph"),
    ("run.half_orbits=2", "run.half_orbits", "2", "not used by flow.kind = 'duct'"),
])
def test_bad_value_names_key_value_and_allowed(override, key, value, allowed):
    lines = errors_of(override)
    assert len(lines) == 1
    assert lines[0].startswith(key) and value in lines[0] and allowed in lines[0]


def test_unknown_key_is_refused_with_the_known_ones():
    [line] = errors_of("channel.depth=1e-6")
    assert line.startswith("channel.depth") and "unknown key" in line and "channel.width" in line


def test_unknown_section_is_refused():
    [line] = errors_of("solver.cfl=0.3")
    assert "unknown key" in line and "known sections" in line


@pytest.mark.parametrize("override, allowed", [("sph.dt_factor=1.5", "(0, 1]"),
                                               ("foam.cells_across=2", ">= 3")])
def test_engine_limits_are_checked_before_the_engine_starts(override, allowed):
    [line] = errors_of(override, methods=["sph", "foam"])
    assert line.startswith(override.split("=")[0]) and allowed in line


@pytest.mark.parametrize("name", ["jeffery_l2.toml", "migration_prolate.toml"])
def test_a_spheroid_is_not_remeshed_a_duct_and_a_sphere_are(name):
    with pytest.raises(scenes.SceneError) as caught:
        engine.check(load(name, "sph.remesh_every=1e-5"), ["sph"])
    [line] = caught.value.lines
    assert line.startswith("sph.remesh_every = 1e-05") and "only a duct or a sphere" in line
    for fine in ("duct.toml", "migration_sphere.toml"):
        engine.check(load(fine, "sph.remesh_every=1e-5"), ["sph"])


def test_a_sound_speed_the_viscous_pressure_would_compress_is_refused_naming_the_factor():
    """At Re = 1 the lift scene's c0 = 10 U_max lets the viscous pressure change the density by 1.3%
    (Morris et al.'s limit 1%): refused, with the least factor; 32 (scenes/lift_stokes.toml's) passes, and
    so does the shipped scene at Re = 10."""
    lift = ROOT / "scenes" / "lift_sphere.toml"
    with pytest.raises(scenes.SceneError) as caught:
        engine.check(xcheck.load(lift, ["flow.reynolds=1"]), ["sph"])
    [line] = caught.value.lines
    assert line.startswith("sph.sound_speed_factor = 10.0") and "1.34%" in line and "allowed: >= 11.6" in line
    for fine in (["flow.reynolds=1", "sph.sound_speed_factor=32"], [], ["flow.reynolds=1", "sph.stress_test=true"]):
        engine.check(xcheck.load(lift, fine), ["sph"])
    engine.check(xcheck.load(lift, ["flow.reynolds=1"]), ["foam"])          # only SPH judges it
    engine.check(xcheck.load(ROOT / "scenes" / "lift_stokes.toml"), ["sph", "foam"])   # the shipped Stokes check


def test_time_step_above_the_stability_limit():
    from sph_case import deck as sph

    limit = sph.dt_limit(xcheck.load(DUCT))
    [line] = errors_of(f"sph.dt={limit * 1.01}", methods=["sph"])
    assert line.startswith("sph.dt") and "stability limit" in line and f"{limit:.4g}" in line
    assert sph.dt(xcheck.load(DUCT, [f"sph.dt={limit * 0.99}"])) < limit
    engine.check(xcheck.load(DUCT, [f"sph.dt={limit * 1.01}"]), ["foam"])     # only SPH judges it


def test_resolution_below_three_particles_across():
    [line] = errors_of("sph.spacing=4e-6", "sph.smoothing_length=4e-6", methods=["sph"])
    assert line.startswith("sph.spacing = 4e-06") and "2.50 particles" in line and "at least 3" in line


def test_duct_with_a_particle_is_refused_and_pointed_to_the_lift_kind():
    """A new user's duct scene with a particle once ran as a particle-free duct and said ok."""
    lines = errors_of("particle.semi_axes=[3e-6,1e-6,1e-6]", "particle.center=[20e-6,10e-6,5e-6]")
    assert len(lines) == 1 and lines[0].startswith("particle.center = [2e-05, 1e-05, 5e-06]")
    assert "the duct scene has no particle" in lines[0] and "flow.kind = 'lift'" in lines[0]


def test_particle_that_does_not_fit():
    with pytest.raises(scenes.SceneError) as caught:
        load("jeffery_l3.toml", "particle.semi_axes=[4e-6, 2e-6, 2e-6]", "particle.center=[20e-6, 1e-6, 12e-6]")
    [line] = caught.value.lines
    assert line.startswith("particle.center") and "does not fit along x" in line


def test_particle_must_be_prolate_and_complete():
    with pytest.raises(scenes.SceneError) as caught:
        load("jeffery_l3.toml", "particle.semi_axes=[1e-6, 2e-6, 2e-6]")
    [line] = caught.value.lines
    assert line.startswith("particle.semi_axes") and "prolate" in line


def test_exactly_one_of_reynolds_and_body_force():
    [line] = errors_of("flow.body_force=1e5")
    assert "exactly one of flow.reynolds or flow.body_force" in line


def test_body_force_beyond_laminar():
    with pytest.raises(scenes.SceneError) as caught:
        scenes.build({"channel.width": 20e-6, "channel.height": 10e-6, "channel.length": 40e-6,
                      "flow.body_force": 1e9})
    [line] = caught.value.lines
    assert line.startswith("flow.body_force = 1000000000.0") and "Re <=" in line


def test_missing_required_key():
    with pytest.raises(scenes.SceneError) as caught:
        scenes.build({"channel.width": 20e-6, "channel.height": 10e-6, "flow.reynolds": 10})
    assert caught.value.lines == ["channel.length: missing, required (periodic length L along x [m])"]


def test_all_bad_values_reported_together():
    assert len(errors_of("channel.width=-1", "fluid.density=0", "foam.cells_across=1")) == 3


def test_set_overrides_any_key_with_toml_values():
    from foam_cases import case as foam

    scene = xcheck.load(DUCT, ["channel.width=30e-6", "sph.wall_treatment=none", "outputs.write=[]"])
    assert scene["channel.width"] == 30e-6 and scene["sph.wall_treatment"] == "none"
    assert scene["outputs.write"] == []
    assert foam.cells(scene) == (60, 20)


def test_set_needs_key_equals_value():
    with pytest.raises(scenes.SceneError) as caught:
        scenes.load(DUCT, ["channel.width"])
    assert "expected KEY=VALUE" in caught.value.lines[0]


def test_reynolds_sets_the_body_force():
    """The duct demo's body force against the square-and-wide-duct series value computed by hand
    (Shah & London's fRe = 15.548 at aspect ratio 2, nu = 1e-6, D_h = 13.33 um)."""
    scene = xcheck.load(DUCT, ["flow.reynolds=25"])
    d_h = 2 * 20e-6 * 10e-6 / 30e-6
    assert scene.body_force == pytest.approx(2 * 15.548 * 25 * 1e-12 / d_h**3, rel=2e-4)


def test_cli_bad_input_one_line_exit_2_and_no_engine(tmp_path, capsys):
    out = tmp_path / "never"
    code = main(["compare", str(DUCT), "--set", "channel.width=-1", "--out", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == ["error: channel.width = -1: allowed: > 0"]
    assert not out.exists()                   # refused before any run folder or engine


def test_cli_missing_scene_file(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope.toml"), "--method", "foam"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_cli_spacing_outside_wall_calibration(capsys, tmp_path):
    code = main(["run", str(DUCT), "--method", "sph", "--set", "sph.spacing=0.4e-6", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error: sph.spacing = 4e-07")
    assert "calibrated range" in err[0]


def test_docs_schema_table_is_the_schema():
    """docs/scenes.md's key table is what `xcheck schema` prints (regenerate it when a key changes)."""
    readme = (ROOT / "docs" / "scenes.md").read_text()
    table = re.search(r"^\| key \| default .*?(?=\n\n)", readme, re.S | re.M)
    assert table and table[0].strip() == scenes.schema_table()


JEFFERY = DUCT.parent / "jeffery_l3.toml"


def test_couette_scene_derives_jeffery_quantities():
    scene = xcheck.load(JEFFERY)
    assert scene.reynolds == pytest.approx(0.3, rel=1e-4)               # Re_p = shear_rate a^2 / nu
    assert scene.u_max == pytest.approx(14815.0 * 12e-6)                  # plate speed
    assert scene.jeffery_period == pytest.approx(2 * 3.141592653589793 / 14815.0 * (3 + 1 / 3))


def test_couette_needs_a_shear_rate_and_no_duct_drive():
    with pytest.raises(scenes.SceneError) as caught:
        xcheck.load(JEFFERY, ["flow.reynolds=10"])
    assert caught.value.lines == ["flow.reynolds = 10.0: not used by flow.kind = 'couette'"]
    [line] = errors_of("flow.shear_rate=100")
    assert line.startswith("flow.shear_rate = 100") and "not used by flow.kind = 'duct'" in line


def test_tumbling_particle_must_clear_the_plates():
    scene = xcheck.load(JEFFERY, ["particle.center=[10e-6, 6e-6, 5e-6]"])
    with pytest.raises(scenes.SceneError) as caught:
        engine.check(scene, ["sph"])
    [line] = caught.value.lines
    assert "particles across the smallest gap (particle.center" in line
    with pytest.raises(scenes.SceneError) as caught:
        xcheck.load(JEFFERY, ["particle.center=[10e-6, 6e-6, 4e-6]"])
    assert "would cut a plate" in caught.value.lines[0]


def test_sph_refuses_a_particle_that_is_not_neutrally_buoyant(tmp_path, capsys):
    code = main(["run", str(JEFFERY), "--method", "sph", "--set", "particle.density=2000",
                 "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("error: particle.density = 2000.0")


def test_calibrated_body_outside_the_body_calibration_is_refused():
    scene = load("jeffery_l2.toml", "sph.spacing=1e-6")       # h/dx = 2: walls calibrated, bodies not
    with pytest.raises(scenes.SceneError) as caught:
        engine.check(scene, ["sph"])
    [line] = caught.value.lines
    assert line.startswith("sph.body_treatment = 'calibrated': h/dx = 2") and "sph.body_treatment=lattice" in line
    engine.check(load("jeffery_l2.toml", "sph.spacing=1e-6", "sph.body_treatment=lattice"), ["sph"])


@pytest.mark.parametrize("scene, method, expected", [
    ("migration_sphere.toml", "sph", "channel.width = 1.0, channel.height = 1.2e-05, sph.spacing = 5e-07 "
                                     "(periodic length 1.6e-05 m): 1984006944 SPH atoms, about 1.85e+03 GiB"),
    ("duct.toml", "foam", "channel.width = 1.0, channel.height = 1e-05, foam.cells_across = 20: 40000000 background cells"),
    ("lift_sphere.toml", "foam", "channel.width = 1.0, channel.height = 1.2e-05, channel.length = 1.6e-05, "
                                 "foam.cells_across = 16: ")])
def test_a_run_that_cannot_fit_the_machine_is_refused_before_it_starts_with_its_size(tmp_path, capsys, scene, method,
                                                                                      expected):
    """A typo (channel.width = 1 for 24e-6) would have LAMMPS allocate two billion atoms, or blockMesh forty
    million cells: refused in one line, naming the settings, the size and this machine's memory."""
    code = main(["run", str(SCENES / scene), "--method", method, "--plan", "--set", "channel.width=1",
                 "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and expected in err[0], err
    assert "more than this machine's" in err[0] and "of memory, allowed: at most" in err[0]
