"""One run per folder at a time, temporaries of an interrupted run swept, SIGTERM handled."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipelines.errors import PipelineError
from pipelines.manifest import LOCK_NAME, Manifest

ROOT = Path(__file__).resolve().parents[2]


def test_a_second_run_on_a_folder_in_use_is_refused_with_the_holder(tmp_path):
    with (
        Manifest(tmp_path, {"a": 1}),
        pytest.raises(PipelineError, match=rf"another lsdem run \(process {os.getpid()}\) is using this run folder"),
    ):
        Manifest(tmp_path, {"a": 1})
    with Manifest(tmp_path, {"a": 1}) as again:  # released at the end of the block
        assert (tmp_path / LOCK_NAME).read_text() == str(os.getpid())
        assert again.swept == []


def test_a_refused_resume_releases_the_folder(tmp_path):
    with Manifest(tmp_path, {"a": 1}) as m:
        m.record("segment", [], 0.0)
    with pytest.raises(PipelineError, match="made with other options"):
        Manifest(tmp_path, {"a": 2})
    Manifest(tmp_path, {"a": 2}, restart=True).release()  # the folder is free again


def test_temporaries_of_an_interrupted_run_are_swept_and_the_rest_kept(tmp_path):
    (tmp_path / "sim").mkdir()
    stale = [tmp_path / ".labels.h5.k2j3.tmp", tmp_path / "sim" / ".trajectory_settle.h5.x9.tmp"]
    for p in stale:
        p.write_text("partial")
    keep = [tmp_path / "labels.h5", tmp_path / "notes.tmp"]
    for p in keep:
        p.write_text("complete")
    with Manifest(tmp_path, {}) as m:
        assert sorted(m.swept) == sorted(stale)
    assert not any(p.exists() for p in stale) and all(p.exists() for p in keep)


def test_sigterm_ends_a_simulation_with_one_line_and_no_partial_file(tmp_path):
    out = tmp_path / "run"
    env = dict(os.environ, NUMBA_NUM_THREADS="1")
    proc = subprocess.Popen(
        [sys.executable, "-m", "pipelines", "simulate", str(ROOT / "data_samples" / "deposit.toml"), "-o", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )
    deadline = time.time() + 300
    while time.time() < deadline and not list(out.glob(".trajectory_*.tmp")):  # the run is writing
        time.sleep(0.2)
        assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    lines = [line for line in err.splitlines() if line.strip()]
    assert lines[-1].startswith("error: terminated (SIGTERM)") and "Traceback" not in err
    assert not list(out.rglob(".*.tmp"))  # the trajectory being written was dropped
    assert not (out / "simulation.json").exists()


def test_a_termination_raised_into_a_finaliser_is_dropped_not_printed():
    # the SIGTERM handler's exception can land in a weakref callback or __del__, where Python
    # would print its traceback; the handler's timer raises it again, so the hook drops it
    import types

    from pipelines.cli import Terminated, _quiet_about_terminated

    passed_on = []
    hook = _quiet_about_terminated(passed_on.append)
    for exc in (Terminated(), ValueError("a real problem")):
        hook(types.SimpleNamespace(exc_value=exc))
    assert [type(u.exc_value) for u in passed_on] == [ValueError]
