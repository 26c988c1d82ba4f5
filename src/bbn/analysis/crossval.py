"""Cross-validation of the baselines against the independent replication's code (Re23).

Re23 (Chartouny, Nadal & Khamassi, ReScience C; code ``AugustinChrtn/Reproduction``,
commit c9d71d7, DOI 10.5281/zenodo.11612146) is the only other public implementation of
zeta-R-Max, zeta-EB, R-Max, BEB and epsilon-greedy on the world of Lopes et al. (2012).
``data/external/re23/`` holds its world ``Stationary_-1_1`` and the per-run results of its
own code there (20 runs x 3000 steps, its fitted parameters).  This module runs our five
baselines on that world with the same parameters, through the normal cached
`bbn.engine.experiments.run`, under a convention profile (`bbn.agents.CONVENTIONS`), and
compares the cumulative reward at step 3000 run distribution by run distribution.

The verdict rule (`VERDICT_RULE`) is fixed before any number is computed: an agent
*agrees* when the 95% confidence interval of the difference of means (ours minus Re23's)
lies within +-10% of the spread between Re23's best and worst agent means on that world
(an equivalence statement); otherwise it *differs*.

Every function returns plain data (DataFrames, dicts, strings); the notebook
``notebooks/09_cross_validation.ipynb`` only calls them.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd

from .. import io
from ..agents import CONVENTIONS, make_config
from ..engine.config import ExperimentConfig
from ..engine.experiments import load, run
from .claims import SUMMARY_PREFIX, summarise
from .stats import bootstrap_ci_mean_diff, permutation_test_mean_diff

__all__ = [
    "re23_dir",
    "RE23_RUNS",
    "RE23_STEPS",
    "RE23_WORLD",
    "BASELINES",
    "TOLERANCE_FRACTION",
    "VERDICT_RULE",
    "VARIANTS",
    "re23_results",
    "re23_parameters",
    "re23_cum_reward",
    "tolerance",
    "crossval_config",
    "run_variant",
    "compare_with_re23",
    "compare_variants",
    "verdict_markdown",
    "sizes",
    "re23_summary",
    "profile_table",
    "convention_costs",
    "tail_check",
    "write_markdown",
]

#: The world of the comparison, relative to the repository root (portable in the config hash).
RE23_WORLD = "data/external/re23/Stationary_-1_1.npz"
#: Re23's own runs per agent and steps per run (its results file): the size of our side of the comparison.
RE23_RUNS, RE23_STEPS = 20, 3000


def re23_dir() -> Path:
    """Re23's worlds and results, copied into the repository (see its README.md): under the
    project's data folder (`bbn.io.paths`, resolved now)."""
    return io.paths().data / "external" / "re23"


#: Our five baselines, in the order of the tables.
BASELINES = ("zeta-rmax", "zeta-eb", "rmax", "beb", "epsilon-greedy")
TOLERANCE_FRACTION = 0.10
VERDICT_RULE = (
    "An agent *agrees* with Re23 when the 95% bootstrap confidence interval (BCa, 10,000 resamples) "
    "of the difference of mean cumulative reward at step 3000 (ours minus Re23's, 20 runs each) lies "
    "inside +-10% of the spread between Re23's best and worst agent means on the same world "
    "(an equivalence margin; about +-120 reward on Stationary_-1_1). Otherwise it *differs*. "
    "The difference in units of the combined standard error and a two-sided permutation test "
    "are reported alongside."
)

#: Each convention of the re23 profile as a group of fields, to switch one at a time.
_GROUPS: dict[str, tuple[str, ...]] = {
    "planner": ("planner", "vi_tol"),
    "untried": ("untried",),
    "zeta-timing": ("zeta_timing",),
    "rmax-m-noisy": ("m_noisy", "noisy_cells"),
    "beb-prior": ("prior_count", "prior_shape", "model"),
}
#: The variants of the comparison: the full profiles, then each convention alone (on default).
VARIANTS = ("re23", "default", *(f"only-{g}" for g in _GROUPS))


def re23_results(path: Path | None = None) -> dict[str, Any]:
    """The results file of Re23's own code (settings, metrics, per-agent runs; default: its
    Stationary_-1_1 results in `re23_dir`)."""
    path = re23_dir() / "results_Stationary_-1_1.json" if path is None else Path(path)
    return json.loads(path.read_text())


