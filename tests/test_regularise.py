"""The particle regularisation: the plugin's fix sph/regularise (sph_case/plugins/) run in the wheel's
`lmp` on small particle sets with a known answer, and against the Python driver it replaced (its
formulas kept here as the reference) to round-off; the remesh's kernel sums and fit; the command
each deck is run with."""
import json
import re
import subprocess
from pathlib import Path

import numpy as np
import pytest
from scipy.sparse import coo_matrix

from sph_case import lammps as sph
from sph_case import plugin
from sph_case.deck import SHIFT_DEADBAND
from sph_case.deck import dt as deck_dt
from sph_case.kernels import kernel_sums, lattice_sum, lucy, pairs_within, quadratic_fit, summation
from sph_case.remesh import chunk_passes, nearest_body_sites, remade_lattice, split_deck

H, DX = 1.5, 0.5        # the shipped h/dx = 3
LUCY_GRADIENT = 315 / (4 * np.pi)


def lattice(n=16):
    g = (np.arange(n) + 0.5) * DX
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)


def interior(x, margin=H):
    return np.flatnonzero(np.all((x > margin) & (x < 16 * DX - margin), axis=1))


# --- the Python driver's formulas (before the plugin): the reference the C++ must give to round-off --
def reference_shepard(x, rho, targets, h, pairs=None):
    pairs = pairs_within(x, targets, h) if pairs is None else pairs
    sums = kernel_sums(pairs, lucy(pairs.data / h), np.stack([np.ones(len(x)), 1 / rho], axis=1))
    return sums[:, 0] / sums[:, 1]


def reference_shift(x, rho, targets, h, mass, coefficient, cap, pairs: coo_matrix | None = None, walls=(),
                    deadband=SHIFT_DEADBAND):
    pairs = pairs_within(x, targets, h) if pairs is None else pairs
    volume = mass / rho
    sums = kernel_sums(pairs, (1 - pairs.data / h) ** 2, np.column_stack([volume, volume[:, None] * x]))
    gradient = LUCY_GRADIENT / h**5 * (x[targets] * sums[:, :1] - sums[:, 1:])
    size = np.linalg.norm(gradient, axis=1)
    kept = np.maximum(size - deadband / h, 0.0) / np.maximum(size, 1e-300)
    moves = coefficient * h**2 * gradient * kept[:, None]
    for axis, lo, hi in walls:
        moves[(x[targets, axis] - lo < h) | (hi - x[targets, axis] < h), axis] = 0.0
    length = np.linalg.norm(moves, axis=1)
    return moves * np.minimum(1.0, cap / np.maximum(length, 1e-300))[:, None]


