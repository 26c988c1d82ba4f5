"""The paper's three experiments as plain data, and their data files.

An experiment is an `ExperimentConfig` (frozen, hashable into a cache key); `run`
computes it with the one run loop and writes ``<out>/<name>.npz`` (arrays shaped
(agent, run, step)) plus ``<out>/<name>.json`` (the config, its hash, the root seed,
package versions, git commit, wall time).  Data whose sidecar carries the same
config hash and engine-source hash are reused instead of recomputed.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from . import io
from .agents import ALL_AGENTS, CONVENTIONS, REGISTRY, convention_overrides, make_config
from .gridworld import GridConfig
from .mdp import load_world, save_world, save_worlds
from .runner import RunResult, run_experiment
from .schedules import PeriodicChange, Schedule, SingleChange, Stationary

__all__ = ["EXPERIMENTS", "ExperimentConfig", "QUICK", "run", "load", "parse_override", "data_paths", "world_path",
           "resolve_world_file"]

EXPERIMENTS = ("stationary", "single-change", "periodic-change")

#: The quick preset (tests and smoke runs): few runs and steps, changes moved inside the run.
QUICK = {"n_runs": 3, "n_steps": 300, "change_step": 150, "period": 100}


@dataclass(frozen=True)
class ExperimentConfig:
    """One experiment: a setting, its agents and every parameter that decides its numbers."""

    name: Literal["stationary", "single-change", "periodic-change"]
    """Setting i, ii or iii of the paper's section 5."""
    agents: tuple[str, ...] = ALL_AGENTS
    """Registered agent names."""
    n_runs: int = 20
    """Independent runs (the paper: 20)."""
    n_steps: int = 3000
    """Steps per run (Lopes12: 2500, its replication: 3000; the BBN paper does not say)."""
    seed: int = 0
    """Root seed of the experiment."""
    world_per_run: bool = False
    """Each run on its own generated world instead of one shared world."""
    world_file: str | None = None
    """A world ``.npz`` to use instead of the generated grid world."""
    change_step: int = 900
    """Single change: the step before which the world changes."""
    change_mode: Literal["derange-actions", "swap-states"] = "derange-actions"
    """Single change: how the red cells change (see `bbn.schedules.SingleChange`)."""
    period: int = 200
    """Periodic change: steps between two swaps."""
    red: tuple[int, ...] | None = None
    """Cells the changes touch (None: the gray cells)."""
    eval_every: int = 10
    """Steps between two measurements of the policy value error."""
    overrides: tuple[tuple[str, str, Any], ...] = ()
    """(agent, parameter, value) settings applied on top of the agent defaults."""
    conventions: str = "default"
    """Named convention profile (`bbn.agents.CONVENTIONS`): "default" or "re23" (the independent
    replication's conventions).  Applied on top of the agent defaults, under `overrides`."""

    def __post_init__(self) -> None:
        if self.name not in EXPERIMENTS:
            raise ValueError(f"`experiment` must be one of {', '.join(EXPERIMENTS)}; got {self.name!r}")
        for a in self.agents:
            if a not in REGISTRY:
                raise ValueError(f"`--agents`: unknown agent {a!r} (known: {', '.join(REGISTRY)})")
        if len(set(self.agents)) != len(self.agents):
            raise ValueError("`--agents` lists an agent twice")
        for name in ("n_runs", "n_steps", "change_step", "period", "eval_every"):
            v = getattr(self, name)
            if isinstance(v, bool) or int(v) != v or v < 1:
                flag = {"n_runs": "--runs", "n_steps": "--steps"}.get(name, name)
                raise ValueError(f"`{flag}` must be a positive integer; got {v}")
        if self.conventions not in CONVENTIONS:
            raise ValueError(f"`--conventions` must be one of {', '.join(CONVENTIONS)}; got {self.conventions!r}")
        for agent, param, _ in self.overrides:
            if agent not in self.agents:
                raise ValueError(f"`--set {agent}.{param}`: agent {agent!r} is not among --agents")
        self.agent_configs()  # validates every override

    def agent_configs(self) -> list[tuple[str, Any]]:
        """(name, config) of each agent: its defaults, the `conventions` profile, then the overrides."""
        out = []
        for a in self.agents:
            kw = {**convention_overrides(self.conventions, a), **{p: v for ag, p, v in self.overrides if ag == a}}
            out.append((a, make_config(a, **kw)))
        return out

    def schedule(self) -> Schedule:
        red = None if self.red is None else tuple(self.red)
        if self.name == "stationary":
            return Stationary()
        if self.name == "single-change":
            return SingleChange(step=self.change_step, mode=self.change_mode, cells=red)
        return PeriodicChange(period=self.period, cells=red)

    def quick(self) -> "ExperimentConfig":
        """The same experiment in the quick preset (`QUICK`)."""
        return replace(self, **QUICK)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["agent_configs"] = {a: asdict(c) for a, c in self.agent_configs()}
        return d

    def hash(self) -> str:
        """Cache key: SHA-256 of the canonical JSON of `to_dict` (agent defaults included)."""
        import hashlib

        return hashlib.sha256(io.canonical_json(self.to_dict()).encode()).hexdigest()[:16]


