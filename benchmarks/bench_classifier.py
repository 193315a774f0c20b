"""Classifier path against classical path on held-out phantoms; feature, inference and training cost.

Prints markdown:

1. Per imaging condition, the scores of :func:`imaging.metrics.compare_labels` of the classical
   and the classifier path (shipped default model) against the phantom's ground truth: F1 at IoU
   0.75 and 0.9, adapted Rand error, over-segmented true grains, true grains merged into
   under-segmented ones, D50 error, median grain-volume error; and the classifier's per-class IoU
   against :func:`ml.classifier.boundary_annotations` of the truth.
2. Time and peak traced memory (``tracemalloc``: numpy arrays, not torch's own allocations) of
   the feature bank alone and of :meth:`VoxelClassifier.predict_proba` (features + network), per
   volume size and block edge. Inference is blockwise with a halo, so memory depends on the block,
   not on the volume.
3. Wall time of the whole classical path and of the whole classifier path (probabilities, then
   the segmentation from them) per voxel, side by side on one phantom per size (``--path-sizes``),
   with the scores of both.
4. Wall time of ``python -m ml.train_default`` (the default model's training), unless
   ``--no-train``.

    python benchmarks/bench_classifier.py [--size 128] [--grains 300] [--seeds 11]
                                          [--timing-sizes 128 256] [--blocks 96] [--no-train]
                                          [--no-accuracy] [--path-sizes 128 256 512]

The phantom seeds (default 11) are none of those the default model was trained on (0, 1, 2, 100).
"""

from __future__ import annotations

import argparse
import datetime
import platform
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

from imaging.features import FeatureConfig, feature_blocks
from imaging.metrics import compare_labels
from imaging.phantom import make_phantom
from imaging.segment import segment
from ml.classifier import boundary_annotations, class_iou
from ml.train_default import TRAINING_PHANTOMS, load_default_model

CONDITIONS = {
    "(a) noise 10% + blur 0.8 + rings 10%": {"noise": 0.10, "blur": 0.8, "rings": 0.10},
    "(b) noise 20% + blur 1.2 + rings 10%": {"noise": 0.20, "blur": 1.2, "rings": 0.10},
    "(c) noise 5% + blur 0.8": {"noise": 0.05, "blur": 0.8},
}


#: The imaging condition of the path timing's phantoms.
PATH_CONDITION = "(a) noise 10% + blur 0.8 + rings 10%"


class _Fixed:
    def __init__(self, proba):
        self.proba = proba

    def predict_proba(self, volume):
        return self.proba


def _machine() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, check=True).stdout
        name = next(line.split(":", 1)[1].strip() for line in out.splitlines() if line.startswith("Model name"))
    except (OSError, subprocess.CalledProcessError, StopIteration):
        name = platform.processor() or platform.machine()
    return name


def _load() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _row(s) -> dict:
    return {
        "f1_75": s["f1"][0.75],
        "f1_90": s["f1"][0.9],
        "are": s["adapted_rand_error"],
        "over": s["oversegmented"],
        "under": s["undersegmented_truth"],
        "n": s["n_truth"],
        "d50": 100 * s["d50"]["rel_error"],
        "vol": 100 * s["volume_rel_error_median"],
    }


def accuracy(size, n_grains, seeds, clf):
    rows, ious = [], []
    for name, opts in CONDITIONS.items():
        for seed in seeds:
            ph = make_phantom((size,) * 3, n_grains=n_grains, seed=seed, **opts)
            classical = segment(ph.volume)
            proba = clf.predict_proba(ph.volume)
            seg = segment(ph.volume, _Fixed(proba))
            rows.append((name, seed, "classical", _row(compare_labels(classical.labels, ph.labels))))
            rows.append((name, seed, f"classifier ({seg.path_used})", _row(compare_labels(seg.labels, ph.labels))))
            iou = class_iou(proba.argmax(axis=0) + 1, boundary_annotations(ph.labels))
            ious.append((name, seed, iou, seg.info["classifier_entropy"]))
            print(f"  done {name} seed {seed}", file=sys.stderr, flush=True)
    return rows, ious


def _traced(fn):
    tracemalloc.start()
    t0 = time.perf_counter()
    fn()
    seconds = time.perf_counter() - t0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return seconds, peak


def timing(sizes, blocks, clf):
    rows = []
    rng = np.random.default_rng(0)
    for n in sizes:
        ph = make_phantom(
            (n,) * 3, n_grains=int(300 * (n / 128) ** 3), seed=int(rng.integers(1000, 2000)), noise=0.10, rings=0.10
        )
        data = ph.volume.data
        for block in blocks:

            def features(data=data, block=block):
                for item in feature_blocks(data.astype(np.float32), clf.config, block):
                    del item  # one block's features alive at a time, as in predict_proba

            t_feat, m_feat = _traced(features)
            t_inf, m_inf = _traced(lambda ph=ph, block=block: clf.predict_proba(ph.volume, block=block))
            rows.append(
                {
                    "size": n,
                    "block": block,
                    "t_feat": t_feat,
                    "m_feat": m_feat,
                    "t_inf": t_inf,
                    "m_inf": m_inf,
                    "out": 3 * 4 * n**3,
                }
            )
            print(f"  timed {n}^3 block {block}", file=sys.stderr, flush=True)
    return rows


