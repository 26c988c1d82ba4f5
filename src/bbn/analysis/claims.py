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
...              p=0.001, margin=3.0)
'supported'
>>> combine_verdicts(["supported", "inconclusive"])
'inconclusive'
"""

from __future__ import annotations

import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, cast

import numpy as np
import pandas as pd

from ..engine.config import EXPERIMENTS
from ..engine.experiments import load
from . import stats
from .metrics import (
    METRIC_REGISTRY,
    RECOVERY_MARGIN,
    Metric,
)
from .robustness import robustness_from_files
from .verdicts import (
    ALPHA,
    BASELINES,
    CLAIMS,
    MARGIN_FRACTION,
    N_RESAMPLES,
    PAPER_AGENTS,
    PENDING,
    POWER,
    RULES,
    VARIANTS,
    ClaimSpec,
    Part,
    combine_verdicts,
    part_verdict,
)

__all__ = [
    "CLAIM_METRICS",
    "RuleConstants",
    "rule_constants",
    "Summariser",
    "summarise",
    "splice",
    "pairing_correlations",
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
    "published_constants",
]

# --- metrics ------------------------------------------------------------------------------------
#: The metrics of the claims: those of the registry `bbn.analysis.metrics.METRIC_REGISTRY` that claims keep.
CLAIM_METRICS: dict[str, Metric] = {name: m for name, m in METRIC_REGISTRY.items() if m.in_claims}


def _metric(name: str) -> Metric:
    if name not in CLAIM_METRICS:
        raise ValueError(f"`metric` must be one of {', '.join(CLAIM_METRICS)}; got {name!r}")
    return CLAIM_METRICS[name]


def metric_values(
    arrays: Mapping[str, np.ndarray], metric: str, constants: "RuleConstants | None" = None
) -> dict[str, np.ndarray]:
    """``{agent: values (runs,)}`` of `metric` in one experiment's arrays (full arrays or a summary).

    A metric that needs rule constants (`Metric.needs`) takes them from `constants`; a summary holds
    its values already, computed with the constants it records (checked against `constants`)."""
    m = _metric(metric)
    agents = [str(a) for a in arrays["agents"]]
    changes = np.asarray(arrays["change_steps"], dtype=int)
    base = m.spread_of or m.name
    stored = arrays.get(SUMMARY_PREFIX + base) if hasattr(arrays, "get") else None
    kw = _constants_for(CLAIM_METRICS[base], constants)
    if stored is not None:
        _check_summary_constants(arrays, kw, base)
    out = {}
    for k, a in enumerate(agents):
        if stored is not None:  # a summary file (`summarise`): the per-run values themselves
            x = np.asarray(stored[k], dtype=float)
        else:
            fn = cast(Callable[..., np.ndarray], CLAIM_METRICS[base].fn)  # a base metric (not a spread) has one
            x = fn(arrays["reward_ext"][k], arrays["transition_error_l1"][k], changes, **kw)
        out[a] = np.abs(x - np.median(x)) if m.spread_of else x
    return out


def _constants_for(m: Metric, constants: "RuleConstants | None") -> dict[str, Any]:
    """The rule constants metric `m` takes (ValueError naming `constants` when one is missing)."""
    kw = {}
    for name in m.needs:
        value = None if constants is None else getattr(constants, name)
        if value is None:
            raise ValueError(f"`constants`: the metric {m.name!r} needs the rule constant {name!r}")
        kw[name] = value
    return kw


def _check_summary_constants(summary: Mapping[str, np.ndarray], kw: Mapping[str, Any], metric: str) -> None:
    for name, value in kw.items():
        stored = summary.get(RULE_PREFIX + name)
        if stored is None or float(stored) != float(value):
            raise ValueError(
                f"the summary's {metric!r} was computed with {name} = "
                f"{'none' if stored is None else float(stored)!r}, not {value!r}: recompute it"
            )


#: Key prefix of the per-run metric arrays in a summary (`summarise`).
SUMMARY_PREFIX = "metric__"
#: Key prefix of the rule constants a summary's metrics were computed with.
RULE_PREFIX = "rule__"


def summarise(arrays: Mapping[str, np.ndarray], constants: "RuleConstants | None" = None) -> dict[str, np.ndarray]:
    """What a derived study keeps instead of per-step arrays: ``agents``, ``runs``, ``change_steps``,
    the change sizes, and ``metric__<name>`` (agent, run) for every metric defined in this experiment
    (spreads are recomputed from their base metric; a metric that needs a rule constant only when
    `constants` gives it, which the summary then records as ``rule__<name>``).  `metric_values` reads a
    summary as it reads full arrays, with the same numbers.

    >>> a = {"agents": np.array(["x"]), "runs": np.arange(2), "change_steps": np.array([], int),
    ...      "reward_ext": np.array([[[1.0, 0.0, 1.0], [0.0, 0.0, 1.0]]]), "transition_error_l1": np.ones((1, 2, 3))}
    >>> s = summarise(a)
    >>> s["metric__cum_reward_final"].tolist(), metric_values(s, "cum_reward_final")["x"].tolist()
    ([[2.0, 1.0]], [2.0, 1.0])
    """
    keep = ("agents", "runs", "change_steps", "change_l1_all", "change_l1_changed")
    out = {k: np.asarray(arrays[k]) for k in keep if k in arrays}
    for name, m in CLAIM_METRICS.items():
        if m.spread_of is not None or not _defined(name, arrays):
            continue
        if any(constants is None or getattr(constants, c) is None for c in m.needs):
            continue
        values = metric_values(arrays, name, constants)
        out[SUMMARY_PREFIX + name] = np.stack([values[str(a)] for a in arrays["agents"]])
        for c in m.needs:
            out[RULE_PREFIX + c] = np.asarray(float(getattr(constants, c)))
    return out


def splice(base: Mapping[str, np.ndarray], other: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Summary `base` with the rows of the agents of summary `other` replaced by theirs (the same runs;
    a metric `other` lacks keeps `base`'s rows)."""
    if not np.array_equal(np.asarray(base["runs"]), np.asarray(other["runs"])):
        raise ValueError("`other` must hold the same runs as `base`")
    out = {k: np.array(v, copy=True) for k, v in base.items()}
    agents = [str(a) for a in base["agents"]]
    for k1, agent in enumerate(str(a) for a in other["agents"]):
        if agent not in agents:
            raise ValueError(f"`other`: agent {agent!r} is not in `base`")
        for key in out:
            if key.startswith(SUMMARY_PREFIX) and key in other:
                out[key][agents.index(agent)] = other[key][k1]
    return out


