"""The lsdem command: help on every command, one-line failures, the library commands."""

import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, TINY_SCAN
from typer.testing import CliRunner

from pipelines.cli import app

runner = CliRunner()

COMMANDS = [
    [],
    ["segment"],
    ["extract"],
    ["simulate"],
    ["pipeline"],
    ["report"],
    ["library"],
    ["library", "stats"],
    ["library", "compare"],
    ["library", "export"],
    ["bench"],
]


@pytest.mark.parametrize("command", COMMANDS, ids=lambda c: " ".join(c) or "lsdem")
def test_every_command_has_help(command):
    result = runner.invoke(app, [*command, "--help"])
    assert result.exit_code == 0, result.output
    assert "Usage" in result.output
    if command and command != ["library"]:
        assert "Examples" in result.output
        assert "lsdem " + " ".join(command) in " ".join(result.output.split())


def test_python_dash_m_runs_the_command():
    out = subprocess.run(
        [sys.executable, "-m", "pipelines", "--help"], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0
    assert "pipeline" in out.stdout and "segment" in out.stdout


def _one_line_error(result):
    assert result.exit_code == 1, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1, result.output
    assert lines[0].startswith("error: ")
    return lines[0]


def test_missing_scan_fails_with_its_name(tmp_path):
    line = _one_line_error(runner.invoke(app, ["segment", str(tmp_path / "nothing.tif"), "-o", str(tmp_path / "l.h5")]))
    assert "nothing.tif" in line and "no such file" in line


def test_corrupt_scan_fails_with_its_name(tmp_path):
    bad = tmp_path / "corrupt.tif"
    bad.write_bytes(b"II*\x00" + bytes(range(256)) * 4)
    line = _one_line_error(runner.invoke(app, ["pipeline", str(bad), "-o", str(tmp_path / "run")]))
    assert "corrupt.tif" in line


def _scene(tmp_path, text):
    path = tmp_path / "scene.toml"
    path.write_text(text)
    return path


def test_invalid_scene_fails_naming_the_field(tmp_path):
    (tmp_path / "lib.h5").write_bytes(b"")
    path = _scene(tmp_path, 'kind = "deposit"\nlibrary = "lib.h5"\n[settle]\nkinetic_ratio = "low"\n')
    line = _one_line_error(runner.invoke(app, ["simulate", str(path), "-o", str(tmp_path / "run")]))
    assert "scene.toml" in line and "settle.kinetic_ratio" in line
    path = _scene(tmp_path, 'kind = "avalanche"\nlibrary = "lib.h5"\n')
    line = _one_line_error(runner.invoke(app, ["simulate", str(path), "-o", str(tmp_path / "run")]))
    assert "kind" in line and "avalanche" in line
    path = _scene(tmp_path, 'kind = "deposit\n')
    line = _one_line_error(runner.invoke(app, ["simulate", str(path), "-o", str(tmp_path / "run")]))
    assert "invalid TOML" in line


def test_scene_with_a_missing_library_fails_naming_it(tmp_path):
    path = _scene(tmp_path, 'kind = "deposit"\nlibrary = "gone.h5"\n')
    line = _one_line_error(runner.invoke(app, ["simulate", str(path), "-o", str(tmp_path / "run")]))
    assert "gone.h5" in line and "does not exist" in line


def test_unknown_builtin_scene_fails(tmp_path):
    line = _one_line_error(
        runner.invoke(app, ["pipeline", str(TINY_SCAN), "-o", str(tmp_path / "r"), "--scene", "shear"])
    )
    assert "shear" in line


def test_interrupt_exits_130(tmp_path, monkeypatch):
    import pipelines.pipeline as P

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(P, "run_pipeline", interrupted)
    result = runner.invoke(app, ["pipeline", str(TINY_SCAN), "-o", str(tmp_path / "r")])
    assert result.exit_code == 130
    assert "resume" in result.output


def test_library_commands_and_report(tiny_run, tmp_path):
    run, _ = tiny_run
    lib = str(run / "library.h5")
    import lsdem

    n = len(lsdem.ParticleLibrary.load(lib))
    result = runner.invoke(app, ["library", "stats", lib])
    assert result.exit_code == 0, result.output
    assert f"grains: {n}" in result.output
    result = runner.invoke(app, ["library", "compare", lib, lib])
    assert result.exit_code == 0, result.output
    row = [line for line in result.output.splitlines() if line.strip().startswith("sphericity")][0]
    assert float(row.split()[1]) == 0.0 and float(row.split()[2]) == 0.0
    result = runner.invoke(app, ["library", "export", lib, "-o", str(tmp_path / "meshes"), "--format", "ply"])
    assert result.exit_code == 0, result.output
    assert len(list((tmp_path / "meshes").glob("*.ply"))) == n
    result = runner.invoke(app, ["report", str(run), "-q"])
    assert result.exit_code == 0, result.output
    assert "report.html" in result.output


def test_segment_and_extract_commands(tmp_path):
    labels = tmp_path / "labels.npy"
    result = runner.invoke(app, ["segment", str(TINY_SCAN), "-o", str(labels), "--classical", "-q"])
    assert result.exit_code == 0, result.output
    lab = np.load(labels)
    assert lab.shape == (64, 64, 64) and lab.dtype == np.uint32
    n_grains = len(np.unique(lab)) - 1
    assert result.output.strip() == f"{n_grains} grains (classical) written to {labels}"
    crop_result = runner.invoke(
        app, ["extract", str(TINY_SCAN), str(labels), "-o", str(tmp_path / "lib.h5"), "--crop", "0:32,0:64,0:64", "-q"]
    )
    line = _one_line_error(crop_result)
    assert "do not match" in line
    lib_path = tmp_path / "lib.h5"
    result = runner.invoke(
        app, ["extract", str(TINY_SCAN), str(labels), "-o", str(lib_path), "--nodes", "60", "--workers", "1"]
    )
    assert result.exit_code == 0, result.output
    import lsdem

    lib = lsdem.ParticleLibrary.load(lib_path)
    assert len(lib) == n_grains and all(len(s.nodes) == 60 for s in lib.shapes)
    assert f"{n_grains} shapes written to {lib_path}" in result.output
    assert "surface nodes: 60 per grain  (given)" in result.output  # the extract stage's report


@pytest.mark.filterwarnings("ignore:.*spacing .* given, file says")
def test_segment_command_is_the_pipeline_stage(tmp_path):
    from pipelines.console import Reporter
    from pipelines.stages import segment_scan

    labels = tmp_path / "labels.h5"
    result = runner.invoke(
        app,
        [
            "segment",
            str(TINY_SCAN),
            "-o",
            str(labels),
            "--classical",
            "--crop",
            "0:48,0:64,0:64",
            "--voxel-size",
            "2e-5",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "voxel size: 20 um  (voxel size 20 um as given)" in result.output
    assert "segmentation: classical  (classical path requested (--classical))" in result.output
    import imaging

    seg = segment_scan(
        TINY_SCAN,
        tmp_path / "api.h5",
        voxel_size=2e-5,
        crop=((0, 48), (0, 64), (0, 64)),
        segmentation="classical",
        reporter=Reporter(quiet=True),
    )
    np.testing.assert_array_equal(imaging.read_labels(labels), seg.labels)


@pytest.mark.parametrize("command", [["segment", "-o", "labels.npy"], ["pipeline", "-o", "run"]], ids=lambda c: c[0])
def test_classical_and_classifier_exclude_each_other(tmp_path, command):
    name, *rest = command
    args = [name, str(TINY_SCAN), *rest[:-1], str(tmp_path / rest[-1]), "--classical", "--classifier"]
    line = _one_line_error(runner.invoke(app, args))
    assert line == "error: --classical and --classifier exclude each other"
    assert list(tmp_path.iterdir()) == []


def test_shared_options_read_alike_in_every_command():
    import typer

    commands = typer.main.get_command(app).commands

    def option(command, name):
        (param,) = [p for p in commands[command].params if name in p.opts]
        return tuple(param.opts), param.help, param.default

    for name in ("--voxel-size", "--crop", "--quiet", "--verbose", "--grid-spacing", "--nodes", "--workers"):
        assert len({option(c, name) for c in ("extract", "pipeline")}) == 1, name
    for name in (
        "--voxel-size",
        "--crop",
        "--quiet",
        "--model",
        "--threshold",
        "--classifier-budget",
        "--classical",
        "--classifier",
        "--chunks",
        "--halo",
        "--scheduler",
    ):
        assert len({option(c, name) for c in ("segment", "pipeline")}) == 1, name


def test_bench_measures_a_stack_whose_contacts_are_counted_by_hand():
    import json

    result = runner.invoke(app, ["bench", "--quick", "--json"])
    assert result.exit_code == 0, result.output
    figures = json.loads(result.output.strip().splitlines()[-1])
    step = figures["step"]
    # a 3 x 3 x 3 simple-cubic stack on a floor: 3 * 3 * 2 * 3 = 54 neighbour pairs and 9 floor contacts
    assert step["grains"] == 27 and step["contacts"] == 54 + 9
    assert figures["lookups_per_s"] > 0 and step["us_per_grain_step"] > 0 and figures["extract_s_per_grain"] > 0


def test_disk_full_while_writing_fails_in_one_line_and_leaves_no_partial_file(tmp_path, monkeypatch):
    import errno

    import imaging.io

    def full_disk(tmp, data):
        with open(tmp, "wb") as f:
            f.write(b"\x93NUMPY partial")
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp))

    monkeypatch.setattr(imaging.io, "_write_npy", full_disk)
    labels = tmp_path / "labels.npy"
    line = _one_line_error(runner.invoke(app, ["segment", str(TINY_SCAN), "-o", str(labels), "--classical", "-q"]))
    assert "No space left on device" in line and "labels.npy" in line
    assert list(tmp_path.iterdir()) == []  # neither the target nor the temporary file remains


def test_warnings_read_as_one_line_and_in_full_with_verbose(tmp_path):
    # a scan whose grains are darker than the pore space: extraction warns (sub-voxel boundaries off)
    from imaging import make_phantom

    scan, truth = make_phantom((40, 40, 40), n_grains=10, size_range=(8.0, 12.0), seed=1)[:2]
    np.save(tmp_path / "scan.npy", (scan.data.max() - scan.data).astype(np.uint16))
    np.save(tmp_path / "labels.npy", truth.astype(np.uint32))
    command = [sys.executable, "-m", "pipelines", "extract", str(tmp_path / "scan.npy"), str(tmp_path / "labels.npy")]
    command += ["-o", str(tmp_path / "lib.h5"), "--workers", "1", "--nodes", "40"]
    message = "grains are not brighter than the pore space; sub-voxel boundaries disabled"
    plain = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert plain.returncode == 0, plain.stderr
    assert plain.stdout == f"10 shapes written to {tmp_path / 'lib.h5'}\n"  # the progress bar is on stderr
    assert [line for line in plain.stderr.splitlines() if message in line] == [f"warning: {message}"]
    assert "UserWarning" not in plain.stderr and "extract_library(" not in plain.stderr
    verbose = subprocess.run([*command, "--verbose"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert verbose.returncode == 0, verbose.stderr
    lines = verbose.stderr.splitlines()
    full = [i for i, line in enumerate(lines) if line.endswith(f"UserWarning: {message}")]
    assert len(full) == 1 and "pipelines/stages.py:" in lines[full[0]]  # where extract_library was called
    assert "extract_library(" in lines[full[0] + 1]  # and its source line
    assert f"warning: {message}" not in lines
