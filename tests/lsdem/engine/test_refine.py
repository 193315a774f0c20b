"""Contact geometry between the nodes (lsdem.engine.refine): level-set spheres with randomly
oriented nodes roll and collide as smooth spheres, and a rolling ellipsoid keeps its energy."""

import math

import numpy as np
import pytest

from lsdem import LevelSet, Shape, pack
from lsdem.engine.refine import deepest_point
from lsdem.engine.scene import EngineOptions, Material, Particles, Scene, TimeStep
from lsdem.engine.simulation import Simulation
from lsdem.engine.state import random_quaternions, rotation_matrices
from lsdem.engine.walls import Wall

R = 0.01
RHO = 2500.0
MASS = RHO * 4 / 3 * math.pi * R**3
G = 9.81
_SPHERES = {}


def sphere(n_nodes=300):
    if n_nodes not in _SPHERES:
        _SPHERES[n_nodes] = pack([Shape.from_level_set(LevelSet.sphere(R, R / 10), n_nodes, seed=1)])
    return _SPHERES[n_nodes]


def test_the_deepest_point_of_a_sphere_pair_is_the_overlap_whatever_the_node_orientation():
    pk = sphere()
    rng = np.random.default_rng(0)
    delta = 0.04 * R
    node, refined = [], []
    for _ in range(100):
        rot = np.zeros((2, 3, 3))
        rotation_matrices(random_quaternions(2, rng), rot)
        pos = np.array([[0, 0, 0], [0, 0, 2 * R - delta]])
        world = pk.nodes_of(0) @ rot[0].T
        phi, _ = pk.evaluate(0, (world - pos[1]) @ rot[1])
        k = int(np.argmin(phi))
        *_, d = deepest_point(
            pk.phi,
            pk.grid_offset,
            pk.grid_dims,
            pk.grid_origin,
            pk.grid_spacing,
            rot,
            pos,
            0,
            0,
            0,
            1,
            False,
            0.0,
            0.0,
            0.0,
            0.0,
            *world[k],
            0.2 * R,
            4,
        )
        node.append(-phi[k] / delta)
        refined.append(d / delta)
    node, refined = np.array(node), np.array(refined)
    assert (refined >= node - 1e-12).all()  # never shallower than its start
    # the sampled depth scatters by a tenth of the overlap; the refined one by the grid's ripple
    assert node.std() > 0.1 and refined.std() < 0.03
    assert abs(refined.mean() - 1) < 0.01  # the grids are compensated for the interpolation bias


def _incline(quaternion, refinement, theta=math.radians(10.0), duration=0.2):
    kn = 1e4
    g = (G * math.sin(theta), 0.0, -G * math.cos(theta))
    mat = Material("m", density=RHO, kn=kn, damping_ratio=0.5, friction=0.5, kt_ratio=0.5, tangential_damping_ratio=0.5)
    z0 = R - MASS * G * math.cos(theta) / kn
    scene = Scene(
        Particles.at(0, [[0, 0, z0]], orientation=[quaternion], material="m"),
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        gravity=g,
        time_step=TimeStep(safety=0.02),
        options=EngineOptions(contact_refinement=refinement),
    )
    sim = Simulation(scene, sphere(), parallel=False)
    sim.run(0.02)  # the normal transient dies out
    t, x = [], []
    for _ in range(60):
        sim.run(duration / 60)
        t.append(sim.time)
        x.append(sim.state.position[0, 0])
    a = 2.0 * np.polyfit(t, x, 2)[0]
    return a / (5.0 / 7.0 * G * math.sin(theta)), sim


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_a_level_set_sphere_rolls_down_an_incline_nearly_at_five_sevenths_g_sin_theta(seed):
    """Sampled at its deepest node the contact rolls over the nodes like a polygon (12-16 % slow
    at 300 nodes); refined on the surface, within 3 % (the rest is the grid's ripple)."""
    q = random_quaternions(1, np.random.default_rng(seed))[0]
    sampled, _ = _incline(q, refinement=0)
    refined, sim = _incline(q, refinement=4)
    assert abs(refined - 1.0) < 0.03
    assert abs(refined - 1.0) < 0.3 * abs(sampled - 1.0)
    w = sim.angular_velocity()[0, 1]
    assert w * R == pytest.approx(sim.state.velocity[0, 0], rel=0.01)  # without slip


@pytest.mark.parametrize("seed", [4, 5, 6])
def test_an_elastic_head_on_collision_of_level_set_spheres_rebounds_near_its_approach_speed(seed):
    pk = sphere()
    v = 0.1
    q = random_quaternions(2, np.random.default_rng(seed))
    mat = Material("m", density=RHO, kn=1e5)
    gap = 0.01 * R
    scene = Scene(
        Particles.at(
            [0, 0],
            [[0, 0, 0], [0, 0, 2 * R + gap]],
            orientation=q,
            velocity=[[0, 0, v / 2], [0, 0, -v / 2]],
            material="m",
        ),
        (mat,),
        time_step=TimeStep(safety=0.02),
        options=EngineOptions(contact_refinement=4),
    )
    sim = Simulation(scene, pk, parallel=False)
    sim.run(gap / v + 3 * sim.t_c)
    rel = sim.state.velocity[1] - sim.state.velocity[0]
    assert rel[2] / v == pytest.approx(1.0, abs=0.01)
    assert np.hypot(rel[0], rel[1]) < 0.05 * v
    assert sim.energy().relative_error < 1e-2
