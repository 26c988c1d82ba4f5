"""How the verdicts of `bbn.analysis.claims` depend on the main interpretation choices: computed, not argued.

An alternative is plain data (`Alternative`): a change of the experiment config
(`ExperimentConfig` fields) and/or agent overrides, and the experiments it affects.  Each
affected experiment is re-run with the change through `bbn.engine.experiments.run` (cached in
``data_dir/sensitivity/<label>/``).  The configs are derived from the sidecars of the
default data in `data_dir`, so the alternative data have the default's runs, steps and
seed (quick default data give quick alternatives).  Only the agents the claims use run,
and of those only the ones the alternative changes (all of them when it changes the world or
the schedule): a run depends only on (root seed, agent, run index) and the agent's own config,
so the other agents' rows are the default data's, and these agents' numbers are exactly what
a full run would give (tested).  The claims are then decided again by
`bbn.analysis.claims.decide_claims` (primary metrics, both BBN variants) and collected in a table
claim x alternative -> verdict.  The alternatives themselves are plain data in
`bbn.analysis.alternatives` (re-exported here).

The C verdict map (`compute_c_map`, `decide_c_map`) decides every claim again at each C of
the sweep grid (`C_VALUES`).  Only the BBN variants are re-run (``data_dir/c-map/C-<value>/``);
the baselines' rows are the default data's, which is sound because an agent's draws depend
only on (root seed, agent, run index), and checked at the default's C.

C8 (robustness) is decided from the sweeps, not from these experiments; its own interpretation
choice is the yardstick of its rule, which agents the between-agent gap spans (`C8_YARDSTICKS`,
`decide_c8`).
"""

from __future__ import annotations

import shlex
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd
from joblib import Parallel, delayed
from tqdm.auto import tqdm

from ..engine.config import EXPERIMENTS, ExperimentConfig
from ..engine.experiments import config_from_meta, current_config, data_paths, load, run
from . import claims as cl
from .alternatives import AGENTS, ALTERNATIVES, C8_YARDSTICKS, DEFAULT, Alternative
from .robustness import (
    VERDICT_METRICS,
    ZETA_BASELINES,
    comparative_verdict,
    local_verdict,
    robustness_table,
    robustness_verdict,
)
from .sweep_grid import GRIDS
from .sweeps import load_sweep_file

__all__ = [
    "VERDICT_CODES",
    "config_from_meta",
    "alternative_config",
    "alternative_dir",
    "jobs",
    "run_alternatives",
    "decide_alternative",
    "decide_alternatives",
    "verdict_table",
    "C_VALUES",
    "JOINT_CLAIMS",
    "c_map_variants",
    "c_map_config",
    "c_map_dir",
    "compute_c_map",
    "c_map_data",
    "decide_c_map",
    "c_map_table",
    "joint_table",
    "joint_answer",
    "experiment_means",
    "decide_c8",
]

VERDICT_CODES = {"supported": "S", "not supported": "N", "contradicted": "C", "inconclusive": "I"}


# --- configs and runs -----------------------------------------------------------------------------
def alternative_config(base: ExperimentConfig, alt: Alternative) -> ExperimentConfig:
    """`base` with the alternative applied, restricted to the claims' `AGENTS`, and of those to
    the agents the alternative changes (`Alternative.agents_changed`; all of them when it changes
    the world or the schedule): an agent's numbers depend only on (root seed, agent, run index)
    and its own config, so the others' rows are the default data's (`_spliced`)."""
    agents = tuple(a for a in base.agents if a in AGENTS)
    missing = [a for a in AGENTS if a not in agents]
    if missing:
        raise ValueError(f"the default data of {base.name} lack agent(s) {', '.join(missing)}")
    changed = alt.agents_changed
    if changed is not None:
        agents = tuple(a for a in agents if a in changed)
    overrides = tuple(o for o in base.overrides if o[0] in agents) + alt.overrides
    return replace(base, agents=agents, overrides=overrides, **dict(alt.config))


def _spliced(
    name: str, data_dir: Path, src: Path, derive: Callable[[ExperimentConfig], ExperimentConfig], what: str, remedy: str
) -> dict[str, np.ndarray]:
    """The per-run metrics (`bbn.analysis.claims.summarise`) of the default data of `name`, with the
    rows of the agents run in `src` replaced by theirs (ValueError when `src`'s data were not made
    from these default data, i.e. their config is not ``derive(default config)``)."""
    a0, m0 = load(name, Path(data_dir))
    a1, m1 = load(name, src)
    if m1.get("source_hash") != m0.get("source_hash") or config_from_meta(m1) != derive(config_from_meta(m0)):
        raise ValueError(f"the {what} data of {name} were not made from the default data in {data_dir}: {remedy}")
    merged = cl.summarise(a0, cl.published_constants(data_dir))
    agents0 = [str(a) for a in a0["agents"]]
    for k1, agent in enumerate(str(a) for a in a1["agents"]):
        for key in merged:
            if key.startswith(cl.SUMMARY_PREFIX):
                merged[key][agents0.index(agent)] = a1[key][k1]
    return merged


