"""Hyper-parameter sweeps as plain data, run in parallel through joblib.

A `Sweep` is one experiment setting, one agent and a grid of one or two of its
parameters (two give a heatmap).  It expands into independent *cells*, one
`ExperimentConfig` per grid point (20 runs x 3000 steps by default) of which only
summary metrics are kept (`SWEEP_METRICS`, per run and their mean).  The cells of a sweep
run as one batch (`run_batch`: 35 cells x 20 runs = 700 runs advanced by the same
numpy calls per step, the swept parameters as per-run values), split into chunks
only when memory or ``--jobs`` ask for it; each cell's numbers are bit-identical to
the cell computed alone (`run_cell`; tested).  Every cell of a sweep shares the root seed, hence the world, the
environment draws and the agent's tie-breaking draws (common random numbers):
two cells differ only by the parameter values.  A cell's numbers depend only on
its config (the seeds are keyed by root seed, agent name and run index), so the
results are bit-identical for any number of jobs and any joblib backend (tested).

One ``.npz`` plus a JSON sidecar per sweep go to ``<data_dir>/sweeps/<name>.*``
(`bbn.analysis.sweep_files`: `SweepResult`, the file layout, the cache check); a sweep whose
sidecar carries the same config hash and engine hash, and whose arrays reproduce the sidecar's
array hash, is reused, not recomputed (as `bbn.engine.experiments.run` does); a damaged one is
recomputed with a one-line warning naming the file.

Command line::

    python -m bbn.analysis.sweeps [--jobs N] [--quick] [--out DIR] [--backend NAME] [--force]

Default sweeps (`default_sweeps`), each in the three settings, centred on the
paper's values (factor-2 steps; gamma and delta by factor-2 steps of the horizon
``1 / (1 - gamma)``): C x gamma for ``bbn``, C x delta for ``bbn-ns``, k x m for
``zeta-rmax``, k x beta for ``zeta-eb``.

Sweeps on a cluster
-------------------
Cells are dispatched by ``joblib.Parallel(n_jobs=jobs)`` under whatever backend is
active, so the same code runs on a Dask or Ray cluster inside
``joblib.parallel_config(backend="dask")`` (or ``"ray"``); the README's "Sweeps on a
cluster" shows both set-ups (neither is installed here; the switch itself is tested with
joblib's built-in backends).  The workers need the `bbn` package; results come back to the
calling process, which writes the files.  From the command line, ``--backend NAME`` selects
any backend registered in that process (loky, threading, multiprocessing; dask once a
`Client` exists).
"""

from __future__ import annotations

if __name__ == "__main__":  # python -m bbn.analysis.sweeps: Ctrl-C while the imports below load
    from .. import exit_on_interrupt

    exit_on_interrupt("bbn.analysis.sweeps")

import argparse
import os
import sys
import time
import warnings
from contextlib import nullcontext
from pathlib import Path
from typing import Any, Callable, Iterable, NoReturn, Sequence, cast

import joblib
import numpy as np
from joblib import Parallel, delayed
from tqdm.auto import tqdm

from .. import default_interrupt, io
from ..agents import REGISTRY
from ..engine.config import ExperimentConfig
from ..engine.experiments import compute, estimate_memory, world_shape
from .metrics import METRIC_REGISTRY
from .sweep_files import SWEEP_METRICS, SweepResult, save_sweep, sweep_cached, sweep_from_arrays
from .sweep_grid import Sweep, default_sweeps

__all__ = [
    "run_cell",
    "run_batch",
    "run_sweeps",
    "load_sweep_file",
    "main",
]


def run_cell(cfg: ExperimentConfig) -> tuple[dict[str, np.ndarray], float]:
    """Compute one cell: one `compute(cfg)` call, reduced to `SWEEP_METRICS` (each ``(R,)``).

    The run is `bbn.engine.experiments.compute`, the path of every experiment; returns the
    metrics and the cell's wall time in seconds.
    """
    res, wall = compute(cfg, progress=False)
    return _metrics(res, slice(None)), wall


