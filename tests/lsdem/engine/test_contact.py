"""Narrow and broad phase against plain-numpy oracles (tests/_naive.py)."""

import numpy as np
import pytest
from _naive import naive_forces, naive_node_gap, naive_pairs
from _shapes import packed_of, two_ellipsoids

from lsdem.engine.broadphase import build_pairs
from lsdem.engine.contact import build_geometry
from lsdem.engine.scene import EngineOptions, Material, Particles, Scene
from lsdem.engine.simulation import Simulation
from lsdem.engine.state import random_quaternions

lib = two_ellipsoids


def _cluster(n, seed):
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 3)) * 0.06
    return pos, random_quaternions(n, rng), rng.integers(0, 2, n)


@pytest.mark.parametrize("law,kn", [("linear", 1e4), ("volumetric", 1e10)])
def test_contact_loop_matches_naive_all_pairs(law, kn):
    pk = lib()
    pos, quat, sid = _cluster(14, seed=5)
    scene = Scene(
        Particles.at(sid, pos, orientation=quat, material="m"),
        (Material("m", kn=kn, normal_law=law),),
        options=EngineOptions(overlap_tolerance=10.0, contact_refinement=0),
    )
    sim = Simulation(scene, pk)
    ref_f, ref_t = naive_forces(pk, sim.state.position, sim.state.quaternion, sid, kn, law)
    assert sim.contact_count() >= 5
    assert np.abs(ref_f).max() > 0
    scale = np.abs(ref_f).max()
    np.testing.assert_allclose(sim.force, ref_f, atol=1e-9 * scale, rtol=1e-9)
    np.testing.assert_allclose(sim.torque, ref_t, atol=1e-9 * scale * 0.02, rtol=1e-9)
    # Newton's third law and zero net torque about the origin
    assert np.abs(sim.force.sum(0)).max() < 1e-12 * scale
    total = sim.torque.sum(0) + np.cross(sim.state.position, sim.force).sum(0)
    assert np.abs(total).max() < 1e-12 * scale


@pytest.mark.parametrize("margin_of_radius", [0.0, 0.3])
def test_pair_gap_is_a_bound_and_exact_below_the_margin(margin_of_radius):
    """out_gap never exceeds the node gap with every node evaluated, equals it below the margin,
    and widening the rejections by the margin leaves the forces bit for bit unchanged."""
    pk = lib()
    pos, quat, sid = _cluster(14, seed=5)
    scene = Scene(
        Particles.at(sid, pos, orientation=quat, material="m"),
        (Material("m", kn=1e4),),
        options=EngineOptions(overlap_tolerance=10.0, coherence=False, contact_refinement=0),
    )
    sim = Simulation(scene, pk)
    force = sim.force.copy()
    margin = margin_of_radius * float(pk.bounding_radius.min())
    sim.margin = margin
    sim.compute_forces(spring_dt=0.0)
    np.testing.assert_array_equal(sim.force, force)
    n = sim.state.n
    grains = np.nonzero(sim.pair_j < n)[0]
    assert len(grains) > 20
    checked = 0
    for p in grains:
        i, j = int(sim.pair_i[p]), int(sim.pair_j[p])
        ref = naive_node_gap(pk, sim.state.position, sim.state.quaternion, sid, i, j)
        assert sim.pairs.out_gap[p] <= ref + 1e-12
        if ref < margin or ref < 0:
            checked += 1
            assert sim.pairs.out_gap[p] == pytest.approx(ref, abs=1e-12)
    assert checked >= 5


def test_node_clusters_partition_the_nodes():
    pk = lib()
    g = build_geometry(pk, leaf_size=16)
    assert sorted(g.cluster_nodes.tolist()) == list(range(len(pk.nodes)))
    for c in range(len(g.cluster_radius)):
        members = g.cluster_nodes[g.cluster_node_start[c] : g.cluster_node_start[c + 1]]
        assert len(members) <= 16
        d = np.linalg.norm(pk.nodes[members] - g.cluster_centre[c], axis=1)
        assert d.max() <= g.cluster_radius[c] + 1e-15


@pytest.mark.parametrize("ratio", [1.0, 10.0])
def test_broadphase_matches_brute_force_polydisperse(ratio):
    rng = np.random.default_rng(2)
    n = 300
    radius = np.where(rng.random(n) < 0.1, ratio, 1.0) * 0.01
    pos = rng.random((n, 3)) * 0.25
    pi, pj = build_pairs(pos, radius, 0.002)
    got = list(zip(pi.tolist(), pj.tolist()))
    assert got == naive_pairs(pos, radius, 0.002)  # same pairs, in (i, j) order
    assert len(got) > 50


# ---------------------------------------------------------------------------- multi-patch contacts

_U = {}


