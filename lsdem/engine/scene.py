"""Scenes: particles, materials, walls, gravity, time step and outputs of a simulation.

A :class:`Scene` is plain data, built in Python or read from TOML (:meth:`Scene.from_toml`).
Checks that need no particle library happen here; those that do (shape ids, initial overlaps)
happen when a :class:`lsdem.Simulation` is built. Every error is a :class:`SceneError` naming
the field at fault.

TOML layout (SI units)::

    duration = 0.5
    gravity = [0.0, 0.0, -9.81]

    [time_step]            # safety factor on t_c of eq. 6, or a fixed dt
    safety = 0.02

    [[materials]]
    name = "sand"
    density = 2650.0
    kn = 1e5               # N/m (linear), N/m^1.5 (hertz), N/m^3 (volumetric)
    kt_ratio = 0.5
    restitution = 0.8      # or damping_ratio = 0.07
    friction = 0.5
    damping = "eq1"        # eq1 | eq3 | eq5
    normal_law = "linear"  # linear | volumetric | hertz | any registered law

    [[material_pairs]]     # optional overrides of the mixing rules
    materials = ["sand", "steel"]
    friction = 0.3

    [[walls]]
    type = "box"           # or "plane" with point = [...] and normal = [...]
    lower = [0, 0, 0]
    upper = [1, 1, 1]
    material = "sand"

    [[particles]]
    shape = 0
    position = [0.5, 0.5, 0.5]
    orientation = [1, 0, 0, 0]   # optional, quaternion (w, x, y, z)
    velocity = [0, 0, 0]         # optional
    angular_velocity = [0, 0, 0] # optional
    material = "sand"

    [[random_particles]]   # non-overlapping random placement (needs the library)
    count = 50
    shapes = [0, 1]
    lower = [0, 0, 0]
    upper = [1, 1, 1]
    material = "sand"
    seed = 1

    [cell]                 # optional periodic cell (lsdem.engine.cell)
    size = [0.01, 0.01, 0.01]    # or matrix = [[...], [...], [...]], columns the cell vectors
    periodic = [true, true, true]
    velocity_gradient = [[0, 0, 0], [0, 0, 0], [0, 0, -0.1]]   # prescribed L (1/s)
    [cell.stress]          # stress-controlled components (Pa, compression positive)
    xx = 1e5
    yy = 1e5
    [cell.servo]           # lsdem.engine.servo
    response = 4.0
    max_inertial_number = 1e-3

    [output]
    path = "trajectory.h5"
    interval = 0.01
    fields = ["position", "quaternion", "velocity", "angular_velocity"]
"""

from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from ..errors import SceneError
from ..values import number
from . import laws
from .cell import Cell, Servo
from .laws import DAMPING_TREATMENTS, damping_ratio_from_restitution
from .state import normalize_quaternions, random_quaternions
from .walls import Wall

#: Fields that an output can record.
#: ``contacts`` records the pairs in contact and their forces per frame (ragged, see lsdem.engine.output).
OUTPUT_FIELDS = ("position", "quaternion", "velocity", "angular_velocity", "force", "torque", "contacts")


