"""Scenes built from a particle library: placement, box, stiffness and caps of the built-in scenes.

Rules for the "auto" values of the templates (D50: median volume-equivalent diameter of the
library, m50: mass of a grain of volume-equivalent diameter D50, g: the gravity's magnitude):

- **box width** ``W = (2 V_s / 0.55)^(1/3)`` with ``V_s`` the solid volume, so that a bed at a
  packing fraction of 0.55 is about half as high as it is wide (and at least four of the largest
  bounding radii);
- **placement height** the bounding spheres fill the placement region at 25 % (random placement
  without overlap succeeds well below the 38 % jamming limit of random sequential addition);
- **kn** the larger of ``m50 g n_layers / (0.005 D50)`` (the weight of the bed's ``n_layers``
  layers compresses a contact by 0.5 % of D50) and ``m50 v^2 / (0.05 D50)^2`` (a grain falling
  at ``v = sqrt(2 g H)`` from the top of the placement region overlaps by 5 % of D50 at impact);
- **max_time** four free-fall times from the top of the placement region plus 0.02 s; frames
  every hundredth of it;
- **settled** when the kinetic plus rotational energy falls below ``kinetic_ratio`` times
  ``sum(m) g D50`` (the energy to lift the bed by one D50) for two frames in a row, after one
  free-fall time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

import lsdem
from lsdem import Material, Particles, Scene, TimeStep, Wall, place_random
from lsdem.scene import EngineOptions

from .errors import PipelineError

#: Packing fraction of the bounding spheres in the placement region.
PLACEMENT_FILL = 0.25
#: Assumed packing fraction of the settled bed, for the box size.
BED_FRACTION = 0.55
#: Overlap under the bed's weight, as a fraction of D50 (kn auto).
STATIC_OVERLAP = 0.005
#: Overlap at the first impact, as a fraction of D50 (kn auto).
IMPACT_OVERLAP = 0.05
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
    return Scales(d50, density * math.pi * d50**3 / 6.0, float(density * vol.sum()), float(vol.sum()),
                  float(np.linalg.norm(gravity)))


def auto_stiffness(sc: Scales, layers: float, impact_speed: float) -> tuple[float, str]:
    """kn (N/m) from the module rules, with the reason."""
    static = sc.m50 * max(sc.g, 1e-12) * max(layers, 1.0) / (STATIC_OVERLAP * sc.d50)
    impact = sc.m50 * impact_speed**2 / (IMPACT_OVERLAP * sc.d50) ** 2
    if static >= impact:
        return static, (f"weight of {max(layers, 1.0):.1f} layers compresses a contact by "
                        f"{100 * STATIC_OVERLAP:g} % of D50")
    return impact, f"impact at {impact_speed:.3g} m/s overlaps by {100 * IMPACT_OVERLAP:g} % of D50"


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
        count_note = f"every library grain once ({len(ids)})"
    else:
        count = int(dep["count"])
        if count < 1:
            raise PipelineError(f"{spec.source}: deposit.count must be at least 1")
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
    height = max(sphere_volume / PLACEMENT_FILL / width**2, 2.2 * float(radius.max()))
    parts = None
    for k, i in enumerate(ids[np.argsort(-radius[ids], kind="stable")]):
        try:
            more = place_random(radius, 1, [0.0, 0.0, 0.0], [width, width, height], shapes=[int(i)],
                                seed=seed * 100003 + k, material=MATERIAL, existing=parts)
        except lsdem.SceneError as exc:
            raise PipelineError(f"{spec.source}: deposit: {exc} (box width {width:.3g} m)") from None
        parts = more if parts is None else parts.concat(more)
    layers = solid / BED_FRACTION / width**2 / sc.d50
    upper = np.array([width, width, 1.5 * height])
    return Layout(parts, np.zeros(3), upper, height, layers,
                  {"count": count_note, "box_width": f"{width:.4g} m ({width_note})",
                   "placement_height": f"{height:.4g} m (bounding spheres fill {100 * PLACEMENT_FILL:g} %)"})


def replay_layout(library, sc: Scales) -> Layout:
    """Every grain at its scan pose, in the box enclosing their bounding spheres."""
    packed = library.packed
    pos = np.array([s.pose.translation for s in library.shapes])
    quat = np.array([s.pose.quaternion for s in library.shapes])
    r = packed.bounding_radius[:, None]
    lower = (pos - r).min(axis=0)
    upper = (pos + r).max(axis=0)
    upper[2] = lower[2] + 1.5 * (upper[2] - lower[2])
    parts = Particles.at(np.arange(len(library)), pos, orientation=quat, material=MATERIAL)
    layers = (upper[2] - lower[2]) / 1.5 / sc.d50
    return Layout(parts, lower, upper, 2.0 * sc.d50, layers,
                  {"count": f"every scanned grain at its scan pose ({len(library)})",
                   "box": "encloses the grains' bounding spheres (1.5 times as high)"})


def box_scene(layout: Layout, mat: Material, gravity, safety: float, particles=None, walls=(),
              overlap_tolerance: float | None = None) -> Scene:
    """A scene of the layout's particles (or ``particles``) in its box, plus extra ``walls``."""
    opts = EngineOptions() if overlap_tolerance is None else EngineOptions(overlap_tolerance=overlap_tolerance)
    box = Wall("box", MATERIAL, lower=tuple(layout.lower), upper=tuple(layout.upper), name="box")
    return Scene(particles if particles is not None else layout.particles, (mat,), walls=(box, *walls),
                 gravity=tuple(gravity), time_step=TimeStep(safety=safety), options=opts)


def at_rest(sim) -> Particles:
    """The particles of ``sim`` where they are now, at rest."""
    st = sim.state
    return Particles.at(st.shape_id, st.position, orientation=st.quaternion, material=MATERIAL)