#: Re23 parameter name -> our field, per agent (everything else is a convention or is equal).
_PARAMS = {
    "zeta-rmax": {
        "gamma": "gamma",
        "m": "m",
        "alpha": "alpha",
        "step_update": "k",
        "prior_LP": "prior",
        "Rmax": "r_max",
    },
    "zeta-eb": {"gamma": "gamma", "beta": "beta", "alpha": "alpha", "step_update": "k", "prior_LP": "prior"},
    "rmax": {"gamma": "gamma", "m": "m", "Rmax": "r_max"},
    "beb": {"gamma": "gamma", "beta": "beta"},
    "epsilon-greedy": {"gamma": "gamma", "epsilon": "epsilon"},
}


def re23_parameters(results: dict[str, Any] | None = None) -> tuple[tuple[str, str, Any], ...]:
    """Re23's fitted parameters as `ExperimentConfig.overrides` (agent, field, value).

    R-Max's ``m_u = 12`` in its uncertain states and BEB's ``coeff_prior = 2`` are part of
    the re23 convention profile, and this function checks that they match it."""
    results = re23_results() if results is None else results
    out = []
    for agent in BASELINES:
        params = results["agents"][agent]["parameters"]
        for theirs, ours in _PARAMS[agent].items():
            value = params[theirs]
            out.append((agent, ours, int(value) if ours == "k" else float(value)))
    prof = CONVENTIONS["re23"]
    rmax, beb = results["agents"]["rmax"]["parameters"], results["agents"]["beb"]["parameters"]
    if (
        float(rmax["m_u"]) != prof["rmax"]["m_noisy"]
        or tuple(rmax["uncertain_states"]) != prof["rmax"]["noisy_cells"]
        or float(beb["coeff_prior"]) != prof["beb"]["prior_count"]
    ):
        raise ValueError("`results`: Re23's m_u, uncertain_states or coeff_prior differ from the re23 profile")
    return tuple(out)


def re23_cum_reward(results: dict[str, Any] | None = None) -> dict[str, np.ndarray]:
    """Re23's cumulative reward at step 3000, per agent: (20,) arrays."""
    results = re23_results() if results is None else results
    return {a: np.asarray(results["agents"][a]["cum_reward"], dtype=float) for a in BASELINES}


def tolerance(re23: dict[str, np.ndarray], fraction: float = TOLERANCE_FRACTION) -> float:
    """The equivalence margin: `fraction` of the spread of Re23's agent means."""
    means = [float(np.mean(v)) for v in re23.values()]
    return fraction * (max(means) - min(means))


def _variant_overrides(variant: str) -> tuple[str, tuple[tuple[str, str, Any], ...]]:
    """(conventions profile, extra overrides) of a variant."""
    if variant in CONVENTIONS:
        return variant, ()
    group = variant.removeprefix("only-")
    if not variant.startswith("only-") or group not in _GROUPS:
        raise ValueError(f"`variant` must be one of {', '.join(VARIANTS)}; got {variant!r}")
    extra = [
        (a, f, v)
        for a, kw in CONVENTIONS["re23"].items()
        if a in BASELINES
        for f, v in kw.items()
        if f in _GROUPS[group]
    ]
    return "default", tuple(extra)


def crossval_config(
    variant: str = "re23", *, n_runs: int = RE23_RUNS, n_steps: int = RE23_STEPS, seed: int = 0
) -> ExperimentConfig:
    """The experiment of one variant: our five baselines on Stationary_-1_1 with Re23's parameters."""
    conventions, extra = _variant_overrides(variant)
    return ExperimentConfig(
        name="stationary",
        agents=BASELINES,
        n_runs=n_runs,
        n_steps=n_steps,
        seed=seed,
        world_file=RE23_WORLD,
        conventions=conventions,
        overrides=re23_parameters() + extra,
    )


def _crossval_dir(data_dir: str | Path | None) -> Path:
    """`data_dir`, by default the project's ``data/crossval`` (resolved now)."""
    return io.paths().data / "crossval" if data_dir is None else Path(data_dir)


def run_variant(
    variant: str,
    data_dir: str | Path | None = None,
    *,
    n_runs: int = RE23_RUNS,
    n_steps: int = RE23_STEPS,
    progress: bool | None = False,
) -> dict[str, np.ndarray]:
    """Run (or reuse from ``<data_dir>/<variant>/``) one variant; cumulative reward per agent (runs,)."""
    cfg = crossval_config(variant, n_runs=n_runs, n_steps=n_steps)
    out = _crossval_dir(data_dir) / variant
    run(cfg, out, progress=progress, summarise=summarise)  # per-run metrics are all it needs
    return cum_rewards(load(cfg.name, out)[0], BASELINES)


