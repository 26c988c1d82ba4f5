"""The run loop: determinism, batch independence, finite outputs, the measures."""

import inspect

import numpy as np
import pytest

from bbn.agents import ALL_AGENTS, make_config
from bbn.engine import runner
from bbn.engine.runner import RunSpec, run_experiment
from bbn.world.schedules import PeriodicChange, SingleChange, Stationary

QUICK = dict(n_steps=120, eval_every=10, progress=False)
SCHEDULES = [Stationary(), SingleChange(step=50), PeriodicChange(period=40)]
ARRAYS = ("reward_ext", "reward_int", "transition_error_l1", "policy_value_error")


@pytest.mark.parametrize("schedule", SCHEDULES, ids=lambda s: s.name)
def test_every_agent_runs_every_schedule_with_finite_outputs(schedule):
    res = run_experiment([(a, None) for a in ALL_AGENTS], RunSpec(n_runs=2, schedule=schedule, **QUICK))
    for name in ARRAYS:
        arr = getattr(res, name)
        assert arr.shape[:2] == (len(ALL_AGENTS), 2)
        assert np.isfinite(arr).all(), name
    assert res.reward_ext.shape == (len(ALL_AGENTS), 2, 120)
    assert res.policy_value_error.shape == (len(ALL_AGENTS), 2, 12)
    assert (res.policy_value_error >= -1e-9).all()  # V*(s0) - V^pi(s0) >= 0
    assert (res.transition_error_l1 >= 0).all() and (res.transition_error_l1 <= 2).all()
    assert set(np.unique(res.reward_ext)) <= {-1.0, 0.0, 1.0}


def test_same_inputs_give_bit_identical_arrays():
    agents = [("bbn", None), ("zeta-rmax", None), ("epsilon-greedy", None)]
    a = run_experiment(agents, RunSpec(n_runs=3, schedule=PeriodicChange(period=40), seed=5, **QUICK))
    b = run_experiment(agents, RunSpec(n_runs=3, schedule=PeriodicChange(period=40), seed=5, **QUICK))
    for name in ARRAYS:
        assert np.array_equal(getattr(a, name), getattr(b, name))
    c = run_experiment(agents, RunSpec(n_runs=3, schedule=PeriodicChange(period=40), seed=6, **QUICK))
    assert not np.array_equal(a.reward_ext, c.reward_ext)


@pytest.mark.parametrize("world_per_run", [False, True])
def test_run_i_of_a_batch_equals_run_i_alone(world_per_run):
    agents = [(a, None) for a in ALL_AGENTS] + [
        ("bbn", make_config("bbn", backup="converge")),
        ("bbn-ns", make_config("bbn-ns", reading="discounted-ucb")),
        ("zeta-eb", make_config("zeta-eb", planner="value-iteration")),
    ]
    kw = dict(schedule=PeriodicChange(period=40), seed=3, world_per_run=world_per_run, **QUICK)
    batch = run_experiment(agents, RunSpec(n_runs=5, **kw))
    for i in (0, 3):
        alone = run_experiment(agents, RunSpec(n_runs=5, runs=[i], **kw))
        for name in ARRAYS:
            assert np.array_equal(getattr(batch, name)[:, i], getattr(alone, name)[:, 0]), (name, i)


def test_agent_order_does_not_change_an_agents_numbers():
    a = run_experiment([("bbn", None), ("rmax", None)], RunSpec(n_runs=2, **QUICK))
    b = run_experiment([("rmax", None), ("bbn", None)], RunSpec(n_runs=2, **QUICK))
    assert np.array_equal(a.reward_ext[0], b.reward_ext[1])


def test_incremental_l1_error_equals_a_full_recomputation():
    res = run_experiment(
        [("bbn", None), ("bbn-ns", make_config("bbn-ns", reading="discounted-ucb"))],
        RunSpec(n_runs=2, schedule=PeriodicChange(period=30), keep_agents=True, **QUICK),
    )
    for k, (agent, P_final) in enumerate(res.meta["final"]):
        p_hat, _ = agent.learned_model()
        full = np.abs(p_hat - P_final).sum(axis=-1).mean(axis=(1, 2))
        np.testing.assert_allclose(res.transition_error_l1[k, :, -1], full, rtol=0, atol=1e-12)


def test_world_per_run_gives_different_worlds():
    res = run_experiment([("bbn", None)], RunSpec(n_runs=2, world_per_run=True, keep_agents=True, **QUICK))
    _, P = res.meta["final"][0]
    assert not np.array_equal(P[0], P[1])
    shared = run_experiment([("bbn", None)], RunSpec(n_runs=2, keep_agents=True, **QUICK))
    _, P = shared.meta["final"][0]
    assert np.array_equal(P[0], P[1])


def test_episodes_restart_at_the_start_state():
    res = run_experiment([("bbn", None)], RunSpec(n_runs=1, keep_agents=True, n_steps=60, progress=False))
    agent, _ = res.meta["final"][0]
    # 2 episodes of 30 steps: the start state was left at least twice
    assert agent.n_sa[0, 0].sum() >= 2


def test_bad_sizes_are_rejected():
    with pytest.raises(ValueError, match="`n_steps`"):
        run_experiment([("bbn", None)], RunSpec(n_runs=1, n_steps=0))
    with pytest.raises(ValueError, match="`n_runs`"):
        run_experiment([("bbn", None)], RunSpec(n_runs=0, n_steps=5))


def test_the_run_loop_has_no_layout_branch():
    """The world and agent objects carry the layout: the per-step code never asks which it is."""
    for fn in (runner._loop, runner._TrueWorlds.step, runner._TrueWorlds.change):
        src = inspect.getsource(fn)
        assert "isinstance" not in src and "SlotWorld" not in src and "succ" not in src, fn.__qualname__


def test_changed_rows_none_means_every_row_and_gives_the_same_errors(monkeypatch):
    """The protocol's default `changed_rows = None` (any row may have changed): the run loop then
    recomputes the transition error over every pair, and finds the incremental numbers."""
    from bbn.agents import REGISTRY, AgentSpec
    from bbn.agents.bbn import BBNAgent, BBNConfig

    class FullRows(BBNAgent):
        def update(self, s, a, r, s_next, t):
            super().update(s, a, r, s_next, t)
            self.changed_rows = None

    kw = dict(n_runs=2, schedule=PeriodicChange(period=30), seed=2, **QUICK)
    incremental = run_experiment([("bbn", None)], RunSpec(**kw))
    monkeypatch.setitem(REGISTRY, "bbn", AgentSpec(BBNConfig, FullRows, "bbn, no changed rows"))
    full = run_experiment([("bbn", None)], RunSpec(**kw))
    for name in ARRAYS:
        assert np.array_equal(getattr(full, name), getattr(incremental, name)), name


def test_the_run_loop_reads_declared_capabilities_only():
    """Per-run generators and the true model reach an agent only when it declares it needs them."""
    res = run_experiment(
        [("beb", make_config("beb", model="posterior-draw", prior_shape="informative", prior_count=2.0))],
        RunSpec(n_runs=2, keep_agents=True, **QUICK),
    )
    agent, P = res.meta["final"][0]
    assert agent.needs_rngs and agent.needs_true_model and len(agent.rngs) == 2
    plain, _ = run_experiment([("beb", None)], RunSpec(n_runs=2, keep_agents=True, **QUICK)).meta["final"][0]
    assert not plain.needs_rngs and plain.rngs is None
