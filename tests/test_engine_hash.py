"""The engine hash (`bbn.io.source_hash`): a cached result is invalidated by a change that can change
its numbers, and by nothing else.

Edits are made to a copy of the package in a temporary folder (or to a module written there),
never to the real tree.
"""

from __future__ import annotations

import importlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from bbn import io
from bbn.agents import INDICES, REGISTRY, AgentSpec
from bbn.engine.config import ExperimentConfig

SRC = Path(__file__).resolve().parents[1] / "src"


@pytest.fixture
def pkg(tmp_path):
    copy = tmp_path / "src" / "bbn"
    shutil.copytree(SRC / "bbn", copy, ignore=shutil.ignore_patterns("__pycache__"))
    return copy


def _edit(path: Path, old: str, new: str) -> None:
    """Replace the first `old` in the file at `path` by `new`."""
    text = path.read_text()
    assert old in text, (path, old)
    path.write_text(text.replace(old, new, 1))


CFG = ExperimentConfig("stationary")


def test_the_copy_hashes_like_the_package(pkg):
    assert CFG.source_hash(pkg) == CFG.source_hash()


@pytest.mark.parametrize(
    "module, old, new",
    [
        ("engine/runner.py", '"""The one run loop', '"""The single run loop'),  # a module docstring
        (
            "engine/config.py",
            '"""Setting i, ii or iii of the paper\'s section 5."""',
            '"""The setting."""',
        ),  # a field's
        (
            "world/planners.py",
            '"""(Q, sweeps): value iteration',
            '"""(Q, sweeps): plain value iteration',
        ),  # a function's
        ("engine/runner.py", "\n\n", "\n\n# a new comment\n\n"),
        ("world/planners.py", "  # evaluations, solves", "  # counts of evaluations and solves"),
        ("agents/bbn.py", "import numpy as np\n", "import numpy as np  # arrays\n\n\n"),  # layout
    ],
    ids=["module-docstring", "field-docstring", "function-docstring", "new-comment", "edited-comment", "layout"],
)
def test_a_docstring_or_comment_edit_reuses_the_cache(pkg, module, old, new):
    base = CFG.source_hash(pkg)
    text = (pkg / module).read_text()
    (pkg / module).write_text(text.replace(old, new, 1))
    assert (pkg / module).read_text() != text
    assert CFG.source_hash(pkg) == base


@pytest.mark.parametrize(
    "module, old, new",
    [
        ("engine/experiments.py", "_MODEL_COPIES = 8", "_MODEL_COPIES = 9"),  # a constant of an engine module
        ("engine/runner.py", '"env": 1,', '"env": 5,'),
        ("world/compiled.py", "EPS = 2.0**-52", "EPS = 2.0**-51"),  # the compiled planner of the baselines
        ("world/mdp.py", "\n\ndef ", "\n\nEXTRA = 1\n\n\ndef "),
        ("io/files.py", "\n\ndef ", "\n\nEXTRA = 1\n\n\ndef "),
    ],
    ids=["experiments-constant", "runner-constant", "planner", "world", "io"],
)
def test_a_code_edit_the_experiment_can_run_changes_the_hash(pkg, module, old, new):
    base = CFG.source_hash(pkg)
    text = (pkg / module).read_text()
    (pkg / module).write_text(text.replace(old, new, 1))
    assert (pkg / module).read_text() != text, f"{old!r} is no longer in {module}"
    assert CFG.source_hash(pkg) != base


def test_every_module_an_experiment_can_run_is_hashed_and_no_other(pkg):
    base = CFG.source_hash(pkg)
    closure = set(io.import_closure(["bbn.engine.experiments"], pkg))
    for must in (
        "bbn.engine.experiments",
        "bbn.engine.runner",
        "bbn.io",
        "bbn.io.files",
        "bbn.io.results",
        "bbn.agents",
        "bbn.agents.bbn",
        "bbn.agents.planning",
        "bbn.agents.planners",
        "bbn.agents.slots",
        "bbn.agents.klucb",
        "bbn.world.mdp",
        "bbn.world.gridworld",
        "bbn.world.schedules",
        "bbn.world.slots",
    ):
        assert must in closure, must
    for never in ("bbn.cli", "bbn.report.plots", "bbn.analysis.claims", "bbn.analysis.sweeps", "bbn.pipeline.steps"):
        assert never not in closure, never
    for path in sorted(pkg.rglob("*.py")):
        rel = path.relative_to(pkg.parent).with_suffix("").parts
        name = ".".join(rel[:-1] if rel[-1] == "__init__" else rel)
        text = path.read_text()
        path.write_text(text + "\nCHANGED = 1\n")
        assert (CFG.source_hash(pkg) != base) == (name in closure), name
        path.write_text(text)
    assert CFG.source_hash(pkg) == base


def test_a_module_is_hashed_once_the_engine_imports_it(pkg):
    base = CFG.source_hash(pkg)
    (pkg / "engine" / "extra.py").write_text("FACTOR = 1\n")
    assert CFG.source_hash(pkg) == base  # imported by nothing: cannot change a number
    _edit(pkg / "engine" / "runner.py", "import numpy as np\n", "import numpy as np\n\nfrom . import extra\n")
    imported = CFG.source_hash(pkg)
    assert imported != base
    (pkg / "engine" / "extra.py").write_text("FACTOR = 2\n")
    assert CFG.source_hash(pkg) != imported


