"""The shipped accuracy model: table values at table nodes, log-log interpolation between them,
clamping outside, the study's sphere mass error against the analytic volume, and the expected
error every simulation reports."""

import dataclasses
import json
import math

import numpy as np
import pytest

from lsdem import LevelSet, Shape, pack
from lsdem.engine.accuracy import (
    GEOMETRY,
    QUANTITIES,
    expected_errors,
    library_resolution,
    load_model,
    simulation_expected_error,
)
from lsdem.engine.scene import Material, Particles, Scene, TimeStep
from lsdem.engine.simulation import Simulation
from lsdem.engine.walls import Wall
from lsdem.errors import LsdemError
from lsdem.shapes.mass import level_set_mass_properties

MODEL = load_model()


@pytest.mark.parametrize("refinement", [0, 4])
@pytest.mark.parametrize("kind", sorted(MODEL["kinds"]))
def test_table_values_at_table_nodes(kind, refinement):
    k = (MODEL["refined"] if refinement else MODEL)["kinds"][kind]
    for i, c in enumerate(k["cells"]):
        for j, n in enumerate(k["nodes"]):
            for s_idx, s in enumerate(k["steps_per_tc"]):
                e = expected_errors(c, n, s, kind=kind, refinement=refinement)
                assert e.clamped == () and e.refinement == refinement
                for q in GEOMETRY:
                    assert e.errors[q] == pytest.approx(max(k[q][i][j], 1e-6), rel=1e-9)
                assert e.errors["restitution"] == pytest.approx(max(k["restitution"][i][j][s_idx], 1e-6), rel=1e-9)


def test_log_log_interpolation_between_nodes_and_clamping():
    """At the geometric mean of two neighbouring node counts the error is the geometric mean of
    theirs; beyond the table each coordinate is clamped to the edge and reported."""
    k = MODEL["kinds"]["sphere"]
    c, s = k["cells"][1], k["steps_per_tc"][0]
    n0, n1 = k["nodes"][0], k["nodes"][1]
    e = expected_errors(c, math.sqrt(n0 * n1), s, kind="sphere")
    for q in GEOMETRY:
        a, b = max(k[q][1][0], 1e-6), max(k[q][1][1], 1e-6)
        assert e.errors[q] == pytest.approx(math.sqrt(a * b), rel=1e-9)
    # a quarter of the way in log(cells) between the first two cell counts, first node count
    c0, c1 = k["cells"][0], k["cells"][1]
    cq = c0 * (c1 / c0) ** 0.25
    e = expected_errors(cq, n0, s, kind="sphere")
    a, b = max(k["volume"][0][0], 1e-6), max(k["volume"][1][0], 1e-6)
    assert e.errors["volume"] == pytest.approx(a**0.75 * b**0.25, rel=1e-9)
    low = expected_errors(0.5 * c0, 0.5 * n0, 0.5 * s, kind="sphere")
    edge = expected_errors(c0, n0, s, kind="sphere")
    assert low.clamped == ("cells", "n_nodes", "steps_per_tc")
    assert low.errors == edge.errors
    assert "clamped" in low.summary()


def test_sphere_volume_error_is_the_analytic_one():
    """The study's sphere volume error at each D/h is that of the level-set sphere of diameter
    1 mm (grid padding 3) against 4/3 pi R^3."""
    k = MODEL["kinds"]["sphere"]
    r = 0.5e-3
    exact = 4.0 / 3.0 * math.pi * r**3
    for i, c in enumerate(k["cells"]):
        v = level_set_mass_properties(LevelSet.sphere(r, 2 * r / c, padding=3)).volume
        assert k["volume"][i][0] == pytest.approx(abs(v / exact - 1), rel=1e-6, abs=1e-12)
    # and the claims of docs/shapes.md: below 1e-3 from D/h = 20 on, falling with refinement
    assert k["volume"][-1][0] < k["volume"][0][0]
    assert expected_errors(20, 300, 50, kind="sphere").errors["volume"] < 1e-3


