"""The paper's three experiments as plain data, and their data files.

An experiment is an `ExperimentConfig` (frozen, hashable into a cache key); `run`
computes it with the one run loop and writes ``<out>/<name>.npz`` (arrays shaped
(agent, run, step)) plus ``<out>/<name>.json`` (the config, its hash, the root seed,
package versions, git commit, wall time, and the content hash of the arrays).  Data
whose sidecar carries the same config hash (which covers the bytes of a world file)
and engine-source hash, and whose arrays reproduce the sidecar's array hash, are
reused instead of recomputed; a result that fails that check is recomputed with a
one-line warning naming the file (`bbn.io.read_result`).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Callable, Literal, Sequence

import numpy as np

from .. import io
from ..agents import ALL_AGENTS, CONVENTIONS, REGISTRY, convention_overrides, implementations, make_config
from ..agents.base import check_run_lengths
from ..world.gridworld import GridConfig
from ..world.mdp import load_world, world_arrays, worlds_arrays
from .runner import RunResult, run_experiment
from ..world.schedules import PeriodicChange, Schedule, SingleChange, Stationary
from ..world.gridworld import MOVES
import hashlib
import shlex

__all__ = [
    "compute",
    "EXPERIMENTS", "ExperimentConfig", "QUICK", "run", "load", "parse_override", "data_paths", "world_path",
    "resolve_world_file", "summary_id", "estimate_memory", "estimate_output_size", "check_memory", "check_resources",
]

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
    world_files: tuple[str, ...] | None = None
    """World ``.npz`` files, one per run: run i uses file ``i mod len(world_files)``. Relative paths
    are relative to the repository root (`bbn.io.ROOT`). A file without a grid layout gets the
    generated grid's layout (its red cells and frame of relative moves) when it has as many states."""
    change_step: int = 900
    """Single change: the step before which the world changes."""
    change_mode: Literal["derange-actions", "swap-states"] = "derange-actions"
    """Single change: how the red cells change (see `bbn.world.schedules.SingleChange`)."""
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
        for name in ("n_runs", "n_steps", "change_step", "period", "eval_every", "seed"):
            v = getattr(self, name)
            lowest = 0 if name == "seed" else 1
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lowest:
                flag = {"n_runs": "--runs", "n_steps": "--steps", "seed": "--seed"}.get(name, name)
                kind = "a non-negative" if name == "seed" else "a positive"
                raise ValueError(f"`{flag}` must be {kind} integer; got {v!r}")
        if self.red is not None and len(set(self.red)) != len(self.red):
            raise ValueError(f"`--red` lists a cell twice; got {','.join(str(c) for c in self.red)}")
        if self.world_file is not None and not str(self.world_file).strip():
            raise ValueError("`--world` must not be empty")
        if self.world_files is not None:
            if not self.world_files or self.world_file is not None or self.world_per_run:
                raise ValueError("`world_files` must be a non-empty list, without `--world` or `--world-per-run`")
            object.__setattr__(self, "world_files", tuple(str(f) for f in self.world_files))
        if self.conventions not in CONVENTIONS:
            raise ValueError(f"`--conventions` must be one of {', '.join(CONVENTIONS)}; got {self.conventions!r}")
        for agent, param, _ in self.overrides:
            if agent not in self.agents:
                raise ValueError(f"`--set {agent}.{param}`: agent {agent!r} is not among --agents")
        for a, c in self.agent_configs():  # validates every override; per-run values: one per run
            try:
                check_run_lengths(c, self.n_runs, REGISTRY[a].agent_cls.SCALAR_ONLY)
            except ValueError as exc:
                raise ValueError(f"agent {a}: {exc}") from None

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

    def source_hash(self, pkg: str | Path | None = None) -> str:
        """The engine hash of this experiment (`bbn.io.source_hash`): the code `compute` can run,
        i.e. the import closure of this module, and the modules of its agents' classes and bandit
        indices (`bbn.agents.implementations`), also when registered from outside the package.
        `pkg`: a copy of the package to hash instead (tests)."""
        code = [o for a, c in self.agent_configs() for o in implementations(a, c)]
        return io.source_hash([__name__], code, pkg)

    def hash(self) -> str:
        """Cache key: SHA-256 of the canonical JSON of `to_dict` (agent defaults included) and,
        with a `world_file` or `world_files`, of the SHA-256 of each file's bytes (its content, not its path)."""
        d = self.to_dict()
        if self.world_file is not None:
            d["world_sha256"] = io.file_sha256(resolve_world_file(self.world_file))
        if self.world_files:
            d["world_files_sha256"] = [io.file_sha256(f if Path(f).is_absolute() else io.ROOT / f, "world_files")
                                       for f in self.world_files]
        return hashlib.sha256(io.canonical_json(d).encode()).hexdigest()[:16]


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
        kind = {"int": "an integer", "float": "a number", "bool": "true or false", "tuple": "comma-separated integers",
                "NoneType": "a number or none"}.get(type(default).__name__, type(default).__name__)
        raise ValueError(f"`--set {key}`: expected {kind} (one value for every run), got {raw!r}") from None
    return agent, param, value


