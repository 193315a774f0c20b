"""``lsdem advise``: the cheapest resolution whose errors meet a target, on a library's own grains.

:func:`advise` runs a short version of the resolution study (:mod:`pipelines.resolution_study`,
whose module notes define the quantities and their references) on a sample of the library's
grains, each resolution with the contact at the deepest node and refined on the smooth surface
(``EngineOptions.contact_refinement``); :func:`suggest` picks the cheapest candidate (run time
per collision time) whose errors all meet the target, among the sampled ones (the engine's
default) and, shown beside it with :data:`REFINED_CAUTION`, among the refined ones; :func:`format_table` and :func:`plot_error_vs_time` show the measured table.
"""

from __future__ import annotations

import math

import numpy as np

from lsdem.errors import LsdemError

from .resolution_study import QUANTITIES, Row, library_grains, sweep

#: What ``lsdem advise`` says of the learned contact gate (``options.surrogate``), from the
#: measurements in BENCHMARKS.md ("Speed of real grains").
SURROGATE_ADVICE = (
    "contact surrogate (options.surrogate): not worth using. The pairs it may skip are separated ones; "
    "the exact loop dismisses those for 1.2-1.4 us each with 1000-3000 nodes per grain (coherence and "
    "node-cluster bounds, CT-like grains), less than the surrogate's 2.0 us, and pairs near contact are "
    "checked exactly either way; on non-convex grains the narrow phase with it costs 1.2-1.3 x the exact "
    "one. It could pay only where such pairs cost several times more to check "
    "(grains without node clusters, or far more nodes near each other)."
)


def pareto_front(cost, error) -> np.ndarray:
    """Indices of the points no other point beats in both cost and error, by increasing cost."""
    cost, error = np.asarray(cost, dtype=np.float64), np.asarray(error, dtype=np.float64)
    order = np.lexsort((error, cost))
    front, best = [], math.inf
    for i in order:
        if error[i] < best:
            front.append(int(i))
            best = error[i]
    return np.array(front, dtype=np.int64)


def worst_error(row: Row, quantities=QUANTITIES) -> float:
    """The largest of the errors of ``row`` over ``quantities`` (those it has)."""
    return max(float(row.errors[q]) for q in quantities if q in row.errors)


def suggest(rows: list, target: float, quantities=QUANTITIES, reference=None) -> Row | None:
    """The cheapest row (run time per collision time) whose errors all meet ``target``.

    The reference resolution itself is excluded for grains measured against it (its errors are
    zero by construction; ``reference`` is ``(cells, nodes, steps)``, and with a fourth number,
    the refinement, only that refinement's row is excluded). None if no row meets the target.
    """
    ref = None if reference is None else tuple(float(x) for x in reference)

    def is_reference(r):
        own = (r.cells, r.n_nodes, r.steps_per_tc, float(r.refinement))
        return ref is not None and own[: len(ref)] == ref

    ok = [r for r in rows if worst_error(r, quantities) <= target and not is_reference(r)]
    return min(ok, key=lambda r: (r.us_per_tc, worst_error(r, quantities))) if ok else None


def blocking(rows: list, target: float, quantities=QUANTITIES) -> dict:
    """The quantities no candidate brings to ``target``: ``{quantity: (smallest error, its row)}``."""
    out = {}
    for q in quantities:
        have = [r for r in rows if q in r.errors]
        if not have:
            continue
        best = min(have, key=lambda r: r.errors[q])
        if best.errors[q] > target:
            out[q] = (float(best.errors[q]), best)
    return out


#: Default target error of ``lsdem advise`` (fraction): what the candidate grids reach for every
#: contact quantity on scanned grains with the sampled contact (its pair force is grid-limited at
#: 14-16 % at D/20; refined, 4-8 %).
DEFAULT_TARGET = 0.2

#: Refinements ``lsdem advise`` measures every candidate with: the contact at the deepest node,
#: and refined on the smooth surface (docs/resolution.md); the reference takes the last.
REFINEMENTS = (0, 4)

#: What ``lsdem advise`` says of a refined candidate that meets the target for less run time
#: than the suggestion (sampled), from BENCHMARKS.md ("Contact geometry between the nodes").
REFINED_CAUTION = (
    "its overlaps differ from the sampled ones for the same poses, so a stiffness chosen for sampled overlaps "
    "must be checked when switching it on, and at the same resolution it costs about 2.5 x the sampled "
    "contact in a dense bed of angular grains"
)


