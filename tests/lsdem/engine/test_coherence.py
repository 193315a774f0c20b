"""Temporal coherence: the motion bound is a proof, and skipping pairs changes no force."""

import dataclasses

import numpy as np
import pytest
from _naive import naive_node_gap
from _shapes import two_ellipsoids
from scipy.spatial.transform import Rotation

from lsdem.engine.coherence import advance_paths
from lsdem.engine.scene import EngineOptions, Material, Particles, Scene, TimeStep, place_random
from lsdem.engine.simulation import Simulation

lib = two_ellipsoids


def _wxyz(rot):
    q = rot.as_quat()  # x, y, z, w
    return np.column_stack([q[:, 3], q[:, :3]])


def test_paths_add_translation_and_radius_times_rotation_angle():
    rng = np.random.default_rng(0)
    n = 50
    r0, r1 = Rotation.random(n, random_state=rng), Rotation.random(n, random_state=rng)
    x0, x1 = rng.normal(size=(n, 3)), rng.normal(size=(n, 3))
    q1 = _wxyz(r1)
    q1[::2] *= -1  # either sign of a quaternion is the same orientation
    radius = rng.random(n)
    path = np.full(n, 0.5)
    prev_x, prev_q = x0.copy(), _wxyz(r0)
    advance_paths(x1, q1, prev_x, prev_q, radius, path)
    angle = (r1 * r0.inv()).magnitude()
    np.testing.assert_allclose(path, 0.5 + np.linalg.norm(x1 - x0, axis=1) + radius * angle, rtol=1e-7, atol=1e-7)
    np.testing.assert_array_equal(prev_x, x1)
    np.testing.assert_array_equal(prev_q, q1)


def test_node_gap_falls_by_at_most_the_paths():
    """The claim the skipping rests on, against every node evaluated: random pairs, random moves."""
    pk = lib()
    rng = np.random.default_rng(4)
    h = float(pk.grid_spacing.min())
    checked = 0
    for _ in range(60):
        sid = rng.integers(0, 2, 2)
        r = pk.bounding_radius[sid]
        quat = _wxyz(Rotation.random(2, random_state=rng))
        u = rng.normal(size=3)
        pos = np.array([np.zeros(3), u / np.linalg.norm(u) * (r.sum() * rng.uniform(0.6, 1.1))])
        before = naive_node_gap(pk, pos, quat, sid, 0, 1)
        if before < 0:
            continue
        step = rng.normal(size=(2, 3)) * 0.1 * r[:, None]
        turn = Rotation.from_rotvec(rng.normal(size=(2, 3)) * 0.15)
        new_quat = _wxyz(turn * Rotation.from_quat(np.column_stack([quat[:, 1:], quat[:, 0]])))
        after = naive_node_gap(pk, pos + step, new_quat, sid, 0, 1)
        bound = (np.linalg.norm(step, axis=1) + r * turn.magnitude()).sum()
        assert after >= before - bound - 0.02 * h
        checked += 1
    assert checked >= 30


def _scene(coherence: bool, refinement: int = 0):
    placed = place_random(lib().bounding_radius, 14, (0, 0, 0), (0.14, 0.14, 0.14), seed=3, material="m")
    vel = 8.0 * (placed.position.mean(0) - placed.position)
    parts = Particles.at(
        placed.shape_id,
        placed.position,
        orientation=placed.orientation,
        velocity=vel,
        angular_velocity=np.random.default_rng(1).normal(size=(14, 3)) * 5.0,
        material="m",
    )
    return Scene(
        parts,
        (Material("m", kn=2e4, restitution=0.5, friction=0.3),),
        options=EngineOptions(overlap_tolerance=10.0, coherence=coherence, contact_refinement=refinement),
        time_step=TimeStep(safety=0.05),
    )


@pytest.mark.parametrize(
    "margin, refinement",
    # refined, the near misses of the candidate bands are skipped by their search's proof
    [(0.0, 0), (0.01, 0), (0.2, 0), (0.0, 4), (0.2, 4)],
)
def test_skipping_proven_pairs_changes_nothing(margin, refinement):
    ref = Simulation(_scene(False, refinement), lib())
    sc = _scene(True, refinement)
    sim = Simulation(dataclasses.replace(sc, options=dataclasses.replace(sc.options, coherence_margin=margin)), lib())
    contacts = 0
    clusters_skipped = []
    proofs = 0  # near misses of the refined contact proved apart, kept in the memory
    for _ in range(40):
        ref.step(10)
        sim.step(10)
        contacts += ref.contact_count()
        proofs = max(proofs, int(np.isfinite(sim.coherence.cluster_proof[:, 1]).sum()))
        clusters_skipped.append(sim.coherence.skipped_cluster_fraction(sim.margin))
        np.testing.assert_array_equal(sim.state.position, ref.state.position)
        np.testing.assert_array_equal(sim.state.angular_momentum, ref.state.angular_momentum)
        np.testing.assert_array_equal(sim.force, ref.force)
    assert contacts > 0
    assert (proofs > 0) == (refinement > 0)
    assert sim.coherence.skipped > 0.2 * (sim.coherence.skipped + sim.coherence.checked)
    # inside the pairs that were checked, clusters proven apart were skipped too
    assert max(clusters_skipped) > 0.2
    e_ref, e = ref.energy(), sim.energy()
    assert e.dissipated_friction == e_ref.dissipated_friction and e.balance_error == e_ref.balance_error
