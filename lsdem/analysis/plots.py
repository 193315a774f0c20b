"""Figures of particle libraries, packings and runs (matplotlib).

Libraries: size distribution, descriptor histograms, joint plot, Zingg diagram, 3-D grains,
overlaid CDFs. Packings: coordination distribution, fabric rose. Runs: measures against time
(:func:`evolution`, phase after phase), the energy ledger, stress against strain, element tests
(:func:`element_test`: stress ratio and dilation against the loading strain).

Every function builds a :class:`matplotlib.figure.Figure` directly, without pyplot, so it works
with any backend (Agg included) and changes no global state; in a notebook the returned figure
displays itself. matplotlib is imported when a function is called, not when :mod:`lsdem` is.
Sizes are drawn in millimetres.
"""

from __future__ import annotations

import numpy as np

from ..errors import LsdemError
from ..shapes.descriptors import SHAPE_DESCRIPTORS, ZINGG_THRESHOLD


def _figure(figsize):
    from matplotlib.figure import Figure

    return Figure(figsize=figsize, layout="constrained")


def _table(source) -> dict:
    return source.table() if hasattr(source, "table") else source


def size_distribution(source, size: str = "equivalent_diameter", marks=(10, 50, 60), label=None, fig=None):
    """Cumulative mass passing against grain size, with the D_x marked.

    Parameters
    ----------
    source : ParticleLibrary or dict
        A library or its descriptor table (needs ``size`` and ``volume``).
    size : str
        Size descriptor (m).
    marks : sequence of int
        Percentages whose D_x (:func:`lsdem.shapes.stats.size_distribution` interpolation) get a
        vertical line.
    label : str, optional
    fig : Figure, optional
        Draw on its first axes instead (to overlay libraries).

    Returns
    -------
    Figure
        One axes: one step line (the curve) and one vertical line per mark.
    """
    t = _table(source)
    d, v = np.asarray(t[size], float), np.asarray(t["volume"], float)
    order = np.argsort(d)
    passing = (np.cumsum(v[order]) - 0.5 * v[order]) / v.sum()
    if fig is None:
        fig = _figure((5, 3.4))
        ax = fig.add_subplot()
        ax.set_xlabel(f"{size} (mm)")
        ax.set_ylabel("mass passing (%)")
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
    else:
        ax = fig.axes[0]
    (line,) = ax.step(d[order] * 1e3, 100 * passing, where="mid", label=label)
    for p in marks:
        dp = float(np.interp(p / 100.0, passing, d[order]))
        ax.axvline(dp * 1e3, color=line.get_color(), ls=":", lw=0.8)
        ax.text(dp * 1e3, p, f" D{p}", color=line.get_color(), fontsize=8, va="bottom")
    if label is not None:
        ax.legend(fontsize=8)
    return fig


def descriptor_histograms(source, names=SHAPE_DESCRIPTORS, bins: int = 15):
    """One histogram per descriptor, with its mean and coefficient of variation.

    Parameters
    ----------
    source : ParticleLibrary or dict
    names : sequence of str
    bins : int

    Returns
    -------
    Figure
        ``len(names)`` axes with ``bins`` bars each.
    """
    t = _table(source)
    fig = _figure((2.6 * len(names), 2.6))
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    for ax, name in zip(axes, names):
        if name not in t:
            raise LsdemError(f"descriptor_histograms: no descriptor {name!r} in the table")
        values = np.asarray(t[name], float)
        ax.hist(values, bins=bins, color="tab:blue", alpha=0.8)
        ax.set_title(f"{name}\nmean {values.mean():.3f}, cv {values.std() / values.mean():.3f}", fontsize=9)
    axes[0].set_ylabel("grains")
    return fig


def joint_plot(source, x: str, y: str, bins: int = 15):
    """Scatter of two descriptors with their marginal histograms.

    Returns
    -------
    Figure
        Axes ``[joint, top marginal, right marginal]``; the joint holds one point per grain.
    """
    t = _table(source)
    a, b = np.asarray(t[x], float), np.asarray(t[y], float)
    fig = _figure((4.5, 4.5))
    grid = fig.add_gridspec(2, 2, width_ratios=(4, 1), height_ratios=(1, 4))
    ax = fig.add_subplot(grid[1, 0])
    top = fig.add_subplot(grid[0, 0], sharex=ax)
    right = fig.add_subplot(grid[1, 1], sharey=ax)
    ax.scatter(a, b, s=12)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    top.hist(a, bins=bins, color="tab:blue", alpha=0.8)
    right.hist(b, bins=bins, orientation="horizontal", color="tab:blue", alpha=0.8)
    top.tick_params(labelbottom=False)
    right.tick_params(labelleft=False)
    r = float(np.corrcoef(a, b)[0, 1]) if len(a) > 1 else float("nan")
    top.set_title(f"Pearson r = {r:.2f}", fontsize=9)
    return fig


