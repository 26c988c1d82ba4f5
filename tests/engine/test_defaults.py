"""One source of every experiment default: `ExperimentConfig`'s fields are the config, the
command line's options and their help; no other module repeats a default."""

from __future__ import annotations

import ast
from dataclasses import MISSING, fields
from pathlib import Path

import pytest

from bbn import cli
from bbn.engine.config import EXPERIMENTS, SETTINGS, ExperimentConfig, config_fields
from bbn.engine.runner import RunSpec

PKG = Path(__file__).resolve().parents[2] / "src" / "bbn"


def _run_options() -> dict[str, object]:
    """dest -> argparse action of `run`'s options."""
    parser = cli._build_parser()
    (sub,) = [a for a in parser._actions if a.dest == "command"]
    return {a.dest: a for a in sub.choices["run"]._actions}


def test_every_field_is_an_option_whose_help_shows_its_default_and_docstring():
    options = _run_options()
    for name, _, default, doc in config_fields():
        if name in cli._NOT_OPTIONS:
            continue
        action = options["experiment" if name == "name" else name]
        text = " ".join(action.help.split())
        assert doc.rstrip(".") in text, (name, text)  # the field docstring is the help
        if default is MISSING:  # the setting: its names, from the registry
            assert all(e in text for e in EXPERIMENTS)
        elif isinstance(default, bool):
            assert text.endswith(f"(default: {'on' if default else 'off'})"), text
        elif default is None or default == ():
            assert text.endswith("(default: none)"), text
        elif isinstance(default, tuple):
            assert text.endswith(f"(default: {' '.join(map(str, default))})"), text
        else:
            assert text.endswith(f"(default: {default})"), text
        assert action.default is None  # "not given": the config's default applies, from one place


def test_the_rendered_help_shows_each_default(capsys):
    with pytest.raises(SystemExit):
        cli.main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split()).split(" options: ", 1)[1]  # after the usage line
    for flag, field in (
        ("--runs N", "n_runs"),
        ("--steps N", "n_steps"),
        ("--period N", "period"),
        ("--change-step N", "change_step"),
        ("--eval-every N", "eval_every"),
    ):
        default = ExperimentConfig.__dataclass_fields__[field].default
        own = text.split(f"{flag} ", 1)[1].split(" --", 1)[0]  # this option's help
        assert own.endswith(f"(default: {default})"), (flag, own)


def test_an_option_left_out_takes_the_config_default_and_quick_sits_between():
    from dataclasses import replace

    parse = cli._build_parser().parse_args
    assert cli._config(parse(["run", "periodic-change"])) == ExperimentConfig("periodic-change")
    got = cli._config(parse(["run", "periodic-change", "--quick", "--period", "7", "--seed", "3"]))
    assert got == replace(ExperimentConfig("periodic-change", seed=3).quick(), period=7)


def test_the_run_loop_and_the_sweeps_take_their_defaults_from_the_config():
    from bbn.analysis.sweep_grid import Sweep

    cfg = ExperimentConfig("stationary")
    spec = RunSpec()
    assert (spec.n_runs, spec.n_steps, spec.seed, spec.eval_every) == (
        cfg.n_runs,
        cfg.n_steps,
        cfg.seed,
        cfg.eval_every,
    )
    sweep = {f.name: f.default for f in fields(Sweep)}
    for name in ("n_runs", "n_steps", "seed", "change_step", "period", "world_per_run"):
        assert sweep[name] == getattr(cfg, name), name


def test_settings_are_a_registry_of_schedule_builders():
    assert EXPERIMENTS == tuple(SETTINGS) == ("stationary", "single-change", "periodic-change")
    cfg = ExperimentConfig("single-change", change_step=77, red=(6, 7))
    assert (cfg.schedule().step, cfg.schedule().cells) == (77, (6, 7))
    assert ExperimentConfig("periodic-change", period=33).schedule().period == 33
    assert ExperimentConfig("stationary").schedule().change_steps(1000) == []


#: The defaults that must be written once, in `ExperimentConfig`.
ONCE = {"n_runs": 20, "n_steps": 3000, "change_step": 900, "period": 200, "eval_every": 10}
#: Sizes that share a name with a config field and are not the experiment's: (module, class or function).
OTHERS = {("bbn.pipeline.steps", "SpeedConfig"): "the size of a timing (the KL-UCB speed), not of an experiment"}


def _repeated_defaults(path: Path) -> list[str]:
    """Every parameter default, dataclass field default or keyword argument of `path` that gives
    one of the `ONCE` names its config default as a literal, as ``'module:owner:name'``."""
    module = ".".join(path.relative_to(PKG.parent).with_suffix("").parts)
    found = []

    def literal(node, name) -> bool:
        return isinstance(node, ast.Constant) and type(node.value) is int and node.value == ONCE.get(name)

    def visit(node, owner):
        for child in ast.iter_child_nodes(node):
            here = child.name if isinstance(child, (ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) else owner
            if (module, here) in OTHERS:
                continue
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                a = child.args
                pos = a.posonlyargs + a.args
                pairs = list(zip(pos[len(pos) - len(a.defaults) :], a.defaults))
                pairs += [(k, d) for k, d in zip(a.kwonlyargs, a.kw_defaults) if d is not None]
                found.extend(f"{module}:{here}:{k.arg}" for k, d in pairs if literal(d, k.arg))
            if (
                isinstance(child, ast.AnnAssign)
                and isinstance(child.target, ast.Name)
                and literal(child.value, child.target.id)
            ):
                found.append(f"{module}:{here}:{child.target.id}")
            if isinstance(child, ast.Call):
                found.extend(f"{module}:{here}:{k.arg}" for k in child.keywords if literal(k.value, k.arg))
            visit(child, here)

    visit(ast.parse(path.read_text()), "")
    return found


def test_no_module_repeats_an_experiment_default():
    found = [hit for p in sorted(PKG.rglob("*.py")) for hit in _repeated_defaults(p)]
    assert sorted(found) == sorted(f"bbn.engine.config:ExperimentConfig:{n}" for n in ONCE), found


def test_the_check_finds_a_repeated_default(tmp_path):
    fake = PKG / "engine" / "config.py"  # its own fields are found: the check can fail
    assert len(_repeated_defaults(fake)) == len(ONCE)
