"""What an experiment is, as plain data: `ExperimentConfig`, the one source of every
experiment default.

Its fields, their defaults and their docstrings are the config, its documentation and the
command line at once (`config_fields`: ``python -m bbn run`` builds its options from them,
so a default is written here and nowhere else).  `SETTINGS` maps each of the paper's
settings to the builder of its change schedule.  Errors name the field (``n_steps``,
``world_file``, ...); the command line maps fields to its flags.  The module loads no heavy
library (the CLI parser reads it).
"""

from __future__ import annotations

import ast
import hashlib
import inspect
import textwrap
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any, Callable, Literal, cast, get_type_hints

import numpy as np

from .. import io
from ..agents import ALL_AGENTS, CONVENTIONS, REGISTRY, convention_overrides, implementations, make_config
from ..agents.base import check_run_lengths
from ..world.schedules import PeriodicChange, Schedule, SingleChange, Stationary

__all__ = [
    "EXPERIMENTS",
    "SETTINGS",
    "ExperimentConfig",
    "QUICK",
    "config_fields",
    "parse_override",
    "resolve_world_file",
    "ENGINE_MODULE",
]

#: The module whose import closure is the engine hash of an experiment (`ExperimentConfig.source_hash`):
#: the code `bbn.engine.experiments.compute` can run.
ENGINE_MODULE = "bbn.engine.experiments"


def _stationary(cfg: "ExperimentConfig") -> Schedule:
    """Setting i: the world never changes."""
    return Stationary()


def _single_change(cfg: "ExperimentConfig") -> Schedule:
    """Setting ii: one change before step `change_step`, of the `red` cells, as `change_mode` says."""
    cells = None if cfg.red is None else tuple(cfg.red)
    return SingleChange(step=cfg.change_step, mode=cfg.change_mode, cells=cells, frame=cfg.change_frame)


def _periodic_change(cfg: "ExperimentConfig") -> Schedule:
    """Setting iii: two `red` cells swapped every `period` steps, in the frame `change_frame`."""
    return PeriodicChange(period=cfg.period, cells=None if cfg.red is None else tuple(cfg.red), frame=cfg.change_frame)


#: The paper's three settings: experiment name -> the builder of its change schedule.
SETTINGS: dict[str, Callable[["ExperimentConfig"], Schedule]] = {
    "stationary": _stationary,
    "single-change": _single_change,
    "periodic-change": _periodic_change,
}
EXPERIMENTS = tuple(SETTINGS)

#: The quick preset (tests and smoke runs): few runs and steps, changes moved inside the run.
QUICK: dict[str, Any] = {"n_runs": 3, "n_steps": 300, "change_step": 150, "period": 100}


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
    are relative to the project root (`bbn.io.paths`). A file without a grid layout gets the
    generated grid's layout (its red cells and frame of relative moves) when it has as many states."""
    change_step: int = 900
    """Single change: the step before which the world changes."""
    change_mode: Literal["derange-actions", "swap-states"] = "derange-actions"
    """Single change: how the red cells change (see `bbn.world.schedules.SingleChange`)."""
    period: int = 200
    """Periodic change: steps between two swaps."""
    change_frame: Literal["absolute", "relative"] = "absolute"
    """How a swap moves a cell's transition distributions to another cell (periodic change, and the single
    change's swap-states): "absolute" whole, "relative" in the frame of relative moves (see
    `bbn.world.schedules`)."""
    red: tuple[int, ...] | None = None
    """Cells the changes touch (None: the gray cells)."""
    eval_every: int = 10
    """Steps between two measurements of the policy value error."""
    l1_pairs: Literal["all", "visited"] = "all"
    """Pairs the average L1 transition error is taken over: "all" (an unvisited pair counts with the
    uniform model) or "visited" (the pairs the agent has tried; 0 before any)."""
    overrides: tuple[tuple[str, str, Any], ...] = ()
    """(agent, parameter, value) settings applied on top of the agent defaults."""
    conventions: str = "default"
    """Named convention profile (`bbn.agents.CONVENTIONS`): "default" or "re23" (the independent
    replication's conventions).  Applied on top of the agent defaults, under `overrides`."""

    def __post_init__(self) -> None:
        if self.name not in SETTINGS:
            raise ValueError(f"`experiment` must be one of {', '.join(EXPERIMENTS)}; got {self.name!r}")
        for a in self.agents:
            if a not in REGISTRY:
                raise ValueError(f"`agents`: unknown agent {a!r} (known: {', '.join(REGISTRY)})")
        if len(set(self.agents)) != len(self.agents):
            raise ValueError("`agents` lists an agent twice")
        for name in ("n_runs", "n_steps", "change_step", "period", "eval_every", "seed"):
            v = getattr(self, name)
            lowest = 0 if name == "seed" else 1
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lowest:
                kind = "a non-negative" if name == "seed" else "a positive"
                raise ValueError(f"`{name}` must be {kind} integer; got {v!r}")
        if self.red is not None and len(set(self.red)) != len(self.red):
            raise ValueError(f"`red` lists a cell twice; got {','.join(str(c) for c in self.red)}")
        if self.world_file is not None and not str(self.world_file).strip():
            raise ValueError("`world_file` must not be empty")
        if self.world_file is not None and self.world_per_run:
            raise ValueError("`world_per_run` cannot be combined with a given `world_file`")
        if self.world_files is not None:
            if not self.world_files or self.world_file is not None or self.world_per_run:
                raise ValueError("`world_files` must be a non-empty list, without `world_file` or `world_per_run`")
            object.__setattr__(self, "world_files", tuple(str(f) for f in self.world_files))
        if self.conventions not in CONVENTIONS:
            raise ValueError(f"`conventions` must be one of {', '.join(CONVENTIONS)}; got {self.conventions!r}")
        for agent, param, _ in self.overrides:
            if agent not in self.agents:
                raise ValueError(f"`overrides {agent}.{param}`: agent {agent!r} is not among `agents`")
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
        """The change schedule of the setting (`SETTINGS`)."""
        return SETTINGS[self.name](self)

    def quick(self) -> "ExperimentConfig":
        """The same experiment in the quick preset (`QUICK`)."""
        return replace(self, **QUICK)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["agent_configs"] = {a: asdict(c) for a, c in self.agent_configs()}
        return d

    def source_hash(self, pkg: str | Path | None = None) -> str:
        """The engine hash of this experiment (`bbn.io.source_hash`): the code `compute` can run,
        i.e. the import closure of `ENGINE_MODULE`, and the modules of its agents' classes and bandit
        indices (`bbn.agents.implementations`), also when registered from outside the package.
        `pkg`: a copy of the package to hash instead (tests)."""
        code = [o for a, c in self.agent_configs() for o in implementations(a, c)]
        return io.source_hash([ENGINE_MODULE], code, pkg)

    def hash(self) -> str:
        """Cache key: SHA-256 of the canonical JSON of `to_dict` (agent defaults included) and,
        with a `world_file` or `world_files`, of the SHA-256 of each file's bytes (its content, not its path)."""
        d = self.to_dict()
        if self.world_file is not None:
            d["world_sha256"] = io.file_sha256(resolve_world_file(self.world_file))
        if self.world_files:
            d["world_files_sha256"] = [
                io.file_sha256(resolve_world_files_entry(f), "world_files") for f in self.world_files
            ]
        return hashlib.sha256(io.canonical_json(d).encode()).hexdigest()[:16]


