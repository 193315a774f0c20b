"""Binary-collision set-ups shared by the tests (ring spheres: a node on the collision axis)."""

import math

from _shapes import packed_of, ring_sphere

from lsdem.engine.scene import Material, Particles, Scene, TimeStep
from lsdem.engine.simulation import Simulation
from lsdem.engine.walls import Wall

R = 0.01
RHO = 2500.0
MASS = RHO * 4 / 3 * math.pi * R**3
FLIP = [0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0]  # 180 degrees about (1, 1, 0): pole to +z
_PACKED = {}


def packed(**kw):
    key = tuple(sorted(kw.items()))
    if key not in _PACKED:
        _PACKED[key] = packed_of(ring_sphere(R, **kw))
    return _PACKED[key]


def collide(
    kn,
    alpha,
    treatment="eq1",
    law="linear",
    v0=0.1,
    steps_per_tc=100,
    wall=True,
    t_c=None,
    shape=None,
    gravity=(0.0, 0.0, 0.0),
):
    """Sphere on a wall (or head-on pair, relative speed v0) with the contact starting mid-step.

    Returns
    -------
    e : float
        Restitution (separation over approach speed).
    duration : float
        Time between gap closing and gap opening, interpolated between steps.
    sim : Simulation
    """
    pk = packed() if shape is None else shape
    mstar = MASS if wall else MASS / 2
    if t_c is None:
        t_c = math.pi * math.sqrt(mstar / kn) / math.sqrt(1 - alpha**2)
    dt = t_c / steps_per_tc
    mat = Material("m", density=RHO, kn=kn, damping_ratio=alpha, damping=treatment, normal_law=law)
    lead = 20.5  # steps of free flight: the contact starts half-way through a step
    gap = v0 * dt * lead
    if wall:
        parts = Particles.at(0, [[0, 0, R + gap]], velocity=[[0, 0, -v0]], material="m")
        walls = (Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),)
    else:
        parts = Particles.at(
            0,
            [[0, 0, 0], [0, 0, 2 * R + gap]],
            orientation=[FLIP, [1, 0, 0, 0]],
            velocity=[[0, 0, v0 / 2], [0, 0, -v0 / 2]],
            material="m",
        )
        walls = ()
    scene = Scene(parts, (mat,), walls=walls, gravity=gravity, time_step=TimeStep(dt=dt))
    sim = Simulation(scene, pk)

    def gap_of(s):
        z = s.state.position[:, 2]
        return z[0] - R if wall else z[1] - z[0] - 2 * R

    def speed_of(s):
        v = s.state.velocity[:, 2]
        return v[0] if wall else v[1] - v[0]

    t_in = lead * dt  # free flight is exact (velocity Verlet, no force)
    prev_gap, prev_t = gap_of(sim), sim.time
    closed = False
    t_out = None
    for _ in range(int(5 * steps_per_tc) + 100):
        sim.step(1)
        g = gap_of(sim)
        if g < 0:
            closed = True
        elif closed:
            t_out = prev_t + (sim.time - prev_t) * (-prev_gap) / (g - prev_gap)
            break
        prev_gap, prev_t = g, sim.time
    assert t_out is not None, "the bodies did not separate"
    sim.step(5)
    return speed_of(sim) / v0, t_out - t_in, sim
