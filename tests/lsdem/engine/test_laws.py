"""Hertz-type law against a high-accuracy ODE of the same law and its static overlap; rolling
resistance decelerating a rolling sphere; a grain dragged by a moving wall through friction."""

import math

import numpy as np
import pytest
from _scenarios import MASS, RHO, R, collide, packed
from _shapes import box_shape, great_circle_sphere, packed_of
from scipy.integrate import quad, solve_ivp
from scipy.special import gamma

from lsdem.engine.scene import Material, Particles, Scene, TimeStep
from lsdem.engine.simulation import Simulation
from lsdem.engine.walls import Wall

G = 9.81
KH = 2e7  # N/m^1.5: peak overlap about 1.5e-3 R at 0.1 m/s


def ode_hertz(mstar, alpha, v0=0.1):
    """m d'' = -k d^1.5 - 2 alpha sqrt(1.5 k d^0.5 m) d', to rtol 1e-11: restitution, duration."""

    def rhs(t, y):
        d, v = y
        if d <= 0:
            return [v, 0.0]
        f = KH * d**1.5 + 2 * alpha * math.sqrt(1.5 * KH * math.sqrt(d) * mstar) * v
        return [v, -f / mstar]

    def opened(t, y):
        return y[0]

    opened.terminal, opened.direction = True, -1
    sol = solve_ivp(rhs, (0, 1.0), [0.0, v0], method="DOP853", rtol=1e-11, atol=1e-16, events=opened, max_step=1e-6)
    return -sol.y_events[0][0][1] / v0, sol.t_events[0][0]


def test_hertz_elastic_duration_closed_form():
    """The ODE reference itself: elastic Hertz duration 2 (d_max/v) int_0^1 (1 - x^2.5)^-1/2 dx."""
    v0 = 0.1
    d_max = (1.25 * MASS * v0**2 / KH) ** 0.4
    integral = math.sqrt(math.pi) * gamma(1.4) / gamma(0.9)
    assert integral == pytest.approx(quad(lambda x: (1 - x**2.5) ** -0.5, 0, 1)[0], rel=1e-7)
    e, t = ode_hertz(MASS, 0.0, v0)
    assert e == pytest.approx(1.0, abs=1e-8)
    assert t == pytest.approx(2 * d_max / v0 * integral, rel=1e-8)


@pytest.mark.parametrize("wall", [True, False], ids=["wall", "pair"])
@pytest.mark.parametrize("alpha", [0.0, 0.2])
def test_hertz_restitution_and_duration_match_ode(wall, alpha):
    mstar = MASS if wall else MASS / 2
    e_ref, t_ref = ode_hertz(mstar, alpha)
    # the damping coefficient grows as d^(1/4) from zero: at t_c/100 the restitution error is
    # 1.0e-3, at t_c/200 3.8e-4, at t_c/400 1.4e-4 (converging)
    e, duration, sim = collide(KH, alpha, "eq1", law="hertz", wall=wall, t_c=t_ref, steps_per_tc=200)
    assert sim.uses["normal"] == ["hertz"]
    assert abs(e / e_ref - 1) < 1e-3, (e, e_ref)
    assert abs(duration / t_ref - 1) < 1e-3, (duration, t_ref)
    if alpha > 0:
        assert e_ref < 0.8  # the damping matters: the reference is not the elastic one


def test_hertz_static_overlap():
    """A sphere at rest on a wall under gravity: m g = k d^1.5, so d = (m g / k)^(2/3)."""
    mat = Material("m", density=RHO, kn=KH, damping_ratio=0.7, normal_law="hertz")
    scene = Scene(
        Particles.at(0, [[0, 0, R]], material="m"),
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        gravity=(0, 0, -G),
        time_step=TimeStep(safety=0.02),
    )
    sim = Simulation(scene, packed())
    sim.run(15 * sim.t_c)
    d_ref = (MASS * G / KH) ** (2 / 3)
    assert sim.max_depth() == pytest.approx(d_ref, rel=1e-3)
    assert sim.contacts()["force"][0, 2] == pytest.approx(MASS * G, rel=1e-3)


# ---------------------------------------------------------------------------- rolling resistance

ROLLER = packed_of(great_circle_sphere(R, n_circle=4000))


