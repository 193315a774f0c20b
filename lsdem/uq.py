"""Designs and analyses of parameter studies (uncertainty quantification), numpy, scipy and SALib only.

Designs are built in the unit hypercube ``[0, 1]^d`` and scaled to bounds, or mapped through the
quantile functions of the inputs by the caller:

* :func:`latin_hypercube`: one point per stratum ``[k/n, (k+1)/n)`` of every input;
* :func:`morris_design` and :func:`morris_indices`: one-at-a-time trajectories on a ``levels``
  grid and the elementary-effect statistics mu, mu* and sigma (Morris 1991, Campolongo 2007);
* :func:`sobol_design` and :func:`sobol_indices`: Saltelli's design and the first- and
  total-order Sobol indices.

Validation against data uses empirical distribution functions (ECDFs):

* :func:`area_metric`: the area between the ECDF of model outputs and that of the data (for a
  precise model CDF, the 1-Wasserstein distance), or the area by which the data ECDF leaves a
  probability box (p-box) of the model;
* :func:`pbox`: the envelope of the ECDFs of the aleatory samples drawn at each epistemic point,
  optionally widened by a relative numerical error band.

SALib is imported inside the functions that use it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import LsdemError


class StudyError(LsdemError, ValueError):
    """A design or an analysis cannot be made from the values given (bounds, sizes, samples)."""


def _bounds(bounds) -> np.ndarray:
    b = np.asarray(bounds, dtype=float)
    if b.ndim != 2 or b.shape[1] != 2 or b.shape[0] == 0:
        raise StudyError(f"bounds must have shape (d, 2) with d >= 1; got shape {b.shape}")
    if not np.all(np.isfinite(b)) or np.any(b[:, 1] <= b[:, 0]):
        raise StudyError(f"bounds must be finite with low < high for every input; got {b.tolist()}")
    return b


def _unit_problem(d: int) -> dict:
    return {"num_vars": d, "names": [f"x{i}" for i in range(d)], "bounds": [[0.0, 1.0]] * d}


def scale(unit, bounds) -> np.ndarray:
    """Points of the unit hypercube mapped linearly to ``bounds``.

    Parameters
    ----------
    unit : array (n, d)
        Values in [0, 1].
    bounds : array (d, 2)
        ``[low, high]`` of every input.

    Returns
    -------
    array (n, d)
    """
    b = _bounds(bounds)
    return b[:, 0] + np.asarray(unit, dtype=float) * (b[:, 1] - b[:, 0])


def latin_hypercube(bounds, samples: int, seed=None) -> np.ndarray:
    """A Latin hypercube (:class:`scipy.stats.qmc.LatinHypercube`) scaled to ``bounds``.

    Parameters
    ----------
    bounds : array (d, 2)
    samples : int
        Number of points n (>= 1).
    seed : int, optional

    Returns
    -------
    array (n, d)
        Every input has exactly one point in each of its n equal strata.
    """
    from scipy.stats import qmc

    b = _bounds(bounds)
    if int(samples) < 1:
        raise StudyError(f"samples must be >= 1; got {samples!r}")
    unit = qmc.LatinHypercube(d=len(b), seed=seed).random(int(samples))
    return scale(unit, b)


def morris_design(bounds, trajectories: int, levels: int = 4, seed=None) -> np.ndarray:
    """Morris trajectories (SALib ``morris`` sampler) scaled to ``bounds``.

    Parameters
    ----------
    bounds : array (d, 2)
    trajectories : int
        r (>= 2 for a sigma).
    levels : int
        Grid levels p (even, >= 2); the step is ``p / (2 (p - 1))`` of each range.
    seed : int, optional

    Returns
    -------
    array (r (d + 1), d)
        Row ``k (d + 1) + j + 1`` differs from row ``k (d + 1) + j`` in one input only.
    """
    from SALib.sample import morris

    b = _bounds(bounds)
    if int(trajectories) < 1:
        raise StudyError(f"trajectories must be >= 1; got {trajectories!r}")
    if int(levels) < 2 or int(levels) % 2:
        raise StudyError(f"levels must be an even number >= 2; got {levels!r}")
    unit = morris.sample(_unit_problem(len(b)), int(trajectories), num_levels=int(levels), seed=seed)
    return scale(unit, b)


def morris_step(levels: int = 4) -> float:
    """The grid step of a Morris design, as a fraction of each input's range."""
    return levels / (2.0 * (levels - 1))


