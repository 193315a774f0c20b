"""Running a scene file on a particle library and writing everything a user reads afterwards.

Outputs in the output folder:

- ``trajectory_<phase>.h5``: HDF5 trajectory of every phase (``lsdem.engine.output`` layout);
- ``series.json``: per phase and frame, the energy ledger, packing fraction, coordination,
  deepest overlap (and for the oedometer, strain and stress);
- ``simulation.json``: what was run and chosen (kn, dt, t_c, box, caps), why, and how it ended;
- ``final_state.npz``: positions, quaternions, velocities and shape ids at the end;
- ``final.vtk``, ``final.ply``: the grain surfaces at the end, for ParaView;
- ``paraview/<phase>.pvd``: every phase as a ParaView time series (grain surfaces as binary VTU
  files in ``paraview/<phase>/``, :data:`PARAVIEW_FRAMES` frames per phase at most, about 35 kB
  per grain and frame for scanned grains; :func:`lsdem.engine.paraview.export_trajectory` writes
  any other number from the trajectory).

Phases by scene kind (the registry :mod:`pipelines.scene_kinds`; the phases in
:mod:`pipelines.scene_phases`): deposit = settle; replay = relax (overlaps from segmentation,
see ``pipelines/scenes/replay.toml``) then settle; oedometer = settle then compress; custom = run.

The relaxation runs the volumetric normal law (force = stiffness x overlap volume, the exact
gradient of a potential), whatever the scene's law: on irregular grains the linear law on a
patch's deepest node is not the gradient of its elastic energy ``kn d^2 / 2`` (the deepest node
changes, the normal is averaged over both sides), so starting from segmentation overlaps its
contacts dissipate or create energy that no ledger term holds (a balance error of 16 % on the
sample scan, the same at dt = t_c/25 and t_c/115), while the volumetric relaxation balances to
0.3 %.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

import lsdem
from lsdem.atomic import atomic_path
from lsdem.engine.laws import normal_law
from lsdem.engine.output import export_surfaces
from lsdem.engine.paraview import export_trajectory

from . import builders as B
from .errors import PipelineError
from .manifest import Manifest, write_json
from .phases import final_state
from .scene_kinds import scene_kind
from .scene_phases import SceneRun
from .scene_spec import load_scene_file, read_scene_table, spec_from_dict

#: Frames per phase of the ParaView series a run writes (the trajectory keeps every frame).
PARAVIEW_FRAMES = 12
OUTPUTS = ("series.json", "simulation.json", "final_state.npz", "final.vtk", "final.ply")


def _headline_name(phases) -> str:
    names = [p.name for p in phases]
    return "settle" if "settle" in names else names[-1]


def _headline(phases) -> dict:
    """Series of the phase whose energy balance is reported first: the settling phase (whose
    energy scale is the potential energy released), else the last."""
    name = _headline_name(phases)
    return next(p.series for p in phases if p.name == name)


def _load_library(spec):
    try:
        return lsdem.ParticleLibrary.load(spec.library)
    except lsdem.LsdemError as exc:
        raise PipelineError(f"{spec.source}: library: {exc}") from None


#: Said before the first simulation of a command when Numba's cache holds no contact loop.
COMPILING_MESSAGE = "compiling kernels (first run only, cached afterwards)"


def kernel_cache_state() -> tuple[str | None, bool]:
    """Where Numba caches the contact loop on disk, and whether it holds no compiled copy yet.

    The contact loop (:func:`lsdem.engine.contact.contact_kernel`, serial and parallel) is the
    kernel whose first compilation takes about a minute. The cache counts as cold when neither
    variant has an index entry that Numba would load: none written yet, or one written by another
    Numba version or for an older source. The check reads Numba's index files through the
    dispatchers' cache objects (Numba internals); where those cannot be read, the cache counts
    as cold.

    Returns
    -------
    path : str or None
        The cache folder (None where it cannot be told).
    cold : bool
    """
    from lsdem.engine import contact

    try:
        caches = [contact.contact_kernel(parallel)._cache for parallel in (False, True)]
        cold = not any(cache._cache_file._load_index() for cache in caches)
        return str(caches[0].cache_path), cold
    except Exception:  # Numba internals renamed, or an unreadable index: cannot tell
        return None, True


def announce_compilation(reporter) -> bool:
    """Say :data:`COMPILING_MESSAGE` on ``reporter`` if the kernel cache is cold (and where the
    cache is, when verbose); True if it was said. Nothing is checked for a quiet reporter."""
    if reporter.quiet:
        return False
    path, cold = kernel_cache_state()
    reporter.detail(f"  kernel cache: {path or 'unknown'} ({'cold' if cold else 'warm'})")
    if cold:
        reporter.info(COMPILING_MESSAGE)
    return cold


def start(spec, library, out, reporter) -> SceneRun:
    """A :class:`pipelines.scene_phases.SceneRun` of ``spec`` before its first phase: for a
    built-in kind with its :func:`pipelines.builders.setup` made and the stiffness reported."""
    kind = scene_kind(spec.kind)
    run = SceneRun(spec, library, Path(out), reporter)
    if kind.layout is not None:
        run.setup = B.setup(spec, library, kind.layout, kind.stiffness)
        run.box, run.chosen = run.setup.box, run.setup.chosen
        units = normal_law(run.setup.material.normal_law).stiffness_units  # N/m^3 for the volumetric law
        reporter.choice("contact stiffness kn", f"{run.setup.material.kn:.3g} {units}", run.setup.kn_why)
    return run


def simulate(spec, out_dir, reporter=None, library=None) -> dict:
    """Run the scene ``spec`` (:class:`pipelines.scene_spec.SceneSpec`) and write the outputs.

    Parameters
    ----------
    spec : SceneSpec
    out_dir : str or Path
    reporter : Reporter, optional
    library : ParticleLibrary, optional
        Already loaded (default: read ``spec.library``).

    Returns
    -------
    dict
        The content of ``simulation.json``.
    """
    from .console import Reporter

    reporter = reporter or Reporter(quiet=True)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if library is None:
        library = _load_library(spec)
    kind = scene_kind(spec.kind)
    if kind.library is not None:
        specimen = kind.library(spec, library)
        if specimen is not library:  # kept beside the outputs: the report draws the grains from it
            library = specimen
            library.save(out / "specimen_library.h5")
    packed = library.packed
    announce_compilation(reporter)
    wall0 = time.perf_counter()
    run = start(spec, library, out, reporter)
    phases = [phase(run) for phase in scene_kind(spec.kind).phases]
    sim, box = run.sim, run.box
    series = {p.name: p.series for p in phases}
    summary = {"chosen": run.chosen}
    summary.update(
        {
            "kind": spec.kind,
            "scene": spec.to_dict(),
            "n_particles": int(sim.state.n),
            "library": str(spec.library),
            "phases": [p.summary() for p in phases],
            "dt": sim.dt,
            "t_c": sim.t_c,
            "dt_over_tc": sim.dt / sim.t_c,
            "expected_error": dataclasses.asdict(sim.expected_error),
            "box": None if box is None else [list(map(float, box[0])), list(map(float, box[1]))],
            "energy_relative_error": _headline(phases)["relative_error"][-1],
            "energy_balance_error_J": _headline(phases)["balance_error"][-1],
            "energy_phase": _headline_name(phases),
            "wall_s": time.perf_counter() - wall0,
            "outputs": {
                "trajectories": [p.trajectory for p in phases],
                "vtk": "final.vtk",
                "ply": "final.ply",
                "series": "series.json",
                "final_state": "final_state.npz",
                "paraview": {p.name: f"paraview/{p.name}.pvd" for p in phases},
            },
        }
    )
    with reporter.progress("writing surfaces", total=2) as bar:
        export_surfaces(out / "final.vtk", packed, sim.state)
        bar.advance(1)
        export_surfaces(out / "final.ply", packed, sim.state)
        bar.advance(1)
    with reporter.progress("writing ParaView series", total=len(phases)) as bar:
        for p in phases:
            export_trajectory(out / p.trajectory, packed, out / "paraview", name=p.name, max_frames=PARAVIEW_FRAMES)
            bar.advance(1)
    with atomic_path(out / "final_state.npz") as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **final_state(sim))
    write_json(out / "series.json", series)
    write_json(out / "simulation.json", summary)
    return summary


def simulate_file(scene, out_dir, library=None, reporter=None) -> dict:
    """``lsdem simulate``: run a scene file into a run folder and record it in its manifest.

    Parameters
    ----------
    scene : str or Path
        Scene file (:func:`pipelines.scene_spec.load_scene_file`).
    out_dir : str or Path
    library : str or Path, optional
        Library to use instead of the file's.
    reporter : Reporter, optional

    Returns
    -------
    dict
        The content of ``simulation.json``; ``kind`` is the scene's.
    """
    scene, out = Path(scene), Path(out_dir)
    spec = load_scene_file(scene, library=library)
    options = {"scene": str(scene.resolve()), "library": str(spec.library.resolve())}
    with Manifest(out, options, restart=True) as manifest:
        t0 = time.perf_counter()
        summary = simulate(spec, out, reporter)
        manifest.record("simulate", ["simulation.json", "series.json", "final.vtk"], time.perf_counter() - t0)
    return summary


def scene_for_check(path, library=None):
    """The :class:`lsdem.Scene` and packed library a scene file would start with.

    A pipeline scene file (with ``kind``) is built as :func:`simulate` builds it (a built-in kind:
    its layout with the scene's material and gravity, as its settling phase starts; a custom
    one: its ``[scene]`` table); a plain :class:`lsdem.Scene` TOML file needs ``library``.

    Returns
    -------
    scene : lsdem.Scene
    packed : lsdem.PackedLibrary
    """
    path = Path(path)
    data = read_scene_table(path)
    if "kind" not in data:
        if library is None:
            raise PipelineError(f"{path}: a plain scene file needs --library (the particle library it uses)")
        packed = lsdem.ParticleLibrary.load(library).packed
        return lsdem.Scene.from_toml(path, bounding_radius=packed.bounding_radius), packed
    spec = spec_from_dict(data, path, library)
    lib = _load_library(spec)
    kind = scene_kind(spec.kind)
    if kind.library is not None:
        lib = kind.library(spec, lib)
    if kind.layout is None:
        return B.custom_scene(spec, lib.packed), lib.packed
    setup = B.setup(spec, lib, kind.layout, kind.stiffness)
    if kind.check_scene is not None:
        return kind.check_scene(setup), lib.packed
    return setup.scene(), lib.packed


def check_scene(path, library=None) -> dict:
    """``lsdem check``: the pre-flight findings of the scene a file would start with
    (:func:`scene_for_check`, :func:`lsdem.engine.preflight.preflight`).

    Returns
    -------
    dict
        ``scene`` (:class:`lsdem.Scene`), ``packed``, ``findings`` (list of preflight findings),
        ``expected`` (:func:`lsdem.engine.accuracy.expected_errors` at the grains' median
        resolution and the scene's ``t_c/dt``; None for a fixed ``dt``).
    """
    from lsdem.engine.accuracy import expected_errors, library_resolution
    from lsdem.engine.preflight import preflight

    scene, packed = scene_for_check(path, library)
    try:
        findings = preflight(scene, packed)
    except lsdem.SceneError as exc:  # the file, not only the field (an empty scene, say)
        raise PipelineError(f"{path}: {exc}") from None
    expected = None
    if scene.time_step.dt is None:
        cells, nodes = library_resolution(packed, scene.particles.shape_id)
        expected = expected_errors(
            cells, nodes, 1.0 / scene.time_step.safety, refinement=scene.options.contact_refinement
        )
    return {"scene": scene, "packed": packed, "findings": findings, "expected": expected}
