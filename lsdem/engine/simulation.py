"""The simulation: a scene, a packed particle library, and the step assembled from what they use.

``Simulation(scene, packed)`` checks the scene against the library, builds the state, picks the
time step from the collision time of eq. 6, selects the contact-law functions the scene needs
(a frictionless scene gets no tangential law and no history arrays; a scene without walls no wall
planes; rolling resistance only where a material asks for it) and allocates every buffer once.
:meth:`Simulation.run` then advances it; see its docstring for the order of operations in a step.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass

import numba as nb
import numpy as np

from ..errors import SceneError, SimulationError
from ..shapes.packed import PackedLibrary
from . import contact as C
from .broadphase import NeighbourList, carried, default_skin, pair_keys
from .cell import CellState, PeriodicBodies, Servo, reduce_tilt, widths, wrap
from .coherence import Coherence
from .energy import EnergyLedger, EnergyReport, gravitational_energy, kinetic_energy, rotational_energy
from .integrate import drift, kick, kinematics
from .laws import TANGENTIAL_LAWS, normal_law
from .loaded_box import LoadedBox, boundary_stress
from .pairs import PairArrays
from .records import geometry_of, unpack_records
from .refine import candidate_bands
from .scene import Scene
from .servo import StressServo
from .state import angular_velocity, build_state
from .stress import cell_sums
from .timestep import choose_time_step
from .walls import wall_planes

#: Steps between the wall-clock checks of :meth:`Simulation.run` (a check costs a clock read).
WALL_CHECK_STEPS = 1000
#: Candidate pairs from which the contact loop runs its multi-threaded kernel by default (below,
#: starting the threads costs more than the pairs).
PARALLEL_MIN_PAIRS = 256
#: The contact loop's cluster memory when coherence is off (none).
_NO_CLUSTERS = (np.zeros(0), np.zeros(1, np.int64), np.zeros(0), np.zeros((0, 2)))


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
        Counters of the contact-surrogate gate (:meth:`lsdem.learned.gate.SurrogateGate.report`) when
        the run used one.
    stopped_by : str
        ``"duration"``, or ``"wall_clock"`` when ``max_wall_seconds`` ended the call early.
    """

    steps: int
    time: float
    dt: float
    energy: EnergyReport
    neighbour_builds: int
    max_depth: float
    surrogate: dict | None = None
    stopped_by: str = "duration"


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
        (None) multi-threaded from :data:`PARALLEL_MIN_PAIRS` candidate pairs on, whatever the
        number of threads (the multi-threaded loop is also the faster one on a single thread). The
        result is the same either way.
    surrogate : lsdem.learned.surrogate.Surrogate, optional
        A loaded contact surrogate to gate the narrow phase with (instead of the scene's
        ``options.surrogate`` file); see :mod:`lsdem.learned.gate`.
    checkpoint : dict, optional
        Continue from :meth:`checkpoint_arrays` (as read by
        :func:`lsdem.engine.output.load_checkpoint`; :meth:`from_checkpoint` does both).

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
    findings : list of lsdem.engine.preflight.Finding
        Pre-flight findings of the scene (emitted as warnings when built).
    expected_error : lsdem.engine.accuracy.ExpectedError
        Resolution in use and its expected errors (printed when built unless quiet).
    table : lsdem.engine.pair_table.PairTable
        Contact-law parameters per material pair.
    pairs : lsdem.engine.pairs.PairArrays
        Candidate pairs and the per-pair arrays of the contact loop (forces, energy terms, node
        gaps, friction springs).
    cell : lsdem.engine.cell.CellState or None
        The periodic cell now (its matrix ``h`` and velocity gradient ``L``), None without one.
    servo : lsdem.engine.servo.StressServo or None
        The stress control of the cell, when the scene's cell has stress targets.
    kernel_override : numba dispatcher or None
        A contact loop to use instead of the shipped one, with the same arguments (e.g.
        :func:`lsdem.engine.contact.specialised_pair_forces` in a benchmark); None by default.
    """

    def __init__(
        self,
        scene: Scene,
        packed: PackedLibrary,
        quiet: bool = True,
        parallel: bool | None = None,
        surrogate=None,
        checkpoint: dict | None = None,
    ):
        if not isinstance(scene, Scene):
            raise SceneError(f"scene must be a Scene; got {type(scene).__name__}")
        if not isinstance(packed, PackedLibrary):
            raise SceneError(f"packed must be a PackedLibrary (ParticleLibrary.packed()); got {type(packed).__name__}")
        self.scene = scene
        self.packed = packed
        self.quiet = quiet
        self.parallel = parallel
        self.state = build_state(scene, packed)
        self.walls = wall_planes(scene.walls, scene.material_index)
        self.cell = CellState(scene.cell) if scene.cell is not None else None
        self.servo = None
        self.bodies = None  # PeriodicBodies of the current pair list, in a periodic cell
        if self.cell is not None:
            # the grains start moving with the cell (module notes of lsdem.engine.cell)
            self.state.velocity[:] += self.cell.affine_velocity(self.state.position)
            if scene.cell.stress:
                self.servo = self._new_servo(scene.cell.stress)
        self.box = self._loaded_box()
        self._check_inside_walls()
        self.table = scene.pair_table
        self.params = self.table.values
        self.gravity = np.asarray(scene.gravity, dtype=np.float64)
        self._choose_laws(self.table.used)
        self.geometry = geometry_of(packed)
        self.radius = packed.bounding_radius[self.state.shape_id].astype(np.float64)
        opts = scene.options
        self.skin = float(opts.skin) if opts.skin is not None else default_skin(self.radius)
        self.link = float(opts.link)
        self.w_reg = float(opts.rolling_regularization)
        self.refine = int(opts.contact_refinement)
        self.bands = candidate_bands(packed, self.geometry, self.refine)
        self.neighbours = NeighbourList(self.radius, self.skin)
        self.coherence = self._new_coherence() if opts.coherence else None
        self.gate = self._make_gate(surrogate)
        self.margin = max(
            float(opts.coherence_margin) * float(np.median(self.radius)) if opts.coherence else 0.0,
            self.gate.margin if self.gate is not None else 0.0,
        )
        self.dt, self.t_c = choose_time_step(scene, packed, self.state, self.table)
        if self.cell is not None:
            self._check_cell_rate(self.cell.L)
            if self.servo is not None:
                self._check_cell_rate(np.diag([self.servo.rate_max if a in self.servo.axes else 0.0 for a in range(3)]))
        if self.box is not None:
            self._check_box_rate()
        self._allocate()
        self.time = 0.0
        self.step_count = 0
        self._target_time = 0.0  # end time of the last run() (s), fractions of a step included
        self.profiler = None
        self.ledger = EnergyLedger()
        # pre-flight warnings (the coarse step is choose_time_step's) and the expected error of the
        # resolution in use, from the accuracy-cost study (lsdem.engine.preflight, lsdem.engine.accuracy)
        from . import accuracy, preflight

        self.findings = preflight.warn(preflight.preflight(scene, packed, simulation=self), skip=("dt",))
        self.expected_error = accuracy.simulation_expected_error(self)
        if not quiet:
            accuracy.report(self.expected_error)
        # the run-time tunnelling warning is not repeated when the pre-flight gave one
        self._speed_warned = any(f.code.startswith("tunnelling") for f in self.findings)
        if checkpoint is not None:
            self.restore(checkpoint)
        else:
            self.rebuild_neighbours(initial=True)
            self.compute_forces(spring_dt=0.0)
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
            raise SceneError(
                f"particles[{int(p)}] at {self.state.position[p].tolist()} is outside "
                f"walls[{int(w.owner[k])}] ({len(np.unique(bad[:, 0]))} particles outside a wall)"
            )

    def _choose_laws(self, used):
        """Which optional parts of the contact loop this scene needs."""
        self.friction = bool(used["friction"])
        tang = sorted(used["tangential"]) if self.friction else []
        self.tangential_code = TANGENTIAL_LAWS[tang[0]] if tang else TANGENTIAL_LAWS["none"]
        self.rolling = bool(used["rolling"])
        self.per_node_friction = self.friction and any(normal_law(n).per_node for n in used["normal"])
        spheres = self.packed.sphere_radius[np.unique(self.state.shape_id)] > 0
        per_node = [n for n in used["normal"] if normal_law(n).per_node]
        if np.any(spheres) and per_node:
            raise SceneError(
                f"normal law {per_node[0]!r} acts per node, and analytic spheres have no nodes in contact: "
                "give the spheres' materials a per-patch law (linear, hertz)"
            )
        self.uses = {
            "friction": self.friction,
            "rolling": self.rolling,
            "walls": self.walls.n > 0,
            "gravity": bool(np.any(self.gravity != 0)),
            "normal": sorted(used["normal"]),
            "damping": sorted(used["damping"]),
            "tangential": tang,
        }

    def _make_gate(self, surrogate):
        """The contact-surrogate gate, or None; a surrogate that does not fit falls back to exact."""
        opts = self.scene.options
        if surrogate is None and opts.surrogate is None:
            return None
        from ..learned.gate import SurrogateGate
        from ..learned.surrogate import SurrogateError, library_fingerprint, load_surrogate

        try:
            if surrogate is None:
                surrogate = load_surrogate(opts.surrogate, self.packed)
            elif surrogate.library_fingerprint != library_fingerprint(self.packed):
                raise SurrogateError(
                    "the surrogate was trained on another library (fingerprint "
                    f"{surrogate.library_fingerprint[:12]} != {library_fingerprint(self.packed)[:12]})"
                )
        except SurrogateError as exc:
            warnings.warn(f"{exc}; the run checks every pair exactly", RuntimeWarning, stacklevel=3)
            return None
        return SurrogateGate(surrogate, self.radius, audit=opts.surrogate_audit, miss_budget=opts.surrogate_miss_budget)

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
        self.vel_h = np.zeros((n, 3))  # the half-step velocity of the last loop (for its records)
        n_slots = 0
        if self.tangential_code == TANGENTIAL_LAWS["elastic"]:
            opt = self.scene.options.max_contacts
            n_slots = int(opt) if opt is not None else (64 if self.per_node_friction else 8)
        self.pairs = PairArrays(
            n_slots,
            n_chunks=max(1, 4 * nb.config.NUMBA_NUM_THREADS),
            scratch_width=2 * self.geometry.max_nodes,
            scratch_columns=C.N_SCRATCH,
        )
        self.wall_offset = self.walls.offset0.copy()
        self.n_bodies = n + self.walls.n
        self.totals = np.zeros(C.N_ENERGY)
        self.kernel_override = None
        self._spring_dt = 0.0

    @property
    def pair_i(self) -> np.ndarray:
        """First particle of every candidate pair (P,)."""
        return self.pairs.pair_i

    @property
    def pair_j(self) -> np.ndarray:
        """Second particle of every candidate pair (P,); ``>= N`` is wall plane ``pair_j - N``."""
        return self.pairs.pair_j

    def _new_coherence(self) -> Coherence:
        """Pair and cluster memory of the coherence proof, from the current poses."""
        shape = self.state.shape_id
        clusters = np.diff(self.geometry.cluster_start)[shape]
        clusters[self.packed.sphere_radius[shape] > 0] = 0  # analytic spheres: no nodes in their pairs
        return Coherence(self.state.position, self.state.quaternion, self.radius, clusters)

    # ------------------------------------------------------------------ neighbour list
    def rebuild_neighbours(self, initial: bool = False) -> None:
        """Rebuild the candidate pairs; springs and pair memories of pairs that stay are carried.

        ``initial``: a first build (nothing to carry).
        """
        pairs = self.pairs
        old_keys = None if initial else pair_keys(pairs.pair_i, pairs.pair_j, self.n_bodies)
        old_branch = old_image = None
        if self.cell is not None:
            if not initial and self.bodies is not None:
                old_branch, old_image = self.branch_vectors(), self.bodies.pair_image
            self._wrap_into_cell()
        self.neighbours.build(
            self.state.position,
            self.walls.normal if self.walls.n else None,
            self.wall_offset if self.walls.n else None,
            cell=self.cell,
        )
        pair_i, pair_j = self.neighbours.pair_i, self.neighbours.pair_j
        if self.cell is not None:
            self.cell.h_reference[:] = self.cell.h
            self.bodies = PeriodicBodies(pair_j, self.neighbours.image, self.state.n)
            self.bodies.set_constants(self.state.shape_id, self.state.material_id, self.state.mass)
        memories = [m for m in (self.coherence, self.gate) if m is not None]
        where = hit = None
        remembered = None
        if not initial and (pairs.n_slots or memories):
            where, hit = carried(old_keys, pair_keys(pair_i, pair_j, self.n_bodies))
            remembered = hit
            if old_branch is not None and len(hit) and len(old_branch):
                # a pair listed again through another image is another contact: no spring carried
                image = self.neighbours.image
                new_branch = self.branch_vectors(pair_i, pair_j, image)
                moved = np.abs(new_branch - old_branch[where]).max(axis=1)
                hit = hit & (moved < 0.25 * float(widths(self.cell.h).min()))
                # the coherence bound of a pair counts its image's motion as |n| times the cell's
                # path: a pair whose image index changed (a grain wrapped, the cell was reduced)
                # is checked afresh
                remembered = hit & np.all(image == old_image[where], axis=1)
        pairs.set_pairs(pair_i, pair_j, where, hit)
        for memory in memories:
            if initial:
                memory.reset(pairs.n)
            else:
                memory.remap(where, remembered)
        if self.coherence is not None:
            self.coherence.lay_out_clusters(pairs.pair_i, pairs.pair_j, where, remembered)
        if not self._speed_warned:
            vmax = float(np.sqrt((self.state.velocity**2).sum(axis=1)).max())
            limit = 0.5 * float(self.geometry.node_spacing.min())
            if vmax * self.dt > limit:
                self._speed_warned = True
                warnings.warn(
                    f"fastest particle moves {vmax * self.dt:.3g} m per step, more than half a node "
                    f"spacing ({limit:.3g} m): nodes may tunnel through thin parts; reduce "
                    "time_step.safety",
                    RuntimeWarning,
                    stacklevel=3,
                )

    # ------------------------------------------------------------------ periodic cell
    def _wrap_into_cell(self) -> None:
        """Reduce the cell's tilt and move every particle into it (before a neighbour-list build)."""
        cell, st = self.cell, self.state
        h, changed = reduce_tilt(cell.h, cell.periodic)
        if changed:
            cell.h[:] = h
            cell.flips += 1
        before = kinetic_energy(st.mass, st.velocity)
        shift = wrap(st.position, st.velocity, cell.h, cell.origin, cell.L, cell.periodic)
        # a grain replaced by its image takes the image's velocity: booked as work of the cell
        self.ledger.cell += kinetic_energy(st.mass, st.velocity) - before
        if self.coherence is not None:
            self.coherence.shift(shift)

    def _refresh_bodies(self) -> None:
        """The contact loop's bodies (particles and the images its pairs use) now."""
        self.bodies.refresh(
            self.cell.h, self.cell.L, self.state.position, self.rot, self.vel_h, self.omega_h, self.vel_p, self.omega_p
        )

    def branch_vectors(self, pair_i=None, pair_j=None, image=None) -> np.ndarray:
        """Branch vectors ``x_j - x_i`` (P, 3) of the current candidate pairs (or of those given),
        through the image ``x_j + h n`` a pair acts across in a periodic cell; walls zero (m)."""
        st = self.state
        if pair_i is None:
            pair_i, pair_j = self.pairs.pair_i, self.pairs.pair_j
            image = self.bodies.pair_image if self.bodies is not None else None
        b = np.zeros((len(pair_i), 3))
        real = pair_j < st.n
        shift = image[real] @ self.cell.h.T if image is not None else 0.0
        b[real] = st.position[pair_j[real]] + shift - st.position[pair_i[real]]
        return b

    def stress(self, kinetic: bool = True) -> np.ndarray:
        """Average stress of the periodic cell now (Pa, (3, 3), compression positive):
        Love-Weber over the contacts through their images, plus the kinetic part of the
        fluctuating velocities (:mod:`lsdem.engine.stress`), over the cell volume.

        Raises
        ------
        SimulationError
            Without a periodic cell (use :func:`lsdem.analysis.measure` on a region).
        """
        if self.cell is None:
            raise SimulationError("stress(): the scene has no periodic cell; use lsdem.analysis.measure(sim, region)")
        contact, kin, _ = self._cell_sums()
        volume = self.cell.volume
        return ((kin if kinetic else 0.0) - contact) / volume

    def _cell_sums(self):
        st, cell, pairs = self.state, self.cell, self.pairs
        return cell_sums(
            pairs.pair_i,
            pairs.pair_j,
            self.bodies.pair_image,
            cell.h,
            st.position,
            pairs.out_f,
            pairs.out_e[:, C.E_DEPTH],
            st.mass,
            st.velocity,
            cell.L,
            cell.origin,
        )

    def set_cell_loading(self, velocity_gradient=None, stress=None) -> None:
        """Change the loading of the periodic cell, from the next step on.

        Parameters
        ----------
        velocity_gradient : array_like, shape (3, 3), optional
            Prescribed ``L`` (1/s) of the components that are not stress-controlled; the grains'
            velocities change by the change of ``L (x - o)`` (booked as work of the cell).
        stress : mapping of str -> float, optional
            New stress targets (Pa, compression positive, ``xx``/``yy``/``zz``); ``{}`` for none.
            The servo's options are the scene's ``cell.servo``.
        """
        if self.cell is None:
            raise SimulationError("set_cell_loading: the scene has no periodic cell")
        from dataclasses import replace

        spec = self.scene.cell
        L = self.cell.L if velocity_gradient is None else np.asarray(velocity_gradient, dtype=np.float64)
        targets = spec.stress if stress is None else dict(stress)
        checked = replace(spec, velocity_gradient=L, stress=targets)  # validates
        if stress is not None:
            if targets:
                servo = self._new_servo(targets)
                if self.servo is not None:
                    servo.carry_from(self.servo)
                self.servo = servo
            else:
                self.servo = None
        self._set_velocity_gradient(checked.velocity_gradient)

    def _check_cell_rate(self, L) -> None:
        """Refuse a velocity gradient that moves an image across the boundary by more than half
        a node spacing per step: contacts through the boundary would tunnel."""
        cell = self.cell
        n = cell.images
        step = float(np.sqrt(((L @ cell.h @ n.T) ** 2).sum(axis=0)).max()) * self.dt if len(n) else 0.0
        limit = 0.5 * float(self.geometry.node_spacing.min())
        if step > limit:
            raise SimulationError(
                f"the periodic cell deforms too fast: velocity gradient {np.round(L, 6).tolist()} 1/s moves an "
                f"image by {step:.3g} m per step, more than half a node spacing ({limit:.3g} m): contacts across "
                "the boundary would tunnel; lower the rate (or cell.servo.max_inertial_number) or the time step"
            )

    def _new_servo(self, targets: dict, options: Servo | None = None) -> StressServo:
        """A servo on ``targets`` with ``options`` (default the scene's ``cell.servo``), scaled by
        the grains' mean equivalent diameter and density."""
        volume = self.packed.volume[self.state.shape_id]
        diameter = float(np.mean((6.0 * volume / np.pi) ** (1.0 / 3.0)))
        density = float(self.state.mass.sum() / volume.sum())
        return StressServo(targets, options or self.scene.cell.servo, diameter, density)

    def _loaded_box(self) -> LoadedBox | None:
        """The scene's loaded box (:mod:`lsdem.engine.loaded_box`), its faces set moving."""
        loaded = [k for k, w in enumerate(self.scene.walls) if w.loaded]
        if not loaded:
            return None
        k = loaded[0]
        wall = self.scene.walls[k]
        planes = np.nonzero(self.walls.owner == k)[0]
        servo = self._new_servo(wall.stress, wall.servo or Servo()) if wall.stress else None
        box = LoadedBox(k, planes, self.walls.offset0[planes], wall.strain_rate, wall.velocity, servo)
        self.walls.velocity[planes] = box.face_velocities()
        return box

    def _check_box_rate(self) -> None:
        """Refuse face speeds that move a face by more than half a node spacing per step."""
        box = self.box
        rate = box.rate.copy()
        if box.servo is not None:
            rate[box.servo.axes] = box.servo.rate_max
        step = box.max_face_speed(rate) * self.dt
        limit = 0.5 * float(self.geometry.node_spacing.min())
        if step > limit:
            raise SimulationError(
                f"walls[{box.wall}]: the loaded box's faces move by {step:.3g} m per step, more than half a node "
                f"spacing ({limit:.3g} m), at strain rates {np.round(rate, 6).tolist()} 1/s: contacts would tunnel; "
                "lower strain_rate (or servo.max_inertial_number) or the time step"
            )

    def set_box_loading(self, strain_rate=None, stress=None) -> None:
        """Change the loading of the loaded box, from the next step on.

        Parameters
        ----------
        strain_rate : sequence of 3 floats, optional
            Prescribed rates (1/s) of the axes without a stress target.
        stress : mapping of str -> float, optional
            New stress targets (Pa, compression positive, ``xx``/``yy``/``zz``); ``{}`` for none.
            A target already held keeps its servo's state. The options are the box's ``servo``.
        """
        if self.box is None:
            raise SimulationError(
                "set_box_loading: the scene has no loaded box (a wall box with strain_rate or stress)"
            )
        from dataclasses import replace

        wall = self.scene.walls[self.box.wall]
        rate = self.box.rate if strain_rate is None else np.asarray(strain_rate, dtype=np.float64)
        targets = (wall.stress or {}) if stress is None else dict(stress)
        controlled = [("xx", "yy", "zz").index(name) for name in targets if name in ("xx", "yy", "zz")]
        rate = np.where(np.isin(np.arange(3), controlled), 0.0, rate)
        replace(wall, strain_rate=tuple(rate), stress=targets).validate_loading(f"walls[{self.box.wall}]")
        if stress is not None:
            servo = self._new_servo(targets, wall.servo or Servo()) if targets else None
            if servo is not None and self.box.servo is not None:
                servo.carry_from(self.box.servo)
                for a in servo.axes:
                    if a in self.box.servo.axes:
                        rate[a] = self.box.rate[a]  # a held axis goes on at its rate
            self.box.servo = servo
        self.box.rate[:] = rate
        self._check_box_rate()
        self.walls.velocity[self.box.planes] = self.box.face_velocities()

    def wall_forces(self) -> np.ndarray:
        """Total force of each wall plane on the grains now (N), shape (W, 3), planes in the order
        of the scene's walls (a box: lower x, upper x, lower y, upper y, lower z, upper z)."""
        n, pj = self.state.n, self.pairs.pair_j
        out = np.zeros((self.walls.n, 3))
        wall = pj >= n
        np.add.at(out, pj[wall] - n, self.pairs.out_f[wall])
        return out

    def boundary_stress(self) -> np.ndarray:
        """Normal stresses on the loaded box now (Pa, (3,) for xx, yy, zz, compression positive),
        from the forces on its faces (:func:`lsdem.engine.loaded_box.boundary_stress`).

        Raises
        ------
        SimulationError
            Without a loaded box (a wall box with ``strain_rate`` or ``stress``).
        """
        if self.box is None:
            raise SimulationError(
                "boundary_stress(): the scene has no loaded box (a wall box with strain_rate or stress)"
            )
        return boundary_stress(self.wall_forces()[self.box.planes], self.box.widths)

    def _control_box(self) -> None:
        """End of a step: the face velocities of the next step, the servo's rates first."""
        box, st = self.box, self.state
        if box.servo is not None:
            volume = box.volume
            pairs = self.pairs
            _, _, modulus = cell_sums(
                pairs.pair_i,
                pairs.pair_j,
                np.zeros((pairs.n, 3), np.int64),
                np.zeros((3, 3)),
                st.position,
                pairs.out_f,
                pairs.out_e[:, C.E_DEPTH],
                st.mass,
                st.velocity,
                np.zeros((3, 3)),
                np.zeros(3),
            )
            prescribed = [abs(box.rate[a]) for a in range(3) if a not in box.servo.axes]
            L = box.servo.update(
                np.diag(box.rate),
                np.diag(self.boundary_stress()),
                modulus / volume,
                float(st.mass.sum()) / volume,
                box.widths,
                self.dt,
                max(prescribed + [0.0]),
            )
            box.rate[:] = np.diag(L)
        self.walls.velocity[box.planes] = box.face_velocities()

    def _set_velocity_gradient(self, L) -> None:
        """``L`` for the next step; the grains follow the change (work of the cell booked)."""
        st, cell = self.state, self.cell
        dL = L - cell.L
        if np.any(dL != 0):
            self._check_cell_rate(L)
            before = kinetic_energy(st.mass, st.velocity)
            st.velocity[:] += (st.position - cell.origin) @ dL.T
            self.ledger.cell += kinetic_energy(st.mass, st.velocity) - before
            cell.L[:] = L

    def _cell_power(self) -> float:
        """Power of the cell on the grains through the contacts across its boundary (W):
        ``sum_p f_p . (L h n_p)`` over the pairs acting through an image."""
        b = self.bodies
        if b is None or not np.any(b.across):
            return 0.0
        u = (b.pair_image[b.across] @ self.cell.h.T) @ self.cell.L.T
        return float(np.einsum("pa,pa->", self.pairs.out_f[b.across], u))

    def _control_cell(self) -> None:
        """End of a step: the servo sets the stress-controlled rates of the next step."""
        if self.servo is None:
            return
        cell, st = self.cell, self.state
        volume = cell.volume
        contact, kin, modulus = self._cell_sums()
        sigma = (kin - contact) / volume
        modulus = modulus / volume
        prescribed = [abs(cell.L[a, a]) for a in range(3) if a not in self.servo.axes]
        reference = max(prescribed + [0.0])
        L = self.servo.update(cell.L, sigma, modulus, float(st.mass.sum()) / volume, widths(cell.h), self.dt, reference)
        self._set_velocity_gradient(L)

    # ------------------------------------------------------------------ forces
    def compute_forces(self, spring_dt: float) -> None:
        """Contact and body forces at the current positions (step 5 of :meth:`run`).

        ``spring_dt``: the time over which the springs grow (the step; 0 for the initial forces).
        """
        st, pairs = self.state, self.pairs
        h = 0.5 * self.dt if spring_dt > 0 else 0.0
        kinematics(
            st.quaternion,
            st.angular_momentum,
            self.inv_inertia,
            st.velocity,
            self.force,
            self.torque,
            self.inv_mass,
            h,
            self.rot,
            self.omega_h,
            self.vel_p,
            self.omega_p,
        )
        self.vel_h[:] = st.velocity
        pair_path = None
        if self.bodies is not None:
            self._refresh_bodies()
            pair_path = self.bodies.image_norm * self.cell.path
        self._mark("kinematics")
        if self.coherence is not None:
            self.coherence.decide(pairs.pair_i, pairs.pair_j, pairs.pair_skip, pair_path)
        if self.gate is not None:
            self.gate.decide(st.position, self.rot, st.shape_id, pairs.pair_i, pairs.pair_j, pairs.pair_skip)
            self._mark("surrogate gate")
        while True:
            self.contact_loop(spring_dt)
            if not (pairs.n_slots and pairs.out_status.any()):
                break
            # more friction contacts than slots: widen them and redo the loop (it only reads the
            # state and the previous springs, so the redo is exact)
            pairs.grow_slots(2 * self.geometry.max_nodes, self.step_count)
        self._mark("contact loop")
        # what the pair memories learn from this step: in a shadow run (audit of every pair the
        # surrogate calls safe) the audited pairs count as skipped, as they would have been
        remembered = pairs.pair_skip
        if self.gate is not None and self.gate.shadow:
            remembered = pairs.pair_skip | self.gate.audited
        if self.coherence is not None:
            self.coherence.record(pairs.pair_i, pairs.pair_j, remembered, pairs.out_gap, pair_path)
        if self.gate is not None:
            self.gate.record(remembered, pairs.out_e, pairs.out_gap, pairs.pair_i, pairs.pair_j, self.step_count)
            self._mark("surrogate gate")
        pairs.swap_springs()
        self.force[:] = st.mass[:, None] * self.gravity[None, :]
        self.torque[:] = 0.0
        C.reduce_pairs(pairs.pair_i, pairs.pair_j, pairs.out_f, pairs.out_ti, pairs.out_tj, self.force, self.torque)
        C.sum_energies(pairs.out_e, self.totals)
        self._mark("force reduction")

    def _kernel(self, n_pairs: int):
        if self.kernel_override is not None:
            return self.kernel_override
        # the parallel loop is the faster one on one thread too (a settled bed of CT-like grains:
        # 5.19 against 6.65 us per grain-step, BENCHMARKS.md): Numba compiles its chunk loop tighter
        parallel = self.parallel if self.parallel is not None else n_pairs >= PARALLEL_MIN_PAIRS
        return C.contact_kernel(parallel)

    def _loop_arguments(self, springs, outputs, records, n_records, spring_dt, clusters=None):
        """The contact loop's arguments; ``clusters``: its temporal cluster memory (pair growth,
        starts, bounds; the coherence's own by default, which the loop updates)."""
        st, pk, g, w = self.state, self.packed, self.geometry, self.walls
        pairs = self.pairs
        if clusters is None:
            co = self.coherence
            clusters = co.cluster_memory() if co is not None else _NO_CLUSTERS
        if self.bodies is None:
            bodies = (st.position, self.rot, self.vel_h, self.omega_h, self.vel_p, self.omega_p)
            constants = (st.shape_id, st.material_id, st.mass)
            pair_j = pairs.pair_j
        else:  # the particles, then the images the pairs use (lsdem.engine.cell.PeriodicBodies)
            b = self.bodies
            bodies = (b.position, b.rot, b.vel_h, b.omega_h, b.vel_p, b.omega_p)
            constants = (b.shape_id, b.material_id, b.mass)
            pair_j = b.kernel_j
        return (
            self.tangential_code,
            self.friction,
            self.rolling,
            pk.phi,
            pk.grid_offset,
            pk.grid_dims,
            pk.grid_origin,
            pk.grid_spacing,
            g.cluster_xyz,
            g.cluster_area,
            pk.bounding_radius,
            g.cluster_start,
            g.cluster_centre,
            g.cluster_radius,
            g.cluster_node_start,
            g.cluster_nodes,
            g.node_spacing,
            *self.bands.arrays(),
            pk.sphere_radius,
            *bodies,
            *constants,
            w.normal,
            self.wall_offset,
            w.velocity,
            w.material,
            pairs.pair_i,
            pair_j,
            pairs.pair_skip,
            *clusters,
            self.params,
            *springs,
            *outputs,
            pairs.scratch_i,
            pairs.scratch_f,
            pairs.scratch_claim,
            records,
            n_records,
            float(spring_dt),
            self.margin,
            self.link,
            self.w_reg,
            self.refine,
        )

    def contact_loop(self, spring_dt: float | None = None) -> None:
        """One call of the contact loop on the current pairs, skip mask and springs, into
        :attr:`pairs` (forces are not reduced; benchmarks time this).

        ``spring_dt`` defaults to the time step.
        """
        spring_dt = self.dt if spring_dt is None else float(spring_dt)
        pairs = self.pairs
        n_pairs = pairs.n
        springs = (pairs.hist_key, pairs.hist_xi, pairs.hist_pt)
        outputs = (
            pairs.hk_out,
            pairs.hx_out,
            pairs.hp_out,
            pairs.out_f,
            pairs.out_ti,
            pairs.out_tj,
            pairs.out_e,
            pairs.out_gap,
            pairs.out_status,
        )
        self._kernel(n_pairs)(
            *self._loop_arguments(
                springs, outputs, np.zeros((n_pairs, 0, C.N_RECORD)), np.zeros(n_pairs, np.int64), spring_dt
            )
        )
        self._spring_dt = spring_dt

    def contact_records(self, capacity: int = 4) -> dict:
        """Per-patch records of the last contact loop, recomputed exactly.

        The loop of the last force evaluation runs again on its own inputs (positions, the
        velocities it used, the springs it read, the skip mask), into fresh buffers, with patch
        records on: the records hold the very forces of that step, and the simulation is not
        changed.

        Parameters
        ----------
        capacity : int
            Records per pair to start with; grown as needed.

        Returns
        -------
        dict of arrays
            ``pair`` (R,) index into :attr:`pair_i` / :attr:`pair_j`; ``pair_i``, ``pair_j`` (R,);
            ``point`` (R, 3) contact point (m); ``normal`` (R, 3) unit normal along the force on
            ``i``; ``depth`` (R,) deepest node (m); ``normal_force`` (R,) (N); ``force`` (R, 3)
            total force of the patch on ``i`` (N). The patch forces of a pair add up to its force.
        """
        pairs = self.pairs
        n_pairs = pairs.n
        capacity = max(1, int(capacity))
        springs = pairs.previous_springs()
        while True:
            k = springs[0].shape[1]
            outputs = (
                np.full((n_pairs, k), -1, np.int64),
                np.zeros((n_pairs, k, 3)),
                np.zeros((n_pairs, k, 3)),
                np.zeros((n_pairs, 3)),
                np.zeros((n_pairs, 3)),
                np.zeros((n_pairs, 3)),
                np.zeros((n_pairs, C.N_ENERGY)),
                pairs.out_gap.copy(),
                np.zeros(n_pairs, np.int64),
            )
            records = np.zeros((n_pairs, capacity, C.N_RECORD))
            count = np.zeros(n_pairs, np.int64)
            co = self.coherence  # the rerun must leave the cluster memory as the step left it
            clusters = co.cluster_memory(copy=True) if co is not None else None
            self._kernel(n_pairs)(*self._loop_arguments(springs, outputs, records, count, self._spring_dt, clusters))
            if not len(count) or count.max() <= capacity:
                break
            capacity = int(count.max())
        return unpack_records(records, count, pairs.pair_i, pairs.pair_j)

    def _rates(self):
        t = self.totals
        cell = self._cell_power() if self.cell is not None else 0.0
        return np.array([t[C.E_PDAMP], t[C.E_PTAN], t[C.E_PROLL], t[C.E_PWALL], cell])

    def _stored_total(self) -> float:
        st = self.state
        return (
            kinetic_energy(st.mass, st.velocity)
            + rotational_energy(st.angular_momentum, st.inertia)
            + gravitational_energy(st.mass, st.position, self.gravity)
            + self.totals[C.E_UN]
            + self.totals[C.E_UT]
        )

    def _stored_scale(self) -> float:
        st = self.state
        return (
            kinetic_energy(st.mass, st.velocity)
            + rotational_energy(st.angular_momentum, st.inertia)
            + abs(self.totals[C.E_UN])
        )

    def _check_initial_overlaps(self):
        if len(self.pairs.out_e) == 0:
            return
        depth = self.pairs.out_e[:, C.E_DEPTH]
        rmin = np.minimum(
            self.radius[self.pair_i],
            np.where(self.pair_j < self.state.n, self.radius[np.minimum(self.pair_j, self.state.n - 1)], np.inf),
        )
        ratio = depth / rmin
        p = int(np.argmax(ratio))
        if ratio[p] > self.scene.options.overlap_tolerance:
            j = int(self.pair_j[p])
            other = f"particles[{j}]" if j < self.state.n else f"walls[{int(self.walls.owner[j - self.state.n])}]"
            raise SceneError(
                f"particles[{int(self.pair_i[p])}] overlaps {other} by {depth[p]:.3g} m "
                f"({100 * ratio[p]:.1f}% of its bounding radius; tolerance "
                f"{100 * self.scene.options.overlap_tolerance:.1f}%, options.overlap_tolerance)"
            )

    # ------------------------------------------------------------------ stepping
    def step(self, n_steps: int = 1) -> None:
        """Advance ``n_steps`` steps (see :meth:`run` for the order of operations)."""
        st, dt = self.state, self.dt
        for _ in range(int(n_steps)):
            kick(st.velocity, st.angular_momentum, st.quaternion, self.force, self.torque, self.inv_mass, 0.5 * dt)
            drift(st.position, st.quaternion, st.angular_momentum, st.velocity, self.inv_inertia, dt)
            lattice = 0.0
            if self.cell is not None:
                self.cell.advance(dt)
                lattice = self.cell.lattice_change()
            self.step_count += 1
            self.time = self.step_count * dt
            if self.walls.n:
                self.wall_offset[:] = self.walls.offset(self.time)
                if self.box is not None:
                    planes = self.box.planes
                    self.box.advance(self.walls.velocity[planes], self.walls.normal[planes], dt)
                    self.wall_offset[planes] = self.box.offset
            if self.coherence is not None:
                self.coherence.advance(st.position, st.quaternion)
            self._mark("integration")
            if self.neighbours.needs_rebuild(st.position, self.wall_offset if self.walls.n else None, lattice):
                self._mark("neighbour-list test")
                self.rebuild_neighbours()
                self._mark("neighbour-list rebuild")
            else:
                self._mark("neighbour-list test")
            self.compute_forces(spring_dt=dt)
            kick(st.velocity, st.angular_momentum, st.quaternion, self.force, self.torque, self.inv_mass, 0.5 * dt)
            self._mark("integration")
            self.ledger.advance(self._rates(), dt)
            self._mark("energy ledger")
            if self.servo is not None:
                self._control_cell()
                self._mark("cell servo")
            if self.box is not None:
                self._control_box()
                self._mark("box servo")
            self._check_stability()
            self._mark("stability check")

    def _mark(self, stage: str) -> None:
        """End of a stage of the step: tell :attr:`profiler` (a callable of the stage name), if set."""
        if self.profiler is not None:
            self.profiler(stage)

    def _check_stability(self):
        st = self.state
        if not (
            np.isfinite(st.velocity).all() and np.isfinite(st.angular_momentum).all() and np.isfinite(st.position).all()
        ):
            bad = np.nonzero(
                ~(
                    np.isfinite(st.velocity).all(1)
                    & np.isfinite(st.position).all(1)
                    & np.isfinite(st.angular_momentum).all(1)
                )
            )[0]
            raise SimulationError(
                f"step {self.step_count} (t = {self.time:.6g} s): non-finite state of particles "
                f"{bad[:10].tolist()}; the run is unstable: reduce time_step.safety (now dt = t_c/"
                f"{self.t_c / self.dt:.0f}) or the stiffness"
            )
        if len(self.pairs.out_e):
            depth = self.pairs.out_e[:, C.E_DEPTH]
            p = int(np.argmax(depth))
            i = int(self.pair_i[p])
            if depth[p] > 0.5 * self.radius[i]:
                raise SimulationError(
                    f"step {self.step_count} (t = {self.time:.6g} s): particle {i} penetrates "
                    f"{'particle' if self.pair_j[p] < st.n else 'wall plane'} "
                    f"{int(self.pair_j[p]) if self.pair_j[p] < st.n else int(self.pair_j[p] - st.n)} by "
                    f"{depth[p]:.3g} m, half its bounding radius: the contacts are too soft for the loads or "
                    "the impact too fast; increase kn or reduce the time step"
                )

    def run(self, duration: float | None = None, callback=None, max_wall_seconds: float = math.inf) -> RunResult:
        """Advance the simulation by ``duration`` (default ``scene.duration``).

        Order of operations in one step of length dt (velocity Verlet):

        1. half kick: ``v += dt/2 F/m``, ``L_body += dt/2 R^T tau`` with the forces of the
           previous step;
        2. drift: ``x += dt v``; the orientation and body angular momentum follow the free-rotor
           splitting ``R3(dt/2) R2(dt/2) R1(dt) R2(dt/2) R3(dt/2)`` (:mod:`lsdem.engine.integrate`);
        3. time and wall offsets advance to ``t + dt``, a periodic cell to ``(I + L dt) h``;
           each particle's path (``|dx| + R theta``,
           :mod:`lsdem.engine.coherence`) grows by the step's motion;
        4. the neighbour list is rebuilt if anything moved more than ``skin / 2`` (springs of
           pairs that stay listed, and the gaps of their last checks, are carried over; in a
           periodic cell the grains are first wrapped into it and a tilted cell reduced);
        5. forces at the new positions: pairs proven apart since their last check are skipped,
           then the contact surrogate, if any, skips the pairs it calls safe (:mod:`lsdem.learned.gate`);
           contact loop over the others (parallel, per pair), fixed-order reduction, gravity. Damping and viscous friction use the predicted end-of-step
           velocity ``v + dt/2 F_old/m``; spring increments use the half-step velocity;
        6. half kick with the new forces;
        7. energy ledger: dissipation, wall and cell work by the trapezoidal rule; the stress
           servo of a periodic cell sets the velocity gradient of the next step from the stress
           now (:mod:`lsdem.engine.servo`), and the grains follow its change;
        8. stability check (non-finite state, penetration beyond half a grain), outputs and
           checkpoints at their intervals.

        Parameters
        ----------
        duration : float, optional
        callback : callable, optional
            ``callback(simulation)`` after every output frame.
        max_wall_seconds : float
            Stop early (``RunResult.stopped_by == "wall_clock"``) once the call has taken this much
            wall time, checked every :data:`WALL_CHECK_STEPS` steps, so that a scene whose step is
            absurdly small cannot run on past its cap.

        Returns
        -------
        RunResult
        """
        from .output import Recorder

        duration = self.scene.duration if duration is None else float(duration)
        if not (math.isfinite(duration) and duration >= 0):
            raise SimulationError(f"duration must be >= 0; got {duration}")
        # steps to the requested end time, carrying the fraction of a step that the last call
        # rounded away: run(a) then run(b) takes the steps of run(a + b)
        start_time = self._target_time if abs(self._target_time - self.time) < self.dt else self.time
        self._target_time = start_time + duration
        n_steps = max(int(round(self._target_time / self.dt)) - self.step_count, 0)
        rec = Recorder(self, duration)
        start = self.step_count
        wall0, stopped_by = time.perf_counter(), "duration"
        try:
            with rec.progress(n_steps) as advance:
                done = 0
                while done < n_steps:
                    chunk = min(rec.steps_to_next(), n_steps - done, WALL_CHECK_STEPS)
                    self.step(chunk)
                    done += chunk
                    advance(chunk)
                    if rec.due():
                        rec.record()
                        if callback is not None:
                            callback(self)
                    if done < n_steps and time.perf_counter() - wall0 > max_wall_seconds:
                        stopped_by = "wall_clock"
                        break
            rec.finish()
        except BaseException:
            rec.abort()
            raise
        return RunResult(
            steps=self.step_count - start,
            time=self.time,
            dt=self.dt,
            energy=self.energy(),
            neighbour_builds=self.neighbours.builds,
            max_depth=self.max_depth(),
            surrogate=self.gate.report() if self.gate is not None else None,
            stopped_by=stopped_by,
        )

    # ------------------------------------------------------------------ diagnostics
    def energy(self) -> EnergyReport:
        """Energy ledger now."""
        st = self.state
        return self.ledger.report(
            kinetic_energy(st.mass, st.velocity),
            rotational_energy(st.angular_momentum, st.inertia),
            gravitational_energy(st.mass, st.position, self.gravity),
            float(self.totals[C.E_UN]),
            float(self.totals[C.E_UT]),
        )

    def max_depth(self) -> float:
        """Largest penetration depth over all contacts (m)."""
        return float(self.pairs.out_e[:, C.E_DEPTH].max()) if len(self.pairs.out_e) else 0.0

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
        sel = self.pairs.out_e[:, C.E_PATCHES] > 0
        return {
            "pair_i": self.pair_i[sel].copy(),
            "pair_j": self.pair_j[sel].copy(),
            "force": self.pairs.out_f[sel].copy(),
            "depth": self.pairs.out_e[sel, C.E_DEPTH].copy(),
            "patches": self.pairs.out_e[sel, C.E_PATCHES].astype(np.int64),
        }

    def contact_count(self) -> int:
        """Number of contact patches now."""
        return int(self.pairs.out_e[:, C.E_PATCHES].sum()) if len(self.pairs.out_e) else 0

    # ------------------------------------------------------------------ checkpoints
    def checkpoint_arrays(self) -> dict:
        """Everything a restart needs to continue bit for bit, as arrays and scalars.

        Returns
        -------
        dict
            ``state/<field>`` (position, quaternion, velocity, angular momentum), ``force``,
            ``torque``, ``wall_offset``, ``totals``, the per-pair arrays (``pairs/<name>``,
            :meth:`PairArrays.to_arrays`), the neighbour list's reference positions, the energy
            ledger, and the scalars ``step_count``, ``time``, ``dt``, ``n_particles``, ``builds``,
            ``speed_warned``, ``spring_dt``.
        """
        st, nb_ = self.state, self.neighbours
        out = {f"state/{k}": getattr(st, k) for k in ("position", "quaternion", "velocity", "angular_momentum")}
        out.update(
            force=self.force,
            torque=self.torque,
            wall_offset=self.wall_offset,
            totals=self.totals,
            neighbour_reference=nb_.reference,
            ledger=self.ledger.to_array(),
        )
        if nb_.wall_reference is not None:
            out["neighbour_wall_reference"] = nb_.wall_reference
        out.update({f"pairs/{k}": v for k, v in self.pairs.to_arrays().items()})
        if self.cell is not None:
            out.update({f"cell/{k}": v for k, v in self.cell.to_arrays().items()})
            out["cell/pair_image"] = self.bodies.pair_image
            if self.servo is not None:
                out.update({f"servo/{k}": v for k, v in self.servo.to_arrays().items()})
        if self.box is not None:
            out.update({f"box/{k}": v for k, v in self.box.to_arrays().items()})
        out.update(
            fingerprint=self.fingerprint(),
            step_count=self.step_count,
            time=self.time,
            target_time=self._target_time,
            dt=self.dt,
            n_particles=self.state.n,
            builds=nb_.builds,
            speed_warned=self._speed_warned,
            spring_dt=self._spring_dt,
        )
        return out

    def fingerprint(self) -> str:
        """A digest of what a checkpoint must belong to: the material-pair parameters, each
        particle's shape and material, and the shapes' volumes, radii and node counts."""
        import hashlib

        digest = hashlib.sha256()
        pk, st = self.packed, self.state
        for array in (self.params, st.shape_id, st.material_id, pk.volume, pk.bounding_radius, pk.node_start):
            digest.update(np.ascontiguousarray(array).tobytes())
        return digest.hexdigest()[:32]

    def restore(self, data: dict) -> None:
        """Continue from :meth:`checkpoint_arrays` of a simulation of the same scene and library.

        Pair memories of the coherence proof and of a surrogate gate start afresh (both only
        skip work, so the forces are unchanged).

        Raises
        ------
        SimulationError
            When the particle count or the time step differ from this simulation's.
        """
        if int(data["n_particles"]) != self.state.n:
            raise SimulationError(f"checkpoint has {int(data['n_particles'])} particles, the scene {self.state.n}")
        stored = data.get("fingerprint")
        if stored is not None and (stored.decode() if isinstance(stored, bytes) else str(stored)) != self.fingerprint():
            raise SimulationError(
                "checkpoint belongs to another scene or library: the materials, the contact parameters or the "
                "shapes of its particles differ from this simulation's"
            )
        if float(data["dt"]) != self.dt:
            raise SimulationError(f"checkpoint dt {float(data['dt'])} differs from the scene's {self.dt}")
        for k in ("position", "quaternion", "velocity", "angular_momentum"):
            getattr(self.state, k)[:] = data[f"state/{k}"]
        self.force[:] = data["force"]
        self.torque[:] = data["torque"]
        self.wall_offset[:] = data["wall_offset"]
        self.totals[:] = data["totals"]
        self.pairs.from_arrays({k[len("pairs/") :]: v for k, v in data.items() if k.startswith("pairs/")})
        nb_ = self.neighbours
        nb_.pair_i, nb_.pair_j = self.pairs.pair_i, self.pairs.pair_j
        nb_.reference, nb_.wall_reference = data["neighbour_reference"], data.get("neighbour_wall_reference")
        nb_.builds = int(data["builds"])
        if self.cell is not None:
            if "cell/h" not in data:
                raise SimulationError("checkpoint has no periodic cell, the scene has one")
            self.cell.from_arrays({k[len("cell/") :]: v for k, v in data.items() if k.startswith("cell/")})
            nb_.image = np.asarray(data["cell/pair_image"], np.int64).reshape(-1, 3)
            self.bodies = PeriodicBodies(self.pairs.pair_j, nb_.image, self.state.n)
            self.bodies.set_constants(self.state.shape_id, self.state.material_id, self.state.mass)
            if self.servo is not None and "servo/reached" in data:
                self.servo.from_arrays({k[len("servo/") :]: v for k, v in data.items() if k.startswith("servo/")})
        if self.box is not None:
            if "box/offset" not in data:
                raise SimulationError("checkpoint has no loaded box, the scene has one")
            self.box.from_arrays({k[len("box/") :]: v for k, v in data.items() if k.startswith("box/")})
            self.walls.velocity[self.box.planes] = self.box.face_velocities()
        self.step_count = int(data["step_count"])
        self.time = float(data["time"])
        self._target_time = float(data.get("target_time", self.time))
        self._speed_warned = bool(data["speed_warned"])
        self._spring_dt = float(data.get("spring_dt", self.dt))
        self.ledger = EnergyLedger.from_array(data["ledger"])
        if self.coherence is not None:
            self.coherence = self._new_coherence()
            self.coherence.reset(self.pairs.n)
            self.coherence.lay_out_clusters(self.pairs.pair_i, self.pairs.pair_j)
        if self.gate is not None:
            self.gate.reset(self.pairs.n)

    def save_checkpoint(self, path):
        """Write everything needed to continue bit for bit (:func:`lsdem.engine.output.save_checkpoint`)."""
        from .output import save_checkpoint

        return save_checkpoint(self, path)

    @classmethod
    def from_checkpoint(
        cls, path, scene: Scene, packed: PackedLibrary, quiet: bool = True, parallel: bool | None = None
    ) -> Simulation:
        """Continue a simulation from a checkpoint written by :meth:`save_checkpoint`."""
        from .output import load_checkpoint

        return cls(scene, packed, quiet=quiet, parallel=parallel, checkpoint=load_checkpoint(path))
