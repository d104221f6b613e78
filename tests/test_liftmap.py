"""The lift-map route of the migration scenario without engines (foam_cases/quasisteady.py): map
interpolation, mirroring and the trajectory integrator on synthetic maps with a known answer."""
import json

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from core.record import Failed
from foam_cases import liftmap, quasisteady
from tests.conftest import load

# dq/dt = F(q) / R with F = c q (q*^2 - q^2), R constant: an odd cubic (the interpolating splines carry
# it exactly), stable at +-q*; q^2 = q*^2 / (1 + (q*^2 / q0^2 - 1) exp(-2 c q*^2 t / R)).
C, R, Q_STAR, U_P = 2e6, 3e-8, 2e-6, 0.9           # N/m^3, N s/m, m, m/s


def cubic_force(q):
    return C * q * (Q_STAR**2 - q**2)


def logistic(q0, t):
    return np.sign(q0) * Q_STAR / np.sqrt(1 + (Q_STAR**2 / q0**2 - 1) * np.exp(-2 * C * Q_STAR**2 * t / R))


def test_lift_map_trajectory_along_a_line_follows_the_exact_one_and_mirrors_the_other_side():
    """Held points on the lower side only (q <= 0): the mirrored spline gives the upper side too."""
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


def keep_points(run_dir, scene, where):
    """The results of every point of the scene's map, as a killed run kept them on 16 cells across."""
    for k, centre in enumerate(liftmap.points(scene, where)):
        folder = run_dir / "n16" / f"z{(centre[2] - 6e-6) / 6e-6:+.3f}"
        folder.mkdir(parents=True)
        (folder / liftmap.POINT_FILE).write_text(json.dumps({
            "point": folder.name, "centre_m": centre.tolist(), "lateral_force_N": [k * 1e-10],
            "resistance_N_s_m": [[6e-8]], "u_p_m_s": 1.0, "omega_rad_s": [0.0, -1e4 * k, 0.0], "residual": [0, 0],
            "solves": 4, "cells": 100, "state": [1.0, -1e4 * k], "jacobian": [[1.0, 0.0], [0.0, 1.0]]}))


def test_lift_map_resume_reads_back_the_points_a_killed_run_finished(tmp_path):
    """Each held point keeps its result in its case folder; --resume reads those back instead of
    meshing and solving them again (here every point: nothing runs)."""
    scene = load("migration_sphere.toml", "foam.map_positions=[0.0, 0.3, 0.6]")
    where = liftmap.layout(scene)
    assert where["line"] == 2 and where["spin_axes"] == [1]
    keep_points(tmp_path, scene, where)
    assert liftmap.resumes(tmp_path)
    found = {}
    rows = liftmap.solve_map(scene, tmp_path, 16, where, 1, found, lambda line: None, resume=True)
    assert [r["lateral_force_N"][0] for r in rows] == pytest.approx([0.0, 1e-10, 2e-10]) and sorted(found) == [(0, 0), (1, 0), (2, 0)]


def test_a_lift_map_on_the_scenes_mesh_only_solves_no_coarser_one(tmp_path):
    """foam.map_meshes = 1: the map and its trajectory on the scene's mesh, no mesh uncertainty (here the
    points read back, as above: a coarser mesh would have to be solved)."""
    scene = load("migration_sphere.toml", "foam.map_positions=[0.0, 0.3, 0.6]", "foam.map_meshes=1")
    keep_points(tmp_path, scene, liftmap.layout(scene))
    assert liftmap.meshes(scene) == [16] and liftmap.meshes(load("migration_sphere.toml")) == [12, 16]
    record, _ = liftmap.run_trajectory(scene, tmp_path, say=lambda line: None, resume=True)
    assert record.status == "ok", record.message
    assert record.diagnostics["final_mesh_change_m"] is None and list(record.diagnostics["ends"]) == ["n16"]
    assert {line.split(",")[0] for line in (tmp_path / "lift_map.csv").read_text().splitlines()[1:]} == {"n16"}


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
