"""Figures of the report (matplotlib, Agg backend); each function returns PNG bytes."""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402

from lsdem.descriptors import SHAPE_DESCRIPTORS, ZINGG_THRESHOLD  # noqa: E402


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def _overlay(ax, grey, labels, title):
    ax.imshow(grey, cmap="gray", interpolation="nearest")
    if labels is not None:
        shown = np.ma.masked_where(labels == 0, labels % 20)
        ax.imshow(shown, cmap="tab20", alpha=0.4, interpolation="nearest", vmin=0, vmax=19)
    ax.set_title(title, fontsize=9)
    ax.set_axis_off()


def segmentation_slices(grey, labels, truth=None) -> bytes:
    """Central z, y and x slices of the scan with the labels overlaid (and the ground truth)."""
    grey = np.asarray(grey, dtype=np.float32)
    rows = 2 if truth is not None else 1
    fig, axes = plt.subplots(rows, 3, figsize=(10, 3.4 * rows), squeeze=False)
    c = [n // 2 for n in grey.shape]
    cuts = [(np.s_[c[0], :, :], f"z = {c[0]} (y down, x right)"), (np.s_[:, c[1], :], f"y = {c[1]} (z down, x right)"),
            (np.s_[:, :, c[2]], f"x = {c[2]} (z down, y right)")]
    for k, (cut, name) in enumerate(cuts):
        _overlay(axes[0, k], grey[cut], labels[cut], f"labels, {name}")
        if truth is not None:
            _overlay(axes[1, k], grey[cut], truth[cut], f"ground truth, {name}")
    return _png(fig)


def size_distribution(diameters, volumes) -> bytes:
    """Cumulative mass passing against the volume-equivalent diameter."""
    d, v = np.asarray(diameters, float), np.asarray(volumes, float)
    order = np.argsort(d)
    passing = np.cumsum(v[order]) / v.sum()
    fig, ax = plt.subplots(figsize=(5, 3.4))
    ax.step(d[order] * 1e3, 100 * passing, where="post")
    ax.set_xlabel("volume-equivalent diameter (mm)")
    ax.set_ylabel("mass passing (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    return _png(fig)


def descriptor_histograms(table) -> bytes:
    """Histograms of the dimensionless shape descriptors."""
    fig, axes = plt.subplots(1, len(SHAPE_DESCRIPTORS), figsize=(14, 2.8))
    for ax, name in zip(axes, SHAPE_DESCRIPTORS):
        values = np.asarray(table[name], float)
        ax.hist(values, bins=15, color="tab:blue", alpha=0.8)
        ax.set_title(f"{name}\nmean {values.mean():.3f}, cv {values.std() / values.mean():.3f}", fontsize=9)
    axes[0].set_ylabel("grains")
    return _png(fig)


def zingg_diagram(table) -> bytes:
    """Zingg diagram: flatness S/I against elongation I/L, with the 2/3 class boundaries."""
    fig, ax = plt.subplots(figsize=(4.2, 4.2))
    ax.scatter(table["elongation"], table["flatness"], s=14)
    ax.axvline(ZINGG_THRESHOLD, color="k", lw=0.8)
    ax.axhline(ZINGG_THRESHOLD, color="k", lw=0.8)
    for x, y, name in ((0.83, 0.83, "equant"), (0.83, 0.33, "oblate"), (0.33, 0.83, "prolate"), (0.33, 0.33, "bladed")):
        ax.text(x, y, name, ha="center", va="center", color="gray")
    ax.set(xlim=(0, 1), ylim=(0, 1), xlabel="elongation I / L", ylabel="flatness S / I")
    return _png(fig)


def energy_ledger(series: dict) -> bytes:
    """Energy terms over time of one phase (relative to their start) and the balance error."""
    t = np.asarray(series["time"])
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(7, 5), sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    g = np.asarray(series["gravitational"])
    terms = {"kinetic + rotational": np.asarray(series["kinetic_total"]),
             "gravitational - initial": g - g[0],
             "elastic": np.asarray(series["elastic_normal"]) + np.asarray(series["elastic_tangential"]),
             "dissipated (damping)": np.asarray(series["dissipated_damping"]),
             "dissipated (friction)": np.asarray(series["dissipated_friction"]),
             "wall work": np.asarray(series["work_walls"])}
    for name, values in terms.items():
        ax.plot(t, values, label=name)
    ax.set_ylabel("energy (J)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    bx.plot(t, 100 * np.asarray(series["relative_error"]), color="tab:red")
    bx.set_ylabel("balance error (%)")
    bx.set_xlabel("time (s)")
    bx.grid(alpha=0.3)
    return _png(fig)


def packing_and_coordination(phases: dict) -> bytes:
    """Packing fraction and mean coordination number over time, phase after phase."""
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(7, 4.5), sharex=True)
    offset = 0.0
    for name, s in phases.items():
        t = offset + np.asarray(s["time"]) - s["time"][0]
        ax.plot(t, s["packing_fraction"], label=name)
        bx.plot(t, s["coordination"], label=name)
        offset = t[-1]
    ax.set_ylabel("packing fraction")
    bx.set_ylabel("mean coordination")
    bx.set_xlabel("time since the first phase began (s)")
    ax.legend(fontsize=8)
    for a in (ax, bx):
        a.grid(alpha=0.3)
    return _png(fig)


def stress_strain(series: dict) -> bytes:
    """Oedometer: vertical stress on the top plate against vertical strain."""
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot(100 * np.asarray(series["strain"]), series["stress"], marker=".")
    ax.set_xlabel("vertical strain (%)")
    ax.set_ylabel("vertical stress (Pa)")
    ax.grid(alpha=0.3)
    return _png(fig)


def stage_times(stages: dict) -> bytes:
    """Wall time per stage."""
    fig, ax = plt.subplots(figsize=(5, 0.5 + 0.4 * len(stages)))
    names = list(stages)
    ax.barh(names, [stages[n] for n in names])
    ax.invert_yaxis()
    ax.set_xlabel("wall time (s)")
    return _png(fig)


def _view(theta_deg, elev_deg):
    th, el = np.radians(theta_deg), np.radians(elev_deg)
    rz = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
    rx = np.array([[1, 0, 0], [0, np.cos(el), -np.sin(el)], [0, np.sin(el), np.cos(el)]])
    return rx @ rz


def render_packing(meshes, views=((-60, -70), (-60, -20))) -> bytes:
    """The grains' surfaces from two views (painter's algorithm, Lambert shading).

    Parameters
    ----------
    meshes : list of (vertices (V, 3), faces (F, 3))
        One world-frame mesh per grain.
    views : pairs of (azimuth, elevation) in degrees
    """
    colours = plt.get_cmap("tab20")(np.arange(len(meshes)) % 20)[:, :3]
    fig, axes = plt.subplots(1, len(views), figsize=(5 * len(views), 4.5))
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
    return _png(fig)
