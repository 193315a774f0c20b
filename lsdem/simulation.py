"""The simulation: a scene, a packed particle library, and the step assembled from what they use.

``Simulation(scene, packed)`` checks the scene against the library, builds the state, picks the
time step from the collision time of eq. 6, selects the contact-law functions the scene needs
(a frictionless scene gets no tangential law and no history arrays; a scene without walls no wall
planes; rolling resistance only where a material asks for it) and allocates every buffer once.
:meth:`Simulation.run` then advances it; see its docstring for the order of operations in a step.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numba as nb
import numpy as np

from . import contact as C
from .broadphase import NeighbourList, carried, pair_keys
from .coherence import Coherence
from .energy import EnergyLedger, EnergyReport, gravitational_energy, kinetic_energy, rotational_energy
from .errors import SceneError, SimulationError
from .integrate import drift, kick, kinematics
from .laws import TANGENTIAL_LAWS, collision_time
from .packed import PackedLibrary
from .scene import Scene
from .state import State, angular_velocity, body_angular_momentum
from .walls import wall_planes


#: Candidate pairs from which the contact loop runs multi-threaded by default.
PARALLEL_MIN_PAIRS = 256


@dataclass(frozen=True)
class RunResult:
    """Summary of one call of :meth:`Simulation.run`.

    Attributes
    ----------
    steps : int
        Steps taken in this call.
    time : float
        Simulation time at the end (s).
    dt : float
        Time step (s).
    energy : EnergyReport
        Ledger at the end, with the balance error.
    neighbour_builds : int
        Neighbour-list builds since the start of the simulation.
    max_depth : float
        Largest penetration depth at the end (m).
    surrogate : dict, optional
        Counters of the contact-surrogate gate (:meth:`lsdem.gate.SurrogateGate.report`) when
        the run used one.
    """

    steps: int
    time: float
    dt: float
    energy: EnergyReport
    neighbour_builds: int
    max_depth: float
    surrogate: dict | None = None


def contact_area_profile(packed: PackedLibrary, shape_id: int, heights: np.ndarray, n_directions: int = 256) -> np.ndarray:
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
    dirs = np.concatenate([np.eye(3), -np.eye(3),
                           np.column_stack([r * np.cos(golden * k), r * np.sin(golden * k), u])])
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


def collision_time_scale(scene: Scene, packed: PackedLibrary, state: State, params: np.ndarray) -> tuple[float, str]:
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
    law's elastic energy ``U``) and the static overlap under the weight of a column of grains
    ``m* |g| H / (2 r)`` (``F(delta) = W``), capped at ``time_step.reference_overlap`` times the
    smallest bounding radius. Since ``K`` grows with the overlap, the collision time at the peak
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
    laws = {int(params[a, b, C.P_LAW]) for a in lightest for b in list(lightest) + sorted(wall_mats)}
    profiles = {}
    if 2 in laws:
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
    for a, b, mstar, r, wall, v in candidates:
        kn, alpha, law = params[a, b, C.P_KN], params[a, b, C.P_ALPHA], int(params[a, b, C.P_LAW])
        cap = scene.time_step.reference_overlap * r
        load = mstar * gn * max(1.0, height / (2.0 * r))
        energy = 0.5 * mstar * v * v
        if law == 0:
            k = kn
        elif law == 1:
            delta = min(max((2.5 * energy / kn) ** 0.4, (load / kn) ** (2.0 / 3.0)), cap)
            k = 1.5 * kn * math.sqrt(max(delta, 1e-12 * r))
        else:
            grid = next(iter(profiles.values()))[0]
            area = np.zeros(len(grid))
            sa = shapes_of[a]
            sb = None if wall else shapes_of[b]
            for s in sa:
                g_s, p_s = profiles[int(s)]
                if wall:
                    area = np.maximum(area, p_s)
                else:  # each shape penetrated by half the overlap, both surfaces at s = 1/2
                    area = np.maximum(area, 0.5 * np.interp(0.5 * grid, g_s, p_s))
            if not wall:
                half = np.zeros(len(grid))
                for s in sb:
                    g_s, p_s = profiles[int(s)]
                    half = np.maximum(half, 0.5 * np.interp(0.5 * grid, g_s, p_s))
                area = area + half
            stiff = kn * area
            force = np.concatenate([[0.0], np.cumsum(0.5 * (stiff[1:] + stiff[:-1]) * np.diff(grid))])
            work = np.concatenate([[0.0], np.cumsum(0.5 * (force[1:] + force[:-1]) * np.diff(grid))])
            i_v = int(np.searchsorted(work, energy))
            i_g = int(np.searchsorted(force, load))
            k = float(stiff[min(max(i_v, i_g), len(grid) - 1)])
            if k <= 0.0:
                k = float(stiff[stiff > 0][0]) if np.any(stiff > 0) else kn * float(packed.node_areas.min())
        tc = collision_time(mstar, k, min(alpha, 0.99))
        if tc < best:
            best, where = tc, f"({names[a]}, {'wall' if wall else names[b]})"
    return best, where


class Simulation:
    """A running DEM simulation.

    Parameters
    ----------
    scene : Scene
    packed : PackedLibrary
        Shapes the scene's ``shape_id`` refer to (``ParticleLibrary.packed()``).
    quiet : bool
        No progress bar.
    parallel : bool, optional
        Run the contact loop on all Numba threads (True), on the calling thread (False), or
        (None) multi-threaded from :data:`PARALLEL_MIN_PAIRS` candidate pairs on. The result is
        the same either way.
    surrogate : lsdem.surrogate.Surrogate, optional
        A loaded contact surrogate to gate the narrow phase with (instead of the scene's
        ``options.surrogate`` file); see :mod:`lsdem.gate`.

    Attributes
    ----------
    state : State
        Current state (updated in place by :meth:`run`).
    dt : float
        Time step (s).
    t_c : float
        Collision time of eq. 6 used for ``dt``.
    time : float
    step_count : int
    profiler : callable or None
        Called with the name of every stage of a step as it ends ("integration", "neighbour-list
        test", "kinematics", "contact loop", ...), e.g. to time them; None (default) for none.
    findings : list of lsdem.preflight.Finding
        Pre-flight findings of the scene (emitted as warnings when built).
    expected_error : lsdem.accuracy.ExpectedError
        Resolution in use and its expected errors (printed when built unless quiet).
    """

    def __init__(self, scene: Scene, packed: PackedLibrary, quiet: bool = True, parallel: bool | None = None,
                 surrogate=None, _restore=None):
        if not isinstance(scene, Scene):
            raise SceneError(f"scene must be a Scene; got {type(scene).__name__}")
        if not isinstance(packed, PackedLibrary):
            raise SceneError(f"packed must be a PackedLibrary (ParticleLibrary.packed()); got {type(packed).__name__}")
        self.scene = scene
        self.packed = packed
        self.quiet = quiet
        self.parallel = parallel
        parts = scene.particles
        if parts.n == 0:
            raise SceneError("scene.particles is empty")
        bad = np.nonzero(parts.shape_id >= packed.n_shapes)[0]
        if len(bad):
            raise SceneError(f"particles{bad[:10].tolist()}.shape: id {int(parts.shape_id[bad[0]])} out of range "
                             f"[0, {packed.n_shapes}) of the library")
        midx = scene.material_index
        mat_id = np.array([midx[m] for m in parts.material], dtype=np.int64)
        density = np.array([scene.materials[k].density for k in mat_id])
        mass = density * packed.volume[parts.shape_id]
        inertia = density[:, None] * packed.inertia[parts.shape_id]
        self.state = State(position=parts.position.copy(), quaternion=parts.orientation.copy(),
                           velocity=parts.velocity.copy(),
                           angular_momentum=body_angular_momentum(parts.orientation, parts.angular_velocity, inertia),
                           shape_id=parts.shape_id.copy(), material_id=mat_id, mass=mass, inertia=inertia)
        self.walls = wall_planes(scene.walls, midx)
        self._check_inside_walls()
        self.params, used = scene.parameter_table()
        self.gravity = np.asarray(scene.gravity, dtype=np.float64)
        self._choose_laws(used)
        self.geometry = C.build_geometry(packed)
        self.radius = packed.bounding_radius[self.state.shape_id].astype(np.float64)
        opts = scene.options
        self.skin = float(opts.skin) if opts.skin is not None else 0.1 * float(np.median(self.radius))
        self.link = float(opts.link)
        self.w_reg = float(opts.rolling_regularization)
        self.neighbours = NeighbourList(self.radius, self.skin)
        self.coherence = (Coherence(self.state.position, self.state.quaternion, self.radius)
                          if opts.coherence else None)
        self.gate = self._make_gate(surrogate)
        self.margin = max(float(opts.coherence_margin) * float(np.median(self.radius)) if opts.coherence else 0.0,
                          self.gate.margin if self.gate is not None else 0.0)
        self._choose_dt()
        self._allocate()
        self.time = 0.0
        self.step_count = 0
        self.profiler = None
        self.ledger = EnergyLedger()
        # pre-flight warnings (the coarse step is _choose_dt's) and the expected error of the
        # resolution in use, from the accuracy-cost study (lsdem.preflight, lsdem.accuracy)
        from . import accuracy, preflight
        self.findings = preflight.warn(preflight.preflight(scene, packed, simulation=self), skip=("dt",))
        self.expected_error = accuracy.simulation_expected_error(self)
        if not quiet:
            accuracy.report(self.expected_error)
        # the run-time tunnelling warning is not repeated when the pre-flight gave one
        self._speed_warned = any(f.code.startswith("tunnelling") for f in self.findings)
        if _restore is not None:
            _restore(self)
            if self.coherence is not None:
                self.coherence = Coherence(self.state.position, self.state.quaternion, self.radius)
                self.coherence.reset(len(self.pair_i))
            if self.gate is not None:
                self.gate.reset(len(self.pair_i))
        else:
            self._rebuild(initial=True)
            self._forces(spring_dt=0.0)
            self.ledger.start(self._rates(), self._stored_total(), self._stored_scale())
            self._check_initial_overlaps()

    # ------------------------------------------------------------------ set-up
    def _check_inside_walls(self):
        w = self.walls
        if w.n == 0:
            return
        s = self.state.position @ w.normal.T - w.offset0[None, :]
        bad = np.argwhere(s < 0)
        if len(bad):
            p, k = bad[0]
            raise SceneError(f"particles[{int(p)}] at {self.state.position[p].tolist()} is outside "
                             f"walls[{int(w.owner[k])}] ({len(np.unique(bad[:, 0]))} particles outside a wall)")

    def _choose_laws(self, used):
        """Which optional parts of the contact loop this scene needs."""
        self.friction = bool(used["friction"])
        tang = sorted(used["tangential"]) if self.friction else []
        self.tangential_code = TANGENTIAL_LAWS[tang[0]] if tang else TANGENTIAL_LAWS["none"]
        self.rolling = bool(used["rolling"])
        self.per_node_friction = self.friction and "volumetric" in used["normal"]
        self.uses = {"friction": self.friction, "rolling": self.rolling, "walls": self.walls.n > 0,
                     "gravity": bool(np.any(self.gravity != 0)), "normal": sorted(used["normal"]),
                     "damping": sorted(used["damping"]), "tangential": tang}

    def _make_gate(self, surrogate):
        """The contact-surrogate gate, or None; a surrogate that does not fit falls back to exact."""
        opts = self.scene.options
        if surrogate is None and opts.surrogate is None:
            return None
        from .gate import SurrogateGate
        from .surrogate import SurrogateError, library_fingerprint, load_surrogate
        try:
            if surrogate is None:
                surrogate = load_surrogate(opts.surrogate, self.packed)
            elif surrogate.library_fingerprint != library_fingerprint(self.packed):
                raise SurrogateError("the surrogate was trained on another library (fingerprint "
                                     f"{surrogate.library_fingerprint[:12]} != {library_fingerprint(self.packed)[:12]})")
        except SurrogateError as exc:
            warnings.warn(f"{exc}; the run checks every pair exactly", RuntimeWarning, stacklevel=3)
            return None
        return SurrogateGate(surrogate, self.radius, audit=opts.surrogate_audit,
                             miss_budget=opts.surrogate_miss_budget)

    def _choose_dt(self):
        tc, where = collision_time_scale(self.scene, self.packed, self.state, self.params)
        self.t_c = tc
        ts = self.scene.time_step
        self.dt = float(ts.dt) if ts.dt is not None else float(ts.safety * tc)
        if not math.isfinite(self.dt):
            raise SceneError("time_step: no finite collision time (no stiffness?); give time_step.dt")
        if self.dt > 0.5 * tc:
            raise SceneError(f"time_step.dt = {self.dt:.3g} s exceeds half the collision time t_c = {tc:.3g} s of "
                             f"material pair {where} (eq. 6): the integration is unstable; use dt <= t_c/20")
        if self.dt > 0.1 * tc:
            warnings.warn(f"time step {self.dt:.3g} s is coarse for the collision time {tc:.3g} s of {where} "
                          f"(t_c/dt = {tc / self.dt:.1f}); restitution errors exceed a few percent below t_c/50",
                          RuntimeWarning, stacklevel=3)

    def _allocate(self):
        n = self.state.n
        self.inv_mass = 1.0 / self.state.mass
        self.inv_inertia = 1.0 / self.state.inertia
        self.force = np.zeros((n, 3))
        self.torque = np.zeros((n, 3))
        self.rot = np.zeros((n, 3, 3))
        self.omega_h = np.zeros((n, 3))
        self.vel_p = np.zeros((n, 3))
        self.omega_p = np.zeros((n, 3))
        self.n_slots = 0
        if self.tangential_code == TANGENTIAL_LAWS["elastic"]:
            opt = self.scene.options.max_contacts
            self.n_slots = int(opt) if opt is not None else (64 if self.per_node_friction else 8)
        n_chunks = max(1, 4 * nb.config.NUMBA_NUM_THREADS)
        width = 2 * self.geometry.max_nodes
        self.scratch_i = np.zeros((n_chunks, width, 3), np.int64)
        self.scratch_f = np.zeros((n_chunks, width, C._NSF))
        self.scratch_claim = np.zeros((n_chunks, self.n_slots), np.int64)
        self.wall_offset = self.walls.offset0.copy()
        self.n_bodies = n + self.walls.n
        self._pair_buffers(0)
        self.hist_key = np.full((0, self.n_slots), -1, np.int64)
        self.hist_xi = np.zeros((0, self.n_slots, 3))
        self.hist_pt = np.zeros((0, self.n_slots, 3))
        self.totals = np.zeros(C.N_ENERGY)

    def _pair_buffers(self, n_pairs):
        self.out_f = np.zeros((n_pairs, 3))
        self.out_ti = np.zeros((n_pairs, 3))
        self.out_tj = np.zeros((n_pairs, 3))
        self.out_e = np.zeros((n_pairs, C.N_ENERGY))
        self.out_status = np.zeros(n_pairs, np.int64)
        self.out_gap = np.full(n_pairs, np.inf)
        self.pair_skip = np.zeros(n_pairs, np.bool_)
        self.hk_out = np.full((n_pairs, self.n_slots), -1, np.int64)
        self.hx_out = np.zeros((n_pairs, self.n_slots, 3))
        self.hp_out = np.zeros((n_pairs, self.n_slots, 3))

    # ------------------------------------------------------------------ neighbour list
    def _rebuild(self, initial=False):
        old_keys = None if initial else pair_keys(self.neighbours.pair_i, self.neighbours.pair_j, self.n_bodies)
        self.neighbours.build(self.state.position, self.walls.normal if self.walls.n else None,
                              self.wall_offset if self.walls.n else None)
        self.pair_i, self.pair_j = self.neighbours.pair_i, self.neighbours.pair_j
        n_pairs = len(self.pair_i)
        memories = [m for m in (self.coherence, self.gate) if m is not None]
        if not initial and (self.n_slots or memories):
            where, hit = carried(old_keys, pair_keys(self.pair_i, self.pair_j, self.n_bodies))
        if self.n_slots and not initial:
            # carry the springs of pairs that stay in the list
            key = np.full((n_pairs, self.n_slots), -1, np.int64)
            xi = np.zeros((n_pairs, self.n_slots, 3))
            pt = np.zeros((n_pairs, self.n_slots, 3))
            key[hit], xi[hit], pt[hit] = self.hist_key[where[hit]], self.hist_xi[where[hit]], self.hist_pt[where[hit]]
            self.hist_key, self.hist_xi, self.hist_pt = key, xi, pt
        else:
            self.hist_key = np.full((n_pairs, self.n_slots), -1, np.int64)
            self.hist_xi = np.zeros((n_pairs, self.n_slots, 3))
            self.hist_pt = np.zeros((n_pairs, self.n_slots, 3))
        self._pair_buffers(n_pairs)
        for memory in memories:
            if initial:
                memory.reset(n_pairs)
            else:
                memory.remap(where, hit)
        if not self._speed_warned:
            vmax = float(np.sqrt((self.state.velocity**2).sum(axis=1)).max())
            limit = 0.5 * float(self.geometry.node_spacing.min())
            if vmax * self.dt > limit:
                self._speed_warned = True
                warnings.warn(f"fastest particle moves {vmax * self.dt:.3g} m per step, more than half a node "
                              f"spacing ({limit:.3g} m): nodes may tunnel through thin parts; reduce "
                              "time_step.safety", RuntimeWarning, stacklevel=3)

    # ------------------------------------------------------------------ forces
    def _forces(self, spring_dt: float):
        """Contact and body forces at the current positions (step 5 of :meth:`run`)."""
        st, pk, g = self.state, self.packed, self.geometry
        h = 0.5 * self.dt if spring_dt > 0 else 0.0
        kinematics(st.quaternion, st.angular_momentum, self.inv_inertia, st.velocity, self.force, self.torque,
                   self.inv_mass, h, self.rot, self.omega_h, self.vel_p, self.omega_p)
        self._mark("kinematics")
        if self.coherence is not None:
            self.coherence.decide(self.pair_i, self.pair_j, self.pair_skip)
        if self.gate is not None:
            self.gate.decide(st.position, self.rot, st.shape_id, self.pair_i, self.pair_j, self.pair_skip)
            self._mark("surrogate gate")
        while True:
            self._contact_loop(spring_dt)
            if not (self.n_slots and self.out_status.any()):
                break
            self._grow_slots()
        self._mark("contact loop")
        # what the pair memories learn from this step: in a shadow run (audit of every pair the
        # surrogate calls safe) the audited pairs count as skipped, as they would have been
        remembered = self.pair_skip
        if self.gate is not None and self.gate.shadow:
            remembered = self.pair_skip | self.gate.audited
        if self.coherence is not None:
            self.coherence.record(self.pair_i, self.pair_j, remembered, self.out_gap)
        if self.gate is not None:
            self.gate.record(remembered, self.out_e, self.out_gap, self.pair_i, self.pair_j, self.step_count)
            self._mark("surrogate gate")
        if self.n_slots:
            self.hist_key, self.hk_out = self.hk_out, self.hist_key
            self.hist_xi, self.hx_out = self.hx_out, self.hist_xi
            self.hist_pt, self.hp_out = self.hp_out, self.hist_pt
        self.force[:] = st.mass[:, None] * self.gravity[None, :]
        self.torque[:] = 0.0
        C.reduce_pairs(self.pair_i, self.pair_j, self.out_f, self.out_ti, self.out_tj, self.force, self.torque)
        C.sum_energies(self.out_e, self.totals)
        self._mark("force reduction")

    def _contact_loop(self, spring_dt):
        st, pk, g, w = self.state, self.packed, self.geometry, self.walls
        parallel = self.parallel if self.parallel is not None else (
            len(self.pair_i) >= PARALLEL_MIN_PAIRS and nb.get_num_threads() > 1)
        kernel = C.pair_forces if parallel else C.pair_forces_serial
        kernel(self.tangential_code, self.friction, self.rolling,
                      pk.phi, pk.grid_offset, pk.grid_dims, pk.grid_origin, pk.grid_spacing, pk.nodes,
                      pk.node_areas, pk.bounding_radius,
                      g.cluster_start, g.cluster_centre, g.cluster_radius, g.cluster_node_start, g.cluster_nodes,
                      g.node_spacing,
                      st.position, self.rot, st.velocity, self.omega_h, self.vel_p, self.omega_p, st.shape_id,
                      st.material_id, st.mass, w.normal, self.wall_offset, w.velocity, w.material,
                      self.pair_i, self.pair_j, self.pair_skip, self.params,
                      self.hist_key, self.hist_xi, self.hist_pt, self.hk_out, self.hx_out, self.hp_out,
                      self.out_f, self.out_ti, self.out_tj, self.out_e, self.out_gap, self.out_status,
                      self.scratch_i, self.scratch_f, self.scratch_claim,
                      float(spring_dt), self.margin, self.link, self.w_reg)

    def _grow_slots(self):
        """A pair has more friction contacts than history slots: double them and redo the step's
        contact loop (it only reads the state and the previous springs, so the redo is exact)."""
        limit = 2 * self.geometry.max_nodes
        if self.n_slots >= limit:
            p = int(np.argmax(self.out_status))
            raise SimulationError(f"step {self.step_count}: pair ({int(self.pair_i[p])}, {int(self.pair_j[p])}) "
                                  f"has more than {limit} friction contacts")
        k = min(2 * self.n_slots, limit)
        n_pairs = len(self.pair_i)
        key = np.full((n_pairs, k), -1, np.int64)
        xi = np.zeros((n_pairs, k, 3))
        pt = np.zeros((n_pairs, k, 3))
        key[:, :self.n_slots], xi[:, :self.n_slots], pt[:, :self.n_slots] = self.hist_key, self.hist_xi, self.hist_pt
        self.hist_key, self.hist_xi, self.hist_pt = key, xi, pt
        self.n_slots = k
        self.scratch_claim = np.zeros((self.scratch_claim.shape[0], k), np.int64)
        self._pair_buffers(n_pairs)

    def _rates(self):
        t = self.totals
        return np.array([t[C.E_PDAMP], t[C.E_PTAN], t[C.E_PROLL], t[C.E_PWALL]])

    def _stored_total(self) -> float:
        st = self.state
        return (kinetic_energy(st.mass, st.velocity) + rotational_energy(st.angular_momentum, st.inertia)
                + gravitational_energy(st.mass, st.position, self.gravity) + self.totals[C.E_UN]
                + self.totals[C.E_UT])

    def _stored_scale(self) -> float:
        st = self.state
        return (kinetic_energy(st.mass, st.velocity) + rotational_energy(st.angular_momentum, st.inertia)
                + abs(self.totals[C.E_UN]))

    def _check_initial_overlaps(self):
        if len(self.out_e) == 0:
            return
        depth = self.out_e[:, C.E_DEPTH]
        rmin = np.minimum(self.radius[self.pair_i],
                          np.where(self.pair_j < self.state.n, self.radius[np.minimum(self.pair_j, self.state.n - 1)],
                                   np.inf))
        ratio = depth / rmin
        p = int(np.argmax(ratio))
        if ratio[p] > self.scene.options.overlap_tolerance:
            j = int(self.pair_j[p])
            other = f"particles[{j}]" if j < self.state.n else f"walls[{int(self.walls.owner[j - self.state.n])}]"
            raise SceneError(f"particles[{int(self.pair_i[p])}] overlaps {other} by {depth[p]:.3g} m "
                             f"({100 * ratio[p]:.1f}% of its bounding radius; tolerance "
                             f"{100 * self.scene.options.overlap_tolerance:.1f}%, options.overlap_tolerance)")

    # ------------------------------------------------------------------ stepping
    def step(self, n_steps: int = 1) -> None:
        """Advance ``n_steps`` steps (see :meth:`run` for the order of operations)."""
        st, dt = self.state, self.dt
        for _ in range(int(n_steps)):
            kick(st.velocity, st.angular_momentum, st.quaternion, self.force, self.torque, self.inv_mass, 0.5 * dt)
            drift(st.position, st.quaternion, st.angular_momentum, st.velocity, self.inv_inertia, dt)
            self.step_count += 1
            self.time = self.step_count * dt
            if self.walls.n:
                self.wall_offset[:] = self.walls.offset(self.time)
            if self.coherence is not None:
                self.coherence.advance(st.position, st.quaternion)
            self._mark("integration")
            if self.neighbours.needs_rebuild(st.position, self.wall_offset if self.walls.n else None):
                self._mark("neighbour-list test")
                self._rebuild()
                self._mark("neighbour-list rebuild")
            else:
                self._mark("neighbour-list test")
            self._forces(spring_dt=dt)
            kick(st.velocity, st.angular_momentum, st.quaternion, self.force, self.torque, self.inv_mass, 0.5 * dt)
            self._mark("integration")
            self.ledger.advance(self._rates(), dt)
            self._mark("energy ledger")
            self._check_stability()
            self._mark("stability check")

    def _mark(self, stage: str) -> None:
        """End of a stage of the step: tell :attr:`profiler` (a callable of the stage name), if set."""
        if self.profiler is not None:
            self.profiler(stage)

    def _check_stability(self):
        st = self.state
        if not (np.isfinite(st.velocity).all() and np.isfinite(st.angular_momentum).all()
                and np.isfinite(st.position).all()):
            bad = np.nonzero(~(np.isfinite(st.velocity).all(1) & np.isfinite(st.position).all(1)
                               & np.isfinite(st.angular_momentum).all(1)))[0]
            raise SimulationError(
                f"step {self.step_count} (t = {self.time:.6g} s): non-finite state of particles "
                f"{bad[:10].tolist()}; the run is unstable: reduce time_step.safety (now dt = t_c/"
                f"{self.t_c / self.dt:.0f}) or the stiffness")
        if len(self.out_e):
            depth = self.out_e[:, C.E_DEPTH]
            p = int(np.argmax(depth))
            i = int(self.pair_i[p])
            if depth[p] > 0.5 * self.radius[i]:
                raise SimulationError(
                    f"step {self.step_count} (t = {self.time:.6g} s): particle {i} penetrates "
                    f"{'particle' if self.pair_j[p] < st.n else 'wall plane'} "
                    f"{int(self.pair_j[p]) if self.pair_j[p] < st.n else int(self.pair_j[p] - st.n)} by "
                    f"{depth[p]:.3g} m, half its bounding radius: the contacts are too soft for the loads or "
                    "the impact too fast; increase kn or reduce the time step")

    def run(self, duration: float | None = None, callback=None) -> RunResult:
        """Advance the simulation by ``duration`` (default ``scene.duration``).

        Order of operations in one step of length dt (velocity Verlet):

        1. half kick: ``v += dt/2 F/m``, ``L_body += dt/2 R^T tau`` with the forces of the
           previous step;
        2. drift: ``x += dt v``; the orientation and body angular momentum follow the free-rotor
           splitting ``R3(dt/2) R2(dt/2) R1(dt) R2(dt/2) R3(dt/2)`` (:mod:`lsdem.integrate`);
        3. time and wall offsets advance to ``t + dt``; each particle's path (``|dx| + R theta``,
           :mod:`lsdem.coherence`) grows by the step's motion;
        4. the neighbour list is rebuilt if anything moved more than ``skin / 2`` (springs of
           pairs that stay listed, and the gaps of their last checks, are carried over);
        5. forces at the new positions: pairs proven apart since their last check are skipped,
           then the contact surrogate, if any, skips the pairs it calls safe (:mod:`lsdem.gate`);
           contact loop over the others (parallel, per pair), fixed-order reduction, gravity. Damping and viscous friction use the predicted end-of-step
           velocity ``v + dt/2 F_old/m``; spring increments use the half-step velocity;
        6. half kick with the new forces;
        7. energy ledger: dissipation and wall work by the trapezoidal rule;
        8. stability check (non-finite state, penetration beyond half a grain), outputs and
           checkpoints at their intervals.

        Parameters
        ----------
        duration : float, optional
        callback : callable, optional
            ``callback(simulation)`` after every output frame.

        Returns
        -------
        RunResult
        """
        from .output import Recorder
        duration = self.scene.duration if duration is None else float(duration)
        if not (math.isfinite(duration) and duration >= 0):
            raise SimulationError(f"duration must be >= 0; got {duration}")
        n_steps = int(round(duration / self.dt))
        rec = Recorder(self, duration)
        start = self.step_count
        try:
            with rec.progress(n_steps) as advance:
                done = 0
                while done < n_steps:
                    chunk = min(rec.steps_to_next(), n_steps - done)
                    self.step(chunk)
                    done += chunk
                    advance(chunk)
                    if rec.due():
                        rec.record()
                        if callback is not None:
                            callback(self)
            rec.finish()
        except BaseException:
            rec.abort()
            raise
        return RunResult(steps=self.step_count - start, time=self.time, dt=self.dt, energy=self.energy(),
                         neighbour_builds=self.neighbours.builds, max_depth=self.max_depth(),
                         surrogate=self.gate.report() if self.gate is not None else None)

    # ------------------------------------------------------------------ diagnostics
    def energy(self) -> EnergyReport:
        """Energy ledger now."""
        st = self.state
        return self.ledger.report(kinetic_energy(st.mass, st.velocity),
                                  rotational_energy(st.angular_momentum, st.inertia),
                                  gravitational_energy(st.mass, st.position, self.gravity),
                                  float(self.totals[C.E_UN]), float(self.totals[C.E_UT]))

    def max_depth(self) -> float:
        """Largest penetration depth over all contacts (m)."""
        return float(self.out_e[:, C.E_DEPTH].max()) if len(self.out_e) else 0.0

    def angular_velocity(self) -> np.ndarray:
        """World-frame angular velocities (N, 3)."""
        st = self.state
        return angular_velocity(st.quaternion, st.angular_momentum, st.inertia)

    def contacts(self) -> dict:
        """Pairs in contact now.

        Returns
        -------
        dict of arrays
            ``pair_i``, ``pair_j`` (j >= N: wall plane j - N), ``force`` (P, 3) on i (N),
            ``depth`` (P,) deepest penetration (m), ``patches`` (P,) number of contact patches.
        """
        sel = self.out_e[:, C.E_PATCHES] > 0
        return {"pair_i": self.pair_i[sel].copy(), "pair_j": self.pair_j[sel].copy(),
                "force": self.out_f[sel].copy(), "depth": self.out_e[sel, C.E_DEPTH].copy(),
                "patches": self.out_e[sel, C.E_PATCHES].astype(np.int64)}

    def contact_count(self) -> int:
        """Number of contact patches now."""
        return int(self.out_e[:, C.E_PATCHES].sum()) if len(self.out_e) else 0

    # ------------------------------------------------------------------ checkpoints
    def save_checkpoint(self, path):
        """Write everything needed to continue bit for bit (:func:`lsdem.output.save_checkpoint`)."""
        from .output import save_checkpoint
        return save_checkpoint(self, path)

    @classmethod
    def from_checkpoint(cls, path, scene: Scene, packed: PackedLibrary, quiet: bool = True,
                        parallel: bool | None = None) -> "Simulation":
        """Continue a simulation from a checkpoint written by :meth:`save_checkpoint`."""
        from .output import load_checkpoint
        return cls(scene, packed, quiet=quiet, parallel=parallel, _restore=load_checkpoint(path))
