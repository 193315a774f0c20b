"""Pre-flight checks: each finding is triggered by a scene built for it, and its numbers agree with
a hand computation (eq. 6, node spacing of equal-area nodes, fall speed, mass and kn ratios); a
benign scene gives none."""

import math
import re

import numpy as np
import pytest
from _shapes import fibonacci_sphere, packed_of

from lsdem.engine.preflight import preflight
from lsdem.engine.scene import Material, Particles, Scene, TimeStep
from lsdem.engine.simulation import Simulation
from lsdem.engine.walls import Wall

R = 0.01
RHO = 2500.0
MASS = RHO * 4 / 3 * math.pi * R**3
N_NODES = 1000
PACKED = packed_of(fibonacci_sphere(R, N_NODES))
FLOOR = (Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),)


def _scene(
    kn=1e4,
    dt=None,
    velocity=(0.0, 0.0, 0.0),
    gravity=(0.0, 0.0, 0.0),
    z=R * 1.01,
    walls=FLOOR,
    particles=None,
    materials=None,
):
    mats = materials or (Material("m", density=RHO, kn=kn),)
    parts = particles or Particles.at(0, [[0, 0, z]], velocity=[velocity], material="m")
    return Scene(parts, mats, walls=walls, gravity=gravity, time_step=TimeStep(dt=dt) if dt else TimeStep())