def test_the_other_results_hash_their_own_computation(pkg):
    sweeps_before = io.source_hash(["bbn.analysis.sweeps"], pkg=pkg)
    experiment_before = CFG.source_hash(pkg)
    _edit(pkg / "analysis" / "sweeps.py", "\n\ndef ", "\n\nEXTRA = 1\n\n\ndef ")
    assert io.source_hash(["bbn.analysis.sweeps"], pkg=pkg) != sweeps_before  # the sweeps are recomputed
    assert CFG.source_hash(pkg) == experiment_before  # the experiments are not
    report = io.source_hash(["bbn.report.plots"], pkg=pkg)
    _edit(pkg / "report" / "plots.py", "\n\ndef ", "\n\nEXTRA = 1\n\n\ndef ")
    assert io.source_hash(["bbn.report.plots"], pkg=pkg) != report
    assert (
        CFG.source_hash(pkg) == experiment_before and io.source_hash(["bbn.analysis.sweeps"], pkg=pkg) != sweeps_before
    )


# --- code registered from outside the package -------------------------------------------------------
AGENT_MODULE = '''"""A toy agent registered from outside the package."""
from dataclasses import dataclass

from bbn.agents.bbn import BBNAgent, BBNConfig

BONUS = 1.0  # the constant the test edits


@dataclass(frozen=True)
class ToyConfig(BBNConfig):
    """BBN, unchanged but for its name."""


class ToyAgent(BBNAgent):
    """BBN with a constant of its own."""

    bonus = BONUS
'''

INDEX_MODULE = '''"""A bandit index registered from outside the package."""
import numpy as np


def toy_index(q, n_sa, n_s, c):
    """The greedy index: Q alone."""
    return q + 0.0 * np.sqrt(n_sa)
'''


@pytest.fixture
def outside(tmp_path, monkeypatch):
    """A folder outside the package on sys.path, where the test writes modules."""
    folder = tmp_path / "elsewhere"
    folder.mkdir()
    monkeypatch.syspath_prepend(str(folder))
    yield folder
    for name in ("toy_agent_mod", "toy_index_mod"):
        sys.modules.pop(name, None)


def test_an_agent_registered_from_outside_the_package_is_hashed(outside, monkeypatch):
    path = outside / "toy_agent_mod.py"
    path.write_text(AGENT_MODULE)
    mod = importlib.import_module("toy_agent_mod")
    monkeypatch.setitem(REGISTRY, "toy", AgentSpec(mod.ToyConfig, mod.ToyAgent, "a toy"))
    cfg = ExperimentConfig("stationary", agents=("bbn", "toy"))
    base = cfg.source_hash()
    assert base != ExperimentConfig("stationary", agents=("bbn",)).source_hash()
    _edit(path, '"""BBN with a constant of its own."""', '"""BBN with its own constant."""')
    assert cfg.source_hash() == base  # a docstring: reused
    _edit(path, "BONUS = 1.0", "BONUS = 2.0")
    assert cfg.source_hash() != base  # read from the file now, not from the imported module


def test_a_bandit_index_registered_from_outside_the_package_is_hashed(outside, monkeypatch):
    path = outside / "toy_index_mod.py"
    path.write_text(INDEX_MODULE)
    mod = importlib.import_module("toy_index_mod")
    monkeypatch.setitem(INDICES, "toy-index", mod.toy_index)
    cfg = ExperimentConfig("stationary", agents=("bbn",), overrides=(("bbn", "index", "toy-index"),))
    base = cfg.source_hash()
    assert base != ExperimentConfig("stationary", agents=("bbn",)).source_hash()
    _edit(path, '"""The greedy index: Q alone."""', '"""Q, and no bonus."""')
    assert cfg.source_hash() == base
    _edit(path, "0.0 * np.sqrt", "0.5 * np.sqrt")
    assert cfg.source_hash() != base


def test_code_without_a_source_file_is_never_reused_by_another_object(monkeypatch):
    namespace: dict = {"__name__": "__main__"}  # as a class typed into a notebook
    exec("from bbn.agents.bbn import BBNAgent, BBNConfig\nclass A(BBNAgent):\n    pass\n", namespace)
    monkeypatch.setitem(sys.modules, "__main__", type(sys)("__main__"))  # no __file__
    monkeypatch.setitem(REGISTRY, "typed", AgentSpec(REGISTRY["bbn"].config_cls, namespace["A"], "typed"))
    cfg = ExperimentConfig("stationary", agents=("typed",))
    first = cfg.source_hash()
    assert cfg.source_hash() == first  # the same object in the same process
    exec("class A(BBNAgent):\n    pass\n", namespace)  # typed again: another object
    monkeypatch.setitem(REGISTRY, "typed", AgentSpec(REGISTRY["bbn"].config_cls, namespace["A"], "typed"))
    assert cfg.source_hash() != first


