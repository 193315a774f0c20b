"""The bulk measures a run records per frame (pipelines.bulk_measures, from lsdem.analysis), against
hand counts and closed forms."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

import lsdem
from lsdem.analysis import lower_bed_region, wall_force
from pipelines.bulk_measures import CUT_FRACTION, bulk_measures

R = 1e-3


@pytest.fixture(scope="module")
def sphere():
    """One level-set sphere of radius R (R/10 grid), packed."""
    shape = lsdem.Shape.from_level_set(lsdem.LevelSet.sphere(R, R / 10), n_nodes=400)
    return lsdem.pack([shape])


def _frame(packed, position, contacts=None):
    n = len(position)
    state = SimpleNamespace(
        position=np.asarray(position, float),
        quaternion=np.tile([1.0, 0, 0, 0], (n, 1)),
        shape_id=np.zeros(n, np.int64),
        n=n,
    )
    contacts = contacts or {"pair_i": np.zeros(0, np.int64), "pair_j": np.zeros(0, np.int64)}
    return SimpleNamespace(state=state, packed=packed, contacts=lambda: contacts)


def _cap(depth):
    """Fraction of a sphere of radius R below a plane ``depth`` above its lowest point."""
    h = min(max(depth, 0.0), 2 * R)
    return h * h * (3 * R - h) / (4 * R**3)


def test_packing_fraction_of_a_cubic_lattice_below_the_cut(sphere):
    n = 4
    grid = np.arange(n) * 2 * R + R
    pos = np.array([(x, y, z) for x in grid for y in grid for z in grid])
    box = (np.zeros(3), np.array([2 * R * n, 2 * R * n, 3 * R * n]))
    measured = bulk_measures(_frame(sphere, pos), box)["packing_fraction"]
    # bed 8 R high (the sphere tops): the cut at 0.8 x 8 R = 6.4 R leaves three whole layers and
    # caps 0.4 R deep of the fourth
    cut = CUT_FRACTION * 2 * R * n
    layers = sum(_cap(cut - (z - R)) for z in grid)
    exact = n * n * layers * (4 / 3 * math.pi * R**3) / ((2 * R * n) ** 2 * cut)
    assert layers == pytest.approx(3 + _cap(0.4 * R))
    # the level-set volume is within 1e-3 of the sphere's, a sampled cap within 1 % of a grain
    assert measured == pytest.approx(exact, rel=5e-3)
    assert math.isnan(bulk_measures(_frame(sphere, pos), None)["packing_fraction"])  # no box, no region


def test_the_region_is_the_box_below_the_cut(sphere):
    pos = np.array([[2 * R, 2 * R, R], [2 * R, 2 * R, 5 * R]])
    lower, upper = np.array([0.0, 0.0, 0.0]), np.array([4 * R, 4 * R, 10 * R])
    lo, hi = lower_bed_region(sphere, pos, np.tile([1.0, 0, 0, 0], (2, 1)), np.zeros(2, int), 0.5, lower, upper)
    top = 5 * R + sphere.nodes[:, 2].max()
    np.testing.assert_allclose(lo, lower)
    np.testing.assert_allclose(hi, [4 * R, 4 * R, 0.5 * top])
    with pytest.raises(lsdem.LsdemError, match="fraction must lie in"):
        lower_bed_region(sphere, pos, np.tile([1.0, 0, 0, 0], (2, 1)), np.zeros(2, int), 1.5)


def test_coordination_counts_grain_pairs_once_and_skips_walls(sphere):
    # pair (0, 1) twice (two patches), (1, 2) once, grain 2 on wall plane 3 (j = 7 >= 4), grain 0 on plane 1
    contacts = {"pair_i": np.array([0, 0, 1, 2, 0]), "pair_j": np.array([1, 1, 2, 7, 5])}
    frame = _frame(sphere, np.zeros((4, 3)) + np.arange(4)[:, None] * 3 * R, contacts)
    assert bulk_measures(frame, None)["coordination"] == pytest.approx(2 * 2 / 4)


def test_wall_force_sums_the_planes_of_one_wall():
    # 3 grains; planes 0-1 belong to wall 0, plane 2 to wall 1 (pair_j = 3 + plane)
    contacts = {
        "pair_i": np.array([0, 1, 2, 0, 1]),
        "pair_j": np.array([3, 4, 5, 1, 5]),
        "force": np.array([[0, 0, 1.0], [0, 2.0, 0], [0, 0, -4.0], [9.0, 9, 9], [0, 0, -1.5]]),
    }
    owner = np.array([0, 0, 1])
    np.testing.assert_allclose(wall_force(contacts, owner, 0, 3), [0, -2.0, -1.0])
    np.testing.assert_allclose(wall_force(contacts, owner, 1, 3), [0, 0, 5.5])
    np.testing.assert_allclose(wall_force(contacts, owner, 2, 3), [0, 0, 0])