def zingg_diagram(source, label=None, fig=None):
    """Zingg diagram: flatness S/I against elongation I/L, with the 2/3 class boundaries.

    Parameters
    ----------
    source : ParticleLibrary or dict
    label : str, optional
    fig : Figure, optional
        Add the points to an existing diagram.

    Returns
    -------
    Figure
        One axes; one scatter collection per call, with one point per grain.
    """
    t = _table(source)
    if fig is None:
        fig = _figure((4.2, 4.2))
        ax = fig.add_subplot()
        ax.axvline(ZINGG_THRESHOLD, color="k", lw=0.8)
        ax.axhline(ZINGG_THRESHOLD, color="k", lw=0.8)
        for x, y, name in (
            (0.83, 0.83, "equant"),
            (0.83, 0.33, "oblate"),
            (0.33, 0.83, "prolate"),
            (0.33, 0.33, "bladed"),
        ):
            ax.text(x, y, name, ha="center", va="center", color="gray")
        ax.set(xlim=(0, 1), ylim=(0, 1), xlabel="elongation I / L", ylabel="flatness S / I")
    else:
        ax = fig.axes[0]
    ax.scatter(t["elongation"], t["flatness"], s=14, label=label)
    if label is not None:
        ax.legend(fontsize=8, loc="lower left")
    return fig


