"""Two-sample comparisons for RL experiments (the per-run metrics they compare are in `curves`).

Raw per-step data are arrays shaped ``(n_runs, n_steps)`` (one row per
independent run).  Summary metrics (`bbn.analysis.curves`) reduce them to ``(n_runs,)``;
comparison functions take two such independent samples ``a`` and ``b``.

Examples
--------
>>> import numpy as np
>>> from bbn.analysis.curves import cumulative_at
>>> reward = np.array([[1.0, 2.0, 3.0], [0.0, 1.0, 1.0]])
>>> cumulative_at(reward, 2)
array([3., 1.])
>>> a12([1, 2], [1, 3])
0.375
>>> holm([0.01, 0.04, 0.03])
array([0.03, 0.06, 0.06])
"""

from __future__ import annotations

import math
import zlib

import numpy as np
import pandas as pd
from scipy import optimize, stats

from .curves import check_int_in

__all__ = [
    "a12",
    "bootstrap_ci_mean_diff",
    "brown_forsythe",
    "clopper_pearson",
    "compare",
    "compare_family",
    "holm",
    "min_detectable_effect",
    "paired_bootstrap_ci",
    "paired_permutation_test",
    "permutation_test_mean_diff",
    "random_effects",
    "welch_t",
]


def _sample(x: np.ndarray, name: str, min_size: int = 2) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 1:
        raise ValueError(f"`{name}` must be a 1-D array (runs,)")
    if arr.size < min_size:
        raise ValueError(f"`{name}` must contain at least {min_size} values")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"`{name}` must contain only finite values")
    return arr


