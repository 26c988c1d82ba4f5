"""How the verdicts of `bbn.claims` depend on the main interpretation choices: computed, not argued.

An alternative is plain data (`Alternative`): a change of the experiment config
(`ExperimentConfig` fields) and/or agent overrides, and the experiments it affects.  Each
affected experiment is re-run with the change through `bbn.experiments.run` (cached in
``data_dir/sensitivity/<label>/``).  The configs are derived from the sidecars of the
default data in `data_dir`, so the alternative data have the default's runs, steps and
seed (quick default data give quick alternatives).  Only the agents the claims use are
run; a run depends only on (root seed, agent, run index), so these agents' numbers are
exactly what a full run would give.  The claims are then decided again by
`bbn.claims.decide_claims` (primary metrics, both BBN variants) and collected in a table
claim x alternative -> verdict.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from . import claims as cl
from . import io
from .experiments import EXPERIMENTS, ExperimentConfig, load, run
from .gridworld import MOVES, intended_cell

__all__ = [
    "Alternative", "DEFAULT", "ALTERNATIVES", "AGENTS", "GRID_SHAPE", "VERDICT_CODES",
    "config_from_meta", "alternative_config", "alternative_dir", "jobs", "run_alternatives",
    "decide_alternative", "decide_alternatives", "verdict_table", "sensitivity_markdown",
    "write_sensitivity_markdown", "verdict_grid_figure", "check_interior",
]

#: The agents the claims use (the paper's baselines and both BBN variants).
AGENTS = ("bbn", "bbn-ns", "zeta-rmax", "zeta-eb", "epsilon-greedy")
#: The grid the red cells live on (`bbn.gridworld.GridConfig` default).
GRID_SHAPE = (5, 5)
VERDICT_CODES = {"supported": "S", "not supported": "N", "contradicted": "C", "inconclusive": "I"}
_NON_STATIONARY = ("single-change", "periodic-change")


def check_interior(cells: Sequence[int], shape: tuple[int, int] = GRID_SHAPE) -> tuple[int, ...]:
    """`cells` if every one is an interior cell (all five moves lead to distinct cells), else ValueError.

    >>> check_interior((6, 7, 8, 12))
    (6, 7, 8, 12)
    """
    cells = tuple(int(c) for c in cells)
    for c in cells:
        if len({intended_cell(c, a, shape) for a in range(len(MOVES))}) != len(MOVES):
            raise ValueError(f"`red` cell {c} is not an interior cell of the {shape[0]}x{shape[1]} grid")
    if len(set(cells)) < 2:
        raise ValueError("`red` must hold at least two distinct cells")
    return cells


@dataclass(frozen=True)
class Alternative:
    """One interpretation alternative: what changes, and which experiments it touches."""

    label: str
    """Short name; also the folder ``data_dir/sensitivity/<label>``."""
    axis: str
    """The interpretation question (see paper/interpretation.md)."""
    description: str
    experiments: tuple[str, ...]
    """Experiments whose data change (the others are the default data)."""
    config: tuple[tuple[str, Any], ...] = ()
    """`ExperimentConfig` field replacements."""
    overrides: tuple[tuple[str, str, Any], ...] = ()
    """(agent, parameter, value) agent overrides."""

    def __post_init__(self) -> None:
        names = {f.name for f in fields(ExperimentConfig)}
        for key, value in self.config:
            if key not in names or key in ("name", "agents", "overrides"):
                raise ValueError(f"`config`: {key!r} is not a replaceable ExperimentConfig field")
            if key == "red":
                check_interior(value)
        for agent, _, _ in self.overrides:
            if agent not in AGENTS:
                raise ValueError(f"`overrides`: agent {agent!r} is not among {', '.join(AGENTS)}")
        bad = [e for e in self.experiments if e not in EXPERIMENTS]
        if bad:
            raise ValueError(f"`experiments`: unknown experiment {bad[0]!r}")

    @property
    def agents_changed(self) -> tuple[str, ...] | None:
        """Agents whose numbers change (None: every agent, i.e. the world or the schedule changes)."""
        if self.config:
            return None
        return tuple(dict.fromkeys(a for a, _, _ in self.overrides))


DEFAULT = Alternative(
    "default", "-",
    "one world shared by the 20 runs; bbn backup 'sync'; eq. 6 'as-written'; zeta-R-Max m = 0.9; "
    "red cells = the gray cells 6, 7, 8, 12; single change 'derange-actions'",
    (),
)

ALTERNATIVES: tuple[Alternative, ...] = (
    Alternative("world-per-run", "W5 one world or one per run",
                "each run on its own generated world (`world_per_run=True`)", EXPERIMENTS,
                config=(("world_per_run", True),)),
    Alternative("bbn-converge", "B3 BBN backup",
                "bbn: Bellman backup iterated to convergence each step (`backup='converge'`)", EXPERIMENTS,
                overrides=(("bbn", "backup", "converge"),)),
    Alternative("bbn-visited", "B3 BBN backup",
                "bbn: only the visited pair is backed up (`backup='visited'`)", EXPERIMENTS,
                overrides=(("bbn", "backup", "visited"),)),
    Alternative("eq6-discounted-ucb", "S1 reading of eq. 6",
                "bbn-ns: discounted UCB of Garivier & Moulines lifted to the network (`reading='discounted-ucb'`)",
                _NON_STATIONARY, overrides=(("bbn-ns", "reading", "discounted-ucb"),)),
    Alternative("eq6-recursive", "S1 reading of eq. 6",
                "bbn-ns: Q_{t-dt} is Q_ns itself, no Bellman term (`reading='recursive'`)",
                _NON_STATIONARY, overrides=(("bbn-ns", "reading", "recursive"),)),
    Alternative("zeta-rmax-m2", "Z4 m of zeta-R-Max",
                "zeta-R-Max with m = 2 (Re23's fitted value) instead of 0.9", EXPERIMENTS,
                overrides=(("zeta-rmax", "m", 2.0),)),
    Alternative("red-7-11-13-17", "N1 the red cells",
                "red cells 7, 11, 13, 17: the two noisy interior cells (11, 13) and the interior cells above and "
                "below the centre (7, 17); all interior, so swaps in the frame of relative moves are defined",
                _NON_STATIONARY, config=(("red", (7, 11, 13, 17)),)),
    Alternative("swap-states", "N2 the single change",
                "at t = 900 the red cells' distributions are permuted among the cells (`change_mode='swap-states'`)",
                ("single-change",), config=(("change_mode", "swap-states"),)),
)


# --- configs and runs -----------------------------------------------------------------------------
def config_from_meta(meta: Mapping[str, Any]) -> ExperimentConfig:
    """The `ExperimentConfig` recorded in a sidecar (checked against its config hash)."""
    d = dict(meta.get("config") or {})
    if not d:
        raise ValueError("`meta` has no 'config': the default data have no sidecar")
    d.pop("agent_configs", None)
    d["agents"] = tuple(d["agents"])
    d["red"] = None if d.get("red") is None else tuple(d["red"])
    d["overrides"] = tuple(tuple(o) for o in d.get("overrides", ()))
    cfg = ExperimentConfig(**d)
    if meta.get("config_hash") not in (None, cfg.hash()):
        raise ValueError(f"sidecar of {cfg.name}: its config does not reproduce its config hash")
    return cfg


def alternative_config(base: ExperimentConfig, alt: Alternative) -> ExperimentConfig:
    """`base` with the alternative applied, restricted to the claims' `AGENTS`."""
    agents = tuple(a for a in base.agents if a in AGENTS)
    missing = [a for a in AGENTS if a not in agents]
    if missing:
        raise ValueError(f"the default data of {base.name} lack agent(s) {', '.join(missing)}")
    overrides = tuple(o for o in base.overrides if o[0] in agents) + alt.overrides
    return replace(base, agents=agents, overrides=overrides, **dict(alt.config))


