"""Index variants against their originals (notebook 05: KL-UCB against UCB, eq. 5): the final
cumulative reward and the final L1 transition error, compared pair by pair in each setting
with `bbn.analysis.stats.compare_family`, Holm-adjusted over the whole table."""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from . import stats

__all__ = ["COLUMNS", "compare_variants"]

#: The columns of `compare_variants` the notebook shows.
COLUMNS = [
    "setting",
    "metric",
    "klucb",
    "baseline",
    "mean_a",
    "mean_b",
    "diff",
    "ci_low",
    "ci_high",
    "a12",
    "perm_p",
    "p_holm",
    "significant",
]


def compare_variants(
    data: Mapping[str, Mapping[str, np.ndarray]],
    pairs: Sequence[tuple[str, str]],
    *,
    n_resamples: int,
    seed: int = 0,
    alpha: float = 0.05,
) -> pd.DataFrame:
    """One row per (setting, metric, (variant, original)) of `pairs`: `stats.compare_family` with
    the variant as reference, ``p_holm`` over all rows and ``significant = p_holm < alpha``."""
    rows = []
    for name, arrays in data.items():
        names = [str(a) for a in arrays["agents"]]
        final = {
            "final cumulative reward": arrays["reward_ext"].sum(axis=2),
            "final L1 transition error": arrays["transition_error_l1"][:, :, -1],
        }
        for metric, values in final.items():
            for kl, ucb in pairs:
                family = stats.compare_family(
                    {kl: values[names.index(kl)], ucb: values[names.index(ucb)]},
                    reference=kl,
                    n_resamples=n_resamples,
                    seed=seed,
                )
                rows.append(family.assign(setting=name, metric=metric, klucb=kl))
    table = pd.concat(rows, ignore_index=True)
    table["p_holm"] = stats.holm(table["perm_p"].to_numpy())
    table["significant"] = table["p_holm"] < alpha
    return table
