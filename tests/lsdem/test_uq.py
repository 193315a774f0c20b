"""The designs and validation metrics of lsdem.uq against SALib, scipy and a hand-computed p-box."""

import numpy as np
import pytest
from scipy.stats import qmc, wasserstein_distance

from lsdem import uq

BOUNDS = [[0.1, 0.9], [0.0, 1.0], [-2.0, 5.0]]


def test_latin_hypercube_has_one_point_per_stratum_and_is_scipys_scaled():
    n = 7
    x = uq.latin_hypercube(BOUNDS, n, seed=3)
    b = np.asarray(BOUNDS)
    unit = (x - b[:, 0]) / (b[:, 1] - b[:, 0])
    for j in range(len(b)):
        assert sorted(np.floor(unit[:, j] * n).astype(int)) == list(range(n))
    reference = qmc.scale(qmc.LatinHypercube(d=3, seed=3).random(n), b[:, 0], b[:, 1])
    np.testing.assert_allclose(x, reference)


def test_morris_trajectories_change_one_input_at_a_time_by_the_grid_step():
    from SALib.sample import morris

    r, levels = 5, 4
    x = uq.morris_design(BOUNDS, r, levels=levels, seed=1)
    b = np.asarray(BOUNDS)
    assert x.shape == (r * 4, 3)
    problem = {"num_vars": 3, "names": ["a", "b", "c"], "bounds": BOUNDS}
    np.testing.assert_allclose(x, morris.sample(problem, r, num_levels=levels, seed=1))
    step = uq.morris_step(levels) * (b[:, 1] - b[:, 0])
    for t in x.reshape(r, 4, 3):
        moves = np.diff(t, axis=0)
        changed = np.abs(moves) > 1e-12
        assert np.all(changed.sum(axis=1) == 1)  # one input per step
        assert sorted(np.nonzero(changed)[1]) == [0, 1, 2]  # each input once per trajectory
        np.testing.assert_allclose(np.abs(moves[changed]), step[np.nonzero(changed)[1]])


def test_morris_indices_of_a_linear_model_are_its_slopes_times_the_ranges():
    slopes = np.array([3.0, 0.0, -0.5])
    x = uq.morris_design(BOUNDS, 6, seed=0)
    idx = uq.morris_indices(BOUNDS, x, x @ slopes, seed=0)
    # an elementary effect is dy / (step as a fraction of the range) = slope * range
    ranges = np.ptp(np.asarray(BOUNDS), axis=1)
    np.testing.assert_allclose(idx["mu"], slopes * ranges, atol=1e-9)
    np.testing.assert_allclose(idx["mu_star"], np.abs(slopes) * ranges, atol=1e-9)
    np.testing.assert_allclose(idx["sigma"], 0.0, atol=1e-9)


def test_sobol_indices_of_an_additive_model_are_the_variance_shares():
    # y = a + 2 b on [0, 1]^2: Var = 1/12 + 4/12, S1 = (0.2, 0.8), ST = S1
    bounds = [[0.0, 1.0], [0.0, 1.0]]
    x = uq.sobol_design(bounds, 1024, seed=0)
    idx = uq.sobol_indices(bounds, x[:, 0] + 2 * x[:, 1], seed=0)
    np.testing.assert_allclose(idx["S1"], [0.2, 0.8], atol=0.03)
    np.testing.assert_allclose(idx["ST"], [0.2, 0.8], atol=0.03)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_area_metric_of_samples_is_the_wasserstein_distance(seed):
    rng = np.random.default_rng(seed)
    model, data = rng.normal(0.0, 1.0, 40), rng.normal(0.4, 1.5, 13)
    assert uq.area_metric(model, data) == pytest.approx(wasserstein_distance(model, data), rel=1e-12)


def test_area_metric_of_a_pbox_counts_only_where_the_data_cdf_leaves_it():
    # two epistemic points {0, 2} and {1, 3}: upper CDF 0.5 on [0, 2), 1 from 2; lower CDF 0 below 1,
    # 0.5 on [1, 3), 1 from 3. Data {2.5}: F = 0 below 2.5, 1 from 2.5. Below 2.5 the data CDF (0)
    # is under the lower CDF on [1, 2.5): 0.5 * 1.5; from 2.5 it is 1, above the upper CDF nowhere.
    box = uq.pbox([[0.0, 2.0], [1.0, 3.0]])
    np.testing.assert_allclose(box.x, [0, 1, 2, 3])
    np.testing.assert_allclose(box.upper, [0.5, 0.5, 1, 1])
    np.testing.assert_allclose(box.lower, [0, 0.5, 0.5, 1])
    assert uq.area_metric(box, [2.5]) == pytest.approx(0.75)
    # data {0.5, 2.5} (CDF 0.5 on [0.5, 2.5)) lies inside the box everywhere
    assert uq.area_metric(box, [0.5, 2.5]) == 0.0
    # data {-1} (CDF 1 from -1) is above the upper CDF: 1 on [-1, 0), 0.5 on [0, 2)
    assert uq.area_metric(box, [-1.0]) == pytest.approx(2.0)


def test_pbox_numerical_band_widens_every_sample_by_its_relative_error():
    box = uq.pbox([[1.0], [2.0]], relative_error=0.1)
    np.testing.assert_allclose(box.x, [0.9, 1.1, 1.8, 2.2])
    np.testing.assert_allclose(box.upper, [1, 1, 1, 1])
    np.testing.assert_allclose(box.lower, [0, 0, 0, 1])
    assert uq.area_metric(box, [1.5]) == 0.0
    # data {3}: the lower CDF is 1 from 2.2, the data CDF 0 until 3
    assert uq.area_metric(box, [3.0]) == pytest.approx(0.8)


