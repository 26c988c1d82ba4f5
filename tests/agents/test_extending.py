"""The README's "Extending" promise: a new index or agent is one module plus one
registration line, and then runs through the CLI and the experiments unchanged."""

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

from bbn.agents import INDICES, REGISTRY, AgentConfig, AgentSpec, CountModel, register, register_index
from bbn.agents.bbn import BBNAgent, BBNConfig
from bbn.cli import main
from bbn.agents.equations import argmax_random
from bbn.engine.experiments import QUICK, ExperimentConfig, load, run

TOY_NAMES = ("bbn-greedy-toy", "uniform-toy")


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
    rc = main(["run", "stationary", "--quick", "--agents", "uniform-toy", "--set", "uniform-toy.stay_bias=2",
               "--out", str(tmp_path / "b"), "--quiet"])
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
