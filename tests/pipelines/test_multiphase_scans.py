"""`lsdem segment` and `lsdem pipeline` on scans of more than two phases, and the files that go with
a scan (specimen mask, ground truth) checked against it before any work."""

import numpy as np
import pytest
from _multiphase import grains_in_cell, grains_in_matrix
from typer.testing import CliRunner

import imaging
from pipelines.cli import app
from pipelines.errors import PipelineError
from pipelines.segmentation import implausible_segmentation, parse_phase, read_inputs

runner = CliRunner()


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Both phantoms as scan files with their truth: {name: (scan, truth file, truth)}."""
    folder = tmp_path_factory.mktemp("multiphase")
    out = {}
    for name, make in (("matrix", grains_in_matrix), ("cell", grains_in_cell)):
        vol, truth = make(seed=0)
        imaging.write_volume(folder / f"{name}.tif", vol)
        imaging.write_labels(folder / f"{name}_truth.tif", truth, spacing=vol.spacing)
        out[name] = (folder / f"{name}.tif", folder / f"{name}_truth.tif", truth)
    return out


def _segment(scan, output, *options):
    result = runner.invoke(app, ["segment", str(scan), "-o", str(output), "--classical", *options])
    assert result.exit_code == 0, result.output
    return imaging.read_labels(output), result.output


def _f1(labels, truth):
    return imaging.compare_labels(labels, truth)["f1"][0.5]


def test_segment_with_the_grain_phase(files, tmp_path):
    scan, _, truth = files["matrix"]
    labels, output = _segment(scan, tmp_path / "default.h5")
    assert labels.max() == 1 and "warning: one grain holds 100 % of the grain voxels" in output
    assert "--mask auto" in output and "--phase 2 --classes 3" in output  # the remedy is named
    labels, output = _segment(scan, tmp_path / "phase.h5", "--phase", "2", "--classes", "3")
    assert _f1(labels, truth) >= 0.9 and "warning" not in output
    # the phase alone chooses the classical path
    result = runner.invoke(app, ["segment", str(scan), "-o", str(tmp_path / "auto.h5"), "--phase", "2"])
    assert result.exit_code == 0 and "segmentation: classical  (grain phase 2 given (--phase): classical path)" in (
        result.output
    )


def test_segment_inside_the_specimen(files, tmp_path):
    scan, _, truth = files["cell"]
    labels, _ = _segment(scan, tmp_path / "default.h5")
    assert _f1(labels, truth) < 0.9
    labels, output = _segment(scan, tmp_path / "auto.h5", "--mask", "auto")
    assert _f1(labels, truth) >= 0.9
    assert "specimen mask:" in output and "found in the scan (--mask auto), rim of" in output
    # a mask file: the inside of the wall, as drawn by hand
    mask = tmp_path / "mask.npy"
    np.save(mask, np.broadcast_to(np.hypot(*np.ogrid[-31.5:32.5, -31.5:32.5]) <= 24.7, truth.shape))
    labels, output = _segment(scan, tmp_path / "file.h5", "--mask", str(mask))
    assert _f1(labels, truth) >= 0.9 and "given (--mask)" in output


def test_a_mask_or_truth_of_another_shape_names_both_files(files, tmp_path):
    scan, truth_file, truth = files["cell"]
    np.save(tmp_path / "small.npy", np.ones((64, 64, 60), bool))
    result = runner.invoke(
        app, ["segment", str(scan), "-o", str(tmp_path / "l.h5"), "--mask", str(tmp_path / "small.npy")]
    )
    assert result.exit_code == 1
    assert (
        f"error: {tmp_path / 'small.npy'}: specimen mask of shape (64, 64, 60) does not match the scan {scan} of "
        "shape (64, 64, 64)" in result.output
    )
    imaging.write_labels(tmp_path / "truth.h5", truth[:, :, :50])
    args = ["pipeline", str(scan), "-o", str(tmp_path / "run"), "--classical", "--truth", str(tmp_path / "truth.h5")]
    result = runner.invoke(app, args)
    assert result.exit_code == 1
    assert (
        f"error: {tmp_path / 'truth.h5'}: ground truth of shape (64, 64, 50) does not match the scan {scan} of shape "
        "(64, 64, 64)" in result.output
    )
    assert not (tmp_path / "run" / "labels.h5").exists()  # refused before the segmentation
    # the truth of the whole scan is cropped with it; a truth of the crop is taken as it is
    crop = ((0, 32), (8, 56), (8, 56))
    inputs = read_inputs(scan, crop=crop, truth=truth_file)
    assert np.array_equal(inputs.truth, truth[0:32, 8:56, 8:56]) and inputs.volume.shape == (32, 48, 48)
    imaging.write_labels(tmp_path / "crop_truth.h5", truth[0:32, 8:56, 8:56])
    assert np.array_equal(read_inputs(scan, crop=crop, truth=tmp_path / "crop_truth.h5").truth, inputs.truth)
    with pytest.raises(PipelineError, match=r"does not match the scan .* of shape \(64, 64, 64\) \(cropped to"):
        read_inputs(scan, crop=((0, 32), (0, 64), (0, 64)), truth=tmp_path / "truth.h5")


@pytest.mark.parametrize(
    "options, message",
    [
        (["--phase", "2", "--threshold", "otsu"], "error: --phase and --threshold exclude each other"),
        (["--phase", "2", "--classifier"], "error: --phase chooses the grey values of the classical path"),
        (["--phase", "3:1"], "error: --phase '3:1': expected a class index"),
        (["--mask-margin", "2"], "error: --mask-margin peels the rim of a mask; give --mask auto or --mask FILE too"),
    ],
)
def test_option_errors(files, tmp_path, options, message):
    scan = files["matrix"][0]
    result = runner.invoke(app, ["segment", str(scan), "-o", str(tmp_path / "l.h5"), *options])
    assert result.exit_code == 1 and message in result.output


def test_parse_phase():
    assert parse_phase("2") == 2 and parse_phase("1200:3000.5") == (1200.0, 3000.5) and parse_phase(None) is None
    for bad in ("-1", "two", "1:2:3"):
        with pytest.raises(PipelineError, match="--phase"):
            parse_phase(bad)


def test_the_implausible_message_names_the_multiphase_options():
    labels = np.zeros((10, 10, 10), np.uint8)
    labels[1:9, 1:9, 1:9] = 1
    labels[0, 0, 0] = 2
    message = implausible_segmentation(labels)
    for option in ("--mask auto", "--mask FILE", "--mask-margin", "--phase 2 --classes 3", "--phase LO:HI"):
        assert option in message
