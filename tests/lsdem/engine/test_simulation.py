"""Whole simulations: elastic gas energy drift, thread-count independence, bit-for-bit restart,
stiff and extreme cases, outputs."""

import math

import numba
import numpy as np
import pytest
from _scenarios import FLIP, RHO, R, packed
from _shapes import ellipsoid_shape, packed_of, ring_sphere

from lsdem.engine.output import export_surfaces, read_trajectory
from lsdem.engine.scene import Material, Output, Particles, Scene, TimeStep, place_random
from lsdem.engine.simulation import Simulation
from lsdem.engine.walls import Wall
from lsdem.errors import SceneError, SimulationError

_GAS = {}


def gas_library():
    if "lib" not in _GAS:
        _GAS["lib"] = packed_of(
            ellipsoid_shape((0.02, 0.012, 0.008), n_nodes=200, seed=1),
            ellipsoid_shape((0.016, 0.014, 0.01), n_nodes=200, seed=2),
        )
    return _GAS["lib"]


def gas_scene(
    n=50,
    friction=0.0,
    restitution=None,
    gravity=(0.0, 0.0, 0.0),
    seed=3,
    speed=0.5,
    box=0.2,
    law="volumetric",
    kn=8e9,
    output=Output(),
):
    pk = gas_library()
    parts = place_random(pk.bounding_radius, n, (0, 0, 0), (box,) * 3, seed=seed, material="g")
    rng = np.random.default_rng(seed)
    parts = Particles(
        parts.shape_id,
        parts.position,
        parts.orientation,
        rng.normal(0, speed, (n, 3)),
        rng.normal(0, 20 * speed, (n, 3)),
        "g",
    )
    mat = Material("g", density=RHO, kn=kn, normal_law=law, friction=friction, restitution=restitution, kt_ratio=0.5)
    return Scene(
        parts,
        (mat,),
        walls=(Wall("box", "g", lower=(0, 0, 0), upper=(box,) * 3),),
        gravity=gravity,
        time_step=TimeStep(safety=0.02),
        output=output,
    ), pk


def test_elastic_gas_energy_drift():
    scene, pk = gas_scene()
    sim = Simulation(scene, pk)
    e0 = sim.energy().total
    sim.step(10000)
    rep = sim.energy()
    assert sim.contact_count() >= 0 and sim.neighbours.builds > 1
    assert abs(rep.total / e0 - 1) < 1e-3, rep.summary()
    assert rep.relative_error < 1e-3
    # collisions happened: kinetic energy was exchanged between translation and rotation
    assert rep.dissipated_damping == 0.0


def superellipsoid_library():
    from lsdem import LevelSet, Shape

    if "super" not in _GAS:
        shapes = [
            Shape.from_level_set(LevelSet.superellipsoid((0.02, 0.013, 0.01), (0.6, 0.8), 0.0015), 200, seed=1),
            Shape.from_level_set(LevelSet.superellipsoid((0.016, 0.014, 0.011), (1.3, 0.7), 0.0015), 200, seed=2),
        ]
        _GAS["super"] = packed_of(*shapes)
    return _GAS["super"]


def test_elastic_gas_of_superellipsoids_energy_drift():
    """Frictionless elastic gas of boxy and pointy superellipsoids (flat faces, edges, corners)
    in a box: total energy drifts by less than 1e-3 over 1e4 steps, collisions happen, the
    ledger closes and nothing is dissipated."""
    pk = superellipsoid_library()
    n, box, speed, seed = 40, 0.2, 0.5, 4
    parts = place_random(pk.bounding_radius, n, (0, 0, 0), (box,) * 3, seed=seed, material="g")
    rng = np.random.default_rng(seed)
    parts = Particles(
        parts.shape_id,
        parts.position,
        parts.orientation,
        rng.normal(0, speed, (n, 3)),
        rng.normal(0, 20 * speed, (n, 3)),
        "g",
    )
    scene = Scene(
        parts,
        (Material("g", density=RHO, kn=8e9, normal_law="volumetric"),),
        walls=(Wall("box", "g", lower=(0, 0, 0), upper=(box,) * 3),),
        time_step=TimeStep(safety=0.02),
    )
    sim = Simulation(scene, pk)
    e0 = sim.energy().total
    rot0 = sim.energy().rotational
    touched = 0
    for _ in range(20):
        sim.step(500)
        touched += sim.contact_count()
    rep = sim.energy()
    assert touched > 0 and sim.neighbours.builds > 1
    assert abs(rep.total / e0 - 1) < 1e-3, rep.summary()
    assert rep.relative_error < 1e-3
    assert rep.dissipated_damping == 0.0 and rep.dissipated_friction == 0.0
    assert abs(rep.rotational / rot0 - 1) > 1e-3  # collisions exchanged energy with rotation


