"""The census data step: how many generated worlds have the figure's optimal path.

A module of its own, so that its engine hash (`bbn.pipeline.cache.step_source_hash`, the import
closure of the module defining its config) covers only what computes it: the world generator and
value iteration, not the benchmark that the other data steps' module imports for the KL-UCB speed.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from ..io import write_json_result
from .cache import step_cached, step_meta

__all__ = ["CensusConfig", "world_census", "census_step"]


@dataclass(frozen=True)
class CensusConfig:
    """How many generated worlds (without the path requirement) have the figure's optimal path."""

    n_worlds: int = 2000
    """Worlds drawn (quick: 200)."""
    seed: int = 2014
    """Seed of the census's own generator (not an experiment's)."""


def world_census(cfg: CensusConfig) -> dict[str, Any]:
    """Draw `cfg.n_worlds` worlds, solve each, and count those whose optimal policy follows the path.

    Returns the census as a dict (counts, fraction, 95% Wilson interval, settings).
    """
    from ..world.gridworld import GridConfig, follows_path, make_gridworld
    from ..world.mdp import expected_reward, value_iteration

    raw = GridConfig(require_path=False)
    rng = np.random.default_rng(cfg.seed)
    worlds = [make_gridworld(rng, raw)[0] for _ in range(cfg.n_worlds)]
    P = np.stack([w.P for w in worlds])  # (worlds, S, A, S); every world has the same rewards
    Q, _ = value_iteration(expected_reward(P, worlds[0].R), P, raw.gamma, tol=1e-10)  # batched over worlds
    on_path = int(sum(follows_path(q, raw.path, raw.shape) for q in Q))
    ci = stats.binomtest(on_path, cfg.n_worlds).proportion_ci(confidence_level=0.95, method="wilson")
    return {
        "n_worlds": cfg.n_worlds,
        "n_on_path": on_path,
        "fraction": on_path / cfg.n_worlds,
        "ci95_wilson": [ci.low, ci.high],
        "seed": cfg.seed,
        "gamma": raw.gamma,
        "penalty": raw.penalty,
        "path": list(raw.path),
        "reference": "Chartouny, Nadal & Khamassi (ReScience C, 2024): 24.7% of 5000 worlds",
    }


def census_step(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None) -> str:
    cfg = CensusConfig(n_worlds=200 if quick else 2000)
    path = data_dir / "world_census.json"
    if not force and step_cached(path, cfg) is not None:
        return f"up to date: {path}"
    t0 = time.perf_counter()
    census = world_census(cfg)
    write_json_result(path, {**census, **step_meta(cfg, time.perf_counter() - t0)})
    return f"wrote {path} ({census['n_on_path']} of {cfg.n_worlds} worlds on the path)"
