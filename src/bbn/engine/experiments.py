"""The paper's three experiments, computed, and their data files.

An experiment is an `ExperimentConfig` (`bbn.engine.config`: frozen, hashable into a cache
key, the one source of the experiment defaults; re-exported here); `run`
computes it with the one run loop and writes ``<out>/<name>.npz`` (arrays shaped
(agent, run, step)) plus ``<out>/<name>.json`` (the config, its hash, the root seed,
package versions, git commit, wall time, and the content hash of the arrays).  Data
whose sidecar carries the same config hash (which covers the bytes of a world file)
and engine-source hash, and whose arrays reproduce the sidecar's array hash, are
reused instead of recomputed; a result that fails that check is recomputed with a
one-line warning naming the file (`bbn.io.read_result`).
"""

from __future__ import annotations

import shlex
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence, cast

import numpy as np

from .. import io
from ..world.gridworld import MOVES, GridConfig
from ..world.mdp import load_world, world_arrays, worlds_arrays
from .config import ExperimentConfig, resolve_world_file, resolve_world_files_entry
from .runner import RunResult, RunSpec, run_experiment

__all__ = [
    "compute",
    "run",
    "load",
    "config_from_meta",
    "current_config",
    "data_paths",
    "world_path",
    "summary_id",
    "estimate_memory",
    "estimate_output_size",
    "check_memory",
    "check_resources",
]


def data_paths(name: str, out: Path) -> tuple[Path, Path]:
    return Path(out) / f"{name}.npz", Path(out) / f"{name}.json"


def world_path(name: str, out: Path) -> Path:
    """``<out>/<name>.world.npz``: the world(s) the data of `name` were computed on, written beside
    them (`bbn.world.mdp.save_world`, or `save_worlds` with one world per run), so any result can be
    rerun from its own files: ``--world <name>.world.npz``, or ``load_world(path, run=i)``."""
    return Path(out) / f"{name}.world.npz"


def summary_id(summarise: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]] | None) -> str | None:
    """What a summarised result records of the function that reduced its arrays: its name and the
    engine hash of its module (`bbn.io.source_hash`: with its import closure, so an edit of the
    metrics invalidates the stored summaries, and a docstring edit does not)."""
    if summarise is None:
        return None
    fn = getattr(summarise, "function", summarise)  # a callable object names its function and a label
    label = getattr(summarise, "label", f"{fn.__module__}.{fn.__qualname__}")
    return f"{label}:{io.source_hash([], [fn])[:16]}"


def experiment_cached(
    cfg: ExperimentConfig, out: Path, summarise: Callable | None = None, *, warn: bool = True
) -> bool:
    """Whether `out` holds a verified result of `cfg` (a damaged one: False, and a warning that it
    will be recomputed unless `warn` is false, for a caller that only checks)."""
    expect = {"config_hash": cfg.hash(), "source_hash": cfg.source_hash(), "summary": summary_id(summarise)}
    return io.verified(*data_paths(cfg.name, out), expect, warn_damaged=warn) is not None


def world_shape(cfg: ExperimentConfig) -> tuple[int, int]:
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
    S, A = cast(tuple[int, int], (n_states, n_actions)) if n_states is not None else world_shape(cfg)  # both or neither
    R, T = cfg.n_runs, cfg.n_steps
    per_agent = []
    for _, c in cfg.agent_configs():
        window = int(np.max(getattr(c, "k", 0)))  # zeta agents: a ring buffer of the last k samples per pair
        per_agent.append(8 * (_MODEL_COPIES * R * S * A * S + R * S * A * window + R * T * (1 + A)))
    return estimate_output_size(cfg) + max(per_agent)


def check_memory(cfg: ExperimentConfig) -> None:
    """`estimate_memory` against `bbn.io.available_memory` (ValueError, one line with the estimate)."""
    io.check_memory(
        estimate_memory(cfg),
        f"{cfg.n_runs} runs x {cfg.n_steps} steps of {len(cfg.agents)} agent(s)",
        "use fewer `n_runs`, `n_steps` or `agents`",
    )


