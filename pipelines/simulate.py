"""Running a scene file on a particle library and writing everything a user reads afterwards.

Outputs in the output folder:

- ``trajectory_<phase>.h5``: HDF5 trajectory of every phase (``lsdem.output`` layout);
- ``series.json``: per phase and frame, the energy ledger, packing fraction, coordination,
  deepest overlap (and for the oedometer, strain and stress);
- ``simulation.json``: what was run and chosen (kn, dt, t_c, box, caps), why, and how it ended;
- ``final_state.npz``: positions, quaternions, velocities and shape ids at the end;
- ``final.vtk``, ``final.ply``: the grain surfaces at the end, for ParaView.

Phases by scene kind: deposit = settle; replay = relax (overlaps from segmentation, see
``pipelines/scenes/replay.toml``) then settle; oedometer = settle then compress; custom = run.

The relaxation runs the volumetric normal law (force = stiffness x overlap volume, the exact
gradient of a potential), whatever the scene's law: on irregular grains the linear law on a
patch's deepest node is not the gradient of its elastic energy ``kn d^2 / 2`` (the deepest node
changes, the normal is averaged over both sides), so starting from segmentation overlaps its
contacts dissipate or create energy that no ledger term holds (a balance error of 16 % on the
sample scan, the same at dt = t_c/25 and t_c/115), while the volumetric relaxation balances to
0.3 %.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

import lsdem
from lsdem import Scene, Simulation, Wall
from lsdem.output import export_surfaces

from . import builders as B
from .errors import PipelineError
from .manifest import write_json
from .measures import wall_force
from .phases import final_state, relaxed_rule, run_phase, settled_rule

OUTPUTS = ("series.json", "simulation.json", "final_state.npz", "final.vtk", "final.ply")


def _headline_name(phases) -> str:
    names = [p.name for p in phases]
    return "settle" if "settle" in names else names[-1]


def _headline(phases) -> dict:
    """Series of the phase whose energy balance is reported first: the settling phase (whose
    energy scale is the potential energy released), else the last."""
    name = _headline_name(phases)
    return next(p.series for p in phases if p.name == name)


def _make_sim(scene, packed, spec):
    try:
        return Simulation(scene, packed)
    except lsdem.SceneError as exc:
        raise PipelineError(f"{spec.source}: {exc}") from None


def _settle_caps(spec, drop_height: float, g: float):
    st = spec.sections["settle"]
    fall = math.sqrt(2.0 * max(drop_height, 1e-12) / max(g, 1e-12))
    max_time = 4.0 * fall + 0.02 if st["max_time"] == "auto" else float(st["max_time"])
    interval = max_time / 100.0 if st["frame_interval"] == "auto" else float(st["frame_interval"])
    return max_time, interval, fall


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
        try:
            library = lsdem.ParticleLibrary.load(spec.library)
        except lsdem.LsdemError as exc:
            raise PipelineError(f"{spec.source}: library: {exc}") from None
    packed = library.packed
    wall0 = time.perf_counter()
    if spec.kind == "custom":
        summary, sim, phases, box = _custom(spec, library, out, reporter)
    else:
        summary, sim, phases, box = _builtin(spec, library, out, reporter)
    series = {p.name: p.series for p in phases}
    summary.update({"kind": spec.kind, "scene": spec.to_dict(), "n_particles": int(sim.state.n),
                    "library": str(spec.library), "phases": [p.summary() for p in phases],
                    "dt": sim.dt, "t_c": sim.t_c, "dt_over_tc": sim.dt / sim.t_c,
                    "box": None if box is None else [list(map(float, box[0])), list(map(float, box[1]))],
                    "energy_relative_error": _headline(phases)["relative_error"][-1],
                    "energy_balance_error_J": _headline(phases)["balance_error"][-1],
                    "energy_phase": _headline_name(phases),
                    "wall_s": time.perf_counter() - wall0,
                    "outputs": {"trajectories": [p.trajectory for p in phases], "vtk": "final.vtk",
                                "ply": "final.ply", "series": "series.json", "final_state": "final_state.npz"}})
    with reporter.progress("writing surfaces", total=2) as bar:
        export_surfaces(out / "final.vtk", packed, sim.state)
        bar.advance(1)
        export_surfaces(out / "final.ply", packed, sim.state)
        bar.advance(1)
    from lsdem._atomic import atomic_path
    with atomic_path(out / "final_state.npz") as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **final_state(sim))
    write_json(out / "series.json", series)
    write_json(out / "simulation.json", summary)
    return summary


def _builtin(spec, library, out, reporter):
    mat_table = spec.material
    density = float(mat_table.get("density", 2650.0))
    sc = B.scales(library, density, spec.gravity)
    packed = library.packed
    if spec.kind == "replay":
        layout = B.replay_layout(library, sc)
    else:
        layout = B.deposit_layout(library, spec, sc)
    settle_time, interval, fall = _settle_caps(spec, layout.drop_height, sc.g)
    if mat_table.get("kn", "auto") == "auto":
        kn, kn_why = B.auto_stiffness(sc, layout.layers, math.sqrt(2.0 * sc.g * layout.drop_height))
    else:
        kn, kn_why = float(mat_table["kn"]), "given"
    mat = B.material(spec, kn)
    safety = float(spec.sections["time_step"]["safety"])
    box = (layout.lower, layout.upper)
    chosen = {"kn": {"value": kn, "why": kn_why}, "d50": sc.d50, "layout": layout.notes,
              "settle_max_time": settle_time, "frame_interval": interval}
    reporter.choice("contact stiffness kn", f"{kn:.3g} N/m", kn_why)
    phases = []
    particles = layout.particles
    if spec.kind == "replay":
        rep = spec.sections["replay"]
        relax_kn, relax_why = B.relax_stiffness(kn * float(rep["relax_kn_factor"]), sc)
        chosen["relax_kn"] = {"value": relax_kn, "law": "volumetric", "why": relax_why}
        relax_mat = B.material(spec, relax_kn, friction=0.0, restitution=None, normal_law="volumetric",
                               damping_ratio=float(rep["relax_damping_ratio"]))
        scene = B.box_scene(layout, relax_mat, (0.0, 0.0, 0.0), safety, overlap_tolerance=float(rep["overlap_tolerance"]))
        sim = _make_sim(scene, packed, spec)
        relax_time = 200.0 * sim.t_c if rep["relax_max_time"] == "auto" else float(rep["relax_max_time"])
        chosen["relax_max_time"] = relax_time
        reporter.choice("relaxation", f"up to {relax_time:.3g} s",
                        f"no gravity or friction, damping ratio {rep['relax_damping_ratio']}, until overlaps < "
                        f"{rep['relax_depth']} D50")
        phases.append(run_phase(sim, "relax", out / "trajectory_relax.h5", max_time=relax_time,
                                frame_interval=relax_time / 50.0, stop=relaxed_rule(float(rep["relax_depth"]) * sc.d50),
                                box=box, reporter=reporter))
        particles = B.at_rest(sim)
    scene = B.box_scene(layout, mat, spec.gravity, safety, particles=particles)
    sim = _make_sim(scene, packed, spec)
    st = spec.sections["settle"]
    threshold = float(st["kinetic_ratio"]) * sc.total_mass * sc.g * sc.d50
    chosen["settle_threshold_J"] = threshold
    reporter.choice("settling", f"until kinetic energy < {threshold:.3g} J or {settle_time:.3g} s",
                    f"{st['kinetic_ratio']:g} x sum(m) g D50; cap four free-fall times + 0.02 s"
                    if st["max_time"] == "auto" else "given")
    reporter.choice("time step", f"dt = {sim.dt:.3g} s = t_c / {sim.t_c / sim.dt:.0f}",
                    f"collision time t_c = {sim.t_c:.3g} s (eq. 6), safety {safety}")
    phases.append(run_phase(sim, "settle", out / "trajectory_settle.h5", max_time=settle_time, frame_interval=interval,
                            stop=settled_rule(threshold, min_time=fall if spec.kind != "replay" else 0.0), box=box,
                            max_wall_seconds=float(st["max_wall_seconds"]), reporter=reporter))
    if spec.kind == "oedometer":
        sim, phase = _compress(spec, layout, mat, sim, packed, sc, reporter, out, chosen)
        phases.append(phase)
    return {"chosen": chosen}, sim, phases, box


def _compress(spec, layout, mat, settled, packed, sc, reporter, out, chosen):
    oed = spec.sections["oedometer"]
    top = highest_node(settled) + 0.01 * sc.d50
    floor = float(layout.lower[2])
    height = top - floor
    duration = float(oed["duration"])
    speed = float(oed["strain"]) * height / max(duration, 1e-12)
    upper = layout.upper.copy()
    upper[2] = max(upper[2], top + sc.d50)
    layout = B.Layout(layout.particles, layout.lower, upper, layout.drop_height, layout.layers, layout.notes)
    plate = Wall("plane", B.MATERIAL, point=(0.0, 0.0, top), normal=(0.0, 0.0, -1.0), velocity=(0.0, 0.0, -speed),
                 name="top plate")
    scene = B.box_scene(layout, mat, spec.gravity, float(spec.sections["time_step"]["safety"]),
                        particles=B.at_rest(settled), walls=(plate,))
    sim = _make_sim(scene, packed, spec)
    area = float((layout.upper[0] - layout.lower[0]) * (layout.upper[1] - layout.lower[1]))
    chosen["oedometer"] = {"plate_start": top, "bed_height": height, "plate_speed": speed, "area": area}
    reporter.choice("compression", f"top plate at {speed:.3g} m/s for {duration:.3g} s",
                    f"strain {oed['strain']:g} of the bed height {height:.3g} m")

    def extra(s):
        f = wall_force(s.contacts(), s.walls, 1, s.state.n)
        return {"strain": speed * s.time / height, "stress": float(f[2]) / area}

    frames = max(int(oed["frames"]), 1)
    phase = run_phase(sim, "compress", out / "trajectory_compress.h5", max_time=duration,
                      frame_interval=duration / frames, extra=extra, box=(layout.lower, layout.upper), reporter=reporter)
    return sim, phase


def highest_node(sim) -> float:
    """Largest z of any surface node of any particle of ``sim`` (m)."""
    st, pk = sim.state, sim.packed
    rot = st.rotation_matrices()
    top = -math.inf
    for i in range(st.n):
        s = int(st.shape_id[i])
        nodes = pk.nodes[pk.node_start[s]:pk.node_start[s + 1]]
        top = max(top, float((nodes @ rot[i][2]).max() + st.position[i, 2]))
    return top


def _custom(spec, library, out, reporter):
    packed = library.packed
    table = dict(spec.scene)
    output = table.pop("output", {}) or {}
    try:
        scene = Scene.from_dict(table, bounding_radius=packed.bounding_radius)
    except lsdem.SceneError as exc:
        raise PipelineError(f"{spec.source}: scene: {exc}") from None
    sim = _make_sim(scene, packed, spec)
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
    box = None
    for w in scene.walls:
        if w.kind == "box":
            box = (np.asarray(w.lower, float), np.asarray(w.upper, float))
    phase = run_phase(sim, "run", out / "trajectory_run.h5", max_time=duration, frame_interval=interval, stop=stop,
                      box=box, max_wall_seconds=wall_cap, reporter=reporter)
    return {"chosen": {}}, sim, [phase], box
