"""How stable the verdicts are: every claim decided again on other seeds of the runs, and on other worlds.

- **Seeds of the runs** (study ``seeds``): the paper's world fixed (the world of the primary
  data) and ``n_seeds`` disjoint blocks of 20 run indices of root seed 0: block b holds runs
  20b .. 20b + 19, so block 0 is the published 20 runs.  Every claim is decided once per block,
  and once on all the blocks pooled (200 runs, study ``pooled``).
- **Other worlds** (study ``worlds``): ``n_worlds`` worlds drawn by the same generator (those of
  root seeds 1 .. n_worlds), 20 runs on each, decided once per world.
- **Columns**: the default data, and the readings the headline table shows beside them (`COLUMNS`):
  an interpretation alternative (its agents re-run on the 200 runs, the others' runs reused) or
  another decision rule on the same runs.  The seed blocks and the pooled runs decide every column;
  the other worlds decide the default.

A run's numbers depend only on (root seed, agent, run index), so each study is one batch of 200
runs per agent and experiment, and block 0 is checked bit for bit against the published runs
(the default data, or the alternative's data of the sensitivity study).  Every decision uses the
rule constants of the published runs (`bbn.analysis.claims.rule_constants`).  Only the agents the
claims use run; the policy value error, which no claim uses, is measured once at the end; only the
per-run metrics are kept.  `bbn.analysis.stability_tables` counts and aggregates the verdicts.
"""

from __future__ import annotations

import hashlib
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
from joblib import Parallel, delayed

from .. import io
from ..engine.config import EXPERIMENTS, ExperimentConfig
from ..engine.experiments import current_config, experiment_cached, load, run
from ..engine.runner import worlds_for_runs
from ..world.gridworld import GridConfig
from ..world.mdp import save_world, world_arrays
from . import claims as cl
from .alternatives import ALTERNATIVES, Alternative
from .sensitivity import alternative_config, alternative_dir, c_map_variants
from .verdicts import BASELINES, N_RESAMPLES, N_RESAMPLES_QUICK

__all__ = [
    "STUDIES",
    "FRAGILE_SHARE",
    "Column",
    "COLUMNS",
    "StabilityConfig",
    "study_agents",
    "seeds_config",
    "worlds_config",
    "column_config",
    "stability_dir",
    "study_dir",
    "column_dir",
    "verdict_paths",
    "write_worlds",
    "compute_stability",
    "decide_stability",
    "is_current",
]

#: The two questions: seed blocks of the runs on the paper's world, and other worlds.
STUDIES = ("seeds", "worlds")
#: A published verdict is seed-fragile when fewer than this share of the seed blocks give it.
FRAGILE_SHARE = 0.8


@dataclass(frozen=True)
class Column:
    """One column of the headline: the data (`alternative`: a label of `ALTERNATIVES`, None for the
    default data) decided by `rule` (`bbn.analysis.verdicts.RULES`)."""

    label: str
    alternative: str | None = None
    rule: str = "default"
    description: str = ""

    def alt(self) -> Alternative | None:
        if self.alternative is None:
            return None
        for a in ALTERNATIVES:
            if a.label == self.alternative:
                return a
        raise ValueError(f"`alternative`: no interpretation alternative {self.alternative!r}")


COLUMNS: tuple[Column, ...] = (
    Column("default", description="the default readings and conventions"),
    Column("swap-states", "swap-states", description="setting ii as a swap of the red cells' distributions"),
    Column("re23-baselines", "re23-baselines", description="the baselines under the replication's conventions"),
    Column("l1-visited-pairs", "l1-visited-pairs", description="the L1 error over the visited pairs only"),
    Column("paired", rule="paired", description="paired tests (runs matched by index)"),
    Column("mde-margin", rule="mde-margin", description="the MDE as the margin (the rule as first published)"),
)
"""The headline's columns; the default first (it alone is also decided on the other worlds)."""


