"""The data steps other than the census and the scaling study: each ``fn(data_dir, quick, force, jobs, progress)``
computes its data through the cache and returns a one-line summary (`bbn.pipeline.STEPS`).
Each step imports the layer it runs only when it runs (the CLI starts without them)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from ..io import write_json_result
from .cache import machine_info, require_fresh, step_cached, step_meta

# --- experiments and KL-UCB ------------------------------------------------------------------------
#: The agents of the KL-UCB comparison: each KL-UCB variant next to its UCB original.
KLUCB_AGENTS = ("bbn", "bbn-klucb", "bbn-ns", "bbn-ns-klucb")


def experiments_step(
    data_dir: Path,
    quick: bool,
    force: bool,
    jobs: int,
    progress: bool | None,
    agents: tuple[str, ...] | None = None,
    names: Sequence[str] | None = None,
) -> str:
    from ..engine.config import EXPERIMENTS, ExperimentConfig
    from ..engine.experiments import run

    done = []
    name: Any  # a str: ExperimentConfig checks it names a setting
    for name in names or EXPERIMENTS:
        cfg = ExperimentConfig(name) if agents is None else ExperimentConfig(name, agents=agents)
        cfg = cfg.quick() if quick else cfg
        path, computed = run(cfg, data_dir, force=force, progress=progress)
        done.append(f"{'wrote' if computed else 'up to date:'} {path}")
    return "; ".join(done)


def klucb_step(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None) -> str:
    text = experiments_step(data_dir / "kl-ucb", quick, force, jobs, progress, agents=KLUCB_AGENTS)
    return text + "; " + _klucb_speed(data_dir / "kl-ucb", quick, force)


@dataclass(frozen=True)
class SpeedConfig:
    """Agent-steps per second of the KL-UCB agents and their UCB originals (a timing)."""

    agents: tuple[str, ...] = KLUCB_AGENTS
    n_runs: int = 20
    n_steps: int = 3000
    repeat: int = 3


def _klucb_speed(out: Path, quick: bool, force: bool) -> str:
    from ..report.bench import agent_steps_per_second

    cfg = SpeedConfig(n_steps=100, repeat=1) if quick else SpeedConfig()
    path = out / "speed.json"
    if not force and step_cached(path, cfg) is not None:
        return f"up to date: {path}"
    t0 = time.perf_counter()
    speed = {a: agent_steps_per_second(a, cfg.n_runs, cfg.n_steps, cfg.repeat) for a in cfg.agents}
    write_json_result(
        path, {"agent_steps_per_second": speed, "machine": machine_info(), **step_meta(cfg, time.perf_counter() - t0)}
    )
    return f"wrote {path}"


# --- sweeps and sensitivity ------------------------------------------------------------------------
def sweeps_step(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None) -> str:
    from ..analysis.sweep_grid import default_sweeps
    from ..analysis.sweeps import run_sweeps

    results = run_sweeps(default_sweeps(quick), data_dir, jobs=1 if quick else jobs, force=force, progress=progress)
    n = sum(r.computed for r in results)
    return f"{len(results)} sweeps in {data_dir / 'sweeps'} ({n} computed now)"


def sensitivity_step(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None) -> str:
    from ..analysis.sensitivity import run_alternatives

    require_fresh("experiments", data_dir, quick=quick)
    table = run_alternatives(data_dir, n_jobs=1 if quick else max(jobs, 1), force=force, progress=progress)
    return f"{len(table)} experiments in {data_dir / 'sensitivity'} ({int(table['computed'].sum())} computed now)"


def c_map_step(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None) -> str:
    from ..analysis.sensitivity import compute_c_map

    require_fresh("experiments", data_dir, quick=quick)
    table = compute_c_map(data_dir, quick=quick, n_jobs=1 if quick else max(jobs, 1), force=force, progress=progress)
    return f"{len(table)} experiments in {data_dir / 'c-map'} ({int(table['computed'].sum())} computed now)"


def crossval_step(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None) -> str:
    from ..analysis.crossval import compute

    table = compute(data_dir / "crossval", quick=quick)
    verdicts = table.loc["re23", "verdict"]
    return (
        f"{data_dir / 'crossval'}: under the re23 profile {int((verdicts == 'agrees').sum())} of "
        f"{len(verdicts)} baselines agree with the replication's code"
    )


# --- stability of the verdicts ----------------------------------------------------------------------
def stability_step(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None) -> str:
    from ..analysis.stability import StabilityConfig, compute_stability

    require_fresh("experiments", data_dir, quick=quick)
    cfg = StabilityConfig.quick() if quick else StabilityConfig()
    table = compute_stability(data_dir, cfg, n_jobs=1 if quick else max(jobs, 1), force=force)
    times = table.groupby("study", sort=False)["wall_s"].sum()
    parts = ", ".join(f"{study} {t:.1f} s" for study, t in times.items())
    return (
        f"{data_dir / 'stability'}: {cfg.n_seeds} seed blocks and {cfg.n_worlds} worlds, {len(table)} parts "
        f"({int(table['computed'].sum())} computed now); wall time {parts}"
    )
