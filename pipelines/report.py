"""The HTML report of a run folder: one self-contained file, figures embedded as base64 PNG.

Sections: segmentation (slices with label overlays, the path used and why, metrics against
ground truth when given), library (size distribution, descriptor histograms, Zingg diagram,
shape polydispersity), simulation (energy ledger and its balance error, packing fraction and
coordination over time, the final state from two views, stress-strain for the oedometer, run time
per stage), resolution (grid spacing, nodes, time step, and the error each is known to cost),
and the paths of the trajectory and surface files. Sections whose inputs the run folder lacks
say so. The figures are those of :mod:`lsdem.analysis.plots`, and of :mod:`pipelines.plots`
for what only the report draws.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path

import numpy as np

import imaging
import lsdem
from lsdem.analysis import plots as analysis_plots
from lsdem.atomic import atomic_path

from . import plots
from .bulk_measures import CUT_FRACTION
from .errors import PipelineError
from .manifest import read_manifest
from .resolution import known_errors

REPORT_NAME = "report.html"

_STYLE = """body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}
table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;padding:3px 8px;font-size:90%;
text-align:left}h2{border-bottom:2px solid #48c;padding-bottom:3px}img{max-width:100%}.note{color:#666}"""


def _img(fig, alt: str) -> str:
    """A figure embedded as a base64 PNG."""
    data = base64.b64encode(plots.png(fig)).decode()
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


class _Html(str):
    """A table cell already written as HTML (links, code), not escaped again."""


#: The mark of a dimensionless value (a ratio, a fraction, a count of nothing in particular).
DIMENSIONLESS = "(-)"


def quantity(value, unit: str, spec: str = ".4g") -> str:
    """``value`` written with its unit: ``quantity(2e-5, "m") == "2e-05 m"``.

    Parameters
    ----------
    value : float or int
        The number; NaN (not measured) is written ``n/a``.
    unit : str
        SI unit (``m``, ``s``, ``Pa``, ``N/m``, ``J``, ``%``, ``deg``, ...), a counted noun
        (``grains``, ``nodes``), or ``"-"`` for a dimensionless value, written ``(-)``.
    spec : str
        Format specification of the number.

    Returns
    -------
    str
    """
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return "n/a"
    unit = DIMENSIONLESS if unit == "-" else unit
    return f"{value:{spec}} {unit}"


def count(n: int, noun: str) -> str:
    """``n`` things: ``count(1, "grain") == "1 grain"``, ``count(14, "grain") == "14 grains"``."""
    return f"{int(n)} {noun if int(n) == 1 else noun + 's'}"


def percent(fraction, spec: str = ".3g") -> str:
    """A fraction written in per cent: ``percent(0.0156) == "1.56 %"``."""
    return quantity(100 * fraction, "%", spec)


def _table(rows, header=None, row_headers: bool = False) -> str:
    """An HTML table; with ``row_headers`` the first cell of each row is its label (``<th>``)."""
    out = ["<table>"]
    if header:
        out.append("<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>")
    for row in rows:
        cells = [c if isinstance(c, _Html) else html.escape(_fmt(c)) for c in row]
        tags = ["th" if row_headers and k == 0 else "td" for k in range(len(cells))]
        out.append("<tr>" + "".join(f"<{t}>{c}</{t}>" for t, c in zip(tags, cells)) + "</tr>")
    out.append("</table>")
    return "".join(out)


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _json(path: Path):
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:  # truncated, or not JSON
        raise PipelineError(
            f"{path}: unreadable record of the run ({exc}); run the command that wrote it again"
        ) from None


def _segmentation_section(run: Path, manifest: dict) -> str:
    seg = _json(run / "segmentation.json")
    if seg is None:
        return "<p class='note'>No segmentation in this run (the simulation started from a library).</p>"
    parts = [
        _table(
            [
                ("path used", seg["path_used"], seg["reason"]),
                ("grains", count(seg["n_grains"], "grain"), ""),
                ("grains cut by the border", count(seg["n_border"], "grain"), ""),
                ("voxel size", _voxel_size(seg["voxel_size"]), seg["voxel_size_note"]),
            ],
            ["measure", "value", "why"],
            row_headers=True,
        )
    ]
    doubt = seg.get("info", {}).get("implausible")
    if doubt:
        parts.append(f"<p><b>Warning:</b> {html.escape(doubt)}</p>")
    scan = manifest.get("options", {}).get("scan")
    try:
        volume = imaging.read_volume(scan, mmap=True) if scan else None
    except lsdem.LsdemError:
        volume = None
    labels = imaging.read_labels(run / "labels.h5") if (run / "labels.h5").is_file() else None
    truth_path = manifest.get("options", {}).get("truth")
    truth = imaging.read_labels(truth_path) if truth_path and Path(truth_path).is_file() else None
    crop = manifest.get("options", {}).get("crop")
    if volume is not None and labels is not None:
        grey = np.asarray(volume.data)
        if crop:
            box = tuple(slice(a, b) for a, b in crop)
            grey = grey[box]
            truth = truth[box] if truth is not None else None
        if grey.shape == labels.shape:
            parts.append(_img(plots.segmentation_slices(grey, labels, truth), "segmentation slices"))
    metrics = seg.get("metrics")
    if metrics:
        parts.append("<h3>Against ground truth</h3>" + _metrics_tables(metrics))
    else:
        parts.append("<p class='note'>No ground truth given (--truth): no segmentation metrics.</p>")
    return "".join(parts)


def _voxel_size(spacing) -> str:
    """The voxel size (m), one figure when the voxels are cubes, else z / y / x."""
    if len(set(spacing)) == 1:
        return quantity(spacing[0], "m")
    return " / ".join(quantity(v, "m") for v in spacing) + " (z / y / x)"


def _metrics_tables(metrics: dict) -> str:
    """The segmentation against ground truth: detection at each IoU threshold, then the rest."""
    detection = [
        (f"{float(t):g}", *(f"{metrics[k][t]:.3f}" for k in ("precision", "recall", "f1")))
        for t in metrics["precision"]
    ]
    rows = [
        ("grains (segmented / true)", f"{count(metrics['n_pred'], 'grain')} / {count(metrics['n_truth'], 'grain')}")
    ]
    labels = {
        "adapted_rand_error": ("adapted Rand error", "-"),
        "oversegmented_fraction": ("true grains split (fraction of the true grains)", "-"),
        "undersegmented_fraction": ("true grains merged (fraction of the true grains)", "-"),
        "volume_rel_error_median": ("grain volume error (median of |V / V_true - 1|)", "%"),
        "size_area_metric": ("size distribution distance (area between the CDFs of D)", "m"),
    }
    for key, (label, unit) in labels.items():
        if key in metrics:
            value = metrics[key]
            rows.append((label, percent(value) if unit == "%" else quantity(value, unit)))
    for key in ("d10", "d50", "d60"):
        if key in metrics:
            rows.append((f"{key.upper()} relative error", percent(metrics[key]["rel_error"])))
    return _table(detection, ["IoU threshold (-)", "precision (-)", "recall (-)", "F1 (-)"]) + _table(
        rows, ["measure", "value"], row_headers=True
    )


def _library_section(library) -> str:
    if library is None:
        return "<p class='note'>No particle library found.</p>"
    stats = library.stats()
    sd = stats["size_distribution"]
    d = " / ".join(quantity(sd[k] * 1e3, "mm") for k in ("D10", "D50", "D60"))
    rows = [
        ("grains", count(stats["count"], "grain")),
        ("D10 / D50 / D60", d),
        ("Cu = D60/D10", quantity(sd["Cu"], "-")),
        ("Cc = D30^2/(D10 D60)", quantity(sd["Cc"], "-")),
        ("shape polydispersity (RMS cv of the shape descriptors)", quantity(stats["shape_polydispersity"], "-")),
        ("size polydispersity (cv of D)", quantity(stats["size_polydispersity"], "-")),
        ("Zingg classes", ", ".join(f"{k}: {count(v, 'grain')}" for k, v in stats["zingg_counts"].items())),
    ]
    return "".join(
        [
            _table(rows, ["measure", "value"], row_headers=True),
            _img(analysis_plots.size_distribution(library), "size distribution"),
            _img(analysis_plots.descriptor_histograms(library), "descriptor histograms"),
            _img(analysis_plots.zingg_diagram(library), "Zingg diagram"),
        ]
    )


def _final_meshes(library, state) -> list:
    from scipy.spatial.transform import Rotation
    from skimage.measure import marching_cubes

    meshes = {}
    out = []
    q = np.asarray(state["quaternion"])
    rot = Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix()
    for i, s in enumerate(np.asarray(state["shape_id"])):
        s = int(s)
        if s not in meshes:
            ls = library.shapes[s].level_set
            step = 2 if min(ls.dims) > 12 else 1
            v, f, _, _ = marching_cubes(np.array(ls.phi), level=0.0, spacing=(ls.spacing,) * 3, step_size=step)
            meshes[s] = (v + np.asarray(ls.origin), f)
        v, f = meshes[s]
        out.append((v @ rot[i].T + np.asarray(state["position"])[i], f))
    return out


#: The unit of each value the simulation stage records under ``chosen`` (and in its nested
#: tables), by key; ``kn`` and ``relax_kn`` take the unit of their normal law.
CHOSEN_UNITS = {
    "d50": "m",
    "settle_max_time": "s",
    "relax_max_time": "s",
    "frame_interval": "s",
    "settle_threshold_J": "J",
    "count": "grains",
    "cell_width": "m",
    "box_width": "m",
    "initial_fraction": "-",
    "solid_volume": "m^3",
    "plate_start": "m",
    "bed_height": "m",
    "plate_speed": "m/s",
    "area": "m^2",
    "pressure": "Pa",
    "friction": "-",
    "rolling_friction": "-",
    "max_rate": "1/s",
    "rate": "1/s",
    "max_time": "s",
    "duration": "s",
    "inertial_number": "-",
}
_CHOSEN_LABELS = {"d50": "D50", "settle_threshold_J": "settle threshold", "kn": "kn (normal stiffness)"}
#: Entries of the nested tables that explain a choice rather than state it: shown under "why".
_EXPLANATIONS = ("servo",)


def _stiffness_unit(summary: dict, law: str | None = None) -> str:
    """The unit of ``kn`` under ``law`` (default: the scene material's normal law)."""
    from lsdem.engine.laws import normal

    law = law or summary.get("scene", {}).get("material", {}).get("normal_law", "linear")
    found = normal.normal_laws().get(law)
    return found.stiffness_units if found is not None else f"(units of the {law} law)"


def _chosen_value(key: str, value) -> str:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    unit = CHOSEN_UNITS.get(key)
    if unit == "grains":
        return count(value, "grain")
    if unit is None:  # a key this table does not know yet: the number as recorded
        return _fmt(value)
    return quantity(value, unit)


def _chosen_rows(summary: dict) -> list:
    """``(choice, value, why)`` of what the simulation stage chose (``simulation.json["chosen"]``);
    the element-test summaries are tabulated with their test."""
    rows = []
    for key, value in summary.get("chosen", {}).items():
        label = _CHOSEN_LABELS.get(key, key.replace("_", " "))
        if key.endswith("_summary"):
            continue
        if isinstance(value, dict) and "value" in value:  # a stiffness with the reason for it
            unit = _stiffness_unit(summary, value.get("law")) if key in ("kn", "relax_kn") else ""
            law = f" ({value['law']} law)" if "law" in value else ""
            rows.append((label, quantity(value["value"], unit) + law, value.get("why", "")))
        elif isinstance(value, dict):
            said = "; ".join(
                f"{k.replace('_', ' ')}: {_chosen_value(k, v)}" for k, v in value.items() if k not in _EXPLANATIONS
            )
            why = "; ".join(str(value[k]) for k in _EXPLANATIONS if k in value)
            rows.append((label, said, why))
        else:
            rows.append((label, _chosen_value(key, value), ""))
    return rows


def _simulation_section(run: Path, manifest: dict, library) -> tuple[str, dict | None]:
    sim_dir = run / "sim" if (run / "sim" / "simulation.json").is_file() else run
    summary = _json(sim_dir / "simulation.json")
    if summary is None:
        return "<p class='note'>No simulation in this run yet.</p>", None
    series = _json(sim_dir / "series.json") or {}
    rows = [
        ("scene", f"{summary['kind']} ({summary['scene']['source']})", ""),
        ("grains", count(summary["n_particles"], "grain"), ""),
        (
            "energy balance error",
            f"{percent(summary['energy_relative_error'])} of the energy scale "
            f"({quantity(summary['energy_balance_error_J'], 'J', '.3g')}, {summary['energy_phase']} phase)",
            "",
        ),
    ]
    rows += _chosen_rows(summary)
    phase_rows = [
        (
            p["name"],
            p["stopped_by"],
            p["time"],
            p["steps"],
            p["wall_s"],
            p["final"].get("packing_fraction", float("nan")),
            p["final"].get("coordination", float("nan")),
            f"{percent(p['final']['relative_error'])} ({quantity(p['final']['balance_error'], 'J', '.3g')})",
        )
        for p in summary["phases"]
    ]
    parts = [
        _table(rows, ["measure", "value", "why"], row_headers=True),
        "<h3>Phases</h3>",
        _table(
            phase_rows,
            [
                "phase",
                "ended by",
                "simulated time (s)",
                "time steps (-)",
                "wall time (s)",
                "packing fraction (-)",
                "mean coordination (-)",
                "energy balance error",
            ],
        ),
        "<p class='note'>Ended by: rule = the phase's criterion (settled: kinetic energy below the "
        "threshold; relaxed: overlaps below the tolerance), max_time = simulated-time cap, "
        "wall_clock = wall-clock cap. The relative balance error is measured against the largest energy "
        "magnitude of the phase; for phases starting at rest (relax, compress) that scale is small, and "
        "the absolute error in J is the figure to read.</p>",
    ]
    for name, s in series.items():
        parts.append(
            f"<h3>Energy ledger: {html.escape(name)}</h3>" + _img(analysis_plots.energy_ledger(s), f"energy {name}")
        )
    if series:
        parts.append(
            "<h3>Packing fraction and coordination</h3>"
            + _img(plots.packing_and_coordination(series), "packing and coordination")
            + f"<p class='note'>Packing fraction below {100 * CUT_FRACTION:g} % of the bed height, cut "
            "grains counted by the part of their level set inside (pipelines.bulk_measures, "
            "lsdem.analysis.packing_fraction).</p>"
        )
    if "compress" in series:
        compress = series["compress"]
        parts.append(
            "<h3>Oedometer: stress against strain</h3>"
            + _img(analysis_plots.stress_strain(compress["strain"], compress["stress"]), "stress strain")
        )
    for test in ("triaxial", "simple_shear"):
        if test in series:
            parts.append(_element_test_section(test, series[test]))
    state_path = sim_dir / "final_state.npz"
    if (sim_dir / "specimen_library.h5").is_file():  # the grains the simulation drew (e.g. spheres)
        library = lsdem.ParticleLibrary.load(sim_dir / "specimen_library.h5")
    if library is not None and state_path.is_file():
        with np.load(state_path) as state:
            meshes = _final_meshes(library, dict(state))
        parts.append("<h3>Final state</h3>" + _img(plots.render_packing(meshes), "final state"))
    stages = {k: v["wall_s"] for k, v in manifest.get("stages", {}).items() if k != "report"}
    if stages:
        parts.append(
            "<h3>Run time per stage</h3>"
            + _img(plots.stage_times(stages), "stage times")
            + _table([(k, quantity(v, "s", ".1f")) for k, v in stages.items()], ["stage", "wall time"])
        )
    files = [(f"trajectory ({p['name']})", sim_dir / p["trajectory"]) for p in summary["phases"]]
    pvd = summary.get("outputs", {}).get("paraview", {})
    files += [(f"ParaView series ({name})", sim_dir / path) for name, path in pvd.items()]
    files += [
        ("surfaces, VTK (ParaView)", sim_dir / "final.vtk"),
        ("surfaces, PLY", sim_dir / "final.ply"),
        ("time series (JSON)", sim_dir / "series.json"),
        ("final state (NumPy)", sim_dir / "final_state.npz"),
    ]
    parts.append("<h3>Files</h3>" + _table([(what, _link(run, path)) for what, path in files], ["what", "file"]))
    return "".join(parts), summary


def _link(run: Path, path: Path) -> str:
    """A link to ``path`` relative to the report (the run folder moves with its report)."""
    rel = Path(path).resolve().relative_to(run.resolve()).as_posix()
    if not Path(path).exists():
        return _Html(f"{html.escape(rel)} <span class='note'>(missing)</span>")
    return _Html(f"<a href='{html.escape(rel)}'>{html.escape(rel)}</a>")


#: Works the report's methods and equation numbers refer to.
REFERENCES = (
    "F. Radjai, Horizons in dry granular modeling: beyond DEM, IFPRI report SAR-115-01, 2023 "
    '(cited as "the reference report"; its equations numbered as there).',
    "R. Kawamoto, E. Andò, G. Viggiani, J. E. Andrade, Level set discrete element method for three-dimensional "
    "computations with triaxial case study, J. Mech. Phys. Solids 91, 1-13, 2016.",
    "R. Kawamoto, E. Andò, G. Viggiani, J. E. Andrade, All you need is shape: predicting shear banding in sand "
    "with LS-DEM, J. Mech. Phys. Solids 111, 375-392, 2018.",
)


def _provenance_section(run: Path, manifest: dict, summary) -> str:
    """Version, date, command lines, inputs (noting one that moved), seeds."""
    import time

    starts = manifest.get("provenance", [])
    rows = [("report written", f"{time.strftime('%Y-%m-%d %H:%M:%S %z')} by lsdem {lsdem.__version__}")]
    for k, p in enumerate(starts):
        what = "run started" if k == 0 else "resumed"
        rows.append(
            (
                what,
                _Html(
                    f"{p.get('started', '?')} by lsdem {p.get('lsdem_version', '?')} (Python {p.get('python', '?')}) "
                    f"in {html.escape(p.get('cwd', '?'))}: <code>{html.escape(p.get('command', '?'))}</code>"
                ),
            )
        )
    if not starts:
        rows.append(("run started", "not recorded (a run folder of an older lsdem)"))
    for key, value in manifest.get("options", {}).items():
        if isinstance(value, str) and key in ("scan", "scene", "library", "model", "truth"):
            where = html.escape(value)
            if not Path(value).exists():
                where += " <span class='note'>(not found there now: moved or deleted since the run)</span>"
            rows.append((f"input: {key}", _Html(where)))
    seeds = {}
    if summary is not None:
        for name, section in summary.get("scene", {}).get("sections", {}).items():
            seeds.update({f"{name}.{k}": v for k, v in section.items() if "seed" in k})
    rows.append(("seeds", ", ".join(f"{k} = {v}" for k, v in seeds.items()) or "none in the scene"))
    refs = "".join(f"<li>{html.escape(r)}</li>" for r in REFERENCES)
    return _table(rows, row_headers=True) + f"<p class='note'>Methods and equations cited from:</p><ul>{refs}</ul>"


def _element_test_section(test: str, s: dict) -> str:
    """Stress ratio and dilation against the loading strain, the summary in a table, and how each
    figure was determined (pipelines.element_phases)."""
    from lsdem.analysis import element_test_summary

    strain = s["axial"] if test == "triaxial" else s["shear"]
    run = {"strain": strain, "ratio": s["ratio"], "volumetric": s["volumetric"]}
    try:  # the summary of simulation.json, recomputed with the arrays the plot marks
        summary = element_test_summary(
            np.asarray(strain), np.asarray(s["ratio"]), np.asarray(s["volumetric"]), test=test
        )
    except lsdem.LsdemError:
        summary = None
    title = "Triaxial compression" if test == "triaxial" else "Simple shear"
    ratio = "q/p" if test == "triaxial" else "tau/sigma_n"
    html_ = f"<h3>{title}: {ratio} and dilation against strain</h3>" + _img(
        analysis_plots.element_test(run, test=test, summary=summary), f"{test} response"
    )
    if summary:
        rows = [
            (
                "peak stress ratio",
                f"{quantity(summary['peak_ratio'], '-', '.3f')} at strain {percent(summary['peak_strain'], '.2f')}",
            ),
            ("peak friction angle", quantity(summary["peak_friction_angle"], "deg", ".1f")),
            ("critical-state stress ratio", quantity(summary["critical_ratio"], "-", ".3f")),
            ("critical-state friction angle", quantity(summary["critical_friction_angle"], "deg", ".1f")),
            ("dilatancy angle at peak", quantity(summary["dilatancy_angle_at_peak"], "deg", ".1f")),
            (
                "critical state reached",
                f"{'yes' if summary['steady'] else 'no'} (drift of the ratio {percent(summary['ratio_drift'], '.1f')}, "
                f"of the volumetric strain {percent(summary['volumetric_drift'], '.2f')} over the last window)",
            ),
            ("inertial number (median)", quantity(float(np.nanmedian(s["inertial_number"][1:])), "-", ".2g")),
            ("servo error (largest, median over frames)", percent(float(np.nanmedian(s["servo_error"][1:])), ".1f")),
        ]
        html_ += _table(rows, ["measure", "value"], row_headers=True)
        method = summary.get("method", {})
        html_ += (
            "<p class='note'>" + "; ".join(f"{html.escape(k)}: {html.escape(v)}" for k, v in method.items()) + "</p>"
        )
    return html_


def _resolution_section(run: Path, library, summary) -> str:
    res = _json(run / "resolution.json")
    if res is None and library is not None:
        table = library.table()
        res = {
            "grid_spacing": float(np.median(table["grid_spacing"])),
            "n_nodes": int(np.median(table["n_nodes"])),
            "cells_per_d50": float(np.median(table["equivalent_diameter"]) / np.median(table["grid_spacing"])),
            "reasons": {"grid_spacing": "from the library", "n_nodes": "from the library"},
        }
    if res is None:
        return "<p class='note'>No resolution recorded.</p>"
    rows = [
        ("grid spacing", quantity(res["grid_spacing"], "m"), res["reasons"]["grid_spacing"]),
        ("surface nodes per grain", count(res["n_nodes"], "node"), res["reasons"]["n_nodes"]),
        ("cells across D50", quantity(res["cells_per_d50"], "cells"), ""),
    ]
    dt_over_tc = None
    if summary is not None:
        dt_over_tc = summary["dt_over_tc"]
        rows.append(
            (
                "time step",
                quantity(summary["dt"], "s"),
                f"{1 / dt_over_tc:.0f} steps per collision time t_c = {summary['t_c']:.3g} s "
                "(eq. 6 of the reference report)",
            )
        )
    errs = known_errors(res, dt_over_tc)
    return (
        _table(rows, ["choice", "value", "why"], row_headers=True)
        + "<h3>What each choice is known to cost</h3>"
        + "<p class='note'>Known now: the accuracy figures measured by the tests (docs/shapes.md) and the engine's "
        "time-step rule. Not yet known: the error of contact forces and bulk results against node count and "
        "grid spacing, which needs a convergence study.</p>"
        + _table(
            [(e["quantity"], e["choice"], e["known_error"], e["source"]) for e in errs],
            ["quantity", "choice", "known error", "source"],
            row_headers=True,
        )
    )


def write_report(run_dir) -> Path:
    """Write ``run_dir/report.html`` from what the run folder holds; returns its path."""
    run = Path(run_dir)
    if not run.is_dir():
        raise PipelineError(f"{run}: no such run folder")
    manifest = read_manifest(run)
    lib_path = run / "library.h5"
    if not lib_path.is_file():
        lib_path = Path(manifest.get("options", {}).get("library", lib_path))
    library = lsdem.ParticleLibrary.load(lib_path) if lib_path.is_file() else None
    sim_html, summary = _simulation_section(run, manifest, library)
    body = [
        f"<h1>lsdem run: {html.escape(str(run.resolve()))}</h1>",
        "<h2>Provenance</h2>",
        _provenance_section(run, manifest, summary),
        "<h2>Segmentation</h2>",
        _segmentation_section(run, manifest),
        "<h2>Particle library</h2>",
        _library_section(library),
        "<h2>Simulation</h2>",
        sim_html,
        "<h2>Resolution</h2>",
        _resolution_section(run, library, summary),
    ]
    doc = (
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>lsdem report</title><style>{_STYLE}</style>"
        f"</head><body>{''.join(body)}</body></html>"
    )
    path = run / REPORT_NAME
    with atomic_path(path) as tmp:
        Path(tmp).write_text(doc)
    return path
