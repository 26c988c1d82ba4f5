"""The paper's equations as pure, batched functions.

Each function names the equation of Bureau & Sebag (2014) (or of Lopes et al. 2012)
that it computes.  Arrays may carry any leading axes (runs, states, ...); nothing
here allocates state or draws random numbers.
"""

from __future__ import annotations

import numpy as np

from ..world.ties import TIE_TOL, tied_with_max

__all__ = [
    "ucb_index",
    "ucb_index_discounted",
    "entropy_from_counts",
    "decay",
    "loo_log_losses",
    "zeta_from_counts",
    "rmax_reward",
    "zeta_rmax_reward",
    "zeta_eb_reward",
    "beb_reward",
    "argmax_random",
]


def ucb_index(q: np.ndarray, n_s: np.ndarray, n_sa: np.ndarray, C: float) -> np.ndarray:
    """UCB index of eq. (2)/(5): ``q + C * sqrt(log n_s / n_sa)``; ``+inf`` where ``n_sa == 0``.

    Parameters
    ----------
    q : (..., A) quality of each arm; n_s : (...,) visits of the state (broadcast
        against the arm axis); n_sa : (..., A) pulls of each arm; C : exploration weight.

    >>> ucb_index(np.array([0.5, 0.0, 1.0]), np.array(4), np.array([2, 2, 0]), C=1.0)
    array([1.33255461, 0.83255461,        inf])
    """
    n_s = np.asarray(n_s, dtype=float)[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        bonus = C * np.sqrt(np.log(np.maximum(n_s, 1.0)) / n_sa)  # eq. 5: C sqrt(log n_t(s) / n_t(s,a))
    return np.where(n_sa > 0, q + bonus, np.inf)


def ucb_index_discounted(q: np.ndarray, n_s: np.ndarray, n_sa_discounted: np.ndarray, C: float) -> np.ndarray:
    """Index of eq. (6): ``q + C sqrt(log n_s / n_ns)`` with ``n_ns = n(s,a) delta^dt``.

    Same as `ucb_index` with a (real-valued) discounted count in the denominator;
    ``+inf`` where the discounted count is 0 (never tried).
    """
    return ucb_index(q, n_s, n_sa_discounted, C)


def entropy_from_counts(counts: np.ndarray) -> np.ndarray:
    """Entropy of the empirical next-state distribution, eq. (7).

    ``H = -sum_s' p log p`` with ``p = n(s,a,s') / n(s,a)``, natural log; 0 for an
    empty row (no data: the internal reward of a first visit is then 0 - 0 = 0).
    Computed as ``log N - (1/N) sum c log c`` over the last axis.

    >>> round(float(entropy_from_counts(np.array([1, 1, 0]))), 6)  # log 2
    0.693147
    >>> float(entropy_from_counts(np.array([0, 0])))
    0.0
    """
    counts = np.asarray(counts, dtype=float)
    n = counts.sum(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        clogc = np.where(counts > 0, counts * np.log(np.where(counts > 0, counts, 1.0)), 0.0).sum(axis=-1)
        h = np.log(np.where(n > 0, n, 1.0)) - clogc / np.where(n > 0, n, 1.0)
    return np.where(n > 0, np.maximum(h, 0.0), 0.0)


def decay(value: np.ndarray, delta: float, dt: np.ndarray) -> np.ndarray:
    """The lazy discount of eq. (6): ``value * delta ** dt`` (``dt`` steps since the last visit).

    >>> float(decay(np.array(2.0), 0.5, np.array(3)))
    0.25
    """
    return value * np.power(delta, dt)


def loo_log_losses(counts: np.ndarray, prior: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Leave-one-out log-loss of the count model, for each outcome (Lopes12, as read by Re23).

    A sample with outcome ``j`` is predicted by the model refit without it:
    ``T^-(j) = (c_j - 1 + prior) / (N - 1 + S prior)``; its loss is ``-log T^-(j)``.

    Returns
    -------
    loss : (..., S) per-outcome loss (meaningful where ``c_j > 0``).
    cv, var : (...,) the count-weighted mean ``CV(D) = (1/N) sum_j c_j loss_j`` and
        variance of the per-sample losses.  Both are 0 for an empty row.
    """
    counts = np.asarray(counts, dtype=float)
    S = counts.shape[-1]
    n = counts.sum(axis=-1, keepdims=True)
    denom = np.maximum(n - 1.0, 0.0) + S * prior
    loss = -np.log(np.maximum(counts - 1.0, 0.0) + prior) + np.log(denom)
    safe_n = np.where(n > 0, n, 1.0)
    cv = (counts * loss).sum(axis=-1, keepdims=True) / safe_n
    var = (counts * (loss - cv) ** 2).sum(axis=-1) / safe_n[..., 0]
    return loss, cv[..., 0], var


def zeta_from_counts(
    counts: np.ndarray,
    recent: np.ndarray,
    *,
    k: int,
    alpha: float,
    prior: float = 0.01,
    initial: float = 10.0,
    floor: float = 1e-3,
) -> np.ndarray:
    """Empirical learning progress zeta(s, a) of Lopes12 (eq. 4's criterion).

    ``zeta = CV(D \\ last k) - CV(D) + alpha * sqrt(var(D))``: how much the
    leave-one-out log-loss dropped thanks to the last `k` samples, plus `alpha`
    times the spread of the per-sample losses.  `initial` while the pair has at
    most `k` samples; never below `floor`.

    Parameters
    ----------
    counts : (..., S) next-state counts of the pair's data D.
    recent : (..., S) counts of its last `k` samples (a sub-multiset of `counts`).

    >>> c = np.array([3.0, 0.0]); recent = np.array([1.0, 0.0])
    >>> bool(zeta_from_counts(c, recent, k=1, alpha=0.0) > 0)   # error fell with the last sample
    True
    """
    counts = np.asarray(counts, dtype=float)
    _, cv_all, var_all = loo_log_losses(counts, prior)
    _, cv_old, _ = loo_log_losses(counts - recent, prior)
    z = cv_old - cv_all + alpha * np.sqrt(var_all)
    n = counts.sum(axis=-1)
    return np.where(n > k, np.maximum(z, floor), initial)


def rmax_reward(r_hat: np.ndarray, n_sa: np.ndarray, m: float | np.ndarray, r_max: float = 1.0) -> np.ndarray:
    """Planning reward of R-Max, eq. (3): ``r_max`` until ``n(s, a) >= m``, then ``r_hat``.

    >>> rmax_reward(np.array([0.2, 0.2]), np.array([1, 5]), m=5)
    array([1. , 0.2])
    """
    return np.where(n_sa >= m, r_hat, r_max)


def zeta_rmax_reward(r_hat: np.ndarray, zeta: np.ndarray, m: float, r_max: float = 1.0) -> np.ndarray:
    """Planning reward of zeta-R-Max, eq. (4): ``r_hat`` if ``zeta < m`` else ``r_max``.

    >>> zeta_rmax_reward(np.array([0.0, 0.0]), np.array([0.5, 0.9]), m=0.9)
    array([0., 1.])
    """
    return np.where(zeta < m, r_hat, r_max)


def zeta_eb_reward(r_hat: np.ndarray, zeta: np.ndarray, beta: float) -> np.ndarray:
    """Planning reward of zeta-EB (Lopes12): ``r_hat + beta / (1 + 1 / sqrt(zeta))``.

    >>> zeta_eb_reward(np.array([0.0]), np.array([1.0]), beta=3.0)
    array([1.5])
    """
    return r_hat + beta / (1.0 + 1.0 / np.sqrt(zeta))


def beb_reward(r_hat: np.ndarray, n_sa: np.ndarray, beta: float, prior_count: float = 0.0) -> np.ndarray:
    """Planning reward of BEB (Kolter & Ng 2009): ``r_hat + beta / (1 + n0 + n(s, a))``.

    >>> beb_reward(np.array([0.0]), np.array([1]), beta=3.0)
    array([1.5])
    """
    return r_hat + beta / (1.0 + prior_count + n_sa)


def argmax_random(values: np.ndarray, u: np.ndarray, tol: float = TIE_TOL) -> np.ndarray:
    """Argmax over the last axis with ties broken uniformly at random.

    Among the entries tied with the maximum (`tied_with_max`: within ``tol * (1 + |max|)``),
    the one with the largest uniform draw `u` (same shape as `values`) wins, so every tied
    entry is equally likely and rounding in the last bits cannot make a preference.

    >>> argmax_random(np.array([[1.0, 3.0, 3.0]]), np.array([[0.9, 0.1, 0.2]]))
    array([2])
    >>> argmax_random(np.array([[1.0, 3.0, 3.0 - 1e-14]]), np.array([[0.9, 0.1, 0.2]]))
    array([2])
    """
    return np.argmax(np.where(tied_with_max(values, tol), u, -1.0), axis=-1)
