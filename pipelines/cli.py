"""The ``lsdem`` command: a thin layer over the Python API of lsdem, imaging, ml and pipelines.

Every command catches the project's errors (:class:`lsdem.LsdemError` and its subclasses) and
exits with status 1 and a one-line reason; an interrupted command exits with status 130 (a
pipeline rerun with the same arguments resumes from its last finished stage).
"""

from __future__ import annotations

import functools
import json
import sys
import warnings
from pathlib import Path
from typing import Optional

import typer

from lsdem.errors import LsdemError

# an old system TBB only makes numba use its OpenMP or workqueue threading layer instead
warnings.filterwarnings("ignore", message="The TBB threading layer requires TBB version")

app = typer.Typer(name="lsdem", no_args_is_help=True, add_completion=False, rich_markup_mode="markdown",
                  help="Level-set DEM of granular materials from X-ray CT scans: segment a scan, extract "
                       "level-set grains, simulate packings of them, and report.")
library_app = typer.Typer(no_args_is_help=True, rich_markup_mode="markdown",
                          help="Study a particle library: statistics, comparison, mesh export.")
app.add_typer(library_app, name="library")

QUIET = typer.Option(False, "--quiet", "-q", help="Print only errors and the final result.")
VERBOSE = typer.Option(False, "--verbose", "-v", help="Print every choice and stage in detail.")


def _reporter(quiet: bool, verbose: bool):
    from .console import Reporter
    return Reporter(quiet=quiet, verbose=verbose)


