"""The claims of the paper's section 5 and the rule that decides them, stated before any number.

`CLAIMS` splits each claim into parts (`Part`: BBN is ``better``, ``worse`` or ``not worse``
than one baseline on one per-run metric), with the other readings the paper's words allow
(`Reading`); `part_verdict` decides a part from its comparison (difference, CI, Holm p and the
part's equivalence margin) by `VERDICT_RULE`, and `combine_verdicts` a claim from its parts.
Nothing here reads data: `bbn.analysis.claims` computes the comparisons and the margins and
applies this rule; `bbn.report.markdown` prints the rule above the numbers.

>>> part_verdict("better", higher_is_better=True, diff=5.0, ci_low=2.0, ci_high=8.0,
...              p=0.001, margin=3.0)
'supported'
>>> combine_verdicts(["supported", "inconclusive"])
'inconclusive'
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

from . import stats

__all__ = [
    "ALPHA",
    "POWER",
    "N_RESAMPLES",
    "N_RESAMPLES_QUICK",
    "BASELINES",
    "PAPER_AGENTS",
    "VARIANTS",
    "PRIMARY_VARIANT",
    "VERDICTS",
    "PENDING",
    "MARGIN_FRACTION",
    "RULES",
    "VERDICT_RULE",
    "Relation",
    "part_verdict",
    "combine_verdicts",
    "Part",
    "Reading",
    "ClaimSpec",
    "CLAIMS",
    "ROBUSTNESS_CLAIM",
]

# --- fixed choices (stated in the generated markdown before any number) -----------------------
ALPHA = 0.05
"""Significance level of every decision (after Holm adjustment)."""
POWER = 0.80
"""Power defining the minimum detectable effect (MDE), reported as the design's power."""
N_RESAMPLES = 10_000
"""Resamples of the permutation test and of the BCa bootstrap."""
N_RESAMPLES_QUICK = 999
"""Resamples in quick (smoke-test) mode."""
BASELINES = ("zeta-rmax", "zeta-eb", "epsilon-greedy")
"""The paper's baselines (its figures' agents besides BBN)."""
PAPER_AGENTS = ("bbn", *BASELINES)
"""The four agents of the paper's figures."""
VARIANTS = ("bbn", "bbn-ns")
"""BBN candidates: eq. 5 (primary) and eq. 6 (secondary rows in non-stationary settings)."""
PRIMARY_VARIANT = "bbn"
VERDICTS = ("supported", "not supported", "contradicted", "inconclusive")
PENDING = "pending (sweeps)"
MARGIN_FRACTION = 0.10
"""The equivalence margin of a part, as a share of the paper's own scale of its metric."""
RULES: dict[str, str] = {
    "default": "the rule below: unpaired tests, the fixed margins",
    "mde-margin": "the margin of 'not supported' is the design's MDE (the rule as first published)",
    "paired": "paired tests (sign-flip permutation test and paired BCa interval of the mean difference "
    "of runs with the same index); the variance parts keep Brown-Forsythe",
}
"""The decision rules `bbn.analysis.claims.decide_claims` applies: ``default`` decides every verdict;
the others are alternatives, reported beside it."""