@dataclass(frozen=True)
class Material:
    """Contact and bulk properties of one material.

    Parameters
    ----------
    name : str
    density : float
        kg/m^3.
    kn : float
        Normal stiffness: N/m for "linear", N/m^1.5 for "hertz", N/m^3 (per unit overlap volume)
        for "volumetric".
    kt_ratio : float
        Tangential over normal stiffness.
    restitution : float, optional
        Normal restitution; converted to a damping ratio with the treatment's relation for the
        linear law (eqs. 2, 4, or the exact eq. 5 relation). For non-linear laws the conversion
        is approximate: give ``damping_ratio`` to set alpha directly.
    damping_ratio : float, optional
        alpha of eqs. 1, 3, 5 (give this or ``restitution``, not both; default 0).
    friction : float
        Coulomb coefficient (0: frictionless, no tangential history is allocated).
    rolling_friction : float
        Rolling-resistance coefficient (dimensionless, times the lever arm and normal force).
    damping : {"eq1", "eq3", "eq5"}
        Normal damping positivity treatment.
    normal_law : str
        A registered normal law (:mod:`lsdem.engine.laws.normal`): "linear", "hertz",
        "volumetric" are shipped.
    tangential : {"elastic", "viscous"}
        Regularisation of Coulomb friction (reference report, section 2.2).
    tangential_viscosity : float
        eta of the viscous regularisation (N s/m).
    tangential_damping_ratio : float
        Dashpot in parallel with the tangential spring, ``2 alpha_t sqrt(kt m*)``.
    """

    name: str
    density: float = 2650.0
    kn: float = 1e6
    kt_ratio: float = 0.5
    restitution: float | None = None
    damping_ratio: float | None = None
    friction: float = 0.0
    rolling_friction: float = 0.0
    damping: str = "eq1"
    normal_law: str = "linear"
    tangential: str = "elastic"
    tangential_viscosity: float = 0.0
    tangential_damping_ratio: float = 0.0

    def validate(self, where: str = "material") -> Material:
        for name in ("density", "kn"):
            number(getattr(self, name), f"{where}.{name}", positive=True, error=SceneError)
        for name in ("kt_ratio", "friction", "rolling_friction", "tangential_viscosity", "tangential_damping_ratio"):
            number(getattr(self, name), f"{where}.{name}", minimum=0.0, error=SceneError)
        for name in ("damping_ratio", "restitution"):
            if getattr(self, name) is not None:
                number(getattr(self, name), f"{where}.{name}", minimum=0.0, error=SceneError)
        if self.damping not in DAMPING_TREATMENTS:
            raise SceneError(f"{where}.damping must be one of {sorted(DAMPING_TREATMENTS)}; got {self.damping!r}")
        laws.normal_law(self.normal_law, f"{where}.normal_law")
        if self.tangential not in ("elastic", "viscous"):
            raise SceneError(f"{where}.tangential must be 'elastic' or 'viscous'; got {self.tangential!r}")
        if self.restitution is not None and self.damping_ratio is not None:
            raise SceneError(f"{where}: give restitution or damping_ratio, not both")
        if self.damping_ratio is not None and not (math.isfinite(self.damping_ratio) and self.damping_ratio >= 0):
            raise SceneError(f"{where}.damping_ratio must be >= 0; got {self.damping_ratio!r}")
        if self.restitution is not None:
            try:
                damping_ratio_from_restitution(self.restitution, self.damping)
            except SceneError as exc:
                raise SceneError(f"{where}.restitution: {exc}") from None
        return self

    @property
    def alpha(self) -> float:
        """Damping ratio of eqs. 1, 3, 5."""
        if self.damping_ratio is not None:
            return float(self.damping_ratio)
        if self.restitution is not None:
            return damping_ratio_from_restitution(self.restitution, self.damping)
        return 0.0


@dataclass(frozen=True)
class MaterialPair:
    """Override of the mixing rules for one pair of materials (any subset of the fields)."""

    materials: tuple
    kn: float | None = None
    kt_ratio: float | None = None
    restitution: float | None = None
    damping_ratio: float | None = None
    friction: float | None = None
    rolling_friction: float | None = None
    damping: str | None = None
    normal_law: str | None = None
    tangential_viscosity: float | None = None
    tangential_damping_ratio: float | None = None


