"""Contact laws: small jitted functions of one contact, plugged into the contact loop.

The loop in :mod:`lsdem.contact` is written once and calls these functions; which one applies to
a pair is an integer code of the material-pair table (normal law, damping treatment) or of the
scene (tangential law), read once per contact, and whole families are skipped by flags the
simulation sets from what the scene uses (no friction, no rolling, no walls). Numba inlines the
functions, so a law is a few lines here and one branch in the ``*_mixed`` / ``*_select``
dispatchers. (Passing jitted functions into the loop instead would defeat Numba's on-disk cache.)

Families and signatures (all scalars; vectors as separate components):

- normal law ``normal(delta, k, code) -> (force, stiffness, energy)``: elastic force magnitude
  on a penetration depth ``delta`` > 0, its derivative, and the stored energy. The volumetric law
  is the linear law applied at every penetrating node with stiffness ``k * area``.
- damping ``damping(f_elastic, u_n, c, code) -> f_total``: the three positivity treatments of the
  reference report, eqs. 1, 3 and 5; ``u_n`` is the normal relative velocity (positive when the
  gap opens) and ``c = 2 alpha sqrt(K m*)``.
- tangential ``tangential(xi, n, u_t, u_t_half, f_n, k_t, mu, eta, dt) -> (f_t, xi_new, energy)``:
  Coulomb friction, regularised elastically (spring ``xi`` with history) or viscously.
- rolling ``rolling(w_rel, n, f_n, r_eff, mu_r, w_reg) -> (torque on i, dissipated power)``.

``code`` arguments let one dispatcher serve a scene that mixes laws between material pairs.

The Python helpers at the end convert between restitution and damping ratio for each treatment.
"""

from __future__ import annotations

import math

import numba as nb
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from .errors import SceneError

#: Normal law codes in the parameter table.
NORMAL_LAWS = {"linear": 0, "hertz": 1, "volumetric": 2}
#: Damping positivity treatments (reference report, section 2.1).
DAMPING_TREATMENTS = {"eq1": 0, "eq3": 1, "eq5": 2}
#: Tangential laws.
TANGENTIAL_LAWS = {"none": 0, "elastic": 1, "viscous": 2}

# ---------------------------------------------------------------------------- normal laws


@nb.njit(cache=True, inline="always")
def normal_linear(delta, k, code):
    """Linear spring ``f = k delta`` (k in N/m; N/m^3 per node area for the volumetric law)."""
    return k * delta, k, 0.5 * k * delta * delta


@nb.njit(cache=True, inline="always")
def normal_hertz(delta, k, code):
    """Hertz-type ``f = k delta^(3/2)`` (k in N/m^(3/2), e.g. (4/3) E* sqrt(R*))."""
    s = math.sqrt(delta)
    return k * delta * s, 1.5 * k * s, 0.4 * k * delta * delta * s


@nb.njit(cache=True, inline="always")
def normal_mixed(delta, k, code):
    """Linear or Hertz chosen per material pair by ``code``."""
    if code == 1:
        return normal_hertz(delta, k, code)
    return normal_linear(delta, k, code)


# ---------------------------------------------------------------------------- damping


@nb.njit(cache=True, inline="always")
def damping_eq1(fe, un, c, code):
    """Eq. 1: ``f = f_e - c u_n``; may pull (negative total) while the contact opens."""
    return fe - c * un


@nb.njit(cache=True, inline="always")
def damping_eq3(fe, un, c, code):
    """Eq. 3: damping only while the contact closes (Heaviside of ``-u_n``)."""
    if un < 0.0:
        return fe - c * un
    return fe


@nb.njit(cache=True, inline="always")
def damping_eq5(fe, un, c, code):
    """Eq. 5: the total force is set to zero wherever it would be attractive."""
    f = fe - c * un
    return f if f > 0.0 else 0.0


@nb.njit(cache=True, inline="always")
def damping_none(fe, un, c, code):
    """No normal damping (elastic contacts)."""
    return fe


@nb.njit(cache=True, inline="always")
def damping_mixed(fe, un, c, code):
    """Treatment chosen per material pair by ``code`` (0 eq1, 1 eq3, 2 eq5)."""
    if code == 1:
        return damping_eq3(fe, un, c, code)
    if code == 2:
        return damping_eq5(fe, un, c, code)
    return damping_eq1(fe, un, c, code)


# ---------------------------------------------------------------------------- tangential


@nb.njit(cache=True, inline="always")
def tangential_none(xx, xy, xz, nx, ny, nz, ux, uy, uz, hx, hy, hz, fn, kt, mu, eta, dt):
    """Frictionless."""
    return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0


