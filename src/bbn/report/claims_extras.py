"""The sections of ``paper/claims.md`` beyond one set of verdicts: the size of each change, the margins,
the headline tables, the rule changes since the first version, and the pairing of the runs.
`claims_extras` gathers their inputs from a data folder; each ``*_section`` renders one of them."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from ..analysis import claims as cl
from ..analysis.alternatives import ALTERNATIVES
from ..analysis.changes import change_size_table
from ..analysis.sensitivity import decide_alternative
from ..analysis.stability_tables import Stability
from ..analysis.verdicts import CLAIMS, N_RESAMPLES, PAPER_AGENTS
from ..engine.experiments import load
from .headline import (
    bbn_ns_table,
    change_size_markdown,
    headline_table,
    markdown_table,
    readings_table,
    rule_change_table,
)
from .style import agent_style

__all__ = [
    "ClaimsExtras",
    "claims_extras",
    "change_datasets",
    "rule_versions",
    "changes_section",
    "margins_section",
    "headline_section",
    "rule_changes_section",
    "correlations_section",
]

#: The schedules of the change-size table: (label, experiment, alternative label or None for the default).
SCHEDULES = (
    ("setting ii: derangement of each red cell's actions (default)", "single-change", None),
    ("setting ii: swap of whole distributions between states (co-primary)", "single-change", "swap-states"),
    ("setting ii: swap between states, relative moves", "single-change", "swap-states-relative"),
    ("setting ii: derangement, red cells 7, 11, 13, 17", "single-change", "red-7-11-13-17"),
    ("setting iii: swap of two cells' whole distributions (default)", "periodic-change", None),
    ("setting iii: swap of two cells, relative moves (first version)", "periodic-change", "periodic-relative"),
    ("setting iii: swap, red cells 7, 11, 13, 17", "periodic-change", "red-7-11-13-17"),
)
_AGENTS = (*PAPER_AGENTS, "bbn-ns")


@dataclass(frozen=True)
class ClaimsExtras:
    """What the extra sections of ``paper/claims.md`` show (each None or empty: its section is left out)."""

    constants: cl.RuleConstants | None = None
    changes: pd.DataFrame | None = None
    versions: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    correlations: pd.DataFrame | None = None


def change_datasets(data_dir: Path) -> list[tuple[str, str, Mapping[str, np.ndarray]]]:
    """(schedule, experiment, arrays) of every schedule of `SCHEDULES` whose data `data_dir` holds."""
    out: list[tuple[str, str, Mapping[str, np.ndarray]]] = []
    for label, exp, alt in SCHEDULES:
        folder = Path(data_dir) if alt is None else Path(data_dir) / "sensitivity" / alt
        if (folder / f"{exp}.npz").is_file():
            out.append((label, exp, load(exp, folder)[0]))
    return out


def rule_versions(
    data_dir: Path,
    data: Mapping[str, Mapping[str, np.ndarray]],
    results: Sequence[cl.ClaimResult],
    c8: pd.DataFrame,
    n_resamples: int = N_RESAMPLES,
) -> list[tuple[str, dict[str, str]]]:
    """The primary verdicts under each version of the rule since the first one, in order: exact ties with
    the MDE as margin and C8's absolute reading; the tie rule; C8 read comparatively; the fixed margins
    (this version).  Empty when `data_dir` lacks the exact-ties alternative or the sweeps."""
    exact = next((a for a in ALTERNATIVES if a.label == "exact-ties"), None)
    if exact is None or c8.empty or not (Path(data_dir) / "sensitivity" / "exact-ties").is_dir():
        return []
    c8v = c8.groupby("yardstick", sort=False)["verdict"].first()

    def primary(long: pd.DataFrame) -> dict[str, str]:
        rows = long[long["role"] == "primary"].drop_duplicates(["claim"])
        return dict(zip(rows["claim"], rows["claim_verdict"]))

    first = primary(decide_alternative(data_dir, exact, n_resamples=n_resamples, rule="mde-margin"))
    mde = cl.decide_claims(data, n_resamples=n_resamples, rule="mde-margin", secondary_metrics=False, readings=False)
    tie = {r.claim.id: r.verdict for r in mde if r.role == "primary"}
    now = {r.claim.id: r.verdict for r in results if r.role == "primary"}
    return [
        ("first version: exact ties, MDE as margin, C8 absolute", {**first, "C8": c8v["c8-absolute"]}),
        ("+ the tie rule", {**tie, "C8": c8v["c8-absolute"]}),
        ("+ C8 read comparatively", {**tie, "C8": c8v["default"]}),
        ("+ margins fixed in the metric's units (this version)", {**now, "C8": c8v["default"]}),
    ]


def claims_extras(
    data_dir: Path,
    data: Mapping[str, Mapping[str, np.ndarray]],
    results: Sequence[cl.ClaimResult],
    c8: pd.DataFrame,
    *,
    n_resamples: int = N_RESAMPLES,
) -> ClaimsExtras:
    """Every input of the extra sections, from `data_dir` (the default data `data` decided into `results`)."""
    constants = cl.rule_constants(data)
    datasets = change_datasets(data_dir)
    return ClaimsExtras(
        constants=constants,
        changes=change_size_table(datasets, _AGENTS) if datasets else None,
        versions=rule_versions(data_dir, data, results, c8, n_resamples),
        correlations=cl.pairing_correlations(data, constants),
    )


def changes_section(extras: ClaimsExtras) -> list[str]:
    if extras.changes is None:
        return []
    labels = {a: agent_style(a).label for a in _AGENTS}
    return [
        "",
        "### The size of each change",
        "",
        "Each change of the true world, measured on the runs' own change draws (the same for every agent): the "
        "mean over all 125 pairs of the L1 distance between the true transition distributions just before and "
        "just after it, and that mean over the pairs it moved, each with its ratio to setting ii's default "
        "(`paper/interpretation.md`, N6); then how much each agent's mean L1 error jumps at the change "
        "(`l1_jump`, the mean over runs and changes). The defaults of both settings meet the criterion of N6 "
        "(within a factor 2 of setting ii's derangement) when both ratios lie between 0.5 and 2.",
        "",
        *markdown_table(change_size_markdown(extras.changes, _AGENTS, labels)),
    ]


def margins_section(extras: ClaimsExtras) -> list[str]:
    k = extras.constants
    if k is None:
        return []
    used = {(c.setting, p.metric) for c in CLAIMS for parts in (c.parts, *(r.parts for r in c.readings)) for p in parts}
    rows = [[s, f"`{m}`", format(v, cl.CLAIM_METRICS[m].fmt)] for s, m, v in k.margins if (s, m) in used]
    theta = (
        ""
        if k.recovery_threshold is None
        else (
            f" The common threshold of `recovery_time_common` (C4's reading \"common threshold\") is "
            f"{k.recovery_threshold:.4f}: 1.05 x the lowest mean pre-change L1 level among the paper's four agents."
        )
    )
    return [
        "### The margins of this data",
        "",
        "The equivalence margin of every part the claims decide, in the metric's units, from the published runs "
        "of the default data, as the rule states." + theta,
        "",
        *markdown_table((["setting", "metric", "margin"], rows)),
        "",
    ]


def headline_section(stab: Stability, robustness: tuple[str, str]) -> list[str]:
    n = stab.config.n_seeds
    return [
        "",
        "## The headline: every claim under the co-primary readings",
        "",
        f"*Verdict*: the published runs (20 runs, root seed 0) of the default data. *Seed blocks*: k of the {n} "
        "disjoint blocks of runs giving that verdict, with its 95% Clopper-Pearson interval; **seed-fragile** "
        f"when fewer than {int(0.8 * n)} of {n} give it (with an effect near the MDE, about 8 of 10 is what power "
        "predicts). *Pooled*: the verdict of the 200 runs together, with the same margins. *Other worlds*: the "
        "random-effects estimate of every part over the 10 other worlds, decided by the same rule. Setting ii as "
        "a swap between states (`swap-states`) and the baselines under the conventions of the replication's "
        "code (`re23-baselines`, which agree with that code: `paper/crossval.md`) are decided the same way: "
        "their published verdict (k of 10 seed blocks; pooled).",
        "",
        *markdown_table(headline_table(stab, robustness)),
        "",
        "BBN-ns (eq. 6) in the non-stationary claims, in the same columns:",
        "",
        *markdown_table(bbn_ns_table(stab)),
        "",
        "### The alternative readings",
        "",
        "Each reading the paper's words allow (`paper/interpretation.md`: T5, T7, T8, M3, T12), decided by the "
        "same rule on the same runs (the visited-pairs error re-measures them), with its seed blocks and its "
        "pooled verdict:",
        "",
        *markdown_table(readings_table(stab)),
        "",
    ]


def rule_changes_section(extras: ClaimsExtras) -> list[str]:
    if not extras.versions:
        return []
    return [
        "",
        "## Every rule change since the first version",
        "",
        "The primary verdicts (20 published runs) under each version of the rule, in order; a verdict that a "
        "change moved is in bold. The first version compared values exactly (ties decided by the last bits of "
        "the arithmetic: the `exact-ties` alternative), used the design's MDE as the margin of *not supported* "
        "and read C8 as an absolute claim (local ratio below 1). Setting iii's default reading changed too "
        "(`paper/interpretation.md`, N3); its former reading is the `periodic-relative` column of "
        "`paper/sensitivity.md`.",
        "",
        *markdown_table(rule_change_table(extras.versions)),
        "",
    ]


def correlations_section(extras: ClaimsExtras) -> list[str]:
    df = extras.correlations
    if df is None or df.empty:
        return []
    r = df["r"].dropna()
    rows = [[x.claim, f"`{x.metric}`", x.baseline, f"{x.r:.2f}"] for x in df.itertuples()]
    return [
        "",
        "## How much the pairing of runs carries",
        "",
        "Run i of every agent meets the same environment draws and the same changes. The Pearson correlation of "
        "BBN's and each baseline's per-run values (run i against run i) on every primary metric, over the "
        f"published runs: median |r| = {np.median(np.abs(r)):.2f}, largest |r| = {np.max(np.abs(r)):.2f}. The "
        "deciding tests are unpaired; the paired tests are the reading `paired` of the headline.",
        "",
        *markdown_table((["claim", "metric", "baseline", "r"], rows)),
    ]
