"""The material-pair table (lsdem.engine.pair_table): every column mixed by its rule, overrides
by name, and errors that name the pair."""

import math

import numpy as np
import pytest
from _scenarios import R

from lsdem import SceneError
from lsdem.engine.laws import damping_ratio_from_restitution
from lsdem.engine.laws.normal import law_code
from lsdem.engine.pair_table import COLUMNS, INDEX, N_PARAMS, PairTable
from lsdem.engine.scene import Material, MaterialPair, Particles, Scene


def _scene(*materials, pairs=()):
    names = [m.name for m in materials]
    return Scene(
        Particles.at(0, [[0, 0, k * 3 * R] for k in range(len(names))], material=names),
        tuple(materials),
        material_pairs=tuple(pairs),
    )


def test_columns_mix_by_their_rules():
    a = Material(
        "a",
        kn=1e4,
        kt_ratio=0.4,
        restitution=0.5,
        friction=0.6,
        rolling_friction=0.1,
        tangential_viscosity=2.0,
        tangential_damping_ratio=0.2,
    )
    b = Material(
        "b",
        kn=3e4,
        kt_ratio=0.8,
        restitution=0.8,
        friction=0.3,
        rolling_friction=0.05,
        tangential_viscosity=4.0,
        tangential_damping_ratio=0.4,
    )
    t = PairTable.from_scene(_scene(a, b))
    assert t.values.shape == (2, 2, N_PARAMS) and len(COLUMNS) == N_PARAMS
    assert t.column("kn")[0, 1] == pytest.approx(2 * 1e4 * 3e4 / 4e4)  # in series
    assert t.column("kt_ratio")[0, 1] == pytest.approx(0.6)
    assert t.column("mu")[0, 1] == 0.3 and t.column("mu_roll")[0, 1] == 0.05
    assert t.column("eta_t")[0, 1] == pytest.approx(3.0) and t.column("alpha_t")[0, 1] == pytest.approx(0.3)
    assert t.column("alpha")[0, 1] == pytest.approx(damping_ratio_from_restitution(math.sqrt(0.4), "eq1"))
    assert t.column("alpha")[1, 1] == pytest.approx(damping_ratio_from_restitution(0.8, "eq1"))
    np.testing.assert_array_equal(t.values, t.values.transpose(1, 0, 2))  # symmetric
    assert t.column("law")[0, 1] == law_code("linear") and t.column("per_node")[0, 1] == 0.0
    assert t.used == {
        "normal": {"linear"},
        "damping": {"eq1"},
        "tangential": {"elastic"},
        "friction": True,
        "rolling": True,
    }
    assert INDEX["kn"] == 0 and t.law(0, 1).name == "linear"


def test_an_override_sets_only_its_fields():
    a, b = Material("a", kn=1e4, friction=0.6), Material("b", kn=1e4, friction=0.2)
    t = PairTable.from_scene(_scene(a, b, pairs=[MaterialPair(("b", "a"), friction=0.9, kn=5e3)]))
    assert t.column("mu")[0, 1] == t.column("mu")[1, 0] == 0.9
    assert t.column("kn")[0, 1] == 5e3 and t.column("kn")[0, 0] == 1e4
    assert t.column("mu")[0, 0] == 0.6 and t.column("mu")[1, 1] == 0.2


def test_per_node_law_and_mixed_laws():
    v, w = Material("v", kn=1e10, normal_law="volumetric"), Material("w", kn=1e4)
    with pytest.raises(SceneError, match=r"material pair \(v, w\): the materials use different normal laws"):
        _scene(v, w)
    t = PairTable.from_scene(_scene(v, w, pairs=[MaterialPair(("v", "w"), normal_law="volumetric", damping="eq1")]))
    assert t.laws[0][1] == "volumetric" and t.column("per_node")[0, 1] == 1.0
    assert t.used["normal"] == {"volumetric", "linear"}
    with pytest.raises(SceneError, match=r"material pair \(v, w\)\.normal_law must be one of .*'cubic'"):
        _scene(v, w, pairs=[MaterialPair(("v", "w"), normal_law="cubic", damping="eq1")])
    with pytest.raises(SceneError, match="no column 'stiffness'"):
        t.column("stiffness")
