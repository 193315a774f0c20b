"""Engine speed on dense settling packings: cost per grain-step, scaling, threads, optional parts.

Usage::

    python benchmarks/bench_engine.py                      # every section, N = 1000
    python benchmarks/bench_engine.py --sections target    # one section
    python benchmarks/bench_engine.py --sizes 250 1000 4000 --sections scaling
    python benchmarks/bench_engine.py --export-yade packing.npz   # sphere packing for bench_yade.py

Scene (the engine's speed target): ``N`` grains of volume-equivalent diameter 1 m, 1000 surface
nodes each, level-set grid spacing 1/20 of the grain size, placed at random without overlap
(bounding spheres) in a box of walls at 30% bounding-sphere volume fraction, settling under
gravity. Linear law, kn = 3e8 N/m (impact overlaps below 3% of d, static ones 0.1%), restitution 0.3, friction 0.5, density 2650 kg/m^3,
``dt = 0.05 t_c``. The box is 10 bounding diameters wide for N = 1000, its floor area grows with
N and its height is fixed, so every N settles in the same time and to the same depth.

The packing settles for ``--settle`` seconds (about the free-fall time from the top plus a few
collision times: the bed is then dense, about 5 contacts per grain) and is cached in
``benchmarks/out/cache`` (state and neighbour list are rebuilt from it; the springs restart from
zero, which does not change the cost per step). Steps are then timed on one thread and on all.

Grains: ``sphere`` (level-set spheres), ``ct`` (8 superellipsoids, semi-axes up to 2:1,
exponents drawn in [0.6, 1.4], i.e. from boxy to pointy, the irregular shapes of a CT library)
and ``sample`` (8 scanned grains of ``data_samples/sample_library.h5``, scaled and resampled to
the same size, grid and node count).

Sections (markdown tables on stdout):

- ``target``: microseconds per grain-step, one thread (target <= 12), and on all threads;
- ``scaling``: cost per step from N = 250 to 4000 and its log-log slope (1 = linear);
- ``optional``: the cost of friction, rolling resistance and walls when unused: the frictionless
  scene (blocks skipped by flag) against the same scene with the friction or rolling block run
  with zero coefficients, and against the same grains without walls;
- ``memory``: bytes of a shape template (grid, nodes), of a grain's state and of a candidate
  pair's buffers and cluster bounds;
- ``profile``: where a step's time goes (integration, neighbour test and rebuild, kinematics,
  contact loop split into culled and touching pairs, reduction, ledger, checks).
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import os
import subprocess
import time
from pathlib import Path

import numba
import numpy as np
from _machine import machine

from lsdem import LevelSet, ParticleLibrary, Shape, pack
from lsdem.engine import contact as C
from lsdem.engine.scene import EngineOptions, Material, Particles, Scene, TimeStep, place_random
from lsdem.engine.simulation import Simulation
from lsdem.engine.walls import Wall
from lsdem.errors import SceneError

HERE = Path(__file__).resolve().parent
CACHE = HERE / "out" / "cache"
KN = 3e8
PHI0 = 0.3
SAFETY = 0.05


def library(kind: str, n_shapes: int = 8, seed: int = 7):
    """Packed library of ``kind`` ("sphere" or "ct"), volume-equivalent diameter 1, h = 1/20."""
    return pack(shapes(kind, n_shapes, seed))


def shapes(kind: str, n_shapes: int = 8, seed: int = 7) -> list:
    """The shapes of :func:`library`."""
    if kind == "sphere":
        return [Shape.from_level_set(LevelSet.sphere(0.5, 0.05), 1000, seed=1)]
    if kind == "sample":
        return [Shape.from_level_set(ls, 1000, seed=k) for k, ls in enumerate(sample_draws(n_shapes, seed))]
    return [Shape.from_level_set(ls, 1000, seed=k) for k, (_, _, ls) in enumerate(ct_draws(n_shapes, seed))]


def sample_draws(n_shapes: int = 8, seed: int = 7) -> list:
    """Level sets of ``n_shapes`` grains of the sample library (scanned sand), drawn without
    replacement, scaled to volume-equivalent diameter 1 and resampled at h = 1/20."""
    from pipelines.resolution_study import resample_level_set

    lib = ParticleLibrary.load(HERE.parent / "data_samples" / "sample_library.h5")
    ids = np.sort(np.random.default_rng(seed).choice(len(lib), size=n_shapes, replace=False))
    out = []
    for k in ids:
        ls = lib[int(k)].level_set
        scale = 1.0 / np.cbrt(6.0 * lib[int(k)].volume / np.pi)  # a distance field scales with its frame
        out.append(resample_level_set(LevelSet(ls.phi * scale, ls.origin * scale, ls.spacing * scale), 0.05))
    return out


def ct_draws(n_shapes: int = 8, seed: int = 7) -> list:
    """``(semi_axes, (e1, e2), level_set)`` of each CT-like superellipsoid (exponents as in
    :meth:`lsdem.LevelSet.superellipsoid`)."""
    from scipy.special import beta

    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n_shapes:
        aspect = np.sort(rng.uniform(1.0, 2.0, 2))[::-1]
        semi = np.array([aspect[0], aspect[1], 1.0])
        e1, e2 = rng.uniform(0.6, 1.4, 2)
        # superellipsoid volume (Jaklic et al. 2000), scaled to volume-equivalent diameter 1
        volume = 2 * semi.prod() * e1 * e2 * beta(e1 / 2 + 1, e1) * beta(e2 / 2, e2 / 2)
        semi *= 1.0 / (2.0 * np.cbrt(3.0 * volume / (4.0 * np.pi)))
        try:
            ls = LevelSet.superellipsoid(semi, (e1, e2), 0.05)
        except Exception:  # a near-box draw the grid builder cannot pad; draw again
            continue
        out.append((semi, (e1, e2), ls))
    return out


def material(friction=0.5, rolling=0.0, name="g"):
    return Material(name, density=2650.0, kn=KN, restitution=0.3, friction=friction, rolling_friction=rolling)


def box_of(pk, n):
    rb = float(pk.bounding_radius.max())
    width = 20.0 * rb * np.sqrt(n / 1000.0)
    height = n * 4.0 / 3.0 * np.pi * float(np.mean(pk.bounding_radius**3)) / (PHI0 * width * width)
    return np.array([width, width, height])


def scene(pk, n, friction=0.5, rolling=0.0, particles=None, materials=None, pairs=(), walls=True, seed=1):
    upper = box_of(pk, n)
    while particles is None:
        try:
            particles = place_random(
                pk.bounding_radius, n, (0, 0, 0), upper, seed=seed, material="g", max_attempts=20000
            )
        except SceneError:  # narrow boxes (small N) jam earlier: give the cloud 10% more height
            upper = upper * [1.0, 1.0, 1.1]
    mats = (material(friction, rolling),) if materials is None else materials
    w = (Wall("box", "g", lower=(0, 0, 0), upper=tuple(upper + [0, 0, 2 * upper[2]])),) if walls else ()
    return Scene(
        particles,
        mats,
        walls=w,
        material_pairs=pairs,
        gravity=(0, 0, -9.81),
        time_step=TimeStep(safety=SAFETY),
        options=EngineOptions(overlap_tolerance=0.2),
    )


def settle_time(pk, n):
    return float(np.sqrt(2 * box_of(pk, n)[2] / 9.81)) + 0.2


def settled(kind, n, settle=None):
    """Particles of a settled packing (cached by kind, N and settle time)."""
    pk = library(kind)
    settle = settle_time(pk, n) if settle is None else settle
    tag = hashlib.sha1(f"{kind}-{n}-{settle}-{KN}-{PHI0}-{SAFETY}-v2".encode()).hexdigest()[:10]
    path = CACHE / f"{kind}_{n}_{tag}.npz"
    if path.exists():
        d = np.load(path)
    else:
        sim = Simulation(scene(pk, n), pk, parallel=True)
        sim.run(settle)
        st = sim.state
        d = {
            "shape_id": st.shape_id,
            "position": st.position,
            "quaternion": st.quaternion,
            "velocity": st.velocity,
            "omega": sim.angular_velocity(),
        }
        CACHE.mkdir(parents=True, exist_ok=True)
        np.savez(path, **d)
    parts = Particles(d["shape_id"], d["position"], d["quaternion"], d["velocity"], d["omega"], "g")
    return pk, parts


def simulation(kind, n, parallel=False, **kw):
    pk, parts = settled(kind, n)
    return Simulation(scene(pk, n, particles=parts, **kw), pk, parallel=parallel)


def timed(sim, steps, repeats=3):
    """Seconds per step: best of ``repeats`` runs of ``steps`` steps (after a warm-up)."""
    sim.step(3)
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        sim.step(steps)
        best = min(best, (time.perf_counter() - t) / steps)
    return best


def load():
    return os.getloadavg()[0]


# ---------------------------------------------------------------------------- sections


def section_target(args):
    threads = numba.config.NUMBA_NUM_THREADS
    print(f"\n### Dense settling packing, N = {args.sizes[0]}, 1000 nodes, h = d/20\n")
    print(
        "| grains | N | contacts/grain | pairs | neighbour builds / 100 steps | us/grain-step (1 thread) "
        f"| us/grain-step ({threads} threads) | speed-up | load before/after |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for kind in args.kinds:
        n = args.sizes[0]
        sim = simulation(kind, n, parallel=True)
        l0 = load()
        per = {}
        for t in sorted({1, threads}):
            numba.set_num_threads(t)
            b0 = sim.neighbours.builds
            per[t] = timed(sim, args.steps)
            builds = (sim.neighbours.builds - b0) / (3 * args.steps + 3) * 100
        numba.set_num_threads(threads)
        print(
            f"| {kind} | {n} | {2 * sim.contact_count() / n:.2f} | {len(sim.pair_i)} | {builds:.1f} "
            f"| {per[1] / n * 1e6:.2f} | {per[threads] / n * 1e6:.2f} | {per[1] / per[threads]:.2f} "
            f"| {l0:.2f} / {load():.2f} |"
        )


def tiled_simulation(kind, n, parallel=False):
    """N = k x 1000 grains: side-by-side copies of the settled N = 1000 packing in one wide box.

    Settling 2000-4000 grains from scratch takes hours on two cores; tiles of the settled bed
    have its density and contacts everywhere (the copies only touch across the former side
    walls), which is what the cost per step depends on.
    """
    tiles = {2: (2, 1), 4: (2, 2), 8: (4, 2), 16: (4, 4)}.get(n // 1000)
    if tiles is None or n % 1000:
        raise SystemExit(f"--sizes: {n} is not 2, 4, 8 or 16 thousand grains (tiles of N = 1000)")
    pk, parts = settled(kind, 1000)
    box = box_of(pk, 1000)
    copies = []
    for ix in range(tiles[0]):
        for iy in range(tiles[1]):
            shift = np.array([ix * box[0], iy * box[1], 0.0])
            copies.append(
                Particles(
                    parts.shape_id,
                    parts.position + shift,
                    parts.orientation,
                    parts.velocity,
                    parts.angular_velocity,
                    "g",
                )
            )
    allp = copies[0]
    for c in copies[1:]:
        allp = allp.concat(c)
    upper = (tiles[0] * box[0], tiles[1] * box[1], 3 * box[2])
    sc = Scene(
        allp,
        (material(),),
        walls=(Wall("box", "g", lower=(0, 0, 0), upper=upper),),
        gravity=(0, 0, -9.81),
        time_step=TimeStep(safety=SAFETY),
        options=EngineOptions(overlap_tolerance=0.2),
    )
    return Simulation(sc, pk, parallel=parallel)


def section_scaling(args):
    print("\n### Cost per step against N (1 thread; N > 1000: tiles of the settled N = 1000 bed)\n")
    print("| grains | N | contacts/grain | s/step | us/grain-step |")
    print("|---|---|---|---|---|")
    for kind in args.kinds:
        ns, ts = [], []
        for n in args.sizes:
            sim = simulation(kind, n, parallel=False) if n <= 1000 else tiled_simulation(kind, n)
            t = timed(sim, max(10, args.steps * 1000 // n))
            ns.append(sim.state.n)
            ts.append(t)
            print(
                f"| {kind} | {sim.state.n} | {2 * sim.contact_count() / sim.state.n:.2f} | {t:.3e} "
                f"| {t / sim.state.n * 1e6:.2f} |"
            )
        if len(ns) > 1:
            slope = np.polyfit(np.log(ns), np.log(ts), 1)[0]
            print(f"| {kind} | log-log slope | | {slope:.3f} | |")


def section_optional(args):
    n = args.sizes[0]
    kind = "sphere"
    print(
        f"\n### Cost of unused optional parts (sphere, N = {n}, 1 thread, best of 3 x {args.steps} steps, "
        "interleaved twice)\n"
    )
    pk, parts = settled(kind, n)
    # A scene that uses no friction, rolling resistance or walls runs the shipped contact loop
    # with those parts skipped by flags. Its cost is compared with the same scene on a copy of
    # the loop where the parts are not compiled at all (C.specialised_pair_forces): the
    # difference is what the unused part costs. The last rows run the friction and rolling
    # blocks with zero coefficients (the parts used, adding nothing) for comparison.
    frictionless = dict(friction=0.0)
    no_walls = dict(friction=0.0, walls=False)
    variants = {
        "frictionless scene, shipped loop": (frictionless, None, {}),
        "frictionless scene, friction compiled out": (frictionless, dict(friction=False), {}),
        "frictionless scene, rolling compiled out": (frictionless, dict(rolling=False), {}),
        "frictionless scene, friction and rolling compiled out": (
            frictionless,
            dict(friction=False, rolling=False),
            {},
        ),
        "no walls, shipped loop": (no_walls, None, {}),
        "no walls, walls compiled out": (no_walls, dict(walls=False), {}),
        "friction block run with mu = 0": (frictionless, None, {"friction": True}),
        "rolling block run with mu_r = 0": (frictionless, None, {"rolling": True}),
    }
    sims = {}
    for label, (kw, compiled, flags) in variants.items():
        sim = Simulation(scene(pk, n, particles=parts, **kw), pk, parallel=False)
        for k, v in flags.items():
            setattr(sim, k, v)
        sim.kernel_override = C.specialised_pair_forces(**compiled) if compiled else None
        sim.step(1)  # compile
        kernel = sim.kernel_override
        sims[label] = (sim, kernel)
    times = {k: np.inf for k in sims}
    for _ in range(2):
        for label, (sim, _) in sims.items():
            times[label] = min(times[label], timed(sim, args.steps))
    print("| variant | us/grain-step | relative to its shipped loop |")
    print("|---|---|---|")
    for label, t in times.items():
        base = times["no walls, shipped loop" if label.startswith("no walls") else "frictionless scene, shipped loop"]
        print(f"| {label} | {t / n * 1e6:.3f} | {t / base:.3f} |")


class _StageTimer:
    """``Simulation.profiler``: wall-clock seconds per stage of the step, accumulated."""

    def __init__(self):
        self.acc = {}
        self.t = time.perf_counter()

    def __call__(self, stage):
        now = time.perf_counter()
        self.acc[stage] = self.acc.get(stage, 0.0) + now - self.t
        self.t = now


def section_profile(args):
    n = args.sizes[0]
    for kind in args.kinds:
        sim = simulation(kind, n, parallel=False)
        sim.step(3)
        steps = args.steps
        timer = _StageTimer()
        sim.profiler = timer
        t_all = time.perf_counter()
        timer.t = t_all
        sim.step(steps)
        total = time.perf_counter() - t_all
        sim.profiler = None
        acc = timer.acc
        # split the contact loop: pairs touching now against pairs culled by the proven rejections
        touching = sim.pairs.out_e[:, C.E_PATCHES] > 0
        loop = acc["contact loop"] / steps
        t_touch = _loop_subset(sim, touching)
        t_cull = _loop_subset(sim, ~touching)
        print(
            f"\n### Profile of one step ({kind}, N = {n}, 1 thread, {steps} steps, "
            f"{int(touching.sum())} touching of {len(touching)} candidate pairs)\n"
        )
        print("| part | us/step | share |")
        print("|---|---|---|")
        for name, v in sorted(acc.items(), key=lambda kv: -kv[1]):
            print(f"| {name} | {v / steps * 1e6:.0f} | {v / total:.1%} |")
        print(f"| of the contact loop: touching pairs | {t_touch * 1e6:.0f} | {t_touch / loop:.0%} of loop |")
        print(f"| of the contact loop: culled pairs | {t_cull * 1e6:.0f} | {t_cull / loop:.0%} of loop |")
        print(f"| total | {total / steps * 1e6:.0f} | 100% |")


def section_memory(args):
    """Bytes per shape template, per grain and per candidate pair of the settled beds."""
    print("\n### Memory (bytes; the settled N = 1000 beds)\n")
    print(
        "| grains | template: grid | template: nodes + areas + clusters | per grain: state | per pair: buffers | per pair: cluster bounds | pairs per grain |"
    )
    print("|---|---|---|---|---|---|---|")
    for kind in args.kinds:
        sim = simulation(kind, args.sizes[0], parallel=False)
        sim.step(3)
        pk, g, n = sim.packed, sim.geometry, sim.state.n
        grid = pk.phi.nbytes / pk.n_shapes
        node_arrays = (pk.nodes, pk.node_areas, g.cluster_nodes, g.cluster_xyz, g.cluster_area)
        nodes = sum(a.nbytes for a in node_arrays) / pk.n_shapes
        state = sum(v.nbytes for v in vars(sim.state).values() if isinstance(v, np.ndarray)) / n
        n_pairs = len(sim.pair_i)
        buffers = sum(
            v.nbytes for v in vars(sim.pairs).values() if isinstance(v, np.ndarray) and v.ndim and len(v) == n_pairs
        )
        co = sim.coherence
        bounds = co.cluster_bound.nbytes + co.cluster_proof.nbytes + co.cluster_start.nbytes + co.cluster_grown.nbytes
        print(
            f"| {kind} | {grid:.0f} ({'x'.join(map(str, pk.grid_dims[0].tolist()))} float32) | {nodes:.0f} | {state:.0f} "
            f"| {buffers / n_pairs:.0f} | {bounds / n_pairs:.0f} | {n_pairs / n:.1f} |"
        )


def _loop_subset(sim, sel, repeats=5):
    """Seconds of one contact-loop call on the pairs ``sel`` only (the others skipped)."""
    saved = sim.pairs.pair_skip
    try:
        sim.pairs.pair_skip = ~sel
        sim.contact_loop(sim.dt)
        best = np.inf
        for _ in range(repeats):
            t = time.perf_counter()
            sim.contact_loop(sim.dt)
            best = min(best, time.perf_counter() - t)
        return best
    finally:
        sim.pairs.pair_skip = saved


def export_yade(path, n, kind="sphere"):
    """Write a settled packing, the box and the time step for benchmarks/bench_yade.py: the sphere
    bed, or (``kind = "ct"``) the CT-like bed with each grain's superellipsoid (semi-axes and
    exponents in its principal frame) and orientation."""
    sim = simulation(kind, n)
    pk = sim.packed
    upper = box_of(pk, n) + [0, 0, 2 * box_of(pk, n)[2]]
    extra = {}
    if kind == "ct":
        from scipy.spatial.transform import Rotation

        draws = ct_draws()
        # YADE builds each grain in the superellipsoid's own axes, lsdem in its principal frame
        # (x_construction = pose.rotation @ x_body): YADE's orientation is q_body * pose^T
        frames = Rotation.from_matrix(np.array([s.pose.rotation.T for s in shapes("ct")]))
        q = sim.state.quaternion
        body = Rotation.from_quat(np.column_stack([q[:, 1:], q[:, :1]]))  # scipy: x, y, z, w
        yade_q = (body * frames[sim.state.shape_id]).as_quat()
        extra = {
            "semi_axes": np.array([d[0] for d in draws]),
            "exponents": np.array([d[1] for d in draws]),
            "shape_id": sim.state.shape_id,
            "quaternion": np.column_stack([yade_q[:, 3:], yade_q[:, :3]]),  # w, x, y, z
        }
    np.savez(
        path,
        kind=kind,
        position=sim.state.position,
        radius=0.5,
        spacing=0.05,
        n_nodes=1000,
        density=2650.0,
        kn=KN,
        friction=0.5,
        dt=sim.dt,
        lower=np.zeros(3),
        upper=upper,
        **extra,
    )
    print(f"wrote {path}: {sim.state.n} {kind} grains, dt = {sim.dt:.4g} s")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000])
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--kinds", nargs="+", default=["sphere", "ct"])
    ap.add_argument(
        "--sections",
        nargs="+",
        default=["target", "optional", "profile"],
        choices=["target", "scaling", "optional", "profile", "memory"],
    )
    ap.add_argument("--export-yade", metavar="NPZ")
    args = ap.parse_args()
    if args.export_yade:
        export_yade(args.export_yade, args.sizes[0], args.kinds[-1])
        return
    up = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    print(
        f"Machine: {machine()}; numba {numba.__version__}, {numba.config.NUMBA_NUM_THREADS} threads; "
        f"date: {datetime.date.today().isoformat()}; uptime before: {up}"
    )
    for name in args.sections:
        globals()[f"section_{name}"](args)
    up = subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    print(f"\nuptime after: {up}")


if __name__ == "__main__":
    main()
