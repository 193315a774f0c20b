"""Speed and memory of the shape layer; prints markdown tables (paste them into BENCHMARKS.md).

1. phi + grad phi evaluation rate of the trilinear kernel on one core (Numba threads = 1), at
   points near the surface (like contact nodes), scattered in the grid box, and far outside it;
   the kernel itself (preallocated outputs, as the engine calls it) and ``LevelSet.evaluate``.
2. Building grains from voxel masks about 30 voxels across (random ellipsoids and superellipsoids
   at random orientations and sub-voxel offsets, partial volume by supersampling):
   ``LevelSet.from_mask`` + ``Shape.from_level_set`` with the default 500 nodes. Seconds in total
   and per grain, with a per-stage breakdown; peak memory (tracemalloc over a subset of the
   grains, and the process's maximum resident set size).
3. Bytes per shape in the packed library of those grains.

Usage::

    python benchmarks/bench_shapes.py            # 200 grains, 2 million points
    python benchmarks/bench_shapes.py --grains 20 --points 200000   # a quick look
"""

from __future__ import annotations

import argparse
import datetime
import platform
import resource
import subprocess
import time
import tracemalloc
from collections import defaultdict

import numba
import numpy as np

import lsdem
import lsdem.shapes.levelset
import lsdem.shapes.shape
from lsdem import LevelSet, Shape, pack
from lsdem.shapes import trilinear

numba.set_num_threads(1)


# ----------------------------------------------------------------------------- helpers
def cpu_model() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name"):
                return line.split(":", 1)[1].strip()
    except (OSError, subprocess.CalledProcessError):
        pass
    return platform.processor() or "unknown"


def best_time(func, repeats: int = 5) -> float:
    func()  # compile / warm caches
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        func()
        best = min(best, time.perf_counter() - t0)
    return best


def random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def random_grain_mask(rng, across: float = 30.0, supersample: int = 3) -> np.ndarray:
    """Partial-volume mask (z, y, x) of a random ellipsoid or superellipsoid ``across`` voxels long."""
    a = across / 2 * rng.uniform(0.85, 1.0)
    semi = np.array([a, a * rng.uniform(0.55, 1.0), a * rng.uniform(0.4, 0.8)])
    e1, e2 = (1.0, 1.0) if rng.random() < 0.5 else rng.uniform(0.4, 1.2, 2)
    rotation = random_rotation(rng)
    n = int(np.ceil(2 * semi.max())) + 6
    centre = (n - 1) / 2 + rng.uniform(-0.5, 0.5, 3)
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    axis = np.arange(n, dtype=np.float64)
    fraction = np.zeros((n, n, n))
    for oz in offsets:
        for oy in offsets:
            for ox in offsets:
                z, y, x = np.meshgrid(axis + oz, axis + oy, axis + ox, indexing="ij")
                q = np.abs((np.stack([x, y, z], axis=-1) - centre) @ rotation) / semi
                f = (q[..., 0] ** (2 / e2) + q[..., 1] ** (2 / e2)) ** (e2 / e1) + q[..., 2] ** (2 / e1)
                fraction += f < 1.0
    return fraction / supersample**3


class StageTimer:
    """Exclusive wall time of wrapped functions (a call inside another is not counted twice)."""

    def __init__(self):
        self.own = defaultdict(float)
        self.calls = defaultdict(int)
        self._stack = []
        self._patches = []

    def wrap(self, owner, attribute: str, stage: str):
        original = getattr(owner, attribute)  # bound, for a classmethod
        raw = vars(owner)[attribute]  # what to put back: the function or the classmethod object

        def timed(*args, **kwargs):
            self._stack.append(0.0)
            t0 = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - t0
                children = self._stack.pop()
                self.own[stage] += elapsed - children
                self.calls[stage] += 1
                if self._stack:
                    self._stack[-1] += elapsed

        setattr(owner, attribute, timed)
        self._patches.append((owner, attribute, raw))

    def restore(self):
        for owner, attribute, raw in reversed(self._patches):
            setattr(owner, attribute, raw)
        self._patches.clear()