def morris_indices(bounds, x, y, levels: int = 4, seed=None) -> dict:
    """Morris elementary-effect statistics (SALib ``morris.analyze``).

    Parameters
    ----------
    bounds : array (d, 2)
    x : array (r (d + 1), d)
        The design (:func:`morris_design`).
    y : array (r (d + 1),)
        One output per row.
    levels : int
    seed : int, optional
        For the bootstrap confidence of mu*.

    Returns
    -------
    dict
        ``mu``, ``mu_star``, ``sigma``, ``mu_star_conf``: arrays (d,), in output units per
        full range of each input (the elementary effect divided by the unit step).
    """
    from SALib.analyze import morris

    b = _bounds(bounds)
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.ndim != 2 or x.shape[1] != len(b) or x.shape[0] % (len(b) + 1) or y.shape != (x.shape[0],):
        raise StudyError(f"a Morris design of {len(b)} inputs needs x (r({len(b)}+1), {len(b)}) and y of its rows")
    if not np.all(np.isfinite(y)):
        raise StudyError("Morris outputs must be finite")
    problem = {"num_vars": len(b), "names": [f"x{i}" for i in range(len(b))], "bounds": b.tolist()}
    res = morris.analyze(problem, x, y, num_levels=int(levels), print_to_console=False, seed=seed)
    return {k: np.asarray(res[k], dtype=float) for k in ("mu", "mu_star", "sigma", "mu_star_conf")}


def sobol_design(bounds, samples: int, second_order: bool = False, seed=None) -> np.ndarray:
    """Saltelli's design for Sobol indices (SALib ``sobol`` sampler), scaled to ``bounds``.

    Parameters
    ----------
    bounds : array (d, 2)
    samples : int
        Base sample N, a power of 2.
    second_order : bool
    seed : int, optional

    Returns
    -------
    array (N (d + 2), d), or (N (2 d + 2), d) with ``second_order``
    """
    from SALib.sample import sobol

    b = _bounds(bounds)
    n = int(samples)
    if n < 2 or n & (n - 1):
        raise StudyError(f"Sobol samples must be a power of 2 (>= 2); got {samples!r}")
    unit = sobol.sample(_unit_problem(len(b)), n, calc_second_order=bool(second_order), seed=seed)
    return scale(unit, b)


def sobol_indices(bounds, y, second_order: bool = False, seed=None) -> dict:
    """First- and total-order Sobol indices (SALib ``sobol.analyze``) of outputs ``y`` of
    :func:`sobol_design`.

    Returns
    -------
    dict
        ``S1``, ``S1_conf``, ``ST``, ``ST_conf``: arrays (d,); ``S2`` (d, d) with ``second_order``.
    """
    from SALib.analyze import sobol

    b = _bounds(bounds)
    problem = {"num_vars": len(b), "names": [f"x{i}" for i in range(len(b))], "bounds": b.tolist()}
    res = sobol.analyze(
        problem, np.asarray(y, dtype=float), calc_second_order=bool(second_order), print_to_console=False, seed=seed
    )
    keys = ("S1", "S1_conf", "ST", "ST_conf") + (("S2",) if second_order else ())
    return {k: np.asarray(res[k], dtype=float) for k in keys}


