"""Scenes from TOML and Python: parsing, mixing rules, validation messages."""

import math

import numpy as np
import pytest
from _scenarios import R, packed

from lsdem.engine.laws import damping_ratio_from_restitution, restitution_from_damping_ratio
from lsdem.engine.scene import Material, MaterialPair, Particles, Scene
from lsdem.engine.simulation import Simulation
from lsdem.errors import SceneError

TOML = """
duration = 0.01
gravity = [0.0, 0.0, -9.81]
[time_step]
safety = 0.01
[[materials]]
name = "sand"
density = 2650.0
kn = 1e4
restitution = 0.8
friction = 0.5
[[materials]]
name = "steel"
density = 7800.0
kn = 3e4
restitution = 0.9
friction = 0.3
[[material_pairs]]
materials = ["sand", "steel"]
friction = 0.1
[[walls]]
type = "box"
lower = [-0.05, -0.05, 0.0]
upper = [0.05, 0.05, 0.1]
material = "steel"
[[particles]]
shape = 0
position = [0.0, 0.0, 0.0101]
material = "sand"
[[random_particles]]
count = 5
lower = [-0.05, -0.05, 0.03]
upper = [0.05, 0.05, 0.1]
material = "sand"
seed = 4
"""


def test_toml_scene_round_trip(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(TOML)
    pk = packed()
    scene = Scene.from_toml(path, bounding_radius=pk.bounding_radius)
    assert scene.particles.n == 6
    table = scene.pair_table
    sand, steel = 0, 1
    assert table.column("mu")[sand, steel] == 0.1  # override
    assert table.column("mu")[sand, sand] == 0.5
    assert table.column("kn")[sand, steel] == pytest.approx(2 * 1e4 * 3e4 / 4e4)  # harmonic mean
    assert restitution_from_damping_ratio(table.column("alpha")[sand, steel], "eq1") == pytest.approx(math.sqrt(0.72))
    assert table.used["friction"] and not table.used["rolling"]
    sim = Simulation(scene, pk)
    result = sim.run()
    assert result.steps == round(0.01 / sim.dt)
    assert sim.uses["walls"] and sim.uses["gravity"]
    assert result.energy.relative_error < 1e-2


@pytest.mark.parametrize(
    "text,match",
    [
        ("[[materials]]\nname='a'\nkn=-1.0\n", r"materials\[0\].*kn"),
        ("[[materials]]\nname='a'\nstiffness=1.0\n", "unknown keys.*stiffness"),
        ("bogus = 1\n", "unknown keys.*bogus"),
        ("[[materials]]\nname='a'\ndamping='eq9'\n", "damping must be one of"),
        ("[[particles]]\nshape=0\nposition=[0, 0]\n", r"particles\[0\].position"),
        ("[[walls]]\ntype='cone'\nmaterial='default'\n", r"walls\[0\].type"),
        ("[[random_particles]]\ncount=3\nlower=[0,0,0]\nupper=[1,1,1]\n", "needs the particle library"),
        ("[time_step]\nsafety=2.0\n", "safety"),
    ],
)
def test_toml_errors_name_the_field(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SceneError, match=match) as info:
        Scene.from_toml(path)
    assert str(path) in str(info.value)


def test_mixed_laws_need_an_override():
    parts = Particles.at(0, [[0, 0, 0]], material="a")
    mats = (Material("a", normal_law="linear"), Material("b", normal_law="hertz"))
    with pytest.raises(SceneError, match="material_pairs"):
        Scene(parts, mats)
    Scene(parts, mats, material_pairs=(MaterialPair(("a", "b"), normal_law="linear", damping="eq1"),))


@pytest.mark.parametrize("treatment", ["eq1", "eq3", "eq5"])
def test_restitution_conversion_round_trip(treatment):
    for e in (0.3, 0.6, 0.95):
        alpha = damping_ratio_from_restitution(e, treatment)
        assert restitution_from_damping_ratio(alpha, treatment) == pytest.approx(e, rel=1e-9)


def test_placement_is_non_overlapping_and_seeded():
    from lsdem.engine.scene import place_random

    a = place_random([R, 2 * R], 40, (0, 0, 0), (0.2, 0.2, 0.2), seed=7)
    b = place_random([R, 2 * R], 40, (0, 0, 0), (0.2, 0.2, 0.2), seed=7)
    np.testing.assert_array_equal(a.position, b.position)
    r = np.array([R, 2 * R])[a.shape_id]
    d = np.linalg.norm(a.position[:, None] - a.position[None], axis=-1) + np.eye(40)
    assert np.all(d >= (r[:, None] + r[None]) - 1e-15)
    with pytest.raises(SceneError, match="no free spot"):
        place_random([R], 500, (0, 0, 0), (0.05, 0.05, 0.05), seed=1)


def test_placement_failure_counts_the_grains_of_this_call():
    from lsdem.engine.scene import Particles, place_random

    # a particle of bounding radius 3R at the centre of a 5R box leaves no spot for a grain of
    # radius R: every admissible centre lies within sqrt(3) 1.5 R < 4 R of it
    big = Particles.at(1, [[2.5 * R, 2.5 * R, 2.5 * R]])
    with pytest.raises(SceneError, match=r"grain 1 of 1 \(1 placed before, in existing\)"):
        place_random([R, 3 * R], 1, (0, 0, 0), (5 * R, 5 * R, 5 * R), shapes=[0], existing=big)
    # without existing particles the count starts at the first grain of the call
    with pytest.raises(SceneError, match=r"no free spot for grain (\d+) of 30 after"):
        place_random([R], 30, (0, 0, 0), (4 * R, 4 * R, 4 * R), seed=0, max_attempts=50)