def alternative_dir(data_dir: Path, alt: Alternative) -> Path:
    return Path(data_dir) / "sensitivity" / alt.label


def jobs(
    data_dir: Path, alternatives: Sequence[Alternative] = ALTERNATIVES
) -> list[tuple[Alternative, ExperimentConfig, Path]]:
    """(alternative, config, output folder) of every experiment to run, slowest first."""
    out = []
    for alt in alternatives:
        for name in alt.experiments:
            base = current_config(name, Path(data_dir), "the alternatives")
            out.append((alt, alternative_config(base, alt), alternative_dir(data_dir, alt)))
    # 'converge' sweeps to a tolerance every step (~20 s per experiment, the others ~7 s): start them first
    return sorted(out, key=lambda j: ("converge" not in str(j[1].overrides), j[0].label, j[1].name))


def _run_one(cfg: ExperimentConfig, out: Path, force: bool, summariser: cl.Summariser) -> tuple[str, str, bool, float]:
    """Run one derived experiment, keeping only its per-run metrics (`bbn.analysis.claims.summarise`,
    with the rule constants of the published runs): the claims decided from them are the claims
    decided from the per-step arrays."""
    t0 = time.perf_counter()
    _, computed = run(cfg, out, force=force, progress=False, summarise=summariser)
    return out.name, cfg.name, computed, time.perf_counter() - t0


def run_alternatives(
    data_dir: Path,
    alternatives: Sequence[Alternative] = ALTERNATIVES,
    *,
    n_jobs: int = 2,
    force: bool = False,
    progress: bool | None = False,
) -> pd.DataFrame:
    """Run (or reuse from the cache) every alternative experiment; one row per experiment
    with ``computed`` and ``wall_s`` (the wall time of that job, in its worker).
    `progress`: a bar over the experiments (None: when stderr is a terminal)."""
    todo = [(cfg, out) for _, cfg, out in jobs(data_dir, alternatives)]
    summariser = cl.Summariser(cl.published_constants(data_dir))
    return _run_jobs(todo, summariser, n_jobs=n_jobs, force=force, progress=progress, desc="sensitivity")


def _run_jobs(
    todo: Sequence[tuple[ExperimentConfig, Path]],
    summariser: cl.Summariser,
    *,
    n_jobs: int,
    force: bool,
    progress: bool | None,
    desc: str,
) -> pd.DataFrame:
    """`_run_one` over `todo` (in `n_jobs` processes), with a progress bar; one row per job."""
    if n_jobs == 1:
        results = (_run_one(cfg, out, force, summariser) for cfg, out in todo)
    else:
        results = Parallel(n_jobs=n_jobs, return_as="generator")(
            delayed(_run_one)(cfg, out, force, summariser) for cfg, out in todo
        )
    enabled = sys.stderr.isatty() if progress is None else progress
    rows = list(tqdm(results, total=len(todo), desc=desc, unit="experiment", disable=not enabled))
    return pd.DataFrame(rows, columns=["alternative", "experiment", "computed", "wall_s"])


# --- verdicts -------------------------------------------------------------------------------------
def _affected(alt: Alternative, claim: cl.ClaimSpec, variant: str) -> bool:
    """Whether `alt` changes any number that the row (claim, variant) uses."""
    if alt.label == DEFAULT.label:
        return True
    if claim.setting not in alt.experiments:
        return False
    changed = alt.agents_changed
    return changed is None or any(a in changed for a in (variant, *(p.baseline for p in claim.parts)))


def decide_alternative(
    data_dir: Path, alt: Alternative, *, n_resamples: int = cl.N_RESAMPLES, rule: str = "default"
) -> pd.DataFrame:
    """The claims decided under `alt` (default data for the experiments it does not touch) by `rule`:
    one row per part, with the claim's verdict and whether `alt` changes the row's data."""
    data = {}
    for name in EXPERIMENTS:
        if name not in alt.experiments:
            data[name], _ = load(name, Path(data_dir))
            continue
        data[name] = _spliced(
            name,
            data_dir,
            alternative_dir(data_dir, alt),
            lambda b: alternative_config(b, alt),
            f"`{alt.label}`",
            "rerun run_alternatives (python -m bbn data sensitivity)",
        )
    constants = cl.published_constants(data_dir)
    results = cl.decide_claims(
        data, secondary_metrics=False, readings=False, n_resamples=n_resamples, constants=constants, rule=rule
    )
    df = cl.parts_table(results)
    df.insert(0, "alternative", alt.label)
    df["affected"] = [_affected(alt, r.claim, r.variant) for r in results for _ in r.parts]
    return df


