"""Slot worlds and slot agents (bbn.world.slots): the generator's rules, equivalence with the dense
code on small worlds, the run loop on slot worlds, memory O(S), the timing helpers."""

from dataclasses import replace

import numpy as np
import pytest

from bbn.agents import CountModel, make_agent, make_config
from bbn.agents.equations import zeta_from_counts
from bbn.agents.slots import SparseBBNAgent, SparseZetaRMaxAgent, make_slot_agent
from bbn.engine.runner import RunSpec, run_experiment
from bbn.engine.scaling import loglog_slope, time_per_agent_step
from bbn.world.gridworld import GridConfig, intended_cell, make_gridworld, reachable_cells
from bbn.world.mdp import value_iteration
from bbn.world.schedules import PeriodicChange
from bbn.world.slots import SlotWorld, first_occurrence, grid_successors, make_large_gridworld

from ..conftest import random_transitions

QUICK = dict(progress=False, measure=False, keep_agents=True)


@pytest.fixture(scope="module")
def world_100():
    return make_large_gridworld(100, 100, seed=1)


def full_world(seed: int, S: int = 5, A: int = 5) -> SlotWorld:
    """A world where every state reaches every state (K = S): slot and dense counts coincide."""
    rng = np.random.default_rng(seed)
    P = random_transitions(rng, S, A, concentration=0.5)
    R = rng.choice([-1.0, 0.0, 1.0], size=S)
    return SlotWorld(succ=np.tile(np.arange(S), (S, 1)), P=P, R=R, horizon=7)


# --- the generator -----------------------------------------------------------------------------


def test_5x5_generator_is_the_dense_generator_without_path_resampling():
    for seed in (0, 3):
        slot = make_large_gridworld(5, 5, seed=seed).to_dense()
        dense, _ = make_gridworld(seed, replace(GridConfig(), require_path=False))
        assert np.array_equal(slot.P, dense.P) and np.array_equal(slot.R, dense.R)
        assert slot.layout == dense.layout and slot.start == dense.start and slot.horizon == dense.horizon


@pytest.mark.parametrize("shape", [(12, 15), (40, 40)])
def test_generator_rules(shape):
    w = make_large_gridworld(*shape, seed=2)
    S = shape[0] * shape[1]
    assert w.succ.shape == (S, 5) and w.P.shape == (S, 5, 5)
    np.testing.assert_allclose(w.P.sum(axis=2), 1.0, atol=1e-12)  # rows sum to 1
    for s in range(0, S, 7):
        cells = reachable_cells(s, shape)
        assert w.succ[s, : len(cells)].tolist() == cells  # support: the reachable cells ...
        assert (w.succ[s, len(cells) :] == s).all() and (w.P[s, :, len(cells) :] == 0).all()  # ... padded with p = 0
        for a in range(5):
            k = cells.index(intended_cell(s, a, shape))
            assert w.P[s, a, k] == w.P[s, a].max()  # the intended move is the most likely
    L = w.layout
    goal_row = int(np.floor(2 * (shape[0] - 1) / 4 + 0.5))  # the paper's goal: middle row, right edge
    assert L.goal == (goal_row * shape[1] + shape[1] - 1,) and not set(L.goal) & set(L.gray)
    assert w.R[list(L.gray)].tolist() == [-1.0] * len(L.gray) and w.R[L.goal[0]] == 1.0
    if shape == (40, 40):  # multiples of 5: exactly the paper's shares
        assert len(L.gray) == len(L.noisy) == 4 * S // 25


def test_slot_world_validation():
    w = make_large_gridworld(5, 5, seed=0)
    with pytest.raises(ValueError, match="`P` must have shape"):
        SlotWorld(succ=w.succ, P=w.P[:, :, :4], R=w.R)
    P = w.P.copy()
    P[0, 0, [0, 3]] = 0.0, P[0, 0, 0]  # mass moved onto a padding slot of the corner cell
    with pytest.raises(ValueError, match="padding"):
        SlotWorld(succ=w.succ, P=P, R=w.R)
    with pytest.raises(ValueError, match="sum to 1"):
        SlotWorld(succ=w.succ, P=w.P * 1.1, R=w.R)
    with pytest.raises(ValueError, match="`succ`"):
        SlotWorld(succ=w.succ + 100, P=w.P, R=w.R)
    with pytest.raises(ValueError, match="max_states"):
        make_large_gridworld(10, 10, seed=0).to_dense(max_states=50)


