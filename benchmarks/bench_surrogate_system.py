"""The contact surrogate in the engine: a settling deposit of CT grains with and without the gate.

Usage::

    python benchmarks/bench_surrogate_system.py                       # 3 seeds, sample library
    python benchmarks/bench_surrogate_system.py --seeds 0 1 --count 150 --time 0.25

Scene: the built-in deposit (pipelines/scenes/deposit.toml: linear law, restitution 0.3,
friction 0.5, dt = t_c/25, kn from the library's scales) of ``--count`` grains drawn from the
sample library (CT grains of the sample scan) for seed s, run for the same simulated time three
times:

- *exact*: every candidate pair checked, with the engine's cheap exact filters (bounding
  spheres, phi of the partner at the centre, node clusters, and the temporal-coherence proof of
  :mod:`lsdem.engine.coherence`);
- *gated*: the trained surrogate as a gate after those filters (audit 5 %, budget 1e-3);
- *shadow*: the gate with an audit of 100 %: every pair it calls safe is checked anyway, so the
  run is the exact one and the audit counts every contact the gate would have missed;
- *perturbed*: exact, with one grain moved by 1e-9 of its bounding radius at the start: the
  spread any perturbation leaves at the end of a chaotic settling run, the floor against which
  the gated run's differences are read.

Per run: packing fraction of the bed and mean coordination number at the end
(:func:`lsdem.analysis.measure`), the audit's misses, the skipped fraction of candidate pairs,
and the time per step of the whole step and of the narrow phase (the gate included). Then, at
the state reached, the narrow phase alone is timed interleaved, exact against gated.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import math
import time
from pathlib import Path

import numba
import numpy as np
from _machine import machine

import lsdem
from lsdem.analysis import measure
from lsdem.engine.simulation import Simulation
from lsdem.learned.surrogate import load_surrogate
from pipelines import builders as B
from pipelines.scene_spec import load_scene_file

ROOT = Path(__file__).resolve().parent.parent


def deposit_scene(library, library_path, count: int, seed: int):
    """The built-in deposit scene of ``count`` grains for ``seed`` (pipelines.builders rules)."""
    spec = load_scene_file(ROOT / "pipelines" / "scenes" / "deposit.toml", library=library_path)
    spec.sections["deposit"]["count"] = count
    spec.sections["deposit"]["seed"] = seed
    density = float(spec.material.get("density", 2650.0))
    sc = B.scales(library, density, spec.gravity)
    layout = B.deposit_layout(library, spec, sc)
    kn, _ = B.auto_stiffness(sc, layout.layers, math.sqrt(2.0 * sc.g * layout.drop_height))
    mat = B.material(spec, kn)
    scene = B.box_scene(layout, mat, spec.gravity, float(spec.sections["time_step"]["safety"]))
    return scene, (layout.lower, layout.upper)


class Timed:
    """Wall-clock of a simulation's narrow phase (gate + contact loop) over a run."""

    def __init__(self, sim):
        self.sim, self.seconds = sim, 0.0
        loop, gate = sim.contact_loop, sim.gate

        def timed_loop(spring_dt):
            t = time.perf_counter()
            loop(spring_dt)
            self.seconds += time.perf_counter() - t

        sim.contact_loop = timed_loop
        if gate is not None:
            decide = gate.decide

            def timed_decide(*a):
                t = time.perf_counter()
                decide(*a)
                self.seconds += time.perf_counter() - t

            gate.decide = timed_decide


def run(scene, packed, surrogate, duration, audit=None):
    if audit is not None:
        scene = dataclasses.replace(
            scene, options=dataclasses.replace(scene.options, surrogate_audit=audit, surrogate_miss_budget=0.999)
        )
    sim = Simulation(scene, packed, parallel=False, surrogate=surrogate)
    timer = Timed(sim)
    t = time.perf_counter()
    res = sim.run(duration)
    wall = time.perf_counter() - t
    m = measure(sim)
    return sim, {
        "steps": res.steps,
        "step_ms": 1e3 * wall / res.steps,
        "narrow_ms": 1e3 * timer.seconds / res.steps,
        "phi": m["packing_fraction"],
        "z": m["coordination"],
        "gate": res.surrogate,
    }


def perturbed(scene, packed):
    """The scene with its first grain moved by 1e-9 of its bounding radius along x."""
    parts = scene.particles
    position = parts.position.copy()
    position[0, 0] += 1e-9 * float(packed.bounding_radius[parts.shape_id[0]])
    return dataclasses.replace(scene, particles=dataclasses.replace(parts, position=position))