def path_timing(sizes, clf):
    """Wall time of the whole classical path and of the whole classifier path (probabilities,
    then segmentation from them) on one noisy phantom per size, and the scores of both."""
    rows = []
    for n in sizes:
        ph = make_phantom((n,) * 3, n_grains=int(300 * (n / 128) ** 3), seed=11, **CONDITIONS[PATH_CONDITION])
        t0 = time.perf_counter()
        classical = segment(ph.volume)
        t_classical = time.perf_counter() - t0
        t0 = time.perf_counter()
        proba = clf.predict_proba(ph.volume)
        t_proba = time.perf_counter() - t0
        t0 = time.perf_counter()
        seg = segment(ph.volume, _Fixed(proba))
        t_seg = time.perf_counter() - t0
        del proba
        rows.append(
            {
                "size": n,
                "classical": t_classical,
                "proba": t_proba,
                "seg": t_seg,
                "path": seg.path_used,
                "scores": (
                    _row(compare_labels(classical.labels, ph.labels)),
                    _row(compare_labels(seg.labels, ph.labels)),
                ),
            }
        )
        print(f"  path timing {n}^3 done", file=sys.stderr, flush=True)
    return rows


def train_time() -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run(
            [sys.executable, "-m", "ml.train_default", "--output", str(Path(tmp) / "x.pt")],
            check=True,
            capture_output=True,
            cwd=Path(__file__).resolve().parents[1],
        )
        return time.perf_counter() - t0


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--size", type=int, default=128)
    parser.add_argument("--grains", type=int, default=300)
    parser.add_argument("--seeds", type=int, nargs="+", default=[11])
    parser.add_argument("--timing-sizes", type=int, nargs="*", default=[128, 256])
    parser.add_argument("--blocks", type=int, nargs="+", default=[96])
    parser.add_argument("--no-train", action="store_true")
    parser.add_argument("--no-accuracy", action="store_true", help="timing only")
    parser.add_argument(
        "--path-sizes",
        type=int,
        nargs="*",
        default=[128, 256],
        help="sizes of the whole-path timing (e.g. 128 256 512)",
    )
    args = parser.parse_args(argv)

    clf = load_default_model()
    trained_on = {clf.meta["provenance"]["seed"] + i for i in range(len(TRAINING_PHANTOMS))} | {100}
    if trained_on & set(args.seeds):
        parser.error(f"seeds {sorted(trained_on & set(args.seeds))} were used to train the default model")
    cfg: FeatureConfig = clf.config
    print("# Classifier path vs classical path\n")
    print(f"- machine: {_machine()}, {platform.python_version()}, {datetime.date.today().isoformat()}")
    print(f"- load at start: {_load()}")
    print(
        f"- phantoms {args.size}^3, {args.grains} grains requested (sizes 12-40 voxels), seeds {args.seeds} "
        "(held out); default model, features "
        f"{cfg.n_features} channels at scales {list(cfg.scales)}, halo {cfg.halo} voxels\n"
    )

    rows, ious = ([], []) if args.no_accuracy else accuracy(args.size, args.grains, args.seeds, clf)
    print("| condition | seed | path | grains | F1@0.75 | F1@0.9 | ARE | over | under | D50 err % | median vol err % |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, seed, path, r in rows:
        print(
            f"| {name} | {seed} | {path} | {r['n']} | {r['f1_75']:.3f} | {r['f1_90']:.3f} | {r['are']:.3f} | "
            f"{r['over']} | {r['under']} | {r['d50']:+.1f} | {r['vol']:.1f} |"
        )
    print("\nPer-class IoU of the default model (argmax) against the truth's classes:\n")
    print("| condition | seed | background | interior | boundary | mean entropy |")
    print("|---|---|---|---|---|---|")
    for name, seed, iou, h in ious:
        print(
            f"| {name} | {seed} | {iou['background']:.3f} | {iou['interior']:.3f} | {iou['boundary']:.3f} | {h:.3f} |"
        )

    if args.timing_sizes:
        print(
            f"\nCPU cost (features: {cfg.n_features} channels; inference = features + network; peak = "
            "tracemalloc peak of numpy allocations, the output array included):\n"
        )
        print(
            "| volume | block | features s | features peak MB | inference s | inference peak MB | of which output MB |"
        )
        print("|---|---|---|---|---|---|---|")
        for r in timing(args.timing_sizes, args.blocks, clf):
            print(
                f"| {r['size']}^3 | {r['block']} | {r['t_feat']:.1f} | {r['m_feat'] / 1e6:.0f} | {r['t_inf']:.1f} | "
                f"{r['m_inf'] / 1e6:.0f} | {r['out'] / 1e6:.0f} |"
            )
    if args.path_sizes:
        print(
            f"\nWhole paths, wall time per voxel (phantom {PATH_CONDITION}, seed 11, 300 grains per 128^3; the "
            "classifier path = probabilities + segmentation from them):\n"
        )
        print(
            "| volume | classical s | us/voxel | classifier s (probabilities + segmentation) | us/voxel | ratio "
            "| F1@0.9 classical / classifier | ARE classical / classifier |"
        )
        print("|---|---|---|---|---|---|---|---|")
        for r in path_timing(args.path_sizes, clf):
            n3 = r["size"] ** 3
            total = r["proba"] + r["seg"]
            a, b = r["scores"]
            print(
                f"| {r['size']}^3 | {r['classical']:.1f} | {1e6 * r['classical'] / n3:.2f} | {total:.1f} "
                f"({r['proba']:.1f} + {r['seg']:.1f}, {r['path']}) | {1e6 * total / n3:.2f} | "
                f"{total / r['classical']:.2f} | {a['f1_90']:.3f} / {b['f1_90']:.3f} | {a['are']:.3f} / {b['are']:.3f} |"
            )
    if not args.no_train:
        print(f"\nTraining the default model (`python -m ml.train_default`): {train_time():.0f} s wall")
    print(f"\n- load at end: {_load()}")


if __name__ == "__main__":
    main()