@dataclass(frozen=True, eq=False)
class Particles:
    """Initial particles.

    Attributes
    ----------
    shape_id : ndarray, shape (N,), int64
    position : ndarray, shape (N, 3)
    orientation : ndarray, shape (N, 4)
        Unit quaternions (w, x, y, z).
    velocity, angular_velocity : ndarray, shape (N, 3)
        World frame (m/s, rad/s).
    material : tuple of str, length N
    """

    shape_id: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    velocity: np.ndarray
    angular_velocity: np.ndarray
    material: tuple

    def __post_init__(self):
        n = len(np.atleast_1d(self.shape_id))
        sid = np.asarray(self.shape_id)
        if sid.shape != (n,) or not np.issubdtype(sid.dtype, np.integer):
            raise SceneError(f"particles.shape_id must be N integers; got {self.shape_id!r}")
        object.__setattr__(self, "shape_id", sid.astype(np.int64))
        for name, width in (("position", 3), ("orientation", 4), ("velocity", 3), ("angular_velocity", 3)):
            a = np.array(getattr(self, name), dtype=np.float64).reshape(-1, width) if n else np.zeros((0, width))
            if a.shape != (n, width):
                raise SceneError(f"particles.{name} must have shape ({n}, {width}); got {a.shape}")
            if not np.all(np.isfinite(a)):
                bad = np.unique(np.nonzero(~np.isfinite(a))[0])[:10].tolist()
                raise SceneError(f"particles.{name} is not finite for particles {bad}")
            object.__setattr__(self, name, a)
        object.__setattr__(self, "orientation", normalize_quaternions(self.orientation) if n else self.orientation)
        mats = (self.material,) * n if isinstance(self.material, str) else tuple(self.material)
        if len(mats) != n:
            raise SceneError(f"particles.material must name one material per particle ({n}); got {len(mats)}")
        object.__setattr__(self, "material", mats)

    @property
    def n(self) -> int:
        return int(len(self.shape_id))

    @classmethod
    def at(
        cls, shape_id, position, orientation=None, velocity=None, angular_velocity=None, material="default"
    ) -> Particles:
        """Particles at given poses (orientation default identity, velocities default zero)."""
        position = np.asarray(position, dtype=np.float64).reshape(-1, 3)
        n = len(position)
        shape_id = np.broadcast_to(np.asarray(shape_id, dtype=np.int64), (n,)).copy()
        orientation = np.tile([1.0, 0, 0, 0], (n, 1)) if orientation is None else orientation
        velocity = np.zeros((n, 3)) if velocity is None else velocity
        angular_velocity = np.zeros((n, 3)) if angular_velocity is None else angular_velocity
        return cls(
            shape_id,
            position,
            np.broadcast_to(orientation, (n, 4)),
            np.broadcast_to(velocity, (n, 3)),
            np.broadcast_to(angular_velocity, (n, 3)),
            material,
        )

    def concat(self, other: Particles) -> Particles:
        return Particles(
            np.concatenate([self.shape_id, other.shape_id]),
            np.concatenate([self.position, other.position]),
            np.concatenate([self.orientation, other.orientation]),
            np.concatenate([self.velocity, other.velocity]),
            np.concatenate([self.angular_velocity, other.angular_velocity]),
            self.material + other.material,
        )


