"""How much each schedule changes the world, and how much of it each agent's L1 error sees.

A dataset (full arrays or a summary of `bbn.analysis.claims.summarise`) holds the size of every
change of every run (``change_l1_all``: the mean over all pairs of the L1 distance between the true
models just before and just after the change; ``change_l1_changed``: the same over the pairs it
moved) and each agent's metric ``l1_jump``.  `change_size_table` puts the datasets side by side.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from .claims import metric_values

__all__ = ["change_size_row", "change_size_table"]


def change_size_row(arrays: Mapping[str, np.ndarray], agents: Sequence[str]) -> dict[str, float]:
    """One dataset's change sizes: ``changes`` (per run), ``l1_all`` and ``l1_changed`` (means over
    runs and changes), and ``jump <agent>`` (the mean over runs of each agent's `l1_jump`, NaN for an
    agent the data lack).  A dataset without a change gives zeros."""
    n = len(np.asarray(arrays["change_steps"]))
    row: dict[str, float] = {"changes": float(n)}
    if n == 0:
        row.update({"l1_all": 0.0, "l1_changed": 0.0, **{f"jump {a}": 0.0 for a in agents}})
        return row
    row["l1_all"] = float(np.mean(arrays["change_l1_all"]))
    row["l1_changed"] = float(np.mean(arrays["change_l1_changed"]))
    jumps = metric_values(arrays, "l1_jump")
    row.update({f"jump {a}": float(np.mean(jumps[a])) if a in jumps else np.nan for a in agents})
    return row


def change_size_table(
    datasets: Sequence[tuple[str, str, Mapping[str, np.ndarray]]], agents: Sequence[str]
) -> pd.DataFrame:
    """One row per ``(schedule, experiment, arrays)`` of `datasets` (`change_size_row`), with the
    ratios of its sizes to those of the first dataset that changes (the yardstick, setting ii's
    default): ``ratio_all``, ``ratio_changed``."""
    rows = [{"schedule": label, "experiment": exp, **change_size_row(a, agents)} for label, exp, a in datasets]
    df = pd.DataFrame(rows)
    ref = df[df["changes"] > 0].iloc[0] if (df["changes"] > 0).any() else None
    with np.errstate(divide="ignore", invalid="ignore"):
        df["ratio_all"] = df["l1_all"] / (np.nan if ref is None else ref["l1_all"])
        df["ratio_changed"] = df["l1_changed"] / (np.nan if ref is None else ref["l1_changed"])
    return df
