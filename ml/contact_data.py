"""Training data of the contact surrogate: pairs of library grains labelled by the exact oracle.

Two sources, both labelled by :func:`lsdem.engine.pair_gap.pair_gap` (minimum signed gap, node-based
both ways, the engine's trilinear phi; overlap, normal and contact point of the pairs in
contact):

- **sampled** (:func:`sample_pairs`): two shapes drawn uniformly from the library, both
  orientations uniform on SO(3) (so the relative one is too), a direction uniform on the
  sphere, and the centre distance bisected until the oracle gap meets a target gap. The targets
  concentrate where the gate decides: half from a Laplace distribution about 0 of scale
  ``gap_scale`` and half uniform on ``gap_range`` (in units of the smaller bounding radius).
  The label is the oracle's value at the final pose, whatever the target was.
- **harvested** (:func:`harvest_deposit`): every particle pair of the neighbour list of several
  states of a simulated deposit of library grains (settling under gravity in a box, then
  optionally compressed by a descending lid): the pairs the gate will actually see.

A :class:`PairSet` is saved to npz (atomically) with its provenance: library fingerprint,
lsdem version, source, sampling parameters and seeds.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

import lsdem
from lsdem import Material, Particles, Scene, TimeStep, Wall, place_random
from lsdem.atomic import atomic_path
from lsdem.engine.pair_gap import pair_gap
from lsdem.learned.surrogate import library_fingerprint
from lsdem.npz import read_npz

from .classifier import ModelError

FORMAT_NAME = "lsdem.contact_pairs"
FORMAT_VERSION = 1
#: Source codes of :attr:`PairSet.source`.
SAMPLED, SETTLING, COMPRESSED = 0, 1, 2
SOURCES = ("sampled", "settling", "compressed")


@dataclass(frozen=True, eq=False)
class PairSet:
    """P labelled pairs (A, B) of library shapes.

    Attributes
    ----------
    shape_a, shape_b : ndarray, shape (P,), int64
    pos_a, pos_b : ndarray, shape (P, 3)
        Centres of mass, world frame (m).
    rot_a, rot_b : ndarray, shape (P, 3, 3)
        Body-to-world rotation matrices.
    gap : ndarray, shape (P,)
        Exact minimum signed gap (m).
    overlap : ndarray, shape (P,)
        ``max(0, -gap)`` (m).
    normal, point : ndarray, shape (P, 3)
        Contact normal (along the force on A) and point, world frame; NaN when not in contact.
    source : ndarray, shape (P,), int64
        :data:`SAMPLED`, :data:`SETTLING` or :data:`COMPRESSED`.
    group : ndarray, shape (P,), int64
        Simulation state a harvested pair comes from (-1 for sampled pairs).
    spheres_overlap : ndarray, shape (P,), bool
        Bounding spheres overlap (a candidate pair in the sense of the narrow phase).
    provenance : dict
    """

    shape_a: np.ndarray
    shape_b: np.ndarray
    pos_a: np.ndarray
    pos_b: np.ndarray
    rot_a: np.ndarray
    rot_b: np.ndarray
    gap: np.ndarray
    overlap: np.ndarray
    normal: np.ndarray
    point: np.ndarray
    source: np.ndarray
    group: np.ndarray
    spheres_overlap: np.ndarray
    provenance: dict

    def __len__(self) -> int:
        return int(self.shape_a.shape[0])

    @property
    def contact(self) -> np.ndarray:
        """``gap < 0``, shape (P,)."""
        return self.gap < 0.0

    def subset(self, index) -> PairSet:
        """The pairs ``index`` (boolean mask or integer indices)."""
        return PairSet(
            **{f.name: getattr(self, f.name)[index] for f in fields(self) if f.name != "provenance"},
            provenance=self.provenance,
        )

    def save(self, path) -> Path:
        """Write to npz (atomically), provenance as JSON."""
        path = Path(path)
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "provenance"}
        arrays["format"] = np.str_(FORMAT_NAME)
        arrays["format_version"] = np.int64(FORMAT_VERSION)
        arrays["provenance"] = np.str_(json.dumps(self.provenance, sort_keys=True))
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        return path

    @classmethod
    def load(cls, path, packed=None) -> PairSet:
        """Read a file written by :meth:`save`; with ``packed``, check the library fingerprint."""
        path = Path(path)
        data = read_npz(path, ModelError, "pair data set")
        if str(data.get("format", "")) != FORMAT_NAME:
            raise ModelError(f"{path}: not a contact pair data set (field 'format')")
        if int(data.get("format_version", -1)) != FORMAT_VERSION:
            raise ModelError(
                f"{path}: field 'format_version' is {data.get('format_version')}; this version reads {FORMAT_VERSION}"
            )
        names = [f.name for f in fields(cls) if f.name != "provenance"]
        missing = [n for n in names if n not in data]
        if missing:
            raise ModelError(f"{path}: fields {missing} are missing")
        out = cls(**{n: data[n] for n in names}, provenance=json.loads(str(data["provenance"])))
        if packed is not None and out.provenance.get("library_fingerprint") != library_fingerprint(packed):
            raise ModelError(
                f"{path}: field 'provenance.library_fingerprint' does not match the library: the pairs "
                "were made for another library"
            )
        return out


def concat(sets) -> PairSet:
    """One PairSet of several (provenance: the list of theirs)."""
    sets = list(sets)
    names = [f.name for f in fields(PairSet) if f.name != "provenance"]
    merged = {n: np.concatenate([getattr(s, n) for s in sets]) for n in names}
    prov = {"parts": [s.provenance for s in sets]}
    fps = {s.provenance.get("library_fingerprint") for s in sets}
    if len(fps) == 1:
        prov["library_fingerprint"] = fps.pop()
    return PairSet(**merged, provenance=prov)


def _label(packed, sa, xa, ra, sb, xb, rb, source, group, provenance) -> PairSet:
    geo = pair_gap(packed, sa, xa, ra, sb, xb, rb)
    reach = packed.bounding_radius[sa] + packed.bounding_radius[sb]
    overlap = ((xa - xb) ** 2).sum(axis=1) < reach**2
    return PairSet(
        shape_a=np.asarray(sa, np.int64),
        shape_b=np.asarray(sb, np.int64),
        pos_a=xa,
        pos_b=xb,
        rot_a=ra,
        rot_b=rb,
        gap=geo.gap,
        overlap=geo.overlap,
        normal=geo.normal,
        point=geo.point,
        source=np.full(len(sa), source, np.int64),
        group=np.asarray(group, np.int64),
        spheres_overlap=overlap,
        provenance=provenance,
    )


def _base_provenance(packed, source, **params):
    return {
        "library_fingerprint": library_fingerprint(packed),
        "lsdem_version": lsdem.__version__,
        "source": source,
        **params,
    }


def random_poses(packed, n: int, rng):
    """Shape ids of A and B (uniform over the library), orientations of A and B (rotation
    matrices, uniform on SO(3)) and a unit direction from A to B (uniform), for ``n`` pairs."""
    sa = rng.integers(0, packed.n_shapes, n)
    sb = rng.integers(0, packed.n_shapes, n)
    ra = Rotation.random(n, random_state=rng).as_matrix()
    rb = Rotation.random(n, random_state=rng).as_matrix()
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    return sa, sb, ra, rb, u


def sample_pairs(
    packed, n: int, *, seed: int = 0, gap_scale: float = 0.03, gap_range=(-0.03, 0.6), iterations: int = 16
) -> PairSet:
    """``n`` pairs of library shapes at relative poses concentrated near contact.

    Parameters
    ----------
    packed : PackedLibrary
    n : int
    seed : int
    gap_scale : float
        Scale of the Laplace part of the target gaps, in units of the smaller bounding radius.
    gap_range : (float, float)
        Range of the uniform part of the target gaps, same units.
    iterations : int
        Bisection steps on the centre distance (the last bracket is ``2^-iterations`` of the
        sum of the bounding radii).

    Returns
    -------
    PairSet
        A at the origin, B at distance d along a uniform direction; both orientations uniform.
    """
    n = int(n)
    if n < 1:
        raise ModelError(f"sample_pairs: n must be >= 1; got {n}")
    rng = np.random.default_rng(seed)
    sa, sb, ra, rb, u = random_poses(packed, n, rng)
    rmin = np.minimum(packed.bounding_radius[sa], packed.bounding_radius[sb])
    laplace = rng.random(n) < 0.5
    target = np.where(laplace, rng.laplace(0.0, gap_scale, n), rng.uniform(gap_range[0], gap_range[1], n)) * rmin
    reach = packed.bounding_radius[sa] + packed.bounding_radius[sb]
    lo = np.zeros(n)
    hi = reach + np.maximum(target, 0.0)
    xa = np.zeros((n, 3))
    for _ in range(int(iterations)):
        mid = 0.5 * (lo + hi)
        g = pair_gap(packed, sa, xa, ra, sb, u * mid[:, None], rb).gap
        below = g < target
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    d = 0.5 * (lo + hi)
    prov = _base_provenance(
        packed,
        "sampled",
        n=n,
        seed=int(seed),
        gap_scale=gap_scale,
        gap_range=list(gap_range),
        iterations=int(iterations),
        targets="half Laplace(0, gap_scale), half uniform(gap_range), x min bounding radius",
    )
    return _label(packed, sa, xa, ra, sb, u * d[:, None], rb, SAMPLED, np.full(n, -1), prov)


@dataclass(frozen=True)
class DepositConfig:
    """A deposit of library grains for harvesting candidate pairs.

    Attributes
    ----------
    n_grains : int
        Grains drawn uniformly (with replacement) from the library.
    seed : int
    fill : float
        Volume fraction of the bounding spheres in the placement region.
    density, restitution, friction : float
    safety : float
        ``dt = safety * t_c``.
    settle_falls : float
        Settling time in free-fall times from the top of the placement region.
    settle_states : int
        States recorded during the second half of the settling.
    compress_strain : float
        Vertical strain imposed by a descending lid after settling (0: no compression).
    compress_states : int
        States recorded during the compression.
    """

    n_grains: int = 200
    seed: int = 0
    fill: float = 0.30
    density: float = 2650.0
    restitution: float = 0.3
    friction: float = 0.5
    safety: float = 0.04
    settle_falls: float = 1.6
    settle_states: int = 10
    compress_strain: float = 0.02
    compress_states: int = 5


def _record(packed, sim, source, group, prov):
    st = sim.state
    n = st.n
    sel = sim.pair_j < n
    i, j = sim.pair_i[sel], sim.pair_j[sel]
    rot = st.rotation_matrices()
    return _label(
        packed,
        st.shape_id[i],
        st.position[i].copy(),
        rot[i],
        st.shape_id[j],
        st.position[j].copy(),
        rot[j],
        source,
        np.full(len(i), group),
        prov,
    )


def deposit_scene(packed, config: DepositConfig) -> Scene:
    """Grains placed at random without overlap in a box, under gravity (linear law, kn so that an
    impact from the top overlaps by at most 10 % of the median diameter and the bed's weight
    compresses a contact by at most 0.1 % of it)."""
    rng = np.random.default_rng(config.seed)
    ids = rng.integers(0, packed.n_shapes, config.n_grains)
    r = packed.bounding_radius
    solid = float(packed.volume[ids].sum())
    width = max((2.0 * solid / 0.55) ** (1.0 / 3.0), 4.0 * float(r.max()))
    spheres = float((4.0 / 3.0 * math.pi * r[ids] ** 3).sum())
    fill = config.fill
    while True:  # random sequential placement may jam: lower the fill as the pipeline does
        height = max(spheres / fill / width**2, 2.2 * float(r.max()))
        try:
            parts = place_random(
                r, config.n_grains, [0, 0, 0], [width, width, height], shapes=ids, seed=config.seed, material="grain"
            )
            break
        except lsdem.SceneError:
            if fill <= 0.1:
                raise
            fill -= 0.05
    d50 = float(np.median((6.0 * packed.volume[ids] / math.pi) ** (1.0 / 3.0)))
    m50 = config.density * math.pi * d50**3 / 6.0
    layers = solid / 0.55 / width**2 / d50
    v = math.sqrt(2 * 9.81 * height)
    kn = max(m50 * 9.81 * max(layers, 1.0) / (0.001 * d50), m50 * v**2 / (0.1 * d50) ** 2)
    mat = Material("grain", density=config.density, kn=kn, restitution=config.restitution, friction=config.friction)
    box = Wall("box", "grain", lower=(0.0, 0.0, 0.0), upper=(width, width, 1.5 * height), name="box")
    return Scene(parts, (mat,), walls=(box,), gravity=(0.0, 0.0, -9.81), time_step=TimeStep(safety=config.safety))


def harvest_deposit(
    packed, config: DepositConfig = DepositConfig(), progress: bool = False, return_simulation: bool = False
):
    """Every particle pair of the neighbour list at several states of a settling (and then
    compressed) deposit, labelled by the oracle.

    Returns
    -------
    PairSet
        ``source`` SETTLING or COMPRESSED, ``group`` the index of the recorded state.
    Simulation
        With ``return_simulation``: the simulation in its last recorded state.
    """
    from rich.progress import Progress

    scene = deposit_scene(packed, config)
    sim = lsdem.Simulation(scene, packed)
    height = float(scene.walls[0].upper[2]) / 1.5
    t_fall = math.sqrt(2.0 * height / 9.81)
    n_settle = int(config.settle_falls * t_fall / sim.dt)
    first = n_settle // 2
    every = max((n_settle - first) // max(config.settle_states, 1), 1)
    prov = _base_provenance(packed, "deposit", config=config.__dict__, dt=sim.dt, settle_steps=n_settle)
    sets = []
    group = 0
    n_compress = 0
    with Progress(disable=not progress, transient=True) as bar:
        task = bar.add_task(
            f"deposit of {config.n_grains} grains (seed {config.seed})",
            total=n_settle + (n_settle // 4 if config.compress_strain > 0 else 0),
        )
        sim.step(first)
        bar.advance(task, first)
        for _ in range(config.settle_states):
            sim.step(every)
            bar.advance(task, every)
            sets.append(_record(packed, sim, SETTLING, group, prov))
            group += 1
        if config.compress_strain > 0 and config.compress_states > 0:
            st = sim.state
            top = float((st.position[:, 2] + packed.bounding_radius[st.shape_id]).max())
            n_compress = n_settle // 4
            speed = config.compress_strain * top / (n_compress * sim.dt)
            lid = Wall(
                "plane",
                "grain",
                point=(0.0, 0.0, top),
                normal=(0.0, 0.0, -1.0),
                velocity=(0.0, 0.0, -speed),
                name="lid",
            )
            parts = Particles.at(
                st.shape_id,
                st.position,
                orientation=st.quaternion,
                velocity=st.velocity,
                angular_velocity=sim.angular_velocity(),
                material="grain",
            )
            comp = Scene(
                parts, scene.materials, walls=(*scene.walls, lid), gravity=scene.gravity, time_step=TimeStep(dt=sim.dt)
            )
            sim = lsdem.Simulation(comp, packed)
            every = max(n_compress // config.compress_states, 1)
            for _ in range(config.compress_states):
                sim.step(every)
                bar.advance(task, every)
                sets.append(_record(packed, sim, COMPRESSED, group, prov))
                group += 1
    prov["compress_steps"] = n_compress
    out = concat(sets)
    out = PairSet(**{f.name: getattr(out, f.name) for f in fields(PairSet) if f.name != "provenance"}, provenance=prov)
    return (out, sim) if return_simulation else out
