"""Error against run time of the resolution choices: the measurements of the resolution study.

A *resolution* is three numbers: cells across the grain ``D / h`` (``D`` the volume-equivalent
diameter, ``h`` the level-set grid spacing), surface nodes per grain ``n``, and steps per
collision time ``t_c / dt``. For one grain at one resolution this module measures, against a
reference (an analytic shape, or the same grain at the finest resolution):

- ``volume``, ``inertia``: relative error of the volume and of the principal moments (largest);
- ``distance``: RMS error of the interpolated signed distance in a band of +-0.1 D about the
  surface, over ``D``;
- ``force_plane``, ``force_pair``: relative error of the contact force of the grain pressed on a
  plane, and of two grains pressed together, at an overlap of :data:`OVERLAP` ``D`` (RMS over
  random orientations), for the linear law (the engine's default) and the volumetric law;
- ``torque_plane``, ``torque_pair``: error of the torque about the centre of mass over
  ``|F_ref| D / 2``;
- ``restitution``: relative error of the restitution of a head-on binary collision of two
  grains (linear law, restitution 0.5, eq. 1 damping, no gravity, peak overlap about
  :data:`OVERLAP` ``D``);
- ``us_per_step``: run time per grain-step of a dense cluster of these grains (one thread).

References. Sphere: the volume, moments and distance in closed form; the forces of the continuum
limits of the laws (linear ``kn delta``; volumetric ``kn pi R delta^2`` on a plane, the surface
integral of the depth for a pair, by 1-D quadrature); zero torque; restitution 0.5 (eq. 2).
Ellipsoid: closed-form volume, moments and distance; forces, torques and restitution against the
finest resolution. Library grains: everything against the finest resolution, whose surface is the
cubic B-spline interpolation of the stored grid (:func:`resample_level_set`).

``benchmarks/study_resolution.py`` runs the whole study (its table is the accuracy model
``lsdem/engine/data/accuracy_model.json`` that :mod:`lsdem.engine.accuracy` interpolates);
``lsdem advise LIBRARY.h5`` (:mod:`pipelines.advise`) runs a short version of it on a sample of a
library's grains and suggests the cheapest resolution whose errors meet a target.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import scipy.ndimage as ndi
from scipy.integrate import quad

from lsdem import LevelSet, Material, Particles, Scene, TimeStep, Wall, pack
from lsdem.engine.laws import collision_time, damping_ratio_from_restitution
from lsdem.engine.scene import EngineOptions
from lsdem.engine.simulation import Simulation
from lsdem.engine.state import random_quaternions, rotation_matrices
from lsdem.errors import LsdemError
from lsdem.shapes.curvature import smooth_samples
from lsdem.shapes.ellipsoid import ellipsoid_signed_distance
from lsdem.shapes.mass import level_set_mass_properties, level_set_surface_area
from lsdem.shapes.nodes import surface_nodes

#: Candidate cells across the grain (D / h).
CELLS = (10, 20, 40)
#: Candidate surface nodes per grain.
NODES = (100, 300, 1000, 3000)
#: Candidate steps per collision time (t_c / dt).
STEPS = (10, 25, 50, 100, 200)
#: Overlap of the force measurements and peak overlap of the collisions, as a fraction of D.
OVERLAP = 0.02
#: Restitution of the collision measurement.
RESTITUTION = 0.5
#: Grid padding (nodes) of resampled grids.
PADDING = 3
#: Quantities measured per resolution, in the order of the tables.
QUANTITIES = (
    "volume",
    "inertia",
    "distance",
    "force_plane",
    "torque_plane",
    "force_pair",
    "torque_pair",
    "restitution",
)


# ---------------------------------------------------------------------------------------- shapes
@dataclass(frozen=True, eq=False)
class Grain:
    """One grain to study: how to build its level set at any spacing, and its references.

    Attributes
    ----------
    name : str
    diameter : float
        Volume-equivalent diameter D (m).
    build : callable
        ``build(spacing) -> LevelSet`` in the grain's principal frame, centre of mass at the origin.
    volume, moments : float, ndarray (3,), optional
        Closed-form volume (m^3) and principal moments per unit density (m^5), ascending.
    distance : callable, optional
        ``distance(points (n, 3)) -> phi (n,)``, the exact signed distance.
    sphere : bool
        Closed-form contact references (a sphere).
    """

    name: str
    diameter: float
    build: object
    volume: float | None = None
    moments: np.ndarray | None = None
    distance: object = None
    sphere: bool = False

    @property
    def analytic(self) -> bool:
        return self.volume is not None


def sphere_grain(diameter: float = 1e-3) -> Grain:
    """A sphere of ``diameter`` (m), every reference in closed form."""
    r = 0.5 * diameter
    v = 4.0 / 3.0 * math.pi * r**3
    return Grain(
        "sphere",
        diameter,
        lambda h: LevelSet.sphere(r, h, padding=PADDING),
        v,
        np.full(3, 0.4 * v * r * r),
        lambda p: np.linalg.norm(p, axis=1) - r,
        sphere=True,
    )


def ellipsoid_grain(aspect: float = 3.0, diameter: float = 1e-3) -> Grain:
    """A prolate ellipsoid ``aspect``:1:1 of volume-equivalent ``diameter`` (m)."""
    c = 0.5 * diameter / aspect ** (1.0 / 3.0)
    semi = np.array([aspect * c, c, c])
    v = 4.0 / 3.0 * math.pi * semi.prod()
    a2 = semi**2
    moments = np.sort(0.2 * v * np.array([a2[1] + a2[2], a2[0] + a2[2], a2[0] + a2[1]]))
    return Grain(
        f"ellipsoid {aspect:g}:1",
        diameter,
        lambda h: LevelSet.ellipsoid(semi, h, padding=PADDING),
        v,
        moments,
        lambda p: ellipsoid_signed_distance(np.ascontiguousarray(p, dtype=np.float64), semi),
    )


def library_grains(library, count: int, seed: int = 0) -> list[Grain]:
    """``count`` grains of a :class:`lsdem.ParticleLibrary`, drawn without replacement.

    Each is rebuilt at any spacing by :func:`resample_level_set` of its stored body-frame grid.
    """
    n = len(library)
    if n == 0:
        raise LsdemError("library is empty: no grain to study")
    count = int(count)
    if count < 1:
        raise LsdemError(f"--grains must be at least 1; got {count}")
    ids = np.sort(np.random.default_rng(seed).choice(n, size=min(count, n), replace=False))
    out = []
    for k in ids:
        shape = library[int(k)]
        d = (6.0 * shape.volume / math.pi) ** (1.0 / 3.0)
        out.append(Grain(f"grain {int(k)}", d, _resampler(shape.level_set)))
    return out


def _resampler(level_set):
    return lambda h: resample_level_set(level_set, h)


def resample_level_set(level_set: LevelSet, spacing: float, padding: int = PADDING) -> LevelSet:
    """The field of ``level_set`` on a grid of another ``spacing``, in the same frame.

    Values are the cubic B-spline interpolation of the source grid's smooth field (the distance
    its compensated samples stand for, :func:`lsdem.shapes.curvature.smooth_samples`), stored
    compensated again for the new spacing (:meth:`lsdem.LevelSet.from_distance`); grid nodes
    beyond the source grid (padding only) take the lower bound of :meth:`lsdem.LevelSet.evaluate`.
    """
    h = float(spacing)
    if not (math.isfinite(h) and h > 0):
        raise LsdemError(f"spacing must be positive; got {spacing!r}")
    inside = level_set.grid_points()[level_set.phi.reshape(-1) < 0]
    lower = inside.min(axis=0) - level_set.spacing - padding * h
    upper = inside.max(axis=0) + level_set.spacing + padding * h
    dims = np.maximum(np.ceil((upper - lower) / h).astype(int) + 1, 2)
    centre = 0.5 * (lower + upper)
    origin = centre - 0.5 * (dims - 1) * h
    axes = [origin[a] + h * np.arange(dims[a]) for a in range(3)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    phi, _ = level_set.evaluate(pts)
    index = (pts - level_set.origin) / level_set.spacing
    within = np.all((index >= 0) & (index <= np.array(level_set.dims) - 1), axis=1)
    smooth = smooth_samples(level_set.phi, level_set.spacing)
    coefficients = ndi.spline_filter(smooth, order=3, mode="nearest")
    phi[within] = ndi.map_coordinates(coefficients, index[within].T, order=3, mode="nearest", prefilter=False)
    return LevelSet.from_distance(phi.reshape(dims), origin, h)


@dataclass(frozen=True, eq=False)
class GrainModel:
    """A grain at one resolution, in the form :func:`lsdem.pack` takes.

    Attributes
    ----------
    level_set : LevelSet
        Centre of mass at the origin (the frame of the :class:`Grain`, shifted by the centroid
        error of this grid).
    nodes : ndarray, shape (n, 3)
    node_areas : ndarray, shape (n,)
    volume : float
    inertia : ndarray, shape (3,)
        Principal moments per unit density, ascending.
    bounding_radius : float
    build_seconds : float
        Time to build it.
    """

    level_set: LevelSet
    nodes: np.ndarray
    node_areas: np.ndarray
    volume: float
    inertia: np.ndarray
    bounding_radius: float
    build_seconds: float = field(default=0.0)


def build_model(grain: Grain, cells: float, n_nodes: int, seed: int = 0) -> GrainModel:
    """Build ``grain`` with ``cells`` grid cells across D and ``n_nodes`` surface nodes."""
    t0 = time.perf_counter()
    ls = grain.build(grain.diameter / float(cells))
    mp = level_set_mass_properties(ls)
    ls = ls.shifted(-mp.centroid)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mesh = ls.to_mesh()
        area = level_set_surface_area(ls)
        nodes = surface_nodes(ls, mesh, int(n_nodes), area, seed=seed)
    moments = np.sort(np.linalg.eigvalsh(0.5 * (mp.inertia + mp.inertia.T)))
    radius = float(max(np.linalg.norm(mesh.vertices, axis=1).max(), np.linalg.norm(nodes.points, axis=1).max()))
    return GrainModel(
        ls, nodes.points, nodes.areas, mp.volume, moments, radius + 0.1 * ls.spacing, time.perf_counter() - t0
    )


# ---------------------------------------------------------------------------------------- geometry
def band_points(grain: Grain, reference: GrainModel, count: int = 4000, seed: int = 0) -> np.ndarray:
    """Points within +-0.1 D of the surface (reference nodes moved along their normals), (count, 3)."""
    rng = np.random.default_rng(seed)
    k = rng.integers(0, len(reference.nodes), count)
    _, grad = reference.level_set.evaluate(reference.nodes[k])
    normal = grad / np.maximum(np.linalg.norm(grad, axis=1, keepdims=True), 1e-300)
    return reference.nodes[k] + normal * rng.uniform(-0.1, 0.1, (count, 1)) * grain.diameter


def geometry_errors(
    grain: Grain, model: GrainModel, reference: GrainModel | None, points: np.ndarray, phi_reference: np.ndarray
) -> dict:
    """``volume``, ``inertia`` and ``distance`` errors of ``model`` (module notes)."""
    volume = grain.volume if grain.analytic else reference.volume
    moments = grain.moments if grain.analytic else reference.inertia
    phi, _ = model.level_set.evaluate(points)
    return {
        "volume": abs(model.volume / volume - 1.0),
        "inertia": float(np.max(np.abs(model.inertia / moments - 1.0))),
        "distance": float(np.sqrt(np.mean((phi - phi_reference) ** 2)) / grain.diameter),
    }


def reference_distance(grain: Grain, reference: GrainModel, points: np.ndarray) -> np.ndarray:
    """Signed distance at ``points``: exact for analytic grains, else of the reference model."""
    if grain.distance is not None:
        return np.asarray(grain.distance(points), dtype=np.float64)
    return reference.level_set.evaluate(points)[0]


# ---------------------------------------------------------------------------------------- contacts
@dataclass(frozen=True)
class Configurations:
    """Poses of the force measurements, fixed by the reference shape.

    Attributes
    ----------
    plane_q : ndarray, shape (K, 4)
        Orientations of the grain on the plane ``z = 0``.
    plane_z : ndarray, shape (K,)
        Height of its centre: the reference's lowest point ``OVERLAP D`` below the plane.
    pair_q : ndarray, shape (K, 2, 4)
        Orientations of the two grains.
    pair_x : ndarray, shape (K, 3)
        Position of the second grain (the first is at the origin): along a random direction, at
        the reference's touching distance less ``OVERLAP D``.
    """

    plane_q: np.ndarray
    plane_z: np.ndarray
    pair_q: np.ndarray
    pair_x: np.ndarray


def _rot(q):
    out = np.zeros((len(q), 3, 3))
    rotation_matrices(np.ascontiguousarray(q, dtype=np.float64), out)
    return out


def touching_distance(a: GrainModel, b: GrainModel, qa, qb, direction, tol: float = 1e-6) -> float:
    """Centre distance along ``direction`` at which ``b`` touches ``a`` (bisection on the nodes
    of each inside the other's level set)."""
    ra, rb = _rot(np.array([qa, qb]))
    xa = a.nodes @ ra.T
    xb = b.nodes @ rb.T

    def overlap(dist):
        shift = dist * np.asarray(direction)
        pa, _ = b.level_set.evaluate((xa - shift) @ rb)
        pb, _ = a.level_set.evaluate((xb + shift) @ ra)
        return min(pa.min(), pb.min()) < 0.0

    lo, hi = 0.0, a.bounding_radius + b.bounding_radius
    while hi - lo > tol * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if overlap(mid) else (lo, mid)
    return hi


def configurations(grain: Grain, reference: GrainModel, count: int = 8, seed: int = 0) -> Configurations:
    """Random poses for the plane and pair force measurements (:class:`Configurations`)."""
    rng = np.random.default_rng(seed)
    d = OVERLAP * grain.diameter
    plane_q = random_quaternions(count, rng)
    lowest = np.array([(reference.nodes @ r.T)[:, 2].min() for r in _rot(plane_q)])
    # the surface dips below the lowest node by at most a fraction of the node spacing: take the
    # lowest of the mesh vertices of the fine reference too
    mesh = reference.level_set.to_mesh()
    lowest = np.minimum(lowest, [(mesh.vertices @ r.T)[:, 2].min() for r in _rot(plane_q)])
    pair_q = random_quaternions(2 * count, rng).reshape(count, 2, 4)
    u = rng.normal(size=(count, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    if grain.sphere:
        dist = np.full(count, grain.diameter)
        lowest = np.full(count, -0.5 * grain.diameter)
    else:
        dist = np.array(
            [touching_distance(reference, reference, pair_q[k, 0], pair_q[k, 1], u[k]) for k in range(count)]
        )
    return Configurations(plane_q, -lowest - d, pair_q, u * (dist - d)[:, None])


def _material(law: str, kn: float = 1.0) -> Material:
    return Material("m", density=2650.0, kn=kn, normal_law=law)


def contact_forces(model: GrainModel, conf: Configurations, law: str, refinement: int = 0) -> dict:
    """Force and torque (about the centre of mass) on the grain on the plane and on the first grain
    of each pair, ``kn = 1``, with ``refinement`` steps of the contact geometry
    (``EngineOptions.contact_refinement``).

    Returns
    -------
    dict
        ``plane_force``, ``plane_torque``, ``pair_force``, ``pair_torque``: arrays (K, 3).
    """
    pk = pack([model])
    opts = EngineOptions(overlap_tolerance=1.0, contact_refinement=refinement)
    out = {k: np.zeros((len(conf.plane_z), 3)) for k in ("plane_force", "plane_torque", "pair_force", "pair_torque")}
    wall = (Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for k in range(len(conf.plane_z)):
            parts = Particles.at(0, [[0, 0, conf.plane_z[k]]], orientation=conf.plane_q[k], material="m")
            sim = Simulation(Scene(parts, (_material(law),), walls=wall, options=opts), pk)
            out["plane_force"][k], out["plane_torque"][k] = sim.force[0], sim.torque[0]
            parts = Particles.at(0, [[0, 0, 0], conf.pair_x[k]], orientation=conf.pair_q[k], material="m")
            sim = Simulation(Scene(parts, (_material(law),), options=opts), pk)
            out["pair_force"][k], out["pair_torque"][k] = sim.force[0], sim.torque[0]
    return out


def sphere_reference_forces(grain: Grain, conf: Configurations, law: str) -> dict:
    """Continuum limits of the laws for the sphere, ``kn = 1`` (module notes)."""
    r = 0.5 * grain.diameter
    d = OVERLAP * grain.diameter
    n = len(conf.plane_z)
    if law == "linear":
        plane, pair = d, d
    else:
        plane = math.pi * r * d * d
        big_l = 2.0 * r - d

        # nodes of one sphere inside the other at polar angle acos(u): depth r - s, with s the
        # distance to the other centre; the axial part of the normal (L - r u) / s; both
        # surfaces count with weight 1/2 each, and they are alike
        def integrand(u):
            s = math.sqrt(r * r + big_l * big_l - 2.0 * r * big_l * u)
            return (r - s) * (big_l - r * u) / s * 2.0 * math.pi * r * r

        u0 = (r * r + big_l * big_l - r * r) / (2.0 * r * big_l)
        pair = quad(integrand, u0, 1.0, epsabs=0.0, epsrel=1e-12)[0]
    unit = conf.pair_x / np.linalg.norm(conf.pair_x, axis=1, keepdims=True)
    return {
        "plane_force": np.tile([0.0, 0.0, plane], (n, 1)),
        "plane_torque": np.zeros((n, 3)),
        "pair_force": -pair * unit,
        "pair_torque": np.zeros((n, 3)),
    }


def force_errors(grain: Grain, forces: dict, reference: dict) -> dict:
    """RMS relative force errors and torque errors (over ``|F_ref| D / 2``) of plane and pair."""
    out = {}
    for where in ("plane", "pair"):
        f_ref = reference[f"{where}_force"]
        scale = np.linalg.norm(f_ref, axis=1)
        df = np.linalg.norm(forces[f"{where}_force"] - f_ref, axis=1) / scale
        dt = np.linalg.norm(forces[f"{where}_torque"] - reference[f"{where}_torque"], axis=1) / (
            scale * 0.5 * grain.diameter
        )
        out[f"force_{where}"] = float(np.sqrt(np.mean(df**2)))
        out[f"torque_{where}"] = float(np.sqrt(np.mean(dt**2)))
    return out


# ---------------------------------------------------------------------------------------- collision
def collision_kn(model: GrainModel, density: float = 2650.0) -> float:
    """Linear stiffness (N/m) that gives the head-on pair a peak overlap of about OVERLAP D at 1 m/s."""
    d = (6.0 * model.volume / math.pi) ** (1.0 / 3.0)
    mstar = 0.5 * density * model.volume
    return mstar / (OVERLAP * d) ** 2


def restitution(
    model: GrainModel, conf: Configurations, steps_per_tc: float, kn: float, count: int = 2, refinement: int = 0
) -> float:
    """Mean restitution of collisions of two copies of the grain (relative speed 1 m/s along the
    line of centres of the first ``count`` pair poses, linear law, eq. 1 damping).

    Restitution is the square root of the kinetic (translational plus rotational) energy after
    separation over the energy before: for a head-on sphere collision the ratio of the normal
    speeds, for irregular grains, which leave spinning and sliding, a measure that does not
    depend on the normal of the contact. The time
    step is ``t_c / steps_per_tc`` with ``t_c`` of eq. 6 for the pair (``m* = m / 2``).
    """
    density = 2650.0
    mstar = 0.5 * density * model.volume
    alpha = damping_ratio_from_restitution(RESTITUTION, "eq1")
    t_c = collision_time(mstar, kn, alpha)
    dt = t_c / float(steps_per_tc)
    pk = pack([model])
    mat = Material("m", density=density, kn=kn, restitution=RESTITUTION, damping="eq1")
    values = []
    for k in range(min(count, len(conf.pair_x))):
        u = conf.pair_x[k] / np.linalg.norm(conf.pair_x[k])
        # start apart by the overlap plus 5 % of D, closing at 1 m/s
        start = np.linalg.norm(conf.pair_x[k]) + (2.0 * OVERLAP + 0.05) * (6.0 * model.volume / math.pi) ** (1 / 3)
        parts = Particles.at(
            0, [[0, 0, 0], start * u], orientation=conf.pair_q[k], velocity=[0.5 * u, -0.5 * u], material="m"
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            opts = EngineOptions(contact_refinement=refinement)
            sim = Simulation(Scene(parts, (mat,), time_step=TimeStep(dt=dt), options=opts), pk)
            touched, quiet = False, 0
            chunk = max(1, int(steps_per_tc) // 10)
            for _ in range(int(40 * steps_per_tc / chunk) + 10):
                sim.step(chunk)
                if sim.contact_count():
                    touched, quiet = True, 0
                elif touched:
                    quiet += 1
                    if quiet >= 3:
                        break
        # centre-of-mass frame (equal masses, opposite velocities): all kinetic energy is relative
        values.append(math.sqrt(_kinetic(sim) / (0.5 * mstar)))
    return float(np.mean(values))


def _kinetic(sim) -> float:
    rep = sim.energy()
    return rep.kinetic + rep.rotational


# ---------------------------------------------------------------------------------------- cost
def cluster_cost(
    model: GrainModel,
    lattice: float,
    count: int = 125,
    steps: int = 50,
    seed: int = 0,
    repeats: int = 3,
    refinement: int = 0,
) -> float:
    """Microseconds per grain-step of a dense cluster: ``count`` copies (125: the fixed cost of a
    step, some 30 us of Python, is then a small part) on a cubic lattice of step
    ``lattice`` (m; the median touching distance of random pairs less ``OVERLAP D`` gives a few
    contacts per grain), random orientations, damped linear law without friction, one thread, no
    gravity. The step is ``1e-6 t_c``, so that the cluster keeps its contacts while it is timed
    (at a usual step the overlaps would push it apart within a collision time); the cost of a
    step does not depend on its length. The best of ``repeats`` timings (the machine may be
    shared)."""
    import numba

    side = round(count ** (1.0 / 3.0))
    step = float(lattice)
    g = np.arange(side) * step
    pos = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
    q = random_quaternions(len(pos), np.random.default_rng(seed))
    kn = collision_kn(model)
    parts = Particles.at(0, pos, orientation=q, material="m")
    mat = Material("m", density=2650.0, kn=kn, damping_ratio=0.3)
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            t_c = collision_time(0.5 * 2650.0 * model.volume, kn, mat.alpha)
            opts = EngineOptions(overlap_tolerance=1.0, contact_refinement=refinement)
            sim = Simulation(
                Scene(parts, (mat,), time_step=TimeStep(dt=1e-6 * t_c), options=opts),
                pack([model]),
                parallel=False,
            )
            sim.step(2)
            elapsed = math.inf
            for _ in range(max(1, int(repeats))):
                t0 = time.perf_counter()
                sim.step(steps)
                elapsed = min(elapsed, time.perf_counter() - t0)
    finally:
        numba.set_num_threads(threads)
    return 1e6 * elapsed / (steps * len(pos))


def memory_per_grain(model: GrainModel) -> int:
    """Bytes of the packed template of one grain shape (grid, nodes, areas)."""
    return int(pack([model]).nbytes)


# ---------------------------------------------------------------------------------------- sweep
@dataclass(frozen=True)
class Row:
    """Measured errors of one grain kind at one resolution.

    Attributes
    ----------
    grain : str
    cells, n_nodes, steps_per_tc : float
    errors : dict
        Quantity -> error (see the module notes); RMS over the grains of the kind.
    us_per_step : float
        Microseconds per grain-step (dense cluster, one thread).
    bytes_per_grain : float
        Packed template bytes per grain shape.
    us_per_tc : float
        Run time per grain per collision time: ``us_per_step * steps_per_tc``.
    refinement : int
        ``EngineOptions.contact_refinement`` of the contacts measured (0: sampled).
    """

    grain: str
    cells: float
    n_nodes: int
    steps_per_tc: float
    errors: dict
    us_per_step: float
    bytes_per_grain: float
    refinement: int = 0

    @property
    def us_per_tc(self) -> float:
        return self.us_per_step * self.steps_per_tc

    def as_dict(self) -> dict:
        return {
            "grain": self.grain,
            "cells": self.cells,
            "n_nodes": self.n_nodes,
            "steps_per_tc": self.steps_per_tc,
            "errors": dict(self.errors),
            "us_per_step": self.us_per_step,
            "us_per_tc": self.us_per_tc,
            "bytes_per_grain": self.bytes_per_grain,
            "refinement": self.refinement,
        }


def sweep(
    kind: str,
    grains: list,
    cells=CELLS,
    nodes=NODES,
    steps=STEPS,
    reference=None,
    orientations: int = 8,
    collisions: int = 2,
    laws=("linear", "volumetric"),
    cost_grains: int = 125,
    progress=None,
    refinement: int = 0,
    candidate_refinements=None,
) -> dict:
    """Measure every resolution of ``cells x nodes x steps`` on ``grains`` (one kind).

    Geometry and forces do not depend on the time step and are measured once per
    ``(cells, nodes)``; the restitution is measured for every combination; errors are RMS over
    the grains. The reference resolution is ``reference = (cells, nodes, steps)`` (default the
    largest of each) and, for grains without closed forms, is the reference of every error.
    ``refinement`` is ``EngineOptions.contact_refinement`` of the reference's contacts and, unless
    ``candidate_refinements`` lists others (each a row of its own), of the candidates'.

    Returns
    -------
    dict
        ``kind``, ``reference`` (3 numbers), ``rows`` (list of :class:`Row`), ``laws``: per law,
        per key ``"c/n"`` of the cells and nodes (``"c/n/k"`` with several candidate refinements
        ``k``) the force and torque errors of that law, ``restitution_reference`` per grain.
    """
    ref = tuple(reference) if reference is not None else (max(cells), max(nodes), max(steps))
    levels = (int(refinement),) if candidate_refinements is None else tuple(int(k) for k in candidate_refinements)
    say = progress or (lambda message: None)
    per = {}  # (cells, nodes) -> list over grains of dict of errors
    force_by_law = {law: {} for law in laws}
    rest = {}  # (cells, nodes, steps) -> list over grains
    rest_ref = []
    cost, mem = {}, {}
    for gi, grain in enumerate(grains):
        ref_model = build_model(grain, ref[0], ref[1], seed=1)
        conf = configurations(grain, ref_model, orientations, seed=gi)
        pts = band_points(grain, ref_model, seed=gi)
        phi_ref = reference_distance(grain, ref_model, pts)
        ref_forces = {
            law: (
                sphere_reference_forces(grain, conf, law)
                if grain.sphere
                else contact_forces(ref_model, conf, law, refinement)
            )
            for law in laws
        }
        kn = collision_kn(ref_model)
        e_ref = RESTITUTION if grain.sphere else restitution(ref_model, conf, ref[2], kn, collisions, refinement)
        rest_ref.append(e_ref)
        for c in cells:
            for n in nodes:
                # candidates sample their nodes with another seed than the reference: at the
                # reference resolution the errors are those of the node sampling alone
                model = build_model(grain, c, n, seed=0)
                shape_errors = geometry_errors(grain, model, ref_model, pts, phi_ref)
                if gi == 0:
                    lattice = float(np.median(np.linalg.norm(conf.pair_x, axis=1)))
                    mem[(c, n)] = memory_per_grain(model)
                for k in levels:
                    err = dict(shape_errors)
                    for law in laws:
                        fe = force_errors(grain, contact_forces(model, conf, law, k), ref_forces[law])
                        force_by_law[law].setdefault(_key(c, n, k, levels), []).append(fe)
                        if law == laws[0]:
                            err.update(fe)
                    per.setdefault((c, n, k), []).append(err)
                    if gi == 0:
                        cost[(c, n, k)] = cluster_cost(model, lattice, cost_grains, refinement=k)
                    for s in steps:
                        e = restitution(model, conf, s, kn, collisions, k)
                        rest.setdefault((c, n, s, k), []).append(abs(e / e_ref - 1.0))
                say(f"{kind} {grain.name}: D/h = {c}, {n} nodes done")
    rows = []
    for k in levels:
        for c in cells:
            for n in nodes:
                base = _rms(per[(c, n, k)])
                for s in steps:
                    errors = dict(base)
                    errors["restitution"] = float(np.sqrt(np.mean(np.square(rest[(c, n, s, k)]))))
                    rows.append(Row(kind, float(c), int(n), float(s), errors, cost[(c, n, k)], float(mem[(c, n)]), k))
    return {
        "kind": kind,
        "reference": list(ref),
        "rows": rows,
        "laws": {law: {k: _rms(v) for k, v in d.items()} for law, d in force_by_law.items()},
        "restitution_reference": rest_ref,
    }


def _key(cells, nodes, refinement, levels) -> str:
    """The key of a resolution in a sweep's ``laws`` table: ``"c/n"``, and ``"c/n/k"`` where
    several refinements were measured."""
    return f"{cells}/{nodes}" if len(levels) == 1 else f"{cells}/{nodes}/{refinement}"


def _rms(dicts: list) -> dict:
    keys = dicts[0].keys()
    return {k: float(np.sqrt(np.mean([d[k] ** 2 for d in dicts]))) for k in keys}
