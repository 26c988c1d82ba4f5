"""Tests for :mod:`bbn.analysis.stats` (hand-checkable fixtures + scipy cross-checks)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats as sps

from bbn.analysis import curves, stats

A = np.array([1.0, 2.0, 3.0])
B = np.array([0.0, 0.0, 0.0])
R = np.array([[1.0, 2.0, 3.0], [0.0, 1.0, 1.0]])


# ------------------------------------------------------------- summary metrics
def test_cumulative_at():
    np.testing.assert_allclose(curves.cumulative_at(R, 1), [1.0, 0.0])
    np.testing.assert_allclose(curves.cumulative_at(R, 2), [3.0, 1.0])
    np.testing.assert_allclose(curves.cumulative_at(R, 3), [6.0, 2.0])


@pytest.mark.parametrize("t", [0, 4, -1, 1.5])
def test_cumulative_at_bad_t(t):
    with pytest.raises(ValueError, match="`t`"):
        curves.cumulative_at(R, t)


def test_bad_shape_names_parameter():
    msg = r"`reward` must be a non-empty 2-D array \(runs, steps\)"
    with pytest.raises(ValueError, match=msg):
        curves.cumulative_at(np.ones(3), 1)
    with pytest.raises(ValueError, match="`values`"):
        curves.final_value(np.ones((2, 2, 2)))
    with pytest.raises(ValueError, match="`error`.*finite"):
        curves.time_to_recover(np.full((1, 5), np.nan), 2, baseline_window=1)


def test_window_sum():
    np.testing.assert_allclose(curves.window_sum(R, 1, 3), [5.0, 2.0])
    np.testing.assert_allclose(curves.window_sum(R, 0, 1), [1.0, 0.0])
    with pytest.raises(ValueError, match="`stop`"):
        curves.window_sum(R, 2, 2)
    with pytest.raises(ValueError, match="`start`"):
        curves.window_sum(R, 3, 4)


def test_area_under_curve_is_window_mean():
    np.testing.assert_allclose(curves.area_under_curve(R), [2.0, 2.0 / 3.0])
    np.testing.assert_allclose(curves.area_under_curve(R, 1, 3), [2.5, 1.0])
    with pytest.raises(ValueError, match="`stop`"):
        curves.area_under_curve(R, 0, 4)


def test_final_value():
    np.testing.assert_allclose(curves.final_value(R), [3.0, 1.0])
    np.testing.assert_allclose(curves.final_value(R, last=2), [2.5, 1.0])
    with pytest.raises(ValueError, match="`last`"):
        curves.final_value(R, last=0)


def test_time_to_recover():
    err = np.array(
        [
            [1.0, 1.0, 5.0, 2.0, 1.0, 1.0],  # recovers 2 steps after change
            [1.0, 1.0, 1.0, 1.0, 1.0, 1.0],  # never leaves band -> 0
            [1.0, 1.0, 5.0, 1.0, 1.0, 3.0],  # above at the end -> censored
            [2.0, 2.0, 2.08, 3.0, 2.05, 2.08],  # band is 1.05 * 2 = 2.1
        ]
    )
    res = curves.time_to_recover(err, change_step=2, margin=0.05, baseline_window=2)
    np.testing.assert_array_equal(res.steps, [2, 0, 4, 2])
    np.testing.assert_array_equal(res.recovered, [True, True, False, True])
    np.testing.assert_allclose(res.threshold, [1.05, 1.05, 1.05, 2.1])
    with pytest.raises(AttributeError):
        res.steps = None  # frozen


def test_time_to_recover_validation():
    err = np.ones((2, 10))
    with pytest.raises(ValueError, match="`change_step`"):
        curves.time_to_recover(err, change_step=3, baseline_window=5)
    with pytest.raises(ValueError, match="`change_step`"):
        curves.time_to_recover(err, change_step=10, baseline_window=5)
    with pytest.raises(ValueError, match="`margin`"):
        curves.time_to_recover(err, change_step=5, margin=-0.1, baseline_window=5)
    with pytest.raises(ValueError, match="`baseline_window`"):
        curves.time_to_recover(err, change_step=5, baseline_window=0)


# ------------------------------------------------------------- comparisons
def test_welch_t_constant_samples():
    assert stats.welch_t(np.ones(3), np.zeros(3)) == (np.inf, 0.0)
    t, p = stats.welch_t(np.ones(3), np.ones(4))
    assert np.isnan(t) and np.isnan(p)


def test_welch_t_hand_and_scipy():
    t, p = stats.welch_t(A, B)
    # var(A)=1, var(B)=0 -> t = 2 / sqrt(1/3), Welch df = 2
    assert t == pytest.approx(2.0 / np.sqrt(1.0 / 3.0))
    assert p == pytest.approx(2 * sps.t.sf(2.0 * np.sqrt(3.0), 2))
    ref = sps.ttest_ind(A, B, equal_var=False)
    assert (t, p) == pytest.approx((ref.statistic, ref.pvalue))


def test_sample_validation():
    with pytest.raises(ValueError, match="`a` must be a 1-D array"):
        stats.welch_t(np.ones((2, 2)), B)
    with pytest.raises(ValueError, match="`b`"):
        stats.welch_t(A, [1.0])
    with pytest.raises(ValueError, match="`b`.*finite"):
        stats.a12(A, [np.inf])


def test_permutation_exact_small():
    # 20 splits of 6 values; only the observed split and its mirror reach |diff| >= 2
    diff, p = stats.permutation_test_mean_diff(A, B, n_resamples=2000, seed=0)
    assert diff == pytest.approx(2.0)
    assert p == pytest.approx(0.1)


def test_permutation_identical_samples_p_is_one():
    _, p = stats.permutation_test_mean_diff(A, A.copy(), n_resamples=2000)
    assert p == pytest.approx(1.0)
    _, p = stats.permutation_test_mean_diff(np.ones(5), np.ones(5), n_resamples=2000)
    assert p == pytest.approx(1.0)


def test_permutation_seed_determinism():
    rng = np.random.default_rng(1)
    a, b = rng.normal(size=20), rng.normal(0.5, size=20)
    r1 = stats.permutation_test_mean_diff(a, b, n_resamples=2000, seed=7)
    r2 = stats.permutation_test_mean_diff(a, b, n_resamples=2000, seed=7)
    gen = np.random.default_rng(7)
    r3 = stats.permutation_test_mean_diff(a, b, n_resamples=2000, seed=gen)
    assert r1 == r2 == r3


def test_bootstrap_ci():
    rng = np.random.default_rng(2)
    a, b = rng.normal(1.0, size=20), rng.normal(0.0, size=20)
    lo, hi = stats.bootstrap_ci_mean_diff(a, b, n_resamples=2000, seed=3)
    d = a.mean() - b.mean()
    assert lo < d < hi
    assert (lo, hi) == stats.bootstrap_ci_mean_diff(a, b, n_resamples=2000, seed=3)
    ref = sps.bootstrap(
        (a, b),
        lambda x, y, axis=-1: x.mean(axis=axis) - y.mean(axis=axis),
        n_resamples=2000,
        rng=np.random.default_rng(3),
        method="BCa",
    ).confidence_interval
    assert (lo, hi) == pytest.approx((ref.low, ref.high))
    lo90, hi90 = stats.bootstrap_ci_mean_diff(a, b, confidence=0.9, n_resamples=2000, seed=3)
    assert lo <= lo90 and hi90 <= hi


def test_bootstrap_degenerate_constant():
    assert stats.bootstrap_ci_mean_diff(np.full(5, 2.0), np.full(4, 0.5)) == (1.5, 1.5)
    with pytest.raises(ValueError, match="`confidence`"):
        stats.bootstrap_ci_mean_diff(A, B, confidence=1.0)
    with pytest.raises(ValueError, match="`method`"):
        stats.bootstrap_ci_mean_diff(A, B, method="bca")


def test_a12():
    # pairs (1,1)=0.5, (1,3)=0, (2,1)=1, (2,3)=0 -> 1.5 / 4
    assert stats.a12([1, 2], [1, 3]) == pytest.approx(0.375)
    assert stats.a12(A, B) == 1.0
    assert stats.a12(B, A) == 0.0
    assert stats.a12(A, A) == 0.5
    # agrees with Mann-Whitney U / (n_a n_b)
    rng = np.random.default_rng(4)
    a, b = rng.integers(0, 5, 12).astype(float), rng.integers(0, 5, 9).astype(float)
    u = sps.mannwhitneyu(a, b).statistic
    assert stats.a12(a, b) == pytest.approx(u / (a.size * b.size))


def test_holm_hand_example():
    # sorted: 0.01*3=0.03, 0.03*2=0.06, 0.04*1=0.04 -> max(0.06, 0.04)=0.06
    np.testing.assert_allclose(stats.holm([0.01, 0.04, 0.03]), [0.03, 0.06, 0.06])
    np.testing.assert_allclose(stats.holm([0.5, 0.6]), [1.0, 1.0])  # capped
    np.testing.assert_allclose(stats.holm([0.02]), [0.02])
    assert stats.holm([]).shape == (0,)
    out = stats.holm([0.04, np.nan, 0.01])
    np.testing.assert_allclose(out, [0.04, np.nan, 0.02])
    with pytest.raises(ValueError, match="`pvalues`"):
        stats.holm([0.1, 1.5])


def test_brown_forsythe_matches_scipy():
    a, b = np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.0, 5.0, -3.0, 9.0])
    ref = sps.levene(a, b, center="median")
    assert stats.brown_forsythe(a, b) == pytest.approx((ref.statistic, ref.pvalue))


def test_min_detectable_effect():
    d = stats.min_detectable_effect(20, 20)
    assert 0.88 < d < 0.93
    df, nc = 38, d * np.sqrt(10.0)
    tc = sps.t.ppf(0.975, df)
    assert sps.nct.sf(tc, df, nc) + sps.nct.cdf(-tc, df, nc) == pytest.approx(0.8)
    assert stats.min_detectable_effect(50, 50) < d
    assert stats.min_detectable_effect(20, 20, power=0.9) > d
    with pytest.raises(ValueError, match="`n_a`"):
        stats.min_detectable_effect(1, 20)
    with pytest.raises(ValueError, match="`power`"):
        stats.min_detectable_effect(20, 20, alpha=0.05, power=0.01)


def test_compare_keys_and_values():
    res = stats.compare(A, B, n_resamples=2000, seed=0)
    assert set(res) == {
        "mean_a",
        "mean_b",
        "diff",
        "welch_t",
        "welch_p",
        "perm_p",
        "ci_low",
        "ci_high",
        "a12",
        "bf_stat",
        "bf_p",
        "sd_a",
        "sd_b",
    }
    assert res["mean_a"] == 2.0 and res["mean_b"] == 0.0 and res["diff"] == 2.0
    assert res["sd_a"] == pytest.approx(1.0) and res["sd_b"] == 0.0
    assert res["a12"] == 1.0 and res["perm_p"] == pytest.approx(0.1)
    assert res == stats.compare(A, B, n_resamples=2000, seed=0)


def test_compare_family_seeds_and_holm():
    rng = np.random.default_rng(5)
    samples = {
        "ours": rng.normal(1.0, size=20),
        "rand": rng.normal(0.0, size=20),
        "count": rng.normal(0.8, size=20),
    }
    df = stats.compare_family(samples, "ours", n_resamples=2000, seed=1)
    assert list(df["baseline"]) == ["rand", "count"]
    assert {"welch_p_holm", "perm_p_holm", "ci_low", "bf_p"} <= set(df.columns)
    np.testing.assert_allclose(df["welch_p_holm"], stats.holm(df["welch_p"].to_numpy()))
    np.testing.assert_allclose(df["perm_p_holm"], stats.holm(df["perm_p"].to_numpy()))
    # rows do not depend on dict order
    rev = {k: samples[k] for k in ["count", "rand", "ours"]}
    df2 = stats.compare_family(rev, "ours", n_resamples=2000, seed=1)
    df2 = df2.set_index("baseline")
    one = df.set_index("baseline")
    np.testing.assert_allclose(one.loc["rand", "perm_p"], df2.loc["rand", "perm_p"])
    np.testing.assert_allclose(one.loc["count", "ci_low"], df2.loc["count", "ci_low"])
    with pytest.raises(ValueError, match="`reference`"):
        stats.compare_family(samples, "missing")
    with pytest.raises(ValueError, match="`samples`"):
        stats.compare_family({"ours": samples["ours"]}, "ours")


def test_permutation_test_gives_scipys_numbers():
    """`permutation_test_mean_diff` draws its permutations in one call; its difference, p-value and
    the generator's state after it are those of `scipy.stats.permutation_test` (exact splits too)."""

    def mean_diff(x, y, axis=-1):
        return np.mean(x, axis=axis) - np.mean(y, axis=axis)

    rng = np.random.default_rng(0)
    for trial in range(60):
        na, nb = rng.integers(2, 25, size=2)
        a, b = rng.normal(size=na) * rng.uniform(0.1, 10), rng.normal(size=nb) + 0.3 * rng.normal()
        if trial % 3 == 0:
            a, b = np.round(a), np.round(b)  # ties in the null distribution
        n_resamples = int(rng.choice([20, 999, 9999]))
        g1, g2 = np.random.default_rng(trial), np.random.default_rng(trial)
        ours = stats.permutation_test_mean_diff(a, b, n_resamples, g1)
        res = sps.permutation_test(
            (a, b),
            mean_diff,
            permutation_type="independent",
            vectorized=True,
            n_resamples=n_resamples,
            alternative="two-sided",
            rng=g2,
        )
        assert ours == (float(res.statistic), float(min(res.pvalue, 1.0)))
        assert g1.random() == g2.random()  # the bootstrap that follows draws the same numbers


