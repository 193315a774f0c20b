"""A particle library of non-convex grains: dumbbells (two overlapping spheres) and L-shaped clumps.

Usage::

    python benchmarks/nonconvex_library.py /tmp/nonconvex.h5 --nodes 1000
    python -m ml.train_surrogate /tmp/nonconvex.h5 -o /tmp/nonconvex_surrogate.npz --grains 150
    NUMBA_NUM_THREADS=1 python benchmarks/bench_surrogate_system.py --library /tmp/nonconvex.h5 \\
        --surrogate /tmp/nonconvex_surrogate.npz --seeds 0 --count 150 --time 0.05

The regime where an exact contact check is dearest besides many nodes: a concave neck or a
re-entrant corner puts the partner's nodes near the surface over a larger region, and the
bounding sphere holds much empty space. Six dumbbells (sphere radius D/4 +- 10 %, centres 1.3-1.7
radii apart) and six L-shaped clumps of two bars (arms D/2 +- 10 % long, D/5 thick), D = 0.3 mm,
grid D/20, seeded so the library is the same on every run.
"""

from __future__ import annotations

import argparse

import numpy as np

from lsdem import LevelSet, Shape
from lsdem.shapes.library import ParticleLibrary

DIAMETER = 3e-4


def dumbbell(rng, h):
    """Union of two spheres of radius ``r`` whose centres are 1.3-1.7 ``r`` apart."""
    r = DIAMETER / 4 * rng.uniform(0.9, 1.1)
    half = r * rng.uniform(1.3, 1.7) / 2
    c = np.array([half, 0.0, 0.0])

    def f(p):
        return np.minimum(np.linalg.norm(p - c, axis=-1), np.linalg.norm(p + c, axis=-1)) - r

    pad = 2 * h
    return LevelSet.from_implicit(f, (-half - r - pad, -r - pad, -r - pad), (half + r + pad, r + pad, r + pad), h)


def l_clump(rng, h):
    """Two bars of length ``a`` and square section ``t x 2t`` meeting at a right angle."""
    a = DIAMETER / 2 * rng.uniform(0.9, 1.1)
    t = DIAMETER / 5
    ca, cb = np.array([0.0, -a / 2 + t / 2, 0.0]), np.array([-a / 2 + t / 2, 0.0, 0.0])
    ha, hb = np.array([a / 2, t / 2, t]), np.array([t / 2, a / 2, t])

    def f(p):
        return np.minimum(np.max(np.abs(p - ca) - ha, axis=-1), np.max(np.abs(p - cb) - hb, axis=-1))

    pad = a / 2 + 2 * h
    return LevelSet.from_implicit(f, (-pad, -pad, -t - 2 * h), (pad, pad, t + 2 * h), h)


def nonconvex_library(nodes: int = 1000, count: int = 6, seed: int = 0) -> ParticleLibrary:
    """``count`` dumbbells and ``count`` L-shaped clumps with ``nodes`` surface nodes each."""
    rng = np.random.default_rng(seed)
    h = DIAMETER / 20
    shapes = [Shape.from_level_set(dumbbell(rng, h), nodes, seed=k) for k in range(count)]
    shapes += [Shape.from_level_set(l_clump(rng, h), nodes, seed=count + k) for k in range(count)]
    return ParticleLibrary(
        shapes=tuple(shapes),
        provenance={"source": f"benchmarks/nonconvex_library.py --nodes {nodes} --count {count} --seed {seed}"},
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("output", help="library file to write (HDF5)")
    ap.add_argument("--nodes", type=int, default=1000)
    ap.add_argument("--count", type=int, default=6, help="grains of each kind")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    path = nonconvex_library(args.nodes, args.count, args.seed).save(args.output)
    print(f"wrote {path}: {2 * args.count} non-convex grains, {args.nodes} nodes each")


if __name__ == "__main__":
    main()