def parse_override(text: str, agents: tuple[str, ...]) -> tuple[str, str, Any]:
    """Parse ``AGENT.PARAM=VALUE`` into a typed (agent, param, value) (ValueError naming `--set`)."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ValueError(f"`--set` expects AGENT.PARAM=VALUE; got {text!r}")
    key, raw = text.split("=", 1)
    agent, param = key.split(".", 1)
    if agent not in REGISTRY:
        raise ValueError(f"`--set {key}`: unknown agent {agent!r}")
    known = {f.name: f for f in fields(REGISTRY[agent].config_cls)}
    if param not in known:
        raise ValueError(f"`--set {key}`: {agent} has no parameter {param!r} (known: {', '.join(sorted(known))})")
    default = known[param].default
    try:
        if default is None:  # an optional number (e.g. rmax.m_noisy): "none" or a float
            value = None if raw.lower() == "none" else float(raw)
        elif isinstance(default, tuple):  # cell indices, comma-separated (e.g. rmax.noisy_cells)
            value = tuple(int(c) for c in raw.split(",") if c.strip())
        elif isinstance(default, bool):
            if raw.lower() not in ("true", "false", "1", "0"):
                raise ValueError
            value: Any = raw.lower() in ("true", "1")
        elif isinstance(default, int):
            value = int(raw)
        elif isinstance(default, float):
            value = float(raw)
        else:
            value = raw
    except ValueError:
        raise ValueError(f"`--set {key}`: expected a {type(default).__name__}, got {raw!r}") from None
    return agent, param, value


def data_paths(name: str, out: Path) -> tuple[Path, Path]:
    return Path(out) / f"{name}.npz", Path(out) / f"{name}.json"


def world_path(name: str, out: Path) -> Path:
    """``<out>/<name>.world.npz``: the world(s) the data of `name` were computed on, written beside
    them (`bbn.mdp.save_world`, or `save_worlds` with one world per run), so any result can be
    rerun from its own files: ``--world <name>.world.npz``, or ``load_world(path, run=i)``."""
    return Path(out) / f"{name}.world.npz"


def resolve_world_file(path: str) -> Path:
    """A world file as given; a relative path that does not exist from the working directory is
    read from the repository root (so configs can name ``data/external/...`` portably)."""
    p = Path(path)
    if not p.is_absolute() and not p.exists() and (io.ROOT / p).exists():
        return io.ROOT / p
    return p


def _cached(cfg: ExperimentConfig, out: Path) -> bool:
    npz, side = data_paths(cfg.name, out)
    if not (npz.is_file() and side.is_file()):
        return False
    try:
        meta = json.loads(side.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    return meta.get("config_hash") == cfg.hash() and meta.get("source_hash") == io.source_hash()


def run(
    cfg: ExperimentConfig, out: Path = io.DATA_DIR, *, force: bool = False, progress: bool | None = None
) -> tuple[Path, bool]:
    """Compute `cfg` (unless cached) and write its data file and sidecar.

    Returns the path of the ``.npz`` and whether it was computed (False: reused).
    """
    out = io.check_writable(Path(out))
    npz, side = data_paths(cfg.name, out)
    if not force and _cached(cfg, out):
        return npz, False
    world = load_world(resolve_world_file(cfg.world_file)) if cfg.world_file else None
    grid = GridConfig(red=None if cfg.red is None else tuple(cfg.red))
    t0 = time.perf_counter()
    res = run_experiment(
        cfg.agent_configs(),
        n_runs=cfg.n_runs,
        n_steps=cfg.n_steps,
        seed=cfg.seed,
        schedule=cfg.schedule(),
        world=world,
        world_per_run=cfg.world_per_run,
        grid=grid,
        eval_every=cfg.eval_every,
        progress=progress,
    )
    wall = time.perf_counter() - t0
    meta = {
        "experiment": cfg.name,
        "config": cfg.to_dict(),
        "config_hash": cfg.hash(),
        "source_hash": io.source_hash(),
        "root_seed": cfg.seed,
        "world": cfg.world_file or ("generated per run" if cfg.world_per_run else "generated, shared by all runs"),
        "world_draws": res.meta["world_draws"],
        "arrays": {k: list(v.shape) for k, v in res.arrays().items()},
        "array_layout": "(agent, run, step); policy_value_error: (agent, run, eval), measured after eval_steps",
        "versions": io.package_versions(),
        "git_commit": io.git_commit(),
        "wall_time_s": round(wall, 3),
    }
    meta["world_saved"] = world_path(cfg.name, out).name  # rerun: --world FILE (one shared world)
    worlds = res.meta["worlds"]
    if cfg.world_per_run:
        save_worlds(worlds, res.runs, world_path(cfg.name, out))
    else:
        save_world(worlds[0], world_path(cfg.name, out))
    io.atomic_write_npz(npz, **res.arrays())
    io.atomic_write_text(side, json.dumps(meta, indent=2, sort_keys=True, default=str) + "\n")
    return npz, True


def load(name: str, out: Path = io.DATA_DIR) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Arrays and sidecar of experiment `name` in `out`."""
    npz, side = data_paths(name, out)
    if not npz.is_file():
        raise ValueError(f"no data for `{name}` in {out}: run `python -m bbn run {name}` first")
    with np.load(npz, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(side.read_text()) if side.is_file() else {}
    return arrays, meta