def u_library():
    from _shapes import fibonacci_sphere, u_shape

    if "pk" not in _U:
        u = u_shape()
        _U["pose"] = u.pose
        _U["pk"] = packed_of(u, fibonacci_sphere(0.0065, n=1500, spacing=0.0005))
    return _U["pk"], _U["pose"]


def _u_world(pose, centre):
    """Position and quaternion placing the U's design frame at ``centre`` (world axes)."""
    from lsdem.engine.state import quaternion_from_matrix

    return np.asarray(centre) + pose.translation, quaternion_from_matrix(pose.rotation)


@pytest.mark.parametrize("law,kn", [("linear", 1e5), ("volumetric", 1e11)])
def test_u_grain_on_a_wall_has_two_patches(law, kn):
    """The two legs of a U pressed into a floor (tilted: different depths) are two contacts,
    each with its own depth and point; forces and torques match a per-node oracle."""
    from _naive import naive_wall_forces

    from lsdem.engine.walls import Wall

    pk, pose = u_library()
    x, q = _u_world(pose, (0.0, 0.0, 0.008 - 0.0002))
    tilt = np.array([np.cos(0.01), 0.0, np.sin(0.01), 0.0])  # 1.1 degrees about y
    from _naive import rotation

    from lsdem.engine.state import quaternion_from_matrix

    q = quaternion_from_matrix(rotation(tilt) @ rotation(q))
    x = rotation(tilt) @ x
    scene = Scene(
        Particles.at(0, [x], orientation=[q], material="m"),
        (Material("m", kn=kn, normal_law=law),),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        options=EngineOptions(overlap_tolerance=10.0, contact_refinement=0),
    )
    sim = Simulation(scene, pk)
    c = sim.contacts()
    assert c["patches"].tolist() == [2]
    ref_f, ref_t, patches = naive_wall_forces(
        pk, sim.state.position, sim.state.quaternion, [0], (0, 0, 1), 0.0, kn, law
    )
    assert patches.tolist() == [2]
    scale = np.abs(ref_f).max()
    np.testing.assert_allclose(sim.force, ref_f, atol=1e-9 * scale, rtol=1e-9)
    np.testing.assert_allclose(sim.torque, ref_t, atol=1e-9 * scale * 0.01, rtol=1e-9)
    # two distinct contacts: the tilt presses one leg deeper, so a torque about y remains
    assert abs(sim.torque[0, 1]) > 1e-3 * scale * 0.008


@pytest.mark.parametrize("law,kn", [("linear", 1e5), ("volumetric", 1e11)])
def test_u_grain_straddling_a_sphere_has_two_patches(law, kn):
    """A sphere between the legs of a U, off centre, touches both inner faces: two patches whose
    forces (opposite, unequal) and torques match the per-node oracle of every pair."""
    pk, pose = u_library()
    xu, qu = _u_world(pose, (0.0, 0.0, 0.0))
    xs = np.array([0.0002, 0.0, -0.003])  # gap 12 mm, diameter 13 mm: overlaps 0.3 (left), 0.7 mm (right)
    scene = Scene(
        Particles.at([0, 1], [xu, xs], orientation=[qu, [1, 0, 0, 0]], material="m"),
        (Material("m", kn=kn, normal_law=law),),
        options=EngineOptions(overlap_tolerance=10.0, contact_refinement=0),
    )
    sim = Simulation(scene, pk)
    c = sim.contacts()
    assert c["patches"].tolist() == [2]
    ref_f, ref_t = naive_forces(pk, sim.state.position, sim.state.quaternion, [0, 1], kn, law)
    scale = np.abs(ref_f).max()
    np.testing.assert_allclose(sim.force, ref_f, atol=1e-9 * scale, rtol=1e-9)
    np.testing.assert_allclose(sim.torque, ref_t, atol=1e-9 * scale * 0.01, rtol=1e-9)
    # the two faces push the sphere in opposite directions; the deeper (right) one wins
    assert sim.force[1, 0] < -0.1 * scale


def test_the_loops_cache_key_covers_every_module_whose_kernels_it_compiles_in():
    """Numba's disk cache of a function checks only its own file: every lsdem module whose jitted
    functions the contact loop calls (directly or through the refinement) must be in the key."""
    from lsdem.engine import contact, refine
    from lsdem.engine.laws import normal

    hashed = {m.__name__ for m in contact.inlined_modules()} | {contact.__name__}
    callers = [contact, refine]
    seen = set()
    while callers:
        module = callers.pop()
        for obj in vars(module).values():
            py_func = getattr(obj, "py_func", None)  # a numba dispatcher
            owner = getattr(py_func, "__module__", "") or ""
            if owner.startswith("lsdem.") and owner not in seen:
                seen.add(owner)
                if not owner.startswith(normal.__name__):  # the laws' registry key covers those
                    assert owner in hashed, owner
                    callers.append(__import__(owner, fromlist=["_"]))
    assert {"lsdem.engine.frames", "lsdem.shapes.cubic", "lsdem.engine.refine"} <= seen