@dataclass(frozen=True)
class StabilityConfig:
    """The stability study: how many seed blocks and worlds, the columns, and the resamples."""

    n_seeds: int = 10
    """Blocks of runs of the seed study, each as many runs as the primary data (block 0: the published runs)."""
    n_worlds: int = 10
    """Other worlds of the world study."""
    first_world_seed: int = 1
    """The worlds are those of root seeds ``first_world_seed .. first_world_seed + n_worlds - 1``."""
    world_runs_seed: int = 1
    """Root seed of the world study's runs (root seed 0 gives the published runs)."""
    n_resamples: int = N_RESAMPLES
    """Resamples of each permutation test and bootstrap."""
    columns: tuple[str, ...] = tuple(c.label for c in COLUMNS)
    """Labels of `COLUMNS` decided on the seed blocks (the default always)."""

    def __post_init__(self) -> None:
        for name in ("n_seeds", "n_worlds", "first_world_seed", "world_runs_seed", "n_resamples"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"`{name}` must be a positive integer; got {v!r}")
        known = [c.label for c in COLUMNS]
        bad = [c for c in self.columns if c not in known]
        if bad or "default" not in self.columns:
            raise ValueError(f"`columns` must include 'default' and name columns among {', '.join(known)}")
        object.__setattr__(self, "columns", tuple(self.columns))

    @classmethod
    def quick(cls) -> "StabilityConfig":
        """The quick preset (tests and smoke runs): three blocks, three worlds, few resamples."""
        return cls(n_seeds=3, n_worlds=3, n_resamples=N_RESAMPLES_QUICK)

    def world_seeds(self) -> tuple[int, ...]:
        return tuple(range(self.first_world_seed, self.first_world_seed + self.n_worlds))

    def column_list(self) -> list[Column]:
        return [c for c in COLUMNS if c.label in self.columns]


# --- configs and files ----------------------------------------------------------------------------
def study_agents(name: str) -> tuple[str, ...]:
    """The agents the claims of setting `name` use: its BBN variants and the baselines."""
    return (*c_map_variants(name), *BASELINES)


def _study_base(base: ExperimentConfig) -> ExperimentConfig:
    """`base` restricted to `study_agents`, its policy value error measured once, at the end."""
    agents = study_agents(base.name)
    missing = [a for a in agents if a not in base.agents]
    if missing:
        raise ValueError(f"the primary data of {base.name} lack agent(s) {', '.join(missing)}")
    return replace(
        base, agents=agents, overrides=tuple(o for o in base.overrides if o[0] in agents), eval_every=base.n_steps
    )


def seeds_config(base: ExperimentConfig, cfg: StabilityConfig) -> ExperimentConfig:
    """The seed study of the primary config `base`: its world and root seed, ``n_seeds`` x its runs."""
    return replace(_study_base(base), n_runs=cfg.n_seeds * base.n_runs)


def column_config(base: ExperimentConfig, alt: Alternative, cfg: StabilityConfig) -> ExperimentConfig:
    """The seed study of alternative `alt` on the primary config `base`: the claims' agents that `alt`
    changes (`bbn.analysis.sensitivity.alternative_config`), ``n_seeds`` x the runs of `base`."""
    derived = alternative_config(base, alt)
    agents = tuple(a for a in derived.agents if a in study_agents(base.name))
    if not agents:
        raise ValueError(f"`alt` {alt.label!r} changes none of the agents the claims of {base.name} use")
    return replace(
        derived,
        agents=agents,
        overrides=tuple(o for o in derived.overrides if o[0] in agents),
        eval_every=base.n_steps,
        n_runs=cfg.n_seeds * base.n_runs,
    )


def worlds_config(base: ExperimentConfig, files: Sequence[str], cfg: StabilityConfig) -> ExperimentConfig:
    """The world study of `base`: run r on ``files[r mod n_worlds]``, root seed ``world_runs_seed``."""
    if len(files) != cfg.n_worlds:
        raise ValueError(f"`files` must hold one world per world of the study ({cfg.n_worlds}); got {len(files)}")
    return replace(
        _study_base(base),
        n_runs=cfg.n_worlds * base.n_runs,
        seed=cfg.world_runs_seed,
        world_file=None,
        world_per_run=False,
        world_files=tuple(files),
    )


def stability_dir(data_dir: Path) -> Path:
    return Path(data_dir) / "stability"


def study_dir(data_dir: Path, study: str) -> Path:
    """``<data_dir>/stability/<study>``: the per-run metrics of each experiment of `study`."""
    if study not in STUDIES:
        raise ValueError(f"`study` must be one of {', '.join(STUDIES)}; got {study!r}")
    return stability_dir(data_dir) / study


def column_dir(data_dir: Path, label: str) -> Path:
    """``<data_dir>/stability/columns/<label>``: the seed study of a column's alternative."""
    return stability_dir(data_dir) / "columns" / label


def verdict_paths(data_dir: Path) -> tuple[Path, Path]:
    """``<data_dir>/stability/verdicts.npz`` and its sidecar: every decided part of both studies."""
    return stability_dir(data_dir) / "verdicts.npz", stability_dir(data_dir) / "verdicts.json"


