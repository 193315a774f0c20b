"""Parameter studies of a pipeline scene: a design of runs, each run its own folder, run on
``dask.distributed``; the analysis is :mod:`pipelines.study_analysis`.

A study file is TOML (see ``pipelines/scenes/study_deposit.toml`` and ``docs/studies.md``)::

    scene = "deposit.toml"             # a pipeline scene, relative to the study file
    [design]
    kind = "morris"                    # morris, lhs or nested
    trajectories = 4                   # morris: r; lhs: samples = n;
                                       # nested: epistemic_points = m, aleatory_samples = n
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
    packing_fraction = { path = "series.settle.packing_fraction", band = "volume" }
    energy_error = "energy_relative_error"                # a simulation.json field
    [validation]
    packing_fraction = "measured.csv"                     # measured values of an output

An output's ``band`` names the quantity of the run's expected discretisation error
(:mod:`lsdem.engine.accuracy`, in ``simulation.json``) that bounds its numerical error, as a
relative band: a quantity, ``"max"`` (the largest of them, the default) or ``"none"``.

The output folder holds ``study.json`` (the study and its design), ``runs/run-NNNN/`` (the scene
file of the run and the outputs of :func:`pipelines.simulate.simulate_file`, with ``result.json``
once the run has finished), ``results.json`` and ``results.h5`` (one row per run, rewritten as
runs finish), ``analysis.json``, ``report.md`` and the plots of the analysis. A rerun keeps every
finished run.
"""

from __future__ import annotations

import json
import math
import time
import tomllib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from lsdem.values import integer, number

from .errors import PipelineError
from .manifest import RunLock, write_json
from .scene_kinds import all_sections
from .scene_spec import _MATERIAL_KEYS, read_scene_table

DESIGNS = ("morris", "lhs", "nested")
#: The keys of ``[design]`` that give its size, by kind.
SIZE_KEYS = {"morris": ("trajectories",), "lhs": ("samples",), "nested": ("epistemic_points", "aleatory_samples")}
DISTRIBUTIONS = {
    "uniform": ("low", "high"),
    "normal": ("mean", "std"),
    "integers": ("low", "high"),
    "choice": ("values",),
}
#: Top-level scene keys a study can vary (a ``choice`` of files, relative to the study file).
TOP_LEVEL_FIELDS = ("library",)
#: Quantile range a Morris design spans for an unbounded distribution (its grid ends at the extremes).
MORRIS_QUANTILES = (0.005, 0.995)
#: Numerical bands an output can take besides a quantity of the accuracy model.
BAND_RULES = ("max", "none")


def band_choices() -> tuple:
    """The values an output's ``band`` may take: a quantity of the accuracy model or a rule."""
    from lsdem.engine.accuracy import QUANTITIES

    return QUANTITIES + BAND_RULES