def place_random(
    bounding_radius,
    count: int,
    lower,
    upper,
    shapes=None,
    seed: int = 0,
    material: str = "default",
    existing: Particles | None = None,
    max_attempts: int = 200,
    cell: Cell | None = None,
    shape_ids=None,
) -> Particles:
    """Random non-overlapping placement of library shapes in a box, or in a periodic cell.

    Bounding spheres never overlap (each other, those of ``existing`` particles, or the box
    faces), so the grains cannot overlap whatever their orientation, which is uniformly random.
    In a periodic ``cell`` (``lower`` and ``upper`` are then ignored) the centres are uniform in
    the cell and the spheres do not overlap any image of each other.

    Parameters
    ----------
    bounding_radius : array_like, shape (n_shapes,)
        ``PackedLibrary.bounding_radius``.
    count : int
    lower, upper : sequence of 3 floats
        Box the bounding spheres must fit in.
    shapes : sequence of int, optional
        Shape ids to draw from, uniformly (default all).
    seed : int
    existing : Particles, optional
        Particles already placed, to avoid.
    cell : Cell, optional
        Place in this periodic cell instead of the box.
    shape_ids : array_like, shape (count,), optional
        The shape of every grain, instead of drawing them from ``shapes``.

    Raises
    ------
    SceneError
        If a grain finds no free spot after ``max_attempts`` tries (box too full).
    """
    radius = np.asarray(bounding_radius, dtype=np.float64)
    shapes = np.arange(len(radius)) if shapes is None else np.asarray(shapes, dtype=np.int64)
    if np.any(shapes < 0) or np.any(shapes >= len(radius)):
        raise SceneError(f"random placement: shape ids {shapes.tolist()} out of range [0, {len(radius)})")
    lower, upper = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    images = np.zeros((1, 3))
    if cell is not None:
        from .cell import image_vectors

        images = np.vstack([np.zeros((1, 3)), image_vectors(cell.periodic) @ cell.matrix.T])
    rng = np.random.default_rng(seed)
    ids = rng.choice(shapes, size=int(count)) if shape_ids is None else np.asarray(shape_ids, dtype=np.int64)
    if len(ids) != int(count) or np.any(ids < 0) or np.any(ids >= len(radius)):
        raise SceneError(f"random placement: shape_ids must be {count} ids in [0, {len(radius)})")
    order = np.argsort(-radius[ids], kind="stable")  # large grains first
    placed_x = [] if existing is None else list(existing.position)
    placed_r = [] if existing is None else list(radius[existing.shape_id])
    pos = np.empty((count, 3))
    n_existing = len(placed_x)
    for k in order:
        r = radius[ids[k]]
        lo, hi = lower + r, upper - r
        if cell is None and np.any(hi < lo):
            raise SceneError(f"random placement: a grain of bounding radius {r:.3g} does not fit in the box")
        px, pr = np.asarray(placed_x).reshape(-1, 3), np.asarray(placed_r)
        for _ in range(max_attempts):
            if cell is None:
                x = lo + rng.random(3) * (hi - lo)
            else:
                x = np.asarray(cell.origin) + cell.matrix @ rng.random(3)
            if not len(pr):
                break
            d2 = (((px[None, :, :] + images[:, None, :]) - x) ** 2).sum(axis=2).min(axis=0)
            if np.all(d2 >= (pr + r) ** 2):
                break
        else:
            beside = f" ({n_existing} placed before, in existing)" if n_existing else ""
            raise SceneError(
                f"random placement: no free spot for grain {len(placed_x) - n_existing + 1} of "
                f"{count}{beside} after {max_attempts} attempts; enlarge the box or place fewer "
                "grains"
            )
        pos[k] = x
        placed_x.append(x)
        placed_r.append(r)
    return Particles(ids, pos, random_quaternions(count, rng), np.zeros((count, 3)), np.zeros((count, 3)), material)


@dataclass(frozen=True)
class TimeStep:
    """Time-step policy.

    Parameters
    ----------
    safety : float
        ``dt = safety * t_c`` with ``t_c`` the collision time (eq. 6) of the stiffest, lightest pair.
    dt : float, optional
        Fixed step instead (checked against ``t_c``).
    reference_overlap : float
        Largest overlap the time-step estimate of the non-linear laws considers, as a fraction
        of the smallest bounding radius. The estimate uses the stiffness at the peak overlap of
        an impact at the scene's reference speed or under the weight of the packing, whichever
        is larger, up to this cap (:func:`lsdem.engine.timestep.collision_time_scale`).
    """

    safety: float = 0.02
    dt: float | None = None
    reference_overlap: float = 0.02


@dataclass(frozen=True)
class Output:
    """What to record and where.

    Parameters
    ----------
    path : str, optional
        HDF5 trajectory file (none: nothing is written).
    interval : float, optional
        Time between frames (default: every 1/100 of the duration).
    fields : tuple of str
        Any of :data:`OUTPUT_FIELDS`.
    checkpoint_path : str, optional
        Checkpoint written at the end of every ``run`` and every ``checkpoint_interval``.
    checkpoint_interval : float, optional
    """

    path: str | None = None
    interval: float | None = None
    fields: tuple = ("position", "quaternion", "velocity", "angular_velocity")
    checkpoint_path: str | None = None
    checkpoint_interval: float | None = None