def _mean_diff(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(x, axis=axis) - np.mean(y, axis=axis)


def welch_t(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Welch's unequal-variance t-test; returns ``(t, two-sided p)``.

    If both samples are constant, the limit is returned without calling scipy
    (which warns about precision loss): ``(nan, nan)`` when they are equal,
    otherwise ``(+-inf, 0.0)``.
    """
    a, b = _sample(a, "a"), _sample(b, "b")
    if np.ptp(a) == 0 and np.ptp(b) == 0:
        d = a[0] - b[0]
        return (np.nan, np.nan) if d == 0 else (float(np.copysign(np.inf, d)), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        res = stats.ttest_ind(a, b, equal_var=False)
    return float(res.statistic), float(res.pvalue)


def permutation_test_mean_diff(
    a: np.ndarray,
    b: np.ndarray,
    n_resamples: int = 10_000,
    seed: int | np.random.Generator = 0,
) -> tuple[float, float]:
    """Two-sided permutation test of ``mean(a) - mean(b)``.

    The test of :func:`scipy.stats.permutation_test` with independent samples, and its numbers: the
    pooled runs are permuted `n_resamples` times, each permutation the one
    ``Generator.permutation`` would draw next (all drawn in one ``Generator.permuted`` call: the
    same stream, without scipy's one call per permutation), and
    ``p = 2 min(#{null <= d + g} + 1, #{null >= d - g} + 1) / (n_resamples + 1)``, clipped to 1,
    with scipy's tolerance ``g = 100 eps |d|`` for values equal but for rounding.  When the
    distinct splits number at most `n_resamples`, the test is exact and scipy enumerates them.

    Returns
    -------
    (diff, p) : tuple of float
    """
    a, b = _sample(a, "a", 1), _sample(b, "b", 1)
    n_resamples = check_int_in(n_resamples, "n_resamples", 1, 10**9)
    rng = np.random.default_rng(seed)
    n = a.size + b.size
    if math.comb(n, a.size) <= n_resamples:  # exact: every split, as scipy enumerates them
        res = stats.permutation_test(
            (a, b),
            _mean_diff,
            permutation_type="independent",
            vectorized=True,
            n_resamples=n_resamples,
            alternative="two-sided",
            rng=rng,
        )
        return float(res.statistic), float(min(res.pvalue, 1.0))
    observed = _mean_diff(a, b)
    pooled = np.concatenate([a, b])[rng.permuted(np.tile(np.arange(n), (n_resamples, 1)), axis=-1)]
    null = _mean_diff(pooled[:, : a.size], pooled[:, a.size :])
    gamma = abs(np.finfo(float).eps * 100 * observed)
    low = (np.count_nonzero(null <= observed + gamma) + 1) / (n_resamples + 1)
    high = (np.count_nonzero(null >= observed - gamma) + 1) / (n_resamples + 1)
    return float(observed), float(min(2 * min(low, high), 1.0))


def bootstrap_ci_mean_diff(
    a: np.ndarray,
    b: np.ndarray,
    confidence: float = 0.95,
    n_resamples: int = 10_000,
    seed: int | np.random.Generator = 0,
    method: str = "BCa",
) -> tuple[float, float]:
    """Bootstrap confidence interval of ``mean(a) - mean(b)``.

    The two samples are resampled independently
    (:func:`scipy.stats.bootstrap`, ``paired=False``).  When *both* samples
    are constant the bootstrap distribution is degenerate (BCa is undefined);
    the exact difference ``d`` is then returned as ``(d, d)``.

    Returns
    -------
    (low, high) : tuple of float
    """
    a, b = _sample(a, "a"), _sample(b, "b")
    if not 0 < confidence < 1:
        raise ValueError("`confidence` must be in (0, 1)")
    n_resamples = check_int_in(n_resamples, "n_resamples", 1, 10**9)
    if method not in ("BCa", "percentile", "basic"):
        raise ValueError("`method` must be 'BCa', 'percentile' or 'basic'")
    if np.ptp(a) == 0 and np.ptp(b) == 0:
        d = float(a[0] - b[0])
        return d, d
    with np.errstate(divide="ignore", invalid="ignore"):
        res = stats.bootstrap(
            (a, b),
            _mean_diff,
            n_resamples=n_resamples,
            vectorized=True,
            paired=False,
            confidence_level=confidence,
            method=method,
            rng=np.random.default_rng(seed),
        )
    ci = res.confidence_interval
    return float(ci.low), float(ci.high)


def a12(a: np.ndarray, b: np.ndarray) -> float:
    """Vargha-Delaney A12: ``P(A > B) + 0.5 * P(A = B)`` over all pairs."""
    a, b = _sample(a, "a", 1), _sample(b, "b", 1)
    gt = (a[:, None] > b[None, :]).mean()
    eq = (a[:, None] == b[None, :]).mean()
    return float(gt + 0.5 * eq)


def holm(pvalues: np.ndarray) -> np.ndarray:
    """Holm-Bonferroni step-down adjusted p-values, in the input order.

    ``p_(i) * (m - i)`` for the ascending sorted p-values (0-based ``i``),
    made monotone by a running maximum and capped at 1.  NaN entries (tests
    that were undefined, e.g. Welch on two identical constant samples) stay
    NaN and are not counted in the family size ``m``.
    """
    p = np.asarray(pvalues, dtype=float)
    if p.ndim != 1:
        raise ValueError("`pvalues` must be a 1-D array")
    ok = ~np.isnan(p)
    if np.any((p[ok] < 0) | (p[ok] > 1)):
        raise ValueError("`pvalues` must contain values in [0, 1] (or NaN)")
    idx = np.flatnonzero(ok)
    m = idx.size
    order = idx[np.argsort(p[idx], kind="stable")]
    out = np.full(p.size, np.nan)
    out[order] = np.minimum(np.maximum.accumulate((m - np.arange(m)) * p[order]), 1.0)
    return out


def brown_forsythe(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Brown-Forsythe test of equal variances (Levene, median-centred)."""
    a, b = _sample(a, "a"), _sample(b, "b")
    with np.errstate(divide="ignore", invalid="ignore"):
        res = stats.levene(a, b, center="median")
    return float(res.statistic), float(res.pvalue)


def min_detectable_effect(n_a: int, n_b: int, alpha: float = 0.05, power: float = 0.8) -> float:
    """Smallest Cohen's d detectable by a two-sided two-sample t-test.

    Solves ``power(d) = power`` with the noncentral t distribution
    (``df = n_a + n_b - 2``, noncentrality ``d * sqrt(n_a n_b / (n_a + n_b))``)
    by :func:`scipy.optimize.brentq`.

    Examples
    --------
    >>> round(min_detectable_effect(20, 20), 2)
    0.91
    >>> round(min_detectable_effect(200, 200), 2)
    0.28
    """
    n_a = check_int_in(n_a, "n_a", 2, 10**9)
    n_b = check_int_in(n_b, "n_b", 2, 10**9)
    if not 0 < alpha < 1:
        raise ValueError("`alpha` must be in (0, 1)")
    if not alpha < power < 1:
        raise ValueError("`power` must be in (alpha, 1)")
    df = n_a + n_b - 2
    scale = np.sqrt(n_a * n_b / (n_a + n_b))
    tcrit = stats.t.ppf(1 - alpha / 2, df)

    def gap(d: float) -> float:
        nc = d * scale
        lower = stats.nct.cdf(-tcrit, df, nc)
        if not np.isfinite(lower):  # SciPy's nct.cdf is NaN deep in its left tail (e.g. 200 vs 200 runs, nc = 10)
            lower = stats.nct.sf(tcrit, df, -nc)  # the same probability by symmetry, from the other tail
        return stats.nct.sf(tcrit, df, nc) + lower - power

    hi = 1.0
    while gap(hi) < 0:
        hi *= 2
    return float(optimize.brentq(gap, 0.0, hi, xtol=1e-10))


def compare(
    a: np.ndarray,
    b: np.ndarray,
    *,
    n_resamples: int = 10_000,
    seed: int | np.random.Generator = 0,
    alpha: float = 0.05,
    paired: bool = False,
) -> dict[str, float]:
    """Bundle of statistics comparing samples ``a`` and ``b``, independent (default) or `paired`
    by position (then the permutation test flips the signs of the differences and the bootstrap
    resamples pairs).

    Keys: ``mean_a, mean_b, diff, welch_t, welch_p, perm_p, ci_low, ci_high,
    a12, bf_stat, bf_p, sd_a, sd_b``.  ``diff = mean_a - mean_b``; the
    bootstrap CI has confidence ``1 - alpha``; ``sd`` uses ``ddof=1``.  The
    permutation test and the bootstrap draw, in that order, from one
    generator built from ``seed``.
    """
    a, b = _sample(a, "a"), _sample(b, "b")
    if not 0 < alpha < 1:
        raise ValueError("`alpha` must be in (0, 1)")
    rng = np.random.default_rng(seed)
    t, p = welch_t(a, b)
    if paired:
        diff, perm_p = paired_permutation_test(a, b, n_resamples, rng)
        lo, hi = paired_bootstrap_ci(a, b, 1 - alpha, n_resamples, rng)
    else:
        diff, perm_p = permutation_test_mean_diff(a, b, n_resamples, rng)
        lo, hi = bootstrap_ci_mean_diff(a, b, 1 - alpha, n_resamples, rng)
    bf_stat, bf_p = brown_forsythe(a, b)
    return {
        "mean_a": float(a.mean()),
        "mean_b": float(b.mean()),
        "diff": diff,
        "welch_t": t,
        "welch_p": p,
        "perm_p": perm_p,
        "ci_low": lo,
        "ci_high": hi,
        "a12": a12(a, b),
        "bf_stat": bf_stat,
        "bf_p": bf_p,
        "sd_a": float(a.std(ddof=1)),
        "sd_b": float(b.std(ddof=1)),
    }


def compare_family(
    samples: dict[str, np.ndarray],
    reference: str,
    *,
    n_resamples: int = 10_000,
    seed: int | np.random.Generator = 0,
    paired: bool = False,
) -> pd.DataFrame:
    """Compare ``samples[reference]`` (as ``a``) with every other sample (`paired`: see `compare`).

    One row per baseline (in dict order) with a ``baseline`` column, the
    :func:`compare` columns and ``welch_p_holm``, ``perm_p_holm`` (Holm
    adjustment within this family).  Each comparison uses the seed
    ``SeedSequence([seed, crc32(baseline)])`` so a row does not depend on
    the other keys or their order.  A Generator ``seed`` is reduced to one
    integer drawn from it.
    """
    if not isinstance(samples, dict) or reference not in samples:
        raise ValueError("`reference` must be a key of `samples`")
    baselines = [k for k in samples if k != reference]
    if not baselines:
        raise ValueError("`samples` must contain at least one key besides `reference`")
    if isinstance(seed, np.random.Generator):
        seed = int(seed.integers(2**63))
    seed = check_int_in(seed, "seed", 0, 2**128)
    rows = []
    for name in baselines:
        ss = np.random.SeedSequence([seed, zlib.crc32(str(name).encode())])
        res = compare(
            samples[reference], samples[name], n_resamples=n_resamples, seed=np.random.default_rng(ss), paired=paired
        )
        rows.append({"baseline": name, **res})
    df = pd.DataFrame(rows)
    df["welch_p_holm"] = holm(df["welch_p"].to_numpy())
    df["perm_p_holm"] = holm(df["perm_p"].to_numpy())
    return df


def paired_permutation_test(
    a: np.ndarray, b: np.ndarray, n_resamples: int = 10_000, seed: int | np.random.Generator = 0
) -> tuple[float, float]:
    """Two-sided sign-flip permutation test of the mean of the paired differences ``a - b``
    (:func:`scipy.stats.permutation_test`, ``permutation_type="samples"``; exact when the
    ``2**n`` flips number at most `n_resamples`).  Returns ``(mean difference, p)``."""
    a, b = _sample(a, "a"), _sample(b, "b")
    if a.size != b.size:
        raise ValueError(f"`a` and `b` must be paired (the same length); got {a.size} and {b.size}")
    n_resamples = check_int_in(n_resamples, "n_resamples", 1, 10**9)
    d = a - b
    if np.ptp(d) == 0 and d[0] == 0:
        return 0.0, 1.0
    res = stats.permutation_test(
        (d,),
        lambda x, axis=-1: np.mean(x, axis=axis),
        permutation_type="samples",
        vectorized=True,
        n_resamples=n_resamples,
        alternative="two-sided",
        rng=np.random.default_rng(seed),
    )
    return float(res.statistic), float(min(res.pvalue, 1.0))


def paired_bootstrap_ci(
    a: np.ndarray,
    b: np.ndarray,
    confidence: float = 0.95,
    n_resamples: int = 10_000,
    seed: int | np.random.Generator = 0,
) -> tuple[float, float]:
    """BCa bootstrap interval of the mean of the paired differences ``a - b`` (runs resampled as
    pairs); ``(d, d)`` when the differences are constant."""
    a, b = _sample(a, "a"), _sample(b, "b")
    if a.size != b.size:
        raise ValueError(f"`a` and `b` must be paired (the same length); got {a.size} and {b.size}")
    d = a - b
    if np.ptp(d) == 0:
        return float(d[0]), float(d[0])
    with np.errstate(divide="ignore", invalid="ignore"):
        res = stats.bootstrap(
            (d,),
            lambda x, axis=-1: np.mean(x, axis=axis),
            n_resamples=check_int_in(n_resamples, "n_resamples", 1, 10**9),
            vectorized=True,
            confidence_level=confidence,
            method="BCa",
            rng=np.random.default_rng(seed),
        )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The exact (Clopper-Pearson) interval of a binomial proportion ``k / n``.

    >>> [round(x, 2) for x in clopper_pearson(6, 10)]
    [0.26, 0.88]
    >>> clopper_pearson(10, 10)[1]
    1.0
    """
    n = check_int_in(n, "n", 1, 10**9)
    k = check_int_in(k, "k", 0, n)
    if not 0 < confidence < 1:
        raise ValueError("`confidence` must be in (0, 1)")
    tail = (1 - confidence) / 2
    low = 0.0 if k == 0 else float(stats.beta.ppf(tail, k, n - k + 1))
    high = 1.0 if k == n else float(stats.beta.ppf(1 - tail, k + 1, n - k))
    return low, high


def random_effects(d: np.ndarray, se: np.ndarray, confidence: float = 0.95) -> dict[str, float]:
    """Random-effects estimate of a mean difference over studies (here: worlds).

    DerSimonian-Laird between-study variance ``tau2``; the estimate ``mu`` weighs study i by
    ``1 / (se_i^2 + tau2)``; its interval and two-sided p are Hartung-Knapp-Sidik-Jonkman's
    (a t distribution with k - 1 degrees of freedom and the weighted residual variance), which
    keeps its coverage with few studies.  Keys: ``mu``, ``ci_low``, ``ci_high``, ``p``, ``tau2``,
    ``k``.

    >>> r = random_effects(np.array([1.0, 2.0, 3.0]), np.array([0.5, 0.5, 0.5]))
    >>> round(r["mu"], 3), round(r["tau2"], 3)
    (2.0, 0.75)
    """
    d, se = np.asarray(d, dtype=float), np.asarray(se, dtype=float)
    if d.ndim != 1 or d.shape != se.shape or d.size < 2:
        raise ValueError("`d` and `se` must be 1-D arrays of the same length >= 2")
    if not (np.all(np.isfinite(d)) and np.all(np.isfinite(se)) and np.all(se >= 0)):
        raise ValueError("`d` must be finite and `se` finite and >= 0")
    k = d.size
    v = se**2
    if not np.any(v > 0):  # every study exact (e.g. constant samples): no sampling error to weigh
        mu = float(d.mean())
        spread = float(np.ptp(d))
        p = 1.0 if spread == 0 and mu == 0 else (0.0 if spread == 0 else np.nan)
        return {"mu": mu, "ci_low": float(d.min()), "ci_high": float(d.max()), "p": p, "tau2": 0.0, "k": k}
    v = np.where(v > 0, v, v[v > 0].min())  # an exact study weighs as the most precise other one
    w = 1.0 / v
    mu_fixed = np.sum(w * d) / np.sum(w)
    q = float(np.sum(w * (d - mu_fixed) ** 2))
    c = float(np.sum(w) - np.sum(w**2) / np.sum(w))
    tau2 = max(0.0, (q - (k - 1)) / c) if c > 0 else 0.0
    ws = 1.0 / (v + tau2)
    mu = float(np.sum(ws * d) / np.sum(ws))
    var_hk = float(np.sum(ws * (d - mu) ** 2) / ((k - 1) * np.sum(ws)))
    se_mu = math.sqrt(var_hk)
    tcrit = float(stats.t.ppf(1 - (1 - confidence) / 2, k - 1))
    p = float(2 * stats.t.sf(abs(mu) / se_mu, k - 1)) if se_mu > 0 else (0.0 if mu != 0 else 1.0)
    return {"mu": mu, "ci_low": mu - tcrit * se_mu, "ci_high": mu + tcrit * se_mu, "p": p, "tau2": tau2, "k": k}
