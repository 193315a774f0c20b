"""The scene kinds of the pipelines, one registry entry each: template, sections, layout, phases.

A kind is run by building its layout (:func:`pipelines.builders.setup`: the grains and their box,
the stiffness, the settling caps) and then its phases in order (:mod:`pipelines.scene_phases`),
each starting where the previous one left the grains. A custom scene has no layout: its
``[scene]`` table gives the particles and walls.

To add a built-in kind, write its template ``pipelines/scenes/<name>.toml`` (every key with its
meaning) and add one :class:`SceneKind` to :data:`KINDS`: the sections it reads with their
defaults (reuse :data:`DEPOSIT`, :data:`SETTLE`... for the sections it shares with other kinds),
its layout builder and its phases. Scene files of any kind may give every section of the
registry (:func:`all_sections`); each kind reads its own.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

from . import builders as B
from . import element_phases as E
from . import scene_phases as P
from .errors import PipelineError

#: ``[time_step]``: ``dt = safety t_c`` (every kind).
TIME_STEP = {"safety": 0.04}
#: ``[contact]``: ``refinement``, the steps of :attr:`lsdem.EngineOptions.contact_refinement`
#: (0: the contact at the deepest node; 4: refined on the smooth surface, what ``lsdem advise``
#: may suggest; every kind).
CONTACT = {"refinement": 0}
#: ``[deposit]``: random placement without overlap in a box (:func:`pipelines.builders.deposit_layout`).
DEPOSIT = {"count": "auto", "box_width": "auto", "seed": 0}
#: ``[settle]``: settling under gravity (:func:`pipelines.scene_phases.settle`).
SETTLE = {"kinetic_ratio": 1e-3, "max_time": "auto", "frame_interval": "auto", "max_wall_seconds": 150.0}
#: ``[replay]``: relaxation of the scanned overlaps (:func:`pipelines.scene_phases.relax`).
REPLAY = {
    "overlap_tolerance": 0.5,
    "relax_damping_ratio": 0.9,
    "relax_kn_factor": 0.25,
    "relax_depth": 0.005,
    "relax_max_time": "auto",
}
#: ``[oedometer]``: compression by a top plate (:func:`pipelines.scene_phases.compress`).
OEDOMETER = {"strain": 0.05, "duration": 0.05, "frames": 50}


@dataclass(frozen=True)
class SceneKind:
    """One kind of scene.

    Attributes
    ----------
    name : str
        The ``kind`` of a scene file.
    template : str or None
        File name of its template in ``pipelines/scenes/`` (None: no built-in template).
    sections : mapping of str -> mapping
        The sections it reads, each with its defaults (``"auto"``: derived from the library).
    layout : callable or None
        ``layout(library, spec, scales) -> pipelines.builders.Layout``; None: the scene file
        gives the particles and walls (custom).
    phases : tuple of callables
        ``phase(run: SceneRun) -> PhaseResult``, run in order.
    stiffness : callable or None
        ``stiffness(spec, scales) -> (kn, why)`` for an "auto" kn; None: the gravity rules of
        :func:`pipelines.builders.auto_stiffness`.
    check_scene : callable or None
        ``check_scene(setup) -> lsdem.Scene``: the scene its first phase builds, for ``lsdem
        check``; None: the setup's box scene (:meth:`pipelines.builders.Setup.scene`).
    library : callable or None
        ``library(spec, library) -> ParticleLibrary``: the library its grains come from, when it
        may differ from the scene's (the element tests' ``specimen.spheres``); None: the scene's.
    """

    name: str
    template: str | None
    sections: Mapping[str, Mapping]
    layout: Callable | None
    phases: tuple
    stiffness: Callable | None = None
    check_scene: Callable | None = None
    library: Callable | None = None


#: The registry, in the order the messages list the kinds.
KINDS = {
    k.name: k
    for k in (
        SceneKind("deposit", "deposit.toml", {"deposit": DEPOSIT, "settle": SETTLE}, B.deposit_layout, (P.settle,)),
        SceneKind("replay", "replay.toml", {"replay": REPLAY, "settle": SETTLE}, B.replay_layout, (P.relax, P.settle)),
        SceneKind(
            "oedometer",
            "oedometer.toml",
            {"deposit": DEPOSIT, "settle": SETTLE, "oedometer": OEDOMETER},
            B.deposit_layout,
            (P.settle, P.compress),
        ),
        SceneKind(
            "triaxial",
            "triaxial.toml",
            {"specimen": E.SPECIMEN, "consolidation": E.CONSOLIDATION, "triaxial": E.TRIAXIAL},
            E.cell_layout,
            (E.consolidate, E.triaxial_shear),
            E.stiffness,
            E.consolidation_scene,
            E.specimen_library,
        ),
        SceneKind(
            "simple_shear",
            "simple_shear.toml",
            {"specimen": E.SPECIMEN, "consolidation": E.CONSOLIDATION, "simple_shear": E.SIMPLE_SHEAR},
            E.cell_layout,
            (E.consolidate, E.simple_shear),
            E.stiffness,
            E.consolidation_scene,
            E.specimen_library,
        ),
        SceneKind("custom", None, {"settle": SETTLE}, None, (P.run_custom,)),
    )
}


def scene_kind(name: str) -> SceneKind:
    """The registry entry of ``name``."""
    if name not in KINDS:
        raise PipelineError(f"unknown scene kind {name!r}; known: {list(KINDS)}")
    return KINDS[name]


def builtin_scenes() -> tuple[str, ...]:
    """Names of the kinds with a built-in template."""
    return tuple(name for name, k in KINDS.items() if k.template is not None)


def all_sections() -> dict:
    """Every section of the registry with its defaults: those of the kinds, then ``time_step``
    and ``contact``.

    Raises
    ------
    PipelineError
        Two kinds give one section different defaults.
    """
    out: dict = {}
    for k in KINDS.values():
        for name, defaults in k.sections.items():
            if name in out and dict(out[name]) != dict(defaults):
                raise PipelineError(f"scene kind {k.name!r}: section [{name}] has other defaults than another kind's")
            out[name] = dict(defaults)
    out["time_step"] = dict(TIME_STEP)
    out["contact"] = dict(CONTACT)
    return out