def _metrics(res: Any, runs: slice) -> dict[str, np.ndarray]:
    """`SWEEP_METRICS` of the runs `runs` of the (single-agent) result `res`, each ``(R,)``."""
    curves = (
        res.reward_ext[0, runs],
        res.transition_error_l1[0, runs],
        res.change_steps,
        res.policy_value_error[0, runs],
    )
    return {name: cast(Callable[..., np.ndarray], METRIC_REGISTRY[name].fn)(*curves) for name in SWEEP_METRICS}


def run_batch(sweep: Sweep, idxs: Sequence[tuple[int, ...]]) -> tuple[list[dict[str, np.ndarray]], float]:
    """Compute the cells at grid indices `idxs` of `sweep` as one batch (`Sweep.batch_config`):
    one `compute` call, the path of every experiment.  Returns the `SWEEP_METRICS` of each cell (as
    `run_cell` gives them, bit for bit) and the batch's wall time in seconds."""
    cfg, runs = sweep.batch_config(idxs)
    res, wall = compute(cfg, progress=False, runs=runs)
    R = sweep.n_runs
    return [_metrics(res, slice(j * R, (j + 1) * R)) for j in range(len(idxs))], wall


# -- files ------------------------------------------------------------------------------------
def load_sweep_file(npz: str | Path) -> SweepResult:
    """A sweep file read by path (its `Sweep` rebuilt from the sidecar; the arrays are verified
    against the sidecar's array hash, but not checked for staleness)."""
    npz = Path(npz)
    side = npz.with_suffix(".json")
    try:
        arrays, meta = io.read_result(npz, side)
    except io.MissingResult:
        raise ValueError(f"`npz`: {npz} and its sidecar {side.name} must both exist") from None
    except io.DamagedResult as exc:
        raise ValueError(f"{exc}; recompute it with `python -m bbn.analysis.sweeps --force`") from None
    d = meta["sweep"]
    sweep = Sweep(**{**d, "grid": [(p, tuple(v)) for p, v in d["grid"]], "fixed": [tuple(kv) for kv in d["fixed"]]})
    return sweep_from_arrays(arrays, sweep, meta)


# -- running ----------------------------------------------------------------------------------
def _progress(total: int, enabled: bool | None):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled or total == 0:
        return None

    return tqdm(total=total, desc="sweep cells", unit="cell")


