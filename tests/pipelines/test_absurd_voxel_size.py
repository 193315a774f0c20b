"""An absurd voxel size in a scan's metadata stops the pipeline before the segmentation, with the
bytes its grids would need."""

import json

import numpy as np
import pytest

from imaging.allocation import format_bytes
from imaging.extract import GRID_WORK_BYTES
from lsdem.errors import ShapeError
from pipelines.console import Reporter
from pipelines.pipeline import SMALLEST_GRAIN, run_pipeline


def test_an_absurd_z_step_is_refused_before_any_work(tmp_path):
    data = np.zeros((16, 16, 16), np.uint8)
    data[4:12, 4:12, 4:12] = 200
    data.tofile(tmp_path / "scan.raw")
    header = {"shape": [16, 16, 16], "dtype": "uint8", "spacing": [1e-5, 1e-15, 1e-5], "units": "m"}
    (tmp_path / "scan.json").write_text(json.dumps(header))
    with pytest.raises(ShapeError) as err:
        run_pipeline(tmp_path / "scan.raw", tmp_path / "run", segmentation="classical", reporter=Reporter(quiet=True))
    # the smallest grain, 4 voxels across with 3 of crop margin each side, on a grid of 1e-15 m
    n = (SMALLEST_GRAIN + 6) * 10**10 + 7
    message = str(err.value)
    assert message.startswith(
        f"the level-set grid of a grain of {SMALLEST_GRAIN} voxels across (({n}, 17, {n}) nodes (x, y, z) at grid "
        f"spacing 1e-15 m) would need {format_bytes(float(n) * 17 * n * GRID_WORK_BYTES)}"
    )
    assert f"voxel size (z, y, x) [1e-05, 1e-15, 1e-05] m (file, {tmp_path / 'scan.raw'})" in message
    assert not (tmp_path / "run" / "labels.h5").exists()
