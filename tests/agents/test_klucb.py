"""Tests for bbn.agents.klucb (vectorised Bernoulli KL-UCB index)."""

import math

import numpy as np
import pytest

from bbn.agents.klucb import EPS, bernoulli_kl, check_inputs, klucb_index, scalar_klucb_reference

PREC = 1e-6

MEANS = [0.0, 1e-9, 0.01, 0.1, 0.25, 0.5, 0.7, 0.9, 0.99, 1.0 - 1e-9, 1.0]
COUNTS = [0, 1, 2, 10, 100, 1e4, 1e6, 1e9]
BUDGETS = [-1.0, 0.0, 1e-3, math.log(2.0), 1.0, math.log(1000.0), 20.0]


def _grid():
    m, n, b = np.meshgrid(MEANS, COUNTS, BUDGETS, indexing="ij")
    return m, n, b


# ---------------------------------------------------------------- bernoulli_kl


def test_kl_hand_values():
    q = np.array([0.1, 0.5, 0.9])
    np.testing.assert_allclose(bernoulli_kl(0.0, q), -np.log1p(-q), rtol=1e-14)
    np.testing.assert_allclose(bernoulli_kl(1.0, q), -np.log(q), rtol=1e-14)
    # kl(1/2, 9/10) = 1/2 ln(5/9) + 1/2 ln 5 = ln(5/3)
    assert bernoulli_kl(0.5, 0.9) == pytest.approx(math.log(5.0 / 3.0), rel=1e-14)
    # kl(1/4, 1/2) = 3/4 ln 3 - ln 2
    assert bernoulli_kl(0.25, 0.5) == pytest.approx(0.75 * math.log(3.0) - math.log(2.0), rel=1e-14)


def test_kl_properties_and_conventions():
    p = np.linspace(0.0, 1.0, 11)
    np.testing.assert_array_equal(bernoulli_kl(p, p)[1:-1], 0.0)
    assert np.all(bernoulli_kl(p, p) < 1e-13)
    pp, qq = np.meshgrid(p, np.linspace(0.05, 0.95, 7))
    kl = bernoulli_kl(pp, qq)
    assert np.all(np.isfinite(kl)) and np.all(kl >= 0.0)
    np.testing.assert_allclose(kl, bernoulli_kl(1.0 - pp, 1.0 - qq), atol=1e-14)
    # q clipped to [EPS, 1 - EPS]: finite at the endpoints
    with np.errstate(all="raise"):
        assert np.isfinite(bernoulli_kl(0.5, 0.0))
        assert np.isfinite(bernoulli_kl(0.5, 1.0))
        assert bernoulli_kl(0.0, 0.0) == pytest.approx(0.0, abs=1e-14)
        assert bernoulli_kl(1.0, 1.0) == pytest.approx(0.0, abs=1e-14)
    assert bernoulli_kl(1.0, 0.0) == pytest.approx(-math.log(EPS), rel=1e-12)


# ----------------------------------------------------------------- klucb_index


def test_matches_scalar_reference_on_grid():
    m, n, b = _grid()
    got = klucb_index(m, n, b, precision=PREC)
    ref = np.vectorize(scalar_klucb_reference)(m, n, b)
    assert got.shape == m.shape
    inf = np.isinf(ref)
    np.testing.assert_array_equal(np.isinf(got), inf)
    np.testing.assert_array_equal(inf, n == 0)
    # bisection returns the lower end of a bracket of width <= PREC
    diff = ref[~inf] - got[~inf]
    assert np.all(diff >= -1e-9)
    assert np.all(diff <= PREC + 1e-9)


@pytest.mark.parametrize(
    "mean, count, budget, expected",
    [
        (0.0, 1, math.log(2.0), 0.5),  # kl(0, q) = -ln(1 - q)
        (0.0, 2, math.log(4.0), 0.5),
        (0.0, 1, math.log(10.0), 0.9),
        (0.0, 5, 5.0 * math.log(4.0), 0.75),
        (0.5, 1, math.log(5.0 / 3.0), 0.9),  # kl(1/2, 9/10) = ln(5/3)
        (0.5, 2, 2.0 * math.log(5.0 / 3.0), 0.9),
        (0.5, 1, math.log(2.0), (2.0 + math.sqrt(3.0)) / 4.0),  # q(1-q) = 1/16
        (0.25, 4, 3.0 * math.log(3.0) - 4.0 * math.log(2.0), 0.5),
        (1.0, 3, 1.0, 1.0),
        (0.3, 0, 1.0, math.inf),
        (0.3, 0, 0.0, math.inf),  # count == 0 wins over budget <= 0
        (0.3, 10, 0.0, 0.3),
        (0.3, 10, -2.0, 0.3),
    ],
)
def test_hand_computed(mean, count, budget, expected):
    got = klucb_index(mean, count, budget, precision=PREC)
    ref = scalar_klucb_reference(mean, count, budget)
    if math.isinf(expected):
        assert math.isinf(got) and got > 0 and math.isinf(ref)
    else:
        assert expected - PREC - 1e-12 <= got <= expected + 1e-12
        assert ref == pytest.approx(expected, abs=1e-11)


def test_exact_edge_values():
    got = klucb_index(
        np.array([0.2, 0.2, 1.0, 0.7, -1e-17, 1.0 + 1e-12, 0.4]),
        np.array([5, 5, 3, 0, 1, 4, 0]),
        np.array([0.0, -1.0, 2.0, 2.0, math.log(2.0), 1.0, -3.0]),
    )
    assert got[0] == 0.2 and got[1] == 0.2  # budget <= 0 -> mean exactly
    assert got[2] == 1.0  # mean == 1 -> 1
    assert got[3] == np.inf and got[6] == np.inf  # untried arm
    assert 0.5 - PREC <= got[4] <= 0.5  # mean clipped to 0
    assert got[5] == 1.0  # mean clipped to 1


