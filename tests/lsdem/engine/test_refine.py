"""Contact geometry between the nodes (lsdem.engine.refine): level-set spheres with randomly
oriented nodes roll and collide as smooth spheres, and a rolling ellipsoid keeps its energy."""

import math

import numpy as np
import pytest

from lsdem import LevelSet, Shape, pack
from lsdem.engine.contact import E_DEPTH
from lsdem.engine.refine import deepest_point
from lsdem.engine.scene import EngineOptions, Material, Particles, Scene, TimeStep
from lsdem.engine.simulation import Simulation
from lsdem.engine.state import random_quaternions, rotation_matrices
from lsdem.engine.walls import Wall
from lsdem.shapes.cubic import phi_grad_cubic_at

# the refined volumetric law is measured here on purpose: its pre-flight warning is expected
pytestmark = pytest.mark.filterwarnings("ignore:options.contact_refinement:RuntimeWarning")

R = 0.01
RHO = 2500.0
MASS = RHO * 4 / 3 * math.pi * R**3
G = 9.81
_SPHERES = {}


def sphere(n_nodes=300):
    if n_nodes not in _SPHERES:
        _SPHERES[n_nodes] = pack([Shape.from_level_set(LevelSet.sphere(R, R / 10), n_nodes, seed=1)])
    return _SPHERES[n_nodes]


def test_the_deepest_point_of_a_sphere_pair_is_the_overlap_whatever_the_node_orientation():
    pk = sphere()
    rng = np.random.default_rng(0)
    delta = 0.04 * R
    node, refined = [], []
    for _ in range(100):
        rot = np.zeros((2, 3, 3))
        rotation_matrices(random_quaternions(2, rng), rot)
        pos = np.array([[0, 0, 0], [0, 0, 2 * R - delta]])
        world = pk.nodes_of(0) @ rot[0].T
        phi, _ = pk.evaluate(0, (world - pos[1]) @ rot[1])
        k = int(np.argmin(phi))
        _, _, _, d, *_ = deepest_point(
            pk.phi,
            pk.grid_offset,
            pk.grid_dims,
            pk.grid_origin,
            pk.grid_spacing,
            rot,
            pos,
            0,
            0,
            0,
            1,
            False,
            0.0,
            0.0,
            0.0,
            0.0,
            *world[k],
            R,
            0.2 * R,
            4,
        )
        # the start: the node projected onto the smooth surface of its own grain (body 0)
        grid = (pk.phi, 0, *pk.grid_dims[0], *pk.grid_origin[0], pk.grid_spacing[0])
        own = pk.nodes_of(0)[k]
        v, *g = phi_grad_cubic_at(*grid, *own)
        start_body = own - v * np.array(g) / np.dot(g, g)
        start = start_body @ rot[0].T + pos[0]
        depth0 = -phi_grad_cubic_at(*grid, *((start - pos[1]) @ rot[1]))[0]
        assert d >= depth0 - 1e-15  # never shallower than its start, on the smooth field
        node.append(-phi[k] / delta)
        refined.append(d / delta)
    node, refined = np.array(node), np.array(refined)
    # the sampled depth scatters by a tenth of the overlap; the refined one, read on the smooth
    # cubic field of the compensated grid, by its ripple of 5e-4 h (1 % of this overlap)
    assert node.std() > 0.1 and refined.std() < 0.005
    assert abs(refined.mean() - 1) < 0.003


def test_a_search_from_a_candidate_of_two_spheres_apart_proves_them_apart_by_at_most_their_gap():
    # the contact loop does not search a near miss again until the pair has moved by a share of
    # this proof, so it must not exceed the true gap (the smooth field's error aside: 5e-4 h)
    pk = sphere()
    h = float(pk.grid_spacing[0])
    rng = np.random.default_rng(1)
    gap = 0.003 * R
    proofs = []
    for _ in range(100):
        rot = np.zeros((2, 3, 3))
        rotation_matrices(random_quaternions(2, rng), rot)
        pos = np.array([[0, 0, 0], [0, 0, 2 * R + gap]])
        world = pk.nodes_of(0) @ rot[0].T
        phi, _ = pk.evaluate(0, (world - pos[1]) @ rot[1])
        k = int(np.argmin(phi))
        out = deepest_point(
            pk.phi, pk.grid_offset, pk.grid_dims, pk.grid_origin, pk.grid_spacing, rot, pos,
            0, 0, 0, 1, False, 0.0, 0.0, 0.0, 0.0, *world[k], R / 2, 0.2 * R, 4,
        )  # fmt: skip
        depth, reachable = out[3], out[7]
        assert depth < 0.0 and depth <= reachable  # apart, and the proof bounds what was found
        proofs.append(-reachable)
    proofs = np.array(proofs)
    assert np.all(proofs <= gap + 1e-3 * h)
    # and it is close to the gap, else it would rarely save a search
    assert np.isfinite(proofs).mean() > 0.9 and np.median(proofs[np.isfinite(proofs)]) > 0.9 * gap