def test_from_dense_round_trip_and_sampler():
    dense, _ = make_gridworld(0)  # the paper's world (resampled for the optimal path)
    w = SlotWorld.from_dense(dense)
    assert np.array_equal(w.to_dense().P, dense.P)
    assert np.array_equal(w.succ, grid_successors((5, 5)))
    cum = w.cumulative()
    last = np.where(w.P > 0, np.arange(5), -1).max(axis=2)
    assert (np.take_along_axis(cum, last[..., None], axis=2) == 1.0).all()  # u < 1 never passes it
    slot = (cum <= np.nextafter(1.0, 0.0)).sum(axis=2)
    assert (np.take_along_axis(w.P, slot[..., None], axis=2) > 0).all()


# --- one count model for both layouts ----------------------------------------------------------


def _feed(model, world, n_steps: int, seed: int) -> None:
    """Random transitions of `world` (dense arrays) observed by `model`, all runs at once."""
    rng = np.random.default_rng(seed)
    R, S, A = model.n_runs, world.n_states, world.n_actions
    for _ in range(n_steps):
        s, a = rng.integers(S, size=R), rng.integers(A, size=R)
        s_next = np.array([rng.choice(S, p=world.P[si, ai]) for si, ai in zip(s, a)])
        model.observe(s, a, world.R[s_next], s_next)


