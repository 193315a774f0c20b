"""Every writer on a full disk: the command fails with status 1 and one line naming the file, no
traceback, no temporary file left, and the file of that name written before is unchanged.

The full disk is a file-size limit (``RLIMIT_FSIZE``) in a child process that ignores SIGXFSZ,
so that a write past the limit fails with EFBIG, as the writers see a full disk: every file
larger than the limit cannot be written, smaller ones can. All the cases run in one child
process (:mod:`_child`), each command under its own limit.
"""

import json
import re
import shutil
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import pytest
from _faults import (
    CHILD,
    CROP,
    ROOT,
    SCENE_TEXT,
    SHAPE_OPTIONS,
    TIMEOUT_S,
    TINY_SCAN,
    child_env,
    copy_run,
    temporaries,
)

KIB = 1024
#: The reference run's shape options with fewer nodes.
OTHER_SHAPES = [("20" if previous == "--nodes" else a) for previous, a in zip(["", *SHAPE_OPTIONS], SHAPE_OPTIONS)]

#: A two-sphere simulation whose Output is ``OUTPUT`` (Python, run by the child).
SIMULATION = """
import lsdem
from lsdem.engine.scene import Material, Output, Particles, Scene, Wall
from lsdem.engine.simulation import Simulation

parts = Particles.at([0, 0], [[0, 0, 0.0099], [0.05, 0, 0.0099]], material="m")
scene = Scene(
    parts,
    (Material("m", density=2650, kn=1e4, damping_ratio=0.3),),
    walls=(Wall("plane", "m", normal=(0, 0, 1)),),
    gravity=(0, 0, -9.81),
    output=OUTPUT,
)
Simulation(scene, lsdem.pack([lsdem.Shape.sphere(0.01)]), quiet=True).run(SIZE * 2e-3)
"""


@dataclass(frozen=True)
class Case:
    """One writer on a full disk.

    Attributes
    ----------
    name : str
    target : str
        The file that cannot be written, relative to the case's folder.
    limit : int
        Largest file size (bytes): below the target's, above every file the command writes before.
    argv : tuple
        The ``lsdem`` command (``{dir}``: the case's folder, holding ``scene.toml``; ``{ref}``: the
        reference run); empty for a Python case.
    code : str
        A Python case: code whose error (:class:`lsdem.errors.LsdemError`) is printed as
        ``TypeName: message``; its earlier file is made by the same code with a smaller ``SIZE``
        and without the limit.
    earlier : str
        How the parent makes the earlier file of the target's name: ``"ref:PATH"`` (a copy of the
        reference run's file), ``"run"`` (the case's folder is a copy of the reference run),
        ``"labels"`` (the reference labels written in the target's format), ``"meshes"``,
        ``"text"``, or ``"code"``. Each differs from what the command would write now (another
        crop, node count, seed, frame or size), so that an overwritten file cannot pass for it.
    scene : str
        The case's ``scene.toml``: by default the reference scene with another seed.
    """

    name: str
    target: str
    limit: int
    argv: tuple = ()
    code: str = ""
    earlier: str = "code"
    scene: str = SCENE_TEXT.replace("seed = 0", "seed = 1")


SEGMENT = ("segment", str(TINY_SCAN), "-o", "{dir}/{target}", "--classical", "-q")  # the whole scan
#: The case's scene on the reference library.
SIMULATE = ("simulate", "{dir}/scene.toml", "--library", "{ref}/library.h5", "-o", "{dir}", "-q")
CASES = [
    Case("labels HDF5 (lsdem segment)", "labels.h5", 4 * KIB, SEGMENT, earlier="ref:labels.h5"),
    Case("labels TIFF (lsdem segment)", "labels.tif", 4 * KIB, SEGMENT, earlier="labels"),
    Case("labels NPY (lsdem segment)", "labels.npy", 4 * KIB, SEGMENT, earlier="labels"),
    Case(
        "library (lsdem extract)",
        "library.h5",
        64 * KIB,
        ("extract", str(TINY_SCAN), "{ref}/labels.h5", "-o", "{dir}/library.h5", "--crop", CROP, *OTHER_SHAPES, "-q"),
        earlier="ref:library.h5",
    ),
    Case(
        "trajectory (lsdem simulate)",
        "trajectory_settle.h5",
        64 * KIB,
        SIMULATE,
        earlier="ref:sim/trajectory_settle.h5",
    ),
    Case(
        "surfaces VTK (lsdem simulate)",
        "final.vtk",
        400 * KIB,
        SIMULATE,
        earlier="ref:sim/final.vtk",
        # 30 grains, two frames: the trajectory (about 175 kB) is written, the surfaces (650 kB) are not
        scene=SCENE_TEXT.replace("seed = 0", "seed = 1")
        .replace("count = 6", "count = 30")
        .replace("frame_interval = 0.001", "frame_interval = 0.004"),
    ),
    Case("report (lsdem report)", "report.html", 64 * KIB, ("report", "{dir}", "-q"), earlier="run"),
    Case(
        "meshes (lsdem library export)",
        "shape_0000.ply",
        1 * KIB,
        ("library", "export", "{ref}/library.h5", "-o", "{dir}", "--format", "ply", "--frame", "source"),
        earlier="meshes",
    ),
    Case(
        "scene template (lsdem scene init)",
        "deposit.toml",
        256,
        ("scene", "init", "deposit", "-o", "{dir}/deposit.toml", "--force"),
        earlier="text",
    ),
    Case(
        "JSON (pipelines.manifest.write_json)",
        "series.json",
        256,
        code="from pipelines.manifest import write_json\nwrite_json(TARGET, {'frames': list(range(SIZE * 500))})\n",
    ),
    Case(
        "checkpoint (Simulation.run)",
        "checkpoint.h5",
        4 * KIB,
        code=SIMULATION.replace("OUTPUT", "Output(checkpoint_path=TARGET)"),
    ),
    Case(
        "trajectory (Simulation.run)",
        "trajectory.h5",
        8 * KIB,
        code=SIMULATION.replace("OUTPUT", "Output(path=TARGET, interval=1e-4)"),
    ),
]


