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
import re
import shlex
import sys
from pathlib import Path
from typing import Literal, NoReturn, Sequence, get_args, get_origin

from . import io

__all__ = ["main", "run_folder"]

#: `run`'s flag of each `ExperimentConfig` field whose flag is not ``--field-name`` ("experiment": the
#: positional argument); the errors of the lower layers name fields, `_flag_names` maps them to these.
_FLAGS = {
    "name": "experiment",
    "n_runs": "--runs",
    "n_steps": "--steps",
    "world_file": "--world",
    "overrides": "--set",
    "out": "--out",
}
#: Fields that are not options of `run` (a list of world files is a config or Python setting).
_NOT_OPTIONS = ("world_files",)
#: What an option's help adds to its field's docstring.
_NOTES = {
    "world_file": "a relative path is read from the working directory, like --out and --root (not from --root)",
    "overrides": "AGENT.PARAM=VALUE; repeatable",
    "conventions": "an explicit --set still wins",
}


def _flag(field: str) -> str:
    return _FLAGS.get(field, "--" + field.replace("_", "-"))


def _flag_names(message: str) -> str:
    """`message` with each backquoted config field (```n_steps```) written as `run`'s flag (```--steps```)."""
    from .engine.config import ExperimentConfig

    known = {f: _flag(f) for f in ExperimentConfig.__dataclass_fields__ if f not in _NOT_OPTIONS} | {"out": "--out"}
    return re.sub(r"`([a-z_]+)(?=[` ])", lambda m: "`" + known.get(m.group(1), m.group(1)), message)


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # one line, exit 2 (argparse prints usage too)
        raise _UsageError(message)


class _UsageError(Exception):
    pass


def _int_at_least(low: int | None, what: str):
    """An argparse type: an integer (>= `low` unless None), else an error naming the flag (`what`: its description)."""

    def for_flag(flag: str):
        def parse(text: str) -> int:
            try:
                v = int(text)
            except ValueError:
                v = None
            if v is None or (low is not None and v < low):
                raise argparse.ArgumentTypeError(f"`{flag}` must be {what}; got {text!r}")
            return v

        return parse

    return for_flag


_integer = _int_at_least(None, "an integer")  # the config checks the range (its error names the field)
_seed = _int_at_least(0, "a non-negative integer")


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


def _shown_default(value) -> str:
    """A field's default as the help shows it."""
    if value is None or value == ():
        return "none"
    if isinstance(value, bool):
        return "on" if value else "off"
    if isinstance(value, tuple):
        return " ".join(str(v) for v in value)
    return str(value)


def _add_config_options(r: argparse.ArgumentParser) -> None:
    """`run`'s arguments, one per `ExperimentConfig` field (`bbn.engine.config.config_fields`: name,
    type, default, docstring); every option defaults to None, "not given", so that `--quick` and the
    config's own defaults apply under it."""
    from .engine.config import EXPERIMENTS, ExperimentConfig, config_fields

    for name, kind, default, doc in config_fields(ExperimentConfig):
        if name in _NOT_OPTIONS:
            continue
        flag, note = _flag(name), _NOTES.get(name)
        text = (doc.rstrip(".") + (f"; {note}" if note else "")).replace("%", "%%")
        if name == "name":
            r.add_argument(flag, help=f"{text}: {', '.join(EXPERIMENTS)}")
            continue
        text += f" (default: {_shown_default(default)})"
        kw: dict = {"dest": name, "default": None, "help": text}
        if kind is bool:
            kw["action"] = "store_true"
        elif kind is int:
            kw.update(type=(_seed if name == "seed" else _integer)(flag), metavar="N")
        elif get_origin(kind) is Literal:
            kw["choices"] = get_args(kind)
        elif name == "agents":
            kw.update(nargs="+", metavar="NAME")
        elif name == "red":
            kw.update(type=_cells, metavar="CELLS")
        elif name == "overrides":
            kw.update(action="append", metavar="AGENT.PARAM=VALUE")
        elif name == "conventions":
            from .agents import CONVENTIONS

            kw["metavar"] = "{" + ",".join(CONVENTIONS) + "}"
        else:  # a file name
            kw.update(type=_path(flag), metavar="FILE.npz")
        r.add_argument(flag, **kw)


