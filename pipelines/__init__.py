"""pipelines: the ``lsdem`` command, end-to-end pipelines, built-in scenes and reports.

Python entry points (the command line is a thin layer over them)::

    from pipelines import run_pipeline, load_scene_file, simulate, write_report
    result = run_pipeline("scan.tif", "runs/sample")          # scan -> report, resumable
    spec = load_scene_file("pipelines/scenes/deposit.toml", library="library.h5")
    summary = simulate(spec, "runs/deposit")                 # trajectories, surfaces, series
    write_report("runs/deposit")

The stages alone: ``segment_scan`` and ``extract_scan`` (:mod:`pipelines.stages`); the scene
kinds: :mod:`pipelines.scene_kinds`.
"""

from .errors import PipelineError
from .pipeline import run_pipeline
from .report import write_report
from .scene_spec import SceneSpec, load_scene_file, template_path
from .simulate import simulate
from .stages import extract_scan, segment_scan

__all__ = [
    "PipelineError",
    "run_pipeline",
    "write_report",
    "SceneSpec",
    "load_scene_file",
    "template_path",
    "simulate",
    "segment_scan",
    "extract_scan",
]
