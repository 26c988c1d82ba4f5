"""The exploration data step: why BBN loses reward at the paper's C, measured.

At the end of each run of BBN (stationary world, at each C of the sweep grid), in every cell of the
figure's optimal path: is the arm the UCB index of eq. 5 picks the greedy arm of Q, and how large is
the bonus ``C sqrt(log n(s) / n(s, a))`` against the gap between the best and the second-best Q?
With the share of steps spent on penalty cells over the last 1000 steps and the final reward.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..io import write_json_result
from .cache import step_cached, step_meta

__all__ = ["ExplorationConfig", "exploration_table", "exploration_step"]

#: The C values (the sweep grid of `bbn.analysis.sweep_grid.GRIDS`; the paper's 5 in the middle).
C_VALUES = (0.625, 1.25, 2.5, 5.0, 10.0, 20.0, 40.0)


@dataclass(frozen=True)
class ExplorationConfig:
    """BBN in the stationary world at each C: its last state, read against eq. 5."""

    c_values: tuple[float, ...] = C_VALUES
    n_runs: int | None = None
    """Runs (None: the experiments' default, `bbn.engine.config.ExperimentConfig`)."""
    n_steps: int | None = None
    """Steps per run (None: the experiments' default)."""
    seed: int = 0
    agents: tuple[str, ...] = ("bbn",)
    last: int = 1000
    """Steps at the end of a run over which the penalty rate is measured."""


def _final_state(agent: Any, C: float, path: tuple[int, ...]) -> dict[str, float]:
    """Eq. 5 in the cells of `path`, after the run: the share of (run, cell) where the UCB arm is not a
    greedy arm of Q (within the tie rule), the median gap max Q - second Q, the median bonus."""
    from ..world.ties import TIE_TOL

    Q, n = agent.Q[:, list(path)], agent.n_sa[:, list(path)]  # (R, cells, A)
    n_s = n.sum(axis=-1, keepdims=True)
    with np.errstate(divide="ignore"):
        bonus = np.where(n > 0, C * np.sqrt(np.log(np.maximum(n_s, 1.0)) / np.maximum(n, 1.0)), np.inf)
    best = Q.max(axis=-1, keepdims=True)
    pick = np.argmax(Q + bonus, axis=-1)[..., None]
    q_pick = np.take_along_axis(Q, pick, axis=-1)[..., 0]
    non_greedy = q_pick < best[..., 0] - TIE_TOL * (1 + np.abs(best[..., 0]))
    second = np.sort(Q, axis=-1)[..., -2]
    greedy_bonus = np.take_along_axis(bonus, np.argmax(Q, axis=-1)[..., None], axis=-1)[..., 0]
    return {
        "non_greedy_share": float(non_greedy.mean()),
        "gap_median": float(np.median(best[..., 0] - second)),
        "bonus_median": float(np.median(greedy_bonus[np.isfinite(greedy_bonus)])),
    }


def exploration_table(cfg: ExplorationConfig) -> dict[str, Any]:
    """One entry per C of `cfg.c_values` (lists aligned with ``C``), computed through the one run loop."""
    from ..engine.config import ExperimentConfig
    from ..engine.experiments import compute
    from ..world.gridworld import GridConfig

    path = tuple(GridConfig().path)
    out: dict[str, Any] = {"C": [], "path": list(path)}
    for C in cfg.c_values:
        exp = ExperimentConfig("stationary", agents=cfg.agents, seed=cfg.seed, overrides=(("bbn", "C", float(C)),))
        n_runs = exp.n_runs if cfg.n_runs is None else cfg.n_runs
        n_steps = exp.n_steps if cfg.n_steps is None else cfg.n_steps
        exp = replace(exp, n_runs=n_runs, n_steps=n_steps, eval_every=n_steps)
        res, _ = compute(exp, progress=False, keep_agents=True)
        out["n_runs"], out["n_steps"], out["last"] = exp.n_runs, exp.n_steps, cfg.last
        row = _final_state(res.meta["final"][0][0], float(C), path)
        reward = res.reward_ext[0]
        row["penalty_rate_last"] = float((reward[:, -cfg.last :] < 0).mean())
        row["reward_final_mean"] = float(reward.sum(axis=1).mean())
        out["C"].append(float(C))
        for k, v in row.items():
            out.setdefault(k, []).append(v)
    return out


def exploration_step(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None) -> str:
    cfg = ExplorationConfig(n_runs=3, n_steps=300, last=100) if quick else ExplorationConfig()
    path = data_dir / "exploration.json"
    if not force and step_cached(path, cfg) is not None:
        return f"up to date: {path}"
    t0 = time.perf_counter()
    table = exploration_table(cfg)
    write_json_result(path, {**table, **step_meta(cfg, time.perf_counter() - t0)})
    return f"wrote {path} ({len(cfg.c_values)} values of C)"
