"""Contact geometry between the nodes (``options.contact_refinement``): what it fixes and what it costs.

Usage::

    python benchmarks/bench_refinement.py                        # physics and cost
    python benchmarks/bench_refinement.py --sections physics     # the closed-form checks only
    python benchmarks/bench_refinement.py --sections bounce --law volumetric
    python benchmarks/bench_refinement.py --sections elastic --duration 0.05
    python benchmarks/bench_refinement.py --sections elastic --steps 0 4 8 12 --seeds 4

Sections (markdown tables on stdout):

- ``physics``: level-set spheres (radius 10 mm, grid R/10 compensated, 300 nodes), five random
  orientations each, with the contact at the deepest node (``k = 0``) and refined (``k = 4``):
  rolling without slip down 10 degrees (mu 0.5) against ``5/7 g sin(theta)``; an elastic head-on
  collision (rebound over approach speed, and the sideways relative speed, against 1 and 0); a
  damped one with restitution 0.5 for eqs. 1, 3 and 5 (normal rebound against 0.5, the linear
  law's closed form), each beside an analytic sphere (``lsdem.Shape.sphere``, exact contact) with
  the same step, whose error is the time step's alone; an ellipsoid (semi-axes 12, 10, 8 mm,
  grid 1 mm, 300 nodes, no damping, friction 0.8) rolling 0.3 s down 15 degrees: the energy
  ledger's relative error.
- ``cost``: microseconds per grain-step, one thread, of the sample deposit (the deposit scene of
  ``pipelines/scenes/deposit.toml`` on ``data_samples/sample_library.h5``: 109 grains, 200 nodes,
  the scene's stiffness and step) from the drop until its settling cap, ``k = 0`` and ``k = 4``
  advanced in alternate chunks so that a change of the machine's load falls on both; the bed's
  contacts per grain, the largest overlap and the energy ledger's error at the end.

- ``bounce``: one grain of the sample library (its first shape) bouncing once off a plane, fast
  and spinning, without friction or damping: the energy ledger's relative error after it, for
  four orientations and ``k = 0, 4, 12`` (what a search that has not converged costs the ledger).

- ``elastic``: the sample deposit's drop without damping or friction (``--duration``, default
  0.05 s, the collapse of the bed), ``k = 0, 4, 12`` (``--steps``): the energy ledger's relative
  error as it goes; with ``--seeds N``, at the end for the placement seeds 0 .. N-1 too. With nothing dissipated, the ledger measures the contact geometry alone in many-body
  collisions of angular grains: a depth that is not a function of the configuration (jumps, or
  a search whose result depends on its history) does work.

``--law volumetric`` runs every section with the volumetric (per-node) law instead of the
linear one.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import math
import time
import warnings
from pathlib import Path

import numba
import numpy as np
from _machine import machine

from lsdem import LevelSet, Shape, pack
from lsdem.engine.scene import EngineOptions, Material, Particles, Scene, TimeStep
from lsdem.engine.simulation import Simulation
from lsdem.engine.state import random_quaternions
from lsdem.engine.walls import Wall

ROOT = Path(__file__).resolve().parents[1]
R = 0.01
RHO = 2500.0
G = 9.81
MASS = RHO * 4 / 3 * math.pi * R**3
ORIENTATIONS = (1, 2, 3, 4, 5)
LEVELS = (0, 4)


def sphere():
    return pack([Shape.from_level_set(LevelSet.sphere(R, R / 10), 300, seed=1)])


def incline(pk, q, mat, z0, theta, k):
    """One grain at height ``z0`` on a plane tilted by ``theta`` (gravity tilted instead)."""
    scene = Scene(
        Particles.at(0, [[0, 0, z0]], orientation=[q], material="m"),
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        gravity=(G * math.sin(theta), 0.0, -G * math.cos(theta)),
        time_step=TimeStep(safety=0.02),
        options=EngineOptions(contact_refinement=k),
    )
    return Simulation(scene, pk, parallel=False)


def rolling(pk, q, k, theta=math.radians(10.0), duration=0.2, law="linear"):
    """Acceleration of a sphere rolling down an incline over 5/7 g sin(theta) (resting 0.3 % of R
    deep under the volumetric law, ``m g cos(theta) = kn pi R delta^2``)."""
    weight = MASS * G * math.cos(theta)
    kn = 1e4 if law == "linear" else weight / (math.pi * R * (0.003 * R) ** 2)
    depth = weight / kn if law == "linear" else 0.003 * R
    mat = Material(
        "m",
        density=RHO,
        kn=kn,
        normal_law=law,
        damping_ratio=0.5,
        friction=0.5,
        kt_ratio=0.5,
        tangential_damping_ratio=0.5,
    )
    sim = incline(pk, q, mat, R - depth, theta, k)
    sim.run(0.02)
    t, x = [], []
    for _ in range(60):
        sim.run(duration / 60)
        t.append(sim.time)
        x.append(sim.state.position[0, 0])
    return 2.0 * np.polyfit(t, x, 2)[0] / (5.0 / 7.0 * G * math.sin(theta))


def head_on(pk, q, k, restitution=None, damping="eq1", law="linear"):
    """Normal rebound over approach speed and sideways relative speed over approach speed."""
    v, gap = 0.1, 0.01 * R
    extra = {} if restitution is None else {"restitution": restitution, "damping": damping}
    mat = Material("m", density=RHO, kn=1e5 if law == "linear" else 1e11, normal_law=law, **extra)
    scene = Scene(
        Particles.at(
            [0, 0],
            [[0, 0, 0], [0, 0, 2 * R + gap]],
            orientation=q,
            velocity=[[0, 0, v / 2], [0, 0, -v / 2]],
            material="m",
        ),
        (mat,),
        time_step=TimeStep(safety=0.02),
        options=EngineOptions(contact_refinement=k),
    )
    sim = Simulation(scene, pk, parallel=False)
    sim.run(gap / v + (3 if law == "linear" else 12) * sim.t_c)  # the volumetric contact lasts longer
    rel = sim.state.velocity[1] - sim.state.velocity[0]
    return rel[2] / v, math.hypot(rel[0], rel[1]) / v


def ellipsoid_ledger(q, k, law="linear"):
    pk = pack([Shape.from_level_set(LevelSet.ellipsoid((0.012, 0.010, 0.008), 0.001), 300, seed=1)])
    kn = 1e4 if law == "linear" else 3e10
    mat = Material("m", density=RHO, kn=kn, normal_law=law, damping_ratio=0.0, friction=0.8, kt_ratio=0.5)
    sim = incline(pk, q, mat, 0.0125, math.radians(15.0), k)
    sim.run(0.3)
    return sim.energy().relative_error


def _span(values, fmt="{:.4f}"):
    values = np.asarray(values, dtype=float)
    return f"{fmt.format(values.min())}-{fmt.format(values.max())}"


def section_physics(args):
    pk, exact = sphere(), pack([Shape.sphere(R)])
    still = np.array([[1.0, 0, 0, 0], [1.0, 0, 0, 0]])
    qs = {s: random_quaternions(2, np.random.default_rng(s)) for s in ORIENTATIONS}
    rows = []
    law = args.law
    # the analytic sphere's exact contact serves the per-patch laws only
    per_patch = law != "volumetric"
    res = {k: [rolling(pk, qs[s][0], k, law=law) for s in ORIENTATIONS] for k in LEVELS}
    ref = f"{rolling(exact, still[0], 0):.4f}" if per_patch else "-"
    rows.append(("rolling: acceleration / (5/7 g sin theta)", *(_span(res[k]) for k in LEVELS), ref, "1 +- 0.01"))
    el = {k: [head_on(pk, qs[s], k, law=law) for s in ORIENTATIONS] for k in LEVELS}
    ref = head_on(exact, still, 0) if per_patch else (math.nan, math.nan)
    rows.append(
        (
            "elastic head-on: rebound / approach",
            *(_span([e[0] for e in el[k]]) for k in LEVELS),
            f"{ref[0]:.4f}",
            "1 +- 0.005",
        )
    )
    rows.append(
        ("elastic head-on: sideways / approach", *(_span([e[1] for e in el[k]]) for k in LEVELS), f"{ref[1]:.4f}", "0")
    )
    for eq in ("eq1", "eq3", "eq5"):
        d = {k: [head_on(pk, qs[s], k, 0.5, eq, law=law)[0] for s in ORIENTATIONS] for k in LEVELS}
        err = {k: 100 * np.abs(np.array(d[k]) / 0.5 - 1) for k in LEVELS}
        ref = 100 * abs(head_on(exact, still, 0, 0.5, eq)[0] / 0.5 - 1) if per_patch else math.nan
        rows.append(
            (
                f"restitution 0.5, {eq}: error of the rebound (%)",
                *(_span(err[k], "{:.2f}") for k in LEVELS),
                f"{ref:.2f}",
                "0",
            )
        )
    led = {
        k: [100 * ellipsoid_ledger(random_quaternions(1, np.random.default_rng(s))[0], k, law) for s in (1, 2, 3)]
        for k in LEVELS
    }
    rows.append(
        ("ellipsoid rolling: ledger error (%), 3 orientations", *(_span(led[k], "{:.3f}") for k in LEVELS), "-", "-")
    )
    print(f"\n## Physics, {law} law ({machine()}, {datetime.date.today()})\n")
    print(
        "| quantity (5 orientations) | "
        + " | ".join(f"k = {k}" + (" (deepest node)" if k == 0 else "") for k in LEVELS)
        + " | analytic sphere, same step | closed form |"
    )
    print("|" + " --- |" * (len(LEVELS) + 3))
    for r in rows:
        print("| " + " | ".join(r) + " |")


def bounce(k, law, seed, shape=0):
    """Relative error of the energy ledger after one grain of the sample library bounces once off
    a plane: 0.1 m/s down, 0.03 m/s along it, spinning at 20 rad/s, no friction, no damping."""
    from lsdem import ParticleLibrary

    pk = ParticleLibrary.load(ROOT / "data_samples" / "sample_library.h5").packed
    r = float(pk.bounding_radius[shape])
    v = 0.1
    mat = Material("m", density=2650.0, kn=3e3 if law == "linear" else 2e13, normal_law=law, friction=0.0)
    scene = Scene(
        Particles.at(
            shape,
            [[0, 0, 1.02 * r]],
            orientation=random_quaternions(1, np.random.default_rng(seed)),
            velocity=[[0.3 * v, 0, -v]],
            angular_velocity=[[0, 20.0, 0]],
            material="m",
        ),
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        gravity=(0.0, 0.0, 0.0),
        time_step=TimeStep(safety=0.02),
        options=EngineOptions(contact_refinement=k),
    )
    sim = Simulation(scene, pk, parallel=False)
    sim.run(2.5 * r / v)
    assert sim.contact_count() == 0 and sim.state.velocity[0, 2] > 0.0  # it bounced and left
    return sim.energy().relative_error


def section_bounce(args):
    levels = (0, 4, 12)
    print(f"\n## One bounce of a spinning sample grain, {args.law} law ({machine()}, {datetime.date.today()})\n")
    print("| contact_refinement | energy ledger's error after the bounce (%), orientations 0-3 |")
    print("| --- | --- |")
    for k in levels:
        errors = [100 * bounce(k, args.law, seed) for seed in range(4)]
        print(f"| {k} | " + ", ".join(f"{e:.3f}" for e in errors) + " |")


def deposit_setup(seed=None):
    """The sample deposit's setup (its placement drawn with ``[deposit] seed``, default the
    template's) and the sample library."""
    from lsdem import ParticleLibrary
    from pipelines import builders as B
    from pipelines.scene_spec import read_scene_table, spec_from_dict

    library_path = ROOT / "data_samples" / "sample_library.h5"
    path = ROOT / "pipelines" / "scenes" / "deposit.toml"
    table = read_scene_table(path)
    if seed is not None:
        table["deposit"]["seed"] = int(seed)
    spec = spec_from_dict(table, path, library_path)
    library = ParticleLibrary.load(library_path)
    return B.setup(spec, library, B.deposit_layout), library


