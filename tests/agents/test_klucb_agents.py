"""The KL-UCB index adapter of BBN (bbn.agents.klucb_agents): hand values, mapping edges,
untried arms, monotonicity, the scalar reference, the Pinsker link to eq. 5, the agents."""

import math

import numpy as np
import pytest

from bbn.agents import INDICES, REGISTRY, AgentSpec, make_config
from bbn.agents.equations import argmax_random, ucb_index
from bbn.agents.klucb import scalar_klucb_reference
from bbn.agents.klucb_agents import (
    DEFAULT_Q_BOUNDS,
    BBNKLUCBAgent,
    BBNNSKLUCBAgent,
    bind_index,
    klucb_budget,
    klucb_q_index,
    q_interval,
)
from bbn.engine.runner import RunSpec, run_experiment
from bbn.world.schedules import PeriodicChange, SingleChange, Stationary

LO, HI = DEFAULT_Q_BOUNDS
W = HI - LO
QUICK = dict(n_steps=80, eval_every=10, progress=False)


def C_for_budget(beta_per_log, width=W):
    """The C that makes beta = beta_per_log * log n(s): beta = 2 (C / W)^2 log n(s)."""
    return width * math.sqrt(beta_per_log / 2.0)


# -- the interval ---------------------------------------------------------------------------------
def test_q_interval_by_hand():
    H = math.log(25)
    assert q_interval(0.95, 25) == pytest.approx((-20.0, (1 + H) / 0.05))
    assert q_interval(0.9, 25, r_min=0.0, r_max=2.0) == pytest.approx((0.0, (2 + H) / 0.1))
    assert q_interval(0.95, 25, reading="as-written") == pytest.approx((-1 - H - 20.0, (1 + H) * (1 + 1 / 0.05)))
    assert q_interval(0.95, 25, reading="recursive", delta=0.98) == pytest.approx(((-1 - H) / 0.02, (1 + H) / 0.02))
    assert q_interval(0.95, 25, reading="discounted-ucb") == pytest.approx(((-1 - H) / 0.05, (1 + H) / 0.05))


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(gamma=1.0, n_states=25), "`gamma`"),
        (dict(gamma=0.9, n_states=0), "`n_states`"),
        (dict(gamma=0.9, n_states=25, r_min=1.0, r_max=1.0), "`r_max`"),
        (dict(gamma=0.9, n_states=25, reading="recursive"), "`delta`"),
        (dict(gamma=0.9, n_states=25, reading="nope"), "`reading`"),
    ],
)
def test_q_interval_errors_name_the_parameter(kw, match):
    with pytest.raises(ValueError, match=match):
        q_interval(**kw)


@pytest.mark.parametrize(
    "name, schedule, kw",
    [
        ("bbn-klucb", Stationary(), {}),
        ("bbn-klucb", Stationary(), {"internal": "sum", "gamma": 0.8}),
        ("bbn-ns-klucb", SingleChange(step=40), {}),
        ("bbn-ns-klucb", PeriodicChange(period=40), {"reading": "recursive"}),
        ("bbn-ns-klucb", PeriodicChange(period=40), {"reading": "discounted-ucb"}),
    ],
)
def test_the_quality_the_index_sees_stays_in_the_a_priori_interval(name, schedule, kw, monkeypatch):
    """The claim behind q_map='bounds': every Q given to the index during a run lies in q_interval."""
    cfg = make_config(name, **kw)
    seen = []

    class Spy(REGISTRY[name].agent_cls):
        def __init__(self, *args):
            super().__init__(*args)
            inner = self._index
            self._index = lambda q, n_s, n_sa, C: (seen.append(q.copy()), inner(q, n_s, n_sa, C))[1]

    monkeypatch.setitem(REGISTRY, "spy", AgentSpec(type(cfg), Spy, "records the index input"))
    run_experiment([("spy", cfg)], RunSpec(n_runs=3, schedule=schedule, **QUICK))
    lo, hi = q_interval(cfg.gamma, 25, reading=getattr(cfg, "reading", None), delta=getattr(cfg, "delta", None))
    q = np.stack(seen)
    assert len(seen) == QUICK["n_steps"] and lo <= q.min() and q.max() <= hi


