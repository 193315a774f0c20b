"""Volumetric law: sphere on a wall against an ODE with the exact spherical-cap volume; static
overlaps under gravity; force on a grain between two plates under node refinement."""

import math

import pytest
from _scenarios import MASS, RHO, R, collide, packed
from _shapes import fibonacci_sphere, packed_of
from scipy.integrate import solve_ivp

from lsdem.engine.scene import EngineOptions, Material, Particles, Scene, TimeStep
from lsdem.engine.simulation import Simulation
from lsdem.engine.walls import Wall

KV = 5e12  # N/m^3: peak overlap about 1e-3 R at 0.1 m/s


def cap_volume(d):
    return math.pi * d * d * (R - d / 3.0)


def ode_volumetric(alpha, v0=0.1, volume=cap_volume):
    """Overlap ODE m d'' = -k V(d) - 2 alpha sqrt(m k A(d)) d', A = 2 pi R d the cap area
    (dV/dd to first order), to rtol 1e-10. Returns restitution and duration."""

    def rhs(t, y):
        d, v = y
        if d <= 0:
            return [v, 0.0]
        f = KV * volume(d) + 2 * alpha * math.sqrt(MASS * KV * 2 * math.pi * R * d) * v
        return [v, -f / MASS]

    def opened(t, y):
        return y[0]

    opened.terminal, opened.direction = True, -1
    sol = solve_ivp(rhs, (0, 1.0), [0.0, v0], method="DOP853", rtol=1e-10, atol=1e-16, events=opened, max_step=1e-6)
    return -sol.y_events[0][0][1] / v0, sol.t_events[0][0]


FINE = dict(du=2e-5, n_rings=80)


@pytest.mark.parametrize("alpha", [0.0, 0.2])
def test_sphere_on_wall_matches_exact_cap_ode(alpha):
    e_ref, t_ref = ode_volumetric(alpha)
    e, duration, sim = collide(KV, alpha, "eq1", law="volumetric", wall=True, t_c=t_ref, shape=packed(**FINE))
    assert sim.uses["normal"] == ["volumetric"]
    assert abs(e / e_ref - 1) < 1e-3, (e, e_ref)
    assert abs(duration / t_ref - 1) < 1e-3, (duration, t_ref)


def _resting(law, kn, shape, alpha=0.7, n_tc=12):
    mat = Material("m", density=RHO, kn=kn, damping_ratio=alpha, normal_law=law)
    scene = Scene(
        Particles.at(0, [[0, 0, R]], material="m"),
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        gravity=(0, 0, -9.81),
        time_step=TimeStep(safety=0.02),
    )
    sim = Simulation(scene, shape)
    sim.run(n_tc * sim.t_c)
    return sim


def test_static_overlap_linear():
    kn = 1e4
    sim = _resting("linear", kn, packed())
    assert sim.max_depth() == pytest.approx(MASS * 9.81 / kn, rel=0.01)
    assert abs(sim.state.velocity[0, 2]) < 1e-3 * math.sqrt(9.81 * MASS * 9.81 / kn)


def test_static_overlap_volumetric():
    kv = 5e10
    sim = _resting("volumetric", kv, packed(**FINE), n_tc=40)
    assert cap_volume(sim.max_depth()) == pytest.approx(MASS * 9.81 / kv, rel=0.01)


def test_plate_force_converges_and_does_not_grow_with_nodes():
    """Sphere squeezed between two plates at overlap 0.05 R on each side: the bottom plate force
    approaches the continuum value k pi R d^2 (= k V (1 + d/3R + ...)) as nodes are refined."""
    d = 0.05 * R
    limit = KV * math.pi * R * d * d
    forces = []
    for n in (250, 1000, 4000):
        pk = packed_of(fibonacci_sphere(R, n))
        mat = Material("m", density=RHO, kn=KV, normal_law="volumetric")
        scene = Scene(
            Particles.at(0, [[0, 0, R - d]], orientation=[0.9, 0.3, 0.2, 0.1], material="m"),
            (mat,),
            walls=(
                Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),
                Wall("plane", "m", point=(0, 0, 2 * R - 2 * d), normal=(0, 0, -1)),
            ),
            options=EngineOptions(overlap_tolerance=0.1),
        )
        sim = Simulation(scene, pk)
        c = sim.contacts()
        bottom = c["force"][c["pair_j"] == 1][0]
        forces.append(bottom[2])
    err = [abs(f / limit - 1) for f in forces]
    assert err[2] < err[0]
    assert err[2] < 0.03, err
    assert max(forces) / min(forces) < 1.15  # a per-node penalty without areas would grow 16x
