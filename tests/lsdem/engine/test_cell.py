"""Periodic cell: minimum-image pairs, forces equal to an unwrapped copy, the ledger, checkpoints,
the stress servo and the guards."""

import dataclasses
import itertools

import numpy as np
import pytest
from _shapes import two_ellipsoids

from lsdem.engine.broadphase import build_periodic_pairs
from lsdem.engine.cell import Cell, Servo, image_vectors, lattice_change, reduce_tilt, widths, wrap
from lsdem.engine.output import load_checkpoint
from lsdem.engine.scene import EngineOptions, Material, Particles, Scene, TimeStep, place_random
from lsdem.engine.simulation import Simulation
from lsdem.errors import SceneError, SimulationError

lib = two_ellipsoids
SMALL = 1  # the near-spherical ellipsoid (semi-axes 12, 10, 9 mm)


def _brute_pairs(pos, radius, skin, h, periodic):
    """Every (i, j, n) with |x_j + h n - x_i| < R_i + R_j + skin over n in {-1, 0, 1}^3 (i < j)."""
    out = set()
    ranges = [(-1, 0, 1) if p else (0,) for p in periodic]
    for i, j in itertools.combinations(range(len(pos)), 2):
        for n in itertools.product(*ranges):
            d = pos[j] + h @ np.array(n) - pos[i]
            if d @ d < (radius[i] + radius[j] + skin) ** 2:
                out.add((i, j, *n))
    return out


@pytest.mark.parametrize(
    "h, periodic",
    [
        (np.diag([1.0, 0.8, 1.2]), (True, True, True)),
        (np.array([[1.0, 0.1, 0.3], [0.0, 0.9, -0.2], [0.0, 0.0, 1.1]]), (True, True, True)),
        (np.diag([1.0, 1.0, 3.0]), (True, True, False)),
    ],
)
def test_periodic_pairs_are_the_minimum_image_pairs(h, periodic):
    rng = np.random.default_rng(4)
    n = 300
    s = rng.random((n, 3))
    if not periodic[2]:
        s[:, 2] = 0.1 + 0.8 * s[:, 2]
    pos = s @ h.T
    radius = rng.uniform(0.04, 0.1, n)
    skin = 0.02
    pi, pj, image = build_periodic_pairs(pos, radius, skin, h, np.zeros(3), periodic)
    found = {(int(a), int(b), *map(int, m)) for a, b, m in zip(pi, pj, image)}
    assert found == _brute_pairs(pos, radius, skin, h, periodic)
    assert len(found) == len(pi)  # each pair once
    assert np.all(np.diff(pi * n + pj) > 0)  # sorted by (i, j), one image per pair
    assert any(np.count_nonzero(m) == 2 for m in image)  # pairs across edges are exercised


def test_cell_too_small_for_the_grains_is_refused():
    h = np.eye(3) * 0.3
    with pytest.raises(SimulationError, match="wide across axis x"):
        build_periodic_pairs(np.full((2, 3), 0.1), np.array([0.1, 0.1]), 0.01, h, np.zeros(3), (True, True, True))


