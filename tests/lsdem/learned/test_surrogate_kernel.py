"""The surrogate gate kernel against a plain-numpy forward pass; the file checks of load_surrogate."""

import dataclasses

import numpy as np
import pytest
from _shapes import fibonacci_sphere, packed_of
from scipy.spatial.transform import Rotation

import lsdem
from lsdem.errors import SurrogateError
from lsdem.learned.surrogate import (
    LAYOUT_VERSION,
    Surrogate,
    gate_probabilities,
    library_fingerprint,
    load_surrogate,
    save_surrogate,
    shape_support,
)
from lsdem.shapes.packed import PackedLibrary


@pytest.fixture(scope="module")
def packed():
    return packed_of(*(fibonacci_sphere(r, n=60, spacing=r / 4) for r in (0.01, 0.006, 0.008)))


def random_surrogate(pk, hidden=(12, 7), fs=4, seed=0, **kw):
    rng = np.random.default_rng(seed)
    n_in = 13 + 2 * fs
    sup = shape_support(pk)
    sizes = [n_in, *hidden, 1]
    weights = tuple(rng.normal(size=(sizes[k + 1], sizes[k])) / np.sqrt(sizes[k]) for k in range(len(sizes) - 1))
    biases = tuple(rng.normal(size=sizes[k + 1]) * 0.3 for k in range(len(sizes) - 1))
    values = dict(
        weights=weights,
        biases=biases,
        shape_table=rng.normal(size=(pk.n_shapes, fs)),
        bounding_radius=pk.bounding_radius.copy(),
        support_start=sup[0],
        support_points=sup[1],
        feature_mean=rng.normal(size=n_in) * 0.1,
        feature_std=rng.uniform(0.5, 2.0, n_in),
        threshold=0.01,
        delta=0.05,
        library_fingerprint=library_fingerprint(pk),
        lsdem_version=lsdem.__version__,
        metadata={"note": "random weights"},
    )
    values.update(kw)
    return Surrogate(**values)


def naive_probability(sur, xa, Ra, sa, xb, Rb, sb):
    """Plain numpy: features of both orders, MLP, mean logit, sigmoid."""

    def reach(s, u):  # support function of the surrogate's support points
        return (sur.support_points[sur.support_start[s] : sur.support_start[s + 1]] @ u).max()

    def logit(xa, Ra, sa, xb, Rb, sb):
        s = sur.bounding_radius[sa] + sur.bounding_radius[sb]
        r = Ra.T @ (xb - xa) / s
        q = Ra.T @ Rb
        u = r / np.linalg.norm(r)
        rho_a, rho_b = reach(sa, u), reach(sb, -q.T @ u)
        gap = (np.linalg.norm(r) * s - rho_a - rho_b) / min(sur.bounding_radius[sa], sur.bounding_radius[sb])
        x = np.concatenate(
            [
                r,
                [np.linalg.norm(r)],
                q[:, 0],
                q[:, 1],
                [rho_a / s, rho_b / s, gap],
                sur.shape_table[sa],
                sur.shape_table[sb],
            ]
        )
        h = (x - sur.feature_mean) / sur.feature_std
        for k, (w, b) in enumerate(zip(sur.weights, sur.biases)):
            h = w @ h + b
            if k < len(sur.weights) - 1:
                h = np.maximum(h, 0.0)
        return h[0]

    z = 0.5 * (logit(xa, Ra, sa, xb, Rb, sb) + logit(xb, Rb, sb, xa, Ra, sa))
    return 1.0 / (1.0 + np.exp(-z))


def _system(pk, n=30, seed=1):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0, 0.05, (n, 3))
    rot = Rotation.random(n, random_state=rng).as_matrix()
    sid = rng.integers(0, pk.n_shapes, n)
    i, j = np.triu_indices(n, 1)
    return pos, rot, sid, i.astype(np.int64), j.astype(np.int64)


def test_kernel_matches_numpy_forward(packed):
    sur = random_surrogate(packed)
    pos, rot, sid, i, j = _system(packed)
    p = gate_probabilities(sur, pos, rot, sid, i, j)
    ref = np.array([naive_probability(sur, pos[a], rot[a], sid[a], pos[b], rot[b], sid[b]) for a, b in zip(i, j)])
    np.testing.assert_allclose(p, ref, rtol=1e-12, atol=1e-14)
    assert p.min() > 0.01 and p.max() < 0.99 and p.std() > 0.01  # a spread of answers, not saturated


def test_symmetric_and_frame_invariant(packed):
    sur = random_surrogate(packed, seed=3)
    pos, rot, sid, i, j = _system(packed, seed=4)
    p = gate_probabilities(sur, pos, rot, sid, i, j)
    np.testing.assert_allclose(gate_probabilities(sur, pos, rot, sid, j, i), p, rtol=1e-12)
    g = Rotation.random(random_state=5).as_matrix()
    moved = pos @ g.T + np.array([1.0, -2.0, 0.5])
    np.testing.assert_allclose(gate_probabilities(sur, moved, g[None] @ rot, sid, i, j), p, rtol=1e-9)