# --- paired tests, binomial intervals, random effects, Kaplan-Meier -------------------------------
def test_paired_tests_see_what_the_unpaired_ones_miss():
    rng = np.random.default_rng(7)
    base = rng.normal(0, 5, 20)  # a large shared component, as in runs paired by their draws
    a, b = base + 0.5, base + rng.normal(0, 0.2, 20)
    d, p = stats.paired_permutation_test(a, b, 2000, 0)
    _, p_unpaired = stats.permutation_test_mean_diff(a, b, 2000, 0)
    assert d == pytest.approx(np.mean(a - b)) and p < 0.01 < p_unpaired
    lo, hi = stats.paired_bootstrap_ci(a, b, n_resamples=2000)
    assert lo < d < hi and lo > 0
    x = np.arange(20.0)
    assert stats.paired_bootstrap_ci(x, x + 1.0) == (-1.0, -1.0)  # constant differences: no interval to draw
    with pytest.raises(ValueError, match="paired"):
        stats.paired_permutation_test(a, b[:5])


def test_clopper_pearson_by_the_beta_quantiles():
    lo, hi = stats.clopper_pearson(6, 10)
    assert (round(lo, 3), round(hi, 3)) == (0.262, 0.878)
    assert stats.clopper_pearson(0, 10)[0] == 0.0 and stats.clopper_pearson(10, 10)[1] == 1.0
    with pytest.raises(ValueError, match="`k`"):
        stats.clopper_pearson(11, 10)