# --- the cache itself, end to end ---------------------------------------------------------------------
def test_a_run_is_reused_after_a_docstring_edit_and_recomputed_after_a_code_edit(pkg, tmp_path):
    env = {**os.environ, "PYTHONPATH": str(pkg.parent)}  # the copy before the installed package
    cmd = [
        sys.executable,
        "-m",
        "bbn",
        "run",
        "stationary",
        "--runs",
        "2",
        "--steps",
        "20",
        "--agents",
        "bbn",
        "--out",
        str(tmp_path / "out"),
    ]

    def run() -> str:
        res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
        assert res.returncode == 0, res.stderr
        return res.stdout

    assert "wrote" in run()
    meta = json.loads((tmp_path / "out" / "stationary.json").read_text())
    assert meta["source_hash"] == ExperimentConfig("stationary", agents=("bbn",)).source_hash(pkg)
    _edit(pkg / "world" / "planners.py", '"""(Q, sweeps): value iteration', '"""(Q, sweeps): value iteration,')
    _edit(pkg / "engine" / "runner.py", "\n\n", "\n\n# why: nothing\n\n")
    assert "up to date" in run()
    _edit(pkg / "engine" / "experiments.py", "_MODEL_COPIES = 8", "_MODEL_COPIES = 9")
    assert "wrote" in run()


# -- the same hash under every supported Python ---------------------------------------------------
_SAMPLE = '''"""Doc."""
import numpy as np


def f(x: int = 1, *a, **k) -> int:
    """Doc."""
    return f"{x!r:>3}" + "a" "b"


class C(np.ndarray, metaclass=type):
    y: int = 2
'''

#: `normalised_source(_SAMPLE)`, the same text under Python 3.11, 3.12 and 3.13 (`ast.dump` is not:
#: 3.12 adds ``type_params``, 3.13 omits empty fields), so committed results are current on each.
_SAMPLE_NORMALISED = (
    "Module(body=[Import(names=[alias(name='numpy', asname='np')]), FunctionDef(name='f', "
    "args=arguments(args=[arg(arg='x', annotation=Name(id='int', ctx=Load()))], vararg=arg(arg='a'), "
    "kwarg=arg(arg='k'), defaults=[Constant(value=1)]), body=[Return(value=BinOp(left=JoinedStr("
    "values=[FormattedValue(value=Name(id='x', ctx=Load()), conversion=114, format_spec=JoinedStr("
    "values=[Constant(value='>3')]))]), op=Add(), right=Constant(value='ab')))], returns=Name(id='int', "
    "ctx=Load())), ClassDef(name='C', bases=[Attribute(value=Name(id='np', ctx=Load()), attr='ndarray', "
    "ctx=Load())], keywords=[keyword(arg='metaclass', value=Name(id='type', ctx=Load()))], "
    "body=[AnnAssign(target=Name(id='y', ctx=Store()), annotation=Name(id='int', ctx=Load()), "
    "value=Constant(value=2), simple=1)])])"
)


def test_the_normalised_source_is_the_same_under_every_python():
    assert io.normalised_source(_SAMPLE) == _SAMPLE_NORMALISED


def test_module_digests_are_kept_on_disk_by_content(tmp_path, monkeypatch):
    """A process reads each module's digest from the disk cache instead of parsing it again; the key
    is the module's exact bytes, a malformed entry is computed again, an unwritable folder is no cache."""
    from bbn.io import source

    monkeypatch.setattr(source, "digest_cache_dir", lambda: tmp_path / "digests")
    source._parsed.cache_clear()
    want = CFG.source_hash()
    entries = sorted((tmp_path / "digests").glob("*.json"))
    assert entries and all(json.loads(e.read_text())["digest"] for e in entries)

    def no_parsing(*args):
        raise AssertionError("parsed although the digest is kept")

    source._parsed.cache_clear()
    with monkeypatch.context() as m:
        m.setattr(source, "_parse", no_parsing)
        assert CFG.source_hash() == want  # a new process: every digest read from disk
    entries[0].write_text("{not json")
    source._parsed.cache_clear()
    assert CFG.source_hash() == want and json.loads(entries[0].read_text())["digest"]  # recomputed, rewritten
    monkeypatch.setattr(source, "digest_cache_dir", lambda: tmp_path / "file" / "digests")
    (tmp_path / "file").write_text("a file, not a folder")
    source._parsed.cache_clear()
    assert CFG.source_hash() == want  # no cache at all
    source._parsed.cache_clear()


def test_the_census_hashes_its_computation_and_not_the_benchmark():
    """The census's module imports the world generator and value iteration only: an edit of the
    benchmark (which the KL-UCB speed step imports) leaves the committed census valid."""
    from bbn.io import import_closure

    closure = import_closure(["bbn.pipeline.census"])
    assert "bbn.world.gridworld" in closure and "bbn.world.mdp" in closure
    assert "bbn.report.bench" not in closure and "bbn.pipeline.steps" not in closure
    assert "bbn.report.bench" in import_closure(["bbn.pipeline.steps"])
