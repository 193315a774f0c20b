"""The notebooks of docs/notebooks run from top to bottom and tell the numbers they claim.

Each notebook ends with a cell that prints one JSON line of its key results; the tests execute the
notebook with nbclient on the interpreter running the tests (the ``python3`` kernel resolves to it)
and check those numbers against values computed here independently of the notebook. The notebooks
are committed with their outputs (docs/execute_notebooks.py writes them); the tests check that each
committed file shows what a run of it gives, without running it again.
"""

import json
import math
from pathlib import Path

import nbformat
import numpy as np
import pytest
from nbclient import NotebookClient

import lsdem

NOTEBOOKS = Path(__file__).resolve().parents[2] / "docs" / "notebooks"
SAMPLES = Path(__file__).resolve().parents[2] / "data_samples"


def execute(name: str) -> tuple[dict, nbformat.NotebookNode]:
    """Run a notebook in its folder; the JSON printed by its last code cell, and the notebook."""
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    last = [c for c in nb.cells if c.cell_type == "code"][-1]
    text = "".join(o.get("text", "") for o in last.outputs if o.output_type == "stream")
    return json.loads(text.strip().splitlines()[-1]), nb


def _images(nb) -> int:
    return sum(1 for c in nb.cells if c.cell_type == "code" for o in c.outputs if "image/png" in o.get("data", {}))


def _committed(name: str) -> nbformat.NotebookNode:
    return nbformat.read(NOTEBOOKS / name, as_version=4)


def _assert_committed_like(name: str, executed: nbformat.NotebookNode) -> None:
    """The committed notebook shows an output in every code cell that gives one when run, of the
    same kinds (docs/execute_notebooks.py wrote it)."""
    committed = [c for c in _committed(name).cells if c.cell_type == "code"]
    ran = [c for c in executed.cells if c.cell_type == "code"]
    assert [c.source for c in committed] == [c.source for c in ran]
    for k, (was, now) in enumerate(zip(committed, ran)):
        kinds = sorted({o.output_type for o in now.outputs} | {m for o in now.outputs for m in o.get("data", {})})
        shown = sorted({o.output_type for o in was.outputs} | {m for o in was.outputs for m in o.get("data", {})})
        assert shown == kinds, (
            f"{name}, code cell {k}: committed with {shown}, gives {kinds}: run docs/execute_notebooks.py"
        )


def test_notebooks_are_committed_with_their_outputs():
    """Every code cell shows what it printed or drew, figures as PNG, and no cell failed: the
    notebooks read on the repository's web page as they run (docs/execute_notebooks.py)."""
    paths = sorted(NOTEBOOKS.glob("*.ipynb"))
    assert len(paths) == 3
    for path in paths:
        nb = _committed(path.name)
        nbformat.validate(nb)
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert all(c.execution_count == k + 1 for k, c in enumerate(code)), f"{path.name}: not run top to bottom"
        assert all(c.outputs for c in code), path.name  # every code cell of these notebooks shows something
        assert _images(nb) >= 1, path.name
        for c in code:
            for out in c.outputs:
                assert out.output_type != "error", (path.name, out.get("ename"), out.get("evalue"))
                assert out.get("name") != "stderr", (path.name, out.get("text"))
                assert "Traceback" not in out.get("text", ""), path.name
        assert all("execution" not in c.metadata for c in code), f"{path.name}: timestamps kept"
        assert path.stat().st_size < 1_500_000, path.name


def test_library_tour():
    out, nb = execute("library_tour.ipynb")
    lib = lsdem.ParticleLibrary.load(SAMPLES / "sample_library.h5")
    table = lib.table()
    assert out["count"] == len(lib) == 109
    # D50 by hand: the volume-weighted median of the equivalent diameters (mid-step interpolation)
    d, v = table["equivalent_diameter"], table["volume"]
    order = np.argsort(d)
    passing = (np.cumsum(v[order]) - 0.5 * v[order]) / v.sum()
    assert out["D50"] == pytest.approx(np.interp(0.5, passing, d[order]), rel=1e-12)
    assert out["D50"] == pytest.approx(2.89e-4, rel=0.01)
    assert out["D10"] < out["D50"] < out["D60"]
    assert out["n_elongation_above_0.7"] == int(np.count_nonzero(table["elongation"] > 0.7))
    names = ("sphericity", "elongation", "flatness", "convexity", "roundness")
    cvs = [np.std(table[k]) / np.mean(table[k]) for k in names]
    assert out["shape_polydispersity"] == pytest.approx(math.sqrt(np.mean(np.square(cvs))), rel=1e-9)
    assert sum(out["zingg_counts"].values()) == 109
    assert _images(nb) == 7  # every plot cell displayed its figure
    _assert_committed_like("library_tour.ipynb", nb)


def test_compare_libraries():
    out, nb = execute("compare_libraries.ipynb")
    _assert_committed_like("compare_libraries.ipynb", nb)
    assert out["n_a"] == 109 and out["n_b"] == 40
    # the ellipsoids were built with I/L = 0.75
    assert out["elongation_mean_b"] == pytest.approx(0.75, abs=0.02)
    lib = lsdem.ParticleLibrary.load(SAMPLES / "sample_library.h5")
    el = np.sort(lib.table()["elongation"])
    # area between the sample's CDF and a step at 0.75 (all ellipsoids equal): mean |x - 0.75|
    assert out["area_metric"]["elongation"] == pytest.approx(np.mean(np.abs(el - 0.75)), abs=0.02)
    assert out["ks_pvalue_elongation"] < 1e-3
    assert out["self_area_metric_elongation"] < 0.5 * out["area_metric"]["elongation"]


def test_simulation_analysis():
    out, nb = execute("simulation_analysis.ipynb")
    _assert_committed_like("simulation_analysis.ipynb", nb)
    assert out["n_grains"] == 30 and out["frames"] >= 10
    assert out["kinetic_energy"] < 1e-11  # settled
    assert 0.3 < out["packing_fraction_bed"] < 0.7
    assert 0.3 < out["packing_fraction_inner"] < 0.8
    assert 1.0 < out["coordination"] <= out["coordination_with_walls"]
    assert out["coordination_mechanical"] >= out["coordination"]
    assert out["principal_z"] > 0.8  # contacts line up with gravity
    # Love-Weber against statics: sigma_zz V equals the moment of the weights and wall forces
    assert out["sigma_zz_V"] == pytest.approx(out["weight_moment"], rel=0.02)
    assert 0.2 * out["weight_per_area"] < out["sigma_zz"] < out["weight_per_area"]
    assert out["trajectory_coordination"] == pytest.approx(out["coordination"], abs=0.35)
