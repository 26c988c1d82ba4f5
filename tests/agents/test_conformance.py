"""Conformance of every registered agent, dense (`bbn.agents.REGISTRY`) and slot
(`bbn.agents.slots.SLOT_AGENTS`), in the style of dm_env's `EnvironmentTestMixin`: a new
agent gets these tests by registering.  `bbn.agents.testing.check_agent` (the protocol's
public check) runs over the registry; agents that break the protocol fail it.

act/update shapes and dtypes; run i alone equals run i of a batch; no NaN after 1,000 steps
on a random world; every documented field range and every choice field is validated (an
error naming the field); the learned model's rows sum to 1.
"""

from __future__ import annotations

import math
import typing
from dataclasses import fields

import numpy as np
import pytest

from bbn.agents import REGISTRY, make_agent
from bbn.agents.base import field_ranges, parse_range
from bbn.agents.slots import SLOT_AGENTS
from bbn.engine.runner import RunSpec, run_experiment
from bbn.world.mdp import TabularMDP
from bbn.world.slots import make_large_gridworld

from ..conftest import random_world as shared_random_world

DENSE = sorted(REGISTRY)
SLOT = sorted(SLOT_AGENTS)
R, S, A = 3, 7, 5


def random_world(seed: int = 0, n_states: int = S, n_actions: int = A) -> TabularMDP:
    return shared_random_world(seed, n_states, n_actions)


def _run(name, world, **kw):
    return run_experiment([(name, None)], RunSpec(world=world, progress=False, measure=False, **kw))


def _agent(res):
    return res.meta["final"][0][0]


@pytest.mark.parametrize("name", DENSE)
def test_act_and_update_shapes_and_dtypes(name):
    agent = make_agent(name, None, R, S, A)
    rng = np.random.default_rng(0)
    s = rng.integers(0, S, R)
    for t in range(20):
        u = rng.random((R, agent.n_uniforms))
        a = agent.act(s, u, t)
        assert a.shape == (R,) and np.issubdtype(a.dtype, np.integer) and ((0 <= a) & (a < A)).all()
        s_next = rng.integers(0, S, R)
        assert agent.update(s, a, rng.random(R), s_next, t) is None
        s = s_next


@pytest.mark.parametrize("name", DENSE)
def test_run_i_alone_equals_run_i_of_a_batch(name):
    w = random_world(1)
    batch = _run(name, w, n_runs=3, n_steps=80, seed=5)
    alone = _run(name, w, n_runs=3, runs=[1], n_steps=80, seed=5)
    assert np.array_equal(batch.reward_ext[:, 1], alone.reward_ext[:, 0])


@pytest.mark.parametrize("name", SLOT)
def test_slot_run_i_alone_equals_run_i_of_a_batch(name):
    w = make_large_gridworld(5, 5, seed=2)
    batch = _run(name, w, n_runs=3, n_steps=80, seed=5)
    alone = _run(name, w, n_runs=3, runs=[2], n_steps=80, seed=5)
    assert np.array_equal(batch.reward_ext[:, 2], alone.reward_ext[:, 0])


def _finite_state(agent) -> None:
    for key, value in vars(agent).items():
        if isinstance(value, np.ndarray) and value.dtype.kind == "f":
            assert not np.isnan(value).any(), key


@pytest.mark.parametrize("name", DENSE)
def test_no_nan_after_1000_steps_and_model_rows_sum_to_one(name):
    res = _run(name, random_world(3), n_runs=2, n_steps=1000, seed=0, keep_agents=True)
    assert np.isfinite(res.reward_ext).all() and np.isfinite(res.reward_int).all()
    agent = _agent(res)
    _finite_state(agent)
    p_hat, r_hat = agent.learned_model()
    assert p_hat.shape == (2, S, A, S) and r_hat.shape == (2, S, A)
    np.testing.assert_allclose(p_hat.sum(-1), 1.0, atol=1e-9)


@pytest.mark.parametrize("name", SLOT)
def test_slot_no_nan_after_1000_steps_and_model_rows_sum_to_one(name):
    w = make_large_gridworld(6, 6, seed=1)
    res = _run(name, w, n_runs=2, n_steps=1000, seed=0, keep_agents=True)
    assert np.isfinite(res.reward_ext).all()
    agent = _agent(res)
    _finite_state(agent)
    p_hat, _ = agent.learned_model()
    assert p_hat.shape == (2, w.n_states, w.n_actions, w.n_slots)
    np.testing.assert_allclose(p_hat.sum(-1), 1.0, atol=1e-9)