def decide_alternatives(
    data_dir: Path,
    alternatives: Sequence[Alternative] = ALTERNATIVES,
    *,
    n_resamples: int = cl.N_RESAMPLES,
    n_jobs: int = 2,
) -> pd.DataFrame:
    """`decide_alternative` for the default and every alternative, concatenated (long table)."""
    alts = [DEFAULT, *alternatives]
    if n_jobs == 1:
        frames = [decide_alternative(data_dir, a, n_resamples=n_resamples) for a in alts]
    else:
        frames = Parallel(n_jobs=n_jobs)(
            delayed(decide_alternative)(data_dir, a, n_resamples=n_resamples) for a in alts
        )
    return pd.concat(frames, ignore_index=True)


def verdict_table(long: pd.DataFrame) -> pd.DataFrame:
    """Wide table: rows (claim, variant), columns the alternatives in order, cells the claim's verdict."""
    rows = long.drop_duplicates(["alternative", "claim", "variant"])
    order = list(dict.fromkeys(long["alternative"]))
    wide = rows.pivot(index=["claim", "variant"], columns="alternative", values="claim_verdict")
    keys = list(dict.fromkeys(zip(rows["claim"], rows["variant"])))
    return wide.loc[keys, order]


def verdict_cell(long: pd.DataFrame, alt: str, claim: str, variant: str) -> tuple[str, bool]:
    sub = long[(long["alternative"] == alt) & (long["claim"] == claim) & (long["variant"] == variant)]
    codes = "".join(VERDICT_CODES[v] for v in sub["verdict"])
    return f"{sub['claim_verdict'].iloc[0]} ({codes})", bool(sub["affected"].iloc[0])


# --- the C verdict map ----------------------------------------------------------------------------
#: The C values of the map: the sweep grid of `bbn.analysis.sweeps.GRIDS` (factor-2 steps around the paper's 5).
C_VALUES: tuple[float, ...] = tuple(float(c) for c in dict(GRIDS["bbn"])["C"])
#: The claims asked about together: can one C make the reward claims hold with the model claims?
JOINT_CLAIMS = ("C1", "C3", "C5", "C2", "C6")


def c_map_variants(name: str) -> tuple[str, ...]:
    """The BBN variants the claims decide in setting `name` (bbn; and bbn-ns when non-stationary)."""
    return tuple(dict.fromkeys(v for c in cl.CLAIMS if c.setting == name for v in c.variants))


def c_map_config(base: ExperimentConfig, C: float) -> ExperimentConfig:
    """`base` restricted to its BBN variants, each with ``C``: the baselines are not re-run."""
    agents = c_map_variants(base.name)
    if not float(C) >= 0:
        raise ValueError(f"`C` must be >= 0; got {C}")
    missing = [a for a in (*agents, *cl.BASELINES) if a not in base.agents]
    if missing:
        raise ValueError(f"the default data of {base.name} lack agent(s) {', '.join(missing)}")
    overrides = tuple(o for o in base.overrides if o[0] in agents and o[1] != "C")
    return replace(base, agents=agents, overrides=overrides + tuple((a, "C", float(C)) for a in agents))


def c_map_dir(data_dir: Path, C: float) -> Path:
    return Path(data_dir) / "c-map" / f"C-{float(C):g}"


def compute_c_map(
    data_dir: Path,
    quick: bool = False,
    n_jobs: int = 2,
    c_values: Sequence[float] = C_VALUES,
    *,
    force: bool = False,
    progress: bool | None = False,
) -> pd.DataFrame:
    """Run (or reuse from the cache) the BBN variants at every C of `c_values` in the three settings.

    The configs derive from the default data in `data_dir` (their runs, steps, seed and world),
    which must exist (``python -m bbn data experiments``).  Only ``bbn`` (and ``bbn-ns`` in the
    non-stationary settings) run, with ``--set AGENT.C=...``, into ``data_dir/c-map/C-<value>/``:
    an agent's draws depend only on (root seed, agent, run), so the baselines of the default data
    are exactly the baselines of these runs (`decide_c_map` checks this at the default's C).
    One row per job (`run_alternatives`' columns).
    """
    for name in EXPERIMENTS:
        if not data_paths(name, Path(data_dir))[0].is_file():
            raise ValueError(
                f"no default data of {name} in {data_dir}: run `python -m bbn data experiments"
                f"{' --quick' if quick else ''} --out {shlex.quote(str(data_dir))}` first"
            )
    todo = [
        (c_map_config(current_config(name, Path(data_dir), "the C map"), C), c_map_dir(data_dir, C))
        for C in c_values
        for name in EXPERIMENTS
    ]
    summariser = cl.Summariser(cl.published_constants(data_dir))
    return _run_jobs(todo, summariser, n_jobs=n_jobs, force=force, progress=progress, desc="C map")


