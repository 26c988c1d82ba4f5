"""The verdicts of the stability study (`bbn.analysis.stability`) as tables: k of N, and seed-fragile.

A *verdict* here is one claim row's verdict (part ``"claim"``) or one part's verdict (part
``"<metric> vs <baseline>"``), keyed by (claim, role, part) as in ``paper/claims.md``.  For each
one, `agreement` counts k of N, the decisions (seed blocks or worlds) out of N that give the
published verdict, and the distribution of all N (`distribution`: ``"S 6, I 3, N 1"``); a
published verdict is seed-fragile when fewer than `FRAGILE_SHARE` of the seed blocks give it
(`is_fragile`).  `load_stability` reads the stored verdicts; `seed_fragile_claims` names the claims
whose primary verdict is seed-fragile (for the README's table and the report).

>>> distribution(["supported", "inconclusive", "supported", "not supported"])
'S 2, N 1, I 1'
>>> is_fragile(7, 10), is_fragile(8, 10)
(True, False)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from .. import io
from ..engine.config import EXPERIMENTS
from ..engine.experiments import load
from . import stats
from .claims import CLAIM_METRICS
from .sensitivity import VERDICT_CODES
from .stability import FRAGILE_SHARE, STUDIES, StabilityConfig, stability_dir, study_dir, verdict_paths
from .stats import clopper_pearson
from .verdicts import CLAIMS, VERDICTS, combine_verdicts, part_verdict

__all__ = [
    "KEY",
    "CLAIM_PART",
    "distribution",
    "is_fragile",
    "verdict_units",
    "agreement",
    "Stability",
    "random_effects_verdicts",
    "load_stability",
    "seed_fragile_claims",
    "study_costs",
]

#: The key of a verdict: claim id, row role (``primary`` or ``secondary (...)``), part.
KEY = ("claim", "role", "part")
#: The part label of a claim row's own verdict (all of its parts combined).
CLAIM_PART = "claim"


def distribution(verdicts: Sequence[str]) -> str:
    """The verdicts as codes with their counts, most frequent first (ties in the order S, N, C, I).

    >>> distribution(["contradicted"] * 3)
    'C 3'
    """
    bad = [v for v in verdicts if v not in VERDICTS]
    if bad:
        raise ValueError(f"`verdicts` must be among {', '.join(VERDICTS)}; got {bad[0]!r}")
    counts = {v: list(verdicts).count(v) for v in VERDICTS}
    order = sorted((v for v in VERDICTS if counts[v]), key=lambda v: (-counts[v], VERDICTS.index(v)))
    return ", ".join(f"{VERDICT_CODES[v]} {counts[v]}" for v in order)


def is_fragile(k: int, n: int, share: float = FRAGILE_SHARE) -> bool:
    """Whether a verdict given by `k` of `n` decisions is fragile: fewer than `share` of them agree."""
    if not 0 <= k <= n or n < 1:
        raise ValueError(f"`k` must be between 0 and `n` >= 1; got k = {k}, n = {n}")
    return k < share * n


def verdict_units(long: pd.DataFrame) -> pd.DataFrame:
    """Columns study, index, claim, role, part, verdict: from a table of decided parts (one row per part,
    as `bbn.analysis.claims.parts_table` with ``study`` and ``index``), each claim row's verdict
    (part `CLAIM_PART`) followed by its parts' verdicts, in the table's order."""
    rows = []
    for (study, index, claim, role), sub in long.groupby(["study", "index", "claim", "role"], sort=False):
        rows.append((study, index, claim, role, CLAIM_PART, sub["claim_verdict"].iloc[0]))
        rows.extend((study, index, claim, role, f"{r.metric} vs {r.baseline}", r.verdict) for r in sub.itertuples())
    return pd.DataFrame(rows, columns=["study", "index", *KEY, "verdict"])


def agreement(units: pd.DataFrame, published: pd.DataFrame, share: float = FRAGILE_SHARE) -> pd.DataFrame:
    """For each verdict of `published` (columns `KEY` and ``verdict``): k, the decisions of `units`
    (columns `KEY`, ``index`` and ``verdict``) that give it, n, their ``distribution`` and ``fragile``
    (`is_fragile`); in the order of `published`.  A verdict that `units` never decides is an error."""
    groups = {key: list(sub["verdict"]) for key, sub in units.groupby(list(KEY), sort=False)}
    rows = []
    for r in published.itertuples(index=False):
        key = tuple(getattr(r, c) for c in KEY)
        if key not in groups:
            raise ValueError(f"`units` never decide {' / '.join(map(str, key))}")
        vs = groups[key]
        k = sum(v == r.verdict for v in vs)
        rows.append((*key, r.verdict, k, len(vs), distribution(vs), is_fragile(k, len(vs), share)))
    return pd.DataFrame(rows, columns=[*KEY, "published", "k", "n", "distribution", "fragile"])


def random_effects_verdicts(long: pd.DataFrame) -> pd.DataFrame:
    """The other worlds aggregated by a random-effects estimate, not by a vote: for every part of every
    row of `long` (the worlds' decided parts: diff, se, margin per world), `bbn.analysis.stats.
    random_effects` of d over the worlds, its p Holm-adjusted within each family (the parts of a row
    on one metric), and the part's verdict by the rule of `bbn.analysis.verdicts` on that estimate and
    its interval; then the row's verdict (part `CLAIM_PART`).  Columns `KEY`, ``mu``, ``ci_low``,
    ``ci_high``, ``p_holm``, ``tau2``, ``verdict``."""
    relations = {
        (c.id, p.metric, p.baseline): p.relation
        for c in CLAIMS
        for parts in (c.parts, *(r.parts for r in c.readings))
        for p in parts
    }
    by_baseline = {(c.id, p.baseline): p.relation for c in CLAIMS for p in c.parts}  # a secondary metric's parts
    rows = []
    for (claim, role), sub in long.groupby(["claim", "role"], sort=False):
        parts = []
        for (metric, baseline), g in sub.groupby(["metric", "baseline"], sort=False):
            re = stats.random_effects(g["diff"].to_numpy(), g["se"].to_numpy())
            parts.append({"metric": metric, "baseline": baseline, "margin": float(g["margin"].iloc[0]), **re})
        frame = pd.DataFrame(parts)
        frame["p_holm"] = np.nan
        for _, fam in frame.groupby("metric", sort=False):
            frame.loc[fam.index, "p_holm"] = stats.holm(fam["p"].to_numpy())
        verdicts = []
        for r in frame.itertuples():
            v = part_verdict(
                relations.get((claim, r.metric, r.baseline), by_baseline[(claim, r.baseline)]),
                higher_is_better=CLAIM_METRICS[r.metric].higher_is_better,
                diff=r.mu,
                ci_low=r.ci_low,
                ci_high=r.ci_high,
                p=r.p_holm,
                margin=r.margin,
            )
            verdicts.append(v)
            rows.append((claim, role, f"{r.metric} vs {r.baseline}", r.mu, r.ci_low, r.ci_high, r.p_holm, r.tau2, v))
        rows.append((claim, role, CLAIM_PART, np.nan, np.nan, np.nan, np.nan, np.nan, combine_verdicts(verdicts)))
    out = pd.DataFrame(rows, columns=[*KEY, "mu", "ci_low", "ci_high", "p_holm", "tau2", "verdict"])
    # the row's verdict first, then its parts (the order of `verdict_units`)
    order = {k: i for i, k in enumerate(dict.fromkeys(zip(out["claim"], out["role"])))}
    out["_row"] = [order[k] for k in zip(out["claim"], out["role"])]
    out["_part"] = (out["part"] != CLAIM_PART).astype(int)
    return out.sort_values(["_row", "_part"], kind="stable").drop(columns=["_row", "_part"]).reset_index(drop=True)


@dataclass(frozen=True)
class Stability:
    """The stored verdicts of the stability study (`bbn.analysis.stability.decide_stability`)."""

    long: pd.DataFrame
    """One row per decided part: column, study (seeds, worlds, pooled), index (block, world seed, 0), claim,
    role, variant, metric, baseline, verdict, claim_verdict, diff, se, ci_low, ci_high, p_holm, margin."""
    config: StabilityConfig
    meta: dict[str, Any] = field(default_factory=dict, repr=False)

    def columns(self) -> list[str]:
        """The decided columns, in the order of `bbn.analysis.stability.COLUMNS`."""
        return list(dict.fromkeys(self.long["column"]))

    def units(self, study: str, column: str = "default") -> pd.DataFrame:
        """`verdict_units` of `study` (seeds, worlds or pooled) in `column`."""
        if study not in (*STUDIES, "pooled"):
            raise ValueError(f"`study` must be one of {', '.join(STUDIES)} or pooled; got {study!r}")
        if column not in self.columns():
            raise ValueError(f"`column` must be one of {', '.join(self.columns())}; got {column!r}")
        long = self.long
        return verdict_units(long[(long["study"] == study) & (long["column"] == column)])

    def published(self, column: str = "default") -> pd.DataFrame:
        """The published verdicts of `column`: those of seed block 0, the published runs (checked bit for bit)."""
        u = self.units("seeds", column)
        return u[u["index"] == 0][[*KEY, "verdict"]].reset_index(drop=True)

    def agreement(self, study: str, column: str = "default") -> pd.DataFrame:
        """`agreement` of `study` with the published verdicts of `column`; for the seeds, also ``ci_low``,
        ``ci_high`` (the 95% Clopper-Pearson interval of k / n) and ``pooled``: the verdict on all the seed
        blocks pooled ('' where it was not decided).  Seed-fragile is a property of the seed study: the
        worlds' table has no ``fragile`` column."""
        out = agreement(self.units(study, column), self.published(column))
        if study == "worlds":
            return out.drop(columns="fragile")
        if study == "seeds":
            ci = [clopper_pearson(int(k), int(n)) for k, n in zip(out["k"], out["n"])]
            out["ci_low"], out["ci_high"] = [c[0] for c in ci], [c[1] for c in ci]
            pooled = {tuple(getattr(r, c) for c in KEY): r.verdict for r in self.units("pooled", column).itertuples()}
            out["pooled"] = [pooled.get(tuple(r), "") for r in out[list(KEY)].itertuples(index=False)]
        return out

    def worlds_random_effects(self) -> pd.DataFrame:
        """`random_effects_verdicts` of the default column's other worlds."""
        long = self.long
        return random_effects_verdicts(long[(long["study"] == "worlds") & (long["column"] == "default")])

    def primary(self, column: str = "default") -> pd.DataFrame:
        """One row per claim (its primary verdict in `column`), indexed by claim: published, seeds_k, n_seeds,
        seeds (distribution), ci_low, ci_high, seed_fragile, pooled; for the default column also worlds_k,
        n_worlds, worlds (the vote) and worlds_re (the random-effects verdict)."""
        s = self.agreement("seeds", column)
        pick = lambda t: t[(t["role"] == "primary") & (t["part"] == CLAIM_PART)].set_index("claim")  # noqa: E731
        s = pick(s)
        out = pd.DataFrame(
            {
                "published": s["published"],
                "seeds_k": s["k"],
                "n_seeds": s["n"],
                "seeds": s["distribution"],
                "ci_low": s["ci_low"],
                "ci_high": s["ci_high"],
                "seed_fragile": s["fragile"],
                "pooled": s["pooled"],
            }
        )
        if column == "default":
            w = pick(self.agreement("worlds"))
            re = pick(self.worlds_random_effects())
            out["worlds_k"], out["n_worlds"], out["worlds"] = w["k"], w["n"], w["distribution"]
            out["worlds_re"] = re["verdict"]
        return out

    def rows(self, column: str = "default") -> pd.DataFrame:
        """`agreement` of the seeds of `column` restricted to the claim rows (part `CLAIM_PART`)."""
        s = self.agreement("seeds", column)
        return s[s["part"] == CLAIM_PART].reset_index(drop=True)

    def fragile_claims(self) -> tuple[str, ...]:
        """The claims whose primary verdict is seed-fragile."""
        p = self.primary()
        return tuple(p.index[p["seed_fragile"]])


def load_stability(data_dir: Path) -> Stability | None:
    """The stored verdicts in `data_dir` (None when the study has not been run there).

    Raises a ValueError naming the command when they are damaged, or were decided from other
    primary data than those in `data_dir`."""
    npz, side = verdict_paths(Path(data_dir))
    remedy = f"run `python -m bbn data stability --out {data_dir}`"
    try:
        arrays, meta = io.read_result(npz, side)
    except io.MissingResult:
        return None
    except io.DamagedResult as exc:
        raise ValueError(f"{exc}; {remedy}") from None
    for name in EXPERIMENTS:
        if meta.get("inputs", {}).get(f"primary/{name}") != load(name, Path(data_dir))[1].get(io.ARRAYS_HASH_KEY):
            raise ValueError(f"{npz} was decided from other primary data of {name} than those in {data_dir}: {remedy}")
    long = pd.DataFrame({k: (v.astype(str) if v.dtype.kind == "U" else v) for k, v in arrays.items()})
    return Stability(long, StabilityConfig(**meta["config"]), meta)


def seed_fragile_claims(data_dir: Path) -> tuple[str, ...] | None:
    """The claims whose primary verdict in `data_dir` is seed-fragile (None: no stability data there)."""
    stab = load_stability(data_dir)
    return None if stab is None else stab.fragile_claims()


def study_costs(data_dir: Path) -> pd.DataFrame:
    """The recorded wall and CPU time of each part of the study in `data_dir`: one row per (study,
    experiment) batch (its runs and agents) and one for the verdicts (CPU: summed over the decisions,
    which may run in parallel); seconds as measured when it was computed."""
    rows: list[tuple[str, str, int | None, int | None, float, float | None]] = []
    for study in STUDIES:
        for name in EXPERIMENTS:
            _, meta = load(name, study_dir(data_dir, study))
            cfg = meta["config"]
            rows.append((study, name, cfg["n_runs"], len(cfg["agents"]), meta["wall_time_s"], meta.get("cpu_time_s")))
    for folder in sorted((stability_dir(Path(data_dir)) / "columns").glob("*")):
        for name in EXPERIMENTS:
            if (folder / f"{name}.npz").is_file():
                _, meta = load(name, folder)
                cfg = meta["config"]
                part = f"column {folder.name}"
                rows.append(
                    (part, name, cfg["n_runs"], len(cfg["agents"]), meta["wall_time_s"], meta.get("cpu_time_s"))
                )
    _, meta = io.read_result(*verdict_paths(Path(data_dir)))
    rows.append(("verdicts", "all", None, None, meta["wall_time_s"], meta.get("cpu_time_s")))
    return pd.DataFrame(rows, columns=["part", "experiment", "runs", "agents", "wall_s", "cpu_s"])