def alternative_dir(data_dir: Path, alt: Alternative) -> Path:
    return Path(data_dir) / "sensitivity" / alt.label


def jobs(data_dir: Path, alternatives: Sequence[Alternative] = ALTERNATIVES) -> list[tuple[Alternative, ExperimentConfig, Path]]:
    """(alternative, config, output folder) of every experiment to run, slowest first."""
    out = []
    for alt in alternatives:
        for name in alt.experiments:
            _, meta = load(name, Path(data_dir))
            if meta.get("source_hash") != io.source_hash():
                raise ValueError(f"the default data of {name} in {data_dir} were made by another version of the "
                                 "engine: rerun the experiments (bbn.experiments.run) before the alternatives")
            out.append((alt, alternative_config(config_from_meta(meta), alt), alternative_dir(data_dir, alt)))
    # 'converge' sweeps to a tolerance every step (~20 s per experiment, the others ~7 s): start them first
    return sorted(out, key=lambda j: ("converge" not in str(j[1].overrides), j[0].label, j[1].name))


def _run_one(cfg: ExperimentConfig, out: Path, force: bool = False) -> tuple[str, str, bool, float]:
    t0 = time.perf_counter()
    _, computed = run(cfg, out, force=force, progress=False)
    return out.name, cfg.name, computed, time.perf_counter() - t0


