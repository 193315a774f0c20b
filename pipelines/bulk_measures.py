"""The bulk measures a run records at every frame: which :mod:`lsdem.analysis` measure, of which
region.

Packing fraction
    :func:`lsdem.analysis.packing_fraction` (the grains' level sets sampled where the region
    cuts them) of the bed in its box below :data:`CUT_FRACTION` of the bed height
    (:func:`lsdem.analysis.lower_bed_region`: the box's floor and side walls, the top at that
    fraction of the way from the floor to the highest surface node), which leaves out the loose
    top layer.
Mean coordination number
    :func:`lsdem.analysis.coordination`: twice the number of grain pairs in contact over the
    number of grains (rattlers included, walls excluded).
"""

from __future__ import annotations

from lsdem.analysis import coordination, lower_bed_region, packing_fraction

#: Height of the top of the packing-fraction region as a fraction of the bed height.
CUT_FRACTION = 0.8


def bulk_measures(sim, box) -> dict:
    """Packing fraction and mean coordination of ``sim`` now (see the module notes).

    Parameters
    ----------
    sim : lsdem.Simulation
    box : (lower, upper) or None
        The container's corners (m); without one the packing fraction is NaN.

    Returns
    -------
    dict
        ``packing_fraction`` (dimensionless), ``coordination`` (contacts per grain).
    """
    st = sim.state
    fraction = float("nan")
    if box is not None:
        lo, hi = lower_bed_region(sim.packed, st.position, st.quaternion, st.shape_id, CUT_FRACTION, *box)
        fraction = packing_fraction(sim.packed, st.position, st.quaternion, st.shape_id, lo, hi)
    return {"packing_fraction": fraction, "coordination": coordination(sim.contacts(), st.n)["mean"]}
