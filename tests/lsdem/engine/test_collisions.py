"""Binary collisions with the linear law against eqs. 2, 4, 6 and an independent ODE (eq. 5)."""

import math

import pytest
from _scenarios import MASS, collide
from scipy.integrate import solve_ivp

KN = 1e4


def eq2(alpha):
    return math.exp(-math.pi * alpha / math.sqrt(1 - alpha**2))


def eq4(alpha):
    return math.sqrt(0.5 * (1 + eq2(alpha) ** 2))


def eq6(mstar, alpha):
    return math.pi * math.sqrt(mstar / KN) / math.sqrt(1 - alpha**2)


def ode(mstar, alpha, treatment, v0=0.1):
    """Restitution and duration of eq. 3 or eq. 5, solved to rtol 1e-10 (independent reference)."""
    c = 2 * alpha * math.sqrt(KN * mstar)

    def rhs(t, y):  # y = (overlap, overlap rate)
        if treatment == "eq5":
            f = max(KN * y[0] + c * y[1], 0.0)
        else:
            f = KN * y[0] + (c * y[1] if y[1] > 0 else 0.0)
        return [y[1], -f / mstar]

    def opened(t, y):
        return y[0]

    opened.terminal, opened.direction = True, -1
    sol = solve_ivp(rhs, (0, 1.0), [0.0, v0], method="DOP853", rtol=1e-10, atol=1e-14, events=opened, max_step=1e-5)
    return -sol.y_events[0][0][1] / v0, sol.t_events[0][0]


@pytest.mark.parametrize("wall", [True, False], ids=["wall", "pair"])
@pytest.mark.parametrize("treatment,alpha", [("eq1", 0.1), ("eq3", 0.1), ("eq5", 0.3)])
def test_restitution_and_duration_at_tc_over_100(wall, treatment, alpha):
    mstar = MASS if wall else MASS / 2
    e, duration, _ = collide(KN, alpha, treatment, wall=wall)
    if treatment == "eq1":
        e_ref, t_ref = eq2(alpha), eq6(mstar, alpha)
    else:
        e_ref, t_ref = ode(mstar, alpha, treatment)
    assert abs(e / e_ref - 1) < 1e-3, (e, e_ref)
    if t_ref is not None:
        assert abs(duration / t_ref - 1) < 1e-3, (duration, t_ref)


def test_eq3_exact_restitution_and_eq4():
    """eq. 3 unloads elastically from the largest overlap: the exact restitution is
    exp(-a/sqrt(1-a^2) atan(sqrt(1-a^2)/a)); eq. 4 of the reference agrees only to first order."""
    from lsdem.engine.laws import restitution_from_damping_ratio

    for alpha in (0.02, 0.1, 0.4):
        exact, _ = ode(MASS, alpha, "eq3")
        assert restitution_from_damping_ratio(alpha, "eq3") == pytest.approx(exact, rel=1e-8)
        assert abs(eq4(alpha) - exact) < 1.5 * alpha**2
    assert eq4(0.1) - ode(MASS, 0.1, "eq3")[0] > 0.01  # the simulation follows the exact value


def test_elastic_duration_matches_eq6():
    e, duration, _ = collide(KN, 0.0, "eq1", wall=True)
    assert abs(e - 1) < 1e-4
    assert abs(duration / eq6(MASS, 0.0) - 1) < 1e-4


def test_restitution_error_falls_as_dt_falls():
    """Second order in dt when the contact opens at an arbitrary phase (eq. 3: no force jump at
    separation) - the error ratio for a halved step is about 4."""
    alpha = 0.2
    errors = []
    for n in (25, 50, 100):
        e, _, _ = collide(KN, alpha, "eq3", wall=True, steps_per_tc=n)
        errors.append(abs(e / ode(MASS, alpha, "eq3")[0] - 1))
    assert errors[0] > errors[1] > errors[2]
    order = math.log2(errors[0] / errors[2]) / 2
    assert order > 1.5, (errors, order)


def test_eq1_energy_ledger_closes():
    e, _, sim = collide(KN, 0.3, "eq1", wall=False)
    rep = sim.energy()
    assert rep.dissipated_damping == pytest.approx(0.5 * (MASS / 2) * 0.1**2 * (1 - e**2), rel=1e-3)
    assert rep.relative_error < 1e-3