def run_alternatives(
    data_dir: Path, alternatives: Sequence[Alternative] = ALTERNATIVES, *, n_jobs: int = 2, force: bool = False,
    progress: bool | None = False,
) -> pd.DataFrame:
    """Run (or reuse from the cache) every alternative experiment; one row per experiment
    with ``computed`` and ``wall_s`` (the wall time of that job, in its worker).
    `progress`: a bar over the experiments (None: when stderr is a terminal)."""
    from joblib import Parallel, delayed
    from tqdm.auto import tqdm

    todo = jobs(data_dir, alternatives)
    if n_jobs == 1:
        results = (_run_one(cfg, out, force) for _, cfg, out in todo)
    else:
        results = Parallel(n_jobs=n_jobs, return_as="generator")(delayed(_run_one)(cfg, out, force)
                                                                 for _, cfg, out in todo)
    enabled = sys.stderr.isatty() if progress is None else progress
    rows = list(tqdm(results, total=len(todo), desc="sensitivity", unit="experiment", disable=not enabled))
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
    data_dir: Path, alt: Alternative, *, n_resamples: int = cl.N_RESAMPLES
) -> pd.DataFrame:
    """The claims decided under `alt` (default data for the experiments it does not touch):
    one row per part, with the claim's verdict and whether `alt` changes the row's data."""
    data = {}
    for name in EXPERIMENTS:
        src = alternative_dir(data_dir, alt) if name in alt.experiments else Path(data_dir)
        data[name], _ = load(name, src)
    results = cl.decide_claims(data, secondary_metrics=False, n_resamples=n_resamples)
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
        from joblib import Parallel, delayed

        frames = Parallel(n_jobs=n_jobs)(delayed(decide_alternative)(data_dir, a, n_resamples=n_resamples)
                                         for a in alts)
    return pd.concat(frames, ignore_index=True)


def verdict_table(long: pd.DataFrame) -> pd.DataFrame:
    """Wide table: rows (claim, variant), columns the alternatives in order, cells the claim's verdict."""
    rows = long.drop_duplicates(["alternative", "claim", "variant"])
    order = list(dict.fromkeys(long["alternative"]))
    wide = rows.pivot(index=["claim", "variant"], columns="alternative", values="claim_verdict")
    keys = list(dict.fromkeys(zip(rows["claim"], rows["variant"])))
    return wide.loc[keys, order]


def _cell(long: pd.DataFrame, alt: str, claim: str, variant: str) -> tuple[str, bool]:
    sub = long[(long["alternative"] == alt) & (long["claim"] == claim) & (long["variant"] == variant)]
    codes = "".join(VERDICT_CODES[v] for v in sub["verdict"])
    return f"{sub['claim_verdict'].iloc[0]} ({codes})", bool(sub["affected"].iloc[0])