# -- hand-computed values -------------------------------------------------------------------------
def test_hand_values_on_the_unit_interval():
    # budget 2 (C/W)^2 log n_s with W = 1, C = 1/2, n_s = e: beta = 1/2
    q = np.array([[0.0, 0.5, 1.0, 0.3]])
    n_sa = np.array([[1.0, 1.0, 7.0, 0.0]])
    idx = klucb_q_index(q, np.array([np.e]), n_sa, 0.5, q_low=0.0, q_high=1.0)
    x = 1.0 - math.exp(-0.5)  # kl(0, x) = -log(1 - x) = 1/2
    y = 0.5 + 0.5 * math.sqrt(1.0 - math.exp(-1.0))  # kl(1/2, y) = 1/2  <=>  4 y (1 - y) = e^-1
    np.testing.assert_allclose(idx[0, :2], [x, y], atol=2e-6)
    assert idx[0, 2] == 1.0 and idx[0, 3] == np.inf


def test_hand_value_in_q_units_with_the_grid_bounds():
    # Q at the lower bound (p = 0), one pull, beta = log 2  ->  p' = 1/2  ->  Q' = lo + W / 2
    C = C_for_budget(1.0)  # beta = log n_s
    idx = klucb_q_index(np.array([[LO]]), np.array([2.0]), np.array([[1.0]]), C)
    assert idx[0, 0] == pytest.approx(LO + W / 2, abs=2e-6 * W)
    # p = 1/2, one pull, beta = log 2  ->  (2 + sqrt 3) / 4
    idx = klucb_q_index(np.array([[LO + W / 2]]), np.array([2.0]), np.array([[1.0]]), C)
    assert idx[0, 0] == pytest.approx(LO + W * (2 + math.sqrt(3)) / 4, abs=2e-6 * W)


def test_textbook_budget_is_C_equal_W_over_root_two():
    assert klucb_budget(10.0, 2.0 * (C_for_budget(1.0) / W) ** 2) == pytest.approx(math.log(10.0))
    assert C_for_budget(1.0) == pytest.approx(W / math.sqrt(2))


def test_loglog_term_and_small_counts():
    assert float(klucb_budget(1.0, 3.0, c=3.0)) == 0.0
    assert float(klucb_budget(0.0, 3.0)) == 0.0  # n_s < 1 counts as 1
    assert float(klucb_budget(2.0, 1.0, c=3.0)) == pytest.approx(math.log(2.0))  # log n <= 1: no log-log term
    n = 1000.0
    assert float(klucb_budget(n, 1.0, c=3.0)) == pytest.approx(math.log(n) + 3 * math.log(math.log(n)))


# -- mapping edges --------------------------------------------------------------------------------
def test_mapping_edges():
    n_s, n_sa, C = np.array([50.0]), np.array([[10.0, 10.0, 10.0, 10.0]]), 5.0
    q = np.array([[LO, HI, HI + 30.0, LO - 30.0]])
    idx = klucb_q_index(q, n_s, n_sa, C)
    assert idx[0, 1] == HI and idx[0, 2] == HI  # p = 1 (and above: clipped) -> the upper bound exactly
    assert LO < idx[0, 0] < HI and idx[0, 3] == idx[0, 0]  # below the interval: clipped to p = 0
    assert np.all(idx <= HI)


def test_budget_zero_gives_the_quality_itself():
    q = np.array([[1.0, -3.0, 7.5]])
    for n_s, C in ((np.array([1.0]), 5.0), (np.array([40.0]), 0.0)):  # log 1 = 0, or C = 0
        idx = klucb_q_index(q, n_s, np.array([[1.0, 2.0, 3.0]]), C)
        np.testing.assert_allclose(idx, q, atol=1e-12)


# -- untried arms ---------------------------------------------------------------------------------
@pytest.mark.parametrize("q_map", ["bounds", "state-range"])
def test_untried_arm_is_infinite(q_map):
    q = np.array([[0.0, 5.0, -2.0], [0.0, 0.0, 0.0]])
    n_sa = np.array([[0.0, 3.0, 1.0], [0.0, 0.0, 0.0]])
    idx = klucb_q_index(q, n_sa.sum(axis=1), n_sa, 5.0, q_map=q_map)
    assert idx[0, 0] == np.inf and np.isfinite(idx[0, 1:]).all()
    assert np.all(idx[1] == np.inf)


