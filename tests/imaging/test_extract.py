"""Extraction of a particle library from labels: poses, volumes, flags, errors, worker processes."""

import json
import subprocess
import sys

import numpy as np
import pytest

from imaging.errors import ScanFormatError
from imaging.extract import extract_library
from imaging.volume import Volume
from lsdem.errors import ShapeError

VOXEL = 2e-5  # metres


def _render(spheres, n, sub=3):
    """Partial-volume rendering of spheres (x, y, z, r in voxels): grey volume and labels."""
    ax = (np.arange(n * sub) + 0.5) / sub - 0.5
    z, y, x = np.meshgrid(ax, ax, ax, indexing="ij")
    labels = np.zeros((n, n, n), np.uint32)
    fraction = np.zeros((n, n, n))
    for i, (cx, cy, cz, r) in enumerate(spheres):
        inside = ((x - cx) ** 2 + (y - cy) ** 2 + (z - cz) ** 2 < r * r).reshape(n, sub, n, sub, n, sub)
        f = inside.mean(axis=(1, 3, 5))
        fraction += f
        labels[f >= 0.5] = 2 * i + 3  # ids with gaps on purpose
    grey = (1000 + 3000 * fraction).astype(np.uint16)
    return Volume(grey, spacing=VOXEL, origin=(1e-3, 2e-3, 3e-3), meta={"source": "synthetic.tif"}), labels


SPHERES = [(15.2, 20.3, 24.1, 8.0), (33.4, 26.1, 22.7, 7.0), (40.0, 40.0, 45.5, 5.0)]  # last one cut by z border


@pytest.fixture(scope="module")
def scan():
    return _render(SPHERES, 48)


@pytest.fixture(scope="module")
def library(scan):
    volume, labels = scan
    return extract_library(volume, labels, n_nodes=200, workers=1)


def test_poses_and_volumes_match_the_rendered_spheres(scan, library):
    volume, _ = scan
    assert list(library.columns["label_id"]) == [3, 5, 7]
    origin_xyz = np.asarray(volume.origin)[::-1]
    for shape, (cx, cy, cz, r) in zip(library.shapes[:2], SPHERES[:2]):
        centre = origin_xyz + VOXEL * np.array([cx, cy, cz])
        assert np.linalg.norm(shape.pose.translation - centre) < 0.05 * VOXEL
        assert shape.volume == pytest.approx(4 / 3 * np.pi * (r * VOXEL) ** 3, rel=0.02)
        assert shape.descriptors["sphericity"] == pytest.approx(1.0, abs=0.02)


def test_cut_grain_is_flagged_and_can_be_excluded(scan, library):
    volume, labels = scan
    assert list(library.columns["cut_by_border"]) == [False, False, True]
    kept = extract_library(volume, labels, n_nodes=100, workers=1, exclude_cut=True)
    assert list(kept.columns["label_id"]) == [3, 5]
    assert kept.provenance["skipped"] == [[7, "cut by the volume border"]]


def test_provenance_names_the_scan(library):
    assert library.provenance["source"] == "synthetic.tif"
    assert library.provenance["voxel_size_zyx"] == [VOXEL] * 3
    assert library.provenance["grey_levels"] == pytest.approx([4000.0, 1000.0])


def test_small_grains_are_skipped_with_a_reason(scan):
    volume, labels = scan
    labels = labels.copy()
    labels[2:4, 2:4, 2:4] = 40  # 8 voxels
    lib = extract_library(volume, labels, n_nodes=100, workers=1, min_voxels=27)
    assert 40 not in lib.columns["label_id"]
    assert [40, "8 voxels < min_voxels 27"] in lib.provenance["skipped"]