def _force_on_a_plane(pk, mat, height, quaternion=(1.0, 0.0, 0.0, 0.0), refinement=4):
    """Force (N, shape (3,)) on shape 0 of ``pk`` at rest with its centre ``height`` above the
    plane z = 0, turned by ``quaternion``."""
    scene = Scene(
        Particles.at(0, [[0, 0, height]], orientation=[quaternion], material="m"),
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        options=EngineOptions(overlap_tolerance=1.0, contact_refinement=refinement),
    )
    return Simulation(scene, pk, parallel=False).force[0]


def _incline(quaternion, refinement, theta=math.radians(10.0), duration=0.2, law="linear"):
    g = (G * math.sin(theta), 0.0, -G * math.cos(theta))
    weight = MASS * G * math.cos(theta)
    if law == "linear":
        kn = 1e4
        z0 = R - weight / kn
    else:  # volumetric, F = kn pi R delta^2: resting 0.3 % of R deep
        kn = weight / (math.pi * R * (0.003 * R) ** 2)
        z0 = R - 0.003 * R
    mat = Material(
        "m",
        density=RHO,
        kn=kn,
        normal_law=law,
        damping_ratio=0.5,
        friction=0.5,
        kt_ratio=0.5,
        tangential_damping_ratio=0.5,
    )
    scene = Scene(
        Particles.at(0, [[0, 0, z0]], orientation=[quaternion], material="m"),
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        gravity=g,
        time_step=TimeStep(safety=0.02),
        options=EngineOptions(contact_refinement=refinement),
    )
    sim = Simulation(scene, sphere(), parallel=False)
    sim.run(0.02)  # the normal transient dies out
    t, x = [], []
    for _ in range(60):
        sim.run(duration / 60)
        t.append(sim.time)
        x.append(sim.state.position[0, 0])
    a = 2.0 * np.polyfit(t, x, 2)[0]
    return a / (5.0 / 7.0 * G * math.sin(theta)), sim


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_level_set_sphere_rolls_down_an_incline_nearly_at_five_sevenths_g_sin_theta(seed):
    """Sampled at its deepest node the contact rolls over the nodes like a polygon (12-16 % slow
    at 300 nodes); refined on the smooth surface, within 1 % (measured: 0.03-0.04 %, as the analytic sphere)."""
    q = random_quaternions(1, np.random.default_rng(seed))[0]
    sampled, _ = _incline(q, refinement=0)
    refined, sim = _incline(q, refinement=4)
    assert abs(sampled - 1.0) > 0.1
    assert abs(refined - 1.0) < 0.01
    w = sim.angular_velocity()[0, 1]
    assert w * R == pytest.approx(sim.state.velocity[0, 0], rel=0.01)  # without slip


def test_the_refined_depth_of_a_rolling_sphere_is_its_exact_overlap_with_the_plane():
    """After 2000 steps of rolling, four search steps give the depth of forty, the sphere's exact
    overlap with the plane (measured within 1e-4 h; the point, where the depth is flat, and with
    it the damping and the torque, to about 1e-5 of the force)."""
    q = random_quaternions(1, np.random.default_rng(4))[0]
    _, sim = _incline(q, refinement=4, duration=0.05)
    pa = sim.pairs
    sim.contact_loop()
    f4, depth4 = pa.out_f.copy(), pa.out_e[:, E_DEPTH].copy()
    sim.refine = 40
    sim.contact_loop()
    h = R / 10
    np.testing.assert_allclose(depth4, pa.out_e[:, E_DEPTH], rtol=0.0, atol=1e-8 * h)
    assert depth4.max() == pytest.approx(R - sim.state.position[0, 2], abs=1e-3 * h)
    np.testing.assert_allclose(f4, pa.out_f, rtol=0.0, atol=1e-4 * np.abs(f4).max())


