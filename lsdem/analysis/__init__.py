"""Analysis of packings: packing fraction, contacts, coordination, fabric, stress, their evolution
(:mod:`lsdem.analysis.measures`, definitions in its docstring) and the plots of libraries and
packings (:mod:`lsdem.analysis.plots`, imported on use: it loads matplotlib)."""

from .element import (
    cell_strain,
    dilatancy_angle,
    element_test_summary,
    friction_angle,
    inertial_number,
    sliding_fraction,
    stress_ratio,
)
from .measures import (
    DEFAULT_RESOLUTION,
    Monitor,
    bed_region,
    contact_data,
    contact_geometry,
    coordination,
    detect_contacts,
    fabric_anisotropy,
    fabric_tensor,
    love_weber_stress,
    lower_bed_region,
    measure,
    packing_fraction,
    run_measured,
    stress_invariants,
    trajectory_series,
    wall_force,
)

__all__ = [
    "DEFAULT_RESOLUTION",
    "Monitor",
    "bed_region",
    "cell_strain",
    "contact_data",
    "contact_geometry",
    "coordination",
    "detect_contacts",
    "dilatancy_angle",
    "element_test_summary",
    "fabric_anisotropy",
    "fabric_tensor",
    "friction_angle",
    "inertial_number",
    "love_weber_stress",
    "lower_bed_region",
    "measure",
    "packing_fraction",
    "run_measured",
    "sliding_fraction",
    "stress_invariants",
    "stress_ratio",
    "trajectory_series",
    "wall_force",
]
