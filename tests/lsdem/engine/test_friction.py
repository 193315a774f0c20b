"""Coulomb friction: a block on an incline sticks below tan(theta) = mu and slides with
a = g (sin theta - mu cos theta) above; a sphere rolls without slipping at a = 5/7 g sin theta."""

import math

import numpy as np
import pytest
from _scenarios import RHO, R, packed
from _shapes import box_shape, packed_of

from lsdem.engine.scene import Material, Particles, Scene, TimeStep
from lsdem.engine.simulation import Simulation
from lsdem.engine.walls import Wall

G = 9.81
MU = 0.5
HALF = (0.01, 0.01, 0.004)
BOX = packed_of(box_shape(HALF, spacing=0.001, nodes_per_face_side=12))


def _incline(theta_deg, shape, z0, law, kn, duration, tangential="elastic", orientation=(1, 0, 0, 0), dt=None):
    th = math.radians(theta_deg)
    g = (G * math.sin(th), 0.0, -G * math.cos(th))  # the incline is the plane z = 0, tilted gravity
    mat = Material(
        "m",
        density=RHO,
        kn=kn,
        kt_ratio=0.5,
        damping_ratio=0.5,
        friction=MU,
        normal_law=law,
        tangential=tangential,
        tangential_damping_ratio=0.5,
        tangential_viscosity=50.0 if tangential == "viscous" else 0.0,
    )
    scene = Scene(
        Particles.at(0, [[0, 0, z0]], orientation=[orientation], material="m"),
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        gravity=g,
        time_step=TimeStep(dt=dt) if dt else TimeStep(safety=0.02),
    )
    sim = Simulation(scene, shape)
    times, xs = [], []
    n = 20
    for _ in range(n):
        sim.run(duration / n)
        times.append(sim.time)
        xs.append(sim.state.position[0, 0])
    return sim, np.array(times), np.array(xs)


def _acceleration(t, x):
    """Least-squares a of x = x0 + v0 t + a t^2 / 2 over the second half (after settling)."""
    sel = slice(len(t) // 2, None)
    c = np.polyfit(t[sel], x[sel], 2)
    return 2 * c[0]


@pytest.mark.parametrize("tangential", ["elastic", "viscous"])
def test_block_sticks_below_friction_angle(tangential):
    theta = 20.0  # tan = 0.364 < 0.5
    sim, t, x = _incline(theta, BOX, HALF[2], "volumetric", 1e9, 0.02, tangential=tangential, dt=5e-6)
    sliding_scale = 0.5 * G * math.sin(math.radians(theta)) * t[-1] ** 2  # frictionless travel
    creep = abs(x[-1] - x[len(x) // 2])
    limit = 1e-5 if tangential == "elastic" else 1e-3  # viscous friction creeps (section 2.2)
    assert creep < limit * sliding_scale, (creep, sliding_scale)
    assert sim.energy().relative_error < 1e-2


def test_block_slides_above_friction_angle():
    theta = 35.0
    sim, t, x = _incline(theta, BOX, HALF[2], "volumetric", 1e9, 0.02, dt=5e-6)
    th = math.radians(theta)
    a_ref = G * (math.sin(th) - MU * math.cos(th))
    assert _acceleration(t, x) == pytest.approx(a_ref, rel=0.01)
    rep = sim.energy()
    assert rep.dissipated_friction > 0
    assert rep.relative_error < 1e-2


def test_sphere_rolls_without_slipping_linear_law():
    """Below tan(theta) = 3.5 mu a sphere rolls: a = 5/7 g sin(theta) (patch friction, linear law)."""
    theta = 30.0
    sim, t, x = _incline(theta, packed(), R, "linear", 1e4, 0.03)
    assert _acceleration(t, x) == pytest.approx(5 / 7 * G * math.sin(math.radians(theta)), rel=0.01)
    w = sim.angular_velocity()[0, 1]
    v = sim.state.velocity[0, 0]
    assert w * R == pytest.approx(v, rel=0.01)  # rolling: contact point at rest