def c_map_data(data_dir: Path, C: float) -> dict[str, dict[str, np.ndarray]]:
    """``{experiment: per-run metrics}`` at `C` (`bbn.analysis.claims.summarise`): the default data's, with the
    rows of the BBN variants replaced by the C-map runs (ValueError when those were not made from
    these default data)."""
    return {
        name: _spliced(
            name,
            data_dir,
            c_map_dir(data_dir, C),
            lambda b: c_map_config(b, C),
            f"C-map (C = {C:g})",
            "rerun compute_c_map",
        )
        for name in EXPERIMENTS
    }


def _decide_c(data_dir: Path, C: float, n_resamples: int) -> pd.DataFrame:
    data = c_map_data(data_dir, C)
    constants = cl.published_constants(data_dir)
    for name in EXPERIMENTS:  # the reuse of the baselines is sound only if this holds
        a0, m0 = load(name, Path(data_dir))
        s0 = cl.summarise(a0, constants)
        default_c = {a: getattr(c, "C", None) for a, c in config_from_meta(m0).agent_configs()}
        agents0 = [str(a) for a in a0["agents"]]
        for agent in c_map_variants(name):
            if default_c[agent] == float(C):
                k = agents0.index(agent)
                if not all(
                    np.array_equal(s0[key][k], data[name][key][k]) for key in s0 if key.startswith(cl.SUMMARY_PREFIX)
                ):
                    raise ValueError(
                        f"{agent} alone at C = {C:g} differs from {agent} in the default data of "
                        f"{name}: its runs depend on the other agents, so baselines cannot be reused"
                    )
    results = cl.decide_claims(
        data, secondary_metrics=False, readings=False, n_resamples=n_resamples, constants=constants
    )
    df = cl.parts_table(results)
    df.insert(0, "alternative", f"C = {float(C):g}")
    df.insert(1, "C", float(C))
    df["affected"] = True
    return df


def decide_c_map(
    data_dir: Path, *, c_values: Sequence[float] = C_VALUES, n_resamples: int = cl.N_RESAMPLES, n_jobs: int = 2
) -> pd.DataFrame:
    """Every claim of `bbn.analysis.claims.CLAIMS` decided again at each C (long table, one row per part, as
    `decide_alternatives`; column ``C``).  Needs `compute_c_map` first."""
    if n_jobs == 1:
        frames = [_decide_c(data_dir, C, n_resamples) for C in c_values]
    else:
        frames = Parallel(n_jobs=n_jobs)(delayed(_decide_c)(data_dir, C, n_resamples) for C in c_values)
    return pd.concat(frames, ignore_index=True)


def c_map_table(long: pd.DataFrame) -> pd.DataFrame:
    """Wide table: rows (claim, variant), columns the C values, cells the claim's verdict."""
    return verdict_table(long)


def joint_table(long: pd.DataFrame, claims: Sequence[str] = JOINT_CLAIMS) -> pd.DataFrame:
    """Per C: the verdict of each claim of `claims` (bbn, the primary row; and, for the non-stationary
    claims, the better of bbn and bbn-ns) and whether all hold (are supported) together."""
    rows = long.drop_duplicates(["alternative", "claim", "variant"])
    out = []
    for C, sub in rows.groupby("C", sort=True):
        v = {(r.claim, r.variant): r.claim_verdict for r in sub.itertuples()}
        row: dict[str, Any] = {"C": C}
        for c in claims:
            row[c] = v[(c, "bbn")]
        row["all hold (bbn)"] = all(row[c] == "supported" for c in claims)
        either = [any(v.get((c, var)) == "supported" for var in cl.VARIANTS) for c in claims]
        row["all hold (bbn or bbn-ns per claim)"] = all(either)
        out.append(row)
    return pd.DataFrame(out)


