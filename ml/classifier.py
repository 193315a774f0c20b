"""Voxel classifier: background / grain interior / grain boundary, from the feature bank.

A small per-voxel MLP (torch) on the features of :mod:`imaging.features`. The grey values are
first mapped linearly so that their 1st and 99th percentiles become 0 and 1, which makes a model
usable on scans of other intensity ranges. Inference runs block by block, so memory is bounded by
the block size whatever the volume size.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.ndimage as ndi
import torch
from torch import nn

import lsdem
from imaging.features import TRUNCATE, FeatureConfig, feature_blocks, iter_blocks, padded_features
from imaging.segment import classifier_entropy, sample_step
from lsdem.atomic import atomic_path
from lsdem.errors import LsdemError
from lsdem.values import integer

CLASSES = ("background", "interior", "boundary")
#: Annotation ids: 0 unlabelled, then 1 + class index.
UNLABELLED = 0
FORMAT_NAME = "lsdem.voxel_classifier"
FORMAT_VERSION = 1
#: Voxels passed through the network at a time in :meth:`VoxelClassifier.predict_proba`.
MLP_CHUNK = 1 << 16
#: Default block edge of inference, in voxels (memory: :meth:`VoxelClassifier.predict_proba`).
BLOCK = 96


class ModelError(LsdemError, ValueError):
    """A model file is corrupt, of another version, or does not match its input."""


def intensity_range(sample: np.ndarray) -> tuple[float, float]:
    """The 1st and 99th percentiles of grey values, which the classifier maps to 0 and 1."""
    lo, hi = np.percentile(np.asarray(sample, dtype=np.float32), [1.0, 99.0])
    if not hi > lo:
        raise ModelError("volume is constant: nothing to classify")
    return float(lo), float(hi)


def normalise_intensity(data: np.ndarray) -> tuple[np.ndarray, tuple[float, float]]:
    """Map grey values linearly so that the 1st and 99th percentiles become 0 and 1.

    The percentiles are those of every k-th voxel in raster order (:func:`imaging.segment.sample_step`:
    all voxels up to 2e6 of them), the sample a block-wise run reads chunk by chunk.
    """
    data = np.asarray(data)
    lo, hi = intensity_range(data.ravel()[:: sample_step(data.size)])
    return (np.asarray(data, dtype=np.float32) - lo) / (hi - lo), (lo, hi)


def filter_support(config: FeatureConfig) -> int:
    """Extent (voxels) of the widest Gaussian filter of a feature configuration:
    ``2 ceil(4 sigma_max) + 1``. A volume must be at least this large along every axis."""
    return 2 * int(math.ceil(TRUNCATE * max(config.scales))) + 1


def _check_volume(data, config: FeatureConfig, what: str = "volume") -> np.ndarray:
    """A 3-D numeric volume at least as large as the filter support, as an array."""
    data = np.asarray(data)
    if data.ndim != 3:
        raise ModelError(f"{what} must be 3-D (z, y, x); got shape {data.shape}")
    if data.dtype.kind not in "uif":
        raise ModelError(f"{what} must hold numbers; got dtype {data.dtype}")
    support = filter_support(config)
    if min(data.shape) < support:
        raise ModelError(
            f"{what} of shape {data.shape} is smaller than the filter support: the widest feature "
            f"filter (sigma {max(config.scales):g}) spans {support} voxels, so every axis needs at "
            f"least {support}; use a larger volume or features of smaller scales"
        )
    if data.dtype.kind == "f" and not np.all(np.isfinite(data)):
        raise ModelError(f"{what} holds NaN or infinite values")
    return data


def boundary_annotations(labels: np.ndarray, width: int = 1) -> np.ndarray:
    """Dense annotations from a label volume: 1 background, 2 interior, 3 boundary.

    The boundary is the layer of grain voxels within ``width`` voxels of another grain or of the
    pore space: where touching grains must be separated and where grains meet the pores.
    """
    labels = np.asarray(labels)
    grain = labels > 0
    hi = ndi.maximum_filter(labels, size=2 * width + 1)
    lo = ndi.minimum_filter(labels, size=2 * width + 1)
    boundary = grain & (hi != lo)
    out = np.full(labels.shape, 1, dtype=np.uint8)
    out[grain] = 2
    out[boundary] = 3
    return out


def _mlp(n_in: int, hidden: int, n_out: int) -> nn.Module:
    return nn.Sequential(
        nn.Linear(n_in, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, n_out)
    )


@dataclass(eq=False)
class VoxelClassifier:
    """A trained voxel classifier.

    Attributes
    ----------
    config : FeatureConfig
        The features it was trained on.
    model : torch.nn.Module
        MLP from standardised features to class logits.
    feature_mean, feature_std : ndarray, shape (F,)
        Standardisation of the features.
    meta : dict
        ``classes``, ``voxel_size`` (zyx, of the training data), ``hidden``, ``provenance``,
        ``validation`` metrics, ``lsdem_version``.
    """

    config: FeatureConfig
    model: nn.Module
    feature_mean: np.ndarray
    feature_std: np.ndarray
    meta: dict = field(default_factory=dict)

    def predict_proba(self, volume, block: int = BLOCK) -> np.ndarray:
        """Class probabilities of every voxel, shape (3, z, y, x), float32.

        Parameters
        ----------
        volume : imaging.Volume or ndarray (z, y, x)
        block : int
            Block edge in voxels. The features of one block are held at a time, ``F * block^3 * 4``
            bytes (F = 30 channels for the default features: 106 MB at the default block of 96),
            plus the block with its halo and the filters' work arrays (each separable pass
            shrinks the block towards its inner region: :mod:`imaging.separable`); the network
            runs on :data:`MLP_CHUNK` voxels at a time. Measured peak of numpy memory, output
            included (benchmarks/bench_classifier.py): 132 MB at block 64 and 647 MB at 128 on a
            128^3 scan, 367 and 882 MB on 256^3 (201 MB of it the output), where block 128 is
            1.06-1.2 x faster than 64.

        Raises
        ------
        ModelError
            When the volume is not 3-D, not numeric, holds NaN or infinite values, or is smaller
            than the filter support (:func:`filter_support`) along an axis.
        """
        data = _check_volume(getattr(volume, "data", volume), self.config)
        self._check_voxel_size(getattr(volume, "spacing", None))
        data, _ = normalise_intensity(data)
        out = np.empty((len(CLASSES),) + data.shape, dtype=np.float32)
        for inner, feats in feature_blocks(data, self.config, block):
            out[(slice(None),) + inner] = self._network(feats)
            del feats  # free this block's features before the next block's are computed
        return out

    def predict_proba_padded(
        self, piece: np.ndarray, halo: int, intensity_range: tuple, block: int = BLOCK
    ) -> np.ndarray:
        """Class probabilities of the inner region of a block given with its context.

        For block-wise classification of a scan too large to hold
        (:func:`imaging.chunked_segment.segment_chunked`): the result equals the block's
        :meth:`predict_proba` on the whole scan.

        Parameters
        ----------
        piece : ndarray (z, y, x)
            Grey values of the block and `halo` voxels around it: the scan's own where it has
            them, its reflection (``numpy.pad`` mode "symmetric") beyond the scan's faces.
        halo : int
            At least ``self.config.halo``.
        intensity_range : (float, float)
            The grey values mapped to 0 and 1: :func:`intensity_range` of the whole scan's sample.
        block : int
            The inner region is classified in blocks of this edge, each from its own context
            within `piece`, so memory is that of :meth:`predict_proba` at this block, whatever
            the size of the piece.

        Returns
        -------
        ndarray, shape (3, z - 2 halo, y - 2 halo, x - 2 halo), float32
        """
        if halo < self.config.halo:
            raise ModelError(f"a halo of {halo} voxels is too small for the features; they need {self.config.halo}")
        lo, hi = intensity_range
        halo = int(halo)
        piece = (np.asarray(piece, dtype=np.float32) - np.float32(lo)) / np.float32(hi - lo)
        shape = tuple(n - 2 * halo for n in piece.shape)
        out = np.empty((len(CLASSES),) + shape, dtype=np.float32)
        for inner, _, _ in iter_blocks(shape, int(block), 0):
            context = tuple(slice(i.start, i.stop + 2 * halo) for i in inner)
            out[(slice(None),) + inner] = self._network(padded_features(piece[context], self.config, halo))
        return out

    def _network(self, feats: np.ndarray) -> np.ndarray:
        """Probabilities (3, *block) from features (F, *block), :data:`MLP_CHUNK` voxels at a time."""
        mean = torch.from_numpy(self.feature_mean.astype(np.float32))
        std = torch.from_numpy(self.feature_std.astype(np.float32))
        flat = feats.reshape(feats.shape[0], -1)
        p = np.empty((len(CLASSES), flat.shape[1]), dtype=np.float32)
        self.model.eval()
        with torch.no_grad():
            for start in range(0, flat.shape[1], MLP_CHUNK):
                x = torch.from_numpy(np.ascontiguousarray(flat[:, start : start + MLP_CHUNK].T))
                p[:, start : start + MLP_CHUNK] = torch.softmax(self.model((x - mean) / std), dim=1).numpy().T
        return p.reshape((len(CLASSES),) + feats.shape[1:])

    #: The grey values a scan's sample maps to 0 and 1 (:func:`intensity_range`).
    intensity_range = staticmethod(intensity_range)

    def fingerprint(self) -> str:
        """Digest of everything the probabilities depend on (features, weights, statistics): the
        key by which a block-wise run knows whether its stored classes are this model's."""
        digest = hashlib.sha256(json.dumps(self.config.to_dict(), sort_keys=True).encode())
        for name, value in self.model.state_dict().items():
            digest.update(name.encode())
            digest.update(value.detach().cpu().numpy().tobytes())
        for stat in (self.feature_mean, self.feature_std):
            digest.update(np.asarray(stat, dtype=np.float64).tobytes())
        return digest.hexdigest()[:20]

    def _check_voxel_size(self, spacing):
        trained = self.meta.get("voxel_size")
        if spacing is None or trained is None:
            return
        ratio = np.asarray(spacing, float) / np.asarray(trained, float)
        if np.any(np.abs(np.log(ratio)) > np.log(1.5)):
            warnings.warn(
                f"scan voxel size {list(np.asarray(spacing))} differs from the model's training "
                f"voxel size {trained} by more than 1.5x; features are scale dependent, consider "
                "resampling the scan or retraining",
                stacklevel=3,
            )

    # ------------------------------------------------------------------ files
    def save(self, path) -> Path:
        """Write the model and its metadata (atomically)."""
        path = Path(path)
        payload = {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "config": self.config.to_dict(),
            "state_dict": self.model.state_dict(),
            "feature_mean": self.feature_mean.tolist(),
            "feature_std": self.feature_std.tolist(),
            "meta": self.meta,
        }
        with atomic_path(path) as tmp:
            torch.save(payload, tmp)
        return path

    @classmethod
    def load(cls, path) -> VoxelClassifier:
        """Read a model written by :meth:`save`.

        Raises
        ------
        ModelError
            One line naming the file and the problem: missing, another kind of file (HDF5, TIFF,
            NumPy, text), corrupt or truncated, a bare state dict or another format version, weights
            of another network layout, NaN or infinite weights or feature statistics (naming the
            parameter).
        """
        path = Path(path)
        if not path.is_file():
            raise ModelError(f"{path}: no such model file")
        kind = _foreign_kind(path)
        if kind is not None:
            raise ModelError(f"{path}: {kind}, not a voxel classifier model (a .pt file of VoxelClassifier.save)")
        try:
            payload = torch.load(path, map_location="cpu", weights_only=True)
        except Exception as exc:  # torch raises several types for corrupt files
            raise ModelError(f"{path}: not a readable model file (corrupt or foreign): {_first_line(exc)}") from exc
        if (
            isinstance(payload, dict)
            and "format" not in payload
            and payload
            and all(isinstance(v, torch.Tensor) for v in payload.values())
        ):
            raise ModelError(
                f"{path}: a bare state dict of {len(payload)} tensors, not a voxel classifier file: save the model "
                "with VoxelClassifier.save, which keeps its features and statistics with the weights"
            )
        if not isinstance(payload, dict) or payload.get("format") != FORMAT_NAME:
            raise ModelError(f"{path}: not a voxel classifier file")
        if payload.get("format_version") != FORMAT_VERSION:
            raise ModelError(
                f"{path}: model format v{payload.get('format_version')} is not supported "
                f"(this lsdem reads v{FORMAT_VERSION}); retrain or convert it"
            )
        missing = [k for k in ("config", "state_dict", "feature_mean", "feature_std", "meta") if k not in payload]
        if missing:
            raise ModelError(f"{path}: model file lacks {', '.join(missing)} (truncated or written by another tool)")
        try:
            config = FeatureConfig(**payload["config"])
        except (TypeError, LsdemError) as exc:
            raise ModelError(f"{path}: invalid feature configuration {payload['config']!r}: {exc}") from exc
        meta = payload["meta"]
        if not isinstance(meta, dict):
            raise ModelError(f"{path}: meta must be a dict; got {type(meta).__name__}")
        stats = {}
        for name in ("feature_mean", "feature_std"):
            try:
                stats[name] = np.asarray(payload[name], dtype=np.float32)
            except (TypeError, ValueError) as exc:
                raise ModelError(f"{path}: {name} must be {config.n_features} numbers: {exc}") from exc
            if stats[name].shape != (config.n_features,):
                raise ModelError(
                    f"{path}: {stats[name].size} feature statistics ({name}) for {config.n_features} channels"
                )
            bad = np.flatnonzero(~np.isfinite(stats[name]))
            if bad.size:
                raise ModelError(f"{path}: {name} holds NaN or infinite values (channel {int(bad[0])})")
        if np.any(stats["feature_std"] <= 0):
            raise ModelError(f"{path}: feature_std must be positive; channel {int(np.argmin(stats['feature_std']))}")
        hidden = integer(meta.get("hidden", 64), f"{path}: meta.hidden", minimum=1, error=ModelError)
        model = _mlp(config.n_features, hidden, len(CLASSES))
        weights = payload["state_dict"]
        if not isinstance(weights, dict) or not all(isinstance(v, torch.Tensor) for v in weights.values()):
            raise ModelError(f"{path}: state_dict must map parameter names to tensors")
        layout = _layout_mismatch(model.state_dict(), weights)
        if layout is not None:
            raise ModelError(f"{path}: weights do not match the model layout: {layout}")
        for name, tensor in weights.items():
            if tensor.is_floating_point() and not bool(torch.isfinite(tensor).all()):
                n_bad = int((~torch.isfinite(tensor)).sum())
                raise ModelError(f"{path}: parameter {name} holds {n_bad} NaN or infinite values")
        model.load_state_dict(weights)
        return cls(config, model, stats["feature_mean"], stats["feature_std"], meta)