def narrow_phase_now(sim_exact, sim_gate, repeats=5):
    """Narrow phase per step at the state of ``sim_exact``, exact and gated (best of repeats)."""
    g = sim_gate
    st = sim_exact.state
    g.state.position[:] = st.position
    g.state.quaternion[:] = st.quaternion
    g.state.velocity[:] = st.velocity
    g.state.angular_momentum[:] = st.angular_momentum
    g.rebuild_neighbours(initial=True)
    g.compute_forces(spring_dt=0.0)  # one exact check of every pair
    sim_exact.rebuild_neighbours(initial=True)
    best = {"exact": np.inf, "gated": np.inf}
    for _ in range(repeats):
        for name, sim in (("exact", sim_exact), ("gated", g)):
            t = time.perf_counter()
            if sim.gate is not None:
                sim.gate.decide(
                    sim.state.position, sim.rot, sim.state.shape_id, sim.pair_i, sim.pair_j, sim.pairs.pair_skip
                )
            sim.contact_loop(sim.dt)
            best[name] = min(best[name], time.perf_counter() - t)
    skipped = int(g.pairs.pair_skip.sum())
    return best, skipped, len(g.pair_i)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--library", default=str(ROOT / "data_samples" / "sample_library.h5"))
    ap.add_argument("--surrogate", default=str(ROOT / "data_samples" / "sample_surrogate.npz"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--count", type=int, default=200)
    ap.add_argument("--time", type=float, default=0.3, help="simulated seconds of settling")
    args = ap.parse_args()
    lib = lsdem.ParticleLibrary.load(args.library)
    packed = lib.packed
    sur = load_surrogate(args.surrogate, packed)
    print(
        f"Machine: {machine(load=True)}; numba {numba.__version__}, {numba.get_num_threads()} thread(s); "
        f"{datetime.date.today()}"
    )
    print(
        f"Library {args.library} ({packed.n_shapes} shapes, {np.diff(packed.node_start).mean():.0f} nodes "
        f"per grain); surrogate threshold {sur.threshold:.3g}, delta {sur.delta:g} R_min; {args.count} grains, "
        f"{args.time} s of settling\n"
    )
    print(
        "| seed | run | steps | packing fraction | coordination | step ms | narrow phase ms | candidates skipped: "
        "proven apart + by the surrogate | audited | misses |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    rows = []
    for seed in args.seeds:
        scene, _ = deposit_scene(lib, args.library, args.count, seed)
        ex_sim, ex = run(scene, packed, None, args.time)
        gt_sim, gt = run(scene, packed, sur, args.time)
        _, sh = run(scene, packed, sur, args.time, audit=1.0)
        _, pt = run(perturbed(scene, packed), packed, None, args.time)
        rows.append((ex, gt, sh, pt))
        for name, r in (("exact", ex), ("gated", gt), ("shadow", sh), ("perturbed", pt)):
            g = r["gate"] or {}
            skipped = f"{g['proven_fraction']:.3f} + {g['skipped_fraction']:.3f}" if g else "-"
            print(
                f"| {seed} | {name} | {r['steps']} | {r['phi']:.4f} | {r['z']:.3f} | {r['step_ms']:.2f} | "
                f"{r['narrow_ms']:.2f} | {skipped} | {g.get('audited', '-')} | "
                f"{g.get('misses', '-')}{'' if g.get('active', True) else ' (switched off)'} |"
            )
        best, skipped, n_pairs = narrow_phase_now(ex_sim, gt_sim)
        print(
            f"|  | narrow phase at the end state, best of 5: exact {1e3 * best['exact']:.2f} ms, gated "
            f"{1e3 * best['gated']:.2f} ms ({skipped} of {n_pairs} pairs skipped) | | | | | | | | |"
        )
    d_phi = [abs(g["phi"] - e["phi"]) for e, g, _, _ in rows]
    d_z = [abs(g["z"] - e["z"]) for e, g, _, _ in rows]
    p_phi = [abs(p["phi"] - e["phi"]) for e, _, _, p in rows]
    p_z = [abs(p["z"] - e["z"]) for e, _, _, p in rows]
    same = all(sh["phi"] == e["phi"] and sh["z"] == e["z"] for e, _, sh, _ in rows)
    print(
        f"\nLargest |packing fraction difference| gated - exact {max(d_phi):.4f} (target 0.005); largest "
        f"|coordination difference| {max(d_z):.3f} (target 0.1); perturbed - exact: {max(p_phi):.4f} and "
        f"{max(p_z):.3f}; audit misses (5 %) {sum(g['gate']['misses'] for _, g, _, _ in rows)}; every "
        f"would-be miss (shadow runs, which {'equal' if same else 'DIFFER from'} the exact runs) "
        f"{sum(sh['gate']['misses'] for _, _, sh, _ in rows)}; narrow phase gated/exact "
        f"{np.mean([g['narrow_ms'] / e['narrow_ms'] for e, g, _, _ in rows]):.3f}, whole step "
        f"{np.mean([g['step_ms'] / e['step_ms'] for e, g, _, _ in rows]):.3f}"
    )


if __name__ == "__main__":
    main()
