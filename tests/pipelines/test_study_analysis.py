"""The analysis of a study (pipelines.study_analysis) on rows of known outputs, without simulations:
nested designs and their p-boxes against a plain-numpy envelope, Sobol indices of an LHS study
against closed forms, numerical bands, validation against data, the results table and report."""

import json

import h5py
import numpy as np
import pytest
from conftest import SAMPLES
from scipy.stats import wasserstein_distance

from pipelines.errors import PipelineError
from pipelines.study import Input, Study, design_values, extract, numerical_band, unit_design
from pipelines.study_analysis import analyse, read_data, write_results

SCENE = SAMPLES / "deposit.toml"


def _nested(points=3, samples=5, **kw):
    inputs = [
        Input("material.restitution", "epistemic", "uniform", {"low": 0.2, "high": 0.5}),
        Input("material.friction", "aleatory", "uniform", {"low": 0.3, "high": 0.7}),
        Input("deposit.seed", "aleatory", "integers", {"low": 0, "high": 9}),
    ]
    return Study(SCENE, inputs, {"y": "y"}, design="nested", size=samples, epistemic_points=points, **kw)


def _rows(study, model, bands=None):
    rows = []
    for i, v in enumerate(design_values(study)):
        y = model(v)
        band = None if bands is None else bands(v)
        rows.append({"run": f"run-{i:04d}", "values": v, "status": "ok", "outputs": {"y": y}, "bands": {"y": band}})
    return rows


def _model(v):
    return 0.6 + 0.2 * v["material.restitution"] - 0.1 * v["material.friction"] + 0.001 * v["deposit.seed"]


def test_a_nested_design_keeps_the_epistemic_inputs_outside_with_common_aleatory_samples():
    study = _nested(points=4, samples=6)
    unit = unit_design(study)
    assert unit.shape == (24, 3)
    outer = unit[:, 0].reshape(4, 6)
    assert np.all(outer == outer[:, :1])  # one epistemic value per block of runs
    assert sorted(np.floor(outer[:, 0] * 4).astype(int)) == [0, 1, 2, 3]  # a Latin hypercube of the points
    inner = unit[:, 1:].reshape(4, 6, 2)
    assert np.all(inner == inner[:1])  # the same aleatory samples at every epistemic point
    for j in range(2):
        assert sorted(np.floor(inner[0, :, j] * 6).astype(int)) == list(range(6))


def test_the_pbox_of_a_nested_study_is_the_envelope_of_the_point_cdfs_widened_by_the_bands():
    study = _nested()
    rows = _rows(study, _model, bands=lambda v: 0.01 * (1 + v["deposit.seed"] % 2))
    result = analyse(study, rows)
    entry = result["outputs"]["y"]
    # plain numpy: every run is the interval y (1 +- band); the upper CDF is the largest ECDF of
    # the lowered values over the points, the lower CDF the smallest ECDF of the raised ones
    y = np.array([r["outputs"]["y"] for r in rows]).reshape(3, 5)
    b = np.array([r["bands"]["y"] for r in rows]).reshape(3, 5)
    low, high = y * (1 - b), y * (1 + b)
    grid = np.array(entry["pbox"]["x"])
    np.testing.assert_allclose(grid, np.unique(np.concatenate([low.ravel(), high.ravel()])))
    cdf = lambda s, t: (s[:, None] <= t[None, :]).mean(axis=0)  # noqa: E731
    np.testing.assert_allclose(entry["pbox"]["upper"], np.max([cdf(s, grid) for s in low], axis=0))
    np.testing.assert_allclose(entry["pbox"]["lower"], np.min([cdf(s, grid) for s in high], axis=0))
    means = y.mean(axis=1)
    assert entry["mean_interval"] == pytest.approx([means.min(), means.max()])
    assert [p["epistemic"]["material.restitution"] for p in entry["points"]] == [
        rows[5 * k]["values"]["material.restitution"] for k in range(3)
    ]
    lo, hi = entry["pbox"]["quantiles"]["50%"]
    assert lo <= np.median(y) <= hi
    assert result["bands"]["y"] == {
        "rule": "max",
        "median": pytest.approx(np.median(b)),
        "max": 0.02,
        "unknown_runs": 0,
    }


