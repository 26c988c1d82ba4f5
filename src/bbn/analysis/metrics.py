"""The one registry of per-run metrics: name, label, unit, format, direction and function.

Claims (`bbn.analysis.claims`), sweeps (`bbn.analysis.sweeps`), sensitivity and the figures
(`bbn.report.figures`) take every name, label, format and direction from `METRIC_REGISTRY`; a
metric has one name everywhere, in data files (sweep arrays, the ``metric__<name>`` keys of
`bbn.analysis.claims.summarise`) and in tables.  Each function maps one agent's curves to one
value per run: ``fn(reward (runs, steps), l1 (runs, steps), changes (n,), pve (runs, evals))``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal, Sequence

import numpy as np

from ..engine.config import EXPERIMENTS
from . import curves

__all__ = [
    "Metric",
    "METRIC_REGISTRY",
    "metric",
    "change_windows",
    "T_EARLY",
    "WINDOW_AFTER_CHANGE",
    "RECOVERY_MARGIN",
    "RECOVERY_BASELINE",
    "pre_change_level",
]

T_EARLY = 1000
"""The paper's "after 1,000 steps": cumulative reward over steps 0..999 (cut at the run's end)."""
WINDOW_AFTER_CHANGE = 300
"""Width W of the window after a change: [c, c + W), cut at the next change and at the end."""
RECOVERY_MARGIN = 0.05
"""Recovered = L1 error back within (1 + margin) x its pre-change level, for good."""
RECOVERY_BASELINE = 50
"""Steps before a change that define the pre-change level of the L1 error."""

_CHANGING = ("single-change", "periodic-change")


@dataclass(frozen=True)
class Metric:
    """A per-run summary metric (one value per run of one agent)."""

    name: str
    label: str
    unit: str
    """Unit of its values ("" when it has none)."""
    fmt: str
    """Format spec of its values, differences and CI bounds in tables."""
    cell_fmt: str
    """Format spec of a value annotated in a figure cell (shorter)."""
    better: Literal["higher", "lower"]
    definition: str
    settings: tuple[str, ...]
    """Experiments where it is defined."""
    fn: Callable[..., np.ndarray] | None = None
    """``fn(reward, l1, changes, pve, **constants) -> (runs,)``; None for a spread (see `spread_of`)."""
    spread_of: str | None = None
    """For a variance metric: the metric whose spread (|x - median|) it is."""
    in_claims: bool = True
    """Whether the claims' summaries (`bbn.analysis.claims.summarise`) keep it."""
    needs: tuple[str, ...] = ()
    """Rule constants (`bbn.analysis.claims.RuleConstants` fields) `fn` takes as keyword arguments."""
    decides: bool = True
    """Whether a claim (or a reading of one) is decided on it; False: reported only."""

    @property
    def higher_is_better(self) -> bool:
        return self.better == "higher"


def change_windows(
    change_steps: Sequence[int] | np.ndarray, n_steps: int, width: int = WINDOW_AFTER_CHANGE
) -> list[tuple[int, int]]:
    """``[(start, stop), ...]``: the window after each change, cut at the next change and at the end.

    >>> change_windows([900], 3000)
    [(900, 1200)]
    >>> change_windows([200, 400], 500)
    [(200, 400), (400, 500)]
    """
    if int(width) != width or width < 1:
        raise ValueError(f"`width` must be a positive integer; got {width}")
    cs = [int(c) for c in change_steps]
    ends = cs[1:] + [int(n_steps)]
    return [(c, min(c + width, e)) for c, e in zip(cs, ends)]


def _windows(name: str, reward: np.ndarray, changes: np.ndarray) -> list[tuple[int, int]]:
    if len(changes) == 0:
        raise ValueError(f"`metric` {name!r} needs a change in the run; this experiment has none")
    return change_windows(changes, reward.shape[1])


def _reward_after_change(reward, l1, changes, pve=None, **_):
    return np.mean(
        [curves.window_sum(reward, a, b) for a, b in _windows("reward_after_change", reward, changes)], axis=0
    )


