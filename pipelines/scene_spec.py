"""Scene files of the pipelines: built-in templates (deposit, replay, oedometer) and custom scenes.

A scene file is TOML. Top level:

``kind``
    "deposit", "replay", "oedometer" (templates in ``pipelines/scenes/``) or "custom".
``library``
    Particle-library file, relative to the scene file.
``gravity``
    m/s^2, default (0, 0, -9.81).
``[material]``
    One :class:`lsdem.Material` (without ``name``); ``kn = "auto"`` is allowed.
``[time_step]``
    ``safety`` (dt = safety t_c).
``[deposit]``, ``[replay]``, ``[settle]``, ``[oedometer]``
    Options of each phase; see the templates for every key and its meaning.
``[scene]``
    For ``kind = "custom"``: a complete :class:`lsdem.Scene` table in the format of
    :meth:`lsdem.Scene.from_toml` (particles, materials, walls...), run for its ``duration``, or
    settled when a ``[settle]`` table is given.

Every key is checked; an unknown key or a bad value raises :class:`PipelineError` naming the
file and the field.
"""

from __future__ import annotations

import copy
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .errors import PipelineError

SCENES_DIR = Path(__file__).with_name("scenes")
KINDS = ("deposit", "replay", "oedometer", "custom")

_MATERIAL_KEYS = {"density", "kn", "kt_ratio", "restitution", "damping_ratio", "friction", "rolling_friction",
                  "damping", "normal_law", "tangential", "tangential_viscosity", "tangential_damping_ratio"}
_SECTIONS = {
    "deposit": {"count": "auto", "box_width": "auto", "seed": 0},
    "replay": {"overlap_tolerance": 0.5, "relax_damping_ratio": 0.9, "relax_kn_factor": 0.25,
               "relax_depth": 0.005, "relax_max_time": "auto"},
    "settle": {"kinetic_ratio": 1e-3, "max_time": "auto", "frame_interval": "auto", "max_wall_seconds": 150.0},
    "oedometer": {"strain": 0.05, "duration": 0.05, "frames": 50},
    "time_step": {"safety": 0.04},
}
_NEEDS = {"deposit": ("deposit", "settle"), "replay": ("replay", "settle"),
          "oedometer": ("deposit", "settle", "oedometer"), "custom": ()}


@dataclass
class SceneSpec:
    """A parsed scene file.

    Attributes
    ----------
    kind : str
    library : Path
        Resolved path of the particle library.
    source : str
        The file it came from (or the template name).
    gravity : tuple of 3 floats
    material : dict
    sections : dict of str -> dict
        ``deposit``, ``replay``, ``settle``, ``oedometer``, ``time_step`` with defaults filled in.
    scene : dict
        The raw ``[scene]`` table of a custom scene.
    given : tuple of str
        The sections the file gives (a custom scene settles only when it gives ``[settle]``).
    """

    kind: str
    library: Path
    source: str
    gravity: tuple = (0.0, 0.0, -9.81)
    material: dict = field(default_factory=dict)
    sections: dict = field(default_factory=dict)
    scene: dict = field(default_factory=dict)
    given: tuple = ()

    def to_dict(self) -> dict:
        return {"kind": self.kind, "library": str(self.library), "source": self.source,
                "gravity": list(self.gravity), "material": self.material, "sections": self.sections}


def template_path(name: str) -> Path:
    """Path of a built-in scene template."""
    path = SCENES_DIR / f"{name}.toml"
    if name not in KINDS[:3] or not path.is_file():
        raise PipelineError(f"unknown scene {name!r}: built-in scenes are {', '.join(KINDS[:3])}, "
                            "or give the path of a scene file")
    return path


def resolve_scene_argument(scene: str) -> Path:
    """A ``--scene`` value: a built-in name or a file."""
    if scene in KINDS[:3]:
        return template_path(scene)
    path = Path(scene)
    if not path.is_file():
        raise PipelineError(f"--scene {scene!r}: neither a built-in scene ({', '.join(KINDS[:3])}) nor a file")
    return path