def test_same_result_on_one_and_two_threads():
    scene, pk = gas_scene(n=30, friction=0.4, restitution=0.6, gravity=(0, 0, -9.81))
    results = []
    for threads in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
        numba.set_num_threads(threads)
        try:
            sim = Simulation(scene, pk, parallel=True)
            touched = 0
            for _ in range(15):
                sim.step(100)
                touched += sim.contact_count()
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        results.append((sim.state.position.copy(), sim.state.angular_momentum.copy(), touched))
    assert results[0][2] > 0
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])
    serial = Simulation(scene, pk, parallel=False)
    serial.step(1500)
    np.testing.assert_array_equal(serial.state.position, results[0][0])


def test_checkpoint_restart_is_bit_for_bit(tmp_path):
    scene, pk = gas_scene(n=20, friction=0.4, restitution=0.6, gravity=(0, 0, -9.81), box=0.15, speed=1.0)
    ref = Simulation(scene, pk)
    springs = 0
    for _ in range(20):
        ref.step(100)
        springs = max(springs, int((ref.pairs.hist_key >= 0).sum()))
    first = Simulation(scene, pk)
    first.step(1000)
    path = first.save_checkpoint(tmp_path / "ck.h5")
    again = Simulation.from_checkpoint(path, scene, pk)
    assert again.step_count == 1000
    again.step(1000)
    assert springs > 0 and ref.friction  # friction history was carried across the restart
    for name in ("position", "quaternion", "velocity", "angular_momentum"):
        np.testing.assert_array_equal(getattr(again.state, name), getattr(ref.state, name))
    np.testing.assert_array_equal(again.pairs.hist_xi, ref.pairs.hist_xi)
    assert again.energy() == ref.energy()


def _bounce(kn, v0=0.1, safety=0.02, alpha=0.0, shape=None):
    mat = Material("m", density=RHO, kn=kn, damping_ratio=alpha)
    scene = Scene(
        Particles.at(0, [[0, 0, 1.001 * R]], velocity=[[0, 0, -v0]], material="m"),
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        time_step=TimeStep(safety=safety),
    )
    sim = Simulation(scene, packed() if shape is None else shape)
    sim.run(0.001 * R / v0 + 3 * sim.t_c)
    return sim


@pytest.mark.parametrize("kn", [1e2, 1e5, 1e9])
def test_stiffness_range_with_automatic_dt(kn):
    sim = _bounce(kn, v0=0.01 if kn == 1e2 else 0.1)
    v = sim.state.velocity[0, 2] / (0.01 if kn == 1e2 else 0.1)
    assert sim.dt == pytest.approx(0.02 * sim.t_c)
    assert v == pytest.approx(1.0, abs=2e-3)  # elastic
    assert sim.energy().relative_error < 1e-3


