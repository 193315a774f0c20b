"""An absurd voxel size is refused before it drives an allocation, with the bytes and the value.

The arrays asked for here (exabytes) would fail on any machine; the refusal comes before any of
them is allocated, and a size within the limit passes.
"""

import numpy as np
import pytest

import imaging
from imaging.allocation import check_allocation, format_bytes, physical_memory
from imaging.extract import GRID_WORK_BYTES, check_grid_memory, extract_library
from imaging.preprocess import resample_isotropic
from lsdem.errors import ShapeError


def _scan(spacing, source="scan.tif"):
    labels = np.zeros((16, 16, 16), np.uint32)
    labels[4:12, 4:12, 4:12] = 1
    meta = {"source": source, "units": "m", "spacing_source": "file"}
    return imaging.Volume((labels * 1000 + 100).astype(np.uint16), spacing=spacing, meta=meta), labels


def test_resampling_an_absurd_z_step_is_refused_with_the_bytes():
    vol, _ = _scan((1e-12, 1e-5, 1e-5))
    with pytest.raises(ShapeError) as err:
        resample_isotropic(vol)
    message = str(err.value)
    # z step 1e-12 m: y and x are resampled 1e7 times more finely, 16 * (15e7 + 1)**2 float32 voxels
    need = 16 * (15 * 10**7 + 1) ** 2 * 4 + 16**3 * 4
    assert f"a grid of (16, {15 * 10**7 + 1}, {15 * 10**7 + 1}) voxels would need {format_bytes(need)}" in message
    assert "voxel size (z, y, x) [1e-12, 1e-05, 1e-05] (file, scan.tif)" in message
    assert "1e+07 times the new voxel" in message
    with pytest.raises(ShapeError, match=r"spacing=.*would need"):
        resample_isotropic(_scan(1e-5)[0], spacing=1e-12)


def test_resampling_within_the_limit_passes_and_a_lower_limit_refuses_it():
    vol, _ = _scan((2e-5, 1e-5, 1e-5))
    out = resample_isotropic(vol)
    assert out.shape == (31, 16, 16)
    need = 31 * 16 * 16 * 4 + 16**3 * 4
    assert resample_isotropic(vol, max_bytes=need).shape == out.shape
    with pytest.raises(ShapeError, match=rf"would need {need} bytes, more than the limit of {need - 1} bytes"):
        resample_isotropic(vol, max_bytes=need - 1)


def test_extraction_refuses_grids_of_an_absurd_voxel_size_before_building_any():
    vol, labels = _scan((1e-5, 1e-9, 1e-5))
    with pytest.raises(ShapeError) as err:
        extract_library(vol, labels, workers=1)
    message = str(err.value)
    # the grain spans 8 + 2 * 3 voxels per axis; at h = 1e-9 m: 14e4 + 1 + 6 nodes along z and x
    n = 14 * 10**4 + 7
    assert (
        f"the level-set grid of the largest grain (({n}, 21, {n}) nodes (x, y, z) at grid spacing 1e-09 m)" in message
    )
    assert f"would need {format_bytes(n * 21 * n * GRID_WORK_BYTES)}" in message
    assert "the grid spacing is the smallest voxel edge of the voxel size (z, y, x) [1e-05, 1e-09, 1e-05] m" in message
    with pytest.raises(ShapeError, match=r"grid_spacing 1e-09 m is 1e\+04 times finer than the coarsest voxel edge"):
        extract_library(_scan(1e-5)[0], labels, workers=1, grid_spacing=1e-9)


def test_the_grid_estimate_counts_the_nodes_of_the_grids():
    vol, labels = _scan(1e-5)
    box = (slice(4, 12),) * 3
    nodes = (8 + 2 * 3 + 1 + 2 * 3) ** 3  # 14 voxels across at h = voxel: 15 nodes, 3 of padding each side
    check_grid_memory(vol, [box], limit=nodes * GRID_WORK_BYTES)
    with pytest.raises(
        ShapeError, match=rf"\(21, 21, 21\) nodes .* would need {format_bytes(nodes * GRID_WORK_BYTES)}"
    ):
        check_grid_memory(vol, [box], limit=nodes * GRID_WORK_BYTES - 1)
    lib = extract_library(vol, labels, workers=1, n_nodes=60)  # a sane voxel size is not refused
    assert len(lib) == 1


def test_check_allocation_names_the_machine_memory():
    check_allocation(1.0, "one byte", "none")
    with pytest.raises(ShapeError, match=r"of memory of this machine: the cause$") as err:
        check_allocation(2.0 * physical_memory(), "twice the memory", "the cause")
    assert str(err.value).startswith(f"twice the memory would need {format_bytes(2.0 * physical_memory())}")
