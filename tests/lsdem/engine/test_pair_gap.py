"""The exact pair oracle against analytic distances, a plain-numpy reference and the engine."""

from pathlib import Path

import numpy as np
import pytest
from _naive import rotation
from _shapes import TestShape as _Shape
from _shapes import fibonacci_sphere, packed_of
from scipy.spatial.transform import Rotation

from lsdem import LevelSet, ParticleLibrary
from lsdem.engine.pair_gap import pair_gap
from lsdem.engine.scene import EngineOptions, Material, Particles, Scene, TimeStep
from lsdem.engine.simulation import Simulation
from lsdem.errors import ShapeError

R1, R2 = 0.01, 0.006
H = 0.001
SAMPLE = Path(__file__).resolve().parents[3] / "data_samples" / "sample_library.h5"


@pytest.fixture(scope="module")
def sample_packed():
    return ParticleLibrary.load(SAMPLE).packed


def _spheres():
    return packed_of(fibonacci_sphere(R1, n=1500, spacing=H), fibonacci_sphere(R2, n=1500, spacing=H))


def ellipsoid(semi=(0.02, 0.012, 0.008), n=1500, seed=0):
    """Exact ellipsoid distance grid with random surface nodes plus the six vertices."""
    a = np.asarray(semi)
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    pts = np.concatenate([u * a, np.diag(a), -np.diag(a)])
    vol = 4 / 3 * np.pi * a.prod()
    inertia = vol / 5 * np.array([a[1] ** 2 + a[2] ** 2, a[0] ** 2 + a[2] ** 2, a[0] ** 2 + a[1] ** 2])
    return _Shape(LevelSet.ellipsoid(a, H), pts, np.full(len(pts), 1e-6), vol, inertia, a.max() * 1.0000001)


def _random_poses(n, seed):
    rng = np.random.default_rng(seed)
    return Rotation.random(n, random_state=rng).as_matrix(), Rotation.random(n, random_state=rng).as_matrix(), rng


def test_sphere_sphere_gap_is_distance_minus_radii():
    pk = _spheres()
    n = 200
    ra, rb, rng = _random_poses(n, 1)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    g = rng.uniform(-0.1, 0.2, n) * R2
    xa = rng.uniform(-0.05, 0.05, (n, 3))
    xb = xa + u * (R1 + R2 + g)[:, None]
    out = pair_gap(pk, np.zeros(n), xa, ra, np.ones(n), xb, rb)
    # Nodes are discrete: the node nearest to the line of centres is up to theta ~ 0.05 rad off
    # it (node spacing sqrt(4 pi / 1500) = 0.09 rad), which raises the gap by
    # R1 (1 + R1/R2) theta^2 / 2, at most 3.3e-3 R1 and 1.7e-3 R1 on average; trilinear
    # interpolation of the exact sphere distance errs by h^2 / 8R per axis (1e-2 h) below it.
    err = out.gap - g
    assert np.all(err > -0.01 * H) and np.all(err < 0.004 * R1)
    assert 0.0005 * R1 < err.mean() < 0.003 * R1
    np.testing.assert_array_equal(out.contact, out.gap < 0)
    np.testing.assert_allclose(out.overlap, np.maximum(-out.gap, 0))
    c = out.contact
    assert c.sum() > 30 and (~c).sum() > 30
    assert np.all(np.isnan(out.normal[~c])) and np.all(np.isnan(out.point[~c]))
    # normal along the force on A: from B towards A; point in the middle of the overlap
    cos = np.einsum("ij,ij->i", out.normal[c], -u[c])
    assert np.all(cos > np.cos(0.1))
    mid = xa[c] + u[c] * (R1 + 0.5 * g[c])[:, None]
    assert np.all(np.linalg.norm(out.point[c] - mid, axis=1) < 0.1 * R2)


def test_sphere_ellipsoid_along_an_axis():
    """A sphere centred on an ellipsoid's axis beyond the vertex: distance = |X| - a - R."""
    pk = packed_of(ellipsoid(), fibonacci_sphere(R2, n=800, spacing=H))
    semi = np.array([0.02, 0.012, 0.008])
    rng = np.random.default_rng(3)
    n = 120
    axis = rng.integers(0, 3, n)
    sign = rng.choice([-1.0, 1.0], n)
    g = rng.uniform(-0.15, 0.3, n) * R2
    xb = np.zeros((n, 3))
    xb[np.arange(n), axis] = sign * (semi[axis] + R2 + g)
    ra = np.tile(np.eye(3), (n, 1, 1))
    rb = Rotation.random(n, random_state=rng).as_matrix()
    shift = rng.uniform(-1, 1, (n, 3))
    out = pair_gap(pk, np.zeros(n), shift, ra, np.ones(n), xb + shift, rb)
    # the vertex node of the ellipsoid sees the exact sphere distance up to interpolation
    # (h^2 / 8R per axis); sphere nodes never see less than the true distance, less the same
    assert np.max(np.abs(out.gap - g)) < 0.05 * H
    # in contact, the normal is the axis (the deepest A node is the vertex, the deepest B node
    # is within one node spacing of the axis)
    c = out.contact
    assert c.sum() > 20
    e = np.zeros((n, 3))
    e[np.arange(n), axis] = -sign
    assert np.all(np.einsum("ij,ij->i", out.normal[c], e[c]) > np.cos(0.15))