@dataclass(frozen=True)
class Summariser:
    """`summarise` with the rule constants of the published runs, as a derived study passes it to
    `bbn.engine.experiments.run`; its `label` (recorded in the sidecar) names the constants, so a
    cached summary is reused only with the same ones."""

    constants: "RuleConstants | None" = None

    def __call__(self, arrays: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        return summarise(arrays, self.constants)

    @property
    def function(self) -> Callable[..., dict[str, np.ndarray]]:
        return summarise

    @property
    def label(self) -> str:
        theta = None if self.constants is None else self.constants.recovery_threshold
        return f"{__name__}.summarise" + ("" if theta is None else f"[recovery_threshold={theta!r}]")


def _defined(metric: str, arrays: Mapping[str, np.ndarray]) -> bool:
    m = CLAIM_METRICS[metric]
    base = CLAIM_METRICS[m.spread_of] if m.spread_of else m
    if base.settings == ("single-change",):
        return len(arrays["change_steps"]) == 1
    return base.settings == EXPERIMENTS or len(arrays["change_steps"]) > 0


def _computable(metric: str, arrays: Mapping[str, np.ndarray], constants: "RuleConstants | None") -> bool:
    """Whether `metric_values` can give `metric` here: its rule constants are known (or stored)."""
    m = CLAIM_METRICS[metric]
    base = CLAIM_METRICS[m.spread_of] if m.spread_of else m
    if hasattr(arrays, "get") and arrays.get(SUMMARY_PREFIX + base.name) is not None:
        return True
    return all(constants is not None and getattr(constants, c) is not None for c in base.needs)


# --- the constants of the rule --------------------------------------------------------------------
@dataclass(frozen=True)
class RuleConstants:
    """The numbers of the rule fixed from the published runs before any other decision: each part's
    equivalence margin (`VERDICT_RULE`) and the common threshold of `recovery_time_common`."""

    recovery_threshold: float | None = None
    """(1 + RECOVERY_MARGIN) x the lowest mean pre-change L1 level among the paper's four agents."""
    margins: tuple[tuple[str, str, float], ...] = field(default=())
    """(setting, metric, margin in the metric's units)."""

    def margin(self, setting: str, metric: str) -> float:
        for s, m, v in self.margins:
            if (s, m) == (setting, metric):
                return v
        raise ValueError(f"`constants` hold no margin for {metric!r} in {setting!r}")

    def to_dict(self) -> dict[str, Any]:
        return {"recovery_threshold": self.recovery_threshold, "margins": [list(m) for m in self.margins]}


def rule_constants(data: Mapping[str, Mapping[str, np.ndarray]]) -> RuleConstants:
    """The `RuleConstants` of `data` (``{experiment: arrays}``): the published runs of the default data.

    The common threshold comes from the single-change experiment (None without one); each margin is
    `MARGIN_FRACTION` of the spread between the baselines' means of a location metric (max - min), or
    of the baselines' mean spread for a variance metric, in every setting of `data`."""
    theta = None
    if "single-change" in data:
        levels = metric_values(data["single-change"], "l1_pre_change")
        theta = float((1.0 + RECOVERY_MARGIN) * min(float(np.mean(levels[a])) for a in PAPER_AGENTS if a in levels))
    constants = RuleConstants(theta)
    margins = []
    for setting, arrays in data.items():
        for name, m in CLAIM_METRICS.items():
            if not (m.decides and _defined(name, arrays) and _computable(name, arrays, constants)):
                continue
            values = metric_values(arrays, name, constants)
            means = [float(np.mean(values[b])) for b in BASELINES if b in values]
            if not means:
                continue
            scale = float(np.mean(means)) if m.spread_of else float(np.ptp(means))
            margins.append((setting, name, MARGIN_FRACTION * scale))
    return RuleConstants(theta, tuple(margins))


def pairing_correlations(
    data: Mapping[str, Mapping[str, np.ndarray]], constants: RuleConstants, variant: str = "bbn"
) -> pd.DataFrame:
    """How much the pairing of runs by index carries: the Pearson correlation of `variant`'s and each
    baseline's per-run values of every primary metric (run i against run i), one row per comparison."""
    rows = []
    for c in CLAIMS:
        arrays = data.get(c.setting)
        if arrays is None:
            continue
        for metric in dict.fromkeys(p.metric for p in c.parts):
            values = metric_values(arrays, metric, constants)
            for b in dict.fromkeys(p.baseline for p in c.parts if p.metric == metric):
                x, y = values[variant], values[b]
                r = float(np.corrcoef(x, y)[0, 1]) if np.ptp(x) > 0 and np.ptp(y) > 0 else np.nan
                rows.append({"claim": c.id, "setting": c.setting, "metric": metric, "baseline": b, "r": r})
    return pd.DataFrame(rows)


def per_run_metrics(
    arrays: Mapping[str, np.ndarray], metrics: Sequence[str] | None = None, constants: "RuleConstants | None" = None
) -> pd.DataFrame:
    """Long table (agent, run, metric, value) of the metrics defined for this experiment (those that
    need a rule constant only with `constants`)."""
    names = [m for m in (metrics or CLAIM_METRICS) if _defined(m, arrays) and _computable(m, arrays, constants)]
    rows: list[dict[str, Any]] = []
    for name in names:
        for agent, x in metric_values(arrays, name, constants).items():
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
    margin: float = np.nan,
    paired: bool = False,
) -> pd.DataFrame:
    """One family: `variant` against each baseline on `metric` (`bbn.analysis.stats.compare_family`).

    Adds ``mde_d`` (Cohen's d), ``sd_pooled``, ``mde`` (= mde_d x sd_pooled, in the metric's
    units), ``margin`` (the part's equivalence margin, as given), ``bf_p_holm`` and ``p`` (the
    deciding Holm-adjusted p-value: the permutation test's, or for a variance metric the
    Brown-Forsythe test's on the `raw` values, whose spread `values` are).  `paired`: paired tests
    (runs matched by position).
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
        df = stats.compare_family(samples, variant, n_resamples=n_resamples, seed=seed, paired=paired)
    n_a = samples[variant].size
    n_b = np.array([samples[b].size for b in df["baseline"]])
    df["n_a"], df["n_b"] = n_a, n_b
    df["mde_d"] = [stats.min_detectable_effect(n_a, int(nb), ALPHA, POWER) for nb in n_b]
    df["sd_pooled"] = np.sqrt(((n_a - 1) * df["sd_a"] ** 2 + (n_b - 1) * df["sd_b"] ** 2) / (n_a + n_b - 2))
    df["mde"] = df["mde_d"] * df["sd_pooled"]
    df["se"] = np.sqrt(df["sd_a"] ** 2 / n_a + df["sd_b"] ** 2 / n_b)  # of d, on the compared values
    df["margin"] = float(margin)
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
    constants: RuleConstants | None = None,
) -> pd.DataFrame:
    """Every family: experiment x metric x variant against `baselines` (one row per baseline); the
    margins and the common threshold are `constants` (default: those of `data` itself)."""
    constants = rule_constants(data) if constants is None else constants
    frames: list[pd.DataFrame] = []
    for exp, arrays in data.items():
        for metric in metrics or CLAIM_METRICS:
            m = CLAIM_METRICS[metric]
            if not (m.decides and _defined(metric, arrays) and _computable(metric, arrays, constants)):
                continue
            frames.extend(_family(exp, arrays, metric, v, baselines, n_resamples, constants) for v in variants)
    return pd.concat(frames, ignore_index=True)


def _family(
    exp: str,
    arrays: Mapping[str, np.ndarray],
    metric: str,
    variant: str,
    baselines: Sequence[str],
    n_resamples: int,
    constants: RuleConstants,
    rule: str = "default",
) -> pd.DataFrame:
    m = CLAIM_METRICS[metric]
    values = metric_values(arrays, metric, constants)
    raw = metric_values(arrays, m.spread_of, constants) if m.spread_of else None
    df = compare_metric(
        values,
        metric,
        variant,
        baselines=baselines,
        seed=family_seed(exp, metric, variant),
        n_resamples=n_resamples,
        raw=raw,
        margin=constants.margin(exp, metric),
        paired=rule == "paired",
    )
    if rule == "mde-margin":
        df["margin"] = df["mde"]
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
    """``primary``, ``secondary (...)`` or ``reading (...)``."""
    parts: tuple[PartResult, ...]
    verdict: str


def _replace_metric(parts: tuple[Part, ...], metric: str) -> tuple[Part, ...]:
    return tuple(Part(metric, p.baseline, p.relation) for p in parts)


def _row_sets(c: ClaimSpec, secondary_metrics: bool, readings: bool) -> list[tuple[tuple[Part, ...], str]]:
    """(parts, why) of every row of claim `c` for one variant: its own parts (why ""), each secondary
    metric (why "metric ...") and each reading (why "reading ...")."""
    out: list[tuple[tuple[Part, ...], str]] = [(c.parts, "")]
    if secondary_metrics:
        out += [(_replace_metric(c.parts, m), f"metric {m}") for m in c.secondary_metrics]
    if readings:
        out += [(r.parts, f"reading {r.label}") for r in c.readings]
    return out


def _role(variant_index: int, variant: str, why: str) -> str:
    if why.startswith("reading "):
        return f"reading ({why[len('reading ') :]}" + (f", variant {variant})" if variant_index else ")")
    bits = [w for w in ((f"variant {variant}" if variant_index else ""), why) if w]
    return "secondary (" + ", ".join(bits) + ")" if bits else "primary"


def decide_claims(
    data: Mapping[str, Mapping[str, np.ndarray]],
    *,
    claims: Sequence[ClaimSpec] = CLAIMS,
    secondary_variants: bool = True,
    secondary_metrics: bool = True,
    readings: bool = True,
    n_resamples: int = N_RESAMPLES,
    constants: RuleConstants | None = None,
    rule: str = "default",
) -> list[ClaimResult]:
    """Decide every claim on `data` (``{experiment: arrays}``) by `rule` (`bbn.analysis.verdicts.RULES`).

    The first variant with the claim's own metric gives the primary row.  Other rows: the other
    variants (`secondary_variants`), the secondary metrics (`secondary_metrics`, for every variant)
    and the claim's other readings (`readings`, for every variant).  `constants`: the margins and the
    common threshold of the published runs (default: those of `data`, which then are the published
    runs).  Families are computed once each and seeded by `family_seed`, so a row never depends on
    which other rows were asked for.
    """
    if rule not in RULES:
        raise ValueError(f"`rule` must be one of {', '.join(RULES)}; got {rule!r}")
    constants = rule_constants(data) if constants is None else constants
    cache: dict[tuple[str, str, str], pd.DataFrame] = {}

    def family(exp: str, metric: str, variant: str) -> pd.DataFrame:
        key = (exp, metric, variant)
        if key not in cache:
            if exp not in data:
                raise ValueError(f"`data` lacks experiment {exp!r}")
            df = _family(exp, data[exp], metric, variant, BASELINES, n_resamples, constants, rule)
            cache[key] = df.set_index("baseline")
        return cache[key]

    out = []
    for c in claims:
        variants = c.variants if secondary_variants else c.variants[:1]
        for vi, variant in enumerate(variants):
            for parts, why in _row_sets(c, secondary_metrics, readings):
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
                        margin=row["margin"],
                    )
                    results.append(PartResult(p, variant, row, v))
                metric = "+".join(dict.fromkeys(p.metric for p in parts))
                verdict = combine_verdicts([r.verdict for r in results])
                out.append(ClaimResult(c, variant, metric, _role(vi, variant, why), tuple(results), verdict))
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

    The rule (`bbn.analysis.robustness.ROBUSTNESS_RULE`, stated in notebook 06 before the numbers), in its
    comparative reading: for each setting and metric (final cumulative reward, final L1 error), the
    *local spread* of BBN (max - min of the cell means over the 3x3 block of the grid around the
    paper's values) against those of zeta-R-Max and zeta-EB; BBN below both everywhere supports C8, a
    zeta baseline below BBN by more than the cells' noise contradicts it.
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
                    "margin": row["margin"],
                    "se": row["se"],
                    "n_bbn": row["n_a"],
                    "n_baseline": row["n_b"],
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
def published_constants(data_dir: Path) -> RuleConstants:
    """The rule constants of the published runs: those of the default data in `data_dir`."""
    return rule_constants(load_data(data_dir)[0])


def load_data(data_dir: Path, experiments: Sequence[str] = EXPERIMENTS) -> tuple[dict, dict]:
    """``({experiment: arrays}, {experiment: sidecar})`` from `data_dir` (ValueError if one is missing)."""
    data, metas = {}, {}
    for name in experiments:
        data[name], metas[name] = load(name, Path(data_dir))
    return data, metas
