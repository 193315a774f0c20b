"""Packing fraction, coordination, fabric and Love-Weber stress against hand-computed values."""

import math

import numpy as np
import pytest
from _shapes import fibonacci_sphere, packed_of, ring_sphere

from lsdem import analysis as A
from lsdem.engine.output import read_trajectory
from lsdem.engine.scene import Material, Output, Particles, Scene, TimeStep
from lsdem.engine.simulation import Simulation
from lsdem.engine.state import random_quaternions
from lsdem.engine.walls import Wall

R = 0.01
RHO = 2500.0
MASS = RHO * 4 / 3 * math.pi * R**3
KN = 1e4
G = 9.81


# ---------------------------------------------------------------------------- fabric


def test_fabric_of_the_six_axis_normals_is_isotropic():
    n = np.concatenate([np.eye(3), -np.eye(3)])
    F = A.fabric_tensor(n)
    np.testing.assert_allclose(F, np.eye(3) / 3, atol=1e-15)
    an = A.fabric_anisotropy(F)
    assert an["anisotropy"] == pytest.approx(0.0, abs=1e-14)
    assert an["deviator_norm"] == pytest.approx(0.0, abs=1e-14)


def test_fabric_of_normals_along_z():
    n = np.array([[0, 0, 1.0], [0, 0, -2.0], [0, 0, 0.5]])  # any length, any sign
    F = A.fabric_tensor(n)
    np.testing.assert_allclose(F, np.diag([0.0, 0.0, 1.0]), atol=1e-15)
    an = A.fabric_anisotropy(F)
    # D = diag(-1/3, -1/3, 2/3), a = 15/2 D = diag(-5/2, -5/2, 5): sqrt(3/2 (25/4 + 25/4 + 25)) = 7.5
    np.testing.assert_allclose(an["a_ij"], np.diag([-2.5, -2.5, 5.0]), atol=1e-14)
    assert an["anisotropy"] == pytest.approx(7.5, rel=1e-14)
    assert an["deviator_norm"] == pytest.approx(1.0, rel=1e-14)
    assert abs(an["principal_direction"][2]) == pytest.approx(1.0)
    np.testing.assert_allclose(an["eigenvalues"], [1.0, 0.0, 0.0], atol=1e-15)


def test_weighted_fabric_and_the_axisymmetric_anisotropy():
    # weight 3 along x, 1 along y and 1 along -y: F = diag(3/5, 2/5, 0)
    F = A.fabric_tensor([[1, 0, 0], [0, 1, 0], [0, -1, 0]], weights=[3.0, 1.0, 1.0])
    np.testing.assert_allclose(F, np.diag([0.6, 0.4, 0.0]), atol=1e-15)
    # normals on a cone of half-angle 30 degrees about z: F = diag(s/2, s/2, c) with s = 1/4, c = 3/4
    phi = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    cone = np.column_stack([0.5 * np.cos(phi), 0.5 * np.sin(phi), np.full(12, math.sqrt(0.75))])
    an = A.fabric_anisotropy(A.fabric_tensor(cone))
    a = an["a_ij"]
    # axisymmetric: the scalar is a_zz - a_xx = 15/2 (3/4 - 1/8)
    assert an["anisotropy"] == pytest.approx(7.5 * (0.75 - 0.125), rel=1e-12)
    assert an["anisotropy"] == pytest.approx(a[2, 2] - a[0, 0], rel=1e-12)


# ---------------------------------------------------------------------------- stress