def check_resources(cfg: ExperimentConfig, out: Path) -> None:
    """Before any work: `check_memory`, and room in `out` for the data file (ValueError, one line)."""
    check_memory(cfg)
    io.check_room(Path(out), estimate_output_size(cfg))


def compute(
    cfg: ExperimentConfig,
    *,
    progress: bool | None = None,
    runs: Sequence[int] | np.ndarray | None = None,
    keep_agents: bool = False,
) -> tuple[RunResult, float]:
    """The one way to compute a configuration: its world(s), schedule and agents through
    `bbn.engine.runner.run_experiment`.  Returns the result and its wall time in seconds
    (`run` writes it with its cache, `bbn.analysis.sweeps.run_cell` reduces it to metrics).

    `runs`: explicit run indices, one per run of the batch (``cfg.n_runs`` of them; default
    ``0..n_runs-1``).  An index may repeat: a batched sweep (`bbn.analysis.sweeps`) holds cells
    x runs, run indices ``0..R-1`` per cell and the swept fields as per-run values; each run's
    numbers depend only on (root seed, agent, run index, its parameters).  `keep_agents`: the final
    agents in ``meta["final"]`` (`bbn.engine.runner.RunSpec.keep_agents`)."""
    if runs is not None and len(runs) != cfg.n_runs:
        raise ValueError(f"`runs` must hold one run index per run (`n_runs` {cfg.n_runs}); got {len(runs)}")
    world = load_world(resolve_world_file(cfg.world_file)) if cfg.world_file else None
    grid = GridConfig(red=None if cfg.red is None else tuple(cfg.red))
    worlds = None
    if cfg.world_files:
        worlds = [load_world(resolve_world_files_entry(f)) for f in cfg.world_files]
        worlds = [
            replace(w, layout=grid.layout) if w.layout is None and w.n_states == grid.layout.n_states else w
            for w in worlds
        ]
    t0 = time.perf_counter()
    spec = RunSpec(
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
        l1_pairs=cfg.l1_pairs,
        keep_agents=keep_agents,
    )
    res = run_experiment(cfg.agent_configs(), spec)
    wall = time.perf_counter() - t0
    return res, wall