def _numbers(text):
    return [float(x) for x in re.findall(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?", text)]


def _has(text, value, rel=1e-3):
    return any(abs(x - value) <= rel * abs(value) for x in _numbers(text))


def _codes(findings):
    return sorted(f.code for f in findings)


def test_benign_scene_gives_no_finding():
    # a sphere resting on the floor under gravity, default step t_c/50
    assert preflight(_scene(gravity=(0, 0, -9.81)), PACKED) == []


def test_coarse_step_against_eq6():
    t_c = math.pi * math.sqrt(MASS / 1e4)  # eq. 6, no damping, the sphere on the wall
    found = preflight(_scene(dt=t_c / 5), PACKED)
    assert _codes(found) == ["dt"]
    f = found[0]
    assert f.severity == "warning" and f.field == "time_step.dt"
    assert f.values["t_c"] == pytest.approx(t_c, rel=1e-9)
    assert _has(f.message, t_c) and _has(f.message, 5.0)
    assert _has(f.fix, t_c / 10) and "t_c/25" in f.fix
    assert "restitution error" in f.message
    unstable = preflight(_scene(dt=t_c / 1.5), PACKED)
    assert [g.severity for g in unstable if g.code == "dt"] == ["error"]


def test_tunnelling_past_half_the_node_spacing():
    spacing = math.sqrt(4 * math.pi * R * R / N_NODES)  # equal-area nodes
    v = 2.0
    dt = 0.6 * spacing / v  # moves 0.6 spacings per step; thickness 2R is far away
    kn = MASS * (math.pi / (20 * dt)) ** 2  # t_c = 20 dt: no coarse-step finding
    found = preflight(_scene(kn=kn, dt=dt, velocity=(0, 0, -v)), PACKED)
    assert _codes(found) == ["tunnelling_nodes"]
    f = found[0]
    assert f.values["node_spacing"] == pytest.approx(spacing, rel=1e-9)
    assert f.values["speed"] == pytest.approx(v, rel=1e-12)
    assert _has(f.message, v * dt) and _has(f.message, spacing)
    assert _has(f.fix, 0.5 * spacing / v)


def test_tunnelling_through_the_grain_with_a_fall_and_a_pair():
    """Two grains, each at speed v, under gravity: the pair speed is 2 v + sqrt(2 g H), H the
    extent along gravity plus two bounding radii; the thickness of a sphere is 2 R."""
    v, g = 1.0, 9.81
    z = np.array([0.05, 0.2])
    parts = Particles.at(0, [[0, 0, z[0]], [0.1, 0, z[1]]], velocity=[[0, 0, -v], [0, 0, v]], material="m")
    height = z[1] - z[0] + 2 * PACKED.bounding_radius[0]
    speed = 2 * v + math.sqrt(2 * g * height)
    dt = 1.2 * R / speed  # more than half the thickness 2R per step
    kn = MASS / 2 * (math.pi / (20 * dt)) ** 2
    found = preflight(_scene(kn=kn, dt=dt, gravity=(0, 0, -g), walls=(), particles=parts), PACKED)
    assert _codes(found) == ["tunnelling_nodes", "tunnelling_thickness"]
    f = [x for x in found if x.code == "tunnelling_thickness"][0]
    assert f.severity == "error"
    assert f.values["speed"] == pytest.approx(speed, rel=1e-9)
    assert f.values["thickness"] == pytest.approx(2 * R, rel=1e-6)
    assert _has(f.message, height) and _has(f.message, speed) and _has(f.message, 2 * R)
    assert _has(f.fix, R / speed)


def test_mass_ratio():
    mats = (Material("m", density=RHO, kn=1e4), Material("heavy", density=RHO * 500, kn=1e4))
    parts = Particles.at(0, [[0, 0, 0.02], [0.05, 0, 0.02]], material=("m", "heavy"))
    found = preflight(_scene(particles=parts, materials=mats), PACKED)
    assert _codes(found) == ["mass_ratio"]
    f = found[0]
    assert f.field == "particles[0]" and f.values["ratio"] == pytest.approx(500.0, rel=1e-12)
    assert _has(f.message, 500.0) and _has(f.message, MASS) and _has(f.message, math.sqrt(500.0))
    assert _has(f.fix, 500 * MASS / 100)


def test_stiffness_ratio_over_the_pairs_in_use():
    """kn 1e4 and 1e7: pairs (a, a) 1e4, (b, b) 1e7, (a, b) the harmonic mixing 2e11 / 1.0001e7."""
    mats = (Material("a", density=RHO, kn=1e4), Material("b", density=RHO, kn=1e7))
    parts = Particles.at(0, [[0, 0, 0.02], [0.05, 0, 0.02]], material=("a", "b"))
    scene = Scene(parts, mats, time_step=TimeStep())
    found = preflight(scene, PACKED)
    assert _codes(found) == ["stiffness_ratio"]
    f = found[0]
    assert f.values["ratio"] == pytest.approx(1000.0, rel=1e-12)
    assert f.field == "materials[1].kn" and "(b, b)" in f.message and "(a, a)" in f.message
    assert _has(f.message, 1e7) and _has(f.message, 1e4) and _has(f.message, math.sqrt(1000.0))


def test_simulation_emits_findings_as_warnings_with_the_fix():
    mats = (Material("m", density=RHO, kn=1e4), Material("heavy", density=RHO * 500, kn=1e4))
    parts = Particles.at(0, [[0, 0, 0.02], [0.05, 0, 0.02]], material=("m", "heavy"))
    with pytest.warns(RuntimeWarning, match=r"particles\[0\]: mass ratio 500 .* fix: leave out"):
        sim = Simulation(_scene(particles=parts, materials=mats), PACKED)
    assert _codes(sim.findings) == ["mass_ratio"]


def test_a_refined_per_node_law_is_flagged_and_only_it():
    """The refined volumetric law is no potential; the refined linear law and the sampled
    volumetric one are, and give no finding."""
    import dataclasses

    from lsdem.engine.scene import EngineOptions

    def scene(law, refinement):
        mats = (Material("m", density=RHO, kn=1e4 if law == "linear" else 1e9, normal_law=law),)
        return dataclasses.replace(_scene(materials=mats), options=EngineOptions(contact_refinement=refinement))

    assert _codes(preflight(scene("linear", 4), PACKED)) == []
    assert _codes(preflight(scene("volumetric", 0), PACKED)) == []
    found = preflight(scene("volumetric", 4), PACKED)
    assert _codes(found) == ["refined_per_node"]
    f = found[0]
    assert f.field == "options.contact_refinement" and f.values["law"] == "volumetric" and "(m, m)" in f.message
    assert "contact_refinement = 0" in f.fix