def sensitivity_markdown(long: pd.DataFrame, alternatives: Sequence[Alternative] = ALTERNATIVES,
                         robustness: tuple[str, str] | None = None) -> str:
    """The text of ``paper/sensitivity.md`` (deterministic; no timings, dates or paths)."""
    alts = [DEFAULT, *alternatives]
    labels = [a.label for a in alts]
    L = ["# Sensitivity of the verdicts to the interpretation choices", "",
         "Generated by `bbn.sensitivity.write_sensitivity_markdown`. Do not edit by hand. Each alternative re-runs "
         "the experiments it affects, with the default's runs, steps and seed and the agents the claims use. "
         "The claims are then decided again by the rule of `paper/claims.md` (primary metrics; `bbn` is the "
         "primary row, `bbn-ns` the secondary row of the non-stationary claims).", ""]
    L += ["## Alternatives", ""]
    L += cl._md_table(["label", "question", "what changes", "experiments re-run"],
                      [[f"`{a.label}`", a.axis, a.description, ", ".join(a.experiments) or "none"] for a in alts])
    L += ["", "## Verdicts", "",
          "A cell gives the claim's verdict and, in parentheses, the verdict of each part, in the order of "
          "`paper/claims.md`: S supported, N not supported, C contradicted, I inconclusive. "
          "A dash means the alternative does not change any number that the row uses, so the verdict is the "
          "default one.", ""]
    keys = list(dict.fromkeys(zip(long["claim"], long["variant"])))
    rows = []
    for claim, variant in keys:
        row = [claim, variant]
        for lab in labels:
            text, affected = _cell(long, lab, claim, variant)
            row.append(text if affected else "-")
        rows.append(row)
    if robustness is not None:
        rows.append([cl.ROBUSTNESS_CLAIM.id, "-", robustness[0]] + ["-"] * len(alternatives))
    L += cl._md_table(["claim", "BBN", *labels], rows)
    L += ["", "## Changed verdicts", ""]
    changes = []
    for claim, variant in keys:
        default, _ = _cell(long, DEFAULT.label, claim, variant)
        for lab in labels[1:]:
            text, affected = _cell(long, lab, claim, variant)
            if affected and text.split(" (")[0] != default.split(" (")[0]:
                changes.append(f"- {claim} ({variant}), `{lab}`: {default.split(' (')[0]} -> {text.split(' (')[0]}")
    L += changes or ["None: every verdict is the same under every alternative."]
    L += ["", "## Key statistics per part", "",
          "d = mean(BBN) - mean(baseline) and the Holm-adjusted deciding p-value, then the part verdict. "
          "Variance parts use the absolute deviations from the median and the Brown-Forsythe p.", ""]
    for claim, variant in keys:
        sub = long[(long["claim"] == claim) & (long["variant"] == variant)]
        first = sub[sub["alternative"] == DEFAULT.label]
        rows = []
        for _, part in first.iterrows():
            m = cl.METRICS[part["metric"]]
            row = [f"`{part['metric']}`", part["baseline"], part["expects"]]
            for lab in labels:
                q = sub[(sub["alternative"] == lab) & (sub["metric"] == part["metric"])
                        & (sub["baseline"] == part["baseline"])].iloc[0]
                row.append(f"{cl._f(q['diff'], m.fmt)} (p {cl._fp(q['p_holm'])}) {VERDICT_CODES[q['verdict']]}"
                           if q["affected"] else "-")
            rows.append(row)
        L += [f"### {claim} ({variant})", ""]
        L += cl._md_table(["metric", "baseline", "BBN expected", *labels], rows)
        L += [""]
    return "\n".join(L)


def write_sensitivity_markdown(long: pd.DataFrame, path: Path, alternatives: Sequence[Alternative] = ALTERNATIVES,
                               robustness: tuple[str, str] | None = None) -> str:
    text = sensitivity_markdown(long, alternatives, robustness)
    io.atomic_write_text(Path(path), text)
    return text


def verdict_grid_figure(long: pd.DataFrame):
    """Heatmap-like grid of the verdicts (a `Figure`): rows (claim, BBN), columns the alternatives;
    colour = the claim's verdict, text = its parts' codes; pale = the alternative does not touch the row."""
    from matplotlib.colors import to_rgba
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    from .plots import style

    keys = list(dict.fromkeys(zip(long["claim"], long["variant"])))
    labels = list(dict.fromkeys(long["alternative"]))
    with style():
        fig = Figure(figsize=(0.95 * len(labels) + 3.2, 0.36 * len(keys) + 1.9))
        ax = fig.add_subplot()
        img = np.ones((len(keys), len(labels), 4))
        for i, (claim, variant) in enumerate(keys):
            for j, lab in enumerate(labels):
                text, affected = _cell(long, lab, claim, variant)
                verdict, codes = text.split(" (")
                img[i, j] = to_rgba(cl.VERDICT_COLORS[verdict], 1.0 if affected else 0.25)
                ax.text(j, i, codes.rstrip(")"), ha="center", va="center", fontsize=6.5,
                        color="black" if affected else "0.55")
        ax.imshow(img, aspect="auto", interpolation="nearest")
        ax.set_xticks(range(len(labels)))
        ax.set_xticklabels(labels, rotation=35, ha="right", fontsize=8)
        ax.set_yticks(range(len(keys)))
        ax.set_yticklabels([f"{c} {v}" for c, v in keys], fontsize=8)
        ax.set_xticks(np.arange(-0.5, len(labels)), minor=True)
        ax.set_yticks(np.arange(-0.5, len(keys)), minor=True)
        ax.grid(False)
        ax.grid(which="minor", color="white", lw=1.5)
        ax.tick_params(which="both", length=0)
        for side in ("top", "right", "bottom", "left"):
            ax.spines[side].set_visible(False)
        handles = [Patch(color=cl.VERDICT_COLORS[v], label=v) for v in cl.VERDICTS]
        ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0),
                  title="claim verdict\n(pale: not affected)", title_fontsize=7)
        ax.set_title("Verdicts under each interpretation (cell text: part verdicts S/N/C/I)", fontsize=9)
        fig.tight_layout()
    return fig
