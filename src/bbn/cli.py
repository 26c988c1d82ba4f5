"""Command line: ``python -m bbn {run, world, agents}``.

Bad input ends with one line on stderr naming the parameter, exit status 2, no
traceback, and nothing written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from . import io

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        raise _UsageError(message)


class _UsageError(Exception):
    pass


def _positive_int(flag: str):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"`{flag}` must be a positive integer; got {text!r}") from None
        if v < 1:
            raise argparse.ArgumentTypeError(f"`{flag}` must be a positive integer; got {text!r}")
        return v

    return parse


def _int(flag: str):
    def parse(text: str) -> int:
        try:
            return int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"`{flag}` must be an integer; got {text!r}") from None

    return parse


def _cells(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(c) for c in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"`--red` must be comma-separated cell indices; got {text!r}") from None


def _build_parser() -> _Parser:
    from .experiments import EXPERIMENTS

    p = _Parser(prog="python -m bbn", description="Bellmanian Bandit Network reproduction.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    r = sub.add_parser("run", help="run an experiment and write data/<experiment>.npz and .json")
    r.add_argument("experiment", help=f"one of {', '.join(EXPERIMENTS)}")
    r.add_argument("--agents", nargs="+", metavar="NAME", help="agents to run (default: all)")
    r.add_argument("--runs", type=_positive_int("--runs"), help="independent runs (default 20)")
    r.add_argument("--steps", type=_positive_int("--steps"), help="steps per run (default 3000)")
    r.add_argument("--seed", type=_int("--seed"), default=0, help="root seed (default 0)")
    r.add_argument("--world", metavar="FILE.npz", help="a world file instead of the generated grid world")
    r.add_argument("--world-per-run", action="store_true", help="give each run its own generated world")
    r.add_argument("--red", type=_cells, metavar="CELLS", help="cells the changes touch, e.g. 6,7,8,12")
    r.add_argument("--change-mode", choices=("derange-actions", "swap-states"), help="single-change mode")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="AGENT.PARAM=VALUE",
                   help="override an agent parameter (repeatable)")
    r.add_argument("--out", metavar="DIR", help="output directory (default: data/ under the project root)")
    r.add_argument("--root", metavar="DIR", help="project root (default: $BBN_ROOT, else the repository holding "
                   "the current directory, else the current directory)")
    r.add_argument("--force", action="store_true", help="recompute even if cached data match the config")
    r.add_argument("--quick", action="store_true", help="few runs and steps (smoke test)")
    r.add_argument("--quiet", action="store_true", help="no progress bar or summary")

    w = sub.add_parser("world", help="write a generated world as .npz (P, R, start, horizon, V_star)")
    w.add_argument("--seed", type=_int("--seed"), default=0, help="seed of the world generator")
    w.add_argument("--out", required=True, metavar="FILE.npz", help="output file")
    w.add_argument("--no-require-path", action="store_true", help="do not resample until the figure's path is optimal")

    sub.add_parser("agents", help="list agents with their parameters, defaults and meanings")
    return p


def _cmd_run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from .agents import ALL_AGENTS
    from .experiments import QUICK, ExperimentConfig, parse_override, run

    agents = tuple(args.agents) if args.agents else ALL_AGENTS
    overrides = tuple(parse_override(o, agents) for o in args.overrides)
    cfg = ExperimentConfig(name=args.experiment, agents=agents, seed=args.seed, overrides=overrides,
                           world_file=args.world, world_per_run=args.world_per_run)
    if args.quick:
        cfg = replace(cfg, **QUICK)
    changes = {"n_runs": args.runs, "n_steps": args.steps, "red": args.red, "change_mode": args.change_mode}
    cfg = replace(cfg, **{k: v for k, v in changes.items() if v is not None})
    if cfg.world_file:
        from .mdp import load_world

        load_world(cfg.world_file)  # fail before any work on a malformed world
    if args.root is not None:
        io.set_root(args.root)  # also what the sidecar's git commit is read from
    out = io.check_writable(Path(args.out) if args.out is not None else io.DATA_DIR,
                            "--out" if args.out is not None else "--root")
    path, computed = run(cfg, out, force=args.force, progress=None if not args.quiet else False)
    if not args.quiet:
        print(f"{'wrote' if computed else 'up to date (same config hash):'} {path}")
    return 0


def _cmd_world(args: argparse.Namespace) -> int:
    import numpy as np

    from .gridworld import GridConfig, make_gridworld
    from .mdp import policy_iteration, save_world

    out = Path(args.out)
    io.check_writable(out.parent if str(out.parent) else Path("."))
    mdp, n = make_gridworld(args.seed, GridConfig(require_path=not args.no_require_path))
    _, v = policy_iteration(mdp.r_sa, mdp.P, 0.95)
    save_world(mdp, out, V_star=v)
    print(f"wrote {out} ({n} draw{'s' if n > 1 else ''}; V*(start) = {v[mdp.start]:.4f} at gamma 0.95)")
    return 0


def _cmd_agents(args: argparse.Namespace) -> int:
    from .agents import REGISTRY, describe_config

    for name, spec in REGISTRY.items():
        print(f"{name}: {spec.summary}")
        for field, _, default, doc in describe_config(spec.config_cls):
            print(f"    {field} = {default!r}  {doc}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = _build_parser()
    try:
        args = parser.parse_args(argv)
        return {"run": _cmd_run, "world": _cmd_world, "agents": _cmd_agents}[args.command](args)
    except (_UsageError, ValueError) as exc:
        print(f"bbn: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("bbn: interrupted (no partial file was written)", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