VERDICT_RULE = f"""\
Each claim is split into *parts*. A part compares one BBN variant with one baseline on one
per-run metric: d = mean(BBN) - mean(baseline) over the runs.

- **Family and p-value.** A family is one setting x one metric x one BBN variant: its
  comparisons with the three baselines (zeta-R-Max, zeta-EB, epsilon-greedy). The p-values
  are Holm-adjusted within the family. The deciding p-value is the two-sided permutation
  test of d ({N_RESAMPLES:,} resamples). For the variance parts it is the Brown-Forsythe test.
- **CI.** The {1 - ALPHA:.0%} BCa bootstrap interval of d ({N_RESAMPLES:,} resamples).
- **Holm p = {len(BASELINES) * 2 / (N_RESAMPLES + 1):.4f} is the floor of this design**, not an estimate: a two-sided
  permutation p-value counts the observed split among the resamples, so it is at least
  2 / ({N_RESAMPLES:,} + 1) = {2 / (N_RESAMPLES + 1):.4f}, and Holm multiplies the smallest p of a family of
  {len(BASELINES)} by {len(BASELINES)} (and keeps the adjusted p in order), so no Holm p of a permutation test is
  lower. It means that no resample was as extreme as the data. (The Brown-Forsythe p of a
  variance part has no such floor.)
- **Margin: the smallest difference that matters.** Each part has an equivalence margin in its
  metric's units, fixed before any verdict from the paper's own scale of that metric in that
  setting: {MARGIN_FRACTION:.0%} of the spread between the three baselines' means (max - min), or, for a
  variance part, {MARGIN_FRACTION:.0%} of the baselines' mean spread. It is computed once, from the
  published runs of the default data (20 runs, the default conventions), and the same margins then
  decide every other set of runs (the seed blocks, the pooled runs, the other worlds, every
  alternative). {MARGIN_FRACTION:.0%} is the share the cross-validation uses for its own agreement margin
  (`paper/crossval.md`). The margin does not depend on the number of runs, so *not supported*
  means "the effect is excluded from being as large as the margin", not "not significant".
- **MDE: the power of the design** (reported, deciding nothing). The minimum detectable effect: the
  smallest standardised difference d/SD (d divided by the pooled SD of the two samples, Cohen's
  effect size) that a two-sided two-sample t test at alpha = {ALPHA} detects with power {POWER} at
  these sample sizes ({stats.min_detectable_effect(20, 20, ALPHA, POWER):.2f} for 20 vs 20, \
{stats.min_detectable_effect(200, 200, ALPHA, POWER):.2f} for 200 vs 200), times the
  pooled SD, so that it is in the metric's units, as d is. An effect near the MDE is detected by
  about 80% of the sets of runs: for such a part, a seed-block agreement of 8 of 10 is what power
  predicts, not a sign of fragility.
- **"BBN better than B"** (strict; "worse" is the same with the direction reversed; for an
  error or a time, better means lower):
  - *supported*: d points the claimed way and Holm p < {ALPHA};
  - *contradicted*: d points the other way and Holm p < {ALPHA};
  - *not supported*: Holm p >= {ALPHA} and the CI excludes every effect in the claimed
    direction that is at least as large as the margin (an equivalence-style statement);
  - *inconclusive*: otherwise.
- **"BBN not worse than B"** (the "only" in "outperformed only by"):
  - *contradicted*: BBN is worse and Holm p < {ALPHA};
  - *supported*: BBN is better and Holm p < {ALPHA}, or the CI excludes every shortfall at
    least as large as the margin;
  - *inconclusive*: otherwise.
- **Variance parts** ("significantly lower variance"): the metric is each run's absolute
  deviation from its agent's median, |x - median(x)|. The Brown-Forsythe test is an ANOVA on
  exactly these deviations, so "lower variance" is the part "better" on them, decided by the
  Holm-adjusted Brown-Forsythe p.
- **Claim = all of its parts.** It is contradicted if any part is contradicted. Otherwise it
  is supported if every part is supported. Otherwise it is not supported if any part is not
  supported. Otherwise it is inconclusive.
- **Unpaired tests.** Run i of every agent meets the same environment draws and the same changes
  (its streams are keyed by the run index), so the runs could be paired by index; but the agents'
  trajectories part at their first different action, so the pairing carries little information
  (the correlations are reported), and the tests treat the samples as independent. The paired
  tests are the alternative rule `paired`.
- Words that no test can check ("slightly", "suggests ... biased toward exploration") are
  not tested. Their magnitudes are in the tables.
"""


# --- verdicts -------------------------------------------------------------------------------------
Relation = Literal["better", "worse", "not worse"]


