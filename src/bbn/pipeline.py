"""The data steps: every dataset a notebook reads, computed through the cache before any notebook.

``python -m bbn data [STEP ...] [--quick] [--out DIR] [--force] [--jobs N]`` (``make data``)
runs the steps below in order; ``make figures`` runs it first, then the notebooks, which
only load, analyse and plot.  A notebook run on its own still computes *its own* step
through the same cache (`ensure`), and raises a clear error naming the command when it
needs another step's data that is missing (`require`): no notebook computes another
notebook's data, and no computation can meet a notebook's cell timeout in ``make figures``.

Every step is cached: a result is reused when its sidecar records the same config hash
and engine-source hash (`bbn.io.source_hash`), and recomputed otherwise.

======================  =====================================================  ==========
step                    what it writes (under the data folder)                  notebook
======================  =====================================================  ==========
``census``              ``world_census.json``: share of generated worlds with   00
                        the figure's optimal path
``experiments``         ``<setting>.npz``: the paper's three experiments        01-04
``kl-ucb``              ``kl-ucb/<setting>.npz`` and ``kl-ucb/speed.json``      05
``sweeps``              ``sweeps/*.npz``: hyper-parameter sweeps                06 (04: C8)
``scaling``             ``scaling.npz``: time per agent-step against states     07
``sensitivity``         ``sensitivity/<alternative>/*.npz``                     08
``c-map``               ``c-map/C-<value>/*.npz``: BBN at every C of the grid   08
``crossval``            ``crossval/<variant>/*.npz``: the baselines against     09
                        the independent replication's code
======================  =====================================================  ==========
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from . import io
from scipy import stats
import hashlib
import pandas as pd

__all__ = ["STEPS", "Step", "QUICK_ROOT", "default_data_dir", "ensure", "require", "run_steps",
           "CensusConfig", "world_census", "ScalingConfig", "run_scaling", "load_scaling", "scaling_tables",
           "KLUCB_AGENTS", "main"]

#: Where quick runs go when no folder is given (``build/`` is not committed).
QUICK_ROOT = io.QUICK_ROOT


def default_data_dir(quick: bool) -> Path:
    """The project's ``data/``, or ``build/quick/data`` for the quick preset (quick numbers
    never overwrite the committed ones)."""
    return QUICK_ROOT / "data" if quick else io.DATA_DIR


# --- small cached results (JSON sidecar + arrays) --------------------------------------------------
def _config_hash(cfg: Any) -> str:
    return hashlib.sha256(io.canonical_json(asdict(cfg)).encode()).hexdigest()[:16]


def _content_hash(obj: dict[str, Any]) -> str:
    body = {k: v for k, v in obj.items() if k != "content_sha256"}
    return hashlib.sha256(io.canonical_json(body).encode()).hexdigest()


def _fresh(side: Path, cfg: Any) -> dict[str, Any] | None:
    """The JSON result's content when it is intact (its recorded content hash matches) and records
    `cfg`'s hash and the current engine; else None (a damaged file also gets a one-line warning)."""
    try:
        meta = json.loads(side.read_text())
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        io.warn(f"{side} is not readable JSON: recomputing it")
        return None
    if not isinstance(meta, dict) or meta.get("content_sha256") != _content_hash(meta):
        io.warn(f"{side} does not match its content hash (damaged or edited): recomputing it")
        return None
    if meta.get("config_hash") != _config_hash(cfg) or meta.get("source_hash") != io.source_hash():
        return None
    return meta


def _meta(cfg: Any, wall: float, **extra: Any) -> dict[str, Any]:
    return {"config": asdict(cfg), "config_hash": _config_hash(cfg), "source_hash": io.source_hash(),
            "versions": io.package_versions(), "git_commit": io.git_commit(), "wall_time_s": round(wall, 3),
            **extra}


def _write_json(path: Path, obj: dict[str, Any]) -> None:
    """Write a JSON result with the SHA-256 of its own content (checked by `_fresh` on reuse)."""
    obj = json.loads(json.dumps(obj, default=str))  # the values as they will be read back
    io.atomic_write_text(path, json.dumps({**obj, "content_sha256": _content_hash(obj)}, indent=2, sort_keys=True)
                         + "\n")