@nb.njit(cache=True, inline="always")
def tangential_elastic(xx, xy, xz, nx, ny, nz, ux, uy, uz, hx, hy, hz, fn, kt, mu, eta, dt):
    """Elastic regularisation with a Coulomb cap.

    The spring ``xi`` of the previous step is rotated into the current tangent plane (keeping its
    length), extended by the relative tangential displacement ``u_t_half dt`` over the step, and
    gives ``f_t = -k_t xi - eta u_t``. If ``|f_t| > mu f_n`` the contact slides: the force is
    scaled onto the cone and the spring shortened to hold the elastic part of it.
    """
    # rotate the old spring into the tangent plane of the current normal
    old = math.sqrt(xx * xx + xy * xy + xz * xz)
    d = xx * nx + xy * ny + xz * nz
    xx -= d * nx
    xy -= d * ny
    xz -= d * nz
    now = math.sqrt(xx * xx + xy * xy + xz * xz)
    if now > 0.0:
        s = old / now
        xx *= s
        xy *= s
        xz *= s
    # tangential part of the half-step relative velocity
    dh = hx * nx + hy * ny + hz * nz
    xx += (hx - dh * nx) * dt
    xy += (hy - dh * ny) * dt
    xz += (hz - dh * nz) * dt
    fx = -kt * xx - eta * ux
    fy = -kt * xy - eta * uy
    fz = -kt * xz - eta * uz
    f = math.sqrt(fx * fx + fy * fy + fz * fz)
    cap = mu * fn if fn > 0.0 else 0.0
    if f > cap:
        if f > 0.0:
            s = cap / f
            fx *= s
            fy *= s
            fz *= s
        if kt > 0.0:
            xx = -fx / kt
            xy = -fy / kt
            xz = -fz / kt
    energy = 0.5 * kt * (xx * xx + xy * xy + xz * xz)
    return fx, fy, fz, xx, xy, xz, energy


@nb.njit(cache=True, inline="always")
def tangential_viscous(xx, xy, xz, nx, ny, nz, ux, uy, uz, hx, hy, hz, fn, kt, mu, eta, dt):
    """Viscous regularisation ``f_t = -eta u_t`` with a Coulomb cap (no history)."""
    fx = -eta * ux
    fy = -eta * uy
    fz = -eta * uz
    f = math.sqrt(fx * fx + fy * fy + fz * fz)
    cap = mu * fn if fn > 0.0 else 0.0
    if f > cap and f > 0.0:
        s = cap / f
        fx *= s
        fy *= s
        fz *= s
    return fx, fy, fz, 0.0, 0.0, 0.0, 0.0


@nb.njit(cache=True, inline="always")
def tangential_select(code, xx, xy, xz, nx, ny, nz, ux, uy, uz, hx, hy, hz, fn, kt, mu, eta, dt):
    """Tangential law by code (:data:`TANGENTIAL_LAWS`): 1 elastic, 2 viscous, else none."""
    if code == 1:
        return tangential_elastic(xx, xy, xz, nx, ny, nz, ux, uy, uz, hx, hy, hz, fn, kt, mu, eta, dt)
    if code == 2:
        return tangential_viscous(xx, xy, xz, nx, ny, nz, ux, uy, uz, hx, hy, hz, fn, kt, mu, eta, dt)
    return 0.0, 0.0, 0.0, xx, xy, xz, 0.0


# ---------------------------------------------------------------------------- rolling


@nb.njit(cache=True, inline="always")
def rolling_none(wx, wy, wz, nx, ny, nz, fn, r_eff, mu_r, w_reg):
    """No rolling resistance."""
    return 0.0, 0.0, 0.0, 0.0


@nb.njit(cache=True, inline="always")
def rolling_constant(wx, wy, wz, nx, ny, nz, fn, r_eff, mu_r, w_reg):
    """Constant rolling-resistance torque ``mu_r r_eff f_n`` against the rolling velocity.

    The rolling velocity is the part of the relative angular velocity normal to ``n``; below
    ``w_reg`` the torque is proportional to it (viscous regularisation, no chatter at rest).
    """
    d = wx * nx + wy * ny + wz * nz
    rx = wx - d * nx
    ry = wy - d * ny
    rz = wz - d * nz
    w = math.sqrt(rx * rx + ry * ry + rz * rz)
    if w <= 0.0 or fn <= 0.0:
        return 0.0, 0.0, 0.0, 0.0
    m = mu_r * r_eff * fn / max(w, w_reg)
    tx, ty, tz = -m * rx, -m * ry, -m * rz
    return tx, ty, tz, m * w * w


# ---------------------------------------------------------------------------- restitution