def cum_rewards(arrays: dict[str, np.ndarray], agents: Sequence[str]) -> dict[str, np.ndarray]:
    """Cumulative reward at the last step, per run, of each of `agents` in a result (per-step arrays
    or a `bbn.analysis.claims.summarise` file)."""
    names = [str(a) for a in arrays["agents"]]
    key = SUMMARY_PREFIX + "cum_reward_final"
    if key in arrays:
        return {a: np.asarray(arrays[key][names.index(a)], dtype=float) for a in agents}
    return {a: arrays["reward_ext"][names.index(a)].sum(axis=1) for a in agents}


def compare_with_re23(
    ours: dict[str, np.ndarray],
    re23: dict[str, np.ndarray],
    *,
    margin: float | None = None,
    n_resamples: int = 10_000,
    seed: int = 0,
) -> pd.DataFrame:
    """One row per agent: both means and standard errors, the difference, its 95% CI, the
    difference in combined SE, the permutation p-value and the verdict of `VERDICT_RULE`."""
    margin = tolerance(re23) if margin is None else margin
    rows = []
    for agent in BASELINES:
        a, b = np.asarray(ours[agent], float), np.asarray(re23[agent], float)
        se_a, se_b = a.std(ddof=1) / np.sqrt(a.size), b.std(ddof=1) / np.sqrt(b.size)
        lo, hi = bootstrap_ci_mean_diff(a, b, 0.95, n_resamples, seed)
        diff, p = permutation_test_mean_diff(a, b, n_resamples, seed)
        agrees = -margin <= lo and hi <= margin
        rows.append(
            {
                "agent": agent,
                "ours": a.mean(),
                "ours_se": se_a,
                "ours_n": a.size,
                "re23": b.mean(),
                "re23_se": se_b,
                "re23_n": b.size,
                "diff": diff,
                "ci_low": lo,
                "ci_high": hi,
                "diff_se": diff / np.hypot(se_a, se_b),
                "perm_p": p,
                "margin": margin,
                "verdict": "agrees" if agrees else "differs",
            }
        )
    return pd.DataFrame(rows).set_index("agent")


def compare_variants(
    variants: Sequence[str] = VARIANTS,
    data_dir: str | Path | None = None,
    *,
    n_runs: int = RE23_RUNS,
    n_steps: int = RE23_STEPS,
    n_resamples: int = 10_000,
) -> pd.DataFrame:
    """`compare_with_re23` for each variant, stacked with a ``variant`` index level."""
    re23 = re23_cum_reward()
    frames = {
        v: compare_with_re23(run_variant(v, data_dir, n_runs=n_runs, n_steps=n_steps), re23, n_resamples=n_resamples)
        for v in variants
    }
    return pd.concat(frames, names=["variant"])


LABELS = {
    "zeta-rmax": "zeta-R-Max",
    "zeta-eb": "zeta-EB",
    "rmax": "R-Max",
    "beb": "BEB",
    "epsilon-greedy": "epsilon-greedy",
}


