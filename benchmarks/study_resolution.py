"""Accuracy against run time: grid spacing, surface nodes and time step, for three kinds of grain.

Usage::

    NUMBA_NUM_THREADS=1 python benchmarks/study_resolution.py benchmarks/out/resolution
    NUMBA_NUM_THREADS=1 python benchmarks/study_resolution.py /tmp/res --quick    # about a minute

Writes ``study.json`` (every measurement, atomically), ``pareto_<kind>.png`` (error of every
quantity against run time, Pareto front marked), ``force_vs_nodes.png``, ``macro.png`` and
``accuracy_model.json`` (the compact table :mod:`lsdem.engine.accuracy` interpolates; copy it to
``lsdem/engine/data/`` to ship it) into the output folder, and prints the tables. With ``--merge
MODEL`` the table is that model with this study's part replaced: its ``kinds`` (the sampled
contact) without ``--refinement``, its ``refined`` section with it, so the shipped model keeps
both (``--merge lsdem/engine/data/accuracy_model.json``).

Grains: a sphere, a 3:1 prolate ellipsoid (closed-form references for mass and distance) and
``--ct-grains`` grains drawn from ``data_samples/sample_library.h5`` (every reference at the
finest resolution). Resolutions: ``D/h`` in 10, 20, 40; 100, 300, 1000, 3000 nodes; ``t_c/dt``
in 10, 25, 50, 100, 200. The measurements are those of :mod:`pipelines.resolution_study` (force and torque
with the linear law, the engine's default, and the volumetric law; restitution with the linear
law, eq. 1 damping, restitution 0.5). ``--refinement K`` measures every contact with
``options.contact_refinement = K`` (default 0: the deepest node, as sampled).

Macroscopic part (CT grains only, to fit a shared 2-core machine): ``--settle-grains`` grains
(200) drawn from the studied CT shapes, placed at random without overlap in a walled box 10 D50
wide (bounding spheres filling 30 % of the placement region), settling under gravity for 2
free-fall times of the placement height (the short protocol: most of the kinetic energy is gone,
the bed, about 2 D50 deep, is not fully at rest); linear law, kn from a 10 % D50 impact overlap
(the deposit scene's rule), restitution 0.3, friction 0.5, ``dt = t_c/25`` (the deposit scene's
defaults). The packing fraction is that of the lower half of the bed, one D50 from the side walls.
Combinations (D/h, nodes): (10, 100), (10, 300), (20, 100), (20, 300), (20, 1000), (40, 300),
the reference (40, 1000) (3000 nodes would take about 7 minutes a run here), and the reference
again with another placement seed (the packing's own scatter). Measured: packing fraction, mean
coordination, energy balance error, microseconds per grain-step. The energy
balance error against the time step is measured on a smaller settling run (``--energy-grains``,
60) at D/h = 20, 300 nodes, for every ``t_c/dt``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from _machine import machine  # noqa: E402

import lsdem  # noqa: E402
from lsdem import Material, Scene, TimeStep, Wall, pack, place_random  # noqa: E402
from lsdem.analysis import bed_region, coordination, packing_fraction  # noqa: E402
from lsdem.atomic import atomic_path  # noqa: E402
from lsdem.engine.scene import EngineOptions  # noqa: E402
from lsdem.engine.simulation import Simulation  # noqa: E402
from pipelines import resolution_study as S  # noqa: E402
from pipelines.advise import format_table, plot_error_vs_time  # noqa: E402

LIBRARY = HERE.parent / "data_samples" / "sample_library.h5"
GEOMETRY = ("volume", "inertia", "distance", "force_plane", "torque_plane", "force_pair", "torque_pair")


# ---------------------------------------------------------------------------------------- settling
def settle(models, n_grains, steps_per_tc, seed, duration_factor=2.0, refinement=0):
    """The short settling protocol of the module notes; returns its measures."""
    pk = pack(models)
    d = (6.0 * pk.volume / math.pi) ** (1.0 / 3.0)
    d50 = float(np.median(d))
    rb = float(pk.bounding_radius.max())
    width = max(10.0 * d50, 6.0 * rb)
    fill = float(np.mean(4.0 / 3.0 * math.pi * pk.bounding_radius**3)) * n_grains / 0.30
    height = fill / (width - 2 * rb) ** 2 + 2 * rb
    parts = place_random(
        pk.bounding_radius, n_grains, (0, 0, 0), (width, width, height), seed=seed, material="g", max_attempts=20000
    )
    g = 9.81
    v = math.sqrt(2 * g * height)
    m50 = 2650.0 * math.pi * d50**3 / 6.0
    kn = m50 * v * v / (0.1 * d50) ** 2
    mat = Material("g", density=2650.0, kn=kn, restitution=0.3, friction=0.5)
    scene = Scene(
        parts,
        (mat,),
        walls=(Wall("box", "g", lower=(0, 0, 0), upper=(width, width, 3 * height)),),
        gravity=(0, 0, -g),
        time_step=TimeStep(safety=1.0 / steps_per_tc),
        options=EngineOptions(overlap_tolerance=0.2, contact_refinement=refinement),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sim = Simulation(scene, pk, parallel=False)
        duration = duration_factor * math.sqrt(2 * height / g)
        t0 = time.perf_counter()
        res = sim.run(duration)
        wall = time.perf_counter() - t0
    st = sim.state
    _, upper = bed_region(pk, st.position, st.quaternion, st.shape_id)
    # the lower half of the bed, one D50 from the side walls
    lo = np.array([d50, d50, 0.0])
    hi = np.array([width - d50, width - d50, max(0.5 * upper[2], d50)])
    phi = packing_fraction(pk, st.position, st.quaternion, st.shape_id, lo, hi)
    z = coordination(sim.contacts(), st.n)["mean"]
    return {
        "packing_fraction": float(phi),
        "coordination": float(z),
        "energy_error": float(abs(res.energy.relative_error)),
        "steps": int(res.steps),
        "us_per_step": 1e6 * wall / (res.steps * n_grains),
        "wall_s": wall,
        "bed_height_d50": float(upper[2] / d50),
    }


def macroscopic(grains, combos, reference, n_grains, say, refinement=0):
    out = []
    for c, n in list(combos) + [tuple(reference)]:
        models = [S.build_model(g, c, n, seed=0) for g in grains]
        r = settle(models, n_grains, 25, seed=1, refinement=refinement)
        r.update({"cells": c, "n_nodes": n, "seed": 1})
        out.append(r)
        say(
            f"settle D/h={c} n={n}: phi {r['packing_fraction']:.4f} Z {r['coordination']:.3f} "
            f"E err {100 * r['energy_error']:.2f} % {r['us_per_step']:.1f} us/grain-step ({r['wall_s']:.0f} s)"
        )
    models = [S.build_model(g, reference[0], reference[1], seed=0) for g in grains]
    r = settle(models, n_grains, 25, seed=2, refinement=refinement)
    r.update({"cells": reference[0], "n_nodes": reference[1], "seed": 2})
    out.append(r)
    say(f"settle reference, seed 2: phi {r['packing_fraction']:.4f} Z {r['coordination']:.3f}")
    ref = out[-2]
    for r in out:
        r["packing_fraction_error"] = abs(r["packing_fraction"] / ref["packing_fraction"] - 1.0)
        r["coordination_error"] = abs(r["coordination"] / ref["coordination"] - 1.0)
    return out


def energy_vs_dt(grains, steps, n_grains, cells, nodes, say, refinement=0):
    models = [S.build_model(g, cells, nodes, seed=0) for g in grains]
    out = []
    for s in steps:
        r = settle(models, n_grains, s, seed=3, refinement=refinement)
        r.update({"steps_per_tc": s, "cells": cells, "n_nodes": nodes})
        out.append(r)
        say(f"energy t_c/dt={s}: {100 * r['energy_error']:.3f} % ({r['wall_s']:.0f} s)")
    return out


# ---------------------------------------------------------------------------------------- model
def error_model(results: dict, macro: list, refinement: int = 0, merge: Path | None = None) -> dict:
    """The compact table :mod:`lsdem.engine.accuracy` interpolates: its ``kinds`` (sampled
    contact), or with ``refinement > 0`` its ``refined`` section; ``merge``: a model file whose
    other part is kept."""
    kinds = {}
    for kind, res in results.items():
        rows = res["rows"]
        cells = sorted({r.cells for r in rows})
        nodes = sorted({r.n_nodes for r in rows})
        steps = sorted({r.steps_per_tc for r in rows})
        table = {q: np.zeros((len(cells), len(nodes))) for q in GEOMETRY}
        rest = np.zeros((len(cells), len(nodes), len(steps)))
        for r in rows:
            i, j, k = cells.index(r.cells), nodes.index(r.n_nodes), steps.index(r.steps_per_tc)
            for q in GEOMETRY:
                table[q][i, j] = r.errors[q]
            rest[i, j, k] = r.errors["restitution"]
        kinds[kind] = {
            "reference": res["reference"],
            "analytic": kind != "ct",
            "cells": cells,
            "nodes": nodes,
            "steps_per_tc": steps,
            **{q: table[q].tolist() for q in GEOMETRY},
            "restitution": rest.tolist(),
        }
    part = {
        "date": datetime.date.today().isoformat(),
        "machine": machine(load=True),
        "source": "benchmarks/study_resolution.py" + (f" --refinement {refinement}" if refinement else ""),
        "overlap": S.OVERLAP,
        "law": "linear",
        "kinds": kinds,
    }
    model = json.loads(merge.read_text()) if merge is not None else {"version": 1}
    if refinement:
        model["refined"] = {"refinement": int(refinement), **part}
    else:
        model.update(part)
    return model


# ---------------------------------------------------------------------------------------- plots
def plot_force_vs_nodes(results, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = list(results)
    fig, axes = plt.subplots(2, len(kinds), figsize=(3.3 * len(kinds), 5.2), squeeze=False)
    for col, kind in enumerate(kinds):
        res = results[kind]
        for row, law in enumerate(("linear", "volumetric")):
            ax = axes[row, col]
            table = res["laws"][law]
            cells = sorted({float(k.split("/")[0]) for k in table})
            for c, colour in zip(cells, ("C0", "C1", "C2", "C3")):
                keys = sorted((k for k in table if float(k.split("/")[0]) == c), key=lambda k: int(k.split("/")[1]))
                n = np.array([int(k.split("/")[1]) for k in keys])
                f = np.array([max(table[k]["force_pair"], 1e-6) for k in keys])
                t = np.array([max(table[k]["torque_pair"], 1e-6) for k in keys])
                ax.plot(n, f, "o-", color=colour, ms=3, label=f"force D/h={c:g}")
                ax.plot(n, t, "s--", color=colour, ms=3, label=f"torque D/h={c:g}")
            ax.plot(n, f[1] * n[1] / n, "k:", lw=1, label="1/N")  # through the finest grid at 300 nodes
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_title(f"{kind}, {law}: pair", fontsize=9)
            ax.tick_params(labelsize=7)
            ax.set_xlabel("nodes per grain", fontsize=8)
            if col == 0:
                ax.set_ylabel("error", fontsize=8)
    axes[0, 0].legend(fontsize=5)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=80, format="png")
    plt.close(fig)


def plot_macro(macro, energy, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(10, 3))
    ref = [m for m in macro if m["seed"] == 2][0]
    main = [m for m in macro if m["seed"] == 1]
    for q, ax in zip(("packing_fraction_error", "coordination_error"), axes[:2]):
        for m in main:
            if m[q] == 0:  # the reference itself
                continue
            ax.scatter(m["us_per_step"], max(m[q], 1e-5), s=15)
            ax.annotate(f"{m['cells']:g}/{m['n_nodes']}", (m["us_per_step"], max(m[q], 1e-5)), fontsize=6)
        ax.axhline(max(ref[q], 1e-5), color="k", ls=":", lw=1, label="another seed (scatter)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("us per grain-step", fontsize=8)
        ax.set_title(q.replace("_", " ") + " (D/h / nodes)", fontsize=8)
        ax.legend(fontsize=6)
    s = [e["steps_per_tc"] for e in energy]
    axes[2].loglog(s, [max(e["energy_error"], 1e-7) for e in energy], "o-")
    axes[2].set_xlabel("t_c / dt", fontsize=8)
    axes[2].set_title("energy balance error, settling", fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=80, format="png")
    plt.close(fig)


def study_grains(n_ct):
    lib = lsdem.ParticleLibrary.load(LIBRARY)
    return {
        "sphere": [S.sphere_grain()],
        "ellipsoid": [S.ellipsoid_grain(3.0)],
        "ct": S.library_grains(lib, n_ct, seed=0),
    }


def recost(out, say):
    """Run time per grain-step of every (kind, D/h, nodes) again, as :func:`pipelines.resolution_study.sweep`
    measures it (first grain of the kind, lattice from the reference's touching distances)."""
    path = out / "study.json"
    doc = json.loads(path.read_text())
    kinds = study_grains(len(doc["grains"]["ct"]))
    for kind, res in doc["results"].items():
        grain = kinds[kind][0]
        ref = res["reference"]
        ref_model = S.build_model(grain, ref[0], ref[1], seed=1)
        conf = S.configurations(grain, ref_model, 8, seed=0)
        lattice = float(np.median(np.linalg.norm(conf.pair_x, axis=1)))
        cost = {}
        for r in res["rows"]:
            key = (r["cells"], r["n_nodes"])
            if key not in cost:
                cost[key] = S.cluster_cost(S.build_model(grain, key[0], key[1], seed=0), lattice)
                say(f"{kind} D/h={key[0]:g} n={key[1]}: {cost[key]:.2f} us/grain-step")
            r["us_per_step"] = cost[key]
            r["us_per_tc"] = cost[key] * r["steps_per_tc"]
    doc["cost_measured"] = {"date": datetime.date.today().isoformat(), "machine": machine(load=True), "grains": 125}
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(doc, indent=1, default=float))
    results = {k: {**r, "rows": [_row(x) for x in r["rows"]]} for k, r in doc["results"].items()}
    plots(results, doc["macroscopic"], doc["energy_vs_dt"], out)


