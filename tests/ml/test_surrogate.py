"""The contact surrogate: torch model against the exported Numba kernel, symmetry, learning,
calibration, metrics, export and the regression heads."""

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "lsdem"))
from _shapes import fibonacci_sphere, packed_of  # noqa: E402

from lsdem import LevelSet, Shape  # noqa: E402
from lsdem.learned.surrogate import gate_probabilities, load_surrogate  # noqa: E402
from ml.classifier import ModelError  # noqa: E402
from ml.contact_data import sample_pairs  # noqa: E402
from ml.surrogate import (  # noqa: E402
    calibrate,
    export_surrogate,
    gate_metrics,
    gate_probability,
    pair_inputs,
    predict_contact,
    shape_descriptors,
    to_surrogate,
    train_gate,
    train_regressor,
)
from ml.train_surrogate import kernel_probability  # noqa: E402

R = (0.01, 0.006, 0.008)


@pytest.fixture(scope="module")
def packed():
    shapes = [fibonacci_sphere(r, n=300, spacing=r / 6) for r in R]
    shapes.append(Shape.from_level_set(LevelSet.ellipsoid((0.012, 0.007, 0.005), 0.001), 300))
    return packed_of(*shapes)


@pytest.fixture(scope="module")
def data(packed):
    return sample_pairs(packed, 4000, seed=1), sample_pairs(packed, 1500, seed=2)


@pytest.fixture(scope="module")
def trained(packed, data):
    torch.set_num_threads(1)
    return train_gate(data[0], packed, hidden=(24, 16), epochs=25, batch=128, seed=0)


def test_kernel_equals_torch_model(packed, data, trained):
    """The exported arrays evaluated by the Numba kernel give the torch model's probabilities."""
    test = data[1]
    p_torch = gate_probability(trained.model, test, packed)
    sur = to_surrogate(trained, packed, threshold=0.1)
    p_kernel = kernel_probability(sur, test)
    np.testing.assert_allclose(p_kernel, p_torch, rtol=1e-10, atol=1e-12)
    assert p_torch.std() > 0.2  # a spread of answers, not a constant
    # and on random poses far from the training distribution, through the public wrapper
    rng = np.random.default_rng(3)
    n = 25
    pos = rng.uniform(-0.03, 0.03, (n, 3))
    rot = Rotation.random(n, random_state=rng).as_matrix()
    sid = rng.integers(0, packed.n_shapes, n)
    i, j = np.triu_indices(n, 1)
    wrapped = gate_probabilities(sur, pos, rot, sid, i, j)
    from ml.contact_data import PairSet

    pairs = PairSet(
        shape_a=sid[i],
        shape_b=sid[j],
        pos_a=pos[i],
        pos_b=pos[j],
        rot_a=rot[i],
        rot_b=rot[j],
        gap=np.zeros(len(i)),
        overlap=np.zeros(len(i)),
        normal=np.zeros((len(i), 3)),
        point=np.zeros((len(i), 3)),
        source=np.zeros(len(i), np.int64),
        group=np.zeros(len(i), np.int64),
        spheres_overlap=np.zeros(len(i), bool),
        provenance={},
    )
    np.testing.assert_allclose(wrapped, gate_probability(trained.model, pairs, packed), rtol=1e-10, atol=1e-12)


def test_model_is_symmetric(packed, data, trained):
    test = data[1]
    swapped = test.subset(slice(None))
    swapped = type(test)(
        **{
            **swapped.__dict__,
            "shape_a": test.shape_b,
            "shape_b": test.shape_a,
            "pos_a": test.pos_b,
            "pos_b": test.pos_a,
            "rot_a": test.rot_b,
            "rot_b": test.rot_a,
        }
    )
    np.testing.assert_allclose(
        gate_probability(trained.model, swapped, packed),
        gate_probability(trained.model, test, packed),
        rtol=1e-12,
        atol=1e-14,
    )


def test_gate_separates_near_from_far_pairs(packed, data, trained):
    """Held-out sampled pairs: contacts get high probabilities, pairs far beyond delta low ones."""
    test = data[1]
    p = gate_probability(trained.model, test, packed)
    rmin = np.minimum(packed.bounding_radius[test.shape_a], packed.bounding_radius[test.shape_b])
    g = test.gap / rmin
    far = g > 0.2
    assert far.sum() > 200 and test.contact.sum() > 200
    assert np.median(p[test.contact]) > 0.8 and np.median(p[far]) < 0.2
    assert trained.history["validation"]["auc"] > 0.9
    assert trained.history["train_loss"][-1] < trained.history["train_loss"][0]


