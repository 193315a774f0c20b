"""``lsdem advise``: the short resolution study (pipelines.resolution_study) on grains of the
sample library and the advice drawn from it, and ``lsdem check``: pre-flight findings of a scene
file without running it."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from lsdem import LevelSet
from lsdem.shapes.mass import level_set_mass_properties
from pipelines import advise as A
from pipelines import resolution_study as S
from pipelines.cli import app

ROOT = Path(__file__).resolve().parents[2]
LIBRARY = ROOT / "data_samples" / "sample_library.h5"
runner = CliRunner()


@pytest.fixture(scope="module")
def short():
    return A.advise(
        LIBRARY,
        grains=2,
        target=0.3,
        cells=(10, 20),
        nodes=(100, 300),
        steps=(10, 50),
        reference=(30, 1000, 100),
        orientations=3,
    )


def test_structure_of_the_short_study(short):
    rows = short["rows"]
    assert len(rows) == 2 * 2 * 2 * 2 and len(short["grains"]) == 2
    assert {(r.cells, r.n_nodes, r.steps_per_tc, r.refinement) for r in rows} == {
        (c, n, s, k) for c in (10.0, 20.0) for n in (100, 300) for s in (10.0, 50.0) for k in A.REFINEMENTS
    }
    for r in rows:
        assert set(r.errors) == set(S.QUANTITIES)
        assert all(np.isfinite(v) and v >= 0 for v in r.errors.values())
        assert r.us_per_step > 0 and r.us_per_tc == pytest.approx(r.us_per_step * r.steps_per_tc)
        assert r.bytes_per_grain > 0


def test_errors_fall_with_resolution(short):
    by = {(r.cells, r.n_nodes, r.steps_per_tc): r.errors for r in short["rows"] if r.refinement == 0}
    for n in (100, 300):
        for q in ("volume", "distance"):
            assert by[(20.0, n, 10.0)][q] < by[(10.0, n, 10.0)][q], q
    assert by[(20.0, 300, 10.0)]["force_pair"] < by[(20.0, 100, 10.0)]["force_pair"]
    assert by[(20.0, 300, 10.0)]["force_plane"] < by[(20.0, 100, 10.0)]["force_plane"]
    # finer grids cost more memory, more nodes more time per step
    mem = {(r.cells, r.n_nodes): r.bytes_per_grain for r in short["rows"]}
    assert mem[(20.0, 100)] > mem[(10.0, 100)]


def test_the_refined_contact_moves_the_front_of_the_contact_forces(short):
    # both against the same refined reference: the sampled candidates' errors include their node
    # sampling's, which the refined contact removes (docs/resolution.md: 39 -> 7.9 % at D/20, 300
    # nodes); the shape errors do not depend on the contact
    by = {(r.cells, r.n_nodes, r.steps_per_tc, r.refinement): r for r in short["rows"]}
    for n in (100, 300):
        sampled, refined = by[(20.0, n, 50.0, 0)], by[(20.0, n, 50.0, 4)]
        assert refined.errors["force_pair"] < 0.5 * sampled.errors["force_pair"], n
        assert refined.errors["force_plane"] < sampled.errors["force_plane"], n
        for q in ("volume", "inertia", "distance"):
            assert refined.errors[q] == sampled.errors[q]


def test_suggestion_is_the_cheapest_row_meeting_the_target(short):
    target = short["target"]
    refined = short["refined_suggestion"]
    ok = [r for r in short["rows"] if max(r.errors.values()) <= target and r.refinement > 0]
    assert (refined is None) == (not ok)
    if ok:
        assert refined.refinement > 0 and refined.us_per_tc == min(r.us_per_tc for r in ok)
    ok = [r for r in short["rows"] if max(r.errors.values()) <= target and r.refinement == 0]
    best = short["suggestion"]
    if not ok:
        assert best is None
        return
    assert max(best.errors.values()) <= target
    assert best.us_per_tc == min(r.us_per_tc for r in ok)
    assert A.suggest(short["rows"], 1e-9) is None


def test_resampled_grain_keeps_its_volume():
    """A level-set sphere resampled from h = R/10 to R/5 and R/20 (cubic B-spline of the samples)
    keeps the analytic volume within the level-set quadrature error."""
    r = 1e-3
    ls = LevelSet.sphere(r, r / 10)
    exact = 4 / 3 * math.pi * r**3
    for h in (r / 5, r / 20):
        v = level_set_mass_properties(S.resample_level_set(ls, h)).volume
        assert abs(v / exact - 1) < 2e-3, h


def test_pareto_front_by_hand():
    cost = [1.0, 2.0, 3.0, 4.0, 2.5]
    error = [0.5, 0.6, 0.2, 0.1, 0.3]
    assert A.pareto_front(cost, error).tolist() == [0, 4, 2, 3]


def test_cli_advise_prints_the_table_suggests_and_plots(tmp_path):
    png, table = tmp_path / "advice.png", tmp_path / "advice.json"
    res = runner.invoke(
        app,
        [
            "advise",
            str(LIBRARY),
            "--grains",
            "1",
            "--target-error",
            "0.5",
            "--plot",
            str(png),
            "--json",
            str(table),
            "--quiet",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "D/h" in res.output and "us/tc" in res.output
    doc = json.loads(table.read_text())
    assert len(doc["rows"]) == 2 * 3 * 3 * 2
    assert {r["refinement"] for r in doc["rows"]} == {0, 4}
    if doc["suggestion"] is not None:
        assert "suggested: D/h" in res.output
        assert max(doc["suggestion"]["errors"].values()) <= 0.5
    assert png.stat().st_size > 1000 and png.read_bytes()[:4] == b"\x89PNG"


def test_error_plot_leaves_the_matplotlib_backend_alone(tmp_path):
    # a notebook's backend (here svg, as MPLBACKEND would set it) stays selected: the figure is
    # drawn without pyplot, so no backend is forced (matplotlib.use("Agg") would switch to agg)
    code = f"""
