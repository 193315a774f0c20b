"""The phases of the scene kinds: relax, settle, compress (built-in kinds) and run (custom).

A phase is a function ``phase(run) -> PhaseResult`` of a :class:`SceneRun`: it builds its
simulation from where the run stands (the layout of the scene, or the grains at rest where the
previous phase left them), says what it chose, runs it frame by frame
(:func:`pipelines.phases.run_phase`) into ``trajectory_<phase>.h5`` and leaves its simulation in
``run.sim`` for the next phase. The kinds list their phases in :mod:`pipelines.scene_kinds`.

Rules: the relaxation and the compression are described in ``pipelines/scenes/replay.toml`` and
``oedometer.toml``, the settling caps and the settled criterion in :mod:`pipelines.builders`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import lsdem
from lsdem import Simulation, Wall
from lsdem.analysis import bed_region, wall_force

from . import builders as B
from .errors import PipelineError
from .phases import PhaseResult, relaxed_rule, run_phase, settled_rule


@dataclass
class SceneRun:
    """A scene being run, phase after phase.

    Attributes
    ----------
    spec : SceneSpec
    library : ParticleLibrary
    out : Path
        Output folder.
    reporter : Reporter
    setup : Setup or None
        Of a built-in kind (:func:`pipelines.builders.setup`); None for a custom scene.
    sim : Simulation or None
        The simulation of the last phase run.
    box : (lower, upper) or None
        The container (m): the packing fraction's and ``simulation.json``'s.
    chosen : dict
        The choices made, for ``simulation.json``.
    """

    spec: object
    library: object
    out: Path
    reporter: object
    setup: B.Setup | None = None
    sim: Simulation | None = None
    box: tuple | None = None
    chosen: dict = field(default_factory=dict)


def make_sim(scene, packed, spec) -> Simulation:
    """``Simulation(scene, packed)``, a scene error naming the scene file."""
    try:
        return Simulation(scene, packed)
    except lsdem.SceneError as exc:
        raise PipelineError(f"{spec.source}: {exc}") from None


def relax(run: SceneRun) -> PhaseResult:
    """Resolve the overlaps of the scanned poses without gravity or friction (volumetric law)."""
    s, spec, reporter = run.setup, run.spec, run.reporter
    rep = spec.sections["replay"]
    relax_kn, relax_why = B.relax_stiffness(
        s.material.kn * float(rep["relax_kn_factor"]), s.scales, s.material.normal_law
    )
    run.chosen["relax_kn"] = {"value": relax_kn, "law": "volumetric", "why": relax_why}
    relax_mat = B.material(
        spec,
        relax_kn,
        friction=0.0,
        restitution=None,
        normal_law="volumetric",
        damping_ratio=float(rep["relax_damping_ratio"]),
    )
    scene = s.scene(material=relax_mat, gravity=(0.0, 0.0, 0.0), overlap_tolerance=float(rep["overlap_tolerance"]))
    # the relaxation's balance is that of the volumetric node sum, a potential; the refined law's
    # is not (lsdem.engine.preflight, "refined_per_node"), so the relaxation is never refined
    scene = replace(scene, options=replace(scene.options, contact_refinement=0))
    sim = make_sim(scene, s.library.packed, spec)
    relax_time = 200.0 * sim.t_c if rep["relax_max_time"] == "auto" else float(rep["relax_max_time"])
    run.chosen["relax_max_time"] = relax_time
    reporter.choice(
        "relaxation",
        f"up to {relax_time:.3g} s",
        f"no gravity or friction, damping ratio {rep['relax_damping_ratio']}, until overlaps < "
        f"{rep['relax_depth']} D50",
    )
    run.sim = sim
    return run_phase(
        sim,
        "relax",
        run.out / "trajectory_relax.h5",
        max_time=relax_time,
        frame_interval=relax_time / 50.0,
        stop=relaxed_rule(float(rep["relax_depth"]) * s.scales.d50),
        box=run.box,
        reporter=reporter,
    )


def settle(run: SceneRun) -> PhaseResult:
    """Settle under gravity until the kinetic energy is below the threshold: from the layout (after
    one free-fall time), or from rest where the previous phase left the grains."""
    s, spec, reporter = run.setup, run.spec, run.reporter
    falling = run.sim is None
    sim = make_sim(s.scene(particles=None if falling else B.at_rest(run.sim)), s.library.packed, spec)
    st = spec.sections["settle"]
    threshold = float(st["kinetic_ratio"]) * s.scales.total_mass * s.scales.g * s.scales.d50
    run.chosen["settle_threshold_J"] = threshold
    reporter.choice(
        "settling",
        f"until kinetic energy < {threshold:.3g} J or {s.settle_time:.3g} s",
        f"{st['kinetic_ratio']:g} x sum(m) g D50; cap four free-fall times + 0.02 s"
        if st["max_time"] == "auto"
        else "given",
    )
    reporter.choice(
        "time step",
        f"dt = {sim.dt:.3g} s = t_c / {sim.t_c / sim.dt:.0f}",
        f"collision time t_c = {sim.t_c:.3g} s (eq. 6), safety {s.safety}",
    )
    run.sim = sim
    return run_phase(
        sim,
        "settle",
        run.out / "trajectory_settle.h5",
        max_time=s.settle_time,
        frame_interval=s.frame_interval,
        stop=settled_rule(threshold, min_time=s.fall_time if falling else 0.0),
        box=run.box,
        max_wall_seconds=float(st["max_wall_seconds"]),
        reporter=reporter,
    )


def compress(run: SceneRun) -> PhaseResult:
    """Oedometric compression of the settled bed by a top plate moving down at constant speed;
    records the strain and the vertical stress on the plate per frame."""
    s, spec, reporter, settled = run.setup, run.spec, run.reporter, run.sim
    oed = spec.sections["oedometer"]
    st = settled.state
    top = float(bed_region(settled.packed, st.position, st.quaternion, st.shape_id)[1][2]) + 0.01 * s.scales.d50
    floor = float(s.layout.lower[2])
    height = top - floor
    duration = float(oed["duration"])
    speed = float(oed["strain"]) * height / max(duration, 1e-12)
    upper = s.layout.upper.copy()
    upper[2] = max(upper[2], top + s.scales.d50)
    layout = B.Layout(s.layout.particles, s.layout.lower, upper, s.layout.drop_height, s.layout.layers, s.layout.notes)
    plate = Wall(
        "plane",
        B.MATERIAL,
        point=(0.0, 0.0, top),
        normal=(0.0, 0.0, -1.0),
        velocity=(0.0, 0.0, -speed),
        name="top plate",
    )
    scene = B.box_scene(
        layout, s.material, spec.gravity, s.safety, particles=B.at_rest(settled), walls=(plate,), options=s.options()
    )
    sim = make_sim(scene, s.library.packed, spec)
    area = float((layout.upper[0] - layout.lower[0]) * (layout.upper[1] - layout.lower[1]))
    run.chosen["oedometer"] = {"plate_start": top, "bed_height": height, "plate_speed": speed, "area": area}
    reporter.choice(
        "compression",
        f"top plate at {speed:.3g} m/s for {duration:.3g} s",
        f"strain {oed['strain']:g} of the bed height {height:.3g} m",
    )

    def extra(sim_now):
        f = wall_force(sim_now.contacts(), sim_now.walls.owner, 1, sim_now.state.n)  # wall 1: the plate
        return {"strain": speed * sim_now.time / height, "stress": float(f[2]) / area}

    frames = max(int(oed["frames"]), 1)
    run.sim = sim
    return run_phase(
        sim,
        "compress",
        run.out / "trajectory_compress.h5",
        max_time=duration,
        frame_interval=duration / frames,
        extra=extra,
        box=(layout.lower, layout.upper),
        reporter=reporter,
    )


def run_custom(run: SceneRun) -> PhaseResult:
    """A custom scene's ``[scene]`` table run for its duration, or settled when the file gives
    ``[settle]`` (its ``max_time`` then caps the run)."""
    spec, library = run.spec, run.library
    packed = library.packed
    output = spec.scene.get("output", {}) or {}
    scene = B.custom_scene(spec, packed)
    sim = make_sim(scene, packed, spec)
    duration = scene.duration
    if "settle" in spec.given:
        st = spec.sections["settle"]
        duration = float(st["max_time"]) if st["max_time"] != "auto" else (duration or 0.1)
        sc = B.scales(library, float(scene.materials[0].density), scene.gravity, sim.state.shape_id)
        stop = settled_rule(float(st["kinetic_ratio"]) * sc.total_mass * max(sc.g, 1e-12) * sc.d50)
        wall_cap = float(st["max_wall_seconds"])
    else:
        stop, wall_cap = None, math.inf
    if not duration > 0:
        raise PipelineError(f"{spec.source}: scene.duration must be positive (or give [settle] max_time)")
    interval = float(output.get("interval", duration / 100.0))
    run.box = B.scene_box(scene)
    run.sim = sim
    return run_phase(
        sim,
        "run",
        run.out / "trajectory_run.h5",
        max_time=duration,
        frame_interval=interval,
        stop=stop,
        box=run.box,
        max_wall_seconds=wall_cap,
        reporter=run.reporter,
    )