def config_fields(cls: type = ExperimentConfig) -> list[tuple[str, Any, Any, str]]:
    """(name, type, default, docstring) of each field of the dataclass `cls`, in order: the type
    resolved (`typing.get_type_hints`), the default `dataclasses.MISSING` for a required field,
    and the docstring below the field, on one line (read from the source with `ast`)."""
    hints = get_type_hints(cls)
    body = cast(ast.ClassDef, ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0]).body
    docs = {}
    for node, after in zip(body, body[1:]):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(after, ast.Expr)
            and isinstance(after.value, ast.Constant)
            and isinstance(after.value.value, str)
        ):
            docs[node.target.id] = " ".join(after.value.value.split())
    return [(f.name, hints[f.name], f.default, docs.get(f.name, "")) for f in fields(cls)]


def parse_override(text: str, agents: tuple[str, ...]) -> tuple[str, str, Any]:
    """Parse ``AGENT.PARAM=VALUE`` into a typed (agent, param, value) (ValueError naming `overrides`)."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ValueError(f"`overrides` expects AGENT.PARAM=VALUE; got {text!r}")
    key, raw = text.split("=", 1)
    agent, param = key.split(".", 1)
    if agent not in REGISTRY:
        raise ValueError(f"`overrides {key}`: unknown agent {agent!r}")
    known = {f.name: f for f in fields(REGISTRY[agent].config_cls)}
    if param not in known:
        raise ValueError(f"`overrides {key}`: {agent} has no parameter {param!r} (known: {', '.join(sorted(known))})")
    default = known[param].default
    try:
        if default is None:  # an optional number (e.g. rmax.m_noisy): "none" or a float
            value: Any = None if raw.lower() == "none" else float(raw)
        elif isinstance(default, tuple):  # cell indices, comma-separated (e.g. rmax.noisy_cells)
            value = tuple(int(c) for c in raw.split(",") if c.strip())
        elif isinstance(default, bool):
            if raw.lower() not in ("true", "false", "1", "0"):
                raise ValueError
            value = raw.lower() in ("true", "1")
        elif isinstance(default, int):
            value = int(raw)
        elif isinstance(default, float):
            value = float(raw)
        else:
            value = raw
    except ValueError:
        kind = {
            "int": "an integer",
            "float": "a number",
            "bool": "true or false",
            "tuple": "comma-separated integers",
            "NoneType": "a number or none",
        }.get(type(default).__name__, type(default).__name__)
        raise ValueError(f"`overrides {key}`: expected {kind} (one value for every run), got {raw!r}") from None
    return agent, param, value


def resolve_world_file(path: str) -> Path:
    """A world file as given; a relative path that does not exist from the working directory is
    read from the project root (so configs can name ``data/external/...`` portably)."""
    p = Path(path)
    if not p.is_absolute() and not p.exists():
        root = io.paths().root
        if (root / p).exists():
            return root / p
    return p


def resolve_world_files_entry(path: str) -> Path:
    """One of `world_files`: an absolute path as given, a relative one under the project root."""
    return Path(path) if Path(path).is_absolute() else io.paths().root / path