@dataclass(frozen=True)
class EngineOptions:
    """Numerical options of the contact detection.

    Parameters
    ----------
    skin : float, optional
        Neighbour-list skin (m); default 0.1 times the median bounding radius.
    link : float
        Penetrating nodes closer than ``link`` node spacings belong to the same contact patch.
    max_contacts : int, optional
        History slots per pair (default 8 for patch friction, 64 for per-node friction).
    overlap_tolerance : float
        Largest initial penetration accepted, as a fraction of the smaller bounding radius.
    rolling_regularization : float
        Rolling speed (rad/s) below which rolling resistance is viscous.
    coherence : bool
        Skip the exact check of pairs proven apart since their last check (their gap then
        exceeded the motion since; :mod:`lsdem.engine.coherence`). The forces are the same either way.
    coherence_margin : float
        Width by which the narrow phase's rejections are widened, as a fraction of the median
        bounding radius, so that it measures each pair's gap up to that width: the motion a
        separated pair may make before it is checked again. 0 by default: a pair checked again
        costs little, since its node clusters keep their own bounds, and a wider margin makes
        the loop look at the clusters within it (0.01 was 20 % slower on the settled beds of
        benchmarks/bench_engine.py).
    surrogate : str, optional
        A trained contact surrogate (``.npz``, see docs/surrogate.md) used as a gate between the
        broad phase and the exact narrow phase (:mod:`lsdem.learned.gate`); relative to the scene file.
        A surrogate that does not match the library is reported and the run checks every pair.
    surrogate_audit : float
        Fraction of the pairs the surrogate skips that are checked exactly every step, in (0, 1];
        1 is a shadow run: exact, counting every contact the surrogate would have missed.
    surrogate_miss_budget : float
        Largest fraction of audited skipped pairs found in contact before the surrogate is
        switched off for the run.
    contact_refinement : int
        Projected-gradient steps that move a contact from its deepest node to the deepest point
        of the smooth surface (:mod:`lsdem.engine.refine`), so its depth and point do not jump as
        grains roll over their nodes, and the grid sets no floor on the force; nodes within their
        candidate band (twice the sag of the surface they stand for) start a search. A per-node
        law (volumetric) then takes its force from a quadratic model of the overlap around that
        point (a large, conforming patch keeps its nodes) and its friction per patch. 0
        (default): the deepest node's depth, as sampled (the node sampling then acts as surface
        roughness). The refined depth, point and normal are read from the cubic interpolant of
        the grid (:mod:`lsdem.shapes.cubic`). 4 meets every closed-form check
        (docs/resolution.md); the search of a fast, spinning impact of an angular grain converges
        only with about 12, which its energy ledger shows, and so do many-body collisions (the
        sample deposit's collapse without damping: 3.8 % at 4, 0.7 % at 12, 24 % sampled;
        BENCHMARKS.md). It costs about 2.5 x
        per step in a settled bed (3.6 x with the volumetric law, whose energy balance then is no
        longer that of a potential: 2.8 % instead of 0.01 % in the sample deposit, 42 % instead
        of 0.05 % in its collapse without damping; the pre-flight check warns of it,
        :mod:`lsdem.engine.preflight`).
    """

    skin: float | None = None
    link: float = 2.5
    max_contacts: int | None = None
    overlap_tolerance: float = 0.02
    rolling_regularization: float = 1e-3
    coherence: bool = True
    coherence_margin: float = 0.0
    surrogate: str | None = None
    surrogate_audit: float = 0.05
    surrogate_miss_budget: float = 1e-3
    contact_refinement: int = 0


