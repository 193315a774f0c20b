"""Scenes built from a particle library: placement, box, stiffness and caps of the built-in scenes.

Rules for the "auto" values of the templates (D50: median volume-equivalent diameter of the
library, m50: mass of a grain of volume-equivalent diameter D50, g: the gravity's magnitude):

- **box width** ``W = (2 V_s / 0.55)^(1/3)`` with ``V_s`` the solid volume, so that a bed at a
  packing fraction of 0.55 is about half as high as it is wide (and at least four of the largest
  bounding radii);
- **placement height** the bounding spheres fill the placement region at 30 % (random placement
  without overlap succeeds below the 38 % jamming limit of random sequential addition; if it
  fails, the fill is lowered in steps of 0.05 down to 15 % and the note says so). The denser the
  placement, the lower the drop: the fall time grows as ``sqrt(H)`` and the stiffness needed
  for the impacts as ``H``, so the number of steps to settle grows as ``H``;
- **kn** the larger of two, in the units of the material's normal law (two D50 spheres under
  that law, :func:`law_stiffness`): the weight ``m50 g n_layers`` of the bed's ``n_layers``
  layers compresses a contact by 0.1 % of D50 (the settled, quasi-static state the deposit is
  run for), and a grain falling at ``v = sqrt(2 g H)`` from the top of the placement region
  overlaps by at most 10 % of D50 at its first, transient impact (its energy ``m50 v^2 / 2``
  stored). For the linear law these are ``m50 g n_layers / (0.001 D50)`` and
  ``m50 v^2 / (0.1 D50)^2`` (N/m); for Hertz ``F / delta^1.5`` and ``2.5 E / delta^2.5``; for
  the volumetric law ``F / (pi D50 delta^2 / 4)`` and ``3 E / (pi D50 delta^3 / 4)``. A
  stiffer contact only shortens the time step (``dt ~ sqrt(m / kn)``) without changing the
  settled packing, whose overlaps the static rule bounds;
- **max_time** four free-fall times from the top of the placement region plus 0.02 s; frames
  every hundredth of it;
- **settled** when the kinetic plus rotational energy falls below ``kinetic_ratio`` times
  ``sum(m) g D50`` (the energy to lift the bed by one D50) for two frames in a row, after one
  free-fall time.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

import lsdem
from lsdem import Material, Particles, Scene, TimeStep, Wall, place_random
from lsdem.engine.laws.normal import normal_law, sphere_pair_contact
from lsdem.engine.scene import EngineOptions
from lsdem.values import integer

from .errors import PipelineError

#: Packing fraction of the bounding spheres in the placement region (first try).
PLACEMENT_FILL = 0.30
#: Lowest fill tried when random placement fails at a denser one.
PLACEMENT_FILL_MIN = 0.15
#: Assumed packing fraction of the settled bed, for the box size.
BED_FRACTION = 0.55
#: Overlap under the bed's weight, as a fraction of D50 (kn auto).
STATIC_OVERLAP = 0.001
#: Largest transient overlap at the first impact, as a fraction of D50 (kn auto).
IMPACT_OVERLAP = 0.1
MATERIAL = "grain"


@dataclass
class Scales:
    """Sizes and masses of a library at a density.

    Attributes
    ----------
    d50 : float
        Median volume-equivalent diameter (m).
    m50 : float
        Mass of a sphere of diameter d50 (kg).
    total_mass, solid_volume : float
    g : float
        Magnitude of gravity (m/s^2).
    """

    d50: float
    m50: float
    total_mass: float
    solid_volume: float
    g: float


def scales(library, density: float, gravity, shape_ids=None) -> Scales:
    """Scales of the grains ``shape_ids`` (default every shape once)."""
    packed = library.packed
    ids = np.arange(len(library)) if shape_ids is None else np.asarray(shape_ids)
    vol = packed.volume[ids]
    d = (6.0 * vol / math.pi) ** (1.0 / 3.0)
    d50 = float(np.median(d))
    return Scales(
        d50,
        density * math.pi * d50**3 / 6.0,
        float(density * vol.sum()),
        float(vol.sum()),
        float(np.linalg.norm(gravity)),
    )


def law_stiffness(
    law: str, d50: float, overlap: float, force: float | None = None, energy: float | None = None
) -> float:
    """kn (in the units of the normal law ``law``) at which two spheres of diameter ``d50`` (m)
    overlapping by ``overlap`` (m) carry ``force`` (N), or store ``energy`` (J)
    (:func:`lsdem.engine.laws.normal.sphere_pair_contact`; the laws' forces scale with kn)."""
    entry = normal_law(law, "material.normal_law")
    unit = sphere_pair_contact(entry, overlap, 1.0, 0.5 * d50)
    double = sphere_pair_contact(entry, overlap, 2.0, 0.5 * d50)
    which = 0 if energy is None else 1
    if not (unit[which] > 0.0 and math.isclose(double[which], 2.0 * unit[which], rel_tol=1e-9)):
        raise PipelineError(
            f"material.kn = 'auto' needs a normal law whose force is proportional to kn; "
            f"give material.kn for the {law!r} law"
        )
    return (force if energy is None else energy) / unit[which]


def auto_stiffness(sc: Scales, layers: float, impact_speed: float, law: str = "linear") -> tuple[float, str]:
    """kn (in the units of the normal law ``law``) from the module rules, with the reason."""
    static = law_stiffness(law, sc.d50, STATIC_OVERLAP * sc.d50, force=sc.m50 * max(sc.g, 1e-12) * max(layers, 1.0))
    impact = law_stiffness(law, sc.d50, IMPACT_OVERLAP * sc.d50, energy=0.5 * sc.m50 * impact_speed**2)
    if static >= impact:
        return static, (
            f"weight of {max(layers, 1.0):.1f} layers compresses a contact by {100 * STATIC_OVERLAP:g} % of D50"
        )
    return impact, f"impact at {impact_speed:.3g} m/s overlaps by {100 * IMPACT_OVERLAP:g} % of D50"


#: Overlap (fraction of D50) at which the volumetric relaxation matches the linear stiffness.
RELAX_REFERENCE_OVERLAP = 0.02


def relax_stiffness(kn: float, sc: Scales, law: str = "linear") -> tuple[float, str]:
    """Volumetric stiffness (N/m^3) of the replay relaxation from the material's stiffness ``kn``
    under its normal law ``law``: two D50 spheres overlapping by ``delta =
    RELAX_REFERENCE_OVERLAP D50`` carry the same force under both (for the linear law,
    ``kn delta = k pi R* delta^2`` with ``R* = D50 / 4``).
    """
    delta = RELAX_REFERENCE_OVERLAP * sc.d50
    force, _ = sphere_pair_contact(normal_law(law, "material.normal_law"), delta, kn, 0.5 * sc.d50)
    k = law_stiffness("volumetric", sc.d50, delta, force=force)
    return k, (
        f"volumetric law (a potential: the energy balance is meaningful from overlapping starts); "
        f"two D50 spheres carry at an overlap of {100 * RELAX_REFERENCE_OVERLAP:g} % of D50 the force of "
        f"the {law} law with kn = {kn:.3g}"
    )


def material(spec, kn: float, **overrides) -> Material:
    """The scene material from the ``[material]`` table with kn resolved."""
    values = {k: v for k, v in spec.material.items() if k != "kn"}
    values.update(overrides)
    mat = Material(MATERIAL, kn=float(kn), **values)
    try:
        return mat.validate("material")
    except lsdem.SceneError as exc:
        raise PipelineError(f"{spec.source}: {exc}") from None


@dataclass
class Layout:
    """Particles in a box, with what the box was sized from.

    Attributes
    ----------
    particles : Particles
    lower, upper : ndarray, shape (3,)
        The box walls (m).
    drop_height : float
        Highest point a grain starts from above the floor (m).
    layers : float
        Expected bed height in D50.
    notes : dict
    """

    particles: Particles
    lower: np.ndarray
    upper: np.ndarray
    drop_height: float
    layers: float
    notes: dict


def deposit_layout(library, spec, sc: Scales) -> Layout:
    """Random placement without overlap in a box sized by the module rules."""
    packed = library.packed
    dep = spec.sections["deposit"]
    radius = packed.bounding_radius
    seed = int(dep["seed"])
    if dep["count"] == "auto":
        ids = np.arange(len(library))
        count_note = f"every library grain once ({len(ids)} grains)"
    else:
        count = integer(dep["count"], f"{spec.source}: deposit.count", minimum=1, error=PipelineError)
        ids = np.random.default_rng(seed).choice(len(library), size=count)
        count_note = f"{count} grains drawn from the library"
    solid = float(packed.volume[ids].sum())
    if dep["box_width"] == "auto":
        width = max((2.0 * solid / BED_FRACTION) ** (1.0 / 3.0), 4.0 * float(radius.max()))
        width_note = "bed about half as high as wide"
    else:
        width = float(dep["box_width"])
        width_note = "given"
    sphere_volume = float((4.0 / 3.0 * math.pi * radius[ids] ** 3).sum())
    order = ids[np.argsort(-radius[ids], kind="stable")]
    fill = PLACEMENT_FILL
    while True:
        height = max(sphere_volume / fill / width**2, 2.2 * float(radius.max()))
        try:
            parts = _place(radius, order, width, height, seed)
            break
        except lsdem.SceneError as exc:
            if fill - 0.05 < PLACEMENT_FILL_MIN - 1e-12:
                raise PipelineError(
                    f"{spec.source}: deposit: {exc} (box width {width:.3g} m, bounding spheres "
                    f"filling {100 * fill:g} % of the placement region)"
                ) from None
            fill = round(fill - 0.05, 10)
    layers = solid / BED_FRACTION / width**2 / sc.d50
    upper = np.array([width, width, 1.5 * height])
    return Layout(
        parts,
        np.zeros(3),
        upper,
        height,
        layers,
        {
            "count": count_note,
            "box_width": f"{width:.4g} m ({width_note})",
            "placement_height": f"{height:.4g} m (bounding spheres fill {100 * fill:g} %"
            + (")" if fill == PLACEMENT_FILL else f"; {100 * PLACEMENT_FILL:g} % left no free spot)"),
        },
    )


def _place(radius, order, width, height, seed):
    """Grains ``order`` (largest first) placed one by one without bounding-sphere overlap."""
    parts = None
    for k, i in enumerate(order):
        more = place_random(
            radius,
            1,
            [0.0, 0.0, 0.0],
            [width, width, height],
            shapes=[int(i)],
            seed=seed * 100003 + k,
            material=MATERIAL,
            existing=parts,
        )
        parts = more if parts is None else parts.concat(more)
    return parts


def replay_layout(library, spec, sc: Scales) -> Layout:
    """Every grain at its scan pose, in the box enclosing their bounding spheres (``spec`` has no
    option for it)."""
    packed = library.packed
    pos = np.array([s.pose.translation for s in library.shapes])
    quat = np.array([s.pose.quaternion for s in library.shapes])
    r = packed.bounding_radius[:, None]
    lower = (pos - r).min(axis=0)
    upper = (pos + r).max(axis=0)
    upper[2] = lower[2] + 1.5 * (upper[2] - lower[2])
    parts = Particles.at(np.arange(len(library)), pos, orientation=quat, material=MATERIAL)
    layers = (upper[2] - lower[2]) / 1.5 / sc.d50
    return Layout(
        parts,
        lower,
        upper,
        2.0 * sc.d50,
        layers,
        {
            "count": f"every scanned grain at its scan pose ({len(library)} grains)",
            "box": "encloses the grains' bounding spheres (1.5 times as high)",
        },
    )


def box_scene(
    layout: Layout,
    mat: Material,
    gravity,
    safety: float,
    particles=None,
    walls=(),
    options: EngineOptions | None = None,
) -> Scene:
    """A scene of the layout's particles (or ``particles``) in its box, plus extra ``walls``,
    with engine ``options`` (default :class:`lsdem.EngineOptions`)."""
    box = Wall("box", MATERIAL, lower=tuple(layout.lower), upper=tuple(layout.upper), name="box")
    return Scene(
        particles if particles is not None else layout.particles,
        (mat,),
        walls=(box, *walls),
        gravity=tuple(gravity),
        time_step=TimeStep(safety=safety),
        options=EngineOptions() if options is None else options,
    )


def at_rest(sim) -> Particles:
    """The particles of ``sim`` where they are now, at rest."""
    st = sim.state
    return Particles.at(st.shape_id, st.position, orientation=st.quaternion, material=MATERIAL)


def settle_caps(spec, drop_height: float, g: float) -> tuple[float, float, float]:
    """``(max_time, frame_interval, fall_time)`` (s) of the settling phase: the ``[settle]``
    values, or for "auto" four free-fall times from ``drop_height`` (m) plus 0.02 s and a
    hundredth of that."""
    st = spec.sections["settle"]
    fall = math.sqrt(2.0 * max(drop_height, 1e-12) / max(g, 1e-12))
    max_time = 4.0 * fall + 0.02 if st["max_time"] == "auto" else float(st["max_time"])
    interval = max_time / 100.0 if st["frame_interval"] == "auto" else float(st["frame_interval"])
    return max_time, interval, fall


@dataclass
class Setup:
    """What the phases of a built-in scene start from.

    Attributes
    ----------
    spec : SceneSpec
    library : ParticleLibrary
    scales : Scales
    layout : Layout
    material : Material
        The ``[material]`` table with kn resolved.
    kn_why : str
        Why that kn.
    safety : float
        ``dt = safety t_c``.
    settle_time, frame_interval, fall_time : float
        Of :func:`settle_caps` (s).
    chosen : dict
        The choices made, for ``simulation.json`` (the phases add theirs).
    refinement : int
        ``[contact] refinement``: :attr:`lsdem.EngineOptions.contact_refinement` of every phase
        (but the replay's relaxation, which keeps the volumetric node sum's potential).
    """

    spec: object
    library: object
    scales: Scales
    layout: Layout
    material: Material
    kn_why: str
    safety: float
    settle_time: float
    frame_interval: float
    fall_time: float
    chosen: dict
    refinement: int = 0

    def options(self, overlap_tolerance: float | None = None) -> EngineOptions:
        """The engine options of every phase's scene: the ``[contact]`` refinement, and an
        ``overlap_tolerance`` where a phase gives one."""
        opts = EngineOptions(contact_refinement=self.refinement)
        return opts if overlap_tolerance is None else dataclasses.replace(opts, overlap_tolerance=overlap_tolerance)

    @property
    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """The layout's box (lower, upper) (m)."""
        return self.layout.lower, self.layout.upper

    def scene(
        self,
        particles=None,
        material: Material | None = None,
        gravity=None,
        walls=(),
        overlap_tolerance: float | None = None,
    ) -> Scene:
        """A :func:`box_scene` of the layout: the scene's material, gravity and time step unless
        given (``particles`` default: the layout's)."""
        return box_scene(
            self.layout,
            self.material if material is None else material,
            self.spec.gravity if gravity is None else gravity,
            self.safety,
            particles=particles,
            walls=walls,
            options=self.options(overlap_tolerance),
        )


def setup(spec, library, layout, stiffness=None) -> Setup:
    """Scales, layout, stiffness and settling caps of a built-in scene (the module rules).

    Parameters
    ----------
    spec : SceneSpec
    library : ParticleLibrary
    layout : callable
        ``layout(library, spec, scales) -> Layout`` (:func:`deposit_layout`, :func:`replay_layout`).
    stiffness : callable, optional
        ``stiffness(spec, scales) -> (kn, why)`` instead of the gravity rules of
        :func:`auto_stiffness` (the element tests, :func:`pipelines.element_phases.stiffness`).
    """
    density = float(spec.material.get("density", 2650.0))
    sc = scales(library, density, spec.gravity)
    lay = layout(library, spec, sc)
    settle_time, interval, fall = settle_caps(spec, lay.drop_height, sc.g)
    if stiffness is not None:
        kn, kn_why = stiffness(spec, sc)
    elif spec.material.get("kn", "auto") == "auto":
        kn, kn_why = auto_stiffness(
            sc, lay.layers, math.sqrt(2.0 * sc.g * lay.drop_height), spec.material.get("normal_law", "linear")
        )
    else:
        kn, kn_why = float(spec.material["kn"]), "given"
    chosen = {
        "kn": {"value": kn, "why": kn_why},
        "d50": sc.d50,
        "layout": lay.notes,
        "settle_max_time": settle_time,
        "frame_interval": interval,
    }
    return Setup(
        spec,
        library,
        sc,
        lay,
        material(spec, kn),
        kn_why,
        float(spec.sections["time_step"]["safety"]),
        settle_time,
        interval,
        fall,
        chosen,
        int(spec.sections["contact"]["refinement"]),
    )


def custom_scene(spec, packed) -> Scene:
    """The :class:`lsdem.Scene` of a custom scene file's ``[scene]`` table (its ``output`` entry,
    which the phases write themselves, left out)."""
    table = {k: v for k, v in spec.scene.items() if k != "output"}
    try:
        return Scene.from_dict(table, bounding_radius=packed.bounding_radius)
    except lsdem.SceneError as exc:
        raise PipelineError(f"{spec.source}: scene: {exc}") from None


def scene_box(scene) -> tuple[np.ndarray, np.ndarray] | None:
    """Corners (m) of the last box wall of ``scene``, or None if it has none."""
    box = None
    for w in scene.walls:
        if w.kind == "box":
            box = (np.asarray(w.lower, float), np.asarray(w.upper, float))
    return box
