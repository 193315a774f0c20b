"""The replay and oedometer scenes on the tiny sample: phases end by their rules, the
oedometer reaches its strain and its stress grows with it."""

import json

import numpy as np
import pytest
from conftest import TINY_SCAN


def _run(tmp_path_factory, scene):
    from pipelines.console import Reporter
    from pipelines.pipeline import run_pipeline

    out = tmp_path_factory.mktemp(scene)
    run_pipeline(TINY_SCAN, out, scene=scene, segmentation="classical", reporter=Reporter(quiet=True), workers=2)
    sim = json.loads((out / "sim" / "simulation.json").read_text())
    series = json.loads((out / "sim" / "series.json").read_text())
    return sim, series


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    return _run(tmp_path_factory, "replay")


@pytest.fixture(scope="module")
def oedometer(tmp_path_factory):
    return _run(tmp_path_factory, "oedometer")


def test_replay_relaxes_scanned_overlaps_then_settles(replay):
    sim, series = replay
    assert [(p["name"], p["stopped_by"]) for p in sim["phases"]] == [("relax", "rule"), ("settle", "rule")]
    depth = series["relax"]["max_depth"][-1]
    relax_depth = sim["scene"]["sections"]["replay"]["relax_depth"]  # fraction of D50
    assert depth <= relax_depth * sim["chosen"]["d50"] * 1.0001
    # the relaxation runs with the volumetric law, whose forces derive from a potential
    assert abs(series["relax"]["relative_error"][-1]) < 0.02
    assert abs(series["settle"]["relative_error"][-1]) < 0.05


def test_oedometer_reaches_its_strain_with_growing_stress(oedometer):
    sim, series = oedometer
    compress = series["compress"]
    strain, stress = np.asarray(compress["strain"]), np.asarray(compress["stress"])
    target = sim["scene"]["sections"]["oedometer"]["strain"]
    assert strain[-1] == pytest.approx(target, rel=0.02)
    assert np.all(np.diff(strain) > 0)
    quarter = len(stress) // 4
    assert stress[-quarter:].mean() > 2 * stress[:quarter].mean() >= 0
    assert stress[-1] > 0