def test_love_weber_stress_of_a_column_of_two_spheres_between_plates():
    # two spheres of radius r stacked along z, squeezed by plates with force f: sigma_zz = f L / V
    r, f = 0.01, 3.0
    force = np.array([[0, 0, f], [0, 0, -f], [0, 0, -f]])  # on the first grain of each contact
    branch = np.array([[0, 0, -r], [0, 0, 2 * r], [0, 0, r]])  # floor, pair (centres), top plate
    volume = (2 * r) ** 2 * 4 * r
    sigma = A.love_weber_stress(force, branch, volume)
    expected = np.zeros((3, 3))
    expected[2, 2] = f * 4 * r / volume
    np.testing.assert_allclose(sigma, expected, atol=1e-12)
    np.testing.assert_allclose(
        A.love_weber_stress(force, branch, volume, compression_positive=False), -expected, atol=1e-12
    )
    inv = A.stress_invariants(sigma)
    assert inv["p"] == pytest.approx(expected[2, 2] / 3)
    assert inv["q"] == pytest.approx(expected[2, 2])


def test_love_weber_stress_of_a_chain_with_a_tangential_force():
    # three grains on a chain along x, tension-free; one contact also sheared along y
    force = np.array([[-2.0, 0.5, 0.0], [-2.0, 0.0, 0.0]])
    branch = np.array([[0.02, 0.0, 0.0], [0.03, 0.0, 0.0]])
    sigma = A.love_weber_stress(force, branch, 1e-5)
    assert sigma[0, 0] == pytest.approx((2.0 * 0.02 + 2.0 * 0.03) / 1e-5)
    assert sigma[1, 0] == pytest.approx(-0.5 * 0.02 / 1e-5)
    assert sigma[0, 1] == 0.0


def _stack(tmp_path=None, steps=400, fields=Output().fields):
    """Two ring spheres stacked on a floor, started at their static overlaps, damped."""
    pk = packed_of(ring_sphere(R))
    z0 = R - 2 * MASS * G / KN
    z1 = z0 + 2 * R - MASS * G / KN
    parts = Particles.at(0, [[0, 0, z0], [0, 0, z1]], material="m")
    mat = Material("m", density=RHO, kn=KN, damping_ratio=0.7)
    t_c = math.pi * math.sqrt(MASS / 2 / KN)
    out = Output() if tmp_path is None else Output(path=str(tmp_path / "t.h5"), interval=100 * t_c / 50, fields=fields)
    scene = Scene(
        parts,
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        gravity=(0, 0, -G),
        time_step=TimeStep(dt=t_c / 50),
        output=out,
    )
    sim = Simulation(scene, pk)
    sim.run(steps * sim.dt)
    return sim


def test_love_weber_stress_of_a_settled_stack_equals_the_weight_moment():
    sim = _stack()
    c = A.contact_data(sim)
    assert len(c["pair_i"]) == 2 and c["wall"].sum() == 1
    # pair normal along the line of centres, oriented as the force on i
    pair = ~c["wall"]
    i = int(c["pair_i"][pair][0])
    up = 1.0 if i == 1 else -1.0  # the force on the top grain points up
    np.testing.assert_allclose(c["normal"][pair][0], [0, 0, up], atol=1e-6)
    np.testing.assert_allclose(c["normal"][c["wall"]][0], [0, 0, 1.0])
    assert c["normal_force"][c["wall"]][0] == pytest.approx(2 * MASS * G, rel=1e-3)
    # the wall contact point lies within the overlap below the floor
    assert abs(c["point"][c["wall"]][0, 2]) < 2 * MASS * G / KN
    # sum of (x_c - x_p) f over grains in equilibrium = sum m g z_p (plus z_c f_z on the floor ~ 0):
    # floor 2 m g (z0 - z_c), pair m g (z1 - z0); by hand 4 m g R less the overlaps
    volume = 1.0
    sigma = A.love_weber_stress(c["force"], c["branch"], volume)
    z = sim.state.position[:, 2]
    zc = c["point"][c["wall"]][0, 2]
    expected = MASS * G * (z.sum() - 2 * zc)
    assert sigma[2, 2] == pytest.approx(expected, rel=1e-3)
    assert sigma[2, 2] == pytest.approx(4 * MASS * G * R, rel=2e-3)
    assert abs(sigma[0, 0]) < 1e-6 * sigma[2, 2]
    # measure() uses the bed's box: 2R x 2R x ~4R
    m = A.measure(sim)
    lo, hi = m["region"]
    np.testing.assert_allclose(hi - lo, [2 * R, 2 * R, 4 * R], rtol=5e-3)  # nodes, not the surface
    assert m["stress"][2, 2] == pytest.approx(4 * MASS * G * R / np.prod(hi - lo), rel=3e-3)
    assert m["coordination"] == pytest.approx(1.0)  # one grain contact, two grains
    assert m["n_contacts"] == 1


