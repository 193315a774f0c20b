"""Parameter studies of a pipeline scene: a design of runs, each run its own folder, run on
``dask.distributed``, then the analysis.

A study file is TOML (see ``pipelines/scenes/study_deposit.toml`` and ``docs/studies.md``)::

    scene = "deposit.toml"             # a pipeline scene, relative to the study file
    [design]
    kind = "morris"                    # or "lhs"
    trajectories = 4                   # morris: r; lhs: samples = n
    levels = 4                         # morris grid levels
    seed = 0
    [inputs."material.friction"]       # a dotted field of the scene
    kind = "aleatory"
    distribution = "uniform"           # uniform (low, high), normal (mean, std), integers (low, high)
    low = 0.3
    high = 0.7
    [inputs."material.restitution"]
    kind = "epistemic"
    interval = [0.2, 0.5]
    [outputs]
    packing_fraction = "series.settle.packing_fraction"   # last value of a series.json list
    energy_error = "energy_relative_error"                # a simulation.json field

The output folder holds ``study.json`` (the study and its design), ``runs/run-NNNN/`` (the scene
file of the run and the outputs of :func:`pipelines.simulate.simulate_file`, with ``result.json``
once the run has finished), ``results.json`` (one row per run, rewritten as runs finish),
``analysis.json`` and, for a Morris design, ``morris.png``. A rerun keeps every finished run.
"""

from __future__ import annotations

import json
import math
import time
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from lsdem.values import integer, number

from .errors import PipelineError
from .manifest import write_json
from .scene_kinds import all_sections
from .scene_spec import _MATERIAL_KEYS, read_scene_table

DESIGNS = ("morris", "lhs")
DISTRIBUTIONS = {"uniform": ("low", "high"), "normal": ("mean", "std"), "integers": ("low", "high")}
#: Quantile range a Morris design spans for an unbounded distribution (its grid ends at the extremes).
MORRIS_QUANTILES = (0.005, 0.995)


@dataclass
class Input:
    """One uncertain input.

    Attributes
    ----------
    field : str
        Dotted scene field (``"material.friction"``, ``"deposit.seed"``).
    kind : str
        ``"aleatory"`` (a distribution) or ``"epistemic"`` (an interval, sampled uniformly by the
        design).
    distribution : str
        ``uniform``, ``normal`` or ``integers`` (an epistemic input: ``uniform``).
    params : dict
        ``low``/``high`` or ``mean``/``std``.
    """

    field: str
    kind: str = "aleatory"
    distribution: str = "uniform"
    params: dict = field(default_factory=dict)

    def value(self, u: float):
        """The input value at the unit-cube coordinate ``u`` (its quantile function)."""
        p = self.params
        if self.distribution == "uniform":
            return float(p["low"] + u * (p["high"] - p["low"]))
        if self.distribution == "integers":
            return int(min(p["high"], math.floor(p["low"] + u * (p["high"] - p["low"] + 1))))
        from scipy.stats import norm

        return float(norm.ppf(u, loc=p["mean"], scale=p["std"]))


@dataclass
class Study:
    """A parameter study (:func:`load_study` reads one from TOML).

    Attributes
    ----------
    scene : Path
        Base pipeline scene file.
    inputs : list of Input
    outputs : dict of str -> str
        Name -> path of the value in the run (``series.<phase>.<key>``: the last value of that
        list in ``series.json``; otherwise a dotted path into ``simulation.json``, where
        ``phases.<name>`` picks a phase by name).
    design : str
        ``"morris"`` or ``"lhs"``.
    size : int
        Trajectories (morris) or samples (lhs).
    levels : int
    seed : int
    """

    scene: Path
    inputs: list
    outputs: dict
    design: str = "morris"
    size: int = 4
    levels: int = 4
    seed: int = 0
    source: str = field(default="<study>")

    def __post_init__(self):
        _check(self)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["scene"] = str(self.scene)
        return d


