"""Accuracy and run time of the classical segmentation on phantoms with known labels.

Prints, for each imaging condition and seed, the scores of :func:`imaging.metrics.compare_labels`
of :func:`imaging.segment` against the phantom's ground truth, and the time of each step.

    python benchmarks/bench_segmentation.py [--size 160] [--grains 250] [--seeds 0 1]

Conditions: noise 5 % of the grain-pore contrast (the accuracy target of the test suite), noise
10 % with ring artefacts (peak 10 % of the contrast), and the latter plus beam-hardening cupping
(10 %), and noise 5 % with contacts twice as deep as the default packing's (a harder case).
All with a Gaussian point-spread function of 0.8 voxel.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from imaging.metrics import compare_labels
from imaging.phantom import make_phantom
from imaging.segment import segment

CONDITIONS = {
    "noise 5%": {"noise": 0.05},
    "noise 10% + rings": {"noise": 0.10, "rings": 0.10},
    "noise 10% + rings + cupping": {"noise": 0.10, "rings": 0.10, "cupping": 0.10},
    # A harder packing than the test's: contacts up to 2 voxels deep (default 1).
    "noise 5%, deep contacts": {"noise": 0.05, "overlap": 2.0},
}


def run(size: int, n_grains: int, seeds, segment_options: dict) -> list[dict]:
    rows = []
    for name, imaging_options in CONDITIONS.items():
        for seed in seeds:
            t0 = time.perf_counter()
            ph = make_phantom((size,) * 3, n_grains=n_grains, blur=0.8, seed=seed, **imaging_options)
            t1 = time.perf_counter()
            seg = segment(ph.volume, **segment_options)
            t2 = time.perf_counter()
            s = compare_labels(seg.labels, ph.labels)
            t3 = time.perf_counter()
            rows.append(
                {
                    "condition": name,
                    "seed": seed,
                    "grains": s["n_truth"],
                    "found": s["n_pred"],
                    "f1_50": s["f1"][0.5],
                    "f1_75": s["f1"][0.75],
                    "f1_90": s["f1"][0.9],
                    "over": s["oversegmented"],
                    "under": s["undersegmented_truth"],
                    "wrong_pct": 100 * (s["oversegmented"] + s["undersegmented_truth"]) / s["n_truth"],
                    "d10_pct": 100 * s["d10"]["rel_error"],
                    "d50_pct": 100 * s["d50"]["rel_error"],
                    "d60_pct": 100 * s["d60"]["rel_error"],
                    "vol_med_pct": 100 * s["volume_rel_error_median"],
                    "vol_mean_pct": 100 * s["volume_rel_error_mean"],
                    "are": s["adapted_rand_error"],
                    "vi_split": s["vi_split"],
                    "vi_merge": s["vi_merge"],
                    "merged": seg.info["n_merged"],
                    "split": seg.info["n_split"],
                    "t_phantom": t1 - t0,
                    "t_segment": t2 - t1,
                    "t_metrics": t3 - t2,
                }
            )
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=160, help="edge of the cubic phantom, voxels")
    parser.add_argument("--grains", type=int, default=250, help="grains to pack")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--h", type=float, default=None, help="marker depth passed to segment()")
    args = parser.parse_args(argv)
    options = {} if args.h is None else {"h": args.h}
    print(
        f"# {platform.node()} {platform.processor() or platform.machine()}, {time.strftime('%Y-%m-%d')}, "
        f"phantom {args.size}^3, blur 0.8 voxel, segment options {options or 'default'}"
    )
    rows = run(args.size, args.grains, args.seeds, options)
    header = (
        "condition",
        "seed",
        "grains",
        "found",
        "F1@.5",
        "F1@.75",
        "F1@.9",
        "over",
        "under",
        "wrong%",
        "D10%",
        "D50%",
        "D60%",
        "|dV|med%",
        "dVmean%",
        "ARE",
        "VIsplit",
        "VImerge",
        "merged",
        "split",
        "t_phan",
        "t_seg",
        "t_met",
    )
    print(" | ".join(header))
    for r in rows:
        print(
            " | ".join(
                [
                    r["condition"],
                    str(r["seed"]),
                    str(r["grains"]),
                    str(r["found"]),
                    f"{r['f1_50']:.3f}",
                    f"{r['f1_75']:.3f}",
                    f"{r['f1_90']:.3f}",
                    str(r["over"]),
                    str(r["under"]),
                    f"{r['wrong_pct']:.1f}",
                    f"{r['d10_pct']:+.2f}",
                    f"{r['d50_pct']:+.2f}",
                    f"{r['d60_pct']:+.2f}",
                    f"{r['vol_med_pct']:.2f}",
                    f"{r['vol_mean_pct']:+.2f}",
                    f"{r['are']:.3f}",
                    f"{r['vi_split']:.3f}",
                    f"{r['vi_merge']:.3f}",
                    str(r["merged"]),
                    str(r["split"]),
                    f"{r['t_phantom']:.1f}s",
                    f"{r['t_segment']:.1f}s",
                    f"{r['t_metrics']:.1f}s",
                ]
            )
        )
    for name in CONDITIONS:
        sel = [r for r in rows if r["condition"] == name]
        print(
            f"# {name}: mean F1@0.75 {np.mean([r['f1_75'] for r in sel]):.3f}, "
            f"worst over+under {max(r['wrong_pct'] for r in sel):.1f}%, "
            f"worst |D50| {max(abs(r['d50_pct']) for r in sel):.2f}%, "
            f"worst median |dV| {max(r['vol_med_pct'] for r in sel):.2f}%"
        )


if __name__ == "__main__":
    main()