def test_monitor_and_trajectory_series_follow_the_run(tmp_path):
    sim = _stack(tmp_path, steps=0)
    mon = A.Monitor()
    sim.run(300 * sim.dt, callback=mon)
    series = mon.series()
    assert series["stress"].shape[1:] == (3, 3) and len(series["time"]) == 3
    np.testing.assert_allclose(series["stress"][:, 2, 2], 4 * MASS * G * R / (16 * R**3), rtol=0.02)
    traj = read_trajectory(tmp_path / "t.h5")
    geo = A.trajectory_series(traj, sim.packed, wall_normal=sim.walls.normal, wall_offset=sim.walls.offset)
    assert len(geo["time"]) == len(traj["time"]) == 4
    np.testing.assert_allclose(geo["coordination"], 1.0)
    # one pair and one wall contact, both along z: F = diag(0, 0, 1)
    np.testing.assert_allclose(geo["fabric"][-1], np.diag([0, 0, 1.0]), atol=1e-6)
    frames = A.run_measured(sim, 2 * sim.dt, 2)
    assert len(frames["time"]) == 3
    assert frames["time"][-1] == pytest.approx(sim.time)


def test_stress_from_recorded_contacts_equals_the_weight_moment(tmp_path):
    sim = _stack(tmp_path, steps=0, fields=("position", "quaternion", "contacts"))
    sim.run(300 * sim.dt)
    traj = read_trajectory(tmp_path / "t.h5")
    rec = traj["contacts"]
    assert len(rec["start"]) == len(traj["time"]) + 1
    assert np.diff(rec["start"])[-1] == 2  # the pair and the floor
    series = A.trajectory_series(traj, sim.packed, wall_normal=sim.walls.normal, wall_offset=sim.walls.offset)
    volume = float(
        np.prod(np.diff(A.bed_region(sim.packed, sim.state.position, sim.state.quaternion, sim.state.shape_id), axis=0))
    )
    # started at the static overlaps: sigma_zz V = 4 m g R at every frame
    np.testing.assert_allclose(series["stress"][:, 2, 2] * volume, 4 * MASS * G * R, rtol=3e-3)
    np.testing.assert_allclose(series["p"], series["stress"][:, 2, 2] / 3, rtol=1e-2)


# ---------------------------------------------------------------------------- packing fraction


def _cubic(n, offset=0.0):
    a = 2 * R
    k = (np.arange(n) + 0.5) * a
    x = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3) + offset
    return x, a


def test_packing_fraction_of_simple_cubic_spheres_in_an_offset_box():
    pk = packed_of(fibonacci_sphere(R, n=200))
    x, a = _cubic(5)
    q = random_quaternions(len(x), np.random.default_rng(0))
    sid = np.zeros(len(x), np.int64)
    # any box of 3 x 3 x 3 lattice cells holds 27 spheres' worth, wherever it sits: pi / 6
    lo = np.array([0.8, 0.63, 1.1]) * a
    phi = A.packing_fraction(pk, x, q, sid, lo, lo + 3 * a)
    assert phi == pytest.approx(math.pi / 6, rel=3e-3)
    # the box [0, 5a]^3 holds every sphere whole
    assert A.packing_fraction(pk, x, q, sid, [0, 0, 0], [5 * a] * 3) == pytest.approx(math.pi / 6, rel=1e-12)
    # centroid counting: 27 centres in [a, 4a]^3
    assert A.packing_fraction(pk, x, q, sid, [a] * 3, [4 * a] * 3, method="centroid") == pytest.approx(
        math.pi / 6, rel=1e-12
    )