def _build_parser() -> _Parser:
    from .pipeline import add_arguments  # the step names only: no step module loads

    p = _Parser(prog="python -m bbn", description="Bellmanian Bandit Network reproduction.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    r = sub.add_parser("run", help="run an experiment and write <experiment>.npz and .json (see --out)")
    _add_config_options(r)
    r.add_argument(
        "--out",
        type=_path("--out"),
        metavar="DIR",
        help="output directory (default: the committed data/ of the project root when it holds this "
        "very config, reused and never rewritten; else build/quick/data for the plain --quick preset, "
        "else build/runs/EXPERIMENT-CONFIGHASH; only `python -m bbn data` writes data/)",
    )
    r.add_argument(
        "--root",
        type=_path("--root"),
        metavar="DIR",
        help="project root (default: $BBN_ROOT, else the "
        "repository holding the current directory, else the current directory)",
    )
    r.add_argument("--force", action="store_true", help="recompute even if cached data match the config")
    r.add_argument(
        "--quick",
        action="store_true",
        help="the quick preset (smoke test): "
        f"{', '.join(f'{_flag(k)} {v}' for k, v in _quick().items())}; options given explicitly still win",
    )
    r.add_argument("--quiet", action="store_true", help="no progress bar or summary")

    d = sub.add_parser("data", help="run the data steps every notebook reads (make data), cached")
    add_arguments(d)

    w = sub.add_parser(
        "world", help="write the generated world of `run --seed N` as .npz (P, R, start, horizon, V_star)"
    )
    w.add_argument("--seed", type=_seed("--seed"), default=0, help="root seed of the experiment (as `run --seed`)")
    w.add_argument(
        "--run",
        type=_seed("--run"),
        metavar="I",
        help="the world of run I of `run --world-per-run` (default: the world all runs share)",
    )
    w.add_argument("--red", type=_cells, metavar="CELLS", help="cells the changes touch (as `run --red`)")
    w.add_argument("--out", type=_path("--out"), required=True, metavar="FILE.npz", help="output file")
    w.add_argument("--no-require-path", action="store_true", help="do not resample until the figure's path is optimal")

    sub.add_parser("agents", help="list agents with their parameters, defaults and meanings")
    return p


def _quick() -> dict:
    from .engine.config import QUICK

    return QUICK


def run_folder(cfg, root: Path) -> Path:
    """Where ``run`` writes `cfg` when no ``--out`` is given (under `root`, the project root):
    ``build/quick/data`` for the plain quick preset (the folder of ``python -m bbn data --quick``),
    else ``build/runs/<experiment>-<config hash>``.  Never the committed ``data/``, which only the
    data steps write (``run`` reuses a result there when it is of the same config)."""
    from .engine.config import ExperimentConfig

    if cfg == ExperimentConfig(cfg.name).quick():
        return Path(root) / "build" / "quick" / "data"
    return Path(root) / "build" / "runs" / f"{cfg.name}-{cfg.hash()}"


def _root_origin(args: argparse.Namespace) -> str:
    """How the user chose the project root, for a message: the flag, the variable, or neither."""
    if args.root is not None:
        return f"`--root` {shlex.quote(args.root)}"
    root = shlex.quote(str(io.paths().root))
    if os.environ.get(io.ROOT_ENV, "").strip():
        return f"the project root {root} (from ${io.ROOT_ENV})"
    return f"the project root {root} (found from the working directory)"


def _config(args: argparse.Namespace):
    """The `ExperimentConfig` of `run`'s arguments: the options given, over the `--quick` preset,
    over the config's defaults."""
    from .engine.config import QUICK, ExperimentConfig, config_fields, parse_override

    given = {
        name: getattr(args, name)
        for name, *_ in config_fields(ExperimentConfig)
        if name not in _NOT_OPTIONS and getattr(args, name, None) is not None
    }
    given["name"] = args.experiment
    if "agents" in given:
        given["agents"] = tuple(given["agents"])
    agents = given.get("agents", ExperimentConfig.__dataclass_fields__["agents"].default)
    if "overrides" in given:
        given["overrides"] = tuple(parse_override(o, agents) for o in given["overrides"])
    return ExperimentConfig(**{**(QUICK if args.quick else {}), **given})


def _cmd_run(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except ValueError as exc:  # the lower layers name config fields; the user gave flags
        raise ValueError(_flag_names(str(exc))) from None


def _run(args: argparse.Namespace) -> int:
    origin = _root_origin(args)  # before --root is applied: set_root sets $BBN_ROOT
    if args.root is not None:
        io.set_root(args.root)  # first: the folders below, and the sidecar's git commit, are the given root's
    from .engine.experiments import check_memory, data_paths, experiment_cached, run

    cfg = _config(args)
    if cfg.world_file:
        from .world.mdp import load_world

        world = Path(cfg.world_file)
        if not world.is_file():  # the engine would also look under the project root: the CLI does not
            raise ValueError(
                f"`--world` file not found: {shlex.quote(str(world))} (a relative path is read from "
                f"the working directory, {shlex.quote(os.getcwd())})"
            )
        load_world(world)  # fail before any work on a malformed world
    check_memory(cfg)  # a too-large request fails before any folder is made
    paths = io.paths()
    if args.out is not None:
        out = io.check_writable(Path(args.out), "--out")
    else:
        if not args.force and experiment_cached(
            cfg, paths.data, warn=False
        ):  # the committed result: reused, not rewritten
            if not args.quiet:
                print(f"up to date (same config hash): {data_paths(cfg.name, paths.data)[0]}")
            return 0
        try:
            out = io.check_writable(run_folder(cfg, paths.root), named=f"{origin}: its folder")
        except ValueError as exc:
            raise ValueError(f"{exc}; choose another folder with `--out DIR`") from None
    path, computed = run(cfg, out, force=args.force, progress=None if not args.quiet else False)
    if not args.quiet:
        where = "" if args.out is not None else " (not data/: only `python -m bbn data` writes it; --out DIR to choose)"
        print(f"{'wrote' if computed else 'up to date (same config hash):'} {path}{where if computed else ''}")
    return 0


def _cmd_world(args: argparse.Namespace) -> int:
    from .engine.runner import worlds_for_runs
    from .world.gridworld import GridConfig
    from .world.mdp import policy_iteration, save_world

    if args.run is not None and args.run < 0:
        raise ValueError(f"`--run` must be a run index >= 0; got {args.run}")
    out = Path(args.out)
    if out.is_dir():
        raise ValueError(
            f"`--out` {shlex.quote(str(out))} is a directory: give a file name, e.g. "
            f"{shlex.quote(str(out / 'world.npz'))}"
        )
    io.check_writable(out.parent if str(out.parent) else Path("."))
    grid = GridConfig(require_path=not args.no_require_path, red=args.red)
    # the very world `run --seed N` (or run I of `run --world-per-run`) uses: same keyed stream
    (mdp,), (n,) = worlds_for_runs(
        [args.run or 0], args.seed, world=None, world_per_run=args.run is not None, grid=grid
    )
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
