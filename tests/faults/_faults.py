"""What the fault tests share: the tiny pipeline they run, the processes they start, and the
checks of a failed command (its status, one line naming the file, no traceback, no temporary)."""

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "data_samples"
TINY_SCAN = SAMPLES / "tiny_scan.tif"
CHILD = Path(__file__).with_name("_child.py")

#: A corner of the tiny sample (14 grains), coarse grains: a whole pipeline in a few seconds.
CROP = "0:32,0:48,0:48"
SHAPE_OPTIONS = ["--nodes", "30", "--grid-spacing", "20um", "--workers", "1"]
#: A deposit of six grains settled for 4 ms (the pipeline replaces the library entry).
SCENE_TEXT = """\
kind = "deposit"
library = "library.h5"

[material]
density = 2650.0
kn = "auto"
restitution = 0.3
friction = 0.5

[deposit]
count = 6
seed = 0

[settle]
max_time = 0.004
frame_interval = 0.001
max_wall_seconds = 60.0
"""
#: The stages of ``lsdem pipeline`` and the file each writes first (the point a fault hits).
STAGE_FILES = {
    "segment": "labels.h5",
    "extract": "library.h5",
    "simulate": "trajectory_settle.h5",
    "report": "report.html",
}
#: The exit status of a failed command and of a terminated one (SIGTERM).
FAILED, TERMINATED = 1, 143

TIMEOUT_S = 240


def child_env(**extra) -> dict:
    """The environment of a child process: one Numba thread (the same results run after run), no
    bytecode written."""
    return dict(os.environ, NUMBA_NUM_THREADS="1", PYTHONDONTWRITEBYTECODE="1", **extra)


def pipeline_args(scene: Path, out: Path) -> list:
    """``lsdem pipeline`` on the corner of the tiny sample."""
    return [
        "pipeline",
        str(TINY_SCAN),
        "-o",
        str(out),
        "--scene",
        str(scene),
        "--classical",
        "--crop",
        CROP,
        *SHAPE_OPTIONS,
    ]


def lsdem(args, **env) -> subprocess.CompletedProcess:
    """Run ``lsdem ARGS`` in a child process to its end."""
    return subprocess.run(
        [sys.executable, str(CHILD), "run", *map(str, args)],
        capture_output=True,
        text=True,
        env=child_env(**env),
        cwd=ROOT,
        timeout=TIMEOUT_S,
    )


def start_held(args, hold: str, marker: Path, go: Path | None = None) -> subprocess.Popen:
    """Start ``lsdem ARGS`` and return once it is about to rename a complete temporary file to
    ``hold`` (:mod:`_child`), where it waits (until ``go`` exists, if given)."""
    env = {"FAULT_HOLD": hold, "FAULT_MARKER": str(marker)}
    if go is not None:
        env["FAULT_GO"] = str(go)
    proc = subprocess.Popen(
        [sys.executable, str(CHILD), "run", *map(str, args)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=child_env(**env),
        cwd=ROOT,
    )
    deadline = time.monotonic() + TIMEOUT_S
    while not marker.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            out, err = proc.communicate()
            raise AssertionError(f"the command never reached {hold} (status {proc.returncode}):\n{out}\n{err}")
        time.sleep(0.02)
    return proc


def temporaries(folder: Path) -> list:
    """The temporary files of :func:`lsdem.atomic.atomic_path` under ``folder``."""
    return sorted(p for p in Path(folder).rglob(".*.tmp") if p.is_file())


def one_line_error(status: int, stderr: str, expected_status: int = FAILED) -> str:
    """The single ``error: ...`` line of a failed command, after checking its status and that
    nothing else (no traceback) was said on standard error."""
    assert "Traceback" not in stderr, stderr
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert status == expected_status, f"status {status}, expected {expected_status}:\n{stderr}"
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr
    return lines[0]


def copy_run(source: Path, target: Path) -> Path:
    """A copy of a run folder (without its lock file)."""
    shutil.copytree(source, target, ignore=shutil.ignore_patterns(".lsdem.lock"))
    return target