def _bad_values(cls):
    """(field, a value outside its documented range or choices) for every field that has one."""
    hints = typing.get_type_hints(cls)
    for f in fields(cls):
        if f.name in field_ranges(cls):
            lo, hi, lo_in, hi_in = parse_range(field_ranges(cls)[f.name])
            if math.isfinite(lo):
                yield f.name, (lo - 1 if lo_in else lo)
            if math.isfinite(hi):
                yield f.name, (hi + 1 if hi_in else hi)
        elif typing.get_origin(hints[f.name]) is typing.Literal:
            yield f.name, "no-such-choice"


@pytest.mark.parametrize("name", sorted({*DENSE, *(f"slot:{n}" for n in SLOT)}))
def test_every_field_with_a_range_or_choices_is_validated(name):
    spec = SLOT_AGENTS[name[5:]] if name.startswith("slot:") else REGISTRY[name]
    bad = list(_bad_values(spec.config_cls))
    assert bad, "no validated field"
    for field_name, value in bad:
        with pytest.raises((ValueError, TypeError), match=f"`{field_name}`"):
            spec.config_cls(**{field_name: value})


@pytest.mark.parametrize("name", DENSE)
def test_every_numeric_field_documents_its_range(name):
    cls = REGISTRY[name].config_cls
    hints = typing.get_type_hints(cls)
    numeric = {f.name for f in fields(cls) if hints[f.name] in (int, float)}
    assert numeric <= set(field_ranges(cls)), sorted(numeric - set(field_ranges(cls)))