def _fail(message: str, code: int = 1):
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def guarded(func):
    """Turn project errors into a one-line reason and a non-zero exit status."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except LsdemError as exc:
            _fail(" ".join(str(exc).split()))
        except OSError as exc:  # disk full, permissions, a folder that vanished: say which file
            where = f"{exc.filename}: " if exc.filename else ""
            _fail(f"{where}{exc.strerror or exc}; outputs written so far are complete, nothing partial was kept")
        except KeyboardInterrupt:
            _fail("interrupted; run the same command again to resume", 130)

    return wrapper


def _out(message: str, quiet: bool) -> None:
    typer.echo(message)


# ------------------------------------------------------------------------------------------ segment
@app.command()
@guarded
def segment(
    scan: Path = typer.Argument(..., help="Scan file or folder of TIFF slices (TIFF, RAW+JSON, HDF5, NPY)."),
    output: Path = typer.Option(..., "--output", "-o", help="Label file: .npy, .tif or .h5 (dataset `labels`)."),
    model: Optional[str] = typer.Option(None, "--model", help="Classifier model file (default: the shipped model)."),
    classical: bool = typer.Option(False, "--classical", help="Use the classical path (no classifier)."),
    classifier: bool = typer.Option(False, "--classifier", help="Use the classifier whatever its confidence."),
    classifier_budget: float = typer.Option(30.0, help="Seconds the classifier may take in automatic mode."),
    threshold: Optional[str] = typer.Option(None, help="Classical threshold: iso50 (default), otsu, multiotsu or a grey value."),
    crop: Optional[str] = typer.Option(None, help="Region z0:z1,y0:y1,x0:x1 in voxels."),
    voxel_size: Optional[float] = typer.Option(None, help="Voxel size in metres (default: from the file)."),
    quiet: bool = QUIET, verbose: bool = VERBOSE,
):
    """Segment a scan into grains and write the label volume.

    Examples:

        lsdem segment scan.tif -o labels.h5

        lsdem segment scan.tif -o labels.npy --classical --threshold otsu

        lsdem segment scan.h5 -o labels.tif --model my_model.pt --crop 0:100,0:100,0:100
    """
    import imaging

    from .scan import load_scan, parse_crop
    from .segmentation import choose_segmentation, parse_threshold, run_segmentation
    rep = _reporter(quiet, verbose)
    if classical and classifier:
        _fail("--classical and --classifier exclude each other")
    mode = "classical" if classical else "classifier" if classifier else "auto"
    volume, note = load_scan(scan, voxel_size, parse_crop(crop))
    rep.choice("voxel size", f"{float(volume.spacing.min()) * 1e6:g} um", note)
    with rep.progress("choosing the segmentation path"):
        choice = choose_segmentation(volume, mode, model, classifier_budget)
    rep.choice("segmentation", "classifier" if choice.classifier is not None else "classical", choice.reason)
    with rep.progress("segmenting"):
        seg = run_segmentation(volume, choice, parse_threshold(threshold))
    imaging.write_labels(output, seg.labels, spacing=volume.spacing)
    _out(f"{seg.n_grains} grains ({seg.path_used}) written to {output}", quiet)


# ------------------------------------------------------------------------------------------ extract
@app.command()
@guarded
def extract(
    scan: Path = typer.Argument(..., help="The scan the labels belong to."),
    labels: Path = typer.Argument(..., help="Label file (.npy, .tif, .h5)."),
    output: Path = typer.Option(..., "--output", "-o", help="Particle-library file (.h5)."),
    voxel_size: Optional[float] = typer.Option(None, help="Voxel size in metres (default: from the file)."),
    crop: Optional[str] = typer.Option(None, help="Region z0:z1,y0:y1,x0:x1 the labels were made on."),
    grid_spacing: Optional[float] = typer.Option(None, help="Level-set grid spacing in metres (default: chosen)."),
    nodes: Optional[int] = typer.Option(None, help="Surface nodes per grain (default: chosen)."),
    workers: Optional[int] = typer.Option(None, help="Processes (default: all cores)."),
    quiet: bool = QUIET, verbose: bool = VERBOSE,
):
    """Turn every labelled grain into a level-set shape and write the particle library.

    Examples:

        lsdem extract scan.tif labels.h5 -o library.h5

        lsdem extract scan.tif labels.h5 -o library.h5 --nodes 500 --grid-spacing 1e-5
    """
    import imaging
    from imaging.extract import extract_library

    from .resolution import choose_resolution
    from .scan import load_scan, parse_crop
    rep = _reporter(quiet, verbose)
    volume, note = load_scan(scan, voxel_size, parse_crop(crop))
    lab = imaging.read_labels(labels)
    if lab.shape != volume.shape:
        _fail(f"{labels}: labels of shape {lab.shape} do not match the scan {scan} of shape {volume.shape}")
    res = choose_resolution(lab, float(volume.spacing.min()), grid_spacing, nodes)
    rep.choice("voxel size", f"{float(volume.spacing.min()) * 1e6:g} um", note)
    rep.choice("grid spacing", f"{res.grid_spacing * 1e6:.3g} um", res.reasons["grid_spacing"])
    rep.choice("surface nodes", f"{res.n_nodes} per grain", res.reasons["n_nodes"])
    lib = extract_library(volume, lab, grid_spacing=res.grid_spacing, n_nodes=res.n_nodes, workers=workers,
                          progress=not rep.quiet)
    lib.save(output)
    _out(f"{len(lib)} shapes written to {output}", quiet)


# ------------------------------------------------------------------------------------------ library
def _load_library(path: Path):
    import lsdem
    return lsdem.ParticleLibrary.load(path)


@library_app.command("stats")
@guarded
def library_stats(
    library: Path = typer.Argument(..., help="Particle-library file."),
    as_json: bool = typer.Option(False, "--json", help="Print the full statistics as JSON."),
):
    """Size distribution, descriptor statistics and shape polydispersity of a library.

    Examples:

        lsdem library stats library.h5

        lsdem library stats library.h5 --json > stats.json
    """
    stats = _load_library(library).stats()
    if as_json:
        typer.echo(json.dumps(stats, indent=2, default=float))
        return
    sd = stats["size_distribution"]
    typer.echo(f"grains: {stats['count']}")
    typer.echo(f"D10 / D50 / D60: {sd['D10']:.4g} / {sd['D50']:.4g} / {sd['D60']:.4g}  Cu {sd['Cu']:.3g}  Cc {sd['Cc']:.3g}")
    typer.echo(f"shape polydispersity: {stats['shape_polydispersity']:.4f}  size polydispersity: "
               f"{stats['size_polydispersity']:.4f}")
    for name in ("sphericity", "elongation", "flatness", "convexity", "roundness"):
        d = stats["descriptors"][name]
        typer.echo(f"{name:>11}: mean {d['mean']:.4f}  std {d['std']:.4f}  q05-q95 {d['q05']:.3f}-{d['q95']:.3f}")
    typer.echo("Zingg: " + ", ".join(f"{k} {v}" for k, v in stats["zingg_counts"].items()))


@library_app.command("compare")
@guarded
def library_compare(
    first: Path = typer.Argument(..., help="First library."),
    second: Path = typer.Argument(..., help="Second library."),
    as_json: bool = typer.Option(False, "--json", help="Print the full comparison as JSON."),
):
    """Compare the descriptor distributions of two libraries (area metric, KS distance).

    Examples:

        lsdem library compare scanned.h5 other.h5
    """
    import lsdem
    result = lsdem.compare_libraries(_load_library(first), _load_library(second))
    if as_json:
        typer.echo(json.dumps(result, indent=2, default=float))
        return
    typer.echo(f"{'descriptor':>22} {'area metric':>12} {'KS':>7} {'p':>8} {'mean A':>11} {'mean B':>11}")
    for name, d in result.items():
        if "ks" in d:
            typer.echo(f"{name:>22} {d['area_metric']:12.4g} {d['ks']:7.3f} {d['ks_pvalue']:8.3g} "
                       f"{d['mean_a']:11.4g} {d['mean_b']:11.4g}")
    typer.echo(f"{'size (by mass)':>22} {result['size_by_mass']['area_metric']:12.4g}")


@library_app.command("export")
@guarded
def library_export(
    library: Path = typer.Argument(..., help="Particle-library file."),
    output: Path = typer.Option(..., "--output", "-o", help="Folder for the meshes."),
    file_format: str = typer.Option("stl", "--format", help="stl, ply or obj."),
    frame: str = typer.Option("body", help="body (principal frame) or source (at the scan pose)."),
):
    """Write every shape's surface as a mesh file.

    Examples:

        lsdem library export library.h5 -o meshes/

        lsdem library export library.h5 -o meshes/ --format ply --frame source
    """
    if file_format not in ("stl", "ply", "obj"):
        _fail(f"--format must be stl, ply or obj; got {file_format!r}")
    paths = _load_library(library).export_meshes(output, frame=frame, file_type=file_format)
    typer.echo(f"{len(paths)} meshes written to {output}")


# ------------------------------------------------------------------------------------------ simulate
@app.command()
@guarded
def simulate(
    scene: Path = typer.Argument(..., help="Scene file (TOML): kind, library, material, phases."),
    output: Path = typer.Option(..., "--output", "-o", help="Run folder."),
    library: Optional[Path] = typer.Option(None, help="Library to use instead of the scene's."),
    quiet: bool = QUIET, verbose: bool = VERBOSE,
):
    """Run a scene on a particle library; writes trajectories, surfaces and series to the run folder.

    Built-in scene templates (copy one and edit it) are in pipelines/scenes/: deposit.toml,
    replay.toml, oedometer.toml.

    Examples:

        lsdem simulate data_samples/deposit.toml -o runs/deposit

        lsdem simulate my_scene.toml -o runs/mine --library other_library.h5
    """
    import time

    from .manifest import Manifest
    from .scene_spec import load_scene_file
    from .simulate import simulate as run_scene
    rep = _reporter(quiet, verbose)
    spec = load_scene_file(scene, library=library)
    manifest = Manifest(output, {"scene": str(scene.resolve()), "library": str(spec.library.resolve())}, restart=True)
    t0 = time.perf_counter()
    summary = run_scene(spec, output, rep)
    manifest.record("simulate", ["simulation.json", "series.json", "final.vtk"], time.perf_counter() - t0)
    _out(f"simulated {summary['n_particles']} grains ({spec.kind}); energy balance error "
         f"{100 * summary['energy_relative_error']:.2f} %; outputs in {output}", quiet)


# ------------------------------------------------------------------------------------------ pipeline
@app.command()
@guarded
def pipeline(
    scan: Path = typer.Argument(..., help="Scan file or folder of TIFF slices."),
    output: Path = typer.Option(..., "--output", "-o", help="Run folder (resumed if it holds an earlier run)."),
    scene: str = typer.Option("deposit", help="deposit, replay, oedometer, or a scene file."),
    voxel_size: Optional[float] = typer.Option(None, help="Voxel size in metres (default: from the file, else 10 um)."),
    classical: bool = typer.Option(False, "--classical", help="Use the classical segmentation path."),
    classifier: bool = typer.Option(False, "--classifier", help="Use the classifier whatever its confidence."),
    model: Optional[str] = typer.Option(None, "--model", help="Classifier model file (default: the shipped model)."),
    classifier_budget: float = typer.Option(30.0, help="Seconds the classifier may take in automatic mode."),
    threshold: Optional[str] = typer.Option(None, help="Classical threshold: iso50, otsu, multiotsu or a grey value."),
    crop: Optional[str] = typer.Option(None, help="Region z0:z1,y0:y1,x0:x1 in voxels."),
    truth: Optional[Path] = typer.Option(None, help="Ground-truth labels, to score the segmentation."),
    grid_spacing: Optional[float] = typer.Option(None, help="Level-set grid spacing in metres (default: chosen)."),
    nodes: Optional[int] = typer.Option(None, help="Surface nodes per grain (default: chosen)."),
    workers: Optional[int] = typer.Option(None, help="Processes for the grain extraction (default: all cores)."),
    restart: bool = typer.Option(False, "--restart", help="Ignore the finished stages of an earlier run."),
    quiet: bool = QUIET, verbose: bool = VERBOSE,
):
    """Scan to report in one command: segment, extract, simulate, report.

    Every choice the command makes (voxel size, segmentation path, grid spacing, nodes, stiffness,
    time step, run length) is printed with its reason. An interrupted run resumes from its last
    finished stage when the same command is run again.

    Examples:

        lsdem pipeline data_samples/sample_scan.tif -o runs/sample

        lsdem pipeline scan.tif -o runs/replay --scene replay --voxel-size 2e-5

        lsdem pipeline scan.tif -o runs/oedo --scene oedometer --truth truth_labels.h5
    """
    from .pipeline import run_pipeline
    from .scan import parse_crop
    from .segmentation import parse_threshold
    if classical and classifier:
        _fail("--classical and --classifier exclude each other")
    mode = "classical" if classical else "classifier" if classifier else "auto"
    result = run_pipeline(scan, output, scene=scene, voxel_size=voxel_size, segmentation=mode, model=model,
                          classifier_budget=classifier_budget, threshold=parse_threshold(threshold),
                          crop=parse_crop(crop), truth=truth, grid_spacing=grid_spacing, n_nodes=nodes,
                          restart=restart, reporter=_reporter(quiet, verbose), workers=workers)
    _out(f"report: {result['report']}", quiet)


# ------------------------------------------------------------------------------------------ report
@app.command()
@guarded
def report(
    run: Path = typer.Argument(..., help="Run folder written by `lsdem pipeline` or `lsdem simulate`."),
    quiet: bool = QUIET, verbose: bool = VERBOSE,
):
    """Write (or rewrite) the HTML report of a run folder.

    Examples:

        lsdem report runs/sample
    """
    from .report import write_report
    rep = _reporter(quiet, verbose)
    with rep.progress("writing the report"):
        path = write_report(run)
    _out(f"report: {path}", quiet)


# ------------------------------------------------------------------------------------------ bench
@app.command()
@guarded
def bench(
    quick: bool = typer.Option(False, "--quick", help="Smaller problems (a few seconds)."),
    as_json: bool = typer.Option(False, "--json", help="Print the figures as one JSON line."),
):
    """Measure the core speeds on this machine: level-set lookups per second, microseconds per
    grain-step of a dense packing, seconds per extracted grain (one thread each).

    Examples:

        lsdem bench --quick
        lsdem bench --json > bench.json
    """
    from .bench import run_bench

    result = run_bench(quick=quick)
    if as_json:
        typer.echo(json.dumps(result))
        return
    step = result["step"]
    typer.echo(f"machine: {result['machine']}")
    typer.echo(f"level-set lookups (phi + grad, 1 core): {result['lookups_per_s'] / 1e6:.1f} M points/s")
    typer.echo(f"DEM step ({step['grains']} touching spheres, {step['nodes']} nodes, {step['contacts']} contacts): "
               f"{step['us_per_grain_step']:.1f} us per grain-step")
    typer.echo(f"grain extraction (mask to shape): {result['extract_s_per_grain']:.2f} s per grain")


# ------------------------------------------------------------------------------------------ advise
@app.command()
@guarded
def advise(
    library: Path = typer.Argument(..., help="Particle-library file (.h5)."),
    grains: int = typer.Option(3, "--grains", "-k", help="Grains of the library to study (drawn at random)."),
    target_error: float = typer.Option(0.05, "--target-error", help="Largest acceptable error (fraction, 0.05 = 5 %)."),
    plot: Optional[Path] = typer.Option(None, "--plot", help="PNG of error against run time."),
    as_json: Optional[Path] = typer.Option(None, "--json", help="Write the measured table as JSON."),
    seed: int = typer.Option(0, help="Seed of the grain sample."),
    quiet: bool = QUIET,
):
    """Measure error against run time of candidate resolutions on a sample of a library's grains,
    and suggest the cheapest that meets a target error.

    Candidates: D/h 10 and 20, 100 / 300 / 1000 nodes, dt = t_c/25, t_c/50, t_c/100, against the
    same grains at D/h 30, 2000 nodes, t_c/200 (docs/resolution.md).

    Examples:

        lsdem advise library.h5

        lsdem advise library.h5 --grains 5 --target-error 0.1 --plot advice.png
    """
    from lsdem._atomic import atomic_path

    from .advise import QUANTITIES, advise as run_advise, format_table, plot_error_vs_time, worst_error
    rep = _reporter(quiet, False)
    with rep.progress("measuring candidate resolutions"):
        result = run_advise(library, grains=grains, target=target_error, seed=seed)
    typer.echo(f"{len(result['grains'])} grains of {library}: {', '.join(result['grains'])}; reference D/h, nodes, "
               f"t_c/dt = {tuple(result['reference'])}")
    typer.echo("errors (RMS over the grains) and run time per grain-step / per collision time:")
    typer.echo(format_table(result["rows"]))
    best = result["suggestion"]
    if best is None:
        typer.echo(f"no candidate meets the target error {100 * target_error:g} %: refine beyond D/h "
                   f"{max(r.cells for r in result['rows']):g} and {max(r.n_nodes for r in result['rows'])} nodes")
    else:
        typer.echo(f"suggested: D/h = {best.cells:g} (grid spacing D/{best.cells:g}), {best.n_nodes} nodes per grain, "
                   f"dt = t_c/{best.steps_per_tc:g} (time_step.safety = {1 / best.steps_per_tc:.3g}): largest error "
                   f"{100 * worst_error(best, QUANTITIES):.2g} % <= {100 * target_error:g} %, "
                   f"{best.us_per_tc:.0f} us per grain per t_c")
    if plot is not None:
        plot_error_vs_time(result["rows"], plot, title=f"{library.name}: error against run time", suggestion=best)
        typer.echo(f"plot: {plot}")
    if as_json is not None:
        doc = {k: v for k, v in result.items() if k not in ("rows", "suggestion")}
        doc["rows"] = [r.as_dict() for r in result["rows"]]
        doc["suggestion"] = best.as_dict() if best is not None else None
        with atomic_path(as_json) as tmp:
            tmp.write_text(json.dumps(doc, indent=1, default=float))
        typer.echo(f"table: {as_json}")


# ------------------------------------------------------------------------------------------ check
@app.command()
@guarded
def check(
    scene: Path = typer.Argument(..., help="Scene file: a pipeline scene (with `kind`) or a plain lsdem scene."),
    library: Optional[Path] = typer.Option(None, help="Library (needed by a plain scene; else replaces the scene's)."),
):
    """Pre-flight checks of a scene without running it: time step against the collision time,
    tunnelling, mass and stiffness ratios; each finding names the field at fault and its fix.
    Exits with status 2 if a finding is an error.

    Examples:

        lsdem check data_samples/deposit.toml

        lsdem check my_scene.toml --library library.h5
    """
    from lsdem.accuracy import expected_errors, library_resolution
    from lsdem.preflight import preflight

    from .advise import scene_for_check
    sc, packed = scene_for_check(scene, library)
    findings = preflight(sc, packed)
    cells, nodes = library_resolution(packed, sc.particles.shape_id)
    typer.echo(f"{scene}: {sc.particles.n} particles, {len(sc.materials)} materials, {len(sc.walls)} walls")
    ts = sc.time_step
    if ts.dt is None:
        typer.echo("  " + expected_errors(cells, nodes, 1.0 / ts.safety).summary())
    for f in findings:
        typer.echo(f"  {f}")
    if not findings:
        typer.echo("  no findings: the time step, speeds, masses and stiffnesses are in range")
    if any(f.severity == "error" for f in findings):
        raise typer.Exit(2)


def main() -> None:
    """Entry point of ``python -m pipelines``."""
    app(prog_name="lsdem")


if __name__ == "__main__":
    sys.exit(main())
