"""Scene files of the pipelines: built-in templates (deposit, replay, oedometer) and custom scenes.

A scene file is TOML. Top level:

``kind``
    A kind of the registry :mod:`pipelines.scene_kinds`: "deposit", "replay", "oedometer"
    (templates in ``pipelines/scenes/``) or "custom".
``library``
    Particle-library file, relative to the scene file.
``gravity``
    m/s^2, default (0, 0, -9.81).
``[material]``
    The fields of one :class:`lsdem.Material` (without ``name``); ``kn = "auto"`` is allowed.
``[time_step]``
    ``safety`` (dt = safety t_c).
``[contact]``
    ``refinement``: ``options.contact_refinement`` of every phase (0, the default: the contact
    at the deepest node; 4: refined on the smooth surface, docs/resolution.md).
``[deposit]``, ``[replay]``, ``[settle]``, ``[oedometer]``
    Options of each phase (the sections of the registry, with their defaults); see the templates
    for every key and its meaning.
``[scene]``
    For ``kind = "custom"``: a complete :class:`lsdem.Scene` table in the format of
    :meth:`lsdem.Scene.from_toml` (particles, materials, walls...), run for its ``duration``, or
    settled when a ``[settle]`` table is given.

Every key is checked; an unknown key or a bad value raises :class:`PipelineError` naming the
file and the field.
"""

from __future__ import annotations

import copy
import dataclasses
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from lsdem import Material
from lsdem.values import integer

from .errors import PipelineError
from .scene_kinds import KINDS, all_sections, builtin_scenes

SCENES_DIR = Path(__file__).with_name("scenes")

_MATERIAL_KEYS = {f.name for f in dataclasses.fields(Material)} - {"name"}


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
        Every section of the registry (:func:`pipelines.scene_kinds.all_sections`: ``deposit``,
        ``settle``, ``replay``, ``oedometer``, ``time_step``) with defaults filled in.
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
        return {
            "kind": self.kind,
            "library": str(self.library),
            "source": self.source,
            "gravity": list(self.gravity),
            "material": self.material,
            "sections": self.sections,
        }


def template_path(name: str) -> Path:
    """Path of a built-in scene template."""
    builtin = builtin_scenes()
    path = SCENES_DIR / KINDS[name].template if name in builtin else None
    if path is None or not path.is_file():
        raise PipelineError(
            f"unknown scene {name!r}: built-in scenes are {', '.join(builtin)}, or give the path of a scene file"
        )
    return path


def resolve_scene_argument(scene: str) -> Path:
    """A ``--scene`` value: a built-in name or a file."""
    if scene in builtin_scenes():
        return template_path(scene)
    path = Path(scene)
    if not path.is_file():
        raise PipelineError(f"--scene {scene!r}: neither a built-in scene ({', '.join(builtin_scenes())}) nor a file")
    return path


def read_scene_table(path) -> dict:
    """The parsed TOML of a scene file.

    Raises
    ------
    PipelineError
        No such file, unreadable, or invalid TOML, naming the file.
    """
    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise PipelineError(f"{path}: no such scene file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PipelineError(f"{path}: cannot read scene file: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise PipelineError(f"{path}: invalid TOML: {exc}") from None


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
    return spec_from_dict(read_scene_table(path), path, library)


def spec_from_dict(data: dict, path, library=None) -> SceneSpec:
    """Check a parsed scene file (see the module notes); ``path`` names it in errors and anchors
    the relative library path."""
    path = Path(path)
    where = str(path)
    data = copy.deepcopy(data)
    registry_sections = all_sections()
    allowed = {"kind", "library", "gravity", "material", "scene", *registry_sections}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise PipelineError(f"{where}: unknown keys {unknown} (allowed: {sorted(allowed)})")
    kind = data.get("kind")
    if not isinstance(kind, str) or kind not in KINDS:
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
        raise PipelineError(f'{where}: material.kn must be a number or "auto"; got {material["kn"]!r}')
    sections = {}
    for name, defaults in registry_sections.items():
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
            if isinstance(defaults[key], bool):  # a switch
                if not isinstance(value, bool):
                    raise PipelineError(f"{where}: {name}.{key} must be true or false; got {value!r}")
                continue
            if isinstance(defaults[key], str) and defaults[key] != "auto":  # a choice, checked by its kind
                if not isinstance(value, str):
                    raise PipelineError(f"{where}: {name}.{key} must be a string; got {value!r}")
                continue
            if isinstance(defaults[key], int) and not isinstance(defaults[key], bool):  # a count, a seed
                integer(value, f"{where}: {name}.{key}", minimum=0, error=PipelineError)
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
        raise PipelineError(f'{where}: kind = "custom" needs a [scene] table (lsdem.Scene format)')
    if kind != "custom" and scene:
        raise PipelineError(f'{where}: [scene] is only read for kind = "custom"')
    return SceneSpec(
        kind,
        library,
        where,
        tuple(float(g) for g in gravity),
        material,
        sections,
        scene,
        tuple(k for k in registry_sections if k in data),
    )
