"""Command line: ``python -m bbn {run, data, world, agents}``.

Bad input ends with one line on stderr naming the parameter, exit status 2, no
traceback, and nothing written; so does a write that fails (a full disk).  Ctrl-C
ends with one line and exit status 130; a closed output pipe (``| head``) ends
quietly with status 141, as a process killed by SIGPIPE.  Paths in the hints are
quoted for a shell, so a suggested command can be pasted as it is.

The parser is built from light metadata (the step names of `bbn.pipeline`); each command
imports the layers it runs, so ``--help`` and ``agents`` load neither SciPy, pandas nor
Matplotlib.  Only the data steps (``data``, ``make data``) write the committed ``data/``:
``run`` without ``--out`` reuses a committed result of the same config, and otherwise writes
under ``build/`` (`run_folder`).
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from dataclasses import replace
from pathlib import Path
from typing import Sequence

from . import io

__all__ = ["main", "run_folder"]

#: The settings `run` accepts, as its help shows them (the config checks the name itself;
#: tests/test_startup.py checks this text against `bbn.engine.experiments.EXPERIMENTS`).
_EXPERIMENTS_HELP = "stationary, single-change or periodic-change (the paper's settings i, ii and iii)"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        raise _UsageError(message)


class _UsageError(Exception):
    pass


def _int_at_least(low: int, what: str):
    """An argparse type: an integer >= `low`, else an error naming the flag (`what`: its description)."""
    def for_flag(flag: str):
        def parse(text: str) -> int:
            try:
                v = int(text)
            except ValueError:
                v = None
            if v is None or v < low:
                raise argparse.ArgumentTypeError(f"`{flag}` must be a {what}; got {text!r}")
            return v

        return parse

    return for_flag


_positive_int = _int_at_least(1, "positive integer")
_seed = _int_at_least(0, "non-negative integer")


def _path(flag: str):
    def parse(text: str) -> str:
        if not text.strip():
            raise argparse.ArgumentTypeError(f"`{flag}` must not be empty")
        return text

    return parse


def _cells(text: str) -> tuple[int, ...]:
    try:
        cells = tuple(int(c) for c in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"`--red` must be comma-separated cell indices; got {text!r}") from None
    if len(set(cells)) != len(cells):
        raise argparse.ArgumentTypeError(f"`--red` lists a cell twice; got {text!r}")
    return cells


def _build_parser() -> _Parser:
    from .pipeline import add_arguments  # the step names only: no step module loads

    p = _Parser(prog="python -m bbn", description="Bellmanian Bandit Network reproduction.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    r = sub.add_parser("run", help="run an experiment and write <experiment>.npz and .json (see --out)")
    r.add_argument("experiment", help=_EXPERIMENTS_HELP)
    r.add_argument("--agents", nargs="+", metavar="NAME", help="agents to run (default: all)")
    r.add_argument("--runs", type=_positive_int("--runs"), help="independent runs (default 20)")
    r.add_argument("--steps", type=_positive_int("--steps"), help="steps per run (default 3000)")
    r.add_argument("--seed", type=_seed("--seed"), default=0, help="root seed (default 0)")
    r.add_argument("--world", type=_path("--world"), metavar="FILE.npz",
                   help="a world file instead of the generated grid world; a relative path is read from the "
                   "working directory, like --out and --root (not from --root)")
    r.add_argument("--world-per-run", action="store_true", help="give each run its own generated world")
    r.add_argument("--red", type=_cells, metavar="CELLS", help="cells the changes touch, e.g. 6,7,8,12")
    r.add_argument("--change-mode", choices=("derange-actions", "swap-states"), help="single-change mode")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="AGENT.PARAM=VALUE",
                   help="override an agent parameter (repeatable)")
    r.add_argument("--conventions", default="default", metavar="{default,re23}",
                   help="convention profile of the baselines: default, or re23 (the independent replication's "
                   "code); an explicit --set still wins")
    r.add_argument("--out", type=_path("--out"), metavar="DIR",
                   help="output directory (default: the committed data/ of the project root when it holds this "
                   "very config, reused and never rewritten; else build/quick/data for the plain --quick preset, "
                   "else build/runs/EXPERIMENT-CONFIGHASH; only `python -m bbn data` writes data/)")
    r.add_argument("--root", type=_path("--root"), metavar="DIR", help="project root (default: $BBN_ROOT, else the "
                   "repository holding the current directory, else the current directory)")
    r.add_argument("--force", action="store_true", help="recompute even if cached data match the config")
    r.add_argument("--quick", action="store_true", help="few runs and steps (smoke test)")
    r.add_argument("--quiet", action="store_true", help="no progress bar or summary")

    d = sub.add_parser("data", help="run the data steps every notebook reads (make data), cached")
    add_arguments(d)

    w = sub.add_parser("world", help="write the generated world of `run --seed N` as .npz (P, R, start, horizon, V_star)")
    w.add_argument("--seed", type=_seed("--seed"), default=0, help="root seed of the experiment (as `run --seed`)")
    w.add_argument("--run", type=_seed("--run"), metavar="I",
                   help="the world of run I of `run --world-per-run` (default: the world all runs share)")
    w.add_argument("--red", type=_cells, metavar="CELLS", help="cells the changes touch (as `run --red`)")
    w.add_argument("--out", type=_path("--out"), required=True, metavar="FILE.npz", help="output file")
    w.add_argument("--no-require-path", action="store_true", help="do not resample until the figure's path is optimal")

    sub.add_parser("agents", help="list agents with their parameters, defaults and meanings")
    return p


def run_folder(cfg, root: Path) -> Path:
    """Where ``run`` writes `cfg` when no ``--out`` is given (under `root`, the project root):
    ``build/quick/data`` for the plain quick preset (the folder of ``python -m bbn data --quick``),
    else ``build/runs/<experiment>-<config hash>``.  Never the committed ``data/``, which only the
    data steps write (``run`` reuses a result there when it is of the same config)."""
    from .engine.experiments import ExperimentConfig

    if cfg == ExperimentConfig(cfg.name).quick():
        return Path(root) / "build" / "quick" / "data"
    return Path(root) / "build" / "runs" / f"{cfg.name}-{cfg.hash()}"


def _root_origin(args: argparse.Namespace) -> str:
    """How the user chose the project root, for a message: the flag, the variable, or neither."""
    if args.root is not None:
        return f"`--root` {shlex.quote(args.root)}"
    if os.environ.get(io.ROOT_ENV, "").strip():
        return f"the project root {shlex.quote(str(io.ROOT))} (from ${io.ROOT_ENV})"
    return f"the project root {shlex.quote(str(io.ROOT))} (found from the working directory)"


def _cmd_run(args: argparse.Namespace) -> int:
    origin = _root_origin(args)  # before --root is applied: set_root also sets $BBN_ROOT
    if args.root is not None:
        io.set_root(args.root)  # first: the folders below, and the sidecar's git commit, are the given root's
    from .agents import ALL_AGENTS
    from .engine.experiments import QUICK, ExperimentConfig, _cached, check_memory, data_paths, parse_override, run

    agents = tuple(args.agents) if args.agents else ALL_AGENTS
    overrides = tuple(parse_override(o, agents) for o in args.overrides)
    cfg = ExperimentConfig(name=args.experiment, agents=agents, seed=args.seed, overrides=overrides,
                           world_file=args.world, world_per_run=args.world_per_run, conventions=args.conventions)
    if args.quick:
        cfg = replace(cfg, **QUICK)
    changes = {"n_runs": args.runs, "n_steps": args.steps, "red": args.red, "change_mode": args.change_mode}
    cfg = replace(cfg, **{k: v for k, v in changes.items() if v is not None})
    if cfg.world_file:
        from .world.mdp import load_world

        world = Path(cfg.world_file)
        if not world.is_file():  # the engine would also look under the project root: the CLI does not
            raise ValueError(f"`--world` file not found: {shlex.quote(str(world))} (a relative path is read from "
                             f"the working directory, {shlex.quote(os.getcwd())})")
        load_world(world)  # fail before any work on a malformed world
    check_memory(cfg)  # a too-large request fails before any folder is made
    if args.out is not None:
        out = io.check_writable(Path(args.out), "--out")
    else:
        if not args.force and _cached(cfg, io.DATA_DIR, warn=False):  # the committed result: reused, not rewritten
            if not args.quiet:
                print(f"up to date (same config hash): {data_paths(cfg.name, io.DATA_DIR)[0]}")
            return 0
        try:
            out = io.check_writable(run_folder(cfg, io.ROOT), named=f"{origin}: its folder")
        except ValueError as exc:
            raise ValueError(f"{exc}; choose another folder with `--out DIR`") from None
    path, computed = run(cfg, out, force=args.force, progress=None if not args.quiet else False)
    if not args.quiet:
        where = "" if args.out is not None else " (not data/: only `python -m bbn data` writes it; --out DIR to choose)"
        print(f"{'wrote' if computed else 'up to date (same config hash):'} {path}{where if computed else ''}")
    return 0


def _cmd_world(args: argparse.Namespace) -> int:
    import numpy as np

    from .world.gridworld import GridConfig
    from .world.mdp import policy_iteration, save_world
    from .engine.runner import worlds_for_runs

    if args.run is not None and args.run < 0:
        raise ValueError(f"`--run` must be a run index >= 0; got {args.run}")
    out = Path(args.out)
    if out.is_dir():
        raise ValueError(f"`--out` {shlex.quote(str(out))} is a directory: give a file name, e.g. "
                         f"{shlex.quote(str(out / 'world.npz'))}")
    io.check_writable(out.parent if str(out.parent) else Path("."))
    grid = GridConfig(require_path=not args.no_require_path, red=args.red)
    # the very world `run --seed N` (or run I of `run --world-per-run`) uses: same keyed stream
    (mdp,), (n,) = worlds_for_runs([args.run or 0], args.seed, world=None,
                                   world_per_run=args.run is not None, grid=grid)
    _, v = policy_iteration(mdp.r_sa, mdp.P, 0.95)
    try:
        save_world(mdp, out, V_star=v)
    except OSError as exc:  # a full disk: the temporary file is already removed
        raise ValueError(f"cannot write {out}: {exc.strerror or exc} (nothing was written)") from None
    print(f"wrote {out} ({n} draw{'s' if n > 1 else ''}; V*(start) = {v[mdp.start]:.4f} at gamma 0.95)")
    return 0


def _cmd_data(args: argparse.Namespace) -> int:
    from .pipeline import main as data_main

    return data_main(args)


def _cmd_agents(args: argparse.Namespace) -> int:
    from .agents import REGISTRY, describe_config
    from .agents.base import field_ranges

    for name, spec in REGISTRY.items():
        print(f"{name}: {spec.summary}")
        ranges = field_ranges(spec.config_cls)
        registered = dict(spec.defaults)  # what this agent starts from, over its config class's defaults
        for field, _, default, doc in describe_config(spec.config_cls):
            default = registered.get(field, default)
            r = ranges.get(field)
            where = "" if r is None else "; any finite number" if r == "(-inf, inf)" else f"; range {r}"
            print(f"    {field} = {default!r}  {doc}{where}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    try:
        parser = _build_parser()
        args = parser.parse_args(argv)
        rc = {"run": _cmd_run, "data": _cmd_data, "world": _cmd_world, "agents": _cmd_agents}[args.command](args)
        sys.stdout.flush()  # a closed pipe shows here, not at exit
        return rc
    except (_UsageError, ValueError) as exc:
        print(f"bbn: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return quiet_broken_pipe()
    except OSError as exc:  # e.g. a write refused by the file system
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"bbn: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bbn: interrupted (no partial file was written)", file=sys.stderr)
        return 130


def quiet_broken_pipe() -> int:
    """The reader of stdout went away (``| head``): no traceback, exit 141 (128 + SIGPIPE)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # Python's final flush must not fail again
    except (OSError, ValueError):
        pass
    return 141


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
