"""The normal-law registry (lsdem.engine.laws.normal): a new law is one module-level entry, here
a toy quadratic law F = kn delta^2 defined in this file, checked against its closed forms; an
unknown law is an error, never another law's branch."""

import math

import numba as nb
import numpy as np
import pytest
from _scenarios import MASS, RHO, R, packed

from lsdem import SceneError
from lsdem.engine.laws.normal import NormalLaw, normal_law, normal_laws, register, registered
from lsdem.engine.scene import Material, Particles, Scene, TimeStep
from lsdem.engine.simulation import Simulation
from lsdem.engine.walls import Wall

G = 9.81
KQ = 1e9  # N/m^2


@nb.njit(cache=True, inline="always")
def quadratic_force(delta, k):
    """``f = k delta^2``, stiffness ``2 k delta``, energy ``k delta^3 / 3``."""
    return k * delta * delta, 2.0 * k * delta, k * delta * delta * delta / 3.0


def quadratic_stiffness(s):
    """``2 kn delta_ref`` at the impact's peak overlap (``kn d^3 / 3 = E``) or the static one."""
    delta = min(max((3.0 * s.energy / s.kn) ** (1.0 / 3.0), math.sqrt(s.load / s.kn)), s.cap)
    return 2.0 * s.kn * max(delta, 1e-12 * s.radius)


QUADRATIC = NormalLaw(
    name="quadratic",
    force=quadratic_force,
    per_node=False,
    reference_stiffness=quadratic_stiffness,
    stiffness_units="N/m^2",
)


def _on_a_wall(velocity, gravity, damping_ratio):
    mat = Material("m", density=RHO, kn=KQ, damping_ratio=damping_ratio, normal_law="quadratic")
    scene = Scene(
        Particles.at(0, [[0, 0, 1.0005 * R]], velocity=[[0, 0, -velocity]], material="m"),
        (mat,),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        gravity=gravity,
        time_step=TimeStep(safety=0.02),
    )
    return Simulation(scene, packed(), parallel=False)


def test_a_toy_law_registered_from_outside_runs_with_its_own_force_and_time_step():
    before = list(normal_laws())
    with registered(QUADRATIC):
        # elastic impact: the time step comes from the law's stiffness rule at the peak overlap
        v0 = 0.1
        sim = _on_a_wall(v0, (0, 0, 0), 0.0)
        peak = (3.0 * 0.5 * MASS * v0 * v0 / KQ) ** (1.0 / 3.0)
        assert sim.t_c == pytest.approx(math.pi * math.sqrt(MASS / (2.0 * KQ * peak)), rel=1e-12)
        deepest = 0.0
        for _ in range(400):
            sim.step(5)
            deepest = max(deepest, sim.max_depth())
        assert deepest == pytest.approx(peak, rel=2e-3)  # U(peak) = m v^2 / 2
        assert sim.state.velocity[0, 2] == pytest.approx(v0, rel=1e-3)  # elastic rebound
        assert sim.energy().relative_error < 1e-3
        # at rest under gravity: kn d^2 = m g
        sim = _on_a_wall(0.0, (0, 0, -G), 0.7)
        sim.run(40 * sim.t_c)
        assert sim.max_depth() == pytest.approx(math.sqrt(MASS * G / KQ), rel=1e-3)
        assert sim.contacts()["force"][0, 2] == pytest.approx(MASS * G, rel=1e-3)
    assert list(normal_laws()) == before


def test_unknown_and_duplicate_laws_are_errors():
    with pytest.raises(SceneError, match=r"materials\[0\] \(m\)\.normal_law must be one of .*got 'quadratic'"):
        Scene(Particles.at(0, [[0, 0, R]], material="m"), (Material("m", normal_law="quadratic"),))
    with pytest.raises(SceneError, match="already registered"):
        register(
            NormalLaw(
                name="linear",
                force=quadratic_force,
                per_node=False,
                reference_stiffness=quadratic_stiffness,
                stiffness_units="N/m^2",
            )
        )
    with pytest.raises(SceneError, match="one of"):
        normal_law("quadratic")


def test_shipped_laws_declare_their_units_and_kinds():
    laws = normal_laws()
    assert list(laws)[:3] == ["linear", "hertz", "volumetric"]
    assert [laws[n].per_node for n in ("linear", "hertz", "volumetric")] == [False, False, True]
    assert laws["linear"].stiffness_units == "N/m" and laws["volumetric"].stiffness_units == "N/m^3"
    f, k, u = laws["hertz"].force(4e-6, 2.0)
    assert (f, k, u) == pytest.approx((2.0 * 8e-9, 1.5 * 2.0 * 2e-3, 0.4 * 2.0 * 16e-12 * 2e-3))
    assert np.isfinite(laws["volumetric"].force(1e-3, 1.0)).all()