# --- census ----------------------------------------------------------------------------------------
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
    from .world.gridworld import GridConfig, follows_path, make_gridworld
    from .world.mdp import expected_reward, value_iteration

    raw = GridConfig(require_path=False)
    rng = np.random.default_rng(cfg.seed)
    worlds = [make_gridworld(rng, raw)[0] for _ in range(cfg.n_worlds)]
    P = np.stack([w.P for w in worlds])  # (worlds, S, A, S); every world has the same rewards
    Q, _ = value_iteration(expected_reward(P, worlds[0].R), P, raw.gamma, tol=1e-10)  # batched over worlds
    on_path = int(sum(follows_path(q, raw.path, raw.shape) for q in Q))
    ci = stats.binomtest(on_path, cfg.n_worlds).proportion_ci(confidence_level=0.95, method="wilson")
    return {"n_worlds": cfg.n_worlds, "n_on_path": on_path, "fraction": on_path / cfg.n_worlds,
            "ci95_wilson": [ci.low, ci.high], "seed": cfg.seed, "gamma": raw.gamma, "penalty": raw.penalty,
            "path": list(raw.path),
            "reference": "Chartouny, Nadal & Khamassi (ReScience C, 2024): 24.7% of 5000 worlds"}


def _census(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None) -> str:
    cfg = CensusConfig(n_worlds=200 if quick else 2000)
    path = data_dir / "world_census.json"
    if not force and _fresh(path, cfg) is not None:
        return f"up to date: {path}"
    t0 = time.perf_counter()
    census = world_census(cfg)
    _write_json(path, {**census, **_meta(cfg, time.perf_counter() - t0)})
    return f"wrote {path} ({census['n_on_path']} of {cfg.n_worlds} worlds on the path)"


# --- experiments and KL-UCB ------------------------------------------------------------------------
#: The agents of the KL-UCB comparison: each KL-UCB variant next to its UCB original.
KLUCB_AGENTS = ("bbn", "bbn-klucb", "bbn-ns", "bbn-ns-klucb")


def _experiments(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None,
                 agents: tuple[str, ...] | None = None, names: Sequence[str] | None = None) -> str:
    from .engine.experiments import EXPERIMENTS, ExperimentConfig, run

    done = []
    for name in names or EXPERIMENTS:
        cfg = ExperimentConfig(name) if agents is None else ExperimentConfig(name, agents=agents)
        cfg = cfg.quick() if quick else cfg
        path, computed = run(cfg, data_dir, force=force, progress=progress)
        done.append(f"{'wrote' if computed else 'up to date:'} {path}")
    return "; ".join(done)


def _klucb(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None) -> str:
    text = _experiments(data_dir / "kl-ucb", quick, force, jobs, progress, agents=KLUCB_AGENTS)
    return text + "; " + _klucb_speed(data_dir / "kl-ucb", quick, force)


@dataclass(frozen=True)
class SpeedConfig:
    """Agent-steps per second of the KL-UCB agents and their UCB originals (a timing)."""

    agents: tuple[str, ...] = KLUCB_AGENTS
    n_runs: int = 20
    n_steps: int = 3000
    repeat: int = 3


def _klucb_speed(out: Path, quick: bool, force: bool) -> str:
    from .report.bench import agent_steps_per_second

    cfg = SpeedConfig(n_steps=100, repeat=1) if quick else SpeedConfig()
    path = out / "speed.json"
    if not force and _fresh(path, cfg) is not None:
        return f"up to date: {path}"
    t0 = time.perf_counter()
    speed = {a: agent_steps_per_second(a, cfg.n_runs, cfg.n_steps, cfg.repeat) for a in cfg.agents}
    _write_json(path, {"agent_steps_per_second": speed, "machine": _machine(),
                       **_meta(cfg, time.perf_counter() - t0)})
    return f"wrote {path}"


# --- sweeps and sensitivity ------------------------------------------------------------------------
def _sweeps(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None) -> str:
    from .analysis.sweeps import default_sweeps, run_sweeps

    results = run_sweeps(default_sweeps(quick), data_dir, jobs=1 if quick else jobs, force=force,
                         progress=progress)
    n = sum(r.computed for r in results)
    return f"{len(results)} sweeps in {data_dir / 'sweeps'} ({n} computed now)"


def _sensitivity(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None) -> str:
    from .analysis.sensitivity import run_alternatives

    require("experiments", data_dir, quick=quick)
    table = run_alternatives(data_dir, n_jobs=1 if quick else max(jobs, 1), force=force, progress=progress)
    return f"{len(table)} experiments in {data_dir / 'sensitivity'} ({int(table['computed'].sum())} computed now)"


def _c_map(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None) -> str:
    from .analysis.sensitivity import compute_c_map

    require("experiments", data_dir, quick=quick)
    table = compute_c_map(data_dir, quick=quick, n_jobs=1 if quick else max(jobs, 1), force=force, progress=progress)
    return f"{len(table)} experiments in {data_dir / 'c-map'} ({int(table['computed'].sum())} computed now)"


