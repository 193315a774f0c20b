"""Statistics of a particle library and comparison of two libraries.

Definitions:

- Size distribution by mass: grains sorted by size (the volume-equivalent diameter by default),
  the cumulative mass fraction at the middle of each grain's mass step, and ``D_x`` the size
  below which x % of the mass lies (linear interpolation). Uniformity ``Cu = D60 / D10`` and
  curvature ``Cc = D30^2 / (D10 D60)``. All grains share one density, so mass is volume.
- For each descriptor: mean, standard deviation (ddof 0), coefficient of variation and the
  5, 25, 50, 75, 95 % quantiles.
- Shape polydispersity: the root mean square of the coefficients of variation of the
  dimensionless shape descriptors (sphericity, elongation, flatness, convexity, roundness).
  0 when all grains have the same shape whatever their size; 0.1 means the shapes typically vary
  by 10 % about their means.
- Comparison: for every descriptor, the area validation metric ``d = integral |F1(x) - F2(x)| dx``
  between the two empirical CDFs (eq. 31 of the reference report; in the descriptor's units, it
  equals the 1-Wasserstein distance) and the two-sample Kolmogorov-Smirnov distance
  ``sup |F1 - F2|`` with its p-value; for the size, the area metric between the mass-weighted CDFs.
"""

from __future__ import annotations

import numpy as np

from ..errors import ShapeError
from .descriptors import SHAPE_DESCRIPTORS

QUANTILES = (0.05, 0.25, 0.5, 0.75, 0.95)


def size_distribution(sizes: np.ndarray, masses: np.ndarray) -> dict:
    """D10, D30, D50, D60, Cu and Cc of a mass-weighted size distribution.

    Parameters
    ----------
    sizes : ndarray, shape (n,)
        Grain sizes (length).
    masses : ndarray, shape (n,)
        Grain masses (or volumes).
    """
    sizes = np.asarray(sizes, dtype=np.float64)
    masses = np.asarray(masses, dtype=np.float64)
    if sizes.size == 0 or sizes.shape != masses.shape or np.any(masses < 0) or masses.sum() <= 0:
        raise ShapeError("size distribution needs matching, non-negative sizes and masses")
    order = np.argsort(sizes)
    s, m = sizes[order], masses[order]
    passing = (np.cumsum(m) - 0.5 * m) / m.sum()
    d = {f"D{p}": float(np.interp(p / 100.0, passing, s)) for p in (10, 30, 50, 60)}
    d["Cu"] = d["D60"] / d["D10"]
    d["Cc"] = d["D30"] ** 2 / (d["D10"] * d["D60"])
    return d


def describe(values: np.ndarray) -> dict:
    """Mean, std, coefficient of variation and quantiles of one descriptor."""
    v = np.asarray(values, dtype=np.float64)
    # the spread of v - v[0] is the same, but exactly 0 for equal values and less cancellation
    mean, std = float(v.mean()), float((v - v[0]).std())
    out = {"mean": mean, "std": std, "cv": std / abs(mean) if mean != 0 else float("nan")}
    out.update({f"q{int(100 * q):02d}": float(q_) for q, q_ in zip(QUANTILES, np.quantile(v, QUANTILES))})
    return out


def shape_polydispersity(table: dict) -> float:
    """RMS coefficient of variation of the dimensionless shape descriptors (module docstring)."""
    cvs = [describe(table[name])["cv"] for name in SHAPE_DESCRIPTORS]
    return float(np.sqrt(np.mean(np.square(cvs))))


def _numeric(table: dict) -> list[str]:
    return [k for k, v in table.items() if k != "shape_id" and np.asarray(v).dtype.kind in "fiu"]


def library_stats(library, size: str = "equivalent_diameter") -> dict:
    """Statistics of a library.

    Parameters
    ----------
    library : ParticleLibrary
    size : str
        Descriptor used as grain size (e.g. ``"length_I"`` for a sieve-like size).

    Returns
    -------
    dict
        ``count``, ``size_distribution`` (see :func:`size_distribution`), ``descriptors``
        (name -> :func:`describe`), ``shape_polydispersity``, ``size_polydispersity``
        (coefficient of variation of the size), ``zingg_counts``.
    """
    table = library.table()
    if size not in table:
        raise ShapeError(f"unknown size descriptor {size!r}; choose one of {_numeric(table)}")
    sizes = np.asarray(table[size], dtype=np.float64)
    classes, counts = np.unique(table["zingg_class"].astype(str), return_counts=True)
    return {
        "count": len(library),
        "size_descriptor": size,
        "size_distribution": size_distribution(sizes, table["volume"]),
        "descriptors": {k: describe(table[k]) for k in _numeric(table)},
        "shape_polydispersity": shape_polydispersity(table),
        "size_polydispersity": float(sizes.std() / sizes.mean()),
        "zingg_counts": dict(zip(classes.tolist(), counts.tolist())),
    }


def area_metric(a: np.ndarray, b: np.ndarray, weights_a=None, weights_b=None) -> float:
    """Area between two empirical CDFs, ``integral |F_a - F_b| dx`` (units of the values)."""
    from scipy import stats as sps  # on use: scipy.stats is slow to load

    return float(sps.wasserstein_distance(a, b, weights_a, weights_b))


def compare_libraries(library_a, library_b, descriptors=None, size: str = "equivalent_diameter") -> dict:
    """Compare the descriptor distributions of two libraries.

    Returns
    -------
    dict
        descriptor name -> ``{"area_metric", "ks", "ks_pvalue", "mean_a", "mean_b"}``, plus the key
        ``"size_by_mass"`` with the area metric between the mass-weighted size CDFs.
    """
    from scipy import stats as sps  # on use: scipy.stats is slow to load

    ta, tb = library_a.table(), library_b.table()
    names = descriptors or [k for k in _numeric(ta) if k in tb]
    out = {}
    for name in names:
        if name not in ta or name not in tb:
            raise ShapeError(f"descriptor {name!r} is not in both libraries")
        a, b = np.asarray(ta[name], float), np.asarray(tb[name], float)
        ks = sps.ks_2samp(a, b)
        out[name] = {
            "area_metric": area_metric(a, b),
            "ks": float(ks.statistic),
            "ks_pvalue": float(ks.pvalue),
            "mean_a": float(a.mean()),
            "mean_b": float(b.mean()),
        }
    out["size_by_mass"] = {"area_metric": area_metric(ta[size], tb[size], ta["volume"], tb["volume"])}
    return out
