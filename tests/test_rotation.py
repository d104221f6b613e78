"""Orientation from body quaternions and period detection, on signals with a known answer."""
import numpy as np
import pytest

from comparison import rotation
from core import analytic, orientation


def quaternion(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis]


def multiply(p, q):
    w1, v1, w2, v2 = p[0], p[1:], q[0], q[1:]
    return np.r_[w1 * w2 - v1 @ v2, w1 * v2 + w2 * v1 + np.cross(v1, v2)]


def jeffery_signal(lam, gamma, periods, n=4000):
    t = np.linspace(0, periods * analytic.jeffery_period(lam, gamma), n)
    phase = gamma * t / (lam + 1 / lam)
    return t, -np.unwrap(2 * np.arctan2(np.sin(phase), lam * np.cos(phase))) / 2


@pytest.mark.parametrize("major, inertia", [(0, [1, 5, 5]), (2, [5, 5, 1])])
def test_major_axis_angle_ignores_the_roll_about_the_axis(major, inertia):
    body_major = np.eye(3)[major]
    # a body frame whose major axis starts along x, then rolled about it by an arbitrary angle
    to_x = quaternion(np.cross(body_major, [1, 0, 0]), np.pi / 2) if major else np.r_[1.0, 0, 0, 0]
    angles = np.linspace(0, 3 * np.pi, 50)
    quats = np.array([multiply(quaternion([0, 1, 0], a), multiply(quaternion([1, 0, 0], 1.3 * a), to_x))
                      for a in angles])
    phi = orientation.flow_gradient_angle(orientation.major_axis(quats, inertia))
    np.testing.assert_allclose(phi, -angles, atol=1e-9)      # turning about +y lowers phi
    # fed in pieces, continuing from the last angle (as the SPH watcher reads its log)
    axes = orientation.major_axis(quats, inertia)
    first = orientation.flow_gradient_angle(axes[:20])
    phi = np.r_[first, orientation.flow_gradient_angle(axes[20:], first[-1])]
    np.testing.assert_allclose(phi, -angles, atol=1e-9)      # turning about +y lowers phi


def test_period_from_half_an_orbit_of_a_jeffery_signal():
    lam, gamma = 3.0, 250.0
    t, phi = jeffery_signal(lam, gamma, 0.6)
    assert rotation.period(t, phi, 1) == pytest.approx(analytic.jeffery_period(lam, gamma), rel=1e-4)
    assert analytic.jeffery_period(3, 250) == pytest.approx(0.0838, abs=1e-4)   # physics.md reference
    assert analytic.jeffery_period(5, 250) == pytest.approx(0.1307, abs=1e-4)


def test_period_timed_after_a_settle_angle_leaves_a_start_up_kick_behind():
    lam, gamma = 2.0, 100.0
    t, phi = jeffery_signal(lam, gamma, 0.7)
    kicked = phi - np.radians(8) * (1 - np.exp(-t / (0.01 * t[-1])))     # an 8-degree lead early on
    exact = analytic.jeffery_period(lam, gamma)
    assert rotation.period(t, kicked, 1) < 0.97 * exact
    assert rotation.period(t, kicked, 1, settle=np.radians(20)) == pytest.approx(exact, rel=1e-3)


def test_period_not_reached_is_none():
    t, phi = jeffery_signal(2.0, 100.0, 0.3)
    assert rotation.period(t, phi, 1) is None


def test_rate_curve_recovers_jeffery_rate():
    lam, gamma = 2.0, 100.0
    t, phi = jeffery_signal(lam, gamma, 1.0, n=20000)
    rate = analytic.jeffery_rate(phi, lam, gamma)
    centres, curve = rotation.rate_curve(phi, rate)
    np.testing.assert_allclose(curve, np.abs(analytic.jeffery_rate(centres, lam, gamma)), rtol=0.02)


def test_aspect_ratio_from_period_inverts_jeffery():
    assert analytic.jeffery_aspect_ratio(analytic.jeffery_period(2.5, 40.0), 40.0) == pytest.approx(2.5)


def test_grid_convergence_recovers_order_and_limit():
    from comparison.bench import grid_convergence

    lengths = np.array([1.5, 1.0, 0.75])
    values = 10.0 + 0.3 * lengths**2                     # second order towards 10
    gci = grid_convergence(lengths, values)
    assert gci["order"] == pytest.approx(2.0, rel=1e-6) and gci["extrapolated"] == pytest.approx(10.0)
    assert gci["gci"] == pytest.approx(1.25 * abs(values[1] - values[2]) / values[2] / ((1 / 0.75) ** 2 - 1))
    assert not grid_convergence(lengths, [10.0, 10.5, 10.2])["monotone"]
    # one way, but the finer change larger (the prolate's equilibrium on 12, 16, 21 cells: docs/lift.md):
    # no order, where Celik's |ln|e32/e21|| alone gives 4.0
    moving = grid_convergence([1.39e-6, 1.04e-6, 0.795e-6], [0.616, 0.599, 0.554])
    assert not moving["monotone"] and moving["why"] == "the change grew on refinement"


def test_rotation_report_aligns_both_methods_on_the_angle(tmp_path):
    from core.record import RunRecord
    from tests.conftest import load

    scene = load("jeffery_l3.toml")
    lam, gamma = scene.aspect_ratio, scene["flow.shear_rate"]
    phi_sph, phi_foam = np.linspace(0, np.pi, 36, endpoint=False), np.linspace(0, np.pi, 13, endpoint=False)
    exact = lambda phi: np.abs(analytic.jeffery_rate(phi, lam, gamma))          # noqa: E731
    results = {"foam": (RunRecord(method="foam"), {"phi": phi_foam, "rate": exact(phi_foam),
                                                   "period_s": scene.jeffery_period, "free": False}),
               "sph": (RunRecord(method="sph"), {"phi": phi_sph, "rate": 1.1 * exact(phi_sph),
                                                 "period_s": scene.jeffery_period / 1.1, "free": True})}
    summary = scene.report(results, {"foam": "quasi-static", "sph": "SPH"}, tmp_path)
    c = summary["comparison"]
    assert c["sph_vs_foam"]["period"] == pytest.approx(1 / 1.1 - 1)
    assert c["sph_vs_foam"]["rate_l2"] == pytest.approx(0.1, rel=0.05)      # interpolated on foam's angles
    assert c["foam_vs_jeffery"]["period"] == pytest.approx(0)
    assert "sph vs foam" in (tmp_path / "report.html").read_text()


def test_two_level_grid_convergence_assumes_the_formal_order():
    from comparison.bench import grid_convergence

    lengths = [0.2, 0.4]
    values = [10.0 + 3.0 * h**2 for h in lengths]         # second order, limit 10
    gci = grid_convergence(lengths, values)
    assert gci["levels"] == 2 and gci["extrapolated"] == pytest.approx(10.0)
    # Roache: 3 |f2 - f1| / f1 / (r^2 - 1)
    assert gci["gci"] == pytest.approx(3 * abs(values[1] - values[0]) / values[0] / 3)


def test_aspect_ratio_from_the_rate_curve_shape():
    phi = np.linspace(0, np.pi, 37)
    rate = analytic.jeffery_rate(phi, 2.5, 1000.0)
    assert rotation.aspect_ratio_from_rates(phi, rate) == pytest.approx(2.5, rel=1e-9)