def grain_views(library, shape_ids, ncols: int = 4, oversample: int = 1):
    """3-D views of chosen shapes: the surface mesh of each in its body frame (mm).

    Parameters
    ----------
    library : ParticleLibrary
    shape_ids : sequence of int
    ncols : int
    oversample : int
        Of :meth:`lsdem.Shape.surface_mesh` (1 is enough for a picture).

    Returns
    -------
    Figure
        One 3-D axes per shape, each with one ``plot_trisurf`` surface.
    """
    ids = [int(s) for s in shape_ids]
    if not ids:
        raise LsdemError("grain_views: no shape ids")
    ncols = min(int(ncols), len(ids))
    nrows = -(-len(ids) // ncols)
    fig = _figure((3.0 * ncols, 3.0 * nrows))
    for k, s in enumerate(ids):
        shape = library[s]
        mesh = shape.surface_mesh(oversample=oversample)
        v = np.asarray(mesh.vertices) * 1e3
        ax = fig.add_subplot(nrows, ncols, k + 1, projection="3d")
        ax.plot_trisurf(
            v[:, 0],
            v[:, 1],
            v[:, 2],
            triangles=np.asarray(mesh.faces),
            cmap="viridis",
            linewidth=0.0,
            antialiased=False,
        )
        half = np.abs(v).max()
        ax.set(xlim=(-half, half), ylim=(-half, half), zlim=(-half, half))
        ax.set_box_aspect((1, 1, 1))
        d = shape.descriptors
        ax.set_title(f"shape {s}: I/L {d['elongation']:.2f}, S/I {d['flatness']:.2f}", fontsize=8)
        ax.tick_params(labelsize=6)
    return fig


def compare_cdfs(library_a, library_b, names=SHAPE_DESCRIPTORS, labels=("a", "b")):
    """Overlaid empirical CDFs of two libraries, with the area metric and KS distance of each.

    Parameters
    ----------
    library_a, library_b : ParticleLibrary or dict
    names : sequence of str
        Descriptors to compare.
    labels : (str, str)

    Returns
    -------
    Figure
        One axes per descriptor, each with two step lines (a then b) and the area between them
        shaded; titles give ``d`` (area metric) and ``KS``.
    """
    from scipy import stats as sps

    ta, tb = _table(library_a), _table(library_b)
    fig = _figure((3.0 * len(names), 2.9))
    axes = fig.subplots(1, len(names), squeeze=False)[0]
    for ax, name in zip(axes, names):
        a, b = np.sort(np.asarray(ta[name], float)), np.sort(np.asarray(tb[name], float))
        grid = np.unique(np.concatenate([a, b]))
        fa = np.searchsorted(a, grid, side="right") / len(a)
        fb = np.searchsorted(b, grid, side="right") / len(b)
        ax.step(grid, fa, where="post", label=labels[0])
        ax.step(grid, fb, where="post", label=labels[1])
        ax.fill_between(grid, fa, fb, step="post", color="gray", alpha=0.3)
        d = float(sps.wasserstein_distance(a, b))
        ks = float(sps.ks_2samp(a, b).statistic)
        ax.set_title(f"{name}\nd = {d:.3g}, KS = {ks:.2f}", fontsize=9)
        ax.set_ylim(0, 1)
    axes[0].set_ylabel("CDF")
    axes[0].legend(fontsize=8)
    return fig


def coordination_distribution(result: dict, label=None):
    """Bar chart of the coordination distribution of :func:`lsdem.analysis.coordination`.

    Returns
    -------
    Figure
        One axes with one bar per value ``0 .. max`` and a vertical line at the mean.
    """
    values, counts = np.asarray(result["values"]), np.asarray(result["counts"])
    fig = _figure((4.5, 3.2))
    ax = fig.add_subplot()
    total = max(int(counts.sum()), 1)
    ax.bar(values, counts / total, width=0.8, label=label)
    ax.axvline(result["mean"], color="k", ls="--", lw=1.0)
    ax.set_xlabel("contacts per grain")
    ax.set_ylabel("fraction of grains")
    ax.set_title(f"mean Z = {result['mean']:.2f}", fontsize=9)
    ax.set_xticks(values)
    return fig


def fabric_rose(normals, plane: str = "xz", bins: int = 18, fabric=None):
    """Rose diagram (polar histogram) of contact normals projected on a plane.

    Each normal ``n`` and its opposite ``-n`` are counted (a contact has no sign), so the rose is
    centrally symmetric; normals perpendicular to the plane have no direction in it and are left
    out. With ``fabric`` the second-order fit ``r(theta) = (1 + a_ij m_i m_j)
    / (2 pi)`` in the plane (``m`` the in-plane unit direction, ``a_ij = (15/2) D``, restricted
    to the plane) is drawn over it, normalised like the bars.

    Parameters
    ----------
    normals : ndarray, shape (P, 3)
    plane : {"xy", "xz", "yz"}
        Angle measured from the first axis towards the second.
    bins : int
        Sectors over the full circle.
    fabric : ndarray, shape (3, 3), optional

    Returns
    -------
    Figure
        One polar axes with ``bins`` bars (and one line with ``fabric``).
    """
    axes_of = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}
    if plane not in axes_of:
        raise LsdemError(f"fabric_rose: plane must be one of {sorted(axes_of)}; got {plane!r}")
    a, b = axes_of[plane]
    n = np.asarray(normals, float).reshape(-1, 3)
    n = n[np.hypot(n[:, a], n[:, b]) > 1e-9 * np.linalg.norm(n, axis=1)]  # no direction in the plane
    theta = np.arctan2(n[:, b], n[:, a])
    theta = np.concatenate([theta, theta + np.pi]) % (2 * np.pi)
    edges = np.linspace(0, 2 * np.pi, int(bins) + 1)
    counts, _ = np.histogram(theta, bins=edges)
    width = edges[1] - edges[0]
    density = counts / max(counts.sum(), 1) / width
    fig = _figure((4.0, 4.0))
    ax = fig.add_subplot(projection="polar")
    ax.bar(edges[:-1] + 0.5 * width, density, width=width, alpha=0.7, edgecolor="k", lw=0.5)
    if fabric is not None:
        F = np.asarray(fabric, float)
        dev = F - np.trace(F) / 3 * np.eye(3)
        t = np.linspace(0, 2 * np.pi, 181)
        m = np.zeros((len(t), 3))
        m[:, a], m[:, b] = np.cos(t), np.sin(t)
        fit = 1.0 + 7.5 * np.einsum("ta,ab,tb->t", m, dev, m)
        fit = fit / np.sum(0.5 * (fit[1:] + fit[:-1]) * np.diff(t))
        ax.plot(t, fit, color="tab:red", lw=1.2)
    ax.set_title(f"contact normals in the {plane} plane", fontsize=9)
    ax.set_yticklabels([])
    return fig


