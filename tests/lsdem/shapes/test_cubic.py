"""The smooth cubic kernel of the stored grids (lsdem.shapes.cubic) against closed forms."""

import numpy as np
import pytest

from lsdem import LevelSet
from lsdem.shapes.cubic import phi_grad_cubic_at
from lsdem.shapes.trilinear import phi_grad_at

H = 0.5
ORIGIN = np.array([-2.0, -1.0, 0.5])


def _grid(f, n=(9, 10, 11)):
    axes = [ORIGIN[a] + H * np.arange(n[a]) for a in range(3)]
    x, y, z = np.meshgrid(*axes, indexing="ij")
    return np.ascontiguousarray(f(x, y, z), dtype=np.float64).reshape(-1), n


def _at(flat, n, p, kernel=phi_grad_cubic_at):
    return np.array(kernel(flat, 0, *n, *ORIGIN, H, *p))


def test_samples_of_a_quadratic_give_the_quadratic_plus_h2_over_12_its_laplacian():
    """The kernel's second moment is h^2 / 6 everywhere: exact for polynomials of degree 2."""

    def f(x, y, z):
        return 0.3 * x * x - 0.7 * y * y + 1.1 * z * z + 0.4 * x * y - 0.2 * y * z + 0.5 * x - 0.1

    laplacian = 2 * (0.3 - 0.7 + 1.1)
    flat, n = _grid(f)
    rng = np.random.default_rng(0)
    lo, hi = ORIGIN + H, ORIGIN + H * (np.array(n) - 2.001)
    for p in rng.uniform(lo, hi, size=(50, 3)):
        x, y, z = p
        value, gx, gy, gz = _at(flat, n, p)
        assert value == pytest.approx(f(x, y, z) + H * H / 12 * laplacian, abs=1e-12)
        exact = (0.6 * x + 0.4 * y + 0.5, -1.4 * y + 0.4 * x - 0.2 * z, 2.2 * z - 0.2 * y)
        np.testing.assert_allclose((gx, gy, gz), exact, atol=1e-12)


def test_value_and_gradient_are_continuous_across_cell_faces_and_the_gradient_is_the_derivative():
    rng = np.random.default_rng(1)
    flat, n = _grid(lambda x, y, z: np.sin(x) * np.cos(1.3 * y) + 0.2 * z**3)
    flat = flat + rng.normal(scale=0.01, size=flat.size)  # any samples, not only smooth ones
    eps = 1e-9
    for _ in range(20):
        p = ORIGIN + H * np.array([rng.integers(2, 6), 3.3, 4.6])  # on a face x = const
        below, above = _at(flat, n, p - [eps, 0, 0]), _at(flat, n, p + [eps, 0, 0])
        np.testing.assert_allclose(below, above, atol=1e-7)
    e = 1e-6
    for p in rng.uniform(ORIGIN + H, ORIGIN + H * (np.array(n) - 2.001), size=(20, 3)):
        grad = _at(flat, n, p)[1:]
        fd = [(_at(flat, n, p + e * d)[0] - _at(flat, n, p - e * d)[0]) / (2 * e) for d in np.eye(3)]
        np.testing.assert_allclose(grad, fd, atol=1e-7)


def test_the_zero_set_of_a_compensated_sphere_follows_the_sphere_without_the_trilinear_ripple():
    R, h = 0.01, 0.001
    ls = LevelSet.sphere(R, h)
    flat, n = ls.phi.reshape(-1), ls.phi.shape
    d = np.random.default_rng(2).normal(size=(3000, 3))
    p = R * d / np.linalg.norm(d, axis=1)[:, None]
    cubic = np.array([phi_grad_cubic_at(flat, 0, *n, *ls.origin, h, *q)[0] for q in p]) / h
    linear = np.array([phi_grad_at(flat, 0, *n, *ls.origin, h, *q)[0] for q in p]) / h
    assert np.ptp(linear) > 0.015  # h^2 / 8R per axis
    assert abs(cubic.mean()) < 2e-5 and np.ptp(cubic) < 1e-3
    normals = np.array([phi_grad_cubic_at(flat, 0, *n, *ls.origin, h, *q)[1:] for q in p])
    cosine = np.sum(normals * p, axis=1) / np.linalg.norm(normals, axis=1) / R
    assert np.degrees(np.arccos(np.clip(cosine, -1, 1))).max() < 0.1


def test_near_the_box_faces_and_outside_it_the_trilinear_kernel_answers():
    flat, n = _grid(lambda x, y, z: x + 2 * y - z)
    for p in (ORIGIN + H * np.array([0.5, 3, 3]), ORIGIN + H * np.array([4, 3, n[2] - 1.5]), ORIGIN - 1.0):
        np.testing.assert_array_equal(_at(flat, n, p), _at(flat, n, p, phi_grad_at))
