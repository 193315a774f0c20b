"""The analysis of a parameter study (:mod:`pipelines.study`): the results table, the indices,
p-boxes and validation against data, their plots and the study report.

By design:

* **morris**: mu*, mu and sigma of every input (:func:`lsdem.uq.morris_indices`) from the
  trajectories whose runs all succeeded, and the ranking by mu*.
* **lhs**: mean, standard deviation, 5/50/95 % quantiles and Spearman rank correlations; Sobol
  first- and total-order indices of a polynomial chaos emulator fitted to the runs
  (:func:`lsdem.uq.fit_emulator`), with its leave-one-out error (``q2``, ``loo_rmse``); the
  p-box of the output (its ECDF widened by each run's numerical band).
* **nested**: per epistemic point the mean and spread of the aleatory samples; the p-box, the
  envelope of the aleatory ECDFs over the epistemic points widened by each run's numerical band
  (:func:`lsdem.uq.pbox`), and its 5/50/95 % quantile intervals.

For every output the numerical band (the expected discretisation error of its quantity, relative)
is summarised, and, where ``[validation]`` gives measured data, the area validation metric of
the output's CDF and of its p-box (:func:`lsdem.uq.area_metric`).
"""

from __future__ import annotations

import csv
import datetime
import json
from pathlib import Path

import numpy as np

from lsdem.atomic import atomic_hdf5, atomic_path

from .errors import PipelineError
from .manifest import write_json

#: ``format`` and ``format_version`` of ``results.h5``.
RESULTS_FORMAT, RESULTS_FORMAT_VERSION = "lsdem-study-results", 1
#: Probabilities at which p-box quantile intervals are reported.
PBOX_LEVELS = (0.05, 0.5, 0.95)


# ------------------------------------------------------------------------------------------ table
def write_results(out_dir, study, rows: list) -> None:
    """``results.json`` (the rows) and ``results.h5`` (one column per field, one entry per row),
    both atomically.

    ``results.h5`` holds ``run``, ``status`` and ``error`` (strings), ``wall_s`` (s), one column per
    input under ``inputs/`` and per output under ``outputs/`` and ``bands/`` (relative numerical
    band, a fraction); NaN where a run failed or recorded no band.
    """
    out = Path(out_dir)
    write_json(out / "results.json", rows)
    strings = {key: [str(r.get(key) or "") for r in rows] for key in ("run", "status", "error")}
    with atomic_hdf5(out / "results.h5") as f:
        from lsdem.engine.output import describe

        for key, values in strings.items():
            f.create_dataset(key, data=np.array(values, dtype=object), dtype=_utf8())
        f["wall_s"] = np.array([r.get("wall_s", np.nan) for r in rows], dtype=float)
        for inp in study.inputs:
            values = [r["values"][inp.field] for r in rows]
            if inp.distribution == "choice":
                f.create_dataset(
                    f"inputs/{inp.field}", data=np.array([str(v) for v in values], dtype=object), dtype=_utf8()
                )
            else:
                f[f"inputs/{inp.field}"] = np.array(values, dtype=float)
        for name in study.outputs:
            f[f"outputs/{name}"] = np.array([_number(r.get("outputs", {}).get(name)) for r in rows])
            f[f"bands/{name}"] = np.array([_number(r.get("bands", {}).get(name)) for r in rows])
        units = {"wall_s": "s", **{f"bands/{n}": "1" for n in study.outputs}}
        describe(f, RESULTS_FORMAT, RESULTS_FORMAT_VERSION, units, quaternions=False)
        f.attrs["study"] = json.dumps(study.to_dict())


def _utf8():
    import h5py

    return h5py.string_dtype("utf-8")


def _number(v) -> float:
    return float("nan") if v is None else float(v)