def evolution(
    series: dict,
    keys=("packing_fraction", "coordination", "anisotropy", "p"),
    *,
    label=None,
    fig=None,
    time_shift: float = 0.0,
):
    """Measures of :func:`lsdem.analysis.run_measured` or ``Monitor.series()`` against time.

    Parameters
    ----------
    series : dict
        ``time`` (F,) (s) and every key (F,).
    keys : sequence of str
    label : str, optional
        Legend entry of these lines (e.g. the phase of a run).
    fig : Figure, optional
        Add the lines to an earlier :func:`evolution` figure of the same keys (phase after phase).
    time_shift : float
        Added to ``time`` (s), to draw a later phase after an earlier one.

    Returns
    -------
    Figure
        One axes per key (sharing the time axis), one line each per call.
    """
    t = np.asarray(series["time"], float) + float(time_shift)
    if fig is None:
        fig = _figure((6, 1.7 * len(keys)))
        axes = fig.subplots(len(keys), 1, sharex=True, squeeze=False)[:, 0]
        for ax, key in zip(axes, keys):
            ax.set_ylabel(key.replace("_", " "), fontsize=8)
            ax.grid(alpha=0.3)
        axes[-1].set_xlabel("time (s)")
    elif len(fig.axes) != len(keys):
        raise LsdemError(f"evolution: the figure has {len(fig.axes)} axes for {len(keys)} keys")
    axes = fig.axes
    for ax, key in zip(axes, keys):
        ax.plot(t, np.asarray(series[key], float), marker=".", label=label)
    if label is not None:
        axes[0].legend(fontsize=8)
    return fig


