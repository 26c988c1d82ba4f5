"""The data steps: every dataset a notebook reads, computed through the cache before any notebook.

``python -m bbn data [STEP ...] [--quick] [--out DIR] [--force] [--jobs N]`` (``make data``)
runs the steps below in order; ``make figures`` runs it first, then the notebooks, which
only load, analyse and plot.  A notebook run on its own still computes *its own* step
through the same cache (`ensure`), and raises a clear error naming the command when it
needs another step's data that is missing (`require`): no notebook computes another
notebook's data, and no computation can meet a notebook's cell timeout in ``make figures``.

Every step is cached: a result is reused when its sidecar records the same config hash
and engine-source hash (`bbn.io.source_hash`), and recomputed otherwise.  The package holds
the step registry (`STEPS`) and the command; `cache` the small cached results and the
freshness check, `steps` the data steps, `scaling` the scaling study and its tables.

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
``exploration``         ``exploration.json``: BBN's UCB bonus against its Q      08
                        gaps at every C of the grid
``crossval``            ``crossval/<variant>/*.npz``: the baselines against     09
                        the independent replication's code
``stability``           ``stability/{seeds,worlds,columns}/`` and               04
                        ``stability/verdicts.npz``: every claim decided again
                        on 10 seed blocks of the runs (every headline column)
                        and on 10 other worlds
======================  =====================================================  ==========
"""

from __future__ import annotations

import argparse
import importlib
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from .. import io
from .cache import require_fresh

__all__ = [
    "STEPS",
    "Step",
    "default_data_dir",
    "ensure",
    "require",
    "run_steps",
    "CensusConfig",
    "world_census",
    "ScalingConfig",
    "run_scaling",
    "load_scaling",
    "scaling_tables",
    "KLUCB_AGENTS",
    "main",
]

#: Names of `steps` and `scaling` offered here, imported on first use: the command line builds its
#: parser from `STEPS` without loading scipy and pandas, which those modules import.
_LAZY = {
    "CensusConfig": "census",
    "SpeedConfig": "steps",
    "world_census": "census",
    "KLUCB_AGENTS": "steps",
    "ScalingConfig": "scaling",
    "run_scaling": "scaling",
    "load_scaling": "scaling",
    "scaling_tables": "scaling",
}


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    globals()[name] = value  # imported once
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


def default_data_dir(quick: bool) -> Path:
    """The project's ``data/``, or ``build/quick/data`` for the quick preset (quick numbers
    never overwrite the committed ones; ``build/`` is not committed), resolved now (`bbn.io.paths`)."""
    return io.paths().quick / "data" if quick else io.paths().data


# --- the steps -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Step:
    """One data step: a name, what it makes, the notebook that shows it, and its function
    ``fn(data_dir, quick, force, jobs, progress) -> one-line summary``."""

    name: str
    what: str
    notebook: str
    target: str = field(repr=False)
    """``module:function`` of `fn` in this package (``steps:census_step``), imported when the step runs."""
    needs: tuple[str, ...] = ()
    """Steps whose data this one reads."""

    @property
    def fn(self) -> Callable[..., str]:
        module, function = self.target.split(":")
        return getattr(importlib.import_module(f"{__name__}.{module}"), function)


STEPS: dict[str, Step] = {
    s.name: s
    for s in (
        Step("census", "share of generated worlds with the figure's optimal path", "00_world", "census:census_step"),
        Step("experiments", "the paper's three experiments, all agents", "01-04", "steps:experiments_step"),
        Step("kl-ucb", "UCB against KL-UCB in the three settings, and their speed", "05_kl_ucb", "steps:klucb_step"),
        Step(
            "sweeps",
            "hyper-parameter sweeps of BBN, BBN-ns, zeta-R-Max and zeta-EB",
            "06_sensitivity",
            "steps:sweeps_step",
        ),
        Step("scaling", "wall time per agent-step against the number of states", "07_scaling", "scaling:scaling_step"),
        Step(
            "sensitivity",
            "the three experiments under each interpretation alternative",
            "08_interpretations",
            "steps:sensitivity_step",
            needs=("experiments",),
        ),
        Step(
            "c-map",
            "BBN at every C of the sweep grid, for the claims x C verdict map",
            "08_interpretations",
            "steps:c_map_step",
            needs=("experiments",),
        ),
        Step(
            "exploration",
            "BBN's UCB bonus against its Q gaps at every C (why it loses reward)",
            "08_interpretations",
            "exploration:exploration_step",
        ),
        Step(
            "crossval",
            "the baselines on the replication's world, under its conventions and ours",
            "09_cross_validation",
            "steps:crossval_step",
        ),
        Step(
            "stability",
            "every claim decided again on 10 seed blocks of the runs and on 10 other worlds",
            "04_statistics",
            "steps:stability_step",
            needs=("experiments", "sensitivity"),
        ),
    )
}


def _writable_data_dir(data_dir: Path | None, quick: bool) -> Path:
    """`data_dir`, else `default_data_dir`, created and checked writable (the error names ``--out``
    only when that flag gave the folder)."""
    if data_dir is not None:
        return io.check_writable(Path(data_dir), "--out")
    return io.check_writable(default_data_dir(quick), named="the data folder")


def _check_step(name: str) -> Step:
    if name not in STEPS:
        raise ValueError(f"`STEP` must be one of {', '.join(STEPS)}; got {name!r}")
    return STEPS[name]


def ensure(
    name: str,
    data_dir: Path | None = None,
    *,
    quick: bool = False,
    force: bool = False,
    jobs: int = 1,
    progress: bool | None = False,
) -> str:
    """Run step `name` through the cache (nothing is computed when its data are up to date)."""
    step = _check_step(name)
    data_dir = _writable_data_dir(data_dir, quick)
    return _shown(step.fn(data_dir, quick, force, jobs, progress))


def _shown(summary: str) -> str:
    """A step's summary with the project's folder left out of its paths (``data/...``), so that a
    notebook printing it reads the same on every machine."""
    return summary.replace(f"{io.paths().root}{os.sep}", "")


def require(name: str, data_dir: Path, *, quick: bool = False) -> None:
    """Raise a ValueError naming the command to run when step `name`'s data in `data_dir` are
    missing or were made by another config or engine (a notebook never computes them)."""
    _check_step(name)
    require_fresh(name, data_dir, quick)


def run_steps(
    names: Sequence[str] | None = None,
    data_dir: Path | None = None,
    *,
    quick: bool = False,
    force: bool = False,
    jobs: int = 2,
    progress: bool | None = None,
    echo=print,
) -> float:
    """Run the named steps (default: all, in order), printing one line per step; returns the wall time."""
    names = list(names) if names else list(STEPS)
    for n in names:
        _check_step(n)
    data_dir = _writable_data_dir(data_dir, quick)
    t_all = time.perf_counter()
    for n in sorted(names, key=list(STEPS).index):  # steps run in their dependency order
        t0 = time.perf_counter()
        echo(f"[{n}] {STEPS[n].what} ...", flush=True)
        summary = _shown(STEPS[n].fn(data_dir, quick, force, jobs, progress))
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
    lines = [
        f"{p.relative_to(data_dir).as_posix()}\t{p.stat().st_size}\t{p.stat().st_mtime_ns}"
        for p in sorted(data_dir.rglob("*"))
        if p.is_file() and not p.name.startswith(".")
    ]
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
    run_steps(
        args.steps, args.out, quick=args.quick, force=args.force, jobs=args.jobs, progress=False if args.quiet else None
    )
    return 0