def deposit_scene(s, law, **material):
    """The deposit scene of ``deposit_setup`` with its material changed by ``material``; for the
    volumetric law, the stiffness of two D50 spheres at an overlap of 10 % of D50 is the linear one."""
    base = s.scene()
    mat = dataclasses.replace(base.materials[0], **material)
    if law == "volumetric":
        mat = dataclasses.replace(mat, normal_law="volumetric", kn=mat.kn / (math.pi * 0.25 * s.scales.d50**2 * 0.1))
    return dataclasses.replace(base, materials=(mat,))


def section_elastic(args):
    levels = tuple(args.steps)
    duration = 0.05 if args.duration is None else args.duration
    marks = 5
    ledger = {(seed, k): [] for seed in range(args.seeds) for k in levels}
    numba.set_num_threads(1)
    for seed in range(args.seeds):
        s, library = deposit_setup(seed)
        base = deposit_scene(
            s, args.law, restitution=None, damping_ratio=0.0, friction=0.0, tangential_damping_ratio=0.0
        )
        for k in levels:
            scene = dataclasses.replace(base, options=dataclasses.replace(base.options, contact_refinement=k))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sim = Simulation(scene, library.packed, parallel=False)
            for _ in range(marks):
                sim.run(duration / marks)
                ledger[seed, k].append(100 * sim.energy().relative_error)
    n = len(sim.state.position)
    print(
        f"\n## Elastic collapse: sample deposit, {args.law} law, {n} grains, no damping or friction, "
        f"{duration:.3g} s ({machine()}, {datetime.date.today()})\n"
    )
    times = ", ".join(f"{duration * (m + 1) / marks:.3g}" for m in range(marks))
    print(f"| contact_refinement | energy ledger's error (%) at t = {times} s (placement seed 0) |")
    print("| --- | --- |")
    for k in levels:
        print(f"| {k} | " + ", ".join(f"{e:.2f}" for e in ledger[0, k]) + " |")
    if args.seeds > 1:
        print(
            f"\n| contact_refinement | energy ledger's error (%) at {duration:.3g} s, placement seeds 0-{args.seeds - 1} |"
        )
        print("| --- | --- |")
        for k in levels:
            print(f"| {k} | " + ", ".join(f"{ledger[seed, k][-1]:.2f}" for seed in range(args.seeds)) + " |")