def read_data(path, name: str) -> np.ndarray:
    """Measured values of output ``name`` from a text or CSV file: one number per line, or the
    column headed ``name`` of a CSV file with a header; ``#`` starts a comment.

    Raises
    ------
    PipelineError
        Unreadable file, no such column, a value that is not a finite number, or no values; the
        message names the file (and the line).
    """
    path = Path(path)
    try:
        lines = [ln.split("#", 1)[0].strip() for ln in path.read_text().splitlines()]
    except (OSError, UnicodeDecodeError) as exc:
        raise PipelineError(f"{path}: cannot read the data of {name!r}: {exc}") from None
    numbered = [(k + 1, ln) for k, ln in enumerate(lines) if ln]
    if not numbered:
        raise PipelineError(f"{path}: no values of {name!r}")
    rows = list(csv.reader([ln for _, ln in numbered]))
    column, start = 0, 0
    try:
        float(rows[0][0])
    except ValueError:  # a header
        header = [h.strip() for h in rows[0]]
        if name not in header and len(header) > 1:
            raise PipelineError(f"{path}: no column {name!r} (columns: {', '.join(header)})") from None
        column, start = (header.index(name) if name in header else 0), 1
    values = []
    for (line, _), row in zip(numbered[start:], rows[start:]):
        try:
            v = float(row[column])
        except (ValueError, IndexError):
            raise PipelineError(f"{path}:{line}: not a number in column {column + 1}: {row!r}") from None
        if not np.isfinite(v):
            raise PipelineError(f"{path}:{line}: {v!r} is not a finite value")
        values.append(v)
    if not values:
        raise PipelineError(f"{path}: no values of {name!r}")
    return np.array(values)


# --------------------------------------------------------------------------------------- analysis
def _band_summary(study, rows, name) -> dict:
    ok = [r for r in rows if r["status"] == "ok"]
    bands = [r.get("bands", {}).get(name) for r in ok]
    known = np.array([b for b in bands if b is not None], dtype=float)
    return {
        "rule": study.band(name),
        "median": float(np.median(known)) if known.size else None,
        "max": float(known.max()) if known.size else None,
        "unknown_runs": int(sum(b is None for b in bands)),
    }


def _pbox_summary(box) -> dict:
    intervals = {f"{100 * p:g}%": [float(v) for v in box.quantile(p)] for p in PBOX_LEVELS}
    return {"x": box.x.tolist(), "lower": box.lower.tolist(), "upper": box.upper.tolist(), "quantiles": intervals}