# -- per-run parameters -----------------------------------------------------------------------------
def _per_run_values(name, conventions="default"):
    """(base config kwargs, {field: 3 per-run values}) for agent `name`: every numeric field the
    agent takes per run, at its default and two other valid values."""
    from bbn.agents import CONVENTIONS
    from bbn.agents.base import numeric_kind

    spec = REGISTRY[name]
    base = dict(VARIANTS[conventions]) if conventions in VARIANTS else dict(CONVENTIONS[conventions].get(name, {}))
    cfg = spec.config(**base)
    hints = typing.get_type_hints(spec.config_cls)
    scalar_only = spec.agent_cls.SCALAR_ONLY
    out = {}
    for f in fields(cfg):
        kind, d = numeric_kind(hints[f.name]), getattr(cfg, f.name)
        if kind is None or f.name in scalar_only or f.name in cfg.SCALAR_FIELDS or d is None:
            continue
        vals = (d, max(1, d // 2), d + 3) if kind is int else ((d, 0.9 * d, 0.97 * d) if d else (d, 0.1, 0.2))
        out[f.name] = tuple(vals)
    return base, out


#: Non-default choices under which other numeric fields matter (converge_tol, range_pad, ...).
VARIANTS = {
    "converge": {"backup": "converge"},
    "recursive": {"reading": "recursive"},
    "discounted-ucb": {"reading": "discounted-ucb"},
    "state-range": {"q_map": "state-range"},
}
PER_RUN_CASES = (
    [(n, "default") for n in DENSE]
    + [(n, "re23") for n in DENSE if n in ("zeta-rmax", "zeta-eb", "rmax", "beb", "epsilon-greedy")]
    + [("bbn", "converge"), ("bbn-ns", "recursive"), ("bbn-ns-klucb", "discounted-ucb"), ("bbn-klucb", "state-range")]
)


@pytest.mark.parametrize("name, conventions", PER_RUN_CASES)
def test_per_run_parameters_batch_equals_each_run_alone(name, conventions):
    """A batch whose numeric fields hold one value per run (run indices repeating, as in a batched
    sweep) equals each run computed alone with its scalar values, bit for bit."""
    base, per_run = _per_run_values(name, conventions)
    assert per_run, "no numeric field takes per-run values"
    w, runs = random_world(4, n_states=14 if name == "rmax" else S), [0, 1, 0]  # R-Max re23: noisy cell 13
    cfg = REGISTRY[name].config(**{**base, **per_run})
    batch = run_experiment(
        [(name, cfg)], RunSpec(world=w, progress=False, measure=False, n_runs=3, runs=runs, n_steps=120, seed=3)
    )
    for j, r in enumerate(runs):
        alone_cfg = REGISTRY[name].config(**{**base, **{k: v[j] for k, v in per_run.items()}})
        alone = run_experiment(
            [(name, alone_cfg)],
            RunSpec(world=w, progress=False, measure=False, n_runs=1, runs=[r], n_steps=120, seed=3),
        )
        assert np.array_equal(batch.reward_ext[:, j], alone.reward_ext[:, 0]), j
        assert np.array_equal(batch.reward_int[:, j], alone.reward_int[:, 0]), j


def test_per_run_values_are_checked_element_by_element_and_by_length(monkeypatch):
    cls = REGISTRY["bbn"].config_cls
    cfg = cls(C=[1, 2.5], gamma=np.array([0.9, 0.95]))
    assert cfg.C == (1.0, 2.5) and cfg.gamma == (0.9, 0.95) and hash(cfg) == hash(cls(C=(1.0, 2.5), gamma=(0.9, 0.95)))
    for value, match in [
        ((0.9, 1.2), r"`gamma` must be in \(0, 1\); got 1.2 \(run 1\)"),
        ((0.9, float("nan")), "`gamma` must be finite; got nan"),
        (np.zeros((2, 2)) + 0.5, "`gamma` must be a number or a non-empty 1-D array"),
        ((), "`gamma` must be a number or a non-empty 1-D array"),
        (("a", "b"), "`gamma` must be an array of numbers"),
        ((True, False), "`gamma` must be an array of numbers"),
    ]:
        with pytest.raises((ValueError, TypeError), match=match):
            cls(gamma=value)
    with pytest.raises(TypeError, match="`k` must be an array of integers"):
        REGISTRY["zeta-rmax"].config_cls(k=(3.0, 5.5))
    with pytest.raises(ValueError, match=r"`C` must hold one value per run \(3\); got 2"):
        make_agent("bbn", cls(C=(1.0, 2.0)), 3, S, A)
    monkeypatch.setattr(REGISTRY["zeta-eb"].agent_cls, "SCALAR_ONLY", ("gamma",))  # a field it takes as one number
    with pytest.raises(ValueError, match="`gamma` must be a single number for this agent"):
        make_agent("zeta-eb", REGISTRY["zeta-eb"].config_cls(gamma=(0.9, 0.95)), 2, S, A)


# -- the protocol and its public check (bbn.agents.testing.check_agent) ---------------------------
import ast  # noqa: E402
import inspect  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

from bbn.agents import INDICES, Agent, AgentConfig, AgentSpec, CountModel, make_config, register  # noqa: E402
from bbn.agents.bbn import BBNAgent, BBNConfig, BBNNSAgent  # noqa: E402
from bbn.agents.equations import argmax_random  # noqa: E402
from bbn.agents.testing import check_agent  # noqa: E402

READING_CASES = [("bbn-ns", r) for r in ("as-written", "recursive", "discounted-ucb")] + [
    ("bbn-ns-klucb", r) for r in ("recursive", "discounted-ucb")
]


@pytest.mark.parametrize("name", DENSE)
def test_every_registered_agent_passes_check_agent(name):
    check_agent(name)


@pytest.mark.parametrize("name, reading", READING_CASES)
def test_every_reading_of_eq6_passes_check_agent(name, reading):
    check_agent(name, make_config(name, reading=reading))


@dataclass(frozen=True)
class ToyConfig(AgentConfig):
    """A model-free toy: a running mean of the reward per (state, action), greedy with ties by `u`."""

    step_size: float = 0.5
    FIELD_RANGES = {"step_size": "(0, 1]"}


class ToyAgent(Agent):
    """Written against the protocol only: no count model, no learned model."""

    has_internal_reward = True

    def __init__(self, config, n_runs, n_states, n_actions):
        super().__init__(n_runs, n_states, n_actions)
        self.config = config
        self.q = np.zeros((n_runs, n_states, n_actions))
        self._runs = np.arange(n_runs)
        self._step = np.reshape(config.step_size, (-1,)) if isinstance(config.step_size, tuple) else config.step_size

    def act(self, s, u, t):
        return argmax_random(self.q[self._runs, s], u, self.config.tie_tol)

    def update(self, s, a, r, s_next, t):
        q = self.q[self._runs, s, a]
        self.internal_reward = q + self._step * (r - q)  # the new estimate of the visited pair
        self.q[self._runs, s, a] = self.internal_reward


TOY = AgentSpec(ToyConfig, ToyAgent, "model-free toy")


def test_a_model_free_toy_agent_passes_check_agent_and_gets_nan_model_measures(monkeypatch):
    assert not issubclass(ToyAgent, CountModel) and ToyAgent(ToyConfig(), 2, S, A).learned_model() is None
    check_agent(TOY)
    check_agent(TOY, ToyConfig(step_size=(0.5, 0.2, 0.9)))  # per-run values, one per run of the batch
    monkeypatch.setitem(REGISTRY, "toy", TOY)
    res = run_experiment([("toy", None), ("bbn", None)], RunSpec(n_runs=2, n_steps=40, eval_every=10, progress=False))
    assert np.isnan(res.transition_error_l1[0]).all() and np.isnan(res.policy_value_error[0]).all()
    assert np.isfinite(res.transition_error_l1[1]).all() and np.isfinite(res.reward_ext).all()
    assert (res.reward_int[0] != 0).any()


def test_the_registry_takes_only_agents_of_the_protocol():
    with pytest.raises(TypeError, match="`agent_cls` must subclass bbn.agents.Agent"):
        AgentSpec(ToyConfig, object, "not an agent")


class _FloatActions(ToyAgent):
    def act(self, s, u, t):
        return super().act(s, u, t).astype(float)


class _BatchDependent(ToyAgent):
    def update(self, s, a, r, s_next, t):
        super().update(s, a, r.mean() + 0 * r, s_next, t)  # every run learns the batch's mean reward


class _NonDeterministic(ToyAgent):
    _calls = [0]

    def act(self, s, u, t):
        self._calls[0] += 1
        return (super().act(s, u, t) + self._calls[0] // 97) % self.n_actions


class _ModelOutsideChangedRows(CountModel):
    def __init__(self, config, n_runs, n_states, n_actions):
        super().__init__(n_runs, n_states, n_actions)
        self.config = config

    def act(self, s, u, t):
        return np.argmax(u, axis=1)

    def update(self, s, a, r, s_next, t):
        self.observe(s, a, r, s_next)
        self.r_hat[:, 0, 0] += 1e-3  # a row the update does not report


class _PerRunIgnored(ToyAgent):
    def __init__(self, config, n_runs, n_states, n_actions):
        super().__init__(config, n_runs, n_states, n_actions)
        self._step = np.ravel(config.step_size)[0]  # run 0's value for every run


@pytest.mark.parametrize(
    "cls, config, match",
    [
        (_FloatActions, None, "act must return an .R,. integer array"),
        (_BatchDependent, None, "differs between run 0 of the batch and run 0 alone"),
        (_NonDeterministic, None, "differs between two runs with the same seed"),
        (_ModelOutsideChangedRows, None, "r_hat changed outside changed_rows"),
        (_PerRunIgnored, ToyConfig(step_size=0.4), "per-run step_size"),
    ],
)
def test_check_agent_fails_an_agent_that_breaks_the_protocol(cls, config, match):
    with pytest.raises(AssertionError, match=match):
        check_agent(AgentSpec(ToyConfig, cls, "broken"), config)


def test_check_agent_names_a_missing_method():
    class NoUpdate(Agent):
        def act(self, s, u, t):
            return np.zeros(self.n_runs, dtype=int)

    with pytest.raises(AssertionError, match="NoUpdate must define update"):
        check_agent(AgentSpec(ToyConfig, NoUpdate, "no update"))


PROTOCOL_NAMES = {
    "needs_rngs",
    "needs_true_model",
    "n_uniforms",
    "SCALAR_ONLY",
    "has_internal_reward",
    "learned_model",
    "changed_rows",
    "internal_reward",
    "set_rngs",
    "set_true_model",
    "check_config",
}
SRC = Path(__file__).resolve().parents[2] / "src" / "bbn"


@pytest.mark.parametrize("module", ["engine/runner.py", "engine/experiments.py", "analysis/sweeps.py"])
def test_nothing_probes_an_agent(module):
    """The protocol declares every capability with a default: no getattr/hasattr of an agent (in
    the run loop: none at all; elsewhere: none of a protocol name or of an agent object)."""
    for node in ast.walk(ast.parse((SRC / module).read_text())):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("getattr", "hasattr"):
            text = ast.unparse(node)
            assert module != "engine/runner.py", f"{module}:{node.lineno}: {text}"
            names = {n.value for n in ast.walk(node) if isinstance(n, ast.Constant)}
            assert not names & PROTOCOL_NAMES and "agent" not in ast.unparse(node.args[0]), (
                f"{module}:{node.lineno}: {text}"
            )


def test_bbn_ns_methods_do_not_branch_on_the_reading():
    for method in ("act", "update", "learned_model"):
        src = inspect.getsource(getattr(BBNNSAgent, method))
        assert "reading ==" not in src and "reading !=" not in src and "config.reading" not in src, method


def test_an_index_is_resolved_when_the_agent_is_built_not_when_the_config_is(monkeypatch):
    cfg = BBNConfig(index="later-toy")  # valid whatever was registered so far
    with pytest.raises(ValueError, match="`index` must be one of ucb, kl-ucb.*; got 'later-toy'"):
        BBNAgent(cfg, 1, S, A)
    with pytest.raises(ValueError, match="^agent bbn: `index` must be one of"):
        make_config("bbn", index="later-toy")
    monkeypatch.setitem(INDICES, "later-toy", lambda q, n_s, n_sa, C: q)
    assert BBNAgent(cfg, 1, S, A).act(np.zeros(1, dtype=int), np.full((1, A), 0.5), 0).shape == (1,)
    assert make_config("bbn", index="later-toy") == cfg


def test_the_klucb_import_needs_no_noqa():
    assert "noqa: E402" not in (SRC / "agents" / "__init__.py").read_text()


def test_register_accepts_a_protocol_agent(monkeypatch):
    monkeypatch.setattr("bbn.agents.REGISTRY", dict(REGISTRY))
    register("toy", TOY)
    from bbn import agents

    assert agents.REGISTRY["toy"] is TOY and "toy" not in REGISTRY