@pytest.mark.parametrize("seed", [1, 2])
def test_under_the_volumetric_law_a_refined_sphere_rolls_at_five_sevenths_g_sin_theta_and_rests_as_deep_as_a_sphere(
    seed,
):
    """Per node, the sampled law rolls 4-10 % slow at 300 nodes (the quadrature of the overlap
    volume over its few nodes ripples as they pass); refined, the overlap's quadratic model turns
    with the contact: within 1 % (measured 0.09 %), and the sphere rests at the depth of the
    closed form ``m g cos(theta) = kn pi R delta^2`` (0.3 % of R)."""
    q = random_quaternions(1, np.random.default_rng(seed))[0]
    sampled, _ = _incline(q, refinement=0, law="volumetric")
    refined, sim = _incline(q, refinement=4, law="volumetric")
    assert abs(sampled - 1.0) > 0.03
    assert abs(refined - 1.0) < 0.01
    assert R - sim.state.position[0, 2] == pytest.approx(0.003 * R, rel=0.02)


@pytest.mark.parametrize("cells", [10, 20])
def test_refined_volumetric_forces_of_a_pressed_sphere_are_kn_times_its_overlap_volume(cells):
    """A level-set sphere pressed 2 % of D into a plane and into a copy of itself, random
    orientations, 300 nodes: sampled, the node quadrature of the volume errs by up to 10-30 %;
    refined, the force is ``kn`` times the cap's and the lens's volume within the targets of the
    grid floor, 3 % (measured at ``D/20``: -0.6 to -0.2 % and -1.1 to -1.0 %; at ``D/10``: -2.1 to
    +1.4 % and -1.6 to +0.8 %; the quadratic model of the gap and its fit on the cubic field)."""
    diameter, kn = 2 * R, 1.0
    pk = pack([Shape.from_level_set(LevelSet.sphere(R, diameter / cells), 300, seed=1)])
    delta = 0.02 * diameter
    rng = np.random.default_rng(cells)
    mat = Material("m", density=RHO, kn=kn, normal_law="volumetric")
    cap = kn * math.pi * delta**2 * (R - delta / 3)
    lens = kn * 2 * math.pi * (delta / 2) ** 2 * (R - delta / 6)
    for q in random_quaternions(3, rng):
        f = _force_on_a_plane(pk, mat, R - delta, q)
        assert f[2] == pytest.approx(cap, rel=0.03)
        assert np.hypot(f[0], f[1]) < 0.01 * cap
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        pair = Scene(
            Particles.at(0, [[0, 0, 0], (2 * R - delta) * u], orientation=random_quaternions(2, rng), material="m"),
            (mat,),
            options=EngineOptions(overlap_tolerance=1.0, contact_refinement=4),
        )
        f = Simulation(pair, pk, parallel=False).force[0]
        np.testing.assert_allclose(f, -lens * u, atol=0.02 * lens)


def test_a_flat_face_pressed_into_a_plane_keeps_its_node_sum_under_the_refined_volumetric_law():
    """The gap under a flat face does not close quadratically (the ring's fit gives a curvature
    near zero, an overlap ellipse of tens of node spacings): the patch keeps its nodes, whose sum
    resolves it, and the refined force is the sampled one."""
    half = 0.01
    pk = pack([Shape.from_level_set(LevelSet.superellipsoid((half, 0.8 * half, 0.6 * half), (0.2, 0.2), 0.001), 1000)])
    bottom = -pk.nodes_of(0)[:, 2].min()  # a face down (the principal axes are the box's)
    assert bottom == pytest.approx(0.6 * half, rel=1e-3)
    mat = Material("m", density=RHO, kn=1.0, normal_law="volumetric")
    forces = []
    for k in (0, 4):
        forces.append(_force_on_a_plane(pk, mat, bottom - 0.002 * half, refinement=k))
    assert forces[0][2] > 0.0
    np.testing.assert_allclose(forces[1], forces[0], rtol=1e-12, atol=1e-12 * forces[0][2])