def section_cost(args):
    s, library = deposit_setup()
    base = deposit_scene(s, args.law)
    numba.set_num_threads(1)
    sims = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in LEVELS:
            scene = dataclasses.replace(base, options=dataclasses.replace(base.options, contact_refinement=k))
            sims[k] = Simulation(scene, library.packed, parallel=False)
            sims[k].step(2)  # compiled
    n = len(sims[0].state.position)
    duration = s.settle_time if args.duration is None else args.duration
    chunks = 20
    spent = {k: 0.0 for k in LEVELS}
    steps = {k: 0 for k in LEVELS}
    for c in range(chunks):
        for k in LEVELS if c % 2 == 0 else LEVELS[::-1]:
            sim = sims[k]
            n0 = sim.step_count
            t0 = time.process_time()
            sim.run(duration / chunks)
            spent[k] += time.process_time() - t0
            steps[k] += sim.step_count - n0
    print(
        f"\n## Cost: sample deposit, {args.law} law, {n} grains, {duration:.3g} s simulated "
        f"({machine(load=True)}, {datetime.date.today()})\n"
    )
    print(
        "| contact_refinement | us per grain-step (CPU, 1 thread) | ratio | steps | contacts per grain at the end "
        "| largest overlap / D50 | energy ledger's error (%) |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    us0 = 1e6 * spent[0] / (steps[0] * n)
    for k in LEVELS:
        us = 1e6 * spent[k] / (steps[k] * n)
        z = 2.0 * sims[k].contact_count() / n
        depth = sims[k].max_depth() / s.scales.d50
        ledger = 100 * sims[k].energy().relative_error
        print(f"| {k} | {us:.2f} | {us / us0:.3f} | {steps[k]} | {z:.2f} | {depth:.4f} | {ledger:.2f} |")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument(
        "--sections", nargs="+", default=["physics", "cost"], choices=["physics", "bounce", "cost", "elastic"]
    )
    ap.add_argument(
        "--law",
        default="linear",
        choices=["linear", "volumetric"],
        help="Normal law (volumetric: kn set so that the physics section's spheres rest 0.3 %% of R deep, and so that"
        " the deposit's contact stiffness at 10 %% of D50 overlap is the linear one).",
    )
    ap.add_argument(
        "--duration",
        type=float,
        default=None,
        help="Simulated time of the cost section (s; default the scene's settling cap) and of the elastic one"
        " (default 0.05 s).",
    )
    ap.add_argument(
        "--steps",
        type=int,
        nargs="+",
        default=[0, 4, 12],
        help="contact_refinement values of the elastic section (default 0 4 12).",
    )
    ap.add_argument(
        "--seeds",
        type=int,
        default=1,
        help="Placement seeds of the elastic section, 0 .. N-1 (default 1: the template's seed 0); the"
        " collapse is chaotic, so one run is one sample.",
    )
    args = ap.parse_args()
    if "physics" in args.sections:
        section_physics(args)
    if "bounce" in args.sections:
        section_bounce(args)
    if "cost" in args.sections:
        section_cost(args)
    if "elastic" in args.sections:
        section_elastic(args)


if __name__ == "__main__":
    main()
