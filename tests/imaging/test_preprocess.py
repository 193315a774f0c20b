"""Preprocessing: exact maps and resampling, noise reduction against theory, crops and masks."""

import numpy as np
import pytest

from imaging.preprocess import (
    apply_mask,
    clahe,
    crop,
    crop_to_cylinder,
    cylinder_mask,
    denoise,
    normalize_intensity,
    resample_isotropic,
)
from imaging.volume import Volume
from lsdem.errors import ShapeError


def _vol(data, **kw):
    return Volume(data, spacing=kw.pop("spacing", 1e-5), **kw)


def test_normalize_maps_the_percentiles_and_returns_the_map():
    data = np.arange(1000, dtype=np.uint16).reshape(10, 10, 10)
    vol = _vol(data)
    out, mapping = normalize_intensity(vol, percentiles=(10, 90), out_range=(0.0, 1.0))
    # numpy's linear percentiles of 0..999: 99.9 and 899.1.
    assert (mapping.in_low, mapping.in_high) == pytest.approx((99.9, 899.1))
    expected = np.clip((data - 99.9) / (899.1 - 99.9), 0, 1)
    assert out.data.dtype == np.float32 and np.allclose(out.data, expected, atol=1e-6)
    assert mapping(500.0) == pytest.approx((500 - 99.9) / 799.2, rel=1e-6)
    assert mapping.inverse(1.0) == pytest.approx(899.1)
    assert out.meta["history"] == ["normalize_intensity(10.0, 90.0)"]
    assert np.array_equal(vol.data, np.arange(1000).reshape(10, 10, 10))  # input unchanged
    with pytest.raises(ShapeError):
        normalize_intensity(_vol(np.ones((4, 4, 4))))


def _noisy(seed=0, shape=(24, 32, 32), sigma=0.1):
    """A step edge along x (0 | 1) plus Gaussian noise."""
    clean = np.zeros(shape, np.float32)
    clean[..., shape[2] // 2 :] = 1.0
    noise = np.random.default_rng(seed).normal(0, sigma, shape).astype(np.float32)
    return clean, clean + noise


def test_gaussian_denoising_reduces_white_noise_as_theory_says():
    rng = np.random.default_rng(1)
    noise = rng.normal(0, 1.0, (48, 48, 48)).astype(np.float32)
    out = denoise(_vol(noise), "gaussian", sigma=1.0).data
    # White noise through a unit Gaussian kernel in 3-D: std * (4 pi)^(-3/4).
    inner = out[8:-8, 8:-8, 8:-8]
    assert inner.std() == pytest.approx((4 * np.pi) ** -0.75, rel=0.05)


def test_median_removes_isolated_impulses_exactly():
    data = np.full((10, 10, 10), 100, np.uint16)
    data[3, 4, 5] = 60000
    data[7, 2, 2] = 0
    out = denoise(_vol(data), "median", size=3).data
    assert out.dtype == np.uint16 and np.all(out == 100)
    assert data[3, 4, 5] == 60000  # input unchanged


@pytest.mark.parametrize("method", ["bilateral", "nl_means"])
def test_edge_preserving_denoisers_keep_the_step(method):
    clean, noisy = _noisy()
    out = denoise(_vol(noisy), method).data
    assert out.dtype == np.float32
    flat = (slice(None), slice(None), slice(2, 12))
    assert out[flat].std() < 0.5 * noisy[flat].std()
    # The step stays sharp: the columns next to the edge keep their side's level.
    assert out[..., 14].mean() == pytest.approx(0.0, abs=0.08)
    assert out[..., 17].mean() == pytest.approx(1.0, abs=0.08)


def test_unknown_denoiser_raises():
    with pytest.raises(ShapeError, match="unknown denoising method"):
        denoise(_vol(np.zeros((4, 4, 4))), "wavelet")


def test_clahe_per_slice_keeps_a_shared_grey_scale():
    rng = np.random.default_rng(2)
    data = (1000 + 50 * rng.random((6, 64, 64))).astype(np.uint16)
    data[3] += 200  # one brighter slice
    out = clahe(_vol(data), clip_limit=2.0, tile_grid=(4, 4)).data
    assert out.dtype == np.float32 and out.min() >= 0.0 and out.max() <= 1.0
    # Contrast is amplified within slices, and the bright slice stays brighter than the others.
    global_norm = (data - data.min()) / float(np.ptp(data))
    assert out[0].std() > 1.5 * global_norm[0].std()
    assert out[3].mean() > out[2].mean()


def test_resampling_a_linear_ramp_is_exact():
    z = np.arange(6, dtype=np.float64)
    data = np.broadcast_to((3.0 * z + 1.0)[:, None, None], (6, 4, 5)).astype(np.float32)
    vol = _vol(data, spacing=(2e-5, 1e-5, 1e-5), origin=(1e-3, 0.0, 0.0))
    out = resample_isotropic(vol)
    assert out.shape == (11, 4, 5)
    assert out.spacing.tolist() == [1e-5] * 3 and out.origin.tolist() == vol.origin.tolist()
    # New plane k sits at old index k / 2, where the ramp is 3 k / 2 + 1.
    assert np.allclose(out.data[:, 2, 3], 1.5 * np.arange(11) + 1.0, atol=1e-5)
    labels = _vol(np.repeat(np.arange(6, dtype=np.uint32), 20).reshape(6, 4, 5), spacing=(2.0, 1.0, 1.0))
    nearest = resample_isotropic(labels, order=0)
    assert nearest.data.dtype == np.uint32 and set(np.unique(nearest.data)) == set(range(6))


def test_crop_moves_the_origin_and_shares_memory():
    data = np.arange(4 * 5 * 6, dtype=np.uint16).reshape(4, 5, 6)
    vol = _vol(data, spacing=(3.0, 2.0, 1.0), origin=(10.0, 20.0, 30.0))
    out = crop(vol, (slice(1, 3), (2, 5), slice(0, 4)))
    assert out.shape == (2, 3, 4) and np.array_equal(out.data, data[1:3, 2:5, 0:4])
    assert out.origin.tolist() == [13.0, 24.0, 30.0]
    assert np.shares_memory(out.data, data)
    with pytest.raises(ShapeError):
        crop(vol, (slice(0, 9), slice(None), slice(None)))


def test_cylinder_mask_area_and_crop_to_cylinder():
    mask = cylinder_mask((3, 101, 101), radius=40.0)
    assert mask[1].sum() == pytest.approx(np.pi * 40**2, rel=0.01)
    assert np.array_equal(mask[0], mask[2])
    data = np.full((3, 101, 101), 500, np.uint16)
    out = crop_to_cylinder(_vol(data), radius=40.0, fill=7)
    assert out.shape == (3, 81, 81)
    assert out.data[0, 0, 0] == 7 and out.data[0, 40, 40] == 500
    assert out.origin[1:] == pytest.approx([10 * 1e-5, 10 * 1e-5])
    ramp = np.where(mask, 600 + np.arange(101, dtype=np.uint16)[None, None, :], 9000).astype(np.uint16)
    masked = apply_mask(_vol(ramp), mask)
    lowest_inside = 600 + 10  # the circle of radius 40 about column 50 starts at column 10
    assert masked.data[0, 0, 0] == lowest_inside and np.array_equal(masked.data[mask], ramp[mask])


def test_noise_estimate_of_a_noisy_step():
    from imaging.preprocess import _noise_sigma

    _, noisy = _noisy(sigma=0.1)
    assert _noise_sigma(noisy) == pytest.approx(0.1, rel=0.05)
