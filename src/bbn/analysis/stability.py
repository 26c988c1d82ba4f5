"""How stable the verdicts are: every claim decided again on other seeds of the runs, and on other worlds.

Two questions, kept apart in data, tables and text:

- **Seeds of the runs** (study ``seeds``): the paper's world fixed (the world of the primary
  data, ``data/<experiment>.world.npz``) and ``n_seeds`` disjoint blocks of 20 run indices of
  root seed 0: block b holds runs 20b .. 20b + 19, so block 0 is the published 20 runs.  Every
  claim is decided once per block: primary and secondary rows, every part, all that
  `bbn.analysis.claims.decide_claims` decides for ``paper/claims.md``.  The primary rows are also
  decided once on all the blocks pooled (200 runs), a high-power check.
- **Other worlds** (study ``worlds``): ``n_worlds`` worlds drawn by the same generator, those of
  root seeds 1 .. n_worlds (the world of ``python -m bbn run --seed s``; root seed 0 draws the
  paper's), with 20 runs on each; the claims are decided once per world.

A verdict's *agreement* is k of N: the number of blocks (or worlds) out of N that give the
published verdict, with the distribution of all N verdicts.  A published verdict is
**seed-fragile** when fewer than `FRAGILE_SHARE` of the seed blocks (8 of 10) give it; block 0
is one of them, so k >= 1.  This module runs and decides; `bbn.analysis.stability_tables` counts
(k of N, the distribution, seed-fragile) and reads the stored verdicts for the report.

Design and cost.  A run's numbers depend only on (root seed, agent, run index), so the seed
study is one batch of 200 runs per agent and experiment (`seeds_config`), and its block 0 is
bit for bit the published runs: this is checked each time the verdicts are decided
(`decide_stability`) and makes the published verdicts the block-0 verdicts.  Root seeds 1..10
with the world file fixed would give equally independent runs but cost ten batches of 20 runs
per agent and experiment, and a batch of 200 runs took only 5.5 to 9.6 times as long as a
batch of 20 (measured per agent on 600 steps).  Recomputing block 0 costs a tenth of the seed
study and buys that check.  The world study is one batch as well: the worlds are written once
as files (``stability/worlds/drawn/``) and run r of the batch runs on world ``r mod n_worlds``
(the engine's `world_files`), so each world gets 20 run indices; these runs use root seed 1,
so their random numbers are independent of the published runs and of the seed study.  Only
the agents the claims use run (bbn-ns only in the non-stationary settings).  The policy value
error, which no claim uses, is measured once at the end instead of every 10 steps (this saved
14 % (zeta-R-Max) to 47 % (BBN) of an agent's time at 200 runs), and it is the only measure
the block-0 check leaves out.  Only the per-run metrics are kept
(`bbn.analysis.claims.summarise`), and the worlds are not copied beside each file: the
configs name them (root seed 0's world, or the world files, whose bytes their hash covers).
The six batches, then the decisions (one per block, one per world, the pooled one), run on
``n_jobs`` processes.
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
from .sensitivity import c_map_variants
from .verdicts import BASELINES, N_RESAMPLES, N_RESAMPLES_QUICK

__all__ = [
    "STUDIES",
    "FRAGILE_SHARE",
    "StabilityConfig",
    "study_agents",
    "seeds_config",
    "worlds_config",
    "stability_dir",
    "study_dir",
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
class StabilityConfig:
    """The stability study: how many seed blocks and worlds, and the resamples of each decision."""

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

    def __post_init__(self) -> None:
        for name in ("n_seeds", "n_worlds", "first_world_seed", "world_runs_seed", "n_resamples"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"`{name}` must be a positive integer; got {v!r}")

    @classmethod
    def quick(cls) -> "StabilityConfig":
        """The quick preset (tests and smoke runs): three blocks, three worlds, few resamples."""
        return cls(n_seeds=3, n_worlds=3, n_resamples=N_RESAMPLES_QUICK)

    def world_seeds(self) -> tuple[int, ...]:
        return tuple(range(self.first_world_seed, self.first_world_seed + self.n_worlds))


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
    out = []
    for s in cfg.world_seeds():
        (mdp,), _ = worlds_for_runs([0], s, world=None, world_per_run=False, grid=grid)
        path = folder / (f"seed-{s}.npz" if red is None else f"seed-{s}-red-{'-'.join(map(str, red))}.npz")
        if not (path.is_file() and _npz_hash(path) == io.arrays_hash(world_arrays(mdp))):
            save_world(mdp, path)
        p = path.resolve()
        root = io.paths().root
        out.append(p.relative_to(root).as_posix() if p.is_relative_to(root.resolve()) else str(p))
    return tuple(out)


def _npz_hash(path: Path) -> str | None:
    try:
        with np.load(path, allow_pickle=False) as f:
            return io.arrays_hash({k: f[k] for k in f.files})
    except Exception:  # unreadable: rewritten
        return None


def _configs(data_dir: Path, cfg: StabilityConfig, write: bool = True) -> list[tuple[str, ExperimentConfig, Path]]:
    """(study, config, output folder) of every batch, the slowest (most agents) first."""
    out = []
    for name in EXPERIMENTS:
        base = current_config(name, Path(data_dir), "the stability study")
        out.append(("seeds", seeds_config(base, cfg), study_dir(data_dir, "seeds")))
        files = write_worlds(data_dir, base, cfg) if write else _world_names(data_dir, base, cfg)
        out.append(("worlds", worlds_config(base, files, cfg), study_dir(data_dir, "worlds")))
    return sorted(out, key=lambda j: -len(j[1].agents))


def _world_names(data_dir: Path, base: ExperimentConfig, cfg: StabilityConfig) -> tuple[str, ...]:
    """The paths `write_worlds` would return, without writing (a missing file fails the config hash)."""
    red = None if base.red is None else "-".join(map(str, base.red))
    folder = (study_dir(data_dir, "worlds") / "drawn").resolve()
    paths = [folder / (f"seed-{s}.npz" if red is None else f"seed-{s}-red-{red}.npz") for s in cfg.world_seeds()]
    root = io.paths().root
    return tuple(p.relative_to(root).as_posix() if p.is_relative_to(root.resolve()) else str(p) for p in paths)


# --- runs -----------------------------------------------------------------------------------------
def _run_summarised(cfg: ExperimentConfig, out: Path, force: bool) -> tuple[bool, float]:
    """`bbn.engine.experiments.run` with ``summarise=bbn.analysis.claims.summarise``, without a copy of
    the worlds beside the data (the config names them: root seed 0's world, or the world files, whose
    bytes its hash covers).  Returns (computed, wall time in s)."""
    t0 = time.perf_counter()
    _, computed = run(cfg, out, force=force, progress=False, summarise=cl.summarise, save_worlds=False)
    return computed, (time.perf_counter() - t0 if computed else 0.0)


def compute_stability(
    data_dir: Path, cfg: StabilityConfig = StabilityConfig(), *, n_jobs: int = 1, force: bool = False
) -> pd.DataFrame:
    """Run (or reuse from the cache) both studies and decide their verdicts (`decide_stability`).

    Needs the primary data in `data_dir` (``python -m bbn data experiments``).  Returns one row per
    part of the work: ``study`` (seeds, worlds or verdicts), ``experiment``, ``computed`` and
    ``wall_s`` (its own wall time, in its worker; 0 when reused).
    """
    todo = _configs(Path(data_dir), cfg)
    jobs = [delayed(_run_summarised)(c, out, force) for _, c, out in todo]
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
    "p_holm",
)


def _inputs(data_dir: Path, cfg: StabilityConfig) -> dict[str, str]:
    """The array hash of every input of the decisions (primary data and both studies), by file."""
    out = {}
    for name in EXPERIMENTS:
        out[f"primary/{name}"] = load(name, Path(data_dir))[1][io.ARRAYS_HASH_KEY]
        for s in STUDIES:
            out[f"{s}/{name}"] = load(name, study_dir(data_dir, s))[1][io.ARRAYS_HASH_KEY]
    return out


def _key(cfg: StabilityConfig, inputs: Mapping[str, str]) -> str:
    return hashlib.sha256(io.canonical_json({"config": asdict(cfg), "inputs": dict(inputs)}).encode()).hexdigest()[:16]


def _subset(summary: Mapping[str, np.ndarray], idx: np.ndarray) -> dict[str, np.ndarray]:
    """The runs `idx` of a summary (`bbn.analysis.claims.summarise`)."""
    out = {k: (np.asarray(v)[:, idx] if k.startswith(cl.SUMMARY_PREFIX) else np.asarray(v)) for k, v in summary.items()}
    out["runs"] = np.asarray(summary["runs"])[idx]
    return out


def _check_block0(primary: Mapping[str, np.ndarray], seeds: Mapping[str, np.ndarray], name: str) -> None:
    """Block 0 of the seed study must be the published runs, bit for bit (ValueError otherwise)."""
    s0, R = cl.summarise(primary), len(primary["runs"])
    agents0 = [str(a) for a in primary["agents"]]
    for k, agent in enumerate(str(a) for a in seeds["agents"]):
        for key in (key for key in s0 if key.startswith(cl.SUMMARY_PREFIX)):
            if not np.array_equal(s0[key][agents0.index(agent)], seeds[key][k, :R]):
                raise ValueError(
                    f"block 0 of the stability study of {name} differs from the primary data ({agent}, "
                    f"{key[len(cl.SUMMARY_PREFIX) :]}): rerun `python -m bbn data stability --force`"
                )


def _decide(
    data: Mapping[str, Mapping[str, np.ndarray]], study: str, index: int, n_resamples: int, primary_only: bool = False
) -> tuple[pd.DataFrame, float]:
    """The decided parts of one block (or world, or the pooled blocks) and the CPU time it took."""
    cpu = time.process_time()
    results = cl.decide_claims(
        data, n_resamples=n_resamples, secondary_variants=not primary_only, secondary_metrics=not primary_only
    )
    df = cl.parts_table(results)
    df.insert(0, "study", study)
    df.insert(1, "index", index)
    return df[list(_COLUMNS)], time.process_time() - cpu


def decide_stability(
    data_dir: Path, cfg: StabilityConfig = StabilityConfig(), *, n_jobs: int = 1, force: bool = False
) -> tuple[bool, float]:
    """Decide every claim on each seed block, each world, and the primary rows on all seed blocks pooled
    (study ``pooled``, index 0), into ``stability/verdicts.npz`` (cached: reused while the config and
    every input file are the same).  Returns (computed, wall time in s)."""
    data_dir = Path(data_dir)
    t0 = time.perf_counter()
    inputs = _inputs(data_dir, cfg)
    npz, side = verdict_paths(data_dir)
    if not force and io.verified(npz, side, {"config_hash": _key(cfg, inputs), "source_hash": verdicts_source_hash()}):
        return False, 0.0
    seeds = {n: load(n, study_dir(data_dir, "seeds"))[0] for n in EXPERIMENTS}
    worlds = {n: load(n, study_dir(data_dir, "worlds"))[0] for n in EXPERIMENTS}
    for name in EXPERIMENTS:
        _check_block0(load(name, data_dir)[0], seeds[name], name)
    tasks = []
    for study, summaries, n, blocks in (("seeds", seeds, cfg.n_seeds, True), ("worlds", worlds, cfg.n_worlds, False)):
        for i in range(n):
            data = {}
            for name, s in summaries.items():
                total = len(s["runs"])
                data[name] = _subset(
                    s, np.arange(i * (total // n), (i + 1) * (total // n)) if blocks else np.arange(i, total, n)
                )
            index = i if blocks else cfg.world_seeds()[i]
            tasks.append(delayed(_decide)(data, study, index, cfg.n_resamples))
    tasks.append(delayed(_decide)(seeds, "pooled", 0, cfg.n_resamples, True))
    done = list(Parallel(n_jobs=n_jobs)(tasks)) if n_jobs != 1 else [t[0](*t[1], **t[2]) for t in tasks]
    long = pd.concat([df for df, _ in done], ignore_index=True)
    arrays = {
        c: (
            long[c].to_numpy(dtype=float)
            if c in ("diff", "p_holm")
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
    """Whether both studies and their verdicts in `data_dir` are up to date for `cfg` and the primary data."""
    try:
        todo = _configs(Path(data_dir), cfg, write=False)
        if not all(experiment_cached(c, out, cl.summarise, warn=False) for _, c, out in todo):
            return False
        expect = {"config_hash": _key(cfg, _inputs(Path(data_dir), cfg)), "source_hash": verdicts_source_hash()}
    except ValueError:  # missing or stale primary data or study files
        return False
    return io.verified(*verdict_paths(data_dir), expect, warn_damaged=False) is not None