def run(
    cfg: ExperimentConfig,
    out: Path | None = None,
    *,
    force: bool = False,
    progress: bool | None = None,
    summarise: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]] | None = None,
    save_worlds: bool = True,
) -> tuple[Path, bool]:
    """Compute `cfg` (unless cached) and write its data file and sidecar.

    `summarise`: keep ``summarise(arrays)`` instead of the per-step arrays (a derived study that
    needs only per-run metrics, e.g. `bbn.analysis.claims.summarise`); the sidecar records it (`summary_id`)
    and a cached file is reused only by a call with the same function and source.
    `save_worlds`: write the world(s) beside the data (`world_path`); a study whose configs name
    their world files (whose bytes the config hash covers) may leave them out.
    `out`: the folder (default: the project's data folder, ``bbn.io.paths().data``, resolved now).
    Returns the path of the ``.npz`` and whether it was computed (False: reused).
    """
    out = io.check_writable(io.paths().data if out is None else Path(out), "out")
    npz, side = data_paths(cfg.name, out)
    # a result written without its worlds is not reused by a call that wants them beside it
    if (
        not force
        and experiment_cached(cfg, out, summarise)
        and (not save_worlds or world_path(cfg.name, out).is_file())
    ):
        return npz, False
    check_resources(cfg, out)
    config_hash = cfg.hash()  # before reading the world: a world rewritten meanwhile is caught below
    cpu = time.process_time()
    res, wall = compute(cfg, progress=progress)
    cpu = time.process_time() - cpu  # beside the wall time: the machine may be shared
    if (cfg.world_file or cfg.world_files) and cfg.hash() != config_hash:
        which = f"`world_file` {cfg.world_file}" if cfg.world_file else "a file of `world_files`"
        raise ValueError(f"{which} changed while the experiment ran: nothing was written")
    arrays = res.arrays() if summarise is None else summarise(res.arrays())
    meta = {
        "experiment": cfg.name,
        "config": cfg.to_dict(),
        "config_hash": config_hash,
        "source_hash": cfg.source_hash(),
        "root_seed": cfg.seed,
        "world": cfg.world_file
        or (f"run i on world_files[i mod {len(cfg.world_files)}]" if cfg.world_files else None)
        or ("generated per run" if cfg.world_per_run else "generated, shared by all runs"),
        "world_sha256": io.file_sha256(resolve_world_file(cfg.world_file)) if cfg.world_file else None,
        "world_draws": res.meta["world_draws"],
        "arrays": {k: list(v.shape) for k, v in arrays.items()},
        "array_layout": (
            f"per-run metrics (agent, run) of {cast(str, summary_id(summarise)).split(':')[0]}"
            if summarise
            else "(agent, run, step); policy_value_error: (agent, run, eval), measured after eval_steps"
        ),
        "summary": summary_id(summarise),
        **io.provenance(),  # versions, git_commit, code_dirty, platform
        "wall_time_s": round(wall, 3),
        "cpu_time_s": round(cpu, 3),
    }
    if not save_worlds:
        io.write_result(npz, side, arrays, {**meta, "world_saved": None})
        return npz, True
    # the world(s) beside the data, in the same verified unit: rerun with --world FILE (one shared
    # world), or load_world(FILE, run=i) for one world per run
    worlds = res.meta["worlds"]
    per_run = cfg.world_per_run or bool(cfg.world_files)
    meta["world_saved"] = world_path(cfg.name, out).name
    io.write_result(
        npz,
        side,
        arrays,
        meta,
        extra={meta["world_saved"]: (worlds_arrays(worlds, res.runs) if per_run else world_arrays(worlds[0]))},
    )
    return npz, True


def config_from_meta(meta: Mapping[str, Any]) -> ExperimentConfig:
    """The `ExperimentConfig` recorded in a sidecar (checked against its config hash)."""
    d = dict(meta.get("config") or {})
    if not d:
        raise ValueError("`meta` has no 'config': the default data have no sidecar")
    d.pop("agent_configs", None)
    d["agents"] = tuple(d["agents"])
    d["red"] = None if d.get("red") is None else tuple(d["red"])
    d["overrides"] = tuple(tuple(o) for o in d.get("overrides", ()))
    cfg = ExperimentConfig(**d)
    if meta.get("config_hash") not in (None, cfg.hash()):
        raise ValueError(f"sidecar of {cfg.name}: its config does not reproduce its config hash")
    return cfg


def current_config(name: str, out: Path, before: str) -> ExperimentConfig:
    """The config of the verified data of experiment `name` in `out` (`load`), which a derived study
    (`before`, e.g. "the C map") builds on: ValueError naming the remedy when this version of the
    engine did not make them."""
    _, meta = load(name, Path(out))
    cfg = config_from_meta(meta)
    if meta.get("source_hash") != cfg.source_hash():
        raise ValueError(
            f"the default data of {name} in {out} were made by another version of the engine: "
            f"rerun `python -m bbn data experiments` before {before}"
        )
    return cfg


def load(name: str, out: Path | None = None) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Verified arrays and sidecar of experiment `name` in `out` (`bbn.io.read_result`; default:
    the project's data folder, ``bbn.io.paths().data``, resolved now).

    Raises ValueError naming the file and the remedy when the data or the sidecar are
    missing, or the arrays do not reproduce the sidecar's array hash.
    """
    data = io.paths().data
    out = data if out is None else Path(out)
    npz, side = data_paths(name, out)
    if out.resolve() == data.resolve():  # the committed data: only the data steps write them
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
