"""Bad inputs to every reader and every command: a truncated file, an empty file, a file of
another format, a folder where a file is expected, a missing file, an output folder that cannot
be written. A command fails with status 1 and one line ``error: ...`` naming the file at fault,
without a traceback; a reader raises the project's error of its kind, naming the file, in one
line.

``lsdem bench`` reads no file and is not in the tables.
"""

import shutil
from pathlib import Path

import pytest
from _faults import CROP, ROOT, TINY_SCAN, copy_run
from typer.testing import CliRunner

from lsdem.errors import LsdemError
from pipelines.cli import app

runner = CliRunner()
MODEL = ROOT / "ml" / "models" / "default_classifier.pt"
SURROGATE = ROOT / "data_samples" / "sample_surrogate.npz"
#: The kinds of bad file, each made from a good file of the kind the reader expects.
KINDS = ("truncated", "empty", "wrong format", "folder", "missing")


def _good(source: str, reference: Path, scene_folder: Path) -> Path:
    return {
        "scan": TINY_SCAN,
        "labels": reference / "labels.h5",
        "library": reference / "library.h5",
        "scene": scene_folder / "scene.toml",
        "model": MODEL,
        "trajectory": reference / "sim" / "trajectory_settle.h5",
        "surrogate": SURROGATE,
        "npy": None,
        "dump": None,
        "csv": None,
    }[source]


