"""The learned contact-detection surrogate (torch): features, model, training, calibration, export.

The gate (:class:`ContactGate`) gives the probability that the exact minimum signed gap of a
candidate pair is below ``delta * min(R_A, R_B)``; its threshold is calibrated on held-out
pairs harvested from simulation states so that no pair in contact there is called safe. It is
exported to plain arrays (:func:`export_surrogate`) that :mod:`lsdem.learned.surrogate` evaluates with a
Numba kernel: the feature layout is defined there and reproduced by :func:`pose_features`.

Symmetry in (A, B): both models evaluate the ordered pair both ways and average (the gate its
two logits; the regressor its two predictions, mapped into A's frame), so swapping A and B
gives the same answer to rounding.

:class:`ContactRegressor` (study only, not used by the engine) predicts, for pairs in contact,
the overlap, the contact normal and the contact point, to measure how far learned contact
geometry is from the exact one.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

import lsdem
from lsdem.learned.surrogate import N_POSE, Surrogate, library_fingerprint, save_surrogate, shape_support

from .classifier import ModelError
from .contact_data import PairSet

#: Default margin, as a fraction of the smaller bounding radius (see docs/surrogate.md).
DELTA = 0.025
#: Calibration: the threshold is the smallest calibration-contact probability, lowered by this
#: much in logit space (a safety factor of e^1 on the odds).
LOGIT_MARGIN = 1.0


# ---------------------------------------------------------------------------- features


def pose_features(radius, support, sa, xa, ra, sb, xb, rb) -> np.ndarray:
    """Pose features of the ordered pairs (A, B), shape (P, 13) (layout of :mod:`lsdem.learned.surrogate`).

    Parameters
    ----------
    radius : ndarray, shape (n_shapes,)
        Bounding radii (m).
    support : (ndarray (n_shapes + 1,), ndarray (M, 3))
        :func:`lsdem.learned.surrogate.shape_support`.
    sa, sb : ndarray, shape (P,), int
    xa, xb : ndarray, shape (P, 3)
    ra, rb : ndarray, shape (P, 3, 3)
        Body-to-world rotation matrices.
    """
    s = radius[sa] + radius[sb]
    r = np.einsum("pji,pj->pi", ra, xb - xa) / s[:, None]
    q = np.einsum("pki,pkj->pij", ra, rb)
    norm = np.linalg.norm(r, axis=1)
    u = np.where(norm[:, None] > 0, r / np.where(norm > 0, norm, 1.0)[:, None], np.array([1.0, 0.0, 0.0]))
    v = -np.einsum("prc,pr->pc", q, u)
    rho_a, rho_b = reach(support, sa, u), reach(support, sb, v)
    gap = (norm * s - rho_a - rho_b) / np.minimum(radius[sa], radius[sb])
    return np.concatenate(
        [r, norm[:, None], q[:, :, 0], q[:, :, 1], (rho_a / s)[:, None], (rho_b / s)[:, None], gap[:, None]], axis=1
    )


def reach(support, shape, u) -> np.ndarray:
    """Support function ``max_k p_k . u`` of each pair's shape along body-frame directions u (P, 3)."""
    start, points = support
    out = np.empty(len(u))
    for s in np.unique(shape):
        m = shape == s
        out[m] = (u[m] @ points[start[s] : start[s + 1]].T).max(axis=1)
    return out


def pair_inputs(pairs: PairSet, packed) -> tuple[np.ndarray, np.ndarray]:
    """Pose features of (A, B) and of (B, A), each (P, 13), for the shapes of ``packed``."""
    radius, support = packed.bounding_radius, shape_support(packed)
    ab = pose_features(
        radius, support, pairs.shape_a, pairs.pos_a, pairs.rot_a, pairs.shape_b, pairs.pos_b, pairs.rot_b
    )
    ba = pose_features(
        radius, support, pairs.shape_b, pairs.pos_b, pairs.rot_b, pairs.shape_a, pairs.pos_a, pairs.rot_a
    )
    return ab, ba


