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


def _table(rows, header=None) -> str:
    out = ["<table>"]
    if header:
        out.append("<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>")
    for row in rows:
        cells = (c if isinstance(c, _Html) else html.escape(_fmt(c)) for c in row)
        out.append("<tr>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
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
                ("path used", seg["path_used"]),
                ("why", seg["reason"]),
                ("grains", seg["n_grains"]),
                ("grains cut by the border", seg["n_border"]),
                ("voxel size (m)", seg["voxel_size"][0]),
                ("voxel size source", seg["voxel_size_note"]),
            ]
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
        rows = [("grains (segmented / true)", f"{metrics['n_pred']} / {metrics['n_truth']}")]
        for key in ("precision", "recall", "f1"):
            rows.append((f"{key} at IoU 0.5 / 0.75 / 0.9", " / ".join(f"{v:.3f}" for v in metrics[key].values())))
        for key in (
            "adapted_rand_error",
            "oversegmented_fraction",
            "undersegmented_fraction",
            "volume_rel_error_median",
            "size_area_metric",
        ):
            if key in metrics:
                rows.append((key.replace("_", " "), metrics[key]))
        for key in ("d10", "d50", "d60"):
            if key in metrics:
                rows.append((f"{key.upper()} relative error", metrics[key]["rel_error"]))
        parts.append("<h3>Against ground truth</h3>" + _table(rows))
    else:
        parts.append("<p class='note'>No ground truth given (--truth): no segmentation metrics.</p>")
    return "".join(parts)


def _library_section(library) -> str:
    if library is None:
        return "<p class='note'>No particle library found.</p>"
    stats = library.stats()
    sd = stats["size_distribution"]
    rows = [
        ("grains", stats["count"]),
        ("D10 / D50 / D60 (mm)", f"{sd['D10'] * 1e3:.4g} / {sd['D50'] * 1e3:.4g} / {sd['D60'] * 1e3:.4g}"),
        ("Cu = D60/D10", sd["Cu"]),
        ("Cc = D30^2/(D10 D60)", sd["Cc"]),
        ("shape polydispersity (RMS cv of the shape descriptors)", stats["shape_polydispersity"]),
        ("size polydispersity (cv of D)", stats["size_polydispersity"]),
        ("Zingg classes", ", ".join(f"{k}: {v}" for k, v in stats["zingg_counts"].items())),
    ]
    return "".join(
        [
            _table(rows),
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


def _simulation_section(run: Path, manifest: dict, library) -> tuple[str, dict | None]:
    sim_dir = run / "sim" if (run / "sim" / "simulation.json").is_file() else run
    summary = _json(sim_dir / "simulation.json")
    if summary is None:
        return "<p class='note'>No simulation in this run yet.</p>", None
    series = _json(sim_dir / "series.json") or {}
    rows = [
        ("scene", f"{summary['kind']} ({summary['scene']['source']})"),
        ("grains", summary["n_particles"]),
        (
            "energy balance error",
            f"{100 * summary['energy_relative_error']:.3f} % of the energy scale "
            f"({summary['energy_balance_error_J']:.3g} J, {summary['energy_phase']} phase)",
        ),
    ]
    for key, value in summary.get("chosen", {}).items():
        if isinstance(value, dict) and "value" in value:
            rows.append((key, f"{value['value']:.4g} ({value['why']})"))
        elif isinstance(value, (int, float)):
            rows.append((key.replace("_", " "), value))
        elif isinstance(value, dict):
            rows.append((key, "; ".join(f"{k}: {_fmt(v)}" for k, v in value.items())))
    phase_rows = [
        (
            p["name"],
            p["stopped_by"],
            p["time"],
            p["steps"],
            p["wall_s"],
            p["final"].get("packing_fraction", float("nan")),
            p["final"].get("coordination", float("nan")),
            f"{100 * p['final']['relative_error']:.3f} % ({p['final']['balance_error']:.3g} J)",
        )
        for p in summary["phases"]
    ]
    parts = [
        _table(rows),
        "<h3>Phases</h3>",
        _table(
            phase_rows,
            [
                "phase",
                "ended by",
                "simulated time (s)",
                "steps",
                "wall time (s)",
                "packing fraction",
                "mean coordination",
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
            + _table([(k, f"{v:.1f} s") for k, v in stages.items()], ["stage", "wall time"])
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
    return _table(rows) + f"<p class='note'>Methods and equations cited from:</p><ul>{refs}</ul>"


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
            ("peak stress ratio", f"{summary['peak_ratio']:.3f} at strain {100 * summary['peak_strain']:.2f} %"),
            ("peak friction angle", f"{summary['peak_friction_angle']:.1f} deg"),
            ("critical-state stress ratio", f"{summary['critical_ratio']:.3f}"),
            ("critical-state friction angle", f"{summary['critical_friction_angle']:.1f} deg"),
            ("dilatancy angle at peak", f"{summary['dilatancy_angle_at_peak']:.1f} deg"),
            (
                "critical state reached",
                f"{'yes' if summary['steady'] else 'no'} (drift of the ratio {100 * summary['ratio_drift']:.1f} %, "
                f"of the volumetric strain {100 * summary['volumetric_drift']:.2f} % over the last window)",
            ),
            ("inertial number (median)", f"{np.nanmedian(s['inertial_number'][1:]):.2g}"),
            ("servo error (largest, median over frames)", f"{100 * np.nanmedian(s['servo_error'][1:]):.1f} %"),
        ]
        html_ += _table(rows, ["measure", "value"])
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
        ("grid spacing (m)", res["grid_spacing"], res["reasons"]["grid_spacing"]),
        ("surface nodes per grain", res["n_nodes"], res["reasons"]["n_nodes"]),
        ("cells across D50", res["cells_per_d50"], ""),
    ]
    dt_over_tc = None
    if summary is not None:
        dt_over_tc = summary["dt_over_tc"]
        rows.append(
            (
                "time step (s)",
                summary["dt"],
                f"t_c / {1 / dt_over_tc:.0f}, t_c = {summary['t_c']:.3g} s (eq. 6 of the reference report)",
            )
        )
    errs = known_errors(res, dt_over_tc)
    return (
        _table(rows, ["choice", "value", "why"])
        + "<h3>What each choice is known to cost</h3>"
        + "<p class='note'>Known now: the accuracy figures measured by the tests (docs/shapes.md) and the engine's "
        "time-step rule. Not yet known: the error of contact forces and bulk results against node count and "
        "grid spacing, which needs a convergence study.</p>"
        + _table(
            [(e["quantity"], e["choice"], e["known_error"], e["source"]) for e in errs],
            ["quantity", "choice", "known error", "source"],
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