def write_worlds(data_dir: Path, base: ExperimentConfig, cfg: StabilityConfig) -> tuple[str, ...]:
    """Write the world of each root seed of `cfg.world_seeds` (with `base`'s red cells) to
    ``stability/worlds/drawn/`` unless a file with the same arrays is there (a rewrite would
    change its bytes, hence the config hash); returns the paths (relative to the project root
    when inside it, as the configs name them)."""
    red = None if base.red is None else tuple(base.red)
    grid = GridConfig(red=red)
    folder = study_dir(data_dir, "worlds") / "drawn"
    folder.mkdir(parents=True, exist_ok=True)
    for s, path in zip(cfg.world_seeds(), _world_files(data_dir, base, cfg)):
        (mdp,), _ = worlds_for_runs([0], s, world=None, world_per_run=False, grid=grid)
        if not (path.is_file() and _npz_hash(path) == io.arrays_hash(world_arrays(mdp))):
            save_world(mdp, path)
    return _world_names(data_dir, base, cfg)


def _world_files(data_dir: Path, base: ExperimentConfig, cfg: StabilityConfig) -> list[Path]:
    red = None if base.red is None else "-".join(map(str, base.red))
    folder = (study_dir(data_dir, "worlds") / "drawn").resolve()
    return [folder / (f"seed-{s}.npz" if red is None else f"seed-{s}-red-{red}.npz") for s in cfg.world_seeds()]


def _world_names(data_dir: Path, base: ExperimentConfig, cfg: StabilityConfig) -> tuple[str, ...]:
    """The paths `write_worlds` returns, without writing (a missing file fails the config hash)."""
    root = io.paths().root
    return tuple(
        p.relative_to(root.resolve()).as_posix() if p.is_relative_to(root.resolve()) else str(p)
        for p in _world_files(data_dir, base, cfg)
    )


def _npz_hash(path: Path) -> str | None:
    try:
        with np.load(path, allow_pickle=False) as f:
            return io.arrays_hash({k: f[k] for k in f.files})
    except Exception:  # unreadable: rewritten
        return None


def _configs(data_dir: Path, cfg: StabilityConfig, write: bool = True) -> list[tuple[str, ExperimentConfig, Path]]:
    """(study or column, config, output folder) of every batch, the slowest (most agents) first."""
    out = []
    for name in EXPERIMENTS:
        base = current_config(name, Path(data_dir), "the stability study")
        out.append(("seeds", seeds_config(base, cfg), study_dir(data_dir, "seeds")))
        files = write_worlds(data_dir, base, cfg) if write else _world_names(data_dir, base, cfg)
        out.append(("worlds", worlds_config(base, files, cfg), study_dir(data_dir, "worlds")))
        for col in cfg.column_list():
            alt = col.alt()
            if alt is not None and name in alt.experiments:
                out.append((col.label, column_config(base, alt, cfg), column_dir(data_dir, col.label)))
    return sorted(out, key=lambda j: -len(j[1].agents))


# --- runs -----------------------------------------------------------------------------------------
def _run_summarised(cfg: ExperimentConfig, out: Path, force: bool, summariser: cl.Summariser) -> tuple[bool, float]:
    """`bbn.engine.experiments.run` keeping only the per-run metrics, without a copy of the worlds
    beside the data (the config names them: root seed 0's world, or the world files, whose bytes
    its hash covers).  Returns (computed, wall time in s)."""
    t0 = time.perf_counter()
    _, computed = run(cfg, out, force=force, progress=False, summarise=summariser, save_worlds=False)
    return computed, (time.perf_counter() - t0 if computed else 0.0)


def compute_stability(
    data_dir: Path, cfg: StabilityConfig = StabilityConfig(), *, n_jobs: int = 1, force: bool = False
) -> pd.DataFrame:
    """Run (or reuse from the cache) every batch and decide the verdicts (`decide_stability`).

    Needs the primary data in `data_dir` (``python -m bbn data experiments``) and, for a column of an
    alternative, its data of the sensitivity study.  Returns one row per part of the work: ``study``
    (seeds, worlds, a column's label, or verdicts), ``experiment``, ``computed`` and ``wall_s``
    (its own wall time, in its worker; 0 when reused).
    """
    todo = _configs(Path(data_dir), cfg)
    summariser = cl.Summariser(cl.published_constants(data_dir))
    jobs = [delayed(_run_summarised)(c, out, force, summariser) for _, c, out in todo]
    done = list(Parallel(n_jobs=n_jobs)(jobs)) if n_jobs != 1 else [j[0](*j[1], **j[2]) for j in jobs]
    rows = [
        {"study": s, "experiment": c.name, "computed": comp, "wall_s": wall}
        for (s, c, _), (comp, wall) in zip(todo, done)
    ]
    computed, wall = decide_stability(data_dir, cfg, n_jobs=n_jobs, force=force)
    rows.append({"study": "verdicts", "experiment": "all", "computed": computed, "wall_s": wall})
    return pd.DataFrame(rows)