#: Leading bytes of files that are sometimes given in place of a model.
_MAGIC = (
    (b"\x89HDF\r\n\x1a\n", "an HDF5 file (a particle library or a scan?)"),
    (b"II*\x00", "a TIFF image"),
    (b"MM\x00*", "a TIFF image"),
    (b"II+\x00", "a BigTIFF image"),
    (b"\x93NUMPY", "a NumPy .npy array"),
    (b"\x1f\x8b", "a gzip file"),
)


def _foreign_kind(path: Path) -> str | None:
    """What kind of file `path` is when it is recognisably not a torch file, else None."""
    with open(path, "rb") as f:
        head = f.read(8)
    for magic, kind in _MAGIC:
        if head.startswith(magic):
            return kind
    if head.startswith(b"PK"):
        import zipfile

        try:
            with zipfile.ZipFile(path) as z:
                names = z.namelist()
        except zipfile.BadZipFile:
            return None  # a damaged torch file, as torch will say
        if names and all(n.endswith(".npy") for n in names):
            return "a NumPy .npz archive"
    return None


def _first_line(exc: BaseException) -> str:
    """The first line of an exception's message (torch's run over many)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _layout_mismatch(expected: dict, weights: dict) -> str | None:
    """How a state dict differs from the network's (missing, unexpected, reshaped parameters), or None."""
    missing = [k for k in expected if k not in weights]
    unexpected = [k for k in weights if k not in expected]
    reshaped = [
        f"{k} is {tuple(weights[k].shape)} in the file, {tuple(v.shape)} here"
        for k, v in expected.items()
        if k in weights and tuple(weights[k].shape) != tuple(v.shape)
    ]
    parts = []
    if missing:
        parts.append(f"lacks {', '.join(missing)}")
    if unexpected:
        parts.append(f"has unknown {', '.join(unexpected)}")
    parts += reshaped[:2] + ([f"{len(reshaped) - 2} more reshaped"] if len(reshaped) > 2 else [])
    return "; ".join(parts) if parts else None