# ----------------------------------------------------------------------------------- validation
def _sample(values, what: str) -> np.ndarray:
    v = np.asarray(values, dtype=float).ravel()
    if v.size == 0:
        raise StudyError(f"{what} is empty")
    if not np.all(np.isfinite(v)):
        raise StudyError(f"{what} holds non-finite values")
    return np.sort(v)


def ecdf(samples, at) -> np.ndarray:
    """The empirical CDF of ``samples`` (right-continuous) at the points ``at`` (same shape)."""
    s = _sample(samples, "samples")
    return np.searchsorted(s, np.asarray(at, dtype=float), side="right") / s.size


@dataclass(frozen=True)
class PBox:
    """A probability box: a lower and an upper CDF, step functions on common breakpoints.

    Attributes
    ----------
    x : array (m,)
        Sorted breakpoints (output units).
    lower, upper : array (m,)
        Values on ``[x[i], x[i+1])``; 0 below ``x[0]``, ``lower <= upper``, both 1 from ``x[-1]``.
    """

    x: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    def at(self, t) -> tuple[np.ndarray, np.ndarray]:
        """``(lower, upper)`` CDFs at the points ``t``."""
        i = np.searchsorted(self.x, np.asarray(t, dtype=float), side="right") - 1
        inside = i >= 0
        lo, up = np.zeros(np.shape(t)), np.zeros(np.shape(t))
        lo[inside], up[inside] = self.lower[i[inside]], self.upper[i[inside]]
        return lo, up


def pbox(samples_per_epistemic_point, relative_error=0.0) -> PBox:
    """The envelope of the ECDFs of the aleatory samples at each epistemic point.

    Parameters
    ----------
    samples_per_epistemic_point : sequence of arrays
        One array (n_k,) of outputs per epistemic point.
    relative_error : float
        Numerical band: every output ``v`` stands for the interval ``v +- relative_error |v|``,
        so that the upper CDF is the ECDF of the lowered samples and the lower CDF that of the
        raised ones.

    Returns
    -------
    PBox
    """
    sets = [_sample(s, f"samples of epistemic point {k}") for k, s in enumerate(samples_per_epistemic_point)]
    if not sets:
        raise StudyError("pbox needs at least one epistemic point")
    rel = float(relative_error)
    if not (np.isfinite(rel) and rel >= 0):
        raise StudyError(f"relative_error must be >= 0; got {relative_error!r}")
    low_sets = [s - rel * np.abs(s) for s in sets]
    high_sets = [s + rel * np.abs(s) for s in sets]
    x = np.unique(np.concatenate(low_sets + high_sets))
    upper = np.max([ecdf(s, x) for s in low_sets], axis=0)
    lower = np.min([ecdf(s, x) for s in high_sets], axis=0)
    return PBox(x, lower, upper)


def area_metric(model_samples, data) -> float:
    """The area validation metric between model outputs and data (output units).

    Parameters
    ----------
    model_samples : array (n,) or PBox
        Model outputs (their ECDF), or a p-box of the model (:func:`pbox`).
    data : array (m,)
        Observed values.

    Returns
    -------
    float
        For samples, the integral of ``|F_model(x) - F_data(x)|`` over x, which equals the
        1-Wasserstein distance of the two samples; for a p-box, the integral of the distance
        from ``F_data(x)`` to the interval ``[lower(x), upper(x)]`` (zero where the data ECDF lies
        inside the p-box).
    """
    d = _sample(data, "data")
    if isinstance(model_samples, PBox):
        box = model_samples
        grid = np.unique(np.concatenate([box.x, d]))
        lo, up = box.at(grid[:-1])
        fd = ecdf(d, grid[:-1])
        gap = np.maximum(0.0, np.maximum(lo - fd, fd - up))
    else:
        m = _sample(model_samples, "model samples")
        grid = np.unique(np.concatenate([m, d]))
        gap = np.abs(ecdf(m, grid[:-1]) - ecdf(d, grid[:-1]))
    return float(np.sum(gap * np.diff(grid)))