def load_scene_file(path, library=None) -> SceneSpec:
    """Read and check a scene file.

    Parameters
    ----------
    path : str or Path
    library : str or Path, optional
        Library to use instead of the file's ``library`` entry.

    Raises
    ------
    PipelineError
        Unreadable or invalid TOML, unknown kind or key, bad value, missing library file.
    """
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise PipelineError(f"{path}: no such scene file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PipelineError(f"{path}: cannot read scene file: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise PipelineError(f"{path}: invalid TOML: {exc}") from None
    return spec_from_dict(data, path, library)


def spec_from_dict(data: dict, path, library=None) -> SceneSpec:
    """Check a parsed scene file (see the module notes); ``path`` names it in errors and anchors
    the relative library path."""
    path = Path(path)
    where = str(path)
    data = copy.deepcopy(data)
    allowed = {"kind", "library", "gravity", "material", "scene", *_SECTIONS}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise PipelineError(f"{where}: unknown keys {unknown} (allowed: {sorted(allowed)})")
    kind = data.get("kind")
    if kind not in KINDS:
        raise PipelineError(f"{where}: kind must be one of {list(KINDS)}; got {kind!r}")
    if library is None:
        if "library" not in data:
            raise PipelineError(f"{where}: library is required (path of the particle-library file)")
        if not isinstance(data["library"], str):
            raise PipelineError(f"{where}: library must be a path string; got {data['library']!r}")
        library = path.parent / data["library"]
    library = Path(library)
    if not library.is_file():
        raise PipelineError(f"{where}: library {str(library)!r} does not exist")
    gravity = data.get("gravity", [0.0, 0.0, -9.81])
    if not (isinstance(gravity, list) and len(gravity) == 3 and all(isinstance(g, (int, float)) for g in gravity)):
        raise PipelineError(f"{where}: gravity must be 3 numbers; got {gravity!r}")
    material = dict(data.get("material", {}))
    bad = sorted(set(material) - _MATERIAL_KEYS)
    if bad:
        raise PipelineError(f"{where}: material: unknown keys {bad} (allowed: {sorted(_MATERIAL_KEYS)})")
    if "kn" in material and material["kn"] != "auto" and not isinstance(material["kn"], (int, float)):
        raise PipelineError(f"{where}: material.kn must be a number or \"auto\"; got {material['kn']!r}")
    sections = {}
    for name, defaults in _SECTIONS.items():
        given = data.get(name, {})
        if not isinstance(given, dict):
            raise PipelineError(f"{where}: [{name}] must be a table")
        bad = sorted(set(given) - set(defaults))
        if bad:
            raise PipelineError(f"{where}: {name}: unknown keys {bad} (allowed: {sorted(defaults)})")
        merged = {**defaults, **given}
        for key, value in merged.items():
            if value == "auto" and defaults[key] == "auto":
                continue
            if not isinstance(value, (int, float)) or isinstance(value, bool) or value < 0:
                alt = ' or "auto"' if defaults[key] == "auto" else ""
                raise PipelineError(f"{where}: {name}.{key} must be a number >= 0{alt}; got {value!r}")
        sections[name] = merged
    if not 0 < sections["time_step"]["safety"] <= 0.5:
        raise PipelineError(f"{where}: time_step.safety must lie in (0, 0.5]; got {sections['time_step']['safety']!r}")
    if not sections["settle"]["kinetic_ratio"] > 0:
        raise PipelineError(f"{where}: settle.kinetic_ratio must be positive")
    scene = data.get("scene", {})
    if kind == "custom" and not scene:
        raise PipelineError(f"{where}: kind = \"custom\" needs a [scene] table (lsdem.Scene format)")
    if kind != "custom" and scene:
        raise PipelineError(f"{where}: [scene] is only read for kind = \"custom\"")
    return SceneSpec(kind, library, where, tuple(float(g) for g in gravity), material, sections, scene,
                     tuple(k for k in _SECTIONS if k in data))