def _l1_excess_after_change(reward, l1, changes, pve=None, **_):
    windows = _windows("l1_excess_after_change", reward, changes)
    # pre-change level: the RECOVERY_BASELINE steps before the change, cut at the previous change
    starts = [max(a - RECOVERY_BASELINE, prev) for (a, _), prev in zip(windows, [0, *changes[:-1]])]
    return np.mean(
        [
            curves.area_under_curve(l1, a, b) - curves.area_under_curve(l1, int(s0), a)
            for (a, b), s0 in zip(windows, starts)
        ],
        axis=0,
    )


def _recovery_time(reward, l1, changes, pve=None, **_):
    _windows("recovery_time", reward, changes)
    return curves.time_to_recover(l1, int(changes[0]), RECOVERY_MARGIN, RECOVERY_BASELINE).steps.astype(float)


def _recovery_time_common(reward, l1, changes, pve=None, *, recovery_threshold=None, **_):
    _windows("recovery_time_common", reward, changes)
    if recovery_threshold is None:
        raise ValueError("`recovery_threshold`: the metric recovery_time_common needs the common threshold")
    res = curves.time_to_recover(l1, int(changes[0]), RECOVERY_MARGIN, RECOVERY_BASELINE, recovery_threshold)
    return res.steps.astype(float)


def pre_change_level(l1: np.ndarray, changes: np.ndarray) -> np.ndarray:
    """Each run's L1 error level before the (first) change: its mean over the `RECOVERY_BASELINE`
    steps before it (the level `recovery_time` returns to)."""
    c = int(changes[0])
    return curves.area_under_curve(l1, c - RECOVERY_BASELINE, c)


def _l1_jump(reward, l1, changes, pve=None, **_):
    _windows("l1_jump", reward, changes)
    c = np.asarray(changes, dtype=int)
    return (l1[:, c] - l1[:, c - 1]).mean(axis=1)


def _cum_reward_from(reward, l1, changes, pve=None, **_):
    start = min(T_EARLY, reward.shape[1] - 1)
    return curves.area_under_curve(np.cumsum(reward, axis=1), start)


def _policy_value_error_final(reward, l1, changes, pve=None, **_):
    return pve[:, -1] if pve is not None and pve.shape[-1] else np.full(reward.shape[0], np.nan)