def shape_descriptors(packed) -> np.ndarray:
    """Per-shape descriptors, shape (n_shapes, 5), standardised over the library.

    Columns: log of the bounding radius over the library median; the semi-axes of the
    equivalent ellipsoid (same principal moments per volume, ``a^2 = 5 (I_y + I_z - I_x) / 2V``)
    along the body x, y, z axes over the bounding radius; the volume over the bounding sphere's.
    """
    r = packed.bounding_radius
    inertia = packed.inertia / packed.volume[:, None]
    ix, iy, iz = inertia.T
    semi = np.sqrt(np.maximum(2.5 * np.column_stack([iy + iz - ix, ix + iz - iy, ix + iy - iz]), 0.0))
    raw = np.column_stack([np.log(r / np.median(r)), semi / r[:, None], packed.volume / (4.0 / 3.0 * math.pi * r**3)])
    std = raw.std(axis=0)
    return (raw - raw.mean(axis=0)) / np.where(std > 0, std, 1.0)


# ---------------------------------------------------------------------------- models


def _mlp(n_in, hidden, n_out):
    layers, width = [], n_in
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    layers.append(nn.Linear(width, n_out))
    return nn.Sequential(*layers)


class _PairNet(nn.Module):
    """Shared input path: standardised pose features, then the rows of the shape table of A and B."""

    def __init__(self, descriptors, pose_mean, pose_std, hidden, embed, n_out):
        super().__init__()
        self.register_buffer("descriptors", torch.as_tensor(np.asarray(descriptors), dtype=torch.float32))
        self.register_buffer("pose_mean", torch.as_tensor(np.asarray(pose_mean), dtype=torch.float32))
        self.register_buffer("pose_std", torch.as_tensor(np.asarray(pose_std), dtype=torch.float32))
        self.embedding = nn.Embedding(self.descriptors.shape[0], embed)
        nn.init.normal_(self.embedding.weight, std=0.1)
        self.hidden = tuple(int(h) for h in hidden)
        self.net = _mlp(N_POSE + 2 * (self.descriptors.shape[1] + embed), self.hidden, n_out)

    def shape_table(self) -> torch.Tensor:
        """(n_shapes, F_s): descriptors, then the learned embedding."""
        return torch.cat([self.descriptors, self.embedding.weight], dim=1)

    def ordered(self, pose, sa, sb):
        table = self.shape_table()
        z = torch.cat([(pose - self.pose_mean) / self.pose_std, table[sa], table[sb]], dim=1)
        return self.net(z)


class ContactGate(_PairNet):
    """Logit of P(gap < delta min(R_A, R_B)), symmetric: the mean of both orders' logits."""

    def __init__(self, descriptors, pose_mean, pose_std, hidden=(32, 16), embed=4):
        super().__init__(descriptors, pose_mean, pose_std, hidden, embed, 1)

    def forward(self, pose_ab, pose_ba, sa, sb):
        return 0.5 * (self.ordered(pose_ab, sa, sb) + self.ordered(pose_ba, sb, sa))[:, 0]


def _rotation_from_pose(pose):
    c0, c1 = pose[:, 4:7], pose[:, 7:10]
    return torch.stack([c0, c1, torch.cross(c0, c1, dim=1)], dim=2)


class ContactRegressor(_PairNet):
    """For pairs in contact: overlap / min(R_A, R_B), unit normal and contact point, in A's frame
    (point relative to A's centre over R_A + R_B); the two orders averaged in A's frame."""

    def __init__(self, descriptors, pose_mean, pose_std, hidden=(64, 64), embed=4):
        super().__init__(descriptors, pose_mean, pose_std, hidden, embed, 7)

    def forward(self, pose_ab, pose_ba, sa, sb):
        oab = self.ordered(pose_ab, sa, sb)
        oba = self.ordered(pose_ba, sb, sa)
        q = _rotation_from_pose(pose_ab)  # B frame -> A frame
        r = pose_ab[:, 0:3]
        n_ba = -torch.einsum("pij,pj->pi", q, oba[:, 1:4])
        p_ba = torch.einsum("pij,pj->pi", q, oba[:, 4:7]) + r
        overlap = 0.5 * (oab[:, 0] + oba[:, 0])
        normal = 0.5 * (oab[:, 1:4] + n_ba)
        normal = normal / torch.clamp(normal.norm(dim=1, keepdim=True), min=1e-12)
        return overlap, normal, 0.5 * (oab[:, 4:7] + p_ba)


# ---------------------------------------------------------------------------- training