def test_no_warnings_and_scalar_output():
    with np.errstate(all="raise"):
        m, n, b = _grid()
        klucb_index(m, n, b)
        out = klucb_index(0.4, 3, 1.0)
    assert np.ndim(out) == 0


def test_huge_counts_close_to_mean():
    p, budget = 0.3, 10.0
    got = klucb_index(p, 1e15, budget)
    assert p <= got <= p + PREC
    # asymptotics: q - p ~ sqrt(2 p (1 - p) beta / n)
    n = 1e9
    got = klucb_index(p, n, budget, precision=1e-10)
    approx = math.sqrt(2.0 * p * (1.0 - p) * budget / n)
    assert (got - p) == pytest.approx(approx, rel=1e-3)
    assert 0.0 <= klucb_index(0.0, 1e12, 20.0) <= PREC


def test_in_range_and_constraint_tight():
    rng = np.random.default_rng(1)
    mean = rng.random(2000)
    mean[:100] = 0.0
    mean[100:200] = 1.0
    count = rng.integers(1, 10**6, size=2000).astype(float)
    budget = rng.uniform(1e-3, 25.0, size=2000)
    idx = klucb_index(mean, count, budget, precision=PREC)
    assert np.all(idx >= mean) and np.all(idx <= 1.0)
    # feasibility: n kl(mean, idx) <= budget (+ float tolerance)
    lhs = count * bernoulli_kl(mean, idx)
    assert np.all(lhs <= budget * (1 + 1e-9) + 1e-9)
    # tightness: idx + PREC is infeasible (unless it reaches 1)
    up = np.minimum(idx + PREC, 1.0)
    tight = (up < 1.0) & (mean < 1.0)
    assert np.all(count[tight] * bernoulli_kl(mean[tight], up[tight]) > budget[tight])


def test_precision_and_max_iter():
    ref = scalar_klucb_reference(0.3, 7, 1.5)
    fine = klucb_index(0.3, 7, 1.5, precision=1e-12)
    assert 0.0 <= ref - fine <= 1e-11
    coarse = klucb_index(0.3, 7, 1.5, precision=1e-2)  # 7 steps
    assert 0.0 <= ref - coarse <= 0.7 * 2.0**-7 + 1e-12
    capped = klucb_index(0.3, 7, 1.5, precision=1e-12, max_iter=3)
    assert 0.0 <= ref - capped <= 0.7 * 2.0**-3 + 1e-12


def test_monotone_in_budget_and_count():
    means = np.array([0.0, 0.05, 0.3, 0.5, 0.8, 0.999])[:, None]
    budgets = np.linspace(-0.5, 30.0, 200)[None, :]
    idx = klucb_index(means, 10.0, budgets)
    assert np.all(np.diff(idx, axis=1) >= 0.0)
    assert np.all(idx[:, -1] > idx[:, 0])
    counts = np.geomspace(1.0, 1e9, 200)[None, :]
    idx = klucb_index(means, counts, math.log(1e4))
    assert np.all(np.diff(idx, axis=1) <= 0.0)
    assert np.all(idx[:, 0] > idx[:, -1])
    assert np.all(np.isinf(klucb_index(means, 0, math.log(1e4))))


def test_vectorised_20x5_matches_elementwise():
    rng = np.random.default_rng(2)
    mean = rng.random((20, 5))
    mean[0] = [0.0, 1.0, 0.0, 1.0, 0.5]
    count = rng.integers(0, 2000, size=(20, 5))
    count[1, :2] = 0
    count[2, 0] = 10**9
    budget = np.log(rng.integers(2, 10**5, size=(20, 1))).astype(float)
    idx = klucb_index(mean, count, budget)
    assert idx.shape == (20, 5)
    for i in range(20):
        for j in range(5):
            one = klucb_index(mean[i, j], count[i, j], budget[i, 0])
            ref = scalar_klucb_reference(mean[i, j], count[i, j], budget[i, 0])
            if count[i, j] == 0:
                assert np.isinf(idx[i, j]) and np.isinf(one) and np.isinf(ref)
                continue
            assert idx[i, j] == pytest.approx(float(one), abs=1e-12)
            assert -1e-9 <= ref - idx[i, j] <= PREC + 1e-9


def test_inputs_not_modified():
    mean = np.array([0.2, 1.0 + 1e-13, -1e-14])
    count = np.array([3, 4, 5])
    m0, c0 = mean.copy(), count.copy()
    klucb_index(mean, count, 1.0)
    np.testing.assert_array_equal(mean, m0)
    np.testing.assert_array_equal(count, c0)


# ---------------------------------------------------------------- check_inputs


def test_check_inputs_accepts_valid():
    check_inputs(np.array([[0.0, 0.5, 1.0]]), np.array([[0], [3]]))
    check_inputs(0.5, 10)


@pytest.mark.parametrize(
    "mean, count, name",
    [
        (np.array([0.2, 1.2]), 1, "mean"),
        (np.array([-0.1]), 1, "mean"),
        (np.array([np.nan]), 1, "mean"),
        (np.array([np.inf]), 1, "mean"),
        ("abc", 1, "mean"),
        (0.5, np.array([1, -1]), "count"),
        (0.5, np.array([np.nan]), "count"),
        (0.5, "abc", "count"),
        (np.zeros(3), np.zeros(4), "count"),
    ],
)
def test_check_inputs_errors_name_parameter(mean, count, name):
    with pytest.raises(ValueError, match=name):
        check_inputs(mean, count)
