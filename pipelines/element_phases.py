"""The element tests: a specimen in a periodic cell, consolidated under a pressure, then sheared.

Kinds (templates ``pipelines/scenes/triaxial.toml`` and ``simple_shear.toml``, every key with its
meaning there):

- **triaxial**: isotropic consolidation to ``pressure``, then axial compression along z at a
  constant logarithmic strain rate with both lateral stresses held at ``pressure`` by the cell's
  servo (:mod:`lsdem.engine.servo`), to ``axial_strain``;
- **simple_shear**: consolidation, then shear ``gamma`` in the x-z plane (the top of the cell moving
  towards +x) at a constant rate, with the normal stress on the z planes held at ``pressure`` and
  the x and y lengths fixed.

Rules for the "auto" values (D50 the median volume-equivalent diameter, rho the grain density,
p the pressure):

- **specimen**: ``count`` grains drawn uniformly from the library, every shape once when it has
  at least that many (with ``spheres``: analytic spheres of its shapes' volume-equivalent
  diameters instead, :func:`specimen_library`), placed without overlap (of any image) in a cubic
  cell at the solid fraction ``initial_fraction``, or lower where the grains' bounding spheres
  would fill more than :data:`pipelines.builders.PLACEMENT_FILL` of the cell (elongated grains);
- **kn**: from the stiffness number ``kappa``: two D50 spheres under the material's normal law
  carry the force ``p D50^2`` at an overlap of ``D50 / kappa`` (:func:`pipelines.builders.law_stiffness`;
  ``kappa = kn / (p D50)`` for the linear law), so contacts overlap by about ``1 / kappa`` of a
  diameter at the test pressure;
- **rate**: from the inertial number, ``rate = I sqrt(p / rho) / D50`` (axial strain rate, or
  shear rate); the consolidation runs at ``consolidation_inertial_number`` (its end state only
  matters), the shear at ``inertial_number`` (quasi-static at 1e-3 and below);
- **dense or loose**: the friction of the consolidation (``consolidation_friction``: 0 packs
  densest, the test's own friction loosest, and ``consolidation_rolling_friction``, 0 by default,
  for a material with rolling resistance), the test then runs with the material's.

Every frame records the element measures (:func:`element_measures`); the summary of the test
(peak and critical-state friction angles, dilatancy at the peak, :func:`lsdem.analysis.element_test_summary`)
goes into ``simulation.json``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

import lsdem
from lsdem.analysis import (
    cell_strain,
    contact_data,
    coordination,
    element_test_summary,
    fabric_anisotropy,
    fabric_tensor,
    inertial_number,
    love_weber_stress,
    sliding_fraction,
    stress_invariants,
    stress_ratio,
)
from lsdem.engine.broadphase import default_skin
from lsdem.engine.cell import Cell, Servo
from lsdem.values import integer

from . import builders as B
from .errors import PipelineError
from .phases import PhaseResult, run_phase
from .scene_phases import make_sim

#: ``[specimen]`` of the element tests.
SPECIMEN = {
    "count": "auto",
    "initial_fraction": 0.15,
    "seed": 0,
    "stiffness_number": 1000.0,
    "spheres": False,
    "boundary": "periodic",
}
#: ``specimen.boundary`` values: a periodic cell, or a box of rigid frictionless walls.
BOUNDARIES = ("periodic", "walls")
#: Name of the walls' material (the grains' with no friction) in a wall-bounded test.
WALL_MATERIAL = "wall"
#: ``[consolidation]``.
CONSOLIDATION = {
    "pressure": 1e5,
    "consolidation_friction": 0.0,
    "consolidation_rolling_friction": 0.0,
    "consolidation_inertial_number": 0.02,
    "tolerance": 0.02,
    "max_time": "auto",
    "frames": 40,
    "max_wall_seconds": 1800.0,
}
#: ``[triaxial]``.
TRIAXIAL = {"axial_strain": 0.3, "inertial_number": 1e-3, "frames": 150, "max_wall_seconds": 7200.0}
#: ``[simple_shear]``.
SIMPLE_SHEAR = {"shear_strain": 0.5, "inertial_number": 1e-3, "frames": 150, "max_wall_seconds": 7200.0}
#: Grains of an "auto" specimen.
AUTO_COUNT = 500
#: Solid fraction beyond which no consolidated specimen is expected (frictionless irregular grains
#: reach about 0.72), for the check that the consolidated cell is wide enough.
DENSEST = 0.75


#: File of the specimen's library in the run folder when it is not the scene's (``spheres``).
SPECIMEN_LIBRARY = "specimen_library.h5"


def specimen_library(spec, library):
    """The library the specimen is drawn from: the scene's, or with ``specimen.spheres`` analytic
    spheres (:meth:`lsdem.Shape.sphere`) of its shapes' volume-equivalent diameters, in the same
    order, so that the same test on the same size distribution shows what shape does."""
    spheres = spec.sections["specimen"]["spheres"]
    if not isinstance(spheres, bool):
        raise PipelineError(f"{spec.source}: specimen.spheres must be true or false; got {spheres!r}")
    if not spheres:
        return library
    diameters = (6.0 * library.packed.volume / math.pi) ** (1.0 / 3.0)
    shapes = [
        lsdem.Shape.sphere(0.5 * float(d), name=f"sphere of {s.name or k}")
        for k, (d, s) in enumerate(zip(diameters, library.shapes))
    ]
    return lsdem.ParticleLibrary(
        shapes, provenance={"source": "analytic spheres of the volume-equivalent diameters", "of": library.provenance}
    )


def cell_layout(library, spec, sc: B.Scales) -> B.Layout:
    """The loose specimen in a cubic periodic cell (module rules)."""
    sp = spec.sections["specimen"]
    packed = library.packed
    n_shapes = len(library)
    count = (
        AUTO_COUNT
        if sp["count"] == "auto"
        else integer(sp["count"], f"{spec.source}: specimen.count", error=PipelineError)
    )
    walls = _walls(spec)
    if count < 2:
        raise PipelineError(f"{spec.source}: specimen.count must be at least 2; got {count}")
    fraction = float(sp["initial_fraction"])
    if not 0 < fraction < 0.3:
        raise PipelineError(f"{spec.source}: specimen.initial_fraction must lie in (0, 0.3); got {fraction}")
    rng = np.random.default_rng(int(sp["seed"]))
    ids = np.concatenate([rng.permutation(n_shapes)] * (count // n_shapes + 1))[:count]
    solid = float(packed.volume[ids].sum())
    spheres = float((4.0 / 3.0 * math.pi * packed.bounding_radius[ids] ** 3).sum())
    # random placement needs the bounding spheres to fill at most PLACEMENT_FILL of the cell
    width = max(solid / fraction, spheres / B.PLACEMENT_FILL) ** (1.0 / 3.0)
    fraction = solid / width**3
    # the consolidated cell, at the densest packing these grains could reach, must stay wider
    # than twice the pairing reach 2 R_max + skin
    radius = packed.bounding_radius[ids]
    reach = 2.0 * float(radius.max()) + default_skin(radius)
    dense = (solid / DENSEST) ** (1.0 / 3.0)
    if not walls and dense <= 2.2 * reach:
        needed = int(math.ceil(count * (2.2 * reach / dense) ** 3))
        raise PipelineError(
            f"{spec.source}: specimen.count = {count} grains make a consolidated cell about {dense:.3g} m wide, "
            f"too narrow for twice the pairing reach of the largest grain ({reach:.3g} m): give "
            f"specimen.count = {needed} or more"
        )
    try:
        parts = lsdem.place_random(
            packed.bounding_radius,
            count,
            (0.0, 0.0, 0.0),
            (width,) * 3,
            seed=int(sp["seed"]),
            material=B.MATERIAL,
            cell=None if walls else Cell.box((width,) * 3),
            shape_ids=ids,
        )
    except lsdem.SceneError as exc:
        raise PipelineError(f"{spec.source}: specimen: {exc}; lower specimen.initial_fraction") from None
    notes = {"count": count, "cell_width": width, "initial_fraction": fraction, "solid_volume": solid}
    return B.Layout(parts, np.zeros(3), np.full(3, width), 0.0, width / sc.d50, notes)


def stiffness(spec, sc: B.Scales) -> tuple[float, str]:
    """kn of an element test: the given one, or from the stiffness number (module rules)."""
    if spec.material.get("kn", "auto") != "auto":
        return float(spec.material["kn"]), "given"
    kappa = float(spec.sections["specimen"]["stiffness_number"])
    p = float(spec.sections["consolidation"]["pressure"])
    law = spec.material.get("normal_law", "linear")
    try:  # two D50 spheres carry p D50^2 at an overlap of D50 / kappa (linear: kn = kappa p D50)
        kn = B.law_stiffness(law, sc.d50, sc.d50 / kappa, force=p * sc.d50**2)
    except (PipelineError, lsdem.SceneError) as exc:
        raise PipelineError(f"{spec.source}: {exc}") from None
    return kn, f"stiffness number {kappa:g}: two D50 spheres overlap by {1 / kappa:.2g} D50 at p"


def _density(spec) -> float:
    return float(spec.material.get("density", 2650.0))


def _rate(inertial: float, pressure: float, density: float, d50: float) -> float:
    return inertial * math.sqrt(pressure / density) / d50


#: Largest overlap accepted at the start of a phase that continues a simulated specimen, as a
#: fraction of the smaller bounding radius: its overlaps are those of its contact forces.
CONTINUED_OVERLAP = 0.25


def _walls(spec) -> bool:
    """Whether the specimen is bounded by walls (``specimen.boundary``)."""
    boundary = spec.sections["specimen"]["boundary"]
    if boundary not in BOUNDARIES:
        raise PipelineError(f"{spec.source}: specimen.boundary must be one of {list(BOUNDARIES)}; got {boundary!r}")
    return boundary == "walls"


def cell_scene(
    setup, particles, frame, friction, rolling_friction, loading: dict, servo: Servo, continued: bool = False
) -> lsdem.Scene:
    """The scene of an element-test phase: the setup's material with ``friction`` and
    ``rolling_friction``, no gravity, and the boundary ``frame`` with its ``loading``
    (``stress`` targets, and the prescribed ``rate`` (3, 3), 1/s): a periodic cell of matrix
    ``frame`` deforming with the velocity gradient ``rate``, or (``specimen.boundary = "walls"``)
    a box ``frame = (lower, upper)`` of frictionless walls whose widths change at the diagonal of
    ``rate`` (:mod:`lsdem.engine.loaded_box`); ``continued``: the particles are a simulated
    specimen (:data:`CONTINUED_OVERLAP`)."""
    mat = B.material(setup.spec, setup.material.kn, friction=friction, rolling_friction=rolling_friction)
    rate, stress = np.asarray(loading.get("rate", np.zeros((3, 3))), dtype=np.float64), loading.get("stress", {})
    options = setup.options(CONTINUED_OVERLAP if continued else None)
    common = {"gravity": (0.0, 0.0, 0.0), "time_step": lsdem.TimeStep(safety=setup.safety), "options": options}
    if not _walls(setup.spec):
        cell = Cell(frame, velocity_gradient=rate, stress=stress, servo=servo)
        return lsdem.Scene(particles, materials=(mat,), cell=cell, **common)
    wall_mat = dataclasses.replace(mat, name=WALL_MATERIAL, friction=0.0, rolling_friction=0.0)
    lower, upper = frame
    box = lsdem.Wall(
        "box",
        WALL_MATERIAL,
        lower=tuple(lower),
        upper=tuple(upper),
        strain_rate=tuple(np.diag(rate)),
        stress=stress,
        servo=servo,
    )
    return lsdem.Scene(particles, materials=(mat, wall_mat), walls=(box,), **common)


def _frame(sim):
    """The boundary of an element test now: the cell matrix, or the box corners."""
    return sim.cell.h.copy() if sim.cell is not None else (sim.box.lower, sim.box.upper)


def _matrix(sim) -> np.ndarray:
    """The cell matrix, or ``diag(widths)`` of the box: the strains of both come from it."""
    return sim.cell.h.copy() if sim.cell is not None else np.diag(sim.box.widths)


def _servo(sim):
    return sim.servo if sim.cell is not None else sim.box.servo


def consolidation_scene(setup) -> lsdem.Scene:
    """The scene the consolidation starts with (also what ``lsdem check`` checks)."""
    con = setup.spec.sections["consolidation"]
    p = float(con["pressure"])
    servo = Servo(max_inertial_number=float(con["consolidation_inertial_number"]), tolerance=float(con["tolerance"]))
    width = float(setup.layout.upper[0])
    loading = {"stress": {"xx": p, "yy": p, "zz": p}}
    friction, rolling = float(con["consolidation_friction"]), float(con["consolidation_rolling_friction"])
    frame = (np.zeros(3), np.full(3, width)) if _walls(setup.spec) else np.diag([width] * 3)
    return cell_scene(setup, setup.layout.particles, frame, friction, rolling, loading, servo)


def element_measures(sim, h0, test: str, rate: float, d50: float, density: float, friction: float) -> dict:
    """The measures of one frame of an element test (all SI, compression positive).

    ``stress_xx`` ... ``stress_yz`` (Pa, Love-Weber with the kinetic part,
    :meth:`lsdem.Simulation.stress`; in a wall box the Love-Weber stress of the grains with their
    wall contacts over the box volume, and ``boundary_xx``, ``boundary_yy``, ``boundary_zz`` the
    normal forces on the faces over their areas, :meth:`lsdem.Simulation.boundary_stress`, equal
    to the former in equilibrium), ``p``, ``q``, ``ratio`` (q/p or tau/sigma_n), strains from
    the cell (or box) since ``h0`` (``axial`` = eps_zz, ``volumetric``, ``deviatoric``, ``shear``
    gamma), ``packing_fraction`` (solid over cell volume), ``coordination`` (contacts per grain) and
    ``mechanical_coordination`` (without rattlers), ``fabric_anisotropy`` (of the contact normals),
    ``sliding_fraction`` (contacts at the Coulomb limit), ``inertial_number`` (at the loading rate
    and the pressure now), ``servo_error`` (largest relative error of a controlled stress).
    """
    data = contact_data(sim)
    if sim.cell is not None:
        sigma, volume = sim.stress(), sim.cell.volume
    else:
        volume = sim.box.volume
        sigma = love_weber_stress(data["force"], data["branch"], volume)
    inv = stress_invariants(sigma)
    strain = cell_strain(h0, _matrix(sim))
    row = {f"stress_{'xyz'[a]}{'xyz'[b]}": float(0.5 * (sigma[a, b] + sigma[b, a])) for a, b in _PAIRS}
    if sim.cell is None:
        row.update({f"boundary_{a}": float(v) for a, v in zip(("xx", "yy", "zz"), sim.boundary_stress())})
    row.update(p=inv["p"], q=inv["q"], ratio=float(stress_ratio(sigma, test)))
    row.update(
        axial=float(strain["strain"][2, 2]),
        volumetric=float(strain["volumetric"]),
        deviatoric=float(strain["deviatoric"]),
        shear=float(strain["shear"]),
    )
    st = sim.state
    row["packing_fraction"] = float(sim.packed.volume[st.shape_id].sum() / volume)
    contacts = sim.contacts()
    row["coordination"] = coordination(contacts, st.n)["mean"]
    row["mechanical_coordination"] = coordination(contacts, st.n, exclude_rattlers=True)["mean"]
    grains = ~data["wall"]
    if np.count_nonzero(grains) >= 3:
        row["fabric_anisotropy"] = fabric_anisotropy(fabric_tensor(data["normal"][grains]))["anisotropy"]
        row["sliding_fraction"] = (
            float(sliding_fraction(data["tangential_force"][grains], data["normal_force"][grains], friction))
            if friction > 0
            else float("nan")  # without friction every contact is at its (zero) limit
        )
    else:
        row["fabric_anisotropy"] = row["sliding_fraction"] = float("nan")
    if not rate:
        row["inertial_number"] = 0.0
    elif inv["p"] >= 0.0:  # p = 0, no contact at this frame: inf, an unconfined flow
        row["inertial_number"] = float(inertial_number(rate, d50, inv["p"], density))
    else:  # a net tension (not a granular state)
        row["inertial_number"] = float("nan")
    servo = _servo(sim)
    status = servo.status() if servo is not None else {}
    row["servo_error"] = max((v["error"] for v in status.values()), default=0.0)
    return row


_PAIRS = ((0, 0), (1, 1), (2, 2), (1, 2), (0, 2), (0, 1))


def _consolidated_rule(tolerance: float, consecutive: int = 2):
    """Stop when every controlled stress has been reached and is within ``tolerance`` for
    ``consecutive`` frames."""
    count = [0]

    def stop(sim, row):
        status = _servo(sim).status()
        ok = all(v["reached"] and v["error"] < tolerance for v in status.values())
        count[0] = count[0] + 1 if ok else 0
        return count[0] >= consecutive

    return stop


def consolidate(run) -> PhaseResult:
    """Isotropic consolidation of the loose specimen to the pressure, by the servo of the cell
    (or of the wall box)."""
    s, spec, reporter = run.setup, run.spec, run.reporter
    con = spec.sections["consolidation"]
    p = float(con["pressure"])
    density = _density(spec)
    d50 = s.scales.d50
    inertial = float(con["consolidation_inertial_number"])
    friction = float(con["consolidation_friction"])
    rolling = float(con["consolidation_rolling_friction"])
    sim = make_sim(consolidation_scene(s), s.library.packed, spec)
    rate = _rate(inertial, p, density, d50)
    fraction = float(s.layout.notes["initial_fraction"])
    # compaction from the initial fraction to about 0.6 at the capped rate, then settling (twice
    # as long between walls, which push the grains from the faces instead of moving them all)
    compaction = math.log(0.62 / fraction) / 3.0 / rate
    settling = 8.0 if sim.cell is None else 4.0
    max_time = settling * compaction if con["max_time"] == "auto" else float(con["max_time"])
    run.chosen["consolidation"] = {
        "pressure": p,
        "friction": friction,
        "rolling_friction": rolling,
        "boundary": spec.sections["specimen"]["boundary"],
        "servo": _servo(sim).describe(),
        "max_rate": rate,
        "max_time": max_time,
    }
    also = f", rolling friction {rolling:g}" if rolling or s.material.rolling_friction else ""
    where = "in a box of frictionless walls" if sim.cell is None else "in a periodic cell"
    reporter.choice("consolidation", f"to p = {p:.4g} Pa {where}, friction {friction:g}{also}", _servo(sim).describe())
    reporter.choice(
        "time step", f"dt = {sim.dt:.3g} s = t_c / {sim.t_c / sim.dt:.0f}", f"collision time {sim.t_c:.3g} s"
    )
    h0 = _matrix(sim)
    run.sim = sim
    return run_phase(
        sim,
        "consolidate",
        run.out / "trajectory_consolidate.h5",
        max_time=max_time,
        frame_interval=max_time / max(int(con["frames"]), 1),
        stop=_consolidated_rule(2.0 * float(con["tolerance"])),
        extra=lambda now: element_measures(now, h0, "triaxial", 0.0, d50, density, friction),
        max_wall_seconds=float(con["max_wall_seconds"]),
        reporter=reporter,
    )


def _shear(run, test: str) -> PhaseResult:
    s, spec, reporter, prev = run.setup, run.spec, run.reporter, run.sim
    if prev is None:
        raise PipelineError(f"{spec.source}: the {test} phase needs a consolidated specimen")
    if test == "simple_shear" and prev.cell is None:
        raise PipelineError(f'{spec.source}: simple_shear needs the periodic cell; set specimen.boundary = "periodic"')
    con = spec.sections["consolidation"]
    sec = spec.sections[test]
    p = float(con["pressure"])
    density = _density(spec)
    d50 = s.scales.d50
    inertial = float(sec["inertial_number"])
    rate = _rate(inertial, p, density, d50)
    friction = float(s.material.friction)
    servo = Servo(max_inertial_number=10.0 * inertial, tolerance=float(con["tolerance"]))
    if test == "triaxial":
        strain = float(sec["axial_strain"])
        loading = {"rate": np.diag([0.0, 0.0, -rate]), "stress": {"xx": p, "yy": p}}
        what = f"axial compression at {rate:.3g} 1/s to a strain of {strain:g}, lateral stresses held at {p:.4g} Pa"
    else:
        strain = float(sec["shear_strain"])
        L = np.zeros((3, 3))
        L[0, 2] = rate
        loading = {"rate": L, "stress": {"zz": p}}
        what = f"simple shear at {rate:.3g} 1/s to gamma = {strain:g}, normal stress held at {p:.4g} Pa"
    if prev.cell is not None:
        _check_cell_stays_wide(spec, prev, test, strain)
    sim = make_sim(
        cell_scene(
            s,
            B.at_rest(prev),
            _frame(prev),
            friction,
            s.material.rolling_friction,
            loading,
            servo,
            continued=True,
        ),
        s.library.packed,
        spec,
    )
    duration = strain / rate
    servo = _servo(sim)
    run.chosen[test] = {"rate": rate, "inertial_number": inertial, "duration": duration, "servo": servo.describe()}
    reporter.choice(test, what, f"inertial number {inertial:g}; {servo.describe()}")
    h0 = _matrix(sim)
    run.sim = sim
    # the shear strain grows as rate h_zz / h0_zz (the height changes under the normal-stress
    # servo): the phase ends when it reaches its target, at most half again the nominal duration
    key = "axial" if test == "triaxial" else "shear"
    result = run_phase(
        sim,
        test,
        run.out / f"trajectory_{test}.h5",
        max_time=duration if test == "triaxial" else 1.5 * duration,
        frame_interval=duration / max(int(sec["frames"]), 1),
        stop=None if test == "triaxial" else (lambda now, row: row[key] >= strain * (1 - 1e-9)),
        extra=lambda now: element_measures(now, h0, test, rate, d50, density, friction),
        max_wall_seconds=float(sec["max_wall_seconds"]),
        reporter=reporter,
    )
    series = result.series
    loading_strain = np.asarray(series[key])
    try:
        summary = element_test_summary(
            loading_strain, np.asarray(series["ratio"]), np.asarray(series["volumetric"]), test=test
        )
        run.chosen[f"{test}_summary"] = {
            k: (list(map(float, v)) if k == "critical_range" else v)
            for k, v in summary.items()
            if np.ndim(v) == 0 or k in ("method", "critical_range")
        }
        reporter.info(
            f"  {test}: peak friction angle {summary['peak_friction_angle']:.1f} deg at strain "
            f"{100 * summary['peak_strain']:.1f} %, critical state {summary['critical_friction_angle']:.1f} deg"
            f" ({'steady' if summary['steady'] else 'NOT steady'} over the last {100 * 0.05:g} %)"
        )
    except lsdem.LsdemError as exc:
        reporter.info(f"  {test}: no summary ({exc})")
    return result


def _check_cell_stays_wide(spec, sim, test: str, strain: float) -> None:
    """Refuse, before it starts, a test whose cell would become too narrow for its grains: the
    triaxial's height after the axial strain (the lateral widths grow), the simple shear's widths
    at the largest tilt it keeps (one half)."""
    from lsdem.engine.cell import widths

    h = sim.cell.h.copy()
    if test == "triaxial":
        h[:, 2] *= math.exp(-strain)
    else:
        h[0, 2] = 0.5 * h[0, 0]
    reach = 2.0 * float(sim.radius.max()) + sim.skin
    narrow = float(widths(h).min())
    if narrow <= 2.0 * reach:
        grains = int(math.ceil(sim.state.n * (2.0 * reach / narrow) ** 3 * 1.1))
        raise PipelineError(
            f"{spec.source}: the cell would be {narrow:.3g} m wide at the end of the {test} test, not more "
            f"than twice the pairing reach ({reach:.3g} m) of its largest grain: give specimen.count = "
            f"{grains} or more, or a smaller strain"
        )


def triaxial_shear(run) -> PhaseResult:
    """Axial compression at constant lateral stress."""
    return _shear(run, "triaxial")


def simple_shear(run) -> PhaseResult:
    """Shear in the x-z plane at constant normal stress."""
    return _shear(run, "simple_shear")