def _tensors(pairs, packed):
    ab, ba = pair_inputs(pairs, packed)
    return (
        torch.from_numpy(ab.astype(np.float32)),
        torch.from_numpy(ba.astype(np.float32)),
        torch.from_numpy(pairs.shape_a.astype(np.int64)),
        torch.from_numpy(pairs.shape_b.astype(np.int64)),
    )


def gap_ratio(pairs: PairSet, radius) -> np.ndarray:
    """Gap over the smaller bounding radius of each pair, shape (P,)."""
    return pairs.gap / np.minimum(radius[pairs.shape_a], radius[pairs.shape_b])


@dataclass
class TrainedGate:
    """A trained gate with what it needs for calibration and export."""

    model: ContactGate
    delta: float
    history: dict


def train_gate(
    pairs: PairSet,
    packed,
    *,
    delta: float = DELTA,
    hidden=(32, 16),
    embed: int = 4,
    epochs: int = 40,
    batch: int = 256,
    lr: float = 3e-3,
    contact_weight: float = 4.0,
    validation: float = 0.1,
    seed: int = 0,
    progress: bool = False,
) -> TrainedGate:
    """Train the gate on labelled pairs (positives: ``gap < delta min(R_A, R_B)``).

    Parameters
    ----------
    pairs : PairSet
        Training pairs (sampled and harvested).
    packed : PackedLibrary
        The library (descriptors, radii).
    delta : float
        Margin as a fraction of the smaller bounding radius.
    hidden : tuple of int
        Widths of the hidden layers.
    embed : int
        Width of the learned per-shape embedding.
    epochs, batch, lr : training schedule (Adam, learning rate decayed by 10 over the run).
    contact_weight : float
        Loss weight of pairs in contact (``gap < 0``) relative to the others: recall on them is
        what the calibration asks for.
    validation : float
        Fraction of the pairs held out (random) for the validation metrics.
    seed : int
        Seeds the split, the initial weights and the batch order.
    progress : bool
        Show a progress bar.
    """
    from rich.progress import Progress

    if len(pairs) < 10:
        raise ModelError(f"train_gate: {len(pairs)} pairs are too few to train on")
    if not 0.0 < validation < 0.5:
        raise ModelError(f"train_gate: validation must be in (0, 0.5); got {validation}")
    radius = packed.bounding_radius
    g = gap_ratio(pairs, radius)
    y = (g < delta).astype(np.float32)
    w = np.where(g < 0.0, contact_weight, 1.0).astype(np.float32)
    rng = np.random.default_rng(seed)
    is_val = rng.random(len(pairs)) < validation
    ab, ba = pair_inputs(pairs, packed)
    mean = ab[~is_val].mean(axis=0)
    std = ab[~is_val].std(axis=0) + 1e-6
    torch.manual_seed(seed)
    model = ContactGate(shape_descriptors(packed), mean, std, hidden=hidden, embed=embed)
    xab, xba, sa, sb = _tensors(pairs, packed)
    yt, wt = torch.from_numpy(y), torch.from_numpy(w)
    train_idx = torch.from_numpy(np.flatnonzero(~is_val))
    val_idx = torch.from_numpy(np.flatnonzero(is_val))
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs, eta_min=lr / 10)
    gen = torch.Generator().manual_seed(seed)
    loss_fn = nn.BCEWithLogitsLoss(reduction="none")
    history = {"train_loss": [], "val_loss": []}
    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task("training the contact gate", total=epochs)
        for _ in range(epochs):
            model.train()
            total = 0.0
            for b in train_idx[torch.randperm(len(train_idx), generator=gen)].split(batch):
                opt.zero_grad()
                loss = (loss_fn(model(xab[b], xba[b], sa[b], sb[b]), yt[b]) * wt[b]).mean()
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(b)
            sched.step()
            model.eval()
            with torch.no_grad():
                v = val_idx
                vl = float((loss_fn(model(xab[v], xba[v], sa[v], sb[v]), yt[v]) * wt[v]).mean()) if len(v) else math.nan
            history["train_loss"].append(total / max(len(train_idx), 1))
            history["val_loss"].append(vl)
            bar.advance(task)
    model.eval()
    with torch.no_grad():
        p = torch.sigmoid(model(xab[val_idx], xba[val_idx], sa[val_idx], sb[val_idx])).numpy()
    yv = y[is_val].astype(bool)
    history["validation"] = {
        "n": int(is_val.sum()),
        "n_positive": int(yv.sum()),
        "accuracy_at_0.5": float(((p >= 0.5) == yv).mean()) if len(p) else math.nan,
        "auc": _auc(p, yv),
    }
    return TrainedGate(model=model, delta=float(delta), history=history)