# ----------------------------------------------------------------------------- 1. evaluation rate
def bench_evaluation(n_points: int, rng) -> list[tuple]:
    mask = random_grain_mask(np.random.default_rng(7))
    shape = Shape.from_level_set(LevelSet.from_mask(mask, 1.0), 2000)
    ls = shape.level_set
    flat = ls.phi.reshape(-1)
    normals_jitter = rng.normal(0.0, 0.5 * ls.spacing, (n_points, 1))
    pick = rng.integers(0, shape.n_nodes, n_points)
    sets = {
        "near the surface (nodes + N(0, 0.5h) along the normal)":
            shape.nodes[pick] + normals_jitter * shape.node_normals[pick],
        "scattered in the grid box": ls.origin + rng.uniform(0, 1, (n_points, 3)) * (ls.upper - ls.origin),
        "outside the grid (lower-bound branch)": rng.normal(0.0, 1.0, (n_points, 3)) * 3 * np.ptp(ls.upper - ls.origin),
    }
    rows = []
    out_phi, out_grad = np.empty(n_points), np.empty((n_points, 3))
    for name, points in sets.items():
        points = np.ascontiguousarray(points)

        def kernel(points=points):
            trilinear.evaluate_points(flat, 0, *ls.dims, *ls.origin, ls.spacing, points, out_phi, out_grad)

        def wrapper(points=points):
            ls.evaluate(points)

        rows.append((name, n_points / best_time(kernel) / 1e6, n_points / best_time(wrapper) / 1e6))
    return rows, ls.dims


# ----------------------------------------------------------------------------- 2. building grains
def bench_build(n_grains: int, n_memory: int, rng):
    t0 = time.perf_counter()
    masks = [random_grain_mask(rng) for _ in range(n_grains)]
    t_masks = time.perf_counter() - t0
    Shape.from_level_set(LevelSet.from_mask(masks[0], 1.0))  # warm up (Numba caches, imports)

    timer = StageTimer()
    timer.wrap(lsdem.shapes.levelset, "signed_distance_to_mesh", "from_mask: distance to the surface (open3d)")
    timer.wrap(LevelSet, "from_mask", "from_mask: smoothing + marching cubes")
    timer.wrap(lsdem.shapes.shape, "level_set_mass_properties", "shape: mass properties (x2)")
    timer.wrap(lsdem.shapes.shape, "_to_body_frame", "shape: principal frame (re-sampled grid)")
    timer.wrap(LevelSet, "to_mesh", "shape: marching cubes")
    timer.wrap(lsdem.shapes.shape, "level_set_surface_area", "shape: surface area")
    timer.wrap(lsdem.shapes.shape, "surface_nodes", "shape: nodes (Poisson disk + Voronoi areas)")
    timer.wrap(lsdem.shapes.shape, "compute_descriptors", "shape: descriptors")
    timer.wrap(lsdem.shapes.shape, "mesh_mass_properties", "shape: mesh mass check")
    shapes, per_grain = [], []
    t_total = time.perf_counter()
    try:
        for mask in masks:
            t = time.perf_counter()
            shapes.append(Shape.from_level_set(LevelSet.from_mask(mask, 1.0)))
            per_grain.append(time.perf_counter() - t)
    finally:
        timer.restore()
    t_total = time.perf_counter() - t_total

    # transient memory of building one grain, over a subset (tracemalloc slows the build down)
    tracemalloc.start()
    peaks = []
    for mask in masks[:n_memory]:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        shape = Shape.from_level_set(LevelSet.from_mask(mask, 1.0))
        peaks.append(tracemalloc.get_traced_memory()[1] - base)
        del shape
    tracemalloc.stop()
    maxrss_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux
    return dict(masks=masks, shapes=shapes, t_masks=t_masks, t_total=t_total, per_grain=np.array(per_grain),
                stages=dict(timer.own), calls=dict(timer.calls), peaks=np.array(peaks), maxrss_mib=maxrss_mib)


