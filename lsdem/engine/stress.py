"""The average stress of a packing: Love-Weber over the contacts, plus the kinetic part.

The one definition of the stress, used by the engine's servo and by :mod:`lsdem.analysis`
(which re-exports :func:`love_weber_stress`). **Compression positive**, the soil-mechanics
convention.

``sigma = -(1/V) sum_c f^c (x) l^c + (1/V) sum_p m_p u_p (x) u_p``

with ``f^c`` the force on the first grain of contact ``c``, ``l^c`` the branch vector from its
centre to the centre of the second (through the image in a periodic cell; to the contact point
for a wall contact), and ``u_p`` the fluctuating velocity of grain ``p`` (its velocity minus the
cell's affine velocity; the whole velocity without a cell). ``[i, j]`` is force component ``i``,
branch component ``j``: symmetric in equilibrium, not symmetrised here.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from ..errors import LsdemError


def love_weber_stress(force, branch, volume: float, *, compression_positive: bool = True) -> np.ndarray:
    """Love-Weber average stress ``sigma_ij = -(1/V) sum_c f_i^c l_j^c`` (module notes).

    Parameters
    ----------
    force : ndarray, shape (P, 3)
        Force on the first grain of each contact (N).
    branch : ndarray, shape (P, 3)
        Branch vector of each contact (m): centre of the first grain to the centre of the second
        for a grain pair (through the image in a periodic cell), to the contact point for a wall
        contact.
    volume : float
        Volume of the region (m^3).
    compression_positive : bool
        Sign convention: True (default) gives positive normal stresses in compression.

    Returns
    -------
    ndarray, shape (3, 3)
        Stress (Pa), ``[i, j]`` = force component i, branch component j.
    """
    f = np.asarray(force, dtype=np.float64).reshape(-1, 3)
    b = np.asarray(branch, dtype=np.float64).reshape(-1, 3)
    if f.shape != b.shape:
        raise LsdemError(f"love_weber_stress: force {f.shape} and branch {b.shape} differ in shape")
    if not volume > 0:
        raise LsdemError(f"love_weber_stress: volume must be positive; got {volume}")
    sigma = np.einsum("pa,pb->ab", f, b) / float(volume)
    return -sigma if compression_positive else sigma


@nb.njit(cache=True)
def cell_sums(pair_i, pair_j, image, h, position, force, depth, mass, velocity, L, origin):
    """The sums behind :meth:`lsdem.Simulation.stress` and the servo's modulus, in one pass.

    Returns ``(contact, kinetic, modulus)``: ``sum_c f^c (x) l^c`` over the grain pairs (branch
    ``l = x_j + h n - x_i``), ``sum_p m_p u_p (x) u_p`` with ``u = v - L (x - o)``, and
    ``sum_c k_c (n_a l_a)^2``. Divide each by the volume: the stress is ``(kinetic - contact) / V``
    (compression positive), and the modulus ``E_a`` is the packing's stiffness along axis ``a``
    against an affine strain of that axis (Pa), with ``n`` the direction of the contact force and
    ``k_c = 2 |f_c| / delta_c``, an upper bound of the tangent stiffness of any normal law
    ``F ~ delta^b`` with ``b <= 2`` (linear 1, Hertz 1.5, volumetric on curved surfaces up to 2):
    over-estimating it only slows the servo down, it never makes it unstable.
    """
    n = position.shape[0]
    contact = np.zeros((3, 3))
    kinetic = np.zeros((3, 3))
    modulus = np.zeros(3)
    for p in range(pair_i.shape[0]):
        j = pair_j[p]
        if j >= n:
            continue
        i = pair_i[p]
        f0, f1, f2 = force[p, 0], force[p, 1], force[p, 2]
        if f0 == 0.0 and f1 == 0.0 and f2 == 0.0:
            continue
        lb = np.empty(3)
        for a in range(3):
            lb[a] = (
                position[j, a] - position[i, a] + h[a, 0] * image[p, 0] + h[a, 1] * image[p, 1] + h[a, 2] * image[p, 2]
            )
        f = (f0, f1, f2)
        for a in range(3):
            for b in range(3):
                contact[a, b] += f[a] * lb[b]
        mag = np.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
        if depth[p] > 0.0:
            k = 2.0 * mag / depth[p]
            for a in range(3):
                nl = f[a] / mag * lb[a]
                modulus[a] += k * nl * nl
    for q in range(n):
        u = np.empty(3)
        for a in range(3):
            u[a] = velocity[q, a] - (
                L[a, 0] * (position[q, 0] - origin[0])
                + L[a, 1] * (position[q, 1] - origin[1])
                + L[a, 2] * (position[q, 2] - origin[2])
            )
        for a in range(3):
            for b in range(3):
                kinetic[a, b] += mass[q] * u[a] * u[b]
    return contact, kinetic, modulus
