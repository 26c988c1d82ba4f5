"""Sweep results and their files: `SweepResult` and one verified ``.npz`` + sidecar per sweep.

A sweep's file goes to ``<data_dir>/sweeps/<name>.npz`` (`sweep_paths`), written as one verified
unit (`bbn.io.write_result`) with the world its cells ran on beside it; `sweep_cached` is the cache
check of `bbn.analysis.sweeps.run_sweeps` (same config hash and engine hash, arrays reproducing
the sidecar's array hash).  The functions take a `bbn.analysis.sweeps.Sweep` (this module does not
import it: sweeps imports this one).

Layout of a sweep file (grid shape ``(n_1[, n_2])``, ``R`` runs):
``<metric>`` is ``(n_1[, n_2], R)``, ``<metric>_mean`` is ``(n_1[, n_2])``,
``values_0[, values_1]`` the grid values, ``param_names``, ``runs`` and
``cell_wall_time_s``.
"""

from __future__ import annotations

import shlex
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import io
from ..agents import implementations, make_config
from ..engine.runner import worlds_for_runs
from ..world.gridworld import GridConfig
from ..world.mdp import world_arrays, worlds_arrays

__all__ = ["SWEEP_METRICS", "SweepResult", "sweep_paths", "load_sweep"]

if TYPE_CHECKING:  # for the annotations only (sweep_grid does not import this module)
    from .sweep_grid import Sweep


#: Summary metrics kept per cell and run (names, meanings and functions: `bbn.analysis.metrics.METRIC_REGISTRY`).
SWEEP_METRICS: tuple[str, ...] = (
    "cum_reward_final",
    "l1_final",
    "cum_reward_auc",
    "l1_auc",
    "policy_value_error_final",
)


@dataclass
class SweepResult:
    """The summary metrics of a computed (or loaded) sweep.

    ``per_run[metric]`` is ``shape + (R,)``; `mean` reduces the run axis.
    """

    sweep: Sweep  # a `bbn.analysis.sweeps.Sweep` (a name only: that module imports this one)
    per_run: dict[str, np.ndarray]
    cell_wall_time_s: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)
    computed: bool = True

    def mean(self, metric: str) -> np.ndarray:
        """Cell means of `metric`, shaped like the grid."""
        return self._metric(metric).mean(axis=-1)

    def sem(self, metric: str) -> np.ndarray:
        """Standard error of each cell mean (ddof=1; 0 with one run)."""
        x = self._metric(metric)
        if x.shape[-1] < 2:
            return np.zeros(x.shape[:-1])
        return x.std(axis=-1, ddof=1) / np.sqrt(x.shape[-1])

    def _metric(self, metric: str) -> np.ndarray:
        if metric not in self.per_run:
            raise ValueError(f"`metric` must be one of {', '.join(self.per_run)}; got {metric!r}")
        return self.per_run[metric]

    def arrays(self) -> dict[str, np.ndarray]:
        sw = self.sweep
        out: dict[str, np.ndarray] = {"param_names": np.array(sw.params)}
        for i, vals in enumerate(sw.values):
            out[f"values_{i}"] = np.asarray(vals, dtype=float)
        for m, x in self.per_run.items():
            out[m] = x
            out[f"{m}_mean"] = x.mean(axis=-1)
        out["runs"] = np.arange(sw.n_runs)
        out["cell_wall_time_s"] = self.cell_wall_time_s
        return out


def sweep_paths(name: str, data_dir: Path | None = None) -> tuple[Path, Path]:
    """``(<data_dir>/sweeps/<name>.npz, .json)`` (default: the project's data folder, resolved now)."""
    d = (io.paths().data if data_dir is None else Path(data_dir)) / "sweeps"
    return d / f"{name}.npz", d / f"{name}.json"