def test_calibration_and_metrics_by_hand():
    p = np.array([0.9, 0.3, 0.05, 0.6, 0.01, 0.2])
    contact = np.array([True, True, False, True, False, False])
    t = calibrate(p, contact, margin=0.0)
    assert t == pytest.approx(0.3)
    t1 = calibrate(p, contact, margin=1.0)
    assert t1 == pytest.approx(0.3 / (0.3 + 0.7 * np.e))  # odds divided by e
    with pytest.raises(ModelError, match="no pair in contact"):
        calibrate(p, np.zeros(6, bool))

    class Pairs:  # the fields gate_metrics reads
        gap = np.array([-1.0, -1.0, 0.5, -1.0, 5.0, 0.1])
        contact = gap < 0
        shape_a = shape_b = np.zeros(6, np.int64)
        spheres_overlap = np.array([True, True, True, True, False, True])

        def __len__(self):
            return 6

    m = gate_metrics(p, Pairs(), np.array([10.0]), threshold=0.4, delta=0.02)
    # safe: p < 0.4 -> pairs 1 (a contact: a miss), 2, 4, 5; candidates 0, 1, 2, 3, 5, of which
    # only pair 2 has gap / R >= delta; near (gap / R < delta): 0, 1, 3, 5, of which 1 and 5 safe
    assert m["n_contacts"] == 3 and m["misses"] == 1 and m["miss_rate"] == pytest.approx(1 / 3)
    assert m["skipped"] == pytest.approx(3 / 5) and m["skippable"] == pytest.approx(1 / 5)
    assert m["n_near"] == 4 and m["misses_near"] == 2
    # exact binomial (Clopper-Pearson) upper 95 % bound for 1 of 3
    from scipy.stats import beta

    assert m["miss_rate_upper95"] == pytest.approx(beta.ppf(0.95, 2, 2))


def test_export_and_load(packed, data, trained, tmp_path):
    path = export_surrogate(trained, packed, 0.2, tmp_path / "gate.npz", metadata={"note": "test"})
    sur = load_surrogate(path, packed)
    assert sur.threshold == 0.2 and sur.delta == trained.delta and sur.metadata["note"] == "test"
    assert sur.metadata["hidden"] == [24, 16]
    assert sur.shape_table.shape == (packed.n_shapes, shape_descriptors(packed).shape[1] + 4)
    test = data[1]
    np.testing.assert_allclose(
        kernel_probability(sur, test), gate_probability(trained.model, test, packed), rtol=1e-10, atol=1e-12
    )


def test_pose_features_are_relative(packed, data):
    test = data[1].subset(np.arange(50))
    ab, ba = pair_inputs(test, packed)
    g = Rotation.random(random_state=9).as_matrix()
    moved = type(test)(
        **{
            **test.__dict__,
            "pos_a": test.pos_a @ g.T + 1.0,
            "pos_b": test.pos_b @ g.T + 1.0,
            "rot_a": g[None] @ test.rot_a,
            "rot_b": g[None] @ test.rot_b,
        }
    )
    ab2, ba2 = pair_inputs(moved, packed)
    np.testing.assert_allclose(ab2, ab, atol=1e-9)
    np.testing.assert_allclose(ba2, ba, atol=1e-9)


def test_regressor_learns_sphere_contact_geometry(packed, data):
    """Spheres: the normal is the line of centres, the overlap the radii less the distance."""
    train = data[0]
    model = train_regressor(train, packed, hidden=(32, 32), epochs=30, batch=64, seed=0)
    test = data[1].subset(data[1].contact & (data[1].shape_a < 3) & (data[1].shape_b < 3))
    pred = predict_contact(model, test, packed)
    cos = np.einsum("ij,ij->i", pred["normal"], test.normal)
    assert np.median(cos) > np.cos(np.radians(15))
    rmin = np.minimum(packed.bounding_radius[test.shape_a], packed.bounding_radius[test.shape_b])
    err = np.abs(pred["overlap"] - test.overlap) / rmin
    # better than the best constant guess (the median overlap)
    ratio = test.overlap / rmin
    assert np.median(err) < 0.75 * np.median(np.abs(ratio - np.median(ratio)))


def test_train_surrogate_command_end_to_end(tmp_path):
    """Data, training, calibration and export on a tiny budget; the file loads for its library."""
    import lsdem
    from ml.train_surrogate import build, main

    lib_path = Path(__file__).resolve().parents[2] / "data_samples" / "sample_library.h5"
    out = tmp_path / "gate.npz"
    meta = build(
        lib_path, out, samples=400, grains=16, epochs=3, data_dir=tmp_path / "data", progress=False, log=lambda *a: None
    )
    packed = lsdem.ParticleLibrary.load(lib_path).packed
    sur = load_surrogate(out, packed)
    cal = meta["calibration"]
    assert cal["n_contacts"] > 0 and cal["misses"] == 0  # calibrated on these contacts
    assert sur.metadata["provenance"]["sampled"]["seed"] == 0
    assert sur.metadata["provenance"]["calibration_deposit"]["config"]["seed"] == 2
    assert sur.metadata["training"]["samples"] == 400
    assert {p.name for p in (tmp_path / "data").iterdir()} == {
        "sampled.npz",
        "deposit_train.npz",
        "deposit_calibration.npz",
    }
    # the command line reuses the kept data sets and writes the same file
    again = tmp_path / "again.npz"
    main(
        [
            str(lib_path),
            "-o",
            str(again),
            "--samples",
            "400",
            "--grains",
            "16",
            "--epochs",
            "3",
            "--data-dir",
            str(tmp_path / "data"),
            "--reuse-data",
            "--quiet",
        ]
    )
    np.testing.assert_array_equal(load_surrogate(again, packed).weights[0], sur.weights[0])
