"""The voxel feature bank: blockwise equals whole-volume filtering, analytic Hessians, errors."""

import numpy as np
import pytest
import scipy.ndimage as ndi

from imaging.errors import SegmentationError
from imaging.features import FeatureConfig, compute_features, feature_blocks


@pytest.fixture(scope="module")
def noise():
    return np.random.default_rng(0).normal(size=(30, 26, 28)).astype(np.float32)


def test_blockwise_features_equal_whole_volume_scipy_filters(noise):
    cfg = FeatureConfig(scales=(0.7, 1.6), kinds=("gaussian", "log", "gradient", "dog"))
    feats = compute_features(noise, cfg, block=12)
    assert feats.shape == (cfg.n_features,) + noise.shape
    c = 0
    for s in cfg.scales:
        refs = [
            ndi.gaussian_filter(noise, s, truncate=4.0),
            ndi.gaussian_laplace(noise, s, truncate=4.0),
            ndi.gaussian_gradient_magnitude(noise, s, truncate=4.0),
            ndi.gaussian_filter(noise, s, truncate=4.0) - ndi.gaussian_filter(noise, 1.6 * s, truncate=4.0),
        ]
        for ref in refs:
            np.testing.assert_allclose(feats[c], ref, atol=2e-5)
            c += 1


def test_block_size_does_not_change_any_feature(noise):
    cfg = FeatureConfig(scales=(1.0,))
    np.testing.assert_allclose(
        compute_features(noise, cfg, block=10), compute_features(noise, cfg, block=64), atol=1e-5
    )


def test_hessian_eigenvalues_of_a_quadratic():
    z, y, x = np.meshgrid(*[np.arange(24.0)] * 3, indexing="ij")
    a, b, c = 0.5, -0.25, 0.125  # f = a z^2 + b y^2 + c x^2 (image axes)
    f = (a * (z - 12) ** 2 + b * (y - 12) ** 2 + c * (x - 12) ** 2).astype(np.float32)
    cfg = FeatureConfig(scales=(1.0,), kinds=("hessian",))
    eig = compute_features(f, cfg, block=64)[:, 8:16, 8:16, 8:16]
    expected = sorted([2 * a, 2 * b, 2 * c], reverse=True)
    for i in range(3):
        # sampled Gaussian-derivative kernels are normalised to within about 0.5 %
        np.testing.assert_allclose(eig[i], expected[i], rtol=0.01)


def test_feature_names_count_and_halo():
    cfg = FeatureConfig(scales=(0.7, 5.0))
    assert cfg.n_features == 2 * (4 + 3 + 3) == len(set(cfg.names))
    assert cfg.halo >= 4 * 5.0 * 2  # structure tensor: inner + outer smoothing, truncated at 4 sigma


def test_blocks_cover_every_voxel_once(noise):
    seen = np.zeros(noise.shape, int)
    for inner, feats in feature_blocks(noise, FeatureConfig(scales=(0.7,), kinds=("gaussian",)), block=11):
        seen[inner] += 1
        assert feats.shape[1:] == noise[inner].shape
    assert np.all(seen == 1)


def test_bad_input_raises():
    with pytest.raises(SegmentationError, match="NaN"):
        compute_features(np.full((8, 8, 8), np.nan, np.float32), FeatureConfig(scales=(1.0,)))
    with pytest.raises(SegmentationError, match="smaller than the filter support"):
        compute_features(np.zeros((2, 8, 8), np.float32))
    with pytest.raises(SegmentationError, match="unknown feature kinds"):
        FeatureConfig(kinds=("gabor",))
    with pytest.raises(SegmentationError, match="positive"):
        FeatureConfig(scales=(0.0,))


def test_closed_form_eigenvalues_match_numpy():
    from imaging.features import symmetric_eigenvalues

    a = np.random.default_rng(1).normal(size=(500, 3, 3))
    a = a + a.transpose(0, 2, 1)
    a[:5] = np.eye(3) * 2.0  # degenerate: all three equal
    e = symmetric_eigenvalues(a[:, 0, 0], a[:, 1, 1], a[:, 2, 2], a[:, 0, 1], a[:, 0, 2], a[:, 1, 2])
    np.testing.assert_allclose(e.T, np.linalg.eigvalsh(a)[:, ::-1], atol=1e-10)


def test_structure_tensor_of_a_linear_ramp():
    # grey = 2 x + 1 y: the gradient is constant, so the tensor g g^T has eigenvalues (5, 0, 0)
    z, y, x = np.meshgrid(*[np.arange(24.0)] * 3, indexing="ij")
    ramp = (2 * x + y).astype(np.float32)
    eig = compute_features(ramp, FeatureConfig(scales=(1.0,), kinds=("structure",)))[:, 8:16, 8:16, 8:16]
    np.testing.assert_allclose(eig[0], 5.0, rtol=0.02)
    np.testing.assert_allclose(eig[1:], 0.0, atol=1e-3)