def data_paths(name: str, out: Path) -> tuple[Path, Path]:
    return Path(out) / f"{name}.npz", Path(out) / f"{name}.json"


def world_path(name: str, out: Path) -> Path:
    """``<out>/<name>.world.npz``: the world(s) the data of `name` were computed on, written beside
    them (`bbn.world.mdp.save_world`, or `save_worlds` with one world per run), so any result can be
    rerun from its own files: ``--world <name>.world.npz``, or ``load_world(path, run=i)``."""
    return Path(out) / f"{name}.world.npz"


def resolve_world_file(path: str) -> Path:
    """A world file as given; a relative path that does not exist from the working directory is
    read from the repository root (so configs can name ``data/external/...`` portably)."""
    p = Path(path)
    if not p.is_absolute() and not p.exists() and (io.ROOT / p).exists():
        return io.ROOT / p
    return p


def summary_id(summarise: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]] | None) -> str | None:
    """What a summarised result records of the function that reduced its arrays: its name and the
    engine hash of its module (`bbn.io.source_hash`: with its import closure, so an edit of the
    metrics invalidates the stored summaries, and a docstring edit does not)."""
    if summarise is None:
        return None
    return f"{summarise.__module__}.{summarise.__qualname__}:{io.source_hash([], [summarise])[:16]}"


def _cached(cfg: ExperimentConfig, out: Path, summarise: Callable | None = None, *, warn: bool = True) -> bool:
    """Whether `out` holds a verified result of `cfg` (a damaged one: False, and a warning that it
    will be recomputed unless `warn` is false, for a caller that only checks)."""
    expect = {"config_hash": cfg.hash(), "source_hash": cfg.source_hash(), "summary": summary_id(summarise)}
    return io.verified(*data_paths(cfg.name, out), expect, warn_damaged=warn) is not None


def _shape(cfg: ExperimentConfig) -> tuple[int, int]:
    """(states, actions) of the experiment's world."""
    if cfg.world_file:
        w = load_world(cfg.world_file)
        return w.n_states, w.n_actions

    g = GridConfig()
    return g.shape[0] * g.shape[1], len(MOVES)


#: Arrays of shape (runs, S, A, S) alive at once while one agent runs (true model, its copy,
#: the sampler's cumulative sums, counts, learned model, planning or discounted model and
#: temporaries), the basis of `estimate_memory`.
_MODEL_COPIES = 8


def estimate_output_size(cfg: ExperimentConfig) -> int:
    """Bytes of the recorded arrays (agent, run, step): an upper bound of the ``.npz``."""
    n_a, R, T = len(cfg.agents), cfg.n_runs, cfg.n_steps
    return 8 * n_a * R * (3 * T + T // cfg.eval_every) + 4096


def estimate_memory(cfg: ExperimentConfig, n_states: int | None = None, n_actions: int | None = None) -> int:
    """Bytes a run of `cfg` allocates: the recorded arrays, plus for one agent at a time its
    runs x states x actions x states model arrays and its random draws (runs x steps x actions)."""
    S, A = (n_states, n_actions) if n_states is not None else _shape(cfg)
    R, T = cfg.n_runs, cfg.n_steps
    per_agent = []
    for _, c in cfg.agent_configs():
        window = int(np.max(getattr(c, "k", 0)))  # zeta agents: a ring buffer of the last k samples per pair
        per_agent.append(8 * (_MODEL_COPIES * R * S * A * S + R * S * A * window + R * T * (1 + A)))
    return estimate_output_size(cfg) + max(per_agent)


def check_memory(cfg: ExperimentConfig) -> None:
    """`estimate_memory` against `bbn.io.available_memory` (ValueError, one line with the estimate)."""
    io.check_memory(estimate_memory(cfg), f"{cfg.n_runs} runs x {cfg.n_steps} steps of {len(cfg.agents)} agent(s)",
                    "use fewer --runs, --steps or --agents")


def check_resources(cfg: ExperimentConfig, out: Path) -> None:
    """Before any work: `check_memory`, and room in `out` for the data file (ValueError, one line)."""
    check_memory(cfg)
    io.check_room(Path(out), estimate_output_size(cfg))


def compute(
    cfg: ExperimentConfig, *, progress: bool | None = None, runs: Sequence[int] | None = None,
) -> tuple[RunResult, float]:
    """The one way to compute a configuration: its world(s), schedule and agents through
    `bbn.engine.runner.run_experiment`.  Returns the result and its wall time in seconds
    (`run` writes it with its cache, `bbn.analysis.sweeps.run_cell` reduces it to metrics).

    `runs`: explicit run indices, one per run of the batch (``cfg.n_runs`` of them; default
    ``0..n_runs-1``).  An index may repeat: a batched sweep (`bbn.analysis.sweeps`) holds cells
    x runs, run indices ``0..R-1`` per cell and the swept fields as per-run values; each run's
    numbers depend only on (root seed, agent, run index, its parameters)."""
    if runs is not None and len(runs) != cfg.n_runs:
        raise ValueError(f"`runs` must hold one run index per run ({cfg.n_runs}); got {len(runs)}")
    world = load_world(resolve_world_file(cfg.world_file)) if cfg.world_file else None
    grid = GridConfig(red=None if cfg.red is None else tuple(cfg.red))
    worlds = None
    if cfg.world_files:
        worlds = [load_world(f if Path(f).is_absolute() else io.ROOT / f) for f in cfg.world_files]
        worlds = [replace(w, layout=grid.layout) if w.layout is None and w.n_states == grid.layout.n_states
                  else w for w in worlds]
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
        worlds=worlds,
        runs=runs,
    )
    wall = time.perf_counter() - t0
    return res, wall


