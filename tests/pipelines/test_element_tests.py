"""The element-test scenes on a small specimen: the consolidation reaches its pressure, the triaxial
and simple-shear phases reach their strains with the servo holding the controlled stresses, and
the recorded measures agree with hand computations from the recorded stress and cell."""

import json
import sys
from pathlib import Path

import numpy as np
import pytest

import lsdem
from pipelines.errors import PipelineError
from pipelines.simulate import simulate_file

sys.path.append(str(Path(__file__).resolve().parents[1] / "lsdem"))
from _shapes import ellipsoid_shape  # noqa: E402

PRESSURE = 5e3


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    path = tmp_path_factory.mktemp("lib") / "grains.h5"
    shapes = [
        ellipsoid_shape((0.012, 0.01, 0.009), n_nodes=200, seed=1),
        ellipsoid_shape((0.011, 0.01, 0.0095), n_nodes=200, seed=2),
    ]
    lsdem.ParticleLibrary(shapes).save(path)
    return path


def _toml(data: dict) -> str:
    """A scene file of top-level keys and flat tables."""
    value = json.dumps
    lines = [f"{k} = {value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for name, table in data.items():
        if isinstance(table, dict):
            lines += [f"[{name}]"] + [f"{k} = {value(v)}" for k, v in table.items()]
    return "\n".join(lines) + "\n"


def _run(
    tmp_path_factory,
    library,
    kind,
    section,
    count=40,
    spheres=False,
    rolling_friction=0.0,
    boundary="periodic",
    consolidation=None,
):
    consolidation = consolidation or {}
    data = {
        "kind": kind,
        "gravity": [0.0, 0.0, 0.0],
        "material": {
            "density": 2650.0,
            "kn": "auto",
            "restitution": 0.3,
            "friction": 0.4,
            "rolling_friction": rolling_friction,
        },
        "time_step": {"safety": 0.1},
        "specimen": {
            "count": count,
            "initial_fraction": 0.12,
            "seed": 1,
            "stiffness_number": 300.0,
            "spheres": spheres,
            "boundary": boundary,
        },
        "consolidation": {
            "pressure": PRESSURE,
            "consolidation_inertial_number": 0.05,
            "frames": 20,
            "tolerance": 0.05,
            **consolidation,
        },
        kind: section,
    }
    out = tmp_path_factory.mktemp(kind)
    scene = out / "scene.toml"
    scene.write_text(_toml(data))
    simulate_file(scene, out, library=library)  # as `lsdem simulate SCENE -o OUT --library LIB`
    sim = json.loads((out / "simulation.json").read_text())
    sim["folder"] = str(out)
    return sim, json.loads((out / "series.json").read_text())


@pytest.fixture(scope="module")
def triaxial(tmp_path_factory, library):
    return _run(tmp_path_factory, library, "triaxial", {"axial_strain": 0.08, "inertial_number": 2e-3, "frames": 16})


@pytest.fixture(scope="module")
def simple_shear(tmp_path_factory, library):
    return _run(
        tmp_path_factory, library, "simple_shear", {"shear_strain": 0.15, "inertial_number": 2e-3, "frames": 15}
    )


def test_consolidation_reaches_the_pressure_and_densifies(triaxial):
    sim, series = triaxial
    assert [p["name"] for p in sim["phases"]] == ["consolidate", "triaxial"]
    assert sim["phases"][0]["stopped_by"] == "rule"
    con = series["consolidate"]
    stress = np.array([con[f"stress_{c}"][-1] for c in ("xx", "yy", "zz")])
    assert np.abs(stress - PRESSURE).max() / PRESSURE < 2 * 0.05  # the rule: within twice the tolerance
    assert con["packing_fraction"][-1] > 2 * con["packing_fraction"][0]
    assert con["coordination"][-1] > 3
    assert sim["chosen"]["kn"]["value"] == pytest.approx(300.0 * PRESSURE * sim["chosen"]["d50"])


def test_triaxial_reaches_its_strain_with_the_lateral_stress_held(triaxial):
    sim, series = triaxial
    tx = series["triaxial"]
    axial = np.asarray(tx["axial"])
    assert axial[0] == 0.0
    assert axial[-1] == pytest.approx(0.08, rel=0.02)
    half = len(axial) // 2
    lateral = np.array([tx["stress_xx"][half:], tx["stress_yy"][half:]])
    assert np.abs(lateral.mean(axis=1) - PRESSURE).max() / PRESSURE < 0.1
    assert np.mean(tx["stress_zz"][half:]) > 1.5 * PRESSURE  # the axial stress carries the deviator
    assert np.mean(tx["ratio"][half:]) > 0.4
    # measured inertial number close to the requested one (p grows with q)
    assert 0.5e-3 < np.median(tx["inertial_number"][1:]) < 2.5e-3
    summary = sim["chosen"]["triaxial_summary"]
    assert 0 < summary["critical_friction_angle"] <= summary["peak_friction_angle"] < 60


def test_a_study_finds_the_element_test_measures_by_name(triaxial):
    from pipelines.study import extract

    sim, series = triaxial
    peak = extract("peak_friction_angle", sim, series)
    assert peak == sim["chosen"]["triaxial_summary"]["peak_friction_angle"]
    eta = np.nanmax(series["triaxial"]["ratio"])  # the raw q/p: the smoothed peak lies below it
    assert 0 < peak <= np.degrees(np.arcsin(3 * eta / (6 + eta))) + 1e-9
    assert extract("packing_fraction", sim, series) == series["triaxial"]["packing_fraction"][-1]


def test_recorded_measures_agree_with_hand_computations(triaxial):
    _, series = triaxial
    tx = series["triaxial"]
    s = {c: np.asarray(tx[f"stress_{c}"]) for c in ("xx", "yy", "zz", "yz", "xz", "xy")}
    p = (s["xx"] + s["yy"] + s["zz"]) / 3
    np.testing.assert_allclose(tx["p"], p, rtol=1e-12)
    dev2 = sum((s[c] - p) ** 2 for c in ("xx", "yy", "zz")) + 2 * sum(s[c] ** 2 for c in ("yz", "xz", "xy"))
    np.testing.assert_allclose(tx["q"], np.sqrt(1.5 * dev2), rtol=1e-12)
    np.testing.assert_allclose(tx["ratio"], np.asarray(tx["q"]) / p, rtol=1e-12)
    # the solid fraction times the cell volume is the solid volume, constant
    fraction = np.asarray(tx["packing_fraction"])
    volume_change = np.exp(-np.asarray(tx["volumetric"]))  # det F
    np.testing.assert_allclose(fraction * volume_change, fraction[0], rtol=1e-9)


def test_simple_shear_reaches_gamma_with_the_normal_stress_held(simple_shear):
    sim, series = simple_shear
    sh = series["simple_shear"]
    gamma = np.asarray(sh["shear"])
    assert 0.15 <= gamma[-1] < 0.15 * (1 + 1.5 / 15)  # stops at the frame that reaches it
    assert sim["phases"][1]["stopped_by"] == "rule"
    half = len(gamma) // 2
    assert abs(np.mean(sh["stress_zz"][half:]) - PRESSURE) / PRESSURE < 0.1
    ratio = np.asarray(sh["ratio"][half:])  # tau / sigma_n, resisting the shear
    assert 0.1 < ratio.mean() < 1.0
    np.testing.assert_allclose(sh["ratio"], -np.asarray(sh["stress_xz"]) / np.asarray(sh["stress_zz"]), rtol=1e-12)
    assert "simple_shear_summary" in sim["chosen"] or gamma[-1] < 0.1


def test_the_report_plots_the_response_and_tabulates_the_summary(triaxial):
    from pipelines.report import write_report

    sim, _ = triaxial
    page = write_report(sim["folder"]).read_text()
    assert "Triaxial compression: q/p and dilation against strain" in page
    summary = sim["chosen"]["triaxial_summary"]
    assert f"{summary['peak_friction_angle']:.1f} deg" in page
    # provenance: versions, the command, the seeds, links relative to the report, the references
    assert "<h2>Provenance</h2>" in page and f"by lsdem {lsdem.__version__}" in page
    assert "specimen.seed = 1" in page and "<code>" in page
    assert "<a href='series.json'>series.json</a>" in page
    assert "<a href='paraview/triaxial.pvd'>paraview/triaxial.pvd</a>" in page
    assert "Horizons in dry granular modeling" in page


def test_the_report_notes_an_input_that_has_moved(triaxial, tmp_path):
    import shutil

    from pipelines.report import write_report

    sim, _ = triaxial
    run = tmp_path / "run"
    shutil.copytree(sim["folder"], run)
    manifest = json.loads((run / "manifest.json").read_text())
    manifest["options"]["library"] = str(tmp_path / "moved" / "grains.h5")
    (run / "manifest.json").write_text(json.dumps(manifest))
    page = write_report(run).read_text()
    assert "grains.h5 <span class='note'>(not found there now: moved or deleted since the run)</span>" in page
    assert "critical state reached" in page


def test_a_test_that_would_make_the_cell_too_narrow_is_refused_before_it_starts(tmp_path_factory, library):
    from pipelines.errors import PipelineError

    with pytest.raises(PipelineError, match=r"give specimen.count = \d+ or more"):
        _run(tmp_path_factory, library, "triaxial", {"axial_strain": 0.6, "inertial_number": 2e-3, "frames": 4})


def test_a_specimen_too_small_for_a_periodic_cell_is_refused_with_the_count_needed(tmp_path_factory, library):
    from pipelines.errors import PipelineError

    data_section = {"axial_strain": 0.05, "inertial_number": 2e-3, "frames": 4}
    with pytest.raises(PipelineError, match=r"consolidated cell about .* give specimen.count = (\d+) or more"):
        _run(tmp_path_factory, library, "triaxial", data_section, count=12)


def test_the_same_test_on_spheres_of_the_grains_sizes_with_rolling_resistance(tmp_path_factory, library):
    sim, series = _run(
        tmp_path_factory,
        library,
        "triaxial",
        {"axial_strain": 0.06, "inertial_number": 2e-3, "frames": 12},
        spheres=True,
        rolling_friction=0.1,
    )
    # dense preparation: no rolling resistance while consolidating, the material's in the test
    assert sim["chosen"]["consolidation"]["rolling_friction"] == 0.0
    assert max(series["consolidate"]["dissipated_rolling"]) == 0.0
    assert series["triaxial"]["dissipated_rolling"][-1] > 0.0
    folder = Path(sim["folder"])
    spheres = lsdem.ParticleLibrary.load(folder / "specimen_library.h5").packed
    grains = lsdem.ParticleLibrary.load(library).packed
    np.testing.assert_allclose(spheres.volume, grains.volume, rtol=1e-12)  # the same sizes
    np.testing.assert_allclose(spheres.sphere_radius, (3 * grains.volume / (4 * np.pi)) ** (1 / 3), rtol=1e-12)
    assert series["triaxial"]["axial"][-1] == pytest.approx(0.06, rel=0.02)


def test_a_triaxial_test_in_a_box_of_walls(tmp_path_factory, library):
    """specimen.boundary = "walls": consolidated and sheared by the loaded box's servo; the
    boundary stress (face forces over areas) equals the Love-Weber stress where the specimen is
    in equilibrium, at the end of the consolidation."""
    sim, series = _run(
        tmp_path_factory,
        library,
        "triaxial",
        {"axial_strain": 0.08, "inertial_number": 2e-3, "frames": 16},
        boundary="walls",
    )
    assert sim["chosen"]["consolidation"]["boundary"] == "walls"
    assert sim["phases"][0]["stopped_by"] == "rule"
    con = series["consolidate"]
    for c in ("xx", "yy", "zz"):
        assert con[f"boundary_{c}"][-1] == pytest.approx(PRESSURE, rel=0.1)
        assert con[f"stress_{c}"][-1] == pytest.approx(con[f"boundary_{c}"][-1], rel=0.03)
    tx = series["triaxial"]
    assert tx["axial"][-1] == pytest.approx(0.08, rel=0.02)
    half = len(tx["axial"]) // 2
    lateral = np.array([tx["boundary_xx"][half:], tx["boundary_yy"][half:]])
    assert np.abs(lateral.mean(axis=1) - PRESSURE).max() / PRESSURE < 0.1
    assert np.mean(tx["boundary_zz"][half:]) > 1.5 * PRESSURE
    fraction = np.asarray(tx["packing_fraction"])  # solid over box volume, the box from its widths
    np.testing.assert_allclose(fraction * np.exp(-np.asarray(tx["volumetric"])), fraction[0], rtol=1e-9)


def test_simple_shear_in_a_box_of_walls_is_refused(tmp_path_factory, library):
    with pytest.raises(PipelineError, match="simple_shear needs the periodic cell"):
        _run(tmp_path_factory, library, "simple_shear", {"shear_strain": 0.1, "frames": 5}, boundary="walls")


def test_a_frame_without_contacts_has_an_infinite_inertial_number_not_an_error():
    """A frame where the specimen has lost every contact (p = 0, at rest in a periodic cell) is
    an unconfined flow: its inertial number is inf (before, the measures raised and the run
    stopped)."""
    from lsdem.engine.cell import Cell
    from pipelines import element_phases as E

    library = lsdem.pack([lsdem.Shape.from_level_set(lsdem.LevelSet.sphere(1e-3, 2e-4), 100, seed=1)])
    scene = lsdem.Scene(
        lsdem.Particles.at(0, [[2e-3, 5e-3, 5e-3], [7e-3, 5e-3, 5e-3]], material="m"),
        (lsdem.Material("m", density=2650.0, kn=1e4),),
        cell=Cell(np.diag([1e-2] * 3)),
    )
    sim = lsdem.Simulation(scene, library, parallel=False)
    h0 = sim.cell.h.copy()
    row = E.element_measures(sim, h0, "triaxial", rate=10.0, d50=2e-3, density=2650.0, friction=0.5)
    assert row["p"] == 0.0 and row["coordination"] == 0.0
    assert row["inertial_number"] == np.inf
    assert (
        E.element_measures(sim, h0, "triaxial", rate=0.0, d50=2e-3, density=2650.0, friction=0.5)["inertial_number"]
        == 0.0
    )