def test_bad_bounds_and_empty_samples_are_refused():
    with pytest.raises(uq.StudyError, match="low < high"):
        uq.latin_hypercube([[1.0, 0.0]], 4)
    with pytest.raises(uq.StudyError, match="data is empty"):
        uq.area_metric([1.0], [])


def test_pbox_band_of_each_run_goes_with_its_sample():
    # point 0: samples 2 (band 0.5) and 1 (band 0): intervals [1, 3] and [1, 1]; upper CDF is the
    # ECDF of {1, 1} (1 from 1), lower CDF that of {1, 3} (0.5 on [1, 3), 1 from 3)
    box = uq.pbox([[2.0, 1.0]], relative_error=[[0.5, 0.0]])
    np.testing.assert_allclose(box.x, [1.0, 3.0])
    np.testing.assert_allclose(box.upper, [1, 1])
    np.testing.assert_allclose(box.lower, [0.5, 1])
    with pytest.raises(uq.StudyError, match="one array per epistemic point"):
        uq.pbox([[2.0, 1.0]], relative_error=[[0.5]])


def _bilinear(u):
    return u[:, 0] + 2.0 * u[:, 1] + 3.0 * u[:, 0] * u[:, 1]


def test_emulator_of_a_polynomial_is_exact_and_gives_its_closed_form_sobol_indices():
    # f = a + 2b + 3ab on U(0,1)^3 (c inert): with a = 1/2 + s, b = 1/2 + t (variance 1/12 each),
    # f = const + 2.5 s + 3.5 t + 3 s t, so Var = (2.5^2 + 3.5^2) / 12 + 9 / 144
    u = uq.latin_hypercube([[0.0, 1.0]] * 3, 30, seed=1)
    em = uq.fit_emulator(u, _bilinear(u))
    assert em.degree == 2 and em.q2 == pytest.approx(1.0) and em.loo_rmse < 1e-10
    var = (2.5**2 + 3.5**2) / 12 + 9 / 144
    idx = em.sobol()
    assert idx["variance"] == pytest.approx(var)
    np.testing.assert_allclose(idx["S1"], [2.5**2 / 12 / var, 3.5**2 / 12 / var, 0.0], atol=1e-12)
    np.testing.assert_allclose(
        idx["ST"], [(2.5**2 / 12 + 9 / 144) / var, (3.5**2 / 12 + 9 / 144) / var, 0.0], atol=1e-12
    )
    probe = np.random.default_rng(0).random((50, 3))
    np.testing.assert_allclose(em(probe), _bilinear(probe), atol=1e-10)


def test_emulator_indices_agree_with_saltelli_sampling_of_the_true_model():
    # a smooth non-polynomial model: the emulator from 40 runs against SALib on 2^14 (d + 2) runs
    def model(u):
        return np.exp(u[:, 0]) + 0.5 * np.sin(2.0 * u[:, 1]) + u[:, 0] * u[:, 2]

    u = uq.latin_hypercube([[0.0, 1.0]] * 3, 40, seed=2)
    em = uq.fit_emulator(u, model(u))
    assert em.q2 > 0.999
    x = uq.sobol_design([[0.0, 1.0]] * 3, 2**14, seed=0)
    ref = uq.sobol_indices([[0.0, 1.0]] * 3, model(x), seed=0)
    np.testing.assert_allclose(em.sobol()["S1"], ref["S1"], atol=0.02)
    np.testing.assert_allclose(em.sobol()["ST"], ref["ST"], atol=0.02)


def test_an_emulator_that_cannot_follow_the_model_says_so_by_its_validation_error():
    # the Ishigami function needs far more than 24 runs: the leave-one-out predictivity is low
    def ishigami(u):
        x = -np.pi + 2.0 * np.pi * u
        return np.sin(x[:, 0]) + 7.0 * np.sin(x[:, 1]) ** 2 + 0.1 * x[:, 2] ** 4 * np.sin(x[:, 0])

    u = uq.latin_hypercube([[0.0, 1.0]] * 3, 24, seed=1)
    em = uq.fit_emulator(u, ishigami(u))
    assert em.q2 < 0.5
    probe = np.random.default_rng(1).random((2000, 3))
    rmse = np.sqrt(np.mean((em(probe) - ishigami(probe)) ** 2))
    assert rmse > 0.5 * em.loo_rmse  # the leave-one-out error does not flatter the fit


def test_an_emulator_needs_enough_runs_and_a_varying_output():
    u = uq.latin_hypercube([[0.0, 1.0]] * 3, 5, seed=0)
    with pytest.raises(uq.StudyError, match="at least 6 runs"):
        uq.fit_emulator(u, u.sum(axis=1))
    u = uq.latin_hypercube([[0.0, 1.0]] * 2, 8, seed=0)
    with pytest.raises(uq.StudyError, match="does not vary"):
        uq.fit_emulator(u, np.ones(8))


def test_pbox_quantile_intervals_run_from_the_upper_to_the_lower_cdf():
    box = uq.pbox([[0.0, 2.0], [1.0, 3.0]])  # the box of the hand-computed case above
    assert box.quantile(0.5) == (0.0, 1.0)
    assert box.quantile(0.95) == (2.0, 3.0)
    assert box.quantile(1.0) == (2.0, 3.0)
    with pytest.raises(uq.StudyError, match=r"\(0, 1\]"):
        box.quantile(0.0)
