"""Choices the pipeline makes on its own: segmentation path, resolution, voxel size; and the
bulk measures, scene files and manifest they rest on."""

import math
import time

import numpy as np
import pytest

import imaging
from pipelines.errors import PipelineError
from pipelines.manifest import Manifest
from pipelines.measures import coordination_number, packing_fraction
from pipelines.resolution import NODES_PER_GRAIN, TARGET_CELLS_PER_D50, choose_resolution
from pipelines.scan import DEFAULT_VOXEL_SIZE, load_scan
from pipelines.scene_spec import load_scene_file, template_path
from pipelines.segmentation import choose_segmentation


class FakeClassifier:
    """predict_proba with fixed class probabilities and an optional delay."""

    def __init__(self, p, delay=0.0):
        self.p, self.delay = np.asarray(p, np.float32), delay

    def predict_proba(self, volume):
        time.sleep(self.delay)
        return np.broadcast_to(self.p[:, None, None, None], (3,) + volume.shape).copy()


@pytest.fixture
def volume():
    return imaging.Volume(np.zeros((48, 48, 48), np.uint16), 1e-5)


def _use(monkeypatch, clf):
    import pipelines.segmentation as S
    monkeypatch.setattr(S, "load_classifier", lambda model: (clf, "test model"))


def test_confident_fast_classifier_is_used(volume, monkeypatch):
    _use(monkeypatch, FakeClassifier([0.98, 0.01, 0.01]))
    choice = choose_segmentation(volume, "auto", budget_s=60.0)
    assert choice.classifier is not None
    assert "confident" in choice.reason
    h = -(0.98 * math.log(0.98) + 2 * 0.01 * math.log(0.01)) / math.log(3)
    assert choice.probe["entropy"] == pytest.approx(h, rel=1e-4)


def test_uncertain_classifier_falls_back_to_classical(volume, monkeypatch):
    _use(monkeypatch, FakeClassifier([1 / 3, 1 / 3, 1 / 3]))
    choice = choose_segmentation(volume, "auto", budget_s=60.0)
    assert choice.classifier is None
    assert choice.probe["entropy"] == pytest.approx(1.0, abs=1e-5)
    assert "not confident" in choice.reason


def test_slow_classifier_falls_back_to_classical(volume, monkeypatch):
    _use(monkeypatch, FakeClassifier([0.98, 0.01, 0.01], delay=0.05))
    choice = choose_segmentation(volume, "auto", budget_s=0.1)
    # the probe is 32^3 of 48^3: the whole volume takes (48/32)^3 = 3.375 times the probe
    assert choice.probe["estimated_seconds"] == pytest.approx(3.375 * choice.probe["probe_seconds"])
    assert choice.classifier is None and "budget" in choice.reason
    assert choose_segmentation(volume, "classical").classifier is None


def _balls(radius, spacing=3):
    n = int(2 * radius * spacing)
    z, y, x = np.mgrid[:n, :n, :n]
    labels = np.zeros((n, n, n), np.uint32)
    c = [radius + 1, n - radius - 2]
    k = 0
    for cz in c:
        for cy in c:
            k += 1
            labels[(z - cz) ** 2 + (y - cy) ** 2 + (x - n // 2) ** 2 <= radius**2] = k
    return labels


def test_resolution_follows_the_grain_size():
    small = choose_resolution(_balls(8), 1e-5)
    counts = np.bincount(_balls(8).ravel())[1:]
    assert small.d50_voxels == pytest.approx(np.median((6 * counts / math.pi) ** (1 / 3)))
    assert small.grid_spacing == 1e-5
    assert small.n_nodes == NODES_PER_GRAIN == 300
    big = choose_resolution(_balls(24), 1e-5)
    assert big.cells_per_d50 == pytest.approx(TARGET_CELLS_PER_D50)
    assert big.grid_spacing == pytest.approx(1e-5 * big.d50_voxels / TARGET_CELLS_PER_D50)
    assert choose_resolution(_balls(8), 1e-5, n_nodes=77).n_nodes == 77


def test_missing_voxel_size_is_assumed_and_said(tmp_path):
    path = tmp_path / "scan.npy"
    np.save(path, np.zeros((8, 8, 8), np.uint8))
    vol, note = load_scan(path)
    assert np.all(vol.spacing == DEFAULT_VOXEL_SIZE)
    assert vol.meta["spacing_source"] == "assumed" and "assuming 10 um" in note
    vol, note = load_scan(path, voxel_size=2e-5)
    assert np.all(vol.spacing == 2e-5)


def test_packing_fraction_of_a_cubic_lattice():
    r, n = 1.0, 6
    grid = (np.arange(n) * 2 * r + r)
    pos = np.array([(x, y, z) for x in grid for y in grid for z in grid])
    vol = np.full(len(pos), 4 / 3 * math.pi * r**3)
    phi = packing_fraction(pos, vol, [0, 0, 0], [2 * r * n] * 3)
    # the cut at 0.8 x 12 = 9.6 lies in the fifth layer (centre 9): 4 full layers plus a cap of depth 1.6
    cap = 1.6**2 * (3 - 1.6) / 4
    assert phi == pytest.approx(n * n * (4 + cap) * 4 / 3 * math.pi / (144 * 9.6), rel=1e-12)


def test_coordination_counts_grain_pairs_once_and_skips_walls():
    contacts = {"pair_i": np.array([0, 0, 1, 2, 0]), "pair_j": np.array([1, 1, 2, 7, 5])}
    assert coordination_number(contacts, 4) == pytest.approx(2 * 2 / 4)


def test_scene_file_errors_name_the_field(tmp_path):
    lib = tmp_path / "lib.h5"
    lib.write_bytes(b"")
    bad = tmp_path / "s.toml"
    bad.write_text('kind = "deposit"\nlibrary = "lib.h5"\n[material]\ncolour = "red"\n')
    with pytest.raises(PipelineError, match=r"s\.toml: material: unknown keys \['colour'\]"):
        load_scene_file(bad)
    bad.write_text('kind = "deposit"\nlibrary = "lib.h5"\n[time_step]\nsafety = 0.9\n')
    with pytest.raises(PipelineError, match="time_step.safety"):
        load_scene_file(bad)
    spec = load_scene_file(template_path("oedometer"), library=lib)
    assert spec.kind == "oedometer" and spec.sections["oedometer"]["strain"] == 0.05
    assert spec.material["kn"] == "auto"


def test_manifest_records_and_refuses_other_options(tmp_path):
    m = Manifest(tmp_path, {"a": 1})
    (tmp_path / "x.txt").write_text("x")
    m.record("one", ["x.txt"], 1.5)
    m.record("two", ["missing.txt"], 1.0)
    again = Manifest(tmp_path, {"a": 1})
    assert again.done("one") and not again.done("two") and not again.done("three")
    with pytest.raises(PipelineError, match=r"\(a differ\)"):
        Manifest(tmp_path, {"a": 2})
    assert not Manifest(tmp_path, {"a": 2}, restart=True).done("one")
