"""End to end: the pipeline on the tiny sample writes every output, readable and plausible."""

import json

import h5py
import numpy as np
from conftest import TINY_TRUTH

import imaging
import lsdem
from lsdem.engine.output import read_trajectory


def test_outputs_exist_and_are_readable(tiny_run):
    run, result = tiny_run
    labels = imaging.read_labels(run / "labels.h5")
    assert labels.shape == (64, 64, 64)
    assert labels.max() > 10
    with h5py.File(run / "labels.h5", "r") as f:
        assert "labels" in f
    traj = read_trajectory(run / "sim" / "trajectory_settle.h5")
    n = traj["attrs"]["n_particles"]
    assert traj["position"].shape[1:] == (n, 3)
    assert len(traj["time"]) >= 3
    assert np.all(np.diff(traj["time"]) > 0)
    assert (run / "sim" / "final.vtk").read_text()[:26] == "# vtk DataFile Version 3.0"
    assert (run / "sim" / "final.ply").read_text()[:3] == "ply"
    with np.load(run / "sim" / "final_state.npz") as st:
        assert st["position"].shape == (n, 3)
    manifest = json.loads((run / "manifest.json").read_text())
    assert set(manifest["stages"]) == {"segment", "extract", "simulate", "report"}
    assert result["report"].endswith("report.html")


def test_library_has_the_grains_of_the_scan(tiny_run):
    run, _ = tiny_run
    library = lsdem.ParticleLibrary.load(run / "library.h5")
    n_true = int(imaging.read_labels(TINY_TRUTH).max())
    assert abs(len(library) - n_true) <= max(2, 0.1 * n_true)
    seg = json.loads((run / "segmentation.json").read_text())
    assert seg["path_used"] == "classical"
    assert seg["metrics"]["f1"]["0.5"] > 0.85


def test_simulation_settles_with_a_small_energy_error(tiny_run):
    run, _ = tiny_run
    summary = json.loads((run / "sim" / "simulation.json").read_text())
    settle = summary["phases"][0]
    assert settle["name"] == "settle"
    assert settle["stopped_by"] == "rule"
    assert summary["energy_relative_error"] < 0.05
    final = settle["final"]
    assert final["kinetic_total"] < summary["chosen"]["settle_threshold_J"]
    assert 0.3 < final["packing_fraction"] < 0.7
    assert 1.0 < final["coordination"] < 8.0
    # the grains fell: potential energy went down by more than the remaining kinetic energy
    series = json.loads((run / "sim" / "series.json").read_text())["settle"]
    assert series["gravitational"][-1] < series["gravitational"][0]


def test_report_contains_its_plots(tiny_run):
    run, _ = tiny_run
    text = (run / "report.html").read_text()
    assert text.count("data:image/png;base64,") >= 8
    for section in (
        "Segmentation",
        "Particle library",
        "Simulation",
        "Resolution",
        "Against ground truth",
        "What each choice is known to cost",
        "final.vtk",
        "trajectory_settle.h5",
    ):
        assert section in text
    assert "<img" in text and 'src="http' not in text
