"""``lsdem segment --chunked`` and ``lsdem extract`` of zarr stores against the in-memory path,
and their one-line errors."""

import importlib.util

import numpy as np
import pytest
from conftest import ROOT
from typer.testing import CliRunner

import imaging
from imaging.chunked import open_chunked, to_zarr
from imaging.phantom import make_phantom
from pipelines.cli import app

runner = CliRunner()

_spec = importlib.util.spec_from_file_location("_faults", ROOT / "tests" / "faults" / "_faults.py")
_faults = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_faults)


def one_line_error(result) -> str:
    """The ``error: ...`` line of a failed command, alone on standard error (the fault suite's
    convention; with --quiet where the command reports its choices there first)."""
    return _faults.one_line_error(result.exit_code, result.stderr)


@pytest.fixture(scope="module")
def scan(tmp_path_factory):
    """A 48^3 phantom of 12 grains as a TIFF file, and the in-memory segmentation of it."""
    ph = make_phantom((48, 48, 48), n_grains=12, size_range=(12, 18), seed=2)
    path = tmp_path_factory.mktemp("scan") / "phantom.tif"
    imaging.write_volume(path, ph.volume)
    volume = imaging.read_volume(path)
    return path, volume, imaging.segment(volume)


def test_chunked_segment_gives_the_in_memory_labels(scan, tmp_path):
    path, volume, reference = scan
    out = tmp_path / "labels.zarr"
    args = ["segment", str(path), "-o", str(out), "--chunked", "--chunks", "24", "--halo", "16", "--workers", "1"]
    args.append("--classical")
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert f"{reference.n_grains} grains" in result.stdout
    from imaging.chunked_segment import ChunkedSegmentation

    seg = ChunkedSegmentation.from_store(out).to_segmentation()
    assert np.array_equal(seg.labels, reference.labels)
    assert np.array_equal(seg.border_flags, reference.border_flags)
    # the scan was written to a store beside the output, and is reused by a second run
    store = tmp_path / "phantom.zarr"
    assert np.array_equal(np.asarray(open_chunked(store)), volume.data)
    again = runner.invoke(app, [*args, "--verbose"])
    assert again.exit_code == 0, again.output
    assert "unchanged since" in again.stderr

    # extraction from the two stores equals the in-memory extraction
    library = tmp_path / "library.h5"
    result = runner.invoke(
        app, ["extract", str(store), str(out), "-o", str(library), "--nodes", "40", "--workers", "1"]
    )
    assert result.exit_code == 0, result.output
    import lsdem

    got = lsdem.ParticleLibrary.load(library)
    expected = imaging.extract_library(volume, reference.labels, n_nodes=40, workers=1)
    assert len(got) == len(expected) > 0
    assert np.array_equal(got.table()["label_id"], expected.table()["label_id"])
    assert np.allclose([s.volume for s in got.shapes], [s.volume for s in expected.shapes], rtol=1e-6)


def test_chunked_segment_with_the_classifier_gives_its_in_memory_labels(scan, tmp_path):
    from imaging.chunked_segment import ChunkedSegmentation
    from ml.train_default import load_default_model

    path, volume, _ = scan
    reference = imaging.segment(volume, classifier=load_default_model())
    out = tmp_path / "labels.zarr"
    args = ["segment", str(path), "-o", str(out), "--chunked", "--chunks", "24", "--halo", "16", "--workers", "1"]
    result = runner.invoke(app, [*args, "--verbose"])  # auto: the default model, confident here
    assert result.exit_code == 0, result.output
    assert reference.path_used == "classifier" and "(classifier, block-wise)" in result.stdout
    assert "classifier path: classifier VoxelClassifier is confident" in result.stderr
    seg = ChunkedSegmentation.from_store(out).to_segmentation()
    assert seg.path_used == "classifier" and np.array_equal(seg.labels, reference.labels)


def test_a_halo_too_small_is_one_line_naming_a_halo_that_suffices(scan, tmp_path):
    path, _, _ = scan
    result = runner.invoke(
        app,
        ["segment", str(path), "-o", str(tmp_path / "l.zarr"), "--chunked", "--chunks", "24", "--halo", "2", "--quiet"],
    )
    line = one_line_error(result)
    assert "halo of 2 voxels is too small for the distance transform" in line
    assert "use halo >= " in line


def test_an_incomplete_store_is_one_line_naming_it(scan, tmp_path):
    path, volume, _ = scan
    store = to_zarr(volume, tmp_path / "scan.zarr", chunks=24)
    from imaging.chunked import _open_zarr

    _open_zarr(store, "r+").attrs["complete"] = False  # as a write that was interrupted leaves it
    line = one_line_error(
        runner.invoke(app, ["segment", store, "-o", str(tmp_path / "l.zarr"), "--chunked", "--quiet"])
    )
    assert "scan.zarr" in line and "incomplete" in line
    line = one_line_error(runner.invoke(app, ["extract", store, store, "-o", str(tmp_path / "lib.h5"), "--quiet"]))
    assert "scan.zarr" in line and "incomplete" in line


