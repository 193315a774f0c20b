"""The packed library: flat grids and CSR nodes reproduce every shape exactly."""

import numpy as np
import pytest

from lsdem import LevelSet, PackedLibrary, ParticleLibrary, Shape, ShapeError, pack

H = 1.0


@pytest.fixture(scope="module")
def shapes():
    return (
        Shape.from_level_set(LevelSet.sphere(4 * H, H), 40),
        Shape.from_level_set(LevelSet.ellipsoid([7.0, 5.0, 4.0], 0.8 * H), 55),
        Shape.from_level_set(LevelSet.superellipsoid([6.0, 5.0, 4.0], (0.5, 0.8), H), 70),
    )


@pytest.fixture(scope="module")
def packed(shapes):
    return pack(shapes)


def test_evaluate_equals_the_shape_level_set_exactly(shapes, packed):
    rng = np.random.default_rng(0)
    for k, shape in enumerate(shapes):
        ls = shape.level_set
        # inside the grid, near the surface, and far outside it
        points = np.concatenate(
            [
                ls.origin + rng.uniform(0, 1, (500, 3)) * (ls.upper - ls.origin),
                shape.nodes + rng.normal(0, 0.3, shape.nodes.shape),
                rng.normal(0, 50, (100, 3)),
            ]
        )
        phi, grad = packed.evaluate(k, points)
        phi_ref, grad_ref = ls.evaluate(points)
        np.testing.assert_array_equal(phi, phi_ref)
        np.testing.assert_array_equal(grad, grad_ref)


def test_flat_layout_and_csr_slices(shapes, packed):
    sizes = [s.level_set.phi.size for s in shapes]
    counts = [s.n_nodes for s in shapes]
    assert packed.n_shapes == 3
    assert packed.grid_offset.tolist() == [0, sizes[0], sizes[0] + sizes[1]]
    assert packed.node_start.tolist() == [0, counts[0], counts[0] + counts[1], sum(counts)]
    assert packed.phi.shape == (sum(sizes),) and packed.phi.dtype == np.float32
    for k, s in enumerate(shapes):
        start, n = packed.grid_offset[k], sizes[k]
        np.testing.assert_array_equal(packed.phi[start : start + n].reshape(packed.grid_dims[k]), s.level_set.phi)
        np.testing.assert_array_equal(packed.grid_origin[k], s.level_set.origin)
        assert packed.grid_spacing[k] == s.level_set.spacing
        np.testing.assert_array_equal(packed.nodes_of(k), s.nodes)
        np.testing.assert_array_equal(packed.node_areas[packed.node_start[k] : packed.node_start[k + 1]], s.node_areas)
        assert packed.volume[k] == s.volume and packed.bounding_radius[k] == s.bounding_radius
        np.testing.assert_array_equal(packed.inertia[k], s.inertia)
    assert packed.grid_spacing[1] == 0.8 * H
    with pytest.raises(ValueError):
        packed.phi[0] = 0.0  # read-only
    assert not packed.nodes_of(0).flags.writeable


def test_nbytes_by_hand(shapes, packed):
    n_grid = sum(s.level_set.phi.size for s in shapes)
    n_nodes = sum(s.n_nodes for s in shapes)
    n = len(shapes)
    expected = (
        4 * n_grid  # phi, float32
        + 8 * n
        + 8 * 3 * n
        + 8 * 3 * n
        + 8 * n  # grid offset, dims, origin, spacing
        + 8 * (n + 1)
        + 8 * 3 * n_nodes
        + 8 * n_nodes  # node_start, nodes, node_areas
        + 8 * n
        + 8 * 3 * n
        + 8 * n
        + 8 * n
    )  # volume, inertia, bounding_radius, sphere_radius
    assert packed.nbytes == expected


def test_library_packs_once(shapes):
    lib = ParticleLibrary(shapes)
    assert lib.packed is lib.packed
    np.testing.assert_array_equal(lib.packed.phi, pack(shapes).phi)


def test_bad_packs(shapes, packed):
    with pytest.raises(ShapeError, match="cannot pack an empty list of shapes"):
        pack([])
    with pytest.raises(ShapeError, match=r"shape id 3 out of range \[0, 3\)"):
        packed.evaluate(3, np.zeros((1, 3)))
    with pytest.raises(ShapeError, match=r"shape id -1 out of range"):
        packed.evaluate(-1, np.zeros((1, 3)))
    arrays = {name: getattr(packed, name) for name in packed.__dataclass_fields__}
    with pytest.raises(ShapeError, match="node_start does not match the node arrays"):
        PackedLibrary(**{**arrays, "node_start": np.array([0, 40, 95, 160])})
    with pytest.raises(ShapeError, match="every shape needs at least one node"):
        PackedLibrary(**{**arrays, "node_start": np.array([0, 40, 40, packed.node_start[-1]])})
