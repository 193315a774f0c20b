"""Cost of analytic spheres and of the periodic cell.

    NUMBA_NUM_THREADS=1 python benchmarks/bench_cell.py

1. The settled N = 1000 sphere bed of bench_engine, with its grains as level-set spheres and as
   analytic spheres (``sphere_radius`` set to their radii): microseconds per grain-step.
2. 250 analytic spheres in a periodic cell under the isotropic stress servo: microseconds per
   step, and per stage of the step (the simulation's profiler).

Prints a markdown report.
"""

from __future__ import annotations

import collections
import dataclasses
import time
import warnings

import bench_engine as B
import numpy as np
from _machine import machine

import lsdem
from lsdem.engine.cell import Cell, Servo
from lsdem.engine.scene import Material, Scene, TimeStep, place_random
from lsdem.engine.simulation import Simulation


def spheres_in_the_bed() -> list[str]:
    pk, parts = B.settled("sphere", 1000)
    rows = []
    for analytic in (False, True, False, True):
        p = dataclasses.replace(pk, sphere_radius=pk.bounding_radius.copy()) if analytic else pk
        sim = Simulation(B.scene(p, 1000, particles=parts), p, parallel=False)
        t = B.timed(sim, 50, repeats=5)
        rows.append(
            f"| {'analytic' if analytic else 'level-set'} | {1e6 * t / 1000:.2f} | {sim.contact_count()} | {B.load():.1f} |"
        )
    return ["| spheres | us per grain-step | contacts | load |", "| --- | --- | --- | --- |", *rows]


def servo_profile(n: int = 250, steps: int = 2000) -> list[str]:
    rng = np.random.default_rng(0)
    packed = lsdem.pack([lsdem.Shape.sphere(r) for r in rng.uniform(0.8e-3, 1.2e-3, 20)])
    p = 1e5
    cell = Cell.box((0.016,) * 3, stress={"xx": p, "yy": p, "zz": p}, servo=Servo(max_inertial_number=0.02))
    parts = place_random(packed.bounding_radius, n, None, None, seed=1, cell=cell)
    mat = Material("default", density=2650, kn=1e3 * p * 2e-3, friction=0.5, restitution=0.3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(
            Scene(parts, materials=(mat,), cell=cell, time_step=TimeStep(safety=0.04)), packed, parallel=False
        )
        sim.step(3000)
        spent = collections.defaultdict(float)
        last = [0.0]

        def profiler(stage):
            now = time.perf_counter()
            spent[stage] += now - last[0]
            last[0] = now

        sim.profiler = profiler
        t0 = last[0] = time.perf_counter()
        sim.step(steps)
        total = time.perf_counter() - t0
    lines = [
        f"{n} analytic spheres, isotropic servo: {1e6 * total / steps:.0f} us per step, "
        f"{1e6 * total / steps / n:.2f} us per grain-step ({sim.pairs.n} candidate pairs)",
        "",
        "| stage | us per step |",
        "| --- | --- |",
    ]
    lines += [f"| {k} | {1e6 * v / steps:.1f} |" for k, v in sorted(spent.items(), key=lambda kv: -kv[1])]
    return lines


def main() -> int:
    print(f"Machine: {machine(load=True)}\n")
    print("\n".join(spheres_in_the_bed()))
    print()
    print("\n".join(servo_profile()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
