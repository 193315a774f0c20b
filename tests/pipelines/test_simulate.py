"""``pipelines.simulate``: the first-run note on compiling the kernels, said when Numba's cache is cold."""

import importlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from pipelines.console import Reporter
from pipelines.scene_spec import load_scene_file, template_path

S = importlib.import_module("pipelines.simulate")  # the module (pipelines.simulate is also its function)

ROOT = Path(__file__).resolve().parents[2]
LIBRARY = ROOT / "data_samples" / "sample_library.h5"


def test_an_empty_kernel_cache_is_cold_and_said_once(tmp_path):
    code = """
import io, json
from pipelines.console import Reporter
from pipelines.simulate import announce_compilation, kernel_cache_state

out = io.StringIO()
said = announce_compilation(Reporter(file=out))
print(json.dumps([said, out.getvalue(), kernel_cache_state()]))
"""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    said, text, (path, cold) = json.loads(out.stdout.splitlines()[-1])
    assert said and cold
    assert text == S.COMPILING_MESSAGE + "\n"
    assert Path(path).is_relative_to(tmp_path)  # Numba's own cache folder for lsdem.engine.contact


def test_after_a_simulation_the_cache_is_warm_and_nothing_is_said(tiny_run):
    # the tiny run compiled (or loaded) the contact loop into this process's cache
    out = io.StringIO()
    assert not S.announce_compilation(Reporter(verbose=True, file=out))
    path, cold = S.kernel_cache_state()
    assert not cold
    assert out.getvalue() == f"  kernel cache: {path} (warm)\n"  # verbose only
    assert any(Path(path).glob("contact.pair_forces_*.nbi"))
    quiet = io.StringIO()
    assert not S.announce_compilation(Reporter(quiet=True, file=quiet)) and quiet.getvalue() == ""


def test_the_note_comes_before_the_simulation_is_built(tmp_path, monkeypatch):
    from pipelines import scene_phases

    class Built(Exception):
        pass

    def build(scene, packed, spec):
        raise Built

    monkeypatch.setattr(S, "kernel_cache_state", lambda: (str(tmp_path), True))
    monkeypatch.setattr(scene_phases, "make_sim", build)
    small = tmp_path / "scene.toml"
    small.write_text(template_path("deposit").read_text().replace('count = "auto"', "count = 12"))
    out = io.StringIO()
    with pytest.raises(Built):
        S.simulate(load_scene_file(small, library=LIBRARY), tmp_path / "run", reporter=Reporter(file=out))
    lines = out.getvalue().splitlines()
    assert lines.count(S.COMPILING_MESSAGE) == 1
    assert lines[0] == S.COMPILING_MESSAGE
