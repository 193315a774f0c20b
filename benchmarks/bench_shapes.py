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

With ``--fidelity`` it measures instead the shape fidelity tables of docs/shapes.md (section
"Fidelity"), against closed forms, using only the constructors' default options (so that the same
command on an earlier revision gives the "before" columns):

- grains from supersampled partial-volume masks of rotated ellipsoids and superellipsoids: volume
  and principal moments against the closed forms, RMS and mean of phi on the true surface;
- every constructor of a sphere and an ellipsoid at D/10, D/20, D/40: mean (the bias) and RMS of
  the interpolated phi at points of the true surface, volume and moments;
- the plane-contact proxy of docs/resolution.md: for planes at ``support - 0.02 D`` in random
  directions, the depth of the deepest point of the interpolated body below the plane and the
  volume below it, against the exact depth and cap volume;
- construction time of each constructor (best of 3).

Usage::

    python benchmarks/bench_shapes.py            # 200 grains, 2 million points
    python benchmarks/bench_shapes.py --grains 20 --points 200000   # a quick look
    python benchmarks/bench_shapes.py --fidelity  # the fidelity tables (a few minutes)
"""

from __future__ import annotations

import argparse
import datetime
import platform
import resource
import subprocess
import sys
import time
import tracemalloc
from collections import defaultdict
from pathlib import Path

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
        "near the surface (nodes + N(0, 0.5h) along the normal)": shape.nodes[pick]
        + normals_jitter * shape.node_normals[pick],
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
    for attribute, stage in (
        ("_volume_offset", "from_mask: volume offset (root solve)"),
        ("curvature_shift", "from_mask: smoothing correction"),
        ("compensate_interpolation", "compensation of the trilinear bias"),
    ):
        if hasattr(lsdem.shapes.levelset, attribute):  # (absent from earlier revisions)
            timer.wrap(lsdem.shapes.levelset, attribute, stage)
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
    return dict(
        masks=masks,
        shapes=shapes,
        t_masks=t_masks,
        t_total=t_total,
        per_grain=np.array(per_grain),
        stages=dict(timer.own),
        calls=dict(timer.calls),
        peaks=np.array(peaks),
        maxrss_mib=maxrss_mib,
    )


# ----------------------------------------------------------------------------- 4. fidelity
#: Grains of the mask table: (semi-axes in voxels of the smallest size, exponents (e1, e2)).
FIDELITY_GRAINS = [
    ((3.0, 3.0, 3.0), (1.0, 1.0)),
    ((4.5, 3.5, 3.0), (1.0, 1.0)),
    ((6.0, 4.0, 3.0), (1.0, 1.0)),
    ((4.0, 3.5, 3.0), (0.5, 0.5)),
    ((12.0, 8.0, 5.0), (1.0, 1.0)),
    ((12.0, 8.0, 5.0), (0.5, 0.5)),
    ((12.0, 8.0, 5.0), (1.5, 1.2)),
    ((24.0, 16.0, 10.0), (1.0, 1.0)),
    ((20.0, 12.0, 8.0), (0.3, 0.8)),
]

#: Semi-axes of the ellipsoid of the interpolation tables (D is its equivalent diameter).
FIDELITY_ELLIPSOID = np.array([1.5, 1.0, 0.6])


def _references():
    """The independent references of the test suite (plain numpy and scipy, no lsdem)."""
    tests = str(Path(__file__).resolve().parent.parent / "tests")
    if tests not in sys.path:
        sys.path.append(tests)
    import _naive_shapes

    return _naive_shapes


def fidelity_masks(spacing_zyx, repeats: int = 2):
    """Rows (semi, exponents, volume of the mask, volume, worst moment, RMS, mean) of relative
    errors against the closed forms (phi in voxels of the smallest size), worst over ``repeats``
    random poses."""
    from lsdem.shapes.mass import level_set_mass_properties

    ref = _references()
    rows = []
    for k, (semi, exponents) in enumerate(FIDELITY_GRAINS):
        volume, inertia = (
            ref.superellipsoid_volume(semi, exponents),
            np.sort(ref.superellipsoid_inertia(semi, exponents)),
        )
        worst = np.zeros(5)
        for r in range(repeats):
            rotation = ref.random_rotation(100 + 10 * k + r)
            mask, centre = ref.rotated_superellipsoid_mask(
                semi, exponents, rotation, spacing_zyx, seed=k + 7 * r, supersample=8 if max(semi) < 8 else 4
            )
            ls = LevelSet.from_mask(mask, spacing_zyx)
            props = level_set_mass_properties(ls)
            moments = props.principal()[0]
            points, _ = ref.superellipsoid_surface(semi, exponents, 4000)
            phi = ls.evaluate(points @ rotation.T + centre)[0] / min(spacing_zyx)
            errors = [
                mask.sum() * np.prod(spacing_zyx) / volume - 1,
                props.volume / volume - 1,
                np.abs(moments / inertia - 1).max(),
                np.sqrt(np.mean(phi**2)),
                phi.mean(),
            ]
            worst = np.where(np.abs(errors) > np.abs(worst), errors, worst)
        rows.append((semi, exponents, *worst))
    return rows


def _sphere_constructors(h):
    ref = _references()
    centre = np.array([0.031, -0.017, 0.043])
    spacing_zyx = (h, h, h)

    def mask():
        m, c = ref.rotated_superellipsoid_mask((1.0, 1.0, 1.0), (1.0, 1.0), np.eye(3), spacing_zyx, seed=3)
        return LevelSet.from_mask(m, spacing_zyx), c

    import trimesh

    return {
        "sphere (closed form)": lambda: (LevelSet.sphere(1.0, h), np.zeros(3)),
        "from_implicit": lambda: (
            LevelSet.from_implicit(
                lambda p: np.linalg.norm(p - centre, axis=-1) - 1.0, centre - 1.05, centre + 1.05, h
            ),
            centre,
        ),
        "superellipsoid (1, 1)": lambda: (LevelSet.superellipsoid((1.0, 1.0, 1.0), (1.0, 1.0), h), np.zeros(3)),
        "from_mesh (icosphere, 6 subdivisions)": lambda: (
            LevelSet.from_mesh(trimesh.creation.icosphere(subdivisions=6, radius=1.0), h),
            np.zeros(3),
        ),
        "from_mask (partial volume, 4^3 samples)": mask,
    }


def _ellipsoid_constructors(h):
    ref = _references()
    semi = FIDELITY_ELLIPSOID
    rotation, centre = ref.random_rotation(7), np.array([0.033, -0.021, 0.017])
    spacing_zyx = (h, h, h)

    def implicit():
        f = lambda p: np.sqrt(np.sum((((p - centre) @ rotation) / semi) ** 2, axis=-1)) - 1.0  # noqa: E731
        return LevelSet.from_implicit(f, centre - semi.max() - h, centre + semi.max() + h, h), (centre, rotation)

    def mesh():
        import trimesh

        m = trimesh.creation.icosphere(subdivisions=6, radius=1.0)
        m.vertices = m.vertices * semi
        return LevelSet.from_mesh(m, h), (np.zeros(3), np.eye(3))

    def mask():
        m, c = ref.rotated_superellipsoid_mask(semi, (1.0, 1.0), rotation, spacing_zyx, seed=5)
        return LevelSet.from_mask(m, spacing_zyx), (c, rotation)

    return {
        "ellipsoid (closed form)": lambda: (LevelSet.ellipsoid(semi, h), (np.zeros(3), np.eye(3))),
        "from_implicit (rotated)": implicit,
        "superellipsoid (1, 1)": lambda: (LevelSet.superellipsoid(semi, (1.0, 1.0), h), (np.zeros(3), np.eye(3))),
        "from_mesh (icosphere, 6 subdivisions, scaled)": mesh,
        "from_mask (partial volume, rotated)": mask,
    }


def fidelity_interpolation(cells=(10, 20, 40), n_points: int = 20000):
    """Rows (body, constructor, D/h, mean phi / h, RMS phi / h, volume error, worst moment error,
    seconds) at points of the true surface of a unit sphere and of the ellipsoid."""
    from lsdem.shapes.mass import level_set_mass_properties

    ref = _references()
    rows = []
    directions = ref.fibonacci_sphere(n_points)
    semi = FIDELITY_ELLIPSOID
    d_ellipsoid = 2 * np.prod(semi) ** (1 / 3)
    for body, diameter, constructors in (
        ("sphere", 2.0, _sphere_constructors),
        ("ellipsoid", d_ellipsoid, _ellipsoid_constructors),
    ):
        if body == "sphere":
            volume, inertia = 4 / 3 * np.pi, np.full(3, 8 * np.pi / 15)
        else:
            volume, inertia = ref.ellipsoid_volume(semi), np.sort(ref.ellipsoid_inertia(semi))
        surface = directions / np.sqrt(np.sum((directions / (1.0 if body == "sphere" else semi)) ** 2, axis=1))[:, None]
        for n in cells:
            h = diameter / n
            for name, build in constructors(h).items():
                seconds = np.inf
                for _ in range(3 if n <= 20 else 1):
                    t0 = time.perf_counter()
                    ls, pose = build()
                    seconds = min(seconds, time.perf_counter() - t0)
                centre, rotation = (pose, np.eye(3)) if body == "sphere" else pose
                phi = ls.evaluate(surface @ rotation.T + centre)[0] / h
                props = level_set_mass_properties(ls)
                rows.append(
                    (
                        body,
                        name,
                        n,
                        phi.mean(),
                        np.sqrt(np.mean(phi**2)),
                        props.volume / volume - 1,
                        np.abs(props.principal()[0] / inertia - 1).max(),
                        seconds,
                    )
                )
    return rows


def fidelity_plane(cells=(10, 20, 40), orientations: int = 24, overlap: float = 0.02):
    """Rows (body, D/h, depth error mean / min / max, volume error mean / min / max) of a plane at
    ``support - overlap * D`` in random directions: relative errors of the deepest point of the
    interpolated body below the plane and of the volume below it."""
    ref = _references()
    rows = []
    rng = np.random.default_rng(11)
    normals = rng.normal(size=(orientations, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    for body, semi in (("sphere", np.ones(3)), ("ellipsoid", FIDELITY_ELLIPSOID)):
        diameter = 2 * np.prod(semi) ** (1 / 3)
        delta = overlap * diameter
        for n in cells:
            h = diameter / n
            ls = LevelSet.sphere(1.0, h) if body == "sphere" else LevelSet.ellipsoid(semi, h)
            depth_errors, volume_errors = [], []
            for normal in normals:
                support = ref.ellipsoid_support(semi, normal)
                foot = semi**2 * normal / support
                radius = np.sqrt(2 * delta * semi.max() ** 2 / semi.min()) + 2 * h
                depth, below = ref.penetration_below_plane(ls.evaluate, normal, foot, delta, radius, 0.1 * h, h)
                depth_errors.append(depth / delta - 1)
                volume_errors.append(below / ref.ellipsoid_cap_volume(semi, normal, delta) - 1)
            d, v = np.array(depth_errors), np.array(volume_errors)
            rows.append((body, n, d.mean(), d.min(), d.max(), v.mean(), v.min(), v.max()))
    return rows


def report_fidelity():
    print("## Grains from partial-volume masks (errors against the closed forms; phi in voxels)\n")
    for spacing_zyx in ((1.0, 1.0, 1.0), (1.5, 1.0, 1.0)):
        print(f"voxel size (z, y, x) = {spacing_zyx}, worst of 2 random poses\n")
        print("| semi-axes (voxels) | exponents | mask volume | volume | worst moment | RMS phi | mean phi |")
        print("|---|---|---:|---:|---:|---:|---:|")
        for semi, exponents, pv, vol, mom, rms, mean in fidelity_masks(spacing_zyx):
            print(
                f"| {semi} | {exponents} | {100 * pv:+.3f} % | {100 * vol:+.3f} % | {100 * mom:.2f} % | "
                f"{rms:.3f} | {mean:+.3f} |"
            )
        print()
    print("## Interpolated phi on the true surface, mass properties, construction time\n")
    print("| body | constructor | D/h | mean phi / h | RMS phi / h | volume | worst moment | build (s) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for body, name, n, mean, rms, vol, mom, seconds in fidelity_interpolation():
        print(
            f"| {body} | {name} | {n} | {mean:+.4f} | {rms:.4f} | {100 * vol:+.3f} % | {100 * mom:.3f} % | "
            f"{seconds:.3f} |"
        )
    print("\n## Plane contact at an overlap of 0.02 D (24 directions): relative errors\n")
    print("| body | D/h | deepest point: mean [min, max] | volume below the plane: mean [min, max] |")
    print("|---|---:|---|---|")
    for body, n, dm, dlo, dhi, vm, vlo, vhi in fidelity_plane():
        print(
            f"| {body} | {n} | {100 * dm:+.1f} % [{100 * dlo:+.1f}, {100 * dhi:+.1f}] | "
            f"{100 * vm:+.2f} % [{100 * vlo:+.2f}, {100 * vhi:+.2f}] |"
        )


# ----------------------------------------------------------------------------- report
def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grains", type=int, default=200)
    parser.add_argument("--points", type=int, default=2_000_000)
    parser.add_argument("--memory-grains", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--fidelity", action="store_true", help="print the shape fidelity tables instead")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)

    if args.fidelity:
        print(f"# Shape fidelity\n\n- date: {datetime.date.today().isoformat()}\n- lsdem {lsdem.__version__}\n")
        report_fidelity()
        return

    print(
        f"# Shape layer benchmark\n\n- date: {datetime.date.today().isoformat()}\n- CPU: {cpu_model()}"
        f"\n- Numba threads: {numba.get_num_threads()}; numpy {np.__version__}, numba {numba.__version__}, "
        f"lsdem {lsdem.__version__}, Python {platform.python_version()}\n"
    )

    rows, dims = bench_evaluation(args.points, rng)
    print(
        f"## phi + grad phi, one core ({args.points:,} points, grid {dims[0]}x{dims[1]}x{dims[2]}, "
        "best of 5; target >= 20 M points/s)\n"
    )
    print("| points | kernel (M points/s) | LevelSet.evaluate (M points/s) |\n|---|---:|---:|")
    for name, kernel, wrapper in rows:
        print(f"| {name} | {kernel:.1f} | {wrapper:.1f} |")

    b = bench_build(args.grains, min(args.memory_grains, args.grains), rng)
    shapes = b["shapes"]
    sizes = [m.shape[0] for m in b["masks"]]
    print(
        f"\n## Building {len(shapes)} grains from partial-volume masks "
        f"({min(sizes)}-{max(sizes)} voxels per side, default 500 nodes)\n"
    )
    pg = b["per_grain"]
    print("| quantity | value |\n|---|---:|")
    print(f"| total (from_mask + from_level_set) | {b['t_total']:.1f} s |")
    print(f"| per grain: mean / median / max | {pg.mean():.3f} / {np.median(pg):.3f} / {pg.max():.3f} s |")
    print(f"| (making the masks, not included) | {b['t_masks']:.1f} s |")
    print(
        f"| peak traced memory while building one grain (tracemalloc, mean / max of {len(b['peaks'])}) "
        f"| {b['peaks'].mean() / 2**20:.1f} / {b['peaks'].max() / 2**20:.1f} MiB |"
    )
    retained = sum(s.level_set.nbytes + s.nodes.nbytes + s.node_areas.nbytes + s.node_normals.nbytes for s in shapes)
    print(f"| arrays held by the {len(shapes)} shapes | {retained / 2**20:.1f} MiB |")
    print(f"| process maximum resident set size (getrusage) | {b['maxrss_mib']:.0f} MiB |")

    print("\n### Time per stage (exclusive, summed over all grains)\n")
    print("| stage | calls | total (s) | per grain (ms) | share |\n|---|---:|---:|---:|---:|")
    total = sum(b["stages"].values())
    for stage, seconds in sorted(b["stages"].items(), key=lambda kv: -kv[1]):
        print(
            f"| {stage} | {b['calls'][stage]} | {seconds:.2f} | {1000 * seconds / len(shapes):.1f} | "
            f"{100 * seconds / total:.0f} % |"
        )
    print(
        f"| other (Shape bookkeeping, checks) | | {b['t_total'] - total:.2f} | "
        f"{1000 * (b['t_total'] - total) / len(shapes):.1f} | |"
    )

    packed = pack(shapes)
    phi_bytes = packed.phi.nbytes
    node_bytes = packed.nodes.nbytes + packed.node_areas.nbytes + packed.node_start.nbytes
    print(f"\n## Packed library of the {len(shapes)} grains\n")
    print("| quantity | value |\n|---|---:|")
    print(f"| total | {packed.nbytes / 2**20:.2f} MiB |")
    print(
        f"| bytes per shape: all / grids / nodes | {packed.nbytes / len(shapes):,.0f} / "
        f"{phi_bytes / len(shapes):,.0f} / {node_bytes / len(shapes):,.0f} |"
    )
    dims = packed.grid_dims
    print(
        f"| grid nodes per shape: mean (min-max) | {dims.prod(axis=1).mean():,.0f} "
        f"({dims.prod(axis=1).min():,}-{dims.prod(axis=1).max():,}) |"
    )
    checks = np.array([s.descriptors["mass_check"] for s in shapes])
    print(
        f"| marching-cubes volume check: mean / worst | {100 * checks.mean():.2f} % / "
        f"{100 * checks[np.argmax(np.abs(checks))]:.2f} % |"
    )


if __name__ == "__main__":
    main()