def advise(
    library_path,
    grains: int = 3,
    target: float = DEFAULT_TARGET,
    seed: int = 0,
    cells=(10, 20),
    nodes=(100, 300, 1000),
    steps=(25, 50, 100),
    reference=(30, 2000, 200),
    orientations: int = 4,
    progress=None,
    refinements=REFINEMENTS,
) -> dict:
    """Short version of the study on ``grains`` grains of a library file.

    The candidate steps start at ``t_c/25``: coarser ones pass the restitution check but not
    the energy balance of a settling run (12 % at ``t_c/10`` in the study, 1.6 % at ``t_c/25``).
    The reference is the finest of the grid spacings and node counts (``reference``), against
    which the candidate resolutions ``cells x nodes x steps`` are measured (volume, inertia,
    distance, linear-law force and torque on a plane and in a pair, restitution), with the run
    time per grain-step of a dense cluster, once per contact refinement of ``refinements``; the
    reference's contacts take the last of them (the refined contact, by default: the closest to
    the smooth grain, so that the sampled candidates' errors include what their node sampling
    costs).

    Returns
    -------
    dict
        ``library``, ``grains`` (names), ``target``, ``reference``, ``rows`` (list of :class:`Row`),
        ``suggestion`` (the cheapest sampled :class:`Row` that meets the target, or None),
        ``refined_suggestion`` (the cheapest refined one, or None), ``laws`` (force errors of both
        laws), ``library_resolution`` (the library's median ``cells`` D/h and ``nodes``).
    """
    from lsdem import ParticleLibrary

    lib = ParticleLibrary.load(library_path)
    if not (isinstance(target, (int, float)) and math.isfinite(target) and target > 0):
        raise LsdemError(f"--target-error must be a positive number; got {target!r}")
    sample = library_grains(lib, grains, seed)
    table = lib.table()
    own = {
        "cells": float(np.median(table["equivalent_diameter"] / table["grid_spacing"])),
        "nodes": int(np.median(table["n_nodes"])),
    }
    result = sweep(
        "library",
        sample,
        cells,
        nodes,
        steps,
        reference=reference,
        orientations=orientations,
        collisions=1,
        cost_grains=64,
        progress=progress,
        refinement=int(refinements[-1]),
        candidate_refinements=refinements,
    )
    rows, ref = result["rows"], (*reference, refinements[-1])  # the reference's own row is not a candidate
    result.update(
        {
            "library": str(library_path),
            "grains": [g.name for g in sample],
            "target": float(target),
            "suggestion": suggest([r for r in rows if r.refinement == 0], target, reference=ref),
            "refined_suggestion": suggest([r for r in rows if r.refinement > 0], target, reference=ref),
            "library_resolution": own,
        }
    )
    return result


def format_table(rows: list, quantities=QUANTITIES) -> str:
    """A plain-text table of errors (per cent) and run time."""
    head = ["D/h", "nodes", "tc/dt", "refinement"] + list(quantities) + ["us/step", "us/tc", "kB/grain"]
    lines = ["  ".join(f"{h:>12}" for h in head)]
    for r in rows:
        cells = [f"{r.cells:g}", f"{r.n_nodes}", f"{r.steps_per_tc:g}", f"{r.refinement}"]
        cells += [f"{100 * r.errors[q]:.3g} %" for q in quantities]
        cells += [f"{r.us_per_step:.1f}", f"{r.us_per_tc:.0f}", f"{r.bytes_per_grain / 1024:.0f}"]
        lines.append("  ".join(f"{c:>12}" for c in cells))
    return "\n".join(lines)


def plot_error_vs_time(rows: list, path, quantities=QUANTITIES, title: str = "", suggestion: Row | None = None):
    """Error of each quantity against run time per collision time, Pareto front marked; PNG.

    The figure is a :class:`matplotlib.figure.Figure` built without pyplot, so drawing it selects
    no backend and leaves a notebook's inline plotting as it was.
    """
    from matplotlib.figure import Figure

    from lsdem.atomic import atomic_path

    n = len(quantities)
    ncol = 4
    nrow = math.ceil(n / ncol)
    fig = Figure(figsize=(3.2 * ncol, 2.7 * nrow), layout="tight")
    axes = fig.subplots(nrow, ncol, squeeze=False)
    cost = np.array([r.us_per_tc for r in rows])
    for k, q in enumerate(quantities):
        ax = axes[k // ncol, k % ncol]
        err = np.array([r.errors[q] for r in rows])
        cells = np.array([r.cells for r in rows])
        refined = np.array([r.refinement > 0 for r in rows])
        shown = err > 0  # zero: the reference's own grid (errors against it vanish), not plotted
        for c, marker in zip(sorted(set(cells)), "ovs^D"):
            for k, (fill, what) in enumerate((("C0", "sampled"), ("none", "refined"))):
                sel = (cells == c) & shown & (refined == bool(k))
                if sel.any():
                    ax.scatter(
                        cost[sel], err[sel], s=12, marker=marker, alpha=0.7, facecolors=fill,
                        edgecolors="C0" if k else None, label=f"D/h={c:g}, {what}",
                    )  # fmt: skip
        idx = np.flatnonzero(shown)
        if len(idx):
            front = idx[pareto_front(cost[idx], err[idx])]
            ax.plot(cost[front], err[front], "k-", lw=1, label="Pareto front")
        if suggestion is not None:
            ax.scatter(
                [suggestion.us_per_tc],
                [max(suggestion.errors[q], 1e-6)],
                s=60,
                facecolors="none",
                edgecolors="r",
                label="suggested",
            )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_title(q, fontsize=9)
        ax.tick_params(labelsize=7)
        if k % ncol == 0:
            ax.set_ylabel("error", fontsize=8)
        if k // ncol == nrow - 1:
            ax.set_xlabel("us per grain per t_c", fontsize=8)
    for k in range(n, nrow * ncol):
        axes[k // ncol, k % ncol].axis("off")
    axes[0, 0].legend(fontsize=6)
    if title:
        fig.suptitle(title, fontsize=10)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=80, format="png")
    return path


def save_table(result: dict, path) -> None:
    """Write an :func:`advise` result as JSON (rows and suggestion as :meth:`Row.as_dict`)."""
    import json

    from lsdem.atomic import atomic_path

    doc = {k: v for k, v in result.items() if k not in ("rows", "suggestion", "refined_suggestion")}
    doc["rows"] = [r.as_dict() for r in result["rows"]]
    for key in ("suggestion", "refined_suggestion"):
        best = result.get(key)
        doc[key] = best.as_dict() if best is not None else None
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(doc, indent=1, default=float))