# ----------------------------------------------------------------------------- report
def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grains", type=int, default=200)
    parser.add_argument("--points", type=int, default=2_000_000)
    parser.add_argument("--memory-grains", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)

    print(f"# Shape layer benchmark\n\n- date: {datetime.date.today().isoformat()}\n- CPU: {cpu_model()}"
          f"\n- Numba threads: {numba.get_num_threads()}; numpy {np.__version__}, numba {numba.__version__}, "
          f"lsdem {lsdem.__version__}, Python {platform.python_version()}\n")

    rows, dims = bench_evaluation(args.points, rng)
    print(f"## phi + grad phi, one core ({args.points:,} points, grid {dims[0]}x{dims[1]}x{dims[2]}, "
          "best of 5; target >= 20 M points/s)\n")
    print("| points | kernel (M points/s) | LevelSet.evaluate (M points/s) |\n|---|---:|---:|")
    for name, kernel, wrapper in rows:
        print(f"| {name} | {kernel:.1f} | {wrapper:.1f} |")

    b = bench_build(args.grains, min(args.memory_grains, args.grains), rng)
    shapes = b["shapes"]
    sizes = [m.shape[0] for m in b["masks"]]
    print(f"\n## Building {len(shapes)} grains from partial-volume masks "
          f"({min(sizes)}-{max(sizes)} voxels per side, default 500 nodes)\n")
    pg = b["per_grain"]
    print("| quantity | value |\n|---|---:|")
    print(f"| total (from_mask + from_level_set) | {b['t_total']:.1f} s |")
    print(f"| per grain: mean / median / max | {pg.mean():.3f} / {np.median(pg):.3f} / {pg.max():.3f} s |")
    print(f"| (making the masks, not included) | {b['t_masks']:.1f} s |")
    print(f"| peak traced memory while building one grain (tracemalloc, mean / max of {len(b['peaks'])}) "
          f"| {b['peaks'].mean() / 2**20:.1f} / {b['peaks'].max() / 2**20:.1f} MiB |")
    retained = sum(s.level_set.nbytes + s.nodes.nbytes + s.node_areas.nbytes + s.node_normals.nbytes for s in shapes)
    print(f"| arrays held by the {len(shapes)} shapes | {retained / 2**20:.1f} MiB |")
    print(f"| process maximum resident set size (getrusage) | {b['maxrss_mib']:.0f} MiB |")

    print("\n### Time per stage (exclusive, summed over all grains)\n")
    print("| stage | calls | total (s) | per grain (ms) | share |\n|---|---:|---:|---:|---:|")
    total = sum(b["stages"].values())
    for stage, seconds in sorted(b["stages"].items(), key=lambda kv: -kv[1]):
        print(f"| {stage} | {b['calls'][stage]} | {seconds:.2f} | {1000 * seconds / len(shapes):.1f} | "
              f"{100 * seconds / total:.0f} % |")
    print(f"| other (Shape bookkeeping, checks) | | {b['t_total'] - total:.2f} | "
          f"{1000 * (b['t_total'] - total) / len(shapes):.1f} | |")

    packed = pack(shapes)
    phi_bytes = packed.phi.nbytes
    node_bytes = packed.nodes.nbytes + packed.node_areas.nbytes + packed.node_start.nbytes
    print(f"\n## Packed library of the {len(shapes)} grains\n")
    print("| quantity | value |\n|---|---:|")
    print(f"| total | {packed.nbytes / 2**20:.2f} MiB |")
    print(f"| bytes per shape: all / grids / nodes | {packed.nbytes / len(shapes):,.0f} / "
          f"{phi_bytes / len(shapes):,.0f} / {node_bytes / len(shapes):,.0f} |")
    dims = packed.grid_dims
    print(f"| grid nodes per shape: mean (min-max) | {dims.prod(axis=1).mean():,.0f} "
          f"({dims.prod(axis=1).min():,}-{dims.prod(axis=1).max():,}) |")
    checks = np.array([s.descriptors["mass_check"] for s in shapes])
    print(f"| marching-cubes volume check: mean / worst | {100 * checks.mean():.2f} % / "
          f"{100 * checks[np.argmax(np.abs(checks))]:.2f} % |")


if __name__ == "__main__":
    main()