def part_verdict(
    relation: Relation,
    *,
    higher_is_better: bool,
    diff: float,
    ci_low: float,
    ci_high: float,
    p: float,
    margin: float,
    alpha: float = ALPHA,
) -> str:
    """Verdict of one part by `VERDICT_RULE` (``diff = mean(BBN) - mean(baseline)``).

    `p` is the Holm-adjusted deciding p-value (NaN counts as not significant), `margin` the
    part's equivalence margin in the metric's units (>= 0).  A NaN CI bound never excludes
    anything.

    >>> part_verdict("worse", higher_is_better=False, diff=-0.1, ci_low=-0.2, ci_high=0.0,
    ...              p=0.01, margin=0.05)
    'contradicted'
    >>> part_verdict("not worse", higher_is_better=True, diff=-1.0, ci_low=-2.0, ci_high=0.5,
    ...              p=0.4, margin=3.0)
    'supported'
    >>> part_verdict("better", higher_is_better=True, diff=0.5, ci_low=-1.0, ci_high=2.0,
    ...              p=0.4, margin=3.0)
    'not supported'
    """
    if relation not in ("better", "worse", "not worse"):
        raise ValueError(f"`relation` must be 'better', 'worse' or 'not worse'; got {relation!r}")
    if not margin >= 0:
        raise ValueError(f"`margin` must be >= 0; got {margin}")
    # s = +1 when the claim expects d > 0 (BBN's mean above the baseline's), -1 when d < 0
    good = 1.0 if higher_is_better else -1.0
    s = -good if relation == "worse" else good
    significant = bool(p < alpha)  # False for NaN
    toward, against = s * diff > 0, s * diff < 0
    # the CI bound in the claimed direction, and the one against it, on the oriented axis s*d
    far = s * ci_high if s > 0 else s * ci_low
    near = s * ci_low if s > 0 else s * ci_high
    if relation == "not worse":
        if significant and against:
            return "contradicted"
        if (significant and toward) or near > -margin:
            return "supported"
        return "inconclusive"
    if significant and toward:
        return "supported"
    if significant and against:
        return "contradicted"
    if far < margin:
        return "not supported"
    return "inconclusive"


def combine_verdicts(verdicts: Sequence[str]) -> str:
    """The verdict of a claim from those of its parts (all must hold; see `VERDICT_RULE`).

    >>> combine_verdicts(["supported", "supported"]), combine_verdicts(["supported", "contradicted"])
    ('supported', 'contradicted')
    >>> combine_verdicts(["not supported", "inconclusive"])
    'not supported'
    """
    if not verdicts:
        raise ValueError("`verdicts` must not be empty")
    bad = [v for v in verdicts if v not in VERDICTS]
    if bad:
        raise ValueError(f"`verdicts` must be among {', '.join(VERDICTS)}; got {bad[0]!r}")
    if "contradicted" in verdicts:
        return "contradicted"
    if all(v == "supported" for v in verdicts):
        return "supported"
    if "not supported" in verdicts:
        return "not supported"
    return "inconclusive"


# --- the claims -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Part:
    """One comparison of a claim: BBN is `relation` than `baseline` on `metric`."""

    metric: str
    baseline: str
    relation: Relation


@dataclass(frozen=True)
class Reading:
    """Another reading of a claim that its words allow: other parts, decided beside the primary ones."""

    label: str
    """Short name (``reading (<label>)`` in the tables)."""
    description: str
    parts: tuple[Part, ...]


@dataclass(frozen=True)
class ClaimSpec:
    """A claim of section 5 and the test that decides it (all parts must hold)."""

    id: str
    setting: str
    quote: str
    """The paper's words, short."""
    test: str
    """What is tested, in words."""
    parts: tuple[Part, ...]
    variants: tuple[str, ...] = ("bbn",)
    """BBN variants decided (the first is the primary row)."""
    secondary_metrics: tuple[str, ...] = ()
    """Each gives a secondary row: the same parts on that metric instead."""
    note: str = ""
    readings: tuple[Reading, ...] = ()
    """The alternative readings of the claim's words (each decided for every variant)."""


def _all(metric: str, relation: Relation = "better") -> tuple[Part, ...]:
    return tuple(Part(metric, b, relation) for b in BASELINES)


def _c1_parts(metric: str) -> tuple[Part, ...]:
    return (
        Part(metric, "zeta-rmax", "worse"),
        Part(metric, "zeta-eb", "not worse"),
        Part(metric, "epsilon-greedy", "not worse"),
    )


def _c4_parts(metric: str) -> tuple[Part, ...]:
    return (Part(metric, "zeta-eb", "worse"), Part(metric, "zeta-rmax", "better"))


