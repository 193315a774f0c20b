"""The ``lsdem`` command: a thin layer over the Python API of lsdem, imaging, ml and pipelines.

Every command catches the project's errors (:class:`lsdem.LsdemError` and its subclasses) and
exits with status 1 and a one-line reason; an interrupted command exits with status 130 (a
pipeline rerun with the same arguments resumes from its last finished stage).

Python warnings raised while a command runs are gathered and printed when it ends, each once, as
one line ``warning: <message>`` with a count where it repeated; ``--verbose`` prints them as they
come in full (file, line, source) and turns on the debug log of the project's loggers, ``--quiet``
hides them (:func:`pipelines.console.command_terminal`).
"""

from __future__ import annotations

import functools
import json
import math
import sys
from pathlib import Path
from typing import Annotated

import typer

from lsdem.errors import LsdemError

app = typer.Typer(
    name="lsdem",
    no_args_is_help=True,
    add_completion=True,
    rich_markup_mode="markdown",
    help="Level-set DEM of granular materials from X-ray CT scans: segment a scan, extract "
    "level-set grains, simulate packings of them, and report.",
)
library_app = typer.Typer(
    no_args_is_help=True,
    rich_markup_mode="markdown",
    help="Study a particle library: statistics, comparison, mesh export.",
)
app.add_typer(library_app, name="library")
scene_app = typer.Typer(
    no_args_is_help=True,
    rich_markup_mode="markdown",
    help="Scene files: write a built-in template to edit.",
)
app.add_typer(scene_app, name="scene")


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import PackageNotFoundError, version

        try:
            number = version("lsdem")
        except PackageNotFoundError:  # run from a source tree that is not installed
            from lsdem import __version__ as number
        typer.echo(f"lsdem {number}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
) -> None:
    pass


# Options shared between commands, each defined once (the default stands in each signature).
Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="Print only errors and the final result.")]
Verbose = Annotated[
    bool,
    typer.Option(
        "--verbose",
        "-v",
        help="Also print where the compiled kernels are cached, every warning in full as it comes (file, "
        "line, source) and the debug log of the lsdem, imaging, ml and pipelines loggers.",
    ),
]


def _length(option: str):
    """A parser of a length option: metres, or a number with a unit (pipelines.units)."""

    def parse(text):
        from .units import parse_length

        try:
            return parse_length(text, option, largest_bare=0.01)
        except LsdemError as exc:
            raise typer.BadParameter(str(exc).split(": ", 1)[1]) from None

    return parse


VoxelSize = Annotated[
    float | None,
    typer.Option(
        parser=_length("--voxel-size"),
        metavar="LENGTH",
        help="Voxel size: metres (2e-5) or with a unit (20um, 0.02mm) (default: from the file, else 10 um).",
    ),
]
Crop = Annotated[str | None, typer.Option(help="Region z0:z1,y0:y1,x0:x1 in voxels.")]
Model = Annotated[str | None, typer.Option("--model", help="Classifier model file (default: the shipped model).")]
Classical = Annotated[bool, typer.Option("--classical", help="Use the classical segmentation path (no classifier).")]
Classifier = Annotated[bool, typer.Option("--classifier", help="Use the classifier whatever its confidence.")]
ClassifierBudget = Annotated[
    float, typer.Option(help="Seconds the classifier may take in automatic mode (default: no limit).")
]
Threshold = Annotated[
    str | None, typer.Option(help="Classical threshold: iso50 (default), otsu, multiotsu or a grey value.")
]
Phase = Annotated[
    str | None,
    typer.Option(
        "--phase",
        metavar="K|LO:HI",
        help="The phase holding the grains, for scans of more than two phases (grains in a matrix, a specimen in "
        "its container): K, a multi-Otsu class of --classes classes (0 = darkest; 2 of 3 = the brightest), or "
        "LO:HI, a grey range. Classical path; not with --threshold.",
    ),
]
Classes = Annotated[
    int, typer.Option("--classes", metavar="N", min=2, help="Multi-Otsu classes of --phase and of --mask auto.")
]
MaskOption = Annotated[
    str | None,
    typer.Option(
        "--mask",
        metavar="auto|FILE",
        help="Specimen mask: grains are segmented only inside it. auto: the largest region that is not background, "
        "holes filled, its wall or membrane peeled; FILE: a binary or label volume of the scan's shape (non-zero is "
        "inside).",
    ),
]
MaskMargin = Annotated[
    int | None,
    typer.Option(
        "--mask-margin",
        metavar="N",
        min=0,
        help="Voxels peeled off the mask's rim (default: found for auto, 0 for a file).",
    ),
]
GridSpacing = Annotated[
    float | None,
    typer.Option(
        parser=_length("--grid-spacing"),
        metavar="LENGTH",
        help="Level-set grid spacing: metres or with a unit (40um) (default: chosen).",
    ),
]
Nodes = Annotated[int | None, typer.Option(help="Surface nodes per grain (default: chosen).")]
Chunks = Annotated[int | None, typer.Option("--chunks", min=1, help="Block edge of --chunked, voxels (default 128).")]
Halo = Annotated[
    int | None, typer.Option("--halo", min=1, help="Voxels read around each block by --chunked (default 32).")
]
ChunkScheduler = Annotated[
    str | None,
    typer.Option(
        "--scheduler",
        metavar="local|ADDRESS",
        help="Where --chunked runs: `local` (a cluster of --workers processes on this machine) or the address of "
        "a dask scheduler (tcp://host:8786); default dask's threads.",
    ),
]
Workers = Annotated[
    int | None,
    typer.Option(
        min=1,
        help="Processes for the grain extraction; block-wise (zarr stores, --chunked), the threads or processes of "
        "its stages (default: all cores).",
    ),
]


