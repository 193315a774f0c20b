"""Stability checks of a scene before it runs: what would make the run wrong, and the fix.

:func:`preflight` returns a list of :class:`Finding`, each naming the scene field at fault, with
the numbers that triggered it and the change that removes it:

- ``dt``: the time step against the collision time ``t_c`` of the stiffest, lightest pair (eq. 6,
  :func:`lsdem.engine.timestep.collision_time_scale`): an error above ``t_c / 2`` (unstable), a
  warning above ``t_c / 10`` (restitution and energy errors of several per cent), with the
  restitution error the accuracy model expects;
- ``tunnelling_nodes``: the fastest expected approach speed ``v`` times ``dt`` against half the
  node spacing ``s`` (``sqrt`` of the mean node area, the smallest over the shapes in use): a
  contact then starts with nodes already deep inside the partner, its force jumps;
- ``tunnelling_thickness``: ``v dt`` against half the thinnest grain dimension (twice the
  largest inscribed radius of the thinnest shape, ``-min(phi)``): nodes may pass through a thin
  grain in a few steps without the force ever stopping them (an error);
- ``mass_ratio``: heaviest over lightest particle above :data:`MASS_RATIO_LIMIT`: the lightest
  sets the time step, so the heavy grains take ``sqrt(ratio)`` times more steps than they need;
- ``stiffness_ratio``: the stiffest over the softest material pair of one normal law above
  :data:`STIFFNESS_RATIO_LIMIT`: the stiffest sets the time step for all;
- ``refined_per_node``: ``options.contact_refinement`` with a per-node law (volumetric) in use:
  its refined force comes from a quadratic model of the overlap whose energy the force does not
  conserve (the model's curvature term is left out), so fast collisions gain or lose energy:
  the sample deposit's collapse without damping closes its energy balance to 42 % refined,
  0.05 % sampled (BENCHMARKS.md).

The fastest expected speed is the larger of the pair and wall approach speeds of
:func:`lsdem.engine.timestep.impact_velocity`: initial speeds (translation plus rotation times the
bounding radius), the speed of a fall through the height of the packing under gravity
``sqrt(2 |g| H)``, and the wall speeds. The fix for a tunnelling finding is the time step
``dt <= limit / v``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import SceneError
from ..shapes.packed import PackedLibrary
from .scene import Scene
from .state import build_state
from .walls import wall_planes

#: Heaviest over lightest particle mass above which a warning is given.
MASS_RATIO_LIMIT = 100.0
#: Stiffest over softest material-pair kn (one normal law) above which a warning is given.
STIFFNESS_RATIO_LIMIT = 100.0
#: t_c / dt below which the step is called coarse (warning), and unstable (error).
COARSE_STEPS = 10.0
UNSTABLE_STEPS = 2.0


@dataclass(frozen=True)
class Finding:
    """One pre-flight finding.

    Attributes
    ----------
    code : str
        ``dt``, ``tunnelling_nodes``, ``tunnelling_thickness``, ``mass_ratio``, ``stiffness_ratio`` or
        ``refined_per_node``.
    severity : {"warning", "error"}
    field : str
        The scene field at fault (e.g. ``time_step.safety``).
    message : str
        What is wrong, with the numbers.
    fix : str
        The change that removes it.
    values : dict
        The numbers behind the message.
    """

    code: str
    severity: str
    field: str
    message: str
    fix: str
    values: dict = field(default_factory=dict, compare=False)

    def __str__(self) -> str:
        return f"{self.severity}: {self.field}: {self.message}; fix: {self.fix}"


def node_spacing(packed: PackedLibrary, shape_ids) -> np.ndarray:
    """``sqrt(mean node area)`` of each shape in ``shape_ids`` (m), as the contact loop uses it."""
    return np.array(
        [math.sqrt(float(packed.node_areas[packed.node_start[s] : packed.node_start[s + 1]].mean())) for s in shape_ids]
    )


def thickness(packed: PackedLibrary, shape_ids) -> np.ndarray:
    """Thinnest dimension of each shape in ``shape_ids``: twice its largest inscribed radius,
    ``-2 min(phi)`` over its grid (m)."""
    out = []
    for s in shape_ids:
        lo = int(packed.grid_offset[s])
        out.append(-2.0 * float(packed.phi[lo : lo + int(np.prod(packed.grid_dims[s]))].min()))
    return np.array(out)


def preflight(scene: Scene, packed: PackedLibrary, *, simulation=None) -> list[Finding]:
    """Stability checks of ``scene`` on ``packed`` (module notes), without running it.

    Parameters
    ----------
    scene : Scene
    packed : PackedLibrary
    simulation : Simulation, optional
        A simulation built from them: its state, ``t_c`` and ``dt`` are used instead of being
        computed again.

    Returns
    -------
    list of Finding
        Empty for a scene with nothing to report.
    """
    from .timestep import collision_time_scale, impact_velocity

    if not isinstance(scene, Scene):
        raise SceneError(f"scene must be a Scene; got {type(scene).__name__}")
    if not isinstance(packed, PackedLibrary):
        raise SceneError(f"packed must be a PackedLibrary; got {type(packed).__name__}")
    table = scene.pair_table
    if simulation is not None:
        state, t_c, dt = simulation.state, float(simulation.t_c), float(simulation.dt)
        where = ""
    else:
        state = build_state(scene, packed)
        t_c, where = collision_time_scale(scene, packed, state, table)
        ts = scene.time_step
        dt = float(ts.dt) if ts.dt is not None else float(ts.safety * t_c)
    ts = scene.time_step
    dt_field = "time_step.dt" if ts.dt is not None else "time_step.safety"
    findings = []

    # ---- time step against the collision time
    if math.isfinite(t_c) and dt * COARSE_STEPS > t_c:
        steps = t_c / dt
        severity = "error" if dt * UNSTABLE_STEPS > t_c else "warning"
        expected = _expected_restitution_error(packed, state, steps, scene.options.contact_refinement)
        pair = f" of material pair {where}" if where else ""
        message = (
            f"dt = {dt:.4g} s is t_c/{steps:.3g} of the collision time t_c = {t_c:.4g} s{pair} (eq. 6)"
            + ("; the integration is unstable" if severity == "error" else "")
            + (f"; expected restitution error {100 * expected:.2g} %" if expected is not None else "")
        )
        findings.append(
            Finding(
                "dt",
                severity,
                dt_field,
                message,
                f"time_step.safety = 0.04 (dt = t_c/25 = {t_c / 25:.4g} s) or time_step.dt <= "
                f"{t_c / COARSE_STEPS:.4g} s",
                {"dt": dt, "t_c": t_c, "steps_per_tc": steps},
            )
        )

    # ---- tunnelling
    walls = wall_planes(scene.walls, scene.material_index)
    radius = packed.bounding_radius[state.shape_id].astype(np.float64)
    v_pair, v_wall, height = impact_velocity(scene, state, radius, walls)
    speeds = ([v_pair] if state.n > 1 else []) + ([v_wall] if walls.n else [])
    used = np.unique(state.shape_id)
    if speeds:
        v = max(speeds)
        travel = v * dt

        def fix_of(limit, v=v):
            return f"time_step.dt <= {limit / v:.4g} s" + (
                f" (time_step.safety <= {limit / v / t_c:.3g})" if math.isfinite(t_c) else ""
            )

        origin = (
            f"fastest expected speed {v:.4g} m/s (initial speeds, a fall of {height:.4g} m under gravity, wall speeds)"
        )
        limits = (
            (
                "tunnelling_thickness",
                "error",
                thickness(packed, used),
                "thickness",
                "the thinnest grain dimension",
                "nodes may pass through grains",
            ),
            (
                "tunnelling_nodes",
                "warning",
                node_spacing(packed, used),
                "node_spacing",
                "the node spacing",
                "contacts start deep and their forces jump",
            ),
        )
        for code, severity, sizes, key, what, consequence in limits:
            size, shape = float(sizes.min()), int(used[np.argmin(sizes)])
            if travel > 0.5 * size:
                findings.append(
                    Finding(
                        code,
                        severity,
                        dt_field,
                        f"{origin} moves {travel:.4g} m per step (dt = {dt:.4g} s), more than half {what} "
                        f"{size:.4g} m (shape {shape}): {consequence}",
                        fix_of(0.5 * size),
                        {"speed": v, "dt": dt, "travel": travel, key: size, "shape": shape},
                    )
                )

    # ---- mass ratio
    heavy, light = int(np.argmax(state.mass)), int(np.argmin(state.mass))
    ratio = float(state.mass[heavy] / state.mass[light])
    if ratio > MASS_RATIO_LIMIT:
        findings.append(
            Finding(
                "mass_ratio",
                "warning",
                f"particles[{light}]",
                f"mass ratio {ratio:.4g} between particles[{heavy}] ({state.mass[heavy]:.4g} kg) and particles[{light}] "
                f"({state.mass[light]:.4g} kg) exceeds {MASS_RATIO_LIMIT:g}: the lightest sets the time step, the "
                f"heaviest take {math.sqrt(ratio):.4g} times more steps than they need",
                f"leave out grains lighter than {state.mass[heavy] / MASS_RATIO_LIMIT:.4g} kg or give them a separate "
                "scene",
                {"ratio": ratio, "heavy": heavy, "light": light},
            )
        )

    # ---- stiffness ratio per normal law over the material pairs in use
    mats = np.unique(np.concatenate([state.material_id, walls.material.astype(np.int64)]))
    names = [m.name for m in scene.materials]
    kn_of = table.column("kn")
    for law in sorted({table.laws[a][b] for a in mats for b in mats}):
        pairs = [(a, b) for a in mats for b in mats if a <= b and table.laws[a][b] == law]
        kn = np.array([kn_of[a, b] for a, b in pairs])
        hi, lo = int(np.argmax(kn)), int(np.argmin(kn))
        ratio_k = float(kn[hi] / kn[lo])
        if ratio_k > STIFFNESS_RATIO_LIMIT:
            a, b = pairs[hi]
            c, d = pairs[lo]
            stiff = f"({names[a]}, {names[b]})"
            findings.append(
                Finding(
                    "stiffness_ratio",
                    "warning",
                    f"materials[{a}].kn" if a == b else f"material_pairs {stiff}.kn",
                    f"kn ratio {ratio_k:.4g} between material pairs {stiff} (kn = {kn[hi]:.4g}) and "
                    f"({names[c]}, {names[d]}) (kn = {kn[lo]:.4g}) exceeds {STIFFNESS_RATIO_LIMIT:g}: the stiffest "
                    f"pair sets the time step of all, {math.sqrt(ratio_k):.4g} times shorter than the softest needs",
                    f"lower kn of {stiff} towards {kn[lo] * STIFFNESS_RATIO_LIMIT:.4g} if its overlaps allow",
                    {"ratio": ratio_k, "stiff": stiff},
                )
            )

    # ---- a refined per-node law: no longer a potential
    per_node = table.column("per_node")
    refined = scene.options.contact_refinement > 0
    in_use = [(a, b) for a in mats for b in mats if a <= b and per_node[a, b] != 0.0] if refined else []
    if in_use:
        a, b = in_use[0]
        law = table.laws[a][b]
        findings.append(
            Finding(
                "refined_per_node",
                "warning",
                "options.contact_refinement",
                f"contact_refinement = {scene.options.contact_refinement} with the per-node law {law!r} of material "
                f"pair ({names[a]}, {names[b]}): its refined force is not the gradient of its energy, so fast "
                "collisions gain or lose energy (the sample deposit's collapse without damping: 42 % of its energy "
                "refined, 0.05 % sampled)",
                f"contact_refinement = 0 for the {law!r} law where the energy balance matters, or a per-patch "
                "law (linear, hertz)",
                {"law": law, "pair": (int(a), int(b))},
            )
        )
    return findings


def _expected_restitution_error(packed, state, steps_per_tc, refinement=0):
    from ..errors import LsdemError
    from .accuracy import expected_errors, library_resolution

    try:
        cells, nodes = library_resolution(packed, state.shape_id)
        return expected_errors(cells, nodes, steps_per_tc, refinement=refinement).errors["restitution"]
    except LsdemError:
        return None


def warn(findings: list[Finding], skip=(), stacklevel: int = 3) -> list[Finding]:
    """Emit every finding (except the codes in ``skip``) as a RuntimeWarning with its fix."""
    for f in findings:
        if f.code not in skip:
            warnings.warn(f"{f.field}: {f.message}; fix: {f.fix}", RuntimeWarning, stacklevel=stacklevel)
    return findings