# -- monotonicity ---------------------------------------------------------------------------------
def test_monotone_in_count_state_visits_quality_and_C():
    counts = np.array([[1.0, 2.0, 5.0, 20.0, 100.0, 1e4]])
    q = np.full_like(counts, 3.0)
    by_count = klucb_q_index(q, np.array([1e4]), counts, 5.0)[0]
    assert np.all(np.diff(by_count) < 0)  # more pulls, less optimism
    n_s = np.array([2.0, 10.0, 100.0, 1e4])
    by_ns = klucb_q_index(np.full((4, 1), 3.0), n_s, np.full((4, 1), 2.0), 5.0)[:, 0]
    assert np.all(np.diff(by_ns) > 0)
    qs = np.linspace(LO, HI - 1, 9)[None, :]
    by_q = klucb_q_index(qs, np.array([100.0]), np.full_like(qs, 4.0), 5.0)[0]
    assert np.all(np.diff(by_q) > 0)
    by_C = [klucb_q_index(q[:, :1], np.array([100.0]), np.array([[4.0]]), C)[0, 0] for C in (0.5, 2, 5, 20, 80)]
    assert np.all(np.diff(by_C) > 0)


# -- the scalar reference -------------------------------------------------------------------------
def test_agrees_with_the_scalar_reference_after_mapping():
    rng = np.random.default_rng(1)
    q = rng.uniform(LO - 5, HI + 5, size=(40, 5))
    n_sa = rng.choice([0.0, 0.3, 1.0, 2.0, 7.0, 50.0, 900.0], size=(40, 5))
    n_s = rng.choice([1.0, 3.0, 30.0, 1000.0], size=40)
    for C, c in ((5.0, 0.0), (40.0, 3.0)):
        idx = klucb_q_index(q, n_s, n_sa, C, c=c)
        for r in range(40):
            beta = float(klucb_budget(n_s[r], 2 * (C / W) ** 2, c))
            for a in range(5):
                p = (q[r, a] - LO) / W
                ref = scalar_klucb_reference(p, n_sa[r, a], beta)
                expect = LO + W * ref if np.isfinite(ref) else np.inf
                assert idx[r, a] == pytest.approx(expect, abs=2e-6 * W), (r, a)


# -- Pinsker: never more optimistic than eq. 5 with the same C ------------------------------------
def test_klucb_index_never_exceeds_the_ucb_index_of_eq5():
    rng = np.random.default_rng(2)
    q = rng.uniform(LO, HI, size=(200, 5))
    n_sa = rng.integers(1, 300, size=(200, 5)).astype(float)
    n_s = n_sa.sum(axis=1) + rng.integers(0, 50, 200)
    for C in (0.5, 5.0, 50.0):
        kl = klucb_q_index(q, n_s, n_sa, C)
        ucb = ucb_index(q, n_s, n_sa, C)
        assert np.all(kl <= ucb + 1e-9)
        assert np.all(kl >= q - 1e-6 * W)


# -- state-range --------------------------------------------------------------------------------
def test_state_range_without_padding_is_greedy_among_tried_arms():
    """Why `range_pad` exists: the best tried arm maps to p = 1, whose index is the maximum."""
    rng = np.random.default_rng(3)
    q = rng.normal(size=(50, 5))
    n_sa = rng.integers(1, 5, size=(50, 5)).astype(float)
    for C in (1.0, 3.0, 50.0):
        idx = klucb_q_index(q, n_sa.sum(axis=1), n_sa, C, q_map="state-range", range_pad=0.0)
        np.testing.assert_allclose(idx.max(axis=1), q.max(axis=1), rtol=0, atol=1e-12)
        # exact ties (tol=0): with C = 50 other arms' indices come within the tie tolerance of 1
        np.testing.assert_array_equal(argmax_random(idx, rng.random((50, 5)), tol=0.0), q.argmax(axis=1))
    padded = klucb_q_index(q, n_sa.sum(axis=1), n_sa, 3.0, q_map="state-range", range_pad=0.5)
    assert (padded.argmax(axis=1) != q.argmax(axis=1)).sum() > 5  # the padding lets other arms win


