r"""Vectorised KL-UCB index for Bernoulli rewards.

Implements the KL-UCB upper confidence index of Garivier & Cappé
("The KL-UCB Algorithm for Bounded Stochastic Bandits and Beyond",
COLT 2011) for Bernoulli (or, more generally, [0, 1]-bounded) rewards.
For an arm with empirical mean :math:`\hat p` computed from :math:`n`
pulls, and an exploration budget :math:`\beta` (typically
:math:`\beta = \ln t` or :math:`\ln t + c \ln \ln t`, chosen by the
caller), the index is

.. math::

    U(\hat p, n, \beta) = \max\{\, q \in [\hat p, 1] :
                               n \, \mathrm{kl}(\hat p, q) \le \beta \,\},

where :math:`\mathrm{kl}(p, q) = p \ln\frac{p}{q}
+ (1 - p) \ln\frac{1 - p}{1 - q}` is the Bernoulli Kullback-Leibler
divergence (with :math:`0 \ln 0 = 0`).

:func:`klucb_index` is meant to be called once per step of a simulation
on small arrays (e.g. shape ``(20, 5)``: replications x arms). It is pure
NumPy, performs a fixed number of bisection steps over the whole array
(no Python loop over elements), allocates a handful of work buffers per
call and none per iteration, keeps no global state, and validates
nothing; use :func:`check_inputs` once at configuration time.
:func:`scalar_klucb_reference` is a slow plain-Python reference used by
the tests.

Edge cases of :func:`klucb_index` (clipped ``mean`` written ``p``):

* ``count == 0`` -> ``+inf``: an untried arm has an infinite index, so
  any index-maximising policy pulls it first. This takes precedence
  over all other rules.
* ``p == 1`` -> ``1``.
* ``log_budget <= 0`` -> ``p`` exactly (only ``q = p`` is feasible, or
  nothing is, in which case ``p`` is returned by convention).
* Huge counts -> index close to ``p`` (the bracket width shrinks like
  ``sqrt(2 p (1-p) beta / n)``).

Hot-path contract: :func:`klucb_index` does no validation. The caller
guarantees that the inputs are broadcastable, numeric, ``count >= 0`` and
``mean`` is (up to float error) in ``[0, 1]``, e.g. via
:func:`check_inputs` at configuration time. NaN inputs propagate in
unspecified ways.
"""

from __future__ import annotations

import math
import timeit

import numpy as np

__all__ = [
    "EPS",
    "bernoulli_kl",
    "check_inputs",
    "klucb_index",
    "scalar_klucb_reference",
]

#: Clipping constant for the second argument of :func:`bernoulli_kl`:
#: ``q`` is clipped to ``[EPS, 1 - EPS]`` so that the divergence stays
#: finite (``kl(p, 0)`` and ``kl(p, 1)`` are infinite for ``0 < p < 1``).
EPS = 1e-15

# Smallest positive normal float64; used so that ``p * log(max(p, _TINY))``
# is exactly 0 for p == 0 (the convention 0 ln 0 = 0) without NaNs.
_TINY = float(np.finfo(np.float64).tiny)


def bernoulli_kl(p, q, eps=EPS):
    r"""Elementwise Bernoulli Kullback-Leibler divergence.

    .. math::

        \mathrm{kl}(p, q) = p \ln\frac{p}{q}
                          + (1 - p) \ln\frac{1 - p}{1 - q},

    with the convention :math:`0 \ln 0 = 0`.

    Parameters
    ----------
    p : array_like
        First argument (a mean); clipped to ``[0, 1]``.
    q : array_like
        Second argument; clipped to ``[eps, 1 - eps]`` so that the result
        is finite (at most about ``-ln(eps)``, i.e. ~34.5 for the default).
    eps : float, optional
        Clipping constant for `q`, default :data:`EPS` (``1e-15``).

    Returns
    -------
    ndarray
        ``kl(p, q) >= 0``, broadcast shape of `p` and `q`.

    Examples
    --------
    ``kl(0, q) = -ln(1 - q)`` and ``kl(1/2, 9/10) = ln(5/3)``:

    >>> import numpy as np
    >>> bool(np.allclose(bernoulli_kl([0.0, 0.5], [0.5, 0.9]),
    ...                  [np.log(2.0), np.log(5.0 / 3.0)]))
    True
    """
    p = np.clip(np.asarray(p, dtype=np.float64), 0.0, 1.0)
    q = np.clip(np.asarray(q, dtype=np.float64), eps, 1.0 - eps)
    omp = 1.0 - p
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        out = p * np.log(np.maximum(p, _TINY) / q)
        out = out + omp * np.log(np.maximum(omp, _TINY) / (1.0 - q))
    # Rounding can produce tiny negatives when q ~ p.
    return np.maximum(out, 0.0)