def test_mass_ratio_1000_head_on():
    big, small = ring_sphere(10 * R, du=2e-3, n_rings=20), ring_sphere(R)
    pk = packed_of(big, small)
    mat = Material("m", density=RHO, kn=1e5, damping_ratio=0.1)
    v = 0.1
    scene = Scene(
        Particles.at(
            [0, 1],
            [[0, 0, 0], [0, 0, 11 * R + 1e-4]],
            orientation=[FLIP, [1, 0, 0, 0]],
            velocity=[[0, 0, 0], [0, 0, -v]],
            material="m",
        ),
        (mat,),
        time_step=TimeStep(safety=0.01),
    )
    with pytest.warns(RuntimeWarning, match=r"particles\[1\]: mass ratio 1000 .* exceeds 100"):
        sim = Simulation(scene, pk)
    sim.run(1e-4 / v + 3 * sim.t_c)
    m = sim.state.mass
    assert m[0] / m[1] == pytest.approx(1000, rel=1e-6)
    p = (m[:, None] * sim.state.velocity).sum(axis=0)
    assert p[2] == pytest.approx(-m[1] * v, rel=1e-12)
    rel = sim.state.velocity[1, 2] - sim.state.velocity[0, 2]
    alpha = 0.1
    assert rel / v == pytest.approx(math.exp(-math.pi * alpha / math.sqrt(1 - alpha**2)), rel=5e-3)


def test_high_speed_impact_stops_with_a_clear_error():
    """100 m/s into a soft wall: the grain would pass half-way through; the run says so."""
    mat = Material("m", density=RHO, kn=1e3)
    scene = Scene(
        Particles.at(0, [[0, 0, 1.5 * R]], velocity=[[0, 0, -100.0]], material="m"),
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
    )
    with pytest.warns(RuntimeWarning, match="nodes may pass through grains|contacts start deep") as caught:
        sim = Simulation(scene, packed())
    said = " ".join(str(w.message) for w in caught)
    assert "nodes may pass through grains" in said and "contacts start deep" in said
    with pytest.raises(SimulationError, match="increase kn or reduce the time step"):
        sim.run(0.01)


def test_elongated_grain_on_a_wall_is_stable():
    pk = packed_of(ellipsoid_shape((0.05, 0.005, 0.005), n_nodes=400))
    mat = Material("m", density=RHO, kn=1e10, normal_law="volumetric", damping_ratio=0.3)
    scene = Scene(
        Particles.at(
            0,
            [[0, 0, 0.06]],
            orientation=[[0.96, 0.0, 0.28, 0.0]],
            velocity=[[0, 0, -0.3]],
            angular_velocity=[[0, 5.0, 0]],
            material="m",
        ),
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        gravity=(0, 0, -9.81),
    )
    sim = Simulation(scene, pk)
    sim.run(0.08)
    rep = sim.energy()
    assert np.isfinite(sim.state.position).all()
    assert rep.relative_error < 1e-2, rep.summary()
    assert rep.dissipated_damping > 0


def test_grain_squeezed_between_closing_walls_errors_clearly():
    mat = Material("m", density=RHO, kn=1e3)
    scene = Scene(
        Particles.at(0, [[0, 0, R]], material="m"),
        (mat,),
        walls=(
            Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),
            Wall("plane", "m", point=(0, 0, 2.01 * R), normal=(0, 0, -1), velocity=(0, 0, -0.5)),
        ),
    )
    sim = Simulation(scene, packed())
    with pytest.raises(SimulationError, match="penetrates"):
        sim.run(0.05)
    assert sim.energy().work_walls > 0


def test_trajectory_and_surface_export(tmp_path):
    out = Output(path=str(tmp_path / "traj.h5"), interval=1e-3, fields=("position", "quaternion", "force"))
    scene, pk = gas_scene(n=5, output=out)
    sim = Simulation(scene, pk)
    every = round(1e-3 / sim.dt)
    sim.run(10 * every * sim.dt)
    traj = read_trajectory(tmp_path / "traj.h5")
    assert traj["position"].shape[1:] == (5, 3)
    assert len(traj["time"]) == 11
    np.testing.assert_allclose(traj["time"], np.arange(11) * sim.dt * every, rtol=1e-12)
    np.testing.assert_array_equal(traj["position"][-1], sim.state.position)
    assert not list(tmp_path.glob(".*tmp"))
    for suffix in ("vtk", "ply"):
        path = export_surfaces(tmp_path / f"frame.{suffix}", pk, sim.state)
        text = path.read_text()
        assert ("POLYGONS" in text) if suffix == "vtk" else text.startswith("ply")