def _check_annotations(annotations: np.ndarray, shape, what: str = "annotations") -> np.ndarray:
    a = np.asarray(annotations)
    if a.shape != tuple(shape):
        raise ModelError(f"{what} of shape {a.shape} do not match the volume {tuple(shape)}")
    if not np.issubdtype(a.dtype, np.integer):
        raise ModelError(f"{what} must be integer class ids; got dtype {a.dtype}")
    unknown = set(np.unique(a).tolist()) - set(range(len(CLASSES) + 1))
    if unknown:
        raise ModelError(
            f"{what} hold unknown class ids {sorted(unknown)}; use 0 (unlabelled), "
            + ", ".join(f"{i + 1} ({c})" for i, c in enumerate(CLASSES))
        )
    if not np.any(a > 0):
        raise ModelError(f"{what} are empty: no voxel is labelled")
    return a


def _sample(annotations: np.ndarray, per_class: int, rng) -> np.ndarray:
    """Flat indices of up to ``per_class`` labelled voxels of each class."""
    chosen = []
    flat = annotations.ravel()
    for cls in range(1, len(CLASSES) + 1):
        idx = np.flatnonzero(flat == cls)
        if idx.size:
            chosen.append(rng.choice(idx, size=min(per_class, idx.size), replace=False))
    return np.sort(np.concatenate(chosen))