def _naive_pair(pk, sa, xa, Ra, sb, xb, Rb):
    """Plain numpy: every node of each body in the other's frame, min of phi, engine normals."""

    def side(s_src, x_src, R_src, s_dst, x_dst, R_dst):
        p = pk.nodes_of(s_src) @ R_src.T + x_src
        phi, _ = pk.evaluate(s_dst, (p - x_dst) @ R_dst)
        k = int(np.argmin(phi))
        return phi[k], p[k]

    def central(s, x, R, point):
        local = (point - x) @ R
        e = 0.5 * pk.grid_spacing[s]
        g = np.array(
            [
                pk.evaluate(s, (local + e * d)[None])[0][0] - pk.evaluate(s, (local - e * d)[None])[0][0]
                for d in np.eye(3)
            ]
        )
        return R @ (g / np.linalg.norm(g))

    va, pa = side(sa, xa, Ra, sb, xb, Rb)
    vb, pb = side(sb, xb, Rb, sa, xa, Ra)
    gap = min(va, vb)
    if gap >= 0:
        return gap, None, None
    normal, pts = np.zeros(3), []
    if va < 0:
        g = central(sb, xb, Rb, pa)
        normal += g
        pts.append(pa - 0.5 * va * g)
    if vb < 0:
        g = -central(sa, xa, Ra, pb)
        normal += g
        pts.append(pb + 0.5 * vb * g)
    return gap, normal / np.linalg.norm(normal), np.mean(pts, axis=0)


def test_matches_numpy_reference_on_library_shapes(sample_packed):
    pk = sample_packed
    n = 60
    ra, rb, rng = _random_poses(n, 7)
    sa = rng.integers(0, pk.n_shapes, n)
    sb = rng.integers(0, pk.n_shapes, n)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    reach = pk.bounding_radius[sa] + pk.bounding_radius[sb]
    xa = rng.uniform(-1e-3, 1e-3, (n, 3))
    xb = xa + u * (reach * rng.uniform(0.45, 1.05, n))[:, None]
    out = pair_gap(pk, sa, xa, ra, sb, xb, rb)
    n_contact = 0
    for p in range(n):
        gap, normal, point = _naive_pair(pk, sa[p], xa[p], ra[p], sb[p], xb[p], rb[p])
        assert out.gap[p] == pytest.approx(gap, abs=1e-12)
        if normal is not None:
            n_contact += 1
            np.testing.assert_allclose(out.normal[p], normal, atol=1e-9)
            np.testing.assert_allclose(out.point[p], point, atol=1e-12)
    assert 10 < n_contact < n - 10


def test_agrees_with_the_engine_contact(sample_packed):
    """Two grains in light contact: the engine's depth, force direction and lever arm."""
    pk = sample_packed
    rng = np.random.default_rng(5)
    checked = 0
    for _ in range(40):
        s = rng.integers(0, pk.n_shapes, 2)
        q = Rotation.random(2, random_state=rng).as_quat()[:, [3, 0, 1, 2]]
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        ra, rb = rotation(q[0]), rotation(q[1])
        # bisect the distance to an overlap of 1 % of the smaller radius
        target = -0.01 * pk.bounding_radius[s].min()
        lo, hi = 0.0, float(pk.bounding_radius[s].sum())
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            g = pair_gap(pk, s[:1], np.zeros((1, 3)), ra[None], s[1:], (mid * u)[None], rb[None]).gap[0]
            lo, hi = (mid, hi) if g < target else (lo, mid)
        xb = hi * u
        out = pair_gap(pk, s[:1], np.zeros((1, 3)), ra[None], s[1:], xb[None], rb[None])
        if not out.contact[0]:
            continue
        parts = Particles.at(s, np.array([np.zeros(3), xb]), orientation=q, material="m")
        scene = Scene(
            parts,
            (Material("m", density=2650.0, kn=10.0),),
            time_step=TimeStep(dt=1e-6),
            options=EngineOptions(overlap_tolerance=0.5),
        )
        sim = Simulation(scene, pk)
        con = sim.contacts()
        if len(con["depth"]) != 1 or con["patches"][0] != 1:
            continue  # several patches: the engine splits them, the oracle reports the deepest
        assert con["depth"][0] == pytest.approx(out.overlap[0], rel=1e-9)
        f = con["force"][0]
        sgn = 1.0 if con["pair_i"][0] == 0 else -1.0
        np.testing.assert_allclose(sgn * f / np.linalg.norm(f), out.normal[0], atol=1e-9)
        # torque on particle 0 = (point - x0) x force: the lever arm across the force agrees
        f0 = sgn * f
        np.testing.assert_allclose(sim.torque[0], np.cross(out.point[0], f0), atol=1e-9 * np.linalg.norm(f0) * hi)
        checked += 1
    assert checked >= 10


def test_bad_input():
    pk = _spheres()
    eye = np.eye(3)[None]
    with pytest.raises(ShapeError, match="shape_b"):
        pair_gap(pk, [0], np.zeros((1, 3)), eye, [2], np.ones((1, 3)), eye)
    with pytest.raises(ShapeError, match="pos_b"):
        pair_gap(pk, [0], np.zeros((1, 3)), eye, [1], np.ones((2, 3)), eye)
    with pytest.raises(ShapeError, match="rot_a"):
        pair_gap(pk, [0], np.zeros((1, 3)), np.full((1, 3, 3), np.nan), [1], np.ones((1, 3)), eye)
