"""The claims of the paper's section 5, each decided by a test stated before its numbers.

Layout.  An experiment's arrays (`bbn.engine.experiments.load`) hold ``reward_ext`` and
``transition_error_l1`` shaped (agent, run, step).  `per_run_metrics` reduces them to
one value per run (the summary metrics of `CLAIM_METRICS`), `comparison_table` compares a
BBN variant with each baseline on each metric (`bbn.analysis.stats.compare_family`, Holm within
each family), and `decide_claims` applies `VERDICT_RULE` to the parts of each claim of
`CLAIMS` (the claims and the rule, stated before any number, are `bbn.analysis.verdicts`).
`bbn.report.markdown.write_claims_markdown` writes ``paper/claims.md``; every number in it comes
from the data files, formatted with fixed formats, so the file regenerates byte for byte.

Which BBN.  The paper defines eq. 5 (BBN) and eq. 6 ("to account for non-stationary
environments") but never names the variant its section 5 plots.  Every claim is decided
for ``bbn`` (eq. 5: the primary row) and, for the non-stationary settings, also for
``bbn-ns`` (eq. 6: a secondary row).

Examples
--------
>>> part_verdict("better", higher_is_better=True, diff=5.0, ci_low=2.0, ci_high=8.0,
...              p=0.001, mde=3.0)
'supported'
>>> combine_verdicts(["supported", "inconclusive"])
'inconclusive'
"""

from __future__ import annotations

import warnings
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, cast

import numpy as np
import pandas as pd

from ..engine.config import EXPERIMENTS
from ..engine.experiments import load
from . import stats
from .metrics import (
    METRIC_REGISTRY,
    Metric,
)
from .robustness import robustness_from_files
from .verdicts import (
    ALPHA,
    BASELINES,
    CLAIMS,
    N_RESAMPLES,
    PENDING,
    POWER,
    VARIANTS,
    ClaimSpec,
    Part,
    combine_verdicts,
    part_verdict,
)

__all__ = [
    "CLAIM_METRICS",
    "PartResult",
    "ClaimResult",
    "per_run_metrics",
    "metric_values",
    "family_seed",
    "compare_metric",
    "comparison_table",
    "decide_claims",
    "claims_table",
    "parts_table",
    "decide_robustness",
    "robustness_from_sweeps",
    "load_data",
]

# --- metrics ------------------------------------------------------------------------------------
#: The metrics of the claims: those of the registry `bbn.analysis.metrics.METRIC_REGISTRY` that claims keep.
CLAIM_METRICS: dict[str, Metric] = {name: m for name, m in METRIC_REGISTRY.items() if m.in_claims}


def _metric(name: str) -> Metric:
    if name not in CLAIM_METRICS:
        raise ValueError(f"`metric` must be one of {', '.join(CLAIM_METRICS)}; got {name!r}")
    return CLAIM_METRICS[name]


def metric_values(arrays: Mapping[str, np.ndarray], metric: str) -> dict[str, np.ndarray]:
    """``{agent: values (runs,)}`` of `metric` in one experiment's arrays."""
    m = _metric(metric)
    agents = [str(a) for a in arrays["agents"]]
    changes = np.asarray(arrays["change_steps"], dtype=int)
    base = m.spread_of or m.name
    stored = arrays.get(SUMMARY_PREFIX + base) if hasattr(arrays, "get") else None
    out = {}
    for k, a in enumerate(agents):
        if stored is not None:  # a summary file (`summarise`): the per-run values themselves
            x = np.asarray(stored[k], dtype=float)
        else:
            fn = cast(Callable[..., np.ndarray], CLAIM_METRICS[base].fn)  # a base metric (not a spread) has one
            x = fn(arrays["reward_ext"][k], arrays["transition_error_l1"][k], changes)
        out[a] = np.abs(x - np.median(x)) if m.spread_of else x
    return out


#: Key prefix of the per-run metric arrays in a summary (`summarise`).
SUMMARY_PREFIX = "metric__"


