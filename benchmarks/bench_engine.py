"""Engine speed: grain-steps per second, cost per step against N, thread speed-up, optional parts.

Usage: python benchmarks/bench_engine.py [--sizes 250 500 1000] [--steps 200] [--quick]

Grains of unit size (sphere diameter 1, or an ellipsoid of the same volume), 1000 nodes each,
grid spacing 1/20 of the grain size, stacked densely (simple cubic, 0.5% overlap, k^3 grains
for the requested N) in a box under gravity, run ``--settle`` steps, then timed. Linear law,
restitution 0.5, friction 0.5. Prints markdown tables.
"""

from __future__ import annotations

import argparse
import time

import numba
import numpy as np

from lsdem import LevelSet, Shape, pack
from lsdem.scene import Material, Particles, Scene, TimeStep
from lsdem.simulation import Simulation
from lsdem.walls import Wall


def library(kind: str):
    if kind == "sphere":
        ls = LevelSet.sphere(0.5, 0.05)
    else:
        a = 0.5 * np.array([1.4, 1.0, 0.714]) / np.cbrt(1.4 * 0.714)
        ls = LevelSet.ellipsoid(a, 0.05)
    return pack([Shape.from_level_set(ls, 1000, seed=1)])


def scene(pk, n, friction=0.5, rolling=0.0, overlap=0.005):
    """A dense simple-cubic stack of about ``n`` grains, each pressed 0.5% into its neighbours,
    in a box, under gravity: every grain starts with its six contacts."""
    k = int(round(n ** (1 / 3)))
    nodes = pk.nodes_of(0)
    extent = nodes.max(axis=0) - nodes.min(axis=0)
    pitch = extent * (1 - overlap)
    idx = np.stack(np.meshgrid(*(np.arange(k),) * 3, indexing="ij"), -1).reshape(-1, 3)
    pos = (idx + 0.5) * pitch
    box = k * pitch + 0.5 * overlap * extent
    parts = Particles.at(0, pos, material="g")
    mat = Material("g", density=2650.0, kn=1e8, restitution=0.5, friction=friction, rolling_friction=rolling)
    return Scene(parts, (mat,), walls=(Wall("box", "g", lower=(0, 0, 0), upper=tuple(box)),),
                 gravity=(0, 0, -9.81), time_step=TimeStep(safety=0.02))


def timed(sim, steps):
    sim.step(2)  # compile / warm
    t = time.perf_counter()
    sim.step(steps)
    return (time.perf_counter() - t) / steps


def node_checks_per_second(pk, repeats=20):
    """Narrow-phase throughput: nodes of two touching grains handled per second (culling included)."""
    from lsdem.scene import EngineOptions
    d = 0.98 * (pk.nodes_of(0)[:, 0].max() - pk.nodes_of(0)[:, 0].min())
    sc = Scene(Particles.at(0, [[0, 0, 0], [d, 0, 0]], material="g"),
               (Material("g", kn=1e8, friction=0.5),), options=EngineOptions(overlap_tolerance=1.0))
    sim = Simulation(sc, pk, parallel=False)
    sim._forces(sim.dt)
    t = time.perf_counter()
    for _ in range(repeats):
        sim._forces(sim.dt)
    per = (time.perf_counter() - t) / repeats
    return 2 * len(pk.nodes_of(0)) / per


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[250, 500, 1000])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--settle", type=int, default=300)
    args = ap.parse_args()
    threads = numba.config.NUMBA_NUM_THREADS
    rows = []
    for kind in ("sphere", "ellipsoid"):
        pk = library(kind)
        for n in args.sizes:
            sim = Simulation(scene(pk, n), pk, parallel=True)
            n = sim.state.n
            sim.step(args.settle)
            per = {}
            for t in sorted({1, threads}):
                numba.set_num_threads(t)
                per[t] = timed(sim, args.steps)
            numba.set_num_threads(threads)
            contacts = sim.contact_count()
            rows.append((kind, n, len(sim.pair_i), contacts, per[1], per[threads], n / per[1], per[1] / per[threads]))
    print(f"\nthreads available: {threads}")
    pk = library("sphere")
    print(f"nodes handled per second per core (two touching spheres, 2 x 1000 nodes per evaluation, "
          f"cluster culling on, forces included): {node_checks_per_second(pk):.3g}\n")
    print("| grains | N | candidate pairs | contacts | s/step (1 thread) | s/step (all) | grain-steps/s/core | speed-up |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]:.3e} | {r[5]:.3e} | {r[6]:.3g} | {r[7]:.2f} |")

    # optional parts: the same frictionless packing with and without friction/rolling/walls code
    pk = library("sphere")
    n = args.sizes[0]
    base = Simulation(scene(pk, n, friction=0.0), pk, parallel=False)
    n = base.state.n
    base.step(args.settle)
    t0 = timed(base, args.steps)
    print("\n| variant (sphere, N=%d, 1 thread) | s/step | relative |" % n)
    print("|---|---|---|")
    print(f"| frictionless | {t0:.3e} | 1.00 |")
    for label, kw in (("friction", dict(friction=0.5)), ("friction + rolling", dict(friction=0.5, rolling=0.1))):
        s = Simulation(scene(pk, n, **kw), pk, parallel=False)
        s.step(args.settle)
        t = timed(s, args.steps)
        print(f"| {label} | {t:.3e} | {t / t0:.2f} |")


if __name__ == "__main__":
    main()