@pytest.mark.parametrize("law", ["linear", "volumetric"])
@pytest.mark.parametrize("seed", [4, 5, 6])
def test_an_elastic_head_on_collision_of_level_set_spheres_rebounds_near_its_approach_speed(seed, law):
    pk = sphere()
    v = 0.1
    q = random_quaternions(2, np.random.default_rng(seed))
    mat = Material("m", density=RHO, kn=1e5 if law == "linear" else 1e11, normal_law=law)
    gap = 0.01 * R
    scene = Scene(
        Particles.at(
            [0, 0],
            [[0, 0, 0], [0, 0, 2 * R + gap]],
            orientation=q,
            velocity=[[0, 0, v / 2], [0, 0, -v / 2]],
            material="m",
        ),
        (mat,),
        time_step=TimeStep(safety=0.02),
        options=EngineOptions(contact_refinement=4),
    )
    sim = Simulation(scene, pk, parallel=False)
    sim.run(gap / v + (3 if law == "linear" else 12) * sim.t_c)  # the volumetric contact is longer
    assert sim.contact_count() == 0
    rel = sim.state.velocity[1] - sim.state.velocity[0]
    assert rel[2] / v == pytest.approx(1.0, abs=0.005)
    assert np.hypot(rel[0], rel[1]) < 0.02 * v
    assert sim.energy().relative_error < 1e-2


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_an_ellipsoid_rolling_down_an_incline_keeps_its_energy_ledger_refined_as_sampled(seed):
    """Semi-axes 12, 10, 8 mm, grid 1 mm, 300 nodes, no damping, friction 0.8, 15 degrees, 0.3 s:
    the ledger closes to 0.02-0.17 % sampled and 0.007-0.15 % refined (the force along the smooth
    normal at the deepest point of the smooth surface is the gradient of the pair's energy)."""
    pk = pack([Shape.from_level_set(LevelSet.ellipsoid((0.012, 0.010, 0.008), 0.001), 300, seed=1)])
    theta = math.radians(15.0)
    q = random_quaternions(1, np.random.default_rng(seed))[0]
    mat = Material("m", density=RHO, kn=1e4, damping_ratio=0.0, friction=0.8, kt_ratio=0.5)
    scene = Scene(
        Particles.at(0, [[0, 0, 0.0125]], orientation=[q], material="m"),
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        gravity=(G * math.sin(theta), 0.0, -G * math.cos(theta)),
        time_step=TimeStep(safety=0.02),
        options=EngineOptions(contact_refinement=4),
    )
    sim = Simulation(scene, pk, parallel=False)
    sim.run(0.3)
    energy = sim.energy()
    # it fell onto the plane and slid or rolled there (seed 3 comes to rest on a flat side)
    assert energy.dissipated_friction > 1e-5
    assert energy.relative_error < 0.003


@pytest.mark.parametrize("law", ["linear", "hertz"])
@pytest.mark.parametrize("cells", [10, 20])
def test_refined_forces_of_a_pressed_sphere_have_no_grid_floor(cells, law):
    """A level-set sphere of diameter D pressed 2 % of D into a plane and into a copy of itself,
    random orientations: sampled, the force errs by the grid's and the nodes' error (10-20 % at
    300 nodes); refined, the law's closed form (``kn delta``, ``kn delta^1.5``) to 1 % at ``D/10``
    and 0.3 % at ``D/20`` (measured for the linear law: 0.12-0.32 % and 0.02-0.05 %)."""
    diameter, kn = 2 * R, 1.0
    pk = pack([Shape.from_level_set(LevelSet.sphere(R, diameter / cells), 300, seed=1)])
    delta = 0.02 * diameter
    rng = np.random.default_rng(cells)
    mat = Material("m", density=RHO, kn=kn, normal_law=law)
    f_ref = kn * delta if law == "linear" else kn * delta**1.5
    # the Hertz force's relative error is 1.5 times the depth's
    tol = (0.01 if cells == 10 else 0.002) * (1.0 if law == "linear" else 1.5)
    for q in random_quaternions(4, rng):
        f = _force_on_a_plane(pk, mat, R - delta, q)
        assert f[2] == pytest.approx(f_ref, rel=tol)
        assert np.hypot(f[0], f[1]) < tol * f_ref
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        qs = random_quaternions(2, rng)
        pair = Scene(
            Particles.at(0, [[0, 0, 0], (2 * R - delta) * u], orientation=qs, material="m"),
            (mat,),
            options=EngineOptions(overlap_tolerance=1.0, contact_refinement=4),
        )
        f = Simulation(pair, pk, parallel=False).force[0]
        np.testing.assert_allclose(f, -f_ref * u, atol=tol * f_ref)