def _check(study: Study) -> None:
    where = study.source
    study.scene = Path(study.scene)
    if not study.scene.is_file():
        raise PipelineError(f"{where}: scene {str(study.scene)!r} does not exist")
    if study.design not in DESIGNS:
        raise PipelineError(f"{where}: design.kind must be one of {list(DESIGNS)}; got {study.design!r}")
    study.size = integer(study.size, f"{where}: design size", minimum=2, error=PipelineError)
    study.levels = integer(study.levels, f"{where}: design.levels", minimum=2, error=PipelineError)
    if study.levels % 2:
        raise PipelineError(f"{where}: design.levels must be even; got {study.levels}")
    study.seed = integer(study.seed, f"{where}: design.seed", minimum=0, error=PipelineError)
    if not study.inputs:
        raise PipelineError(f"{where}: inputs: give at least one uncertain input")
    sections = all_sections()
    for inp in study.inputs:
        at = f"{where}: inputs.{inp.field}"
        section, _, key = inp.field.partition(".")
        allowed = _MATERIAL_KEYS if section == "material" else set(sections.get(section, ()))
        if not key or key not in allowed:
            raise PipelineError(f"{at}: not a scene field (section.key, e.g. material.friction or deposit.seed)")
        if inp.kind not in ("aleatory", "epistemic"):
            raise PipelineError(f"{at}.kind must be aleatory or epistemic; got {inp.kind!r}")
        if inp.distribution not in DISTRIBUTIONS:
            raise PipelineError(f"{at}.distribution must be one of {list(DISTRIBUTIONS)}; got {inp.distribution!r}")
        names = DISTRIBUTIONS[inp.distribution]
        missing = [n for n in names if n not in inp.params]
        if missing:
            raise PipelineError(f"{at}: {inp.distribution} needs {', '.join(names)}")
        p = {n: number(inp.params[n], f"{at}.{n}", error=PipelineError) for n in names}
        if inp.distribution == "integers":
            p = {n: integer(inp.params[n], f"{at}.{n}", error=PipelineError) for n in names}
        if inp.distribution == "normal" and not p["std"] > 0:
            raise PipelineError(f"{at}.std must be positive; got {p['std']!r}")
        if inp.distribution != "normal" and not p["high"] > p["low"]:
            raise PipelineError(f"{at}: high must exceed low; got {p['low']!r}, {p['high']!r}")
        inp.params = p
    if not study.outputs:
        raise PipelineError(f"{where}: outputs: give at least one output (name = path in the run)")
    for name, path in study.outputs.items():
        if not isinstance(path, str) or not path:
            raise PipelineError(f"{where}: outputs.{name} must be a path string; got {path!r}")


def _input_from_table(name: str, table, where: str) -> Input:
    at = f"{where}: inputs.{name}"
    if not isinstance(table, dict):
        raise PipelineError(f"{at} must be a table")
    kind = table.get("kind", "aleatory")
    if kind == "epistemic":
        bad = sorted(set(table) - {"kind", "interval"})
        interval = table.get("interval")
        if bad or not (isinstance(interval, list) and len(interval) == 2):
            raise PipelineError(f"{at}: an epistemic input takes interval = [low, high] only")
        return Input(name, "epistemic", "uniform", {"low": interval[0], "high": interval[1]})
    dist = table.get("distribution", "uniform")
    if dist not in DISTRIBUTIONS:
        raise PipelineError(f"{at}.distribution must be one of {list(DISTRIBUTIONS)}; got {dist!r}")
    allowed = {"kind", "distribution", *DISTRIBUTIONS.get(dist, ())}
    bad = sorted(set(table) - allowed)
    if bad:
        raise PipelineError(f"{at}: unknown keys {bad} (allowed: {sorted(allowed)})")
    return Input(name, kind, dist, {k: v for k, v in table.items() if k not in ("kind", "distribution")})