def run(
    cfg: ExperimentConfig, out: Path = io.DATA_DIR, *, force: bool = False, progress: bool | None = None,
    summarise: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]] | None = None,
) -> tuple[Path, bool]:
    """Compute `cfg` (unless cached) and write its data file and sidecar.

    `summarise`: keep ``summarise(arrays)`` instead of the per-step arrays (a derived study that
    needs only per-run metrics, e.g. `bbn.analysis.claims.summarise`); the sidecar records it (`summary_id`)
    and a cached file is reused only by a call with the same function and source.
    Returns the path of the ``.npz`` and whether it was computed (False: reused).
    """
    out = io.check_writable(Path(out))
    npz, side = data_paths(cfg.name, out)
    if not force and _cached(cfg, out, summarise):
        return npz, False
    check_resources(cfg, out)
    config_hash = cfg.hash()  # before reading the world: a world rewritten meanwhile is caught below
    res, wall = compute(cfg, progress=progress)
    if cfg.world_file and cfg.hash() != config_hash:
        raise ValueError(f"`--world` {cfg.world_file} changed while the experiment ran: nothing was written")
    arrays = res.arrays() if summarise is None else summarise(res.arrays())
    meta = {
        "experiment": cfg.name,
        "config": cfg.to_dict(),
        "config_hash": config_hash,
        "source_hash": cfg.source_hash(),
        "root_seed": cfg.seed,
        "world": cfg.world_file or (f"run i on world_files[i mod {len(cfg.world_files)}]" if cfg.world_files else None)
        or ("generated per run" if cfg.world_per_run else "generated, shared by all runs"),
        "world_sha256": io.file_sha256(resolve_world_file(cfg.world_file)) if cfg.world_file else None,
        "world_draws": res.meta["world_draws"],
        "arrays": {k: list(v.shape) for k, v in arrays.items()},
        "array_layout": (f"per-run metrics (agent, run) of {summary_id(summarise).split(':')[0]}" if summarise else
                         "(agent, run, step); policy_value_error: (agent, run, eval), measured after eval_steps"),
        "summary": summary_id(summarise),
        **io.provenance(),  # versions, git_commit, code_dirty, platform
        "wall_time_s": round(wall, 3),
    }
    # the world(s) beside the data, in the same verified unit: rerun with --world FILE (one shared
    # world), or load_world(FILE, run=i) for one world per run
    worlds = res.meta["worlds"]
    per_run = cfg.world_per_run or bool(cfg.world_files)
    meta["world_saved"] = world_path(cfg.name, out).name
    io.write_result(npz, side, arrays, meta, extra={meta["world_saved"]: (
        worlds_arrays(worlds, res.runs) if per_run else world_arrays(worlds[0]))})
    return npz, True


def load(name: str, out: Path = io.DATA_DIR) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Verified arrays and sidecar of experiment `name` in `out` (`bbn.io.read_result`).

    Raises ValueError naming the file and the remedy when the data or the sidecar are
    missing, or the arrays do not reproduce the sidecar's array hash.
    """
    npz, side = data_paths(name, out)
    if Path(out).resolve() == io.DATA_DIR.resolve():  # the committed data: only the data steps write them
        make = remake = "`python -m bbn data experiments` (or `make data`)"
    else:  # paths quoted for a shell
        make = f"`python -m bbn run {name} --out {shlex.quote(str(out))}`"
        remake = f"`python -m bbn run {name} --out {shlex.quote(str(out))} --force` with the options that made it"
    try:
        return io.read_result(npz, side)
    except io.MissingResult as exc:
        raise ValueError(f"no data for `{name}`: {exc}; run {make} (or the notebook that writes it) first") from None
    except io.DamagedResult as exc:
        raise ValueError(f"{exc}; recompute it with {remake} (or rerun the notebook that writes it)") from None
