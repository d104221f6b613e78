"""The rectangular-duct series: truncation, its integral, and its known limits."""
import numpy as np
import pytest

from core import analytic

W, H, NU = 20e-6, 10e-6, 1e-6


def test_series_truncation_is_below_two_parts_per_million():
    full = analytic.duct_velocity(0, 0, W, H, 1.0, NU, n_max=4001)
    assert abs(analytic.duct_velocity(0, 0, W, H, 1.0, NU) - full) / full < 2e-6


def test_mean_velocity_is_the_integral_of_the_field():
    from scipy.integrate import simpson

    y = np.linspace(-W / 2, W / 2, 201)
    z = np.linspace(-H / 2, H / 2, 101)
    u = analytic.duct_velocity(*np.meshgrid(y, z, indexing="ij"), W, H, 1.0, NU)
    integral = simpson(simpson(u, x=z, axis=1), x=y) / (W * H)
    assert integral == pytest.approx(analytic.duct_mean_velocity(W, H, 1.0, NU), rel=1e-5)


def test_square_duct_peak_over_mean_is_2_096():
    ratio = analytic.duct_velocity(0, 0, H, H, 1.0, NU) / analytic.duct_mean_velocity(H, H, 1.0, NU)
    assert ratio == pytest.approx(2.0962, abs=2e-4)


def test_wide_duct_tends_to_plane_poiseuille():
    gap = H
    z = np.linspace(-gap / 2, gap / 2, 11)
    wide = analytic.duct_velocity(0 * z, z, 200 * gap, gap, 1.0, NU)
    np.testing.assert_allclose(wide, analytic.plane_poiseuille(z, gap, 1.0, NU), rtol=1e-6, atol=1e-12)


def test_no_slip_on_every_wall():
    s = np.linspace(-0.5, 0.5, 7)
    for y, z in ((s * W, -H / 2 + 0 * s), (s * W, H / 2 + 0 * s), (-W / 2 + 0 * s, s * H)):
        assert np.max(np.abs(analytic.duct_velocity(y, z, W, H, 1.0, NU))) < 1e-6 * analytic.duct_velocity(
            0, 0, W, H, 1.0, NU)


@pytest.mark.parametrize("width, fanning_re", [(H, 14.227), (2 * H, 15.548)])
def test_body_force_for_reynolds_matches_shah_and_london(width, fanning_re):
    """Fully developed laminar duct flow: Fanning friction factor x Re = 14.227 for a square duct
    and 15.548 for aspect ratio 2 (Shah & London 1978), so g = 2 fRe Re nu^2 / D_h^3."""
    d_h = 2 * width * H / (width + H)
    expected = 2 * fanning_re * 50 * NU**2 / d_h**3
    assert analytic.body_force_for_reynolds(50, width, H, NU) == pytest.approx(expected, rel=2e-4)


@pytest.mark.parametrize("fraction, zick_homsy", [(0.027, 2.008), (0.064, 2.810), (0.125, 4.292)])
def test_cubic_array_drag_matches_zick_and_homsy(fraction, zick_homsy):
    assert analytic.cubic_array_drag_factor(fraction) == pytest.approx(zick_homsy, rel=1e-3)


def test_cubic_array_drag_tends_to_stokes_for_a_dilute_array():
    assert analytic.cubic_array_drag_factor(1e-9) == pytest.approx(1.0, abs=2e-3)


def test_cubic_array_radius_inverts_the_drag():
    mu, u, cell, a = 1e-3, 0.01, 6e-6, 1.5e-6
    force = 6 * np.pi * mu * a * u * analytic.cubic_array_drag_factor(4 / 3 * np.pi * (a / cell) ** 3)
    assert analytic.cubic_array_radius(force, mu, u, cell) == pytest.approx(a, rel=1e-9)