def joint_answer(long: pd.DataFrame, claims: Sequence[str] = JOINT_CLAIMS) -> str:
    """One plain sentence: does any C of the map make every claim of `claims` hold together?"""
    jt = joint_table(long, claims)
    names = ", ".join(claims[:-1]) + " and " + claims[-1]
    both = [f"{c:g}" for c in jt.loc[jt["all hold (bbn)"], "C"]]
    either = [f"{c:g}" for c in jt.loc[jt["all hold (bbn or bbn-ns per claim)"], "C"]]
    grid = ", ".join(f"{c:g}" for c in jt["C"])
    if both:
        s = f"Yes: with bbn, {names} are all supported at C = {', '.join(both)}."
    else:
        s = f"No: no C of the grid ({grid}) makes {names} all supported with bbn."
    if either and not both:
        s += f" Allowing bbn-ns for the non-stationary claims, they are at C = {', '.join(either)}."
    elif not either:
        s += " Nor does any C when the non-stationary claims may use bbn-ns instead."
    best = {c: [f"{C:g}" for C, v in zip(jt["C"], jt[c]) if v == "supported"] for c in claims}
    s += " Supported (bbn) at: " + "; ".join(f"{c} C = {', '.join(b)}" if b else f"{c} none" for c, b in best.items())
    return s + "."


# --- C8: the yardstick of its rule ------------------------------------------------------------------
def experiment_means(
    data_dir: Path, agents: Sequence[str], metrics: Sequence[str] = VERDICT_METRICS
) -> dict[str, dict[str, dict[str, float]]]:
    """``{metric: {setting: {agent: mean over runs}}}`` of `agents` in the default experiments of `data_dir`."""
    out: dict[str, dict[str, dict[str, float]]] = {m: {} for m in metrics}
    for name in EXPERIMENTS:
        arrays, _ = load(name, Path(data_dir))
        for m in metrics:
            values = cl.metric_values(arrays, m)
            missing = [a for a in agents if a not in values]
            if missing:
                raise ValueError(f"the default data of {name} lack agent(s) {', '.join(missing)}")
            out[m][name] = {a: float(np.mean(values[a])) for a in agents}
    return out


def _c8_part(df: pd.DataFrame, r: Any, reading: str, variant: str) -> str:
    """The verdict of one (setting, metric) row `r` of `variant` under C8's `reading`."""
    if reading == "absolute":
        return local_verdict(r.local_ratio, r.local_spread, r.sem_median)
    z = df[(df["setting"] == r.setting) & df["agent"].isin(ZETA_BASELINES)]
    return comparative_verdict(r.local_spread, r.sem_median, list(zip(z["local_spread"], z["sem_median"])))


def decide_c8(data_dir: Path, variant: str = "bbn") -> pd.DataFrame:
    """C8 under each yardstick of `C8_YARDSTICKS`, from the sweeps in ``data_dir/sweeps`` and the
    experiments: one row per (yardstick, metric, setting) with ``local_spread``, ``between_agents``,
    ``local_ratio``, ``sem_median`` and ``part_verdict``, and the yardstick's ``verdict`` and
    ``statistic`` (`robustness_verdict`).  Empty until every sweep exists."""
    files = sorted(p for p in (Path(data_dir) / "sweeps").glob("*.npz") if not p.name.endswith(".world.npz"))
    results = [load_sweep_file(f) for f in files]
    if not {(e, a) for e in EXPERIMENTS for a in GRIDS} <= {(r.sweep.experiment, r.sweep.agent) for r in results}:
        return pd.DataFrame()
    rows = []
    for label, (description, reading, extra) in C8_YARDSTICKS.items():
        means = experiment_means(data_dir, extra) if extra else None
        verdict, statistic = robustness_verdict(results, variant, extra_agents=means, reading=reading)
        for m in VERDICT_METRICS:
            df = robustness_table(results, m, None if means is None else means[m])
            for r in df[df["agent"] == variant].set_index("setting").loc[list(EXPERIMENTS)].reset_index().itertuples():
                rows.append(
                    {
                        "yardstick": label,
                        "description": description,
                        "metric": m,
                        "setting": r.setting,
                        "local_spread": r.local_spread,
                        "between_agents": r.between_agents,
                        "local_ratio": r.local_ratio,
                        "sem_median": r.sem_median,
                        "part_verdict": _c8_part(df, r, reading, variant),
                        **{
                            f"ratio_{z}": float(
                                df.loc[(df["agent"] == z) & (df["setting"] == r.setting), "local_ratio"].iloc[0]
                            )
                            for z in ZETA_BASELINES
                        },
                        "verdict": verdict,
                        "statistic": statistic,
                    }
                )
    return pd.DataFrame(rows)