def test_state_range_hand_value_and_degenerate_width():
    # tried q in {0, 1}, pad 1/2 -> interval [-1/2, 3/2], W = 2; q = 0 maps to p = 1/4
    q = np.array([[0.0, 1.0, 9.0]])
    n_sa = np.array([[1.0, 1.0, 0.0]])
    C = 2.0 * math.sqrt(0.5)  # beta = 2 (C/W)^2 log n_s = log 2 for n_s = 2
    idx = klucb_q_index(q, np.array([2.0]), n_sa, C, q_map="state-range")
    ref = scalar_klucb_reference(0.25, 1.0, math.log(2.0))
    assert idx[0, 0] == pytest.approx(-0.5 + 2.0 * ref, abs=1e-5) and idx[0, 2] == np.inf
    same = klucb_q_index(np.array([[2.0, 2.0]]), np.array([4.0]), np.array([[2.0, 2.0]]), 5.0, q_map="state-range")
    np.testing.assert_array_equal(same, [[2.0, 2.0]])  # no spread: no interval, the index is Q


def test_bad_q_map_raises():
    with pytest.raises(ValueError, match="`q_map`"):
        klucb_q_index(np.zeros((1, 2)), np.ones(1), np.ones((1, 2)), 1.0, q_map="nope")


# -- configs, registration and agents -------------------------------------------------------------
def test_registration_and_defaults():
    assert INDICES["kl-ucb"] is klucb_q_index
    for name, cls in (("bbn-klucb", BBNKLUCBAgent), ("bbn-ns-klucb", BBNNSKLUCBAgent)):
        spec = REGISTRY[name]
        assert spec.agent_cls is cls and dict(spec.defaults) == {"index": "kl-ucb"}
        cfg = make_config(name)
        assert (cfg.index, cfg.q_map, cfg.C, cfg.gamma, cfg.klucb_c) == ("kl-ucb", "bounds", 5.0, 0.95, 0.0)
    assert make_config("bbn-ns-klucb").delta == 0.98
    assert make_config("bbn", index="kl-ucb").index == "kl-ucb"  # the plain agent can use it too


@pytest.mark.parametrize(
    "kw, match",
    [
        ({"q_map": "minmax"}, "`q_map`"),
        ({"klucb_c": -1.0}, "`klucb_c`"),
        ({"range_pad": -0.1}, "`range_pad`"),
        ({"r_min": 1.0, "r_max": 0.0}, "`r_max`"),
        ({"index": "nope"}, "`index`"),
        ({"gamma": 1.5}, "`gamma`"),
    ],
)
def test_config_errors_name_the_field(kw, match):
    with pytest.raises(ValueError, match=match):
        make_config("bbn-klucb", **kw)


def test_bind_index_uses_the_config_interval():
    fn = bind_index(make_config("bbn-klucb", gamma=0.8, r_min=0.0, r_max=1.0), 9)
    lo, hi = q_interval(0.8, 9, 0.0, 1.0)
    assert (fn.keywords["q_low"], fn.keywords["q_high"]) == (lo, hi)
    assert bind_index(make_config("bbn-klucb", index="ucb"), 25) is ucb_index
    assert bind_index(make_config("bbn-ns-klucb", reading="recursive"), 25).keywords["q_high"] == pytest.approx(
        q_interval(0.95, 25, reading="recursive", delta=0.98)[1]
    )


@pytest.mark.parametrize(
    "schedule", [Stationary(), SingleChange(step=40), PeriodicChange(period=30)], ids=lambda s: s.name
)
def test_agents_run_with_finite_outputs_and_batch_independence(schedule):
    agents = [
        ("bbn-klucb", None),
        ("bbn-ns-klucb", None),
        ("bbn-klucb", make_config("bbn-klucb", q_map="state-range", klucb_c=3.0)),
        ("bbn-ns-klucb", make_config("bbn-ns-klucb", reading="discounted-ucb")),
    ]
    kw = dict(schedule=schedule, seed=4, **QUICK)
    batch = run_experiment(agents, RunSpec(n_runs=3, **kw))
    for arr in (batch.reward_ext, batch.reward_int, batch.transition_error_l1, batch.policy_value_error):
        assert np.isfinite(arr).all()
    alone = run_experiment(agents, RunSpec(n_runs=3, runs=[2], **kw))
    assert np.array_equal(batch.reward_ext[:, 2], alone.reward_ext[:, 0])
    assert np.array_equal(batch.transition_error_l1[:, 2], alone.transition_error_l1[:, 0])