def test_wrap_and_tilt_reduction_keep_the_lattice():
    rng = np.random.default_rng(0)
    h = np.array([[1.0, 0.0, 1.7], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    h2, changed = reduce_tilt(h, (True, True, True))
    assert changed
    np.testing.assert_allclose(h2[:, 2], [-0.3, 0.0, 1.0])
    u = np.linalg.solve(h, h2)  # h2 = h U: integer, unimodular
    np.testing.assert_allclose(u, np.round(u), atol=1e-12)
    assert round(abs(np.linalg.det(u))) == 1
    L = rng.normal(size=(3, 3))
    pos = rng.uniform(-1.5, 2.5, (50, 3))
    vel = rng.normal(size=(50, 3))
    p0, v0 = pos.copy(), vel.copy()
    shift = wrap(pos, vel, h2, np.zeros(3), L, (True, True, True))
    s = np.linalg.solve(h2, pos.T).T
    assert np.all((s >= 0) & (s < 1))
    n = np.linalg.solve(h2, shift.T).T
    np.testing.assert_allclose(n, np.round(n), atol=1e-9)  # moved by lattice vectors
    np.testing.assert_allclose(p0 - pos, shift)
    np.testing.assert_allclose(v0 - vel, shift @ L.T)  # the image's velocity


def test_lattice_change_is_the_largest_image_displacement():
    h0 = np.eye(3)
    h = h0 + np.array([[0.0, 0.0, 0.02], [0.0, 0.0, 0.0], [0.0, 0.0, -0.01]])
    n = image_vectors((True, True, True))
    expected = np.linalg.norm((h - h0) @ n.T, axis=0).max()
    assert lattice_change(h, h0, n) == pytest.approx(expected)
    # z images absent, x and y unchanged
    assert lattice_change(h, h0, image_vectors((True, True, False))) == 0.0


# ---------------------------------------------------------------------------- forces


def _straddling_scene(h, L, friction=0.4):
    """Six grains in pairs that touch across a face, an edge and a corner of the cell: each pair's
    second grain sits so that its image across ``n`` is 17 mm from the first (the small
    ellipsoids touch below 18 mm whatever their orientation)."""
    pos = []
    for n in ((1, 0, 0), (0, 1, 1), (1, 1, 1)):
        n = np.array(n)
        a = h @ np.where(n != 0, 0.04, 0.5)
        step = h @ n
        pos += [a, a - 0.017 * step / np.linalg.norm(step) + step]
    rng = np.random.default_rng(2)
    parts = Particles(
        np.full(6, SMALL),
        np.array(pos),
        rng.normal(size=(6, 4)),
        rng.normal(scale=0.05, size=(6, 3)),
        rng.normal(scale=2.0, size=(6, 3)),
        "default",
    )
    mat = Material("default", density=2650, kn=1e5, friction=friction, restitution=0.5)
    return Scene(
        parts,
        materials=(mat,),
        cell=Cell(h, velocity_gradient=L),
        options=EngineOptions(overlap_tolerance=1.0, coherence=False),
    )


def _unwrapped(sim):
    """The same configuration in open space: the particles and all 26 images of each."""
    st, cell = sim.state, sim.cell
    imgs = np.vstack([np.zeros((1, 3), np.int64), image_vectors(cell.periodic)])
    k = len(imgs)
    shifts = imgs @ cell.h.T
    pos = np.concatenate([st.position + s for s in shifts])
    vel = np.concatenate([st.velocity + s @ cell.L.T for s in shifts])
    parts = Particles(
        np.tile(st.shape_id, k),
        pos,
        np.tile(st.quaternion, (k, 1)),
        vel,
        np.tile(sim.angular_velocity(), (k, 1)),
        "default",
    )
    scene = dataclasses.replace(sim.scene, particles=parts, cell=None)
    return Simulation(scene, sim.packed)


def _forces_now(sim):
    """Forces and torques of one contact loop with springs growing over dt, predicted velocities
    equal to the velocities (no previous forces)."""
    sim.force[:] = 0.0
    sim.torque[:] = 0.0
    sim.compute_forces(sim.dt)
    return sim.force.copy(), sim.torque.copy()


@pytest.mark.parametrize("tilt", [0.0, 0.03])
def test_forces_across_faces_edges_and_corners_equal_an_unwrapped_copy(tilt):
    h = np.diag([0.11, 0.115, 0.12])
    h[0, 2] = tilt
    L = np.array([[0.1, 0.0, 2.0], [0.0, -0.3, 0.0], [0.5, 0.0, -0.2]])
    sim = Simulation(_straddling_scene(h, L), lib())
    across = sim.bodies.pair_image[sim.bodies.across]
    assert {int(np.count_nonzero(m)) for m in across} == {1, 2, 3}  # face, edge and corner pairs
    ref = _unwrapped(sim)
    f, t = _forces_now(sim)
    fr, tr = _forces_now(ref)
    n = sim.state.n
    touching = np.abs(f).max(axis=1) > 0
    assert touching.all()  # every grain is in one of the straddling contacts
    scale = np.abs(f).max()
    np.testing.assert_allclose(f, fr[:n], rtol=0, atol=1e-12 * scale)
    np.testing.assert_allclose(t, tr[:n], rtol=0, atol=1e-12 * np.abs(t).max())
    # tangential springs grew (friction is exercised) and the cell's velocity entered the damping
    assert np.abs(sim.pairs.out_e[:, 1]).sum() > 0


def test_a_collision_across_the_boundary_has_the_ledger_of_the_same_collision_in_open_space():
    """Two grains meet through the top face of a cell sheared at 10 /s: the cell's work is what
    the image's motion puts in, and the balance is that of the open-space collision."""
    size = 0.11
    rate = 10.0
    pos = np.array([[0.03, 0.05, 0.105], [0.012, 0.05, 0.0105]])
    mat = Material("default", density=2650, kn=1e5)
    L = np.array([[0.0, 0.0, rate], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    periodic = Scene(
        Particles.at([SMALL, SMALL], pos), materials=(mat,), cell=Cell.box((size,) * 3, velocity_gradient=L)
    )
    sim = Simulation(periodic, lib())
    # the same pair in open space: the lower grain's image, with the image's velocity
    image = pos[1] + [0, 0, size]
    vel = np.array([[rate * pos[0, 2], 0, 0], [rate * pos[1, 2] + rate * size, 0, 0]])
    open_ = Simulation(
        Scene(Particles.at([SMALL, SMALL], [pos[0], image], velocity=vel), materials=(mat,)),
        lib(),
    )
    assert sim.dt == open_.dt
    sim.step(4000)
    open_.step(4000)
    e, eo = sim.energy(), open_.energy()
    assert e.work_cell > 1e-2 * e.kinetic  # the collision happened, through the boundary
    assert eo.work_cell == 0.0
    # what the cell did equals the open-space collision's change of kinetic energy, seen from
    # the two frames: both balances are the same number (the patch law's own, not the cell's)
    assert abs(e.balance_error - eo.balance_error) < 1e-9 * e.work_cell
    np.testing.assert_allclose(e.rotational, eo.rotational, rtol=1e-9)


def test_a_fixed_periodic_gas_conserves_momentum_and_energy():
    packed = lib()
    cell = Cell.box((0.16, 0.16, 0.16))
    parts = place_random(packed.bounding_radius, 40, None, None, shapes=[SMALL], seed=1, cell=cell)
    rng = np.random.default_rng(3)
    parts = dataclasses.replace(parts, velocity=rng.normal(scale=0.3, size=(40, 3)))
    mat = Material("default", density=2650, kn=1e5)
    sim = Simulation(Scene(parts, materials=(mat,), cell=cell, time_step=TimeStep(safety=0.02)), packed)
    p0 = (sim.state.mass[:, None] * sim.state.velocity).sum(axis=0)
    sim.step(3000)
    p1 = (sim.state.mass[:, None] * sim.state.velocity).sum(axis=0)
    e = sim.energy()
    assert sim.neighbours.builds > 5  # grains crossed faces and were wrapped
    np.testing.assert_allclose(p1, p0, rtol=0, atol=1e-12 * np.abs(sim.state.mass[:, None] * sim.state.velocity).sum())
    assert e.work_cell == 0.0
    assert e.relative_error < 2e-3


def test_checkpoint_continues_bit_for_bit_across_wraps_and_flips(tmp_path):
    packed = lib()
    h = np.diag([0.15, 0.15, 0.15])
    h[0, 2] = 0.49 * 0.15  # the tilt passes 1/2 early and is reduced
    cell = Cell(h, velocity_gradient=[[0, 0, 3.0], [0, 0, 0], [0, 0, -0.5]])
    parts = place_random(packed.bounding_radius, 50, None, None, shapes=[0, 1], seed=2, cell=cell)
    mat = Material("default", density=2650, kn=1e5, friction=0.4, restitution=0.5)
    scene = Scene(parts, materials=(mat,), cell=cell)
    a = Simulation(scene, packed)
    a.step(1500)
    a.save_checkpoint(tmp_path / "c.h5")
    a.step(1500)
    b = Simulation(scene, packed, checkpoint=load_checkpoint(tmp_path / "c.h5"))
    b.step(1500)
    assert a.cell.flips >= 1
    np.testing.assert_array_equal(a.state.position, b.state.position)
    np.testing.assert_array_equal(a.state.velocity, b.state.velocity)
    np.testing.assert_array_equal(a.cell.h, b.cell.h)
    assert a.energy().balance_error == b.energy().balance_error


def test_coherence_skips_change_no_force_in_a_deforming_cell():
    packed = lib()
    cell = Cell.box((0.14, 0.14, 0.14), velocity_gradient=-2.0 * np.eye(3))
    parts = place_random(packed.bounding_radius, 50, None, None, shapes=[SMALL], seed=5, cell=cell)
    mat = Material("default", density=2650, kn=1e5, restitution=0.5)
    runs = []
    for coherence in (True, False):
        scene = Scene(parts, materials=(mat,), cell=cell, options=EngineOptions(coherence=coherence))
        sim = Simulation(scene, packed)
        sim.step(2500)
        runs.append(sim)
    assert runs[0].coherence.skipped > 0
    assert runs[0].coherence.skipped_cluster_fraction(runs[0].margin) > 0.2  # inside the checked pairs too
    np.testing.assert_array_equal(runs[0].state.position, runs[1].state.position)


# ---------------------------------------------------------------------------- stress and servo


def test_stress_of_a_compressed_pair_is_the_hand_computed_love_weber_tensor():
    """One pair across the x face of a box cell: sigma_xx = -f_x l_x / V (compression positive)."""
    size = np.array([0.1, 0.12, 0.13])
    pos = np.array([[0.005, 0.06, 0.06], [0.0815, 0.06, 0.06]])  # image of 1 at x = -0.0185, 0.5 mm deep
    mat = Material("default", density=2650, kn=1e5)
    sim = Simulation(
        Scene(
            Particles.at([SMALL, SMALL], pos),
            materials=(mat,),
            cell=Cell.box(size),
            options=EngineOptions(overlap_tolerance=0.1),
        ),
        lib(),
    )
    f = sim.force[0]
    assert f[0] > 0  # pushed away from the image on its left
    branch = pos[1] - [0.1, 0, 0] - pos[0]
    expected = -np.outer(f, branch) / size.prod()
    np.testing.assert_allclose(sim.stress(), expected, rtol=1e-12, atol=1e-12 * abs(expected).max())
    assert sim.stress()[0, 0] > 0


def _consolidation_scene(kn=1e5, parts=None, h=None):
    packed = lib()
    p = 5e3
    cell = Cell(
        np.diag([0.1] * 3) if h is None else h,
        stress={"xx": p, "yy": p, "zz": p},
        servo=Servo(max_inertial_number=0.05, tolerance=0.02),
    )
    if parts is None:
        parts = place_random(packed.bounding_radius, 30, None, None, shapes=[SMALL], seed=3, cell=cell)
    mat = Material("default", density=2650, kn=kn, friction=0.3, restitution=0.3)
    return Scene(parts, materials=(mat,), cell=cell, time_step=TimeStep(safety=0.1)), p


@pytest.fixture(scope="module")
def consolidated():
    """Thirty grains brought from a loose gas (packing fraction 0.14) to an isotropic 5 kPa by the
    servo."""
    scene, p = _consolidation_scene()
    sim = Simulation(scene, lib())
    sim.step(8500)
    return sim, p


def test_servo_reaches_and_holds_an_isotropic_target(consolidated):
    sim, p = consolidated
    status = sim.servo.status()
    assert all(s["reached"] for s in status.values())
    errors = []
    for _ in range(10):
        sim.step(300)
        errors.append(np.abs(np.diag(sim.stress()) - p) / p)
    assert np.mean(errors) < 0.03
    assert all(s["held"] for s in sim.servo.status().values())
    assert "tau = 4 elastic transits" in sim.servo.describe()


def test_servo_holds_the_lateral_stress_under_axial_compression(consolidated):
    sim, p = consolidated
    sim.set_cell_loading(velocity_gradient=np.diag([0.0, 0.0, -0.15]), stress={"xx": p, "yy": p})
    h0 = sim.cell.h.copy()
    lateral = []
    for _ in range(20):
        sim.step(300)
        lateral.append(np.diag(sim.stress())[:2])
    assert sim.cell.h[2, 2] < h0[2, 2] * 0.99  # compressed by more than 1 %
    lateral = np.array(lateral[5:])
    assert np.abs(lateral.mean(axis=0) - p).max() / p < 0.05
    assert np.diag(sim.stress())[2] > 1.1 * p  # the axial stress rose above the confinement


def test_servo_on_contacts_a_hundred_times_stiffer_stays_stable():
    """The soft sample's overlaps put the stiff one at about 100 times the target: it relaxes and
    settles on the target without a blow-up."""
    scene, p = _consolidation_scene()
    sim = Simulation(scene, lib())
    sim.step(8500)
    st = sim.state
    parts = Particles(st.shape_id, st.position, st.quaternion, np.zeros((st.n, 3)), np.zeros((st.n, 3)), "default")
    scene, p = _consolidation_scene(kn=1e7, parts=parts, h=sim.cell.h.copy())
    stiff = Simulation(scene, lib())
    assert stiff.dt < 0.2 * sim.dt
    assert np.diag(stiff.stress()).min() > 20 * p  # it starts far off
    errors = []
    for _ in range(16):
        stiff.step(500)
        errors.append(np.abs(np.diag(stiff.stress()) - p) / p)
    assert np.isfinite(errors).all()
    assert np.mean(errors[-4:]) < 0.05


def test_cell_declarations_are_checked():
    with pytest.raises(SceneError, match="cell.stress.xy"):
        Cell.box((1, 1, 1), stress={"xy": 1.0})
    with pytest.raises(SceneError, match="positive pressure"):
        Cell.box((1, 1, 1), stress={"xx": -5.0})
    with pytest.raises(SceneError, match="must be diagonal"):
        Cell(np.array([[1.0, 0, 0.2], [0, 1, 0], [0, 0, 1]]), periodic=(True, True, False))
    with pytest.raises(SceneError, match="axis z is not periodic"):
        Cell.box((1, 1, 1), periodic=(True, True, False), velocity_gradient=np.diag([0, 0, 1.0]))
    with pytest.raises(SceneError, match="positive determinant"):
        Cell(np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(SceneError, match=r"cell.servo.response"):
        Cell.box((1, 1, 1), servo=Servo(response=0))
    with pytest.raises(SceneError, match="unknown keys"):
        Cell.from_dict({"size": [1, 1, 1], "stress_xx": 3})
    c = Cell.from_dict({"size": [1, 2, 3], "stress": {"zz": 1e5}, "servo": {"response": 8}})
    np.testing.assert_array_equal(widths(c.matrix), [1, 2, 3])
    assert c.stress == {"zz": 1e5} and c.servo.response == 8


def test_the_analysis_contacts_of_a_periodic_cell_give_the_cell_stress():
    """``lsdem.analysis.contact_data`` takes branch vectors through the images: the Love-Weber
    stress of its contacts is the cell's stress without the kinetic part."""
    from lsdem.analysis import contact_data, love_weber_stress

    h = np.diag([0.11, 0.115, 0.12])
    sim = Simulation(_straddling_scene(h, np.zeros((3, 3)), friction=0.0), lib())
    data = contact_data(sim)
    assert np.all(np.linalg.norm(data["branch"], axis=1) < 0.03)  # through the images, not across the cell
    sigma = love_weber_stress(data["force"], data["branch"], sim.cell.volume)
    np.testing.assert_allclose(sigma, sim.stress(kinetic=False), rtol=1e-12, atol=1e-12 * np.abs(sigma).max())


def test_a_cell_deforming_faster_than_contacts_can_follow_is_refused():
    packed = lib()
    parts = Particles.at([SMALL], [[0.05, 0.05, 0.05]])
    mat = Material("default", density=2650, kn=1e5)
    fast = Cell.box((0.1,) * 3, velocity_gradient=np.diag([0.0, 0.0, -1e4]))
    with pytest.raises(SimulationError, match="deforms too fast"):
        Simulation(Scene(parts, materials=(mat,), cell=fast), packed)
    servo = Cell.box((0.1,) * 3, stress={"zz": 1e9}, servo=Servo(max_inertial_number=1.0))
    with pytest.raises(SimulationError, match="max_inertial_number"):
        Simulation(Scene(parts, materials=(mat,), cell=servo), packed)
    sim = Simulation(Scene(parts, materials=(mat,), cell=Cell.box((0.1,) * 3)), packed)
    with pytest.raises(SimulationError, match="deforms too fast"):
        sim.set_cell_loading(velocity_gradient=np.diag([1e4, 0.0, 0.0]))


def test_the_ledger_of_a_servo_consolidation_closes_with_a_potential_law():
    """Consolidation from a gas by the servo, with the volumetric law (forces from a potential):
    the cell's work (contacts across the boundary, the kicks of the velocity-gradient changes, the
    grains replaced by their images) balances the damping and the stored energy."""
    scene, p = _consolidation_scene()
    kn = 1e5 / (np.pi * 0.25 * 0.02 * 0.02 * 0.02)  # about the linear 1e5 N/m at a 2 % overlap
    mat = Material("default", density=2650, kn=kn, damping_ratio=0.2, normal_law="volumetric")
    sim = Simulation(dataclasses.replace(scene, materials=(mat,)), lib())
    # the servo settles within 6000-9000 steps (where within depends on round-off in the chaotic
    # gas: the processor's vector units change it)
    sim.step(6000)
    for _ in range(6):
        if np.abs(np.diag(sim.stress()) - p).max() / p < 0.1:
            break
        sim.step(500)
    e = sim.energy()
    assert np.abs(np.diag(sim.stress()) - p).max() / p < 0.1
    assert e.work_cell > 0.5 * e.dissipated_damping > 0
    assert abs(e.balance_error) < 0.03 * e.work_cell
