"""Narrow and broad phase against plain-numpy oracles (tests/_naive.py)."""

import numpy as np
import pytest

from _naive import naive_forces, naive_pairs
from _shapes import ellipsoid_shape, packed_of
from lsdem.broadphase import build_pairs
from lsdem.contact import build_geometry
from lsdem.scene import EngineOptions, Material, Particles, Scene
from lsdem.simulation import Simulation
from lsdem.state import random_quaternions

_LIB = {}


def lib():
    if "pk" not in _LIB:
        _LIB["pk"] = packed_of(ellipsoid_shape((0.02, 0.012, 0.008), n_nodes=300, seed=1),
                               ellipsoid_shape((0.012, 0.01, 0.009), n_nodes=200, seed=2))
    return _LIB["pk"]


def _cluster(n, seed):
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 3)) * 0.06
    return pos, random_quaternions(n, rng), rng.integers(0, 2, n)


@pytest.mark.parametrize("law,kn", [("linear", 1e4), ("volumetric", 1e10)])
def test_contact_loop_matches_naive_all_pairs(law, kn):
    pk = lib()
    pos, quat, sid = _cluster(14, seed=5)
    scene = Scene(Particles.at(sid, pos, orientation=quat, material="m"),
                  (Material("m", kn=kn, normal_law=law),), options=EngineOptions(overlap_tolerance=10.0))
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


def test_node_clusters_partition_the_nodes():
    pk = lib()
    g = build_geometry(pk, leaf_size=16)
    assert sorted(g.cluster_nodes.tolist()) == list(range(len(pk.nodes)))
    for c in range(len(g.cluster_radius)):
        members = g.cluster_nodes[g.cluster_node_start[c]:g.cluster_node_start[c + 1]]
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