def run_sweeps(
    sweeps: Iterable[Sweep],
    data_dir: Path | None = None,
    *,
    jobs: int = 1,
    force: bool = False,
    progress: bool | None = None,
) -> list[SweepResult]:
    """Compute every sweep (unless cached) and write its files; results in input order.

    The cells of a sweep run as one batch (`run_batch`), split into chunks when memory or
    `jobs` ask for it (`_chunks`); all chunks of all sweeps that need computing go through one
    ``joblib.Parallel(n_jobs=jobs)`` under the active backend (loky processes by default; see
    the module docstring for Dask and Ray); a sweep is written as soon as its last chunk is
    back.  `jobs` follows joblib (``-1``: all cores).  A cell's wall time is its share of its
    chunk's wall time.
    """
    if isinstance(jobs, bool) or not isinstance(jobs, (int, np.integer)) or jobs == 0:
        raise ValueError(f"`jobs` must be a non-zero integer (-1: all cores); got {jobs!r}")
    sweeps = list(sweeps)
    data_dir = io.check_writable(io.paths().data if data_dir is None else Path(data_dir))
    results: list[SweepResult | None] = [None] * len(sweeps)
    todo: list[int] = []
    for k, sw in enumerate(sweeps):
        got = None if force else sweep_cached(sw, data_dir)
        if got is not None:
            results[k] = sweep_from_arrays(got[0], sw, got[1])
        else:
            todo.append(k)
    if not todo:
        return results  # type: ignore[return-value]
    tasks = _chunks(sweeps, todo, jobs)
    _check_resources([sweeps[k] for k in todo], data_dir, jobs, tasks, sweeps)
    bar = _progress(sum(len(idxs) for _, idxs in tasks), progress)
    pending = {k: int(np.prod(sweeps[k].shape)) for k in todo}
    partial: dict[int, tuple[dict[str, np.ndarray], np.ndarray]] = {}
    outputs = Parallel(n_jobs=int(jobs), return_as="generator")(
        delayed(run_batch)(sweeps[k], idxs) for k, idxs in tasks
    )
    try:
        for (k, idxs), (cell_metrics, wall) in zip(tasks, outputs):
            sw = sweeps[k]
            per_run, walls = _store(partial, k, sw, idxs, cell_metrics, wall)
            pending[k] -= len(idxs)
            if pending[k] == 0:
                results[k] = SweepResult(sw, per_run, walls, meta={"cells_wall_time_s": round(float(walls.sum()), 3)})
                save_sweep(cast(SweepResult, results[k]), data_dir)
                del partial[k]
            if bar is not None:
                bar.update(len(idxs))
    finally:
        with warnings.catch_warnings():  # after Ctrl-C or an error: joblib's note on cancelled tasks
            warnings.filterwarnings("ignore", message=".*tasks which were still being processed", category=UserWarning)
            outputs.close()  # stops the workers now
        if bar is not None:
            bar.close()
    return results  # type: ignore[return-value]


