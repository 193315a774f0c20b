"""Plot helpers return figures with the expected artists (rendered with Agg)."""

import io
from pathlib import Path

import numpy as np
import pytest

import lsdem
from lsdem import analysis as A
from lsdem.analysis import plots

SAMPLE = Path(__file__).resolve().parents[3] / "data_samples" / "sample_library.h5"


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
    fig = plots.compare_cdfs(
        library, library.subset(np.arange(40)), names=("sphericity", "flatness"), labels=("all", "first 40")
    )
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
    fig = plots.evolution(
        {"time": [0, 1, 2], "packing_fraction": [0.1, 0.5, 0.6], "p": [0, 1, 2]}, keys=("packing_fraction", "p")
    )
    assert len(fig.axes) == 2 and len(fig.axes[1].lines) == 1


def test_evolution_draws_phase_after_phase():
    first = {"time": [0.0, 1.0, 2.0], "packing_fraction": [0.1, 0.5, 0.6], "coordination": [0.0, 3.0, 4.0]}
    second = {"time": [5.0, 6.0], "packing_fraction": [0.6, 0.62], "coordination": [4.0, 4.5]}
    keys = ("packing_fraction", "coordination")
    fig = plots.evolution(first, keys, label="settle")
    same = plots.evolution(second, keys, label="compress", fig=fig, time_shift=2.0 - 5.0)
    assert same is fig and len(fig.axes) == 2
    for ax, key in zip(fig.axes, keys):
        assert len(ax.lines) == 2
        np.testing.assert_allclose(ax.lines[1].get_xdata(), [2.0, 3.0])  # drawn from the end of the first
        np.testing.assert_allclose(ax.lines[1].get_ydata(), second[key])
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == ["settle", "compress"]
    with pytest.raises(lsdem.LsdemError, match="2 axes for 1 keys"):
        plots.evolution(second, ("p",), fig=fig)
    _png(fig)


def test_energy_ledger_draws_the_terms_and_the_balance_error():
    t = np.linspace(0.0, 1.0, 5)
    series = {
        "time": t,
        "kinetic": t,
        "rotational": 0.5 * t,
        "gravitational": 3.0 - 2.0 * t,
        "elastic_normal": 0.1 * t,
        "elastic_tangential": 0.2 * t,
        "dissipated_damping": 0.3 * t,
        "dissipated_friction": 0.4 * t,
        "dissipated_rolling": 0 * t,
        "work_walls": 0 * t,
        "balance_error": 0 * t,
        "relative_error": 0.01 * t,
    }
    fig = plots.energy_ledger(series)
    ax, bx = fig.axes
    lines = {line.get_label(): line.get_ydata() for line in ax.lines}
    assert len(ax.lines) == 6 and len(bx.lines) == 1
    np.testing.assert_allclose(lines["kinetic + rotational"], 1.5 * t)
    np.testing.assert_allclose(lines["gravitational - initial"], -2.0 * t)
    np.testing.assert_allclose(lines["elastic"], 0.3 * t)
    np.testing.assert_allclose(bx.lines[0].get_ydata(), t)  # per cent
    _png(fig)


def test_stress_strain_in_per_cent():
    fig = plots.stress_strain([0.0, 0.01, 0.02], [0.0, 10.0, 30.0])
    (line,) = fig.axes[0].lines
    np.testing.assert_allclose(line.get_xdata(), [0.0, 1.0, 2.0])
    np.testing.assert_allclose(line.get_ydata(), [0.0, 10.0, 30.0])
    assert fig.axes[0].get_xlabel() == "vertical strain (%)"
    with pytest.raises(lsdem.LsdemError, match="differ in shape"):
        plots.stress_strain([0.0, 0.01], [1.0])