METRIC_REGISTRY: dict[str, Metric] = {
    m.name: m
    for m in (
        Metric(
            "cum_reward_1000",
            "cumulative reward at t = 1000",
            "reward",
            ".1f",
            ".0f",
            "higher",
            f"sum of the rewards of steps 0..{T_EARLY - 1} (cut at the end of shorter runs)",
            EXPERIMENTS,
            lambda reward, l1, changes, pve=None, **_: curves.cumulative_at(reward, min(T_EARLY, reward.shape[1])),
        ),
        Metric(
            "cum_reward_final",
            "cumulative reward at the final step",
            "reward",
            ".1f",
            ".0f",
            "higher",
            "sum of the rewards of every step",
            EXPERIMENTS,
            lambda reward, l1, changes, pve=None, **_: curves.cumulative_at(reward, reward.shape[1]),
        ),
        Metric(
            "cum_reward_auc",
            "AUC of the cumulative-reward curve",
            "reward",
            ".1f",
            ".0f",
            "higher",
            "mean over steps of the running cumulative reward (the area under the curve of the "
            "paper's left panels, divided by the number of steps)",
            EXPERIMENTS,
            lambda reward, l1, changes, pve=None, **_: curves.area_under_curve(np.cumsum(reward, axis=1)),
        ),
        Metric(
            "cum_reward_auc_from_1000",
            "AUC of the cumulative-reward curve from t = 1000 on",
            "reward",
            ".1f",
            ".0f",
            "higher",
            f"mean over the steps {T_EARLY}..T-1 of the running cumulative reward (the curve of the paper's "
            f"left panels from step {T_EARLY} on; from the last step in shorter runs)",
            EXPERIMENTS,
            _cum_reward_from,
        ),
        Metric(
            "reward_after_change",
            "reward in the window after a change",
            "reward",
            ".1f",
            ".0f",
            "higher",
            f"sum of the rewards in [c, c + W), W = {WINDOW_AFTER_CHANGE}, cut at the next change and at "
            "the end; the mean over the changes c (single change: [900, 1200))",
            _CHANGING,
            _reward_after_change,
        ),
        Metric(
            "l1_final",
            "final L1 transition error",
            "",
            ".4f",
            ".2f",
            "lower",
            "average L1 transition error at the last step",
            EXPERIMENTS,
            lambda reward, l1, changes, pve=None, **_: curves.final_value(l1),
        ),
        Metric(
            "l1_auc",
            "AUC of the L1 transition error",
            "",
            ".4f",
            ".2f",
            "lower",
            "mean over steps of the average L1 transition error",
            EXPERIMENTS,
            lambda reward, l1, changes, pve=None, **_: curves.area_under_curve(l1),
        ),
        Metric(
            "l1_excess_after_change",
            "excess L1 error after a change",
            "",
            ".4f",
            ".2f",
            "lower",
            f"mean L1 error in the window after a change minus its mean over the {RECOVERY_BASELINE} "
            "steps before it (cut at the previous change); the mean over the changes",
            _CHANGING,
            _l1_excess_after_change,
        ),
        Metric(
            "recovery_time",
            "time to recover (L1 error)",
            "steps",
            ".1f",
            ".0f",
            "lower",
            f"steps after the change until the L1 error is back within (1 + {RECOVERY_MARGIN}) x its mean "
            f"over the {RECOVERY_BASELINE} steps before the change and stays there "
            "(`bbn.analysis.curves.time_to_recover`); runs that never recover count as the remaining run length",
            ("single-change",),
            _recovery_time,
        ),
        Metric(
            "recovery_time_common",
            "time to recover a common L1 level",
            "steps",
            ".1f",
            ".0f",
            "lower",
            "steps after the change until the L1 error is at or below a threshold common to every agent, "
            f"(1 + {RECOVERY_MARGIN}) x the lowest mean pre-change level among the paper's four agents in the "
            "published runs (`RuleConstants.recovery_threshold`), and stays there; runs that never get there "
            "count as the remaining run length (a restricted mean)",
            ("single-change",),
            _recovery_time_common,
            needs=("recovery_threshold",),
        ),
        Metric(
            "l1_pre_change",
            "pre-change L1 level",
            "",
            ".4f",
            ".3f",
            "lower",
            f"mean L1 error over the {RECOVERY_BASELINE} steps before the change (the level `recovery_time` "
            "returns to; reported, and the basis of the common threshold)",
            ("single-change",),
            lambda reward, l1, changes, pve=None, **_: pre_change_level(l1, changes),
            decides=False,
        ),
        Metric(
            "l1_jump",
            "jump of the L1 error at a change",
            "",
            ".4f",
            ".3f",
            "higher",
            "L1 error after the first step of the changed world minus the step before, the mean over the "
            "changes (how much of the change the agent's error sees; reported with the change sizes)",
            _CHANGING,
            _l1_jump,
            decides=False,
        ),
        Metric(
            "spread_cum_reward_final",
            "spread of the final cumulative reward",
            "reward",
            ".1f",
            ".0f",
            "lower",
            "|x - median(x)| of the final cumulative reward (Brown-Forsythe deviations)",
            EXPERIMENTS,
            spread_of="cum_reward_final",
        ),
        Metric(
            "spread_l1_final",
            "spread of the final L1 error",
            "",
            ".4f",
            ".2f",
            "lower",
            "|x - median(x)| of the final L1 error (Brown-Forsythe deviations)",
            EXPERIMENTS,
            spread_of="l1_final",
        ),
        Metric(
            "policy_value_error_final",
            "final policy value error",
            "reward",
            ".4f",
            ".2f",
            "lower",
            "V*(s0) - V^pi(s0) at the last evaluation",
            EXPERIMENTS,
            _policy_value_error_final,
            in_claims=False,
        ),
    )
}


def metric(name: str) -> Metric:
    """The registered metric `name` (ValueError naming `metric` otherwise)."""
    if name not in METRIC_REGISTRY:
        raise ValueError(f"`metric` must be one of {', '.join(METRIC_REGISTRY)}; got {name!r}")
    return METRIC_REGISTRY[name]
