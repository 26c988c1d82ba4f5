"""Robustness to the hyper-parameters (C8, the paper's stated goal), decided from the sweeps of
`bbn.analysis.sweeps` by the rule `ROBUSTNESS_RULE`, stated in notebook 06 before the numbers."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence, cast

import numpy as np
import pandas as pd

from ..engine.config import EXPERIMENTS
from .sweep_files import SweepResult
from .sweep_grid import GRIDS, Sweep
from .sweeps import load_sweep_file

__all__ = [
    "robustness_table",
    "ROBUSTNESS_RULE",
    "VERDICT_METRICS",
    "NOISE_SEMS",
    "robustness_verdict",
    "robustness_from_files",
    "local_verdict",
    "comparative_verdict",
    "ZETA_BASELINES",
    "READINGS",
]


def _local_block(sweep: Sweep, arr: np.ndarray) -> np.ndarray:
    """Cells within one grid step of the default in every swept parameter (all if no default)."""
    sl = []
    for d, n in zip(sweep.default_index(), sweep.shape):
        sl.append(slice(None) if d is None else slice(max(d - 1, 0), min(d + 2, n)))
    return arr[tuple(sl)]


def robustness_table(
    results: Sequence[SweepResult],
    metric: str = "cum_reward_final",
    extra_agents: Mapping[str, Mapping[str, float]] | None = None,
):
    """One row per (setting, agent): how much the grid moves `metric`, against the gap between agents.

    `extra_agents` ``{setting: {agent: mean}}``: agents that are not swept but count in the
    between-agent gap with their mean at their defaults (e.g. epsilon-greedy, from the
    experiments; `bbn.analysis.sensitivity.C8_YARDSTICKS`).  None: the swept agents only.

    Columns: ``default`` (cell mean at the agent's default values), ``local_spread``
    (max - min of the cell means within one grid step of the default: factor 2 in
    each parameter for the default grids), ``grid_spread`` (max - min over the whole
    grid), ``spread_p1``, ``spread_p2`` (the local spread along the first / second
    parameter alone, the other at its default), ``between_agents`` (max - min over the
    agents' defaults in the same setting),
    ``local_ratio`` and ``grid_ratio`` (spread / between_agents), ``sem_median`` (the
    median standard error of a cell mean: the noise floor) and ``robust``
    (``local_ratio < 1``).
    """
    rows = []
    for r in results:
        m = r.mean(metric)
        d = r.sweep.default_index()
        default = float(m[d]) if None not in d else np.nan
        local = _local_block(r.sweep, m)
        axis_spreads = {}
        for k in range(2):  # along one parameter, the other at its default, within the block
            if k < m.ndim and None not in d:
                line = _local_block(r.sweep, m)[
                    tuple(slice(None) if j == k else min(cast(int, d[j]), 1) for j in range(m.ndim))
                ]
                axis_spreads[f"spread_p{k + 1}"] = float(np.ptp(line))
            else:
                axis_spreads[f"spread_p{k + 1}"] = np.nan
        rows.append(
            {
                "setting": r.sweep.experiment,
                "agent": r.sweep.agent,
                "params": " x ".join(r.sweep.params),
                "default": default,
                "local_spread": float(np.ptp(local)),
                **axis_spreads,
                "grid_spread": float(np.ptp(m)),
                "grid_min": float(m.min()),
                "grid_max": float(m.max()),
                "sem_median": float(np.median(r.sem(metric))),
            }
        )
    df = pd.DataFrame(rows)
    extra = {e: list(v.values()) for e, v in (extra_agents or {}).items()}
    gap = {
        e: float(np.ptp([*x.dropna(), *extra.get(e, ())])) if x.notna().any() else np.nan
        for e, x in df.groupby("setting")["default"]
    }
    df["between_agents"] = df["setting"].map(gap)
    with np.errstate(divide="ignore", invalid="ignore"):
        df["local_ratio"] = df["local_spread"] / df["between_agents"]
        df["grid_ratio"] = df["grid_spread"] / df["between_agents"]
    df["robust"] = df["local_ratio"] < 1.0
    return df


#: The metrics the robustness verdict uses.
VERDICT_METRICS = ("cum_reward_final", "l1_final")
#: A local spread below this many median standard errors of a cell mean may be noise.
NOISE_SEMS = 3.0

#: The zeta baselines C8's comparative reading measures BBN against (the paper compares BBN with them).
ZETA_BASELINES = ("zeta-rmax", "zeta-eb")
#: C8's readings: "comparative" decides it (the paper's stated goal, read against the zeta baselines);
#: "absolute" is the rule of this artifact's first version.
READINGS = ("comparative", "absolute")

#: The rule of `robustness_verdict`, stated before any number (notebook 06 shows it verbatim).
ROBUSTNESS_RULE = """\
**Rule (robustness to hyper-parameters).** The paper states the robustness of BBN w.r.t. its
hyper-parameters as the goal of its experiments, and its conclusion reads its results as showing it;
it states no yardstick. For each setting, each agent and each of two metrics (final cumulative
reward, final L1 transition error), take the cells of the agent's sweep within one grid step of its
paper values: each of the two parameters halved, kept or doubled (gamma and delta through their
horizon 1/(1 - gamma)), a 3 x 3 block. Its *local spread* is max - min of the cell means (20 runs per
cell); the *local ratio* divides it by the *between-agent gap* (max - min, over the four swept agents
BBN, BBN-ns, zeta-R-Max and zeta-EB, of their means at their paper values in the same setting), so
that the ratios of all agents share one scale.

- **Comparative reading (decides C8).** BBN is more robust than the baselines it is compared with:
  **supported** if BBN's local spread is below both zeta baselines' (zeta-R-Max, zeta-EB) on both
  metrics in all three settings; **contradicted** if, in some setting and metric, a zeta baseline's
  local spread is below BBN's by more than 3 median standard errors of a cell mean (the larger of the
  two agents'; so it is not noise); **inconclusive** otherwise.
- **Absolute reading** (the rule of this artifact's first version, an alternative): **supported** if
  BBN's local ratio is below 1 on both metrics in all three settings (halving or doubling its
  parameters moves its result less than the choice of algorithm does); **contradicted** if in some
  setting, on some metric, the ratio is at least 1 and the local spread is more than 3 median
  standard errors of a cell mean; **inconclusive** otherwise.

BBN-ns and the two baselines get the same numbers, and so does the whole grid (factor 8 each way for
C, 4 for the others).
"""


def local_verdict(local_ratio: float, local_spread: float, sem_median: float) -> str:
    """The verdict of one (setting, metric) under the absolute reading of `ROBUSTNESS_RULE`.

    >>> local_verdict(0.7, 50.0, 5.0), local_verdict(1.3, 50.0, 5.0), local_verdict(1.3, 10.0, 5.0)
    ('supported', 'contradicted', 'inconclusive')
    """
    if local_ratio < 1.0:
        return "supported"
    return "contradicted" if local_spread > NOISE_SEMS * sem_median else "inconclusive"


def comparative_verdict(spread: float, sem: float, others: Sequence[tuple[float, float]]) -> str:
    """The verdict of one (setting, metric) under the comparative reading: BBN's local `spread` (and
    the median SEM of its cells) against each ``(spread, sem)`` of `others`.

    >>> comparative_verdict(10.0, 1.0, [(20.0, 1.0), (15.0, 2.0)])
    'supported'
    >>> comparative_verdict(20.0, 1.0, [(10.0, 1.0)]), comparative_verdict(11.0, 1.0, [(10.0, 1.0)])
    ('contradicted', 'inconclusive')
    """
    if all(spread < s for s, _ in others):
        return "supported"
    if any(spread - s > NOISE_SEMS * max(sem, e) for s, e in others):
        return "contradicted"
    return "inconclusive"


def _combine(verdicts: Sequence[str]) -> str:
    if "contradicted" in verdicts:
        return "contradicted"
    return "supported" if all(v == "supported" for v in verdicts) else "inconclusive"


def robustness_verdict(
    results: Sequence[SweepResult],
    variant: str = "bbn",
    metrics: Sequence[str] = VERDICT_METRICS,
    extra_agents: Mapping[str, Mapping[str, Mapping[str, float]]] | None = None,
    reading: str = "comparative",
) -> tuple[str, str]:
    """``(verdict, statistic)`` of `ROBUSTNESS_RULE` (its `reading`) for agent `variant`; `extra_agents`
    ``{metric: {setting: {agent: mean}}}`` widens the yardstick of the absolute reading
    (`robustness_table`).

    ``statistic`` lists the local ratio per metric and setting, e.g.
    ``"cum_reward_final: stationary 0.31, ...; l1_final: ..."`` (comparative: with the zeta baselines'
    ratios in brackets).
    """
    if reading not in READINGS:
        raise ValueError(f"`reading` must be one of {', '.join(READINGS)}; got {reading!r}")
    parts, verdicts = [], []
    for metric in metrics:
        df = robustness_table(results, metric, (extra_agents or {}).get(metric)).set_index(["agent", "setting"])
        missing = [e for e in EXPERIMENTS if (variant, e) not in df.index]
        if missing:
            return "inconclusive", f"no {variant} sweep for {', '.join(missing)}"
        cells = []
        for e in EXPERIMENTS:
            r = df.loc[(variant, e)]
            if reading == "absolute":
                cells.append(f"{e} {r['local_ratio']:.2f}")
                verdicts.append(local_verdict(r["local_ratio"], r["local_spread"], r["sem_median"]))
                continue
            others = [df.loc[(z, e)] for z in ZETA_BASELINES if (z, e) in df.index]
            cells.append(f"{e} {r['local_ratio']:.2f} [" + ", ".join(f"{o['local_ratio']:.2f}" for o in others) + "]")
            pairs = [(o["local_spread"], o["sem_median"]) for o in others]
            verdicts.append(comparative_verdict(r["local_spread"], r["sem_median"], pairs))
        parts.append(f"{metric}: " + ", ".join(cells))
    what = "local ratio of " + variant + (" [zeta-R-Max, zeta-EB]" if reading == "comparative" else "")
    return _combine(verdicts), f"{what} (local spread / between-agent gap); " + "; ".join(parts)


def robustness_from_files(files: Sequence[str | Path], variant: str = "bbn") -> tuple[str, str] | None:
    """`robustness_verdict` from sweep files (e.g. ``sorted(data_dir.glob("sweeps/*.npz"))``);
    None when they do not hold a full set (four agents x three settings)."""
    results = [load_sweep_file(f) for f in files]
    have = {(r.sweep.experiment, r.sweep.agent) for r in results}
    if not {(e, a) for e in EXPERIMENTS for a in GRIDS} <= have:
        return None
    return robustness_verdict(results, variant)
