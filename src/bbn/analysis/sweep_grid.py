"""What a sweep is, as plain data: `GRIDS` (the default grids), `Sweep` (one setting, one agent,
a grid of one or two of its parameters, expanded into cells and into one batch config) and
`default_sweeps`.  Running them is `bbn.analysis.sweeps`; their files are `bbn.analysis.sweep_files`.
"""

from __future__ import annotations

import hashlib
import itertools
from dataclasses import dataclass, fields, replace
from typing import Any, Mapping, Sequence, cast

import numpy as np

from .. import io
from ..agents import REGISTRY, make_config
from ..engine.config import EXPERIMENTS, QUICK, ExperimentConfig

__all__ = ["GRIDS", "Sweep", "default_sweeps"]

#: The experiment defaults a sweep shares with `ExperimentConfig` (their one source).
_DEFAULT: dict[str, Any] = {f.name: f.default for f in fields(ExperimentConfig)}


GRIDS: dict[str, tuple[tuple[str, tuple[Any, ...]], ...]] = {
    "bbn": (("C", (0.625, 1.25, 2.5, 5.0, 10.0, 20.0, 40.0)), ("gamma", (0.8, 0.9, 0.95, 0.975, 0.9875))),
    "bbn-ns": (("C", (0.625, 1.25, 2.5, 5.0, 10.0, 20.0, 40.0)), ("delta", (0.92, 0.96, 0.98, 0.99, 0.995))),
    "zeta-rmax": (("k", (3, 5, 10, 20, 40)), ("m", (0.225, 0.45, 0.9, 1.8, 3.6))),
    "zeta-eb": (("k", (3, 5, 10, 20, 40)), ("beta", (0.75, 1.5, 3.0, 6.0, 12.0))),
}


def _normalise_grid(grid: Mapping[str, Sequence[Any]] | Sequence[tuple[str, Sequence[Any]]]) -> tuple:
    items = list(grid.items()) if isinstance(grid, Mapping) else list(grid)
    out = []
    for item in items:
        if not (isinstance(item, (tuple, list)) and len(item) == 2 and isinstance(item[0], str)):
            raise ValueError(f"`grid` must map parameter names to sequences of values; got {item!r}")
        name, values = item
        values = tuple(values.tolist() if isinstance(values, np.ndarray) else values)
        if not values:
            raise ValueError(f"`grid`: parameter {name!r} has no values")
        if len(set(values)) != len(values):
            raise ValueError(f"`grid`: parameter {name!r} lists a value twice")
        out.append((name, values))
    return tuple(out)