# --- verdicts -------------------------------------------------------------------------------------
#: Columns of the stored verdict table (one row per decided part).
_COLUMNS = (
    "column",
    "study",
    "index",
    "claim",
    "role",
    "variant",
    "metric",
    "baseline",
    "verdict",
    "claim_verdict",
    "diff",
    "se",
    "ci_low",
    "ci_high",
    "p_holm",
    "margin",
)
_FLOATS = ("diff", "se", "ci_low", "ci_high", "p_holm", "margin")


def _inputs(data_dir: Path, cfg: StabilityConfig) -> dict[str, str]:
    """The array hash of every input of the decisions (primary data, studies, columns), by file."""
    out = {}
    for name in EXPERIMENTS:
        out[f"primary/{name}"] = load(name, Path(data_dir))[1][io.ARRAYS_HASH_KEY]
        for s in STUDIES:
            out[f"{s}/{name}"] = load(name, study_dir(data_dir, s))[1][io.ARRAYS_HASH_KEY]
        for col in cfg.column_list():
            alt = col.alt()
            if alt is not None and name in alt.experiments:
                out[f"columns/{col.label}/{name}"] = load(name, column_dir(data_dir, col.label))[1][io.ARRAYS_HASH_KEY]
    return out


def _key(cfg: StabilityConfig, inputs: Mapping[str, str]) -> str:
    return hashlib.sha256(io.canonical_json({"config": asdict(cfg), "inputs": dict(inputs)}).encode()).hexdigest()[:16]


def _subset(summary: Mapping[str, np.ndarray], idx: np.ndarray) -> dict[str, np.ndarray]:
    """The runs `idx` of a summary (`bbn.analysis.claims.summarise`)."""
    out = {}
    for k, v in summary.items():
        v = np.asarray(v)
        if k.startswith(cl.SUMMARY_PREFIX):
            out[k] = v[:, idx]
        elif k in ("change_l1_all", "change_l1_changed"):
            out[k] = v[idx]
        else:
            out[k] = v
    out["runs"] = np.asarray(summary["runs"])[idx]
    return out


def _check_block0(reference: Mapping[str, np.ndarray], batch: Mapping[str, np.ndarray], what: str) -> None:
    """Block 0 of a batch must be the published runs of `reference` (a summary), bit for bit."""
    R = len(reference["runs"])
    agents0 = [str(a) for a in reference["agents"]]
    for k, agent in enumerate(str(a) for a in batch["agents"]):
        for key in (key for key in reference if key.startswith(cl.SUMMARY_PREFIX)):
            if key in batch and not np.array_equal(reference[key][agents0.index(agent)], batch[key][k, :R]):
                raise ValueError(
                    f"block 0 of the stability study of {what} differs from its published runs ({agent}, "
                    f"{key[len(cl.SUMMARY_PREFIX) :]}): rerun `python -m bbn data stability --force`"
                )


def _decide(
    data: Mapping[str, Mapping[str, np.ndarray]],
    tag: tuple[str, str, int],
    n_resamples: int,
    constants: cl.RuleConstants,
    rule: str,
    full: bool,
) -> tuple[pd.DataFrame, float]:
    """The decided parts of one block (or world, or the pooled blocks) and the CPU time it took;
    `tag` (column, study, index); `full`: every row, else no secondary-metric rows."""
    cpu = time.process_time()
    results = cl.decide_claims(data, n_resamples=n_resamples, constants=constants, rule=rule, secondary_metrics=full)
    df = cl.parts_table(results)
    for i, (name, value) in enumerate(zip(("column", "study", "index"), tag)):
        df.insert(i, name, value)
    return df[list(_COLUMNS)], time.process_time() - cpu


def _column_data(data_dir: Path, cfg: StabilityConfig, col: Column, seeds: Mapping[str, dict]) -> dict[str, dict]:
    """The 200-run summaries a column decides: the default seed study with, for an alternative, the
    rows of the agents it re-ran replaced by theirs (block 0 checked against the sensitivity data)."""
    alt = col.alt()
    if alt is None:
        return dict(seeds)
    out = {}
    for name, s in seeds.items():
        if name not in alt.experiments:
            out[name] = s
            continue
        batch = load(name, column_dir(data_dir, col.label))[0]
        published = alternative_dir(data_dir, alt)
        if (published / f"{name}.npz").is_file():
            _check_block0(load(name, published)[0], batch, f"{col.label}/{name}")
        out[name] = cl.splice(s, batch)
    return out


