"""A pipeline killed (SIGKILL) or terminated (SIGTERM) in any stage resumes to the outputs of an
uninterrupted run, and a second run on a folder in use is refused while the first completes.

Each fault hits a stage at its most delicate point: its first output complete in a temporary
file, not yet renamed into place (:mod:`_child`).

"The same outputs" as the uninterrupted run: the same labels (voxel for voxel), a particle
library whose every dataset and attribute is equal (provenance aside, which holds the command
line), the same final state of the simulation (every array bit for bit; one Numba thread), the
same series and the same manifest stages with the same outputs and recorded facts.
"""

import json
import signal

import h5py
import numpy as np
from _faults import (
    STAGE_FILES,
    TERMINATED,
    copy_run,
    lsdem,
    one_line_error,
    pipeline_args,
    start_held,
    temporaries,
)

import imaging

STAGES = list(STAGE_FILES)


def _target(run, stage):
    return run / ("sim" if stage == "simulate" else "") / STAGE_FILES[stage]


def _stages(run) -> list:
    path = run / "manifest.json"
    return sorted(json.loads(path.read_text())["stages"]) if path.exists() else []


def _hdf5_content(path) -> dict:
    """Every dataset and attribute of an HDF5 file (but the provenance attribute)."""
    out = {}
    with h5py.File(path, "r") as f:
        out["/"] = {k: v for k, v in f.attrs.items() if k != "provenance"}

        def visit(name, obj):
            out[name] = dict(obj.attrs)
            if isinstance(obj, h5py.Dataset):
                out[name]["()"] = obj[()]

        f.visititems(visit)
    return out


def _assert_equal_trees(a, b, where=""):
    assert type(a) is type(b) or (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)), where
    if isinstance(a, dict):
        assert sorted(a) == sorted(b), where
        for key in a:
            _assert_equal_trees(a[key], b[key], f"{where}/{key}")
    elif isinstance(a, np.ndarray):
        np.testing.assert_array_equal(a, b, err_msg=where)
    else:
        assert a == b, where


def assert_same_outputs(run, reference):
    """``run`` holds what the uninterrupted ``reference`` run wrote (module notes)."""
    np.testing.assert_array_equal(imaging.read_labels(run / "labels.h5"), imaging.read_labels(reference / "labels.h5"))
    _assert_equal_trees(_hdf5_content(run / "library.h5"), _hdf5_content(reference / "library.h5"))
    with np.load(run / "sim" / "final_state.npz") as got, np.load(reference / "sim" / "final_state.npz") as want:
        assert sorted(got.files) == sorted(want.files)
        for key in want.files:
            np.testing.assert_array_equal(got[key], want[key], err_msg=key)
    assert json.loads((run / "sim" / "series.json").read_text()) == json.loads(
        (reference / "sim" / "series.json").read_text()
    )
    got, want = (json.loads((r / "manifest.json").read_text())["stages"] for r in (run, reference))
    assert sorted(got) == sorted(want) == sorted(STAGES)
    for stage in STAGES:
        assert got[stage]["outputs"] == want[stage]["outputs"], stage
        assert got[stage]["info"] == want[stage]["info"], stage
    assert (run / "report.html").stat().st_size > 0
    assert temporaries(run) == []


def test_a_pipeline_killed_in_every_stage_resumes_to_the_outputs_of_an_uninterrupted_run(
    reference_run, scene_folder, tmp_path
):
    run = tmp_path / "run"
    args = pipeline_args(scene_folder / "scene.toml", run)
    for k, stage in enumerate(STAGES):
        proc = start_held(args, STAGE_FILES[stage], tmp_path / f"at_{stage}")
        proc.kill()
        _, err = proc.communicate()
        assert proc.returncode == -signal.SIGKILL
        # the stages before are recorded, this one is not, and its output is not in place: only
        # its complete temporary file is left, for the next run to sweep
        assert _stages(run) == sorted(STAGES[:k])
        assert not _target(run, stage).exists()
        left = temporaries(run)
        assert [p.name.startswith(f".{STAGE_FILES[stage]}.") for p in left] == [True], left
        if k:  # this run resumed the one killed in the stage before: it redid that stage only
            for before in STAGES[: k - 1]:
                assert f"{before}: done before, skipped" in err, err
            assert f"{STAGES[k - 1]}: done before" not in err, err
            assert "removed 1 temporary files an interrupted run left" in err, err
    done = lsdem(args)
    assert done.returncode == 0, done.stderr
    for stage in ("segment", "extract", "simulate"):
        assert f"{stage}: done before, skipped" in done.stderr
    assert_same_outputs(run, reference_run)


def test_sigterm_in_a_stage_exits_143_in_one_line_and_the_run_resumes(reference_run, scene_folder, tmp_path):
    run = copy_run(reference_run, tmp_path / "run")
    (run / "sim" / "simulation.json").unlink()  # the simulation stage is redone, then the report
    earlier = _target(run, "simulate").read_bytes()
    args = pipeline_args(scene_folder / "scene.toml", run)
    proc = start_held([*args, "-q"], STAGE_FILES["simulate"], tmp_path / "held")
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    line = one_line_error(proc.returncode, err, TERMINATED)
    assert line.startswith("error: terminated (SIGTERM)") and "run the same command again to resume" in line
    assert temporaries(run) == []  # the command itself dropped the file it was writing
    assert _target(run, "simulate").read_bytes() == earlier
    done = lsdem(args)
    assert done.returncode == 0, done.stderr
    assert "simulate: done before" not in done.stderr and "extract: done before, skipped" in done.stderr
    assert_same_outputs(run, reference_run)


def test_a_second_run_on_a_folder_in_use_is_refused_and_the_first_completes(reference_run, scene_folder, tmp_path):
    run = copy_run(reference_run, tmp_path / "run")
    args = [*pipeline_args(scene_folder / "scene.toml", run), "-q"]
    go = tmp_path / "go"
    first = start_held(args, STAGE_FILES["report"], tmp_path / "held", go=go)
    second = lsdem(args)
    line = one_line_error(second.returncode, second.stderr)
    assert line == (
        f"error: {run}: another lsdem run (process {first.pid}) is using this run folder; wait for it to finish "
        "or give another output folder"
    )
    assert len(temporaries(run)) == 1  # the second run did not sweep the file the first is writing
    go.touch()
    out, err = first.communicate(timeout=120)
    assert first.returncode == 0, err
    assert out.strip() == f"report: {run / 'report.html'}"
    assert_same_outputs(run, reference_run)