@dataclass(frozen=True)
class Sweep:
    """One setting, one agent and a grid of its parameters (plain data; hashable)."""

    experiment: str
    """Setting: one of `bbn.engine.experiments.EXPERIMENTS`."""
    agent: str
    """A registered agent name."""
    grid: tuple[tuple[str, tuple[Any, ...]], ...]
    """(parameter, values) pairs, one or two (a dict is accepted and converted)."""
    n_runs: int = _DEFAULT["n_runs"]
    """Runs per cell."""
    n_steps: int = _DEFAULT["n_steps"]
    """Steps per run."""
    seed: int = _DEFAULT["seed"]
    """Root seed, shared by every cell (common random numbers)."""
    change_step: int = _DEFAULT["change_step"]
    """Single change: the step before which the world changes."""
    period: int = _DEFAULT["period"]
    """Periodic change: steps between two swaps."""
    fixed: tuple[tuple[str, Any], ...] = ()
    """Other (parameter, value) settings of the agent, the same in every cell."""
    world_per_run: bool = _DEFAULT["world_per_run"]
    """Each run on its own generated world."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "grid", _normalise_grid(self.grid))
        object.__setattr__(self, "fixed", tuple((str(k), v) for k, v in dict(self.fixed).items()))
        if self.experiment not in EXPERIMENTS:
            raise ValueError(f"`experiment` must be one of {', '.join(EXPERIMENTS)}; got {self.experiment!r}")
        if self.agent not in REGISTRY:
            raise ValueError(f"`agent` must be one of {', '.join(REGISTRY)}; got {self.agent!r}")
        if not 1 <= len(self.grid) <= 2:
            raise ValueError(f"`grid` must have one or two parameters; got {len(self.grid)}")
        names = [p for p, _ in self.grid] + [p for p, _ in self.fixed]
        if len(set(names)) != len(names):
            raise ValueError(f"`grid`/`fixed`: a parameter appears twice in {names}")
        self.cells()  # validates every parameter value through the agent's config

    @property
    def params(self) -> tuple[str, ...]:
        """The swept parameters, in axis order."""
        return tuple(p for p, _ in self.grid)

    @property
    def values(self) -> tuple[tuple[Any, ...], ...]:
        """The values of each swept parameter."""
        return tuple(v for _, v in self.grid)

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for v in self.values)

    @property
    def name(self) -> str:
        """File stem: ``<agent>_<p1>-x-<p2>_<experiment>``."""
        return f"{self.agent}_{'-x-'.join(self.params)}_{self.experiment}"

    def cell_config(self, values: Sequence[Any]) -> ExperimentConfig:
        """The experiment of the cell with parameter `values` (one per swept parameter)."""
        settings = [*self.fixed, *zip(self.params, values)]
        # cast: the experiment is a plain str here; ExperimentConfig checks it names a setting
        return ExperimentConfig(
            name=cast(Any, self.experiment),
            agents=(self.agent,),
            n_runs=self.n_runs,
            n_steps=self.n_steps,
            seed=self.seed,
            change_step=self.change_step,
            period=self.period,
            world_per_run=self.world_per_run,
            overrides=tuple((self.agent, p, v) for p, v in settings),
        )

    def cells(self) -> list[tuple[tuple[int, ...], ExperimentConfig]]:
        """(grid index, experiment config) of every cell, in C order."""
        out = []
        for idx in itertools.product(*(range(n) for n in self.shape)):
            out.append((idx, self.cell_config([vals[i] for vals, i in zip(self.values, idx)])))
        return out

    def batch_config(self, idxs: Sequence[tuple[int, ...]]) -> tuple[ExperimentConfig, np.ndarray]:
        """The cells at grid indices `idxs` as one experiment, and its run indices.

        ``len(idxs) x n_runs`` runs, cell after cell, run indices ``0..n_runs-1`` repeated per
        cell; a swept parameter is a per-run value (`bbn.agents.base.AgentConfig`), or a single
        value when the cells share it.  Run ``j * n_runs + i`` equals run ``i`` of cell ``idxs[j]``."""
        R, idxs = self.n_runs, list(idxs)
        if not idxs:
            raise ValueError("`idxs` must name at least one cell")
        settings = list(self.fixed)
        for a, (p, vals) in enumerate(self.grid):
            cell_vals = [vals[idx[a]] for idx in idxs]
            same = all(v == cell_vals[0] and type(v) is type(cell_vals[0]) for v in cell_vals)
            settings.append((p, cell_vals[0] if same else tuple(v for v in cell_vals for _ in range(R))))
        cfg = ExperimentConfig(  # cast: as in `cell_config`
            name=cast(Any, self.experiment),
            agents=(self.agent,),
            n_runs=R * len(idxs),
            n_steps=self.n_steps,
            seed=self.seed,
            change_step=self.change_step,
            period=self.period,
            world_per_run=self.world_per_run,
            overrides=tuple((self.agent, p, v) for p, v in settings),
        )
        return cfg, np.tile(np.arange(R), len(idxs))

    def default_index(self) -> tuple[int | None, ...]:
        """Grid position of the agent's default value of each swept parameter (None if absent)."""
        cfg = make_config(self.agent, **dict(self.fixed))
        out = []
        for p, vals in self.grid:
            d = getattr(cfg, p)
            out.append(next((i for i, v in enumerate(vals) if v == d), None))
        return tuple(out)

    def quick(self) -> "Sweep":
        """The same sweep in the quick preset of the experiments (`bbn.engine.experiments.QUICK`)."""
        return replace(self, **{k: v for k, v in QUICK.items() if k in {f.name for f in fields(self)}})

    def to_dict(self) -> dict[str, Any]:
        return {
            "experiment": self.experiment,
            "agent": self.agent,
            "grid": [[p, list(v)] for p, v in self.grid],
            "n_runs": self.n_runs,
            "n_steps": self.n_steps,
            "seed": self.seed,
            "change_step": self.change_step,
            "period": self.period,
            "fixed": [list(kv) for kv in self.fixed],
            "world_per_run": self.world_per_run,
        }

    def hash(self) -> str:
        """Cache key: the sweep's fields and the config hash of every cell (agent defaults included)."""
        key = {"sweep": self.to_dict(), "cells": [cfg.hash() for _, cfg in self.cells()]}
        return hashlib.sha256(io.canonical_json(key).encode()).hexdigest()[:16]


def default_sweeps(quick: bool = False, *, seed: int = 0) -> list[Sweep]:
    """The default sweeps (`GRIDS`) in every setting; `quick`: a 2 x 2 grid around the
    paper's values and the quick preset of runs and steps (smoke tests)."""
    out = []
    for experiment in EXPERIMENTS:
        for agent in ("zeta-eb", "zeta-rmax", "bbn", "bbn-ns"):  # slowest first: better load balance
            grid = GRIDS[agent]
            if quick:
                d = Sweep(experiment, agent, grid).default_index()  # every default is in its grid
                grid = tuple((p, vals[cast(int, di) : cast(int, di) + 2]) for (p, vals), di in zip(grid, d))
            sw = Sweep(experiment, agent, grid, seed=seed)
            out.append(sw.quick() if quick else sw)
    return out
