"""The learned contact surrogate at the pair level: misses, skipped pairs, cost, regression heads.

Usage::

    python -m ml.train_surrogate data_samples/sample_library.h5 -o data_samples/sample_surrogate.npz
    NUMBA_NUM_THREADS=1 python benchmarks/bench_surrogate.py     # every section (about 6 min)
    python benchmarks/bench_surrogate.py --sections gate timing  # some of them

Held-out data (never seen in training or calibration): a deposit of 200 library grains with
another seed (3) than the training (1) and calibration (2) deposits, settling then compressed
by 2 % (every particle pair of the neighbour list at 15 states), and 10000 pairs sampled with
another seed (100). Both are cached in ``benchmarks/out/cache``.

Sections (markdown on stdout):

- ``gate``: at the calibrated threshold, the miss rate (contacts, gap < 0, called safe) with its
  exact 95 % upper bound, the misses among ``gap < delta``, the skipped fraction of the candidate
  pairs (bounding spheres overlapping) and the largest possible (pairs with ``gap >= delta``);
- ``timing``: microseconds per candidate pair, one thread, on the last (compressed) state of the
  held-out deposit: (a) the surrogate kernel, (b) the engine's narrow phase on the pairs that are
  not in contact (what its proven rejections cost: bounding spheres, phi of the partner at the
  centre, cluster bounds), (c) the narrow phase on every candidate pair, (d) on the pairs in
  contact, (e) on the pairs the gate skips (what it saves); and the narrow phase with the gate in
  front (kernel on every pair plus the exact check of the pairs it does not skip);
- ``regression``: the study heads (:class:`ml.surrogate.ContactRegressor`, trained on the
  training data's contacts): overlap error binned by overlap, normal angle error, contact point
  error, on the held-out contacts;
- ``collision``: two-body collisions (orientations frozen, linear elastic law, no damping)
  integrated with forces from the exact oracle and from the regression heads; the ratio of the
  final to the initial energy.
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import time
from pathlib import Path

import numpy as np
from _machine import machine

import lsdem
from lsdem.engine import contact as C
from lsdem.engine.pair_gap import pair_gap
from lsdem.learned.surrogate import gate_arrays, gate_kernel, load_surrogate
from ml.contact_data import (
    COMPRESSED,
    SETTLING,
    DepositConfig,
    PairSet,
    concat,
    harvest_deposit,
    random_poses,
    sample_pairs,
)
from ml.surrogate import gap_ratio, gate_metrics, predict_contact, train_regressor
from ml.train_surrogate import kernel_probability

ROOT = Path(__file__).resolve().parent.parent
CACHE = ROOT / "benchmarks" / "out" / "cache"
LIBRARY = ROOT / "data_samples" / "sample_library.h5"
SURROGATE = ROOT / "data_samples" / "sample_surrogate.npz"
TEST_SEED = 3


def cached(name, make, packed):
    path = CACHE / name
    if path.is_file():
        return PairSet.load(path, packed)
    data = make()
    data.save(path)
    return data


def held_out(packed, with_sim=False):
    """The held-out deposit (and its simulation, rebuilt when asked) and sampled pairs."""
    config = DepositConfig(n_grains=200, seed=TEST_SEED)
    sim = None
    path = CACHE / f"surrogate_test_deposit_{TEST_SEED}.npz"
    if with_sim or not path.is_file():
        dep, sim = harvest_deposit(packed, config, return_simulation=True)
        dep.save(path)
    else:
        dep = PairSet.load(path, packed)
    sampled = cached("surrogate_test_sampled_100.npz", lambda: sample_pairs(packed, 10000, seed=100), packed)
    return dep, sampled, sim


def section_gate(args, packed, sur):
    dep, sampled, _ = held_out(packed)
    print(f"\n### Gate at the calibrated threshold {sur.threshold:.4g} (delta = {sur.delta} min(R_A, R_B))\n")
    print(
        "| held-out data | pairs | candidates | contacts | misses | miss rate | 95 % upper bound | "
        "misses, gap < delta | skipped of candidates | skippable (gap >= delta) |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    rows = [
        ("deposit, settling states", dep.subset(dep.source == SETTLING)),
        ("deposit, compressed states", dep.subset(dep.source == COMPRESSED)),
        ("deposit, all 15 states", dep),
        ("sampled pairs", sampled),
    ]
    deepest = []
    for label, data in rows:
        p = kernel_probability(sur, data)
        m = gate_metrics(p, data, packed.bounding_radius, sur.threshold, sur.delta)
        missed = (p < sur.threshold) & data.contact
        if missed.any():
            rmin = np.minimum(packed.bounding_radius[data.shape_a], packed.bounding_radius[data.shape_b])
            deepest.append(f"{label}: {float((data.overlap[missed] / rmin[missed]).max()):.2g}")
        print(
            f"| {label} | {m['n_pairs']} | {m['n_candidates']} | {m['n_contacts']} | {m['misses']} | "
            f"{m['miss_rate']:.2e} | {m['miss_rate_upper95']:.2e} | {m['misses_near']} of {m['n_near']} | "
            f"{m['skipped']:.1%} | {m['skippable']:.1%} |"
        )
    if deepest:
        print("\nDeepest missed contact, overlap / min(R_A, R_B): " + "; ".join(deepest) + ".")
    cal = sur.metadata.get("calibration", {})
    if cal:
        print(
            f"\nCalibration deposit (seed 2): {cal['n_contacts']} contacts, {cal['misses']} misses by construction, "
            f"skipped {cal['skipped']:.1%} of {cal['n_candidates']} candidates."
        )
    # where the skipped fraction is lost: probabilities of the skippable pairs
    data = concat([dep, sampled])
    p = kernel_probability(sur, data)
    g = gap_ratio(data, packed.bounding_radius)
    cand = data.spheres_overlap
    print("\nSkipped fraction of candidates by true gap (all held-out data):\n")
    print("| gap / min(R_A, R_B) | candidates | skipped |")
    print("|---|---:|---:|")
    edges = [-np.inf, 0.0, sur.delta, 0.05, 0.1, 0.2, 0.4, np.inf]
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = cand & (g >= lo) & (g < hi)
        if m.any():
            print(f"| [{lo:g}, {hi:g}) | {int(m.sum())} | {np.mean(p[m] < sur.threshold):.1%} |")


def _interleaved(calls, repeats):
    """Best time of each callable over ``repeats`` rounds that run every callable once in turn
    (a load change on a shared machine then hits every variant alike)."""
    for f in calls.values():
        f()  # warm up / compile
    best = {k: np.inf for k in calls}
    for _ in range(repeats):
        for k, f in calls.items():
            t = time.perf_counter()
            f()
            best[k] = min(best[k], time.perf_counter() - t)
    return best


def section_timing(args, packed, sur):
    _, _, sim = held_out(packed, with_sim=True)
    sim.parallel = False
    st = sim.state
    n = st.n
    pair_i, pair_j = sim.pair_i, sim.pair_j
    particle = pair_j < n
    reach = sim.radius[pair_i] + np.where(particle, sim.radius[np.minimum(pair_j, n - 1)], 0.0)
    d = np.linalg.norm(st.position[pair_i] - st.position[np.minimum(pair_j, n - 1)], axis=1)
    cand = particle & (d < reach)
    sim.pairs.pair_skip[:] = False
    sim.contact_loop(sim.dt)  # current outputs: which pairs touch
    touching = sim.pairs.out_e[:, C.E_PATCHES] > 0
    arrays = gate_arrays(sur)
    exact = ~cand
    out = np.empty(len(pair_i))
    gate_kernel(*arrays, st.position, sim.rot, st.shape_id, pair_i, pair_j, exact, out)
    skip = cand & (out < sur.threshold)
    subsets = {"all": cand, "free": cand & ~touching, "touch": cand & touching, "kept": cand & ~skip, "skipped": skip}
    masks = {k: ~v for k, v in subsets.items()}

    def loop(k):
        def f():
            sim.pairs.pair_skip[:] = masks[k]
            sim.contact_loop(sim.dt)

        return f

    calls = {k: loop(k) for k in subsets}
    calls["gate"] = lambda: gate_kernel(*arrays, st.position, sim.rot, st.shape_id, pair_i, pair_j, exact, out)
    best = _interleaved(calls, args.repeats)
    sim.pairs.pair_skip[:] = False
    count = {k: int(v.sum()) for k, v in subsets.items()}
    nc = count["all"]
    missed = int((skip & touching).sum())

    def row(label, key, pairs):
        print(f"| {label} | {best[key] / max(pairs, 1) * 1e6:.2f} | {pairs} | {best[key] * 1e6:.0f} |")

    print(
        f"\n### Cost per candidate pair (held-out deposit, last compressed state: {n} grains, {nc} candidate "
        f"particle pairs, {count['touch']} touching; 1 thread, best of {args.repeats} interleaved rounds)\n"
    )
    print("| what | us per pair | pairs | us total |")
    print("|---|---:|---:|---:|")
    row("(a) surrogate kernel", "gate", nc)
    row("(b) narrow phase, pairs not in contact (cheap exact rejections)", "free", count["free"])
    row("(c) narrow phase, every candidate pair", "all", nc)
    row("(d) narrow phase, pairs in contact", "touch", count["touch"])
    row("(e) narrow phase, the pairs the gate skips (what it saves)", "skipped", count["skipped"])
    print(
        f"| gate + exact check of the {count['kept']} pairs not skipped | "
        f"{(best['gate'] + best['kept']) / nc * 1e6:.2f} | {nc} | {(best['gate'] + best['kept']) * 1e6:.0f} |"
    )
    print(
        f"\nSkipped {count['skipped'] / nc:.1%} of the candidates here ({missed} of them touching); narrow phase "
        f"with the gate / without: {(best['gate'] + best['kept']) / best['all']:.2f}; break-even kernel cost "
        f"{best['skipped'] / nc * 1e6:.2f} us per candidate pair."
    )


def _regression_data(packed):
    sampled = cached("surrogate_train_sampled_0.npz", lambda: sample_pairs(packed, 30000, seed=0), packed)
    dep = cached(
        "surrogate_train_deposit_1.npz", lambda: harvest_deposit(packed, DepositConfig(n_grains=200, seed=1)), packed
    )
    return concat([sampled, dep])


def section_regression(args, packed, sur, model=None):
    train = _regression_data(packed)
    if model is None:
        model = train_regressor(train, packed, epochs=args.epochs, seed=0)
    dep, sampled, _ = held_out(packed)
    rows = [("held-out deposit contacts", dep), ("held-out sampled contacts", sampled)]
    print(f"\n### Regression heads on held-out contacts (trained on {int(train.contact.sum())} contacts)\n")
    for label, data in rows:
        c = data.subset(data.contact & np.isfinite(data.normal).all(axis=1))
        pred = predict_contact(model, c, packed)
        rmin = np.minimum(packed.bounding_radius[c.shape_a], packed.bounding_radius[c.shape_b])
        ratio = c.overlap / rmin
        err = (pred["overlap"] - c.overlap) / rmin
        angle = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", pred["normal"], c.normal), -1, 1)))
        perr = np.linalg.norm(pred["point"] - c.point, axis=1) / rmin
        print(
            f"{label}: {len(c)} pairs; normal angle error median {np.median(angle):.1f} deg, 90 % "
            f"{np.percentile(angle, 90):.1f} deg, 99 % {np.percentile(angle, 99):.1f} deg; contact point error "
            f"median {np.median(perr):.3f}, 90 % {np.percentile(perr, 90):.3f} (units of min(R_A, R_B))\n"
        )
        print("| overlap / min(R_A, R_B) | pairs | median abs error | 90 % abs error | median relative error |")
        print("|---|---:|---:|---:|---:|")
        for lo, hi in ((0, 0.002), (0.002, 0.005), (0.005, 0.01), (0.01, 0.02), (0.02, 0.05), (0.05, np.inf)):
            m = (ratio >= lo) & (ratio < hi)
            if m.sum() < 5:
                continue
            print(
                f"| [{lo:g}, {hi:g}) | {int(m.sum())} | {np.median(np.abs(err[m])):.4f} | "
                f"{np.percentile(np.abs(err[m]), 90):.4f} | {np.median(np.abs(err[m]) / ratio[m]):.0%} |"
            )
        print()
    return model


def _collide(packed, sa, ra, sb, rb, u, forces, steps_per_tc=60, peak=0.01):
    """Head-on collisions of B onto A (orientations frozen, A fixed in the relative frame).

    Linear elastic law F = kn d n, kn per pair so that the peak overlap of a sphere pair would be
    ``peak`` times the smaller bounding radius; ``forces(x_rel) -> (overlap, normal)``.
    Returns final / initial energy (kinetic + elastic) of every collision.
    """
    n = len(sa)
    rmin = np.minimum(packed.bounding_radius[sa], packed.bounding_radius[sb])
    mstar = 1.0 / (1.0 / packed.volume[sa] + 1.0 / packed.volume[sb])  # unit density
    v0 = 1.0
    kn = mstar * v0**2 / (peak * rmin) ** 2
    t_c = math.pi * np.sqrt(mstar / kn)
    dt = t_c / steps_per_tc
    # start just outside contact: bisect the oracle gap to 0.02 rmin along u
    lo = np.zeros(n)
    hi = packed.bounding_radius[sa] + packed.bounding_radius[sb] + 0.1 * rmin
    zero = np.zeros((n, 3))
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        g = pair_gap(packed, sa, zero, ra, sb, u * mid[:, None], rb).gap
        below = g < 0.02 * rmin
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    x = u * hi[:, None]
    v = -v0 * u
    e0 = 0.5 * mstar * v0**2
    done = np.zeros(n, bool)
    touched = np.zeros(n, bool)
    ratio = np.full(n, np.nan)
    ov, nrm = forces(x)
    acc = -(kn * ov)[:, None] * nrm / mstar[:, None]  # force on B = -force on A
    for _ in range(int(6 * steps_per_tc)):
        v += 0.5 * dt[:, None] * acc
        x += dt[:, None] * v
        ov, nrm = forces(x)
        acc = -(kn * ov)[:, None] * nrm / mstar[:, None]
        v += 0.5 * dt[:, None] * acc
        touched |= ov > 0
        leave = touched & ~done & (ov <= 0)
        ratio[leave] = (0.5 * mstar * (v**2).sum(axis=1))[leave] / e0[leave]
        done |= leave
        if done.all():
            break
    return ratio


def section_collision(args, packed, sur, model=None):
    rng = np.random.default_rng(11)
    n = args.collisions
    sa, sb, ra, rb, u = random_poses(packed, n, rng)
    zero = np.zeros((n, 3))

    def exact(x):
        geo = pair_gap(packed, sa, zero, ra, sb, x, rb)
        nrm = np.where(geo.contact[:, None], geo.normal, 0.0)
        return geo.overlap, np.nan_to_num(nrm)

    if model is None:
        model = train_regressor(_regression_data(packed), packed, epochs=args.epochs, seed=0)

    def learned(x):
        geo = pair_gap(packed, sa, zero, ra, sb, x, rb)  # contact detection stays exact
        pairs = PairSet(
            shape_a=sa,
            shape_b=sb,
            pos_a=zero,
            pos_b=x,
            rot_a=ra,
            rot_b=rb,
            gap=geo.gap,
            overlap=geo.overlap,
            normal=geo.normal,
            point=geo.point,
            source=np.zeros(n, np.int64),
            group=np.zeros(n, np.int64),
            spheres_overlap=np.ones(n, bool),
            provenance={},
        )
        pred = predict_contact(model, pairs, packed)
        ov = np.where(geo.contact, np.maximum(pred["overlap"], 0.0), 0.0)
        return ov, np.where(geo.contact[:, None], pred["normal"], 0.0)

    e_exact = _collide(packed, sa, ra, sb, rb, u, exact)
    e_learned = _collide(packed, sa, ra, sb, rb, u, learned)
    print(
        f"\n### Two-body collisions, {n} random pairs and orientations, frozen rotation, linear elastic law "
        "(no damping: exact energy ratio 1), 60 steps per collision time\n"
    )
    print("| forces from | finished | final / initial energy: median | 5 % | 95 % | max abs(ratio - 1) |")
    print("|---|---:|---:|---:|---:|---:|")
    for label, e in (("exact oracle (depth, normal)", e_exact), ("regression heads (overlap, normal)", e_learned)):
        ok = np.isfinite(e)
        print(
            f"| {label} | {int(ok.sum())} | {np.median(e[ok]):.3f} | {np.percentile(e[ok], 5):.3f} | "
            f"{np.percentile(e[ok], 95):.3f} | {np.max(np.abs(e[ok] - 1)):.3f} |"
        )
    return model


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sections", nargs="+", default=["timing", "gate", "regression", "collision"])
    ap.add_argument("--surrogate", default=str(SURROGATE))
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--epochs", type=int, default=60, help="training epochs of the regression heads")
    ap.add_argument("--collisions", type=int, default=200)
    args = ap.parse_args(argv)
    CACHE.mkdir(parents=True, exist_ok=True)
    packed = lsdem.ParticleLibrary.load(LIBRARY).packed
    sur = load_surrogate(args.surrogate, packed)
    print(
        f"Machine: {machine()}; {datetime.date.today()}; numba threads {os.environ.get('NUMBA_NUM_THREADS', 'all')}; "
        f"load {os.getloadavg()[0]:.1f}"
    )
    model = None
    for name in args.sections:
        if name in ("regression", "collision"):
            model = globals()[f"section_{name}"](args, packed, sur, model)
        else:
            globals()[f"section_{name}"](args, packed, sur)


if __name__ == "__main__":
    main()
