"""Resampling onto the common grid reproduces known fields; errors and VTK output are right."""
import numpy as np
import pytest

from comparison import fields


@pytest.fixture
def grid():
    return fields.Grid((np.arange(20) + 0.5) / 20 * 2.0, (np.arange(10) + 0.5) / 10 * 1.0)


def parabola(y, z):
    return y * (2 - y) * z * (1 - z)


def test_particle_fit_is_exact_for_a_quadratic_field_up_to_the_walls(grid):
    rng = np.random.default_rng(1)
    points = rng.uniform([0, 0], [2, 1], size=(20000, 2))
    quadratic = 1 + points[:, 0] - 2 * points[:, 1] + 0.5 * points[:, 0] ** 2 - points[:, 1] ** 2
    gy, gz = grid.mesh()
    expected = 1 + gy - 2 * gz + 0.5 * gy**2 - gz**2
    np.testing.assert_allclose(fields.resample_particles(points, quadratic, 0.3, 0.01, grid), expected, atol=1e-9)


def test_particle_fit_of_a_poiseuille_like_field(grid):
    rng = np.random.default_rng(2)
    points = rng.uniform([0, 0], [2, 1], size=(40000, 2))
    out = fields.resample_particles(points, parabola(points[:, 0], points[:, 1]), 0.2, 0.01, grid)
    assert fields.errors(out, parabola(*grid.mesh()))["l2"] < 0.01


def test_cell_interpolation_is_exact_for_a_biquadratic_field_and_walls(grid):
    yc, zc = (np.arange(8) + 0.5) / 8 * 2.0, (np.arange(4) + 0.5) / 4 * 1.0
    centres = np.array([(y, z) for y in yc for z in zc])
    values = parabola(centres[:, 0], centres[:, 1])
    out = fields.resample_cells(centres, values, 2.0, 1.0, grid)
    np.testing.assert_allclose(out, parabola(*grid.mesh()), atol=1e-5)   # bilinear: 1e-2
    on_walls = fields.Grid(np.array([0.0, 2.0]), np.array([0.5]))
    np.testing.assert_array_equal(fields.resample_cells(centres, values, 2.0, 1.0, on_walls), 0.0)


def test_errors_are_relative_and_zero_for_identical_fields(grid):
    ref = parabola(*grid.mesh())
    assert fields.errors(ref, ref)["l2"] == 0
    scaled = fields.errors(1.03 * ref, ref)
    assert scaled["l2"] == pytest.approx(0.03) and scaled["max"] == pytest.approx(0.03)
    assert scaled["centreline"] == pytest.approx(0.03)


def test_vtk_round_trip(tmp_path, grid):
    import pyvista

    ref = parabola(*grid.mesh())
    fields.write_vtk(tmp_path / "f.vtr", grid, {"u": ref})
    mesh = pyvista.read(tmp_path / "f.vtr")
    assert mesh.dimensions == (1, 20, 10)
    back = mesh.point_data["u"].reshape(grid.shape, order="F")
    np.testing.assert_allclose(back, ref)
    np.testing.assert_allclose(mesh.points[:, 1].reshape(grid.shape, order="F"), grid.mesh()[0])