def test_errors_fall_with_nodes_for_the_force():
    for kind in MODEL["kinds"]:
        k = MODEL["kinds"][kind]
        f = np.asarray(k["force_pair"])
        assert f[0, -1] < f[0, 0], kind  # more nodes, smaller pair-force error (coarsest grid)


def test_the_refined_study_has_no_grid_floor_on_the_force():
    # docs/resolution.md: sphere and ellipsoid pair and plane forces at D/20 within 3 %, at D/10
    # within 10 %, for every node count, where the sampled contact's stay above them at 300 nodes
    assert MODEL["refined"]["refinement"] == 4
    for kind in ("sphere", "ellipsoid"):
        for cells, bound in ((10.0, 0.10), (20.0, 0.03)):
            for q in ("force_plane", "force_pair"):
                for n in (300, 1000, 3000):
                    e = expected_errors(cells, n, 25, kind=kind, refinement=4).errors[q]
                    assert e <= bound, (kind, cells, q, n)
            assert expected_errors(cells, 300, 25, kind=kind).errors["force_pair"] > bound


def test_simulation_reports_its_resolution_and_expected_error(capsys):
    r, h, n = 0.01, 0.001, 300
    shape = Shape.from_level_set(LevelSet.sphere(r, h), n)
    packed = pack([shape])
    cells, nodes = library_resolution(packed)
    assert cells == pytest.approx((6 * shape.volume / math.pi) ** (1 / 3) / h, rel=1e-12)
    assert nodes == n
    scene = Scene(
        Particles.at(0, [[0, 0, 0.011]], material="m"),
        (Material("m", kn=1e4),),
        walls=(Wall("plane", "m", point=(0, 0, 0), normal=(0, 0, 1)),),
        time_step=TimeStep(safety=0.04),
    )
    sim = Simulation(scene, packed, quiet=False)
    err = capsys.readouterr().err
    expected = expected_errors(cells, n, sim.t_c / sim.dt)
    assert sim.expected_error == expected == simulation_expected_error(sim)
    assert sim.expected_error.steps_per_tc == pytest.approx(25.0, rel=1e-12)
    assert "resolution D/h = 20" in err and "300 nodes" in err and "t_c/25" in err
    assert set(sim.expected_error.errors) == set(QUANTITIES)
    Simulation(scene, packed, quiet=True)
    assert capsys.readouterr().err == ""
    # with the refined contact, the refined study's errors
    options = dataclasses.replace(scene.options, contact_refinement=4)
    refined = Simulation(dataclasses.replace(scene, options=options), packed, quiet=False)
    assert refined.expected_error == expected_errors(cells, n, sim.t_c / sim.dt, refinement=4)
    assert refined.expected_error.errors["force_pair"] < sim.expected_error.errors["force_pair"]
    assert "refined contact" in capsys.readouterr().err


def test_bad_model_and_arguments_name_the_fault(tmp_path):
    bad = tmp_path / "model.json"
    bad.write_text("{not json")
    with pytest.raises(LsdemError, match="model.json.*not valid JSON"):
        expected_errors(20, 300, 25, model=bad)
    bad.write_text(json.dumps({"version": 1}))
    with pytest.raises(LsdemError, match="no 'kinds'"):
        expected_errors(20, 300, 25, model=bad)
    with pytest.raises(LsdemError, match="n_nodes must be a positive number; got -3"):
        expected_errors(20, -3, 25)
    with pytest.raises(LsdemError, match="kind 'cube'"):
        expected_errors(20, 300, 25, kind="cube")
    bad.write_text(json.dumps({k: v for k, v in MODEL.items() if k != "refined"}))
    with pytest.raises(LsdemError, match="no 'refined' table, for a contact_refinement above 0"):
        expected_errors(20, 300, 25, model=bad, refinement=4)