def _auc(p, y) -> float:
    """Area under the ROC curve (rank statistic), NaN without both classes."""
    if y.all() or not y.any():
        return math.nan
    from scipy.stats import rankdata

    ranks = rankdata(p)
    n1 = int(y.sum())
    return float((ranks[y].sum() - n1 * (n1 + 1) / 2) / (n1 * (len(y) - n1)))


def gate_probability(model: ContactGate, pairs: PairSet, packed, double: bool = True) -> np.ndarray:
    """P(gap < delta) of every pair by the torch model (float64 by default), shape (P,)."""
    ab, ba = pair_inputs(pairs, packed)
    dtype = torch.float64 if double else torch.float32
    m = copy.deepcopy(model).to(dtype) if double else model
    with torch.no_grad():
        z = m(
            torch.from_numpy(ab).to(dtype),
            torch.from_numpy(ba).to(dtype),
            torch.from_numpy(pairs.shape_a.astype(np.int64)),
            torch.from_numpy(pairs.shape_b.astype(np.int64)),
        )
    return torch.sigmoid(z).numpy().astype(np.float64)


def calibrate(probability: np.ndarray, contact: np.ndarray, margin: float = LOGIT_MARGIN) -> float:
    """Threshold that calls none of the calibration contacts safe, with a margin.

    The smallest probability of a pair in contact, lowered by ``margin`` in logit space. With n
    calibration contacts exchangeable with the future ones, a new contact falls below the
    smallest calibration value with probability at most ``1 / (n + 1)``.
    """
    contact = np.asarray(contact, bool)
    if not contact.any():
        raise ModelError("calibrate: no pair in contact in the calibration set")
    p = float(np.clip(probability[contact].min(), 1e-300, 1.0 - 1e-16))
    z = math.log(p) - math.log1p(-p) - margin
    return 1.0 / (1.0 + math.exp(-z))


def gate_metrics(probability, pairs: PairSet, radius, threshold: float, delta: float) -> dict:
    """Miss rates and skipped fraction at ``threshold``.

    ``miss_rate``: contacts (gap < 0) called safe, over the contacts, with its 95 % upper bound
    (the exact binomial bound, ``3 / n`` with no miss); ``miss_rate_delta`` the same among
    ``gap < delta``; ``skipped``: fraction of the candidate pairs (bounding spheres overlapping)
    called safe, and the largest possible, the fraction of them with ``gap >= delta``.
    """
    from scipy.stats import beta as beta_dist

    safe = probability < threshold
    contact = pairs.contact
    near = gap_ratio(pairs, radius) < delta
    cand = pairs.spheres_overlap
    n_c = int(contact.sum())
    miss = int((safe & contact).sum())
    upper = float(beta_dist.ppf(0.95, miss + 1, max(n_c - miss, 1))) if n_c else math.nan
    return {
        "n_pairs": int(len(pairs)),
        "n_candidates": int(cand.sum()),
        "n_contacts": n_c,
        "misses": miss,
        "miss_rate": miss / n_c if n_c else math.nan,
        "miss_rate_upper95": upper,
        "n_near": int(near.sum()),
        "misses_near": int((safe & near).sum()),
        "miss_rate_delta": float((safe & near).sum() / max(near.sum(), 1)),
        "skipped": float(safe[cand].mean()) if cand.any() else math.nan,
        "skippable": float((~near[cand]).mean()) if cand.any() else math.nan,
    }


# ---------------------------------------------------------------------------- export


def to_surrogate(trained: TrainedGate, packed, threshold: float, metadata: dict | None = None) -> Surrogate:
    """The plain-array surrogate of a trained gate (float64)."""
    model = trained.model
    with torch.no_grad():
        table = model.shape_table().double().numpy().copy()
        linears = [m for m in model.net if isinstance(m, nn.Linear)]
        weights = tuple(m.weight.double().numpy().copy() for m in linears)
        biases = tuple(m.bias.double().numpy().copy() for m in linears)
        fs = table.shape[1]
        mean = np.concatenate([model.pose_mean.double().numpy(), np.zeros(2 * fs)])
        std = np.concatenate([model.pose_std.double().numpy(), np.ones(2 * fs)])
    support = shape_support(packed)
    meta = dict(metadata or {})
    meta.setdefault("hidden", list(model.hidden))
    meta.setdefault("embedding", int(model.embedding.weight.shape[1]))
    return Surrogate(
        weights=weights,
        biases=biases,
        shape_table=table,
        bounding_radius=np.asarray(packed.bounding_radius, np.float64).copy(),
        support_start=support[0],
        support_points=support[1],
        feature_mean=mean,
        feature_std=std,
        threshold=float(threshold),
        delta=float(trained.delta),
        library_fingerprint=library_fingerprint(packed),
        lsdem_version=lsdem.__version__,
        metadata=meta,
    )