def summarise(arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """What a derived study keeps instead of per-step arrays: ``agents``, ``runs``, ``change_steps``
    and ``metric__<name>`` (agent, run) for every metric defined in this experiment (spreads are
    recomputed from their base metric).  `metric_values` reads a summary as it reads full arrays,
    with the same numbers.

    >>> a = {"agents": np.array(["x"]), "runs": np.arange(2), "change_steps": np.array([], int),
    ...      "reward_ext": np.array([[[1.0, 0.0, 1.0], [0.0, 0.0, 1.0]]]), "transition_error_l1": np.ones((1, 2, 3))}
    >>> s = summarise(a)
    >>> s["metric__cum_reward_final"].tolist(), metric_values(s, "cum_reward_final")["x"].tolist()
    ([[2.0, 1.0]], [2.0, 1.0])
    """
    out = {k: np.asarray(arrays[k]) for k in ("agents", "runs", "change_steps")}
    for name, m in CLAIM_METRICS.items():
        if m.spread_of is None and _defined(name, arrays):
            values = metric_values(arrays, name)
            out[SUMMARY_PREFIX + name] = np.stack([values[str(a)] for a in arrays["agents"]])
    return out


def _defined(metric: str, arrays: Mapping[str, np.ndarray]) -> bool:
    m = CLAIM_METRICS[metric]
    base = CLAIM_METRICS[m.spread_of] if m.spread_of else m
    if base.name == "recovery_time":
        return len(arrays["change_steps"]) == 1
    return base.settings == EXPERIMENTS or len(arrays["change_steps"]) > 0


def per_run_metrics(arrays: Mapping[str, np.ndarray], metrics: Sequence[str] | None = None) -> pd.DataFrame:
    """Long table (agent, run, metric, value) of the metrics defined for this experiment."""
    names = [m for m in (metrics or CLAIM_METRICS) if _defined(m, arrays)]
    rows: list[dict[str, Any]] = []
    for name in names:
        for agent, x in metric_values(arrays, name).items():
            rows.extend({"agent": agent, "run": r, "metric": name, "value": float(v)} for r, v in enumerate(x))
    return pd.DataFrame(rows, columns=["agent", "run", "metric", "value"])


# --- comparisons ----------------------------------------------------------------------------------
def family_seed(experiment: str, metric: str, variant: str) -> int:
    """Seed of one family: CRC-32 of ``"experiment|metric|variant"`` (independent of any other family)."""
    return zlib.crc32(f"{experiment}|{metric}|{variant}".encode())


def compare_metric(
    values: Mapping[str, np.ndarray],
    metric: str,
    variant: str,
    *,
    baselines: Sequence[str] = BASELINES,
    seed: int = 0,
    n_resamples: int = N_RESAMPLES,
    raw: Mapping[str, np.ndarray] | None = None,
) -> pd.DataFrame:
    """One family: `variant` against each baseline on `metric` (`bbn.analysis.stats.compare_family`).

    Adds ``mde_d`` (Cohen's d), ``sd_pooled``, ``mde`` (= mde_d x sd_pooled, in the metric's
    units), ``bf_p_holm`` and ``p`` (the deciding Holm-adjusted p-value: the permutation
    test's, or for a variance metric the Brown-Forsythe test's on the `raw` values, whose
    spread `values` are).
    """
    m = _metric(metric)
    missing = [a for a in (variant, *baselines) if a not in values]
    if missing:
        raise ValueError(f"`values` lacks agent(s) {', '.join(missing)} for metric {metric!r}")
    samples = {variant: np.asarray(values[variant], dtype=float)}
    samples.update({b: np.asarray(values[b], dtype=float) for b in baselines})
    with warnings.catch_warnings():
        # Welch's t (reported, never decisive) warns when one sample is constant, e.g. every
        # run censored at the same recovery time; BCa may warn on degenerate resamples (its
        # CI is then NaN and the part is inconclusive).
        warnings.filterwarnings("ignore", message="Precision loss occurred", category=RuntimeWarning)
        warnings.filterwarnings("ignore", message=".*BCa.*", category=RuntimeWarning)
        df = stats.compare_family(samples, variant, n_resamples=n_resamples, seed=seed)
    n_a = samples[variant].size
    n_b = np.array([samples[b].size for b in df["baseline"]])
    df["mde_d"] = [stats.min_detectable_effect(n_a, int(nb), ALPHA, POWER) for nb in n_b]
    df["sd_pooled"] = np.sqrt(((n_a - 1) * df["sd_a"] ** 2 + (n_b - 1) * df["sd_b"] ** 2) / (n_a + n_b - 2))
    df["mde"] = df["mde_d"] * df["sd_pooled"]
    if m.spread_of is not None:
        if raw is None:
            raise ValueError(f"`raw`: metric {metric!r} is a spread; its raw values are needed")
        bf = np.array([stats.brown_forsythe(raw[variant], raw[b])[1] for b in df["baseline"]])
        df["bf_p"] = bf
        df["bf_p_holm"] = stats.holm(bf)
        df["sd_a"] = float(np.std(raw[variant], ddof=1))
        df["sd_b"] = [float(np.std(raw[b], ddof=1)) for b in df["baseline"]]
        df["p"] = df["bf_p_holm"]
    else:
        df["bf_p_holm"] = stats.holm(df["bf_p"].to_numpy())
        df["p"] = df["perm_p_holm"]
    df.insert(0, "variant", variant)
    df.insert(0, "metric", metric)
    return df


def comparison_table(
    data: Mapping[str, Mapping[str, np.ndarray]],
    *,
    variants: Sequence[str] = VARIANTS,
    metrics: Sequence[str] | None = None,
    baselines: Sequence[str] = BASELINES,
    n_resamples: int = N_RESAMPLES,
) -> pd.DataFrame:
    """Every family: experiment x metric x variant against `baselines` (one row per baseline)."""
    frames: list[pd.DataFrame] = []
    for exp, arrays in data.items():
        for metric in metrics or CLAIM_METRICS:
            if not _defined(metric, arrays):
                continue
            frames.extend(_family(exp, arrays, metric, v, baselines, n_resamples) for v in variants)
    return pd.concat(frames, ignore_index=True)


def _family(
    exp: str, arrays: Mapping[str, np.ndarray], metric: str, variant: str, baselines: Sequence[str], n_resamples: int
) -> pd.DataFrame:
    m = CLAIM_METRICS[metric]
    values = metric_values(arrays, metric)
    raw = metric_values(arrays, m.spread_of) if m.spread_of else None
    df = compare_metric(
        values,
        metric,
        variant,
        baselines=baselines,
        seed=family_seed(exp, metric, variant),
        n_resamples=n_resamples,
        raw=raw,
    )
    df.insert(0, "experiment", exp)
    return df


@dataclass(frozen=True)
class PartResult:
    """A decided part: the family row of its comparison and its verdict."""

    part: Part
    variant: str
    row: dict[str, Any]
    verdict: str


@dataclass(frozen=True)
class ClaimResult:
    """A decided claim row: one variant and one metric choice."""

    claim: ClaimSpec
    variant: str
    metric: str
    """The metric(s) of the row, ``+``-joined."""
    role: str
    """``primary`` or ``secondary (...)``."""
    parts: tuple[PartResult, ...]
    verdict: str


def _replace_metric(parts: tuple[Part, ...], metric: str) -> tuple[Part, ...]:
    return tuple(Part(metric, p.baseline, p.relation) for p in parts)


def decide_claims(
    data: Mapping[str, Mapping[str, np.ndarray]],
    *,
    claims: Sequence[ClaimSpec] = CLAIMS,
    secondary_variants: bool = True,
    secondary_metrics: bool = True,
    n_resamples: int = N_RESAMPLES,
) -> list[ClaimResult]:
    """Decide every claim on `data` (``{experiment: arrays}``).

    The first variant with the claim's own metric gives the primary row.  Secondary rows:
    the other variants (`secondary_variants`) and the secondary metrics
    (`secondary_metrics`, for every variant).  Families are computed once each and seeded
    by `family_seed`, so a row never depends on which other rows were asked for.
    """
    cache: dict[tuple[str, str, str], pd.DataFrame] = {}

    def family(exp: str, metric: str, variant: str) -> pd.DataFrame:
        key = (exp, metric, variant)
        if key not in cache:
            if exp not in data:
                raise ValueError(f"`data` lacks experiment {exp!r}")
            cache[key] = _family(exp, data[exp], metric, variant, BASELINES, n_resamples).set_index("baseline")
        return cache[key]

    out = []
    for c in claims:
        variants = c.variants if secondary_variants else c.variants[:1]
        metric_sets: list[tuple[tuple[Part, ...], str | None]] = [(c.parts, None)]
        if secondary_metrics:
            metric_sets += [(_replace_metric(c.parts, m), m) for m in c.secondary_metrics]
        for vi, variant in enumerate(variants):
            for parts, alt in metric_sets:
                why = [w for w in ((f"variant {variant}" if vi else ""), (f"metric {alt}" if alt else "")) if w]
                role = "secondary (" + ", ".join(why) + ")" if why else "primary"
                results = []
                for p in parts:
                    row = family(c.setting, p.metric, variant).loc[p.baseline].to_dict()
                    v = part_verdict(
                        p.relation,
                        higher_is_better=CLAIM_METRICS[p.metric].higher_is_better,
                        diff=row["diff"],
                        ci_low=row["ci_low"],
                        ci_high=row["ci_high"],
                        p=row["p"],
                        mde=row["mde"],
                    )
                    results.append(PartResult(p, variant, row, v))
                metric = "+".join(dict.fromkeys(p.metric for p in parts))
                out.append(
                    ClaimResult(
                        c, variant, metric, role, tuple(results), combine_verdicts([r.verdict for r in results])
                    )
                )
    return out


def decide_robustness(data_dir: Path) -> tuple[str, str]:
    """(verdict, statistic) of claim C8: pending until sweeps exist in ``data_dir/sweeps``."""
    files = sorted(p for p in (Path(data_dir) / "sweeps").glob("*.npz") if not p.name.endswith(".world.npz"))
    if not files:
        return PENDING, "no data/sweeps/*.npz yet"
    decided = robustness_from_sweeps(files)
    if decided is None:
        return PENDING, "the sweeps are incomplete (run notebook 06 or `python -m bbn.analysis.sweeps`)"
    return decided


def robustness_from_sweeps(files: Sequence[Path]) -> tuple[str, str] | None:
    """Decide C8 from the sweep files; ``(verdict, statistic)``, or None until all sweeps exist.

    The rule (`bbn.analysis.robustness.ROBUSTNESS_RULE`, stated in notebook 06 before the numbers): for
    each setting and metric (final cumulative reward, final L1 error), the *local spread* of
    BBN is the max - min of the cell means over the 3x3 block of the grid around the paper's
    values (C = 5, gamma = 0.95); the *local ratio* divides it by the spread between the four
    agents' means at their paper values.  A ratio below 1 supports robustness; a ratio of 1
    or more whose spread exceeds the cells' noise contradicts it; a claim holds only if every
    (setting, metric) supports it.
    """
    return robustness_from_files(files)


# --- tables ---------------------------------------------------------------------------------------


def expected_text(part: Part) -> str:
    m = CLAIM_METRICS[part.metric]
    if part.relation == "not worse":
        return "not worse"
    up = m.higher_is_better == (part.relation == "better")
    return f"{part.relation} ({'higher' if up else 'lower'})"


def parts_table(results: Sequence[ClaimResult]) -> pd.DataFrame:
    """One row per decided part (numbers as floats)."""
    rows = []
    for r in results:
        for pr in r.parts:
            row = pr.row
            rows.append(
                {
                    "claim": r.claim.id,
                    "role": r.role,
                    "variant": pr.variant,
                    "metric": pr.part.metric,
                    "baseline": pr.part.baseline,
                    "expects": expected_text(pr.part),
                    "mean_bbn": row["mean_a"],
                    "mean_baseline": row["mean_b"],
                    "diff": row["diff"],
                    "ci_low": row["ci_low"],
                    "ci_high": row["ci_high"],
                    "mde": row["mde"],
                    "p_holm": row["p"],
                    "a12": row["a12"],
                    "sd_bbn": row["sd_a"],
                    "sd_baseline": row["sd_b"],
                    "verdict": pr.verdict,
                    "claim_verdict": r.verdict,
                }
            )
    return pd.DataFrame(rows)


def claims_table(results: Sequence[ClaimResult]) -> pd.DataFrame:
    """One row per decided claim row: claim, role, variant, metric, verdict, part verdicts."""
    return pd.DataFrame(
        [
            {
                "claim": r.claim.id,
                "setting": r.claim.setting,
                "role": r.role,
                "variant": r.variant,
                "metric": r.metric,
                "verdict": r.verdict,
                "parts": parts_summary(r),
            }
            for r in results
        ]
    )


def parts_summary(r: ClaimResult) -> str:
    several = len({p.part.metric for p in r.parts}) > 1
    return ", ".join((f"{p.part.metric} vs " if several else "") + f"{p.part.baseline}: {p.verdict}" for p in r.parts)


# --- data and markdown ----------------------------------------------------------------------------
def load_data(data_dir: Path, experiments: Sequence[str] = EXPERIMENTS) -> tuple[dict, dict]:
    """``({experiment: arrays}, {experiment: sidecar})`` from `data_dir` (ValueError if one is missing)."""
    data, metas = {}, {}
    for name in experiments:
        data[name], metas[name] = load(name, Path(data_dir))
    return data, metas
