"""Time-step estimate of the non-linear laws: the stiffness at the peak overlap of the expected
impact (Hertz: closed form; volumetric: penetrating node area), flat faces, and the warning that
appears for a coarse step and only then."""

import math
import warnings

import pytest
from _scenarios import MASS, RHO, R, packed
from _shapes import box_shape, fibonacci_sphere, packed_of

from lsdem.engine.scene import Material, Particles, Scene, TimeStep
from lsdem.engine.simulation import Simulation
from lsdem.engine.walls import Wall

KH = 2e7
HALF = (0.01, 0.01, 0.004)
BOX = packed_of(box_shape(HALF, spacing=0.001, nodes_per_face_side=12))


def _on_wall(shape, law, kn, v0, dt=None, z=None):
    mat = Material("m", density=RHO, kn=kn, normal_law=law)
    z = R + 1e-4 if z is None else z
    scene = Scene(
        Particles.at(0, [[0, 0, z]], velocity=[[0, 0, -v0]], material="m"),
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        time_step=TimeStep(dt=dt) if dt else TimeStep(),
    )
    return Simulation(scene, shape)


def _hertz_duration(v0):
    """Elastic Hertz duration on a wall: 2.9432 d_max / v0, d_max = (5 m v0^2 / 4 k)^(2/5)."""
    d = (1.25 * MASS * v0**2 / KH) ** 0.4
    return 2 * d / v0 * 1.4715921, d


def test_hertz_estimate_is_the_stiffness_at_the_impact_peak():
    v0 = 0.1
    t_true, d = _hertz_duration(v0)
    sim = _on_wall(packed(), "hertz", KH, v0)
    assert sim.t_c == pytest.approx(math.pi * math.sqrt(MASS / (1.5 * KH * math.sqrt(d))), rel=1e-9)
    assert 0.7 < sim.t_c / t_true < 0.85  # the peak stiffness: 0.78 of the true duration


def test_a_stress_controlled_hertz_cell_without_gravity_takes_the_stiffness_under_its_stress():
    """Grains at rest in a periodic cell whose servo targets sigma, no gravity: no impact and no
    weight, but each contact carries about sigma (2 r)^2; the estimate is the Hertz stiffness
    there (before, the overlap of no load gave a near-zero stiffness and an unbounded step)."""
    import numpy as np

    from lsdem.engine.cell import Cell, Servo

    sigma = 1e5
    cell = Cell(np.diag([0.1] * 3), stress={"xx": sigma, "yy": sigma, "zz": sigma}, servo=Servo())
    mat = Material("m", density=RHO, kn=KH, normal_law="hertz")
    scene = Scene(Particles.at(0, [[0.02, 0.05, 0.05], [0.07, 0.05, 0.05]], material="m"), (mat,), cell=cell)
    shapes = packed()
    sim = Simulation(scene, shapes)
    r = float(shapes.bounding_radius[0])
    delta = (sigma * (2 * r) ** 2 / KH) ** (2 / 3)
    assert delta < TimeStep().reference_overlap * r  # not capped
    assert sim.t_c == pytest.approx(math.pi * math.sqrt(0.5 * MASS / (1.5 * KH * math.sqrt(delta))), rel=1e-9)


def test_hertz_warning_for_fast_impacts_only():
    t_slow, _ = _hertz_duration(0.1)
    dt = t_slow / 20
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # the warnings lsdem emits; not a dependency's deprecations
        warnings.simplefilter("error", RuntimeWarning)
        _on_wall(packed(), "hertz", KH, 0.1, dt=dt)  # t_c/dt = 15.6: no warning
    with pytest.warns(RuntimeWarning, match="coarse"):
        _on_wall(packed(), "hertz", KH, 2.0, dt=dt)  # 20x faster: t_c shorter by 20^(1/5)


def test_volumetric_slow_impact_gets_no_spurious_warning():
    """The volumetric sphere of tests/test_volumetric.py at 0.1 m/s with dt = t/100: no warning.
    On a sphere of uniform fine nodes the estimate is the peak stiffness k 2 pi R d_max (0.65 of
    the true duration); the test sphere's coarse nodes (one node already stiffer than the
    pole cap at d_max) make it shorter, still far from coarse."""
    kv, v0 = 5e12, 0.1
    d_max = (3 * MASS * v0**2 / (2 * kv * math.pi * R)) ** (1 / 3)
    t_true = 2 * d_max / v0 * 1.4021821  # 2 (d/v) int_0^1 (1 - x^3)^-1/2 dx
    fine = packed(du=2e-5, n_rings=80)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # the warnings lsdem emits; not a dependency's deprecations
        warnings.simplefilter("error", RuntimeWarning)
        sim = _on_wall(fine, "volumetric", kv, v0, dt=t_true / 100)
    t_peak = math.pi * math.sqrt(MASS / (kv * 2 * math.pi * R * d_max))
    assert sim.t_c < t_peak
    uniform = _on_wall(packed_of(fibonacci_sphere(R, 20000)), "volumetric", kv, v0)
    assert uniform.t_c == pytest.approx(t_peak, rel=0.1)
    assert uniform.t_c / t_true == pytest.approx(0.65, rel=0.1)


def test_flat_face_gets_the_face_stiffness_and_a_warning():
    """A box on its face: the whole face penetrates at once, K = kn A_face, whatever the impact;
    a step of t_c/5 is then coarse (the former reference-overlap estimate, 2 pi r (0.02 r) kn,
    was 2.7 times too soft here and would have accepted it)."""
    kv = 1e9
    face = 4 * HALF[0] * HALF[1]
    mass = RHO * 8 * HALF[0] * HALF[1] * HALF[2]
    t_face = math.pi * math.sqrt(mass / (kv * face))
    sim = _on_wall(BOX, "volumetric", kv, 0.01, z=HALF[2] + 1e-4)
    assert sim.t_c == pytest.approx(t_face, rel=1e-9)
    with pytest.warns(RuntimeWarning, match="coarse"):
        _on_wall(BOX, "volumetric", kv, 0.01, dt=t_face / 5, z=HALF[2] + 1e-4)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)  # the warnings lsdem emits; not a dependency's deprecations
        warnings.simplefilter("error", RuntimeWarning)
        _on_wall(BOX, "volumetric", kv, 0.01, dt=t_face / 50, z=HALF[2] + 1e-4)
