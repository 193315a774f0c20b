"""Sampled and harvested pair data: labels from the oracle, distributions, files."""

import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import kstest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "lsdem"))
from _shapes import fibonacci_sphere, packed_of  # noqa: E402

import lsdem  # noqa: E402
from lsdem.engine.pair_gap import pair_gap  # noqa: E402
from ml.classifier import ModelError  # noqa: E402
from ml.contact_data import COMPRESSED, SAMPLED, SETTLING, DepositConfig, PairSet, concat, harvest_deposit, sample_pairs  # noqa: E402

SAMPLE = Path(__file__).resolve().parents[2] / "data_samples" / "sample_library.h5"
R1, R2 = 0.01, 0.006


@pytest.fixture(scope="module")
def spheres():
    return packed_of(fibonacci_sphere(R1, n=800, spacing=R1 / 10), fibonacci_sphere(R2, n=800, spacing=R1 / 10))


@pytest.fixture(scope="module")
def sampled(spheres):
    return sample_pairs(spheres, 3000, seed=4)


def test_sampled_gaps_are_the_oracle_and_near_contact(spheres, sampled):
    s = sampled
    assert len(s) == 3000 and np.all(s.source == SAMPLED) and np.all(s.pos_a == 0)
    again = pair_gap(spheres, s.shape_a, s.pos_a, s.rot_a, s.shape_b, s.pos_b, s.rot_b)
    np.testing.assert_array_equal(s.gap, again.gap)
    # spheres: the gap is the centre distance less the radii (to the node discretisation)
    radius = np.array([R1, R2])
    d = np.linalg.norm(s.pos_b - s.pos_a, axis=1)
    # within the grid box (3 spacings of padding); beyond it phi is a lower bound of the distance
    err = s.gap - (d - radius[s.shape_a] - radius[s.shape_b])
    inside = s.gap < 2 * R1 / 10
    assert inside.mean() > 0.6
    assert np.abs(err[inside]).max() < 0.01 * R1 and err.max() < 0.01 * R1
    rmin = np.minimum(radius[s.shape_a], radius[s.shape_b])
    g = s.gap / rmin
    # half the targets are Laplace(0, 0.03): P(|g| < 0.03) = 0.5 (1 - e^-1) = 0.32 from them alone,
    # plus 0.06 / 0.63 of the uniform half; the gap is the target to the bisection's resolution
    near = np.mean(np.abs(g) < 0.03)
    assert 0.30 < near < 0.45
    assert 0.2 < s.contact.mean() < 0.5
    assert g.max() < 0.61 and g.min() > -0.6


def test_relative_orientation_and_direction_are_uniform(sampled):
    q = np.einsum("pki,pkj->pij", sampled.rot_a, sampled.rot_b)
    angle = np.arccos(np.clip((np.trace(q, axis1=1, axis2=2) - 1) / 2, -1, 1))
    # Haar measure on SO(3): the rotation angle has CDF (theta - sin theta) / pi
    assert kstest(angle, lambda t: (t - np.sin(t)) / np.pi).pvalue > 1e-3
    u = sampled.pos_b / np.linalg.norm(sampled.pos_b, axis=1)[:, None]
    assert np.abs(u.mean(axis=0)).max() < 4 / np.sqrt(3 * len(u))
    assert kstest(u[:, 2], "uniform", args=(-1, 2)).pvalue > 1e-3  # uniform on the sphere: z uniform


def test_save_load_and_provenance(spheres, sampled, tmp_path):
    path = sampled.save(tmp_path / "pairs.npz")
    back = PairSet.load(path, spheres)
    np.testing.assert_array_equal(back.gap, sampled.gap)
    np.testing.assert_array_equal(back.rot_b, sampled.rot_b)
    prov = back.provenance
    assert prov["seed"] == 4 and prov["n"] == 3000 and prov["lsdem_version"] == lsdem.__version__
    assert prov["library_fingerprint"] == lsdem.learned.surrogate.library_fingerprint(spheres)
    other = packed_of(fibonacci_sphere(R1, n=800, spacing=R1 / 10))
    with pytest.raises(ModelError, match="pairs.npz: .*another library"):
        PairSet.load(path, other)
    with pytest.raises(ModelError, match="no such pair data set"):
        PairSet.load(tmp_path / "nothing.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(ModelError, match="bad.npz: not a readable"):
        PairSet.load(tmp_path / "bad.npz")
    both = concat([sampled, sampled.subset(np.arange(10))])
    assert len(both) == 3010 and both.provenance["library_fingerprint"] == prov["library_fingerprint"]


def test_harvest_deposit_records_neighbour_pairs_with_labels():
    pk = lsdem.ParticleLibrary.load(SAMPLE).packed
    h = harvest_deposit(pk, DepositConfig(n_grains=16, seed=3, settle_states=2, compress_states=1))
    assert set(np.unique(h.source)) == {SETTLING, COMPRESSED}
    assert set(np.unique(h.group)) == {0, 1, 2}
    again = pair_gap(pk, h.shape_a, h.pos_a, h.rot_a, h.shape_b, h.pos_b, h.rot_b)
    np.testing.assert_array_equal(h.gap, again.gap)
    reach = pk.bounding_radius[h.shape_a] + pk.bounding_radius[h.shape_b]
    dist = np.linalg.norm(h.pos_a - h.pos_b, axis=1)
    np.testing.assert_array_equal(h.spheres_overlap, dist < reach)
    # neighbour-list pairs: within the bounding spheres plus the skin (0.1 median radius)
    assert np.all(dist < reach + 0.1 * np.median(pk.bounding_radius) + 1e-12)
    assert h.contact.sum() >= 5 and (~h.contact).sum() >= 5
    # a settled bed under its weight: overlaps are small (kn sized for 0.1 % of D50)
    assert h.overlap.max() < 0.05 * pk.bounding_radius.max()
    assert h.provenance["config"]["n_grains"] == 16 and h.provenance["compress_steps"] > 0