def test_an_lhs_study_gives_sobol_indices_of_its_emulator_with_their_validation_error():
    inputs = [
        Input(f, "aleatory", "uniform", {"low": 0.0, "high": 1.0})
        for f in ("material.friction", "material.restitution")
    ]
    study = Study(SCENE, inputs, {"y": "y"}, design="lhs", size=20)

    def model(v):  # f = a + 2b: S1 = ST = (1/5, 4/5)
        return v["material.friction"] + 2.0 * v["material.restitution"]

    rows = [
        {"run": f"r{i}", "values": v, "status": "ok", "outputs": {"y": model(v)}, "bands": {"y": 0.0}}
        for i, v in enumerate(design_values(study))
    ]
    sobol = analyse(study, rows)["outputs"]["y"]["sobol"]
    assert sobol["S1"] == pytest.approx({"material.friction": 0.2, "material.restitution": 0.8}, abs=1e-9)
    assert sobol["ST"] == pytest.approx({"material.friction": 0.2, "material.restitution": 0.8}, abs=1e-9)
    assert sobol["emulator"]["q2"] == pytest.approx(1.0) and sobol["emulator"]["runs"] == 20
    few = Study(SCENE, inputs, {"y": "y"}, design="lhs", size=4)
    rows = [
        {"run": f"r{i}", "values": v, "status": "ok", "outputs": {"y": model(v)}, "bands": {"y": 0.0}}
        for i, v in enumerate(design_values(few))
    ]
    assert "at least 5 runs" in analyse(few, rows)["outputs"]["y"]["sobol"]["error"]


def test_validation_gives_the_area_metric_of_the_cdf_and_of_the_pbox(tmp_path):
    data = tmp_path / "measured.csv"
    data.write_text("# packing fractions of five pours\nsample,y\n1,0.62\n2,0.66\n3,0.64\n4,0.61\n5,0.70\n")
    study = _nested(validation={"y": data})
    rows = _rows(study, _model)
    v = analyse(study, rows)["validation"]["y"]
    model = [r["outputs"]["y"] for r in rows]
    measured = [0.62, 0.66, 0.64, 0.61, 0.70]
    assert v["area_metric"] == pytest.approx(wasserstein_distance(model, measured), rel=1e-12)
    assert 0 <= v["area_metric_pbox"] <= v["area_metric"]  # the box contains the pooled CDF
    assert v["measured"] == 5


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("sample,z\n1,0.6\n", "no column 'y' (columns: sample, z)"),
        ("0.6\nabc\n", ":2: not a number"),
        ("0.6\nnan\n", ":2: nan is not a finite value"),
        ("# nothing\n", "no values of 'y'"),
    ],
)
def test_measured_data_that_cannot_be_read_is_named_with_its_line(tmp_path, text, message):
    data = tmp_path / "measured.csv"
    data.write_text(text)
    with pytest.raises(PipelineError) as err:
        read_data(data, "y")
    assert str(data) in str(err.value) and message in str(err.value)


def test_validation_of_a_morris_design_is_refused(tmp_path):
    data = tmp_path / "m.txt"
    data.write_text("0.6\n")
    with pytest.raises(PipelineError, match="validation needs a sample of the outputs"):
        Study(SCENE, [Input("material.friction", params={"low": 0.3, "high": 0.7})], {"y": "y"}, validation={"y": data})


def test_numerical_bands_come_from_the_expected_error_of_the_run():
    simulation = {"expected_error": {"errors": {"volume": 0.004, "force_pair": 0.12, "restitution": 0.03}}}
    assert numerical_band(simulation, "volume") == 0.004
    assert numerical_band(simulation, "max") == 0.12
    assert numerical_band(simulation, "none") == 0.0
    assert numerical_band({}, "volume") is None
    with pytest.raises(PipelineError, match=r"outputs.y.band must be one of \['volume'"):
        Study(SCENE, [Input("material.friction", params={"low": 0.3, "high": 0.7})], {"y": "y"}, bands={"y": "vol"})


