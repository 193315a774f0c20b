"""Choosing the resolution of the shapes (grid spacing, surface nodes) and what it is known to cost.

Rules (median grain size D50 in voxels from the segmentation, by volume-equivalent diameter):

- grid spacing: the voxel size, unless grains are so large that D50 spans more than
  :data:`TARGET_CELLS_PER_D50` voxels; then coarser, so that it spans that many cells (the cost of
  extraction and memory grows with the cube of D50 / h, while the level-set error is already a
  few hundredths of a cell);
- surface nodes per grain: :data:`NODES_PER_GRAIN` for a scan of up to
  :data:`FEW_GRAINS` grains, fewer (down to :data:`MIN_NODES`) beyond, in proportion, so that the
  simulation of the whole scan stays within minutes; the node spacing is about
  ``D sqrt(pi / (0.866 n))`` (0.11 D at 300 nodes).

Both follow the recommended defaults of the accuracy-cost study (docs/resolution.md): D/h = 20,
not finer than the voxel, and 300 nodes per grain.

The errors each choice is known to cost are the figures of docs/shapes.md, measured by the tests,
and the contact errors of the accuracy-cost study (docs/resolution.md, :mod:`lsdem.engine.accuracy`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

#: Cells across the median grain above which the grid is coarsened.
TARGET_CELLS_PER_D50 = 20.0
#: Surface nodes per grain for small scans.
NODES_PER_GRAIN = 300
#: Fewest surface nodes per grain.
MIN_NODES = 100
#: Grain count up to which every grain gets NODES_PER_GRAIN nodes.
FEW_GRAINS = 150
#: Surface nodes per grain of an element test (triaxial, simple shear): from 200 to 500 nodes the
#: sample grains' critical-state friction angle rises by 3.2 deg and stays there at 1000 (+2.6),
#: the peak and the dilatancy moving within the scatter of 250-grain specimens
#: (benchmarks/study_element_resolution.py, docs/resolution.md); 1.6 times the run time of 200.
ELEMENT_TEST_NODES = 500
#: The scene kinds that are element tests.
ELEMENT_TEST_KINDS = ("triaxial", "simple_shear")


@dataclass(frozen=True)
class Resolution:
    """Resolution chosen for a scan.

    Attributes
    ----------
    grid_spacing : float
        Level-set grid spacing (m).
    n_nodes : int
        Surface nodes per grain.
    d50_voxels : float
        Median volume-equivalent grain diameter (voxels).
    cells_per_d50 : float
    reasons : dict
        Why each value was chosen.
    """

    grid_spacing: float
    n_nodes: int
    d50_voxels: float
    cells_per_d50: float
    reasons: dict

    def to_dict(self) -> dict:
        return asdict(self)


def choose_resolution(
    labels: np.ndarray,
    voxel_size: float,
    grid_spacing: float | None = None,
    n_nodes: int | None = None,
    element_test: bool = False,
) -> Resolution:
    """Pick the grid spacing and node count from the segmented grains.

    Parameters
    ----------
    labels : ndarray of int, shape (nz, ny, nx)
    voxel_size : float
        Smallest voxel edge (m).
    grid_spacing, n_nodes : optional
        User choices, kept as given.
    element_test : bool
        The grains are for an element test: :data:`ELEMENT_TEST_NODES` nodes each.
    """
    counts = np.bincount(np.asarray(labels).ravel())
    return resolution_from_counts(counts, voxel_size, grid_spacing, n_nodes, element_test)


def resolution_from_counts(
    counts,
    voxel_size: float,
    grid_spacing: float | None = None,
    n_nodes: int | None = None,
    element_test: bool = False,
) -> Resolution:
    """:func:`choose_resolution` from the voxel count of every label (array, index = label; label
    0, the background, is not a grain), for labels that are not held in memory."""
    counts = np.asarray(counts)[1:]
    counts = counts[counts > 0]
    n_grains = len(counts)
    d50 = float(np.median((6.0 * counts / math.pi) ** (1.0 / 3.0))) if n_grains else 0.0
    reasons = {}
    if grid_spacing is None:
        factor = max(1.0, d50 / TARGET_CELLS_PER_D50)
        grid_spacing = voxel_size * factor
        reasons["grid_spacing"] = (
            f"the voxel size: D50 = {d50:.1f} voxels spans at most {TARGET_CELLS_PER_D50:g} cells"
            if factor == 1.0
            else f"{factor:.2f} voxels, so that D50 = {d50:.1f} voxels spans {TARGET_CELLS_PER_D50:g} cells"
        )
    else:
        reasons["grid_spacing"] = "given"
    if n_nodes is None and element_test:
        n_nodes = ELEMENT_TEST_NODES
        reasons["n_nodes"] = (
            f"an element test: its critical-state friction angle rises by 3 deg from 200 to {n_nodes} nodes per "
            "grain and no further at 1000 (docs/resolution.md, the mechanical response)"
        )
    elif n_nodes is None:
        n_nodes = (
            NODES_PER_GRAIN if n_grains <= FEW_GRAINS else max(MIN_NODES, int(NODES_PER_GRAIN * FEW_GRAINS / n_grains))
        )
        reasons["n_nodes"] = (
            f"{n_grains} grains: {n_nodes} nodes each keeps a settling run within minutes "
            f"(node spacing about {math.sqrt(math.pi / (0.866 * n_nodes)):.2f} D)"
        )
    else:
        reasons["n_nodes"] = "given"
    return Resolution(float(grid_spacing), int(n_nodes), d50, d50 * voxel_size / grid_spacing, reasons)


def known_errors(resolution: dict, dt_over_tc: float | None = None) -> list[dict]:
    """What each resolution choice is known to cost (figures of docs/shapes.md and the engine).

    Returns
    -------
    list of dict
        ``quantity``, ``choice``, ``known_error``, ``source``.
    """
    cells = resolution.get("cells_per_d50", float("nan"))
    rows = [
        {
            "quantity": "level set from a partial-volume mask",
            "choice": f"grid spacing h = {resolution['grid_spacing']:.3g} m",
            "known_error": "0.05-0.06 voxel RMS distance error (0.06-0.10 voxel with voxels 1.5x longer along one "
            "axis); 0.1-0.15 voxel from a binary mask",
            "source": "docs/shapes.md section 1",
        },
        {
            "quantity": "volume and inertia",
            "choice": f"D50 = {cells:.1f} cells",
            "known_error": "volume within 0.01 % and moments within 0.03 % for smooth grains 10-12 h in radius; "
            "0.1-0.2 % when resampled into the principal frame; sharp edges lose area to first order in h",
            "source": "docs/shapes.md section 2",
        },
        {
            "quantity": "surface nodes",
            "choice": f"{resolution['n_nodes']} nodes per grain",
            "known_error": "area weights sum within 0.4 %; nodes within 0.025-0.07 h of the surface; contact forces are "
            "sampled at the node spacing (about "
            f"{math.sqrt(math.pi / (0.866 * resolution['n_nodes'])):.2f} D): the contact-force error of the "
            "accuracy model is the next row",
            "source": "docs/shapes.md section 3",
        },
    ]
    if math.isfinite(cells) and cells > 0:
        from lsdem.engine.accuracy import expected_errors

        model = expected_errors(cells, resolution["n_nodes"], 1.0 / dt_over_tc if dt_over_tc else 25.0)
        e = model.errors
        rows.append(
            {
                "quantity": "contact force, torque, restitution (accuracy model)",
                "choice": f"D/h = {cells:.3g} cells, {resolution['n_nodes']} nodes, {model.steps_per_tc:.3g} steps per t_c",
                "known_error": f"normal force {100 * e['force_pair']:.2g} % (pair), {100 * e['force_plane']:.2g} % "
                f"(plane); torque {100 * e['torque_pair']:.2g} %; restitution "
                f"{100 * e['restitution']:.2g} %, against the finest resolution studied"
                + (" (outside the study: clamped)" if model.clamped else ""),
                "source": "docs/resolution.md (lsdem.engine.accuracy)",
            }
        )
    if dt_over_tc is not None:
        rows.append(
            {
                "quantity": "time step",
                "choice": f"{1.0 / dt_over_tc:.0f} steps per collision time t_c",
                "known_error": "energy balance error of a settling run 12 % at 10 steps per t_c, 1.6 % at 25 steps, "
                "0.5 % at 50 steps and more; the restitution error depends on the nodes more "
                "than on the step; the energy balance error of this run is reported with the "
                "simulation",
                "source": "docs/resolution.md, lsdem.engine.simulation (time-step check)",
            }
        )
    return rows
