"""Per-run summary metrics of learning curves: cumulative reward, windows, areas, final
values and the time to recover after a change.

Raw per-step data are arrays shaped ``(n_runs, n_steps)`` (one row per independent run);
each function here reduces them to ``(n_runs,)``.  The two-sample comparisons of those
values are `bbn.analysis.stats` (which re-exports these functions).

>>> import numpy as np
>>> cumulative_at(np.array([[1.0, 2.0, 3.0], [0.0, 1.0, 1.0]]), 2)
array([3., 1.])
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "RecoveryResult",
    "area_under_curve",
    "cumulative_at",
    "final_value",
    "kaplan_meier",
    "time_to_recover",
    "window_sum",
]


def _runs_steps(x: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 2 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"`{name}` must be a non-empty 2-D array (runs, steps)")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"`{name}` must contain only finite values")
    return arr


def check_int_in(value: int, name: str, low: int, high: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"`{name}` must be an integer")
    if not low <= value <= high:
        raise ValueError(f"`{name}` must be in [{low}, {high}], got {value}")
    return int(value)


def cumulative_at(reward: np.ndarray, t: int) -> np.ndarray:
    """Cumulative reward of each run over the first ``t`` steps.

    Parameters
    ----------
    reward : array_like, shape (runs, steps)
        Reward per step.
    t : int
        Number of steps to sum (steps ``0 .. t-1``), ``1 <= t <= steps``.

    Returns
    -------
    numpy.ndarray, shape (runs,)
    """
    r = _runs_steps(reward, "reward")
    t = check_int_in(t, "t", 1, r.shape[1])
    return r[:, :t].sum(axis=1)


def window_sum(reward: np.ndarray, start: int, stop: int) -> np.ndarray:
    """Sum of ``reward[:, start:stop]`` per run (``0 <= start < stop <= steps``)."""
    r = _runs_steps(reward, "reward")
    start = check_int_in(start, "start", 0, r.shape[1] - 1)
    stop = check_int_in(stop, "stop", start + 1, r.shape[1])
    return r[:, start:stop].sum(axis=1)


def area_under_curve(values: np.ndarray, start: int = 0, stop: int | None = None) -> np.ndarray:
    """Normalised area under each run's curve over ``[start, stop)``.

    The area is the *mean* of ``values[:, start:stop]`` over steps, i.e. the
    rectangle-rule area divided by the window length.  Normalising makes the
    metric comparable across windows of different length and keeps it in the
    units of ``values``; multiply by ``stop - start`` for the raw area.

    Parameters
    ----------
    values : array_like, shape (runs, steps)
    start : int, default 0
    stop : int or None, default None (= steps)

    Returns
    -------
    numpy.ndarray, shape (runs,)
    """
    v = _runs_steps(values, "values")
    n = v.shape[1]
    stop = n if stop is None else stop
    start = check_int_in(start, "start", 0, n - 1)
    stop = check_int_in(stop, "stop", start + 1, n)
    return v[:, start:stop].mean(axis=1)


def final_value(values: np.ndarray, last: int = 1) -> np.ndarray:
    """Mean of the last ``last`` steps of each run (``1 <= last <= steps``)."""
    v = _runs_steps(values, "values")
    last = check_int_in(last, "last", 1, v.shape[1])
    return v[:, -last:].mean(axis=1)


@dataclass(frozen=True)
class RecoveryResult:
    """Result of :func:`time_to_recover` (arrays of shape ``(runs,)``).

    ``steps`` (int): steps after the change until recovery, censored at
    ``horizon = n_steps - change_step`` (their mean is a restricted mean time to
    recovery); ``recovered`` (bool): whether the run recovered; ``threshold``
    (float): ``(1 + margin) * pre-change level``, or the common threshold given;
    ``level`` (float): the pre-change level.
    """

    steps: np.ndarray
    recovered: np.ndarray
    threshold: np.ndarray
    level: np.ndarray
    horizon: int


def time_to_recover(
    error: np.ndarray,
    change_step: int,
    margin: float = 0.05,
    baseline_window: int = 50,
    threshold: float | None = None,
) -> RecoveryResult:
    """Steps needed for the error to return to its pre-change level.

    The pre-change level of a run is the mean of
    ``error[:, change_step - baseline_window:change_step]`` and the threshold
    is ``(1 + margin) * level``.  Recovery happens at the first step
    ``k >= change_step`` such that ``error[:, j] <= threshold`` for *every*
    ``j >= k`` (the error stays within the band until the end); the recovery
    time is ``k - change_step`` (0 if the error never leaves the band).  Runs
    whose last step is still above the threshold are censored with
    ``n_steps - change_step`` and ``recovered=False``.

    Parameters
    ----------
    error : array_like, shape (runs, steps)
        Non-negative error per step (e.g. L1 transition-model error).
    change_step : int
        Index of the first step after the environment change,
        ``baseline_window <= change_step < steps``.
    margin : float, default 0.05
        Relative tolerance, ``margin >= 0``.
    baseline_window : int, default 50
        Number of pre-change steps defining the pre-change level (>= 1).
    threshold : float or None, default None
        A threshold common to every run (and agent) instead of ``(1 + margin) * level``.

    Returns
    -------
    RecoveryResult

    Examples
    --------
    >>> err = np.array([[1.0, 1.0, 5.0, 2.0, 1.0, 1.0]])
    >>> res = time_to_recover(err, change_step=2, baseline_window=2)
    >>> res.steps, res.recovered
    (array([2]), array([ True]))
    """
    e = _runs_steps(error, "error")
    n = e.shape[1]
    baseline_window = check_int_in(baseline_window, "baseline_window", 1, n - 1)
    change_step = check_int_in(change_step, "change_step", baseline_window, n - 1)
    if not np.isfinite(margin) or margin < 0:
        raise ValueError("`margin` must be a finite number >= 0")
    level = e[:, change_step - baseline_window : change_step].mean(axis=1)
    if threshold is not None and not (np.isfinite(threshold) and threshold >= 0):
        raise ValueError(f"`threshold` must be a finite number >= 0; got {threshold}")
    band = (1.0 + margin) * level if threshold is None else np.full(e.shape[0], float(threshold))
    bad = e[:, change_step:] > band[:, None]
    # index (relative to change_step) of the last violation, -1 if none
    last_bad = bad.shape[1] - 1 - np.argmax(bad[:, ::-1], axis=1)
    last_bad = np.where(bad.any(axis=1), last_bad, -1)
    steps = (last_bad + 1).astype(int)
    recovered = steps < n - change_step
    return RecoveryResult(steps=steps, recovered=recovered, threshold=band, level=level, horizon=n - change_step)


def kaplan_meier(steps: np.ndarray, recovered: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The Kaplan-Meier estimate of the share of runs not yet recovered: ``(times, survival)``, the
    step function that is ``survival[i]`` from ``times[i]`` on (``times[0] = 0``, ``survival[0] = 1``).
    Runs with ``recovered`` False are censored at their `steps`.

    >>> kaplan_meier(np.array([2, 3, 5]), np.array([True, False, True]))
    (array([0, 2, 5]), array([1.        , 0.66666667, 0.        ]))
    """
    t = np.asarray(steps, dtype=int)
    ok = np.asarray(recovered, dtype=bool)
    if t.ndim != 1 or t.shape != ok.shape or t.size == 0:
        raise ValueError("`steps` and `recovered` must be 1-D arrays of the same non-zero length")
    times, surv, s = [0], [1.0], 1.0
    for u in np.unique(t[ok]):
        at_risk = np.count_nonzero(t >= u)
        s *= 1.0 - np.count_nonzero((t == u) & ok) / at_risk
        if u == 0:  # recovered at once (the error never left its band)
            surv[0] = s
            continue
        times.append(int(u))
        surv.append(s)
    return np.array(times), np.array(surv)