def _crossval(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None) -> str:
    from .analysis.crossval import compute

    table = compute(data_dir / "crossval", quick=quick)
    verdicts = table.loc["re23", "verdict"]
    return (f"{data_dir / 'crossval'}: under the re23 profile {int((verdicts == 'agrees').sum())} of "
            f"{len(verdicts)} baselines agree with the replication's code")


# --- scaling ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ScalingConfig:
    """The scaling study: wall time per agent-step against the number of states (a timing).

    The timings are cached by this config and the engine's source like every result, so a
    rerun reuses them; ``--force`` measures them again.
    """

    sides: tuple[int, ...] = (5, 10, 20, 40, 70, 100, 200)
    """Grid sides: S = side**2 states."""
    runs: tuple[int, ...] = (1, 20)
    """Batch sizes timed."""
    repeats: int = 3
    """Timings per point (the figure shows each and their median)."""
    slot_max: tuple[tuple[int, int], ...] = ((1, 40_000), (20, 1_600))
    """(runs, largest S) of the successor-slot agents."""
    dense_max: tuple[tuple[int, int], ...] = ((1, 400), (20, 400))
    """(runs, largest S) of the dense BBN agent (its cost grows as S**2)."""
    bbn_steps: tuple[int, int, float, float] = (100, 1000, 4e6, 1.0)
    """`bbn.engine.scaling.StepRule` (min, max, work, power) of slot BBN."""
    zeta_steps: tuple[int, int, float, float] = (200, 200, float("inf"), 1.0)
    """StepRule of slot zeta-R-Max (its cost depends on how far it has learned: fixed steps)."""
    dense_steps: tuple[int, int, float, float] = (100, 1000, 4e7, 2.0)
    """StepRule of dense BBN."""
    world_seed: int = 0
    seed: int = 0

    @classmethod
    def quick(cls) -> "ScalingConfig":
        return cls(sides=(5, 8, 10), runs=(1, 3), repeats=2, slot_max=((1, 100), (3, 100)),
                   dense_max=((1, 100), (3, 64)), bbn_steps=(50, 50, float("inf"), 1.0),
                   zeta_steps=(50, 50, float("inf"), 1.0), dense_steps=(50, 50, float("inf"), 2.0))

    def series(self):
        from .engine.scaling import Series, StepRule

        return [
            Series("bbn (slot)", "bbn", dense=False, max_states=self.slot_max, steps=StepRule(*self.bbn_steps)),
            Series("zeta-rmax (slot)", "zeta-rmax", dense=False, max_states=self.slot_max,
                   steps=StepRule(*self.zeta_steps)),
            Series("bbn (dense)", "bbn", dense=True, max_states=self.dense_max, steps=StepRule(*self.dense_steps)),
        ]


def _machine() -> dict[str, Any]:
    return {"processor": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
            "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"), "load_average": list(os.getloadavg())}


def run_scaling(cfg: ScalingConfig, out: Path, *, force: bool = False, progress: bool | None = None) -> tuple[Path, bool]:
    """Time `cfg` (unless cached) and write ``out/scaling.npz`` with its fits and a JSON sidecar.

    Returns the path of the ``.npz`` and whether it was measured now.
    """
    from .engine.scaling import loglog_slope, scaling_sweep

    npz, side = Path(out) / "scaling.npz", Path(out) / "scaling.json"
    if not force and io.verified(npz, side, {"config_hash": _config_hash(cfg), "source_hash": io.source_hash()}):
        return npz, False
    load_before = os.getloadavg()[0]
    t = scaling_sweep(cfg.sides, cfg.series(), cfg.runs, cfg.repeats, world_seed=cfg.world_seed, seed=cfg.seed,
                      progress=bool(progress))
    keys, fits = [], []
    for i, label in enumerate(t.series):
        for r, n in enumerate(cfg.runs):
            measured = np.isfinite(t.times[i, r]).all(axis=1)
            S, times = t.n_states[measured], t.times[i, r][measured]
            for scope, sl in (("all sizes", slice(None)), ("3 largest", slice(-3, None))):
                keys.append(f"{label}|{n}|{scope}")
                fits.append(loglog_slope(S[sl], times[sl]))
    arrays = {**t.arrays(), "fit_keys": np.array(keys), "fit_slope": np.array([f.slope for f in fits]),
              "fit_low": np.array([f.low for f in fits]), "fit_high": np.array([f.high for f in fits])}
    machine = _machine() | {"load_average_before": load_before}
    meta = json.loads(json.dumps(_meta(cfg, t.wall_time_s, machine=machine, fits={k: asdict(f) for k, f in zip(keys, fits)},
                                       what="seconds per agent-step, times[series, runs, sizes, repeats]"), default=str))
    io.write_result(npz, side, arrays, meta)
    return npz, True