def _prepare(case: Case, folder: Path, ref: Path) -> dict:
    """Make the case's folder with its earlier file, and its job for the child."""
    if case.earlier == "run":
        copy_run(ref, folder)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "scene.toml").write_text(case.scene)
    target = folder / case.target
    if case.earlier.startswith("ref:"):
        shutil.copy(ref / case.earlier[4:], target)
    elif case.earlier == "labels":
        import imaging

        imaging.write_labels(target, imaging.read_labels(ref / "labels.h5"))
    elif case.earlier == "meshes":
        import lsdem

        lsdem.ParticleLibrary.load(ref / "library.h5").export_meshes(folder, file_type="ply")
    elif case.earlier == "text":
        target.write_text("# the template as edited before\n")
    job = {"limit": case.limit}
    if case.code:
        code = f"TARGET = {str(target)!r}\n" + textwrap.dedent(case.code)
        # the earlier file: the same output, written without the limit (smaller, for the JSON)
        job["setup"] = (
            code.replace("SIZE", "1") + f"\nimport shutil; shutil.copy(TARGET, {str(target)!r} + '.before')\n"
        )
        job["code"] = code.replace("SIZE", "2")
    else:
        fill = {"dir": str(folder), "ref": str(ref), "target": case.target}
        job["argv"] = [a.format(**fill) for a in case.argv]
        shutil.copy(target, f"{target}.before")
    return job


@pytest.fixture(scope="module")
def outcomes(reference_run, tmp_path_factory):
    """``{case name: (status, stdout, stderr, folder)}`` of every case, run in one child process."""
    base = tmp_path_factory.mktemp("full_disk")
    folders = {case.name: base / f"case{k}" for k, case in enumerate(CASES)}
    jobs = [_prepare(case, folders[case.name], reference_run) for case in CASES]
    (base / "jobs.json").write_text(json.dumps(jobs))
    done = subprocess.run(
        [sys.executable, str(CHILD), "batch", str(base / "jobs.json")],
        capture_output=True,
        text=True,
        env=child_env(),
        cwd=ROOT,
        timeout=TIMEOUT_S,
    )
    outs = re.split(r"^=== job \d+ ===\n", done.stdout, flags=re.M)[1:]
    errs = re.split(r"^=== job \d+ ===\n", done.stderr, flags=re.M)[1:]
    assert len(outs) == len(errs) == len(CASES) and done.returncode == 0, (
        f"the child stopped (status {done.returncode}):\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    )
    result = {}
    for case, out, err in zip(CASES, outs, errs, strict=True):
        status = int(re.search(r"^=== job \d+ exit (-?\d+) ===$", out, flags=re.M).group(1))
        result[case.name] = (status, out, err, folders[case.name])
    return result


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.name)
def test_a_full_disk_fails_in_one_line_naming_the_file_and_keeps_the_earlier_one(case, outcomes):
    status, _, err, folder = outcomes[case.name]
    target = folder / case.target
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    if case.code:
        assert status == 1 and lines[0].startswith("OutputError: "), err
    else:
        assert status == 1 and lines[0].startswith("error: "), err
    assert f"{target}: cannot write it: the file is larger than the file system or the process allows" in lines[0]
    assert temporaries(folder) == []
    assert target.read_bytes() == Path(f"{target}.before").read_bytes()
