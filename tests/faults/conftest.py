"""Fixtures of the fault tests: the scene they simulate and one uninterrupted pipeline run, made
once per test session, that the faulted runs are compared with."""

import os
import shutil
import stat
import subprocess

import pytest
from _faults import SCENE_TEXT, lsdem, pipeline_args


@pytest.fixture(scope="session")
def scene_folder(tmp_path_factory):
    """A folder with ``scene.toml`` (:data:`_faults.SCENE_TEXT`); ``library.h5`` beside it comes
    with :func:`reference_run`."""
    folder = tmp_path_factory.mktemp("scene")
    (folder / "scene.toml").write_text(SCENE_TEXT)
    return folder


@pytest.fixture(scope="session")
def reference_run(tmp_path_factory, scene_folder):
    """The run folder of an uninterrupted ``lsdem pipeline`` (:func:`_faults.pipeline_args`); its
    library is also copied beside the scene file."""
    out = tmp_path_factory.mktemp("reference") / "run"
    done = lsdem([*pipeline_args(scene_folder / "scene.toml", out), "-q"])
    assert done.returncode == 0, done.stderr
    shutil.copy(out / "library.h5", scene_folder / "library.h5")
    return out


@pytest.fixture
def unwritable(tmp_path):
    """A folder in which no file can be made: read-only permissions, and where they do not bind
    (the super-user), the immutable attribute; skipped where neither works."""
    folder = tmp_path / "read_only"
    folder.mkdir()
    folder.chmod(stat.S_IRUSR | stat.S_IXUSR)
    immutable = False
    if os.access(folder, os.W_OK) and shutil.which("chattr"):
        immutable = subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode == 0
    try:
        (folder / ".probe").touch()
    except OSError:
        pass
    else:
        (folder / ".probe").unlink()
        pytest.skip("no folder can be made unwritable here (super-user without chattr)")
    yield folder
    if immutable:
        subprocess.run(["chattr", "-i", str(folder)], check=True)
    folder.chmod(stat.S_IRWXU)