def test_random_effects_pools_and_widens_with_heterogeneity():
    d = np.array([1.0, 1.2, 0.8, 1.1])
    same = stats.random_effects(d, np.full(4, 0.5))
    assert same["tau2"] == 0.0 and same["mu"] == pytest.approx(d.mean())
    spread = stats.random_effects(np.array([0.0, 2.0, -1.0, 3.0]), np.full(4, 0.1))
    assert spread["tau2"] > 1.0 and spread["ci_high"] - spread["ci_low"] > 2.0 and spread["p"] > 0.05
    exact = stats.random_effects(np.zeros(3), np.zeros(3))  # no sampling error at all
    assert (exact["mu"], exact["p"]) == (0.0, 1.0)
    with pytest.raises(ValueError, match="`d`"):
        stats.random_effects(np.array([1.0]), np.array([0.1]))


def test_kaplan_meier_by_hand():
    from bbn.analysis.curves import kaplan_meier

    t, s = kaplan_meier(np.array([0, 2, 2, 5, 7]), np.array([True, True, False, True, False]))
    # at 0: 1 of 5 recovers; at 2: 1 of 4 at risk (the other leaves censored); at 5: 1 of 2
    np.testing.assert_allclose(s, [0.8, 0.6, 0.3])
    assert list(t) == [0, 2, 5]
