"""The energy ledger of an element test's consolidation, step by step: where the energy it does
not account for is made.

Usage::

    python benchmarks/consolidation_ledger.py [--count 161] [--steps 60000] [--refinement 0]
        [--law linear]

The consolidation of the triaxial template (``pipelines/scenes/triaxial.toml``: a periodic cell
of sample grains compacted without friction from a solid fraction of 0.15 to 100 kPa by the
stress servo) is run one step at a time on one thread. Every ``--steps / 6`` steps it prints the
ledger's balance error beside the cell's work, the damping's dissipation, the stored energies,
the mean stress and the contacts. At the end it splits the change of the balance error between
the steps where the number of contacts (patches) changed and the others. A law derived from a
potential (``--law volumetric``) closes the balance; what a per-patch law (linear, Hertz) leaves
is work done by the law in the dense packing.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import warnings
from pathlib import Path

import numba
import numpy as np
from _machine import machine

from lsdem import ParticleLibrary
from lsdem.engine.simulation import Simulation

ROOT = Path(__file__).resolve().parents[1]


def consolidation(count: int, law: str, refinement: int) -> Simulation:
    """The triaxial template's consolidation of ``count`` sample grains under ``law``."""
    from pipelines import builders as B
    from pipelines import element_phases as E
    from pipelines.scene_spec import read_scene_table, spec_from_dict

    library_path = ROOT / "data_samples" / "sample_library.h5"
    path = ROOT / "pipelines" / "scenes" / "triaxial.toml"
    table = read_scene_table(path)
    table["specimen"]["count"] = count
    table["material"]["normal_law"] = law
    spec = spec_from_dict(table, path, library_path)
    library = ParticleLibrary.load(library_path)
    setup = B.setup(spec, E.specimen_library(spec, library), E.cell_layout, stiffness=E.stiffness)
    scene = E.consolidation_scene(setup)
    scene = dataclasses.replace(scene, options=dataclasses.replace(scene.options, contact_refinement=refinement))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a refined per-node law is warned of; measured on purpose
        return Simulation(scene, setup.library.packed, parallel=False)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=161, help="grains (161: the smallest cell the template accepts)")
    ap.add_argument("--steps", type=int, default=60000)
    ap.add_argument("--refinement", type=int, default=0, help="options.contact_refinement")
    ap.add_argument("--law", default="linear", choices=["linear", "hertz", "volumetric"])
    args = ap.parse_args()
    numba.set_num_threads(1)
    sim = consolidation(args.count, args.law, args.refinement)
    balance = np.zeros(args.steps)
    contacts = np.zeros(args.steps, np.int64)
    print(
        f"\n## Consolidation ledger: {args.count} sample grains, {args.law} law, contact_refinement "
        f"{args.refinement}, {args.steps} steps ({machine()}, {datetime.date.today()})\n"
    )
    print("| step | balance error (J) | cell work (J) | damping (J) | elastic (J) | kinetic (J) | p (Pa) | contacts |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    every = max(1, args.steps // 6)
    for s in range(args.steps):
        sim.step(1)
        e = sim.energy()
        balance[s] = e.balance_error
        contacts[s] = sim.contact_count()
        if (s + 1) % every == 0 or s + 1 == args.steps:
            print(
                f"| {s + 1} | {e.balance_error:.3g} | {e.work_cell:.3g} | {e.dissipated_damping:.3g} | "
                f"{e.elastic_normal:.3g} | {e.kinetic:.3g} | {np.trace(sim.stress()) / 3:.3g} | {contacts[s]} |"
            )
    change = np.diff(balance)
    changed = np.diff(contacts) != 0
    print(
        f"\nbalance error / cell work at the end: {balance[-1] / max(sim.energy().work_cell, 1e-300):.3f}; "
        f"of its change, {change[changed].sum():.3g} J on the {np.count_nonzero(changed)} steps where the "
        f"number of contacts changed and {change[~changed].sum():.3g} J on the other {np.count_nonzero(~changed)}"
    )


if __name__ == "__main__":
    main()
