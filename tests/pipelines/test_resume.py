"""An interrupted pipeline resumes from its last finished stage."""

import json

import pytest
from conftest import TINY_SCAN

import pipelines.pipeline as P
from pipelines.console import Reporter
from pipelines.errors import PipelineError


class Reached(Exception):
    pass


def test_interrupted_pipeline_resumes_after_its_last_finished_stage(tmp_path, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(P, "simulate_stage", interrupted)
    with pytest.raises(KeyboardInterrupt):
        P.run_pipeline(
            TINY_SCAN, tmp_path, segmentation="classical", n_nodes=60, reporter=Reporter(quiet=True), workers=2
        )
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    assert sorted(manifest["stages"]) == ["extract", "segment"]
    assert not (tmp_path / "sim" / "simulation.json").exists()
    n_shapes = manifest["stages"]["extract"]["info"]["n_shapes"]
    assert n_shapes > 10

    def must_not_run(*args, **kwargs):
        raise AssertionError("a finished stage ran again")

    def reached(spec, out_dir, reporter, library=None):
        assert len(library) == n_shapes
        raise Reached

    monkeypatch.setattr(P, "segment_stage", must_not_run)
    monkeypatch.setattr(P, "extract_stage", must_not_run)
    monkeypatch.setattr(P, "simulate_stage", reached)
    with pytest.raises(Reached):
        P.run_pipeline(TINY_SCAN, tmp_path, segmentation="classical", n_nodes=60, reporter=Reporter(quiet=True))

    # other options in the same folder are refused, naming the option
    with pytest.raises(PipelineError, match="n_nodes"):
        P.run_pipeline(TINY_SCAN, tmp_path, segmentation="classical", n_nodes=80, reporter=Reporter(quiet=True))
