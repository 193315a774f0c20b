"""Choices the pipeline makes on its own: segmentation path, resolution, voxel size; and the
scene files and manifest they rest on (the bulk measures: test_measures.py)."""

import math
import time

import numpy as np
import pytest

import imaging
from imaging.phantom import make_phantom
from imaging.segment import MAX_ENTROPY, classifier_entropy
from pipelines.errors import PipelineError
from pipelines.manifest import Manifest
from pipelines.resolution import ELEMENT_TEST_NODES, NODES_PER_GRAIN, TARGET_CELLS_PER_D50, choose_resolution
from pipelines.scan import DEFAULT_VOXEL_SIZE, load_scan
from pipelines.scene_spec import load_scene_file, template_path
from pipelines.segmentation import PROBE_EDGE, choose_segmentation, run_segmentation


class FakeClassifier:
    """predict_proba with fixed class probabilities and an optional delay."""

    def __init__(self, p, delay=0.0):
        self.p, self.delay = np.asarray(p, np.float32), delay

    def predict_proba(self, volume):
        time.sleep(self.delay)
        return np.broadcast_to(self.p[:, None, None, None], (3,) + volume.shape).copy()


@pytest.fixture
def volume():
    return imaging.Volume(np.zeros((64, 64, 64), np.uint16), 1e-5)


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
    # the probe is PROBE_EDGE^3 of the volume: the whole volume takes proportionally longer
    ratio = np.prod(volume.shape) / np.prod(np.minimum(volume.shape, PROBE_EDGE))
    assert ratio > 1
    assert choice.probe["estimated_seconds"] == pytest.approx(ratio * choice.probe["probe_seconds"])
    assert choice.classifier is None and "budget" in choice.reason
    assert choose_segmentation(volume, "classical").classifier is None


def _entropy3(p):
    """Normalised Shannon entropy of one voxel's three class probabilities."""
    return -sum(x * math.log(x) for x in p) / math.log(3)


class BrightIsGrain:
    """Background where the grey value is below ``threshold``, interior above, each with
    probability ``certainty`` and the rest shared by the two other classes: every voxel has the
    same entropy, so the probe block and the whole scan have the same mean entropy."""

    def __init__(self, threshold, certainty):
        self.threshold, self.certainty = threshold, certainty

    def predict_proba(self, volume):
        grain = np.asarray(volume.data) > self.threshold
        rest = (1.0 - self.certainty) / 2.0
        p = np.full((3,) + grain.shape, rest, np.float32)
        p[0][~grain] = self.certainty
        p[1][grain] = self.certainty
        return p


def _certainty_for(entropy):
    """The certainty whose (c, (1-c)/2, (1-c)/2) entropy is ``entropy`` (bisection)."""
    lo, hi = 1.0 / 3.0, 1.0 - 1e-9
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _entropy3([mid, (1 - mid) / 2, (1 - mid) / 2]) > entropy else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.fixture(scope="module")
def phantom():
    ph = make_phantom((64, 64, 64), n_grains=50, size_range=(8, 14), noise=0.05, seed=3)
    meta = ph.volume.meta["phantom"]
    return ph.volume, 0.5 * (meta["pore_value"] + meta["grain_value"])


@pytest.mark.parametrize("entropy", [0.20, 0.24, 0.26, 0.28, 0.29, 0.35])
def test_probe_and_segmentation_judge_the_classifier_alike(phantom, monkeypatch, entropy):
    """One threshold, one judgement: between the two thresholds of old (0.25 in imaging, 0.3 on
    the probe) the pipeline used to report the classifier while segment() took the classical path."""
    volume, grey = phantom
    clf = BrightIsGrain(grey, _certainty_for(entropy))
    _use(monkeypatch, clf)
    choice = choose_segmentation(volume, "auto", budget_s=600.0)
    assert choice.probe["entropy"] == pytest.approx(entropy, abs=1e-4)
    assert (choice.classifier is not None) == (entropy <= MAX_ENTROPY)
    seg = run_segmentation(volume, choice)
    assert seg.path_used == ("classifier" if entropy <= MAX_ENTROPY else "classical")
    direct = imaging.segment(volume, classifier=clf)  # the library's own fallback, on the whole scan
    assert direct.path_used == seg.path_used
    assert direct.info["classifier_entropy"] == pytest.approx(entropy, abs=1e-4)


def test_classifier_confident_on_the_probe_only_is_reported_as_classical(phantom, monkeypatch):
    """A classifier certain in the central probe block and unsure elsewhere: segment() falls back
    on the whole scan, and the recorded reason says so instead of claiming the classifier."""
    volume, grey = phantom
    sure, unsure = BrightIsGrain(grey, 0.999), BrightIsGrain(grey, 0.4)

    class CentreOnly:
        def predict_proba(self, vol):
            return (sure if vol.shape == (PROBE_EDGE,) * 3 else unsure).predict_proba(vol)

    _use(monkeypatch, CentreOnly())
    choice = choose_segmentation(volume, "auto", budget_s=600.0)
    assert choice.classifier is not None
    seg = run_segmentation(volume, choice)
    assert seg.path_used == "classical"
    whole = classifier_entropy(unsure.predict_proba(volume))
    assert seg.info["classifier_entropy"] == pytest.approx(whole)
    assert "not on the whole scan" in seg.info["choice"]["reason"]
    assert f"{whole:.2f} > {MAX_ENTROPY}" in seg.info["choice"]["reason"]


def test_a_requested_classifier_is_used_whatever_its_confidence(phantom, monkeypatch):
    volume, grey = phantom
    _use(monkeypatch, BrightIsGrain(grey, _certainty_for(0.5)))
    seg = run_segmentation(volume, choose_segmentation(volume, "classifier"))
    assert seg.path_used == "classifier"
    assert seg.info["classifier_entropy"] == pytest.approx(0.5, abs=1e-4)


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
    # an element test takes more nodes, as the resolution study of the friction angles says
    tx = choose_resolution(_balls(8), 1e-5, element_test=True)
    assert tx.n_nodes == ELEMENT_TEST_NODES == 500 and "element test" in tx.reasons["n_nodes"]
    assert choose_resolution(_balls(8), 1e-5, n_nodes=77, element_test=True).n_nodes == 77


def test_missing_voxel_size_is_assumed_and_said(tmp_path):
    path = tmp_path / "scan.npy"
    np.save(path, np.zeros((8, 8, 8), np.uint8))
    vol, note = load_scan(path)
    assert np.all(vol.spacing == DEFAULT_VOXEL_SIZE)
    assert vol.meta["spacing_source"] == "assumed" and "assuming 10 um" in note
    vol, note = load_scan(path, voxel_size=2e-5)
    assert np.all(vol.spacing == 2e-5)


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
    with Manifest(tmp_path, {"a": 1}) as m:  # a run holds the folder until it releases it
        (tmp_path / "x.txt").write_text("x")
        m.record("one", ["x.txt"], 1.5)
        m.record("two", ["missing.txt"], 1.0)
    with Manifest(tmp_path, {"a": 1}) as again:
        assert again.done("one") and not again.done("two") and not again.done("three")
    with pytest.raises(PipelineError, match=r"\(a differ\)"):
        Manifest(tmp_path, {"a": 2})
    with Manifest(tmp_path, {"a": 2}, restart=True) as fresh:
        assert not fresh.done("one")