def _morris(study, rows, unit, ok, result):
    from lsdem import uq

    names = [inp.field for inp in study.inputs]
    d = len(names)
    keep = np.repeat(ok.reshape(-1, d + 1).all(axis=1), d + 1)
    result["trajectories_used"] = int(keep.sum() // (d + 1))
    for name in study.outputs:
        if result["trajectories_used"] < 2:
            result["outputs"][name] = None
            continue
        y = np.array([r["outputs"][name] if r["status"] == "ok" else np.nan for r in rows])
        idx = uq.morris_indices([[0.0, 1.0]] * d, unit[keep], y[keep], levels=study.levels, seed=study.seed)
        order = np.argsort(-idx["mu_star"], kind="stable")
        result["outputs"][name] = {k: dict(zip(names, v.tolist())) for k, v in idx.items()}
        result["outputs"][name]["ranking"] = [names[k] for k in order]


def _emulated_sobol(unit, y, names) -> dict:
    from lsdem import uq

    try:
        em = uq.fit_emulator(unit, y)
        idx = em.sobol()
    except uq.StudyError as exc:
        return {"error": str(exc)}
    return {
        "S1": dict(zip(names, idx["S1"].tolist())),
        "ST": dict(zip(names, idx["ST"].tolist())),
        "emulator": {
            "kind": "polynomial chaos (Legendre)",
            "degree": em.degree,
            "terms": len(em.coefficients),
            "runs": em.runs,
            "q2": em.q2,
            "loo_rmse": em.loo_rmse,
        },
    }


def _lhs(study, rows, unit, ok, result, boxes):
    from scipy.stats import spearmanr

    from lsdem import uq

    names = [inp.field for inp in study.inputs]
    x = np.array([[inp.numeric(r["values"][inp.field]) for inp in study.inputs] for r in rows])[ok]
    for name in study.outputs:
        y = np.array([r["outputs"][name] for r in rows if r["status"] == "ok"], dtype=float)
        if y.size == 0:
            result["outputs"][name] = None
            continue
        corr = {}
        for j, n in enumerate(names):
            varies = y.size > 2 and np.ptp(y) > 0 and np.ptp(x[:, j]) > 0
            corr[n] = float(spearmanr(x[:, j], y).statistic) if varies else None
        band = [[_band(r, name) for r in rows if r["status"] == "ok"]]
        boxes[name] = uq.pbox([y], relative_error=band)
        result["outputs"][name] = {
            "mean": float(y.mean()),
            "std": float(y.std(ddof=1)) if y.size > 1 else None,
            "quantiles": dict(zip(("5%", "50%", "95%"), np.quantile(y, [0.05, 0.5, 0.95]).tolist())),
            "spearman": corr,
            "sobol": _emulated_sobol(unit[ok], y, names),
            "pbox": _pbox_summary(boxes[name]),
        }


def _band(row, name) -> float:
    b = row.get("bands", {}).get(name)
    return 0.0 if b is None else float(b)


def _nested(study, rows, unit, ok, result, boxes):
    from lsdem import uq

    n = study.size
    groups = [range(k * n, (k + 1) * n) for k in range(study.epistemic_points)]
    epistemic = [study.inputs[j].field for j in study.epistemic]
    for name in study.outputs:
        points, samples, bands = [], [], []
        for g in groups:
            y = [rows[i]["outputs"][name] for i in g if ok[i]]
            values = {f: rows[g[0]]["values"][f] for f in epistemic}
            points.append(
                {"epistemic": values, "runs": len(y), "mean": float(np.mean(y)) if y else None, "std": _std(y)}
            )
            if y:
                samples.append(y)
                bands.append([_band(rows[i], name) for i in g if ok[i]])
        if not samples:
            result["outputs"][name] = None
            continue
        boxes[name] = uq.pbox(samples, relative_error=bands)
        means = [p["mean"] for p in points if p["mean"] is not None]
        result["outputs"][name] = {
            "points": points,
            "mean_interval": [float(min(means)), float(max(means))],
            "pbox": _pbox_summary(boxes[name]),
        }


def _std(y) -> float | None:
    return float(np.std(y, ddof=1)) if len(y) > 1 else None


def analyse(study, rows: list, out_dir=None) -> dict:
    """The analysis of a study's rows (module notes), written to ``analysis.json`` with its plots
    and ``report.md`` in ``out_dir`` when given.

    Returns
    -------
    dict
        ``design``, ``inputs``, ``runs``, ``failed``, ``failures`` (run and error of each),
        ``outputs`` (name -> the indices of the design, or None where no run succeeded),
        ``bands`` (name -> numerical band summary), ``validation`` (name -> area metrics).
    """
    from lsdem import uq

    from .study import unit_design

    names = [inp.field for inp in study.inputs]
    ok = np.array([r["status"] == "ok" for r in rows])
    result = {
        "design": study.design,
        "inputs": names,
        "runs": len(rows),
        "failed": int((~ok).sum()),
        "failures": [{"run": r["run"], "error": r["error"]} for r in rows if r["status"] != "ok"],
        "outputs": {},
        "bands": {name: _band_summary(study, rows, name) for name in study.outputs},
        "validation": {},
    }
    unit = unit_design(study)
    boxes: dict = {}
    if study.design == "morris":
        _morris(study, rows, unit, ok, result)
    elif study.design == "lhs":
        _lhs(study, rows, unit, ok, result, boxes)
    else:
        _nested(study, rows, unit, ok, result, boxes)
    data = {}
    for name, path in study.validation.items():
        data[name] = read_data(path, name)
        entry = {"data": str(path), "measured": int(data[name].size)}
        if name in boxes:
            y = np.array([r["outputs"][name] for r in rows if r["status"] == "ok"], dtype=float)
            entry["area_metric"] = uq.area_metric(y, data[name])
            entry["area_metric_pbox"] = uq.area_metric(boxes[name], data[name])
        result["validation"][name] = entry
    if out_dir is not None:
        out = Path(out_dir)
        write_json(out / "analysis.json", result)
        figures = plots(study, result, rows, boxes, data, out)
        write_report(study, result, figures, out)
    return result


# ------------------------------------------------------------------------------------------ plots
def plots(study, result: dict, rows: list, boxes: dict, data: dict, out: Path) -> list[Path]:
    """The figures of an analysis in ``out``: ``morris.png``, ``sobol.png``, ``pbox.png``, as the
    design gives them."""
    figures = []
    present = {k: v for k, v in result["outputs"].items() if v is not None}
    if study.design == "morris" and present:
        figures.append(morris_plot(result, out / "morris.png"))
    sobol = {k: v["sobol"] for k, v in present.items() if "S1" in v.get("sobol", {})}
    if sobol:
        figures.append(sobol_plot(result["inputs"], sobol, out / "sobol.png"))
    if boxes:
        figures.append(pbox_plot(study, rows, boxes, data, out / "pbox.png"))
    return figures


def _figure(panels: int):
    from matplotlib.figure import Figure  # the Agg canvas, without pyplot's global backend

    fig = Figure(figsize=(4.5 * panels, 4))
    return fig, fig.subplots(1, panels, squeeze=False)[0]


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    return path


def morris_plot(result: dict, path) -> Path:
    """mu* against sigma of every input, one panel per output, to ``path`` (PNG)."""
    outputs = {k: v for k, v in result["outputs"].items() if v is not None}
    fig, axes = _figure(len(outputs))
    for ax, (name, idx) in zip(axes, outputs.items()):
        for field_name in result["inputs"]:
            ax.scatter(idx["mu_star"][field_name], idx["sigma"][field_name])
            ax.annotate(field_name, (idx["mu_star"][field_name], idx["sigma"][field_name]), fontsize=8)
        ax.set(xlabel="mu* (per input range)", ylabel="sigma", title=name)
    return _save(fig, Path(path))


def sobol_plot(inputs: list, sobol: dict, path) -> Path:
    """First- and total-order indices of every input, one panel per output, titled with the
    emulator's leave-one-out predictivity q2."""
    fig, axes = _figure(len(sobol))
    at = np.arange(len(inputs))
    for ax, (name, idx) in zip(axes, sobol.items()):
        ax.bar(at - 0.2, [idx["S1"][n] for n in inputs], 0.4, label="first order S1")
        ax.bar(at + 0.2, [idx["ST"][n] for n in inputs], 0.4, label="total ST")
        ax.set_xticks(at, inputs, rotation=20, fontsize=8)
        ax.set(
            ylim=(0, 1.05), ylabel="share of the variance", title=f"{name} (emulator q2 {idx['emulator']['q2']:.2f})"
        )
        ax.legend(fontsize=8)
    return _save(fig, Path(path))


def pbox_plot(study, rows: list, boxes: dict, data: dict, path) -> Path:
    """The p-box of every output (lower and upper CDF), the ECDF of each epistemic point's
    samples (nested designs) and the ECDF of measured data where given."""
    from lsdem import uq

    fig, axes = _figure(len(boxes))
    for ax, (name, box) in zip(axes, boxes.items()):
        if study.design == "nested":
            n = study.size
            for k in range(study.epistemic_points):
                y = np.sort([rows[i]["outputs"][name] for i in range(k * n, (k + 1) * n) if rows[i]["status"] == "ok"])
                if y.size:
                    _cdf_step(ax, y, np.arange(1, y.size + 1) / y.size, color="0.75", lw=0.8)
        _cdf_step(ax, box.x, box.upper, color="C0", label="upper CDF")
        _cdf_step(ax, box.x, box.lower, color="C3", label="lower CDF")
        if name in data:
            d = np.sort(data[name])
            _cdf_step(ax, d, uq.ecdf(d, d), color="k", ls="--", label="measured")
        ax.set(xlabel=name, ylabel="probability", ylim=(0, 1.02), title=f"p-box of {name}")
        ax.legend(fontsize=8)
    return _save(fig, Path(path))


def _cdf_step(ax, x, cdf, **style):
    """A right-continuous step CDF: 0 up to ``x[0]``, ``cdf[i]`` on ``[x[i], x[i+1])``."""
    ax.step(np.r_[x[0], x], np.r_[0.0, cdf], where="post", **style)


# ----------------------------------------------------------------------------------------- report
def _g(v) -> str:
    return "-" if v is None else f"{v:.4g}"


def write_report(study, result: dict, figures: list, out: Path) -> Path:
    """``report.md``: the study, its runs, the analysis of every output and its figures."""
    from lsdem import __version__

    lines = [
        f"# Parameter study: {study.design} design of {len(study.inputs)} inputs",
        "",
        f"lsdem {__version__}, {datetime.datetime.now().astimezone().isoformat(timespec='seconds')}; "
        f"study file `{study.source}`, scene `{study.scene}`, design seed {study.seed}.",
        "",
        f"Runs: {result['runs']} ({result['failed']} failed). Results: [results.h5](results.h5), "
        "[results.json](results.json); analysis: [analysis.json](analysis.json).",
        "",
        "| input | kind | distribution | parameters |",
        "| --- | --- | --- | --- |",
    ]
    for inp in study.inputs:
        lines.append(f"| {inp.field} | {inp.kind} | {inp.distribution} | {json.dumps(inp.params)} |")
    for name, entry in result["outputs"].items():
        lines += ["", f"## {name}", "", f"`{study.outputs[name]}`"]
        band = result["bands"][name]
        if band["rule"] == "none":
            lines += ["", "No numerical band: none is named for this output (band = none)."]
        else:
            lines += [
                "",
                f"Numerical band ({band['rule']} of the expected errors): median {_percent(band['median'])}, "
                f"largest {_percent(band['max'])} of the value"
                + (f"; {band['unknown_runs']} runs recorded none" if band["unknown_runs"] else "")
                + ".",
            ]
        if entry is None:
            lines += ["", "No successful run: nothing to analyse."]
            continue
        lines += [""] + _entry_lines(study, result, entry)
        if name in result["validation"]:
            v = result["validation"][name]
            lines += [
                "",
                f"Against {v['measured']} measured values (`{v['data']}`): area metric of the CDF "
                f"{_g(v.get('area_metric'))}, of the p-box {_g(v.get('area_metric_pbox'))} (units of {name}).",
            ]
    if result["failures"]:
        lines += ["", "## Failed runs", ""] + [f"- `{f['run']}`: {f['error']}" for f in result["failures"]]
    lines += [""] + [f"![{p.stem}]({p.name})" for p in figures]
    path = out / "report.md"
    with atomic_path(path) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n")
    return path


def _percent(v) -> str:
    return "-" if v is None else f"{100 * v:.3g} %"


def _entry_lines(study, result, entry) -> list[str]:
    inputs = result["inputs"]
    if study.design == "morris":
        rows = ["| input | mu* | mu | sigma |", "| --- | --- | --- | --- |"]
        rows += [
            f"| {n} | {_g(entry['mu_star'][n])} | {_g(entry['mu'][n])} | {_g(entry['sigma'][n])} |" for n in inputs
        ]
        return rows + ["", f"Ranking by mu*: {', '.join(entry['ranking'])}."]
    pbox = entry["pbox"]["quantiles"]
    intervals = "; ".join(f"{p}: [{_g(a)}, {_g(b)}]" for p, (a, b) in pbox.items())
    if study.design == "nested":
        rows = ["| epistemic point | runs | mean | std |", "| --- | --- | --- | --- |"]
        for p in entry["points"]:
            where = ", ".join(f"{k} = {_g(v)}" for k, v in p["epistemic"].items())
            rows.append(f"| {where} | {p['runs']} | {_g(p['mean'])} | {_g(p['std'])} |")
        lo, hi = entry["mean_interval"]
        return rows + ["", f"Mean over the epistemic points: [{_g(lo)}, {_g(hi)}]. P-box quantiles: {intervals}."]
    q = entry["quantiles"]
    rows = [
        f"Mean {_g(entry['mean'])}, standard deviation {_g(entry['std'])}; quantiles 5 % {_g(q['5%'])}, "
        f"50 % {_g(q['50%'])}, 95 % {_g(q['95%'])}. P-box quantiles: {intervals}.",
        "",
        "| input | Spearman | Sobol S1 | Sobol ST |",
        "| --- | --- | --- | --- |",
    ]
    sobol = entry["sobol"]
    for n in inputs:
        rows.append(
            f"| {n} | {_g(entry['spearman'][n])} | {_g(sobol.get('S1', {}).get(n))} | {_g(sobol.get('ST', {}).get(n))} |"
        )
    if "emulator" in sobol:
        e = sobol["emulator"]
        rows += [
            "",
            f"Sobol indices of a degree-{e['degree']} polynomial chaos emulator ({e['terms']} terms, {e['runs']} runs); "
            f"leave-one-out q2 {e['q2']:.3f}, error {_g(e['loo_rmse'])}"
            + (" (low: the indices explain little of the output)" if e["q2"] < 0.5 else "")
            + ".",
        ]
    else:
        rows += ["", f"No Sobol indices: {sobol['error']}."]
    return rows