def export_surrogate(trained: TrainedGate, packed, threshold: float, path, metadata: dict | None = None):
    """Write the gate as npz for :func:`lsdem.learned.surrogate.load_surrogate` (atomically)."""
    return save_surrogate(path, to_surrogate(trained, packed, threshold, metadata))


# ---------------------------------------------------------------------------- regression (study)


def train_regressor(
    pairs: PairSet,
    packed,
    *,
    hidden=(64, 64),
    embed: int = 4,
    epochs: int = 60,
    batch: int = 256,
    lr: float = 3e-3,
    seed: int = 0,
    progress: bool = False,
) -> ContactRegressor:
    """Train :class:`ContactRegressor` on the pairs in contact of ``pairs``."""
    from rich.progress import Progress

    sel = pairs.contact & np.isfinite(pairs.normal).all(axis=1)
    if sel.sum() < 10:
        raise ModelError(f"train_regressor: {int(sel.sum())} pairs in contact are too few")
    c = pairs.subset(sel)
    radius = packed.bounding_radius
    ab, _ = pair_inputs(c, packed)
    torch.manual_seed(seed)
    model = ContactRegressor(
        shape_descriptors(packed), ab.mean(axis=0), ab.std(axis=0) + 1e-6, hidden=hidden, embed=embed
    )
    xab, xba, sa, sb = _tensors(c, packed)
    ov, nrm, pt = _regression_targets(c, radius)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=epochs, eta_min=lr / 10)
    gen = torch.Generator().manual_seed(seed)
    scale = float(ov.std()) + 1e-9
    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task("training the contact regressor", total=epochs)
        for _ in range(epochs):
            model.train()
            for b in torch.randperm(len(ov), generator=gen).split(batch):
                opt.zero_grad()
                o, n, p = model(xab[b], xba[b], sa[b], sb[b])
                loss = (
                    (((o - ov[b]) / scale) ** 2).mean()
                    + (1.0 - (n * nrm[b]).sum(dim=1)).mean()
                    + 100.0 * ((p - pt[b]) ** 2).sum(dim=1).mean()
                )
                loss.backward()
                opt.step()
            sched.step()
            bar.advance(task)
    model.eval()
    return model


def _regression_targets(pairs, radius):
    rmin = np.minimum(radius[pairs.shape_a], radius[pairs.shape_b])
    s = radius[pairs.shape_a] + radius[pairs.shape_b]
    n_a = np.einsum("pji,pj->pi", pairs.rot_a, pairs.normal)
    p_a = np.einsum("pji,pj->pi", pairs.rot_a, pairs.point - pairs.pos_a) / s[:, None]
    return (
        torch.from_numpy((pairs.overlap / rmin).astype(np.float32)),
        torch.from_numpy(n_a.astype(np.float32)),
        torch.from_numpy(p_a.astype(np.float32)),
    )


def predict_contact(model: ContactRegressor, pairs: PairSet, packed) -> dict:
    """Overlap (m), unit normal and contact point (world frame) predicted for every pair."""
    radius = packed.bounding_radius
    xab, xba, sa, sb = _tensors(pairs, packed)
    with torch.no_grad():
        o, n, p = (t.numpy().astype(np.float64) for t in model(xab, xba, sa, sb))
    rmin = np.minimum(radius[pairs.shape_a], radius[pairs.shape_b])
    s = radius[pairs.shape_a] + radius[pairs.shape_b]
    return {
        "overlap": o * rmin,
        "normal": np.einsum("pij,pj->pi", pairs.rot_a, n),
        "point": pairs.pos_a + np.einsum("pij,pj->pi", pairs.rot_a, p) * s[:, None],
    }