def check_inputs(mean, count):
    """Validate KL-UCB inputs (configuration time, not the hot path).

    :func:`klucb_index` deliberately performs no validation. Call this
    once (e.g. when a simulation is configured, or in debug mode) to make
    sure the arrays it will receive are sane.

    Parameters
    ----------
    mean : array_like
        Empirical means; must be finite and in ``[0, 1]``.
    count : array_like
        Numbers of pulls; must be non-negative and not NaN, and
        broadcastable with `mean`.

    Raises
    ------
    ValueError
        With a message naming the offending parameter (``mean`` or
        ``count``).
    """
    try:
        m = np.asarray(mean, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"mean must be a numeric array: {exc}") from exc
    try:
        n = np.asarray(count, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"count must be a numeric array: {exc}") from exc
    if not np.all(np.isfinite(m)):
        raise ValueError("mean must be finite (no NaN/inf)")
    if np.any((m < 0.0) | (m > 1.0)):
        raise ValueError(f"mean must lie in [0, 1]; got min {m.min()!r}, max {m.max()!r}")
    if np.any(np.isnan(n)):
        raise ValueError("count must not contain NaN")
    if np.any(n < 0.0):
        raise ValueError(f"count must be non-negative; got min {n.min()!r}")
    try:
        np.broadcast_shapes(m.shape, n.shape)
    except ValueError as exc:
        raise ValueError(f"count shape {n.shape} is not broadcastable with mean shape {m.shape}") from exc


def klucb_index(mean, count, log_budget, *, precision=1e-6, max_iter=50):
    r"""Vectorised Bernoulli KL-UCB index: elementwise
    :math:`U = \max\{q \in [\hat p, 1] : n \, \mathrm{kl}(\hat p, q) \le \beta\}`.

    With :math:`\hat p` = `mean`, :math:`n` = `count`, :math:`\beta` =
    `log_budget`, by bisection on :math:`[\hat p, 1]` (:func:`_bisect`):
    ``min(ceil(log2(1 / precision)), max_iter)`` steps (20 for the default
    ``precision=1e-6``), the same for all elements. The result is the lower
    end of the final bracket, so ``n * kl(mean, U) <= log_budget`` holds (up
    to float rounding) and the true maximiser lies in
    ``[U, U + (1 - mean) * 2**-k]`` (``k`` steps), i.e. within `precision`
    of `U` unless capped by `max_iter`. Returns an array of the broadcast
    shape of the three inputs (0-d for scalars), values in ``[mean, 1]`` or
    ``+inf``. The edge cases (``count == 0`` -> ``+inf`` first) and the
    hot-path contract (no validation) are in the module docstring.

    Parameters
    ----------
    mean : array_like
        Empirical means :math:`\hat p`; values slightly outside ``[0, 1]``
        (float error) are clipped.
    count : array_like
        Numbers of pulls :math:`n \ge 0` (int or float).
    log_budget : array_like
        Exploration budget :math:`\beta`, e.g. ``log(t)`` or
        ``log(t) + c * log(log(t))``, computed by the caller.
    precision, max_iter : float, int, optional
        Target absolute precision on the index (default ``1e-6``) and cap
        on the number of bisection steps (default 50).

    Examples
    --------
    ``kl(0, q) = -ln(1 - q)``: one pull and a budget of ``ln 2`` give 1/2;
    ``kl(1/2, q) = ln 2`` means ``q = (2 + sqrt(3)) / 4 = 0.9330127...``;
    ``mean = 1`` gives 1 and an untried arm ``+inf``:

    >>> import numpy as np
    >>> idx = klucb_index(np.array([0.0, 0.5, 1.0, 0.3]),
    ...                   np.array([1, 1, 7, 0]), np.log(2.0))
    >>> np.round(idx, 5).tolist()
    [0.5, 0.93301, 1.0, inf]
    """
    p = np.clip(np.asarray(mean, dtype=np.float64), 0.0, 1.0)
    n = np.asarray(count, dtype=np.float64)
    b = np.asarray(log_budget, dtype=np.float64)
    shape = np.broadcast_shapes(p.shape, n.shape, b.shape)
    n_iter = max(1, min(int(math.ceil(math.log2(1.0 / precision))), int(max_iter)))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        omp = 1.0 - p
        # thr = p ln p + (1-p) ln(1-p) - b / n   (negative entropy - slack)
        thr = p * np.log(np.maximum(p, _TINY))
        thr += omp * np.log(np.maximum(omp, _TINY))
        thr = thr - b / n  # may broadcast up to `shape`
        lo = _bisect(p, omp, b > 0.0, thr, n_iter, shape)
        np.copyto(lo, np.inf, where=(n == 0.0))
    return lo