@dataclass
class Input:
    """One uncertain input.

    Attributes
    ----------
    field : str
        Dotted scene field (``"material.friction"``, ``"deposit.seed"``).
    kind : str
        ``"aleatory"`` (a distribution) or ``"epistemic"`` (an interval: a nested design keeps it
        in the outer loop; the other designs sample it uniformly).
    distribution : str
        ``uniform``, ``normal``, ``integers`` or ``choice`` (an epistemic input: ``uniform`` or
        ``choice``).
    params : dict
        ``low``/``high``, ``mean``/``std``, or ``values`` (the choices, equally likely).
    """

    field: str
    kind: str = "aleatory"
    distribution: str = "uniform"
    params: dict = field(default_factory=dict)

    def numeric(self, value) -> float:
        """A value of this input as a number: itself, or a choice's index among the values."""
        return float(self.params["values"].index(value)) if self.distribution == "choice" else float(value)

    def value(self, u: float):
        """The input value at the unit-cube coordinate ``u`` (its quantile function)."""
        p = self.params
        if self.distribution == "uniform":
            return float(p["low"] + u * (p["high"] - p["low"]))
        if self.distribution == "integers":
            return int(min(p["high"], math.floor(p["low"] + u * (p["high"] - p["low"] + 1))))
        if self.distribution == "choice":
            return p["values"][min(len(p["values"]) - 1, math.floor(u * len(p["values"])))]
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
        Name -> where its value is in the run: a measure name (``packing_fraction``,
        ``coordination``, ``peak_friction_angle``...: :func:`extract`), or a
        path: ``series.<phase>.<key>`` (the last value of that list in ``series.json``), otherwise
        a dotted path into ``simulation.json``, where ``phases.<name>`` picks a phase by name.
    design : str
        ``"morris"``, ``"lhs"`` or ``"nested"``.
    size : int
        Trajectories (morris), samples (lhs) or aleatory samples per epistemic point (nested).
    levels : int
    seed : int
    epistemic_points : int
        Outer points of a nested design.
    bands : dict of str -> str
        Output name -> the quantity of the expected error that is its numerical band (see
        :func:`band_choices`); an output not named gets ``"max"``.
    validation : dict of str -> Path
        Output name -> a file of measured values of it.
    library : Path, optional
        The particle library of every run, in place of the scene's (a ``library`` input chooses
        one per run instead).
    """

    scene: Path
    inputs: list
    outputs: dict
    design: str = "morris"
    size: int = 4
    levels: int = 4
    seed: int = 0
    epistemic_points: int = 0
    bands: dict = field(default_factory=dict)
    validation: dict = field(default_factory=dict)
    library: Path | None = None
    source: str = field(default="<study>")

    def __post_init__(self):
        _check(self)

    @property
    def epistemic(self) -> list:
        """Indices of the epistemic inputs."""
        return [j for j, inp in enumerate(self.inputs) if inp.kind == "epistemic"]

    @property
    def aleatory(self) -> list:
        """Indices of the aleatory inputs."""
        return [j for j, inp in enumerate(self.inputs) if inp.kind == "aleatory"]

    def band(self, output: str) -> str:
        """The numerical band rule of an output."""
        return self.bands.get(output, "max")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["scene"] = str(self.scene)
        d["validation"] = {k: str(v) for k, v in self.validation.items()}
        d["library"] = None if self.library is None else str(self.library)
        return d


def _check(study: Study) -> None:
    where = study.source
    study.scene = Path(study.scene)
    if not study.scene.is_file():
        raise PipelineError(f"{where}: scene {str(study.scene)!r} does not exist")
    if study.library is not None:
        study.library = Path(study.library).resolve()
        if not study.library.is_file():
            raise PipelineError(f"{where}: library {str(study.library)!r} does not exist")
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
        if inp.field in TOP_LEVEL_FIELDS:
            if inp.distribution != "choice":
                raise PipelineError(f"{at}: a {inp.field} is chosen from files: distribution = choice, values = [...]")
        elif not key or key not in allowed:
            raise PipelineError(
                f"{at}: not a scene field (section.key, e.g. material.friction or deposit.seed, or library)"
            )
        if inp.kind not in ("aleatory", "epistemic"):
            raise PipelineError(f"{at}.kind must be aleatory or epistemic; got {inp.kind!r}")
        if inp.distribution not in DISTRIBUTIONS:
            raise PipelineError(f"{at}.distribution must be one of {list(DISTRIBUTIONS)}; got {inp.distribution!r}")
        names = DISTRIBUTIONS[inp.distribution]
        missing = [n for n in names if n not in inp.params]
        if missing:
            raise PipelineError(f"{at}: {inp.distribution} needs {', '.join(names)}")
        if inp.distribution == "choice":
            values = inp.params["values"]
            if not isinstance(values, list) or len(values) < 2:
                raise PipelineError(f"{at}.values must be a list of at least two choices; got {values!r}")
            if inp.field in TOP_LEVEL_FIELDS:
                base = Path(where).parent if where != "<study>" else Path.cwd()
                values = [str((base / str(v)).resolve()) for v in values]
                missing = [v for v in values if not Path(v).is_file()]
                if missing:
                    raise PipelineError(f"{at}.values: no such file {missing[0]!r}")
            inp.params = {"values": values}
            continue
        p = {n: number(inp.params[n], f"{at}.{n}", error=PipelineError) for n in names}
        if inp.distribution == "integers":
            p = {n: integer(inp.params[n], f"{at}.{n}", error=PipelineError) for n in names}
        if inp.distribution == "normal" and not p["std"] > 0:
            raise PipelineError(f"{at}.std must be positive; got {p['std']!r}")
        if inp.distribution != "normal" and not p["high"] > p["low"]:
            raise PipelineError(f"{at}: high must exceed low; got {p['low']!r}, {p['high']!r}")
        inp.params = p
    if study.design == "nested":
        study.epistemic_points = integer(
            study.epistemic_points, f"{where}: design.epistemic_points", minimum=2, error=PipelineError
        )
        if not study.epistemic or not study.aleatory:
            raise PipelineError(
                f"{where}: a nested design needs at least one epistemic and one aleatory input; got "
                f"{len(study.epistemic)} epistemic and {len(study.aleatory)} aleatory"
            )
    if not study.outputs:
        raise PipelineError(f"{where}: outputs: give at least one output (name = path in the run)")
    for name, path in study.outputs.items():
        if not isinstance(path, str) or not path:
            raise PipelineError(f"{where}: outputs.{name} must be a path string; got {path!r}")
    choices = band_choices()
    for name, band in study.bands.items():
        if name not in study.outputs:
            raise PipelineError(f"{where}: outputs.{name}.band: no output {name!r}")
        if band not in choices:
            raise PipelineError(f"{where}: outputs.{name}.band must be one of {list(choices)}; got {band!r}")
    if study.validation and study.design == "morris":
        raise PipelineError(f"{where}: validation needs a sample of the outputs: an lhs or nested design, not morris")
    for name, data in list(study.validation.items()):
        if name not in study.outputs:
            raise PipelineError(f"{where}: validation.{name}: no output {name!r} (outputs: {sorted(study.outputs)})")
        if not Path(data).is_file():
            raise PipelineError(f"{where}: validation.{name}: no data file {str(data)!r}")
        study.validation[name] = Path(data)


def _input_from_table(name: str, table, where: str) -> Input:
    at = f"{where}: inputs.{name}"
    if not isinstance(table, dict):
        raise PipelineError(f"{at} must be a table")
    kind = table.get("kind", "aleatory")
    if kind == "epistemic":
        if table.get("distribution") == "choice":
            bad = sorted(set(table) - {"kind", "distribution", "values"})
            if bad:
                raise PipelineError(f"{at}: unknown keys {bad} (an epistemic choice takes values = [...])")
            return Input(name, "epistemic", "choice", {"values": table.get("values")})
        bad = sorted(set(table) - {"kind", "interval"})
        interval = table.get("interval")
        if bad or not (isinstance(interval, list) and len(interval) == 2):
            raise PipelineError(f"{at}: an epistemic input takes interval = [low, high] (or distribution = choice)")
        return Input(name, "epistemic", "uniform", {"low": interval[0], "high": interval[1]})
    dist = table.get("distribution", "uniform")
    if dist not in DISTRIBUTIONS:
        raise PipelineError(f"{at}.distribution must be one of {list(DISTRIBUTIONS)}; got {dist!r}")
    allowed = {"kind", "distribution", *DISTRIBUTIONS.get(dist, ())}
    bad = sorted(set(table) - allowed)
    if bad:
        raise PipelineError(f"{at}: unknown keys {bad} (allowed: {sorted(allowed)})")
    return Input(name, kind, dist, {k: v for k, v in table.items() if k not in ("kind", "distribution")})


def _outputs_from_table(outputs: dict, where: str) -> tuple[dict, dict]:
    """``(paths, bands)`` of ``[outputs]``: each a path string or a table ``{path, band}``."""
    paths, bands = {}, {}
    for name, entry in outputs.items():
        if isinstance(entry, dict):
            bad = sorted(set(entry) - {"path", "band"})
            if bad or "path" not in entry:
                raise PipelineError(f"{where}: outputs.{name}: give a path string or {{ path = ..., band = ... }}")
            paths[name] = entry["path"]
            if "band" in entry:
                bands[name] = entry["band"]
        else:
            paths[name] = entry
    return paths, bands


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
    unknown = sorted(set(data) - {"scene", "library", "design", "inputs", "outputs", "validation"})
    if unknown:
        raise PipelineError(
            f"{where}: unknown keys {unknown} (allowed: design, inputs, library, outputs, scene, validation)"
        )
    if "library" in data and not isinstance(data["library"], str):
        raise PipelineError(f"{where}: library must be the path of a particle library file")
    if not isinstance(data.get("scene"), str):
        raise PipelineError(f"{where}: scene is required (path of a pipeline scene file)")
    design = data.get("design", {})
    if not isinstance(design, dict):
        raise PipelineError(f"{where}: [design] must be a table")
    kind = design.get("kind", "morris")
    if kind not in DESIGNS:
        raise PipelineError(f"{where}: design.kind must be one of {list(DESIGNS)}; got {kind!r}")
    size_keys = SIZE_KEYS[kind]
    allowed = {"kind", "seed", *size_keys} | ({"levels"} if kind == "morris" else set())
    bad = sorted(set(design) - allowed)
    if bad:
        raise PipelineError(f"{where}: design: unknown keys {bad} (allowed: {sorted(allowed)})")
    inputs = data.get("inputs", {})
    outputs = data.get("outputs", {})
    validation = data.get("validation", {})
    if not all(isinstance(t, dict) for t in (inputs, outputs, validation)):
        raise PipelineError(f"{where}: [inputs], [outputs] and [validation] must be tables")
    bad = [k for k, v in validation.items() if not isinstance(v, str)]
    if bad:
        raise PipelineError(f"{where}: validation.{bad[0]} must be the path of a data file")
    paths, bands = _outputs_from_table(outputs, where)
    return Study(
        scene=path.parent / data["scene"],
        inputs=[_input_from_table(name, table, where) for name, table in inputs.items()],
        outputs=paths,
        design=kind,
        size=design.get(size_keys[-1], 4),
        levels=design.get("levels", 4),
        seed=design.get("seed", 0),
        epistemic_points=design.get("epistemic_points", 0),
        bands=bands,
        validation={k: path.parent / v for k, v in validation.items()},
        library=None if "library" not in data else path.parent / data["library"],
        source=where,
    )


# ------------------------------------------------------------------------------------------ design
def unit_design(study: Study) -> np.ndarray:
    """The design in the unit hypercube, array (runs, inputs).

    A nested design is ``epistemic_points`` Latin-hypercube points of the epistemic inputs (outer),
    each with the same ``size`` Latin-hypercube samples of the aleatory inputs (inner: common
    random numbers, so that the spread across epistemic points is theirs alone); row
    ``k size + j`` is outer point k, inner sample j.
    """
    from lsdem import uq

    d = len(study.inputs)
    if study.design == "lhs":
        return uq.latin_hypercube([[0.0, 1.0]] * d, study.size, seed=study.seed)
    if study.design == "nested":
        outer = uq.latin_hypercube([[0.0, 1.0]] * len(study.epistemic), study.epistemic_points, seed=study.seed)
        inner = uq.latin_hypercube([[0.0, 1.0]] * len(study.aleatory), study.size, seed=study.seed + 1)
        unit = np.empty((study.epistemic_points * study.size, d))
        unit[:, study.epistemic] = np.repeat(outer, study.size, axis=0)
        unit[:, study.aleatory] = np.tile(inner, (study.epistemic_points, 1))
        return unit
    unit = uq.morris_design([[0.0, 1.0]] * d, study.size, levels=study.levels, seed=study.seed)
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
    if study.library is not None:
        base["library"] = str(study.library)
    elif isinstance(lib, str):
        base["library"] = str((study.scene.parent / lib).resolve())
    for dotted, v in values.items():
        section, _, key = dotted.partition(".")
        if key:
            base.setdefault(section, {})[key] = v
        else:  # a top-level key (the library: an absolute path already)
            base[section] = v
    return _toml(base)


# -------------------------------------------------------------------------------------------- runs
def _walk(path: str, simulation: dict, series: dict):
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


def _measure_path(name: str, simulation: dict, series: dict) -> str:
    """The path of a measure named without a dot: a top-level field of ``simulation.json``, a
    measure of an element test's summary (``peak_friction_angle``, ``critical_friction_angle``,
    ``dilatancy_angle_at_peak``...), or a series of the run's last phase (``packing_fraction``,
    ``coordination``...)."""
    if name in simulation:
        return name
    for key, summary in simulation.get("chosen", {}).items():
        if key.endswith("_summary") and isinstance(summary, dict) and name in summary:
            return f"chosen.{key}.{name}"
    last = simulation["phases"][-1]["name"] if simulation.get("phases") else None
    if last is not None and name in series.get(last, {}):
        return f"series.{last}.{name}"
    known = sorted(k for v in simulation.get("chosen", {}).values() if isinstance(v, dict) for k in v)
    raise PipelineError(
        f"output {name!r}: neither a field of simulation.json, a measure of the element tests "
        f"({', '.join(known) or 'none in this run'}) nor a series of the last phase {last!r}"
    )


def extract(path: str, simulation: dict, series: dict) -> float:
    """One output of a finished run, by measure name or path (:class:`Study` ``outputs``)."""
    if "." not in path:
        path = _measure_path(path, simulation, series)
    return _walk(path, simulation, series)


def numerical_band(simulation: dict, rule: str):
    """The relative numerical band of an output of a run: its expected error (``simulation.json``
    ``expected_error.errors``) of the quantity ``rule``, the largest one (``"max"``) or 0
    (``"none"``); None for a run that did not record its expected error."""
    if rule == "none":
        return 0.0
    errors = (simulation.get("expected_error") or {}).get("errors")
    if not errors:
        return None
    return float(max(errors.values()) if rule == "max" else errors[rule])


def run_one(scene_text: str, run_dir: str, outputs: dict, values: dict, bands: dict | None = None) -> dict:
    """Run one sample into ``run_dir`` and write its ``result.json``; an error is recorded, not
    raised.

    Parameters
    ----------
    scene_text : str
        The run's scene file (:func:`run_scene`).
    run_dir : str
    outputs : dict
        Name -> measure name or path (:func:`extract`).
    values : dict
        The run's input values, kept in its row.
    bands : dict, optional
        Name -> band rule (:func:`numerical_band`); default ``"max"`` for every output.

    Returns
    -------
    dict
        ``run``, ``values``, ``status`` ("ok" or "failed"), ``outputs`` (name -> float, ok runs),
        ``bands`` (name -> relative numerical band, ok runs), ``error`` (one line, failed runs),
        ``wall_s``.
    """
    from .simulate import simulate_file

    bands = bands or {}
    out = Path(run_dir)
    out.mkdir(parents=True, exist_ok=True)
    rules = {name: bands.get(name, "max") for name in outputs}
    row = {"run": out.name, "values": values, "status": "ok", "outputs": {}, "bands": {}, "error": None}
    row.update(output_paths=dict(outputs), band_rules=rules)  # what the outputs were read by
    t0 = time.perf_counter()
    try:
        scene = out / "scene.toml"
        scene.write_text(scene_text)
        simulation = simulate_file(scene, out / "sim")
        series = json.loads((out / "sim" / "series.json").read_text())
        row["outputs"] = {name: extract(p, simulation, series) for name, p in outputs.items()}
        row["bands"] = {name: numerical_band(simulation, rules[name]) for name in outputs}
    except Exception as exc:  # recorded in the row: one failed run does not stop the study
        row.update(status="failed", outputs={}, bands={}, error=" ".join(f"{type(exc).__name__}: {exc}".split()))
    row["wall_s"] = time.perf_counter() - t0
    write_json(out / "result.json", row)
    return row


def _client(client, workers: int):
    """``(client, cluster)``: the distributed client for ``client`` (None or "local": a
    LocalCluster of ``workers`` processes; "threads": of threads; otherwise a scheduler address
    or a Client)."""
    from dask.distributed import Client

    from imaging.chunked import local_cluster

    if client is None or client in ("local", "threads"):
        cluster = local_cluster(int(workers), processes=client != "threads")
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


def _refreshed(row: dict, run_dir: Path, study: Study) -> dict:
    """A finished row with the study's current outputs and bands, read again from the run's
    files where the study asks for other ones than the row holds (no run is redone for that)."""
    bands = {name: study.band(name) for name in study.outputs}
    if row["status"] != "ok" or (row.get("output_paths") == study.outputs and row.get("band_rules") == bands):
        return row
    try:
        simulation = json.loads((run_dir / "sim" / "simulation.json").read_text())
        series = json.loads((run_dir / "sim" / "series.json").read_text())
        outputs = {name: extract(p, simulation, series) for name, p in study.outputs.items()}
        row = dict(row, outputs=outputs, bands={n: numerical_band(simulation, bands[n]) for n in study.outputs})
    except (OSError, json.JSONDecodeError, PipelineError) as exc:
        row = dict(row, status="failed", outputs={}, bands={}, error=" ".join(f"{type(exc).__name__}: {exc}".split()))
    row.update(output_paths=dict(study.outputs), band_rules=bands)
    write_json(run_dir / "result.json", row)
    return row


def run(study, out_dir, client=None, workers: int = 2, reporter=None, retry_failed: bool = False, library=None) -> dict:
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
    library : str or Path, optional
        The particle library of every run, in place of the study's or the scene's.

    Returns
    -------
    dict
        ``results`` (rows of ``results.json``), ``analysis`` (of ``analysis.json``), ``ran``
        (number of runs made by this call).
    """
    from .console import Reporter

    study = study if isinstance(study, Study) else load_study(study)
    if library is not None:
        study = replace(study, library=library)
    reporter = reporter or Reporter(quiet=True)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lock = RunLock(out)  # one study at a time in a folder; it goes with the process
    try:
        swept = _sweep(out)
        if swept:
            reporter.info(f"  removed {len(swept)} temporary files an interrupted study left")
        return _run(study, out, client, workers, reporter, retry_failed)
    finally:
        lock.release()