def plots(results, macro, energy, out):
    for kind, res in results.items():
        plot_error_vs_time(res["rows"], out / f"pareto_{kind}.png", title=f"{kind}: error against run time")
    plot_force_vs_nodes(results, out / "force_vs_nodes.png")
    if macro:
        plot_macro(macro, energy, out / "macro.png")


def _row(d: dict) -> S.Row:
    return S.Row(
        d["grain"],
        d["cells"],
        d["n_nodes"],
        d["steps_per_tc"],
        d["errors"],
        d["us_per_step"],
        d["bytes_per_grain"],
        d.get("refinement", 0),
    )


# ---------------------------------------------------------------------------------------- markdown
def markdown(doc: dict, steps_per_tc: float = 25.0) -> str:
    """Markdown tables of a study.json: per kind at ``steps_per_tc``, restitution against the
    time step, the force errors of both laws, and the macroscopic part."""
    pct = lambda v: f"{100 * v:.2g}"  # noqa: E731
    out = []
    for kind, res in doc["results"].items():
        out.append(
            f"\n**{kind}** (reference D/h, nodes, t_c/dt = {tuple(res['reference'])}; errors in %; "
            f"t_c/dt = {steps_per_tc:g} for the restitution)\n"
        )
        out.append(
            "| D/h | nodes | volume | inertia | distance | F plane | T plane | F pair | T pair | restitution "
            "| us/grain-step | kB/grain |"
        )
        out.append("| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
        for r in res["rows"]:
            if r["steps_per_tc"] != steps_per_tc:
                continue
            e = r["errors"]
            out.append(
                f"| {r['cells']:g} | {r['n_nodes']} | "
                + " | ".join(pct(e[q]) for q in S.QUANTITIES)
                + f" | {r['us_per_step']:.0f} | {r['bytes_per_grain'] / 1024:.0f} |"
            )
    out.append("\n**Restitution error (%) against t_c/dt** (D/h = 20)\n")
    steps = sorted({r["steps_per_tc"] for r in next(iter(doc["results"].values()))["rows"]})
    out.append("| grain | nodes | " + " | ".join(f"t_c/{s:g}" for s in steps) + " |")
    out.append("| --- | ---: |" + " ---: |" * len(steps))
    for kind, res in doc["results"].items():
        for n in sorted({r["n_nodes"] for r in res["rows"]}):
            vals = {
                r["steps_per_tc"]: r["errors"]["restitution"]
                for r in res["rows"]
                if r["cells"] == 20 and r["n_nodes"] == n
            }
            if vals:
                out.append(f"| {kind} | {n} | " + " | ".join(pct(vals[s]) for s in steps) + " |")
    out.append("\n**Pair force / pair torque error (%), linear and volumetric law**\n")
    out.append("| grain | D/h | nodes | linear F | linear T | volumetric F | volumetric T |")
    out.append("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for kind, res in doc["results"].items():
        lin, vol = res["laws"]["linear"], res["laws"].get("volumetric", {})
        for key in sorted(lin, key=lambda k: (float(k.split("/")[0]), int(k.split("/")[1]))):
            c, n = key.split("/")
            v = vol.get(key, {})
            out.append(
                f"| {kind} | {c} | {n} | {pct(lin[key]['force_pair'])} | {pct(lin[key]['torque_pair'])} | "
                f"{pct(v.get('force_pair', float('nan')))} | {pct(v.get('torque_pair', float('nan')))} |"
            )
    if doc.get("macroscopic"):
        out.append(
            "\n**Settling of CT grains** (errors against the reference, seed 1; seed 2 is the reference's "
            "own scatter)\n"
        )
        out.append(
            "| D/h | nodes | seed | packing fraction | error % | coordination | error % | energy balance % "
            "| us/grain-step |"
        )
        out.append("| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
        for m in doc["macroscopic"]:
            out.append(
                f"| {m['cells']:g} | {m['n_nodes']} | {m['seed']} | {m['packing_fraction']:.4f} | "
                f"{pct(m['packing_fraction_error'])} | {m['coordination']:.3f} | "
                f"{pct(m['coordination_error'])} | "
                f"{pct(m['energy_error'])} | {m['us_per_step']:.1f} |"
            )
        out.append("\n**Energy balance error of a settling run against t_c/dt** (D/h = 20, 300 nodes)\n")
        out.append("| t_c/dt | " + " | ".join(f"{e['steps_per_tc']:g}" for e in doc["energy_vs_dt"]) + " |")
        out.append("| --- |" + " ---: |" * len(doc["energy_vs_dt"]))
        out.append("| error % | " + " | ".join(f"{100 * e['energy_error']:.3g}" for e in doc["energy_vs_dt"]) + " |")
    return "\n".join(out)


# ---------------------------------------------------------------------------------------- main
def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("output", type=Path, help="Folder for study.json, the plots and accuracy_model.json.")
    ap.add_argument("--quick", action="store_true", help="Fewer resolutions and grains (about a minute).")
    ap.add_argument("--ct-grains", type=int, default=4)
    ap.add_argument("--settle-grains", type=int, default=200)
    ap.add_argument("--energy-grains", type=int, default=60)
    ap.add_argument(
        "--merge",
        type=Path,
        default=None,
        help="An accuracy model whose other part (sampled or refined) the written one keeps.",
    )
    ap.add_argument("--skip-macro", action="store_true")
    ap.add_argument(
        "--refinement",
        type=int,
        default=0,
        help="options.contact_refinement of every contact measured (0: the deepest node, as sampled).",
    )
    ap.add_argument("--markdown", action="store_true", help="Print the markdown tables of OUTPUT/study.json and stop.")
    ap.add_argument("--replot", action="store_true", help="Redraw the plots from OUTPUT/study.json and stop.")
    ap.add_argument(
        "--recost",
        action="store_true",
        help="Measure the run time per grain-step again (dense clusters) into OUTPUT/study.json, then "
        "redraw the plots.",
    )
    args = ap.parse_args(argv)
    if args.markdown:
        print(markdown(json.loads((args.output / "study.json").read_text())))
        return
    if args.recost:
        recost(args.output, lambda msg: print(msg, flush=True))
        return
    if args.replot:
        doc = json.loads((args.output / "study.json").read_text())
        results = {k: {**r, "rows": [_row(x) for x in r["rows"]]} for k, r in doc["results"].items()}
        plots(results, doc["macroscopic"], doc["energy_vs_dt"], args.output)
        return
    t_start = time.perf_counter()

    def say(msg):
        print(f"[{time.perf_counter() - t_start:6.0f} s] {msg}", flush=True)

    if args.quick:
        cells, nodes, steps, reference = (10, 20), (100, 300), (10, 50), (30, 1000, 100)
        orientations, collisions, n_ct = 3, 1, min(args.ct_grains, 2)
        settle_n, energy_n = min(args.settle_grains, 30), min(args.energy_grains, 20)
        combos, macro_ref = [(10, 100), (20, 300)], (30, 1000)
    else:
        cells, nodes, steps, reference = S.CELLS, S.NODES, S.STEPS, None
        orientations, collisions, n_ct = 8, 2, args.ct_grains
        settle_n, energy_n = args.settle_grains, args.energy_grains
        combos = [(10, 100), (10, 300), (20, 100), (20, 300), (20, 1000), (40, 300)]
        macro_ref = (40, 1000)
    kinds = study_grains(n_ct)
    ct = kinds["ct"]
    results = {}
    for kind, grains in kinds.items():
        results[kind] = S.sweep(
            kind,
            grains,
            cells,
            nodes,
            steps,
            reference=reference,
            orientations=orientations,
            collisions=collisions,
            progress=say,
            refinement=args.refinement,
        )
        print(f"\n## {kind} (reference {results[kind]['reference']})\n")
        print(format_table(results[kind]["rows"]))
    macro, energy = [], []
    if not args.skip_macro:
        macro = macroscopic(ct, combos, macro_ref, settle_n, say, args.refinement)
        energy = energy_vs_dt(ct, steps, energy_n, 20, 300, say, args.refinement)
    out = args.output
    out.mkdir(parents=True, exist_ok=True)
    model = error_model(results, macro, args.refinement, args.merge)
    doc = {
        "date": datetime.date.today().isoformat(),
        "machine": machine(load=True),
        "numba_threads": os.environ.get("NUMBA_NUM_THREADS", "default"),
        "quick": args.quick,
        "contact_refinement": args.refinement,
        "seconds": time.perf_counter() - t_start,
        "grains": {k: [g.name for g in v] for k, v in kinds.items()},
        "results": {
            k: {**{kk: vv for kk, vv in r.items() if kk != "rows"}, "rows": [x.as_dict() for x in r["rows"]]}
            for k, r in results.items()
        },
        "macroscopic": macro,
        "energy_vs_dt": energy,
    }
    for name, data in (("study.json", doc), ("accuracy_model.json", model)):
        with atomic_path(out / name) as tmp:
            tmp.write_text(json.dumps(data, indent=1, default=float))
    plots(results, macro, energy, out)
    if macro:
        print("\n## macroscopic (CT grains)\n")
        for m in macro:
            print(
                f"D/h {m['cells']:>4} nodes {m['n_nodes']:>5} seed {m['seed']}: phi {m['packing_fraction']:.4f} "
                f"({100 * m['packing_fraction_error']:.2f} %) Z {m['coordination']:.3f} "
                f"({100 * m['coordination_error']:.2f} %) energy {100 * m['energy_error']:.2f} % "
                f"{m['us_per_step']:.1f} us/grain-step"
            )
        for e in energy:
            print(f"t_c/dt {e['steps_per_tc']:>4}: energy balance error {100 * e['energy_error']:.3f} %")
    say(f"done; outputs in {out}")


if __name__ == "__main__":
    main()
