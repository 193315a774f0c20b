"""Valid-mode separable Gaussian filtering against scipy and plain numpy; the compiled eigenvalues."""

import numpy as np
import pytest
import scipy.ndimage as ndi
from numpy.lib.stride_tricks import sliding_window_view

from imaging.features import FeatureConfig, compute_features
from imaging.separable import (
    JET_ORDERS,
    correlate_valid,
    eigenvalues_sym3,
    gaussian_jet,
    gaussian_kernels,
    gaussian_radius,
    gaussian_valid,
)


@pytest.fixture(scope="module")
def noise():
    return np.random.default_rng(3).normal(size=(34, 29, 31)).astype(np.float32)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_correlate_valid_equals_a_sliding_window_sum(noise, axis):
    w = np.random.default_rng(axis).normal(size=(3, 7)).astype(np.float32)
    out = correlate_valid(noise, w, axis)
    windows = sliding_window_view(noise.astype(np.float64), 7, axis=axis)  # (..., 7) last
    for c in range(3):
        np.testing.assert_allclose(out[c], windows @ w[c].astype(np.float64), atol=2e-5)
    assert out.shape[1 + axis] == noise.shape[axis] - 6


@pytest.mark.parametrize("sigma", [0.7, 1.6, 3.5])
def test_jet_equals_scipy_gaussian_derivatives_inside(noise, sigma):
    r = gaussian_radius(sigma, 4.0)
    jet = gaussian_jet(noise, sigma, 4.0)
    inner = (slice(r, -r),) * 3
    assert set(jet) == set(JET_ORDERS)
    for order in JET_ORDERS:
        ref = ndi.gaussian_filter(noise, sigma, order=order, truncate=4.0)[inner]
        np.testing.assert_allclose(jet[order], ref, atol=2e-6 * np.abs(ref).max() + 1e-7)
    first = gaussian_jet(noise, sigma, 4.0, max_order=1)
    assert set(first) == {o for o in JET_ORDERS if sum(o) <= 1}
    for order in first:
        np.testing.assert_array_equal(first[order], jet[order])
    np.testing.assert_allclose(
        gaussian_valid(noise, sigma, 4.0), ndi.gaussian_filter(noise, sigma, truncate=4.0)[inner], atol=1e-6
    )


def test_kernels_are_scipys_and_reject_higher_orders():
    # radius int(4 sigma + 0.5), as scipy.ndimage.gaussian_filter1d
    assert [gaussian_radius(s, 4.0) for s in (0.7, 1.6, 3.5, 5.6)] == [3, 6, 14, 22]
    impulse = np.zeros(41)
    impulse[20] = 1.0
    for order in (0, 1, 2):
        ref = ndi.gaussian_filter1d(impulse, 2.0, order=order, truncate=4.0)[12:29]
        # correlating an impulse with a kernel gives the kernel reversed
        np.testing.assert_allclose(gaussian_kernels(2.0, (order,), 4.0)[0][::-1], ref, atol=1e-7)
    with pytest.raises(ValueError, match="orders must be 0, 1 or 2"):
        gaussian_kernels(1.0, (3,), 4.0)
    with pytest.raises(ValueError, match="shorter than the kernel"):
        correlate_valid(np.zeros((4, 20, 20), np.float32), gaussian_kernels(1.0, (0,), 4.0), 0)


def test_compiled_eigenvalues_match_numpy():
    a = np.random.default_rng(1).normal(size=(400, 3, 3))
    a = a + a.transpose(0, 2, 1)
    a[:5] = np.eye(3) * 2.0  # degenerate: all three equal
    a[5:10] = np.diag([1.0, 1.0, -2.0])  # two equal
    a = a.astype(np.float32)
    e = eigenvalues_sym3(a[:, 0, 0], a[:, 1, 1], a[:, 2, 2], a[:, 0, 1], a[:, 0, 2], a[:, 1, 2])
    ref = np.linalg.eigvalsh(a.astype(np.float64))[:, ::-1].T
    np.testing.assert_allclose(e, ref, atol=2e-5 * np.abs(ref).max())


def _scipy_tensor_features(data, sigma, halo):
    """Hessian and structure-tensor eigenvalues the plain way: pad by reflection, whole 3-D scipy
    filters on the padded volume, numpy's eigvalsh, crop."""
    piece = np.pad(data.astype(np.float64), halo, mode="symmetric")

    def d(a, order=(0, 0, 0)):
        return ndi.gaussian_filter(a, sigma, order=order, truncate=4.0)

    def eig(e11, e22, e33, e12, e13, e23):
        m = np.stack([np.stack([e11, e12, e13], -1), np.stack([e12, e22, e23], -1), np.stack([e13, e23, e33], -1)], -2)
        return np.moveaxis(np.linalg.eigvalsh(m)[..., ::-1], -1, 0)

    hess = eig(*(d(piece, o) for o in JET_ORDERS[4:]))
    g = [d(piece, o) for o in JET_ORDERS[1:4]]
    struct = eig(*(d(g[i] * g[j]) for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))))
    crop = (slice(None),) + (slice(halo, -halo),) * 3
    return hess[crop], struct[crop]


def test_tensor_features_equal_the_plain_scipy_computation_up_to_the_border(noise):
    cfg = FeatureConfig(scales=(1.2,), kinds=("hessian", "structure"))
    feats = compute_features(noise, cfg, block=13)  # blocks smaller than the volume, borders included
    hess, struct = _scipy_tensor_features(noise, 1.2, cfg.halo)
    np.testing.assert_allclose(feats[:3], hess, atol=2e-5 * np.abs(hess).max())
    np.testing.assert_allclose(feats[3:], struct, atol=2e-5 * np.abs(struct).max())
