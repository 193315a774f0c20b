"""Contact-patch records (lsdem.engine.records, Simulation.contact_records) against a plain-numpy
oracle of the patch geometry (tests/_naive.py) and against the engine's own per-pair forces."""

import numpy as np
import pytest
from _naive import naive_patches
from _scenarios import R
from _shapes import two_ellipsoids

from lsdem.engine.records import patch_records
from lsdem.engine.scene import EngineOptions, Material, Scene, TimeStep, place_random
from lsdem.engine.simulation import Simulation
from lsdem.engine.state import random_quaternions, rotation_matrices
from lsdem.engine.walls import Wall


def _cluster(n, seed):
    rng = np.random.default_rng(seed)
    pos = rng.random((n, 3)) * 0.06
    return pos, random_quaternions(n, rng), rng.integers(0, 2, n)


def test_patch_records_match_the_numpy_patch_geometry():
    pk = two_ellipsoids()
    pos, quat, sid = _cluster(14, seed=5)
    rot = np.zeros((len(pos), 3, 3))
    rotation_matrices(quat, rot)
    pi, pj = np.triu_indices(len(pos), k=1)
    rec, gap = patch_records(pk, pos, rot, sid, pi, pj, exhaustive=True, refinement=0)
    ref = naive_patches(pk, pos, quat, sid)
    assert len(ref) >= 5 and len(rec["pair"]) == len(ref)
    got = sorted(zip(rec["pair_i"].tolist(), rec["pair_j"].tolist(), rec["depth"].tolist(), range(len(ref))))
    want = sorted((i, j, d, k) for k, (i, j, _, _, d) in enumerate(ref))
    for (i, j, d, a), (i2, j2, d2, b) in zip(got, want):
        assert (i, j) == (i2, j2)
        assert d == pytest.approx(d2, rel=1e-9)
        np.testing.assert_allclose(rec["point"][a], ref[b][2], atol=1e-12)
        np.testing.assert_allclose(rec["normal"][a], ref[b][3], atol=1e-9)
    # the unit linear law: normal force = depth, force along the normal
    np.testing.assert_allclose(rec["normal_force"], rec["depth"])
    np.testing.assert_allclose(rec["force"], rec["depth"][:, None] * rec["normal"], atol=1e-15)
    # exhaustive gap: negative exactly for the pairs with a patch, minus the deepest node
    touching = np.zeros(len(pi), bool)
    touching[rec["pair"]] = True
    np.testing.assert_array_equal(gap < 0, touching)
    deepest = np.zeros(len(pi))
    np.maximum.at(deepest, rec["pair"], rec["depth"])
    np.testing.assert_allclose(-gap[touching], deepest[touching], rtol=1e-12)


@pytest.mark.parametrize("law,kn,refinement", [("linear", 1e4, 0), ("volumetric", 1e10, 0), ("linear", 1e4, 4)])
def test_simulation_records_add_up_to_the_pair_forces(law, kn, refinement):
    """Mid-run, with friction, damping and walls: the patch forces of each pair sum to the
    pair's force of the last step, and the run is not changed by asking for them (refined too)."""
    pk = two_ellipsoids()
    parts = place_random(pk.bounding_radius, 16, [0, 0, 0], [0.1, 0.1, 0.25], material="m", seed=2)
    mat = Material("m", density=2500.0, kn=kn, normal_law=law, restitution=0.5, friction=0.5)
    box = Wall("box", "m", lower=(0, 0, 0), upper=(0.1, 0.1, 0.4))
    scene = Scene(
        parts,
        (mat,),
        walls=(box,),
        gravity=(0, 0, -9.81),
        time_step=TimeStep(safety=0.05),
        options=EngineOptions(contact_refinement=refinement),
    )
    sim = Simulation(scene, pk)
    twin = Simulation(scene, pk)
    steps = int(0.25 / sim.dt)
    sim.step(steps)
    twin.step(steps)
    rec = sim.contact_records(capacity=1)
    total = np.zeros((sim.pairs.n, 3))
    np.add.at(total, rec["pair"], rec["force"])
    scale = np.abs(sim.pairs.out_f).max()
    assert scale > 0 and (rec["pair_j"] >= sim.state.n).any() and (rec["pair_j"] < sim.state.n).any()
    np.testing.assert_allclose(total, sim.pairs.out_f, atol=1e-12 * scale)
    np.testing.assert_allclose(np.linalg.norm(rec["normal"], axis=1), 1.0, rtol=1e-12)
    assert (rec["depth"] > 0).all()
    np.testing.assert_array_equal(np.unique(rec["pair"]), np.nonzero(sim.pairs.out_e[:, 7] > 0)[0])
    sim.step(50)
    twin.step(50)
    np.testing.assert_array_equal(sim.state.position, twin.state.position)


def test_patch_records_reject_indices_outside_the_configuration():
    pk = two_ellipsoids()
    with pytest.raises(Exception, match="pair indices outside"):
        patch_records(pk, np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)), [0, 1], [0], [5])
    assert R > 0