def test_one_count_model_serves_both_layouts():
    """The dense layout is the slot layout with K = S identity slots: the same transitions give
    the same arrays; on a grid, the slot counts are the dense counts at each canonical slot."""
    dense_world = make_gridworld(0)[0]
    for succ in (np.tile(np.arange(25), (25, 1)), grid_successors((5, 5))):
        dense, slot = CountModel(3, 25, 5), CountModel(3, 25, 5, succ=succ)
        _feed(dense, dense_world, 300, seed=1)
        _feed(slot, dense_world, 300, seed=1)
        first = first_occurrence(succ)
        gathered = dense.n_sas[:, np.arange(25)[:, None, None], np.arange(5)[None, :, None], succ[:, None, :]]
        assert np.array_equal(slot.n_sas, np.where(first[None, :, None, :], gathered, 0.0))
        assert np.array_equal(slot.n_sa, dense.n_sa) and np.array_equal(slot.r_hat, dense.r_hat)
        assert np.array_equal(slot.changed_rows, dense.changed_rows)
        assert np.array_equal(succ[(slot.changed_rows // 5) % 25, slot.last_slot], dense.last_slot)
        np.testing.assert_allclose(slot.p_hat.sum(axis=-1), 1.0, rtol=0, atol=1e-12)
    identity = CountModel(3, 25, 5, succ=np.tile(np.arange(25), (25, 1)))
    assert np.array_equal(identity.p_hat, CountModel(3, 25, 5).p_hat)  # untried: uniform over the S states


def test_the_layouts_bellman_expectation_agrees():
    """`expectation` and `successor_values`: dense matrix product, generic slot gather, sparse product."""
    w = make_large_gridworld(6, 6, seed=4)
    dense, slot, sparse = (
        CountModel(2, 36, 5),
        CountModel(2, 36, 5, succ=w.succ),
        SparseBBNAgent(make_config("bbn"), 2, w.succ, 5),
    )
    for model in (dense, slot, sparse):
        _feed(model, w.to_dense(), 200, seed=3)
    V = np.random.default_rng(0).normal(size=(2, 36))
    tried = dense.n_sa > 0  # an untried pair is uniform over S states (dense) or over its slots
    want = slot.expectation(slot.p_hat, V)
    np.testing.assert_allclose(dense.expectation(dense.p_hat, V)[tried], want[tried], rtol=0, atol=1e-12)
    np.testing.assert_allclose(sparse.expectation(sparse.p_hat, V), want, rtol=0, atol=1e-12)
    f = dense.changed_rows
    pv_dense = np.einsum("rk,rk->r", dense._p_hat_f[f], dense.successor_values(V, f))
    pv_slot = np.einsum("rk,rk->r", slot._p_hat_f[f], slot.successor_values(V, f))
    np.testing.assert_allclose(pv_slot, pv_dense, rtol=0, atol=1e-12)


# --- equivalence with the dense agents ---------------------------------------------------------


@pytest.mark.parametrize(
    "config",
    [
        None,
        make_config("bbn", backup="converge"),
        make_config("bbn", backup="visited"),
        make_config("bbn", internal="sum", q_untried=1.0),
        make_config("bbn", internal="sum", external="sum"),
    ],
    ids=["sync", "converge", "visited", "sum", "sums"],
)
def test_slot_bbn_is_the_dense_bbn_on_the_same_world(config):
    dense, _ = make_gridworld(0)
    slot = SlotWorld.from_dense(dense)
    kw = dict(n_runs=3, n_steps=400, seed=2, **QUICK)
    a = run_experiment([("bbn", config)], RunSpec(world=slot, **kw))
    b = run_experiment([("bbn", config)], RunSpec(world=dense, **kw))
    assert np.array_equal(a.reward_ext, b.reward_ext)  # same draws -> the same trajectory
    np.testing.assert_allclose(a.reward_int, b.reward_int, rtol=0, atol=1e-12)
    sa, da = a.meta["final"][0][0], b.meta["final"][0][0]
    assert isinstance(sa, SparseBBNAgent)
    np.testing.assert_allclose(sa.Q, da.Q, rtol=0, atol=1e-11)
    S = slot.n_states
    dense_counts = da.n_sas[:, np.arange(S)[:, None, None], np.arange(5)[None, :, None], slot.succ[:, None, :]]
    first = np.array([[row.tolist().index(c) == k for k, c in enumerate(row)] for row in slot.succ])
    assert np.array_equal(sa.n_sas, np.where(first[None, :, None, :], dense_counts, 0.0))


def test_slot_bbn_on_a_world_where_slots_are_all_states():
    w = full_world(4)
    kw = dict(n_runs=2, n_steps=300, seed=1, **QUICK)
    a = run_experiment([("bbn", None)], RunSpec(world=w, **kw))
    b = run_experiment([("bbn", None)], RunSpec(world=w.to_dense(), **kw))
    assert np.array_equal(a.reward_ext, b.reward_ext)
    np.testing.assert_allclose(a.meta["final"][0][0].Q, b.meta["final"][0][0].Q, rtol=0, atol=1e-11)


def test_slot_zeta_rmax_follows_the_dense_equations_on_the_same_transitions():
    """Teacher forcing: both agents learn from the dense agent's own transitions.  (Left to act
    on their own they part at the first exact tie of Q, which rounding breaks differently.)
    With K = S slots the zeta prior has the same mass, so zeta, r_plan and Q coincide."""
    w = full_world(6)
    dense_w = w.to_dense()
    cfg = make_config("zeta-rmax", planner="value-iteration")
    R, T = 2, 400
    slot_agent = make_slot_agent("zeta-rmax", cfg, R, w)
    dense_agent = make_agent("zeta-rmax", cfg, R, w.n_states, w.n_actions)
    rng = np.random.default_rng(0)
    cum = np.cumsum(dense_w.P, axis=-1)
    s = np.zeros(R, dtype=np.intp)
    for t in range(T):
        u = rng.random((R, 5))
        a = dense_agent.act(s, u, t)
        gap = np.sort(dense_agent.Q[np.arange(R), s], axis=1)
        clear = gap[:, -1] - gap[:, -2] > 1e-9  # no near-tie: the slot agent must choose the same
        assert np.array_equal(slot_agent.act(s, u, t)[clear], a[clear])
        s_next = np.minimum((cum[s, a] <= rng.random(R)[:, None]).sum(axis=1), w.n_states - 1)
        r = w.R[s_next]
        dense_agent.update(s, a, r, s_next, t)
        slot_agent.update(s, a, r, s_next, t)
        np.testing.assert_allclose(slot_agent.zeta, dense_agent.zeta, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(slot_agent.r_plan, dense_agent.r_plan)
        np.testing.assert_allclose(slot_agent.Q, dense_agent.Q, rtol=0, atol=1e-9)
        s = s_next if (t + 1) % w.horizon else np.zeros(R, dtype=np.intp)
    assert (dense_agent.zeta < cfg.m).any()  # the test reached the learning-progress regime


def test_slot_zeta_rmax_zeta_and_planning():
    w = make_large_gridworld(6, 6, seed=5)
    res = run_experiment([("zeta-rmax", None)], RunSpec(world=w, n_runs=2, n_steps=500, seed=0, **QUICK))
    agent = res.meta["final"][0][0]
    assert isinstance(agent, SparseZetaRMaxAgent) and agent.config.planner == "value-iteration"
    cfg = agent.config
    f = np.flatnonzero(agent.n_sa.reshape(-1) > cfg.k)
    assert f.size  # some pairs left the initial zeta
    recent = (agent.recent[f][:, :, None] == np.arange(5)).sum(axis=1)
    z = zeta_from_counts(agent.n_sas.reshape(-1, 5)[f], recent, k=cfg.k, alpha=cfg.alpha, prior=cfg.prior)
    np.testing.assert_array_equal(agent.zeta.reshape(-1)[f], z)
    # Q is the value-iteration solution of the agent's planning model within the stopping bound
    S = w.n_states
    P = np.zeros((2, S, 5, S))
    for k in range(5):
        np.add.at(
            P, (slice(None), np.arange(S)[:, None], np.arange(5)[None, :], w.succ[:, k][:, None]), agent.p_plan[..., k]
        )
    Q_star, _ = value_iteration(agent.r_plan, P, cfg.gamma, tol=1e-12)
    assert np.abs(agent.Q - Q_star).max() <= cfg.vi_tol * cfg.gamma / (1 - cfg.gamma)


# --- the run loop on slot worlds ---------------------------------------------------------------


def test_large_world_runs_fast_with_finite_outputs(world_100):
    res = run_experiment(
        [("bbn", None), ("zeta-rmax", None)], RunSpec(world=world_100, n_runs=2, n_steps=40, seed=0, **QUICK)
    )
    assert res.reward_ext.shape == (2, 2, 40) and res.meta["n_states"] == 10_000
    assert np.isfinite(res.reward_ext).all() and np.isfinite(res.reward_int).all()
    for agent, _ in res.meta["final"]:
        assert np.isfinite(agent.Q).all() and agent.n_sa.sum() == 80


def test_slot_agent_memory_is_linear_in_states():
    small, big = make_large_gridworld(20, 20, seed=0), make_large_gridworld(40, 40, seed=0)
    for name in ("bbn", "zeta-rmax"):
        b_small = make_slot_agent(name, None, 3, small).nbytes
        b_big = make_slot_agent(name, None, 3, big).nbytes
        assert 3.9 < b_big / b_small < 4.1  # 4x the states, 4x the bytes (dense: 16x)
        assert b_big < 60 * 3 * big.n_states * 5 * 5  # a few (R, S, A, K) arrays, no (S, S) one


def test_run_i_of_a_batch_equals_run_i_alone_on_a_slot_world():
    w = make_large_gridworld(8, 8, seed=3)
    agents = [("bbn", None), ("zeta-rmax", None)]
    batch = run_experiment(agents, RunSpec(world=w, n_runs=4, n_steps=150, seed=7, progress=False, measure=False))
    alone = run_experiment(
        agents, RunSpec(world=w, n_runs=4, runs=[2], n_steps=150, seed=7, progress=False, measure=False)
    )
    assert np.array_equal(batch.reward_ext[:, 2], alone.reward_ext[:, 0])
    assert np.array_equal(batch.reward_int[:, 2], alone.reward_int[:, 0])


def test_unsupported_slot_runs_are_rejected():
    w = make_large_gridworld(5, 5, seed=0)
    kw = dict(n_runs=1, n_steps=5, progress=False)
    with pytest.raises(ValueError, match="`measure`"):
        run_experiment([("bbn", None)], RunSpec(world=w, **kw))
    with pytest.raises(ValueError, match="`schedule`"):
        run_experiment([("bbn", None)], RunSpec(world=w, measure=False, schedule=PeriodicChange(period=2), **kw))
    with pytest.raises(ValueError, match="`world_per_run`"):
        run_experiment([("bbn", None)], RunSpec(world=w, measure=False, world_per_run=True, **kw))
    with pytest.raises(ValueError, match="no slot-world implementation"):
        run_experiment([("beb", None)], RunSpec(world=w, measure=False, **kw))
    with pytest.raises(ValueError, match="`planner`"):
        run_experiment([("zeta-rmax", make_config("zeta-rmax"))], RunSpec(world=w, measure=False, **kw))
    with pytest.raises(TypeError, match="`config`"):
        run_experiment([("bbn", make_config("bbn-ns"))], RunSpec(world=w, measure=False, **kw))
    with pytest.raises(TypeError, match="`succ`"):
        SparseBBNAgent(make_config("bbn"), 1, 25, 5)  # the dense constructor's arguments


# --- timing helpers ----------------------------------------------------------------------------


def test_loglog_slope_recovers_a_power_law():
    S = np.array([25, 100, 400, 1600])
    noise = np.array([[1.0, 1.02], [0.99, 1.01], [1.03, 0.98], [1.0, np.nan]])
    fit = loglog_slope(S, 2e-7 * S[:, None] ** 1.5 * noise)
    assert abs(fit.slope - 1.5) < 0.02 and fit.low < 1.5 < fit.high and fit.n_points == 7
    exact = loglog_slope(S, 3e-6 * S.astype(float))
    assert exact.slope == pytest.approx(1.0) and exact.stderr == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(exact.predict(S), 3e-6 * S)
    with pytest.raises(ValueError, match="`times`"):
        loglog_slope(S[:1], np.array([1.0]))


def test_time_per_agent_step_through_the_run_loop():
    w = make_large_gridworld(5, 5, seed=0)
    t = time_per_agent_step("bbn", w, n_runs=2, n_steps=30, repeats=2)
    assert t.shape == (2,) and np.isfinite(t).all()
    with pytest.raises(ValueError, match="`n_steps`"):
        time_per_agent_step("bbn", w, n_runs=1, n_steps=1)