def _tasks(data_dir: Path, cfg: StabilityConfig, constants: cl.RuleConstants) -> list:
    seeds = {n: load(n, study_dir(data_dir, "seeds"))[0] for n in EXPERIMENTS}
    worlds = {n: load(n, study_dir(data_dir, "worlds"))[0] for n in EXPERIMENTS}
    for name in EXPERIMENTS:
        _check_block0(cl.summarise(load(name, data_dir)[0], constants), seeds[name], name)
    tasks = []
    for col in cfg.column_list():
        full = col.label == "default"
        summaries = _column_data(data_dir, cfg, col, seeds)
        for i in range(cfg.n_seeds):
            block = {n: _subset(s, _block(s, i, cfg.n_seeds)) for n, s in summaries.items()}
            tasks.append(delayed(_decide)(block, (col.label, "seeds", i), cfg.n_resamples, constants, col.rule, full))
        tasks.append(delayed(_decide)(summaries, (col.label, "pooled", 0), cfg.n_resamples, constants, col.rule, False))
        if full:
            for i, seed in enumerate(cfg.world_seeds()):
                world = {n: _subset(s, np.arange(i, len(s["runs"]), cfg.n_worlds)) for n, s in worlds.items()}
                tasks.append(
                    delayed(_decide)(world, (col.label, "worlds", seed), cfg.n_resamples, constants, "default", True)
                )
    return tasks


def _block(summary: Mapping[str, np.ndarray], i: int, n: int) -> np.ndarray:
    size = len(summary["runs"]) // n
    return np.arange(i * size, (i + 1) * size)


def decide_stability(
    data_dir: Path, cfg: StabilityConfig = StabilityConfig(), *, n_jobs: int = 1, force: bool = False
) -> tuple[bool, float]:
    """Decide every claim of every column on each seed block and on the pooled blocks, and the default
    on each world, into ``stability/verdicts.npz`` (cached: reused while the config and every input
    file are the same).  Returns (computed, wall time in s)."""
    data_dir = Path(data_dir)
    t0 = time.perf_counter()
    inputs = _inputs(data_dir, cfg)
    npz, side = verdict_paths(data_dir)
    if not force and io.verified(npz, side, {"config_hash": _key(cfg, inputs), "source_hash": verdicts_source_hash()}):
        return False, 0.0
    constants = cl.published_constants(data_dir)
    tasks = _tasks(data_dir, cfg, constants)
    done = list(Parallel(n_jobs=n_jobs)(tasks)) if n_jobs != 1 else [t[0](*t[1], **t[2]) for t in tasks]
    long = pd.concat([df for df, _ in done], ignore_index=True)
    arrays = {
        c: (
            long[c].to_numpy(dtype=float)
            if c in _FLOATS
            else long[c].to_numpy(dtype=np.int64)
            if c == "index"
            else long[c].to_numpy(dtype=str)
        )
        for c in _COLUMNS
    }
    wall = time.perf_counter() - t0
    meta = {
        "config": asdict(cfg),
        "config_hash": _key(cfg, inputs),
        "source_hash": verdicts_source_hash(),
        "inputs": inputs,
        "constants": constants.to_dict(),
        "array_layout": "one row per decided part: " + ", ".join(_COLUMNS),
        **io.provenance(),
        "wall_time_s": round(wall, 3),
        "cpu_time_s": round(sum(c for _, c in done), 3),
    }
    io.write_result(npz, side, arrays, meta)
    return True, wall


def verdicts_source_hash() -> str:
    """The engine hash of the verdicts file: the code this module can run (`bbn.io.source_hash`); the
    batches it decides are covered by their own hashes and, through `inputs`, by the config hash."""
    return io.source_hash([__name__])


def is_current(data_dir: Path, cfg: StabilityConfig) -> bool:
    """Whether every batch and the verdicts in `data_dir` are up to date for `cfg` and the primary data."""
    try:
        todo = _configs(Path(data_dir), cfg, write=False)
        summariser = cl.Summariser(cl.published_constants(data_dir))
        if not all(experiment_cached(c, out, summariser, warn=False) for _, c, out in todo):
            return False
        expect = {"config_hash": _key(cfg, _inputs(Path(data_dir), cfg)), "source_hash": verdicts_source_hash()}
    except ValueError:  # missing or stale primary data or study files
        return False
    return io.verified(*verdict_paths(data_dir), expect, warn_damaged=False) is not None
