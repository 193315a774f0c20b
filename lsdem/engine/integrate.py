"""Time integration of rigid bodies: velocity Verlet and a symplectic free-rotor splitting.

Translation is velocity Verlet (kick - drift - kick). Rotation uses the body-frame angular
momentum ``L`` and the quaternion ``q``; the drift of the rotational degrees of freedom is the
exact flow of the free-rotor Hamiltonian ``H = sum_k L_k^2 / (2 I_k)`` split into its three
terms, composed symmetrically as ``R3(dt/2) R2(dt/2) R1(dt) R2(dt/2) R3(dt/2)`` (Dullweber,
Leimkuhler and McLachlan 1997; the same splitting as NO_SQUISH, Miller et al. 2002). Each sub-step
``Rk(h)`` spins the body about its principal axis k by the angle ``h L_k / I_k``: it conserves the
world-frame angular momentum and ``L_k`` exactly, so the composition is symplectic, time
reversible and second order; the energy error stays bounded at O(dt^2). Torques enter as kicks of
``L`` (rotated into the body frame), never as an explicit Euler step on omega.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .state import quat_matrix

#: Velocities and angular momenta below this magnitude (SI) are set to zero (see :func:`kick`).
TINY = 1e-100


@nb.njit(cache=True, inline="always")
def _rotate_about_axis(q, L, i, axis, inv_inertia, h):
    """Exact free rotation of particle ``i`` about body axis ``axis`` for time ``h``."""
    angle = h * L[i, axis] * inv_inertia[i, axis]
    c = math.cos(angle)
    s = math.sin(angle)
    # body components of L rotate by -angle about the axis (world L is fixed)
    a = (axis + 1) % 3
    b = (axis + 2) % 3
    la = L[i, a]
    lb = L[i, b]
    L[i, a] = c * la + s * lb
    L[i, b] = -s * la + c * lb
    # q <- q * (cos(angle/2), sin(angle/2) e_axis)
    ch = math.cos(0.5 * angle)
    sh = math.sin(0.5 * angle)
    w, x, y, z = q[i, 0], q[i, 1], q[i, 2], q[i, 3]
    if axis == 0:
        q[i, 0] = w * ch - x * sh
        q[i, 1] = x * ch + w * sh
        q[i, 2] = y * ch + z * sh
        q[i, 3] = z * ch - y * sh
    elif axis == 1:
        q[i, 0] = w * ch - y * sh
        q[i, 1] = x * ch - z * sh
        q[i, 2] = y * ch + w * sh
        q[i, 3] = z * ch + x * sh
    else:
        q[i, 0] = w * ch - z * sh
        q[i, 1] = x * ch + y * sh
        q[i, 2] = y * ch - x * sh
        q[i, 3] = z * ch + w * sh


@nb.njit(cache=True)
def drift(position, quaternion, angmom, velocity, inv_inertia, dt):
    """Advance positions by ``dt * velocity`` and orientations by the free-rotor splitting.

    Parameters
    ----------
    position, velocity : ndarray, shape (N, 3)
        Updated in place (position only).
    quaternion : ndarray, shape (N, 4)
        Updated in place; re-normalised after the step.
    angmom : ndarray, shape (N, 3)
        Body-frame angular momentum, updated in place (the free rotation moves its components).
    inv_inertia : ndarray, shape (N, 3)
        Inverse principal moments.
    dt : float
        Time step (s).
    """
    half = 0.5 * dt
    for i in range(position.shape[0]):
        for a in range(3):
            position[i, a] += dt * velocity[i, a]
        _rotate_about_axis(quaternion, angmom, i, 2, inv_inertia, half)
        _rotate_about_axis(quaternion, angmom, i, 1, inv_inertia, half)
        _rotate_about_axis(quaternion, angmom, i, 0, inv_inertia, dt)
        _rotate_about_axis(quaternion, angmom, i, 1, inv_inertia, half)
        _rotate_about_axis(quaternion, angmom, i, 2, inv_inertia, half)
        n = math.sqrt(quaternion[i, 0] ** 2 + quaternion[i, 1] ** 2 + quaternion[i, 2] ** 2 + quaternion[i, 3] ** 2)
        for a in range(4):
            quaternion[i, a] /= n


@nb.njit(cache=True)
def kick(velocity, angmom, quaternion, force, torque, inv_mass, h):
    """``v += h F / m`` and ``L_body += h R^T tau`` for every particle (in place).

    Parameters
    ----------
    force, torque : ndarray, shape (N, 3)
        World-frame force (N) and torque about the centre of mass (N m).
    h : float
        Kick length (s), half a step in velocity Verlet.
    """
    for i in range(velocity.shape[0]):
        for a in range(3):
            velocity[i, a] += h * force[i, a] * inv_mass[i]
        r = quat_matrix(quaternion[i, 0], quaternion[i, 1], quaternion[i, 2], quaternion[i, 3])
        tx, ty, tz = torque[i, 0], torque[i, 1], torque[i, 2]
        angmom[i, 0] += h * (r[0] * tx + r[3] * ty + r[6] * tz)
        angmom[i, 1] += h * (r[1] * tx + r[4] * ty + r[7] * tz)
        angmom[i, 2] += h * (r[2] * tx + r[5] * ty + r[8] * tz)
        # a damped motion decays geometrically towards subnormal numbers, whose arithmetic is
        # about a hundred times slower on x86: flush what is physically zero
        for a in range(3):
            if abs(velocity[i, a]) < TINY:
                velocity[i, a] = 0.0
            if abs(angmom[i, a]) < TINY:
                angmom[i, a] = 0.0


@nb.njit(cache=True)
def kinematics(quaternion, angmom, inv_inertia, velocity, force, torque, inv_mass, h, rot, omega, vel_pred, omega_pred):
    """Rotation matrices and world angular velocities, current and predicted.

    ``vel_pred = v + h F / m`` and ``omega_pred`` likewise from ``L + h R^T tau``: with ``v`` the
    half-step velocity and ``h = dt/2`` this is a second-order estimate of the velocity at the
    end of the step, used by velocity-dependent forces (damping, viscous friction).

    Outputs (preallocated): ``rot`` (N, 3, 3), ``omega``, ``vel_pred``, ``omega_pred`` (N, 3).
    """
    for i in range(quaternion.shape[0]):
        r = quat_matrix(quaternion[i, 0], quaternion[i, 1], quaternion[i, 2], quaternion[i, 3])
        tx, ty, tz = torque[i, 0], torque[i, 1], torque[i, 2]
        lx, ly, lz = angmom[i, 0], angmom[i, 1], angmom[i, 2]
        px = lx + h * (r[0] * tx + r[3] * ty + r[6] * tz)
        py = ly + h * (r[1] * tx + r[4] * ty + r[7] * tz)
        pz = lz + h * (r[2] * tx + r[5] * ty + r[8] * tz)
        wx, wy, wz = lx * inv_inertia[i, 0], ly * inv_inertia[i, 1], lz * inv_inertia[i, 2]
        qx, qy, qz = px * inv_inertia[i, 0], py * inv_inertia[i, 1], pz * inv_inertia[i, 2]
        for a in range(3):
            rot[i, a, 0] = r[3 * a]
            rot[i, a, 1] = r[3 * a + 1]
            rot[i, a, 2] = r[3 * a + 2]
            omega[i, a] = r[3 * a] * wx + r[3 * a + 1] * wy + r[3 * a + 2] * wz
            omega_pred[i, a] = r[3 * a] * qx + r[3 * a + 1] * qy + r[3 * a + 2] * qz
            vel_pred[i, a] = velocity[i, a] + h * force[i, a] * inv_mass[i]


def free_rotor(quaternion, angular_momentum, inertia, dt: float, n_steps: int):
    """Integrate torque-free rigid bodies for ``n_steps`` steps of ``dt``.

    Parameters
    ----------
    quaternion : array_like, shape (N, 4)
    angular_momentum : array_like, shape (N, 3)
        Body-frame angular momentum.
    inertia : array_like, shape (N, 3)
        Principal moments.

    Returns
    -------
    quaternion, angular_momentum : ndarray
        New arrays after the steps (the inputs are not modified).
    """
    q = np.array(quaternion, dtype=np.float64).reshape(-1, 4)
    L = np.array(angular_momentum, dtype=np.float64).reshape(-1, 3)
    inv_i = 1.0 / np.asarray(inertia, dtype=np.float64).reshape(-1, 3)
    pos = np.zeros((len(q), 3))
    vel = np.zeros((len(q), 3))
    for _ in range(int(n_steps)):
        drift(pos, q, L, vel, inv_i, float(dt))
    return q, L