def _reporter(quiet: bool, verbose: bool):
    from .console import Reporter

    return Reporter(quiet=quiet, verbose=verbose)


def _fail(message: str, code: int = 1):
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


class Terminated(BaseException):
    """SIGTERM arrived (a batch system or container stopping the command); like KeyboardInterrupt
    not an Exception, so that no `except Exception` swallows it."""


#: Seconds between the repeats of a SIGTERM that has not yet ended the command.
TERMINATE_REPEAT = 0.5


def _on_sigterm(signum, frame):
    # an exception raised by a signal handler while Python runs a weakref callback or a __del__ is
    # printed and lost, and the command would run on: a timer raises it again until it arrives,
    # but not into the clean-up of one already on its way (a temporary file being removed)
    import signal

    if signum == signal.SIGALRM and isinstance(sys.exc_info()[1], Terminated):
        return
    signal.signal(signal.SIGALRM, _on_sigterm)
    signal.setitimer(signal.ITIMER_REAL, TERMINATE_REPEAT, TERMINATE_REPEAT)
    raise Terminated()


def _quiet_about_terminated(hook):
    """An unraisable hook that drops a :class:`Terminated` raised into a weakref callback or a
    ``__del__`` (the timer of :func:`_on_sigterm` raises it again), instead of printing its
    traceback, and passes everything else to `hook`."""

    def quiet(unraisable):
        if not isinstance(unraisable.exc_value, Terminated):
            hook(unraisable)

    return quiet


def _stop_terminating() -> None:
    """Cancel the repeats of :func:`_on_sigterm`."""
    import signal

    signal.setitimer(signal.ITIMER_REAL, 0.0)
    signal.signal(signal.SIGALRM, signal.SIG_DFL)