def _roller(rolling_friction, v0):
    kn = 1e4
    d = MASS * G / kn
    mat = Material(
        "m",
        density=RHO,
        kn=kn,
        damping_ratio=0.5,
        friction=0.5,
        rolling_friction=rolling_friction,
        kt_ratio=0.5,
        tangential_damping_ratio=0.5,
    )
    scene = Scene(
        Particles.at(0, [[0, 0, R - d]], velocity=[[v0, 0, 0]], angular_velocity=[[0, v0 / R, 0]], material="m"),
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        gravity=(0, 0, -G),
        time_step=TimeStep(safety=0.02),
    )
    return Simulation(scene, ROLLER), d


def test_rolling_resistance_decelerates_as_the_torque_predicts():
    """A sphere rolling without slipping on a wall, rolling resistance mu_r: the torque
    mu_r r f_n about the contact point decelerates it at a = mu_r m g r^2 / (I + m r^2), with
    r = R - d/2 the lever arm of the contact point (5/7 mu_r g for d -> 0)."""
    mu_r, v0 = 0.05, 0.05
    sim, d = _roller(mu_r, v0)
    assert sim.uses["rolling"] and sim.uses["friction"]
    t, x = [], []
    for _ in range(16):
        sim.run(0.005)
        t.append(sim.time)
        x.append(sim.state.position[0, 0])
    t, x = np.array(t), np.array(x)
    a = 2 * np.polyfit(t[4:], x[4:], 2)[0]
    r = R - d / 2
    inertia = 0.4 * MASS * R**2
    a_ref = -mu_r * MASS * G * r * r / (inertia + MASS * r * r)
    assert a == pytest.approx(a_ref, rel=0.01)
    # rolling, not sliding: the contact point stays at rest
    assert sim.angular_velocity()[0, 1] * r == pytest.approx(sim.state.velocity[0, 0], rel=1e-2)
    rep = sim.energy()
    assert rep.dissipated_rolling > 0
    assert rep.relative_error < 1e-2


def test_no_rolling_resistance_keeps_rolling():
    """The same sphere without rolling resistance keeps its speed (no hidden drag)."""
    v0 = 0.05
    sim, _ = _roller(0.0, v0)
    assert not sim.uses["rolling"]
    sim.run(0.05)
    assert sim.state.velocity[0, 0] == pytest.approx(v0, rel=5e-3)


# ---------------------------------------------------------------------------- moving wall


HALF = (0.01, 0.01, 0.004)
BOX = packed_of(box_shape(HALF, spacing=0.001, nodes_per_face_side=12))


def test_moving_wall_drags_a_block_by_friction():
    """A block at rest on a floor sliding at u in its own plane: kinetic friction accelerates it
    at mu g until it moves with the floor, then it sticks. The wall's work equals the kinetic
    energy gained plus the friction dissipated."""
    mu, u = 0.5, 0.05
    mat = Material(
        "m",
        density=RHO,
        kn=1e9,
        damping_ratio=0.5,
        friction=mu,
        normal_law="volumetric",
        kt_ratio=0.5,
        tangential_damping_ratio=0.5,
    )
    scene = Scene(
        Particles.at(0, [[0, 0, HALF[2]]], material="m"),
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1), velocity=(u, 0, 0)),),
        gravity=(0, 0, -G),
        time_step=TimeStep(dt=5e-6),
    )
    sim = Simulation(scene, BOX)
    sim.run(0.001)  # the normal contact settles
    t, v = [], []
    t_stick = u / (mu * G)
    while sim.time < 0.8 * t_stick:
        sim.run(0.0005)
        t.append(sim.time)
        v.append(sim.state.velocity[0, 0])
    a = np.polyfit(t, v, 1)[0]
    assert a == pytest.approx(mu * G, rel=0.01)
    sim.run(t_stick)
    assert sim.state.velocity[0, 0] == pytest.approx(u, rel=5e-3)  # the tangential spring relaxes
    rep = sim.energy()
    assert rep.work_walls > 0 and rep.dissipated_friction > 0
    # sliding dissipates as much as the grain gains (m u^2 / 2 each)
    assert rep.dissipated_friction == pytest.approx(0.5 * sim.state.mass[0] * u * u, rel=0.02)
    assert rep.relative_error < 1e-2