def make_bad(kind: str, path: Path, good: Path | None) -> Path:
    """A bad file of ``kind`` at ``path``, from the good file ``good``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if kind == "truncated":
        data = good.read_bytes() if good is not None else _npy_bytes()
        if path.suffix == ".toml":  # cut inside a quoted string: TOML that cannot parse
            text = data.decode()
            cut = text.index('"', text.index("kind")) + 4
        else:
            cut = len(data) // 2
        path.write_bytes(data[:cut])
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "wrong format":
        # text for a binary format, binary for a text format
        text_format = path.suffix in (".toml", ".json", ".csv", ".dump")
        path.write_bytes(bytes(range(256)) * 8 if text_format else b"grain_id,x,y,z\n1,0.1,0.2,0.3\n" * 40)
    elif kind == "folder":
        path.mkdir()
    return path


def _npy_bytes() -> bytes:
    import io

    import numpy as np

    buf = io.BytesIO()
    np.save(buf, np.arange(4 * 4 * 4, dtype=np.uint16).reshape(4, 4, 4))
    return buf.getvalue()


# ---------------------------------------------------------------------------------------------
# Readers (Python API)


def _readers():
    import imaging
    import lsdem
    from lsdem.engine.output import load_checkpoint, read_trajectory
    from lsdem.engine.scene import Scene
    from lsdem.interop import read_csv, read_lammps_dump
    from lsdem.learned.surrogate import load_surrogate
    from ml.classifier import VoxelClassifier
    from pipelines.scene_spec import load_scene_file

    def surrogate(path):
        return load_surrogate(path, lsdem.pack([lsdem.Shape.sphere(1e-3)]))

    # name, function, file name, good source, error class (name)
    return [
        ("imaging.read_volume TIFF", imaging.read_volume, "scan.tif", "scan", "ScanFormatError"),
        ("imaging.read_volume HDF5", imaging.read_volume, "scan.h5", "labels", "ScanFormatError"),
        ("imaging.read_volume NPY", imaging.read_volume, "scan.npy", "npy", "ScanFormatError"),
        ("imaging.read_volume RAW", imaging.read_volume, "scan.raw", "scan", "ScanFormatError"),
        ("imaging.read_labels HDF5", imaging.read_labels, "labels.h5", "labels", "ScanFormatError"),
        ("imaging.read_labels TIFF", imaging.read_labels, "labels.tif", "scan", "ScanFormatError"),
        ("imaging.read_labels NPY", imaging.read_labels, "labels.npy", "npy", "ScanFormatError"),
        (
            "imaging.read_probabilities HDF5",
            imaging.read_probabilities,
            "probabilities.h5",
            "labels",
            "ScanFormatError",
        ),
        ("imaging.read_probabilities NPY", imaging.read_probabilities, "probabilities.npy", "npy", "ScanFormatError"),
        ("ParticleLibrary.load", lsdem.ParticleLibrary.load, "library.h5", "library", "LibraryFormatError"),
        ("load_checkpoint", load_checkpoint, "checkpoint.h5", "library", "SimulationError"),
        ("read_trajectory", read_trajectory, "trajectory.h5", "trajectory", "SimulationError"),
        ("Scene.from_toml", Scene.from_toml, "scene.toml", "scene", "SceneError"),
        ("load_scene_file", load_scene_file, "scene.toml", "scene", "PipelineError"),
        ("VoxelClassifier.load", VoxelClassifier.load, "model.pt", "model", "ModelError"),
        ("load_surrogate", surrogate, "surrogate.npz", "surrogate", "SurrogateError"),
        ("read_lammps_dump", read_lammps_dump, "packing.dump", "dump", "PackingFormatError"),
        ("read_csv", read_csv, "packing.csv", "csv", "PackingFormatError"),
    ]


READERS = [r[0] for r in _readers()]
#: Reader cases that are not an error: an empty TOML file is a valid scene without particles.
NOT_AN_ERROR = {("Scene.from_toml", "empty")}


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("reader", READERS)
def test_a_reader_refuses_a_bad_file_naming_it_in_one_line(reader, kind, reference_run, scene_folder, tmp_path):
    name, read, file_name, source, error = next(r for r in _readers() if r[0] == reader)
    bad = make_bad(kind, tmp_path / file_name, _good(source, reference_run, scene_folder))
    if (reader, kind) in NOT_AN_ERROR:
        assert read(bad).particles.n == 0
        return
    with pytest.raises(LsdemError) as caught:
        read(bad)
    assert type(caught.value).__name__ == error
    message = str(caught.value)
    assert str(bad) in message and "\n" not in message, message


def test_the_manifest_reader_refuses_a_bad_run_folder_naming_it(tmp_path):
    from pipelines.errors import PipelineError
    from pipelines.manifest import read_manifest

    for kind in ("missing", "empty", "truncated", "wrong format", "other JSON"):
        run = tmp_path / kind.replace(" ", "_")
        if kind != "missing":
            run.mkdir()
        if kind == "truncated":
            (run / "manifest.json").write_text('{"version": 1, "stages": {"segm')
        elif kind == "wrong format":
            (run / "manifest.json").write_bytes(bytes(range(256)))
        elif kind == "other JSON":
            (run / "manifest.json").write_text('"a string"')
        with pytest.raises(PipelineError) as caught:
            read_manifest(run)
        assert str(run / "manifest.json") in str(caught.value) and "\n" not in str(caught.value), kind


# ---------------------------------------------------------------------------------------------
# Commands

#: command, the argument given a bad file (as "BAD"), its file name, the good file it is made from
COMMAND_INPUTS = [
    ("segment", ["segment", "BAD", "-o", "{tmp}/labels.h5", "--classical", "-q"], "scan.tif", "scan"),
    (
        "segment --model",
        ["segment", str(TINY_SCAN), "-o", "{tmp}/labels.h5", "--classifier", "--model", "BAD", "-q"],
        "model.pt",
        "model",
    ),
    (
        "segment --probabilities",
        ["segment", str(TINY_SCAN), "-o", "{tmp}/labels.h5", "--probabilities", "BAD", "-q"],
        "probabilities.h5",
        "labels",
    ),
    (
        "extract SCAN",
        ["extract", "BAD", "{ref}/labels.h5", "-o", "{tmp}/library.h5", "--crop", CROP, "-q"],
        "scan.tif",
        "scan",
    ),
    (
        "extract LABELS",
        ["extract", str(TINY_SCAN), "BAD", "-o", "{tmp}/library.h5", "--crop", CROP, "-q"],
        "labels.h5",
        "labels",
    ),
    ("library stats", ["library", "stats", "BAD"], "library.h5", "library"),
    ("library compare", ["library", "compare", "{ref}/library.h5", "BAD"], "library.h5", "library"),
    ("library export", ["library", "export", "BAD", "-o", "{tmp}/meshes"], "library.h5", "library"),
    ("simulate", ["simulate", "BAD", "-o", "{tmp}/sim", "-q"], "scene.toml", "scene"),
    (
        "simulate --library",
        ["simulate", "{scene}", "--library", "BAD", "-o", "{tmp}/sim", "-q"],
        "library.h5",
        "library",
    ),
    ("pipeline", ["pipeline", "BAD", "-o", "{tmp}/run", "--classical", "-q"], "scan.tif", "scan"),
    (
        "pipeline --scene",
        ["pipeline", str(TINY_SCAN), "-o", "{tmp}/run", "--scene", "BAD", "--classical", "-q"],
        "scene.toml",
        "scene",
    ),
    (
        "pipeline --truth",
        ["pipeline", str(TINY_SCAN), "-o", "{tmp}/run", "--truth", "BAD", "--classical", "-q"],
        "truth.h5",
        "labels",
    ),
    (
        "pipeline --model",
        ["pipeline", str(TINY_SCAN), "-o", "{tmp}/run", "--classifier", "--model", "BAD", "-q"],
        "model.pt",
        "model",
    ),
    ("advise", ["advise", "BAD", "-q"], "library.h5", "library"),
    ("check", ["check", "BAD"], "scene.toml", "scene"),
    ("check --library", ["check", "{scene}", "--library", "BAD"], "library.h5", "library"),
]


def one_line_error(result) -> str:
    """The one line of a failed command run in this process."""
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output, result.output
    assert result.exit_code == 1, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    return lines[0]


def _argv(template, tmp, reference, scene_folder, bad="") -> list:
    fill = {"tmp": str(tmp), "ref": str(reference), "scene": str(scene_folder / "scene.toml")}
    return [bad if a == "BAD" else a.format(**fill) for a in template]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("case", COMMAND_INPUTS, ids=lambda c: c[0])
def test_a_command_given_a_bad_file_fails_in_one_line_naming_it(case, kind, reference_run, scene_folder, tmp_path):
    _, template, file_name, source = case
    bad = make_bad(kind, tmp_path / "inputs" / file_name, _good(source, reference_run, scene_folder))
    result = runner.invoke(app, _argv(template, tmp_path, reference_run, scene_folder, str(bad)))
    line = one_line_error(result)
    assert str(bad) in line, line


def _bad_run_folder(kind, folder: Path, reference: Path) -> Path:
    if kind == "missing":
        return folder / "run"
    if kind == "file, not a folder":
        (folder / "run").write_text("a file\n")
        return folder / "run"
    run = folder / "run"
    if kind == "no manifest":
        run.mkdir()
    else:
        copy_run(reference, run)
        manifest = run / "manifest.json"
        if kind == "truncated manifest":
            manifest.write_bytes(manifest.read_bytes()[:100])
        elif kind == "empty manifest":
            manifest.write_bytes(b"")
        elif kind == "manifest of another format":
            manifest.write_bytes(bytes(range(256)))
        elif kind == "manifest of other JSON":
            manifest.write_text("[1, 2, 3]\n")
        elif kind == "truncated simulation record":
            record = run / "sim" / "simulation.json"
            record.write_bytes(record.read_bytes()[:100])
    return run


@pytest.mark.parametrize(
    "kind",
    [
        "missing",
        "file, not a folder",
        "no manifest",
        "truncated manifest",
        "empty manifest",
        "manifest of another format",
        "manifest of other JSON",
        "truncated simulation record",
    ],
)
def test_report_given_a_bad_run_folder_fails_in_one_line_naming_it(kind, reference_run, tmp_path):
    run = _bad_run_folder(kind, tmp_path, reference_run)
    line = one_line_error(runner.invoke(app, ["report", str(run), "-q"]))
    assert str(run) in line, line


#: command, its output argument ("OUT": a path inside a folder that cannot be written)
COMMAND_OUTPUTS = [
    ("segment", ["segment", str(TINY_SCAN), "-o", "OUT/labels.h5", "--classical", "--crop", CROP, "-q"]),
    ("extract", ["extract", str(TINY_SCAN), "{ref}/labels.h5", "-o", "OUT/library.h5", "--crop", CROP, "-q"]),
    ("library export", ["library", "export", "{ref}/library.h5", "-o", "OUT/meshes"]),
    ("simulate", ["simulate", "{scene}", "--library", "{ref}/library.h5", "-o", "OUT/sim", "-q"]),
    ("pipeline", ["pipeline", str(TINY_SCAN), "-o", "OUT/run", "--classical", "--crop", CROP, "-q"]),
    ("scene init", ["scene", "init", "deposit", "-o", "OUT/deposit.toml"]),
    # checked before the measurement: without that these would run for minutes
    ("advise --json", ["advise", "{ref}/library.h5", "--json", "OUT/advice.json", "-q"]),
    ("advise --plot", ["advise", "{ref}/library.h5", "--plot", "OUT/advice.png", "-q"]),
]


@pytest.mark.parametrize("case", COMMAND_OUTPUTS, ids=lambda c: c[0])
def test_a_command_whose_output_folder_cannot_be_written_fails_in_one_line_naming_it(
    case, unwritable, reference_run, scene_folder, tmp_path
):
    _, template = case
    argv = [a.replace("OUT", str(unwritable)) for a in _argv(template, tmp_path, reference_run, scene_folder)]
    line = one_line_error(runner.invoke(app, argv))
    assert str(unwritable) in line, line
    assert list(unwritable.iterdir()) == []


def test_report_in_a_run_folder_that_cannot_be_written_fails_in_one_line(reference_run, tmp_path):
    import subprocess

    run = copy_run(reference_run, tmp_path / "run")
    (run / "report.html").unlink()
    if not shutil.which("chattr") or subprocess.run(["chattr", "+i", str(run)]).returncode:
        pytest.skip("no immutable folders here")
    try:
        line = one_line_error(runner.invoke(app, ["report", str(run), "-q"]))
        assert str(run / "report.html") in line, line
        assert not (run / "report.html").exists()
    finally:
        subprocess.run(["chattr", "-i", str(run)], check=True)


@pytest.mark.parametrize(
    "case",
    [
        ("segment", ["segment", str(TINY_SCAN), "-o", "DIR/labels.h5", "--classical", "--crop", CROP, "-q"]),
        ("extract", ["extract", str(TINY_SCAN), "{ref}/labels.h5", "-o", "DIR/library.h5", "--crop", CROP, "-q"]),
        ("scene init", ["scene", "init", "deposit", "-o", "DIR/deposit.toml", "--force"]),
    ],
    ids=lambda c: c[0],
)
def test_a_command_whose_output_is_a_folder_fails_in_one_line_naming_it(case, reference_run, scene_folder, tmp_path):
    _, template = case
    argv = [a.replace("DIR", str(tmp_path)) for a in _argv(template, tmp_path, reference_run, scene_folder)]
    target = Path(argv[argv.index("-o") + 1])
    target.mkdir()
    line = one_line_error(runner.invoke(app, argv))
    assert str(target) in line, line
    assert target.is_dir() and list(target.iterdir()) == []


def test_check_of_a_scene_without_particles_names_the_file(reference_run, tmp_path):
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    line = one_line_error(runner.invoke(app, ["check", str(empty), "--library", str(reference_run / "library.h5")]))
    assert str(empty) in line and "particles" in line, line