def test_parallel_extraction_matches_serial(scan, library):
    volume, labels = scan
    parallel = extract_library(volume, labels, n_nodes=200, workers=2)
    # fewer than 8 grains run serially whatever is asked; the pool runs on a scan with more
    big_vol, big_labels = _render([(8 + 12 * (i % 4), 8 + 12 * (i // 4 % 4), 12.0, 5.5) for i in range(9)], 48)
    serial = extract_library(big_vol, big_labels, n_nodes=60, workers=1)
    pooled = extract_library(big_vol, big_labels, n_nodes=60, workers=2)
    assert len(serial) == len(pooled) == 9
    for a, b in zip(serial, pooled):
        np.testing.assert_array_equal(a.nodes, b.nodes)
        assert a.volume == b.volume
    assert [s.volume for s in parallel] == [s.volume for s in library]


def test_bad_labels_raise(scan):
    volume, labels = scan
    with pytest.raises(ScanFormatError, match="do not match"):
        extract_library(volume, labels[:-1])
    with pytest.raises(ScanFormatError, match="integers"):
        extract_library(volume, labels.astype(np.float32))
    with pytest.raises(ShapeError, match="no grain"):
        extract_library(volume, np.zeros_like(labels))


# A script as the README's tour writes it: extract_library at its top level, no __main__ guard.
# Worker processes (forkserver) import the main script again, so they would run it again.
UNGUARDED = """
import imaging
{patch}
scan, truth = imaging.make_phantom((40, 40, 40), n_grains=10, size_range=(8.0, 12.0), seed=1)[:2]
print("top level ran", flush=True)
lib = imaging.extract_library(scan, truth, n_nodes=40, workers=2)
print("shapes", len(lib), "of", len(set(truth.ravel())) - 1, flush=True)
"""


def _run_script(tmp_path, text):
    script = tmp_path / "tour.py"
    script.write_text(text)
    return subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600)


def test_unguarded_script_extracts_in_its_own_process_with_a_warning(tmp_path):
    out = _run_script(tmp_path, UNGUARDED.format(patch=""))
    assert out.returncode == 0, out.stderr
    # the top level ran once: no worker was started to run it again
    assert out.stdout.splitlines() == ["top level ran", "shapes 10 of 10"]
    assert "RuntimeWarning: extract_library: called at line 6 of" in out.stderr
    assert 'outside an `if __name__ == "__main__":` block' in out.stderr
    assert "Traceback" not in out.stderr


def test_grains_of_a_pool_whose_workers_end_are_extracted_by_the_caller(tmp_path):
    # as if the guard check missed the script: the pool starts, its first worker runs the top level
    # again, ends quietly at the call, and the caller extracts the grains itself
    patch = "import imaging.extract\nimaging.extract._unguarded_script_line = lambda: None"
    out = _run_script(tmp_path, UNGUARDED.format(patch=patch))
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines()[-1] == "shapes 10 of 10"
    assert "extract_library: a worker process ended abruptly" in out.stderr
    assert "Traceback" not in out.stderr


def test_warnings_raised_in_workers_reach_the_caller(tmp_path):
    # the top level (outside the guard) runs in the workers too: there every grain warns
    script = """
import json, os, warnings
import imaging
import imaging.extract

_build = imaging.extract._build


def _warning_build(job, *args):
    warnings.warn(f"grain {job.label} built in process {os.getpid()}", UserWarning)
    return _build(job, *args)


imaging.extract._build = _warning_build

if __name__ == "__main__":
    scan, truth = imaging.make_phantom((40, 40, 40), n_grains=10, size_range=(8.0, 12.0), seed=1)[:2]
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        lib = imaging.extract_library(scan, truth, n_nodes=40, workers=2)
    print(json.dumps([os.getpid(), len(lib), [str(w.message) for w in seen]]))
"""
    out = _run_script(tmp_path, script)
    assert out.returncode == 0, out.stderr
    pid, n, messages = json.loads(out.stdout.splitlines()[-1])
    assert n == 10
    assert sorted(int(m.split()[1]) for m in messages) == list(range(1, 11))
    assert all(int(m.split()[-1]) != pid for m in messages)  # raised in the workers, caught here
    assert "warn" not in out.stderr.lower()  # and not printed raw by the workers