def verdict_markdown(
    table: pd.DataFrame,
    *,
    n_runs: int = RE23_RUNS,
    n_steps: int = RE23_STEPS,
    tails: dict[str, pd.DataFrame] | None = None,
) -> str:
    """The verdict tables as markdown: one per full profile, then each convention alone, the
    difference to Re23 per variant, and the `tail_check` of each agent that still differs."""
    margin = float(table["margin"].iloc[0])
    lines = [
        "# Cross-validation of the baselines against the independent replication (Re23)",
        "",
        "Generated by `bbn.analysis.crossval` (notebook `notebooks/09_cross_validation.ipynb`); do not edit by hand.",
        "",
        f"World `Stationary_-1_1` of Re23 (Chartouny, Nadal & Khamassi, ReScience C, DOI 10.5281/zenodo.11612146), "
        f"Re23's fitted parameters, {n_runs} runs x {n_steps} steps here against Re23's own 20 runs. "
        "Measure: cumulative reward at the last step.",
        "",
        f"**Rule (stated before the numbers).** {VERDICT_RULE} Here the margin is +-{margin:.1f}.",
        "",
        "Terms and abbreviations (CI, BCa, SE, equivalence margin, ...): [`glossary.md`](glossary.md).",
        "",
    ]
    odd = [
        (v, a, r)
        for (v, a), r in table.iterrows()
        if v in ("re23", "default") and r.verdict == "agrees" and (r.ci_low > 0 or r.ci_high < 0)
    ]
    for v, a, r in odd[:1]:  # agreement is equivalence, not a test of zero: say so where it looks odd
        lines += [
            f"An agent can *agree* with a small permutation p and a CI that excludes 0 ({LABELS.get(a, a)} under "
            f"`{v}`: p = {r.perm_p:.2g}, CI [{r.ci_low:+.0f}, {r.ci_high:+.0f}]): agreement is tested against "
            f"the equivalence margin (+-{margin:.1f}), not against 0, so a real difference smaller than the "
            "margin agrees.",
            "",
        ]
    for variant in table.index.get_level_values("variant").unique():
        t = table.loc[variant]
        title = {"re23": "Under the re23 convention profile", "default": "Under the default conventions"}.get(
            variant, f"Default conventions with one Re23 convention switched on: `{variant.removeprefix('only-')}`"
        )
        lines += [
            f"## {title}",
            "",
            "| agent | this project | Re23's code | difference [95% CI] | difference / combined SE | "
            "permutation p | verdict |",
            "|---|---:|---:|---:|---:|---:|---|",
        ]
        for agent, r in t.iterrows():
            lines.append(
                f"| {LABELS.get(agent, agent)} | {r.ours:.0f} +- {r.ours_se:.0f} | {r.re23:.0f} +- {r.re23_se:.0f} | "
                f"{r['diff']:+.0f} [{r.ci_low:+.0f}, {r.ci_high:+.0f}] | {r.diff_se:+.1f} | {r.perm_p:.3g} | "
                f"{r.verdict} |"
            )
        lines.append("")
    lines.append("Means +- one standard error over runs.")
    costs = convention_costs(table)
    lines += [
        "",
        "## What each convention costs",
        "",
        "Difference of mean cumulative reward, this project minus Re23's code, per variant "
        "(`only-X`: the default conventions with the single Re23 convention X switched on).",
        "",
        "| variant | " + " | ".join(LABELS[a] for a in costs.columns) + " |",
        "|---|" + "---:|" * len(costs.columns),
    ]
    for variant, r in costs.iterrows():
        lines.append(f"| {variant} | " + " | ".join(f"{v:+.0f}" for v in r) + " |")
    for agent, tail in (tails or {}).items():
        ours = tail.iloc[-1]
        low_col = [c for c in tail.columns if c.startswith("share below")][0]
        lines += [
            "",
            f"## Why {LABELS.get(agent, agent)} still differs under the re23 profile",
            "",
            f"The same agent with {int(ours.runs)} runs (the first {int(tail.iloc[1].runs)} are the runs above). "
            "If the bulk of the distribution agrees and the gap comes from a few poor runs, the "
            "difference is one of sampling in the tail, not of the implementation.",
            "",
            f"| sample | runs | mean | median | SE | {low_col} | difference [95% CI] | verdict |",
            "|---|---:|---:|---:|---:|---:|---:|---|",
        ]
        for label, r in tail.iterrows():
            d = "" if pd.isna(r.get("diff")) else f"{r['diff']:+.0f} [{r.ci_low:+.0f}, {r.ci_high:+.0f}]"
            lines.append(
                f"| {label} | {int(r.runs)} | {r['mean']:.0f} | {r['median']:.0f} | {r.se:.0f} | "
                f"{r[low_col]:.2f} | {d} | {'' if pd.isna(r.get('verdict')) else r.verdict} |"
            )
    return "\n".join(lines) + "\n"


def sizes(quick: bool) -> dict[str, int]:
    """Runs, steps and resamples of the notebook: 20 x 3000, or 3 x 300 in quick mode."""
    return (
        {"n_runs": 3, "n_steps": 300, "n_resamples": 1000}
        if quick
        else {"n_runs": 20, "n_steps": 3000, "n_resamples": 10_000}
    )


def re23_summary(results: dict[str, Any] | None = None) -> pd.DataFrame:
    """Re23's own results per agent: its parameters, mean and SE of the cumulative reward, range."""
    results = re23_results() if results is None else results
    rows = []
    for a in BASELINES:
        entry = results["agents"][a]
        x = np.asarray(entry["cum_reward"], float)
        rows.append(
            {
                "agent": a,
                "re23 name": entry["re23_name"],
                "parameters": ", ".join(f"{k}={v}" for k, v in entry["parameters"].items() if k != "gamma"),
                "runs": x.size,
                "mean": x.mean(),
                "se": x.std(ddof=1) / np.sqrt(x.size),
                "min": x.min(),
                "max": x.max(),
            }
        )
    return pd.DataFrame(rows).set_index("agent")