# --- the plugin run in the wheel's lmp -----------------------------------------------------------------
def regularised(tmp_path, x, rho, types, fix_args, filtered="1 2 3", box=None, boundary="p f f", steps=0, ranks=1):
    """Positions and densities after `steps` steps (0: the run's set-up alone, one call) of fix
    sph/regularise every step with `fix_args`, on particles at x with densities rho and types, at rest,
    no pair forces and no integrator (only the fix moves them), equal masses DX^3."""
    box = np.max(x, axis=0) + DX if box is None else np.asarray(box, float)
    lines = ["xcheck plugin test", "", f"{len(x)} atoms", "3 atom types",
             *(f"0 {float(box[k])!r} {lo}lo {lo}hi" for k, lo in enumerate("xyz")), "", "Atoms # sph", ""]
    lines += [f"{i + 1} {t} {float(r)!r} 0 0 {float(p[0])!r} {float(p[1])!r} {float(p[2])!r}"
              for i, (p, r, t) in enumerate(zip(x, rho, types))]
    (tmp_path / "data.txt").write_text("\n".join(lines) + "\n")
    (tmp_path / "in.test").write_text(f"""units micro
atom_style sph
dimension 3
boundary {boundary}
atom_modify map array
read_data data.txt
mass * {DX**3!r}
comm_modify cutoff {H + 0.5}
plugin load {plugin.check()}
variable filtered_types index "{filtered}"
group filtered type ${{filtered_types}}
group fluid type 1
fix regularise filtered sph/regularise 1 cutoff {H} {fix_args}
compute rho all sph/rho/atom
run {steps}
write_dump all custom out.txt id x y z c_rho modify format float %.17g sort id
print "XCHECK regularise calls $(f_regularise[1]) seconds $(f_regularise[2]) of $(f_regularise[3])"
""")
    done = subprocess.run(sph.lammps_command(ranks) + ["-in", "in.test", "-log", "log.test", "-nocite"], cwd=tmp_path,
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    calls = int(float(re.search(r"^XCHECK regularise calls (\S+)", done.stdout, re.M)[1]))
    assert calls == steps + 1           # every step, once each: the set-up's and each step's post-force
    out = np.loadtxt(tmp_path / "out.txt", skiprows=9)
    return out[:, 1:4], out[:, 4]


def jittered(n=12, seed=5):
    """A lattice jittered by up to 0.2 dx, densities +-2%, walls below z = 1.5 um and a body of radius 1.2 um:
    the three types, in a box periodic along x."""
    rng = np.random.default_rng(seed)
    x = lattice(n) + rng.uniform(-0.2, 0.2, (n**3, 3)) * DX
    rho = 1.0 + 0.02 * rng.uniform(-1, 1, n**3)
    types = np.where(x[:, 2] < 1.5, 2, 1)
    types[np.linalg.norm(x - [3.0, 3.0, 3.5], axis=1) < 1.2] = 3
    return x % (n * DX), rho, types


def with_x_images(x, length):
    """x and the images along x of the particles within h of either end (the periodic box's ghosts)."""
    ends = np.flatnonzero((x[:, 0] < H) | (x[:, 0] > length - H))
    shift = np.where(x[ends, 0] < H, length, -length)
    return np.vstack([x, x[ends] + np.outer(shift, [1.0, 0.0, 0.0])]), np.concatenate([np.arange(len(x)), ends])


@pytest.mark.engine
@pytest.mark.parametrize("ranks", [1, 2])
@pytest.mark.parametrize("density, filtered", [("shepard", "1 2 3"), ("shepard", "1 2"), ("shepard", "1"),
                                               ("summation", "1")])
def test_one_pass_of_the_density_filter_gives_the_python_driver_s_densities(tmp_path, density, filtered, ranks):
    """shepard_all, shepard_walls, shepard (fluid) and summation on a jittered three-type box, periodic
    along x, on one rank and two (ghosts across the ranks): the driver's densities to 1e-12, the others'
    left as they were."""
    x, rho, types = jittered()
    length = 12 * DX
    reference = float(lattice_sum([DX] * 3, H))
    args = "density shepard" if density == "shepard" else f"density summation 1.0 {reference!r}"
    new_x, new_rho = regularised(tmp_path, x, rho, types, args, filtered, box=[length] * 3, ranks=ranks)
    targets = np.flatnonzero(np.isin(types, [int(t) for t in filtered.split()]))
    stacked, source = with_x_images(x, length)
    expected = rho.copy()
    if density == "shepard":
        expected[targets] = reference_shepard(stacked, rho[source], targets, H)
    else:
        expected[targets] = summation(stacked, targets, H, 1.0, reference)
    assert np.abs(new_rho - expected).max() < 1e-12
    assert np.abs(new_rho - rho).max() > 1e-3            # the filter did something: it would fail undone
    assert np.array_equal(new_x, x)


@pytest.mark.engine
@pytest.mark.parametrize("ranks", [1, 2])
def test_one_shift_gives_the_python_driver_s_positions(tmp_path, ranks):
    """The Fickian shift with its dead band, its cap and the wall plane (fluid within h of z = 1.5 um
    moved along it only), from the densities before the filter that runs with it: the driver's moves to
    1e-12 um, the walls and the body unmoved."""
    x, rho, types = jittered()
    length = 12 * DX
    coefficient, cap = 0.08, 0.02 * DX
    args = f"density shepard shift fickian fluid {coefficient} {cap!r} {SHIFT_DEADBAND} plane z 1.5 {length}"
    new_x, new_rho = regularised(tmp_path, x, rho, types, args, box=[length] * 3, ranks=ranks)
    stacked, source = with_x_images(x, length)
    fluid = np.flatnonzero(types == 1)
    moves = reference_shift(stacked, rho[source], fluid, H, DX**3, coefficient, cap, walls=((2, 1.5, length),))
    expected = x.copy()
    expected[fluid] += moves
    assert np.abs(new_x - expected).max() < 1e-12
    lengths = np.linalg.norm(moves, axis=1)
    assert np.sum(lengths == 0) > 0 and np.sum(np.isclose(lengths, cap)) > 0 and np.sum((lengths > 0) & (lengths < cap)) > 0
    near_wall = fluid[x[fluid, 2] < 1.5 + H]
    assert np.all(new_x[near_wall, 2] == x[near_wall, 2]) and np.abs(new_x[near_wall, :2] - x[near_wall, :2]).max() > 0
    assert np.allclose(new_rho[types == 3], reference_shepard(stacked, rho[source], np.flatnonzero(types == 3), H),
                       rtol=1e-12)


@pytest.mark.engine
def test_a_uniform_density_is_kept_exactly_and_particle_scale_noise_removed(tmp_path):
    x = lattice()
    inside = interior(x)
    _, uniform = regularised(tmp_path, x, np.full(len(x), 1.013), np.ones(len(x), int), "density shepard",
                             box=[8.0] * 3, boundary="f f f")
    assert np.allclose(uniform, 1.013, rtol=1e-13, atol=0)
    smooth = 1.0 + 0.02 * np.sin(2 * np.pi * x[:, 0] / (16 * DX))     # 8 um wavelength, 5.3 h
    noisy = smooth + np.random.default_rng(1).normal(0.0, 0.01, len(x))
    _, filtered = regularised(tmp_path, x, noisy, np.ones(len(x), int), "density shepard", box=[8.0] * 3,
                              boundary="f f f")
    filtered = filtered[inside]
    before, after = np.std(noisy[inside] - smooth[inside]), np.std(filtered - smooth[inside])
    assert after < 0.3 * before      # white noise over ~110 weighted neighbours: ~0.22 of it is left
    # a kernel average of a wave of 5.3 h damps it by a few per cent, no more
    amplitude = np.polyfit(np.sin(2 * np.pi * x[inside, 0] / (16 * DX)), filtered, 1)[0]
    assert 0.9 * 0.02 < amplitude < 0.02
    assert abs(np.mean(filtered) - np.mean(noisy[inside])) < 1e-3


@pytest.mark.engine
def test_each_particle_counts_once_itself_included(tmp_path):
    x = np.array([[1.0, 1.0, 1.0], [1.5, 1.0, 1.0], [6.0, 1.0, 1.0]])
    rho = np.array([1.0, 2.0, 1.5])
    w = (1 + 3 / 3) * (1 - 1 / 3) ** 3          # the neighbour's weight at q = 1/3, relative to the self term
    expected = (1 + w) / (1 / 1.0 + w / 2.0)
    _, new = regularised(tmp_path, x, rho, [1, 2, 1], "density shepard", "1", box=[8.0] * 3, boundary="f f f")
    assert new == pytest.approx([expected, 2.0, 1.5], rel=1e-12)


def test_summation_keeps_a_lattice_at_rho0_and_sees_a_gap_that_shepard_does_not():
    """On the lattice the kernel sum is the reference exactly; take one particle out and its
    neighbours' summation density drops by its kernel weight, while Shepard's average of unchanged
    densities stays rho0 (why the summation can close gaps the continuity equation left)."""
    x = lattice()
    inside = interior(x)
    reference = lattice_sum([DX, DX, DX], H)
    # the Lucy kernel 105 / (16 pi h^3) (1 + 3q)(1 - q)^3 summed on the lattice: its integral, 1, to 0.5% (1.0022)
    assert 105 / (16 * np.pi * H**3) * DX**3 * reference == pytest.approx(1.0, rel=5e-3)
    assert np.allclose(summation(x, inside, H, 1.0, reference), 1.0, rtol=1e-12, atol=0)
    gone = inside[len(inside) // 2]
    kept = np.delete(np.arange(len(x)), gone)
    x_gap = x[kept]
    near = np.flatnonzero(np.linalg.norm(x_gap - x[gone], axis=1) < DX * 1.01)       # its six nearest
    assert len(near) == 6
    drop = 1.0 - summation(x_gap, near, H, 1.0, reference)
    assert drop == pytest.approx(np.full(6, lucy(DX / H) / reference), rel=1e-12)
    assert np.allclose(reference_shepard(x_gap, np.ones(len(x_gap)), near, H), 1.0, rtol=1e-13)


def concentration_spread(x, inside):
    c = summation(x, inside, H, 1.0, 1.0)
    return np.std(c) / np.mean(c)


SHIFT = f"shift fickian fluid 0.04 {0.1 * DX} {SHIFT_DEADBAND}"


@pytest.mark.engine
def test_a_regular_lattice_is_not_shifted_and_a_particle_pushed_aside_is_pushed_back(tmp_path):
    x = lattice()
    moved = interior(x)[len(interior(x)) // 2]
    x[moved, 0] += 0.1 * DX
    types = np.full(len(x), 2)
    types[moved] = 1
    new_x, _ = regularised(tmp_path, x, np.ones(len(x)), types, SHIFT, box=[8.0] * 3, boundary="f f f")
    back = new_x[moved] - x[moved]
    assert back[0] < 0 and abs(back[0]) < 0.1 * DX and np.allclose(back[1:], 0, atol=1e-12)
    capped, _ = regularised(tmp_path, x, np.ones(len(x)), types, f"shift fickian fluid 100 {0.01 * DX} {SHIFT_DEADBAND}",
                            box=[8.0] * 3, boundary="f f f")
    assert np.linalg.norm(capped[moved] - x[moved]) == pytest.approx(0.01 * DX)
    x[moved, 0] -= 0.1 * DX
    still, _ = regularised(tmp_path, x, np.ones(len(x)), np.ones(len(x), int), SHIFT, box=[8.0] * 3, boundary="f f f")
    assert np.abs(still[interior(x)] - x[interior(x)]).max() < 1e-13


@pytest.mark.engine
def test_next_to_a_wall_a_particle_is_shifted_only_along_it(tmp_path):
    x = lattice()
    moved = interior(x)[len(interior(x)) // 2]
    x[moved] += [0.1 * DX, 0.0, 0.1 * DX]
    types = np.full(len(x), 2)
    types[moved] = 1
    free, _ = regularised(tmp_path, x, np.ones(len(x)), types, SHIFT, box=[8.0] * 3, boundary="f f f")
    plane = f"plane z {float(x[moved, 2] - 0.5 * H)!r} {float(x[moved, 2] + 5 * H)!r}"          # a wall plane half h below it
    along, _ = regularised(tmp_path, x, np.ones(len(x)), types, f"{SHIFT} {plane}", box=[8.0] * 3, boundary="f f f")
    free, along = free[moved] - x[moved], along[moved] - x[moved]
    assert free[2] < 0 and along[2] == 0 and along[0] == pytest.approx(free[0])


@pytest.mark.engine
def test_repeated_shifts_even_out_a_disordered_lattice_without_carrying_it_away(tmp_path):
    x = lattice(20) + np.random.default_rng(2).normal(0.0, 0.1 * DX, (20**3, 3))
    inside = np.flatnonzero(np.all((x > 2 * H) & (x < 20 * DX - 2 * H), axis=1))
    types = np.full(len(x), 2)
    types[inside] = 1
    before, start = concentration_spread(x, inside), x[inside].copy()
    shifted, _ = regularised(tmp_path, x - x.min() + DX, np.ones(len(x)), types, SHIFT, box=[12.0] * 3,
                             boundary="f f f", steps=19)
    x = shifted + x.min() - DX
    assert concentration_spread(x, inside) < 0.3 * before          # measured: 0.0241 -> 0.0035 (0.0027 without the dead band)
    assert np.abs(np.mean(x[inside] - start, axis=0)).max() < 0.01 * DX
    assert np.linalg.norm(x[inside] - start, axis=1).max() < 0.5 * DX      # measured 0.27 dx; the caps allow 2


@pytest.mark.engine
def test_a_sheared_lattice_is_not_shifted_though_its_sliding_planes_give_a_gradient(tmp_path):
    """Planes slid along x by a curved shear (each by its own fraction of a spacing, as a Kolmogorov
    flow leaves them): their registry gives grad C a size below the dead band; shifted by it anyway, a
    sheared lattice pairs up and its viscosity falls (docs/stability.md)."""
    x = lattice()
    inside = interior(x, 2 * H)
    x[:, 0] += np.mod(4 * DX * np.sin(2 * np.pi * x[:, 2] / (16 * DX)), DX)
    types = np.full(len(x), 2)
    types[inside] = 1
    box, free = [8.5, 8.0, 8.0], "f f f"
    registry, _ = regularised(tmp_path, x, np.ones(len(x)), types, f"shift fickian fluid 0.12 {0.1 * DX} 0", box=box,
                              boundary=free)
    size = np.linalg.norm(registry - x, axis=1) / (0.12 * H**2) * H           # h |grad C|
    assert 0.003 < size.max() < SHIFT_DEADBAND                                 # measured 0.0066
    banded, _ = regularised(tmp_path, x, np.ones(len(x)), types, f"shift fickian fluid 0.12 {0.1 * DX} {SHIFT_DEADBAND}",
                            box=box, boundary=free)
    assert np.abs(banded - x).max() == 0.0


def test_the_deck_is_split_at_its_first_run_and_only_a_remeshed_deck_runs_under_the_driver(tmp_path):
    text = ("fix integrate fluid sph\n"
            "run             0\nlabel loop\nrun 10\njump SELF loop\n")
    head, rest = split_deck(text)
    assert head.endswith("fix integrate fluid sph\n") and rest.startswith("run             0")
    deck = tmp_path / "in.lift.lmp"
    deck.write_text("variable        regularise index yes\nvariable        remesh_chunks index 3\n" + text)
    command = sph.deck_command(deck, 2, ("-var", "max_chunks", "1"))
    assert command[-6:] == ["-m", "sph_case.remesh", "in.lift.lmp", "-var", "max_chunks", "1"]
    deck.write_text("variable        regularise index yes\nvariable        remesh_chunks index 0\n" + text)
    assert "-in" in sph.deck_command(deck, 1) and "sph_case.remesh" not in sph.deck_command(deck, 1)


@pytest.mark.parametrize("deck", ["channel", "couette", "lift", "migration", "sphere_drag"])
def test_every_shipped_deck_splits_with_its_jumps_inside_each_part_and_loads_the_plugin_fix(deck):
    from sph_case import remesh
    head, rest = split_deck((Path(remesh.__file__).parent / f"{deck}.lmp").read_text())
    assert "fix regularise filtered sph/regularise ${filter_every} ${regularise_args}" in head and rest.startswith("run")
    assert "plugin load ${plugin}" in head and "XCHECK regularise calls $(f_regularise[1])" in rest


def test_a_jump_across_the_first_run_is_refused():
    with pytest.raises(ValueError, match="jump SELF loop crosses"):
        split_deck("label loop\nrun 10\njump SELF loop\n")


@pytest.mark.parametrize("density, shifted, fix", [
    ("none", "none", None), ("shepard", "none", ("1", "cutoff 1.5 density shepard")),
    ("shepard_walls", "none", ("1 2", "cutoff 1.5 density shepard")),
    ("shepard_all", "none", ("1 2 3", "cutoff 1.5 density shepard")),
    ("summation", "none", ("1", "cutoff 1.5 density summation 1 ")),
    ("none", "fickian", ("1", "cutoff 1.5 shift fickian fluid 0.04 0.0493"))])
def test_the_scene_s_corrections_choose_the_plugin_fix_and_its_arguments(tmp_path, density, shifted, fix):
    from sph_case import lift
    from tests.conftest import load
    scene = load("lift_sphere.toml", "lift.positions=[0.2]", f"sph.density_filter={density}",
                 f"sph.particle_shift={shifted}")
    deck, _, _ = lift.write_deck(scene, tmp_path)
    text = deck.read_text()
    assert "sph_case.remesh" not in sph.deck_command(deck, 2) and "-in" in sph.deck_command(deck, 2)
    assert re.search(r"^variable\s+regularise index (\S+)", text, re.M)[1] == ("no" if fix is None else "yes")
    if fix is not None:
        assert re.search(r"^variable\s+filtered_types index (.+)$", text, re.M)[1] == f'"{fix[0]}"'
        args = re.search(r'^variable\s+regularise_args index "(.+)"$', text, re.M)[1]
        assert args.startswith(fix[1]) and ("plane z" in args and "plane y" in args) == (shifted == "fickian")


@pytest.mark.engine
@pytest.mark.parametrize("density, filtered", [("shepard_all", ("fluid", "wall", "body")), ("shepard_walls", ("fluid", "wall")),
                                               ("shepard", ("fluid",)), ("summation", ("fluid",))])
def test_the_deck_s_fix_resets_the_densities_of_its_filter_s_particles(tmp_path, density, filtered):
    """The held sphere's deck set up in lmp (no step run): the fix's group is the filter's types, all of them."""
    from sph_case import lift
    from tests.conftest import load
    deck, _, _ = lift.write_deck(load("lift_sphere.toml", "lift.positions=[0.2]", f"sph.density_filter={density}"), tmp_path)
    head, _ = split_deck(deck.read_text())
    deck.write_text(head + 'print "XCHECK filtered $(count(filtered)) fluid $(count(fluid)) wall $(count(wall)) body $(count(body))"\n')
    done = subprocess.run(sph.lammps_command(1) + ["-in", deck.name, "-log", "none", "-nocite"], cwd=tmp_path,
                          capture_output=True, text=True)
    counts = dict(zip(*[iter(re.search(r"^XCHECK (filtered .+)$", done.stdout, re.M)[1].split())] * 2))
    assert int(float(counts["filtered"])) == sum(int(float(counts[group])) for group in filtered)
    assert all(int(float(counts[group])) > 0 for group in ("fluid", "wall", "body"))


def test_the_corrections_share_of_the_run_is_read_from_the_log():
    parsed = sph.parse_log("XCHECK regularise calls 41 seconds 12.5 of 50\nXCHECK done\n")
    assert parsed.regularise == {"regularise_calls": 41, "regularise_seconds": 12.5, "regularise_share": 0.25}
    assert "done" in parsed.markers


def test_the_remesh_fit_is_exact_on_a_parabolic_flow_carried_by_disordered_particles():
    """Particles jittered by 0.3 dx carry u = a duct-like parabola plus a linear shear, and a density
    with a gradient; fitted onto the lattice sites (none of them a particle's place) both come back
    exactly, where a kernel average smooths the parabola by its curvature times the kernel's second
    moment. A cubic is not exact: the fit is quadratic, not an interpolation."""
    sites = lattice()
    particles = sites + np.random.default_rng(3).uniform(-0.3, 0.3, sites.shape) * DX
    field = lambda x: np.column_stack([1.4 * (1 - ((x[:, 2] - 4) / 4) ** 2) + 0.05 * x[:, 1],
                                       1.0 + 0.002 * x[:, 0] - 0.001 * x[:, 1] * x[:, 2]])
    inside = interior(sites)
    fitted = quadratic_fit(particles, field(particles), sites[inside], H)
    assert np.allclose(fitted, field(sites[inside]), rtol=0, atol=1e-10)
    weights = lucy(np.linalg.norm(particles[None, :, :] - sites[inside[:50], None, :], axis=2).clip(max=H) / H)
    averaged = weights @ field(particles)[:, 0] / weights.sum(axis=1)
    assert np.mean(averaged - field(sites[inside[:50]])[:, 0]) < -1e-3        # smoothed low, as in a duct
    cubic = quadratic_fit(particles, (particles[:, :1] - 4) ** 3, sites[inside], H)
    assert np.abs(cubic[:, 0] - (sites[inside, 0] - 4) ** 3).max() > 1e-3


def test_a_remeshed_lift_deck_runs_under_the_driver_one_chunk_per_remesh(tmp_path):
    from sph_case import lift
    from tests.conftest import load
    scene = load("lift_sphere.toml", "lift.positions=[0.2]", "sph.remesh_every=2.4e-5")
    deck, _, plan = lift.write_deck(scene, tmp_path)
    assert "sph_case.remesh" in sph.deck_command(deck, 2)
    assert plan["remesh_chunks"] == round(2.4e-5 / scene.decay_time) == 2
    assert "variable        remesh_chunks index 2" in deck.read_text()
    assert "variable        chunk loop ${first_chunk} ${max_chunks}" in deck.read_text()   # run a part at a time
    parsed = sph.parse_log("XCHECK remeshed fluid_vx 0.672 0.6721 seconds 2.5 body_atoms 300 centre_jump 0.004\n"
                           "XCHECK done\n")
    assert parsed.remeshes == [(0.672, 0.6721, 2.5, 300, 0.004)] and "remeshed" not in parsed.markers


def test_a_remeshed_duct_deck_runs_its_steady_loop_a_part_at_a_time(tmp_path):
    """A duct (no body) is remeshed too: its deck runs the loop a part at a time under the driver, keeps
    the steady check and samples only at the loop's real end (a part's end jumps past the sampling)."""
    from sph_case import field
    from tests.conftest import load
    scene = load("duct.toml", "sph.remesh_every=3e-6")
    deck, _, plan = field.write_deck(scene, tmp_path)
    text = deck.read_text()
    assert "sph_case.remesh" in sph.deck_command(deck, 2) and plan["remesh_chunks"] == 1
    # in whole samples, so that the sampling run starts on one and writes all its frames
    assert plan["check_every"] * deck_dt(scene) == pytest.approx(3e-6, rel=0.2) and plan["check_every"] % plan["sample_every"] == 0
    head, runs = split_deck(text)
    assert "variable        total_chunks equal ${max_chunks}" in head and "variable        u_prev equal 0" in head
    loop_end, part_end, sample = (runs.index(k) for k in ('jump SELF part_done', 'label           part_done', 'dump            field'))
    assert loop_end < sample < part_end
    assert not re.search(r"^fix\s+body\b", head, re.M)         # the remesher puts every atom back on its own site
    plain_deck, _, plain = field.write_deck(load("duct.toml"), tmp_path)
    assert "remesh_chunks index 0" in plain_deck.read_text() and plain["check_every"] > plan["check_every"]
    # the steady check's change per decay time asked of each shorter chunk in proportion
    asked = float(re.search(r"variable\s+steady_tolerance index (\S+)", text)[1])
    assert asked == pytest.approx(scene.steady_tolerance * plan["check_every"] / plain["check_every"], rel=1e-3)
    assert f"steady_tolerance index {scene.steady_tolerance:g}" in plain_deck.read_text()


@pytest.mark.parametrize("name", ["lift_sphere.toml", "migration_sphere.toml"])
def test_a_remesh_more_often_than_the_stop_checks_shortens_the_chunk(tmp_path, name):
    """Remeshes fall between chunks: asked every 7 us, the deck's 12-15 us chunk becomes 7 us (in whole
    samples: 0.15 us on the lift deck, 3.5 us on the migration deck), one remesh per chunk."""
    from sph_case import lift, migration
    from tests.conftest import load
    writer = {"lift_sphere.toml": lift.write_deck, "migration_sphere.toml": migration.write_deck}[name]
    _, _, plain = writer(load(name), tmp_path)
    _, _, plan = writer(load(name, "sph.remesh_every=7e-6"), tmp_path)
    step = deck_dt(load(name))
    assert plain["check_every"] * step > 1e-5 and plan["check_every"] * step == pytest.approx(7e-6, rel=0.02)
    assert plan["check_every"] % plan["progress_every"] == 0 and plan["remesh_chunks"] == 1


def test_a_free_sphere_is_remeshed_through_its_migration_deck(tmp_path):
    from sph_case import migration
    from tests.conftest import load
    scene = load("migration_sphere.toml", "sph.remesh_every=4e-5")
    deck, _, plan = migration.write_deck(scene, tmp_path)
    assert plan["remesh_chunks"] == round(4e-5 / (plan["check_every"] * deck_dt(scene))) >= 2
    head, _ = split_deck(deck.read_text())
    assert re.search(r"^fix\s+body\s+body\s+rigid/meso\b", head, re.M)     # the driver re-makes the body from it


def test_a_resumed_run_remeshes_where_the_unbroken_run_did():
    """Remeshes every 4 chunks of 10 fall after chunks 4 and 8, whichever chunk the run starts from; a
    checkpoint on chunk 8 was written before that remesh, so the resumed run makes it first."""
    assert chunk_passes(0, 4, 10) == (False, [(1, 4), (5, 8), (9, 10)])
    assert chunk_passes(6, 4, 10) == (False, [(7, 8), (9, 10)])
    assert chunk_passes(8, 4, 10) == (True, [(9, 10)])
    assert chunk_passes(10, 4, 10) == (False, [])


# a lattice as the decks make it (DX), about a sphere of radius 1.8 at (4, 3, 3.2) in an 8-long periodic box
BOX_X, RADIUS = 8.0, 1.8
SITES = np.stack(np.meshgrid(*(np.arange(n) * DX + DX / 2 for n in (16, 12, 12)), indexing="ij"), -1).reshape(-1, 3)
SHAPE = np.array([4.0, 3.0, 3.2])


def body_offsets(centre):
    moved, inside, image = remade_lattice(SITES, centre, SHAPE, RADIUS, BOX_X, DX)
    unwrapped = moved[inside] + np.outer(image[inside], [BOX_X, 0, 0])
    return moved, inside, unwrapped - centre


def test_a_sphere_moved_along_the_flow_is_remade_on_the_sites_it_started_on():
    """Any distance down the periodic box, the lattice follows it by less than a spacing: the same sites
    about its centre, in one piece across the periodic boundary (x unwrapped by the image flags)."""
    _, start, offsets = body_offsets(SHAPE)
    assert start.sum() > 0 and np.all(np.linalg.norm(offsets, axis=1) < RADIUS)
    for along in (0.3 * DX, 37.5 * DX + 0.01, 3 * BOX_X + 3.9):       # the last straddles x = 0 in the box
        moved, inside, moved_offsets = body_offsets(SHAPE + [along, 0, 0])
        assert inside.sum() == start.sum() and np.all((moved[:, 0] >= 0) & (moved[:, 0] < BOX_X))
        np.testing.assert_allclose(np.sort(moved_offsets, axis=0), np.sort(offsets, axis=0), atol=1e-9)


def test_a_sphere_moved_across_the_flow_takes_the_sites_inside_its_new_surface():
    """Across y and z the lattice stays: the body's sites are those inside it, its centre of mass within
    a hundredth of a spacing of the sphere's (the lattice's asymmetry about it)."""
    _, start, _ = body_offsets(SHAPE)
    counts = []
    for dz in np.linspace(0.0, DX, 11):
        _, inside, offsets = body_offsets(SHAPE + [0, 0.37 * dz, dz])
        counts.append(inside.sum())
        assert np.all(np.linalg.norm(offsets, axis=1) < RADIUS)
        assert np.linalg.norm(offsets.mean(axis=0)) < 0.1 * DX
    assert len(set(counts)) > 1 and abs(counts[-1] - start.sum()) <= 0.1 * start.sum()


def test_a_remade_body_lands_on_the_sites_whose_centre_of_mass_is_nearest_its_own():
    """Wherever the sphere has gone, the remade body's centre of mass is within a twentieth of a spacing of
    the old one's (the site sets' centres lie a few hundredths apart)."""
    _, start, _ = body_offsets(SHAPE)
    lattice_offset = SHAPE - SITES[start].mean(axis=0)
    rng = np.random.default_rng(7)
    misses = []
    for _ in range(40):
        centre = SHAPE + [rng.uniform(0, 3 * BOX_X), rng.uniform(-DX, DX), rng.uniform(-DX, DX)]
        _, inside, _, com, _ = nearest_body_sites(SITES, centre, np.zeros(3), SHAPE, lattice_offset, RADIUS, BOX_X, DX)
        assert abs(inside.sum() - start.sum()) <= 0.1 * start.sum()        # the sphere's sites, not a part of them
        misses.append(np.linalg.norm(com - centre))
    # corrected by the miss six times instead: 0.022 spacings median, 0.136 at most
    assert np.max(misses) < 0.06 * DX and np.median(misses) < 0.02 * DX


@pytest.mark.parametrize("step", [0.004, 0.013])
def test_a_body_remeshed_more_often_than_its_sites_change_still_moves_as_it_moved(step):
    """A body moving across the flow by less than the site sets' spacing between two remeshes: remade on
    the set nearest it each time it would be put back where it was every time (at 0.004 spacings a
    remesh, never moving); the miss carried on, 30 remeshes later it is where its motion took it
    (within the sets' spacing), for a slow and a faster motion."""
    _, start, _ = body_offsets(SHAPE)
    lattice_offset = SHAPE - SITES[start].mean(axis=0)
    centre, miss, velocity = SITES[start].mean(axis=0), np.zeros(3), np.array([0.3, 0.6, 0.8]) * step * DX
    moved = centre + 30 * velocity
    for _ in range(30):
        _, _, _, centre, miss = nearest_body_sites(SITES, centre + velocity, miss, SHAPE, lattice_offset, RADIUS, BOX_X, DX)
    assert np.linalg.norm(centre - moved) < 0.05 * DX and np.linalg.norm(miss) < 0.05 * DX


# --- the plugin's build and its checks: one line each, before any run --------------------------------
def test_a_missing_compiler_is_one_line_naming_it(tmp_path):
    with pytest.raises(plugin.PluginError, match=r"^compiler '/nowhere/g\+\+' not found: .*apt-get install g\+\+") as error:
        plugin.build(tmp_path / "xcheckplugin.so", compiler="/nowhere/g++")
    assert "\n" not in str(error.value)


def test_a_failed_build_is_one_line_with_the_compiler_s_first_error(tmp_path, monkeypatch):
    sources = tmp_path / "plugins"
    sources.mkdir()
    (sources / "broken.cpp").write_text("int main() { return undeclared_name; }\n")
    monkeypatch.setattr(plugin, "SOURCES", sources)
    with pytest.raises(plugin.PluginError, match=r"^building the LAMMPS plugin failed \(g\+\+ exited 1\): .*undeclared_name") as error:
        plugin.build(tmp_path / "xcheckplugin.so")
    assert "\n" not in str(error.value) and not (tmp_path / "xcheckplugin.so").exists()


@pytest.mark.engine
def test_a_plugin_built_for_another_wheel_or_lacking_a_style_is_refused_in_one_line(tmp_path):
    library = tmp_path / "xcheckplugin.so"
    library.write_bytes(plugin.check().read_bytes())
    stamp = json.loads(plugin.check().with_suffix(".json").read_text())
    library.with_suffix(".json").write_text(json.dumps({**stamp, "wheel": "2024.8.29.1.0"}))
    with pytest.raises(plugin.PluginError, match=rf"built for the lammps wheel 2024.8.29.1.0, installed is "
                                                 rf"{re.escape(plugin.wheel_version())}: run `make setup`"):
        plugin.check(library)
    library.with_suffix(".json").write_text(json.dumps(stamp))
    assert plugin.check(library) == library
    with pytest.raises(plugin.PluginError, match=r"has no fix style 'sph/regularize' \(it has sph/regularise\)"):
        plugin.check(library, (("fix", "sph/regularize"),))
    with pytest.raises(plugin.PluginError, match="is not built: run `make setup`"):
        plugin.check(tmp_path / "elsewhere.so")


def test_a_filtered_scene_with_no_plugin_is_refused_before_any_engine_starts(tmp_path, monkeypatch, capsys):
    from xcheck.cli import main
    monkeypatch.setattr(plugin, "LIBRARY", tmp_path / "missing.so")
    out = tmp_path / "run"
    code = main(["run", str(Path(__file__).parents[1] / "scenes" / "migration_sphere.toml"), "--method", "sph",
                 "--out", str(out)])
    assert code == 2 and "is not built: run `make setup`" in capsys.readouterr().err
    assert not any(out.glob("**/log.lammps"))