def test_walls_forced_and_unknown_shapes_go_exact(packed):
    sur = random_surrogate(packed)
    pos, rot, sid, i, j = _system(packed, n=6)
    n = len(pos)
    pi = np.r_[i, 0, 1]
    pj = np.r_[j, n, n + 3]  # two wall pairs
    exact = np.zeros(len(pi), bool)
    exact[:3] = True
    p = gate_probabilities(sur, pos, rot, sid, pi, pj, exact)
    assert np.all(p[:3] == 1.0) and np.all(p[-2:] == 1.0)
    assert np.all(p[3:-2] < 1.0)
    bad = sid.copy()
    bad[0] = packed.n_shapes  # not in the surrogate's table
    q = gate_probabilities(sur, pos, rot, bad, i, j)
    assert np.all(q[i == 0] == 1.0) and np.all(q[i != 0] < 1.0)


def test_save_load_round_trip(packed, tmp_path):
    sur = random_surrogate(packed)
    path = save_surrogate(tmp_path / "s.npz", sur)
    back = load_surrogate(path, packed)
    assert back.threshold == sur.threshold and back.delta == sur.delta and back.metadata == sur.metadata
    pos, rot, sid, i, j = _system(packed)
    np.testing.assert_array_equal(
        gate_probabilities(back, pos, rot, sid, i, j), gate_probabilities(sur, pos, rot, sid, i, j)
    )


def test_fingerprint_is_stable_and_sensitive(packed):
    again = packed_of(*(fibonacci_sphere(r, n=60, spacing=r / 4) for r in (0.01, 0.006, 0.008)))
    assert library_fingerprint(again) == library_fingerprint(packed)
    values = {f.name: getattr(packed, f.name).copy() for f in dataclasses.fields(PackedLibrary)}
    values["phi"][17] += 1e-7
    assert library_fingerprint(PackedLibrary(**values)) != library_fingerprint(packed)


def _rewrite(src, dst, **changes):
    with np.load(src) as z:
        data = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            data.pop(k)
        else:
            data[k] = v
    np.savez(dst, **data)
    return dst


def test_load_errors_name_the_file_and_field(packed, tmp_path):
    good = save_surrogate(tmp_path / "good.npz", random_surrogate(packed))
    with pytest.raises(SurrogateError, match="no such surrogate file"):
        load_surrogate(tmp_path / "missing.npz", packed)
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(good.read_bytes()[:200])
    with pytest.raises(SurrogateError, match="corrupt.npz.*corrupt or foreign"):
        load_surrogate(corrupt, packed)
    cases = {
        "layout_version": (dict(layout_version=np.int64(LAYOUT_VERSION + 1)), "'layout_version' is 2"),
        "missing": (dict(feature_std=None), "'feature_std' is missing"),
        "W1": (dict(W1=np.zeros((7, 5))), r"'W1' has shape \(7, 5\)"),
        "b0": (dict(b0=np.zeros(3)), r"'b0' has shape \(3,\)"),
        "outputs": (dict(W2=np.zeros((2, 7)), b2=np.zeros(2)), "2 outputs"),
        "mean": (dict(feature_mean=np.zeros(5)), "'feature_mean' has shape"),
        "nan": (dict(W0=np.full((12, 21), np.nan)), "'W0' holds NaN"),
        "support": (dict(support_points=np.ones((3, 3))), r"'support_points' has shape \(3, 3\)"),
        "start": (dict(support_start=np.array([0, 5, 5, 9])), "'support_start' must be a CSR pointer"),
        "threshold": (dict(threshold=np.float64(1.5)), "'threshold' = 1.5"),
        "activation": (dict(activation=np.str_("tanh")), "'activation' is 'tanh'"),
    }
    for name, (change, message) in cases.items():
        bad = _rewrite(good, tmp_path / f"{name}.npz", **change)
        with pytest.raises(SurrogateError, match=f"{name}.npz: .*{message}"):
            load_surrogate(bad, packed)


def test_load_rejects_another_library_and_warns_on_another_version(packed, tmp_path):
    path = save_surrogate(tmp_path / "s.npz", random_surrogate(packed))
    other_count = packed_of(fibonacci_sphere(0.01, n=60, spacing=0.0025))
    with pytest.raises(SurrogateError, match="'shape_table' has 3 shapes.*has 1: .*another library"):
        load_surrogate(path, other_count)
    other = packed_of(*(fibonacci_sphere(r, n=60, spacing=r / 4) for r in (0.01, 0.006, 0.009)))
    with pytest.raises(SurrogateError, match="'library_fingerprint'.*another library"):
        load_surrogate(path, other)
    old = save_surrogate(tmp_path / "old.npz", random_surrogate(packed, lsdem_version="0.0.1"))
    with pytest.warns(RuntimeWarning, match="lsdem 0.0.1"):
        load_surrogate(old, packed)


def test_wrapper_rejects_bad_arrays(packed):
    sur = random_surrogate(packed)
    pos, rot, sid, i, j = _system(packed, n=5)
    with pytest.raises(SurrogateError, match="rot must have shape"):
        gate_probabilities(sur, pos, rot[:3], sid, i, j)
    with pytest.raises(SurrogateError, match="pair_i must index"):
        gate_probabilities(sur, pos, rot, sid, i + 10, j)
    with pytest.raises(SurrogateError, match="exact must have shape"):
        gate_probabilities(sur, pos, rot, sid, i, j, exact=np.zeros(2, bool))