def gather_features(data: np.ndarray, flat_index: np.ndarray, config: FeatureConfig, block: int = 96):
    """Features at the given flat voxel indices, shape (n, F), computed block by block."""
    out = np.empty((flat_index.size, config.n_features), dtype=np.float32)
    coords = np.unravel_index(flat_index, data.shape)
    for inner, feats in feature_blocks(data, config, block):
        sel = np.ones(flat_index.size, bool)
        for c, s in zip(coords, inner):
            sel &= (c >= s.start) & (c < s.stop)
        if sel.any():
            local = tuple(c[sel] - s.start for c, s in zip(coords, inner))
            out[sel] = feats[(slice(None),) + local].T
        del feats  # free this block's features before the next block's are computed
    return out


def train_classifier(
    volumes,
    annotations,
    config: FeatureConfig = FeatureConfig(),
    *,
    hidden: int = 64,
    epochs: int = 40,
    per_class: int = 20000,
    seed: int = 0,
    progress: bool = False,
    provenance: dict | None = None,
) -> VoxelClassifier:
    """Train a voxel classifier from (sparse) annotations.

    Parameters
    ----------
    volumes : Volume or ndarray, or a list of them
        Training scans (z, y, x).
    annotations : ndarray or list of ndarrays
        Per voxel 0 = unlabelled, 1 background, 2 interior, 3 boundary (e.g. a few painted
        slices, or :func:`boundary_annotations` of phantom labels).
    config : FeatureConfig
    hidden : int
        Width of the two hidden layers.
    epochs : int
        Passes over the sampled voxels.
    per_class : int
        Voxels sampled per class and volume (classes are balanced).
    seed : int
        Seeds the sampling, the initial weights and the batch order: training is reproducible.
    progress : bool
        Show a progress bar.
    provenance : dict, optional
        Stored in the model's metadata (training data, generator parameters, ...).
    """
    from rich.progress import Progress

    if not isinstance(volumes, (list, tuple)):
        volumes, annotations = [volumes], [annotations]
    if not isinstance(annotations, (list, tuple)) or len(annotations) != len(volumes):
        raise ModelError(
            f"need one annotation volume per training volume; got {len(volumes)} volumes and "
            f"{len(annotations) if isinstance(annotations, (list, tuple)) else 'a single'} annotations"
        )
    if not volumes:
        raise ModelError("no training volume given")
    for name, value in (("hidden", hidden), ("epochs", epochs), ("per_class", per_class)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ModelError(f"{name} must be a positive integer; got {value!r}")
    rng = np.random.default_rng(seed)
    xs, ys = [], []
    for k, (vol, ann) in enumerate(zip(volumes, annotations)):
        what = "training volume" if len(volumes) == 1 else f"training volume {k}"
        data = _check_volume(getattr(vol, "data", vol), config, what)
        ann = _check_annotations(ann, np.shape(data), what.replace("training volume", "annotations"))
        data, _ = normalise_intensity(data)
        idx = _sample(ann, per_class, rng)
        xs.append(gather_features(data, idx, config))
        ys.append(ann.ravel()[idx].astype(np.int64) - 1)
    x = np.concatenate(xs)
    y = np.concatenate(ys)
    present = np.unique(y)
    if present.size < 2:
        raise ModelError(
            f"annotations label only {CLASSES[int(present[0])]}; label voxels of at least two of "
            f"the classes {', '.join(CLASSES)}"
        )
    mean, std = x.mean(axis=0), x.std(axis=0) + 1e-6
    torch.manual_seed(seed)
    model = _mlp(config.n_features, hidden, len(CLASSES))
    counts = np.bincount(y, minlength=len(CLASSES)).astype(np.float64)
    weight = torch.tensor(
        np.where(counts > 0, counts.sum() / np.maximum(counts, 1) / len(CLASSES), 0.0), dtype=torch.float32
    )
    loss_fn = nn.CrossEntropyLoss(weight=weight)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    xt = torch.from_numpy((x - mean) / std)
    yt = torch.from_numpy(y)
    gen = torch.Generator().manual_seed(seed)
    batch = 2048
    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task("training voxel classifier", total=epochs)
        for _ in range(epochs):
            model.train()
            for b in torch.randperm(len(yt), generator=gen).split(batch):
                opt.zero_grad()
                loss = loss_fn(model(xt[b]), yt[b])
                loss.backward()
                opt.step()
            bar.advance(task)
    spacing = getattr(volumes[0], "spacing", None)
    meta = {
        "classes": list(CLASSES),
        "hidden": hidden,
        "epochs": epochs,
        "seed": seed,
        "n_training_voxels": int(len(y)),
        "class_counts": counts.tolist(),
        "voxel_size": None if spacing is None else [float(s) for s in spacing],
        "final_loss": float(loss.item()),
        "provenance": provenance or {},
        "lsdem_version": lsdem.__version__,
    }
    return VoxelClassifier(config, model, mean.astype(np.float32), std.astype(np.float32), meta)


#: Mean per-voxel entropy of class probabilities normalised to [0, 1]: the confidence measure of
#: :func:`imaging.segment.classifier_confident`, whose threshold is
#: :data:`imaging.segment.MAX_ENTROPY` (the segmentation's fallback and the pipeline's probe).
mean_entropy = classifier_entropy


def class_iou(predicted: np.ndarray, truth: np.ndarray) -> dict:
    """Intersection over union of each class between two class maps (values 1..3)."""
    return {
        c: float(
            np.sum((predicted == i + 1) & (truth == i + 1)) / max(np.sum((predicted == i + 1) | (truth == i + 1)), 1)
        )
        for i, c in enumerate(CLASSES)
    }