def load_scaling(data_dir: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Arrays and sidecar of the scaling study in `data_dir`."""
    npz, side = Path(data_dir) / "scaling.npz", Path(data_dir) / "scaling.json"
    try:
        return io.read_result(npz, side)
    except io.UnverifiedResult as exc:
        raise ValueError(f"{exc}: run `python -m bbn data scaling --out {data_dir}` (or `make data`)") from None


def scaling_tables(arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    """The scaling study as tables: median microseconds per agent-step, the same per 1,000 states,
    the log-log slopes, MB of agent arrays per run, and zeta-R-Max's diagnostics."""
    series, runs = [str(s) for s in arrays["series"]], [int(n) for n in arrays["runs"]]
    index = pd.Index(arrays["n_states"], name="states")
    cols = [(label, n) for label in series for n in runs]
    times, steps = arrays["times"], arrays["steps"]
    median = pd.DataFrame({(label, n): 1e6 * np.median(times[i, r], axis=1)
                           for i, label in enumerate(series) for r, n in enumerate(runs)}, index=index)
    memory = pd.DataFrame({(label, n): np.where(steps[i, r] > 0, arrays["agent_bytes"][i, r] / 1e6 / n, np.nan)
                           for i, label in enumerate(series) for r, n in enumerate(runs)}, index=index)
    for df in (median, memory):
        df.columns = pd.MultiIndex.from_tuples(cols, names=["series", "runs"])
    slopes = pd.DataFrame([dict(zip(("series", "runs", "sizes"), str(k).split("|")), slope=s, low=lo, high=hi)
                           for k, s, lo, hi in zip(arrays["fit_keys"], arrays["fit_slope"], arrays["fit_low"],
                                                   arrays["fit_high"])])
    k = series.index("zeta-rmax (slot)")
    diagnostics = pd.DataFrame({**{("sweeps/step", n): arrays["sweeps_per_step"][k, r] for r, n in enumerate(runs)},
                                **{("states visited", n): arrays["states_visited"][k, r] for r, n in enumerate(runs)}},
                               index=index)
    return {"median_us": median.round(1), "us_per_1000_states": (median / (index.to_numpy()[:, None] / 1000)).round(2),
            "slopes": slopes.round(3), "memory_mb": memory.round(2), "diagnostics": diagnostics.round(2)}


def _scaling(data_dir: Path, quick: bool, force: bool, jobs: int, progress: bool | None) -> str:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # recorded; numpy's pool is set at its import
    cfg = ScalingConfig.quick() if quick else ScalingConfig()
    progress = sys.stderr.isatty() if progress is None else progress
    path, computed = run_scaling(cfg, data_dir, force=force, progress=progress)
    return f"{'wrote' if computed else 'up to date:'} {path}"


# --- the steps -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Step:
    """One data step: a name, what it makes, the notebook that shows it, and its function
    ``fn(data_dir, quick, force, jobs, progress) -> one-line summary``."""

    name: str
    what: str
    notebook: str
    fn: Callable[..., str] = field(repr=False)
    needs: tuple[str, ...] = ()
    """Steps whose data this one reads."""


STEPS: dict[str, Step] = {s.name: s for s in (
    Step("census", "share of generated worlds with the figure's optimal path", "00_world", _census),
    Step("experiments", "the paper's three experiments, all agents", "01-04", _experiments),
    Step("kl-ucb", "UCB against KL-UCB in the three settings, and their speed", "05_kl_ucb", _klucb),
    Step("sweeps", "hyper-parameter sweeps of BBN, BBN-ns, zeta-R-Max and zeta-EB", "06_sensitivity", _sweeps),
    Step("scaling", "wall time per agent-step against the number of states", "07_scaling", _scaling),
    Step("sensitivity", "the three experiments under each interpretation alternative", "08_interpretations",
         _sensitivity, needs=("experiments",)),
    Step("c-map", "BBN at every C of the sweep grid, for the claims x C verdict map", "08_interpretations",
         _c_map, needs=("experiments",)),
    Step("crossval", "the baselines on the replication's world, under its conventions and ours",
         "09_cross_validation", _crossval),
)}


def _check_step(name: str) -> Step:
    if name not in STEPS:
        raise ValueError(f"`STEP` must be one of {', '.join(STEPS)}; got {name!r}")
    return STEPS[name]


def ensure(name: str, data_dir: Path | None = None, *, quick: bool = False, force: bool = False, jobs: int = 1,
           progress: bool | None = False) -> str:
    """Run step `name` through the cache (nothing is computed when its data are up to date)."""
    step = _check_step(name)
    data_dir = io.check_writable(Path(data_dir) if data_dir is not None else default_data_dir(quick))
    return step.fn(data_dir, quick, force, jobs, progress)


def _is_fresh(name: str, data_dir: Path, quick: bool) -> bool:
    """Whether step `name`'s data exist in `data_dir` and match the current config and engine."""
    from .engine.experiments import EXPERIMENTS, ExperimentConfig, _cached

    if name == "experiments":
        return all(_cached(ExperimentConfig(n).quick() if quick else ExperimentConfig(n), data_dir)
                   for n in EXPERIMENTS)
    if name == "sweeps":
        from .analysis.sweeps import _verified, default_sweeps

        return all(_verified(sw, data_dir, warn=False) is not None for sw in default_sweeps(quick))
    raise ValueError(f"`require` does not know how to check step {name!r}")


def require(name: str, data_dir: Path, *, quick: bool = False) -> None:
    """Raise a ValueError naming the command to run when step `name`'s data in `data_dir` are
    missing or were made by another config or engine (a notebook never computes them)."""
    _check_step(name)
    if not _is_fresh(name, Path(data_dir), quick):
        flags = " --quick" if quick else ""
        raise ValueError(f"the `{name}` data in {data_dir} are missing or out of date: run "
                         f"`python -m bbn data {name}{flags} --out {data_dir}` (or `make data`) first")


def run_steps(names: Sequence[str] | None = None, data_dir: Path | None = None, *, quick: bool = False,
              force: bool = False, jobs: int = 2, progress: bool | None = None, echo=print) -> float:
    """Run the named steps (default: all, in order), printing one line per step; returns the wall time."""
    names = list(names) if names else list(STEPS)
    for n in names:
        _check_step(n)
    data_dir = io.check_writable(Path(data_dir) if data_dir is not None else default_data_dir(quick))
    t_all = time.perf_counter()
    for n in sorted(names, key=list(STEPS).index):  # steps run in their dependency order
        t0 = time.perf_counter()
        echo(f"[{n}] {STEPS[n].what} ...", flush=True)
        summary = STEPS[n].fn(data_dir, quick, force, jobs, progress)
        echo(f"[{n}] {time.perf_counter() - t0:6.1f} s  {summary}", flush=True)
    total = time.perf_counter() - t_all
    write_manifest(data_dir)
    echo(f"data: {total:.1f} s for {len(names)} step{'s' if len(names) > 1 else ''} in {data_dir}", flush=True)
    return total


MANIFEST = ".manifest"


def write_manifest(data_dir: Path) -> bool:
    """List every data file (path, size, modification time) in ``data_dir/.manifest``, rewriting
    it only when the list changed: ``make figures`` re-runs the notebooks when it is newer than
    their last run.  Returns whether it was written."""
    data_dir = Path(data_dir)
    lines = [f"{p.relative_to(data_dir).as_posix()}\t{p.stat().st_size}\t{p.stat().st_mtime_ns}"
             for p in sorted(data_dir.rglob("*")) if p.is_file() and not p.name.startswith(".")]
    text = "\n".join(lines) + "\n"
    path = data_dir / MANIFEST
    if path.is_file() and path.read_text() == text:
        return False
    io.atomic_write_text(path, text)
    return True


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``python -m bbn data``."""
    p.add_argument("steps", nargs="*", metavar="STEP", help=f"steps to run (default: all): {', '.join(STEPS)}")
    p.add_argument("--quick", action="store_true", help="the quick preset (default folder build/quick/data)")
    p.add_argument("--out", metavar="DIR", help="data folder (default data/, or build/quick/data with --quick)")
    p.add_argument("--force", action="store_true", help="recompute even when cached data match")
    p.add_argument("--jobs", type=int, default=2, metavar="N", help="parallel workers of sweeps and sensitivity (2)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def main(args: argparse.Namespace) -> int:
    if args.jobs == 0 or args.jobs < -1:
        raise ValueError(f"`--jobs` must be a positive integer or -1 (all cores); got {args.jobs}")
    if args.out is not None and not str(args.out).strip():
        raise ValueError("`--out` must be a folder name; got ''")
    run_steps(args.steps, args.out, quick=args.quick, force=args.force, jobs=args.jobs,
              progress=False if args.quiet else None)
    return 0
