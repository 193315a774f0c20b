"""Shared fixtures of the pipeline tests: one end-to-end run on the tiny sample, made once."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "data_samples"
TINY_SCAN = SAMPLES / "tiny_scan.tif"
TINY_TRUTH = SAMPLES / "tiny_truth.h5"


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory):
    """The pipeline (classical segmentation, deposit scene) on the tiny sample; returns
    ``(run folder, result)``."""
    from pipelines.console import Reporter
    from pipelines.pipeline import run_pipeline

    out = tmp_path_factory.mktemp("tiny_run")
    result = run_pipeline(
        TINY_SCAN,
        out,
        scene="deposit",
        segmentation="classical",
        truth=TINY_TRUTH,
        reporter=Reporter(quiet=True),
        workers=2,
    )
    return out, result