def _store(
    partial: dict[int, tuple[dict[str, np.ndarray], np.ndarray]],
    k: int,
    sw: Sweep,
    idxs: Sequence[tuple[int, ...]],
    cell_metrics: Sequence[dict[str, np.ndarray]],
    wall: float,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Put one batch's cells into sweep `k`'s arrays (``partial[k]``, created on first use); a
    cell's wall time is its share of the batch's."""
    if k not in partial:
        partial[k] = ({m: np.zeros(sw.shape + (sw.n_runs,)) for m in SWEEP_METRICS}, np.zeros(sw.shape))
    per_run, walls = partial[k]
    for idx, metrics in zip(idxs, cell_metrics):
        for m in SWEEP_METRICS:
            per_run[m][idx] = metrics[m]
        walls[idx] = wall / len(idxs)
    return per_run, walls


def _workers(jobs: int, n_tasks: int) -> int:
    return max(1, min(n_tasks, (os.cpu_count() or 1) if jobs < 0 else jobs))


def _chunks(sweeps: Sequence[Sweep], todo: Sequence[int], jobs: int) -> list[tuple[int, list[tuple[int, ...]]]]:
    """(sweep position, grid indices) of each batch to compute: the cells of one sweep, grouped by
    the values of the swept fields the agent cannot take per run (`SCALAR_ONLY`), then split into
    equal chunks, as many as keep every worker busy and each batch within memory."""
    workers = _workers(jobs, sum(int(np.prod(sweeps[k].shape)) for k in todo))
    per_sweep = -(-workers // len(todo))  # enough chunks for every worker
    out = []
    for k in todo:
        sw = sweeps[k]
        scalar_only = REGISTRY[sw.agent].agent_cls.SCALAR_ONLY
        axes = [a for a, p in enumerate(sw.params) if p in scalar_only]
        groups: dict[tuple[int, ...], list[tuple[int, ...]]] = {}
        for idx, _ in sw.cells():
            groups.setdefault(tuple(idx[a] for a in axes), []).append(idx)
        for cells in groups.values():
            cfg, _ = sw.batch_config(cells)
            by_memory = -(-estimate_memory(cfg, *world_shape(cfg)) * workers // io.available_memory())
            n = min(len(cells), max(1, -(-per_sweep // len(groups)), by_memory))
            out += [(k, [tuple(int(i) for i in c) for c in part]) for part in np.array_split(np.array(cells), n)]
    return out


def _check_resources(
    sweeps: Sequence[Sweep],
    data_dir: Path,
    jobs: int,
    tasks: Sequence[tuple[int, list[tuple[int, ...]]]],
    every: Sequence[Sweep],
) -> None:
    """Before any cell runs: the memory of the largest batch times the parallel workers, and room
    in ``data_dir/sweeps`` for the files (ValueError, one line with the estimate)."""
    workers = _workers(jobs, len(tasks))
    cfgs = [every[k].batch_config(idxs)[0] for k, idxs in tasks]
    S, A = world_shape(cfgs[0])  # sweeps run on the generated grid world
    batch = max(estimate_memory(cfg, S, A) for cfg in cfgs)
    io.check_memory(batch * workers, f"{len(tasks)} sweep batches on {workers} worker(s)", "use fewer --jobs")
    size = sum(8 * int(np.prod(sw.shape)) * (sw.n_runs + 2) * len(SWEEP_METRICS) + 4096 for sw in sweeps)
    io.check_room(data_dir, size)


# -- command line -----------------------------------------------------------------------------
def _nonempty(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError("`--out` must not be empty")
    return text


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m bbn.analysis.sweeps``: run the default sweeps; prints the wall time.

    Bad input or a failed write: one line, exit 2; Ctrl-C: one line, exit 130."""
    default_interrupt()

    class Parser(argparse.ArgumentParser):
        def error(self, message: str) -> NoReturn:  # one line, exit 2 (argparse prints usage too)
            print(f"bbn.analysis.sweeps: error: {message}", file=sys.stderr)
            raise SystemExit(2)

    p = Parser(prog="python -m bbn.analysis.sweeps", description=__doc__.splitlines()[0])
    p.add_argument("--jobs", type=int, default=1, help="parallel jobs (joblib n_jobs; -1: all cores; default 1)")
    p.add_argument("--quick", action="store_true", help="2 x 2 grids, few runs and steps (smoke test)")
    p.add_argument(
        "--out",
        type=_nonempty,
        default=None,
        metavar="DIR",
        help="data directory; files go to DIR/sweeps/ (default data/)",
    )
    p.add_argument(
        "--backend",
        default=None,
        metavar="NAME",
        help="joblib backend: loky (default), threading, multiprocessing, or a registered one",
    )
    p.add_argument("--force", action="store_true", help="recompute even if cached sweeps match")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    try:
        args = p.parse_args(argv)

        if args.jobs == 0:
            raise ValueError("`--jobs` must be a non-zero integer (-1: all cores); got 0")
        sweeps = default_sweeps(args.quick)
        t0 = time.perf_counter()
        with joblib.parallel_config(backend=args.backend) if args.backend else nullcontext():
            results = run_sweeps(
                sweeps,
                None if args.out is None else Path(args.out),
                jobs=args.jobs,
                force=args.force,
                progress=False if args.quiet else None,
            )
        wall = time.perf_counter() - t0
    except ValueError as exc:
        print(f"bbn.analysis.sweeps: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(
            f"bbn.analysis.sweeps: error: {exc.filename + ': ' if exc.filename else ''}{exc.strerror or exc}",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print(
            "bbn.analysis.sweeps: interrupted (no partial file was written; a rerun reuses the finished sweeps)",
            file=sys.stderr,
        )
        return 130
    n_cells = sum(int(np.prod(r.sweep.shape)) for r in results if r.computed)
    cpu = sum(float(r.cell_wall_time_s.sum()) for r in results if r.computed)
    reused = sum(not r.computed for r in results)
    print(
        f"{len(results)} sweeps in {Path(args.out) / 'sweeps'}: {n_cells} cells computed "
        f"({cpu:.1f} s of cell time), {reused} sweeps reused; wall time {wall:.1f} s "
        f"(jobs={args.jobs}, backend={args.backend or 'loky'})"
    )
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
