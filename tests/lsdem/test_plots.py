"""Plot helpers return figures with the expected artists (rendered with Agg)."""

import io
from pathlib import Path

import numpy as np
import pytest

import lsdem
from lsdem import analysis as A
from lsdem import plots

SAMPLE = Path(__file__).resolve().parents[2] / "data_samples" / "sample_library.h5"


@pytest.fixture(scope="module")
def library():
    return lsdem.ParticleLibrary.load(SAMPLE)


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=40)
    return buf.getvalue()


def test_size_distribution_marks_the_requested_diameters(library):
    fig = plots.size_distribution(library, marks=(10, 50, 60))
    ax = fig.axes[0]
    assert len(ax.lines) == 4  # the curve and three D_x lines
    d50 = library.stats()["size_distribution"]["D50"]
    assert ax.lines[2].get_xdata()[0] == pytest.approx(d50 * 1e3)
    plots.size_distribution(library.subset(np.arange(20)), marks=(50,), label="first 20", fig=fig)
    assert len(ax.lines) == 6
    assert _png(fig)[:8] == b"\x89PNG\r\n\x1a\n"


def test_descriptor_histograms_joint_plot_and_zingg(library):
    fig = plots.descriptor_histograms(library, names=("sphericity", "elongation"), bins=12)
    assert len(fig.axes) == 2 and all(len(ax.patches) == 12 for ax in fig.axes)
    fig = plots.joint_plot(library, "elongation", "flatness", bins=10)
    assert len(fig.axes) == 3
    assert len(fig.axes[0].collections[0].get_offsets()) == len(library)
    fig = plots.zingg_diagram(library, label="all")
    plots.zingg_diagram(library.filter(lambda t: t["elongation"] > 0.7), label="I/L > 0.7", fig=fig)
    assert len(fig.axes[0].collections) == 2
    assert len(fig.axes[0].collections[0].get_offsets()) == len(library)
    _png(fig)
    with pytest.raises(lsdem.LsdemError, match="no descriptor 'bogus'"):
        plots.descriptor_histograms(library, names=("bogus",))


def test_grain_views_and_compare_cdfs(library):
    fig = plots.grain_views(library, [0, 5, 7], ncols=2)
    assert len(fig.axes) == 3
    assert all(len(ax.collections) == 1 for ax in fig.axes)  # one plot_trisurf surface each
    fig = plots.compare_cdfs(library, library.subset(np.arange(40)), names=("sphericity", "flatness"),
                             labels=("all", "first 40"))
    assert len(fig.axes) == 2 and all(len(ax.lines) == 2 for ax in fig.axes)
    same = plots.compare_cdfs(library, library, names=("sphericity",))
    assert "d = 0," in same.axes[0].get_title()
    _png(fig)


def test_coordination_distribution_and_fabric_rose():
    z = A.coordination({"pair_i": np.array([0, 1, 2, 2]), "pair_j": np.array([1, 2, 0, 3])}, 5)
    fig = plots.coordination_distribution(z)
    assert len(fig.axes[0].patches) == 4  # 0, 1, 2 and 3 contacts
    assert len(fig.axes[0].lines) == 1
    normals = np.concatenate([np.eye(3), -np.eye(3)])
    fig = plots.fabric_rose(normals, plane="xz", bins=8, fabric=A.fabric_tensor(normals))
    ax = fig.axes[0]
    assert len(ax.patches) == 8 and len(ax.lines) == 1
    # x and z normals (and their opposites) fall in the four sectors that hold 0, 90, 180, 270 deg
    heights = np.array([p.get_height() for p in ax.patches])
    assert np.count_nonzero(heights) == 4
    _png(fig)
    fig = plots.evolution({"time": [0, 1, 2], "packing_fraction": [0.1, 0.5, 0.6], "p": [0, 1, 2]},
                          keys=("packing_fraction", "p"))
    assert len(fig.axes) == 2 and len(fig.axes[1].lines) == 1