def _sweep(out: Path) -> list:
    """The temporary files a killed study left beside its own files: in the study folder and in
    each run folder's top (a run's ``sim/`` is swept by its own run when it is redone)."""
    removed = []
    for folder in [out, *sorted(out.glob("runs/run-*"))]:
        for path in folder.glob(".*.tmp"):
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def _run(study: Study, out: Path, client, workers: int, reporter, retry_failed: bool) -> dict:
    from dask.distributed import as_completed

    from .study_analysis import analyse, write_results

    values = design_values(study)
    described = {"study": study.to_dict(), "values": values}
    previous = out / "study.json"
    if previous.is_file():
        before = json.loads(previous.read_text())
        if before.get("values") != json.loads(json.dumps(values)):
            raise PipelineError(f"{previous}: made by another study (other input values); use another output folder")
        changed = [k for k in ("scene", "library") if before.get("study", {}).get(k) != described["study"][k]]
        if changed:  # the finished runs would be of another scene or library: stale
            raise PipelineError(
                f"{previous}: made with another {' and '.join(changed)}; use another output folder for a changed study"
            )
    write_json(previous, described)
    bands = {name: study.band(name) for name in study.outputs}
    rows: list = [None] * len(values)
    todo = []
    for i, v in enumerate(values):
        run_dir = out / "runs" / f"run-{i:04d}"
        row = _finished(run_dir, v)
        if row is not None and (row["status"] == "ok" or not retry_failed):
            rows[i] = _refreshed(row, run_dir, study)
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
                        run_one,
                        run_scene(study, v),
                        str(d),
                        study.outputs,
                        v,
                        bands,
                        key=f"{out.name}-{d.name}",
                        pure=False,
                    ): i
                    for i, d, v in todo
                }
                for fut in as_completed(futures):
                    i = futures[fut]
                    rows[i] = fut.result()
                    ran += 1
                    write_results(out, study, [r for r in rows if r is not None])
                    bar.advance(1)
            finally:
                if cluster is not None:
                    dask_client.close()
                    cluster.close()
    write_results(out, study, rows)
    result = analyse(study, rows, out)
    failed = sum(r["status"] != "ok" for r in rows)
    reporter.info(f"  {len(rows)} runs ({ran} made now, {failed} failed); analysis in {out / 'analysis.json'}")
    if failed:
        reporter.info(f"  failed runs are listed in {out / 'report.md'}; rerun with --retry-failed to run them again")
    return {"results": rows, "analysis": result, "ran": ran}
