"""The "Extending" promise of paper/engineering.md (the README links it): a new index or agent is one
module with its registration
lines, found without editing any list, and then runs through the CLI and the experiments unchanged.

The recipe is checked as a stranger would use it: the document's own module is written into a copy
of `src/` and run by a new Python process (nothing of this test process is registered there)."""

import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from bbn.agents import INDICES, REGISTRY, AgentConfig, AgentSpec, CountModel, register, register_index
from bbn.agents.bbn import BBNAgent, BBNConfig
from bbn.agents.equations import argmax_random
from bbn.cli import main
from bbn.engine.config import QUICK, ExperimentConfig
from bbn.engine.experiments import load, run

TOY_NAMES = ("bbn-greedy-toy", "uniform-toy")
REPO = Path(__file__).resolve().parents[2]


# -- the README's recipe, in a fresh process --------------------------------------------------------
def _readme_block(first_line: str) -> str:
    """The code block of the Extending section (paper/engineering.md) that starts with `first_line`, dedented."""
    readme = (REPO / "paper" / "engineering.md").read_text()
    section = readme[readme.index("## Extending") :]
    section = section[: section.index("\n## ", 5)]
    for block in re.findall(r"```\w*\n(.*?)```", section, flags=re.S):
        code = textwrap.dedent(block)
        if code.startswith(first_line):
            return code
    raise AssertionError(f"no code block starting with {first_line!r} in the Extending section of paper/engineering.md")


def _copy_tree(tmp_path: Path) -> Path:
    """A copy of `src/` (the package only) in `tmp_path`; returns the folder to put on PYTHONPATH."""
    src = tmp_path / "src"
    shutil.copytree(REPO / "src" / "bbn", src / "bbn", ignore=shutil.ignore_patterns("__pycache__"))
    return src


def _python(code: str, tmp_path: Path, *paths: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(str(p) for p in paths), "BBN_ROOT": str(tmp_path)}
    return subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300
    )


def test_the_readme_recipe_works_in_a_fresh_process(tmp_path):
    src = _copy_tree(tmp_path)
    module = _readme_block("# src/bbn/agents/moss.py")
    (src / "bbn" / "agents" / "moss.py").write_text(module)
    out = tmp_path / "out"
    code = f"""
import sys, bbn
assert bbn.__file__.startswith({str(src)!r}), bbn.__file__  # the copy, not the installed package
from bbn.cli import main
rc = main(["run", "stationary", "--quick", "--agents", "bbn", "bbn-moss", "--set", "bbn-moss.C=2.5",
           "--out", {str(out)!r}, "--quiet"])
rc = rc or main(["run", "stationary", "--quick", "--agents", "bbn", "--set", "bbn.index=moss",
                 "--out", {str(out / "index")!r}, "--quiet"])
main(["agents"])
# the README's sweep, at the quick size
from bbn.analysis.sweeps import Sweep, run_sweeps
sweep = Sweep("stationary", "bbn-moss", {{"C": (1.25, 2.5, 5.0, 10.0), "gamma": (0.9, 0.95)}}).quick()
(result,) = run_sweeps([sweep], {str(out / "sweep")!r}, progress=False)
assert result.mean("cum_reward_final").shape == (4, 2)
sys.exit(rc)
"""
    assert 'Sweep("stationary", "bbn-moss", {"C": (1.25, 2.5, 5.0, 10.0), "gamma": (0.9, 0.95)})' in _readme_block(
        "from bbn.analysis.sweeps import Sweep, run_sweeps"
    )  # the sweep below is the README's
    res = _python(code, tmp_path, src)
    assert res.returncode == 0, res.stderr[-3000:]
    assert "bbn-moss: BBN with the MOSS index" in res.stdout
    meta = json.loads((out / "stationary.json").read_text())
    assert meta["config"]["agent_configs"]["bbn-moss"]["index"] == "moss"
    assert meta["config"]["agent_configs"]["bbn-moss"]["C"] == 2.5
    with np.load(out / "stationary.npz") as f:
        assert list(f["agents"]) == ["bbn", "bbn-moss"]
        bbn, moss = f["reward_ext"]
        assert np.isfinite(f["transition_error_l1"]).all()
    assert not np.array_equal(bbn, moss)  # another index: another agent
    meta = json.loads((out / "index" / "stationary.json").read_text())
    assert meta["config"]["agent_configs"]["bbn"]["index"] == "moss"


def test_without_discovery_the_recipe_fails_as_it_used_to(tmp_path):
    """The copy is really what runs: remove the discovery line and the new module is not found."""
    src = _copy_tree(tmp_path)
    (src / "bbn" / "agents" / "moss.py").write_text(_readme_block("# src/bbn/agents/moss.py"))
    init = src / "bbn" / "agents" / "__init__.py"
    text = init.read_text()
    assert "\ndiscover()" in text
    init.write_text(text.replace("\ndiscover()", "\npass  # discover()"))
    res = _python("from bbn.agents import make_config; make_config('bbn-moss')", tmp_path, src)
    assert res.returncode != 0 and "bbn-moss" in res.stderr


def _dist(site: Path, name: str, module: str, code: str, entry: str) -> None:
    """An installed distribution in `site`: its module and a dist-info with one `bbn.agents` entry point."""
    info = site / f"{name}-0.1.dist-info"
    info.mkdir(parents=True)
    (site / f"{module}.py").write_text(code)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[bbn.agents]\n{name} = {entry}\n")