import matplotlib
from pipelines.advise import plot_error_vs_time
from pipelines.resolution_study import QUANTITIES, Row

rows = [
    Row("g", cells, nodes, 50.0, {{q: 0.1 / cells for q in QUANTITIES}}, 2.0 * nodes, 1e4)
    for cells in (10.0, 20.0)
    for nodes in (100, 300)
]
plot_error_vs_time(rows, {str(tmp_path / "advice.png")!r}, title="t", suggestion=rows[1])
print(matplotlib.get_backend())
"""
    env = dict(os.environ, MPLBACKEND="svg")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[-1] == "svg"
    assert (tmp_path / "advice.png").read_bytes()[:4] == b"\x89PNG"


def test_cli_advise_names_a_missing_library(tmp_path):
    res = runner.invoke(app, ["advise", str(tmp_path / "none.h5")])
    assert res.exit_code == 1 and "none.h5" in res.output


def test_cli_check_scene_file(tmp_path):
    res = runner.invoke(app, ["check", str(ROOT / "data_samples" / "deposit.toml")])
    assert res.exit_code == 0, res.output
    # the sample grains (D/h 17, 200 nodes): the contact forces' expected error is named
    assert "resolution D/h" in res.output and "large expected errors (over 20 %): force_pair" in res.output
    assert "no other findings" in res.output
    # a plain scene whose fixed step is coarse: the finding names time_step.dt
    scene = tmp_path / "scene.toml"
    scene.write_text("""
gravity = [0.0, 0.0, -9.81]
[time_step]
dt = 1e-3
[[materials]]
name = "m"
kn = 1e5
[[walls]]
type = "plane"
point = [0, 0, 0]
normal = [0, 0, 1]
material = "m"
[[particles]]
shape = 0
position = [0.0, 0.0, 0.001]
material = "m"
""")
    res = runner.invoke(app, ["check", str(scene), "--library", str(LIBRARY)])
    assert "time_step.dt" in res.output and "fix:" in res.output, res.output
    assert res.exit_code == 2  # dt > t_c/2: an error
    res = runner.invoke(app, ["check", str(scene)])
    assert res.exit_code == 1 and "--library" in res.output