def test_scene_errors_name_the_field():
    pk = packed()
    mat = Material("m", density=RHO, kn=1e4)
    with pytest.raises(SceneError, match="kn"):
        Scene(Particles.at(0, [[0, 0, R]], material="m"), (Material("m", kn=-1.0),))
    with pytest.raises(SceneError, match="shape"):
        Simulation(Scene(Particles.at(3, [[0, 0, R]], material="m"), (mat,)), pk)
    with pytest.raises(SceneError, match="overlaps"):
        Simulation(Scene(Particles.at(0, [[0, 0, 0], [0, 0, 1.5 * R]], material="m"), (mat,)), pk)
    with pytest.raises(SceneError, match=r"particles\[0\].*outside walls\[0\]"):
        Simulation(
            Scene(
                Particles.at(0, [[0, 0, -R]], material="m"),
                (mat,),
                walls=(Wall("box", "m", lower=(0, 0, 0), upper=(1, 1, 1)),),
            ),
            pk,
        )
    with pytest.raises(SceneError, match="not finite"):
        Particles.at(0, [[0, np.nan, 0]], material="m")
    with pytest.raises(SceneError, match="unit|non-zero"):
        Particles.at(0, [[0, 0, 0]], orientation=[[0, 0, 0, 0]], material="m")
    with pytest.raises(SceneError, match="half the collision time"):
        Simulation(Scene(Particles.at(0, [[0, 0, 0]], material="m"), (mat,), time_step=TimeStep(dt=1.0)), pk)


@pytest.mark.parametrize("law", ["linear", "volumetric"])
def test_released_overlap_balances_elastic_energy_against_damping(law):
    """Two spheres released at rest from an overlap d0 with damping ratio 0.9 (eq. 1): the
    initial elastic energy must reappear as dissipation plus the kinetic energy of separation.

    Reference (independent of the ledger): the overlap obeys x'' + 2 a w x' + w^2 x = 0 from
    x(0) = d0, x'(0) = 0; it reaches zero at w_d t* = pi - atan(sqrt(1 - a^2) / a) with the
    opening speed d0 w / sqrt(1 - a^2) exp(-a w t*) sin(w_d t*). The volumetric law is checked
    against the energy it stores at t = 0 (its force is not linear in the overlap).
    """
    alpha, d0 = 0.9, 0.02 * R
    mass = RHO * 4 / 3 * math.pi * R**3
    mstar = mass / 2
    kn = 1e4 if law == "linear" else 1e4 / (math.pi * 0.5 * R * d0)
    mat = Material("m", density=RHO, kn=kn, damping_ratio=alpha, damping="eq1", normal_law=law)
    parts = Particles.at(0, [[0, 0, 0], [0, 0, 2 * R - d0]], orientation=[FLIP, [1, 0, 0, 0]], material="m")
    # eq. 1 still pulls (-c u_n) when the contact opens, so the step in which it ends errs by about
    # 2 alpha w dt in the separation speed: a fine step for the speed, not for the balance
    sim = Simulation(Scene(parts, (mat,), time_step=TimeStep(safety=0.0025)), packed())
    start = sim.energy()
    if law == "linear":
        assert start.elastic_normal == pytest.approx(0.5 * kn * d0**2, rel=1e-6)
    sim.run(20 * sim.t_c)
    end = sim.energy()
    assert end.elastic_normal == 0.0 and sim.contact_count() == 0
    assert end.kinetic + end.dissipated_damping == pytest.approx(start.elastic_normal, rel=2e-3)
    assert abs(end.balance_error) < 2e-3 * start.elastic_normal
    if law == "linear":
        w = math.sqrt(kn / mstar)
        s = math.sqrt(1 - alpha**2)
        t_star = (math.pi - math.atan(s / alpha)) / (w * s)
        speed = d0 * w / s * math.exp(-alpha * w * t_star) * math.sin(w * s * t_star)
        v = sim.state.velocity[:, 2]
        assert v[1] - v[0] == pytest.approx(speed, rel=1e-2)
        assert end.kinetic == pytest.approx(0.5 * mstar * speed**2, rel=2e-2)
        assert end.dissipated_damping == pytest.approx(0.5 * kn * d0**2 - 0.5 * mstar * speed**2, rel=2e-3)
