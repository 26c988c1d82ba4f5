"""Decisions that rounding cannot flip: the tie rule of every choice made by comparing computed values.

A linear solve or a BLAS product returns values the mathematics makes equal (R-Max's optimistic
values, untried pairs, symmetric cells) equal only up to their last bits, and those bits differ
between CPUs: the BLAS library picks its kernels by CPU, numpy its SIMD loops.  A choice by
exact comparison would let those bits decide a trajectory.  So every argmax of the package (the
agents' actions, policy improvement, greedy evaluation) treats the entries within
``TIE_TOL * (1 + |max|)`` of the maximum as tied, and then breaks the tie by a rule that does not
look at the values (the run's uniform draws, or the lowest index).
"""

from __future__ import annotations

import numpy as np

__all__ = ["TIE_TOL", "tied_with_max", "argmax_first", "max_last"]

#: Relative tolerance of the tie rule.  1e-9 is about 10^7 times the
#: rounding error of these computations (a few ulps of values of order 1 to 100) and far below any
#: difference the algorithms mean (rewards are 0, +-1; UCB bonuses are of order 0.1 to 10).
TIE_TOL = 1e-9


def max_last(values: np.ndarray) -> np.ndarray:
    """``values.max(axis=-1)``, for a short last axis (the actions) as an elementwise maximum per
    entry: about 10x faster than numpy's reduction over 4 or 5 entries, and the same values (max is
    exact; NaN propagates as in the reduction).  A last axis over 16 entries is numpy's reduction.

    >>> max_last(np.array([[1.0, 3.0, 2.0], [0.0, -1.0, np.nan]]))
    array([ 3., nan])
    """
    n = values.shape[-1]
    if n > 16 or n < 2:
        return values.max(axis=-1)
    out = np.maximum(values[..., 0], values[..., 1])
    for a in range(2, n):
        np.maximum(out, values[..., a], out=out)
    return out


def tied_with_max(values: np.ndarray, tol: float = TIE_TOL) -> np.ndarray:
    """Boolean mask of the entries tied with the maximum over the last axis.

    An entry is tied when it is within ``tol * (1 + |max|)`` of the maximum (`TIE_TOL`); an
    infinite maximum ties only with the entries equal to it.  ``tol=0`` is exact equality.

    >>> tied_with_max(np.array([[1.0, 3.0, 3.0 - 1e-14], [np.inf, 1.0, np.inf]]))
    array([[False,  True,  True],
           [ True, False,  True]])
    """
    best = max_last(values)[..., None]
    if tol == 0.0:
        return values == best
    with np.errstate(invalid="ignore"):  # inf - inf: such rows are decided by equality alone
        return (values == best) | (values >= best - tol * (1.0 + np.abs(best)))


def argmax_first(values: np.ndarray, tol: float = TIE_TOL) -> np.ndarray:
    """Argmax over the last axis, the lowest index among the entries tied with the maximum
    (`tied_with_max`): the deterministic choice of the planners and of greedy evaluation.

    >>> argmax_first(np.array([[1.0, 3.0 - 1e-14, 3.0]]))
    array([1])
    """
    return np.argmax(tied_with_max(values, tol), axis=-1)