def profile_table(profile: str = "re23") -> pd.DataFrame:
    """The fields a convention profile sets, one row per (agent, field), with the default it replaces."""
    rows = []
    for agent, kw in CONVENTIONS[profile].items():
        default = make_config(agent)
        for f, v in kw.items():
            rows.append({"agent": agent, "field": f, "default": getattr(default, f), profile: v})
    return pd.DataFrame(rows)


def convention_costs(table: pd.DataFrame) -> pd.DataFrame:
    """Difference to Re23 (ours minus Re23's mean cumulative reward) per variant (rows) and agent."""
    return table["diff"].unstack("agent")[list(BASELINES)].round(1)


def tail_checks(table: pd.DataFrame, data_dir: str | Path, quick: bool = False) -> dict[str, pd.DataFrame]:
    """`tail_check` of every agent that still *differs* under the re23 profile (the notebook's sizes:
    100 runs, or 6 in the quick preset)."""
    size = sizes(quick)
    more = dict(n_runs=6, first=3, n_steps=size["n_steps"], n_resamples=size["n_resamples"]) if quick else {}
    still = [a for a, v in table.loc["re23", "verdict"].items() if v == "differs"]
    return {a: tail_check(a, data_dir, **more) for a in still}


def compute(data_dir: str | Path, quick: bool = False) -> pd.DataFrame:
    """Run (or reuse) every run notebook 09 reads: each variant, and the longer sample of each agent
    that still differs under the re23 profile; returns the comparison table."""
    size = sizes(quick)
    table = compare_variants(
        VARIANTS, data_dir, n_runs=size["n_runs"], n_steps=size["n_steps"], n_resamples=size["n_resamples"]
    )
    tail_checks(table, data_dir, quick)
    return table


def tail_check(
    agent: str = "rmax",
    data_dir: str | Path | None = None,
    *,
    n_runs: int = 100,
    n_steps: int = RE23_STEPS,
    first: int = 20,
    low: float = 1000.0,
    n_resamples: int = 10_000,
) -> pd.DataFrame:
    """More runs of one agent under the re23 profile, to see whether a difference is in the bulk
    of the run distribution or in a few poor runs.

    Runs ``0..n_runs-1`` (its first `first` runs are bit-identical to those of the 20-run
    comparison).  Rows: Re23's runs, our first `first` runs, all our runs; columns: mean,
    median, SE, the share of runs below `low`, and the rule's verdict against Re23."""
    cfg = replace(
        crossval_config("re23", n_runs=n_runs, n_steps=n_steps),
        agents=(agent,),
        overrides=tuple(o for o in crossval_config("re23").overrides if o[0] == agent),
    )
    out = _crossval_dir(data_dir) / f"re23-{agent}-{n_runs}runs"
    run(cfg, out, progress=False, summarise=summarise)
    ours = cum_rewards(load(cfg.name, out)[0], (agent,))[agent]
    re23_all = re23_cum_reward()
    margin = tolerance(re23_all)
    samples = {
        "Re23's code": re23_all[agent],
        f"ours, runs 0-{first - 1}": ours[:first],
        f"ours, runs 0-{n_runs - 1}": ours,
    }
    rows = []
    for label, x in samples.items():
        row = {
            "sample": label,
            "runs": x.size,
            "mean": x.mean(),
            "median": float(np.median(x)),
            "se": x.std(ddof=1) / np.sqrt(x.size),
            f"share below {low:g}": float((x < low).mean()),
        }
        if label != "Re23's code":
            lo, hi = bootstrap_ci_mean_diff(x, re23_all[agent], 0.95, n_resamples, 0)
            row.update(
                {
                    "diff": x.mean() - re23_all[agent].mean(),
                    "ci_low": lo,
                    "ci_high": hi,
                    "verdict": "agrees" if -margin <= lo and hi <= margin else "differs",
                }
            )
        rows.append(row)
    return pd.DataFrame(rows).set_index("sample")


def write_markdown(text: str, root: Path | None) -> Path:
    """Write the verdict tables to ``paper/crossval.md`` (or ``<root>/crossval.md`` for quick runs)."""
    path = io.paths().paper / "crossval.md" if root is None else Path(root) / "crossval.md"
    io.atomic_write_text(path, text)
    return path