def guarded(func):
    """Turn project errors into a one-line reason and a non-zero exit status, and show the
    warnings raised meanwhile the command's way (:func:`pipelines.console.command_terminal`,
    after the command's ``quiet`` and ``verbose`` options where it has them). SIGTERM ends the
    command as Ctrl-C does: files being written are dropped, finished ones kept, one line said."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        import signal
        import threading

        from .console import command_terminal

        main = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGTERM, _on_sigterm) if main else None
        unraisable = sys.unraisablehook
        if main:
            sys.unraisablehook = _quiet_about_terminated(unraisable)
        try:
            with command_terminal(verbose=bool(kwargs.get("verbose")), quiet=bool(kwargs.get("quiet"))):
                return func(*args, **kwargs)
        except Terminated:
            _stop_terminating()
            _fail(
                "terminated (SIGTERM); outputs written so far are complete; run the same command again to resume", 143
            )
        except LsdemError as exc:
            _fail(" ".join(str(exc).split()))
        except OSError as exc:  # disk full, permissions, a folder that vanished: say which file
            where = f"{exc.filename}: " if exc.filename else ""
            _fail(f"{where}{exc.strerror or exc}; outputs written so far are complete, nothing partial was kept")
        except KeyboardInterrupt:
            _fail("interrupted; run the same command again to resume", 130)
        finally:
            if main:
                sys.unraisablehook = unraisable
                signal.signal(signal.SIGTERM, previous)
                if signal.getsignal(signal.SIGALRM) is _on_sigterm:
                    _stop_terminating()

    return wrapper


def _out(message: str, quiet: bool) -> None:
    typer.echo(message)


def _segmentation_mode(classical: bool, classifier: bool) -> str:
    """The segmentation mode of ``--classical`` / ``--classifier``."""
    if classical and classifier:
        _fail("--classical and --classifier exclude each other")
    return "classical" if classical else "classifier" if classifier else "auto"


def _grain_phase(phase: str | None, threshold: str | None, classifier: bool, mask: str | None, margin: int | None):
    """The parsed ``--phase`` and the mask argument, with the options they exclude refused."""
    from .segmentation import parse_phase

    if phase is not None and threshold is not None:
        _fail("--phase and --threshold exclude each other")
    if phase is not None and classifier:
        _fail("--phase chooses the grey values of the classical path; not with --classifier")
    if margin is not None and mask is None:
        _fail("--mask-margin peels the rim of a mask; give --mask auto or --mask FILE too")
    return parse_phase(phase), (None if mask is None else "auto" if mask == "auto" else Path(mask))


# ------------------------------------------------------------------------------------------ segment
@app.command()
@guarded
def segment(
    scan: Path = typer.Argument(..., help="Scan file or folder of TIFF slices (TIFF, RAW+JSON, HDF5, NPY)."),
    output: Path = typer.Option(..., "--output", "-o", help="Label file: .npy, .tif or .h5 (dataset `labels`)."),
    model: Model = None,
    classical: Classical = False,
    classifier: Classifier = False,
    classifier_budget: ClassifierBudget = math.inf,
    threshold: Threshold = None,
    crop: Crop = None,
    voxel_size: VoxelSize = None,
    probabilities: Annotated[
        Path | None,
        typer.Option(
            "--probabilities",
            metavar="FILE",
            help="Grain probability map of the scan made elsewhere (ilastik HDF5 export `exported_data`, .npy, "
            ".tif), used instead of the classifier and the threshold: grain where it exceeds 0.5.",
        ),
    ] = None,
    channel: Annotated[
        int, typer.Option("--channel", metavar="N", min=0, help="Grain channel of the probability map (default 0).")
    ] = 0,
    phase: Phase = None,
    classes: Classes = 3,
    mask: MaskOption = None,
    mask_margin: MaskMargin = None,
    chunked: Annotated[
        bool,
        typer.Option(
            "--chunked",
            help="Segment block by block (the classical path, on dask) into a zarr label store (-o NAME.zarr), for "
            "scans larger than memory; a scan file is first written to a zarr store beside the output. An "
            "interrupted run resumes where it stopped.",
        ),
    ] = False,
    chunks: Chunks = None,
    halo: Halo = None,
    scheduler: ChunkScheduler = None,
    chunk_workers: Annotated[
        int | None,
        typer.Option("--workers", min=1, help="Threads or processes of --chunked (default one per core)."),
    ] = None,
    quiet: Quiet = False,
    verbose: Verbose = False,
):
    """Segment a scan into grains and write the label volume.

    Examples:

        lsdem segment scan.tif -o labels.h5

        lsdem segment scan.tif -o labels.npy --classical --threshold otsu

        lsdem segment scan.h5 -o labels.tif --model my_model.pt --crop 0:100,0:100,0:100

        lsdem segment scan.tif -o labels.h5 --probabilities scan_Probabilities.h5 --channel 1

        lsdem segment concrete.tif -o labels.h5 --phase 2 --classes 3 --mask auto

        lsdem segment sand_in_cell.tif -o labels.h5 --mask auto --mask-margin 8

        lsdem segment big_scan.tif -o labels.zarr --chunked --chunks 128 --halo 32 --scheduler local --workers 8
    """
    from .scan import parse_crop
    from .segmentation import parse_threshold
    from .stages import segment_scan

    if chunked:
        from .chunked_stages import segment_scan_chunked

        given = [
            name
            for name, value in (
                ("--probabilities", probabilities),
                ("--phase", phase),
                ("--mask", mask),
                ("--mask-margin", mask_margin),
                ("--crop", crop),
            )
            if value
        ]
        if given:
            _fail(f"{given[0]} is not available with --chunked (the block-wise path runs on the whole scan)")
        seg = segment_scan_chunked(
            scan,
            output,
            voxel_size=voxel_size,
            threshold=parse_threshold(threshold),
            chunks=128 if chunks is None else chunks,
            halo=32 if halo is None else halo,
            scheduler=scheduler,
            workers=chunk_workers,
            reporter=_reporter(quiet, verbose),
            mode=_segmentation_mode(classical, classifier),
            model=model,
        )
        _out(f"{seg.n_grains} grains ({seg.path_used}, block-wise) written to {output}", quiet)
        return
    for name, value in (
        ("--chunks", chunks),
        ("--halo", halo),
        ("--scheduler", scheduler),
        ("--workers", chunk_workers),
    ):
        if value is not None:
            _fail(f"{name} is an option of --chunked; give --chunked too")
    mode = _segmentation_mode(classical, classifier)
    grain_phase, mask_arg = _grain_phase(phase, threshold, classifier, mask, mask_margin)
    if probabilities is not None:
        from .segmentation import segment_scan_with_probabilities

        given = [name for name, on in (("--classical", classical), ("--classifier", classifier)) if on]
        given += [
            name
            for name, value in (("--model", model), ("--threshold", threshold), ("--phase", phase))
            if value is not None
        ]
        if given:
            _fail(f"--probabilities and {given[0]} exclude each other")
        seg = segment_scan_with_probabilities(
            scan,
            output,
            probabilities,
            channel=channel,
            voxel_size=voxel_size,
            crop=parse_crop(crop),
            reporter=_reporter(quiet, verbose),
            mask=mask_arg,
            mask_margin=mask_margin,
        )
        _out(f"{seg.n_grains} grains ({seg.path_used}) written to {output}", quiet)
        return
    if channel != 0:
        _fail("--channel chooses a channel of --probabilities; give the map too")
    seg = segment_scan(
        scan,
        output,
        voxel_size=voxel_size,
        crop=parse_crop(crop),
        segmentation=mode,
        model=model,
        classifier_budget=classifier_budget,
        threshold=parse_threshold(threshold),
        reporter=_reporter(quiet, verbose),
        phase=grain_phase,
        classes=classes,
        mask=mask_arg,
        mask_margin=mask_margin,
    )
    _out(f"{seg.n_grains} grains ({seg.path_used}) written to {output}", quiet)


# ------------------------------------------------------------------------------------------ extract
@app.command()
@guarded
def extract(
    scan: Path = typer.Argument(..., help="The scan the labels belong to."),
    labels: Path = typer.Argument(..., help="Label file (.npy, .tif, .h5)."),
    output: Path = typer.Option(..., "--output", "-o", help="Particle-library file (.h5)."),
    voxel_size: VoxelSize = None,
    crop: Crop = None,
    grid_spacing: GridSpacing = None,
    nodes: Nodes = None,
    workers: Workers = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            metavar="local|ADDRESS",
            help="Where the grains of zarr stores are built: `local` or a dask scheduler address (default dask's "
            "threads).",
        ),
    ] = None,
    quiet: Quiet = False,
    verbose: Verbose = False,
):
    """Turn every labelled grain into a level-set shape and write the particle library.

    With --crop, the labels are those of that region of the scan. When the scan and the labels
    are zarr stores (lsdem segment --chunked), the grains are built block-wise from the stores.

    Examples:

        lsdem extract scan.tif labels.h5 -o library.h5

        lsdem extract scan.tif labels.h5 -o library.h5 --nodes 500 --grid-spacing 1e-5

        lsdem extract scan.zarr labels.zarr -o library.h5
    """
    from .chunked_stages import extract_scan_chunked, is_store
    from .scan import parse_crop
    from .stages import extract_scan

    if is_store(scan) or is_store(labels):
        for name, value in (("--voxel-size", voxel_size), ("--crop", crop)):
            if value is not None:
                _fail(f"{name} is not available for zarr stores (a store keeps its own voxel size and extent)")
        lib = extract_scan_chunked(
            scan,
            labels,
            output,
            grid_spacing=grid_spacing,
            n_nodes=nodes,
            scheduler=scheduler,
            workers=workers,
            reporter=_reporter(quiet, verbose),
        )
        _out(f"{len(lib)} shapes written to {output}", quiet)
        return
    if scheduler is not None:
        _fail("--scheduler is for zarr stores (lsdem segment --chunked); the scan and labels here are files")
    lib = extract_scan(
        scan,
        labels,
        output,
        voxel_size=voxel_size,
        crop=parse_crop(crop),
        grid_spacing=grid_spacing,
        n_nodes=nodes,
        workers=workers,
        reporter=_reporter(quiet, verbose),
    )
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
    typer.echo(json.dumps(stats, indent=2, default=float) if as_json else _stats_text(stats))


def _stats_text(stats: dict) -> str:
    sd = stats["size_distribution"]
    lines = [
        f"grains: {stats['count']}",
        f"D10 / D50 / D60: {sd['D10']:.4g} / {sd['D50']:.4g} / {sd['D60']:.4g}  Cu {sd['Cu']:.3g}  Cc {sd['Cc']:.3g}",
        f"shape polydispersity: {stats['shape_polydispersity']:.4f}  size polydispersity: "
        f"{stats['size_polydispersity']:.4f}",
    ]
    for name in ("sphericity", "elongation", "flatness", "convexity", "roundness"):
        d = stats["descriptors"][name]
        lines.append(f"{name:>11}: mean {d['mean']:.4f}  std {d['std']:.4f}  q05-q95 {d['q05']:.3f}-{d['q95']:.3f}")
    lines.append("Zingg: " + ", ".join(f"{k} {v}" for k, v in stats["zingg_counts"].items()))
    return "\n".join(lines)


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
            typer.echo(
                f"{name:>22} {d['area_metric']:12.4g} {d['ks']:7.3f} {d['ks_pvalue']:8.3g} "
                f"{d['mean_a']:11.4g} {d['mean_b']:11.4g}"
            )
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
    library: Path | None = typer.Option(None, help="Library to use instead of the scene's."),
    quiet: Quiet = False,
    verbose: Verbose = False,
):
    """Run a scene on a particle library; writes trajectories, surfaces and series to the run folder.

    Built-in scenes: lsdem scene init KIND writes the template of deposit, replay, oedometer,
    triaxial or simple_shear to edit.

    Examples:

        lsdem simulate data_samples/deposit.toml -o runs/deposit

        lsdem simulate my_scene.toml -o runs/mine --library other_library.h5
    """
    from .simulate import simulate_file

    summary = simulate_file(scene, output, library=library, reporter=_reporter(quiet, verbose))
    _out(
        f"simulated {summary['n_particles']} grains ({summary['kind']}); energy balance error "
        f"{100 * summary['energy_relative_error']:.2f} %; outputs in {output}",
        quiet,
    )


# ------------------------------------------------------------------------------------------ study
@app.command()
@guarded
def study(
    study_file: Path = typer.Argument(..., help="Study file (TOML): scene, design, inputs, outputs."),
    output: Path = typer.Option(..., "--output", "-o", help="Study folder (one run folder per sample)."),
    scheduler: str = typer.Option(
        "local",
        help='"local" (a cluster of --workers processes), "threads" (in this process) or a dask scheduler address.',
    ),
    workers: int = typer.Option(2, min=1, help="Processes of the local cluster."),
    retry_failed: bool = typer.Option(False, "--retry-failed", help="Run again the runs recorded as failed."),
    library: Path | None = typer.Option(None, help="Library of every run instead of the study's or the scene's."),
    quiet: Quiet = False,
    verbose: Verbose = False,
):
    """Run a parameter study of a scene (Morris screening, Latin hypercube with Sobol indices on an
    emulator, or a nested epistemic/aleatory design with p-boxes) and analyse it.

    Every sample is a run folder under OUTPUT/runs; results.json and results.h5 get one row per
    run as runs finish, then analysis.json, report.md and the plots. Run the same command again to
    resume: finished runs are kept (and failed ones too, unless --retry-failed). See docs/studies.md.

    Examples:

        lsdem study pipelines/scenes/study_deposit.toml -o runs/study --library data_samples/sample_library.h5

        lsdem study pipelines/scenes/study_nested.toml -o runs/nested --library my_library.h5 --retry-failed

        lsdem study my_study.toml -o runs/mine --scheduler tcp://10.0.0.5:8786
    """
    from .study import run

    result = run(
        study_file,
        output,
        client=scheduler,
        workers=workers,
        reporter=_reporter(quiet, verbose),
        retry_failed=retry_failed,
        library=library,
    )
    failed = sum(r["status"] != "ok" for r in result["results"])
    _out(
        f"{len(result['results'])} runs ({result['ran']} made now, {failed} failed); report in {output / 'report.md'}",
        quiet,
    )


# ------------------------------------------------------------------------------------------ pipeline
@app.command()
@guarded
def pipeline(
    scan: Path = typer.Argument(..., help="Scan file or folder of TIFF slices."),
    output: Path = typer.Option(..., "--output", "-o", help="Run folder (resumed if it holds an earlier run)."),
    scene: str = typer.Option("deposit", help="deposit, replay, oedometer, triaxial, simple_shear, or a scene file."),
    voxel_size: VoxelSize = None,
    classical: Classical = False,
    classifier: Classifier = False,
    model: Model = None,
    classifier_budget: ClassifierBudget = math.inf,
    threshold: Threshold = None,
    crop: Crop = None,
    truth: Path | None = typer.Option(
        None, help="Ground-truth labels of the scan (or of its --crop region), to score the segmentation."
    ),
    phase: Phase = None,
    classes: Classes = 3,
    mask: MaskOption = None,
    mask_margin: MaskMargin = None,
    grid_spacing: GridSpacing = None,
    nodes: Nodes = None,
    workers: Workers = None,
    chunked: Annotated[
        bool,
        typer.Option(
            "--chunked",
            help="Segment and extract block by block (the classical path, on dask), for scans larger than memory: "
            "the scan is written to a zarr store in the run folder (a zarr store given as the scan is used as it "
            "is), the labels to labels.zarr. Interrupted stages resume by block and by grain.",
        ),
    ] = False,
    chunks: Chunks = None,
    halo: Halo = None,
    scheduler: ChunkScheduler = None,
    restart: bool = typer.Option(False, "--restart", help="Ignore the finished stages of an earlier run."),
    quiet: Quiet = False,
    verbose: Verbose = False,
):
    """Scan to report in one command: segment, extract, simulate, report.

    Every choice the command makes (voxel size, segmentation path, grid spacing, nodes, stiffness,
    time step, run length) is printed with its reason. An interrupted run resumes from its last
    finished stage when the same command is run again.

    Examples:

        lsdem pipeline data_samples/sample_scan.tif -o runs/sample

        lsdem pipeline scan.tif -o runs/replay --scene replay --voxel-size 2e-5

        lsdem pipeline scan.tif -o runs/oedo --scene oedometer --truth truth_labels.h5

        lsdem pipeline scan.tif -o runs/triax --scene triaxial

        lsdem pipeline sand_in_membrane.tif -o runs/cell --mask auto

        lsdem pipeline big_scan.tif -o runs/big --chunked --chunks 128 --halo 32 --scheduler local --workers 8
    """
    from .pipeline import run_pipeline
    from .scan import parse_crop
    from .segmentation import parse_threshold

    mode = _segmentation_mode(classical, classifier)
    grain_phase, mask_arg = _grain_phase(phase, threshold, classifier, mask, mask_margin)
    if not chunked:
        for name, value in (("--chunks", chunks), ("--halo", halo), ("--scheduler", scheduler)):
            if value is not None:
                _fail(f"{name} is an option of --chunked; give --chunked too")
    result = run_pipeline(
        scan,
        output,
        scene=scene,
        voxel_size=voxel_size,
        segmentation=mode,
        model=model,
        classifier_budget=classifier_budget,
        threshold=parse_threshold(threshold),
        crop=parse_crop(crop),
        truth=truth,
        grid_spacing=grid_spacing,
        n_nodes=nodes,
        restart=restart,
        reporter=_reporter(quiet, verbose),
        workers=workers,
        phase=grain_phase,
        classes=classes,
        mask=mask_arg,
        mask_margin=mask_margin,
        chunked=chunked,
        chunks=chunks,
        halo=halo,
        scheduler=scheduler,
    )
    _out(f"report: {result['report']}", quiet)


# ------------------------------------------------------------------------------------------ report
@app.command()
@guarded
def report(
    run: Path = typer.Argument(..., help="Run folder written by `lsdem pipeline` or `lsdem simulate`."),
    quiet: Quiet = False,
    verbose: Verbose = False,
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
    typer.echo(json.dumps(result) if as_json else _bench_text(result))


def _bench_text(result: dict) -> str:
    step = result["step"]
    return "\n".join(
        [
            f"machine: {result['machine']}",
            f"level-set lookups (phi + grad, 1 core): {result['lookups_per_s'] / 1e6:.1f} M points/s",
            f"DEM step ({step['grains']} touching spheres, {step['nodes']} nodes, {step['contacts']} contacts): "
            f"{step['us_per_grain_step']:.1f} us per grain-step",
            f"grain extraction (mask to shape): {result['extract_s_per_grain']:.2f} s per grain",
        ]
    )


# ------------------------------------------------------------------------------------------ advise
@app.command()
@guarded
def advise(
    library: Path = typer.Argument(..., help="Particle-library file (.h5)."),
    grains: int = typer.Option(3, "--grains", "-k", help="Grains of the library to study (drawn at random)."),
    target_error: float = typer.Option(0.2, "--target-error", help="Largest acceptable error (fraction, 0.2 = 20 %)."),
    plot: Path | None = typer.Option(None, "--plot", help="PNG of error against run time."),
    as_json: Path | None = typer.Option(None, "--json", help="Write the measured table as JSON."),
    seed: int = typer.Option(0, help="Seed of the grain sample."),
    quiet: Quiet = False,
):
    """Measure error against run time of candidate resolutions on a sample of a library's grains,
    and suggest the cheapest that meets a target error.

    Candidates: D/h 10 and 20, 100 / 300 / 1000 nodes, dt = t_c/25, t_c/50, t_c/100, each with
    the contact at the deepest node and refined on the smooth surface (contact_refinement 0 and
    4), against the same grains at D/h 30, 2000 nodes, t_c/200, refined (docs/resolution.md).

    Examples:

        lsdem advise library.h5

        lsdem advise library.h5 --grains 5 --target-error 0.1 --plot advice.png
    """
    from lsdem.atomic import check_writable

    from .advise import (
        QUANTITIES,
        REFINED_CAUTION,
        SURROGATE_ADVICE,
        blocking,
        format_table,
        plot_error_vs_time,
        save_table,
        worst_error,
    )
    from .advise import advise as run_advise

    for output in (plot, as_json):
        if output is not None:
            check_writable(output)  # before minutes of measurement, not after them
    rep = _reporter(quiet, False)
    with rep.progress("measuring candidate resolutions"):
        result = run_advise(library, grains=grains, target=target_error, seed=seed)
    typer.echo(
        f"{len(result['grains'])} grains of {library}: {', '.join(result['grains'])}; reference D/h, nodes, "
        f"t_c/dt = {tuple(result['reference'])}, contact_refinement {max(r.refinement for r in result['rows'])}"
    )
    typer.echo("errors (RMS over the grains) and run time per grain-step / per collision time:")
    typer.echo(format_table(result["rows"]))
    best = result["suggestion"]
    if best is None:
        rows = result["rows"]
        blocked = blocking(rows, target_error)
        closest = min(rows, key=lambda r: worst_error(r, QUANTITIES))
        typer.echo(f"no candidate meets the target error {100 * target_error:g} %, because of:")
        for q, (error, row) in blocked.items():
            typer.echo(f"  {q}: at best {100 * error:.2g} % ({_resolution(row)})")
        typer.echo(
            f"the closest candidate, {_resolution(closest)}, "
            f"has a largest error of {100 * worst_error(closest, QUANTITIES):.2g} %: a target of that or more is met; "
            f"below it, grids finer than D/h {max(r.cells for r in rows):g} (the forces and torques are grid-limited) "
            f"or more than {max(r.n_nodes for r in rows)} nodes"
        )
    else:
        typer.echo(
            f"suggested: D/h = {best.cells:g} (grid spacing D/{best.cells:g}), {best.n_nodes} nodes per grain, "
            f"dt = t_c/{best.steps_per_tc:g} (time_step.safety = {1 / best.steps_per_tc:.3g}), sampled contact: "
            f"largest error {100 * worst_error(best, QUANTITIES):.2g} % <= {100 * target_error:g} %, "
            f"{best.us_per_tc:.0f} us per grain per t_c"
        )
    refined = result.get("refined_suggestion")
    if refined is not None and (best is None or refined.us_per_tc < best.us_per_tc):
        typer.echo(
            f"refined contact ([contact] refinement = {refined.refinement} in a scene file, "
            f"options.contact_refinement): {_resolution(refined)} meets the target too, largest error "
            f"{100 * worst_error(refined, QUANTITIES):.2g} %, {refined.us_per_tc:.0f} us per grain per t_c"
            + (f" ({best.us_per_tc / refined.us_per_tc:.1f} x less run time)" if best is not None else "")
            + f"; but {REFINED_CAUTION}"
        )
    _advise_element_tests(result, best)
    typer.echo(SURROGATE_ADVICE)
    if plot is not None:
        plot_error_vs_time(result["rows"], plot, title=f"{library.name}: error against run time", suggestion=best)
        typer.echo(f"plot: {plot}")
    if as_json is not None:
        save_table(result, as_json)
        typer.echo(f"table: {as_json}")


def _resolution(row) -> str:
    """A candidate of ``lsdem advise`` in words."""
    contact = f"contact_refinement {row.refinement}" if row.refinement else "sampled contact"
    return f"D/h {row.cells:g}, {row.n_nodes} nodes, t_c/{row.steps_per_tc:g}, {contact}"


def _advise_element_tests(result: dict, best) -> None:
    """What the library's resolution (and the suggested one) costs a triaxial test's friction
    angles, from the measured model (pipelines.element_accuracy)."""
    import tomllib

    from lsdem.errors import LsdemError

    from .element_accuracy import describe, load_model

    try:
        model = load_model()
    except LsdemError as exc:
        typer.echo(f"no element-test estimate: {exc}")
        return
    own = result["library_resolution"]
    template = tomllib.loads((Path(__file__).parent / "scenes" / "triaxial.toml").read_text())
    loading = {  # the triaxial scene's defaults
        "steps_per_tc": 1.0 / float(template["time_step"]["safety"]),
        "inertial_number": float(template["triaxial"]["inertial_number"]),
    }
    typer.echo(f"this library (median D/h {own['cells']:.3g}, {own['nodes']} nodes) in the element-test scenes:")
    for line in describe({**own, **loading}, model):
        typer.echo("  " + line)
    if best is not None:
        typer.echo("the suggested resolution in the element-test scenes:")
        choice = {"cells": best.cells, "nodes": best.n_nodes, "steps_per_tc": best.steps_per_tc}
        for line in describe({**choice, "inertial_number": loading["inertial_number"]}, model)[2:]:
            typer.echo("  " + line)


# ------------------------------------------------------------------------------------------ check
#: Expected error (fraction) of a contact quantity above which ``lsdem check`` says so.
LARGE_EXPECTED_ERROR = 0.2


@app.command()
@guarded
def check(
    scene: Path = typer.Argument(..., help="Scene file: a pipeline scene (with `kind`) or a plain lsdem scene."),
    library: Path | None = typer.Option(None, help="Library (needed by a plain scene; else replaces the scene's)."),
):
    """Pre-flight checks of a scene without running it: time step against the collision time,
    tunnelling, mass and stiffness ratios; each finding names the field at fault and its fix.
    Exits with status 2 if a finding is an error.

    Examples:

        lsdem check data_samples/deposit.toml

        lsdem check my_scene.toml --library library.h5
    """
    from .simulate import check_scene

    checked = check_scene(scene, library)
    sc, findings = checked["scene"], checked["findings"]
    typer.echo(f"{scene}: {sc.particles.n} particles, {len(sc.materials)} materials, {len(sc.walls)} walls")
    expected = checked["expected"]
    large = {}
    if expected is not None:
        typer.echo("  " + expected.summary())
        large = expected.beyond(LARGE_EXPECTED_ERROR)
        if large:
            worst = ", ".join(f"{q} {100 * e:.2g} %" for q, e in large.items())
            typer.echo(
                f"  large expected errors (over {100 * LARGE_EXPECTED_ERROR:g} %): {worst}: the grains' resolution "
                f"(grid spacing, nodes) or the time step is too coarse for them; `lsdem advise LIBRARY` measures "
                "which resolution meets a target"
            )
    for f in findings:
        typer.echo(f"  {f}")
    if not findings:
        what = "no other findings" if large else "no findings"
        typer.echo(f"  {what}: the time step, speeds, masses and stiffnesses are in range")
    if any(f.severity == "error" for f in findings):
        raise typer.Exit(2)


# ------------------------------------------------------------------------------------------ scene
@scene_app.command("init")
@guarded
def scene_init(
    kind: str = typer.Argument(..., help="Built-in scene: deposit, oedometer, replay, triaxial or simple_shear."),
    output: Path | None = typer.Option(None, "--output", "-o", help="File to write (default: KIND.toml here)."),
    force: bool = typer.Option(False, "--force", help="Overwrite an existing file."),
):
    """Write the template of a built-in scene, with its comments, to edit and run with
    `lsdem simulate` or `lsdem pipeline --scene FILE`.

    Examples:

        lsdem scene init triaxial

        lsdem scene init deposit -o my_deposit.toml
    """
    from lsdem.atomic import atomic_path

    from .scene_spec import template_path

    source = template_path(kind)
    out = output if output is not None else Path(f"{kind}.toml")
    if out.exists() and not force:
        _fail(f"{out} exists; give --force to overwrite it, or another --output")
    with atomic_path(out) as tmp:
        tmp.write_text(source.read_text())
    typer.echo(f"wrote {out}: the {kind} scene; its library path is relative to the file")


def main() -> None:
    """Entry point of ``python -m pipelines``."""
    app(prog_name="lsdem")


if __name__ == "__main__":
    sys.exit(main())