def test_an_unreachable_scheduler_is_one_line_naming_its_address(scan, tmp_path):
    path, _, _ = scan
    address = "tcp://127.0.0.1:9"  # the discard port: nothing listens there
    result = runner.invoke(
        app, ["segment", str(path), "-o", str(tmp_path / "l.zarr"), "--chunked", "--scheduler", address]
    )
    line = one_line_error(result)
    assert address in line and "--scheduler" in line
    assert not (tmp_path / "l.zarr").exists()


@pytest.mark.parametrize(
    ("extra", "named"),
    [
        (["--halo", "16"], "--halo is an option of --chunked"),
        (["--chunked", "--phase", "2"], "--phase is not available with --chunked"),
    ],
)
def test_options_out_of_place_are_one_line(scan, tmp_path, extra, named):
    path, _, _ = scan
    line = one_line_error(runner.invoke(app, ["segment", str(path), "-o", str(tmp_path / "l.zarr"), *extra]))
    assert named in line


def test_workers_must_be_at_least_one(scan, tmp_path):
    path, _, _ = scan
    result = runner.invoke(app, ["segment", str(path), "-o", str(tmp_path / "l.zarr"), "--chunked", "--workers", "0"])
    assert result.exit_code == 2 and "--workers" in result.output
    assert not (tmp_path / "l.zarr").exists()


def test_chunked_pipeline_gives_the_library_of_the_in_memory_pipeline(tmp_path):
    import json

    import lsdem

    ph = make_phantom((40, 40, 40), n_grains=8, size_range=(12, 16), seed=4)
    path = tmp_path / "small.tif"
    imaging.write_volume(path, ph.volume)
    common = ["--nodes", "40", "--workers", "1", "--quiet"]
    memory, chunked = tmp_path / "memory", tmp_path / "chunked"
    result = runner.invoke(app, ["pipeline", str(path), "-o", str(memory), "--classical", *common])
    assert result.exit_code == 0, result.output
    args = ["pipeline", str(path), "-o", str(chunked), "--chunked", "--chunks", "20", "--halo", "16", "--classical"]
    args += common
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.output
    assert (chunked / "report.html").is_file() and (chunked / "small.zarr").is_dir()
    assert not (chunked / "labels.h5").exists() and not (chunked / "library.h5.partial").exists()
    # the same labels, grains, choices and shapes
    labels = imaging.read_labels(memory / "labels.h5")
    assert np.array_equal(np.asarray(open_chunked(chunked / "labels.zarr")), labels)
    for name in ("resolution.json",):
        assert json.loads((chunked / name).read_text()) == json.loads((memory / name).read_text())
    seg = [json.loads((run / "segmentation.json").read_text()) for run in (memory, chunked)]
    assert seg[0]["n_grains"] == seg[1]["n_grains"] == labels.max() > 3
    assert seg[0]["voxel_size"] == seg[1]["voxel_size"]
    a, b = (lsdem.ParticleLibrary.load(run / "library.h5") for run in (memory, chunked))
    assert len(a) == len(b) == seg[0]["n_grains"]
    assert np.array_equal(a.table()["label_id"], b.table()["label_id"])
    assert np.allclose([s.volume for s in b.shapes], [s.volume for s in a.shapes], rtol=1e-12, atol=0)
    for x, y in zip(a.shapes, b.shapes):
        assert np.allclose(x.nodes, y.nodes, rtol=1e-12, atol=1e-18)
    # the same simulation of the same library
    sims = [json.loads((run / "sim" / "simulation.json").read_text()) for run in (memory, chunked)]
    assert sims[0]["energy_relative_error"] == pytest.approx(sims[1]["energy_relative_error"], rel=1e-9)
    # the same command again: every stage done before, nothing redone
    again = runner.invoke(app, [*args[:-1], "--verbose"])
    assert again.exit_code == 0, again.output
    assert "segment: done before, skipped" in again.stderr and "extract: done before, skipped" in again.stderr


@pytest.mark.parametrize(
    ("extra", "named"),
    [
        (["--chunked", "--crop", "0:20,0:20,0:20"], "crop (--crop) is not available with chunked (--chunked)"),
        (["--chunked", "--phase", "2"], "phase (--phase) is not available with chunked"),
        (["--halo", "16"], "--halo is an option of --chunked"),
    ],
)
def test_pipeline_options_out_of_place_with_chunked_are_one_line(scan, tmp_path, extra, named):
    path, _, _ = scan
    line = one_line_error(runner.invoke(app, ["pipeline", str(path), "-o", str(tmp_path / "run"), *extra]))
    assert named in line