CLAIMS: tuple[ClaimSpec, ...] = (
    ClaimSpec(
        "C1",
        "stationary",
        "BBN is slightly outperformed by only zeta-R-max after 1,000 steps",
        "cumulative reward at t = 1000: BBN worse than zeta-R-Max; not worse than zeta-EB or epsilon-greedy",
        _c1_parts("cum_reward_1000"),
        secondary_metrics=("cum_reward_final",),
        note="'slightly' is not tested; stationary worlds use eq. 5, so only bbn is decided",
        readings=(
            Reading(
                "from step 1000 on",
                "'after 1,000 steps' as the cumulative-reward curve from step 1000 on (its mean over the steps "
                "1000..T-1), not its value at t = 1000",
                _c1_parts("cum_reward_auc_from_1000"),
            ),
        ),
    ),
    ClaimSpec(
        "C2",
        "stationary",
        "In terms of precision of the forward model, BBN outperforms all other algorithms",
        "final L1 transition error: BBN lower than every baseline",
        _all("l1_final"),
        secondary_metrics=("l1_auc",),
    ),
    ClaimSpec(
        "C3",
        "single-change",
        "BBN outperforms zeta-EB and is outperformed by zeta-R-max in terms of cumulative reward",
        "final cumulative reward: BBN above zeta-EB and below zeta-R-Max",
        (Part("cum_reward_final", "zeta-eb", "better"), Part("cum_reward_final", "zeta-rmax", "worse")),
        variants=VARIANTS,
        secondary_metrics=("reward_after_change", "cum_reward_auc"),
    ),
    ClaimSpec(
        "C4",
        "single-change",
        "it recovers slightly more slowly than zeta-EB, though faster than zeta-R-max in terms of transition error",
        "restricted mean time to recover the pre-change L1 error: BBN longer than zeta-EB, shorter than zeta-R-Max",
        _c4_parts("recovery_time"),
        variants=VARIANTS,
        secondary_metrics=("l1_excess_after_change",),
        note="'slightly' is not tested",
        readings=(
            Reading(
                "common threshold",
                "recovery to one L1 level common to every agent (1.05 x the lowest pre-change level among the "
                "paper's four agents), not to each agent's own pre-change level, which sets a harder target for "
                "the agent with the better model",
                _c4_parts("recovery_time_common"),
            ),
        ),
    ),
    ClaimSpec(
        "C5",
        "periodic-change",
        "BBN outperforms all other algorithms in terms of cumulative reward",
        "final cumulative reward: BBN above every baseline",
        _all("cum_reward_final"),
        variants=VARIANTS,
        secondary_metrics=("reward_after_change", "cum_reward_auc"),
    ),
    ClaimSpec(
        "C6",
        "periodic-change",
        "[BBN outperforms all other algorithms in terms of] transition error",
        "AUC of the L1 transition error: BBN lower than every baseline",
        _all("l1_auc"),
        variants=VARIANTS,
        secondary_metrics=("l1_final",),
        note="primary metric is the AUC: with a change every 200 steps the final value is one phase of the cycle",
    ),
    ClaimSpec(
        "C7",
        "periodic-change",
        "with a significantly lower variance",
        "Brown-Forsythe: BBN's spread lower than every baseline's, for the final cumulative reward and "
        "for the final L1 error",
        _all("spread_cum_reward_final") + _all("spread_l1_final"),
        variants=VARIANTS,
        readings=(
            Reading(
                "reward variance",
                "'with a significantly lower variance' as a statement about the cumulative reward alone (the "
                "sentence's first metric), not about both the reward and the transition error",
                _all("spread_cum_reward_final"),
            ),
        ),
    ),
)

ROBUSTNESS_CLAIM = ClaimSpec(
    "C8",
    "sweeps",
    "The goal of the experiments is to study the robustness of BBN w.r.t. the algorithm hyper-parameters",
    "the paper's stated goal, read comparatively: BBN's local spread under halving or doubling its parameters "
    "against the zeta baselines' (`bbn.analysis.robustness`, notebook 06)",
    (),
)
