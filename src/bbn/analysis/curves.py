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

__all__ = ["RecoveryResult", "area_under_curve", "cumulative_at", "final_value", "time_to_recover", "window_sum"]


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
    ``n_steps - change_step``; ``recovered`` (bool): whether the run
    recovered; ``threshold`` (float): ``(1 + margin) * pre-change level``.
    """

    steps: np.ndarray
    recovered: np.ndarray
    threshold: np.ndarray


def time_to_recover(
    error: np.ndarray,
    change_step: int,
    margin: float = 0.05,
    baseline_window: int = 50,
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
    threshold = (1.0 + margin) * level
    bad = e[:, change_step:] > threshold[:, None]
    # index (relative to change_step) of the last violation, -1 if none
    last_bad = bad.shape[1] - 1 - np.argmax(bad[:, ::-1], axis=1)
    last_bad = np.where(bad.any(axis=1), last_bad, -1)
    steps = (last_bad + 1).astype(int)
    recovered = steps < n - change_step
    return RecoveryResult(steps=steps, recovered=recovered, threshold=threshold)