def sweep_source_hash(sweep: Sweep) -> str:
    """The engine hash of `sweep` (`bbn.io.source_hash`): the import closure of `bbn.analysis.sweeps`,
    which computes every cell (`run_cell`; this module included), and the code of its agent."""
    agent = implementations(sweep.agent, make_config(sweep.agent, **dict(sweep.fixed)))
    return io.source_hash(["bbn.analysis.sweeps"], agent)


def sweep_cached(
    sweep: Sweep, data_dir: Path, *, warn: bool = True
) -> tuple[dict[str, np.ndarray], dict[str, Any]] | None:
    """Arrays and sidecar of `sweep` in `data_dir` when they are a verified, up-to-date result;
    None otherwise (`bbn.io.verified`: a damaged result also prints a one-line warning)."""
    expect = {"config_hash": sweep.hash(), "source_hash": sweep_source_hash(sweep)}
    return io.verified(*sweep_paths(sweep.name, data_dir), expect, warn_damaged=warn)


def save_sweep(result: SweepResult, data_dir: Path) -> Path:
    sw = result.sweep
    npz, side = sweep_paths(sw.name, data_dir)
    meta = {
        **result.meta,
        "sweep": sw.to_dict(),
        "name": sw.name,
        "config_hash": sw.hash(),
        "source_hash": sweep_source_hash(sw),
        "root_seed": sw.seed,
        "agent_config": asdict(make_config(sw.agent, **dict(sw.fixed))),
        "default_index": list(sw.default_index()),
        "cells": [
            {
                "index": list(idx),
                "config_hash": cfg.hash(),
                "values": {p: vals[i] for p, vals, i in zip(sw.params, sw.values, idx)},
            }
            for idx, cfg in sw.cells()
        ],
        "metrics": SWEEP_METRICS,
        "array_layout": "<metric>: grid shape + (run,); <metric>_mean: grid shape; values_i: grid axis i",
        **io.provenance(),  # versions, git_commit, code_dirty, platform
    }
    meta["world_saved"] = npz.with_suffix(".world.npz").name
    io.write_result(npz, side, result.arrays(), meta, extra={meta["world_saved"]: sweep_world_arrays(sw)})
    return npz


def sweep_world_arrays(sw: Sweep) -> dict[str, np.ndarray]:
    """The world(s) every cell of `sw` ran on, stored beside its data (as `bbn.engine.experiments.run` does)."""
    runs = list(range(sw.n_runs))
    worlds, _ = worlds_for_runs(runs, sw.seed, world=None, world_per_run=sw.world_per_run, grid=GridConfig())
    return worlds_arrays(worlds, np.array(runs)) if sw.world_per_run else world_arrays(worlds[0])


def load_sweep(sweep: Sweep, data_dir: Path | None = None) -> SweepResult:
    """The stored result of `sweep` in `data_dir` (default: the project's data folder, resolved
    now; ValueError naming the file if missing, stale or damaged)."""
    data_dir = io.paths().data if data_dir is None else Path(data_dir)
    npz, side = sweep_paths(sweep.name, data_dir)
    try:
        arrays, meta = io.read_result(
            npz, side, expect={"config_hash": sweep.hash(), "source_hash": sweep_source_hash(sweep)}
        )
    except io.UnverifiedResult as exc:
        raise ValueError(
            f"no up-to-date data for sweep `{sweep.name}`: {exc}; run `python -m bbn.analysis.sweeps"
            f"{'' if data_dir.resolve() == io.paths().data.resolve() else f' --out {shlex.quote(str(data_dir))}'}`"
        ) from None
    return sweep_from_arrays(arrays, sweep, meta)


def sweep_from_arrays(arrays: dict[str, np.ndarray], sweep: Sweep, meta: dict[str, Any]) -> SweepResult:
    missing = [m for m in (*SWEEP_METRICS, "cell_wall_time_s") if m not in arrays]
    if missing:
        raise ValueError(f"sweep `{sweep.name}`: its data file lacks the array {missing[0]!r}")
    return SweepResult(
        sweep, {m: arrays[m] for m in SWEEP_METRICS}, arrays["cell_wall_time_s"], meta=meta, computed=False
    )