def test_element_test_measures_are_found_by_name():
    simulation = {
        "energy_relative_error": 0.02,
        "chosen": {"triaxial_summary": {"peak_friction_angle": 31.5, "critical_friction_angle": 27.0}},
        "phases": [{"name": "consolidate"}, {"name": "triaxial"}],
    }
    series = {"consolidate": {"packing_fraction": [0.5, 0.6]}, "triaxial": {"packing_fraction": [0.6, 0.58]}}
    assert extract("peak_friction_angle", simulation, series) == 31.5
    assert extract("packing_fraction", simulation, series) == 0.58  # the last phase's last value
    assert extract("energy_relative_error", simulation, series) == 0.02
    assert extract("series.consolidate.packing_fraction", simulation, series) == 0.6
    with pytest.raises(PipelineError, match="critical_friction_angle, peak_friction_angle"):
        extract("dilatancy", simulation, series)


def test_the_results_table_holds_every_row_and_says_its_units(tmp_path):
    study = _nested(points=2, samples=3)
    rows = _rows(study, _model, bands=lambda v: 0.01)
    rows[4].update(status="failed", outputs={}, bands={}, error="SceneError: no")
    write_results(tmp_path, study, rows)
    with h5py.File(tmp_path / "results.h5") as f:
        assert f.attrs["format"] == "lsdem-study-results" and f.attrs["format_version"] == 1
        assert json.loads(f.attrs["units"])["wall_s"] == "s"
        assert [s.decode() for s in f["status"][:]] == [r["status"] for r in rows]
        assert f["error"][4].decode() == "SceneError: no"
        y = f["outputs/y"][:]
        np.testing.assert_array_equal(np.isnan(y), [False] * 4 + [True, False])
        np.testing.assert_allclose(y[:4], [r["outputs"]["y"] for r in rows[:4]])
        np.testing.assert_allclose(f["inputs/material.friction"][:], [r["values"]["material.friction"] for r in rows])
    assert json.loads((tmp_path / "results.json").read_text()) == rows


def test_the_report_names_the_study_and_shows_every_analysis(tmp_path):
    data = tmp_path / "measured.txt"
    data.write_text("0.65\n0.67\n")
    study = _nested(validation={"y": data})
    rows = _rows(study, _model, bands=lambda v: 0.01)
    rows[2].update(status="failed", outputs={}, bands={}, error="RuntimeError: unstable")
    analyse(study, rows, tmp_path)
    report = (tmp_path / "report.md").read_text()
    assert "nested design of 3 inputs" in report and "Runs: 15 (1 failed)" in report
    assert "Numerical band (max of the expected errors): median 1 %" in report
    assert "Against 2 measured values" in report and "`run-0002`: RuntimeError: unstable" in report
    assert "![pbox](pbox.png)" in report
    assert (tmp_path / "pbox.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads((tmp_path / "analysis.json").read_text())["failed"] == 1


def test_the_library_of_a_study_replaces_the_scenes_and_a_library_input_replaces_both(tmp_path):
    import tomllib

    from pipelines.study import load_study, run_scene

    for name in ("mine.h5", "other.h5"):
        (tmp_path / name).write_bytes(b"")  # only its path is read here
    path = tmp_path / "study.toml"
    path.write_text(
        f'scene = {json.dumps(str(SCENE))}\nlibrary = "mine.h5"\n[design]\nkind = "lhs"\nsamples = 2\n'
        '[inputs."material.friction"]\nlow = 0.3\nhigh = 0.7\n[outputs]\ny = "packing_fraction"\n'
    )
    study = load_study(path)
    assert tomllib.loads(run_scene(study, {"material.friction": 0.5}))["library"] == str(tmp_path / "mine.h5")
    chosen = {"material.friction": 0.5, "library": str(tmp_path / "other.h5")}
    assert tomllib.loads(run_scene(study, chosen))["library"] == str(tmp_path / "other.h5")
    path.write_text(path.read_text().replace("mine.h5", "none.h5"))
    with pytest.raises(PipelineError, match=r"study.toml: library .*none.h5' does not exist"):
        load_study(path)