def test_every_refined_point_lies_on_its_grain_next_to_corners():
    # a long move next to a corner lands far off the surface; one Newton step back may leave the
    # point off the grain, its depth then another point's (lsdem.engine.refine.LANDING)
    from lsdem.engine.contact import build_geometry
    from lsdem.engine.refine import _world_phi

    h = 0.1
    box = pack([Shape.from_level_set(LevelSet.superellipsoid((1.0, 0.8, 0.6), (0.3, 0.3), h), 200, seed=0)])
    spacing = float(build_geometry(box).node_spacing[0])
    grid = (box.phi, box.grid_offset, box.grid_dims, box.grid_origin, box.grid_spacing)
    rng = np.random.default_rng(3)
    worst, searched = 0.0, 0
    for _ in range(60):
        rot = np.zeros((2, 3, 3))
        rotation_matrices(random_quaternions(2, rng), rot)
        d = rng.normal(size=3)
        pos = np.array([[0.0, 0.0, 0.0], 1.2 * d / np.linalg.norm(d)])
        world = box.nodes_of(0) @ rot[0].T
        phi, _ = box.evaluate(0, (world - pos[1]) @ rot[1])
        for k in np.flatnonzero(phi < 0.5 * spacing):
            x, y, z, *_ = deepest_point(
                *grid, rot, pos, 0, 0, 0, 1, False, 0.0, 0.0, 0.0, 0.0, *world[k], 0.3, spacing, 4, bool(phi[k] > 0)
            )
            worst = max(worst, abs(_world_phi(*grid, 0, rot, pos, 0, x, y, z)[0]) / h)
            searched += 1
    # without the second Newton step and its refusal: 0.019 h
    assert searched > 500 and worst < 2e-3


def _box_pair_records(box, mat, q, offset, refinement):
    scene = Scene(
        Particles.at([0, 0], [[0, 0, 0], offset], orientation=q, material="m"),
        (mat,),
        gravity=(0, 0, 0),
        time_step=TimeStep(safety=0.02),
        options=EngineOptions(contact_refinement=refinement, overlap_tolerance=1.0),
    )
    return Simulation(scene, box, parallel=False).contact_records()


@pytest.mark.filterwarnings("ignore")
def test_the_refined_force_is_the_gradient_of_its_energy_where_corners_meet_faces():
    # the linear law's energy kn d^2 / 2 of the patch's depth d: the force on grain 0 must be
    # -kn d grad_x0 d (finite differences of the depth), whichever corners and faces meet; the
    # mean of the two sides' normals, or a depth from a point off the grain, is not a gradient
    # (it pumped energy into lasting contacts of angular grains)
    kn = 1e5
    box = pack([Shape.from_level_set(LevelSet.superellipsoid((0.5, 0.4, 0.3), (0.3, 0.3), 0.05), 300, seed=0)])
    mat = Material("m", density=1000.0, kn=kn, damping_ratio=0.0, friction=0.0)
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(100):
        q = random_quaternions(2, rng)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        lo, hi = 0.3, 1.5  # the distance along d at which the pair starts touching
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            r = _box_pair_records(box, mat, q, mid * d, 4)
            lo, hi = (mid, hi) if len(r["depth"]) and r["depth"].max() > 0 else (lo, mid)
        base = (lo - 0.004) * d
        r = _box_pair_records(box, mat, q, base, 4)
        if len(r["depth"]) != 1:
            continue
        grad = np.zeros(3)
        for a in range(3):
            step = np.zeros(3)
            step[a] = 1e-5  # moving grain 1 by -step is moving grain 0 by +step
            plus, minus = (_box_pair_records(box, mat, q, base - s * step, 4)["depth"] for s in (1, -1))
            if len(plus) != 1 or len(minus) != 1:
                break
            grad[a] = (plus[0] - minus[0]) / 2e-5
        else:
            errors.append(np.linalg.norm(r["force"][0] / (kn * r["depth"][0]) + grad))
    errors = np.array(errors)
    # before the mending: median 0.011, largest 0.11
    assert len(errors) > 80 and np.median(errors) < 0.004 and errors.max() < 0.08
