"""Parameter studies (pipelines.study): the study file is checked field by field; a tiny deposit
study runs, resumes without redoing a finished run, records a run the scene refuses, runs failed
runs again when asked, and reads changed outputs from the finished runs."""

import json

import h5py
import pytest
from conftest import SAMPLES
from typer.testing import CliRunner

from pipelines.errors import PipelineError
from pipelines.study import Input, Study, load_study, run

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
packing_fraction = "series.settle.packing_fraction"
energy_error = "energy_relative_error"
"""


@pytest.fixture
def tiny_scene(tmp_path):
    """A deposit of 4 sample grains settled for 10 ms of simulated time."""
    text = (SAMPLES / "deposit.toml").read_text()
    text = text.replace('count = "auto"', "count = 4").replace('max_time = "auto"', "max_time = 0.01")
    text = text.replace('library = "sample_library.h5"', f"library = {json.dumps(str(SAMPLES / 'sample_library.h5'))}")
    path = tmp_path / "tiny.toml"
    path.write_text(text)
    return path


def _study(tmp_path, text=STUDY):
    path = tmp_path / "study.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("old", "new", "named"),
    [
        ('"material.friction"', '"material.frction"', "inputs.material.frction"),
        ("samples = 2", "samples = 2\nsize = 3", "design: unknown keys ['size']"),
        ('kind = "lhs"', 'kind = "sobol"', "design.kind"),
        ("high = 0.7", "high = 0.1", "inputs.material.friction: high must exceed low"),
        ('distribution = "uniform"', 'distribution = "beta"', "inputs.material.friction.distribution"),
        ('scene = "tiny.toml"', 'scene = "none.toml"', "scene 'none.toml'"),
    ],
)
def test_a_bad_study_field_is_named(tmp_path, tiny_scene, old, new, named):
    path = _study(tmp_path, STUDY.replace(old, new))
    with pytest.raises(PipelineError) as err:
        load_study(path)
    assert str(path) in str(err.value)
    assert named.replace("'none.toml'", repr(str(tmp_path / "none.toml"))) in str(err.value)


def test_a_study_object_is_checked_like_a_file(tiny_scene):
    with pytest.raises(PipelineError, match="inputs.material.friction.std must be positive"):
        Study(tiny_scene, [Input("material.friction", "aleatory", "normal", {"mean": 0.5, "std": 0})], {"p": "x"})


def test_a_study_resumes_without_redoing_finished_runs(tmp_path, tiny_scene):
    out = tmp_path / "out"
    first = run(_study(tmp_path), out, client="threads", workers=1)
    assert first["ran"] == 2
    rows = json.loads((out / "results.json").read_text())
    assert [r["status"] for r in rows] == ["ok", "ok"], rows
    frictions = sorted(r["values"]["material.friction"] for r in rows)
    assert 0.3 <= frictions[0] < 0.5 <= frictions[1] < 0.7  # one per stratum
    for r in rows:  # each run used its own value
        scene = json.loads((out / "runs" / r["run"] / "sim" / "simulation.json").read_text())["scene"]
        assert scene["material"]["friction"] == r["values"]["material.friction"]
        assert 0 < r["outputs"]["packing_fraction"] < 1
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("runs/*/sim/simulation.json")}
    second = run(_study(tmp_path), out, client="threads", workers=1)
    assert second["ran"] == 0
    assert second["results"] == rows
    assert {p: p.stat().st_mtime_ns for p in out.glob("runs/*/sim/simulation.json")} == stamps
    analysis = json.loads((out / "analysis.json").read_text())
    assert analysis["outputs"]["packing_fraction"]["mean"] == pytest.approx(
        sum(r["outputs"]["packing_fraction"] for r in rows) / 2
    )
    for r in rows:  # the numerical band of each output is the largest expected error of its run
        errors = json.loads((out / "runs" / r["run"] / "sim" / "simulation.json").read_text())["expected_error"]
        assert r["bands"]["packing_fraction"] == max(errors["errors"].values()) > 0
    with h5py.File(out / "results.h5") as f:
        assert f["outputs/packing_fraction"][:].tolist() == [r["outputs"]["packing_fraction"] for r in rows]
    assert "## packing_fraction" in (out / "report.md").read_text()
    # the finished runs are of this library: another one is refused, not mixed in
    other = tmp_path / "other_library.h5"
    other.write_bytes((SAMPLES / "sample_library.h5").read_bytes())
    with pytest.raises(PipelineError, match="study.json: made with another library"):
        run(_study(tmp_path), out, client="threads", workers=1, library=other)


def test_a_run_the_scene_refuses_is_recorded_and_the_study_goes_on(tmp_path, tiny_scene):
    text = STUDY.replace('"material.friction"', '"time_step.safety"').replace("low = 0.3", "low = 0.6")
    text = text.replace("high = 0.7", "high = 0.9")
    out = tmp_path / "out"
    result = run(_study(tmp_path, text), out, client="threads", workers=1)
    rows = json.loads((out / "results.json").read_text())
    assert [r["status"] for r in rows] == ["failed", "failed"]
    assert all("time_step.safety must lie in (0, 0.5]" in r["error"] for r in rows)
    assert result["analysis"]["failed"] == 2 and result["analysis"]["outputs"]["packing_fraction"] is None


def test_a_morris_study_on_a_local_cluster_of_two_processes_from_the_command(tmp_path, tiny_scene):
    from pipelines.cli import app

    text = STUDY.replace('kind = "lhs"\nsamples = 2', 'kind = "morris"\ntrajectories = 2\nlevels = 4')
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["study", str(_study(tmp_path, text)), "-o", str(out), "--workers", "2", "-q"])
    assert res.exit_code == 0, res.output
    assert "4 runs (4 made now, 0 failed)" in res.output
    rows = json.loads((out / "results.json").read_text())
    analysis = json.loads((out / "analysis.json").read_text())
    assert analysis["trajectories_used"] == 2
    # one input: mu* is the mean |elementary effect| of the two trajectories, each the output change
    # over the grid step (2/3 of the range) divided by that step as a fraction of the range
    y = [r["outputs"]["energy_error"] for r in rows]
    effects = [abs(y[1] - y[0]) / (2 / 3), abs(y[3] - y[2]) / (2 / 3)]
    assert analysis["outputs"]["energy_error"]["mu_star"]["material.friction"] == pytest.approx(sum(effects) / 2)
    assert (out / "morris.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_failed_runs_are_kept_until_asked_and_changed_outputs_are_read_from_the_finished_runs(tmp_path, tiny_scene):
    from pipelines.cli import app

    text = tiny_scene.read_text()
    tiny_scene.write_text(text.replace("sample_library.h5", "missing_library.h5"))
    study = _study(tmp_path)
    out = tmp_path / "out"
    args = ["study", str(study), "-o", str(out), "--scheduler", "threads", "--workers", "1", "-q"]
    assert CliRunner().invoke(app, args).exit_code == 0
    assert all(r["status"] == "failed" for r in json.loads((out / "results.json").read_text()))
    tiny_scene.write_text(text)  # the library is back: failed runs stay failed until asked
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0 and "0 made now, 2 failed" in res.output, res.output
    res = CliRunner().invoke(app, args + ["--retry-failed"])
    assert res.exit_code == 0 and "2 made now, 0 failed" in res.output, res.output
    stamps = {p: p.stat().st_mtime_ns for p in out.glob("runs/*/sim/simulation.json")}
    # a new output, by measure name, with the volume error as its band: read, not run again
    study.write_text(
        STUDY.replace(
            'energy_error = "energy_relative_error"',
            'energy_error = "energy_relative_error"\nphi = { path = "packing_fraction", band = "volume" }',
        )
    )
    result = run(study, out, client="threads", workers=1)
    assert result["ran"] == 0
    assert {p: p.stat().st_mtime_ns for p in out.glob("runs/*/sim/simulation.json")} == stamps
    for r in result["results"]:
        assert r["outputs"]["phi"] == r["outputs"]["packing_fraction"]
        errors = json.loads((out / "runs" / r["run"] / "sim" / "simulation.json").read_text())["expected_error"]
        assert r["bands"]["phi"] == errors["errors"]["volume"]


def test_the_library_is_an_input_chosen_among_files(tmp_path, tiny_scene):
    import shutil

    copy = tmp_path / "copy_library.h5"
    shutil.copy(SAMPLES / "sample_library.h5", copy)
    choice = f"""
[inputs.library]
kind = "epistemic"
distribution = "choice"
values = [{json.dumps(str(SAMPLES / "sample_library.h5"))}, "copy_library.h5"]
"""
    out = tmp_path / "out"
    result = run(_study(tmp_path, STUDY + choice), out, client="threads", workers=1)
    chosen = sorted(r["values"]["library"] for r in result["results"])
    assert chosen == sorted([str(SAMPLES / "sample_library.h5"), str(copy.resolve())])  # one per stratum
    for r in result["results"]:
        simulation = json.loads((out / "runs" / r["run"] / "sim" / "simulation.json").read_text())
        assert simulation["library"] == r["values"]["library"]
    with h5py.File(out / "results.h5") as f:
        assert sorted(s.decode() for s in f["inputs/library"][:]) == chosen
    bad = _study(tmp_path, STUDY + choice.replace("copy_library.h5", "none.h5"))
    with pytest.raises(PipelineError, match=r"inputs.library.values: no such file .*none.h5"):
        load_study(bad)
