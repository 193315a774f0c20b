"""Torque-free asymmetric top: conservation, second-order convergence, intermediate-axis flip."""

import numpy as np
from scipy.integrate import solve_ivp

from lsdem.engine.integrate import free_rotor
from lsdem.engine.state import angular_velocity, rotation_matrices

INERTIA = np.array([1.0, 2.0, 3.0])


def _world_L(q, L):
    rot = np.empty((len(q), 3, 3))
    rotation_matrices(q, rot)
    return np.einsum("nab,nb->na", rot, L)


def _reference(L0, t_end):
    """Euler's equations dL/dt = L x omega (body frame), solved to rtol 1e-12."""

    def rhs(t, L):
        return np.cross(L, L / INERTIA)

    sol = solve_ivp(rhs, (0.0, t_end), L0, method="DOP853", rtol=1e-12, atol=1e-14)
    return sol.y[:, -1]


def test_energy_and_angular_momentum_conserved_over_1e4_steps():
    q0 = np.array([[np.cos(0.3), np.sin(0.3) * 0.6, 0.0, np.sin(0.3) * 0.8]])
    L0 = np.array([[0.4, 1.0, 0.7]])
    e0 = 0.5 * np.sum(L0**2 / INERTIA)
    Lw0 = _world_L(q0, L0)
    q, L = q0, L0
    worst_e = worst_l = 0.0
    for _ in range(10):  # 10 x 1000 steps, checking along the way
        q, L = free_rotor(q, L, INERTIA[None], 1e-3, 1000)
        worst_e = max(worst_e, abs(0.5 * np.sum(L**2 / INERTIA) / e0 - 1.0))
        worst_l = max(worst_l, np.linalg.norm(_world_L(q, L) - Lw0) / np.linalg.norm(Lw0))
    assert worst_e < 1e-6
    assert worst_l < 1e-12  # each sub-step is an exact rotation with world L fixed
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12


def test_second_order_convergence_against_high_accuracy_solution():
    L0 = np.array([0.4, 1.0, 0.7])
    t_end = 4.0
    ref = _reference(L0, t_end)
    errors = []
    for dt in (0.02, 0.01, 0.005):
        _, L = free_rotor([[1.0, 0, 0, 0]], [L0], INERTIA[None], dt, int(round(t_end / dt)))
        errors.append(np.linalg.norm(L[0] - ref))
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(3.6 < r < 4.4 for r in ratios), ratios


def test_orientation_matches_reference_rotation():
    """Quaternion kinematics: the body axes follow dR/dt = R [omega]x of the reference."""
    L0 = np.array([0.4, 1.0, 0.7])
    t_end = 2.0

    def rhs(t, y):
        L = y[:3]
        R = y[3:].reshape(3, 3)
        w = L / INERTIA
        W = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        return np.concatenate([np.cross(L, w), (R @ W).ravel()])

    sol = solve_ivp(rhs, (0, t_end), np.concatenate([L0, np.eye(3).ravel()]), method="DOP853", rtol=1e-12, atol=1e-14)
    R_ref = sol.y[3:, -1].reshape(3, 3)
    q, _ = free_rotor([[1.0, 0, 0, 0]], [L0], INERTIA[None], 1e-3, 2000)
    rot = np.empty((1, 3, 3))
    rotation_matrices(q, rot)
    assert np.abs(rot[0] - R_ref).max() < 1e-5


def test_intermediate_axis_flip():
    """Spin about the middle axis is unstable: L_2 reverses sign periodically, at the times the
    reference solution of Euler's equations predicts."""
    L0 = np.array([0.01, 2.0, 0.01])
    dt, t_end = 0.002, 60.0
    n = int(round(t_end / dt))
    q, L = np.array([[1.0, 0, 0, 0]]), L0[None]
    l2 = np.empty(n // 10 + 1)
    l2[0] = L[0, 1]
    for k in range(1, len(l2)):
        q, L = free_rotor(q, L, INERTIA[None], dt, 10)
        l2[k] = L[0, 1]
    t = np.arange(len(l2)) * 10 * dt
    idx = np.nonzero(np.sign(l2[1:]) != np.sign(l2[:-1]))[0]
    crossings = t[idx] - l2[idx] * (t[idx + 1] - t[idx]) / (l2[idx + 1] - l2[idx])

    def event(t, L):
        return L[1]

    sol = solve_ivp(
        lambda t, L: np.cross(L, L / INERTIA), (0, t_end), L0, method="DOP853", rtol=1e-12, atol=1e-14, events=event
    )
    ref = sol.t_events[0]
    assert len(ref) >= 3
    assert len(crossings) == len(ref)
    assert np.abs(crossings - ref).max() < 0.01 * ref[0]
    assert np.isfinite(angular_velocity(q, L, INERTIA[None])).all()
