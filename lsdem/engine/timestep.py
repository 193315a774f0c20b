"""Time-step selection: the collision time of eq. 6 for the stiffest, lightest contact of a scene.

:func:`choose_time_step` gives ``dt = safety t_c`` (or the scene's ``time_step.dt``) with the
checks that keep the integration stable; :func:`collision_time_scale` finds ``t_c`` over the
material pairs and walls in use, each with the contact stiffness its normal law's rule gives
(:attr:`lsdem.engine.laws.normal.NormalLaw.reference_stiffness`) at the reference overlap of the
expected impact (:func:`impact_velocity`) or static load.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ..errors import SceneError
from ..shapes.packed import PackedLibrary
from .laws import StiffnessInput, collision_time
from .pair_table import PairTable
from .scene import Scene
from .state import State
from .walls import wall_planes


def contact_area_profile(
    packed: PackedLibrary, shape_id: int, heights: np.ndarray, n_directions: int = 256
) -> np.ndarray:
    """Largest node area within ``heights`` of a support plane of a shape, over directions.

    For a direction ``n`` the support plane touches the shape's nodes at ``max n . x``; the area
    of the nodes within ``h`` of it is the node area that penetrates a wall pressed ``h`` into
    the shape from that side, i.e. the stiffness ``dF/dh`` of the volumetric law per unit ``kn``.
    The maximum is over the six principal axes (flat faces of shapes in their principal frame)
    and ``n_directions`` Fibonacci directions.

    Parameters
    ----------
    packed : PackedLibrary
    shape_id : int
    heights : ndarray, shape (H,)
        Penetration heights (m), increasing.

    Returns
    -------
    ndarray, shape (H,)
        Area (m^2), non-decreasing in ``h``; at least one node area for any ``h > 0``.
    """
    lo, hi = int(packed.node_start[shape_id]), int(packed.node_start[shape_id + 1])
    x = packed.nodes[lo:hi]
    a = packed.node_areas[lo:hi]
    k = np.arange(n_directions) + 0.5
    u = 1.0 - 2.0 * k / n_directions
    r = np.sqrt(np.maximum(1.0 - u * u, 0.0))
    golden = np.pi * (3.0 - np.sqrt(5.0))
    dirs = np.concatenate([np.eye(3), -np.eye(3), np.column_stack([r * np.cos(golden * k), r * np.sin(golden * k), u])])
    proj = x @ dirs.T  # (nodes, directions)
    depth = proj.max(axis=0)[None, :] - proj
    out = np.zeros(len(heights))
    for d in range(dirs.shape[0]):
        order = np.argsort(depth[:, d], kind="stable")
        cum = np.cumsum(a[order])
        count = np.searchsorted(depth[order, d], heights, side="right")
        out = np.maximum(out, np.where(count > 0, cum[np.maximum(count - 1, 0)], 0.0))
    return out


def impact_velocity(scene: Scene, state: State, radius: np.ndarray, walls) -> tuple[float, float, float]:
    """Reference approach speeds of particle pairs and of particles on walls, and the fall height.

    ``v_pair = 2 max|v| + 2 max|omega| r``, ``v_wall = max|v| + max|omega| r + max|v_wall|``,
    both plus ``sqrt(2 |g| H)`` with ``H`` the extent of the particles along gravity (plus two
    bounding radii): the speed a grain gains falling through the packing.

    Returns
    -------
    v_pair, v_wall, height : float
    """
    g = np.asarray(scene.gravity, dtype=np.float64)
    gn = float(np.linalg.norm(g))
    height = 0.0
    if gn > 0:
        along = state.position @ (g / gn)
        height = float(along.max() - along.min() + 2.0 * radius.max())
    fall = math.sqrt(2.0 * gn * height)
    v = float(np.sqrt((state.velocity**2).sum(axis=1)).max())
    w = float((np.sqrt((state.angular_velocity() ** 2).sum(axis=1)) * radius).max())
    vw = float(np.sqrt((walls.velocity**2).sum(axis=1)).max()) if walls.n else 0.0
    return 2.0 * (v + w) + fall, v + w + vw + fall, height


def stress_target(scene: Scene) -> float:
    """Largest stress target (Pa, compression positive) of the periodic cell's servo and of the
    box walls of ``scene``; 0 without any."""
    targets = list(scene.cell.stress.values()) if scene.cell is not None else []
    for wall in scene.walls:
        targets.extend((wall.stress or {}).values())
    return max((float(t) for t in targets), default=0.0)


def collision_time_scale(scene: Scene, packed: PackedLibrary, state: State, table: PairTable) -> tuple[float, str]:
    """Shortest collision time (eq. 6) over material pairs and walls, with the lightest particles.

    ``t_c = pi sqrt(m*/K) / sqrt(1 - alpha^2)`` with ``K`` the contact stiffness ``dF/d(delta)``:

    - linear law: ``K = kn``;
    - Hertz law ``F = kn delta^1.5``: ``K = 1.5 kn delta_ref^0.5``;
    - volumetric law: ``K = s kn A(delta_ref)`` with ``A`` the node area that penetrates at the
      overlap ``delta_ref`` (:func:`contact_area_profile`: both shapes at ``delta/2`` each and
      ``s = 1/2`` between particles, the grain at ``delta`` and ``s = 1`` on a wall). A sphere
      gives ``A = 2 pi R delta`` on a wall (``K = kn pi R* delta`` between spheres, the exact
      derivative of ``kn`` times the overlap volume); a flat face gives its whole area at any overlap, so a box resting on a face
      gets the short collision time of its face stiffness ``kn A_face``.

    The reference overlap ``delta_ref`` is the larger of the peak overlap of a collision at the
    reference approach speed (:func:`impact_velocity`: ``U(delta) = m* v^2 / 2`` with the
    law's elastic energy ``U``) and the static overlap under the larger of the weight of a column
    of grains ``m* |g| H / (2 r)`` and the force ``sigma (2 r)^2`` a contact carries under the
    largest stress target ``sigma`` of the periodic cell's servo or of a box of walls
    (:func:`stress_target`; a stress-controlled specimen without gravity has no other load)
    (``F(delta) = W``), capped at ``time_step.reference_overlap`` times the smallest bounding
    radius. Since ``K`` grows with the overlap, the collision time at the peak
    overlap is the shortest of the collision (``0.78`` times the true Hertz duration, ``0.65``
    times the volumetric sphere's) and a step ``t_c / 50`` resolves it; slow impacts get the
    long collision times they have.

    Returns
    -------
    t_c : float
    pair : str
        Which materials give it.
    """
    best, where = math.inf, ""
    radius = packed.bounding_radius[state.shape_id]
    lightest = {}
    shapes_of = {}
    for m in np.unique(state.material_id):
        sel = state.material_id == m
        lightest[int(m)] = (float(state.mass[sel].min()), float(radius[sel].min()))
        shapes_of[int(m)] = np.unique(state.shape_id[sel])
    walls = wall_planes(scene.walls, scene.material_index)
    wall_mats = {int(k) for k in walls.material}
    names = [m.name for m in scene.materials]
    v_pair, v_wall, height = impact_velocity(scene, state, np.asarray(radius, dtype=np.float64), walls)
    gn = float(np.linalg.norm(np.asarray(scene.gravity, dtype=np.float64)))
    sigma = stress_target(scene)
    per_node = any(table.law(a, b).per_node for a in lightest for b in list(lightest) + sorted(wall_mats))
    profiles = {}
    if per_node:
        cap = scene.time_step.reference_overlap * float(radius.min())
        grid = np.geomspace(1e-9 * cap, cap, 400)
        for s in np.unique(state.shape_id):
            profiles[int(s)] = (grid, contact_area_profile(packed, int(s), grid))
    candidates = []
    count = {m: int(np.count_nonzero(state.material_id == m)) for m in lightest}
    for a, (ma, ra) in lightest.items():
        for b, (mb, rb) in lightest.items():
            if b > a or (b == a and count[a] > 1):  # a lone particle has no partner of its material
                candidates.append((a, b, ma * mb / (ma + mb), min(ra, rb), False, v_pair))
        for w in wall_mats:
            candidates.append((a, w, ma, ra, True, v_wall))
    if not candidates:  # one particle and no walls: rate it against a copy of itself
        candidates = [(a, a, 0.5 * ma, ra, False, v_pair) for a, (ma, ra) in lightest.items()]
    kn_of, alpha_of = table.column("kn"), table.column("alpha")
    for a, b, mstar, r, wall, v in candidates:
        law = table.law(a, b)
        kn, alpha = float(kn_of[a, b]), float(alpha_of[a, b])
        grid = area = None
        if law.per_node:
            grid, area = _pair_area(profiles, shapes_of[a], None if wall else shapes_of[b])
        k = law.reference_stiffness(
            StiffnessInput(
                kn=kn,
                energy=0.5 * mstar * v * v,
                load=max(mstar * gn * max(1.0, height / (2.0 * r)), sigma * (2.0 * r) ** 2),
                cap=scene.time_step.reference_overlap * r,
                radius=r,
                overlap=grid,
                area=area,
                min_node_area=float(packed.node_areas.min()),
            )
        )
        tc = collision_time(mstar, k, min(alpha, 0.99))
        if tc < best:
            best, where = tc, f"({names[a]}, {'wall' if wall else names[b]})"
    return best, where


def _pair_area(profiles: dict, shapes_a, shapes_b):
    """Penetrating node area of a pair against the overlap, weighted as in the contact loop.

    On a wall (``shapes_b`` None) the grain takes the whole overlap at ``s = 1``; between
    particles each shape is penetrated by half the overlap and both surfaces count at
    ``s = 1/2``. The largest over the shapes of each material.
    """
    grid = next(iter(profiles.values()))[0]
    area = np.zeros(len(grid))
    for s in shapes_a:
        g_s, p_s = profiles[int(s)]
        area = np.maximum(area, p_s if shapes_b is None else 0.5 * np.interp(0.5 * grid, g_s, p_s))
    if shapes_b is not None:
        half = np.zeros(len(grid))
        for s in shapes_b:
            g_s, p_s = profiles[int(s)]
            half = np.maximum(half, 0.5 * np.interp(0.5 * grid, g_s, p_s))
        area = area + half
    return grid, area


def choose_time_step(
    scene: Scene, packed: PackedLibrary, state: State, table: PairTable, stacklevel: int = 4
) -> tuple[float, float]:
    """The time step of a scene and the collision time it comes from.

    Returns
    -------
    dt, t_c : float
        ``time_step.dt`` if given, else ``time_step.safety * t_c`` (s).

    Raises
    ------
    SceneError
        Where no finite collision time exists, or ``dt > t_c / 2`` (unstable). A step above
        ``t_c / 10`` gives a RuntimeWarning.
    """
    tc, where = collision_time_scale(scene, packed, state, table)
    ts = scene.time_step
    dt = float(ts.dt) if ts.dt is not None else float(ts.safety * tc)
    if not math.isfinite(dt):
        raise SceneError("time_step: no finite collision time (no stiffness?); give time_step.dt")
    if dt > 0.5 * tc:
        raise SceneError(
            f"time_step.dt = {dt:.3g} s exceeds half the collision time t_c = {tc:.3g} s of "
            f"material pair {where} (eq. 6): the integration is unstable; use dt <= t_c/20"
        )
    if dt > 0.1 * tc:
        warnings.warn(
            f"time step {dt:.3g} s is coarse for the collision time {tc:.3g} s of {where} "
            f"(t_c/dt = {tc / dt:.1f}); restitution errors exceed a few percent below t_c/50",
            RuntimeWarning,
            stacklevel=stacklevel,
        )
    return dt, tc
