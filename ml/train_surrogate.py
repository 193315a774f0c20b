"""Train, calibrate and export the contact surrogate of a particle library, in one go.

    python -m ml.train_surrogate data_samples/sample_library.h5 -o data_samples/sample_surrogate.npz

1. sampled pairs near contact (:func:`ml.contact_data.sample_pairs`, seed ``seed``);
2. candidate pairs harvested from a settling and compressed deposit of library grains (seed
   ``seed + 1``) for training, and from another deposit (seed ``seed + 2``) for calibration;
3. the gate is trained on 1 + the first deposit (:func:`ml.surrogate.train_gate`);
4. its threshold is calibrated on the second deposit's pairs in contact, evaluated by the
   exported Numba kernel itself (:func:`ml.surrogate.calibrate`);
5. the gate is written as npz with its provenance and metrics (:func:`ml.surrogate.export_surrogate`).

Everything is seeded: the same command gives the same file. ``--data-dir`` keeps the three data
sets (npz) for study; with ``--reuse-data`` they are read back instead of made again.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import lsdem
from lsdem.learned.surrogate import gate_arrays, gate_kernel, save_surrogate

from .contact_data import DepositConfig, PairSet, concat, harvest_deposit, sample_pairs
from .surrogate import DELTA, calibrate, gate_metrics, to_surrogate, train_gate


def kernel_probability(sur, pairs: PairSet) -> np.ndarray:
    """The exported kernel's P(gap < delta) of every pair of a PairSet (each pair on its own)."""
    n = len(pairs)
    pos = np.concatenate([pairs.pos_a, pairs.pos_b])
    rot = np.concatenate([pairs.rot_a, pairs.rot_b])
    sid = np.concatenate([pairs.shape_a, pairs.shape_b]).astype(np.int64)
    i = np.arange(n, dtype=np.int64)
    out = np.empty(n)
    gate_kernel(*gate_arrays(sur), pos, rot, sid, i, i + n, np.zeros(n, np.bool_), out)
    return out


def build(
    library_path,
    out_path,
    *,
    samples: int = 30000,
    grains: int = 200,
    seed: int = 0,
    epochs: int = 40,
    delta: float = DELTA,
    hidden=(32, 16),
    embed: int = 4,
    data_dir=None,
    reuse: bool = False,
    progress: bool = True,
    log=print,
) -> dict:
    """Data, training, calibration and export (see the module docstring). Returns the metrics."""
    t0 = time.perf_counter()
    lib = lsdem.ParticleLibrary.load(library_path)
    packed = lib.packed
    log(f"library {library_path}: {packed.n_shapes} shapes")
    data_dir = None if data_dir is None else Path(data_dir)

    def made(name, make, what):
        path = None if data_dir is None else data_dir / name
        if reuse and path is not None and path.is_file():
            data = PairSet.load(path, packed)
            log(f"{what}: {len(data)} pairs from {path}")
            return data
        data = make()
        log(f"{what}: {len(data)} pairs ({int(data.contact.sum())} in contact) [{time.perf_counter() - t0:.0f} s]")
        if path is not None:
            data.save(path)
        return data

    sampled = made("sampled.npz", lambda: sample_pairs(packed, samples, seed=seed), "sampled")

    def deposit(k):
        return lambda: harvest_deposit(packed, DepositConfig(n_grains=grains, seed=seed + k), progress=progress)

    train_dep = made(
        "deposit_train.npz", deposit(1), f"harvested for training (deposit of {grains} grains, seed {seed + 1})"
    )
    calib = made(
        "deposit_calibration.npz",
        deposit(2),
        f"harvested for calibration (deposit of {grains} grains, seed {seed + 2})",
    )
    train = concat([sampled, train_dep])
    trained = train_gate(
        train, packed, delta=delta, hidden=hidden, embed=embed, epochs=epochs, seed=seed, progress=progress
    )
    log(f"trained on {len(train)} pairs: validation {trained.history['validation']} [{time.perf_counter() - t0:.0f} s]")
    provisional = to_surrogate(trained, packed, 0.5)
    p_cal = kernel_probability(provisional, calib)
    threshold = calibrate(p_cal, calib.contact)
    metrics = gate_metrics(p_cal, calib, packed.bounding_radius, threshold, delta)
    log(f"threshold {threshold:.4g}: on the calibration deposit {metrics}")
    meta = {
        "provenance": {
            "library": str(library_path),
            "library_provenance": lib.provenance,
            "sampled": sampled.provenance,
            "train_deposit": train_dep.provenance,
            "calibration_deposit": calib.provenance,
        },
        "training": {
            "samples": samples,
            "grains": grains,
            "seed": seed,
            "epochs": epochs,
            "hidden": list(hidden),
            "embedding": embed,
            "delta": delta,
            "n_train": len(train),
            "train_loss": trained.history["train_loss"][-1],
            "val_loss": trained.history["val_loss"][-1],
        },
        "validation": trained.history["validation"],
        "calibration": metrics,
        "calibration_rule": "smallest calibration-contact probability, less 1 in logit",
    }
    sur = to_surrogate(trained, packed, threshold, meta)
    save_surrogate(out_path, sur)
    log(f"wrote {out_path} [{time.perf_counter() - t0:.0f} s]")
    return meta


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m ml.train_surrogate", description=__doc__.split("\n\n")[0])
    ap.add_argument("library", help="particle library (HDF5)")
    ap.add_argument("-o", "--output", required=True, help="surrogate file to write (npz)")
    ap.add_argument("--samples", type=int, default=30000, help="sampled pairs (default 30000)")
    ap.add_argument("--grains", type=int, default=200, help="grains per harvested deposit (default 200)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument(
        "--delta",
        type=float,
        default=DELTA,
        help=f"margin as a fraction of the smaller bounding radius (default {DELTA})",
    )
    ap.add_argument("--hidden", type=int, nargs="+", default=[32, 16], help="hidden layer widths (default 32 16)")
    ap.add_argument("--data-dir", default=None, help="also keep the data sets (npz) in this folder")
    ap.add_argument(
        "--reuse-data",
        action="store_true",
        help="read the data sets of --data-dir where they exist instead of making them again",
    )
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    args = ap.parse_args(argv)
    build(
        args.library,
        args.output,
        samples=args.samples,
        grains=args.grains,
        seed=args.seed,
        epochs=args.epochs,
        delta=args.delta,
        hidden=tuple(args.hidden),
        data_dir=args.data_dir,
        reuse=args.reuse_data,
        progress=not args.quiet,
    )


if __name__ == "__main__":
    main()
