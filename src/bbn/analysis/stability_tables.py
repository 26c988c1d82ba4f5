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

import pandas as pd

from .. import io
from ..engine.config import EXPERIMENTS
from ..engine.experiments import load
from .sensitivity import VERDICT_CODES
from .stability import FRAGILE_SHARE, STUDIES, StabilityConfig, study_dir, verdict_paths
from .verdicts import VERDICTS

__all__ = [
    "KEY",
    "CLAIM_PART",
    "distribution",
    "is_fragile",
    "verdict_units",
    "agreement",
    "Stability",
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


@dataclass(frozen=True)
class Stability:
    """The stored verdicts of both studies (`bbn.analysis.stability.decide_stability`)."""

    long: pd.DataFrame
    """One row per decided part: study (seeds, worlds, pooled), index (block, world seed, 0), claim, role,
    variant, metric, baseline, verdict, claim_verdict, diff, p_holm."""
    config: StabilityConfig
    meta: dict[str, Any] = field(default_factory=dict, repr=False)

    def units(self, study: str) -> pd.DataFrame:
        """`verdict_units` of `study` (seeds, worlds or pooled)."""
        if study not in (*STUDIES, "pooled"):
            raise ValueError(f"`study` must be one of {', '.join(STUDIES)} or pooled; got {study!r}")
        return verdict_units(self.long[self.long["study"] == study])

    def published(self) -> pd.DataFrame:
        """The published verdicts: those of seed block 0, the published runs (checked bit for bit)."""
        u = self.units("seeds")
        return u[u["index"] == 0][[*KEY, "verdict"]].reset_index(drop=True)

    def agreement(self, study: str) -> pd.DataFrame:
        """`agreement` of `study` with the published verdicts; for the seeds, also ``pooled``: the
        verdict on all the seed blocks pooled (primary rows only; '' elsewhere).  Seed-fragile is a property
        of the seed study: the worlds' table has no ``fragile`` column."""
        out = agreement(self.units(study), self.published())
        if study == "worlds":
            out = out.drop(columns="fragile")
        if study == "seeds":
            pooled = {tuple(getattr(r, c) for c in KEY): r.verdict for r in self.units("pooled").itertuples()}
            out["pooled"] = [pooled.get(tuple(r), "") for r in out[list(KEY)].itertuples(index=False)]
        return out

    def primary(self) -> pd.DataFrame:
        """One row per claim (its primary verdict), indexed by claim: published, seeds_k, n_seeds,
        seeds (distribution), seed_fragile, worlds_k, n_worlds, worlds, pooled."""
        s, w = self.agreement("seeds"), self.agreement("worlds")
        pick = lambda t: t[(t["role"] == "primary") & (t["part"] == CLAIM_PART)].set_index("claim")  # noqa: E731
        s, w = pick(s), pick(w)
        return pd.DataFrame(
            {
                "published": s["published"],
                "seeds_k": s["k"],
                "n_seeds": s["n"],
                "seeds": s["distribution"],
                "seed_fragile": s["fragile"],
                "worlds_k": w["k"],
                "n_worlds": w["n"],
                "worlds": w["distribution"],
                "pooled": s["pooled"],
            }
        )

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
    _, meta = io.read_result(*verdict_paths(Path(data_dir)))
    rows.append(("verdicts", "all", None, None, meta["wall_time_s"], meta.get("cpu_time_s")))
    return pd.DataFrame(rows, columns=["part", "experiment", "runs", "agents", "wall_s", "cpu_s"])
