"""Figures of the report that only the report draws, and the PNG encoding of every figure.

The figures of libraries and packings, the energy ledger, the measures against time and the
stress-strain curve are those of :mod:`lsdem.analysis.plots`; here are the segmentation
overlays, the run time per stage, the 3-D render of the final packing, the packing fraction and
coordination of a run phase after phase (:func:`lsdem.analysis.plots.evolution` once per
phase), and :func:`png`, which encodes any of them for the HTML report. Every function builds a
:class:`matplotlib.figure.Figure` without pyplot.
"""

from __future__ import annotations

import io

import numpy as np


def _figure(figsize):
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def png(fig) -> bytes:
    """The figure as PNG bytes (90 dpi, tight bounding box)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    return buf.getvalue()


def _overlay(ax, grey, labels, title):
    ax.imshow(grey, cmap="gray", interpolation="nearest")
    if labels is not None:
        shown = np.ma.masked_where(labels == 0, labels % 20)
        ax.imshow(shown, cmap="tab20", alpha=0.4, interpolation="nearest", vmin=0, vmax=19)
    ax.set_title(title, fontsize=9)
    ax.set_axis_off()


def segmentation_slices(grey, labels, truth=None):
    """Central z, y and x slices of the scan with the labels overlaid (and the ground truth)."""
    grey = np.asarray(grey, dtype=np.float32)
    rows = 2 if truth is not None else 1
    fig = _figure((10, 3.4 * rows))
    axes = fig.subplots(rows, 3, squeeze=False)
    c = [n // 2 for n in grey.shape]
    cuts = [
        (np.s_[c[0], :, :], f"z = {c[0]} (y down, x right)"),
        (np.s_[:, c[1], :], f"y = {c[1]} (z down, x right)"),
        (np.s_[:, :, c[2]], f"x = {c[2]} (z down, y right)"),
    ]
    for k, (cut, name) in enumerate(cuts):
        _overlay(axes[0, k], grey[cut], labels[cut], f"labels, {name}")
        if truth is not None:
            _overlay(axes[1, k], grey[cut], truth[cut], f"ground truth, {name}")
    return fig


def packing_and_coordination(phases: dict):
    """Packing fraction and mean coordination number over time, phase after phase.

    Parameters
    ----------
    phases : dict of str -> dict
        Per phase, in order, its series: ``time`` (s), ``packing_fraction``, ``coordination``.
    """
    from lsdem.analysis.plots import evolution

    fig, offset = None, 0.0
    for name, s in phases.items():
        fig = evolution(s, ("packing_fraction", "coordination"), label=name, fig=fig, time_shift=offset - s["time"][0])
        offset += s["time"][-1] - s["time"][0]
    fig.axes[1].set_ylabel("mean coordination", fontsize=8)
    fig.axes[-1].set_xlabel("time since the first phase began (s)")
    return fig


def stage_times(stages: dict):
    """Wall time per stage."""
    fig = _figure((5, 0.5 + 0.4 * len(stages)))
    ax = fig.add_subplot()
    names = list(stages)
    ax.barh(names, [stages[n] for n in names])
    ax.invert_yaxis()
    ax.set_xlabel("wall time (s)")
    return fig


def _view(theta_deg, elev_deg):
    th, el = np.radians(theta_deg), np.radians(elev_deg)
    rz = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, np.cos(el), -np.sin(el)], [0, np.sin(el), np.cos(el)]])
    return rx @ rz


def render_packing(meshes, views=((-60, -70), (-60, -20))):
    """The grains' surfaces from two views (painter's algorithm, Lambert shading).

    Parameters
    ----------
    meshes : list of (vertices (V, 3), faces (F, 3))
        One world-frame mesh per grain.
    views : pairs of (azimuth, elevation) in degrees
    """
    from matplotlib import colormaps
    from matplotlib.collections import PolyCollection

    colours = colormaps["tab20"](np.arange(len(meshes)) % 20)[:, :3]
    fig = _figure((5 * len(views), 4.5))
    axes = fig.subplots(1, len(views))
    light = np.array([0.3, 0.4, 1.0])
    light /= np.linalg.norm(light)
    for ax, (az, el) in zip(np.atleast_1d(axes), views):
        rot = _view(az, el)
        polys, depth, shade = [], [], []
        for k, (v, f) in enumerate(meshes):
            p = v @ rot.T
            tri = p[f]
            n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-30
            facing = n[:, 2] > 0
            tri, n = tri[facing], n[facing]
            polys.append(tri[:, :, :2])
            depth.append(tri[:, :, 2].mean(axis=1))
            lam = 0.35 + 0.65 * np.clip(n @ light, 0, 1)
            shade.append(lam[:, None] * colours[k][None, :])
        polys, depth, shade = np.concatenate(polys), np.concatenate(depth), np.concatenate(shade)
        order = np.argsort(depth)
        ax.add_collection(PolyCollection(polys[order] * 1e3, facecolors=shade[order], edgecolors="none"))
        xy = polys.reshape(-1, 2) * 1e3
        ax.set_xlim(xy[:, 0].min(), xy[:, 0].max())
        ax.set_ylim(xy[:, 1].min(), xy[:, 1].max())
        ax.set_aspect("equal")
        ax.set_title(f"azimuth {az} deg, elevation {90 + el} deg (mm)", fontsize=9)
    return fig
