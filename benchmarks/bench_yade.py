"""YADE's LevelSet bodies on the engine benchmark's settled sphere packing, for a side-by-side figure.

Usage (YADE 2023.02a, Debian package ``yade``, built with the LS_DEM feature)::

    python benchmarks/bench_engine.py --export-yade /tmp/packing.npz   # the lsdem packing
    yade -n -x -j1 benchmarks/bench_yade.py /tmp/packing.npz [steps]

``yade -n -x`` (no GUI, exit at the end) is the way to run it: the ``yade`` Python package is
not importable from a plain ``python3`` on Debian (it lives in yade's private library folder and
needs yade's start-up). ``-j1`` keeps YADE's OpenMP loops on one core.

The packing file holds the sphere centres of the settled lsdem packing, the box, the time step
and the material. Each YADE body is ``levelSetBody("sphere", radius=0.5, spacing=0.05,
nSurfNodes=1000, nodesPath=2)`` (1000 surface nodes on a spiral, grid spacing 1/20 of the
diameter; the grid and distance field are built once and shared, as in YADE's
``examples/levelSet/discharge.py``). Engines follow that example: ``InsertionSortCollider`` with
``Bo1_LevelSet_Aabb`` and ``Bo1_Wall_Aabb`` (``verletDist = 0``: the LevelSet bounds must match
the grids), ``Ig2_LevelSet_LevelSet_ScGeom`` and ``Ig2_Wall_LevelSet_ScGeom``,
``Ip2_FrictMat_FrictMat_FrictPhys`` with kn = 1e7 N/m and ks = kn / 2 (the lsdem values),
``Law2_ScGeom_FrictPhys_CundallStrack`` (friction 0.5), ``NewtonIntegrator`` with gravity and
its non-viscous damping 0.3 in place of lsdem's viscous normal damping (the same work per
contact). The same ``dt`` as lsdem.

Prints microseconds per grain-step, the number of interactions, and YADE's per-engine timing.
"""

import math
import os
import sys
import time

import numpy

# yade's start-up puts these names in the script's namespace; import them explicitly so the
# script also reads as plain Python
from yade import O, timing  # noqa: F401
from yade.minieigenHP import Quaternion, Vector2, Vector3
from yade.utils import levelSetBody, wall
from yade.wrapper import (
    Bo1_LevelSet_Aabb,
    Bo1_Wall_Aabb,
    ForceResetter,
    FrictMat,
    Ig2_LevelSet_LevelSet_ScGeom,
    Ig2_Wall_LevelSet_ScGeom,
    InsertionSortCollider,
    InteractionLoop,
    Ip2_FrictMat_FrictMat_FrictPhys,
    Law2_ScGeom_FrictPhys_CundallStrack,
    MatchMaker,
    NewtonIntegrator,
)


def main(path, steps=50, warm=20):
    d = numpy.load(path)
    kn = float(d["kn"])
    O.materials.append(FrictMat(density=float(d["density"]), frictionAngle=math.atan(float(d["friction"])), label="g"))
    O.engines = [
        ForceResetter(),
        InsertionSortCollider([Bo1_LevelSet_Aabb(), Bo1_Wall_Aabb()], verletDist=0),
        InteractionLoop(
            [Ig2_LevelSet_LevelSet_ScGeom(), Ig2_Wall_LevelSet_ScGeom()],
            [
                Ip2_FrictMat_FrictMat_FrictPhys(
                    kn=MatchMaker(algo="val", val=kn), ks=MatchMaker(algo="val", val=0.5 * kn)
                )
            ],
            [Law2_ScGeom_FrictPhys_CundallStrack(sphericalBodies=False)],
            label="iloop",
        ),
        NewtonIntegrator(damping=0.3, gravity=(0, 0, -9.81), label="newton"),
    ]
    t0 = time.time()
    r, h, nn = float(d["radius"]), float(d["spacing"]), int(d["n_nodes"])
    kind = str(d["kind"]) if "kind" in d.files else "sphere"
    if kind == "sphere":
        protos = [levelSetBody("sphere", radius=r, spacing=h, nSurfNodes=nn, nodesPath=2)]
        shape_id = numpy.zeros(len(d["position"]), dtype=int)
        quats = numpy.tile([1.0, 0.0, 0.0, 0.0], (len(shape_id), 1))
    else:
        # lsdem's exponents (e1, e2) are YADE's (epsilon_n, epsilon_e)
        protos = [
            levelSetBody(
                "superellipsoid",
                extents=Vector3(*map(float, semi)),
                epsilons=Vector2(float(e[1]), float(e[0])),
                spacing=h,
                nSurfNodes=nn,
                nodesPath=2,
            )
            for semi, e in zip(d["semi_axes"], d["exponents"])
        ]
        shape_id, quats = d["shape_id"], d["quaternion"]
    fields = [(p.shape.lsGrid, p.shape.distField) for p in protos]
    for x, s, q in zip(d["position"], shape_id, quats):
        grid, field = fields[int(s)]
        O.bodies.append(
            levelSetBody(
                center=tuple(float(v) for v in x),
                grid=grid,
                distField=field,
                nSurfNodes=nn,
                nodesPath=2,
                orientation=Quaternion(*map(float, q)),  # w, x, y, z
                dynamic=True,
            )
        )
    proto = protos[0]
    n = len(O.bodies)
    lo, hi = d["lower"], d["upper"]
    for axis in range(3):
        O.bodies.append(wall(float(lo[axis]), axis))
        O.bodies.append(wall(float(hi[axis]), axis))
    print(
        f"built {n} LevelSet {kind} bodies ({len(proto.shape.surfNodes)} nodes, grid "
        f"{tuple(proto.shape.lsGrid.nGP)}) in {time.time() - t0:.1f} s"
    )
    O.dt = float(d["dt"])
    O.run(warm, True)
    O.timingEnabled = True
    best = math.inf
    for _ in range(3):
        t = time.time()
        O.run(steps, True)
        best = min(best, (time.time() - t) / steps)
    inter = sum(1 for i in O.interactions if i.isReal)
    print(
        f"YADE {n} LevelSet {kind} bodies: {best * 1e3:.3f} ms/step, {best / n * 1e6:.2f} us/grain-step, "
        f"{inter} real interactions ({2 * inter / n:.2f} per grain), threads "
        f"{os.environ.get('OMP_NUM_THREADS', 'yade -j')}"
    )
    timing.stats()


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if not a.endswith("bench_yade.py")]
    if not args:
        sys.exit("usage: yade -n -x -j1 benchmarks/bench_yade.py PACKING.npz [steps]")
    main(args[0], int(args[1]) if len(args) > 1 else 50)
    sys.exit(0)