def load_study(path) -> Study:
    """Read and check a study file (module notes).

    Raises
    ------
    PipelineError
        Unreadable or invalid TOML, unknown key, bad value, a field that is not a scene field;
        the message names the file and the field.
    """
    path = Path(path)
    where = str(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise PipelineError(f"{path}: no such study file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise PipelineError(f"{path}: cannot read study file: {exc}") from None
    unknown = sorted(set(data) - {"scene", "design", "inputs", "outputs"})
    if unknown:
        raise PipelineError(f"{where}: unknown keys {unknown} (allowed: design, inputs, outputs, scene)")
    if not isinstance(data.get("scene"), str):
        raise PipelineError(f"{where}: scene is required (path of a pipeline scene file)")
    design = data.get("design", {})
    if not isinstance(design, dict):
        raise PipelineError(f"{where}: [design] must be a table")
    kind = design.get("kind", "morris")
    size_key = "trajectories" if kind == "morris" else "samples"
    allowed = {"kind", size_key, "seed"} | ({"levels"} if kind == "morris" else set())
    bad = sorted(set(design) - allowed)
    if bad:
        raise PipelineError(f"{where}: design: unknown keys {bad} (allowed: {sorted(allowed)})")
    inputs = data.get("inputs", {})
    outputs = data.get("outputs", {})
    if not isinstance(inputs, dict) or not isinstance(outputs, dict):
        raise PipelineError(f"{where}: [inputs] and [outputs] must be tables")
    return Study(
        scene=path.parent / data["scene"],
        inputs=[_input_from_table(name, table, where) for name, table in inputs.items()],
        outputs=dict(outputs),
        design=kind,
        size=design.get(size_key, 4),
        levels=design.get("levels", 4),
        seed=design.get("seed", 0),
        source=where,
    )


# ------------------------------------------------------------------------------------------ design
def unit_design(study: Study) -> np.ndarray:
    """The design in the unit hypercube, array (runs, inputs)."""
    from lsdem import uq

    bounds = [[0.0, 1.0]] * len(study.inputs)
    if study.design == "lhs":
        return uq.latin_hypercube(bounds, study.size, seed=study.seed)
    unit = uq.morris_design(bounds, study.size, levels=study.levels, seed=study.seed)
    lo, hi = MORRIS_QUANTILES
    for j, inp in enumerate(study.inputs):  # an unbounded distribution spans a quantile range
        if inp.distribution == "normal":
            unit[:, j] = lo + unit[:, j] * (hi - lo)
    return unit


def design_values(study: Study) -> list[dict]:
    """The input values of every run: one dict field -> value per run."""
    unit = unit_design(study)
    return [{inp.field: inp.value(u) for inp, u in zip(study.inputs, row)} for row in unit]


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise PipelineError(f"cannot write {v!r} into a scene file")


def _toml(table: dict) -> str:
    lines = [f"{k} = {_toml_value(v)}" for k, v in table.items() if not isinstance(v, dict)]
    for name, sub in table.items():
        if isinstance(sub, dict):
            lines += ["", f"[{name}]"] + [f"{k} = {_toml_value(v)}" for k, v in sub.items()]
    return "\n".join(lines) + "\n"


def run_scene(study: Study, values: dict) -> str:
    """The scene file (TOML text) of one run: the base scene with ``values`` set, its library
    path made absolute."""
    base = read_scene_table(study.scene)
    lib = base.get("library")
    if isinstance(lib, str):
        base["library"] = str((study.scene.parent / lib).resolve())
    for dotted, v in values.items():
        section, _, key = dotted.partition(".")
        base.setdefault(section, {})[key] = v
    return _toml(base)


# -------------------------------------------------------------------------------------------- runs
def _extract(path: str, simulation: dict, series: dict):
    parts = path.split(".")
    node, source = (series, "series.json") if parts[0] == "series" else (simulation, "simulation.json")
    for part in parts[1:] if parts[0] == "series" else parts:
        if isinstance(node, list) and node and isinstance(node[0], dict) and "name" in node[0]:
            node = next((x for x in node if x.get("name") == part), None)
        elif isinstance(node, list) and part.lstrip("-").isdigit():
            node = node[int(part)] if -len(node) <= int(part) < len(node) else None
        elif isinstance(node, dict):
            node = node.get(part)
        else:
            node = None
        if node is None:
            raise PipelineError(f"output {path!r}: no {part!r} in {source}")
    if isinstance(node, list):
        node = node[-1] if node else None
    if isinstance(node, bool) or not isinstance(node, (int, float)):
        raise PipelineError(f"output {path!r}: {node!r} in {source} is not a number")
    return float(node)


def run_one(scene_text: str, run_dir: str, outputs: dict, values: dict) -> dict:
    """Run one sample into ``run_dir`` and write its ``result.json``; an error is recorded, not
    raised.

    Returns
    -------
    dict
        ``run``, ``values``, ``status`` ("ok" or "failed"), ``outputs`` (name -> float, ok runs),
        ``error`` (one line, failed runs), ``wall_s``.
    """
    from .simulate import simulate_file

    out = Path(run_dir)
    out.mkdir(parents=True, exist_ok=True)
    row = {"run": out.name, "values": values, "status": "ok", "outputs": {}, "error": None}
    t0 = time.perf_counter()
    try:
        scene = out / "scene.toml"
        scene.write_text(scene_text)
        simulation = simulate_file(scene, out / "sim")
        series = json.loads((out / "sim" / "series.json").read_text())
        row["outputs"] = {name: _extract(p, simulation, series) for name, p in outputs.items()}
    except Exception as exc:  # recorded in the row: one failed run does not stop the study
        row.update(status="failed", outputs={}, error=" ".join(f"{type(exc).__name__}: {exc}".split()))
    row["wall_s"] = time.perf_counter() - t0
    write_json(out / "result.json", row)
    return row


def _client(client, workers: int):
    """``(client, cluster)``: the distributed client for ``client`` (None or "local": a
    LocalCluster of ``workers`` processes; "threads": of threads; otherwise a scheduler address
    or a Client)."""
    from dask.distributed import Client, LocalCluster

    if client is None or client in ("local", "threads"):
        cluster = LocalCluster(
            n_workers=int(workers),
            threads_per_worker=1,
            processes=client != "threads",
            dashboard_address=None,
        )
        return Client(cluster), cluster
    if isinstance(client, str):
        return Client(client), None
    return client, None


def _finished(run_dir: Path, values: dict):
    result = run_dir / "result.json"
    if not result.is_file():
        return None
    try:
        row = json.loads(result.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if row.get("values") != json.loads(json.dumps(values)):
        raise PipelineError(f"{run_dir}: made with other input values; use another output folder for a changed study")
    return row


def run(study, out_dir, client=None, workers: int = 2, reporter=None, retry_failed: bool = False) -> dict:
    """Run a study: every design point as its own run folder, on ``dask.distributed``.

    Parameters
    ----------
    study : Study or str or Path
        A study or a study file.
    out_dir : str or Path
    client : None, "local", "threads", str or distributed.Client
        None or "local": a LocalCluster of ``workers`` processes (one thread each); "threads":
        of threads in this process; a scheduler address; or a client.
    workers : int
    reporter : Reporter, optional
    retry_failed : bool
        Run again the runs recorded as failed (a finished run is otherwise kept).

    Returns
    -------
    dict
        ``results`` (rows of ``results.json``), ``analysis`` (of ``analysis.json``), ``ran``
        (number of runs made by this call).
    """
    from dask.distributed import as_completed

    from .console import Reporter

    study = study if isinstance(study, Study) else load_study(study)
    reporter = reporter or Reporter(quiet=True)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    values = design_values(study)
    described = {"study": study.to_dict(), "values": values}
    previous = out / "study.json"
    if previous.is_file() and json.loads(previous.read_text()).get("values") != json.loads(json.dumps(values)):
        raise PipelineError(f"{previous}: made by another study; use another output folder")
    write_json(previous, described)
    rows: list = [None] * len(values)
    todo = []
    for i, v in enumerate(values):
        run_dir = out / "runs" / f"run-{i:04d}"
        row = _finished(run_dir, v)
        if row is not None and (row["status"] == "ok" or not retry_failed):
            rows[i] = row
        else:
            todo.append((i, run_dir, v))
    ran = 0
    with reporter.progress(f"study: {len(values)} runs", total=len(values)) as bar:
        bar.advance(len(values) - len(todo))
        if todo:
            dask_client, cluster = _client(client, workers)
            try:
                futures = {
                    dask_client.submit(
                        run_one, run_scene(study, v), str(d), study.outputs, v, key=f"{out.name}-{d.name}", pure=False
                    ): i
                    for i, d, v in todo
                }
                for fut in as_completed(futures):
                    rows[futures[fut]] = fut.result()
                    ran += 1
                    write_json(out / "results.json", [r for r in rows if r is not None])
                    bar.advance(1)
            finally:
                if cluster is not None:
                    dask_client.close()
                    cluster.close()
    write_json(out / "results.json", rows)
    result = analyse(study, rows, out)
    failed = sum(r["status"] != "ok" for r in rows)
    reporter.info(f"  {len(rows)} runs ({ran} made now, {failed} failed); analysis in {out / 'analysis.json'}")
    return {"results": rows, "analysis": result, "ran": ran}


# ---------------------------------------------------------------------------------------- analysis
def analyse(study: Study, rows: list, out_dir=None) -> dict:
    """The analysis of a study's rows, written to ``analysis.json`` (and ``morris.png``) in
    ``out_dir`` when given.

    Morris: mu*, mu, sigma (output units per full range of each input's quantiles) and the
    ranking by mu*, from the trajectories whose runs all succeeded. LHS: mean, standard deviation
    and quantiles of every output, and the Spearman rank correlation of each input with it.
    """
    from lsdem import uq

    names = [inp.field for inp in study.inputs]
    ok = np.array([r["status"] == "ok" for r in rows])
    result = {"design": study.design, "inputs": names, "runs": len(rows), "failed": int((~ok).sum()), "outputs": {}}
    if study.design == "morris":
        unit = unit_design(study)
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
    else:
        from scipy.stats import spearmanr

        x = np.array([[r["values"][n] for n in names] for r in rows], dtype=float)[ok]
        for name in study.outputs:
            y = np.array([r["outputs"][name] for r in rows if r["status"] == "ok"], dtype=float)
            if y.size == 0:
                result["outputs"][name] = None
                continue
            corr = {}
            for j, n in enumerate(names):
                varies = y.size > 2 and np.ptp(y) > 0 and np.ptp(x[:, j]) > 0
                corr[n] = float(spearmanr(x[:, j], y).statistic) if varies else None
            result["outputs"][name] = {
                "mean": float(y.mean()),
                "std": float(y.std(ddof=1)) if y.size > 1 else None,
                "quantiles": dict(zip(("5%", "50%", "95%"), np.quantile(y, [0.05, 0.5, 0.95]).tolist())),
                "spearman": corr,
            }
    if out_dir is not None:
        write_json(Path(out_dir) / "analysis.json", result)
        if study.design == "morris" and any(v is not None for v in result["outputs"].values()):
            morris_plot(result, Path(out_dir) / "morris.png")
    return result


def morris_plot(result: dict, path) -> Path:
    """mu* against sigma of every input, one panel per output, to ``path`` (PNG)."""
    from matplotlib.figure import Figure  # drawn with the Agg canvas, without pyplot's global backend

    from lsdem.atomic import atomic_path

    outputs = {k: v for k, v in result["outputs"].items() if v is not None}
    fig = Figure(figsize=(4.5 * len(outputs), 4))
    axes = fig.subplots(1, len(outputs), squeeze=False)
    for ax, (name, idx) in zip(axes[0], outputs.items()):
        for field_name in result["inputs"]:
            ax.scatter(idx["mu_star"][field_name], idx["sigma"][field_name])
            ax.annotate(field_name, (idx["mu_star"][field_name], idx["sigma"][field_name]), fontsize=8)
        ax.set(xlabel="mu* (per input range)", ylabel="sigma", title=name)
    fig.tight_layout()
    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp, format="png", dpi=100)
    return Path(path)
