"""docs/build_api.py writes an index page for every package, with the public names in it."""

import importlib.util
from pathlib import Path

import pytest

BUILD = Path(__file__).resolve().parents[2] / "docs" / "build_api.py"


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    spec = importlib.util.spec_from_file_location("build_api", BUILD)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    out = tmp_path_factory.mktemp("api")
    assert module.main(["-o", str(out)]) == 0
    return out, module.PACKAGES


@pytest.mark.filterwarnings("ignore::UserWarning")  # pdoc on annotations it cannot resolve
def test_every_package_has_an_index_page(site):
    out, packages = site
    assert (out / "index.html").exists()
    for name in packages:
        assert (out / f"{name}.html").exists(), name
    text = (out / "lsdem.html").read_text()
    assert "ParticleLibrary" in text and "Simulation" in text
    assert "packing_fraction" in (out / "lsdem" / "analysis.html").read_text()
    assert "extract_library" in (out / "imaging.html").read_text()
    assert "run_pipeline" in (out / "pipelines.html").read_text()
    assert "VoxelClassifier" in (out / "ml.html").read_text()