def test_an_entry_point_of_another_package_registers_its_agent(tmp_path):
    site = tmp_path / "site"
    module = _readme_block("# src/bbn/agents/moss.py").replace("bbn-moss", "bbn-moss-ext")
    _dist(site, "moss_ext", "moss_ext", module, "moss_ext")
    _dist(
        site,
        "fn_ext",
        "fn_ext",
        "from bbn.agents import AgentSpec, register\n"
        "from bbn.agents.bbn import BBNAgent, BBNConfig\n"
        "def setup():\n    register('bbn-fn-ext', AgentSpec(BBNConfig, BBNAgent, 'registered by a function'))\n",
        "fn_ext:setup",
    )
    res = _python(
        "from bbn.agents import REGISTRY, make_config\n"
        "print(sorted(n for n in REGISTRY if n.endswith('-ext')), make_config('bbn-moss-ext').index)",
        tmp_path,
        site,
        REPO / "src",
    )
    assert res.returncode == 0, res.stderr[-3000:]
    assert res.stdout.split() == ["['bbn-fn-ext',", "'bbn-moss-ext']", "moss"]


def test_a_broken_entry_point_names_itself(tmp_path):
    site = tmp_path / "site"
    _dist(site, "broken_ext", "broken_ext", "raise RuntimeError('boom')\n", "broken_ext")
    res = _python("import bbn.agents", tmp_path, site, REPO / "src")
    assert res.returncode != 0
    assert (
        "entry point 'broken_ext' = 'broken_ext' of group bbn.agents failed to load: RuntimeError: boom" in res.stderr
    )


# -- "the module": what a contributor writes ------------------------------------------------------
def greedy_toy_index(q, n_s, n_sa, C):
    """A bandit index with no exploration bonus: Q itself, +inf for an untried arm."""
    return np.where(n_sa > 0, q, np.inf)


@dataclass(frozen=True)
class UniformToyConfig(AgentConfig):
    """A toy agent that acts uniformly at random."""

    stay_bias: float = 0.0
    FIELD_DOCS: ClassVar[dict[str, str]] = {"stay_bias": "added to the last action's score (0: uniform)"}


class UniformToyAgent(CountModel):
    """Learns the count model (so the transition error is measured) and acts at random."""

    def __init__(self, config, n_runs, n_states, n_actions):
        super().__init__(n_runs, n_states, n_actions)
        self.config = config
        self._score = np.zeros((n_runs, n_actions))
        self._score[:, -1] = config.stay_bias

    def act(self, s, u, t):
        return argmax_random(self._score + u, u)

    def update(self, s, a, r, s_next, t):
        self.observe(s, a, r, s_next)


@pytest.fixture
def toys():
    """Register the toys the README way, and remove them afterwards (no leak into other tests)."""
    registry, indices = dict(REGISTRY), dict(INDICES)
    # -- "the registration lines" --
    register_index("greedy-toy", greedy_toy_index)
    register("bbn-greedy-toy", AgentSpec(BBNConfig, BBNAgent, "BBN without bonus", defaults=(("index", "greedy-toy"),)))
    register("uniform-toy", AgentSpec(UniformToyConfig, UniformToyAgent, "uniformly random actions"))
    yield
    REGISTRY.clear()
    REGISTRY.update(registry)
    INDICES.clear()
    INDICES.update(indices)


def test_a_toy_index_and_agent_run_through_the_cli(toys, tmp_path, capsys):
    rc = main(["run", "stationary", "--quick", "--agents", *TOY_NAMES, "--out", str(tmp_path), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    arrays, meta = load("stationary", tmp_path)
    assert list(arrays["agents"]) == list(TOY_NAMES)
    assert arrays["reward_ext"].shape == (2, QUICK["n_runs"], QUICK["n_steps"])
    assert np.isfinite(arrays["transition_error_l1"]).all()
    assert meta["config"]["agent_configs"]["bbn-greedy-toy"]["index"] == "greedy-toy"
    # the CLI knows their parameters too
    rc = main(
        [
            "run",
            "stationary",
            "--quick",
            "--agents",
            "uniform-toy",
            "--set",
            "uniform-toy.stay_bias=2",
            "--out",
            str(tmp_path / "b"),
            "--quiet",
        ]
    )
    assert rc == 0
    arrays, _ = load("stationary", tmp_path / "b")
    assert np.isfinite(arrays["reward_ext"]).all()
    main(["agents"])
    assert "uniform-toy: uniformly random actions" in capsys.readouterr().out


def test_a_toy_agent_runs_through_a_quick_experiment(toys, tmp_path):
    cfg = ExperimentConfig("single-change", agents=("bbn", "bbn-greedy-toy")).quick()
    path, computed = run(cfg, tmp_path, progress=False)
    assert computed and path.is_file()
    arrays, _ = load("single-change", tmp_path)
    bbn, greedy = arrays["reward_ext"]
    assert not np.array_equal(bbn, greedy)  # no bonus: a different agent
    # a greedy index tries every arm once, then never explores: its Q ordering decides
    assert run(cfg, tmp_path, progress=False)[1] is False  # cached like any agent


def test_registration_does_not_leak_between_tests():
    for name in TOY_NAMES:
        assert name not in REGISTRY
    assert "greedy-toy" not in INDICES