@dataclass(frozen=True, eq=False)
class Scene:
    """Everything a simulation needs besides the particle library.

    Parameters
    ----------
    particles : Particles
    materials : sequence of Material
    walls : sequence of Wall
    material_pairs : sequence of MaterialPair
    gravity : sequence of 3 floats (m/s^2)
    time_step : TimeStep
    duration : float (s)
    output : Output
    options : EngineOptions
    cell : Cell, optional
        A periodic cell (:mod:`lsdem.engine.cell`); None: open space (walls only).
    """

    particles: Particles
    materials: tuple = (Material("default"),)
    walls: tuple = ()
    material_pairs: tuple = ()
    gravity: tuple = (0.0, 0.0, 0.0)
    time_step: TimeStep = field(default_factory=TimeStep)
    duration: float = 0.0
    output: Output = field(default_factory=Output)
    options: EngineOptions = field(default_factory=EngineOptions)
    cell: Cell | None = None

    def __post_init__(self):
        object.__setattr__(self, "materials", tuple(self.materials))
        object.__setattr__(self, "walls", tuple(self.walls))
        object.__setattr__(self, "material_pairs", tuple(self.material_pairs))
        self.validate()

    # ------------------------------------------------------------------ validation
    @property
    def material_index(self) -> dict:
        return {m.name: k for k, m in enumerate(self.materials)}

    def validate(self) -> None:
        """Checks that need no library; raises SceneError naming the field."""
        if not self.materials:
            raise SceneError("scene.materials is empty")
        names = [m.name for m in self.materials]
        if len(set(names)) != len(names):
            raise SceneError(f"scene.materials: duplicate names in {names}")
        for k, m in enumerate(self.materials):
            if not isinstance(m, Material):
                raise SceneError(f"materials[{k}] must be a Material; got {type(m).__name__}")
            m.validate(f"materials[{k}] ({m.name})")
        idx = self.material_index
        for k, name in enumerate(self.particles.material):
            if name not in idx:
                raise SceneError(f"particles[{k}].material {name!r} is not a scene material (known: {names})")
        for k, w in enumerate(self.walls):
            w.planes(f"walls[{k}]")
            w.validate_loading(f"walls[{k}]")
            if w.material not in idx:
                raise SceneError(f"walls[{k}].material {w.material!r} is not a scene material (known: {names})")
        loaded = [k for k, w in enumerate(self.walls) if w.loaded]
        if len(loaded) > 1:
            raise SceneError(f"walls{loaded}: a scene has at most one loaded box (strain_rate or stress)")
        if loaded and self.cell is not None:
            raise SceneError(f"walls[{loaded[0]}]: a loaded box and a periodic cell do not combine; load one of them")
        g = np.asarray(self.gravity, dtype=np.float64)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise SceneError(f"scene.gravity must be 3 finite numbers; got {self.gravity!r}")
        if not (math.isfinite(self.duration) and self.duration >= 0):
            raise SceneError(f"scene.duration must be >= 0; got {self.duration!r}")
        ts = self.time_step
        if ts.dt is not None and not (math.isfinite(ts.dt) and ts.dt > 0):
            raise SceneError(f"time_step.dt must be positive; got {ts.dt!r}")
        if not (0 < ts.safety <= 1):
            raise SceneError(f"time_step.safety must lie in (0, 1]; got {ts.safety!r}")
        if np.any(self.particles.shape_id < 0):
            bad = np.nonzero(self.particles.shape_id < 0)[0][:10].tolist()
            raise SceneError(f"particles{bad}.shape is negative")
        for f in self.output.fields:
            if f not in OUTPUT_FIELDS:
                raise SceneError(f"output.fields: unknown field {f!r} (known: {list(OUTPUT_FIELDS)})")
        if self.output.interval is not None and not self.output.interval > 0:
            raise SceneError(f"output.interval must be positive; got {self.output.interval!r}")
        op = self.options
        if not (isinstance(op.contact_refinement, int) and 0 <= op.contact_refinement <= 50):
            raise SceneError(f"options.contact_refinement must be an integer in [0, 50]; got {op.contact_refinement!r}")
        if not (math.isfinite(op.coherence_margin) and op.coherence_margin >= 0):
            raise SceneError(f"options.coherence_margin must be >= 0; got {op.coherence_margin!r}")
        if not (0 < op.surrogate_audit <= 1):
            raise SceneError(f"options.surrogate_audit must lie in (0, 1]; got {op.surrogate_audit!r}")
        if not (0 <= op.surrogate_miss_budget < 1):
            raise SceneError(f"options.surrogate_miss_budget must lie in [0, 1); got {op.surrogate_miss_budget!r}")
        for k, pair in enumerate(self.material_pairs):
            if len(pair.materials) != 2 or any(m not in idx for m in pair.materials):
                raise SceneError(f"material_pairs[{k}].materials must name two scene materials; got {pair.materials!r}")
        if self.cell is not None:
            if not isinstance(self.cell, Cell):
                raise SceneError(f"scene.cell must be a Cell; got {type(self.cell).__name__}")
            if op.surrogate is not None:
                raise SceneError("options.surrogate: the contact surrogate does not support a periodic cell yet")
        self.pair_table  # noqa: B018 (built once here: mixing rules may fail for mixed laws)

    # ------------------------------------------------------------------ laws per pair
    @functools.cached_property
    def pair_table(self):
        """The material-pair table (:class:`lsdem.engine.pair_table.PairTable`), built once."""
        from .pair_table import PairTable

        return PairTable.from_scene(self)

    # ------------------------------------------------------------------ TOML
    @classmethod
    def from_toml(cls, path, bounding_radius=None) -> Scene:
        """Read a scene file.

        Parameters
        ----------
        path : str or Path
        bounding_radius : array_like, optional
            ``PackedLibrary.bounding_radius``; needed only by ``[[random_particles]]``.
        """
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except (OSError, UnicodeDecodeError) as exc:
            raise SceneError(f"{path}: cannot read scene file: {exc}") from None
        except tomllib.TOMLDecodeError as exc:
            raise SceneError(f"{path}: invalid TOML: {exc}") from None
        sur = data.get("options", {}).get("surrogate") if isinstance(data.get("options"), dict) else None
        if isinstance(sur, str) and not Path(sur).is_absolute():
            data["options"]["surrogate"] = str(path.parent / sur)
        try:
            return cls.from_dict(data, bounding_radius)
        except SceneError as exc:
            raise SceneError(f"{path}: {exc}") from None

    @classmethod
    def from_dict(cls, data: dict, bounding_radius=None) -> Scene:
        """Build a scene from the parsed TOML structure (see the module docstring)."""
        top = {
            "duration",
            "gravity",
            "time_step",
            "materials",
            "material_pairs",
            "walls",
            "particles",
            "random_particles",
            "output",
            "options",
            "cell",
        }
        _no_unknown(data, top, "scene")
        entries = data.get("materials", [{"name": "default"}])
        for k, d in enumerate(entries):
            if not isinstance(d, dict) or "name" not in d:
                raise SceneError(f"materials[{k}].name is required")
        materials = tuple(Material(**_fields(d, Material, f"materials[{k}]")) for k, d in enumerate(entries))
        pairs = []
        for k, d in enumerate(data.get("material_pairs", [])):
            d = dict(d)
            pairs.append(
                MaterialPair(
                    materials=tuple(d.pop("materials", ())),
                    **_fields(d, MaterialPair, f"material_pairs[{k}]", skip={"materials"}),
                )
            )
        walls = []
        for k, d in enumerate(data.get("walls", [])):
            d = dict(d)
            kind = d.pop("type", None)
            if kind not in ("plane", "box"):
                raise SceneError(f"walls[{k}].type must be 'plane' or 'box'; got {kind!r}")
            allowed = {"material", "velocity", "name"} | (
                {"point", "normal"} if kind == "plane" else {"lower", "upper", "strain_rate", "stress", "servo"}
            )
            _no_unknown(d, allowed, f"walls[{k}]")
            if "material" not in d:
                raise SceneError(f"walls[{k}].material is required")
            if "servo" in d:
                d["servo"] = Servo(**_fields(dict(d["servo"]), Servo, f"walls[{k}].servo"))
            walls.append(Wall(kind=kind, **{key: tuple(v) if isinstance(v, list) else v for key, v in d.items()}))
        default_mat = materials[0].name
        particles = Particles.at(np.zeros(0, np.int64), np.zeros((0, 3)), material=())
        entries = data.get("particles", [])
        if entries:
            allowed = {"shape", "position", "orientation", "velocity", "angular_velocity", "material"}
            for k, d in enumerate(entries):
                _no_unknown(d, allowed, f"particles[{k}]")
                for req in ("shape", "position"):
                    if req not in d:
                        raise SceneError(f"particles[{k}].{req} is required")
                if not isinstance(d["shape"], int):
                    raise SceneError(f"particles[{k}].shape must be an integer; got {d['shape']!r}")
            particles = Particles(
                np.array([d["shape"] for d in entries], dtype=np.int64),
                _rows(entries, "position", 3, None),
                _rows(entries, "orientation", 4, [1.0, 0, 0, 0]),
                _rows(entries, "velocity", 3, [0.0, 0, 0]),
                _rows(entries, "angular_velocity", 3, [0.0, 0, 0]),
                tuple(d.get("material", default_mat) for d in entries),
            )
        for k, d in enumerate(data.get("random_particles", [])):
            _no_unknown(d, {"count", "shapes", "lower", "upper", "material", "seed"}, f"random_particles[{k}]")
            if bounding_radius is None:
                raise SceneError(
                    f"random_particles[{k}] needs the particle library (pass bounding_radius=packed.bounding_radius)"
                )
            for req in ("count", "lower", "upper"):
                if req not in d:
                    raise SceneError(f"random_particles[{k}].{req} is required")
            more = place_random(
                bounding_radius,
                int(d["count"]),
                d["lower"],
                d["upper"],
                d.get("shapes"),
                int(d.get("seed", k)),
                d.get("material", default_mat),
                existing=particles if particles.n else None,
            )
            particles = particles.concat(more) if particles.n else more
        kw = {}
        if "time_step" in data:
            kw["time_step"] = TimeStep(**_fields(data["time_step"], TimeStep, "time_step"))
        if "output" in data:
            d = _fields(data["output"], Output, "output")
            if "fields" in d:
                d["fields"] = tuple(d["fields"])
            kw["output"] = Output(**d)
        if "options" in data:
            kw["options"] = EngineOptions(**_fields(data["options"], EngineOptions, "options"))
        if "cell" in data:
            kw["cell"] = Cell.from_dict(data["cell"])
        return cls(
            particles=particles,
            materials=materials,
            walls=tuple(walls),
            material_pairs=tuple(pairs),
            gravity=tuple(data.get("gravity", (0.0, 0.0, 0.0))),
            duration=float(data.get("duration", 0.0)),
            **kw,
        )

    def with_particles(self, particles: Particles) -> Scene:
        """The same scene with other particles."""
        return replace(self, particles=particles)


def _no_unknown(d, allowed, where):
    if not isinstance(d, dict):
        raise SceneError(f"{where} must be a table; got {type(d).__name__}")
    unknown = sorted(set(d) - set(allowed))
    if unknown:
        raise SceneError(f"{where}: unknown keys {unknown} (allowed: {sorted(allowed)})")


def _fields(d, cls, where, skip=()):
    allowed = {f.name for f in fields(cls)} - set(skip)
    _no_unknown(d, allowed, where)
    return dict(d)


def _rows(entries, key, width, default):
    rows = []
    for k, d in enumerate(entries):
        v = d.get(key, default)
        a = np.asarray(v, dtype=np.float64) if v is not None else None
        if a is None or a.shape != (width,):
            raise SceneError(f"particles[{k}].{key} must be {width} numbers; got {v!r}")
        rows.append(a)
    return np.array(rows)