def test_packing_fraction_of_a_spherical_cap():
    pk = packed_of(fibonacci_sphere(R, n=200))
    h = 0.6 * R  # box from the sphere's bottom up to h above it
    lo, hi = np.array([-2 * R, -2 * R, -R]), np.array([2 * R, 2 * R, -R + h])
    cap = math.pi * h * h * (3 * R - h) / 3
    phi = A.packing_fraction(pk, [[0, 0, 0]], [[1, 0, 0, 0]], [0], lo, hi, resolution=40)
    assert phi * np.prod(hi - lo) == pytest.approx(cap, rel=0.01)


# ---------------------------------------------------------------------------- coordination


def test_coordination_of_a_hand_built_contact_list():
    # grains 0, 1, 2 in a triangle (0-1 twice: two patches), 3 hangs on 2, 4 alone, 0 on wall 0
    n = 5
    contacts = {"pair_i": np.array([0, 0, 1, 2, 2, 0]), "pair_j": np.array([1, 1, 2, 0, 3, n + 0])}
    z = A.coordination(contacts, n)
    np.testing.assert_array_equal(z["per_particle"], [2, 2, 3, 1, 0])
    assert z["mean"] == pytest.approx(8 / 5)
    assert z["n_contacts"] == 4
    np.testing.assert_array_equal(z["values"], [0, 1, 2, 3])
    np.testing.assert_array_equal(z["counts"], [1, 1, 2, 1])
    zw = A.coordination(contacts, n, include_walls=True)
    np.testing.assert_array_equal(zw["per_particle"], [3, 2, 3, 1, 0])
    zr = A.coordination(contacts, n, exclude_rattlers=True)
    np.testing.assert_array_equal(zr["rattler"], [False, False, False, True, True])
    np.testing.assert_array_equal(zr["per_particle"], [2, 2, 2, 0, 0])
    assert zr["mean"] == pytest.approx(2.0)
    assert zr["n_contacts"] == 3


def test_rattlers_are_removed_repeatedly():
    # a chain 0-1-2-3 ending on a triangle 3-4-5: the chain unravels, the triangle stays
    contacts = {"pair_i": np.array([0, 1, 2, 3, 4, 5]), "pair_j": np.array([1, 2, 3, 4, 5, 3])}
    zr = A.coordination(contacts, 6, exclude_rattlers=True)
    np.testing.assert_array_equal(zr["rattler"], [True, True, True, False, False, False])
    assert zr["mean"] == pytest.approx(2.0)
    assert A.coordination(contacts, 6)["mean"] == pytest.approx(12 / 6)


def test_detect_contacts_finds_touching_spheres_only():
    pk = packed_of(fibonacci_sphere(R, n=400))
    x = np.array([[0, 0, 0], [0, 0, 1.99 * R], [0, 0, 4.1 * R]])
    q = np.tile([1.0, 0, 0, 0], (3, 1))
    c = A.detect_contacts(
        pk, x, q, np.zeros(3, np.int64), wall_normal=np.array([[0, 0, 1.0]]), wall_offset=np.array([-0.99 * R])
    )
    pairs = sorted(zip(c["pair_i"].tolist(), c["pair_j"].tolist()))
    assert pairs == [(0, 1), (0, 3)]
    k = int(np.nonzero(c["pair_j"] == 1)[0][0])
    np.testing.assert_allclose(c["normal"][k], [0, 0, -1.0], atol=1e-3)  # on 0, from 1 towards 0
    np.testing.assert_allclose(c["branch"][k], [0, 0, 1.99 * R])
    assert c["point"][k, 2] == pytest.approx(0.995 * R, abs=0.01 * R)