def test_element_test_draws_ratio_and_dilation_with_the_summary():
    s = np.linspace(0.0, 0.3, 601)
    ratio = 1.0 + 0.3 * (s / 0.05) * np.exp(1 - s / 0.05)
    vol = 0.002 - 0.03 * np.tanh(s / 0.05)
    run = {"strain": s, "ratio": ratio, "volumetric": vol, "label": "scanned"}
    summary = A.element_test_summary(s, ratio, vol)
    fig = plots.element_test(run, summary=summary)
    ax, bx = fig.axes
    np.testing.assert_allclose(ax.lines[0].get_xdata(), 100 * s)
    np.testing.assert_allclose(ax.lines[0].get_ydata(), ratio)
    np.testing.assert_allclose(bx.lines[0].get_ydata(), -100 * vol)  # dilation upward, per cent
    assert bx.get_ylabel() == "dilation, -eps_v (%)"
    assert ax.get_ylabel() == "stress ratio q/p" and bx.get_xlabel() == "axial strain, eps_a (%)"
    # the peak marker, the critical ratio over the shaded window, the dotted line at the peak
    np.testing.assert_allclose(ax.lines[1].get_xydata(), [[100 * summary["peak_strain"], summary["peak_ratio"]]])
    np.testing.assert_allclose(ax.lines[2].get_xdata(), [25.0, 30.0])
    np.testing.assert_allclose(ax.lines[2].get_ydata(), [summary["critical_ratio"]] * 2)
    assert bx.lines[1].get_xdata()[0] == pytest.approx(100 * summary["peak_strain"])
    assert len(ax.patches) == 1 and len(bx.patches) == 1
    for span in (ax.patches[0], bx.patches[0]):  # the critical window, 25 to 30 %
        assert (span.get_x(), span.get_x() + span.get_width()) == pytest.approx((25.0, 30.0))
    peak_text, cs_text = ax.texts
    assert peak_text.get_text() == f"phi_peak = {summary['peak_friction_angle']:.1f} deg"
    assert peak_text.xy == pytest.approx((100 * summary["peak_strain"], summary["peak_ratio"]))
    assert cs_text.get_text() == f"phi_cs = {summary['critical_friction_angle']:.1f} deg"
    assert cs_text.xy == pytest.approx((30.0, summary["critical_ratio"]))
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["scanned"]
    _png(fig)


def test_element_test_overlays_runs_for_simple_shear():
    s = np.linspace(0.0, 0.2, 201)
    runs = [
        {"strain": s, "ratio": 0.5 + s, "volumetric": -0.1 * s, "label": "grains"},
        {"strain": s, "ratio": 0.4 + s, "volumetric": -0.05 * s, "label": "spheres"},
    ]
    shear = A.element_test_summary(s, 0.4 + s, -0.05 * s, test="simple_shear")
    fig = plots.element_test(runs, test="simple_shear", summary=[None, shear])
    ax, bx = fig.axes
    assert len(ax.lines) == 2 + 2 and len(bx.lines) == 2 + 1  # one summary: marker, cs line, peak line
    np.testing.assert_allclose(ax.lines[1].get_ydata(), 0.4 + s)
    np.testing.assert_allclose(bx.lines[1].get_ydata(), 5.0 * s)
    assert ax.lines[3].get_color() == ax.lines[1].get_color()  # the marks take their run's colour
    assert ax.get_ylabel() == "stress ratio tau/sigma_n" and bx.get_xlabel() == "shear strain, gamma (%)"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["grains", "spheres"]
    assert [t.get_text() for t in ax.texts] == [
        # still rising: the peak is the running mean over the last frames, 0.4 + (0.198 + 0.199 + 0.2) / 3
        f"phi_peak = {np.degrees(np.arctan(0.599)):.1f} deg",
        f"phi_cs = {shear['critical_friction_angle']:.1f} deg",
    ]
    assert ax.texts[0].get_color() == ax.lines[1].get_color()
    with pytest.raises(lsdem.LsdemError, match="summary has 1 entries for 2 runs"):
        plots.element_test(runs, summary=[None])
    with pytest.raises(lsdem.LsdemError, match="run 1 has no 'volumetric' array"):
        plots.element_test([runs[0], {"strain": s, "ratio": s}])
    with pytest.raises(lsdem.LsdemError, match="differ in shape"):
        plots.element_test({"strain": s, "ratio": s[:-1], "volumetric": s})
    _png(fig)