def _bisect(p, omp, budget_positive, thr, n_iter, shape):
    """The lower ends ``lo`` (`shape`) after `n_iter` bisection steps of :func:`klucb_index`.

    The bracket is ``[lo, lo + 2h]``, starting at ``lo = p`` with width
    ``1 - p``, or 0 where the budget is <= 0 (then the index is exactly
    p). Its width is deterministic: mid = lo + h, h halves every step;
    lo moves to mid where mid is feasible. The feasibility test is
    evaluated as
    ``p ln q + (1-p) ln(1-q) >= thr`` with
    ``thr = p ln p + (1-p) ln(1-p) - beta / n`` (cross-entropy form, so
    the entropy of ``p`` is computed once per call); its absolute rounding
    error is ~1e-16, which is negligible against ``beta / n`` for any
    realistic count. q never needs clipping: q == 1 (p < 1) gives -inf ->
    infeasible, which is correct; q == 0 only occurs with h == 0, where
    nothing moves. Called under the caller's ``np.errstate``; the work
    buffers are allocated once per call, none per step.
    """
    lo = np.empty(shape)
    lo[...] = p
    h = np.empty(shape)
    np.multiply(omp, budget_positive, out=h)
    q = np.empty(shape)
    t = np.empty(shape)
    ok = np.empty(shape, dtype=bool)
    for _ in range(n_iter):
        h *= 0.5
        np.add(lo, h, out=q)
        np.log1p(np.negative(q, out=t), out=t)
        t *= omp
        np.log(q, out=q)
        q *= p
        q += t
        np.greater_equal(q, thr, out=ok)
        np.add(lo, h, out=lo, where=ok)
    return lo


def _scalar_kl(p, q):
    """Plain-Python Bernoulli KL for the reference (0 ln 0 = 0)."""
    out = 0.0
    if p > 0.0:
        if q <= 0.0:
            return math.inf
        out += p * math.log(p / q)
    if p < 1.0:
        if q >= 1.0:
            return math.inf
        out += (1.0 - p) * math.log((1.0 - p) / (1.0 - q))
    return out


def scalar_klucb_reference(mean, count, log_budget, precision=1e-12):
    """Slow scalar KL-UCB index by plain bisection (test reference only).

    Same definition and edge-case conventions as :func:`klucb_index`
    (``count == 0`` -> ``inf``; mean clipped to ``[0, 1]``; ``mean == 1``
    -> 1; ``log_budget <= 0`` -> mean), but evaluated directly as
    ``count * kl(mean, q) <= log_budget`` with :mod:`math`, bisecting
    until the bracket is narrower than `precision`. Returns the lower end
    of the final bracket.

    Parameters
    ----------
    mean, count, log_budget : float
        Scalars.
    precision : float, optional
        Bracket width at termination (default ``1e-12``).

    Returns
    -------
    float
    """
    mean = min(max(float(mean), 0.0), 1.0)
    count = float(count)
    log_budget = float(log_budget)
    if count == 0.0:
        return math.inf
    if mean >= 1.0 or log_budget <= 0.0:
        return mean
    lo, hi = mean, 1.0
    while hi - lo > precision:
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:  # bracket at float resolution
            break
        if count * _scalar_kl(mean, mid) <= log_budget:
            lo = mid
        else:
            hi = mid
    return lo


def _bench(shape=(20, 5), number=2000, repeat=5, seed=0):
    """Micro-benchmark: print the time per :func:`klucb_index` call."""
    rng = np.random.default_rng(seed)
    mean = rng.random(shape)
    count = rng.integers(0, 1000, size=shape).astype(np.float64)
    log_budget = math.log(10_000.0)
    timer = timeit.Timer(lambda: klucb_index(mean, count, log_budget))
    best = min(timer.repeat(repeat=repeat, number=number)) / number
    print(
        f"klucb_index on {shape} array (precision=1e-6, 20 bisection steps): "
        f"{best * 1e6:.1f} us per call (best of {repeat} x {number})"
    )
    return best


if __name__ == "__main__":
    _bench()
