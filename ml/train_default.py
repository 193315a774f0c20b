"""Train the default voxel classifier shipped with the package, from phantoms only.

    python -m ml.train_default            # writes ml/models/default_classifier.pt

The phantoms span the conditions of typical laboratory scans: grains 10 to 40 voxels across,
blur sigma 0.6 to 1.4 voxel, noise 3 % to 12 % of the contrast, with and without ring artefacts
and cupping. Features are in voxel units, so the model carries no voxel size (it is scale-free
within the grain sizes it saw). Everything is seeded: the same command gives the same weights.

Scans noisier or blurrier than these (e.g. noise 20 % with blur 1.2 voxel) are still segmented
well by this model (benchmarks/bench_classifier.py); a model trained on phantoms matched to the
scan (:func:`ml.train_matched.train_matched_classifier`) needs no annotation either. Adding such a
hard phantom to the training set was measured: it merges fewer grains there but places grain
surfaces less accurately (F1 at IoU 0.9 and median volume error worse), so it is not included.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from imaging.phantom import make_phantom

from .classifier import VoxelClassifier, boundary_annotations, class_iou, mean_entropy, train_classifier

DEFAULT_MODEL = Path(__file__).with_name("models") / "default_classifier.pt"

#: (shape, grain size range, blur, noise, rings, cupping) of each training phantom.
TRAINING_PHANTOMS = (
    ((96, 96, 96), (10, 24), 0.6, 0.03, 0.0, 0.0),
    ((96, 96, 96), (14, 32), 1.0, 0.08, 0.05, 0.0),
    ((96, 96, 96), (18, 40), 1.4, 0.12, 0.08, 0.1),
)
VALIDATION_PHANTOM = ((80, 80, 80), (12, 30), 0.8, 0.10, 0.05, 0.05)


def _phantom(spec, seed):
    shape, sizes, blur, noise, rings, cupping = spec
    return make_phantom(
        shape, n_grains=400, size_range=sizes, blur=blur, noise=noise, rings=rings, cupping=cupping, seed=seed
    )


def default_model_path() -> Path:
    """Where the shipped default model lives."""
    return DEFAULT_MODEL


def load_default_model() -> VoxelClassifier:
    """The shipped default classifier."""
    return VoxelClassifier.load(DEFAULT_MODEL)


def train_default(output: Path = DEFAULT_MODEL, seed: int = 0, progress: bool = True) -> VoxelClassifier:
    phantoms = [_phantom(spec, seed + i) for i, spec in enumerate(TRAINING_PHANTOMS)]
    provenance = {
        "generator": "ml.train_default",
        "seed": seed,
        "phantoms": [
            dict(zip(("shape", "size_range", "blur", "noise", "rings", "cupping"), spec)) for spec in TRAINING_PHANTOMS
        ],
    }
    clf = train_classifier(
        [p.volume.data for p in phantoms],
        [boundary_annotations(p.labels) for p in phantoms],
        epochs=30,
        per_class=15000,
        seed=seed,
        progress=progress,
        provenance=provenance,
    )
    held_out = _phantom(VALIDATION_PHANTOM, seed + 100)
    proba = clf.predict_proba(held_out.volume.data)
    clf.meta["validation"] = {
        "phantom": dict(zip(("shape", "size_range", "blur", "noise", "rings", "cupping"), VALIDATION_PHANTOM)),
        "class_iou": class_iou(proba.argmax(axis=0) + 1, boundary_annotations(held_out.labels)),
        "mean_entropy": mean_entropy(proba),
    }
    clf.save(output)
    return clf


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-o", "--output", type=Path, default=DEFAULT_MODEL)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    clf = train_default(args.output, args.seed)
    print(f"wrote {args.output}")
    print("validation:", clf.meta["validation"])


if __name__ == "__main__":
    main()
