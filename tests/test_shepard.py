"""The Shepard density re-initialisation (sph_case/shepard.py) on lattices with a known answer,
and the command a filtered deck is run with."""
import numpy as np
import pytest

from sph_case import lammps as sph
from sph_case.shepard import shepard, split_deck

H, DX = 1.5, 0.5        # the shipped h/dx = 3


def lattice(n=16):
    g = (np.arange(n) + 0.5) * DX
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)


def interior(x, margin=H):
    return np.flatnonzero(np.all((x > margin) & (x < 16 * DX - margin), axis=1))


def test_a_uniform_density_is_kept_exactly():
    x = lattice()
    rho = np.full(len(x), 1.013)
    inside = interior(x)
    assert np.allclose(shepard(x, rho, inside, H), 1.013, rtol=1e-13, atol=0)


def test_particle_scale_noise_is_removed_and_a_smooth_field_kept():
    x = lattice()
    smooth = 1.0 + 0.02 * np.sin(2 * np.pi * x[:, 0] / (16 * DX))     # 8 um wavelength, 5.3 h
    noisy = smooth + np.random.default_rng(1).normal(0.0, 0.01, len(x))
    inside = interior(x)
    filtered = shepard(x, noisy, inside, H)
    before, after = np.std(noisy[inside] - smooth[inside]), np.std(filtered - smooth[inside])
    assert after < 0.3 * before      # white noise over ~110 weighted neighbours: ~0.22 of it is left
    # a kernel average of a wave of 5.3 h damps it by a few per cent, no more
    amplitude = np.polyfit(np.sin(2 * np.pi * x[inside, 0] / (16 * DX)), filtered, 1)[0]
    assert 0.9 * 0.02 < amplitude < 0.02
    assert abs(np.mean(filtered) - np.mean(noisy[inside])) < 1e-3


def test_each_particle_counts_once_itself_included():
    x = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [5.0, 0.0, 0.0]])
    rho = np.array([1.0, 2.0, 1.5])
    w = (1 + 3 / 3) * (1 - 1 / 3) ** 3          # the neighbour's weight at q = 1/3, relative to the self term
    expected = (1 + w) / (1 / 1.0 + w / 2.0)
    assert shepard(x, rho, np.array([0, 2]), H) == pytest.approx([expected, 1.5], rel=1e-12)


def test_the_deck_is_split_at_its_first_run_and_a_filtered_deck_runs_under_the_driver(tmp_path):
    text = ("fix integrate fluid sph\n"
            "run             0\nlabel loop\nrun 10\njump SELF loop\n")
    head, rest = split_deck(text)
    assert head.endswith("fix integrate fluid sph\n") and rest.startswith("run             0")
    deck = tmp_path / "in.lift.lmp"
    deck.write_text("variable        density_filter index shepard\n" + text)
    command = sph.deck_command(deck, 2, ("-var", "max_chunks", "1"))
    assert command[-6:] == ["-m", "sph_case.shepard", "in.lift.lmp", "-var", "max_chunks", "1"]
    deck.write_text("variable        density_filter index shepard_all\n" + text)
    assert "sph_case.shepard" in sph.deck_command(deck, 1)
    deck.write_text("variable        density_filter index none\n" + text)
    assert "-in" in sph.deck_command(deck, 1) and "sph_case.shepard" not in sph.deck_command(deck, 1)


def test_the_filter_s_share_of_the_run_is_read_from_the_log():
    parsed = sph.parse_log("XCHECK done\nXCHECK shepard calls 41 seconds 12.5 of 50.0\n")
    assert parsed.filter == {"density_filter_calls": 41, "density_filter_seconds": 12.5, "density_filter_share": 0.25}
    assert "done" in parsed.markers
