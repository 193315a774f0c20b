"""``lsdem bench``: a quick measurement of the core speeds on this machine.

Three figures a user needs to size a run, each measured in seconds, not asserted:

- level-set lookups: phi + grad phi evaluations per second on one core (points near a surface);
- the DEM step: microseconds per grain-step of a dense simple-cubic stack of level-set spheres
  in contact (every grain touching six neighbours, volumetric law, walls, gravity), one thread;
- grain extraction: seconds to turn one voxel mask about 30 voxels across into a shape
  (sub-voxel level set, principal frame, surface nodes, descriptors).

The full benchmark scripts, with the figures of record, are in the repository's ``benchmarks/``
folder and ``BENCHMARKS.md``.
"""

from __future__ import annotations

import contextlib
import os
import platform
import time
from contextlib import contextmanager

import numba
import numpy as np

import lsdem


@contextmanager
def _one_thread():
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        yield
    finally:
        numba.set_num_threads(before)


def _best(fn, repeat):
    """Shortest of ``repeat`` timings of ``fn()`` (the least disturbed by other work)."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def lookup_rate(n_points: int = 1_000_000, seed: int = 0) -> float:
    """phi + grad phi evaluations per second, one core."""
    ls = lsdem.LevelSet.sphere(10.0, 1.0)
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n_points, 3))
    pts = d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(9.0, 11.0, (n_points, 1))
    ls.evaluate(pts[:10])  # compile outside the timing
    return n_points / _best(lambda: ls.evaluate(pts), 3)


def step_time(per_side: int = 5, n_nodes: int = 500, steps: int = 100) -> dict:
    """Microseconds per grain-step of a dense stack of ``per_side^3`` touching spheres."""
    radius = 1e-3
    ls = lsdem.LevelSet.sphere(radius, radius / 10)
    shape = lsdem.Shape.from_level_set(ls, n_nodes)
    packed = lsdem.pack([shape])
    # centres 2 R (1 - 0.9 %) apart: every neighbour pair overlaps over a cap about as wide as
    # the node spacing (within the scene's initial-overlap tolerance)
    a = 2 * radius * 0.991
    k = np.arange(per_side) * a
    pos = np.stack(np.meshgrid(k, k, k, indexing="ij"), axis=-1).reshape(-1, 3) + radius * 0.991
    mat = lsdem.Material("grain", density=2650.0, kn=1e12, normal_law="volumetric", damping_ratio=0.3)
    walls = (lsdem.Wall("plane", "grain", point=(0, 0, 0), normal=(0, 0, 1)),)
    scene = lsdem.Scene(lsdem.Particles.at(0, pos, material="grain"), (mat,), walls=walls, gravity=(0, 0, -9.81))
    sim = lsdem.Simulation(scene, packed)
    sim.step(2)  # compile and build the neighbour list outside the timing
    seconds = _best(lambda: sim.step(steps), 2)
    return {
        "grains": len(pos),
        "nodes": n_nodes,
        "contacts": sim.contact_count(),
        "us_per_grain_step": 1e6 * seconds / (steps * len(pos)),
    }


def extraction_time(diameter_voxels: int = 30) -> float:
    """Seconds to build one shape from a partial-volume ellipsoid mask."""
    n = diameter_voxels + 8
    z, y, x = np.meshgrid(*[np.arange(n) - n / 2 + 0.3] * 3, indexing="ij")
    r = diameter_voxels / 2
    mask = np.clip(r - np.sqrt((x / 1.0) ** 2 + (y / 0.8) ** 2 + (z / 0.6) ** 2) + 0.5, 0.0, 1.0)
    build = lambda: lsdem.Shape.from_level_set(lsdem.LevelSet.from_mask(mask, 1.0))  # noqa: E731
    build()  # compile outside the timing
    return _best(build, 2)


def run_bench(quick: bool = False) -> dict:
    """All three measurements and the machine they ran on."""
    with _one_thread():
        lookups = lookup_rate(200_000 if quick else 2_000_000)
        step = step_time(per_side=3 if quick else 5, steps=20 if quick else 100)
        extract = extraction_time(20 if quick else 30)
    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError, StopIteration), open("/proc/cpuinfo") as fh:
        cpu = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    return {
        "machine": f"{cpu}, {os.cpu_count()} cores",
        "lookups_per_s": lookups,
        "step": step,
        "extract_s_per_grain": extract,
    }