def energy_ledger(series: dict):
    """The energy ledger of a run over time and its balance error.

    Parameters
    ----------
    series : dict
        ``time`` (F,) (s) and the fields of :class:`lsdem.engine.energy.EnergyReport` (F,) (J;
        ``relative_error`` dimensionless), one value per frame.

    Returns
    -------
    Figure
        Two axes sharing the time axis: the energy terms (J), one line each: kinetic +
        rotational, gravitational less its initial value, elastic (normal + tangential),
        dissipated by damping, dissipated by friction, wall work; and the balance error (per
        cent of the energy scale), one line.
    """
    t = np.asarray(series["time"], float)

    def term(*names):
        return sum(np.asarray(series[n], float) for n in names)

    g = term("gravitational")
    terms = {
        "kinetic + rotational": term("kinetic", "rotational"),
        "gravitational - initial": g - g[0],
        "elastic": term("elastic_normal", "elastic_tangential"),
        "dissipated (damping)": term("dissipated_damping"),
        "dissipated (friction)": term("dissipated_friction"),
        "wall work": term("work_walls"),
    }
    fig = _figure((7, 5))
    ax, bx = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    for name, values in terms.items():
        ax.plot(t, values, label=name)
    ax.set_ylabel("energy (J)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    bx.plot(t, 100 * term("relative_error"), color="tab:red")
    bx.set_ylabel("balance error (%)")
    bx.set_xlabel("time (s)")
    bx.grid(alpha=0.3)
    return fig


def stress_strain(strain, stress, *, strain_name: str = "vertical strain", stress_name: str = "vertical stress"):
    """Stress against strain of a loading (e.g. the top plate of an oedometer).

    Parameters
    ----------
    strain : ndarray, shape (F,)
        Dimensionless; drawn in per cent.
    stress : ndarray, shape (F,)
        Pa.
    strain_name, stress_name : str
        Axis labels (units are added).

    Returns
    -------
    Figure
        One axes with one line.
    """
    e, s = np.asarray(strain, float), np.asarray(stress, float)
    if e.shape != s.shape:
        raise LsdemError(f"stress_strain: strain {e.shape} and stress {s.shape} differ in shape")
    fig = _figure((5, 3.5))
    ax = fig.add_subplot()
    ax.plot(100 * e, s, marker=".")
    ax.set_xlabel(f"{strain_name} (%)")
    ax.set_ylabel(f"{stress_name} (Pa)")
    ax.grid(alpha=0.3)
    return fig


def element_test(series, *, test: str = "triaxial", summary=None):
    """Stress ratio and dilation against the loading strain of element tests, run over run.

    Parameters
    ----------
    series : dict or list of dict
        One run or several to overlay (e.g. scanned grains against spheres), each with
        ``strain`` (F,) (the axial strain or ``gamma``, compression positive), ``ratio`` (F,)
        (``q / p`` or ``tau / sigma_n``), ``volumetric`` (F,) (compression positive) and an
        optional ``label`` (legend entry).
    test : {"triaxial", "simple_shear"}
        Names the axes.
    summary : dict or list of dict, optional
        :func:`lsdem.analysis.element_test_summary` of each run (a list as long as ``series``,
        ``None`` entries allowed): marks the peak, shades the critical window and writes
        ``phi_peak`` and ``phi_cs``.

    Returns
    -------
    Figure
        Two axes sharing the strain axis (%): the stress ratio, and the dilation
        ``-volumetric`` (%, upward for dilation). Their first lines are the runs, in order; then,
        per summary, the peak marker and the critical ratio over the window (upper axes), a
        dotted line at the peak strain (lower axes), a shaded span over the critical window
        (both axes), and two annotations (upper axes): ``phi_peak`` at the peak and ``phi_cs``
        at the end of the critical window.
    """
    from .element import TESTS

    if test not in TESTS:
        raise LsdemError(f"element_test: test must be one of {list(TESTS)}; got {test!r}")
    runs = [series] if isinstance(series, dict) else list(series)
    if not runs:
        raise LsdemError("element_test: series holds no run")
    if summary is None:
        summaries = [None] * len(runs)
    else:
        summaries = [summary] if isinstance(summary, dict) else list(summary)
        if len(summaries) != len(runs):
            raise LsdemError(f"element_test: summary has {len(summaries)} entries for {len(runs)} runs")
    curves = []
    for k, run in enumerate(runs):
        for key in ("strain", "ratio", "volumetric"):
            if key not in run:
                raise LsdemError(f"element_test: run {k} has no {key!r} array")
        e, r, v = (np.asarray(run[key], float) for key in ("strain", "ratio", "volumetric"))
        if not e.shape == r.shape == v.shape or e.ndim != 1:
            raise LsdemError(
                f"element_test: run {k}: strain {e.shape}, ratio {r.shape} and volumetric {v.shape} differ in shape"
            )
        curves.append((e, r, v, run.get("label")))
    triaxial = test == "triaxial"
    fig = _figure((6, 5.5))
    ax, bx = fig.subplots(2, 1, sharex=True)
    colours = []
    for e, r, _, label in curves:
        (line,) = ax.plot(100 * e, r, label=label)
        colours.append(line.get_color())
    for (e, _, v, label), colour in zip(curves, colours):
        bx.plot(100 * e, -100 * v, color=colour, label=label)
    for colour, summ in zip(colours, summaries):
        if summ is None:
            continue
        lo, hi = 100 * np.asarray(summ["critical_range"], float)
        peak = 100 * float(summ["peak_strain"])
        ax.plot([peak], [summ["peak_ratio"]], marker="o", ls="none", color=colour)
        ax.plot([lo, hi], [summ["critical_ratio"]] * 2, ls="--", color=colour)
        bx.axvline(peak, ls=":", lw=0.8, color=colour)
        for axes in (ax, bx):
            axes.axvspan(lo, hi, color=colour, alpha=0.12, lw=0)
        for text, xy, ha, dx in (
            (f"phi_peak = {summ['peak_friction_angle']:.1f} deg", (peak, summ["peak_ratio"]), "left", 4),
            (f"phi_cs = {summ['critical_friction_angle']:.1f} deg", (hi, summ["critical_ratio"]), "right", 0),
        ):
            ax.annotate(
                text, xy, xytext=(dx, 4), textcoords="offset points", ha=ha, va="bottom", fontsize=8, color=colour
            )
    ax.margins(y=0.15)  # room for the annotations
    ax.set_ylabel("stress ratio q/p" if triaxial else "stress ratio tau/sigma_n")
    bx.set_ylabel("dilation, -eps_v (%)")
    bx.set_xlabel("axial strain, eps_a (%)" if triaxial else "shear strain, gamma (%)")
    for axes in (ax, bx):
        axes.grid(alpha=0.3)
    if any(label is not None for *_, label in curves):
        ax.legend(fontsize=8, loc="upper right")
    return fig
