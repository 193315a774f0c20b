"""Contact laws: small jitted functions of one contact, plugged into the contact loop.

The loop in :mod:`lsdem.engine.contact` is written once and calls these functions. Which one
applies to a pair is a code in the material-pair table (:mod:`lsdem.engine.pair_table`) or of
the scene, read once per contact; whole families are skipped by flags the simulation sets from
what the scene uses (no friction, no rolling, no walls). Numba inlines them.

Families (all scalars; vectors as separate components):

- normal laws, one module each in :mod:`lsdem.engine.laws.normal` (a
  :class:`~lsdem.engine.laws.normal.NormalLaw` entry: force function, per node or per patch,
  time-step stiffness rule, units and mixing of its stiffness); adding a law is one module;
- damping ``damping(f_elastic, u_n, c, code) -> f_total``: the three positivity treatments of the
  reference report, eqs. 1, 3 and 5 (:mod:`.damping`);
- tangential ``tangential(xi, n, u_t, u_t_half, f_n, k_t, mu, eta, dt) -> (f_t, xi_new, energy)``:
  Coulomb friction, regularised elastically (spring ``xi`` with history) or viscously
  (:mod:`.tangential`);
- rolling ``rolling(w_rel, n, f_n, r_eff, mu_r, w_reg) -> (torque on i, dissipated power)``
  (:mod:`.rolling`);
- restitution, damping ratio and collision time of the linear law (:mod:`.restitution`).
"""

from .damping import DAMPING_TREATMENTS, damping_select
from .normal import NormalLaw, StiffnessInput, normal_law, normal_laws, register
from .restitution import collision_time, damping_ratio_from_restitution, restitution_from_damping_ratio
from .rolling import rolling_constant
from .tangential import TANGENTIAL_LAWS, tangential_select

__all__ = [
    "DAMPING_TREATMENTS",
    "TANGENTIAL_LAWS",
    "NormalLaw",
    "StiffnessInput",
    "normal_law",
    "normal_laws",
    "register",
    "damping_select",
    "tangential_select",
    "rolling_constant",
    "collision_time",
    "damping_ratio_from_restitution",
    "restitution_from_damping_ratio",
]