def damping_ratio_from_restitution(e: float, treatment: str) -> float:
    """Damping ratio ``alpha`` of the linear law that gives restitution ``e`` in a binary collision.

    Parameters
    ----------
    e : float
        Normal restitution coefficient in (0, 1].
    treatment : {"eq1", "eq3", "eq5"}
        eq1: eq. 2 inverted; eq3 and eq5: the
        restitution of the clamped law; eq3 and eq5 are inverted numerically from the exact relations
        of :func:`restitution_from_damping_ratio`.
    """
    e = float(e)
    if not 0.0 < e <= 1.0:
        raise SceneError(f"restitution must lie in (0, 1]; got {e}")
    if e == 1.0:
        return 0.0
    if treatment == "eq1":
        return _alpha_eq2(e)
    if treatment == "eq3":
        return float(brentq(lambda a: restitution_from_damping_ratio(a, "eq3") - e, 0.0, 1e3,
                            xtol=1e-14, rtol=1e-14))
    if treatment == "eq5":
        return float(brentq(lambda a: restitution_from_damping_ratio(a, "eq5") - e, 0.0, 50.0,
                            xtol=1e-13, rtol=1e-13))
    raise SceneError(f"damping treatment must be one of {sorted(DAMPING_TREATMENTS)}; got {treatment!r}")


def _restitution_eq3(alpha):
    """Exact restitution when damping acts only while the contact closes (eq. 3)."""
    if alpha == 0.0:
        return 1.0
    if alpha < 1.0:
        s = math.sqrt(1.0 - alpha * alpha)
        return math.exp(-alpha / s * math.atan2(s, alpha))
    if alpha == 1.0:
        return math.exp(-1.0)
    # overdamped approach: x = (exp(r1 t) - exp(r2 t)) / (r1 - r2), largest at x' = 0
    q = math.sqrt(alpha * alpha - 1.0)
    r1, r2 = -alpha + q, -alpha - q
    t = math.log(r2 / r1) / (r1 - r2)
    return (math.exp(r1 * t) - math.exp(r2 * t)) / (r1 - r2)


def _alpha_eq2(e):
    le = math.log(e)
    return -le / math.sqrt(math.pi**2 + le * le)


def restitution_from_damping_ratio(alpha: float, treatment: str) -> float:
    """Restitution of a linear spring-dashpot binary collision with damping ratio ``alpha``.

    eq1: eq. 2. eq3: exact, ``exp(-alpha / sqrt(1 - alpha^2) atan(sqrt(1 - alpha^2) / alpha))`` (the
    elastic unloading returns the energy stored at the largest overlap of the damped approach);
    eq. 4 of the reference, ``sqrt((1 + e_n^2) / 2)``, is its first-order approximation in alpha
    (0.875 instead of 0.863 at alpha = 0.1). eq5: exact solution of the clamped law (the force vanishes from the
    instant ``k delta + c d(delta)/dt`` reaches zero; the bodies then separate at constant
    velocity), found by integrating the dimensionless equation of motion with rtol 1e-12.
    """
    alpha = float(alpha)
    if alpha < 0:
        raise SceneError(f"damping ratio must be >= 0; got {alpha}")
    if treatment == "eq1":
        if alpha >= 1.0:
            return 0.0
        return math.exp(-math.pi * alpha / math.sqrt(1.0 - alpha * alpha))
    if treatment == "eq3":
        return _restitution_eq3(alpha)
    if treatment != "eq5":
        raise SceneError(f"damping treatment must be one of {sorted(DAMPING_TREATMENTS)}; got {treatment!r}")
    if alpha == 0.0:
        return 1.0

    # x = overlap / (v0 / omega0), tau = omega0 t: x'' = -x - 2 alpha x', x(0) = 0, x'(0) = 1
    def rhs(t, y):
        return [y[1], -y[0] - 2.0 * alpha * y[1]]

    def force_zero(t, y):
        return y[0] + 2.0 * alpha * y[1] if t > 0 else 1.0
    force_zero.terminal = True
    force_zero.direction = -1
    sol = solve_ivp(rhs, (0.0, 100.0), [0.0, 1.0], method="DOP853", rtol=1e-12, atol=1e-14,
                    events=force_zero)
    if not sol.t_events[0].size:
        return 0.0
    return float(max(-sol.y_events[0][0][1], 0.0))


def collision_time(mass: float, stiffness: float, alpha: float) -> float:
    """Duration of a linear spring-dashpot collision, eq. 6: ``pi sqrt(m/k) / sqrt(1 - alpha^2)``."""
    if alpha >= 1.0:
        return math.inf
    return math.pi * math.sqrt(mass / stiffness) / math.sqrt(1.0 - alpha * alpha)
