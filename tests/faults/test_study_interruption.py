"""A parameter study killed (SIGKILL) after its first run finished resumes: the finished run is
kept as it was, the others are run, every run gives the outputs of an uninterrupted study (one
Numba thread: bit for bit), and the temporary file the kill left is swept; a second study on a
folder in use is refused."""

import json
import re
import signal

import h5py
from _faults import SAMPLES, lsdem, one_line_error, start_held, temporaries

STUDY = """
scene = "tiny.toml"
[design]
kind = "lhs"
samples = 2
seed = 0
[inputs."material.friction"]
kind = "aleatory"
distribution = "uniform"
low = 0.3
high = 0.7
[outputs]
packing_fraction = "packing_fraction"
"""


def _study(folder):
    folder.mkdir()
    text = (SAMPLES / "deposit.toml").read_text()
    text = text.replace('count = "auto"', "count = 4").replace('max_time = "auto"', "max_time = 0.005")
    text = text.replace('library = "sample_library.h5"', f"library = {json.dumps(str(SAMPLES / 'sample_library.h5'))}")
    (folder / "tiny.toml").write_text(text)
    (folder / "study.toml").write_text(STUDY)
    return folder / "study.toml"


def _args(study, out):
    return ["study", study, "-o", out, "--scheduler", "threads", "--workers", "1", "-q"]


def test_a_killed_study_resumes_keeping_its_finished_runs(tmp_path):
    reference = tmp_path / "reference"
    study = _study(tmp_path / "files")
    done = lsdem(_args(study, reference))
    assert done.returncode == 0, done.stderr
    # held where the study table is about to be written after the first run's result
    out = tmp_path / "out"
    proc = start_held(_args(study, out), "results.json", tmp_path / "held")
    finished = sorted(out.glob("runs/*/result.json"))
    assert len(finished) == 1
    stamp = finished[0].parent.joinpath("sim", "simulation.json").stat().st_mtime_ns
    second = lsdem(_args(study, out))
    line = one_line_error(second.returncode, second.stderr)
    assert f"another lsdem run (process {proc.pid}) is using this run folder" in line
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=60)  # also closes its pipes
    assert not (out / "results.json").exists()
    resumed = lsdem(_args(study, out)[:-1])  # not quiet: it says what it swept
    assert resumed.returncode == 0, resumed.stderr
    assert "2 runs (1 made now, 0 failed)" in resumed.stdout
    # the study table's and, if the next run had got that far, that run's
    assert re.search(r"removed [1-9]\d* temporary files an interrupted study left", resumed.stderr + resumed.stdout)
    assert finished[0].parent.joinpath("sim", "simulation.json").stat().st_mtime_ns == stamp
    rows = json.loads((out / "results.json").read_text())
    want = json.loads((reference / "results.json").read_text())
    assert [(r["run"], r["values"], r["outputs"]) for r in rows] == [
        (r["run"], r["values"], r["outputs"]) for r in want
    ]
    with h5py.File(out / "results.h5") as f:
        assert [s.decode() for s in f["status"][:]] == ["ok"] * 2
    assert temporaries(out) == []
